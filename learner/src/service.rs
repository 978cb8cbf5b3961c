//! The learner as a service: it ingests actors' transitions over Zenoh, trains at a controlled
//! replay ratio, broadcasts weights, checkpoints and publishes its statistics. The only module
//! of this crate that speaks Zenoh (through `lac-transport`); the rest knows nothing of it.
//!
//! # The loop
//! One thread. Each turn drains the transitions inbox (decoding and validating every message:
//! a malformed, truncated, oversized or wrong-version message is counted by its
//! [`DecodeError::kind`](lac_wire::msg::DecodeError::kind) and dropped, never stored in part),
//! then runs one update if the rate limiter allows it, else waits for the next message.
//!
//! # The rate limiter
//! As Reverb's `SampleToInsertRatio`: once `warmup_steps` transitions are in the replay, the
//! learner runs `updates_per_step` updates per inserted transition, and no more, so learning
//! does not depend on how many actors run. When actors insert faster than that, the learner
//! tells them to pause ([`Control::PauseActors`]) once the inserts are `max_insert_lead`
//! transitions ahead of the updates, and to resume when they are half that.
//!
//! # Weights and versions
//! The policy version is the learner's update count: it only grows, across restarts too (a
//! restarted learner resumes from its checkpoint). The learner publishes the actor's weights
//! every `weights_every` updates (signed when the service has a key), reliably and with
//! congestion control Block, and a queryable answers late joiners with the latest. While it
//! runs it holds a liveliness token on [`keys::learner_alive`]; actors wait between episodes
//! while that token is gone.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use controller::task::Spaces;
use lac_transport::{Inbox, Latest, TransportConfig, TransportError};
use lac_wire::keys;
use lac_wire::msg::{
    self, ActorLag, Control, EvalTelemetry, LearnerTelemetry, Telemetry, TransitionBatch,
    WireSpaces,
};
use lac_wire::signing::SigningKey;

use crate::config::{Algorithm, LearnerParams};
use crate::error::{CheckpointError, LearnerError};
use crate::learner::{Learner, UpdateReport};
use crate::policy::Policy;
use crate::replay::{Batch, ReplayBuffer, Transition};
use crate::train::{Evaluation, learner_file, replay_file};

/// Why the service stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// Zenoh could not be opened or a key could not be declared.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// An update failed (a non-finite loss, gradient or weight).
    #[error(transparent)]
    Learner(#[from] LearnerError),
    /// A checkpoint could not be written or read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The run directory could not be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// A message could not be encoded (a non-finite statistic).
    #[error("encoding a message: {0}")]
    Encode(#[from] msg::EncodeError),
}

/// Everything the service needs to run.
#[derive(Debug, Clone)]
pub struct ServiceConfig {
    /// The run's name (`run.name`): the keys live under `lac/<run>/`.
    pub run: String,
    /// How to open Zenoh: by default the router on loopback.
    pub transport: TransportConfig,
    /// The run directory: `learner.safetensors`, `replay.safetensors`, `curve.csv`.
    pub dir: PathBuf,
    /// The learner's hyperparameters.
    pub params: LearnerParams,
    /// The environment's shapes; transitions of other shapes are dropped.
    pub spaces: Spaces,
    /// The run's seed.
    pub seed: u64,
    /// Stop after this many inserted transitions.
    pub max_env_steps: u64,
    /// Inserted transitions the learner may be ahead of its updates before actors pause.
    pub max_insert_lead: u64,
    /// Updates between weight broadcasts.
    pub weights_every: u64,
    /// Seconds between checkpoints.
    pub checkpoint_every: Duration,
    /// Seconds between statistics messages.
    pub stats_every: Duration,
    /// Inserted transitions between evaluations (0: never).
    pub eval_every: u64,
    /// The key every weights message is signed with (`lac keygen`), or `None` to publish
    /// unsigned weights (which the robot bridge refuses).
    pub signing_key: Option<SigningKey>,
}

/// A deterministic evaluation of a policy, run by the caller (the learner crate knows no
/// environment): returns how it did.
pub type Evaluate<'a> = dyn FnMut(&mut Policy) -> Result<Evaluation, String> + 'a;

/// What a finished run did.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Updates done in all (across restarts).
    pub updates: u64,
    /// Transitions inserted in all (across restarts).
    pub inserted: u64,
    /// The last weights version broadcast.
    pub weights_version: u64,
    /// Dropped messages by kind.
    pub dropped: BTreeMap<String, u64>,
    /// Sequence gaps seen (transitions batches that never arrived).
    pub gaps: u64,
}

/// What the learner knows of one actor.
#[derive(Debug, Clone)]
struct ActorState {
    next_seq: u64,
    policy_version: u64,
    last_seen: Instant,
}

/// The learner service: the learner, its replay and its Zenoh declarations.
pub struct Service {
    cfg: ServiceConfig,
    learner: Learner,
    replay: ReplayBuffer,
    batch: Batch,
    policy: Policy,
    session: lac_transport::zenoh::Session,
    inbox: Inbox,
    latest: Latest,
    weights_pub: lac_transport::zenoh::pubsub::Publisher<'static>,
    control_pub: lac_transport::zenoh::pubsub::Publisher<'static>,
    stats_pub: lac_transport::zenoh::pubsub::Publisher<'static>,
    eval_pub: lac_transport::zenoh::pubsub::Publisher<'static>,
    heartbeats: Inbox,
    _alive: lac_transport::zenoh::liveliness::LivelinessToken,
    inserted: u64,
    weights_version: Option<u64>,
    paused: bool,
    actors: BTreeMap<u32, ActorState>,
    dropped: BTreeMap<String, u64>,
    gaps: u64,
    last_report: Option<UpdateReport>,
    next_eval: u64,
    started: Instant,
    scratch: Scratch,
}

/// f64 rows of one transition, converted from a batch's f32.
#[derive(Debug, Default)]
struct Scratch {
    motion: Vec<f64>,
    forces: Vec<f64>,
    action: Vec<f64>,
    next_motion: Vec<f64>,
    next_forces: Vec<f64>,
}

fn fill(dst: &mut Vec<f64>, src: &[f32]) {
    dst.clear();
    dst.extend(src.iter().map(|&v| f64::from(v)));
}

/// The wire form of `spaces`.
pub fn wire_spaces(spaces: &Spaces) -> WireSpaces {
    WireSpaces {
        motion_dim: spaces.motion_dim as u32,
        force_steps: spaces.force_steps as u32,
        force_channels: spaces.force_channels as u32,
        action_dim: spaces.action_dim as u32,
    }
}

/// The weights message of `policy` at `version` after `updates` updates, signed with `key` if
/// one is given.
///
/// # Errors
/// A non-finite weight.
pub fn weights_message(
    policy: &Policy,
    version: u64,
    updates: u64,
    key: Option<&SigningKey>,
) -> Result<Vec<u8>, CheckpointError> {
    let algorithm = match policy.algorithm() {
        Algorithm::Sac => "sac",
        Algorithm::Td3 => "td3",
    };
    let mut weights = msg::Weights::new(
        version,
        updates,
        algorithm,
        wire_spaces(&policy.spaces()),
        policy.to_safetensors()?,
    );
    if let Some(key) = key {
        lac_wire::signing::sign(&mut weights, key);
    }
    Ok(msg::encode_weights(&weights))
}

const META_INSERTED: &str = "service.inserted";
const META_WEIGHTS: &str = "service.weights_version";

impl Service {
    /// Opens Zenoh, declares the keys, and resumes from the checkpoint in `cfg.dir` when there
    /// is one (else fresh networks seeded from `cfg.seed`).
    ///
    /// # Errors
    /// Zenoh failing to open (a taken port, a refused config), a checkpoint that does not
    /// match the parameters.
    pub fn start(cfg: ServiceConfig) -> Result<Self, ServiceError> {
        let (learner, replay, inserted, weights_version) = if learner_file(&cfg.dir).exists() {
            let (learner, meta) = Learner::load(&learner_file(&cfg.dir), &cfg.params, cfg.spaces)?;
            let replay = ReplayBuffer::load(
                &replay_file(&cfg.dir),
                cfg.params.replay_capacity,
                cfg.spaces,
            )?;
            let get = |k: &str| meta.get(k).and_then(|v| v.parse::<u64>().ok());
            let inserted = get(META_INSERTED).unwrap_or(replay.len() as u64);
            (learner, replay, inserted, get(META_WEIGHTS))
        } else {
            (
                Learner::new(&cfg.params, cfg.spaces, cfg.seed)?,
                ReplayBuffer::new(cfg.params.replay_capacity, cfg.spaces),
                0,
                None,
            )
        };
        let session = lac_transport::open(&cfg.transport)?;
        let run = cfg.run.clone();
        let inbox = Inbox::new(&session, &keys::transitions_all(&run), 4096)?;
        let heartbeats = Inbox::new(&session, &keys::heartbeats_all(&run), 1024)?;
        let latest = Latest::new(&session, &keys::weights(&run))?;
        let weights_pub = lac_transport::reliable_publisher(&session, &keys::weights(&run))?;
        let control_pub = lac_transport::reliable_publisher(&session, &keys::control(&run))?;
        let stats_pub =
            lac_transport::telemetry_publisher(&session, &keys::telemetry_learner(&run))?;
        let eval_pub = lac_transport::telemetry_publisher(&session, &keys::telemetry_eval(&run))?;
        let alive = lac_transport::declare_alive(&session, &keys::learner_alive(&run))?;
        let policy = Policy::from_learner(&learner);
        let eval_every = cfg.eval_every;
        let next_eval = inserted
            .checked_div(eval_every)
            .map_or(u64::MAX, |n| (n + 1) * eval_every);
        let mut service = Self {
            batch: Batch::zeros(cfg.params.batch_size, &cfg.spaces),
            learner,
            replay,
            policy,
            session,
            inbox,
            latest,
            weights_pub,
            control_pub,
            stats_pub,
            eval_pub,
            heartbeats,
            _alive: alive,
            inserted,
            weights_version,
            paused: false,
            actors: BTreeMap::new(),
            dropped: BTreeMap::new(),
            gaps: 0,
            last_report: None,
            next_eval,
            started: Instant::now(),
            scratch: Scratch::default(),
            cfg,
        };
        // A resumed learner answers late joiners with its weights at once.
        if service.weights_version.is_some() {
            service.broadcast()?;
        }
        Ok(service)
    }

    /// Transitions inserted so far (across restarts).
    pub fn inserted(&self) -> u64 {
        self.inserted
    }

    /// The learner.
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// The Zenoh session (for callers that publish beside the service).
    pub fn session(&self) -> &lac_transport::zenoh::Session {
        &self.session
    }

    /// Runs until `stop` is set or `max_env_steps` transitions are in, then checkpoints and
    /// tells actors to stop. `evaluate` runs every `eval_every` inserted transitions.
    ///
    /// # Errors
    /// An update or a checkpoint failing; Zenoh failing to publish.
    pub fn run(
        &mut self,
        stop: &AtomicBool,
        mut evaluate: Option<&mut Evaluate<'_>>,
    ) -> Result<Summary, ServiceError> {
        std::fs::create_dir_all(&self.cfg.dir).map_err(|source| ServiceError::Io {
            path: self.cfg.dir.clone(),
            source,
        })?;
        let mut last_checkpoint = Instant::now();
        let mut last_stats = Instant::now();
        let mut rate = (Instant::now(), self.learner.updates());
        let mut updates_per_s = 0.0;
        while !stop.load(Ordering::SeqCst) && self.inserted < self.cfg.max_env_steps {
            self.drain()?;
            self.control_actors()?;
            if self.may_update() {
                self.replay.sample(self.learner.rng_mut(), &mut self.batch);
                self.last_report = Some(self.learner.update(&self.batch)?);
                let updates = self.learner.updates();
                if self.weights_version.is_none()
                    || updates.is_multiple_of(self.cfg.weights_every.max(1))
                {
                    self.broadcast()?;
                }
            } else if let Some(m) = self.inbox.recv_timeout(Duration::from_millis(20)) {
                self.ingest(&m.payload);
            }
            if self.inserted >= self.next_eval {
                self.next_eval += self.cfg.eval_every;
                if let Some(eval) = evaluate.as_deref_mut() {
                    self.evaluate(eval)?;
                }
            }
            if last_stats.elapsed() >= self.cfg.stats_every {
                let dt = rate.0.elapsed().as_secs_f64();
                updates_per_s = (self.learner.updates() - rate.1) as f64 / dt.max(1e-9);
                rate = (Instant::now(), self.learner.updates());
                self.publish_stats(updates_per_s)?;
                last_stats = Instant::now();
            }
            if last_checkpoint.elapsed() >= self.cfg.checkpoint_every {
                self.checkpoint()?;
                last_checkpoint = Instant::now();
            }
        }
        self.drain()?;
        // At the budget, the updates the inserted transitions are owed are run first, so a run
        // does as many updates as the single-process trainer on the same sample budget.
        if !stop.load(Ordering::SeqCst) {
            while self.may_update() {
                self.replay.sample(self.learner.rng_mut(), &mut self.batch);
                self.last_report = Some(self.learner.update(&self.batch)?);
            }
            self.broadcast()?;
        }
        self.checkpoint()?;
        self.publish_stats(updates_per_s)?;
        if self.inserted >= self.cfg.max_env_steps {
            let stop = Control::Stop {
                reason: format!("the run reached {} transitions", self.cfg.max_env_steps),
            };
            self.put(&self.control_pub, msg::encode_json(&stop)?)?;
        }
        Ok(self.summary())
    }

    /// What the run has done so far.
    pub fn summary(&self) -> Summary {
        Summary {
            updates: self.learner.updates(),
            inserted: self.inserted,
            weights_version: self.weights_version.unwrap_or(0),
            dropped: self.dropped.clone(),
            gaps: self.gaps,
        }
    }

    /// Writes the checkpoint: the replay, then the learner with the service's counters.
    ///
    /// # Errors
    /// IO errors; non-finite weights.
    pub fn checkpoint(&self) -> Result<(), ServiceError> {
        self.replay.save(&replay_file(&self.cfg.dir))?;
        let mut extra = BTreeMap::new();
        extra.insert(META_INSERTED.to_owned(), self.inserted.to_string());
        if let Some(v) = self.weights_version {
            extra.insert(META_WEIGHTS.to_owned(), v.to_string());
        }
        self.learner.save(&learner_file(&self.cfg.dir), &extra)?;
        Ok(())
    }

    /// Whether the rate limiter lets the learner run one more update now.
    fn may_update(&self) -> bool {
        let p = &self.cfg.params;
        let warm = self.inserted.saturating_sub(p.warmup_steps);
        self.replay.len() >= p.batch_size
            && self.inserted >= p.warmup_steps
            && self.learner.updates() < warm * p.updates_per_step
    }

    /// Transitions inserted beyond what the updates have caught up with.
    fn lead(&self) -> u64 {
        let p = &self.cfg.params;
        let warm = self.inserted.saturating_sub(p.warmup_steps);
        warm.saturating_sub(self.learner.updates() / p.updates_per_step.max(1))
    }

    fn control_actors(&mut self) -> Result<(), ServiceError> {
        let lead = self.lead();
        let pause = if self.paused {
            lead > self.cfg.max_insert_lead / 2
        } else {
            lead > self.cfg.max_insert_lead
        };
        if pause != self.paused {
            self.paused = pause;
            let m = Control::PauseActors { paused: pause };
            self.put(&self.control_pub, msg::encode_json(&m)?)?;
        }
        Ok(())
    }

    fn drain(&mut self) -> Result<(), ServiceError> {
        while let Some(m) = self.inbox.try_recv() {
            self.ingest(&m.payload);
        }
        while let Some(m) = self.heartbeats.try_recv() {
            if let Ok(Telemetry::Heartbeat(h)) = msg::decode_telemetry(&m.payload) {
                let state = self.actors.entry(h.actor).or_insert(ActorState {
                    next_seq: 0,
                    policy_version: h.policy_version,
                    last_seen: Instant::now(),
                });
                state.policy_version = h.policy_version;
                state.last_seen = Instant::now();
            }
        }
        Ok(())
    }

    /// Decodes one transitions message and stores it whole, or counts why it was dropped.
    fn ingest(&mut self, payload: &[u8]) {
        let expected = wire_spaces(&self.cfg.spaces);
        let batch = match msg::decode_transitions(payload, Some(expected)) {
            Ok(b) => b,
            Err(e) => {
                *self.dropped.entry(e.kind().to_owned()).or_default() += 1;
                tracing::warn!("dropped a transitions message: {e}");
                return;
            }
        };
        self.store(&batch);
    }

    fn store(&mut self, b: &TransitionBatch) {
        let state = self.actors.entry(b.actor).or_insert(ActorState {
            next_seq: b.seq,
            policy_version: b.policy_version,
            last_seen: Instant::now(),
        });
        // A restarted actor starts again from 0; anything else behind is a duplicate.
        if b.seq > state.next_seq {
            self.gaps += b.seq - state.next_seq;
        }
        state.next_seq = b.seq + 1;
        state.policy_version = state.policy_version.max(b.policy_version);
        state.last_seen = Instant::now();
        let s = &self.cfg.spaces;
        let (m, f, a) = (s.motion_dim, s.force_steps * s.force_channels, s.action_dim);
        let sc = &mut self.scratch;
        for i in 0..b.len as usize {
            fill(&mut sc.motion, &b.motion[i * m..(i + 1) * m]);
            fill(&mut sc.forces, &b.forces[i * f..(i + 1) * f]);
            fill(&mut sc.action, &b.action[i * a..(i + 1) * a]);
            fill(&mut sc.next_motion, &b.next_motion[i * m..(i + 1) * m]);
            fill(&mut sc.next_forces, &b.next_forces[i * f..(i + 1) * f]);
            self.replay.push(&Transition {
                motion: &sc.motion,
                forces: &sc.forces,
                action: &sc.action,
                reward: f64::from(b.reward[i]),
                next_motion: &sc.next_motion,
                next_forces: &sc.next_forces,
                terminated: b.terminated[i],
            });
        }
        self.inserted += u64::from(b.len);
    }

    fn put(
        &self,
        publisher: &lac_transport::zenoh::pubsub::Publisher<'static>,
        bytes: Vec<u8>,
    ) -> Result<(), ServiceError> {
        use lac_transport::zenoh::Wait as _;
        publisher.put(bytes).wait().map_err(|e| {
            ServiceError::Transport(TransportError::Zenoh {
                operation: "put",
                key: publisher.key_expr().to_string(),
                message: e.to_string(),
            })
        })
    }

    /// Publishes the current actor weights and answers queries with them.
    fn broadcast(&mut self) -> Result<(), ServiceError> {
        self.policy.sync(&self.learner);
        let version = self.learner.updates();
        let bytes = weights_message(
            &self.policy,
            version,
            self.learner.updates(),
            self.cfg.signing_key.as_ref(),
        )?;
        self.latest.set(bytes.clone());
        self.put(&self.weights_pub, bytes)?;
        self.weights_version = Some(version);
        Ok(())
    }

    fn evaluate(&mut self, eval: &mut Evaluate<'_>) -> Result<(), ServiceError> {
        self.policy.sync(&self.learner);
        let result = match eval(&mut self.policy) {
            Ok(r) => r,
            Err(e) => {
                tracing::error!("evaluation failed: {e}");
                return Ok(());
            }
        };
        let path = self.cfg.dir.join("curve.csv");
        let new = !path.exists();
        let io = |source| ServiceError::Io {
            path: path.clone(),
            source,
        };
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io)?;
        if new {
            writeln!(
                file,
                "env_steps,updates,wall_s,eval_success_rate,eval_mean_return,eval_mean_steps"
            )
            .map_err(io)?;
        }
        writeln!(
            file,
            "{},{},{:.1},{:.4},{:.4},{:.2}",
            self.inserted,
            self.learner.updates(),
            self.started.elapsed().as_secs_f64(),
            result.success_rate,
            result.mean_reward,
            result.mean_steps
        )
        .map_err(io)?;
        let t = Telemetry::Eval(EvalTelemetry {
            env_steps: self.inserted,
            updates: self.learner.updates(),
            episodes: result.episodes as u32,
            success_rate: result.success_rate,
            mean_return: result.mean_reward,
            mean_steps: result.mean_steps,
            policy_version: self.weights_version.unwrap_or(0),
            wall_time_s: msg::unix_time_s(),
        });
        self.put(&self.eval_pub, msg::encode_json(&t)?)
    }

    fn publish_stats(&self, updates_per_s: f64) -> Result<(), ServiceError> {
        let p = &self.cfg.params;
        let version = self.weights_version.unwrap_or(0);
        let warm = self.inserted.saturating_sub(p.warmup_steps);
        let sampled = self.learner.updates() * p.batch_size as u64;
        let r = self.last_report;
        let sac = p.algorithm == Algorithm::Sac;
        let t = Telemetry::Learner(LearnerTelemetry {
            updates: self.learner.updates(),
            updates_per_s,
            env_steps: self.inserted,
            replay_len: self.replay.len() as u64,
            samples_per_insert: if warm == 0 {
                0.0
            } else {
                sampled as f64 / warm as f64
            },
            target_samples_per_insert: (p.batch_size as u64 * p.updates_per_step) as f64,
            critic_loss: r.map(|r| r.critic_loss),
            actor_loss: r.and_then(|r| r.actor_loss),
            alpha: sac.then(|| self.learner.alpha()),
            entropy: r.filter(|_| sac).map(|r| r.entropy),
            q_mean: r.map(|r| r.q_mean),
            weights_version: version,
            actors: self
                .actors
                .iter()
                .map(|(&actor, s)| ActorLag {
                    actor,
                    policy_version: s.policy_version,
                    lag: version as i64 - s.policy_version as i64,
                    last_seen_s: s.last_seen.elapsed().as_secs_f64(),
                })
                .collect(),
            dropped: self.dropped.clone(),
            wall_time_s: msg::unix_time_s(),
        });
        self.put(&self.stats_pub, msg::encode_json(&t)?)
    }
}

/// The directory of a run: `<root>/<run>/seed-<seed>`.
pub fn run_dir(root: &Path, run: &str, seed: u64) -> PathBuf {
    root.join(run).join(format!("seed-{seed}"))
}
