//! `lac learner`, `lac actor` and the distributed `lac train`: the learner and actor services
//! as processes, and the launcher that starts them (and `lac dashboard`) on one machine and
//! stops them together.
//!
//! Stopping: SIGINT or SIGTERM sets a flag each service checks between steps, so the learner
//! writes its final checkpoint and actors finish their step. `lac train` passes its process id
//! to its children (`--parent-pid`), and each child stops when that process is gone, so a
//! killed launcher leaves no orphans.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use actor::env::{EnvParams, PegInHoleEnv, Scenario};
use actor::service::{Actor, ActorConfig};
use anyhow::{Context, Result, bail};
use lac_transport::{Role, TransportConfig};
use learner::service::{Service, ServiceConfig};
use learner::{LearnerParams, Policy, evaluate};

use crate::cli::{ActorArgs, LearnerArgs, TrainArgs, ZenohArgs};
use crate::train_record::{ActorRecorder, Template};
use crate::{config_file, print};

/// A flag set by SIGINT, SIGTERM, or the process `parent_pid` (`--parent-pid`) going away.
pub(crate) fn stop_flag(parent_pid: Option<u32>) -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let on_signal = Arc::clone(&stop);
    ctrlc::set_handler(move || on_signal.store(true, Ordering::SeqCst))
        .context("cannot install the SIGINT/SIGTERM handler")?;
    if let Some(parent) = parent_pid {
        let orphaned = Arc::clone(&stop);
        std::thread::spawn(move || {
            while std::os::unix::process::parent_id() == parent {
                std::thread::sleep(Duration::from_millis(200));
            }
            orphaned.store(true, Ordering::SeqCst);
        });
    }
    Ok(stop)
}

pub(crate) fn transport(zenoh: &ZenohArgs, role: Role, endpoint: &str) -> TransportConfig {
    let (listen, connect) = match role {
        Role::Router => (vec![endpoint.to_owned()], Vec::new()),
        _ => (Vec::new(), vec![endpoint.to_owned()]),
    };
    TransportConfig {
        file: zenoh.zenoh_config.clone(),
        role,
        listen,
        connect,
    }
}

fn run_dir(out: Option<&PathBuf>, run: &str, seed: u64) -> PathBuf {
    out.cloned()
        .unwrap_or_else(|| learner::service::run_dir(Path::new("runs"), run, seed))
}

/// `lac learner`.
pub fn learner(args: &LearnerArgs, config: Option<&Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let stop = stop_flag(args.zenoh.parent_pid)?;
    let seed = args.seed.unwrap_or(cfg.run.seed);
    let params = LearnerParams::from_config(&cfg.sac);
    let env_params = EnvParams::from_config(&cfg, Scenario::NOMINAL);
    let mut eval_env = PegInHoleEnv::new(env_params);
    let spaces = controller::task::Env::spaces(&eval_env);
    let transport = match &args.connect {
        Some(router) => transport(&args.zenoh, Role::Client, router),
        None => transport(
            &args.zenoh,
            Role::Router,
            args.listen
                .as_deref()
                .unwrap_or(crate::cli::DEFAULT_ENDPOINT),
        ),
    };
    let dir = run_dir(args.out.as_ref(), &cfg.run.name, seed);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // The service resumes from a checkpoint it finds; the record says so.
    let resuming = learner::train::learner_file(&dir).exists();
    crate::run_record::begin(&dir, &path, &cfg, seed, resuming)?;
    let service_cfg = ServiceConfig {
        run: cfg.run.name.clone(),
        transport,
        dir: dir.clone(),
        max_env_steps: args.steps.unwrap_or(params.max_env_steps),
        max_insert_lead: args.max_insert_lead,
        weights_every: args.weights_every,
        checkpoint_every: Duration::from_secs_f64(args.checkpoint_every.max(0.1)),
        stats_every: Duration::from_secs(1),
        eval_every: args.eval_every,
        params,
        spaces,
        seed,
        signing_key: args
            .signing_key
            .as_deref()
            .map(lac_wire::signing::read_signing_key)
            .transpose()?,
    };
    let mut service = Service::start(service_cfg)?;
    tracing::info!(dir = %dir.display(), inserted = service.inserted(), "learner started");
    let (episodes, eval_seed) = (args.eval_episodes, args.eval_seed);
    let mut eval = |policy: &mut Policy| {
        evaluate(&mut eval_env, policy, episodes, eval_seed).map_err(|e| e.to_string())
    };
    let started = Instant::now();
    let summary = service.run(&stop, Some(&mut eval))?;
    print(format_args!(
        "{}",
        serde_json::json!({
            "dir": dir.display().to_string(),
            "env_steps": summary.inserted,
            "updates": summary.updates,
            "weights_version": summary.weights_version,
            "dropped": summary.dropped,
            "gaps": summary.gaps,
            "wall_s": started.elapsed().as_secs_f64(),
        })
    ))?;
    Ok(ExitCode::SUCCESS)
}

/// `lac actor`.
pub fn actor(args: &ActorArgs, config: Option<&Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let stop = stop_flag(args.zenoh.parent_pid)?;
    if args.batch_len == 0 {
        bail!("--batch-len must be at least 1");
    }
    let env = PegInHoleEnv::new(EnvParams::training(&cfg));
    let actor_cfg = ActorConfig {
        run: cfg.run.name.clone(),
        id: args.id,
        seed: args.seed.unwrap_or(cfg.run.seed),
        transport: transport(&args.zenoh, Role::Client, &args.connect),
        params: LearnerParams::from_config(&cfg.sac),
        batch_len: args.batch_len,
        max_episodes: args.episodes,
    };
    let template = match &args.record {
        Some(dir) => Some(Template::new(dir, args.record_every, &path, &cfg, &env)?),
        None => None,
    };
    let mut actor = Actor::start(actor_cfg, env)?;
    if let Some(t) = template {
        actor = actor.with_recorder(Box::new(ActorRecorder::new(t, args.id)));
    }
    let summary = actor.run(&stop)?;
    print(format_args!(
        "{}",
        serde_json::json!({
            "actor": args.id,
            "episodes": summary.episodes,
            "env_steps": summary.env_steps,
            "batches": summary.batches,
            "policy_version": summary.policy_version,
            "rejected_weights": summary.rejected_weights,
        })
    ))?;
    Ok(ExitCode::SUCCESS)
}

/// A child process that is killed if it is still running when dropped.
struct ChildGuard {
    name: String,
    child: Child,
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Sends SIGTERM to `child`; it may have exited already.
fn terminate(child: &Child) {
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
}

/// `lac train` without `--local`: the learner, the actor processes and the dashboard on this
/// machine. The dashboard is not needed by the run: one that fails (its port taken) is
/// reported and training goes on.
pub fn train(args: &TrainArgs, config: Option<&Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let seed = args.seed.unwrap_or(cfg.run.seed);
    let dir = run_dir(args.out.as_ref(), &cfg.run.name, seed);
    if learner::train::learner_file(&dir).exists() && !args.resume {
        bail!(
            "{} holds a checkpoint: pass --resume to continue it, or --out for a new run",
            dir.display()
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    let on_signal = Arc::clone(&stop);
    ctrlc::set_handler(move || on_signal.store(true, Ordering::SeqCst))
        .context("cannot install the SIGINT/SIGTERM handler")?;
    let exe = std::env::current_exe().context("cannot find the lac executable")?;
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get()) as u32;
    let actors = args.actors.unwrap_or(cores.saturating_sub(1).max(1));
    let me = std::process::id().to_string();
    let common = |cmd: &mut Command| {
        cmd.arg("--config")
            .arg(&path)
            .args(["--parent-pid", &me, "--seed", &seed.to_string()]);
    };
    let mut learner = Command::new(&exe);
    learner.arg("learner");
    common(&mut learner);
    learner
        .args(["--listen", &args.listen, "--out"])
        .arg(&dir)
        .args(["--eval-every", &args.eval_every.to_string()])
        .args(["--eval-episodes", &args.eval_episodes.to_string()])
        .args(["--eval-seed", &args.eval_seed.to_string()]);
    if let Some(steps) = args.steps {
        learner.args(["--steps", &steps.to_string()]);
    }
    if let Some(key) = &args.signing_key {
        // Read here first, so a wrong file fails the launch rather than the learner alone.
        lac_wire::signing::read_signing_key(key)?;
        learner.arg("--signing-key").arg(key);
    }
    let mut children = vec![ChildGuard {
        name: "learner".into(),
        child: learner.spawn().context("cannot start the learner")?,
    }];
    for id in 0..actors {
        let mut actor = Command::new(&exe);
        actor.arg("actor");
        common(&mut actor);
        actor.args(["--id", &id.to_string(), "--connect", &args.listen]);
        if let Some(dir) = &args.record {
            actor
                .arg("--record")
                .arg(dir)
                .args(["--record-every", &args.record_every.to_string()]);
        }
        children.push(ChildGuard {
            name: format!("actor {id}"),
            child: actor
                .spawn()
                .with_context(|| format!("cannot start actor {id}"))?,
        });
    }
    let mut dashboard = if args.no_dashboard {
        None
    } else {
        let mut cmd = Command::new(&exe);
        cmd.arg("dashboard")
            .args(["--parent-pid", &me, "--connect", &args.listen])
            .args(["--run", &cfg.run.name])
            .args(["--listen", &args.dashboard_listen.to_string()]);
        Some(ChildGuard {
            name: "dashboard".into(),
            child: cmd.spawn().context("cannot start the dashboard")?,
        })
    };
    let url = match &dashboard {
        Some(_) => format!("the dashboard on http://{}/", args.dashboard_listen),
        None => "no dashboard (--no-dashboard)".to_owned(),
    };
    eprintln!(
        "lac train: learner on {} with {actors} actor(s); {url}; run directory {} (curve.csv, \
         checkpoints); telemetry on lac/{}/telemetry/** (docs/telemetry.md). Ctrl-C stops \
         everything with a final checkpoint.",
        args.listen,
        dir.display(),
        cfg.run.name
    );
    let mut dashboard_reported = false;
    // The learner ends the run; an actor that dies is reported and the rest go on.
    let mut forwarded = false;
    let learner_status = loop {
        if let Some(status) = children[0].child.try_wait()? {
            break status;
        }
        // A signal that reached only this process (not its group) goes on to the children.
        if stop.load(Ordering::SeqCst) && !forwarded {
            forwarded = true;
            for c in children.iter().chain(&dashboard) {
                terminate(&c.child);
            }
        }
        for c in &mut children[1..] {
            if let Ok(Some(status)) = c.child.try_wait()
                && !status.success()
                && !stop.load(Ordering::SeqCst)
            {
                eprintln!("lac train: {} exited with {status}", c.name);
            }
        }
        if let Some(d) = &mut dashboard
            && !dashboard_reported
            && let Ok(Some(status)) = d.child.try_wait()
        {
            dashboard_reported = true;
            if !stop.load(Ordering::SeqCst) {
                eprintln!("lac train: the dashboard exited with {status}; training goes on");
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    // The learner told the actors to stop, and the dashboard has nothing more to show; give
    // them a moment, then the guards kill the rest.
    if let Some(d) = &dashboard {
        terminate(&d.child);
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    for c in children[1..].iter_mut().chain(&mut dashboard) {
        while Instant::now() < deadline && matches!(c.child.try_wait(), Ok(None)) {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    drop(children);
    drop(dashboard);
    if learner_status.success() {
        Ok(ExitCode::SUCCESS)
    } else {
        bail!("the learner exited with {learner_status}")
    }
}
