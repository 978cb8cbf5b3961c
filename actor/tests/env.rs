//! Tests of the peg-in-hole environment: the scripted policy inserts, resets are deterministic,
//! bad actions are refused or clipped, episodes end as the task says, a peg on the rim is not
//! kicked past F_max, and the peg feels no force before it touches the hole.

use actor::EnvError;
use actor::env::{
    EnvParams, FORCE_CHANNELS, FORCE_SCALE, MOTION_DIM, MOTION_SCALE, MountChoice, PegInHoleEnv,
    Scenario,
};
use actor::scripted::ScriptedPolicy;
use controller::ControlError;
use controller::task::{Env, Outcome, StepInfo};

fn config() -> lac_wire::config::Config {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml");
    lac_wire::config::load(path.as_ref()).expect("the shipped config loads")
}

fn env(scenario: Scenario) -> (PegInHoleEnv, ScriptedPolicy) {
    let cfg = config();
    (
        PegInHoleEnv::new(EnvParams::from_config(&cfg, scenario)),
        ScriptedPolicy::from_config(&cfg),
    )
}

/// Runs the scripted policy from `seed` to the episode's end; every step's info.
fn run(env: &mut PegInHoleEnv, policy: &ScriptedPolicy, seed: u64) -> Vec<StepInfo> {
    let mut obs = env.reset(seed).expect("reset");
    let mut infos = Vec::new();
    loop {
        let (next, info) = env.step(policy.act(&obs)).expect("step");
        obs = next;
        infos.push(info);
        if info.terminated || info.truncated {
            return infos;
        }
    }
}

#[test]
fn scripted_policy_inserts_on_the_nominal_scene() {
    let (mut env, policy) = env(Scenario::NOMINAL);
    for seed in [0, 1, 2] {
        let infos = run(&mut env, &policy, seed);
        let last = infos.last().expect("a step");
        let peak = infos.iter().map(|i| i.max_force).fold(0.0, f64::max);
        println!(
            "seed {seed}: {:?} after {} steps, depth {:.1} mm, reward {:.1}, peak |F_env| {peak:.2} N",
            last.outcome,
            infos.len(),
            last.depth * 1e3,
            last.reward
        );
        assert_eq!(last.outcome, Outcome::Success, "seed {seed}");
        assert!(last.depth >= env.params().task.insertion_depth);
        assert!(last.reward > env.params().reward.success_bonus);
        assert!(peak < env.params().task.f_max);
    }
}

#[test]
fn spaces_match_the_observations() {
    let (mut env, policy) = env(Scenario::NOMINAL);
    let spaces = env.spaces();
    assert_eq!(spaces.motion_dim, MOTION_DIM);
    assert_eq!(
        (spaces.force_steps, spaces.force_channels),
        (25, FORCE_CHANNELS)
    );
    assert_eq!(spaces.action_dim, 9);
    let obs = env.reset(4).expect("reset");
    let (next, _) = env.step(policy.act(&obs)).expect("step");
    for o in [&obs, &next] {
        assert_eq!(o.motion.len(), spaces.motion_dim);
        assert_eq!(o.forces.len(), spaces.force_steps * spaces.force_channels);
        assert!(o.motion.iter().chain(&o.forces).all(|x| x.is_finite()));
    }
    // The error to the goal is what the observation's own poses say, each in its own scale.
    let goal = env.setup().expect("an episode").goal.translation.vector;
    for axis in 0..3 {
        let peg = next.motion[24 + axis] / MOTION_SCALE[24 + axis];
        let error = next.motion[30 + axis] / MOTION_SCALE[30 + axis];
        assert!((error - (goal[axis] - peg)).abs() < 1e-12);
    }
    // The last entry is the time: one step of the episode's 200 taken.
    assert_eq!(obs.motion[MOTION_DIM - 1], 0.0);
    assert_eq!(next.motion[MOTION_DIM - 1], 1.0 / 200.0);
    // Forces come in 10 N: the peg's own F_env entry matches the last history sample.
    let last = &next.forces[next.forces.len() - FORCE_CHANNELS..];
    for axis in 0..3 {
        let f = next.motion[33 + axis] / MOTION_SCALE[33 + axis];
        assert!(
            (f - last[axis] / FORCE_SCALE).abs() < 1e-9,
            "{f} vs {}",
            last[axis]
        );
    }
}

#[test]
fn reset_is_deterministic_whatever_ran_before() {
    let (mut env, policy) = env(Scenario {
        hole_error: true,
        mount: MountChoice::AnyMaterial,
    });
    let trace = |env: &mut PegInHoleEnv| {
        let mut obs = env.reset(7).expect("reset");
        let mut out = vec![obs.clone()];
        for _ in 0..8 {
            let (next, info) = env.step(policy.act(&obs)).expect("step");
            out.push(next.clone());
            assert_eq!(info.outcome, Outcome::Running);
            obs = next;
        }
        out
    };
    let first = trace(&mut env);
    run(&mut env, &policy, 3);
    let again = trace(&mut env);
    assert_eq!(first, again);
    let (mut fresh, _) = self::env(Scenario {
        hole_error: true,
        mount: MountChoice::AnyMaterial,
    });
    assert_eq!(first, trace(&mut fresh));
    // Another seed is another episode.
    assert_ne!(env.reset(8).expect("reset"), first[0]);
}

#[test]
fn training_episodes_get_the_hole_error_in_the_configured_fraction() {
    let errors = |cfg: &lac_wire::config::Config, seeds: std::ops::Range<u64>| -> Vec<f64> {
        let mut env = PegInHoleEnv::new(EnvParams::training(cfg));
        seeds
            .map(|seed| {
                env.reset(seed).expect("reset");
                env.setup().expect("an episode").hole_error.norm()
            })
            .collect()
    };
    let mut cfg = config();
    assert_eq!(
        EnvParams::training(&cfg),
        EnvParams::from_config(&cfg, Scenario::NOMINAL),
        "the shipped config trains on the nominal task, as the paper does"
    );
    cfg.task.train_hole_error_fraction = 0.5;
    let drawn = errors(&cfg, 0..40);
    let off = drawn.iter().filter(|e| **e > 0.0).count();
    assert!(
        (12..=28).contains(&off),
        "{off} of 40 episodes off: {drawn:?}"
    );
    for e in drawn.iter().filter(|e| **e > 0.0) {
        assert!(
            (1e-3..=5e-3).contains(e),
            "an error within task.hole_error_mm: {e}"
        );
    }
    assert_eq!(
        drawn,
        errors(&cfg, 0..40),
        "the same seeds draw the same episodes"
    );
    cfg.task.train_hole_error_fraction = 1.0;
    let always = errors(&cfg, 0..10);
    let mut test = PegInHoleEnv::new(EnvParams::from_config(
        &cfg,
        Scenario {
            hole_error: true,
            mount: MountChoice::Default,
        },
    ));
    let tested: Vec<f64> = (0..10)
        .map(|seed| {
            test.reset(seed).expect("reset");
            test.setup().expect("an episode").hole_error.norm()
        })
        .collect();
    assert_eq!(
        always, tested,
        "a fraction of 1 is the test scenario's draws"
    );
}

#[test]
fn non_finite_action_is_refused_and_changes_nothing() {
    let (mut env, policy) = env(Scenario::NOMINAL);
    let obs = env.reset(5).expect("reset");
    let mut bad = policy.act(&obs).to_vec();
    bad[1] = f64::NAN;
    let err = env.step(&bad).expect_err("NaN is refused");
    assert!(
        matches!(err, EnvError::Control(ControlError::NonFinite { .. })),
        "{err}"
    );
    let short = env.step(&bad[..3]).expect_err("a short action is refused");
    assert!(
        matches!(short, EnvError::Control(ControlError::ActionShape { .. })),
        "{short}"
    );
    let after = env.step(policy.act(&obs)).expect("the episode goes on");

    let (mut clean, _) = self::env(Scenario::NOMINAL);
    let obs = clean.reset(5).expect("reset");
    assert_eq!(after, clean.step(policy.act(&obs)).expect("step"));
}

#[test]
fn out_of_range_actions_are_clipped_and_counted() {
    let (mut env, policy) = env(Scenario::NOMINAL);
    let obs = env.reset(6).expect("reset");
    let mut wild = policy.act(&obs).to_vec();
    wild[0] = 3.0;
    wild[4] = -7.5;
    let (_, info) = env.step(&wild).expect("clipped, not refused");
    assert_eq!(info.clipped, 2);
    let (_, info) = env.step(policy.act(&obs)).expect("step");
    assert_eq!(info.clipped, 0);
}

#[test]
fn episodes_end_as_the_task_says() {
    let cfg = config();
    let policy = ScriptedPolicy::from_config(&cfg);
    let mut params = EnvParams::from_config(&cfg, Scenario::NOMINAL);
    params.task.episode_steps = 3;
    let mut short = PegInHoleEnv::new(params);
    assert!(matches!(short.step(&[0.0; 9]), Err(EnvError::NotRunning)));
    let infos = run(&mut short, &policy, 0);
    assert_eq!(infos.len(), 3);
    let last = infos[2];
    assert!(last.truncated && !last.terminated);
    assert_eq!(last.outcome, Outcome::TimeLimit);
    assert!(matches!(short.step(&[0.0; 9]), Err(EnvError::NotRunning)));

    // With the hole 3-5 mm off (the scenario draws 1-5 mm), the paper's planner (no search)
    // lands on the rim and presses there, below the force limit, until the time runs out.
    let cfg = config();
    let hole_error = Scenario {
        hole_error: true,
        mount: MountChoice::Default,
    };
    let mut env = PegInHoleEnv::new(EnvParams::from_config(&cfg, hole_error));
    let seed = (0..)
        .find(|&seed| {
            env.reset(seed).expect("reset");
            env.setup().expect("an episode").hole_error.norm() > 3e-3
        })
        .expect("a large error is drawn");
    let infos = run(&mut env, &policy, seed);
    let last = infos.last().expect("a step");
    let error = env.setup().expect("an episode").hole_error.norm();
    let press = infos.iter().map(|i| i.max_force).fold(0.0, f64::max);
    let deepest = infos.iter().map(|i| i.depth).fold(f64::MIN, f64::max);
    println!(
        "hole error {:.2} mm: {:?}, pressing at up to {press:.1} N, deepest {:.2} mm",
        error * 1e3,
        last.outcome,
        deepest * 1e3,
    );
    assert!(error <= 5e-3);
    assert_eq!(last.outcome, Outcome::TimeLimit);
    assert!(last.truncated && !last.terminated);
    assert!(
        deepest < 1e-3,
        "the peg stays on the rim, not {deepest} m down"
    );
    assert!(press > 1.0 && press < env.params().task.f_max, "{press} N");

    // Below that press, the force limit ends the same episode, with the unsafe penalty.
    let mut params = EnvParams::from_config(&cfg, hole_error);
    params.task.f_max = 0.5 * press;
    let mut strict = PegInHoleEnv::new(params);
    let infos = run(&mut strict, &policy, seed);
    let last = infos.last().expect("a step");
    assert_eq!(last.outcome, Outcome::ForceLimit);
    assert!(last.terminated && last.max_force > strict.params().task.f_max);
    assert_eq!(last.reward, strict.params().reward.unsafe_penalty);
}

#[test]
fn a_peg_pressed_on_the_rim_of_a_hole_off_by_1_to_5_mm_is_not_kicked_past_f_max() {
    // Parry's cylinder-cuboid contacts once gave a peg resting on the rim (or entering the
    // mouth) a contact as deep as its overhang, which kicked the block past F_max in half of
    // these episodes (`actor::sim`'s module docs). The paper's planner presses on the rim
    // well below F_max, so every episode must end in success or at the time limit.
    let (mut env, policy) = env(Scenario {
        hole_error: true,
        mount: MountChoice::Default,
    });
    let f_max = env.params().task.f_max;
    for seed in 1_000_000..1_000_010 {
        let infos = run(&mut env, &policy, seed);
        let last = infos.last().expect("a step");
        let peak = infos.iter().map(|i| i.max_force).fold(0.0, f64::max);
        println!("seed {seed}: {:?} at up to {peak:.1} N", last.outcome);
        assert!(
            matches!(last.outcome, Outcome::Success | Outcome::TimeLimit),
            "seed {seed}: {:?} at {peak:.1} N",
            last.outcome
        );
        assert!(peak < f_max, "seed {seed}: {peak} N");
    }
}

#[test]
fn peg_feels_no_force_while_above_the_rim() {
    // With rapier's default 2 cm prediction distance these hole-error episodes kicked the peg
    // with 20-100 N while its tip hovered 2-7 mm above the mouth (see `SceneParams`).
    let (mut env, policy) = env(Scenario {
        hole_error: true,
        mount: MountChoice::AnyMaterial,
    });
    for seed in [1, 5, 8, 11] {
        let mut obs = env.reset(seed).expect("reset");
        let height = |env: &PegInHoleEnv| {
            let s = env.scene().expect("an episode");
            (s.tip_position() - s.hole_pose().translation.vector).z
        };
        loop {
            let before = height(&env);
            let (next, info) = env.step(policy.act(&obs)).expect("step");
            obs = next;
            // The tip stayed above the mouth all step (it moves at most 5 mm a step).
            let after = height(&env);
            if before > 0.002 && after > 0.001 {
                let height = after;
                assert!(
                    info.max_force < 1.0,
                    "seed {seed}: {} N with the tip {} mm above the mouth",
                    info.max_force,
                    height * 1e3
                );
            }
            if info.terminated || info.truncated {
                break;
            }
        }
    }
}

#[test]
fn a_pose_beyond_the_arms_ends_the_episode_as_a_safety_stop() {
    // A hole over arm 0's base: the planner drives the object out of the arms' reach, which
    // ends the episode as a safety stop (a learned policy once ended a whole training run this
    // way, with an inverse-kinematics error).
    let mut params = EnvParams::from_config(&config(), Scenario::NOMINAL);
    params.target_box = nalgebra::Vector3::new(2.0, 0.0, 0.0);
    let mut env = PegInHoleEnv::new(params);
    let seed = (0..)
        .find(|&seed| {
            env.reset(seed).expect("reset");
            env.setup().expect("an episode").goal.translation.x < -0.6
        })
        .expect("a far target is drawn");
    env.reset(seed).expect("reset");
    let zero = vec![0.0; 9];
    let mut last = None;
    for _ in 0..200 {
        let (obs, info) = env.step(&zero).expect("a step, not an error");
        assert!(obs.motion.iter().chain(&obs.forces).all(|x| x.is_finite()));
        last = Some(info);
        if info.terminated || info.truncated {
            break;
        }
    }
    let last = last.expect("a step");
    println!("hole out of reach: {:?}", last.outcome);
    assert_eq!(last.outcome, Outcome::Unreachable);
    assert!(last.terminated && last.outcome.is_unsafe());
    assert_eq!(last.reward, env.params().reward.unsafe_penalty);
    assert!(env.step(&zero).is_err(), "the episode is over");
}

#[test]
fn a_trace_keeps_every_low_level_sample_and_matches_the_force_history() {
    let (mut env, policy) = env(Scenario::NOMINAL);
    env.reset(3).expect("reset");
    assert!(env.trace().is_empty(), "tracing is off by default");
    env.set_tracing(true);
    let mut obs = env.reset(3).expect("reset");
    assert_eq!(env.trace().len(), 1, "the reset's settled state");
    assert_eq!(env.trace()[0].t_s, 0.0);
    let substeps = env.params().control.substeps;
    let dt = env.params().control.dt;
    let mut last_t = 0.0;
    for step in 0..40 {
        let (next, info) = env.step(policy.act(&obs)).expect("step");
        let trace = env.trace();
        assert_eq!(trace.len(), substeps, "step {step}");
        for (k, s) in trace.iter().enumerate() {
            // The force history is the trace's F_env, sample for sample.
            let f = &next.forces[k * FORCE_CHANNELS..(k + 1) * FORCE_CHANNELS];
            for (axis, &fk) in f.iter().enumerate() {
                assert_eq!(
                    fk,
                    s.f_env.force[axis] * FORCE_SCALE,
                    "step {step} sample {k}"
                );
            }
            assert!(
                (s.t_s - last_t - dt).abs() < 1e-9,
                "{} after {last_t}",
                s.t_s
            );
            last_t = s.t_s;
            assert!(s.impedance.is_some(), "LAC sets the outer impedance");
        }
        assert_eq!(trace.last().map(|s| s.depth), Some(info.depth));
        obs = next;
        if info.terminated || info.truncated {
            break;
        }
    }
    env.set_tracing(false);
    env.reset(3).expect("reset");
    assert!(env.trace().is_empty());
}

/// Runs seed `seed` with the planner plus a constant lateral residual `a_y`; the outcome and
/// the lowest height of the tip above the mouth over the episode, m.
fn run_with_bias(env: &mut PegInHoleEnv, seed: u64, a_y: f64) -> (Outcome, f64) {
    env.reset(seed).expect("reset");
    let mouth = env.setup().expect("an episode").hole.translation.z;
    let mut action = vec![0.0; env.spaces().action_dim];
    action[1] = a_y;
    let mut lowest = f64::INFINITY;
    loop {
        let (_, info) = env.step(&action).expect("step");
        let tip = env.scene().expect("a scene").tip_position();
        lowest = lowest.min(tip.z - mouth);
        if info.terminated || info.truncated {
            return (info.outcome, lowest);
        }
    }
}

#[test]
fn the_planner_funnels_a_biased_peg_down_as_its_bias_shrinks() {
    // A residual's constant lateral bias b holds the peg off the axis by about
    // b x max_step / planner_kp. Over the hole the planner's height falls with that distance
    // (a funnel, not a gate that latches at 1 mm): the smaller the bias, the lower the peg, so a
    // critic sees a reward that grows as the bias shrinks, and a small one still inserts.
    let (mut env, _) = env(Scenario::NOMINAL);
    let seed = 5;
    let mut heights = Vec::new();
    for a_y in [0.5, 0.3, 0.22] {
        let (outcome, lowest) = run_with_bias(&mut env, seed, a_y);
        println!(
            "a_y {a_y}: {outcome:?}, tip at least {:.2} mm above the mouth",
            lowest * 1e3
        );
        assert_eq!(
            outcome,
            Outcome::TimeLimit,
            "a_y {a_y} holds the peg off the axis"
        );
        heights.push(lowest);
    }
    assert!(
        heights[0] > 0.008,
        "far off the axis the peg stays at the approach height"
    );
    assert!(
        heights.windows(2).all(|h| h[1] < h[0] - 1e-3),
        "the peg hovers lower as the bias shrinks: {heights:?}"
    );
    let (outcome, _) = run_with_bias(&mut env, seed, 0.05);
    assert_eq!(outcome, Outcome::Success, "a small bias still inserts");
}

#[test]
fn the_planners_search_finds_holes_the_papers_planner_lands_beside() {
    // Two of `lac eval`'s hole-error episodes, the hole 2.5 and 3.4 mm off: the paper's planner
    // (lac.toml) pushes on the face until the time or the force limit; the search
    // (lac-search.toml) slides the peg off the face and into the hole.
    let search = {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac-search.toml");
        lac_wire::config::load(path.as_ref()).expect("the shipped config loads")
    };
    let scenario = Scenario {
        hole_error: true,
        mount: MountChoice::Default,
    };
    let (mut plain, policy) = env(scenario);
    let mut searching = PegInHoleEnv::new(EnvParams::from_config(&search, scenario));
    for seed in [1_000_004, 1_000_012] {
        let without = run(&mut plain, &policy, seed);
        let with = run(&mut searching, &policy, seed);
        let error = searching.setup().expect("an episode").hole_error.norm();
        let (a, b) = (
            without.last().expect("a step"),
            with.last().expect("a step"),
        );
        println!(
            "seed {seed}, hole {:.2} mm off: {:?} after {} steps without the search, {:?} after {} with it",
            error * 1e3,
            a.outcome,
            without.len(),
            b.outcome,
            with.len()
        );
        assert!(error > 2e-3, "seed {seed}: the hole is only {error} m off");
        assert_ne!(a.outcome, Outcome::Success, "seed {seed}");
        assert_eq!(b.outcome, Outcome::Success, "seed {seed}");
        assert!(b.max_force < searching.params().task.f_max);
    }
}

#[test]
fn training_draws_the_mount_log_uniformly_from_its_ranges() {
    let mut cfg = config();
    cfg.sim.train_mount_stiffness = [5e3, 1e5];
    cfg.sim.train_mount_damping = [50.0, 2000.0];
    let params = EnvParams::training(&cfg);
    assert!(params.mount_ranges.is_some());
    let mut env = PegInHoleEnv::new(params);
    let mounts: Vec<(f64, f64)> = (0..40)
        .map(|seed| {
            env.reset(seed).expect("reset");
            let m = env.setup().expect("an episode").mount;
            (m.stiffness, m.damping)
        })
        .collect();
    for (k, b) in &mounts {
        assert!(
            (5e3..=1e5).contains(k) && (50.0..=2000.0).contains(b),
            "{k} {b}"
        );
    }
    // Log-uniform: about half of the draws below each range's geometric middle.
    let below_k = mounts
        .iter()
        .filter(|(k, _)| *k < (5e3f64 * 1e5).sqrt())
        .count();
    let below_b = mounts
        .iter()
        .filter(|(_, b)| *b < (50.0f64 * 2000.0).sqrt())
        .count();
    assert!((10..=30).contains(&below_k), "{below_k} of 40: {mounts:?}");
    assert!((10..=30).contains(&below_b), "{below_b} of 40: {mounts:?}");
    // The test scenarios never draw: the nominal one keeps the default mount.
    let mut nominal = PegInHoleEnv::new(EnvParams::from_config(&cfg, Scenario::NOMINAL));
    nominal.reset(3).expect("reset");
    let m = nominal.setup().expect("an episode").mount;
    assert_eq!((m.stiffness, m.damping), (2e4, 200.0));
}

#[test]
fn a_corner_fraction_puts_that_share_of_training_mounts_on_the_ranges_corners() {
    let mut cfg = config();
    cfg.sim.train_mount_stiffness = [5e3, 1e5];
    cfg.sim.train_mount_damping = [50.0, 2000.0];
    let draws = |cfg: &lac_wire::config::Config| -> Vec<(f64, f64)> {
        let ranges = EnvParams::training(cfg).mount_ranges.expect("ranges");
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(11);
        (0..400)
            .map(|_| {
                let m = ranges.draw(&mut rng);
                (m.stiffness, m.damping)
            })
            .collect()
    };
    let corners = [(5e3, 50.0), (1e5, 50.0), (5e3, 2000.0), (1e5, 2000.0)];
    let plain = draws(&cfg);
    assert!(plain.iter().all(|m| !corners.contains(m)), "{plain:?}");

    cfg.sim.train_mount_corner_fraction = 1.0;
    let all = draws(&cfg);
    for corner in &corners {
        let n = all.iter().filter(|m| *m == corner).count();
        // 100 expected of 400; a binomial's 4.5 standard deviations either side.
        assert!((55..=145).contains(&n), "{corner:?} drawn {n} times of 400");
    }
    assert_eq!(all.iter().filter(|m| corners.contains(m)).count(), 400);

    cfg.sim.train_mount_corner_fraction = 0.25;
    let some = draws(&cfg);
    let n = some.iter().filter(|m| corners.contains(m)).count();
    assert!(
        (60..=140).contains(&n),
        "{n} corners of 400 at a fraction of 0.25"
    );
    for (k, b) in &some {
        assert!(
            (5e3..=1e5).contains(k) && (50.0..=2000.0).contains(b),
            "{k} {b}"
        );
    }

    // Episodes draw through the same ranges: a reset's mount is a corner too.
    cfg.sim.train_mount_corner_fraction = 1.0;
    let mut env = PegInHoleEnv::new(EnvParams::training(&cfg));
    env.reset(5).expect("reset");
    let m = env.setup().expect("an episode").mount;
    assert!(corners.contains(&(m.stiffness, m.damping)), "{m:?}");
}

#[test]
fn f_env_from_the_wrists_is_zero_at_rest_and_the_pegs_inertia_in_free_motion() {
    let mut cfg = config();
    cfg.sim.env_force = lac_wire::config::EnvForce::Wrists;
    let policy = ScriptedPolicy::from_config(&cfg);
    let mut env = PegInHoleEnv::new(EnvParams::from_config(&cfg, Scenario::NOMINAL));
    env.set_tracing(true);
    let (mass, dt) = (cfg.sim.peg_mass, cfg.sim.dt);
    let tip = nalgebra::Point3::from(env.params().scene.peg.tip());
    for seed in [2, 7] {
        let mut obs = env.reset(seed).expect("reset");
        // The settled hold: the wrists carry the peg's weight, nothing else.
        let rest = env.trace()[0].f_env.force.norm();
        assert!(rest < 0.05, "seed {seed}: {rest} N at rest");
        let mut samples = env.trace().to_vec();
        let outcome = loop {
            let (next, info) = env.step(policy.act(&obs)).expect("step");
            obs = next;
            samples.extend_from_slice(env.trace());
            if info.terminated || info.truncated {
                break info.outcome;
            }
        };
        assert_eq!(outcome, Outcome::Success, "seed {seed}");
        // Above the mouth nothing touches the peg: the estimate, which neglects the object's
        // inertial wrench, reads -m·a, with a from the peg's positions (the wrists' wrenches
        // average over the step that ends at a sample).
        let mut worst: f64 = 0.0;
        let mut peak: f64 = 0.0;
        for w in samples.windows(3) {
            let above = w
                .iter()
                .all(|s| (s.peg * tip).z - s.hole.translation.vector.z > 0.003);
            if !above {
                continue;
            }
            let p: Vec<_> = w.iter().map(|s| s.peg.translation.vector).collect();
            let accel: nalgebra::Vector3<f64> = (p[2] - 2.0 * p[1] + p[0]) / (dt * dt);
            let f = w[2].f_env.force;
            worst = worst.max((f + mass * accel).norm());
            peak = peak.max(f.norm());
        }
        // Measured: the estimate peaks at 4.5 N of inertia and matches -m·a within 0.61 N.
        assert!(peak > 1.0, "seed {seed}: the peg accelerates, {peak} N");
        assert!(
            worst < 1.0,
            "seed {seed}: {worst} N off -m·a (peak {peak} N)"
        );
    }
}
