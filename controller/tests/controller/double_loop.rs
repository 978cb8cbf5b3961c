//! The double loop as one step, the action mapping and the PD planner.

use crate::common::params;
use controller::action::{ActionMap, Bounds, ImpedanceScale, OuterImpedance, ResidualAxes};
use controller::double_loop::{DoubleLoop, Measured};
use controller::error::ControlError;
use controller::grasp::{GraspDecomposition, arm_demand};
use controller::layout::DualArmLayout;
use controller::planner::{PdPlanner, PlannerParams};
use controller::se3::{Wrench, pose_distance};
use nalgebra::{Isometry3, Vector3};
use proptest::prelude::*;

fn start() -> (DualArmLayout, Isometry3<f64>) {
    (
        DualArmLayout::default(),
        Isometry3::translation(0.0, 0.0, 0.35),
    )
}

/// The wrist wrenches of a perfectly shared static hold of the object.
fn static_hold(dl: &DoubleLoop, object: &Isometry3<f64>) -> [Wrench; 2] {
    let g = GraspDecomposition::at_pose(object, &dl.chain().grasp);
    g.shared(&arm_demand(
        &Wrench::zero(),
        &dl.params().object,
        &Wrench::zero(),
        &Vector3::zeros(),
    ))
}

#[test]
fn a_balanced_hold_commands_the_measured_joints() {
    let (layout, object) = start();
    let mut dl = DoubleLoop::new(layout.chain(), params(OuterImpedance::Variable), &object);
    let q = layout.joints_for(&object).unwrap();
    let m = Measured {
        q,
        wrist: static_hold(&dl, &object),
        env: Wrench::zero(),
    };
    for _ in 0..100 {
        let out = dl.step(&m).unwrap();
        for (target, measured) in out.q_target.iter().zip(&q) {
            assert!((target - measured).amax() < 1e-9, "{:?}", target - measured);
        }
        assert!(out.object.residual_m < 1e-9);
        assert_eq!(out.outer_offset, Vector3::zeros());
    }
}

#[test]
fn outer_loop_yields_to_the_environment_by_its_stiffness() {
    let (layout, object) = start();
    let q = layout.joints_for(&object).unwrap();
    let f_env = Vector3::new(3.0, -2.0, 8.0);
    for (outer, k_expected) in [
        (
            OuterImpedance::Fixed {
                b: Vector3::repeat(400.0),
                k: Vector3::new(1000.0, 2000.0, 500.0),
            },
            Some(Vector3::new(1000.0, 2000.0, 500.0)),
        ),
        (OuterImpedance::Off, None),
    ] {
        let mut dl = DoubleLoop::new(layout.chain(), params(outer), &object);
        let m = Measured {
            q,
            wrist: static_hold(&dl, &object),
            env: Wrench::new(f_env, Vector3::zeros()),
        };
        // The slowest pole of the overdamped filter is about K/B (0.4 s⁻¹ here): settle 40 s.
        let mut out = dl.step(&m).unwrap();
        for _ in 0..20_000 {
            out = dl.step(&m).unwrap();
        }
        let expected = k_expected.map_or(Vector3::zeros(), |k| f_env.component_div(&k));
        assert!(
            (out.outer_offset - expected).norm() < 1e-6,
            "{} vs {expected}",
            out.outer_offset
        );
        let moved = out.object_compliant.translation.vector - object.translation.vector;
        assert!((moved - expected).norm() < 1e-6);
    }
}

#[test]
fn variable_impedance_follows_the_policy() {
    let (layout, object) = start();
    let q = layout.joints_for(&object).unwrap();
    let p = params(OuterImpedance::Variable);
    let mut dl = DoubleLoop::new(layout.chain(), p, &object);
    // Full stiffness on x (u = 1 -> K max), softest on z (u = -1 -> K min).
    let raw = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0];
    dl.set_action(&object, &object, &raw, ResidualAxes::Full)
        .unwrap();
    let (_, k) = dl.action().impedance.unwrap();
    assert!(
        (k.x - p.actions.stiffness.max).abs() < 1e-9
            && (k.z - p.actions.stiffness.min).abs() < 1e-9
    );
    let f = Vector3::new(10.0, 0.0, 10.0);
    let m = Measured {
        q,
        wrist: static_hold(&dl, &object),
        env: Wrench::new(f, Vector3::zeros()),
    };
    // Softest z: K 50 N/m under B 316 N·s/m settles with a 6.3 s time constant: run 100 s.
    let mut out = dl.step(&m).unwrap();
    for _ in 0..50_000 {
        out = dl.step(&m).unwrap();
    }
    assert!((out.outer_offset.x - 10.0 / k.x).abs() < 1e-6);
    assert!((out.outer_offset.z - 10.0 / k.z).abs() < 1e-6);
}

#[test]
fn inner_loop_corrects_a_force_error_by_its_stiffness() {
    let (layout, object) = start();
    let q = layout.joints_for(&object).unwrap();
    let p = params(OuterImpedance::Off);
    let mut dl = DoubleLoop::new(layout.chain(), p, &object);
    let mut wrist = static_hold(&dl, &object);
    // Arm 0 pushes 4 N less upward than its share: it must move up by 4 N / K_inner,z.
    wrist[0].force.z -= 4.0;
    let m = Measured {
        q,
        wrist,
        env: Wrench::zero(),
    };
    let mut out = dl.step(&m).unwrap();
    for _ in 0..3000 {
        out = dl.step(&m).unwrap();
    }
    let dz = out.ee_commanded[0].translation.z - out.ee_desired[0].translation.z;
    assert!((dz - 4.0 / p.inner.k[2]).abs() < 1e-6, "{dz}");
    let (dp, _) = pose_distance(&out.ee_commanded[1], &out.ee_desired[1]);
    assert!(dp < 1e-9);
}

#[test]
fn sub_goal_ramps_over_one_high_level_period() {
    let (layout, object) = start();
    let q = layout.joints_for(&object).unwrap();
    let p = params(OuterImpedance::Off);
    let mut dl = DoubleLoop::new(layout.chain(), p, &object);
    let target = Isometry3::translation(0.0, 0.0, 0.34);
    let raw = [0.5, 0.0, 0.0];
    dl.set_action(&target, &object, &raw, ResidualAxes::Full)
        .unwrap();
    // X_d^o = X_g + a_x, X_g = x + kp e (1 cm error, kp 0.3 -> 3 mm, under the 5 mm clamp).
    let goal = Vector3::new(0.5 * p.actions.max_step, 0.0, 0.35 - 0.3 * 0.01);
    let m = Measured {
        q,
        wrist: static_hold(&dl, &object),
        env: Wrench::zero(),
    };
    let mut last = object.translation.vector;
    for n in 1..=p.substeps {
        let out = dl.step(&m).unwrap();
        let x = out.object_desired.translation.vector;
        let expected = object.translation.vector
            + (goal - object.translation.vector) * (n as f64 / p.substeps as f64);
        assert!((x - expected).norm() < 1e-12, "step {n}: {x} vs {expected}");
        assert!(
            (x - last).norm()
                <= (goal - object.translation.vector).norm() / p.substeps as f64 + 1e-12
        );
        last = x;
    }
    // The ramp holds at the goal until the next high-level step.
    let out = dl.step(&m).unwrap();
    assert!((out.object_desired.translation.vector - goal).norm() < 1e-12);
}

#[test]
fn an_axial_residual_moves_the_object_along_z_only() {
    let (layout, object) = start();
    let q = layout.joints_for(&object).unwrap();
    let p = params(OuterImpedance::Off);
    let target = Isometry3::translation(0.0, 0.0, 0.34);
    let raw = [0.5, -0.7, 0.4];
    let ramp_goal = |axes| {
        let mut dl = DoubleLoop::new(layout.chain(), p, &object);
        dl.set_action(&target, &object, &raw, axes).unwrap();
        let m = Measured {
            q,
            wrist: static_hold(&dl, &object),
            env: Wrench::zero(),
        };
        let mut out = dl.step(&m).unwrap();
        for _ in 1..p.substeps {
            out = dl.step(&m).unwrap();
        }
        (dl.action().dx, out.object_desired.translation.vector)
    };
    let (full_dx, full) = ramp_goal(ResidualAxes::Full);
    let (axial_dx, axial) = ramp_goal(ResidualAxes::Axial);
    let step = p.actions.max_step;
    assert_eq!(full_dx, Vector3::new(0.5, -0.7, 0.4) * step);
    assert_eq!(axial_dx, Vector3::new(0.0, 0.0, 0.4 * step));
    // The planner's sub-goal is the same; only the lateral residual is gone.
    let x_g = Vector3::new(0.0, 0.0, 0.35 - 0.3 * 0.01);
    assert!((full - (x_g + full_dx)).norm() < 1e-12, "{full}");
    assert!((axial - (x_g + axial_dx)).norm() < 1e-12, "{axial}");
}

#[test]
fn a_rejected_input_leaves_the_loop_untouched() {
    let (layout, object) = start();
    let q = layout.joints_for(&object).unwrap();
    let mut dl = DoubleLoop::new(layout.chain(), params(OuterImpedance::Variable), &object);
    dl.set_action(
        &Isometry3::translation(0.01, 0.0, 0.33),
        &object,
        &[0.2; 9],
        ResidualAxes::Full,
    )
    .unwrap();
    let good = Measured {
        q,
        wrist: static_hold(&dl, &object),
        env: Wrench::new(Vector3::new(1.0, 2.0, 3.0), Vector3::zeros()),
    };
    dl.step(&good).unwrap();
    let before = dl;
    let mut bad = good;
    bad.wrist[1].force.y = f64::NAN;
    assert_eq!(
        dl.step(&bad),
        Err(ControlError::NonFinite {
            input: "wrist wrench"
        })
    );
    let mut bad = good;
    bad.q[0][3] = f64::INFINITY;
    assert_eq!(
        dl.step(&bad),
        Err(ControlError::NonFinite { input: "joints" })
    );
    let mut bad = good;
    bad.env.force.z = f64::NAN;
    assert_eq!(
        dl.step(&bad),
        Err(ControlError::NonFinite {
            input: "environment wrench"
        })
    );
    assert_eq!(
        dl.set_action(&object, &object, &[f64::NAN; 9], ResidualAxes::Full),
        Err(ControlError::NonFinite { input: "action" })
    );
    assert_eq!(
        dl.set_action(&object, &object, &[0.0; 3], ResidualAxes::Full),
        Err(ControlError::ActionShape {
            expected: 9,
            got: 3
        })
    );
    assert_eq!(dl, before, "rejected inputs must not change the state");
    // The next good step is the one the loop would have taken anyway.
    let mut twin = before;
    assert_eq!(dl.step(&good).unwrap(), twin.step(&good).unwrap());
}

#[test]
fn an_unreachable_command_is_an_error_not_a_jump() {
    let (layout, object) = start();
    let q = layout.joints_for(&object).unwrap();
    let mut dl = DoubleLoop::new(layout.chain(), params(OuterImpedance::Off), &object);
    // A target two metres up, reached over many high-level steps, leaves the arms' reach.
    let target = Isometry3::translation(0.0, 0.0, 2.5);
    let m = Measured {
        q,
        wrist: static_hold(&dl, &object),
        env: Wrench::zero(),
    };
    let mut pose = object;
    let mut qm = q;
    let mut failed = None;
    'outer: for _ in 0..400 {
        dl.set_action(&target, &pose, &[0.0; 3], ResidualAxes::Full)
            .unwrap();
        for _ in 0..25 {
            match dl.step(&Measured { q: qm, ..m }) {
                Ok(out) => {
                    qm = out.q_target;
                    pose = out.object.pose;
                }
                Err(e) => {
                    failed = Some(e);
                    break 'outer;
                }
            }
        }
    }
    assert!(
        matches!(failed, Some(ControlError::Ik { .. })),
        "{failed:?}"
    );
}

#[test]
fn log_and_linear_scales_map_the_ends_and_the_middle() {
    let mut map = params(OuterImpedance::Variable).actions;
    let raw = |u: f64| [0.0, 0.0, 0.0, u, u, u, u, u, u];
    for (u, lin, log) in [
        (-1.0, 50.0, 50.0),
        (1.0, 5000.0, 5000.0),
        (0.0, 2525.0, 500.0),
    ] {
        map.scale = ImpedanceScale::Linear;
        let (a, _) = map.map(&raw(u)).unwrap();
        assert!((a.impedance.unwrap().1.x - lin).abs() < 1e-9);
        map.scale = ImpedanceScale::Log;
        let (a, _) = map.map(&raw(u)).unwrap();
        assert!(
            (a.impedance.unwrap().1.x - log).abs() < 1e-9,
            "{}",
            a.impedance.unwrap().1.x
        );
    }
}

#[test]
fn out_of_range_actions_are_clipped_and_counted() {
    let map = params(OuterImpedance::Variable).actions;
    let (a, clipped) = map
        .map(&[3.0, -7.0, 0.5, 1.0, -1.0, 1.5, 0.0, 0.0, -2.0])
        .unwrap();
    assert_eq!(clipped, 4);
    assert_eq!(
        a.dx,
        Vector3::new(map.max_step, -map.max_step, 0.5 * map.max_step)
    );
    let (b, k) = a.impedance.unwrap();
    assert!((b.z - map.damping.max).abs() < 1e-9 && (k.z - map.stiffness.min).abs() < 1e-9);
}

proptest! {
    #[test]
    fn unmap_inverts_map(raw in prop::array::uniform9(-1.0f64..1.0), linear in any::<bool>()) {
        let mut map: ActionMap = params(OuterImpedance::Variable).actions;
        map.scale = if linear { ImpedanceScale::Linear } else { ImpedanceScale::Log };
        let (a, clipped) = map.map(&raw).unwrap();
        prop_assert_eq!(clipped, 0);
        let (b, k) = a.impedance.unwrap();
        let back = map.unmap(&a.dx, &b, &k);
        for i in 0..9 {
            prop_assert!((back[i] - raw[i]).abs() < 1e-9);
        }
    }

    #[test]
    fn impedance_stays_inside_its_bounds(raw in prop::array::uniform9(-5.0f64..5.0)) {
        let map = ActionMap {
            max_step: 0.004,
            damping: Bounds { min: 50.0, max: 2000.0 },
            stiffness: Bounds { min: 50.0, max: 5000.0 },
            scale: ImpedanceScale::Log,
            outer: OuterImpedance::Variable,
        };
        let (a, _) = map.map(&raw).unwrap();
        let (b, k) = a.impedance.unwrap();
        for i in 0..3 {
            prop_assert!(b[i] >= 50.0 - 1e-9 && b[i] <= 2000.0 + 1e-9);
            prop_assert!(k[i] >= 50.0 - 1e-9 && k[i] <= 5000.0 + 1e-9);
            prop_assert!(a.dx[i].abs() <= 0.004 + 1e-15);
        }
    }
}

#[test]
fn pd_planner_converges_without_overshoot_and_respects_its_step() {
    let p = PlannerParams {
        kp: 0.3,
        kd: 0.05,
        max_step: 0.005,
    };
    let mut planner = PdPlanner::new(p);
    let target = Vector3::new(0.1, -0.05, 0.2);
    let mut x = Vector3::zeros();
    for _ in 0..200 {
        let next = planner.step(&x, &target);
        assert!((next - x).norm() <= p.max_step + 1e-15);
        // Each axis approaches monotonically.
        for i in 0..3 {
            assert!((target[i] - next[i]).abs() <= (target[i] - x[i]).abs() + 1e-15);
        }
        x = next;
    }
    assert!((x - target).norm() < 1e-9);
}

proptest! {
    /// The bridge's `F_env`: the wrists that hold the object against an environment wrench, at
    /// the pose the joints give, give that wrench back; a plain hold gives zero.
    #[test]
    fn env_from_wrists_recovers_the_environment_wrench_the_wrists_balance(
        force in prop::array::uniform3(-60.0f64..60.0),
        torque in prop::array::uniform3(-3.0f64..3.0),
        dz in -0.05f64..0.05,
        yaw in -0.3f64..0.3,
    ) {
        let (layout, _) = start();
        let object = Isometry3::new(Vector3::new(0.0, 0.01, 0.35 + dz), Vector3::z() * yaw);
        let dl = DoubleLoop::new(layout.chain(), params(OuterImpedance::Variable), &object);
        let q = layout.joints_for(&object).unwrap();
        let env = Wrench::new(Vector3::from(force), Vector3::from(torque));
        let r_env = object.rotation * dl.params().env_point;
        let g = GraspDecomposition::at_pose(&object, &dl.chain().grasp);
        let wrist = g.shared(&arm_demand(&Wrench::zero(), &dl.params().object, &env, &r_env));
        // At the pose the joints give, as the bridge and the simulation call it.
        let seen = dl.chain().object_from_joints(&q).pose;
        let g_seen = GraspDecomposition::at_pose(&seen, &dl.chain().grasp);
        let back = dl.env_from_wrists(&seen, &g_seen, &wrist);
        prop_assert!((back.to_vector() - env.to_vector()).norm() < 1e-6, "{back:?} vs {env:?}");
        let rest = dl.env_from_wrists(&seen, &g_seen, &static_hold(&dl, &object));
        prop_assert!(rest.to_vector().norm() < 1e-9, "{rest:?}");
    }
}
