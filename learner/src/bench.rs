//! Timing the update: this crate's, and PyTorch's on the identical update in the same run.
//!
//! [`update_rate`] times [`Learner::update`] on random transitions at the given shapes.
//! [`torch_update_rate`] runs `bench/torch_update.py` (embedded in this crate, fed to Python on
//! standard input) with the same shapes and hyperparameters on one thread and reads its JSON
//! line. A Python with torch comes from `bench/setup_torch.sh`, which makes `bench/.venv`:
//! `python3 -m venv bench/.venv && bench/.venv/bin/pip install torch numpy`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use controller::task::Spaces;

use crate::config::LearnerParams;
use crate::error::LearnerError;
use crate::learner::Learner;
use crate::replay::{Batch, ReplayBuffer, Transition};
use crate::rng::Rng;

/// The real task's shapes: motion state 37, force history 25 steps × 3 channels (F_env at
/// 500 Hz over one 20 Hz step), action 9.
pub const LAC_SPACES: Spaces = Spaces {
    motion_dim: 37,
    force_steps: 25,
    force_channels: 3,
    action_dim: 9,
};

/// The PyTorch reference of the update, run by [`torch_update_rate`].
pub const TORCH_UPDATE_PY: &str = include_str!("../../bench/torch_update.py");

/// A measured update rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateRate {
    /// Updates timed.
    pub updates: u64,
    /// Time they took, s.
    pub seconds: f64,
    /// `updates / seconds`.
    pub updates_per_s: f64,
    /// Threads a matrix product could use.
    pub threads: usize,
}

/// A replay buffer of `len` random transitions for `spaces`.
pub fn random_replay(spaces: Spaces, len: usize, seed: u64) -> ReplayBuffer {
    let mut rng = Rng::seed_from(seed);
    let mut replay = ReplayBuffer::new(len, spaces);
    let f = spaces.force_steps * spaces.force_channels;
    let mut draw =
        |n: usize, scale: f64| -> Vec<f64> { (0..n).map(|_| scale * rng.normal()).collect() };
    for k in 0..len {
        let (motion, forces) = (draw(spaces.motion_dim, 1.0), draw(f, 5.0));
        let action: Vec<f64> = draw(spaces.action_dim, 0.5)
            .iter()
            .map(|a| a.tanh())
            .collect();
        let (next_motion, next_forces) = (draw(spaces.motion_dim, 1.0), draw(f, 5.0));
        replay.push(&Transition {
            motion: &motion,
            forces: &forces,
            action: &action,
            reward: draw(1, 1.0)[0],
            next_motion: &next_motion,
            next_forces: &next_forces,
            terminated: k % 50 == 49,
        });
    }
    replay
}

/// Times updates of a fresh learner for `params` and `spaces` for about `seconds` (after a few
/// untimed warm-up updates), on minibatches drawn from random transitions.
///
/// # Errors
/// Invalid parameters (a numeric failure of an update is an error too).
pub fn update_rate(
    params: &LearnerParams,
    spaces: Spaces,
    seconds: f64,
) -> Result<UpdateRate, LearnerError> {
    let mut learner = Learner::new(params, spaces, 1)?;
    let replay = random_replay(spaces, 4096.max(params.batch_size), 2);
    let mut batch = Batch::zeros(params.batch_size, &spaces);
    let mut rng = Rng::seed_from(3);
    for _ in 0..3 {
        replay.sample(&mut rng, &mut batch);
        learner.update(&batch)?;
    }
    let start = Instant::now();
    let mut updates = 0u64;
    let mut elapsed = 0.0;
    while updates == 0 || elapsed < seconds {
        replay.sample(&mut rng, &mut batch);
        learner.update(&batch)?;
        updates += 1;
        elapsed = start.elapsed().as_secs_f64();
    }
    Ok(UpdateRate {
        updates,
        seconds: elapsed,
        updates_per_s: updates as f64 / elapsed,
        threads: params.threads.max(1),
    })
}

/// What PyTorch reported for the identical update.
#[derive(Debug, Clone, PartialEq)]
pub struct TorchRate {
    /// Updates per second on one thread.
    pub updates_per_s: f64,
    /// Updates timed.
    pub updates: u64,
    /// `torch.__version__`.
    pub torch_version: String,
}

/// Why the PyTorch measurement failed.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// Python could not be started.
    #[error("cannot run {}: {source}", python.display())]
    Spawn {
        /// The interpreter.
        python: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// The script failed.
    #[error("bench/torch_update.py failed ({status}): {stderr}")]
    Failed {
        /// Its exit status.
        status: String,
        /// The end of its standard error.
        stderr: String,
    },
    /// The script's output was not the expected JSON line.
    #[error("bench/torch_update.py printed no usable result: {0}")]
    Output(String),
}

/// The first interpreter that imports torch: `$LAC_TORCH_PYTHON`, then `bench/.venv/bin/python`
/// of this workspace (made by `bench/setup_torch.sh`), then `python3` on the `PATH`.
pub fn find_torch_python() -> Option<PathBuf> {
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bench/.venv/bin/python");
    let candidates = std::env::var_os("LAC_TORCH_PYTHON")
        .map(PathBuf::from)
        .into_iter()
        .chain([venv, PathBuf::from("python3")]);
    for python in candidates {
        let ok = Command::new(&python)
            .args(["-c", "import torch"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            return Some(python);
        }
    }
    None
}

/// The command-line arguments that make `bench/torch_update.py` build what `params` and
/// `spaces` describe.
pub fn torch_args(params: &LearnerParams, spaces: Spaces, seconds: f64) -> Vec<String> {
    let widths = |w: &[usize]| w.iter().map(usize::to_string).collect::<Vec<_>>().join(",");
    [
        ("--algorithm", params.algorithm.name().to_owned()),
        ("--encoder", params.encoder.name().to_owned()),
        ("--motion-dim", spaces.motion_dim.to_string()),
        ("--force-steps", spaces.force_steps.to_string()),
        ("--force-channels", spaces.force_channels.to_string()),
        ("--action-dim", spaces.action_dim.to_string()),
        ("--lstm-hidden", params.lstm_hidden.to_string()),
        ("--force-features", params.force_features.to_string()),
        ("--actor-hidden", widths(&params.actor_hidden)),
        ("--critic-hidden", widths(&params.critic_hidden)),
        ("--batch", params.batch_size.to_string()),
        ("--actor-lr", params.actor_lr.to_string()),
        ("--critic-lr", params.critic_lr.to_string()),
        ("--alpha-lr", params.alpha_lr.to_string()),
        ("--gamma", params.gamma.to_string()),
        ("--polyak", params.polyak.to_string()),
        ("--seconds", seconds.to_string()),
    ]
    .into_iter()
    .flat_map(|(k, v)| [k.to_owned(), v])
    .collect()
}

/// Times the identical update in PyTorch on one thread with `python`, for about `seconds`.
///
/// # Errors
/// Python missing or failing, or output without a result line.
pub fn torch_update_rate(
    python: &Path,
    params: &LearnerParams,
    spaces: Spaces,
    seconds: f64,
) -> Result<TorchRate, BenchError> {
    let mut child = Command::new(python)
        .arg("-")
        .args(torch_args(params, spaces, seconds))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| BenchError::Spawn {
            python: python.to_owned(),
            source,
        })?;
    if let Some(mut stdin) = child.stdin.take() {
        stdin
            .write_all(TORCH_UPDATE_PY.as_bytes())
            .map_err(|source| BenchError::Spawn {
                python: python.to_owned(),
                source,
            })?;
    }
    let out = child
        .wait_with_output()
        .map_err(|source| BenchError::Spawn {
            python: python.to_owned(),
            source,
        })?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let tail: String = stderr
            .lines()
            .rev()
            .take(5)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect::<Vec<_>>()
            .join("\n");
        return Err(BenchError::Failed {
            status: out.status.to_string(),
            stderr: tail,
        });
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .ok_or_else(|| BenchError::Output(stdout.trim().to_owned()))?;
    let v: serde_json::Value =
        serde_json::from_str(line).map_err(|e| BenchError::Output(format!("{e}: {line}")))?;
    let rate = v["torch_updates_per_s"]
        .as_f64()
        .ok_or_else(|| BenchError::Output(line.to_owned()))?;
    Ok(TorchRate {
        updates_per_s: rate,
        updates: v["updates"].as_u64().unwrap_or(0),
        torch_version: v["torch_version"].as_str().unwrap_or("").to_owned(),
    })
}

/// The learner's update rate beside PyTorch's, measured in the same run: what
/// `lac bench learner --json` prints.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// This crate's rate.
    pub rust: UpdateRate,
    /// PyTorch's on the identical update, if a Python with torch was found and ran.
    pub torch: Option<TorchRate>,
    /// Why there is no PyTorch figure, if there is none.
    pub torch_skipped: Option<String>,
}

impl Comparison {
    /// `rust / torch` updates per second, if both were measured.
    pub fn ratio(&self) -> Option<f64> {
        self.torch
            .as_ref()
            .map(|t| self.rust.updates_per_s / t.updates_per_s)
    }

    /// One JSON object: `updates_per_s`, `updates`, `seconds`, `threads`, and when measured
    /// `torch_updates_per_s`, `torch_version` and `ratio` (else `torch_skipped`).
    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::json!({
            "updates_per_s": self.rust.updates_per_s,
            "updates": self.rust.updates,
            "seconds": self.rust.seconds,
            "threads": self.rust.threads,
        });
        if let Some(t) = &self.torch {
            v["torch_updates_per_s"] = t.updates_per_s.into();
            v["torch_version"] = t.torch_version.clone().into();
            v["ratio"] = self.ratio().into();
        }
        if let Some(why) = &self.torch_skipped {
            v["torch_skipped"] = why.clone().into();
        }
        v
    }
}

/// Times this crate's update for `seconds`, then PyTorch's identical update for as long with the
/// interpreter [`find_torch_python`] finds (none found, or a failing script, is reported in
/// [`Comparison::torch_skipped`], not as an error).
///
/// # Errors
/// Invalid parameters.
pub fn compare(
    params: &LearnerParams,
    spaces: Spaces,
    seconds: f64,
) -> Result<Comparison, LearnerError> {
    let rust = update_rate(params, spaces, seconds)?;
    let (torch, torch_skipped) = match find_torch_python() {
        None => (
            None,
            Some(
                "no Python with torch (run bench/setup_torch.sh or set LAC_TORCH_PYTHON)"
                    .to_owned(),
            ),
        ),
        Some(python) => match torch_update_rate(&python, params, spaces, seconds) {
            Ok(t) => (Some(t), None),
            Err(e) => (None, Some(e.to_string())),
        },
    };
    Ok(Comparison {
        rust,
        torch,
        torch_skipped,
    })
}
