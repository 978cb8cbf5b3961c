//! The safety supervisor cycle by cycle: arming, each limiter's trip and response, latching,
//! dry run, and no non-finite target ever commanded.

use controller::ur::{JointLimits, Joints};
use nalgebra::Vector3;
use proptest::prelude::*;
use robot_bridge::safety::{ArmError, Cycle, Decision, Fault, Limits, Mode, Response, Supervisor};

const DT: f64 = 0.002;

fn limits() -> Limits {
    Limits {
        joints: JointLimits::UR5E,
        workspace: (Vector3::new(-0.5, -0.5, 0.0), Vector3::new(0.5, 0.5, 0.8)),
        max_contact_force: 50.0,
        max_grasp_force: 80.0,
        max_state_age: 0.01,
    }
}

fn home() -> [Joints; 2] {
    let q = Joints::from_column_slice(&[0.0, -1.57, 1.57, -1.57, -1.57, 0.0]);
    [q, -q]
}

/// A cycle at rest at `home()` that passes every limiter.
fn quiet() -> Cycle {
    Cycle {
        dt: DT,
        state_age: [0.002, 0.002],
        q: home(),
        target: home(),
        object_position: Vector3::new(0.0, 0.0, 0.4),
        contact_force: Vector3::new(0.0, 0.0, -3.0),
        grasp_force: 10.0,
    }
}

/// `quiet()` with arm 0's joint 1 target moved by `delta` rad.
fn moved(delta: f64) -> Cycle {
    let mut c = quiet();
    c.target[0][1] += delta;
    c
}

fn armed(dry_run: bool) -> Supervisor {
    let mut s = Supervisor::standard(&limits(), dry_run);
    s.arm(&quiet()).expect("a quiet cycle arms");
    s
}

#[test]
fn nothing_is_commanded_until_armed() {
    let mut s = Supervisor::standard(&limits(), false);
    assert_eq!(s.mode(), Mode::Disarmed);
    for _ in 0..3 {
        let gate = s.gate(&quiet());
        assert_eq!(gate.decision, Decision::Idle);
        assert_eq!(gate.tripped, None);
    }
    s.arm(&quiet()).expect("arm");
    assert_eq!(s.mode(), Mode::Armed);
    assert_eq!(
        s.gate(&moved(0.001)).decision,
        Decision::Command(moved(0.001).target)
    );
    s.disarm();
    assert_eq!(s.gate(&moved(0.002)).decision, Decision::Idle);
}

#[test]
fn each_limiter_trips_with_its_fault_and_response() {
    let mut nan = quiet();
    nan.target[1][4] = f64::NAN;
    let mut beyond = quiet();
    beyond.target[1][2] = 3.3;
    beyond.q[1][2] = 3.3;
    let mut outside = quiet();
    outside.object_position.z = -0.01;
    let mut pushed = quiet();
    pushed.contact_force = Vector3::new(30.0, 0.0, -45.0);
    let mut squeezed = quiet();
    squeezed.grasp_force = 95.0;
    let mut stale = quiet();
    stale.state_age[1] = 0.025;
    let cases: [(&str, Cycle, Response); 7] = [
        ("joint position", nan, Response::Hold),
        ("joint position", beyond, Response::Hold),
        // 0.01 rad in 2 ms is 5 rad/s, over the UR5e's π rad/s.
        ("joint velocity", moved(0.01), Response::Hold),
        ("workspace", outside, Response::Hold),
        ("contact force", pushed, Response::Hold),
        ("grasp force", squeezed, Response::Hold),
        ("state freshness", stale, Response::Stop),
    ];
    for (limiter, cycle, response) in cases {
        let mut s = armed(false);
        let first = s.gate(&moved(0.001));
        assert_eq!(first.decision, Decision::Command(moved(0.001).target));
        let gate = s.gate(&cycle);
        let trip = gate
            .tripped
            .unwrap_or_else(|| panic!("{limiter} did not trip"));
        assert_eq!(trip.limiter, limiter);
        assert_eq!(trip.response, response, "{trip}");
        match response {
            // The hold repeats the last command that passed: the arms stand still.
            Response::Hold => {
                assert_eq!(gate.decision, Decision::Command(moved(0.001).target));
                assert_eq!(s.mode(), Mode::Held(trip));
            }
            Response::Stop => {
                assert_eq!(gate.decision, Decision::Idle);
                assert_eq!(s.mode(), Mode::Stopped(trip));
            }
        }
        assert_eq!(s.trips(), 1);
    }
}

#[test]
fn the_reasons_name_the_values_and_the_limits() {
    let mut s = armed(false);
    let mut pushed = quiet();
    pushed.contact_force = Vector3::new(0.0, 0.0, -62.5);
    let trip = s.gate(&pushed).tripped.expect("trip");
    assert_eq!(
        trip.fault,
        Fault::ContactForce {
            value: 62.5,
            limit: 50.0
        }
    );
    assert_eq!(
        trip.to_string(),
        "protective hold by contact force: contact force 62.50 N over F_max 50.00 N"
    );
    let mut s = armed(false);
    let mut stale = quiet();
    stale.state_age[0] = 0.0125;
    let trip = s.gate(&stale).tripped.expect("trip");
    assert_eq!(
        trip.to_string(),
        "stop by state freshness: arm 0: newest state 12.5 ms old, limit 10.0 ms"
    );
    let mut s = armed(false);
    let trip = s.gate(&moved(0.01)).tripped.expect("trip");
    assert_eq!(
        trip.to_string(),
        "protective hold by joint velocity: arm 0 joint 1: commanded speed 5.000 rad/s over the \
         limit 3.142"
    );
}

#[test]
fn a_trip_is_reported_once_and_latched_until_re_armed() {
    let mut s = armed(false);
    s.gate(&moved(0.001));
    let mut pushed = quiet();
    pushed.contact_force.z = -70.0;
    assert!(s.gate(&pushed).tripped.is_some());
    // Latched: later cycles, even quiet ones, are not commanded and report nothing new.
    for _ in 0..5 {
        let gate = s.gate(&moved(0.002));
        assert_eq!(gate.tripped, None);
        assert_eq!(gate.decision, Decision::Command(moved(0.001).target));
    }
    // Arming on a cycle that would trip is refused, naming the trip; the hold stays.
    match s.arm(&pushed) {
        Err(ArmError::WouldTrip(trip)) => assert_eq!(trip.limiter, "contact force"),
        other => panic!("armed on a tripping cycle: {other:?}"),
    }
    assert!(matches!(s.mode(), Mode::Held(_)));
    s.arm(&quiet()).expect("re-arm");
    // After re-arming, the speed is judged from the measured joints again, not the old command.
    assert_eq!(
        s.gate(&moved(0.004)).decision,
        Decision::Command(moved(0.004).target)
    );
}

#[test]
fn a_trip_on_the_first_armed_cycle_holds_without_commanding() {
    let mut s = armed(false);
    let mut outside = quiet();
    outside.object_position.x = 0.6;
    let gate = s.gate(&outside);
    assert_eq!(gate.tripped.map(|t| t.limiter), Some("workspace"));
    assert_eq!(gate.decision, Decision::Idle, "no command has passed yet");
}

#[test]
fn a_dry_run_checks_everything_and_commands_nothing() {
    let mut s = armed(true);
    assert!(s.dry_run());
    assert_eq!(
        s.gate(&moved(0.001)).decision,
        Decision::DryRun(moved(0.001).target)
    );
    let gate = s.gate(&moved(0.02));
    assert_eq!(gate.tripped.map(|t| t.limiter), Some("joint velocity"));
    assert_eq!(gate.decision, Decision::DryRun(moved(0.001).target));
}

fn finite_or_not() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -4.0..4.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
    ]
}

proptest! {
    /// Whatever the cycles hold, NaN and infinities included, a command that goes out is
    /// finite and inside the joint limits.
    #[test]
    fn no_command_is_non_finite_or_beyond_the_limits(
        steps in prop::collection::vec(
            (prop::collection::vec(finite_or_not(), 12), finite_or_not(), finite_or_not(),
             0.0..0.02f64),
            1..40,
        ),
    ) {
        let mut s = armed(false);
        for (targets, force, grasp, age) in steps {
            let mut c = quiet();
            for (i, v) in targets.iter().enumerate() {
                c.target[i / 6][i % 6] = home()[i / 6][i % 6] + v * 1e-3;
            }
            c.contact_force.z = force * 20.0;
            c.grasp_force = grasp * 30.0;
            c.state_age = [age, 0.002];
            if let Decision::Command(sent) = s.gate(&c).decision {
                for q in &sent {
                    prop_assert!(q.iter().all(|v| v.is_finite()));
                    prop_assert!(JointLimits::UR5E.violation(q).is_none());
                }
            }
        }
    }
}
