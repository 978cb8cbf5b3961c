//! `lac train --local --record DIR`: every `--record-every`-th training episode written to
//! `DIR/train-<episode>.mcap` as it runs, in `lac eval --record`'s format under the scenario
//! [`TRAIN_SCENARIO`]: the exploring (or warm-up) actions the run took, so `lac replay`
//! re-simulates the episode in the training environment from its seed and confirms it.
//!
//! [`RecordedEnv`] wraps the environment the trainer steps. The trainer resets the environment
//! for the next episode inside the step that ends the last one, before the run loop knows that
//! episode's index; so each reset keeps its seed, first sample and observation, and the choice
//! to record is made on the episode's first step, from the index and update count the loop
//! noted after its last step ([`RecordedEnv::note`]). A resumed run repeats the episodes after
//! its checkpoint exactly, so their files are written again with the same content.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use actor::env::{LowLevelSample, PegInHoleEnv};
use actor::error::EnvError;
use anyhow::{Context, Result};
use controller::task::{Env, Observation, Spaces, StepInfo};
use lac_record::{DualArmScene, EpisodeMeta, EpisodeWriter, HighLevel, RecordError};
use lac_wire::config::Config;

use crate::eval;

/// The scenario training episodes are recorded under: `lac replay` rebuilds
/// [`actor::env::EnvParams::training`] for it.
pub(crate) const TRAIN_SCENARIO: &str = "train";

/// Why a step of a recorded training environment failed.
#[derive(Debug, thiserror::Error)]
pub(crate) enum RecordedEnvError {
    /// The environment itself failed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The episode could not be recorded (the run stops: it was asked to record).
    #[error("recording training episode {episode}: {source}")]
    Record {
        /// The episode's index in the run.
        episode: u64,
        /// What went wrong.
        #[source]
        source: RecordError,
    },
}

/// The training environment, recording a sample of its episodes when asked to.
pub(crate) struct RecordedEnv {
    env: PegInHoleEnv,
    recorder: Option<Recorder>,
}

impl RecordedEnv {
    /// `env` as it is: nothing recorded.
    pub(crate) fn plain(env: PegInHoleEnv) -> Self {
        Self {
            env,
            recorder: None,
        }
    }

    /// `env`, writing every `every`-th episode (indices 0, `every`, 2 `every`, ...) to `dir`
    /// with the config at `config` (which loaded as `cfg`) as metadata.
    pub(crate) fn recording(
        mut env: PegInHoleEnv,
        dir: &Path,
        every: u64,
        config: &Path,
        cfg: &Config,
    ) -> Result<Self> {
        anyhow::ensure!(every >= 1, "--record-every must be at least 1");
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the recording folder {}", dir.display()))?;
        let meta = EpisodeMeta {
            config_toml: eval::config_text(config, cfg)?,
            seed: 0,
            scenario: TRAIN_SCENARIO.to_owned(),
            policy: String::new(),
            policy_version: String::new(),
            git_commit: env!("LAC_GIT_COMMIT").to_owned(),
            software: concat!("lac ", env!("CARGO_PKG_VERSION")).to_owned(),
        };
        let scene = eval::scene(env.params());
        env.set_tracing(true);
        Ok(Self {
            env,
            recorder: Some(Recorder {
                dir: dir.to_owned(),
                every,
                meta,
                scene,
                noted: None,
                state: State::Idle,
                written: Vec::new(),
            }),
        })
    }

    /// What the run loop knows after a trainer step (and before the first): the index of the
    /// running episode (the episodes finished so far), the learner's update count and whether
    /// actions are still the warm-up's random ones.
    pub(crate) fn note(&mut self, episode: u64, updates: u64, warm_up: bool) {
        if let Some(r) = &mut self.recorder {
            r.noted = Some(Noted {
                episode,
                updates,
                warm_up,
            });
        }
    }

    /// The files written so far, in episode order.
    pub(crate) fn recorded(&self) -> &[PathBuf] {
        self.recorder.as_ref().map_or(&[], |r| &r.written)
    }
}

/// What [`RecordedEnv::note`] said last.
#[derive(Debug, Clone, Copy)]
struct Noted {
    episode: u64,
    updates: u64,
    warm_up: bool,
}

/// Where a recorded environment is in its episode.
enum State {
    /// No episode yet.
    Idle,
    /// Reset, not stepped yet: whether to record is decided on the first step.
    Reset {
        seed: u64,
        samples: Vec<LowLevelSample>,
        observation: Observation,
    },
    /// Writing this episode.
    Writing(Box<Open>),
    /// Not recording this episode.
    Skipping,
}

/// An episode being written.
struct Open {
    episode: u64,
    path: PathBuf,
    writer: EpisodeWriter<BufWriter<File>>,
    step: usize,
    t_s: f64,
    observation: Observation,
}

/// The sampling, the metadata and the files of a recorded environment.
struct Recorder {
    dir: PathBuf,
    every: u64,
    meta: EpisodeMeta,
    scene: DualArmScene,
    noted: Option<Noted>,
    state: State,
    written: Vec<PathBuf>,
}

impl Recorder {
    /// Decides, on the first step of the episode reset with `seed`, whether to record it: it
    /// is when the loop has noted its index and the index is a multiple of `every`. Recording,
    /// the file is opened and the reset's samples written.
    fn begin(
        &self,
        seed: u64,
        samples: &[LowLevelSample],
        observation: Observation,
    ) -> Result<State, RecordedEnvError> {
        let Some(noted) = self.noted.filter(|n| n.episode % self.every == 0) else {
            return Ok(State::Skipping);
        };
        let (policy, policy_version) = if noted.warm_up {
            (
                "warm-up: random actions (sac.warmup_actions) from its first step".to_owned(),
                "none".to_owned(),
            )
        } else {
            (
                "training: the policy's exploratory action".to_owned(),
                format!("updates:{}", noted.updates),
            )
        };
        let meta = EpisodeMeta {
            seed,
            policy,
            policy_version,
            ..self.meta.clone()
        };
        let path = self.dir.join(format!("train-{}.mcap", noted.episode));
        let open = || -> Result<Open, RecordError> {
            let mut writer = EpisodeWriter::create(&path, &meta, &self.scene)?;
            let mut t_s = 0.0;
            for s in samples {
                writer.low_level(&eval::low_level(s))?;
                t_s = s.t_s;
            }
            Ok(Open {
                episode: noted.episode,
                path: path.clone(),
                writer,
                step: 0,
                t_s,
                observation,
            })
        };
        let open = open().map_err(|source| RecordedEnvError::Record {
            episode: noted.episode,
            source,
        })?;
        Ok(State::Writing(Box::new(open)))
    }
}

/// Writes the step `open` just took: its samples as the environment traced them, then the
/// step itself.
fn write_step(
    open: &mut Open,
    samples: &[LowLevelSample],
    action: &[f64],
    info: &StepInfo,
) -> Result<(), RecordError> {
    let t_start_s = open.t_s;
    for s in samples {
        open.writer.low_level(&eval::low_level(s))?;
        open.t_s = s.t_s;
    }
    open.writer.high_level(&HighLevel {
        step: open.step,
        t_start_s,
        t_end_s: open.t_s,
        observation: &open.observation,
        action,
        reward: info.reward,
        outcome: info.outcome,
        terminated: info.terminated,
        truncated: info.truncated,
        max_force: info.max_force,
        depth: info.depth,
        clipped: info.clipped,
    })?;
    open.step += 1;
    Ok(())
}

impl Env for RecordedEnv {
    type Error = RecordedEnvError;

    fn spaces(&self) -> Spaces {
        self.env.spaces()
    }

    /// Resets the environment, keeping what the reset traced until the first step decides.
    /// (The trainer resets only after an episode has ended, so no file is open here; one that
    /// were would be left without its summary, which `lac replay` refuses as unfinished.)
    fn reset(&mut self, seed: u64) -> Result<Observation, RecordedEnvError> {
        let Some(r) = &mut self.recorder else {
            return Ok(self.env.reset(seed)?);
        };
        self.env.set_tracing(true);
        let observation = self.env.reset(seed)?;
        r.state = State::Reset {
            seed,
            samples: self.env.trace().to_vec(),
            observation: observation.clone(),
        };
        Ok(observation)
    }

    fn step(&mut self, action: &[f64]) -> Result<(Observation, StepInfo), RecordedEnvError> {
        let Some(r) = &mut self.recorder else {
            return Ok(self.env.step(action)?);
        };
        r.state = match std::mem::replace(&mut r.state, State::Idle) {
            State::Reset {
                seed,
                samples,
                observation,
            } => r.begin(seed, &samples, observation)?,
            other => other,
        };
        if matches!(r.state, State::Skipping) {
            self.env.set_tracing(false);
        }
        let (next, info) = self.env.step(action)?;
        if let State::Writing(open) = &mut r.state {
            let episode = open.episode;
            write_step(open, self.env.trace(), action, &info)
                .map_err(|source| RecordedEnvError::Record { episode, source })?;
            open.observation.clone_from(&next);
        }
        if (info.terminated || info.truncated)
            && let State::Writing(open) = std::mem::replace(&mut r.state, State::Idle)
        {
            let episode = open.episode;
            open.writer
                .finish()
                .map_err(|source| RecordedEnvError::Record { episode, source })?;
            r.written.push(open.path);
        }
        Ok((next, info))
    }
}
