//! `lac bridge`: a policy on two UR e-Series arms over RTDE, the same double loop and
//! observation as in training (`robot_bridge::control`), one episode after another.
//!
//! Threads: the control loop runs on the main thread and does no IO but its two RTDE links.
//! With `--public-key` the bridge joins the run's Zenoh: a checking thread takes each weights
//! message (the newest only), checks it (signature, newer version, shapes, finite values) and
//! offers an accepted policy to the control loop, which swaps it in between two cycles; a
//! telemetry thread turns the cycles the control loop hands it (a bounded channel it never
//! waits on) into `lac/<run>/telemetry/bridge` messages ten times a second.
//!
//! Scheduling: the control loop's thread asks for `SCHED_FIFO` (granted to root or with
//! `CAP_SYS_NICE`; otherwise it says so and runs at normal priority), the checker runs
//! `SCHED_IDLE` ([`crate::priority`]).
//!
//! Arming: `--arm` arms the first episode; every later episode, and any after a fault (a
//! controller gone, a trip), waits for `arm` on stdin, after reconnecting if it must. `quit`
//! or end of input exits.

use std::io::BufRead;
use std::net::{Ipv4Addr, SocketAddr};
use std::path::Path;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, TrySendError};
use std::time::{Duration, Instant};

use actor::env::{EnvParams, PegInHoleEnv, Scenario};
use anyhow::{Context, Result, bail};
use controller::task::{Env, Outcome};
use lac_record::EpisodeMeta;
use lac_transport::Role;
use lac_transport::zenoh::Wait as _;
use lac_wire::keys;
use lac_wire::msg::{self, BridgeMode, BridgeTelemetry, Telemetry};
use learner::{Learner, LearnerParams, Policy};
use nalgebra::Vector3;
use robot_bridge::client::ClientConfig;
use robot_bridge::control::{ControlParams, CycleRecord};
use robot_bridge::hotswap::{Swapper, WeightsCheck, swap_channel};
use robot_bridge::link::{ArmAddrs, Dashboard, Link};
use robot_bridge::run::{CycleTiming, EpisodeReport, RunOptions, run_episode};
use robot_bridge::safety::{Decision, Mode};

use crate::bridge_record::EpisodeRecorder;
use crate::cli::BridgeArgs;
use crate::{config_file, print};

/// Cycles the telemetry thread may fall behind before the control loop drops records for it.
const TELEMETRY_BACKLOG: usize = 4096;

/// Each arm's ports.
fn addresses(args: &BridgeArgs) -> Result<[ArmAddrs; 2]> {
    if let Some(base) = args.port_base {
        if base == 0 || u32::from(base) + 5 > u32::from(u16::MAX) {
            bail!("--port-base {base}: the six ports N to N+5 must lie in 1-65535");
        }
        let at = |offset: u16| SocketAddr::from((Ipv4Addr::LOCALHOST, base + offset));
        return Ok([0, 3].map(|o| ArmAddrs {
            rtde: at(o),
            script: at(o + 1),
            dashboard: at(o + 2),
        }));
    }
    let [ip0, ip1] = args.arms[..] else {
        bail!(
            "--arms takes two addresses, arm 0's and arm 1's (got {})",
            args.arms.len()
        );
    };
    if ip0 == ip1 {
        bail!("--arms {ip0},{ip1}: the two controllers have addresses of their own");
    }
    Ok([ip0, ip1].map(ArmAddrs::standard))
}

/// A fresh policy of the config's architecture: the reference incoming weights are checked
/// against.
fn reference_policy(cfg: &lac_wire::config::Config, env: &EnvParams) -> Result<Policy> {
    let spaces = PegInHoleEnv::new(env.clone()).spaces();
    let params = LearnerParams {
        replay_capacity: 1,
        ..LearnerParams::from_config(&cfg.sac)
    };
    Ok(Policy::from_learner(&Learner::new(&params, spaces, 0)?))
}

/// The counters the threads share.
#[derive(Debug, Default)]
struct Counters {
    rejected: AtomicU64,
    swaps: AtomicU64,
    dropped_records: AtomicU64,
}

/// `lac bridge`.
pub fn run(args: &BridgeArgs, config: Option<&Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    if !args.arm && !args.dry_run {
        bail!("say how to run: --arm commands the arms, --dry-run computes without commanding");
    }
    if !(args.hole_error_mm >= 0.0 && args.hole_error_mm <= 20.0) {
        bail!(
            "--hole-error-mm {}: must lie in [0, 20]",
            args.hole_error_mm
        );
    }
    if !(args.max_state_age_ms > 0.0 && args.max_state_age_ms <= 1000.0) {
        bail!(
            "--max-state-age-ms {}: must lie in (0, 1000]",
            args.max_state_age_ms
        );
    }
    let addrs = addresses(args)?;
    let env = EnvParams::from_config(&cfg, Scenario::NOMINAL);
    let goal = match &args.goal {
        None => env.target_center,
        Some(g) if g.len() == 3 && g.iter().all(|x| x.is_finite()) => {
            Vector3::new(g[0], g[1], g[2])
        }
        Some(g) => bail!("--goal takes three finite coordinates X,Y,Z in m (got {g:?})"),
    };
    let max_age = args.max_state_age_ms * 1e-3;
    let params = ControlParams::from_env(
        &env,
        &goal,
        args.hole_error_mm * 1e-3,
        max_age,
        args.dry_run,
    );
    let client = ClientConfig {
        read_timeout: Duration::from_secs_f64(max_age),
        ..ClientConfig::default()
    };
    let stop = crate::distributed::stop_flag(args.zenoh.parent_pid)?;
    let counters = Arc::new(Counters::default());

    let reference = reference_policy(&cfg, &env)?;
    let key = args
        .public_key
        .as_deref()
        .map(lac_wire::signing::read_verifying_key)
        .transpose()?;
    let session = match &key {
        Some(_) => {
            let transport = crate::distributed::transport(&args.zenoh, Role::Client, &args.connect);
            Some(lac_transport::open(&transport).context("cannot join the run's Zenoh")?)
        }
        None => None,
    };
    let run_name = cfg.run.name.clone();
    let (policy, version, source) = match (&args.checkpoint, &session, &key) {
        (Some(file), _, _) => {
            let policy = Policy::load(file)
                .with_context(|| format!("cannot load the checkpoint {}", file.display()))?;
            if !policy.same_architecture(&reference) {
                bail!(
                    "the checkpoint {} is not of this config's architecture",
                    file.display()
                );
            }
            (policy, 0, file.display().to_string())
        }
        (None, Some(session), Some(key)) => {
            let bytes = lac_transport::fetch_latest(
                session,
                &keys::weights(&run_name),
                Duration::from_secs(10),
            )?
            .context("no learner answered with weights within 10 s (is `lac learner` running?)")?;
            let mut check = WeightsCheck::new(&reference, 0, *key);
            let (version, policy) = check
                .check(&bytes)
                .map_err(|e| anyhow::anyhow!("the learner's weights were refused: {e}"))?;
            (
                policy,
                version,
                format!("weights v{version} from the learner"),
            )
        }
        _ => {
            bail!("say what to run: --checkpoint FILE, or --public-key FILE to fetch the learner's")
        }
    };
    let (swapper, mut active) = swap_channel(policy, version);
    let mut threads = Vec::new();
    if let (Some(session), Some(key)) = (&session, key) {
        let check = WeightsCheck::new(&reference, version, key);
        threads.push(spawn_checker(
            session,
            &run_name,
            check,
            swapper,
            Arc::clone(&counters),
            Arc::clone(&stop),
        )?);
    } else {
        drop(swapper);
    }
    let (records_tx, records_rx) =
        mpsc::sync_channel::<(CycleRecord, CycleTiming)>(TELEMETRY_BACKLOG);
    let episode_no = Arc::new(AtomicU64::new(0));
    let publisher = match &session {
        Some(session) => Some(lac_transport::telemetry_publisher(
            session,
            &keys::telemetry_bridge(&run_name),
        )?),
        None => None,
    };
    let recorder = match &args.record {
        Some(dir) => Some(EpisodeRecorder::new(
            dir,
            EpisodeMeta {
                config_toml: crate::eval::config_text(&path, &cfg)?,
                seed: 0,
                scenario: crate::replay::BRIDGE_SCENARIO.to_owned(),
                policy: source.clone(),
                policy_version: format!("v{version}"),
                git_commit: env!("LAC_GIT_COMMIT").to_owned(),
                software: concat!("lac ", env!("CARGO_PKG_VERSION")).to_owned(),
            },
            crate::eval::scene(&env),
            params.clone(),
        )?),
        None => None,
    };
    let shared = TelemetryShared {
        counters: Arc::clone(&counters),
        episode: Arc::clone(&episode_no),
        dry_run: args.dry_run,
        nominal_period: 0.002,
    };
    let observer = std::thread::Builder::new()
        .name("bridge-observer".into())
        .spawn(move || observe_cycles(records_rx, publisher, recorder, shared))?;
    eprintln!(
        "lac bridge: {source}; arms {} and {}; {}",
        addrs[0].rtde,
        addrs[1].rtde,
        if args.dry_run {
            "dry run, never commanding"
        } else {
            "commanding once armed"
        }
    );

    // The other threads run already: only the control loop's is real-time.
    if let Err(e) = crate::priority::realtime(crate::priority::BRIDGE) {
        eprintln!(
            "lac bridge: the control loop runs at normal priority ({e}); run as root or with CAP_SYS_NICE for real-time scheduling"
        );
    }
    let mut stdin = std::io::stdin().lock().lines();
    let mut links: Option<[Link; 2]> = None;
    let mut armed_by_flag = args.arm || args.dry_run;
    let mut ran = 0;
    let mut failures = 0;
    while ran < args.episodes && !stop.load(Ordering::SeqCst) {
        let mut pair = match links.take() {
            Some(pair) => pair,
            None => match connect(&addrs, client, &stop)? {
                Some(pair) => pair,
                None => break,
            },
        };
        if args.power_up
            && let Err(e) = addrs.iter().try_for_each(|a| {
                Dashboard::connect(a.dashboard, Duration::from_secs(2))?.power_up()
            })
        {
            eprintln!("lac bridge: cannot power the arms up ({e}); reconnecting");
            std::thread::sleep(Duration::from_secs(1));
            continue;
        }
        if !std::mem::take(&mut armed_by_flag) {
            eprintln!(
                "lac bridge: disarmed; type `arm` and Enter to run an episode, `quit` to exit"
            );
            if !wait_for_arm(&mut stdin)? {
                break;
            }
        }
        let episode = episode_no.fetch_add(1, Ordering::SeqCst) + 1;
        let mut observe = |record: &CycleRecord, timing: &CycleTiming| {
            if let Err(TrySendError::Full(_)) = records_tx.try_send((*record, *timing)) {
                counters.dropped_records.fetch_add(1, Ordering::Relaxed);
            }
            if record.swapped.is_some() {
                counters.swaps.fetch_add(1, Ordering::Relaxed);
            }
            !stop.load(Ordering::Relaxed)
        };
        match run_episode(
            &mut pair,
            params.clone(),
            &mut active,
            &RunOptions::default(),
            &mut observe,
        ) {
            Ok(report) => {
                ran += 1;
                print(format_args!("{}", report_json(episode, &report)))?;
                // After a trip the controllers may be gone (a stale state): reconnect.
                if report.trip.is_some() {
                    failures += 1;
                } else {
                    links = Some(pair);
                }
            }
            Err(e) => {
                ran += 1;
                failures += 1;
                eprintln!(
                    "lac bridge: episode {episode} stopped: {}",
                    crate::logging::error_line(&e)
                );
                print(format_args!(
                    "{}",
                    serde_json::json!({ "episode": episode, "error": crate::logging::error_line(&e) })
                ))?;
            }
        }
    }
    stop.store(true, Ordering::SeqCst);
    drop(records_tx);
    for t in threads {
        let _ = t.join();
    }
    let recorded = observer
        .join()
        .map_err(|_| anyhow::anyhow!("the observer thread panicked"))??;
    for file in recorded {
        eprintln!("lac bridge: recorded {}", file.display());
    }
    Ok(if failures == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// Connects both links, retrying every second while the controllers are away; `None` once
/// told to stop.
fn connect(
    addrs: &[ArmAddrs; 2],
    client: ClientConfig,
    stop: &AtomicBool,
) -> Result<Option<[Link; 2]>> {
    let mut said = false;
    while !stop.load(Ordering::SeqCst) {
        match Link::connect(addrs[0], client)
            .and_then(|a| Ok([a, Link::connect(addrs[1], client)?]))
        {
            Ok(pair) => {
                if said {
                    eprintln!("lac bridge: reconnected to both controllers");
                }
                return Ok(Some(pair));
            }
            Err(e) => {
                if !said {
                    eprintln!(
                        "lac bridge: cannot reach the controllers ({e}); retrying every second"
                    );
                    said = true;
                }
                std::thread::sleep(Duration::from_secs(1));
            }
        }
    }
    Ok(None)
}

/// Reads stdin until `arm` (true) or `quit` / end of input (false).
fn wait_for_arm(lines: &mut impl Iterator<Item = std::io::Result<String>>) -> Result<bool> {
    for line in lines {
        match line.context("cannot read stdin")?.trim() {
            "arm" => return Ok(true),
            "quit" => return Ok(false),
            other => eprintln!("lac bridge: {other:?}: type `arm` or `quit`"),
        }
    }
    Ok(false)
}

/// The checking thread: the newest weights message at a time, checked, then offered.
fn spawn_checker(
    session: &lac_transport::zenoh::Session,
    run: &str,
    mut check: WeightsCheck,
    mut swapper: Swapper,
    counters: Arc<Counters>,
    stop: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<()>> {
    let inbox = lac_transport::Newest::new(session, &keys::weights(run))?;
    Ok(std::thread::Builder::new()
        .name("bridge-weights".into())
        .spawn(move || {
            if let Err(e) = crate::priority::background() {
                tracing::warn!("the weights checker keeps its priority: {e}");
            }
            while !stop.load(Ordering::SeqCst) {
                swapper.flush();
                let Some(message) = inbox.recv_timeout(Duration::from_millis(100)) else {
                    continue;
                };
                match check.check(&message.payload) {
                    Ok((version, policy)) => {
                        tracing::info!(version, "weights accepted; swapping in between two cycles");
                        swapper.offer(version, policy);
                    }
                    Err(rejection) => {
                        counters.rejected.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(kind = rejection.kind(), "weights refused: {rejection}");
                    }
                }
            }
        })?)
}

/// What the observer thread reads besides the records.
struct TelemetryShared {
    counters: Arc<Counters>,
    episode: Arc<AtomicU64>,
    dry_run: bool,
    nominal_period: f64,
}

/// The observer thread: every cycle to the recorder, if there is one; the latest record and
/// the interval's periods to the telemetry publisher, if there is one, every 100 ms and once
/// more when the records stop. Returns the recordings written.
fn observe_cycles(
    records: Receiver<(CycleRecord, CycleTiming)>,
    publisher: Option<lac_transport::zenoh::pubsub::Publisher<'static>>,
    mut recorder: Option<EpisodeRecorder>,
    shared: TelemetryShared,
) -> Result<Vec<std::path::PathBuf>> {
    let mut latest: Option<CycleRecord> = None;
    let mut jitter: Vec<f64> = Vec::with_capacity(256);
    let mut max_force: f64 = 0.0;
    let mut last_sent = Instant::now();
    loop {
        let next = records.recv_timeout(Duration::from_millis(100));
        let closed = matches!(next, Err(mpsc::RecvTimeoutError::Disconnected));
        if let Ok((record, timing)) = next {
            if record.cycle == 0 {
                max_force = 0.0;
            }
            max_force = max_force.max(record.f_env.force.norm());
            if let Some(p) = timing.period {
                jitter.push(p);
            }
            if let Some(r) = recorder.as_mut() {
                r.record(&record)?;
            }
            latest = Some(record);
        }
        if let Some(publisher) = &publisher
            && (closed || last_sent.elapsed() >= Duration::from_millis(100))
            && let Some(r) = &latest
        {
            let p99 = robot_bridge::run::jitter_p99_us(&jitter, shared.nominal_period);
            jitter.clear();
            let episode = shared.episode.load(Ordering::Relaxed);
            let message = bridge_message(r, &shared, episode, max_force, p99);
            match msg::encode_json(&Telemetry::Bridge(message)) {
                Ok(bytes) => {
                    if let Err(e) = publisher.put(bytes).wait() {
                        tracing::warn!("bridge telemetry not sent: {e}");
                    }
                }
                Err(e) => tracing::warn!("bridge telemetry not encoded: {e}"),
            }
            last_sent = Instant::now();
        }
        if closed {
            return match recorder.as_mut() {
                Some(r) => {
                    r.finish()?;
                    Ok(r.written().to_vec())
                }
                None => Ok(Vec::new()),
            };
        }
    }
}

fn wire_outcome(outcome: Outcome) -> Option<msg::Outcome> {
    match outcome {
        Outcome::Running => None,
        Outcome::Success => Some(msg::Outcome::Success),
        Outcome::ForceLimit => Some(msg::Outcome::ForceLimit),
        Outcome::ChainViolated => Some(msg::Outcome::ChainViolated),
        Outcome::TimeLimit => Some(msg::Outcome::TimeLimit),
        Outcome::Unreachable => Some(msg::Outcome::Unreachable),
    }
}

/// One record as the dashboard's bridge message.
fn bridge_message(
    r: &CycleRecord,
    shared: &TelemetryShared,
    episode: u64,
    max_force: f64,
    jitter_p99_us: f64,
) -> BridgeTelemetry {
    let (mode, reason) = match r.mode {
        Mode::Disarmed => (BridgeMode::Disarmed, None),
        Mode::Armed => (BridgeMode::Armed, None),
        Mode::Held(t) => (BridgeMode::Held, Some(t.to_string())),
        Mode::Stopped(t) => (BridgeMode::Stopped, Some(t.to_string())),
    };
    let mode = match (mode, r.gate.decision) {
        (BridgeMode::Armed, Decision::Idle) => BridgeMode::Disarmed,
        (m, _) => m,
    };
    BridgeTelemetry {
        mode,
        dry_run: shared.dry_run,
        reason,
        episode,
        step: u32::try_from(r.step).unwrap_or(u32::MAX),
        outcome: wire_outcome(r.outcome),
        policy_version: r.policy_version,
        rejected_weights: shared.counters.rejected.load(Ordering::Relaxed),
        swaps: shared.counters.swaps.load(Ordering::Relaxed),
        f_env_n: [r.f_env.force.x, r.f_env.force.y, r.f_env.force.z],
        depth_m: r.depth,
        max_force_n: max_force,
        cycles: r.cycle + 1,
        period_jitter_us_p99: jitter_p99_us,
        wall_time_s: msg::unix_time_s(),
    }
}

/// An episode's report as the JSON line `lac bridge` prints.
fn report_json(episode: u64, r: &EpisodeReport) -> serde_json::Value {
    let p99 = robot_bridge::run::jitter_p99_us(&r.periods, r.nominal_period);
    serde_json::json!({
        "episode": episode,
        "outcome": format!("{:?}", r.outcome),
        "success": r.outcome == Outcome::Success,
        "trip": r.trip.map(|t| t.to_string()),
        "steps": r.steps,
        "cycles": r.cycles,
        "max_force_n": r.max_force,
        "depth_m": r.depth,
        "return": r.episode_return,
        "policy_version": r.policy_version,
        "swaps": r.swaps.len(),
        "missed_cycles": r.missed_cycles(),
        "skipped_packages": r.skipped,
        "period_p99_deviation_us": p99,
    })
}
