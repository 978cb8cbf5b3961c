//! `lac bench`: timed runs of a component beside a baseline measured in the same command.

use std::process::ExitCode;
use std::time::Instant;

use actor::env::{EnvParams, PegInHoleEnv, Scenario};
use actor::params::SceneParams;
use actor::scripted::ScriptedPolicy;
use actor::sim::Scene;
use anyhow::{Context, Result};
use controller::action::ResidualAxes;
use controller::double_loop::{DoubleLoop, Measured};
use controller::grasp::GraspDecomposition;
use controller::se3::Wrench;
use controller::task::Env;
use nalgebra::{Isometry3, Vector3};

use crate::cli::{BenchArgs, BenchTarget};
use crate::{config_file, print};

/// Runs the benchmark `args.target`.
pub fn run(args: &BenchArgs, config: Option<&std::path::Path>) -> Result<ExitCode> {
    match args.target {
        BenchTarget::Controller => controller(args, config),
        BenchTarget::Env => env(args, config),
        BenchTarget::Learner => learner(args, config),
        BenchTarget::Transport => crate::bench_transport::run(args, config),
        BenchTarget::Bridge => crate::bench_bridge::run(args, config),
    }
}

/// Percentile `p` (0-100) of sorted samples.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i]
}

/// Times `f` once per sample and returns the sorted per-call times in microseconds.
fn time_each(samples: usize, mut f: impl FnMut(usize)) -> Vec<f64> {
    let mut t = Vec::with_capacity(samples);
    for i in 0..samples {
        let start = Instant::now();
        f(i);
        t.push(start.elapsed().as_secs_f64() * 1e6);
    }
    t.sort_by(f64::total_cmp);
    t
}

/// `lac bench controller`: the double-loop step for both arms in closed loop (the joint targets
/// fed back as the next measurement, the object chasing a target circling 3 cm around the task's
/// centre under an environment force), and the closed-form IK it uses against damped least
/// squares, the generic baseline, on the same poses warm-started from the previous joints.
fn controller(args: &BenchArgs, config: Option<&std::path::Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let layout = lac_wire::setup::layout(&cfg);
    let params = lac_wire::setup::double_loop_params(&cfg);
    let c = cfg.task.target_center;
    let object = Isometry3::translation(c[0], c[1], c[2]);
    // The target circles 3 cm around the centre every 4 s, so the arms never settle.
    let target = |k: usize| {
        let phase = std::f64::consts::TAU * k as f64 / 80.0;
        Isometry3::translation(c[0] + 0.03 * phase.cos(), c[1] + 0.03 * phase.sin(), c[2])
    };
    let mut q = layout
        .joints_for(&object)
        .context("the layout cannot hold the peg at task.target_center")?;
    let mut dl = DoubleLoop::new(layout.chain(), params, &object);
    let grasp = GraspDecomposition::at_pose(&object, &dl.chain().grasp);
    let hold = grasp.shared(&Wrench::new(
        -params.object.gravity * params.object.mass,
        Vector3::zeros(),
    ));
    let action = vec![0.3; params.actions.dim()];
    let steps = args.steps.unwrap_or(20_000).max(100);
    let mut poses = Vec::with_capacity(steps);
    let mut seeds = Vec::with_capacity(steps);
    let step_us = time_each(steps, |i| {
        if i % params.substeps == 0 {
            let pose = dl.chain().object_from_joints(&q).pose;
            dl.set_action(
                &target(i / params.substeps),
                &pose,
                &action,
                ResidualAxes::Full,
            )
            .expect("valid action");
        }
        let m = Measured {
            q,
            wrist: hold,
            env: Wrench::new(Vector3::new(1.0, -0.5, 2.0), Vector3::zeros()),
        };
        let out = dl.step(&m).expect("the bench stays reachable");
        seeds.push(q[0]);
        poses.push(out.ee_commanded[0]);
        q = out.q_target;
    });
    let arm = dl.chain().arms[0];
    let closed_us = time_each(steps, |i| {
        std::hint::black_box(
            arm.inverse_nearest(&poses[i], &seeds[i])
                .expect("reachable"),
        );
    });
    let iterative_us = time_each(steps, |i| {
        std::hint::black_box(
            arm.inverse_iterative(&poses[i], &seeds[i], 100)
                .expect("converges from the previous joints"),
        );
    });
    let step_p50 = percentile(&step_us, 50.0);
    let step_p99 = percentile(&step_us, 99.0);
    let closed = percentile(&closed_us, 50.0);
    let iterative = percentile(&iterative_us, 50.0);
    let period_us = params.dt * 1e6;
    let report = serde_json::json!({
        "target": "controller",
        "steps": steps,
        "double_loop_step_us_p50": step_p50,
        "double_loop_step_us_p99": step_p99,
        "period_us": period_us,
        "period_fraction_p99": step_p99 / period_us,
        "ik_closed_form_us_p50": closed,
        "ik_iterative_us_p50": iterative,
        "ik_speedup_vs_iterative": iterative / closed,
    });
    if args.json {
        print(format_args!("{report}"))?;
    } else {
        print(format_args!(
            "double-loop step, both arms, IK included: p50 {step_p50:.2} µs, p99 {step_p99:.2} µs \
             ({:.2} % of the {period_us:.0} µs period at p99)\n\
             one arm's IK: closed form {closed:.2} µs, damped least squares {iterative:.2} µs \
             (closed form {:.1}x faster)",
            100.0 * step_p99 / period_us,
            iterative / closed
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `lac bench env`: high-level environment steps per second with the scripted policy on the
/// nominal task, one thread, timing `step` only (resets are reported apart), beside the
/// baseline of the bare physics scene stepped the same number of low-level steps with its joint
/// targets held, so the ratio is what the controller, the sensors and the episode logic cost.
fn env(args: &BenchArgs, config: Option<&std::path::Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let params = EnvParams::from_config(&cfg, Scenario::NOMINAL);
    let substeps = params.control.substeps;
    let policy = ScriptedPolicy::from_config(&cfg);
    let mut env = PegInHoleEnv::new(params.clone());
    let target = args.steps.unwrap_or(2_000).max(50);
    let (mut steps, mut episodes) = (0usize, 0u64);
    let (mut step_s, mut reset_s) = (0.0f64, 0.0f64);
    while steps < target {
        let start = Instant::now();
        let mut obs = env.reset(episodes)?;
        reset_s += start.elapsed().as_secs_f64();
        episodes += 1;
        loop {
            let start = Instant::now();
            let (next, info) = env.step(policy.act(&obs))?;
            step_s += start.elapsed().as_secs_f64();
            steps += 1;
            if info.terminated || info.truncated || steps >= target {
                break;
            }
            obs = next;
        }
    }
    let env_steps_per_s = steps as f64 / step_s;
    let physics_steps_per_s = env_steps_per_s * substeps as f64;

    // Baseline: the bare scene, the peg held in the air, as many low-level steps.
    let scene_params = SceneParams::from_config(&cfg);
    let hole = nalgebra::Isometry3::translation(
        params.target_center.x,
        params.target_center.y,
        params.target_center.z - 0.2,
    );
    let mut scene = Scene::new(&scene_params, &params.start_pose(), &hole, 0)?;
    let low = steps * substeps;
    let start = Instant::now();
    for _ in 0..low {
        scene.step()?;
    }
    let scene_steps_per_s = low as f64 / start.elapsed().as_secs_f64();
    let report = serde_json::json!({
        "target": "env",
        "high_level_steps": steps,
        "episodes": episodes,
        "env_steps_per_s": env_steps_per_s,
        "physics_steps_per_s": physics_steps_per_s,
        "reset_ms_mean": 1e3 * reset_s / episodes as f64,
        "baseline_scene_steps_per_s": scene_steps_per_s,
        "physics_vs_bare_scene": physics_steps_per_s / scene_steps_per_s,
        "rapier_substeps": scene_params.substeps,
    });
    if args.json {
        print(format_args!("{report}"))?;
    } else {
        print(format_args!(
            "environment, scripted policy, one thread: {env_steps_per_s:.0} high-level steps/s \
             = {physics_steps_per_s:.0} low-level (physics + control) steps/s; reset \
             {:.1} ms\nbare scene, same steps: {scene_steps_per_s:.0} steps/s (the env runs \
             at {:.2} of it)",
            1e3 * reset_s / episodes as f64,
            physics_steps_per_s / scene_steps_per_s
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `lac bench learner`: LAC updates per second (SAC, LSTM encoder, the task's shapes, Table I
/// sizes, one thread unless `--threads`), beside PyTorch on the identical update in the same run
/// when a Python with torch is found (`$LAC_TORCH_PYTHON`, `bench/.venv`, or `python3`; see
/// `bench/setup_torch.sh`), the two alternating in `--rounds` rounds; with the roofline of the
/// update (its products' FLOPs against the FMA peak measured before each round).
fn learner(args: &BenchArgs, config: Option<&std::path::Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let mut params = learner::LearnerParams::from_config(&cfg.sac);
    params.threads = args.threads.unwrap_or(1);
    // Every measured update is a whole one: no critic-only burn-in updates.
    params.critic_burn_in = 0;
    let mut spaces = PegInHoleEnv::new(EnvParams::from_config(&cfg, Scenario::NOMINAL)).spaces();
    if let Some(steps) = args.force_steps {
        anyhow::ensure!(
            (1..=1000).contains(&steps),
            "--force-steps: {steps} is outside 1..=1000"
        );
        spaces.force_steps = steps;
    }
    let seconds = args.seconds.unwrap_or(10.0);
    let comparison = learner::bench::compare(&params, spaces, seconds, args.rounds.unwrap_or(5))?;
    let mut report = comparison.to_json();
    report["target"] = "learner".into();
    report["batch_size"] = params.batch_size.into();
    report["force_steps"] = spaces.force_steps.into();
    if args.json {
        print(format_args!("{report}"))?;
    } else {
        print(format_args!("{}", serde_json::to_string_pretty(&report)?))?;
    }
    Ok(ExitCode::SUCCESS)
}
