//! `lac train --record DIR`: a sample of the training episodes written to MCAP as they run, in
//! `lac eval --record`'s format under the scenario [`TRAIN_SCENARIO`], with the exploring (or
//! warm-up) actions the run took, so `lac replay` re-simulates one in the training environment
//! from its seed and confirms it.
//!
//! Two ways in, one file format ([`EpisodeFile`]):
//! - `train --local`: [`RecordedEnv`] wraps the environment the trainer steps, writing
//!   `DIR/train-<episode>.mcap`. The trainer resets the environment for the next episode inside
//!   the step that ends the last one, before the run loop knows that episode's index; so each
//!   reset keeps its seed, first sample and observation, and the choice to record is made on
//!   the episode's first step, from what the loop noted after its last step
//!   ([`RecordedEnv::note`]).
//! - the distributed trainer's actors: [`ActorRecorder`] is the actor service's
//!   [`EpisodeRecorder`], writing `DIR/train-actor<id>-<episode>.mcap`.
//!
//! Either way the episodes whose index is a multiple of `--record-every` are recorded. A resumed
//! run repeats the episodes after its checkpoint exactly, so their files are written again with
//! the same content.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use actor::env::{LowLevelSample, PegInHoleEnv};
use actor::error::EnvError;
use actor::service::{EpisodeRecorder, RecorderError};
use anyhow::{Context, Result};
use controller::task::{Env, Observation, Spaces, StepInfo};
use lac_record::{DualArmScene, EpisodeMeta, EpisodeWriter, HighLevel, RecordError};
use lac_wire::config::Config;

use crate::eval;

/// The scenario training episodes are recorded under: `lac replay` rebuilds
/// [`actor::env::EnvParams::training`] for it.
pub(crate) const TRAIN_SCENARIO: &str = "train";

/// What every training recording of a run shares: where they go, how often, the metadata and
/// the scene.
#[derive(Debug, Clone)]
pub(crate) struct Template {
    dir: PathBuf,
    every: u64,
    meta: EpisodeMeta,
    scene: DualArmScene,
}

impl Template {
    /// Recordings of every `every`-th episode (indices 0, `every`, 2 `every`, ...) of `env`,
    /// into `dir`, with the config at `config` (which loaded as `cfg`) as metadata.
    pub(crate) fn new(
        dir: &Path,
        every: u64,
        config: &Path,
        cfg: &Config,
        env: &PegInHoleEnv,
    ) -> Result<Self> {
        anyhow::ensure!(every >= 1, "--record-every must be at least 1, not {every}");
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the recording folder {}", dir.display()))?;
        Ok(Self {
            dir: dir.to_owned(),
            every,
            meta: EpisodeMeta {
                config_toml: eval::config_text(config, cfg)?,
                seed: 0,
                scenario: TRAIN_SCENARIO.to_owned(),
                policy: String::new(),
                policy_version: String::new(),
                git_commit: env!("LAC_GIT_COMMIT").to_owned(),
                software: concat!("lac ", env!("CARGO_PKG_VERSION")).to_owned(),
            },
            scene: eval::scene(env.params()),
        })
    }

    fn wants(&self, index: u64) -> bool {
        index.is_multiple_of(self.every)
    }

    /// Opens `DIR/<name>.mcap` for the episode reset with `seed`, acted on by the policy after
    /// `version` updates (`None`: warm-up), and writes the reset's samples.
    fn open(
        &self,
        name: &str,
        seed: u64,
        version: Option<u64>,
        samples: &[LowLevelSample],
        observation: Observation,
    ) -> Result<EpisodeFile, RecordError> {
        let (policy, policy_version) = match version {
            None => (
                "warm-up: random actions (sac.warmup_actions) from its first step",
                "none".to_owned(),
            ),
            Some(n) => (
                "training: the policy's exploratory action",
                format!("updates:{n}"),
            ),
        };
        let meta = EpisodeMeta {
            seed,
            policy: policy.to_owned(),
            policy_version,
            ..self.meta.clone()
        };
        let path = self.dir.join(format!("{name}.mcap"));
        let mut writer = EpisodeWriter::create(&path, &meta, &self.scene)?;
        let mut t_s = 0.0;
        for s in samples {
            writer.low_level(&eval::low_level(s))?;
            t_s = s.t_s;
        }
        Ok(EpisodeFile {
            path,
            writer,
            step: 0,
            t_s,
            observation,
        })
    }
}

/// A training episode being written.
pub(crate) struct EpisodeFile {
    path: PathBuf,
    writer: EpisodeWriter<BufWriter<File>>,
    step: usize,
    t_s: f64,
    /// The observation the next step acts on.
    observation: Observation,
}

impl EpisodeFile {
    /// Writes a step: the samples it traced, then the step with the observation it acted on;
    /// `next` is the observation after it.
    fn step(
        &mut self,
        samples: &[LowLevelSample],
        action: &[f64],
        info: &StepInfo,
        next: &Observation,
    ) -> Result<(), RecordError> {
        let t_start_s = self.t_s;
        for s in samples {
            self.writer.low_level(&eval::low_level(s))?;
            self.t_s = s.t_s;
        }
        self.writer.high_level(&HighLevel::of_step(
            self.step,
            (t_start_s, self.t_s),
            &self.observation,
            action,
            info,
        ))?;
        self.step += 1;
        self.observation.clone_from(next);
        Ok(())
    }

    /// Adds the summary and the index; the file's path.
    fn finish(self) -> Result<PathBuf, RecordError> {
        self.writer.finish()?;
        Ok(self.path)
    }

    /// Removes the file of an episode cut short: a recording without its end is none.
    fn discard(self) -> Result<(), RecorderError> {
        drop(self.writer);
        std::fs::remove_file(&self.path).map_err(|e| {
            format!("cannot remove the unfinished {}: {e}", self.path.display()).into()
        })
    }
}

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

/// The training environment of `train --local`, recording a sample of its episodes when asked
/// to.
pub(crate) struct RecordedEnv {
    env: PegInHoleEnv,
    recorder: Option<Recorder>,
}

/// What [`RecordedEnv::note`] said last: the running episode's index and the policy's version.
#[derive(Debug, Clone, Copy)]
struct Noted {
    episode: u64,
    version: Option<u64>,
}

/// Where a recorded environment is in its episode.
enum State {
    /// Not recording: no episode yet, one not sampled, or one finished.
    Off,
    /// Reset, not stepped yet: whether to record is decided on the first step.
    Reset {
        seed: u64,
        samples: Vec<LowLevelSample>,
        observation: Observation,
    },
    /// Writing this episode, with its index in the run.
    Writing(u64, Box<EpisodeFile>),
}

/// The recording side of a [`RecordedEnv`].
struct Recorder {
    template: Template,
    noted: Option<Noted>,
    state: State,
    written: Vec<PathBuf>,
}

impl RecordedEnv {
    /// `env` as it is: nothing recorded.
    pub(crate) fn plain(env: PegInHoleEnv) -> Self {
        Self {
            env,
            recorder: None,
        }
    }

    /// `env`, recording as `template` says.
    pub(crate) fn recording(mut env: PegInHoleEnv, template: Template) -> Self {
        env.set_tracing(true);
        Self {
            env,
            recorder: Some(Recorder {
                template,
                noted: None,
                state: State::Off,
                written: Vec::new(),
            }),
        }
    }

    /// What the run loop knows after a trainer step (and before the first): the index of the
    /// running episode (the episodes finished so far), the learner's update count and whether
    /// actions are still the warm-up's random ones.
    pub(crate) fn note(&mut self, episode: u64, updates: u64, warm_up: bool) {
        if let Some(r) = &mut self.recorder {
            r.noted = Some(Noted {
                episode,
                version: (!warm_up).then_some(updates),
            });
        }
    }

    /// The files written so far, in episode order.
    pub(crate) fn recorded(&self) -> &[PathBuf] {
        self.recorder.as_ref().map_or(&[], |r| &r.written)
    }
}

impl Recorder {
    /// Decides, on the first step of the episode reset with `seed`, whether to record it: it
    /// is when the loop has noted its index and the template wants that index. Recording, the
    /// file is opened and the reset's samples written.
    fn begin(
        &self,
        seed: u64,
        samples: &[LowLevelSample],
        observation: Observation,
    ) -> Result<State, RecordedEnvError> {
        let Some(noted) = self.noted.filter(|n| self.template.wants(n.episode)) else {
            return Ok(State::Off);
        };
        let name = format!("train-{}", noted.episode);
        let file = self
            .template
            .open(&name, seed, noted.version, samples, observation)
            .map_err(|source| RecordedEnvError::Record {
                episode: noted.episode,
                source,
            })?;
        Ok(State::Writing(noted.episode, Box::new(file)))
    }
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
        r.state = match std::mem::replace(&mut r.state, State::Off) {
            State::Reset {
                seed,
                samples,
                observation,
            } => r.begin(seed, &samples, observation)?,
            other => other,
        };
        if matches!(r.state, State::Off) {
            self.env.set_tracing(false);
        }
        let (next, info) = self.env.step(action)?;
        if let State::Writing(episode, file) = &mut r.state {
            let episode = *episode;
            file.step(self.env.trace(), action, &info, &next)
                .map_err(|source| RecordedEnvError::Record { episode, source })?;
        }
        if (info.terminated || info.truncated)
            && let State::Writing(episode, file) = std::mem::replace(&mut r.state, State::Off)
        {
            let path = file
                .finish()
                .map_err(|source| RecordedEnvError::Record { episode, source })?;
            r.written.push(path);
        }
        Ok((next, info))
    }
}

/// An actor's recorder: the episodes its template wants, to `DIR/train-actor<id>-<episode>.mcap`.
pub(crate) struct ActorRecorder {
    template: Template,
    id: u32,
    open: Option<EpisodeFile>,
}

impl ActorRecorder {
    /// Recordings of actor `id`'s episodes as `template` says.
    pub(crate) fn new(template: Template, id: u32) -> Self {
        Self {
            template,
            id,
            open: None,
        }
    }
}

impl EpisodeRecorder for ActorRecorder {
    fn wants(&self, index: u64) -> bool {
        self.template.wants(index)
    }

    fn begin(
        &mut self,
        index: u64,
        seed: u64,
        version: Option<u64>,
        samples: &[LowLevelSample],
        observation: &Observation,
    ) -> Result<(), RecorderError> {
        let name = format!("train-actor{}-{index}", self.id);
        let file = self
            .template
            .open(&name, seed, version, samples, observation.clone())?;
        if let Some(cut) = self.open.replace(file) {
            cut.discard()?;
        }
        Ok(())
    }

    fn step(
        &mut self,
        samples: &[LowLevelSample],
        action: &[f64],
        info: &StepInfo,
        next: &Observation,
    ) -> Result<(), RecorderError> {
        let file = self
            .open
            .as_mut()
            .ok_or("a step recorded before its episode began")?;
        Ok(file.step(samples, action, info, next)?)
    }

    fn end(&mut self, finished: bool) -> Result<(), RecorderError> {
        let Some(file) = self.open.take() else {
            return Err("an episode ended that was never begun".into());
        };
        if finished {
            let path = file.finish()?;
            tracing::debug!(path = %path.display(), "training episode recorded");
        } else {
            file.discard()?;
        }
        Ok(())
    }
}
