//! Closed-chain kinematics (Eq. 1) and the shared-force decomposition (Eqs. 2 and 4).

use controller::grasp::{
    GraspDecomposition, ObjectModel, arm_demand, env_from_wrists, grasp_matrix,
};
use controller::layout::DualArmLayout;
use controller::se3::Wrench;

use nalgebra::{Isometry3, Vector3, Vector6};
use proptest::prelude::*;

fn vec3(range: f64) -> impl Strategy<Value = Vector3<f64>> {
    prop::array::uniform3(-range..range).prop_map(Vector3::from)
}

fn wrench(range: f64) -> impl Strategy<Value = Wrench> {
    (vec3(range), vec3(range)).prop_map(|(f, t)| Wrench::new(f, t))
}

fn close(a: &Wrench, b: &Wrench, tol: f64) -> bool {
    (a.to_vector() - b.to_vector()).amax() <= tol
}

/// An object pose near the layout's nominal one, inside the arms' comfortable workspace.
fn object_pose() -> impl Strategy<Value = Isometry3<f64>> {
    (vec3(0.1), vec3(0.2))
        .prop_map(|(dp, dr)| Isometry3::new(Vector3::new(0.0, 0.0, 0.35) + dp, dr))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn shared_split_reproduces_the_demand(r1 in vec3(0.5), r2 in vec3(0.5), w in wrench(100.0)) {
        let g = GraspDecomposition::new(&[r1, r2]);
        let f = g.shared(&w);
        prop_assert!(close(&g.resultant(&f), &w, 1e-9), "{:?} vs {w:?}", g.resultant(&f));
    }

    #[test]
    fn shared_split_has_no_internal_wrench(r1 in vec3(0.5), r2 in vec3(0.5), w in wrench(100.0)) {
        let g = GraspDecomposition::new(&[r1, r2]);
        let internal = g.internal(&g.shared(&w));
        for i in internal {
            prop_assert!(i.to_vector().amax() < 1e-9, "{i:?}");
        }
    }

    #[test]
    fn internal_part_has_no_resultant(r1 in vec3(0.5), r2 in vec3(0.5), f1 in wrench(100.0), f2 in wrench(100.0)) {
        let g = GraspDecomposition::new(&[r1, r2]);
        let f = [f1, f2];
        let internal = g.internal(&f);
        prop_assert!(g.resultant(&internal).to_vector().amax() < 1e-9);
        // Shared plus internal gives back the original wrenches.
        let shared = g.shared(&g.resultant(&f));
        prop_assert!(close(&(shared[0] + internal[0]), &f1, 1e-9));
        prop_assert!(close(&(shared[1] + internal[1]), &f2, 1e-9));
    }

    #[test]
    fn object_balance_holds_with_an_environment_wrench(
        pose in object_pose(), env in wrench(50.0), omega in vec3(1.0), acc in vec3(2.0), alpha in vec3(2.0),
    ) {
        // Newton-Euler (Eq. 2): Γ1 F1 + Γ2 F2 + G + Γ_L F_L = F_I with the arms' shared split.
        let layout = DualArmLayout::default();
        let model = ObjectModel::cylinder(1.0, 0.02, 0.3, Vector3::new(0.0, 0.0, -9.81));
        let chain = layout.chain();
        let g = GraspDecomposition::at_pose(&pose, &chain.grasp);
        let r_env = pose.rotation * Vector3::new(0.0, 0.0, -0.15);
        let inertial = model.inertial_wrench(&pose, &omega, &acc, &alpha);
        let f = g.shared(&arm_demand(&inertial, &model, &env, &r_env));
        let env_c = Wrench::from_vector(&(grasp_matrix(&r_env) * env.to_vector()));
        let lhs = g.resultant(&f) + model.gravity_wrench() + env_c;
        prop_assert!(close(&lhs, &inertial, 1e-9));
    }

    #[test]
    fn the_environment_wrench_is_recovered_from_the_wrists_whatever_the_squeeze(
        pose in object_pose(), env in wrench(50.0), squeeze in wrench(80.0), acc in vec3(2.0),
    ) {
        // The bridge's F_env: Eq. 2 solved for F_L from both wrist wrenches. An internal
        // (squeezing) part added to the arms' wrenches has no resultant, so it changes nothing.
        let layout = DualArmLayout::default();
        let model = ObjectModel::cylinder(1.0, 0.02, 0.3, Vector3::new(0.0, 0.0, -9.81));
        let chain = layout.chain();
        let g = GraspDecomposition::at_pose(&pose, &chain.grasp);
        let r_env = pose.rotation * Vector3::new(0.0, 0.0, -0.15);
        let inertial = model.inertial_wrench(&pose, &Vector3::zeros(), &acc, &Vector3::zeros());
        let f = g.shared(&arm_demand(&inertial, &model, &env, &r_env));
        let internal = g.internal(&[squeeze, -squeeze]);
        let measured = [f[0] + internal[0], f[1] + internal[1]];
        let back = env_from_wrists(&g, &measured, &inertial, &model, &r_env);
        prop_assert!(close(&back, &env, 1e-7), "{back:?} vs {env:?}");
    }

    #[test]
    fn both_end_effectors_agree_with_the_object(pose in object_pose()) {
        let layout = DualArmLayout::default();
        let chain = layout.chain();
        let q = layout.joints_for(&pose).unwrap();
        // Eq. 1 forward: each arm's FK matches T_b_W T_W_L T_L_e.
        let in_base = chain.ee_in_base(&pose);
        for arm in 0..2 {
            let fk = chain.arms[arm].base.inverse() * chain.arms[arm].forward(&q[arm]);
            let (dp, dr) = controller::se3::pose_distance(&fk, &in_base[arm]);
            prop_assert!(dp < 1e-9 && dr < 1e-9);
        }
        // And back: the object from both arms' joints, with no residual.
        let est = chain.object_from_joints(&q);
        let (dp, dr) = controller::se3::pose_distance(&est.pose, &pose);
        prop_assert!(dp < 1e-9 && dr < 1e-9, "{dp:e} {dr:e}");
        prop_assert!(est.residual_m < 1e-9 && est.residual_rad < 1e-9);
    }

    #[test]
    fn residual_measures_a_broken_chain(pose in object_pose(), dq in 0.001f64..0.05) {
        let layout = DualArmLayout::default();
        let chain = layout.chain();
        let mut q = layout.joints_for(&pose).unwrap();
        q[1][0] += dq;
        let est = chain.object_from_joints(&q);
        // Turning arm 1's base joint moves its estimate by dq times the grasp's radius from the
        // joint axis (0.3-0.9 m here).
        prop_assert!(est.residual_m > 0.2 * dq && est.residual_m < 1.0 * dq, "{} for {dq}", est.residual_m);
        prop_assert!((est.residual_rad - dq).abs() < 1e-9);
    }
}

#[test]
fn symmetric_grasp_shares_gravity_equally() {
    let model = ObjectModel::cylinder(1.0, 0.02, 0.3, Vector3::new(0.0, 0.0, -9.81));
    let g = GraspDecomposition::new(&[
        Vector3::new(-0.02, 0.0, 0.05),
        Vector3::new(0.02, 0.0, 0.05),
    ]);
    let f = g.shared(&arm_demand(
        &Wrench::zero(),
        &model,
        &Wrench::zero(),
        &Vector3::zeros(),
    ));
    for fi in f {
        assert!(
            (fi.force - Vector3::new(0.0, 0.0, 9.81 / 2.0)).norm() < 1e-12,
            "{fi:?}"
        );
    }
    // Each grasp sits above the centroid and off its axis: the torques cancel across the arms.
    assert!((f[0].torque + f[1].torque).norm() < 1e-12);
}

#[test]
fn squeezing_is_entirely_internal() {
    let r = [
        Vector3::new(-0.02, 0.0, 0.05),
        Vector3::new(0.02, 0.0, 0.05),
    ];
    let g = GraspDecomposition::new(&r);
    let u = (r[1] - r[0]).normalize();
    let f = [
        Wrench::new(u * 30.0, Vector3::zeros()),
        Wrench::new(-u * 30.0, Vector3::zeros()),
    ];
    assert!(g.resultant(&f).to_vector().amax() < 1e-12);
    let internal = g.internal(&f);
    assert!(close(&internal[0], &f[0], 1e-9) && close(&internal[1], &f[1], 1e-9));
}

#[test]
fn grasp_matrix_moves_torque_to_the_centroid() {
    // A force f at r produces r × f about the centroid.
    let r = Vector3::new(0.1, -0.2, 0.3);
    let f = Vector3::new(1.0, 2.0, -3.0);
    let w = grasp_matrix(&r) * Vector6::new(f.x, f.y, f.z, 0.0, 0.0, 0.0);
    assert!((Vector3::new(w[3], w[4], w[5]) - r.cross(&f)).norm() < 1e-15);
}

#[test]
fn inertial_wrench_is_newton_euler() {
    let model = ObjectModel::cylinder(2.0, 0.05, 0.4, Vector3::zeros());
    let pose = Isometry3::new(Vector3::zeros(), Vector3::new(0.3, 0.2, -0.1));
    let omega = Vector3::new(0.5, -1.0, 2.0);
    let alpha = Vector3::new(1.0, 0.0, -0.5);
    let acc = Vector3::new(0.1, 0.2, 0.3);
    let w = model.inertial_wrench(&pose, &omega, &acc, &alpha);
    assert!((w.force - acc * 2.0).norm() < 1e-15);
    // In the body frame: I ω̇ + ω × I ω, rotated to the world.
    let rinv = pose.rotation.inverse();
    let (ob, ab) = (rinv * omega, rinv * alpha);
    let body = model.inertia * ab + ob.cross(&(model.inertia * ob));
    assert!((w.torque - pose.rotation * body).norm() < 1e-12);
}
