//! The actor as a process: its own environment and policy inference, transitions published to
//! the learner over Zenoh, weights refreshed between episodes. The only module of this crate
//! that speaks Zenoh (through `lac-transport`).
//!
//! # An actor's life
//! It opens a Zenoh client (which retries until the learner's router answers, and reconnects
//! by itself when the learner restarts), holds a liveliness token on
//! [`keys::alive`], asks the learner's queryable for the latest weights, then runs episodes:
//!
//! - between episodes it takes the newest weights that arrived (those it missed are gone, never
//!   queued: see [`Newest`]; checked: newer version, same architecture, every value finite; a
//!   rejected message is logged and the old policy kept), and waits while the learner is gone
//!   or has asked actors to pause;
//! - each step acts with the policy's exploratory action, or with the warm-up's random actions
//!   while no weights have arrived yet;
//! - transitions are published in batches of at most `batch_len`, never spanning two episodes,
//!   each a whole message: an actor killed mid-episode loses its unsent part, and the learner
//!   never sees half a batch;
//! - once a second it publishes a heartbeat; after each episode, the episode's telemetry;
//!   during every [`FORCES_EVERY_EPISODES`]-th episode, each step's low-level force samples
//!   (every [`FORCES_DECIMATION`]-th), the environment tracing only then;
//! - with an [`EpisodeRecorder`], the episodes it wants are handed to it step by step.
//!
//! Episode seeds come from the run seed and the actor id alone, so actor `i` of a run replays
//! the same episodes whenever it is restarted.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use controller::task::{Env, Observation, Outcome, Spaces, StepInfo};
use lac_transport::zenoh::Wait as _;
use lac_transport::{Inbox, Newest, Presence, PresenceEvent, TransportConfig, TransportError};
use lac_wire::keys;
use lac_wire::msg::{
    self, Control, EpisodeTelemetry, ForceSample, ForceTelemetry, Heartbeat, Telemetry,
    TransitionBatch,
};
use learner::service::wire_spaces;
use learner::{Learner, LearnerParams, Policy, Rng, WarmupActions, episode_seed};

use crate::env::{LowLevelSample, PegInHoleEnv};

/// Episodes whose force samples are published: episode indices divisible by this (0, 10, ...).
pub const FORCES_EVERY_EPISODES: u64 = 10;

/// Low-level periods between the published force samples (5: 100 Hz at 500 Hz).
pub const FORCES_DECIMATION: usize = 5;

/// Why an actor stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// Zenoh could not be opened or a key declared.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The environment failed.
    #[error("environment: {0}")]
    Env(#[from] crate::error::EnvError),
    /// The policy could not be built or run.
    #[error(transparent)]
    Learner(#[from] learner::LearnerError),
    /// A message could not be encoded.
    #[error("encoding a message: {0}")]
    Encode(#[from] msg::EncodeError),
    /// The episode recorder failed.
    #[error("recording episode {episode}: {source}")]
    Record {
        /// The episode's index.
        episode: u64,
        /// The recorder's error.
        #[source]
        source: RecorderError,
    },
    /// A publication failed.
    #[error("publishing on `{key}`: {message}")]
    Publish {
        /// The key.
        key: String,
        /// Zenoh's message.
        message: String,
    },
}

/// The error an [`EpisodeRecorder`] reports.
pub type RecorderError = Box<dyn std::error::Error + Send + Sync>;

/// Where an actor hands the episodes it records (`lac actor --record` writes them to MCAP; this
/// crate knows nothing of the format). An error from any call stops the actor.
pub trait EpisodeRecorder: Send {
    /// Whether to record episode `index`; asked before its reset.
    fn wants(&self, index: u64) -> bool;
    /// Episode `index` was reset with `seed` and is acted on by the policy after `version`
    /// updates (`None`: the warm-up's random actions); `samples` are what the reset traced and
    /// `observation` the first observation.
    ///
    /// # Errors
    /// The recording cannot be started.
    fn begin(
        &mut self,
        index: u64,
        seed: u64,
        version: Option<u64>,
        samples: &[LowLevelSample],
        observation: &Observation,
    ) -> Result<(), RecorderError>;
    /// One step of the episode: the samples it traced, the action taken, what the step
    /// returned and the observation after it.
    ///
    /// # Errors
    /// The step cannot be recorded.
    fn step(
        &mut self,
        samples: &[LowLevelSample],
        action: &[f64],
        info: &StepInfo,
        next: &Observation,
    ) -> Result<(), RecorderError>;
    /// The episode ended (`finished`), or a stop cut it short (not `finished`: no recording).
    ///
    /// # Errors
    /// The recording cannot be finished.
    fn end(&mut self, finished: bool) -> Result<(), RecorderError>;
}

/// Everything an actor needs.
#[derive(Debug, Clone)]
pub struct ActorConfig {
    /// The run's name: keys live under `lac/<run>/`.
    pub run: String,
    /// This actor's id.
    pub id: u32,
    /// The run's seed; the actor's episodes derive from it and the id.
    pub seed: u64,
    /// How to reach the learner: by default a client of `tcp/127.0.0.1:7447`.
    pub transport: TransportConfig,
    /// The learner's parameters: the policy's architecture and the warm-up's actions.
    pub params: LearnerParams,
    /// Most transitions per published batch.
    pub batch_len: usize,
    /// Stop after this many episodes (`None`: until told to stop).
    pub max_episodes: Option<u64>,
}

/// What an actor did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ActorSummary {
    /// Episodes finished.
    pub episodes: u64,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Batches published.
    pub batches: u64,
    /// The newest policy version it ran.
    pub policy_version: u64,
    /// Weights messages it rejected.
    pub rejected_weights: u64,
}

/// The seed of actor `id` in a run seeded `seed`.
pub fn actor_seed(seed: u64, id: u32) -> u64 {
    let mut s = seed ^ (u64::from(id).wrapping_mul(0xA24B_AED4_963E_E407));
    learner::rng::splitmix64(&mut s)
}

/// One actor process's state.
pub struct Actor {
    cfg: ActorConfig,
    env: PegInHoleEnv,
    spaces: Spaces,
    /// The running policy, and its version; `None` until the first weights.
    policy: Option<(Policy, u64)>,
    /// A policy of the expected architecture, to check received ones against.
    reference: Policy,
    rng: Rng,
    session: lac_transport::zenoh::Session,
    transitions: lac_transport::zenoh::pubsub::Publisher<'static>,
    episodes_pub: lac_transport::zenoh::pubsub::Publisher<'static>,
    forces_pub: lac_transport::zenoh::pubsub::Publisher<'static>,
    heartbeat_pub: lac_transport::zenoh::pubsub::Publisher<'static>,
    weights: Newest,
    control: Inbox,
    learner_presence: Presence,
    _alive: lac_transport::zenoh::liveliness::LivelinessToken,
    learner_alive: bool,
    paused: bool,
    stopped: bool,
    summary: ActorSummary,
    seq: u64,
    last_heartbeat: Instant,
    steps_at_heartbeat: u64,
    recorder: Option<Box<dyn EpisodeRecorder>>,
}

impl Actor {
    /// Opens Zenoh (waiting for the learner's router), declares the keys and builds the
    /// environment.
    ///
    /// # Errors
    /// Zenoh refusing the config; a bad parameter set.
    pub fn start(cfg: ActorConfig, env: PegInHoleEnv) -> Result<Self, ActorError> {
        let spaces = env.spaces();
        let seed = actor_seed(cfg.seed, cfg.id);
        let reference = Policy::from_learner(&Learner::new(&cfg.params, spaces, seed)?);
        let session = lac_transport::open(&cfg.transport)?;
        let run = cfg.run.clone();
        let id = cfg.id;
        Ok(Self {
            transitions: lac_transport::reliable_publisher(&session, &keys::transitions(&run, id))?,
            episodes_pub: lac_transport::telemetry_publisher(
                &session,
                &keys::telemetry_episode(&run, id),
            )?,
            forces_pub: lac_transport::telemetry_publisher(
                &session,
                &keys::telemetry_forces(&run, id),
            )?,
            heartbeat_pub: lac_transport::telemetry_publisher(
                &session,
                &keys::heartbeat(&run, id),
            )?,
            weights: Newest::new(&session, &keys::weights(&run))?,
            control: Inbox::new(&session, &keys::control(&run), 64)?,
            learner_presence: Presence::new(&session, &keys::learner_alive(&run))?,
            _alive: lac_transport::declare_alive(&session, &keys::alive(&run, id))?,
            session,
            env,
            spaces,
            policy: None,
            reference,
            rng: Rng::seed_from(seed),
            learner_alive: false,
            paused: false,
            stopped: false,
            summary: ActorSummary::default(),
            seq: 0,
            last_heartbeat: Instant::now(),
            steps_at_heartbeat: 0,
            recorder: None,
            cfg,
        })
    }

    /// Records the episodes `recorder` wants, the environment tracing them.
    #[must_use]
    pub fn with_recorder(mut self, recorder: Box<dyn EpisodeRecorder>) -> Self {
        self.recorder = Some(recorder);
        self
    }

    /// Runs episodes until `stop` is set, a [`Control::Stop`] arrives or `max_episodes` are
    /// done.
    ///
    /// # Errors
    /// The environment failing; Zenoh failing to publish.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<ActorSummary, ActorError> {
        let latest = lac_transport::fetch_latest(
            &self.session,
            &keys::weights(&self.cfg.run),
            Duration::from_secs(1),
        )?;
        if let Some(bytes) = latest {
            self.offer_weights(&bytes);
        }
        let seed = actor_seed(self.cfg.seed, self.cfg.id);
        while !self.should_stop(stop) {
            if !self.wait_until_ready(stop) {
                break;
            }
            self.refresh_weights();
            let index = self.summary.episodes;
            self.episode(episode_seed(seed, index), index, stop)?;
            self.summary.episodes += 1;
        }
        Ok(self.summary)
    }

    fn should_stop(&self, stop: &AtomicBool) -> bool {
        self.stopped
            || stop.load(Ordering::SeqCst)
            || self
                .cfg
                .max_episodes
                .is_some_and(|n| self.summary.episodes >= n)
    }

    /// Reads control messages and the learner's presence; waits (heartbeating) while the
    /// learner is gone or has paused actors. False when told to stop.
    fn wait_until_ready(&mut self, stop: &AtomicBool) -> bool {
        loop {
            self.poll_control();
            if self.should_stop(stop) {
                return false;
            }
            if self.learner_alive && !self.paused {
                return true;
            }
            self.heartbeat_if_due();
            if let Some(e) = self
                .learner_presence
                .recv_timeout(Duration::from_millis(50))
            {
                self.learner_alive = matches!(e, PresenceEvent::Joined(_));
            }
        }
    }

    fn poll_control(&mut self) {
        while let Some(e) = self.learner_presence.try_recv() {
            self.learner_alive = matches!(e, PresenceEvent::Joined(_));
        }
        while let Some(m) = self.control.try_recv() {
            match msg::decode_control(&m.payload) {
                Ok(Control::Stop { reason }) => {
                    tracing::info!("actor {}: stop: {reason}", self.cfg.id);
                    self.stopped = true;
                }
                Ok(Control::PauseActors { paused }) => self.paused = paused,
                Err(e) => tracing::warn!("actor {}: bad control message: {e}", self.cfg.id),
            }
        }
    }

    fn refresh_weights(&mut self) {
        if let Some(m) = self.weights.try_recv() {
            self.offer_weights(&m.payload);
        }
    }

    /// Checks a weights message and runs it from the next episode on, or logs why not.
    fn offer_weights(&mut self, bytes: &[u8]) {
        match self.check_weights(bytes) {
            Ok(Some((policy, version))) => {
                self.summary.policy_version = version;
                self.policy = Some((policy, version));
            }
            Ok(None) => {}
            Err(reason) => {
                self.summary.rejected_weights += 1;
                tracing::warn!("actor {}: rejected weights: {reason}", self.cfg.id);
            }
        }
    }

    fn check_weights(&self, bytes: &[u8]) -> Result<Option<(Policy, u64)>, String> {
        let w = msg::decode_weights(bytes).map_err(|e| e.to_string())?;
        if let Some((_, current)) = &self.policy
            && w.policy_version <= *current
        {
            return Ok(None);
        }
        if w.spaces != wire_spaces(&self.spaces) {
            return Err(format!("shapes {} differ from this actor's", w.spaces));
        }
        let policy = Policy::from_safetensors(w.safetensors).map_err(|e| e.to_string())?;
        if !policy.same_architecture(&self.reference) {
            return Err("the networks differ from this actor's config".into());
        }
        Ok(Some((policy, w.policy_version)))
    }

    fn heartbeat_if_due(&mut self) {
        let dt = self.last_heartbeat.elapsed();
        if dt < Duration::from_secs(1) {
            return;
        }
        let steps = self.summary.env_steps - self.steps_at_heartbeat;
        let h = Telemetry::Heartbeat(Heartbeat {
            actor: self.cfg.id,
            policy_version: self.summary.policy_version,
            env_steps: self.summary.env_steps,
            episodes: self.summary.episodes,
            steps_per_s: steps as f64 / dt.as_secs_f64(),
            paused: self.paused,
            wall_time_s: msg::unix_time_s(),
        });
        if let Ok(bytes) = msg::encode_json(&h)
            && let Err(e) = self.heartbeat_pub.put(bytes).wait()
        {
            tracing::warn!("actor {}: heartbeat: {e}", self.cfg.id);
        }
        self.last_heartbeat = Instant::now();
        self.steps_at_heartbeat = self.summary.env_steps;
    }

    fn publish(&self, batch: &TransitionBatch) -> Result<(), ActorError> {
        let bytes = msg::encode_transitions(batch);
        self.transitions
            .put(bytes)
            .wait()
            .map_err(|e| ActorError::Publish {
                key: self.transitions.key_expr().to_string(),
                message: e.to_string(),
            })
    }

    /// Publishes the traced low-level samples of step `step`, decimated; telemetry, so a
    /// failed put is only logged.
    fn publish_forces(&self, episode: u64, step: u32) {
        let impedance = |s: &crate::env::LowLevelSample| {
            s.impedance
                .map_or(([0.0; 3], [0.0; 3]), |(b, k)| (b.into(), k.into()))
        };
        let samples = self
            .env
            .trace()
            .iter()
            .step_by(FORCES_DECIMATION)
            .map(|s| {
                let (damping, stiffness) = impedance(s);
                ForceSample {
                    t_s: s.t_s,
                    f_env_n: s.f_env.force.into(),
                    wrist_force_n: [s.wrist[0].force.into(), s.wrist[1].force.into()],
                    depth_m: s.depth,
                    stiffness_n_per_m: stiffness,
                    damping_ns_per_m: damping,
                }
            })
            .collect();
        let t = Telemetry::Forces(ForceTelemetry {
            actor: self.cfg.id,
            episode,
            step,
            dt_s: self.env.params().control.dt,
            decimation: FORCES_DECIMATION as u32,
            samples,
        });
        if let Ok(bytes) = msg::encode_json(&t)
            && let Err(e) = self.forces_pub.put(bytes).wait()
        {
            tracing::warn!("actor {}: force telemetry: {e}", self.cfg.id);
        }
    }

    fn episode(&mut self, seed: u64, index: u64, stop: &AtomicBool) -> Result<(), ActorError> {
        let s = self.spaces;
        let version = self.policy.as_ref().map_or(0, |(_, v)| *v);
        let mut batch = TransitionBatch::empty(self.cfg.id, index, version, wire_spaces(&s));
        let traced = index.is_multiple_of(FORCES_EVERY_EPISODES);
        let recorded = self.recorder.as_ref().is_some_and(|r| r.wants(index));
        self.env.set_tracing(traced || recorded);
        let mut obs = self.env.reset(seed)?;
        let record = |source| ActorError::Record {
            episode: index,
            source,
        };
        if recorded && let Some(r) = &mut self.recorder {
            let version = self.policy.as_ref().map(|(_, v)| *v);
            r.begin(index, seed, version, self.env.trace(), &obs)
                .map_err(record)?;
        }
        let mut action = vec![0.0; s.action_dim];
        let (mut ret, mut steps, mut max_force) = (0.0, 0u32, 0.0f64);
        loop {
            match self.policy.as_mut() {
                Some((policy, _)) => {
                    policy.explore(&obs.motion, &obs.forces, &mut self.rng, &mut action)?
                }
                None => {
                    for a in &mut action {
                        *a = match self.cfg.params.warmup_actions {
                            WarmupActions::Uniform => self.rng.uniform_in(-1.0, 1.0),
                            WarmupActions::Gaussian { std } => {
                                (std * self.rng.normal()).clamp(-1.0, 1.0)
                            }
                        };
                    }
                }
            }
            let (next, info) = self.env.step(&action)?;
            batch.push_step(
                (&obs.motion, &obs.forces),
                &action,
                info.reward,
                (&next.motion, &next.forces),
                info.terminated,
            );
            if traced {
                self.publish_forces(index, steps);
            }
            if recorded && let Some(r) = &mut self.recorder {
                r.step(self.env.trace(), &action, &info, &next)
                    .map_err(record)?;
            }
            ret += info.reward;
            steps += 1;
            max_force = max_force.max(info.max_force);
            self.summary.env_steps += 1;
            let end = info.terminated || info.truncated;
            if end || batch.len as usize >= self.cfg.batch_len {
                batch.episode_end = end;
                batch.seq = self.seq;
                if batch.validate(Some(wire_spaces(&s))).is_ok() {
                    self.publish(&batch)?;
                    self.seq += 1;
                    self.summary.batches += 1;
                } else {
                    tracing::warn!(
                        "actor {}: a non-finite transition was not sent",
                        self.cfg.id
                    );
                }
                batch.clear();
            }
            self.heartbeat_if_due();
            if end {
                let t = Telemetry::Episode(EpisodeTelemetry {
                    actor: self.cfg.id,
                    episode: index,
                    env_steps: self.summary.env_steps,
                    episode_return: ret,
                    steps,
                    outcome: wire_outcome(info.outcome),
                    success: info.outcome == Outcome::Success,
                    max_force_n: max_force,
                    policy_version: version,
                    wall_time_s: msg::unix_time_s(),
                });
                if let Ok(bytes) = msg::encode_json(&t)
                    && let Err(e) = self.episodes_pub.put(bytes).wait()
                {
                    tracing::warn!("actor {}: episode telemetry: {e}", self.cfg.id);
                }
                if recorded && let Some(r) = &mut self.recorder {
                    r.end(true).map_err(record)?;
                }
                return Ok(());
            }
            if stop.load(Ordering::SeqCst) {
                if recorded && let Some(r) = &mut self.recorder {
                    r.end(false).map_err(record)?;
                }
                return Ok(());
            }
            obs = next;
        }
    }
}

fn wire_outcome(o: Outcome) -> msg::Outcome {
    match o {
        Outcome::Success => msg::Outcome::Success,
        Outcome::ForceLimit => msg::Outcome::ForceLimit,
        Outcome::ChainViolated => msg::Outcome::ChainViolated,
        Outcome::Unreachable => msg::Outcome::Unreachable,
        Outcome::TimeLimit | Outcome::Running => msg::Outcome::TimeLimit,
    }
}
