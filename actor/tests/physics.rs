//! Physics tests of the rapier scene: static loads, the hole's mount, contact stiffness, the
//! closed chain's drift, an offset insertion, the face around the hole, a tilted peg on the
//! bore's wall and determinism. Each
//! prints the figure it checks (`cargo test -p actor --test physics -- --nocapture`).

use actor::params::{HoleParams, MountParams, SceneParams};
use actor::sim::Scene;
use controller::Wrench;
use controller::grasp::GraspDecomposition;
use nalgebra::{Isometry3, Vector3};

/// The peg's centroid at the start of every test: its tip 5 cm above the hole's mouth.
const START: [f64; 3] = [0.0, 0.0, 0.45];
/// The hole's mouth.
const MOUTH: [f64; 3] = [0.0, 0.0, 0.25];

fn config() -> lac_wire::config::Config {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml");
    lac_wire::config::load(path.as_ref()).expect("the shipped config loads")
}

fn params() -> SceneParams {
    SceneParams::from_config(&config())
}

fn g(p: &SceneParams) -> f64 {
    -p.gravity
}

/// A scene driven by an object pose: every step, inverse kinematics turns the target pose into
/// both arms' joint targets, as a position-controlled robot would follow it.
struct Rig {
    scene: Scene,
    target: Isometry3<f64>,
}

impl Rig {
    fn new(params: &SceneParams, hole: Vector3<f64>) -> Self {
        let object = Isometry3::translation(START[0], START[1], START[2]);
        let hole = Isometry3::translation(hole.x, hole.y, hole.z);
        Self {
            scene: Scene::new(params, &object, &hole, 0).expect("the scene builds"),
            target: object,
        }
    }

    fn nominal(params: &SceneParams) -> Self {
        Self::new(params, Vector3::from(MOUTH))
    }

    fn step(&mut self) {
        let chain = *self.scene.chain();
        let q = chain
            .joint_targets(&chain.ee_poses(&self.target), &self.scene.joint_targets())
            .expect("the target is reachable");
        self.scene.set_joint_targets(&q).expect("finite targets");
        self.scene.step().expect("the physics stays finite");
    }

    fn hold(&mut self, steps: usize) {
        for _ in 0..steps {
            self.step();
        }
    }

    /// Moves the target in a straight line to `goal` at `speed` m/s; the largest |F_env| seen.
    fn move_to(&mut self, goal: Vector3<f64>, speed: f64) -> f64 {
        let dt = self.scene.params().dt;
        let mut max_force: f64 = 0.0;
        loop {
            let p = self.target.translation.vector;
            let d = goal - p;
            let step = speed * dt;
            let done = d.norm() <= step;
            self.target.translation.vector = if done {
                goal
            } else {
                p + d * (step / d.norm())
            };
            self.step();
            max_force = max_force.max(self.scene.env_wrench().force.norm());
            if done {
                return max_force;
            }
        }
    }

    /// Lowers or raises the target so the environment pushes back with `force` N along +z
    /// (integral force control), for `steps` steps.
    fn press(&mut self, force: f64, steps: usize) {
        let dt = self.scene.params().dt;
        for _ in 0..steps {
            let error = force - self.scene.env_wrench().force.z;
            self.target.translation.vector.z -= 5e-4 * error * dt;
            self.step();
        }
    }

    /// The mean of `f` over `steps` held steps.
    fn mean<T, F>(&mut self, steps: usize, mut f: F) -> T
    where
        T: std::ops::Add<Output = T> + std::ops::Mul<f64, Output = T> + Default,
        F: FnMut(&Scene) -> T,
    {
        let mut sum = T::default();
        for _ in 0..steps {
            self.step();
            sum = sum + f(&self.scene);
        }
        sum * (1.0 / steps as f64)
    }
}

/// Inserts the peg 20 mm into the nominal hole, centred.
fn inserted(params: &SceneParams) -> Rig {
    let mut rig = Rig::nominal(params);
    let half = 0.5 * params.peg.length;
    rig.move_to(Vector3::new(0.0, 0.0, MOUTH[2] + half - 0.02), 0.05);
    rig.hold(100);
    rig
}

/// The peg's centroid with its tip 1 mm above the bore's bottom.
fn bottom_contact(p: &SceneParams) -> Vector3<f64> {
    Vector3::new(
        0.0,
        0.0,
        MOUTH[2] + 0.5 * p.peg.length - p.hole.depth + 0.001,
    )
}

#[test]
fn links_follow_the_dh_frames() {
    let p = params();
    let rig = Rig::nominal(&p);
    let object = rig.target;
    let chain = rig.scene.chain();
    let expected = chain.ee_poses(&object);
    let q = rig.scene.joints();
    for arm in 0..2 {
        let tcp = rig.scene.tcp_poses()[arm];
        let err = (tcp.translation.vector - expected[arm].translation.vector).norm();
        let ang = tcp.rotation.angle_to(&expected[arm].rotation);
        let fk = chain.arms[arm].forward(&q[arm]);
        let fk_err = (fk.translation.vector - tcp.translation.vector).norm();
        println!("arm {arm}: TCP {err:.2e} m, {ang:.2e} rad from the grasp; FK(q) {fk_err:.2e} m");
        assert!(
            err < 2e-6 && ang < 2e-6,
            "arm {arm}: {err:e} m, {ang:e} rad"
        );
        assert!(
            fk_err < 2e-6,
            "arm {arm}: joint readings disagree with the links by {fk_err:e}"
        );
    }
}

#[test]
fn each_arm_carries_half_the_weight() {
    let p = params();
    let mut rig = Rig::nominal(&p);
    rig.hold(250);
    let w: [Wrench; 2] = [0, 1].map(|arm| {
        let f = rig.mean(250, |s| s.wrist_wrenches()[arm].force);
        let t = rig.mean(1, |s| s.wrist_wrenches()[arm].torque);
        Wrench::new(f, t)
    });
    let half = 0.5 * p.peg.mass * g(&p);
    for (arm, wa) in w.iter().enumerate() {
        let err = (wa.force.z - half) / half;
        println!(
            "arm {arm}: lifts {:.4} N, m·g/2 = {half:.4} N, error {:.3} %",
            wa.force.z,
            100.0 * err
        );
        assert!(err.abs() < 0.02, "arm {arm} lifts {} N", wa.force.z);
    }
    let sum = w[0].force + w[1].force;
    assert!(
        (sum - Vector3::new(0.0, 0.0, 2.0 * half)).norm() < 0.02 * half,
        "sum {sum}"
    );
}

#[test]
fn mount_force_reads_k_dz_in_every_material() {
    let base = params();
    let materials = config().sim.materials;
    let mounts =
        std::iter::once(("default".to_owned(), base.mount)).chain(materials.iter().map(|m| {
            (
                m.name.clone(),
                MountParams::new(m.mount_stiffness, m.mount_damping),
            )
        }));
    for (name, mount) in mounts {
        let p = SceneParams { mount, ..base };
        let mut rig = inserted(&p);
        rig.move_to(bottom_contact(&p), 0.01);
        rig.press(50.0, 1500);
        let dz = rig.mean(100, |s| {
            s.hole_pose().translation.z - s.hole_nominal().translation.z
        });
        let f = rig.mean(100, |s| s.env_wrench().force.z);
        let k_dz = -mount.stiffness * dz;
        let err = (f - k_dz) / k_dz;
        println!(
            "{name}: F_env,z {f:.3} N, -K·dz {k_dz:.3} N (dz {:.4} mm), error {:.3} %",
            dz * 1e3,
            100.0 * err
        );
        assert!(
            (f - 50.0).abs() < 2.5,
            "{name}: the press did not reach 50 N: {f}"
        );
        assert!(
            err.abs() < 0.02,
            "{name}: mount reads {f} N against K·dz {k_dz} N"
        );
    }
}

#[test]
fn bottom_holds_the_peg_at_50_newtons() {
    let p = params();
    let mut rig = inserted(&p);
    rig.move_to(
        Vector3::new(0.0, 0.0, MOUTH[2] + 0.5 * p.peg.length - 0.049),
        0.01,
    );
    rig.press(50.0, 1500);
    let f = rig.mean(100, |s| s.env_wrench().force.z);
    let pen = rig.mean(100, |s| s.bottom_penetration());
    println!(
        "pressing {f:.2} N on the bottom: penetration {:.4} mm",
        pen * 1e3
    );
    assert!((f - 50.0).abs() < 2.5, "the press did not reach 50 N: {f}");
    assert!(pen < 0.5e-3, "the peg sinks {pen} m into the bottom");
    assert!(pen > -0.05e-3, "the peg does not touch the bottom: {pen} m");
}

#[test]
fn sensors_balance_the_peg_pressed_on_the_wall() {
    let p = params();
    let mut rig = inserted(&p);
    // 3 mm sideways while the bore allows 1 mm: the tip presses on the wall.
    let goal = rig.target.translation.vector + Vector3::new(0.0, 0.003, 0.0);
    rig.move_to(goal, 0.005);
    rig.hold(300);
    let object = rig.scene.peg_pose();
    let r_tip = object.rotation * p.peg.tip();
    let grasp = GraspDecomposition::at_pose(&object, &rig.scene.chain().grasp);
    let model = p.peg.object_model(p.gravity);
    let wrist = rig.scene.wrist_wrenches();
    let env = rig.scene.env_wrench();
    // Newton-Euler on the resting peg: arms + environment + gravity = 0 at the centroid.
    let residual = grasp.resultant(&wrist)
        - controller::grasp::arm_demand(&Wrench::zero(), &model, &env, &r_tip);
    let scale_f = env.force.norm();
    let scale_t = (r_tip.cross(&env.force) + env.torque).norm();
    println!(
        "F_env {:.3?} N, moment at the centroid {scale_t:.3} N·m; residual force {:.4} N, torque {:.5} N·m",
        env.force.as_slice(),
        residual.force.norm(),
        residual.torque.norm()
    );
    assert!(
        env.force.y < -5.0,
        "the wall should push the peg back along -y: {}",
        env.force
    );
    assert!(
        residual.force.norm() < 0.02 * scale_f,
        "force residual {}",
        residual.force
    );
    assert!(
        residual.torque.norm() < 0.02 * scale_t,
        "torque residual {}",
        residual.torque
    );
}

#[test]
fn bore_clearance_is_two_millimetres() {
    let p = params();
    let polygon = p.hole.polygon_error(p.peg.radius);
    println!(
        "segment polygon widens the bore by at most {:.3} mm",
        polygon * 1e3
    );
    assert!(polygon < 0.1e-3);
    assert!(HoleParams::new(0.002, 0.05).segments >= 32);

    let mut rig = inserted(&p);
    let start = rig.target.translation.vector;
    let mut contact_at = None;
    for k in 0..1500 {
        rig.target.translation.vector = start + Vector3::new(0.0, 2e-6 * k as f64, 0.0);
        rig.step();
        if rig.scene.env_wrench().force.norm() > 1.0 {
            let off = rig.scene.tip_position() - rig.scene.hole_pose().translation.vector;
            contact_at = Some(off.y);
            break;
        }
    }
    let gap = contact_at.expect("the peg reaches the wall");
    println!(
        "the tip meets the wall {:.4} mm off the axis (clearance/2 = 1 mm)",
        gap * 1e3
    );
    assert!(
        (gap - 0.5 * p.hole.clearance).abs() < 0.1e-3,
        "wall at {gap} m"
    );
}

#[test]
fn closed_chain_drifts_under_half_a_millimetre_in_ten_seconds() {
    let p = params();
    let mut rig = Rig::nominal(&p);
    rig.hold(50);
    let before = rig.scene.peg_pose();
    let mut stretch: f64 = 0.0;
    for _ in 0..5000 {
        rig.step();
        stretch = stretch.max(rig.scene.grasp_stretch()[0].max(rig.scene.grasp_stretch()[1]));
    }
    let after = rig.scene.peg_pose();
    let drift = (after.translation.vector - before.translation.vector).norm();
    let turn = after.rotation.angle_to(&before.rotation);
    let sag = START[2] - after.translation.z;
    println!(
        "10 s hold: drift {:.4} mm, {turn:.2e} rad; sag below the target {:.4} mm; grasp stretch ≤ {:.4} mm",
        drift * 1e3,
        sag * 1e3,
        stretch * 1e3
    );
    assert!(drift < 0.5e-3, "drifted {drift} m");
    assert!(turn < 1e-3, "turned {turn} rad");
    assert!(stretch < 0.5e-3, "a grasp stretched {stretch} m");
}

#[test]
fn offset_insertion_goes_in_without_jamming() {
    let p = params();
    // The hole 0.5 mm off the peg's path; the bore leaves 1 mm each side.
    let mut rig = Rig::new(&p, Vector3::new(0.0005, 0.0, MOUTH[2]));
    let half = 0.5 * p.peg.length;
    let max_force = rig.move_to(Vector3::new(0.0, 0.0, MOUTH[2] + half - 0.035), 0.02);
    let depth = rig.scene.depth();
    println!(
        "0.5 mm offset: depth {:.2} mm, largest |F_env| {max_force:.3} N",
        depth * 1e3
    );
    assert!(depth > 0.034, "the peg stopped at {depth} m");
    assert!(max_force < 5.0, "the peg jammed at {max_force} N");
}

#[test]
fn a_peg_beside_the_bore_lands_on_the_face_and_counts_no_depth() {
    let p = params();
    let mut rig = Rig::nominal(&p);
    // 60 mm off the axis: past the 31 mm wall, over the 100 mm face.
    rig.move_to(Vector3::new(0.06, 0.0, START[2]), 0.1);
    let dt = p.dt;
    let mut force = 0.0;
    while force < 20.0 && rig.scene.tip_position().z > MOUTH[2] - 0.03 {
        rig.target.translation.vector.z -= 0.02 * dt;
        rig.step();
        force = rig.scene.env_wrench().force.norm();
    }
    let tip = rig.scene.tip_position();
    println!(
        "beside the bore: stopped with the tip {:.2} mm above the mouth at {force:.1} N, depth {} m",
        (tip.z - MOUTH[2]) * 1e3,
        rig.scene.depth()
    );
    assert!(force >= 20.0, "nothing stopped the peg");
    assert!(
        (tip.z - MOUTH[2]).abs() < 0.002,
        "the face is level with the mouth; the tip stopped at {} m",
        tip.z - MOUTH[2]
    );
    assert_eq!(rig.scene.depth(), 0.0);
}

#[test]
fn same_inputs_give_bitwise_identical_states() {
    let p = params();
    let run = || {
        let mut rig = Rig::new(&p, Vector3::new(0.0005, 0.0, MOUTH[2]));
        let half = 0.5 * p.peg.length;
        rig.move_to(Vector3::new(0.002, 0.0, MOUTH[2] + half - 0.01), 0.05);
        rig.hold(200);
        rig.scene
            .snapshot()
            .into_iter()
            .map(f32::to_bits)
            .collect::<Vec<_>>()
    };
    let (a, b) = (run(), run());
    assert!(a.len() > 100);
    let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    println!("{} state words, {differ} differ", a.len());
    assert_eq!(differ, 0);
}

#[test]
fn a_peg_sliding_over_the_rim_stays_on_it_until_it_reaches_the_bore() {
    let p = params();
    let half = 0.5 * p.peg.length;
    let dt = p.dt;
    // Touching lightly and drifting toward the axis, upright or a hair tilted, across a wall
    // piece's middle (0 degrees) and near joints of two (95, 278). Before the contact hook
    // re-aimed parry's sideways normals these sank 0.1-2.4 mm into the rim, up to 28 N.
    for (angle, tilt) in [(278.0f64, 5e-5), (278.0, 0.0), (0.0, 5e-5), (95.0, 5e-5)] {
        let (c, s) = (angle.to_radians().cos(), angle.to_radians().sin());
        let mut rig = Rig::nominal(&p);
        rig.target.rotation =
            nalgebra::UnitQuaternion::from_euler_angles(tilt, -0.6 * tilt, 0.8 * tilt);
        let start = 0.0035;
        rig.move_to(
            Vector3::new(start * c, start * s, MOUTH[2] + half + 0.0002),
            0.1,
        );
        let (mut off, mut lowest, mut max_force) = (start, f64::INFINITY, 0.0f64);
        for n in 0.. {
            // 0.4 s to settle on the rim, then 1 mm/s inward to 1.3 mm off the axis, where the
            // tip still overhangs the rim by 0.3 mm (the bore leaves 1 mm each side).
            if n >= 200 {
                off -= 0.001 * dt;
            }
            if off <= 0.0013 {
                break;
            }
            let error = 0.3 - rig.scene.env_wrench().force.z;
            rig.target.translation.vector.x = off * c;
            rig.target.translation.vector.y = off * s;
            rig.target.translation.vector.z -= 2e-3 * error * dt;
            rig.step();
            let mouth = rig.scene.hole_pose().translation.vector.z;
            lowest = lowest.min(rig.scene.tip_position().z - mouth);
            max_force = max_force.max(rig.scene.env_wrench().force.norm());
        }
        // Over the bore the rim lets go.
        let target = rig.target.translation.vector;
        rig.move_to(Vector3::new(0.0, 0.0, target.z), 0.005);
        rig.move_to(Vector3::new(0.0, 0.0, target.z - 0.01), 0.02);
        let depth = rig.scene.depth();
        println!(
            "over the rim at {angle} degrees, tilt {tilt} rad: lowest {:.4} mm below the mouth, \
             largest |F_env| {max_force:.1} N; centred, in {:.2} mm",
            lowest * 1e3,
            depth * 1e3
        );
        assert!(
            lowest > -5e-5,
            "the peg sank {lowest} m into the rim at {angle} degrees"
        );
        assert!(max_force < 10.0, "{max_force} N sliding at {angle} degrees");
        assert!(depth > 0.008, "the peg stopped at {depth} m over the bore");
    }
}

#[test]
fn a_tilted_peg_pressed_on_the_wall_just_inside_the_mouth_stays_in_the_bore() {
    // The tip 2 mm down the bore, the peg leaning half a degree with its top toward +y and
    // pushed 3 mm that way: its side presses the wall. Over the whole 300 mm peg the lean
    // reaches 1.3 mm farther across than the tip, which once made the contact hook take "up
    // out of the wall" for the least way out and kick the peg out of the bore (130-475 N).
    let p = params();
    let mut rig = Rig::nominal(&p);
    rig.move_to(
        Vector3::new(0.0, 0.0, MOUTH[2] + 0.5 * p.peg.length - 0.002),
        0.05,
    );
    rig.hold(100);
    rig.target.rotation =
        nalgebra::UnitQuaternion::from_euler_angles(-0.5f64.to_radians(), 0.0, 0.0);
    let start = rig.target.translation.vector;
    let goal = start + Vector3::new(0.0, 0.003, 0.0);
    let (mut max_force, mut max_jump, mut min_depth) = (0.0f64, 0.0f64, f64::INFINITY);
    let mut last = rig.scene.env_wrench().force;
    let dt = p.dt;
    for k in 0..1000 {
        let along = (k as f64 * 0.005 * dt / 0.003).min(1.0);
        // 5 mm/s across, then held.
        rig.target.translation.vector = start + (goal - start) * along;
        rig.step();
        let f = rig.scene.env_wrench().force;
        max_force = max_force.max(f.norm());
        max_jump = max_jump.max((f - last).norm());
        min_depth = min_depth.min(rig.scene.depth());
        last = f;
    }
    println!(
        "largest |F_env| {max_force:.1} N, largest jump between samples {max_jump:.1} N, \
         least depth {:.2} mm",
        min_depth * 1e3
    );
    assert!(last.y < -5.0, "the wall should push back along -y: {last}");
    assert!(min_depth > 0.0015, "the peg left the bore: {min_depth} m");
    assert!(max_jump < 20.0, "a kick of {max_jump} N in one sample");
}
