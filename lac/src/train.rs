//! `lac train --local`: one process, the simulated environment and the learner together, no
//! transport: the baseline for distributed training and the debugging path. It logs every
//! episode to `episodes.csv`, evaluates the deterministic policy on a fixed seed set every
//! `--eval-every` environment steps into `curve.csv`, and checkpoints into the run directory,
//! beside the record of its config and sessions (`run_record.rs`); with `--select`, it also
//! keeps the policy that validates best (`select.rs`); with `--record`, it writes a sample of
//! its episodes to MCAP (`train_record.rs`).

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use actor::env::{EnvParams, PegInHoleEnv, Scenario};
use anyhow::{Context, Result, bail};
use controller::task::Env as _;
use indicatif::{ProgressBar, ProgressStyle};
use learner::train::learner_file;
use learner::{LearnerParams, Policy, Trainer, evaluate};

use crate::cli::TrainArgs;
use crate::select::Selection;
use crate::train_record::{RecordedEnv, Template};
use crate::{config_file, print, run_record};

/// Runs `lac train`.
pub fn run(args: &TrainArgs, config: Option<&Path>) -> Result<ExitCode> {
    if !args.local {
        return crate::distributed::train(args, config);
    }
    if args.select && !(0.0..=1.0).contains(&args.select_from) {
        bail!(
            "--select-from must be within 0 to 1 (a fraction of the budget), not {}",
            args.select_from
        );
    }
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let seed = args.seed.unwrap_or(cfg.run.seed);
    let dir = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs")
            .join(&cfg.run.name)
            .join(format!("seed-{seed}"))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let params = LearnerParams::from_config(&cfg.sac);
    // Training episodes may have a hole error (`task.train_hole_error_fraction`); the
    // evaluations of the curve are nominal.
    let env = PegInHoleEnv::new(EnvParams::training(&cfg));
    let env = match &args.record {
        Some(rec) => {
            let template = Template::new(rec, args.record_every, &path, &cfg, &env)?;
            RecordedEnv::recording(env, template)
        }
        None => RecordedEnv::plain(env),
    };
    let env_params = EnvParams::from_config(&cfg, Scenario::NOMINAL);
    let resuming = args.resume && learner_file(&dir).exists();
    run_record::begin(&dir, &path, &cfg, seed, resuming)?;
    let mut trainer = if resuming {
        tracing::info!(dir = %dir.display(), "resuming");
        Trainer::resume(env, &params, &dir)?
    } else {
        Trainer::new(env, &params, seed)?
    };
    let budget = args.steps.unwrap_or(params.max_env_steps);
    let mut episodes_csv = csv(
        &dir.join("episodes.csv"),
        "episode,env_steps,steps,return,outcome",
        resuming,
    )?;
    let mut curve_csv = csv(
        &dir.join("curve.csv"),
        "env_steps,updates,wall_s,eval_success_rate,eval_mean_return,eval_mean_steps",
        resuming,
    )?;
    let bar = ProgressBar::new(budget).with_style(
        ProgressStyle::with_template(
            "[{elapsed_precise}] [{bar:30}] {pos}/{len} env steps ({per_sec}) {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_position(trainer.env_steps());
    let started = Instant::now();
    // A resumed run's wall-clock goes on from its curve's last row (the time between that row
    // and the stop is lost), so `wall_s` stays the run's training time.
    let wall_before = if resuming && dir.join("curve.csv").exists() {
        crate::plot::read_curve(&dir)?
            .last()
            .map_or(0.0, |r| r.wall_s)
    } else {
        0.0
    };
    let wall = || wall_before + started.elapsed().as_secs_f64();
    let mut eval_env = PegInHoleEnv::new(env_params);
    let mut selection = if args.select {
        let from = (args.select_from * budget as f64).round() as u64;
        let select_cfg = match &args.select_config {
            Some(file) => {
                let c = lac_wire::config::load(file)?;
                let (want, have) = (
                    trainer.env().spaces(),
                    PegInHoleEnv::new(EnvParams::from_config(&c, Scenario::NOMINAL)).spaces(),
                );
                if want != have {
                    bail!(
                        "--select-config {}: its spaces {have:?} are not the training config's \
                         {want:?}, so the policy cannot run in its scenarios",
                        file.display()
                    );
                }
                c
            }
            None => cfg.clone(),
        };
        let s = Selection::new(
            &select_cfg,
            &dir,
            args.select_episodes,
            args.select_seed,
            from,
            resuming,
        )?;
        Some(s)
    } else {
        None
    };
    let mut next_eval = (trainer.env_steps() / args.eval_every + 1) * args.eval_every;
    let mut last_eval = None;
    let note = |t: &mut Trainer<RecordedEnv>| {
        let (episode, updates) = (t.episodes(), t.learner().updates());
        let warm_up = t.env_steps() < params.warmup_steps;
        t.env_mut().note(episode, updates, warm_up);
    };
    note(&mut trainer);
    // Past the budget, the running episode is finished: checkpoints are taken between episodes.
    while trainer.env_steps() < budget || !trainer.between_episodes() {
        let report = trainer.step()?;
        note(&mut trainer);
        bar.inc(1);
        let Some(episode) = report.episode else {
            continue;
        };
        writeln!(
            episodes_csv,
            "{},{},{},{:.4},{:?}",
            episode.index,
            trainer.env_steps(),
            episode.steps,
            episode.total_reward,
            episode.outcome
        )?;
        if trainer.env_steps() >= next_eval || trainer.env_steps() >= budget {
            next_eval += args.eval_every;
            let mut policy = Policy::from_learner(trainer.learner());
            let e = evaluate(
                &mut eval_env,
                &mut policy,
                args.eval_episodes,
                args.eval_seed,
            )?;
            if let Some(s) = &mut selection
                && s.consider(&mut policy, trainer.env_steps())?
            {
                tracing::info!(env_steps = trainer.env_steps(), "selected");
            }
            let wall_s = wall();
            writeln!(
                curve_csv,
                "{},{},{:.1},{:.4},{:.4},{:.2}",
                trainer.env_steps(),
                trainer.learner().updates(),
                wall_s,
                e.success_rate,
                e.mean_reward,
                e.mean_steps
            )?;
            curve_csv.flush()?;
            episodes_csv.flush()?;
            trainer.save(&dir)?;
            bar.set_message(format!(
                "eval success {:.0} %, return {:.1}",
                100.0 * e.success_rate,
                e.mean_reward
            ));
            tracing::info!(
                env_steps = trainer.env_steps(),
                success = e.success_rate,
                mean_return = e.mean_reward,
                "evaluation"
            );
            last_eval = Some(e);
        }
    }
    bar.finish();
    trainer.save(&dir)?;
    let mut summary = String::new();
    write!(
        summary,
        "{}",
        serde_json::json!({
            "dir": dir.display().to_string(),
            "env_steps": trainer.env_steps(),
            "updates": trainer.learner().updates(),
            "episodes": trainer.episodes(),
            "wall_s": wall(),
            "eval_success_rate": last_eval.map(|e| e.success_rate),
            "eval_mean_return": last_eval.map(|e| e.mean_reward),
            "selected_env_steps": selection.as_ref().and_then(Selection::selected_at),
            "recorded_episodes": args.record.as_ref().map(|_| trainer.env().recorded().len()),
        })
    )?;
    print(format_args!("{summary}"))?;
    Ok(ExitCode::SUCCESS)
}

/// Opens a CSV file for appending when resuming, or creates it with its header.
fn csv(path: &Path, header: &str, append: bool) -> Result<std::io::BufWriter<std::fs::File>> {
    let exists = path.exists();
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(append)
        .write(true)
        .truncate(!append)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    if !(append && exists) {
        writeln!(w, "{header}")?;
    }
    Ok(w)
}
