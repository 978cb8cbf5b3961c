//! The training loop of Algorithm 1 against any [`Env`]: the real peg-in-hole simulation, the
//! robot bridge's replay, or the [`crate::PointMass`] test task.
//!
//! Each environment step: pick an action (random during warm-up, then the policy's
//! exploratory action), step the environment, store the transition, and once warm-up is over
//! and the replay holds a batch, run `updates_per_step` updates on uniform minibatches. An
//! episode that ends (terminated or truncated) is followed by a reset with the next episode's
//! seed, derived from the run's seed, so every episode of a run is reproducible.
//!
//! Checkpoints are taken between episodes: the learner (networks, optimisers, α, counters and
//! generator) and the replay buffer, plus this loop's counters and generator. A run resumed from
//! one continues exactly as the uninterrupted run would have.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use controller::task::{Env, Observation, Outcome, Spaces};

use crate::config::{LearnerParams, WarmupActions};
use crate::error::{CheckpointError, LearnerError};
use crate::learner::{Learner, UpdateReport};
use crate::policy::Policy;
use crate::replay::{Batch, ReplayBuffer, Transition};
use crate::rng::{Rng, splitmix64};

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError<E: std::error::Error + 'static> {
    /// The environment failed.
    #[error("environment: {0}")]
    Env(#[source] E),
    /// An update failed (a non-finite loss, gradient or weight); nothing was saved after it.
    #[error(transparent)]
    Learner(#[from] LearnerError),
    /// A checkpoint could not be written or read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The environment returned NaN or infinity; the transition was not stored.
    #[error("environment step {env_step}: {what} is not finite; the transition was not stored")]
    NonFiniteTransition {
        /// Environment steps taken before it.
        env_step: u64,
        /// `motion`, `forces` or `reward`.
        what: &'static str,
    },
    /// An observation had the wrong length for the environment's own spaces.
    #[error("environment: {what} has {found} values, its spaces say {expected}")]
    Shape {
        /// `motion` or `forces`.
        what: &'static str,
        /// The length the spaces give.
        expected: usize,
        /// The length returned.
        found: usize,
    },
    /// Checkpoints are taken between episodes only.
    #[error("cannot checkpoint in the middle of an episode ({steps} steps in)")]
    MidEpisode {
        /// Steps of the running episode.
        steps: u64,
    },
}

/// A finished episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episode {
    /// Its index in the run, from 0.
    pub index: u64,
    /// Steps it lasted.
    pub steps: u64,
    /// Sum of its rewards.
    pub total_reward: f64,
    /// How it ended.
    pub outcome: Outcome,
}

/// What one environment step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// The last update's report, if updates ran.
    pub update: Option<UpdateReport>,
    /// The episode that this step finished, if it did.
    pub episode: Option<Episode>,
}

/// Where and how often [`Trainer::run`] checkpoints.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Checkpointing {
    /// The directory holding `learner.safetensors` and `replay.safetensors`.
    pub dir: PathBuf,
    /// Save after every this many finished episodes.
    pub every_episodes: u64,
}

/// The seed of episode `index` of a run seeded with `seed`.
pub fn episode_seed(seed: u64, index: u64) -> u64 {
    let mut s = seed ^ 0xE915_0DE5_EED5_0000;
    s = s.wrapping_add(index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    splitmix64(&mut s)
}

/// The learner file inside a checkpoint directory.
pub fn learner_file(dir: &Path) -> PathBuf {
    dir.join("learner.safetensors")
}

/// The replay file inside a checkpoint directory.
pub fn replay_file(dir: &Path) -> PathBuf {
    dir.join("replay.safetensors")
}

/// Algorithm 1's loop over an environment.
pub struct Trainer<E: Env> {
    env: E,
    spaces: Spaces,
    params: LearnerParams,
    seed: u64,
    learner: Learner,
    policy: Policy,
    replay: ReplayBuffer,
    batch: Batch,
    rng: Rng,
    obs: Observation,
    action: Vec<f64>,
    env_steps: u64,
    episodes: u64,
    episode_steps: u64,
    episode_reward: f64,
}

fn finite<E: std::error::Error>(
    env_step: u64,
    what: &'static str,
    x: &[f64],
) -> Result<(), TrainError<E>> {
    if x.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(TrainError::NonFiniteTransition { env_step, what })
    }
}

fn check_obs<E: std::error::Error>(
    spaces: &Spaces,
    obs: &Observation,
    env_step: u64,
) -> Result<(), TrainError<E>> {
    let f = spaces.force_steps * spaces.force_channels;
    for (what, expected, found) in [
        ("motion", spaces.motion_dim, obs.motion.len()),
        ("forces", f, obs.forces.len()),
    ] {
        if expected != found {
            return Err(TrainError::Shape {
                what,
                expected,
                found,
            });
        }
    }
    finite(env_step, "motion", &obs.motion)?;
    finite(env_step, "forces", &obs.forces)
}

impl<E: Env> Trainer<E> {
    /// A new run on `env` with fresh networks, everything seeded from `seed`; resets the
    /// environment for episode 0.
    ///
    /// # Errors
    /// Invalid parameters, or the environment's reset failing.
    pub fn new(env: E, params: &LearnerParams, seed: u64) -> Result<Self, TrainError<E::Error>> {
        let spaces = env.spaces();
        let learner = Learner::new(params, spaces, seed)?;
        let rng = Rng::seed_from(seed ^ 0x7EA1_0000_0000_0001);
        let replay = ReplayBuffer::new(params.replay_capacity, spaces);
        Self::start(env, params, seed, learner, replay, rng, 0, 0)
    }

    /// The loop at the start of episode `episodes`, `env_steps` into the run: resets the
    /// environment with that episode's seed.
    #[allow(clippy::too_many_arguments)]
    fn start(
        mut env: E,
        params: &LearnerParams,
        seed: u64,
        learner: Learner,
        replay: ReplayBuffer,
        rng: Rng,
        env_steps: u64,
        episodes: u64,
    ) -> Result<Self, TrainError<E::Error>> {
        let spaces = env.spaces();
        let obs = env
            .reset(episode_seed(seed, episodes))
            .map_err(TrainError::Env)?;
        check_obs(&spaces, &obs, env_steps)?;
        let policy = Policy::from_learner(&learner);
        Ok(Self {
            batch: Batch::zeros(params.batch_size, &spaces),
            action: vec![0.0; spaces.action_dim],
            env,
            spaces,
            params: params.clone(),
            seed,
            learner,
            policy,
            replay,
            rng,
            obs,
            env_steps,
            episodes,
            episode_steps: 0,
            episode_reward: 0.0,
        })
    }

    /// The learner.
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// The environment.
    pub fn env(&self) -> &E {
        &self.env
    }

    /// The environment, mutably: for what watches it (a recorder told the episode's index).
    /// Resetting or stepping it behind the trainer's back breaks the run's bookkeeping.
    pub fn env_mut(&mut self) -> &mut E {
        &mut self.env
    }

    /// Environment steps taken.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Episodes finished.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// Whether the loop is between episodes (where it can checkpoint).
    pub fn between_episodes(&self) -> bool {
        self.episode_steps == 0
    }

    /// One environment step and the updates that follow it.
    ///
    /// # Errors
    /// The environment failing or returning non-finite values, or an update failing.
    pub fn step(&mut self) -> Result<StepReport, TrainError<E::Error>> {
        let warm = self.env_steps < self.params.warmup_steps;
        if warm {
            for a in &mut self.action {
                *a = match self.params.warmup_actions {
                    WarmupActions::Uniform => self.rng.uniform_in(-1.0, 1.0),
                    WarmupActions::Gaussian { std } => (std * self.rng.normal()).clamp(-1.0, 1.0),
                };
            }
        } else {
            self.policy.explore(
                &self.obs.motion,
                &self.obs.forces,
                &mut self.rng,
                &mut self.action,
            )?;
        }
        let (next, info) = self.env.step(&self.action).map_err(TrainError::Env)?;
        check_obs(&self.spaces, &next, self.env_steps)?;
        finite(self.env_steps, "reward", &[info.reward])?;
        self.replay.push(&Transition {
            motion: &self.obs.motion,
            forces: &self.obs.forces,
            action: &self.action,
            reward: info.reward,
            next_motion: &next.motion,
            next_forces: &next.forces,
            terminated: info.terminated,
        });
        self.env_steps += 1;
        self.episode_steps += 1;
        self.episode_reward += info.reward;

        let mut update = None;
        let ready = self.env_steps >= self.params.warmup_steps
            && self.replay.len() >= self.params.batch_size;
        if ready {
            for _ in 0..self.params.updates_per_step {
                self.replay.sample(self.learner.rng_mut(), &mut self.batch);
                update = Some(self.learner.update(&self.batch)?);
            }
            self.policy.sync(&self.learner);
        }

        let mut episode = None;
        if info.terminated || info.truncated {
            episode = Some(Episode {
                index: self.episodes,
                steps: self.episode_steps,
                total_reward: self.episode_reward,
                outcome: info.outcome,
            });
            self.episodes += 1;
            self.episode_steps = 0;
            self.episode_reward = 0.0;
            self.obs = self
                .env
                .reset(episode_seed(self.seed, self.episodes))
                .map_err(TrainError::Env)?;
            check_obs(&self.spaces, &self.obs, self.env_steps)?;
        } else {
            self.obs = next;
        }
        Ok(StepReport { update, episode })
    }

    /// Steps until `env_steps` have been taken in all (or the run's `max_env_steps` if `None`),
    /// checkpointing between episodes as `checkpointing` says; returns the finished episodes.
    ///
    /// # Errors
    /// As [`step`](Self::step) and [`save`](Self::save). On an error nothing more is saved: the
    /// last checkpoint written is the last good state.
    pub fn run(
        &mut self,
        env_steps: Option<u64>,
        checkpointing: Option<&Checkpointing>,
    ) -> Result<Vec<Episode>, TrainError<E::Error>> {
        let until = env_steps.unwrap_or(self.params.max_env_steps);
        let mut finished = Vec::new();
        while self.env_steps < until {
            if let Some(episode) = self.step()?.episode {
                finished.push(episode);
                if let Some(c) = checkpointing
                    && c.every_episodes > 0
                    && self.episodes.is_multiple_of(c.every_episodes)
                {
                    self.save(&c.dir)?;
                }
            }
        }
        Ok(finished)
    }

    /// Steps until `episodes` more episodes have finished; returns them.
    ///
    /// # Errors
    /// As [`step`](Self::step).
    pub fn run_episodes(&mut self, episodes: u64) -> Result<Vec<Episode>, TrainError<E::Error>> {
        let mut finished = Vec::new();
        while (finished.len() as u64) < episodes {
            finished.extend(self.step()?.episode);
        }
        Ok(finished)
    }

    /// Saves the run to `dir` (created if missing): `replay.safetensors`, then
    /// `learner.safetensors` carrying this loop's counters and generator.
    ///
    /// # Errors
    /// [`TrainError::MidEpisode`] unless between episodes; IO errors; non-finite weights.
    pub fn save(&self, dir: &Path) -> Result<(), TrainError<E::Error>> {
        if !self.between_episodes() {
            return Err(TrainError::MidEpisode {
                steps: self.episode_steps,
            });
        }
        std::fs::create_dir_all(dir).map_err(|source| CheckpointError::Io {
            path: dir.to_owned(),
            source,
        })?;
        self.replay.save(&replay_file(dir))?;
        let rng = self.rng.state().map(|w| format!("{w:016x}")).join(",");
        let extra: BTreeMap<String, String> = [
            ("trainer.seed", self.seed.to_string()),
            ("trainer.env_steps", self.env_steps.to_string()),
            ("trainer.episodes", self.episodes.to_string()),
            ("trainer.rng", rng),
            ("trainer.replay_len", self.replay.len().to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        self.learner.save(&learner_file(dir), &extra)?;
        Ok(())
    }

    /// Resumes the run saved in `dir` on `env` with the same `params`; the environment is reset
    /// for the next episode, with the seed the uninterrupted run would have used.
    ///
    /// # Errors
    /// IO and format errors, a checkpoint that does not match `params` or the environment, or
    /// the reset failing.
    pub fn resume(
        env: E,
        params: &LearnerParams,
        dir: &Path,
    ) -> Result<Self, TrainError<E::Error>> {
        let spaces = env.spaces();
        let path = learner_file(dir);
        let (learner, meta) = Learner::load(&path, params, spaces)?;
        let format = |reason: String| CheckpointError::Format {
            path: path.clone(),
            reason,
        };
        let get = |key: &str| -> Result<u64, CheckpointError> {
            meta.get(key)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| format(format!("metadata `{key}` is missing or malformed")))
        };
        let (seed, env_steps, episodes) = (
            get("trainer.seed")?,
            get("trainer.env_steps")?,
            get("trainer.episodes")?,
        );
        let replay_len = get("trainer.replay_len")? as usize;
        let rng = meta
            .get("trainer.rng")
            .and_then(|s| {
                let words: Vec<u64> = s
                    .split(',')
                    .map(|w| u64::from_str_radix(w, 16).ok())
                    .collect::<Option<_>>()?;
                Rng::from_state(words.try_into().ok()?)
            })
            .ok_or_else(|| format("metadata `trainer.rng` is missing or malformed".into()))?;
        let replay = ReplayBuffer::load(&replay_file(dir), params.replay_capacity, spaces)?;
        if replay.len() != replay_len {
            return Err(format(format!(
                "the replay file holds {} transitions, the learner file expects {replay_len}",
                replay.len()
            ))
            .into());
        }
        Self::start(env, params, seed, learner, replay, rng, env_steps, episodes)
    }
}

/// How a policy did over some episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// Episodes run.
    pub episodes: usize,
    /// Mean of the episodes' total rewards.
    pub mean_reward: f64,
    /// Fraction of episodes that ended in [`Outcome::Success`].
    pub success_rate: f64,
    /// Mean episode length, steps.
    pub mean_steps: f64,
}

/// Runs `episodes` episodes of the deterministic policy on `env`, episode `k` reset with
/// [`episode_seed`]`(seed, k)`. The environment must end its episodes (truncate) by itself.
///
/// # Errors
/// The environment failing, or an observation of the wrong length.
pub fn evaluate<E: Env>(
    env: &mut E,
    policy: &mut Policy,
    episodes: usize,
    seed: u64,
) -> Result<Evaluation, TrainError<E::Error>> {
    let spaces = env.spaces();
    let mut action = vec![0.0; spaces.action_dim];
    let (mut total, mut successes, mut steps) = (0.0, 0usize, 0u64);
    for k in 0..episodes {
        let mut obs = env
            .reset(episode_seed(seed, k as u64))
            .map_err(TrainError::Env)?;
        loop {
            check_obs(&spaces, &obs, steps)?;
            policy.act(&obs.motion, &obs.forces, &mut action)?;
            let (next, info) = env.step(&action).map_err(TrainError::Env)?;
            total += info.reward;
            steps += 1;
            obs = next;
            if info.terminated || info.truncated {
                successes += usize::from(info.outcome == Outcome::Success);
                break;
            }
        }
    }
    let n = episodes.max(1) as f64;
    Ok(Evaluation {
        episodes,
        mean_reward: total / n,
        success_rate: successes as f64 / n,
        mean_steps: steps as f64 / n,
    })
}
