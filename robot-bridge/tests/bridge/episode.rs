//! The bridge end to end on the coupled emulator: two emulated UR5e controllers on 127.0.0.2 and
//! 127.0.0.3 over one rapier scene, the bridge's two RTDE links, its servo program on each
//! script port, the control loop at 500 Hz with a policy at 20 Hz. A fresh policy's mean action
//! is a small residual on the planner, which inserts the peg on the nominal task, so an episode
//! must succeed; the F_env the bridge estimates from the wrists must match the scene's exact
//! contact force; a policy hot-swapped mid-episode takes over while bad messages are refused;
//! an emulator shut down mid-episode stops the bridge with the arm's error, and the other
//! controller's watchdog stops its program.

use crate::support::{fresh_policy, shipped_env};
use actor::env::EnvParams;
use controller::task::Outcome;
use lac_wire::signing::SigningKey;
use learner::service::weights_message;
use robot_bridge::client::ClientConfig;
use robot_bridge::control::{ControlParams, CycleRecord};
use robot_bridge::emulator::coupled::{CoupledPair, CoupledView};
use robot_bridge::emulator::{Emulator, EmulatorConfig, RuntimeState};
use robot_bridge::hotswap::{WeightsCheck, swap_channel};
use robot_bridge::link::{Dashboard, Link, LinkError};
use robot_bridge::run::{CycleTiming, RunError, RunOptions, run_episode};
use robot_bridge::safety::Decision;
use std::net::Ipv4Addr;
use std::sync::mpsc;
use std::time::Duration;

/// Both controllers over one scene, powered up through their dashboards, and the bridge's links.
struct Rig {
    view: CoupledView,
    emulators: Vec<Emulator>,
    links: [Link; 2],
}

fn rig(env: &EnvParams) -> Rig {
    let object = env.start_pose();
    let hole = env.nominal_mouth(&env.target_center);
    let configs =
        [Ipv4Addr::new(127, 0, 0, 2), Ipv4Addr::new(127, 0, 0, 3)].map(EmulatorConfig::on_loopback);
    let CoupledPair { view, emulators } =
        CoupledPair::start(&env.scene, &object, &hole, 3, configs).expect("both controllers");
    for e in &emulators {
        let mut dashboard = Dashboard::connect(e.dashboard_addr(), Duration::from_secs(2)).unwrap();
        dashboard
            .power_up()
            .expect("the dashboard powers the arm up");
    }
    let links = [0, 1].map(|arm| {
        Link::connect(emulators[arm].arm_addrs(), client_config()).expect("the link connects")
    });
    Rig {
        view,
        emulators: emulators.into(),
        links,
    }
}

/// The freshness limit in these tests, s. The shipped 50 ms is the safety tests' to check;
/// here the host's preemption must not end an episode (a 55 ms stall tripped 50 ms in CI).
const TEST_MAX_STATE_AGE: f64 = 1.0;

/// Reads time out at the freshness limit.
fn client_config() -> ClientConfig {
    ClientConfig {
        read_timeout: Duration::from_secs_f64(TEST_MAX_STATE_AGE),
        ..ClientConfig::default()
    }
}

/// F_max (the task's and the supervisor's) in these tests, N.
const TEST_F_MAX: f64 = 250.0;

/// The shipped control, with F_max raised to [`TEST_F_MAX`]: these tests are of the bridge
/// working end to end, and the limit itself is the safety tests' to check. On 2 cores shared
/// with other work, the estimate of F_env from the two wrist wrenches glitches: the two
/// emulated controllers' threads tick out of phase, so the bridge pairs wrenches one or two
/// physics steps apart, while the rigid closed chain's squeeze changes by tens of newtons a
/// step. Estimates of 20-26 N were logged with the peg in free air (exact force 0), and one of
/// 103 N ended an episode at a 100 N limit (3 of 9 runs with trainings in the background).
fn control_params(env: &EnvParams) -> ControlParams {
    let mut p = ControlParams::from_env(env, &env.target_center, 0.0, TEST_MAX_STATE_AGE, false);
    p.task.f_max = TEST_F_MAX;
    p.limits.max_contact_force = TEST_F_MAX;
    p
}

#[test]
fn a_fresh_policy_on_the_planner_inserts_the_peg_through_both_emulated_arms() {
    let env = shipped_env();
    let mut rig = rig(&env);
    let (_swapper, mut active) = swap_channel(fresh_policy(&env, 1), 1);
    let view = &rig.view;
    // |estimate - exact| per cycle where the exact force is steady: the scene
    // steps on between a state package and this read, and a changing force would measure that
    // delay rather than the estimate.
    let mut errors: Vec<f64> = Vec::new();
    let mut previous = nalgebra::Vector3::zeros();
    let mut records = 0u64;
    let report = run_episode(
        &mut rig.links,
        control_params(&env),
        &mut active,
        &RunOptions::default(),
        &mut |r: &CycleRecord, _: &CycleTiming| {
            records += 1;
            let exact = view.env_wrench().force;
            if (exact - previous).norm() < 0.5 {
                errors.push((r.f_env.force - exact).norm());
            }
            previous = exact;
            true
        },
    )
    .expect("the episode runs");
    assert_eq!(report.outcome, Outcome::Success, "{report:?}");
    assert!(report.trip.is_none(), "{:?}", report.trip);
    assert!(report.depth >= env.task.insertion_depth);
    // The depth by kinematics agrees with the scene's against the real hole.
    assert!(
        (view.depth() - report.depth).abs() < 2e-3,
        "{} vs {}",
        view.depth(),
        report.depth
    );
    assert!(report.max_force < TEST_F_MAX, "{}", report.max_force);
    assert!(report.steps > 5 && report.steps < env.task.episode_steps);
    assert_eq!(records, report.cycles);
    // F_env from the two wrist wrenches (Eq. 2) tracks the scene's exact contact force. The two
    // sensors' noise (0.3 N per component each) alone gives a median error of about 0.65 N; the
    // estimate is quasi-static, so the peg's accelerations add to it (more on a loaded machine,
    // where the arms move less smoothly: 0.95 N idle, 1.8 N under the whole test suite). A
    // wrong sign, base frame or arm would be off by the peg's weight (9.8 N) or more.
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    assert!(median < 3.0, "median |F_env error| {median} N");
    // Not asserted: that the peg touched the hole. An insertion this well aligned can touch
    // nothing (CI saw one); the frames and signs are checked all the same, since the weight
    // is in every sample.
    // The loop kept the controllers' pace: 2 ms periods on average, and the bridge's own
    // share of a cycle (state in to targets out) under one period on 99 % of them. Not
    // asserted: periods beyond 1.5 controller periods. The emulated controllers are threads
    // on the same 2 cores, so their beat slips with whatever else the machine runs (under 3
    // CPU hogs in another session: 33-59 of 750-776 periods late while the bridge's own share
    // stayed under 2 ms on all but 0-3); `lac bench bridge` measures the jitter itself.
    let mean = report.periods.iter().sum::<f64>() / report.periods.len() as f64;
    assert!((mean - 0.002).abs() < 2e-4, "mean period {mean}");
    let over = report
        .latencies
        .iter()
        .filter(|l| **l > report.nominal_period)
        .count();
    assert!(
        over * 100 <= report.latencies.len(),
        "{over} of {} cycles took the bridge longer than a period",
        report.latencies.len()
    );
    assert!(view.fault().is_none());
}

#[test]
fn a_policy_swapped_in_mid_episode_takes_over_and_bad_ones_are_refused() {
    let env = shipped_env();
    let mut rig = rig(&env);
    let running = fresh_policy(&env, 1);
    let key = SigningKey::from_bytes(&[9; 32]);
    let mut check = WeightsCheck::new(&running, 1, key.verifying_key());
    let (mut swapper, mut active) = swap_channel(running, 1);
    let newer = fresh_policy(&env, 2);
    let good = weights_message(&newer, 2, 2, Some(&key)).unwrap();
    let unsigned = weights_message(&newer, 3, 3, None).unwrap();
    let other_key = weights_message(&newer, 3, 3, Some(&SigningKey::from_bytes(&[1; 32]))).unwrap();
    let (at_cycle, messages) = mpsc::channel::<u64>();
    // The checking thread: told when the episode is 100 cycles in, it checks three bad
    // messages and a good one, as the bridge's Zenoh subscriber does.
    let checker = std::thread::spawn(move || {
        messages.recv().expect("the episode reaches cycle 100");
        let mut refused = Vec::new();
        for bytes in [&unsigned, &other_key, &good] {
            match check.check(bytes) {
                Ok((version, policy)) => swapper.offer(version, policy),
                Err(e) => refused.push(e.kind()),
            }
        }
        while !swapper.flush() {
            std::thread::yield_now();
        }
        refused
    });
    let mut versions = Vec::new();
    let mut swap_latency = None;
    let mut told = Some(at_cycle);
    let report = run_episode(
        &mut rig.links,
        control_params(&env),
        &mut active,
        &RunOptions::default(),
        &mut |r: &CycleRecord, t: &CycleTiming| {
            if r.cycle == 100 {
                told.take().unwrap().send(r.cycle).unwrap();
            }
            if r.policy_step {
                versions.push(r.policy_version);
            }
            if r.swapped.is_some() {
                swap_latency = Some(t.latency);
            }
            true
        },
    )
    .expect("the episode runs");
    let refused = checker.join().unwrap();
    assert_eq!(refused, ["signature", "signature"]);
    assert_eq!(report.swaps.len(), 1, "{:?}", report.swaps);
    assert_eq!(report.swaps[0].1, 2);
    assert!(report.swaps[0].0 >= 100);
    assert_eq!(report.policy_version, 2);
    // The policy acted at version 1 first, then at version 2, without a gap in the steps.
    assert_eq!(versions.first(), Some(&1));
    assert_eq!(versions.last(), Some(&2));
    assert_eq!(report.outcome, Outcome::Success, "{report:?}");
    // The swap is a pointer swap between two cycles: its cycle took the bridge less than one
    // controller period (0.05-0.2 ms measured, idle and under load). Not asserted here: the
    // other cycles' timing. Around cycle 100 the checking thread verifies three signed
    // messages on one of the 2 cores the loop and both emulated controllers share, and CI saw
    // 10 of 751 cycles over a period; `lac bench bridge` measures the loop's timing with and
    // without swaps against each other in one run.
    let swap_latency = swap_latency.expect("the swap's cycle wrote targets");
    assert!(
        swap_latency < report.nominal_period,
        "the swap's cycle took {swap_latency} s"
    );
}

#[test]
fn an_emulator_gone_mid_episode_stops_the_bridge_and_the_other_arm_stops() {
    let env = shipped_env();
    let mut rig = rig(&env);
    let (_swapper, mut active) = swap_channel(fresh_policy(&env, 1), 1);
    let (at_cycle, kill) = mpsc::channel::<()>();
    let second = rig.emulators.pop().unwrap();
    // Shut down at cycle 200; if the episode ends before (a failure the match below names),
    // the sender is dropped and the emulator goes with the thread.
    let killer = std::thread::spawn(move || {
        if kill.recv().is_ok() {
            second.shutdown();
        }
    });
    let mut told = Some(at_cycle);
    let result = run_episode(
        &mut rig.links,
        control_params(&env),
        &mut active,
        &RunOptions::default(),
        &mut |r: &CycleRecord, _: &CycleTiming| {
            if r.cycle == 200 {
                told.take().unwrap().send(()).unwrap();
            }
            true
        },
    );
    drop(told);
    killer.join().unwrap();
    // Either the closed connection is the error, or the read timed out first and the freshness
    // limiter stopped the episode: both stop commanding and say why.
    match result {
        Err(RunError::Link {
            arm: 1,
            source: LinkError::Rtde(_),
        }) => {}
        Ok(report) if report.trip.is_some_and(|t| t.limiter == "state freshness") => {}
        other => panic!("expected arm 1's link to fail, got {other:?}"),
    }
    // The bridge writes nothing more: arm 0's watchdog (10 Hz) stops its program.
    let first = &rig.emulators[0];
    let stopped = crate::support::wait_for(Duration::from_secs(2), || {
        first.status().runtime == RuntimeState::Stopped
    });
    assert!(stopped, "{:?}", first.status());
}

#[test]
fn a_dry_run_computes_every_cycle_and_commands_nothing() {
    let env = shipped_env();
    let mut rig = rig(&env);
    let (_swapper, mut active) = swap_channel(fresh_policy(&env, 1), 1);
    let params = ControlParams::from_env(&env, &env.target_center, 0.0, TEST_MAX_STATE_AGE, true);
    let start = rig.view.peg_pose();
    let mut decisions = Vec::new();
    let options = RunOptions {
        max_cycles: Some(100),
        ..RunOptions::default()
    };
    let report = run_episode(
        &mut rig.links,
        params,
        &mut active,
        &options,
        &mut |r: &CycleRecord, _: &CycleTiming| {
            decisions.push(r.gate.decision);
            true
        },
    )
    .expect("the dry run runs");
    assert_eq!(report.cycles, 100);
    assert!(report.trip.is_none(), "{:?}", report.trip);
    // Every cycle decided on targets the control law wanted, and none was sent: no program
    // ever ran, and the peg is where it was.
    assert!(
        decisions.iter().all(|d| matches!(d, Decision::DryRun(_))),
        "{decisions:?}"
    );
    for e in &rig.emulators {
        assert_eq!(e.status().runtime, RuntimeState::Stopped);
        assert!(!e.status().program_loaded);
    }
    let moved = (rig.view.peg_pose().translation.vector - start.translation.vector).norm();
    assert!(moved < 1e-4, "the peg moved {moved} m");
}

#[test]
fn a_loop_that_stalled_acts_on_the_newest_states_not_on_the_queue() {
    let env = shipped_env();
    let mut rig = rig(&env);
    let (_swapper, mut active) = swap_channel(fresh_policy(&env, 1), 1);
    let params = ControlParams::from_env(&env, &env.target_center, 0.0, TEST_MAX_STATE_AGE, true);
    let options = RunOptions {
        max_cycles: Some(60),
        ..RunOptions::default()
    };
    // Cycle 20 takes 30 ms: both controllers send about 15 packages meanwhile.
    let stall = Duration::from_millis(30);
    let mut resumed = None;
    let mut soon_after = 0;
    let report = run_episode(
        &mut rig.links,
        params,
        &mut active,
        &options,
        &mut |r: &CycleRecord, _: &CycleTiming| {
            if r.cycle == 20 {
                std::thread::sleep(stall);
                resumed = Some(std::time::Instant::now());
            } else if resumed.is_some_and(|t| t.elapsed() < Duration::from_millis(10)) {
                soon_after += 1;
            }
            true
        },
    )
    .expect("the dry run runs");
    assert_eq!(report.cycles, 60);
    assert!(report.trip.is_none(), "{:?}", report.trip);
    // The packages sent during the stall were skipped, not worked through one a cycle: in the
    // 10 ms after it, the loop ran at the controllers' pace (5 periods), not through a queue.
    assert!(
        report.skipped.iter().all(|s| *s >= 8),
        "skipped {:?}",
        report.skipped
    );
    assert!(
        soon_after <= 7,
        "{soon_after} cycles in the 10 ms after the stall"
    );
}
