//! The control loop brings both arms' wrist wrenches to the cycle's instant before summing them:
//! a squeeze read from two unsynchronised controllers cancels in `F_env` as it does when both
//! are read at once.

use crate::support::{fresh_policy, shipped_env};
use learner::Policy;
use nalgebra::{UnitQuaternion, Vector3};
use robot_bridge::client::RobotState;
use robot_bridge::control::{ControlLoop, ControlParams, CycleRecord};
use robot_bridge::frames::ur_base;
use robot_bridge::hotswap::swap_channel;

/// The shipped config's task, a fresh policy, and both arms at the start pose.
struct Setup {
    params: ControlParams,
    policy: Policy,
    states: [RobotState; 2],
    bases: [UnitQuaternion<f64>; 2],
    /// The world-frame force each arm applies to the peg at rest: half its weight, upwards.
    rest: Vector3<f64>,
}

fn setup() -> Setup {
    let env = shipped_env();
    let policy = fresh_policy(&env, 1);
    let params = ControlParams::from_env(&env, &env.target_center, 0.0, 0.05, false);
    let bases = params.chain.arms.map(|arm| ur_base(&arm.base).rotation);
    let q = env.scene.layout.joints_for(&env.start_pose()).unwrap();
    let states = q.map(|q| RobotState {
        timestamp: 0.0,
        actual_q: std::array::from_fn(|j| q[j]),
        actual_qd: [0.0; 6],
        actual_tcp_pose: [0.0; 6],
        actual_tcp_force: [0.0; 6],
        robot_mode: 7,
        safety_mode: 1,
        runtime_state: 2,
        robot_status_bits: 3,
    });
    let rest = Vector3::new(0.0, 0.0, 0.5 * env.scene.peg.mass * env.scene.gravity.abs());
    Setup {
        params,
        policy,
        states,
        bases,
        rest,
    }
}

/// What arm `arm`'s sensor reads (`actual_TCP_force`) when it applies `force` (world frame)
/// to the peg: the opposite, in its base frame.
fn reading(s: &Setup, arm: usize, force: Vector3<f64>) -> [f64; 6] {
    let f = s.bases[arm].inverse() * -force;
    [f.x, f.y, f.z, 0.0, 0.0, 0.0]
}

/// One cycle's input: both arms' controller timestamps (s), the world-frame forces they apply
/// to the peg, and their states' ages (s).
type Sample = ([f64; 2], [Vector3<f64>; 2], [f64; 2]);

/// Cycles through `samples` from the arms at rest.
fn run(s: &Setup, samples: &[Sample]) -> Vec<CycleRecord> {
    let (_swapper, mut active) = swap_channel(s.policy.clone(), 1);
    let mut states = s.states;
    for (arm, state) in states.iter_mut().enumerate() {
        state.actual_tcp_force = reading(s, arm, s.rest);
    }
    let mut control = ControlLoop::new(s.params.clone(), &mut active, &states).unwrap();
    control.arm([0.0; 2]).unwrap();
    samples
        .iter()
        .map(|(t, force, age)| {
            for (arm, state) in states.iter_mut().enumerate() {
                state.timestamp = t[arm];
                state.actual_tcp_force = reading(s, arm, force[arm]);
            }
            control.cycle(&states, *age).unwrap()
        })
        .collect()
}

#[test]
fn a_squeeze_read_half_a_period_apart_cancels_in_f_env() {
    let s = setup();
    let dt = s.params.control.dt;
    // The arms squeeze the peg along world x, 4 N more each period: equal and opposite at every
    // instant, so the environment's wrench stays what it is at rest.
    let squeeze = |t: f64| Vector3::x() * 4.0 * t / dt;
    let at = |t0: f64, t1: f64| [s.rest + squeeze(t0), s.rest - squeeze(t1)];
    // Arm 1 is read at the cycle's instant; arm 0's reading is half a period older, and was
    // taken half a period before arm 1's on each of its own ticks.
    let half = 0.5 * dt;
    let samples: Vec<_> = (1..=4)
        .map(|k| {
            let t = k as f64 * dt;
            ([t - half, t], at(t - half, t), [half, 0.0])
        })
        .collect();
    let records = run(&s, &samples);
    let simultaneous = run(
        &s,
        &(1..=4)
            .map(|k| {
                let t = k as f64 * dt;
                ([t, t], at(t, t), [0.0, 0.0])
            })
            .collect::<Vec<_>>(),
    );
    // The same readings taken as if both were of the cycle's instant, as before the alignment.
    let unaligned: Vec<_> = samples.iter().map(|&(t, f, _)| (t, f, [0.0; 2])).collect();
    let unaligned = run(&s, &unaligned);
    for ((r, same), raw) in records.iter().zip(&simultaneous).zip(&unaligned) {
        let leak = (r.f_env.force - same.f_env.force).norm();
        assert!(leak < 1e-9, "cycle {}: F_env off by {leak} N", r.cycle);
        let wrist = (r.wrist[0].force - same.wrist[0].force).norm();
        assert!(wrist < 1e-9, "cycle {}: arm 0 off by {wrist} N", r.cycle);
        assert_eq!(r.wrist[1], same.wrist[1], "arm 1 was read at the instant");
        // Unaligned, half a period's lag shows as 2 N of force on the environment.
        let raw_leak = (raw.f_env.force - same.f_env.force).norm();
        assert!(
            (raw_leak - 2.0).abs() < 1e-9,
            "cycle {}: {raw_leak} N",
            raw.cycle
        );
    }
}

#[test]
fn a_state_older_than_a_period_is_carried_forward_one_period_only() {
    let s = setup();
    let dt = s.params.control.dt;
    let ramp = |k: f64| s.rest + Vector3::y() * k;
    let samples = [
        ([dt, dt], [ramp(1.0), s.rest], [0.0, 0.0]),
        ([2.0 * dt, 2.0 * dt], [ramp(2.0), s.rest], [10.0 * dt, 0.0]),
    ];
    let records = run(&s, &samples);
    let simultaneous = run(
        &s,
        &[samples[0], ([3.0 * dt; 2], [ramp(3.0), s.rest], [0.0; 2])],
    );
    let off = (records[1].wrist[0].force - simultaneous[1].wrist[0].force).norm();
    assert!(off < 1e-9, "extrapolated {off} N past one period");
}

#[test]
fn a_clock_step_shorter_than_the_age_does_not_scale_the_change_up() {
    let s = setup();
    let dt = s.params.control.dt;
    let ramp = |k: f64| s.rest + Vector3::y() * k;
    // Arm 0's clock moved half a period while its state is a whole period old: the change is
    // carried forward once, not twice.
    let samples = [
        ([dt, dt], [ramp(1.0), s.rest], [0.0, 0.0]),
        ([1.5 * dt, 2.0 * dt], [ramp(2.0), s.rest], [dt, 0.0]),
    ];
    let records = run(&s, &samples);
    let simultaneous = run(
        &s,
        &[samples[0], ([3.0 * dt; 2], [ramp(3.0), s.rest], [0.0; 2])],
    );
    let off = (records[1].wrist[0].force - simultaneous[1].wrist[0].force).norm();
    assert!(
        off < 1e-9,
        "the change was scaled by more than one: {off} N off"
    );
}

#[test]
fn a_state_read_again_is_carried_further_along_its_last_change() {
    let s = setup();
    let dt = s.params.control.dt;
    let ramp = |k: f64| s.rest + Vector3::y() * k;
    // Arm 0 sent nothing new for the third cycle: its second state comes again, a period
    // older, and is carried a whole period along the change between its first two.
    let samples = [
        ([dt, dt], [ramp(1.0), s.rest], [0.0, 0.0]),
        ([2.0 * dt, 2.0 * dt], [ramp(2.0), s.rest], [0.0, 0.0]),
        ([2.0 * dt, 3.0 * dt], [ramp(2.0), s.rest], [dt, 0.0]),
    ];
    let records = run(&s, &samples);
    let simultaneous = run(
        &s,
        &[
            samples[0],
            samples[1],
            ([3.0 * dt; 2], [ramp(3.0), s.rest], [0.0; 2]),
        ],
    );
    let off = (records[2].wrist[0].force - simultaneous[2].wrist[0].force).norm();
    assert!(off < 1e-9, "the repeated state was left {off} N behind");
}

#[test]
fn a_controller_clock_that_went_back_starts_the_change_over() {
    let s = setup();
    let dt = s.params.control.dt;
    let ramp = |k: f64| s.rest + Vector3::y() * k;
    // Arm 0's controller restarted between the second and third cycles: its old readings say
    // nothing about the new one's, which is taken as it is.
    let samples = [
        ([dt, dt], [ramp(1.0), s.rest], [0.0, 0.0]),
        ([2.0 * dt, 2.0 * dt], [ramp(2.0), s.rest], [0.0, 0.0]),
        ([0.5 * dt, 3.0 * dt], [ramp(5.0), s.rest], [0.5 * dt, 0.0]),
    ];
    let records = run(&s, &samples);
    let off = (records[2].wrist[0].force - ramp(5.0)).norm();
    assert!(
        off < 1e-9,
        "carried {off} N along a change across the restart"
    );
}
