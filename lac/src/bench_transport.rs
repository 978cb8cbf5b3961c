//! `lac bench transport`: the distributed trainer's Zenoh transport measured over loopback in one
//! process: transitions throughput beside the bare codec, weights latency to four subscribers,
//! and environment steps per second with one actor and with two.
//!
//! Every session is a real Zenoh session from `lac-transport` (multicast scouting and gossip
//! off) on `tcp/127.0.0.1` at a free port: one router session in this thread, which plays the
//! learner, and client sessions in worker threads, which play actors and weights subscribers.
//! Every wait on another thread or session is bounded, and every thread is joined and every
//! session closed before [`run`] returns.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::thread::{self, Scope, ScopedJoinHandle};
use std::time::{Duration, Instant};

use actor::env::{EnvParams, PegInHoleEnv, Scenario};
use anyhow::{Context, Result, anyhow, bail, ensure};
use controller::task::Env;
use lac_transport::zenoh::{Session, Wait as _};
use lac_transport::{Inbox, TransportConfig};
use lac_wire::keys;
use lac_wire::msg::{self, TransitionBatch, WireSpaces};
use learner::service::{weights_message, wire_spaces};
use learner::{Learner, LearnerParams, Policy, Rng, episode_seed};

use crate::cli::BenchArgs;
use crate::{config_file, print};

/// Seconds each rate is measured over when `--seconds` is not given (the whole bench then takes
/// about half a minute).
const DEFAULT_SECONDS: f64 = 5.0;
/// Transitions per published batch, as the actor's default `--batch-len`.
const BATCH_LEN: usize = 50;
/// Actor threads publishing transitions in the throughput figure.
const PUBLISHERS: u32 = 2;
/// Client sessions subscribed to the weights.
const SUBSCRIBERS: usize = 4;
/// The fewest and the most weights rounds timed.
const ROUNDS: (usize, usize) = (100, 1_000);
/// Unmeasured weights rounds after the routes are up.
const WARM_ROUNDS: u64 = 3;
/// Issue 5's targets.
const TARGET_TRANSITIONS_PER_S: f64 = 50_000.0;
/// Issue 5's target for the 99th percentile of the weights latency, ms.
const TARGET_WEIGHTS_P99_MS: f64 = 10.0;
/// Issue 5's target for two actors' env steps over one actor's, on two cores.
const TARGET_SCALING: f64 = 1.7;
/// Messages the router's transitions inbox holds (about 47 kB each).
const INBOX_CAPACITY: usize = 256;
/// Weights messages a subscriber's inbox holds, as the actor's.
const WEIGHTS_INBOX_CAPACITY: usize = 8;
/// The longest any step waits on another thread or session before it fails.
const WAIT: Duration = Duration::from_secs(10);
/// How long a client session tries to reach the router before its `open` fails.
const CONNECT_TIMEOUT_MS: u64 = 5_000;
/// How often waiting loops look at their flags.
const POLL: Duration = Duration::from_millis(20);

/// What every measurement shares: the router session and where clients find it.
struct Bench<'a> {
    /// The router session, the learner's side.
    router: &'a Session,
    /// The router's endpoint, `tcp/127.0.0.1:PORT`.
    endpoint: String,
    /// The run name the keys live under.
    run: String,
    /// The environment's shapes, which every transitions message must have.
    spaces: WireSpaces,
    /// Seconds each rate is measured over.
    seconds: f64,
}

/// Runs `lac bench transport` and prints its figures.
pub fn run(args: &BenchArgs, config: Option<&Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let seconds = args.seconds.unwrap_or(DEFAULT_SECONDS);
    ensure!(
        seconds.is_finite() && seconds > 0.0,
        "--seconds must be a positive number of seconds, not {seconds}"
    );
    let env_params = EnvParams::from_config(&cfg, Scenario::NOMINAL);
    let spaces = PegInHoleEnv::new(env_params.clone()).spaces();
    let params = LearnerParams::from_config(&cfg.sac);
    let learner = Learner::new(&params, spaces, 1)
        .context("cannot build the learner whose policy is sent")?;
    let policy = Policy::from_learner(&learner);
    let cores = thread::available_parallelism().map_or(1, |n| n.get());

    let endpoint = format!("tcp/127.0.0.1:{}", lac_transport::free_loopback_port());
    let router = lac_transport::open(&TransportConfig::router(&endpoint))
        .with_context(|| format!("cannot open the router session on {endpoint}"))?;
    let bench = Bench {
        router: &router,
        endpoint,
        run: cfg.run.name.clone(),
        spaces: wire_spaces(&spaces),
        seconds,
    };
    let figures = measure(&bench, &env_params, &policy);
    let closed = router
        .close()
        .wait()
        .map_err(|e| anyhow!("cannot close the router session: {e}"));
    let f = figures?;
    closed?;

    let transitions_met = f.transitions_per_s >= TARGET_TRANSITIONS_PER_S;
    let weights_met = f.weights.p99_ms < TARGET_WEIGHTS_P99_MS;
    let scaling = f.env_2 / f.env_1;
    let scaling_met = scaling >= TARGET_SCALING;
    let report = serde_json::json!({
        "target": "transport",
        "seconds": seconds,
        "cores": cores,
        "transitions_per_s": f.transitions_per_s,
        "codec_transitions_per_s": f.codec_per_s,
        "transport_over_codec": f.transitions_per_s / f.codec_per_s,
        "target_transitions_per_s": TARGET_TRANSITIONS_PER_S,
        "transitions_target_met": transitions_met,
        "transitions_publishers": PUBLISHERS,
        "transitions_per_batch": BATCH_LEN,
        "transitions_batch_bytes": f.batch_bytes,
        "weights_bytes": f.weights.bytes,
        "weights_subscribers": SUBSCRIBERS,
        "weights_rounds": f.weights.rounds,
        "weights_latency_ms_p50": f.weights.p50_ms,
        "weights_latency_ms_p99": f.weights.p99_ms,
        "weights_latency_ms_max": f.weights.max_ms,
        "weights_decode_ms_p50": f.weights.decode_p50_ms,
        "target_weights_latency_ms_p99": TARGET_WEIGHTS_P99_MS,
        "weights_target_met": weights_met,
        "env_steps_per_s_1_actor": f.env_1,
        "env_steps_per_s_2_actors": f.env_2,
        "actors_scaling": scaling,
        "target_actors_scaling": TARGET_SCALING,
        "actors_scaling_target_met": scaling_met,
    });
    if args.json {
        print(format_args!("{report}"))?;
    } else {
        let met = |m: bool| if m { "met" } else { "not met" };
        print(format_args!(
            "transitions, {PUBLISHERS} actor sessions -> router, {BATCH_LEN} per batch ({} B), \
             every one decoded and validated: {:.0}/s (target {TARGET_TRANSITIONS_PER_S:.0}/s: \
             {}); codec alone, one thread: {:.0}/s (transport at {:.2} of it)\n\
             weights, {} B, router -> {SUBSCRIBERS} client sessions, {} rounds: p50 {:.2} ms, \
             p99 {:.2} ms, max {:.2} ms (target p99 < {TARGET_WEIGHTS_P99_MS} ms: {}); decoding \
             one takes {:.2} ms\n\
             environment steps with policy inference and publishing: 1 actor {:.1}/s, 2 actors \
             {:.1}/s (scaling {scaling:.2}, target {TARGET_SCALING} on 2 cores: {}; {cores} \
             cores here)",
            f.batch_bytes,
            f.transitions_per_s,
            met(transitions_met),
            f.codec_per_s,
            f.transitions_per_s / f.codec_per_s,
            f.weights.bytes,
            f.weights.rounds,
            f.weights.p50_ms,
            f.weights.p99_ms,
            f.weights.max_ms,
            met(weights_met),
            f.weights.decode_p50_ms,
            f.env_1,
            f.env_2,
            met(scaling_met),
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Every figure of the bench.
struct Figures {
    /// Transitions decoded per second at the router.
    transitions_per_s: f64,
    /// Transitions encoded and decoded per second by one thread, no transport.
    codec_per_s: f64,
    /// Bytes of one encoded batch.
    batch_bytes: usize,
    /// The weights latency.
    weights: Latency,
    /// Env steps per second with one actor thread.
    env_1: f64,
    /// Env steps per second with two actor threads.
    env_2: f64,
}

/// Measures everything in turn on the router `b.router`.
fn measure(b: &Bench<'_>, env_params: &EnvParams, policy: &Policy) -> Result<Figures> {
    let batch = sample_batch(b.spaces);
    let batch_bytes = msg::encode_transitions(&batch).len();
    let codec_per_s = codec_rate(&batch, b.seconds)?;
    let transitions_per_s =
        transitions_rate(b, &batch).context("measuring the transitions throughput")?;
    let weights = weights_latency(b, policy).context("measuring the weights latency")?;
    let env_1 = env_rate(b, env_params, policy, 1).context("measuring one actor's env steps")?;
    let env_2 = env_rate(b, env_params, policy, 2).context("measuring two actors' env steps")?;
    Ok(Figures {
        transitions_per_s,
        codec_per_s,
        batch_bytes,
        weights,
        env_1,
        env_2,
    })
}

/// A batch of [`BATCH_LEN`] transitions of `spaces` with seeded values in [-1, 1], none
/// terminal.
fn sample_batch(spaces: WireSpaces) -> TransitionBatch {
    let mut rng = Rng::seed_from(5);
    let mut floats = |per: usize| -> Vec<f32> {
        (0..BATCH_LEN * per)
            .map(|_| rng.uniform_in(-1.0, 1.0) as f32)
            .collect()
    };
    let (motion, force, action) = (
        spaces.motion_dim as usize,
        spaces.force_len(),
        spaces.action_dim as usize,
    );
    TransitionBatch {
        actor: 0,
        episode: 0,
        seq: 0,
        policy_version: 0,
        spaces,
        len: BATCH_LEN as u32,
        motion: floats(motion),
        forces: floats(force),
        action: floats(action),
        reward: floats(1),
        next_motion: floats(motion),
        next_forces: floats(force),
        terminated: vec![false; BATCH_LEN],
        episode_end: false,
    }
}

/// The baseline: transitions per second one thread encodes and decodes (validating, as the
/// learner does) for `seconds`, no transport.
fn codec_rate(batch: &TransitionBatch, seconds: f64) -> Result<f64> {
    let mut batch = batch.clone();
    let start = Instant::now();
    let mut batches = 0u64;
    while batches == 0 || start.elapsed().as_secs_f64() < seconds {
        batch.seq = batches;
        let bytes = msg::encode_transitions(&batch);
        let back = msg::decode_transitions(&bytes, Some(batch.spaces))
            .context("the codec baseline cannot decode the batch it encoded")?;
        std::hint::black_box(back);
        batches += 1;
    }
    Ok((batches * BATCH_LEN as u64) as f64 / start.elapsed().as_secs_f64())
}

/// Transitions per second the router decodes while [`PUBLISHERS`] client sessions publish
/// `batch` as fast as they can, over `b.seconds` after a short warm-up.
fn transitions_rate(b: &Bench<'_>, batch: &TransitionBatch) -> Result<f64> {
    let warmup = (b.seconds / 4.0).min(1.0);
    let publish = |id: u32, flags: &Flags| -> Result<(u64, Session)> {
        let session = open_client(b)?;
        let key = keys::transitions(&b.run, id);
        let publisher = lac_transport::reliable_publisher(&session, &key)?;
        let mut batch = batch.clone();
        batch.actor = id;
        let mut sent = 0u64;
        if flags.ready_then_wait() {
            while !flags.stopped() {
                batch.seq = sent;
                let bytes = msg::encode_transitions(&batch);
                publisher
                    .put(bytes)
                    .wait()
                    .map_err(|e| anyhow!("publishing on `{key}`: {e}"))?;
                sent += 1;
            }
        }
        drop(publisher);
        // The session stays open until the router has drained what it sent: closing it with
        // a put still in flight once garbled the last message at the router.
        Ok((sent, session))
    };
    let (drained, sessions) = drive("transitions publisher", b, PUBLISHERS, warmup, &publish)?;
    for (id, session) in sessions.into_iter().enumerate() {
        close(session, &format!("actor {id}'s client session"))?;
    }
    Ok(drained.window_transitions as f64 / drained.window_s)
}

/// Env steps per second of `actors` threads, each an actor: the real environment stepped with a
/// fresh policy's exploratory actions, each episode's transitions published in batches of
/// [`BATCH_LEN`] (the last one shorter) on its own client session, the router only draining
/// (decoding and validating) them. Resets between episodes are in the time, as in an actor.
fn env_rate(b: &Bench<'_>, env_params: &EnvParams, policy: &Policy, actors: u32) -> Result<f64> {
    let act = |id: u32, flags: &Flags| -> Result<(u64, (u64, Instant, Session))> {
        let session = open_client(b)?;
        let key = keys::transitions(&b.run, id);
        let publisher = lac_transport::reliable_publisher(&session, &key)?;
        let mut env = PegInHoleEnv::new(env_params.clone());
        let mut policy = policy.clone();
        let seed = 1_000 + u64::from(id);
        let mut rng = Rng::seed_from(seed);
        let mut batch = TransitionBatch {
            actor: id,
            ..TransitionBatch::empty(0, 0, 0, b.spaces)
        };
        let mut action = vec![0.0; b.spaces.action_dim as usize];
        let mut episode = 0u64;
        let mut obs = env
            .reset(episode_seed(seed, episode))
            .with_context(|| format!("actor {id}: environment reset"))?;
        let (mut steps, mut sent) = (0u64, 0u64);
        if flags.ready_then_wait() {
            loop {
                policy
                    .explore(&obs.motion, &obs.forces, &mut rng, &mut action)
                    .with_context(|| format!("actor {id}: policy inference"))?;
                let (next, info) = env
                    .step(&action)
                    .with_context(|| format!("actor {id}: environment step"))?;
                steps += 1;
                batch.push_step(
                    (&obs.motion, &obs.forces),
                    &action,
                    info.reward,
                    (&next.motion, &next.forces),
                    info.terminated,
                );
                let end = info.terminated || info.truncated;
                if end || batch.len as usize >= BATCH_LEN {
                    batch.episode = episode;
                    batch.episode_end = end;
                    batch.seq = sent;
                    // As the actor: a batch that would be refused is not sent.
                    if batch.validate(Some(b.spaces)).is_ok() {
                        publisher
                            .put(msg::encode_transitions(&batch))
                            .wait()
                            .map_err(|e| anyhow!("publishing on `{key}`: {e}"))?;
                        sent += 1;
                    } else {
                        tracing::warn!("actor {id}: a non-finite transition was not sent");
                    }
                    batch = TransitionBatch {
                        actor: id,
                        ..TransitionBatch::empty(0, 0, 0, b.spaces)
                    };
                }
                if flags.stopped() {
                    break;
                }
                if end {
                    episode += 1;
                    obs = env
                        .reset(episode_seed(seed, episode))
                        .with_context(|| format!("actor {id}: environment reset"))?;
                } else {
                    obs = next;
                }
            }
        }
        let finished = Instant::now();
        drop(publisher);
        // Open until the router has drained it (see `transitions_rate`).
        Ok((sent, (steps, finished, session)))
    };
    let (drained, runs) = drive("actor", b, actors, 0.0, &act)?;
    let steps: u64 = runs.iter().map(|(steps, _, _)| steps).sum();
    let last = runs
        .iter()
        .map(|(_, finished, _)| *finished)
        .max()
        .unwrap_or(drained.go_at);
    let seconds = last.duration_since(drained.go_at).as_secs_f64();
    for (id, (_, _, session)) in runs.into_iter().enumerate() {
        close(session, &format!("actor {id}'s client session"))?;
    }
    ensure!(
        steps > 0 && seconds > 0.0,
        "the actors took no step in the window"
    );
    Ok(steps as f64 / seconds)
}

/// How the driver tells worker threads to start and to stop.
#[derive(Default)]
struct Flags {
    /// Set once every worker is ready: the measurement starts.
    go: AtomicBool,
    /// Set when the window is over or anything failed: workers finish and return.
    stop: AtomicBool,
    /// Workers that are ready.
    ready: AtomicU32,
}

impl Flags {
    /// Says this worker is ready, then waits for the go; false if told to stop instead.
    fn ready_then_wait(&self) -> bool {
        self.ready.fetch_add(1, Ordering::SeqCst);
        while !self.go.load(Ordering::SeqCst) {
            if self.stopped() {
                return false;
            }
            thread::sleep(Duration::from_millis(1));
        }
        !self.stopped()
    }

    /// Whether workers are to stop.
    fn stopped(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }
}

/// Sets a flag when dropped, so that every way out of a scope stops its workers.
struct SetOnDrop<'a>(&'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::SeqCst);
    }
}

/// What the router received while workers published.
struct Drained {
    /// When the workers were told to go.
    go_at: Instant,
    /// Transitions decoded in the measured window (after the warm-up).
    window_transitions: u64,
    /// Seconds of the measured window.
    window_s: f64,
}

/// The worker of [`drive`]: given its id and the flags, it publishes transitions batches on
/// `keys::transitions(run, id)` with `seq` from 0, and returns how many it sent and its own
/// figures.
type Worker<'w, T> = dyn Fn(u32, &Flags) -> Result<(u64, T)> + Sync + 'w;

/// Runs `workers` threads of `worker` publishing transitions to the router, which drains its
/// inbox (decoding and validating every message, refusing any lost or reordered batch) for
/// `warmup` then `b.seconds` seconds, stops the workers, and waits until every batch they sent
/// has arrived. Returns the window's figures and each worker's own.
fn drive<T: Send>(
    what: &str,
    b: &Bench<'_>,
    workers: u32,
    warmup: f64,
    worker: &Worker<'_, T>,
) -> Result<(Drained, Vec<T>)> {
    let inbox = Inbox::new(b.router, &keys::transitions_all(&b.run), INBOX_CAPACITY)?;
    let mut received = Received::new(b.spaces);
    let flags = Flags::default();
    let (drained, results) = thread::scope(|s| -> Result<_> {
        let _stop = SetOnDrop(&flags.stop);
        let handles = (0..workers)
            .map(|id| {
                let flags = &flags;
                spawn(s, format!("{what} {id}"), move || worker(id, flags))
            })
            .collect::<Result<Vec<_>>>()?;
        let drained = (|| -> Result<Drained> {
            let deadline = Instant::now() + WAIT;
            while flags.ready.load(Ordering::SeqCst) < workers {
                ensure!(
                    !handles.iter().any(ScopedJoinHandle::is_finished),
                    "a {what} thread stopped before it was ready"
                );
                ensure!(
                    Instant::now() < deadline,
                    "the {what} threads were not ready within {WAIT:?}"
                );
                thread::sleep(POLL);
            }
            flags.go.store(true, Ordering::SeqCst);
            let go_at = Instant::now();
            let warm_end = go_at + Duration::from_secs_f64(warmup);
            let end = warm_end + Duration::from_secs_f64(b.seconds);
            let mut mark = None;
            loop {
                let now = Instant::now();
                if mark.is_none() && now >= warm_end {
                    mark = Some((received.transitions, now));
                }
                if now >= end {
                    break;
                }
                ensure!(
                    !handles.iter().any(ScopedJoinHandle::is_finished),
                    "a {what} thread stopped before the window ended"
                );
                let next = if mark.is_none() { warm_end } else { end };
                if let Some(m) = inbox.recv_timeout(POLL.min(next - now)) {
                    received.ingest(&m.payload)?;
                }
            }
            let end_at = Instant::now();
            let (at_mark, mark_at) = mark.unwrap_or((0, go_at));
            flags.stop.store(true, Ordering::SeqCst);
            // Drain while the workers finish: a full inbox would hold their last `put`s back.
            let deadline = Instant::now() + WAIT;
            while !handles.iter().all(ScopedJoinHandle::is_finished) {
                ensure!(
                    Instant::now() < deadline,
                    "the {what} threads did not stop within {WAIT:?} of being told to"
                );
                if let Some(m) = inbox.recv_timeout(POLL) {
                    received.ingest(&m.payload)?;
                }
            }
            Ok(Drained {
                go_at,
                window_transitions: received.transitions - at_mark,
                window_s: end_at.duration_since(mark_at).as_secs_f64(),
            })
        })();
        flags.stop.store(true, Ordering::SeqCst);
        let results = join_all(what, handles);
        // A worker's own error is the cause of whatever the driver saw.
        let results = results?;
        Ok((drained?, results))
    })?;
    let sent: Vec<(u32, u64)> = (0..workers).zip(results.iter().map(|r| r.0)).collect();
    received
        .await_sent(&inbox, &sent)
        .with_context(|| format!("draining what the {what} threads sent"))?;
    drop(inbox);
    ensure!(
        drained.window_transitions > 0,
        "the router decoded no transition in the measured window"
    );
    Ok((drained, results.into_iter().map(|r| r.1).collect()))
}

/// What the router has decoded, per actor.
struct Received {
    /// The shapes every batch must have.
    spaces: WireSpaces,
    /// Transitions decoded.
    transitions: u64,
    /// Each actor's next expected batch `seq`.
    next_seq: BTreeMap<u32, u64>,
}

impl Received {
    /// Nothing received yet.
    fn new(spaces: WireSpaces) -> Self {
        Self {
            spaces,
            transitions: 0,
            next_seq: BTreeMap::new(),
        }
    }

    /// Decodes and validates one transitions message, as the learner does, and checks it is
    /// its actor's next batch. An actor's first batch to arrive may be a later one than its
    /// first sent (those sent before the route to the router's subscriber was up); after it,
    /// any gap or reordering is an error.
    fn ingest(&mut self, payload: &[u8]) -> Result<()> {
        let batch = msg::decode_transitions(payload, Some(self.spaces))
            .context("the router cannot decode a transitions message")?;
        let next = self.next_seq.entry(batch.actor).or_insert(batch.seq);
        ensure!(
            batch.seq == *next,
            "actor {}'s batch {} arrived where batch {} was due: batches were lost or reordered",
            batch.actor,
            batch.seq,
            next
        );
        *next += 1;
        self.transitions += u64::from(batch.len);
        Ok(())
    }

    /// Drains `inbox` until every actor's last batch of `sent` (`(actor, batches sent)`) has
    /// arrived, failing after [`WAIT`] without progress.
    fn await_sent(&mut self, inbox: &Inbox, sent: &[(u32, u64)]) -> Result<()> {
        let mut progress = Instant::now();
        loop {
            let missing = sent
                .iter()
                .find(|&&(id, n)| n > 0 && self.next_seq.get(&id).copied() != Some(n));
            let Some(&(id, n)) = missing else {
                return Ok(());
            };
            if progress.elapsed() > WAIT {
                bail!(
                    "actor {id} sent {n} batches but the router has {} after {WAIT:?}",
                    self.next_seq.get(&id).copied().unwrap_or(0)
                );
            }
            if let Some(m) = inbox.recv_timeout(POLL) {
                self.ingest(&m.payload)?;
                progress = Instant::now();
            }
        }
    }
}

/// The weights latency: percentiles over every round and subscriber.
struct Latency {
    /// Bytes of one weights message.
    bytes: usize,
    /// Rounds timed.
    rounds: usize,
    /// Median latency, ms.
    p50_ms: f64,
    /// 99th percentile, ms.
    p99_ms: f64,
    /// Largest, ms.
    max_ms: f64,
    /// Median time a subscriber took to decode (and hash-check) a message, ms.
    decode_p50_ms: f64,
}

/// What a weights subscriber thread reports.
enum Event {
    /// Subscriber `id` received version `version` at `at`, and decoded it in `decode`.
    Arrived {
        /// The policy version inside the message.
        version: u64,
        /// When the message came out of the subscriber's inbox.
        at: Instant,
        /// How long decoding and checking it took.
        decode: Duration,
    },
    /// A subscriber failed; the text says why.
    Failed(String),
}

/// Publishes a real weights message of `policy` from the router to [`SUBSCRIBERS`] client
/// sessions, round after round (each round waits until all subscribers have it), and times
/// send to receipt on one clock. Warm-up rounds first, until every subscriber receives.
fn weights_latency(b: &Bench<'_>, policy: &Policy) -> Result<Latency> {
    let rounds = ((b.seconds * 40.0).round() as usize).clamp(ROUNDS.0, ROUNDS.1);
    let key = keys::weights(&b.run);
    let publisher = lac_transport::reliable_publisher(b.router, &key)?;
    // Signed, as the learner's are when the robot bridge listens.
    let signing_key = lac_wire::signing::generate()?;
    let message = |version: u64| {
        weights_message(policy, version, 0, Some(&signing_key))
            .context("cannot encode the policy's weights")
    };
    let bytes = message(0)?.len();
    let flags = Flags::default();
    let (events_tx, events) = mpsc::channel::<Event>();
    let subscribe = |id: usize, tx: mpsc::Sender<Event>| -> Result<()> {
        let session = open_client(b)?;
        let inbox = Inbox::new(&session, &key, WEIGHTS_INBOX_CAPACITY)?;
        flags.ready.fetch_add(1, Ordering::SeqCst);
        while !flags.stopped() {
            let Some(m) = inbox.recv_timeout(POLL) else {
                continue;
            };
            let at = Instant::now();
            let weights = msg::decode_weights(&m.payload)
                .with_context(|| format!("subscriber {id} cannot decode a weights message"))?;
            let event = Event::Arrived {
                version: weights.policy_version,
                at,
                decode: at.elapsed(),
            };
            if tx.send(event).is_err() {
                break;
            }
        }
        drop(inbox);
        close(
            session,
            &format!("weights subscriber {id}'s client session"),
        )
    };
    let measured = thread::scope(|s| -> Result<_> {
        let _stop = SetOnDrop(&flags.stop);
        let handles = (0..SUBSCRIBERS)
            .map(|id| {
                let tx = events_tx.clone();
                let subscribe = &subscribe;
                spawn(s, format!("weights subscriber {id}"), move || {
                    let result = subscribe(id, tx.clone());
                    if let Err(e) = &result {
                        let _ = tx.send(Event::Failed(format!("{e:#}")));
                    }
                    result
                })
            })
            .collect::<Result<Vec<_>>>()?;
        // Only the subscribers hold senders now: the channel disconnects when all are gone.
        drop(events_tx);
        let measured = (|| -> Result<(Vec<f64>, Vec<f64>)> {
            let deadline = Instant::now() + WAIT;
            while flags.ready.load(Ordering::SeqCst) < SUBSCRIBERS as u32 {
                ensure!(
                    !handles.iter().any(ScopedJoinHandle::is_finished),
                    "a weights subscriber stopped before it was ready"
                );
                ensure!(
                    Instant::now() < deadline,
                    "the weights subscribers were not ready within {WAIT:?}"
                );
                thread::sleep(POLL);
            }
            let put = |version: u64| -> Result<Instant> {
                let bytes = message(version)?;
                let sent = Instant::now();
                publisher
                    .put(bytes)
                    .wait()
                    .map_err(|e| anyhow!("publishing on `{key}`: {e}"))?;
                Ok(sent)
            };
            // Warm-up: a new version every 50 ms until one reaches every subscriber, so every
            // route is up, then a few unmeasured rounds.
            let deadline = Instant::now() + WAIT;
            let mut version = 0u64;
            let mut seen: BTreeMap<u64, usize> = BTreeMap::new();
            'warm: loop {
                ensure!(
                    Instant::now() < deadline,
                    "no weights message reached all {SUBSCRIBERS} subscribers within {WAIT:?}"
                );
                version += 1;
                put(version)?;
                let until = Instant::now() + Duration::from_millis(50);
                while let Some(left) = until.checked_duration_since(Instant::now()) {
                    match events.recv_timeout(left) {
                        Ok(Event::Arrived { version: v, .. }) => {
                            let n = seen.entry(v).or_default();
                            *n += 1;
                            if *n == SUBSCRIBERS {
                                break 'warm;
                            }
                        }
                        Ok(Event::Failed(why)) => bail!(why),
                        Err(RecvTimeoutError::Timeout) => break,
                        Err(RecvTimeoutError::Disconnected) => {
                            bail!("every weights subscriber stopped")
                        }
                    }
                }
            }
            let mut latencies = Vec::with_capacity(rounds * SUBSCRIBERS);
            let mut decodes = Vec::with_capacity(rounds * SUBSCRIBERS);
            for round in 0..WARM_ROUNDS + rounds as u64 {
                version += 1;
                let sent = put(version)?;
                let mut arrived = 0;
                while arrived < SUBSCRIBERS {
                    match events.recv_timeout(WAIT) {
                        Ok(Event::Arrived {
                            version: v,
                            at,
                            decode,
                        }) if v == version => {
                            arrived += 1;
                            if round >= WARM_ROUNDS {
                                latencies.push(at.duration_since(sent).as_secs_f64() * 1e3);
                                decodes.push(decode.as_secs_f64() * 1e3);
                            }
                        }
                        // A warm-up version arriving late.
                        Ok(Event::Arrived { .. }) => {}
                        Ok(Event::Failed(why)) => bail!(why),
                        Err(RecvTimeoutError::Timeout) => bail!(
                            "weights version {version} reached {arrived} of {SUBSCRIBERS} \
                             subscribers within {WAIT:?}"
                        ),
                        Err(RecvTimeoutError::Disconnected) => {
                            bail!("every weights subscriber stopped")
                        }
                    }
                }
            }
            Ok((latencies, decodes))
        })();
        flags.stop.store(true, Ordering::SeqCst);
        join_all("weights subscriber", handles)?;
        measured
    });
    drop(publisher);
    let (mut latencies, mut decodes) = measured?;
    latencies.sort_by(f64::total_cmp);
    decodes.sort_by(f64::total_cmp);
    Ok(Latency {
        bytes,
        rounds,
        p50_ms: percentile(&latencies, 50.0),
        p99_ms: percentile(&latencies, 99.0),
        max_ms: latencies.last().copied().unwrap_or(f64::NAN),
        decode_p50_ms: percentile(&decodes, 50.0),
    })
}

/// A client session of the router at `b.endpoint`, from `lac-transport`'s checked config,
/// except that it gives up after [`CONNECT_TIMEOUT_MS`] instead of retrying forever: the router
/// is in this process and already listening.
fn open_client(b: &Bench<'_>) -> Result<Session> {
    Ok(lac_transport::open_client_within(
        &b.endpoint,
        Duration::from_millis(CONNECT_TIMEOUT_MS),
    )?)
}

/// Closes `session`, naming it in the error.
fn close(session: Session, what: &str) -> Result<()> {
    session
        .close()
        .wait()
        .map_err(|e| anyhow!("cannot close {what}: {e}"))
}

/// Spawns a named thread in `scope`.
fn spawn<'scope, 'env, T: Send + 'scope>(
    scope: &'scope Scope<'scope, 'env>,
    name: String,
    f: impl FnOnce() -> Result<T> + Send + 'scope,
) -> Result<ScopedJoinHandle<'scope, Result<T>>> {
    thread::Builder::new()
        .name(name.clone())
        .spawn_scoped(scope, f)
        .with_context(|| format!("cannot start the {name} thread"))
}

/// Joins every handle; the first worker error (or panic) is the error.
fn join_all<T>(what: &str, handles: Vec<ScopedJoinHandle<'_, Result<T>>>) -> Result<Vec<T>> {
    let mut results = Vec::with_capacity(handles.len());
    let mut first_error = None;
    for (id, handle) in handles.into_iter().enumerate() {
        match handle.join() {
            Ok(Ok(value)) => results.push(value),
            Ok(Err(e)) => {
                first_error.get_or_insert(e.context(format!("{what} {id}")));
            }
            Err(_) => {
                first_error.get_or_insert(anyhow!("the {what} {id} thread panicked"));
            }
        }
    }
    match first_error {
        Some(e) => Err(e),
        None => Ok(results),
    }
}

/// Percentile `p` (0-100) of sorted samples, by nearest rank; NaN for none.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i]
}
