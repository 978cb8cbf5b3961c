//! Timing the update: this crate's, and PyTorch's on the identical update in the same run.
//!
//! [`UpdateTimer`] times [`Learner::update`] on random transitions at the given shapes.
//! [`TorchSession`] runs `bench/torch_update.py --serve` (embedded in this crate, passed to
//! `python -c`) with the same shapes and hyperparameters on one thread; it answers each request
//! with one timed round as a JSON line. [`compare`] alternates rounds of the two, because on a
//! shared machine the speed of a core drifts by a third within a minute (measured here), and a
//! slow phase that fell on one side only would move the ratio by as much. A Python with torch
//! comes from `bench/setup_torch.sh`, which makes `bench/.venv`:
//! `python3 -m venv bench/.venv && bench/.venv/bin/pip install torch numpy`.
//!
//! Beside the two rates, the roofline of the update on this machine: the FLOPs of its matrix
//! products ([`crate::matmul::product_flops`] over the timed updates) against one core's FMA
//! peak ([`simd::fma_rate`], measured before each round): the fraction of the peak reached, and
//! the rate no implementation of these products could beat on these cores.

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
use crate::simd;

/// The real task's shapes: motion state 37, force history 25 steps × 3 channels (F_env at
/// 500 Hz over one 20 Hz step), action 9.
pub const LAC_SPACES: Spaces = Spaces {
    motion_dim: 37,
    force_steps: 25,
    force_channels: 3,
    action_dim: 9,
};

/// Seconds of the FMA-peak measurement before each round of [`compare`].
const PEAK_SECONDS: f64 = 0.2;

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
    /// FLOPs of the matrix products the timed updates ran ([`crate::matmul::product_flops`]).
    pub product_flops: u64,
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

/// A fresh learner timing its updates on minibatches of random transitions, round after round.
#[derive(Debug)]
pub struct UpdateTimer {
    learner: Learner,
    replay: ReplayBuffer,
    batch: Batch,
    rng: Rng,
    threads: usize,
}

impl UpdateTimer {
    /// A learner for `params` and `spaces`, after a few untimed warm-up updates.
    ///
    /// # Errors
    /// Invalid parameters, or a numeric failure of a warm-up update.
    pub fn new(params: &LearnerParams, spaces: Spaces) -> Result<Self, LearnerError> {
        let mut timer = Self {
            learner: Learner::new(params, spaces, 1)?,
            replay: random_replay(spaces, 4096.max(params.batch_size), 2),
            batch: Batch::zeros(params.batch_size, &spaces),
            rng: Rng::seed_from(3),
            threads: params.threads.max(1),
        };
        for _ in 0..3 {
            timer.update()?;
        }
        Ok(timer)
    }

    fn update(&mut self) -> Result<(), LearnerError> {
        self.replay.sample(&mut self.rng, &mut self.batch);
        self.learner.update(&self.batch).map(|_| ())
    }

    /// Times updates for about `seconds` (at least one).
    ///
    /// # Errors
    /// A numeric failure of an update.
    pub fn run(&mut self, seconds: f64) -> Result<UpdateRate, LearnerError> {
        let flops = crate::matmul::product_flops();
        let start = Instant::now();
        let mut updates = 0u64;
        let mut elapsed = 0.0;
        while updates == 0 || elapsed < seconds {
            self.update()?;
            updates += 1;
            elapsed = start.elapsed().as_secs_f64();
        }
        Ok(UpdateRate {
            updates,
            seconds: elapsed,
            updates_per_s: updates as f64 / elapsed,
            threads: self.threads,
            product_flops: crate::matmul::product_flops() - flops,
        })
    }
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
    UpdateTimer::new(params, spaces)?.run(seconds)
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

/// `bench/torch_update.py --serve` running in Python: built and warmed up once, it times one
/// round of PyTorch's identical update (one thread) per [`round`](Self::round).
#[derive(Debug)]
pub struct TorchSession {
    python: PathBuf,
    child: std::process::Child,
    stdin: std::process::ChildStdin,
    stdout: std::io::BufReader<std::process::ChildStdout>,
}

impl TorchSession {
    /// Starts the script with `python` (as `python -c`), rounds of about `seconds` each.
    ///
    /// # Errors
    /// Python cannot be started.
    pub fn start(
        python: &Path,
        params: &LearnerParams,
        spaces: Spaces,
        seconds: f64,
    ) -> Result<Self, BenchError> {
        let spawn_error = |source| BenchError::Spawn {
            python: python.to_owned(),
            source,
        };
        let mut child = Command::new(python)
            .arg("-c")
            .arg(TORCH_UPDATE_PY)
            .args(torch_args(params, spaces, seconds))
            .arg("--serve")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(spawn_error)?;
        let (stdin, stdout) = (child.stdin.take(), child.stdout.take());
        let (Some(stdin), Some(stdout)) = (stdin, stdout) else {
            return Err(BenchError::Output("no pipes to the script".into()));
        };
        Ok(Self {
            python: python.to_owned(),
            child,
            stdin,
            stdout: std::io::BufReader::new(stdout),
        })
    }

    /// Times one round.
    ///
    /// # Errors
    /// The script failed (its standard error's end is in the error), or printed no result.
    pub fn round(&mut self) -> Result<TorchRate, BenchError> {
        use std::io::BufRead;
        let mut line = String::new();
        let asked = self
            .stdin
            .write_all(b"round\n")
            .and_then(|()| self.stdin.flush());
        let read = asked.and_then(|()| self.stdout.read_line(&mut line));
        if read.is_err() || line.is_empty() {
            return Err(self.failure());
        }
        let v: serde_json::Value = serde_json::from_str(line.trim())
            .map_err(|e| BenchError::Output(format!("{e}: {}", line.trim())))?;
        let rate = v["torch_updates_per_s"]
            .as_f64()
            .ok_or_else(|| BenchError::Output(line.trim().to_owned()))?;
        Ok(TorchRate {
            updates_per_s: rate,
            updates: v["updates"].as_u64().unwrap_or(0),
            torch_version: v["torch_version"].as_str().unwrap_or("").to_owned(),
        })
    }

    /// Why the script stopped answering: its exit status and the end of its standard error.
    fn failure(&mut self) -> BenchError {
        use std::io::Read;
        let _ = self.child.kill();
        let status = match self.child.wait() {
            Ok(status) => status.to_string(),
            Err(e) => format!("{} did not exit: {e}", self.python.display()),
        };
        let mut stderr = String::new();
        if let Some(mut err) = self.child.stderr.take() {
            let _ = err.read_to_string(&mut stderr);
        }
        let lines: Vec<&str> = stderr.lines().collect();
        let tail = lines[lines.len().saturating_sub(5)..].join("\n");
        BenchError::Failed {
            status,
            stderr: tail,
        }
    }
}

impl Drop for TorchSession {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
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
    TorchSession::start(python, params, spaces, seconds)?.round()
}

/// The learner's update rate beside PyTorch's, measured in the same run: what
/// `lac bench learner --json` prints.
///
/// The two alternate in rounds (ours, then PyTorch's, and again), so that a slow phase of a
/// shared machine lands on both; each figure is the median round, the ratio the median of the
/// rounds' ratios.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// This crate's rate: the median round's `updates_per_s`, with all rounds' updates and
    /// seconds.
    pub rust: UpdateRate,
    /// PyTorch's on the identical update (its median round), if a Python with torch was found
    /// and ran every round.
    pub torch: Option<TorchRate>,
    /// Why there is no PyTorch figure, if there is none.
    pub torch_skipped: Option<String>,
    /// Each round's updates per second, in the order timed: ours, and PyTorch's right after.
    pub rounds: Vec<(f64, Option<f64>)>,
    /// Each round's FMA peak of one thread ([`simd::fma_rate`], FLOP/s), measured right before
    /// the round; empty where the CPU has no FMA registers this crate knows.
    pub round_fma_peaks: Vec<f64>,
    /// Each round's matrix-product FLOP/s as a fraction of its FMA peak times the threads.
    pub round_peak_fractions: Vec<f64>,
}

/// The median of `x` (the mean of the middle two for an even count); `None` if empty.
fn median(mut x: Vec<f64>) -> Option<f64> {
    x.sort_by(f64::total_cmp);
    let n = x.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(x[n / 2]),
        _ => Some(0.5 * (x[n / 2 - 1] + x[n / 2])),
    }
}

impl Comparison {
    /// `rust / torch` updates per second, the median over the rounds, if both were measured.
    pub fn ratio(&self) -> Option<f64> {
        self.torch.as_ref()?;
        median(
            self.rounds
                .iter()
                .filter_map(|&(rust, torch)| torch.map(|t| rust / t))
                .collect(),
        )
    }

    /// FLOPs of the matrix products in one of our updates (their mean over the timed updates).
    pub fn flops_per_update(&self) -> f64 {
        self.rust.product_flops as f64 / self.rust.updates.max(1) as f64
    }

    /// The FMA peak of one thread, FLOP/s: the median round's.
    pub fn fma_peak(&self) -> Option<f64> {
        median(self.round_fma_peaks.clone())
    }

    /// The matrix products' FLOP/s as a fraction of the FMA peak of the threads used: the median
    /// of the rounds' fractions, each against the peak measured right before it (the clock of a
    /// shared machine drifts by a third within a minute).
    pub fn peak_fraction(&self) -> Option<f64> {
        median(self.round_peak_fractions.clone())
    }

    /// Updates per second if every matrix product ran at the threads' FMA peak and nothing
    /// else took time: the ceiling of this update on this machine.
    pub fn peak_bound(&self) -> Option<f64> {
        let (peak, flops) = (self.fma_peak()?, self.flops_per_update());
        (flops > 0.0).then(|| peak * self.rust.threads as f64 / flops)
    }

    /// One JSON object: `updates_per_s`, `updates`, `seconds`, `threads`, `rounds` and
    /// `round_updates_per_s`, and when measured `torch_updates_per_s`,
    /// `round_torch_updates_per_s`, `torch_version` and `ratio` (else `torch_skipped`); the
    /// roofline: `gflop_per_update` (matrix products), `fma_peak_gflop_per_s` (one thread),
    /// `peak_fraction` and `peak_bound_updates_per_s`, with `round_fma_peak_gflop_per_s`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::json!({
            "updates_per_s": self.rust.updates_per_s,
            "updates": self.rust.updates,
            "seconds": self.rust.seconds,
            "threads": self.rust.threads,
            "rounds": self.rounds.len(),
            "round_updates_per_s": self.rounds.iter().map(|r| r.0).collect::<Vec<_>>(),
        });
        if let Some(t) = &self.torch {
            v["torch_updates_per_s"] = t.updates_per_s.into();
            v["round_torch_updates_per_s"] = self.rounds.iter().map(|r| r.1).collect();
            v["torch_version"] = t.torch_version.clone().into();
            v["ratio"] = self.ratio().into();
        }
        if let Some(why) = &self.torch_skipped {
            v["torch_skipped"] = why.clone().into();
        }
        v["gflop_per_update"] = (self.flops_per_update() / 1e9).into();
        v["fma_peak_gflop_per_s"] = self.fma_peak().map(|p| p / 1e9).into();
        v["round_fma_peak_gflop_per_s"] = self.round_fma_peaks.iter().map(|p| p / 1e9).collect();
        v["peak_fraction"] = self.peak_fraction().into();
        v["peak_bound_updates_per_s"] = self.peak_bound().into();
        v
    }
}

/// Times this crate's update and PyTorch's identical update (with the interpreter
/// [`find_torch_python`] finds) in `rounds` alternating rounds, `seconds / rounds` each. No
/// interpreter, or a failing script, is reported in [`Comparison::torch_skipped`], not as an
/// error; its rounds before the failure are dropped.
///
/// # Errors
/// Invalid parameters, or a numeric failure of an update.
pub fn compare(
    params: &LearnerParams,
    spaces: Spaces,
    seconds: f64,
    rounds: usize,
) -> Result<Comparison, LearnerError> {
    let rounds = rounds.max(1);
    let per_round = seconds / rounds as f64;
    let mut timer = UpdateTimer::new(params, spaces)?;
    let (mut torch, mut torch_skipped) = match find_torch_python() {
        None => (
            None,
            Some(
                "no Python with torch (run bench/setup_torch.sh or set LAC_TORCH_PYTHON)"
                    .to_owned(),
            ),
        ),
        Some(python) => match TorchSession::start(&python, params, spaces, per_round) {
            Ok(session) => (Some(session), None),
            Err(e) => (None, Some(e.to_string())),
        },
    };
    let mut ours = Vec::with_capacity(rounds);
    let mut theirs = Vec::with_capacity(rounds);
    let (mut round_fma_peaks, mut round_peak_fractions) = (Vec::new(), Vec::new());
    for _ in 0..rounds {
        let peak = simd::fma_rate(PEAK_SECONDS);
        let round = timer.run(per_round)?;
        if let Some(peak) = peak {
            round_fma_peaks.push(peak);
            let achieved = round.product_flops as f64 / round.seconds;
            round_peak_fractions.push(achieved / (peak * timer.threads as f64));
        }
        ours.push(round);
        if let Some(session) = torch.as_mut() {
            match session.round() {
                Ok(t) => theirs.push(t),
                Err(e) => {
                    torch = None;
                    theirs.clear();
                    torch_skipped = Some(e.to_string());
                }
            }
        }
    }
    let rates = |r: &[UpdateRate]| r.iter().map(|u| u.updates_per_s).collect::<Vec<_>>();
    let rust = UpdateRate {
        updates: ours.iter().map(|u| u.updates).sum(),
        seconds: ours.iter().map(|u| u.seconds).sum(),
        updates_per_s: median(rates(&ours)).unwrap_or(0.0),
        threads: timer.threads,
        product_flops: ours.iter().map(|u| u.product_flops).sum(),
    };
    let torch_rates: Vec<f64> = theirs.iter().map(|t| t.updates_per_s).collect();
    let torch = median(torch_rates.clone()).map(|updates_per_s| TorchRate {
        updates_per_s,
        updates: theirs.iter().map(|t| t.updates).sum(),
        torch_version: theirs[0].torch_version.clone(),
    });
    let rounds = ours
        .iter()
        .enumerate()
        .map(|(i, u)| (u.updates_per_s, torch_rates.get(i).copied()))
        .collect();
    Ok(Comparison {
        rust,
        torch,
        torch_skipped,
        rounds,
        round_fma_peaks,
        round_peak_fractions,
    })
}
