//! UR5e kinematics: FK(IK(x)) = x, the Jacobian against finite differences, limits and errors.

use crate::common::{isometry, joints};
use controller::error::IkError;
use controller::se3::{pose_distance, pose_error};
use controller::ur::{Joints, Ur5e, wrap_angle};
use nalgebra::{Isometry3, Matrix6, Vector3};
use proptest::prelude::*;

fn angle_diff(a: f64, b: f64) -> f64 {
    wrap_angle(a - b).abs()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, max_global_rejects: 1 << 20, ..ProptestConfig::default() })]

    #[test]
    fn every_ik_solution_reproduces_the_pose(q in joints(), base in isometry(), tool in isometry()) {
        let arm = Ur5e::new(base, tool);
        let pose = arm.forward(&q);
        let sols = arm.inverse_all(&pose).unwrap();
        prop_assert!(!sols.is_empty() && sols.len() <= 8);
        for s in sols.as_slice() {
            let (dp, dr) = pose_distance(&arm.forward(s), &pose);
            prop_assert!(dp < 1e-9 && dr < 1e-9, "solution {s:?}: {dp:e} m, {dr:e} rad");
        }
        // The generating joints are one of the solutions (up to 2π).
        let found = sols.as_slice().iter().any(|s| (0..6).all(|j| angle_diff(s[j], q[j]) < 1e-7));
        prop_assert!(found, "{q:?} not among {:?}", sols.as_slice());
    }

    #[test]
    fn nearest_solution_is_the_current_one(q in joints()) {
        let arm = Ur5e::default();
        let pose = arm.forward(&q);
        let back = arm.inverse_nearest(&pose, &q).unwrap();
        prop_assert!((back - q).amax() < 1e-7, "{back:?} vs {q:?}");
    }

    #[test]
    fn nearest_solution_follows_a_small_motion(q in joints(), dq in prop::array::uniform6(-0.01f64..0.01)) {
        let arm = Ur5e::default();
        let q2 = q + Joints::from_row_slice(&dq);
        prop_assume!(q2[4].sin().abs() > 0.05);
        // Near a shoulder or elbow singularity two branches meet and "nearest" is ambiguous:
        // keep to motions whose start and end both have their branches well apart.
        let separation = |q: &Joints| {
            let sols = arm.inverse_all(&arm.forward(q)).unwrap();
            let s = sols.as_slice();
            (0..s.len())
                .flat_map(|i| (i + 1..s.len()).map(move |j| (i, j)))
                .map(|(i, j)| (0..6).map(|k| angle_diff(s[i][k], s[j][k])).fold(0.0, f64::max))
                .fold(f64::INFINITY, f64::min)
        };
        prop_assume!(separation(&q) > 0.1 && separation(&q2) > 0.1);
        let back = arm.inverse_nearest(&arm.forward(&q2), &q).unwrap();
        prop_assert!((back - q2).amax() < 1e-7);
    }

    #[test]
    fn iterative_ik_agrees_with_the_closed_form(q in joints(), dq in prop::array::uniform6(-0.05f64..0.05)) {
        let arm = Ur5e::default();
        let target = q + Joints::from_row_slice(&dq);
        // Damped least squares stalls near any singularity (wrist, shoulder, elbow): keep to
        // configurations where the Jacobian is well conditioned along the whole motion.
        let sigma_min = |q: &Joints| arm.jacobian(q).singular_values().min();
        prop_assume!(sigma_min(&q) > 0.05 && sigma_min(&target) > 0.05);
        let pose = arm.forward(&target);
        let it = arm.inverse_iterative(&pose, &q, 50).unwrap();
        let (dp, dr) = pose_distance(&arm.forward(&it), &pose);
        prop_assert!(dp < 1e-9 && dr < 1e-9);
    }

    #[test]
    fn jacobian_matches_finite_differences(q in joints(), base in isometry(), tool in isometry()) {
        let arm = Ur5e::new(base, tool);
        let j = arm.jacobian(&q);
        let h = 1e-6;
        let mut fd = Matrix6::zeros();
        for i in 0..6 {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let col = pose_error(&arm.forward(&qp), &arm.forward(&qm)) / (2.0 * h);
            fd.set_column(i, &col);
        }
        prop_assert!((j - fd).amax() < 1e-6, "J {j} vs FD {fd}");
    }
}

#[test]
fn zero_joints_match_the_published_dh_chain() {
    // At q = 0 the UR5e flange sits at x = a2 + a3, y = -(d4 + d6), z = d1 - d5.
    let arm = Ur5e::default();
    let p = arm.forward(&Joints::zeros()).translation.vector;
    let expected = Vector3::new(-0.425 - 0.3922, -(0.1333 + 0.0996), 0.1625 - 0.0997);
    assert!((p - expected).norm() < 1e-12, "{p}");
}

#[test]
fn unreachable_pose_is_a_structured_error() {
    let arm = Ur5e::default();
    let far = Isometry3::translation(2.0, 0.0, 0.3);
    assert!(matches!(
        arm.inverse_all(&far),
        Err(IkError::Unreachable { .. })
    ));
    let inside = Isometry3::translation(0.0, 0.0, 0.5);
    assert!(matches!(
        arm.inverse_all(&inside),
        Err(IkError::Unreachable { .. })
    ));
}

#[test]
fn wrist_singularity_is_reported() {
    let arm = Ur5e::default();
    // q5 = 0 aligns joints 4 and 6: q6 is undetermined on this branch. The other shoulder
    // branch still has solutions, but jumping there is no answer for a controller.
    let q = Joints::new(0.3, -1.2, 1.4, -0.5, 0.0, 0.7);
    let pose = arm.forward(&q);
    let all = arm.inverse_all(&pose).unwrap();
    assert_eq!(all.singular_branches(), 2);
    let err = arm.inverse_nearest(&pose, &q).unwrap_err();
    assert!(matches!(err, IkError::WristSingular { .. }), "{err:?}");
}

#[test]
fn non_finite_target_is_rejected() {
    let arm = Ur5e::default();
    let bad = Isometry3::translation(f64::NAN, 0.0, 0.3);
    assert_eq!(arm.inverse_all(&bad), Err(IkError::NonFinite));
}

#[test]
fn joint_limits_exclude_solutions_and_name_the_joint() {
    let mut arm = Ur5e::default();
    let q = Joints::new(0.3, -1.2, 1.5, -1.9, -1.57, 0.2);
    let pose = arm.forward(&q);
    // Forbid every elbow angle of the solutions: the error names joint 2 (0-based).
    arm.limits.min[2] = 3.0;
    arm.limits.max[2] = 3.05;
    match arm.inverse_nearest(&pose, &q) {
        Err(IkError::OutOfLimit {
            joint, min, max, ..
        }) => {
            assert_eq!(joint, 2);
            assert_eq!((min, max), (3.0, 3.05));
        }
        other => panic!("expected OutOfLimit, got {other:?}"),
    }
    assert!(arm.limits.violation(&q).is_some());
    assert!(Ur5e::default().limits.violation(&q).is_none());
}

#[test]
fn nearest_solution_unwraps_across_pi() {
    // A wrist joint just past +π must come back as itself, not its wrapped twin near -π.
    let arm = Ur5e::default();
    let q = Joints::new(0.3, -1.2, 1.5, -1.9, -1.57, 3.3);
    let back = arm.inverse_nearest(&arm.forward(&q), &q).unwrap();
    assert!((back - q).amax() < 1e-9, "{back}");
}
