//! `lac bench bridge`: the bridge's control period on two emulated UR5e arms (both in one
//! coupled scene, over real RTDE on loopback), with and without policies hot-swapped during
//! the episode, in the same command; and, with `--trials N`, assembly trials with a hole
//! error of 1-5 mm the bridge does not know about.
//!
//! The jitter of a cycle is how far the time between two cycles' writes is from the
//! controller's period (2 ms); `period_jitter_us_p99` is its 99th percentile over every cycle
//! of the baseline episodes, `period_jitter_us_p99_swap` the same while a checking thread
//! offers a newly signed policy every 50 ms and, once per episode, a policy with a NaN weight,
//! one of other shapes and an unsigned one, each of which must be refused while the arms run
//! on. A cycle is missed when its period exceeds 1.5 periods.
//!
//! Scheduling, where the system grants it (root or `CAP_SYS_NICE`; `control_thread_realtime`
//! says whether it did): the bridge's control loop `SCHED_FIFO` at [`priority::BRIDGE`], the
//! emulated controllers' threads at [`priority::EMULATOR`] below it, as a real controller's
//! control loop is real-time on its own hardware; the checking thread `SCHED_IDLE`.
//!
//! [`priority::BRIDGE`]: crate::priority::BRIDGE
//! [`priority::EMULATOR`]: crate::priority::EMULATOR

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use actor::env::{EnvParams, PegInHoleEnv, Scenario};
use anyhow::{Context, Result};
use controller::task::{Env, Outcome};
use lac_record::EpisodeMeta;
use lac_wire::msg::{Weights, decode_weights, encode_weights};
use lac_wire::signing::{self, SigningKey};
use learner::service::weights_message;
use learner::{Learner, LearnerParams, Policy};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use robot_bridge::client::ClientConfig;
use robot_bridge::control::{ControlParams, CycleRecord};
use robot_bridge::emulator::EmulatorConfig;
use robot_bridge::emulator::coupled::CoupledPair;
use robot_bridge::hotswap::{ActivePolicy, WeightsCheck, swap_channel};
use robot_bridge::link::{Dashboard, Link};
use robot_bridge::run::{CycleTiming, EpisodeReport, RunOptions, jitter_p99_us, run_episode};

use crate::bridge_record::EpisodeRecorder;
use crate::cli::BenchArgs;
use crate::{config_file, print};

/// Signed policies prepared per swap episode, one offered every 50 ms: more than an episode
/// lasts.
const SWAPS_PER_EPISODE: usize = 100;

/// What the offering thread sends during a swap episode.
struct Offers {
    key: SigningKey,
    policies: [Policy; 2],
    nan: Vec<u8>,
    reshaped: Vec<u8>,
    unsigned: Vec<u8>,
}

/// A fresh policy for `spaces` of the config's networks (`hidden` overrides their width).
fn fresh(
    cfg: &lac_wire::config::Config,
    spaces: controller::task::Spaces,
    seed: u64,
    hidden: Option<usize>,
) -> Result<Policy> {
    let mut params = LearnerParams {
        replay_capacity: 1,
        ..LearnerParams::from_config(&cfg.sac)
    };
    if let Some(h) = hidden {
        params.actor_hidden = vec![h, h];
        params.critic_hidden = vec![h, h];
    }
    Ok(Policy::from_learner(&Learner::new(&params, spaces, seed)?))
}

/// One episode on a fresh pair of emulated controllers over a scene whose hole is `hole_error`
/// (m, world) off the nominal one: the bridge's report, and the largest |F_env| the scene
/// simulated (the mount's force, as training sees it, N), beside the bridge's estimate from the
/// wrists.
fn episode(
    env: &EnvParams,
    params: &ControlParams,
    active: &mut ActivePolicy,
    hole_error: Vector3<f64>,
    seed: u64,
    observe: &mut dyn FnMut(&CycleRecord, &CycleTiming) -> bool,
) -> Result<(EpisodeReport, f64)> {
    let object = env.start_pose();
    let mut hole = env.nominal_mouth(&env.target_center);
    hole.translation.vector += hole_error;
    let configs = [[127, 0, 0, 2], [127, 0, 0, 3]].map(|ip| EmulatorConfig {
        seed,
        ..EmulatorConfig::on_loopback(ip.into())
    });
    // The controllers' threads real-time, below the bridge's, as on a real controller; the
    // threads their servers start for each connection inherit it.
    let (pair, _) = crate::priority::run_realtime(crate::priority::EMULATOR, || {
        CoupledPair::start(&env.scene, &object, &hole, seed, configs)
    })
    .context("the emulated controllers' threads")?;
    let pair = pair?;
    for e in &pair.emulators {
        Dashboard::connect(e.dashboard_addr(), Duration::from_secs(2))?.power_up()?;
    }
    let client = ClientConfig {
        read_timeout: Duration::from_millis(50),
        ..ClientConfig::default()
    };
    let mut links = [
        Link::connect(pair.emulators[0].arm_addrs(), client)?,
        Link::connect(pair.emulators[1].arm_addrs(), client)?,
    ];
    let (report, _) = crate::priority::run_realtime(crate::priority::BRIDGE, || {
        run_episode(
            &mut links,
            params.clone(),
            active,
            &RunOptions::default(),
            observe,
        )
    })?;
    let report = report?;
    if let Some(fault) = pair.view.fault() {
        anyhow::bail!("the emulated scene failed: {fault}");
    }
    Ok((report, pair.view.peak_env_force()))
}

/// `lac bench bridge`.
pub fn run(args: &BenchArgs, config: Option<&std::path::Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let env = EnvParams::from_config(&cfg, Scenario::NOMINAL);
    let spaces = PegInHoleEnv::new(env.clone()).spaces();
    let episodes = args.episodes.unwrap_or(3).max(1);
    let (running, policy_name) = match &args.checkpoint {
        Some(file) => (
            Policy::load(file)
                .with_context(|| format!("cannot load the checkpoint {}", file.display()))?,
            file.display().to_string(),
        ),
        None => (fresh(&cfg, spaces, 1, None)?, "a fresh policy".to_owned()),
    };
    let nominal = ControlParams::from_env(&env, &env.target_center, 0.0, 0.05, false);
    // Asked for again around each episode (`episode`); this only tells whether it is granted.
    let realtime = match crate::priority::realtime(crate::priority::BRIDGE)
        .and_then(|()| crate::priority::normal())
    {
        Ok(()) => true,
        Err(e) => {
            eprintln!(
                "lac bench bridge: the control loop and the emulated controllers run at normal priority ({e})"
            );
            false
        }
    };

    // The baseline: no swap.
    let mut baseline = Vec::new();
    let (_idle, mut active) = swap_channel(running.clone(), 1);
    for i in 0..episodes {
        let mut keep = |_: &CycleRecord, _: &CycleTiming| true;
        let seed = 100 + i as u64;
        baseline.push(
            episode(
                &env,
                &nominal,
                &mut active,
                Vector3::zeros(),
                seed,
                &mut keep,
            )?
            .0,
        );
    }

    // The same episodes with swaps and refusals.
    let key = SigningKey::from_bytes(&[11; 32]);
    let offers = Arc::new(Offers {
        policies: [fresh(&cfg, spaces, 2, None)?, fresh(&cfg, spaces, 3, None)?],
        nan: {
            let mut w = decode_weights(&weights_message(&running, 1, 1, Some(&key))?)?;
            let header = u64::from_le_bytes(w.safetensors[..8].try_into()?) as usize;
            w.safetensors[8 + header..12 + header].copy_from_slice(&f32::NAN.to_le_bytes());
            let mut w = Weights::new(u64::MAX - 2, 0, "sac", w.spaces, w.safetensors);
            signing::sign(&mut w, &key);
            encode_weights(&w)
        },
        reshaped: weights_message(
            &fresh(&cfg, spaces, 4, Some(64))?,
            u64::MAX - 1,
            0,
            Some(&key),
        )?,
        unsigned: weights_message(&running, u64::MAX, 0, None)?,
        key,
    });
    let mut with_swaps = Vec::new();
    let mut rejected: std::collections::BTreeMap<&'static str, u64> = Default::default();
    let mut swaps = 0;
    let mut version = 1;
    for i in 0..episodes {
        let (mut swapper, mut active) = swap_channel(running.clone(), version);
        let mut check = WeightsCheck::new(&running, version, offers.key.verifying_key());
        let done = Arc::new(AtomicBool::new(false));
        let offered = Arc::new(AtomicU64::new(version));
        // Signed as the learner signs them, before the episode: during it the checking thread
        // does what the bridge's does, check and offer.
        let messages = (0..SWAPS_PER_EPISODE)
            .map(|n| {
                let v = version + 1 + n as u64;
                weights_message(&offers.policies[n % 2], v, v, Some(&offers.key))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let thread = {
            let (done, offered, offers) =
                (Arc::clone(&done), Arc::clone(&offered), Arc::clone(&offers));
            std::thread::spawn(move || -> Result<Vec<&'static str>> {
                if let Err(e) = crate::priority::background() {
                    tracing::warn!("the checking thread keeps its priority: {e}");
                }
                let mut refused = Vec::new();
                for bad in [&offers.nan, &offers.reshaped, &offers.unsigned] {
                    match check.check(bad) {
                        Ok(_) => anyhow::bail!("a bad weights message was accepted"),
                        Err(e) => refused.push(e.kind()),
                    }
                }
                for message in &messages {
                    std::thread::sleep(Duration::from_millis(50));
                    if done.load(Ordering::SeqCst) {
                        break;
                    }
                    let (v, policy) = check.check(message).map_err(|e| anyhow::anyhow!("{e}"))?;
                    offered.store(v, Ordering::SeqCst);
                    swapper.offer(v, policy);
                }
                while !done.load(Ordering::SeqCst) {
                    swapper.flush();
                    std::thread::sleep(Duration::from_millis(5));
                }
                swapper.flush();
                Ok(refused)
            })
        };
        let mut keep = |_: &CycleRecord, _: &CycleTiming| true;
        let seed = 100 + i as u64;
        let report = episode(
            &env,
            &nominal,
            &mut active,
            Vector3::zeros(),
            seed,
            &mut keep,
        );
        done.store(true, Ordering::SeqCst);
        let refused = thread
            .join()
            .map_err(|_| anyhow::anyhow!("the offering thread panicked"))??;
        let (report, _) = report?;
        for kind in refused {
            *rejected.entry(kind).or_default() += 1;
        }
        swaps += report.swaps.len();
        version = offered.load(Ordering::SeqCst);
        with_swaps.push(report);
    }

    let periods = |reports: &[EpisodeReport]| -> Vec<f64> {
        reports
            .iter()
            .flat_map(|r| r.periods.iter().copied())
            .collect()
    };
    let missed = |reports: &[EpisodeReport]| -> usize {
        reports.iter().map(EpisodeReport::missed_cycles).sum()
    };
    let latency = |reports: &[EpisodeReport]| -> (f64, f64) {
        let mut l: Vec<f64> = reports
            .iter()
            .flat_map(|r| r.latencies.iter().map(|x| x * 1e6))
            .collect();
        l.sort_by(f64::total_cmp);
        match l.len() {
            0 => (0.0, 0.0),
            n => (l[(n * 99 / 100).min(n - 1)], l[n - 1]),
        }
    };
    let (latency_p99, latency_max) = latency(&baseline);
    let (latency_p99_swap, latency_max_swap) = latency(&with_swaps);
    let nominal_period = baseline[0].nominal_period;
    let p99 = jitter_p99_us(&periods(&baseline), nominal_period);
    let p99_swap = jitter_p99_us(&periods(&with_swaps), nominal_period);
    let successes = |reports: &[EpisodeReport]| {
        reports
            .iter()
            .filter(|r| r.outcome == Outcome::Success)
            .count()
    };
    let mut out = serde_json::json!({
        "episodes": episodes,
        "control_thread_realtime": realtime,
        "cycles": periods(&baseline).len() + 1,
        "cycles_swap": periods(&with_swaps).len() + 1,
        "period_us": nominal_period * 1e6,
        "period_jitter_us_p99": p99,
        "period_jitter_us_p99_swap": p99_swap,
        "extra_jitter_us_p99": p99_swap - p99,
        "target_extra_jitter_us_p99": 500.0,
        "latency_us_p99": latency_p99,
        "latency_us_max": latency_max,
        "latency_us_p99_swap": latency_p99_swap,
        "latency_us_max_swap": latency_max_swap,
        "missed_cycles": missed(&baseline),
        "missed_cycles_swap": missed(&with_swaps),
        "swaps": swaps,
        "rejected": rejected,
        "successes": successes(&baseline),
        "outcomes": baseline.iter().map(|r| format!("{:?} in {} steps, max |F_env| {:.1} N", r.outcome, r.steps, r.max_force)).collect::<Vec<_>>(),
        "successes_swap": successes(&with_swaps),
    });

    if let Some(trials) = args.trials.filter(|t| *t > 0) {
        let [lo, hi] = cfg.task.hole_error_mm.map(|mm| mm * 1e-3);
        let params = ControlParams::from_env(&env, &env.target_center, hi, 0.05, false);
        let mut rng = rand::rngs::StdRng::seed_from_u64(args.seed.unwrap_or(7));
        let mut results = Vec::new();
        let (_idle, mut active) = swap_channel(running.clone(), 1);
        let (records, recorder) = match &args.record {
            Some(dir) => {
                let mut recorder = EpisodeRecorder::new(
                    dir,
                    EpisodeMeta {
                        config_toml: crate::eval::config_text(&path, &cfg)?,
                        seed: 0,
                        scenario: crate::replay::BRIDGE_SCENARIO.to_owned(),
                        policy: policy_name.clone(),
                        policy_version: "v1".to_owned(),
                        git_commit: env!("LAC_GIT_COMMIT").to_owned(),
                        software: concat!("lac ", env!("CARGO_PKG_VERSION")).to_owned(),
                    },
                    crate::eval::scene(&env),
                    params.clone(),
                )?;
                let (tx, rx) = std::sync::mpsc::sync_channel::<CycleRecord>(1 << 16);
                let thread = std::thread::spawn(move || -> Result<Vec<std::path::PathBuf>> {
                    for r in rx {
                        recorder.record(&r)?;
                    }
                    recorder.finish()?;
                    Ok(recorder.written().to_vec())
                });
                (Some(tx), Some(thread))
            }
            None => (None, None),
        };
        let dropped = AtomicU64::new(0);
        for t in 0..trials {
            let angle = std::f64::consts::TAU * rng.random::<f64>();
            let size = lo + (hi - lo) * rng.random::<f64>();
            let error = Vector3::new(size * angle.cos(), size * angle.sin(), 0.0);
            let mut keep = |r: &CycleRecord, _: &CycleTiming| {
                if let Some(tx) = &records
                    && tx.try_send(*r).is_err()
                {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
                true
            };
            let (r, simulated) = episode(
                &env,
                &params,
                &mut active,
                error,
                1000 + t as u64,
                &mut keep,
            )?;
            let tripped = r.trip.map(|trip| format!(" ({trip})")).unwrap_or_default();
            eprintln!(
                "trial {}: hole error {:.1} mm, {:?}{tripped} in {} steps, max |F_env| {:.1} N estimated, {:.1} N simulated",
                t + 1,
                size * 1e3,
                r.outcome,
                r.steps,
                r.max_force,
                simulated
            );
            results.push((size, r, simulated));
        }
        let stats = |xs: Vec<f64>| {
            if xs.is_empty() {
                return (0.0, 0.0);
            }
            let n = xs.len() as f64;
            let mean = xs.iter().sum::<f64>() / n;
            let std = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
            (mean, std)
        };
        let succeeded: Vec<&EpisodeReport> = results
            .iter()
            .map(|(_, r, _)| r)
            .filter(|r| r.outcome == Outcome::Success)
            .collect();
        let (force_mean, force_std) = stats(results.iter().map(|(_, r, _)| r.max_force).collect());
        let (sim_mean, sim_std) = stats(results.iter().map(|(_, _, f)| *f).collect());
        let (steps_mean, steps_std) = stats(succeeded.iter().map(|r| r.steps as f64).collect());
        drop(records);
        let recorded = match recorder {
            Some(thread) => thread
                .join()
                .map_err(|_| anyhow::anyhow!("the recording thread panicked"))??,
            None => Vec::new(),
        };
        out["trials"] = serde_json::json!({
            "recorded": recorded.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            "records_dropped": dropped.load(Ordering::Relaxed),
            "trials": trials,
            "hole_error_mm": [lo * 1e3, hi * 1e3],
            "successes": succeeded.len(),
            "max_force_mean": force_mean,
            "max_force_std": force_std,
            "max_force_simulated_mean": sim_mean,
            "max_force_simulated_std": sim_std,
            "steps_mean": steps_mean,
            "steps_std": steps_std,
            "outcomes": results.iter().map(|(_, r, _)| format!("{:?}", r.outcome)).collect::<Vec<_>>(),
        });
    }
    if args.json {
        print(format_args!("{out}"))?;
    } else {
        print(format_args!("{}", serde_json::to_string_pretty(&out)?))?;
    }
    Ok(ExitCode::SUCCESS)
}
