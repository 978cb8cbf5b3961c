//! Both emulated controllers over one rapier scene (`emulator::coupled`): the force sensors read
//! the peg's weight in each arm's base frame, consistent targets move the peg without squeezing
//! it while one arm servoed alone does squeeze it (past the force limit: a protective stop),
//! and the physics never runs ahead of either controller. Through real emulators on 127.0.0.2
//! and 127.0.0.3 and the RTDE client at 500 Hz, and by stepping the arm models directly. Every
//! wait is bounded.

use crate::support::{SERVO_PROGRAM, send_program};
use actor::env::{EnvParams, Scenario};
use actor::params::SceneParams;
use controller::Wrench;
use controller::chain::ClosedChain;
use controller::grasp::GraspDecomposition;
use controller::ur::{JointLimits, Joints};
use nalgebra::{Isometry3, Vector3};
use robot_bridge::client::{
    ClientConfig, RobotState, RtdeClient, STATE_OUTPUTS, joint_target_inputs, joint_target_values,
};
use robot_bridge::emulator::arm::{ArmCommand, ArmModel};
use robot_bridge::emulator::coupled::{CoupledArms, CoupledView};
use robot_bridge::emulator::{CONTROL_PERIOD, Emulator, EmulatorConfig, RuntimeState, SafetyMode};
use robot_bridge::rtde::Recipe;
use std::net::Ipv4Addr;
use std::time::{Duration, Instant};

/// The shipped config's scene, the peg at the nominal episode's start, the hole at its mouth.
fn setup() -> (SceneParams, Isometry3<f64>, Isometry3<f64>) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml");
    let cfg = lac_wire::config::load(path.as_ref()).expect("the shipped config loads");
    let env = EnvParams::from_config(&cfg, Scenario::NOMINAL);
    let hole = env.nominal_mouth(&env.target_center);
    (env.scene, env.start_pose(), hole)
}

/// Two running controllers over one scene, and a client streaming each one's state at 500 Hz
/// with its joint-target inputs set up.
struct Pair {
    params: SceneParams,
    view: CoupledView,
    emulators: [Emulator; 2],
    clients: [RtdeClient; 2],
    inputs: [Recipe; 2],
    counter: i32,
}

impl Pair {
    fn start() -> Pair {
        let (params, object, hole) = setup();
        let CoupledArms { arms, view } = CoupledArms::new(&params, &object, &hole, 1).unwrap();
        let configs = view.emulator_configs(
            [Ipv4Addr::new(127, 0, 0, 2), Ipv4Addr::new(127, 0, 0, 3)].map(|ip| EmulatorConfig {
                start_running: true,
                ..EmulatorConfig::on_loopback(ip)
            }),
        );
        let mut arms = arms.into_iter();
        let emulators = configs.map(|config| {
            let arm = arms.next().expect("two arms");
            Emulator::start_with_arm(config, Box::new(arm)).expect("emulator starts on loopback")
        });
        let connect = |e: &Emulator| {
            let mut client = RtdeClient::connect(e.rtde_addr(), ClientConfig::default()).unwrap();
            client.setup_outputs(&STATE_OUTPUTS, 500.0).unwrap();
            let inputs = client.setup_inputs(&joint_target_inputs()).unwrap();
            client.start().unwrap();
            (client, inputs)
        };
        let (c0, i0) = connect(&emulators[0]);
        let (c1, i1) = connect(&emulators[1]);
        Pair {
            params,
            view,
            emulators,
            clients: [c0, c1],
            inputs: [i0, i1],
            counter: 0,
        }
    }

    /// The next state package of both arms.
    fn states(&mut self) -> [RobotState; 2] {
        let read = |client: &mut RtdeClient| {
            let p = client.receive().expect("a data package");
            RobotState::from_values(client.output_recipe().unwrap(), &p.values).unwrap()
        };
        let s0 = read(&mut self.clients[0]);
        let s1 = read(&mut self.clients[1]);
        [s0, s1]
    }

    /// Writes both arms' joint targets and the watchdog counter.
    fn send(&mut self, q: &[Joints; 2]) {
        self.counter += 1;
        for ((client, inputs), q) in self.clients.iter_mut().zip(&self.inputs).zip(q) {
            let target: [f64; 6] = std::array::from_fn(|j| q[j]);
            client
                .send_inputs(inputs, &joint_target_values(&target, self.counter))
                .unwrap();
        }
    }

    /// Sends the servo program to both controllers and waits until both play it, holding the
    /// initial joints.
    fn play(&mut self) {
        let q = self.view.initial_joints();
        self.send(&q);
        for e in &self.emulators {
            send_program(e.script_addr(), SERVO_PROGRAM);
        }
        let deadline = Instant::now() + Duration::from_secs(5);
        while !self
            .emulators
            .iter()
            .all(|e| e.status().runtime == RuntimeState::Playing)
        {
            assert!(Instant::now() < deadline, "the programs never started");
            self.states();
            self.send(&q);
        }
    }

    /// Reads both arms until the scene has simulated `seconds` more, feeding the watchdog with
    /// `q`; returns every pair of states read.
    fn hold(&mut self, q: &[Joints; 2], seconds: f64) -> Vec<[RobotState; 2]> {
        let until = self.view.clocks().scene + seconds;
        let deadline = Instant::now() + Duration::from_secs_f64(20.0 * seconds + 5.0);
        let mut out = Vec::new();
        while self.view.clocks().scene < until {
            assert!(Instant::now() < deadline, "the scene did not advance");
            out.push(self.states());
            self.send(q);
        }
        out
    }
}

fn vec3(v: &[f64]) -> Vector3<f64> {
    Vector3::new(v[0], v[1], v[2])
}

/// The wrench arm `arm` applies to the object, world frame, from its `actual_TCP_force` (the
/// environment's wrench on its tool in its base frame): `-R_base F`.
fn on_object(view: &CoupledView, arm: usize, s: &RobotState) -> Wrench {
    let r = view.ur_bases()[arm].rotation;
    let f = &s.actual_tcp_force;
    Wrench::new(-(r * vec3(&f[..3])), -(r * vec3(&f[3..])))
}

/// The larger of the two arms' internal (squeezing) forces, N, as the controller computes it
/// from the measured joints and wrenches.
fn internal_force(view: &CoupledView, chain: &ClosedChain, s: &[RobotState; 2]) -> f64 {
    let q = [0, 1].map(|arm| Joints::from_row_slice(&s[arm].actual_q));
    let object = chain.object_from_joints(&q).pose;
    let w = [0, 1].map(|arm| on_object(view, arm, &s[arm]));
    let internal = GraspDecomposition::at_pose(&object, &chain.grasp).internal(&w);
    internal[0].force.norm().max(internal[1].force.norm())
}

fn mean(xs: impl Iterator<Item = f64>) -> (f64, f64) {
    let xs: Vec<f64> = xs.collect();
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, var.sqrt())
}

#[test]
fn at_rest_each_arm_reads_half_the_pegs_weight_in_its_own_base_frame() {
    let mut pair = Pair::start();
    let q = pair.view.initial_joints();
    // The peg settles on the grasp in well under 0.3 s of simulated time.
    pair.hold(&q, 0.3);
    let samples = pair.hold(&q, 1.0);
    let half = 0.5 * pair.params.peg.mass * pair.params.gravity.abs();
    for arm in 0..2 {
        let [(fx, sx), (fy, _), (fz, sz), (tx, _), (ty, _), (tz, _)] =
            std::array::from_fn(|i| mean(samples.iter().map(|s| s[arm].actual_tcp_force[i])));
        eprintln!(
            "arm {arm} at rest, {} samples: F = ({fx:.3}, {fy:.3}, {fz:.3}) N, T = ({tx:.3}, {ty:.3}, {tz:.3}) N·m, noise std ({sx:.3}, {sz:.3}) N; m g / 2 = {half:.3} N",
            samples.len()
        );
        // Each UR base frame has z up: the peg pulls each tool down by half its weight
        // (rapier splits it within 2 %; the mean of the 0.3 N noise is within 0.05 N).
        assert!((fz + half).abs() < 0.02 * half + 0.05, "arm {arm}: fz {fz}");
        // Along x, the over-constrained grasp squeezes the peg a little (measured 1.7 N):
        // the peg pushes each tool away from the other arm, world -x for arm 0 and +x for arm
        // 1, which is +x in both arms' base frames.
        assert!(
            (0.5..3.0).contains(&fx) && fy.abs() < 0.2,
            "arm {arm}: ({fx}, {fy})"
        );
        assert!((0.2..0.4).contains(&sx) && (0.2..0.4).contains(&sz));
        // The joints stay where the scene started them, sagging under the weight by less than
        // 1 mrad.
        let sag = (Joints::from_row_slice(&samples.last().unwrap()[arm].actual_q) - q[arm]).amax();
        assert!(sag < 1e-3, "arm {arm}: sag {sag} rad");
    }
    // Back in the world, the two arms together carry the whole peg, and the squeeze cancels.
    let total = samples
        .iter()
        .map(|s| on_object(&pair.view, 0, &s[0]).force + on_object(&pair.view, 1, &s[1]).force)
        .sum::<Vector3<f64>>()
        / samples.len() as f64;
    eprintln!("both arms on the peg, world: {total:?} N");
    assert!((total.z - 2.0 * half).abs() < 0.05, "lift {total}");
    assert!(total.xy().norm() < 0.1, "net sideways {total}");
    // The peg hangs 20 mm above the hole's mouth: the hole has pushed on it with nothing yet.
    let peak = pair.view.peak_env_force();
    assert!(peak < 1e-6, "peak |F_env| at rest {peak} N");
}

#[test]
fn consistent_targets_move_the_peg_and_one_arm_alone_squeezes_it() {
    let mut pair = Pair::start();
    let chain = pair.params.layout.chain();
    let q0 = pair.view.initial_joints();
    pair.play();
    pair.hold(&q0, 0.3);
    let start = pair.view.peg_pose();
    let rest = pair.hold(&q0, 0.2);
    let at_rest = rest
        .iter()
        .map(|s| internal_force(&pair.view, &chain, s))
        .fold(0.0, f64::max);

    // Both arms servoed along one object trajectory: 20 mm up over 1.5 s (smoothstep), each
    // target from the closed chain's inverse kinematics at the same object pose.
    let lift = 0.02;
    let duration = 1.5;
    let object0 = chain.object_from_joints(&q0).pose;
    let mut q = q0;
    let mut moving = Vec::new();
    let t0 = pair.view.clocks().scene;
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let s = pair.states();
        let t = ((pair.view.clocks().scene - t0) / duration).min(1.0);
        let mut object = object0;
        object.translation.z += lift * t * t * (3.0 - 2.0 * t);
        q = chain
            .joint_targets(&chain.ee_poses(&object), &q)
            .expect("the lifted pose is reachable");
        pair.send(&q);
        moving.push(s);
        if t >= 1.0 {
            break;
        }
        assert!(Instant::now() < deadline, "the scene did not advance");
    }
    let settled = pair.hold(&q, 0.3);
    let moved = pair.view.peg_pose().translation.vector - start.translation.vector;
    let consistent = moving
        .iter()
        .chain(&settled)
        .map(|s| internal_force(&pair.view, &chain, s))
        .fold(0.0, f64::max);
    let vmax = JointLimits::UR5E.max_velocity;
    let fastest = moving
        .iter()
        .flat_map(|s| {
            s.iter()
                .flat_map(|a| (0..6).map(|j| a.actual_qd[j].abs() / vmax[j]))
        })
        .fold(0.0, f64::max);
    eprintln!(
        "consistent lift: peg moved {:.2} mm up ({:.2} mm across); largest internal force {at_rest:.2} N at rest, {consistent:.2} N moving; fastest joint at {:.1} % of its limit",
        moved.z * 1e3,
        moved.xy().norm() * 1e3,
        fastest * 100.0
    );
    assert!((moved.z - lift).abs() < 1e-3, "peg moved {moved:?}");
    assert!(moved.xy().norm() < 1e-3, "peg moved {moved:?}");
    // At rest the over-constrained grasp already squeezes 2.2 N; moving added under 2 N in
    // five runs (the two controllers take a new target up to a period apart).
    assert!(consistent < 8.0, "internal force {consistent} N");
    assert!(fastest < 1.0);

    // Now arm 0 alone: 2 mm along world x towards arm 1, arm 1 holding. The chain cannot
    // follow, so the arms squeeze the peg, and both tools feel it in their own base frames.
    let mut object = chain.object_from_joints(&q).pose;
    object.translation.x += 0.002;
    let alone = [
        chain.arms[0]
            .inverse_nearest(&chain.ee_poses(&object)[0], &q[0])
            .unwrap(),
        q[1],
    ];
    let squeezed = pair.hold(&alone, 0.5);
    let last = squeezed.last().unwrap();
    let squeeze = internal_force(&pair.view, &chain, last);
    let f = last.map(|s| s.actual_tcp_force);
    eprintln!(
        "arm 0 alone, 2 mm: internal force {squeeze:.1} N; arm 0 reads F = ({:.1}, {:.1}, {:.1}) N, arm 1 ({:.1}, {:.1}, {:.1}) N",
        f[0][0], f[0][1], f[0][2], f[1][0], f[1][1], f[1][2]
    );
    // Measured 99.5-99.8 N in five runs, within the emulator's 150 N protective-stop limit.
    assert!(squeeze > 50.0, "squeeze {squeeze} N");
    // The peg pushes arm 0's tool back along world -x, which is +x in its base frame (turned
    // by π from DH frame 0 at -x); it pushes arm 1's tool along world +x, which is +x in arm
    // 1's base frame (DH frame 0 turned by π, then by π again).
    assert!(f[0][0] > 0.5 * squeeze && f[1][0] > 0.5 * squeeze, "{f:?}");
    for e in &pair.emulators {
        assert_eq!(e.status().safety_mode, SafetyMode::Normal);
    }

    // 5 mm alone squeezes past the controllers' 150 N force limit: a protective stop, the
    // safety system seeing what only the coupling can cause.
    object.translation.x += 0.003;
    let further = [
        chain.arms[0]
            .inverse_nearest(&chain.ee_poses(&object)[0], &alone[0])
            .unwrap(),
        q[1],
    ];
    let deadline = Instant::now() + Duration::from_secs(20);
    let stopped = loop {
        pair.states();
        pair.send(&further);
        if let Some(e) = pair
            .emulators
            .iter()
            .find(|e| e.status().safety_mode == SafetyMode::ProtectiveStop)
        {
            break e.status();
        }
        assert!(Instant::now() < deadline, "no protective stop");
    };
    let reason = stopped.stop_reason.unwrap();
    eprintln!("arm 0 alone, 5 mm: {reason}");
    assert!(reason.contains("over the limit 150.0 N"), "{reason}");
}

#[test]
fn the_scene_never_runs_ahead_of_either_controller() {
    let mut pair = Pair::start();
    let q = pair.view.initial_joints();
    let period = pair.params.dt;
    let first = pair.view.clocks();
    let mut samples = 0;
    let mut behind_max: f64 = 0.0;
    let end = Instant::now() + Duration::from_millis(500);
    while Instant::now() < end {
        let c = pair.view.clocks();
        let slower = c.arms[0].min(c.arms[1]);
        assert!(c.scene <= slower, "scene {} ahead of {:?}", c.scene, c.arms);
        // And it keeps up: less than one physics step behind the slower controller.
        assert!(
            slower - c.scene < period,
            "scene {} behind {:?}",
            c.scene,
            c.arms
        );
        behind_max = behind_max.max(slower - c.scene);
        samples += 1;
        pair.states();
        pair.send(&q);
    }
    let last = pair.view.clocks();
    eprintln!(
        "lock-step: {samples} samples; clocks {:?} -> {:?}; scene at most {:.1} ms behind the slower arm",
        first,
        last,
        behind_max * 1e3
    );
    assert!(last.scene > first.scene + 0.1, "{first:?} -> {last:?}");
    assert!(last.arms.iter().zip(first.arms).all(|(b, a)| *b > a + 0.1));
}

/// Steps `arm` `n` control periods under `command`.
fn step(arm: &mut dyn ArmModel, n: usize, command: &ArmCommand) {
    for _ in 0..n {
        arm.step(CONTROL_PERIOD, command);
    }
}

#[test]
fn stepped_by_hand_the_scene_follows_the_slower_clock() {
    let (params, object, hole) = setup();
    let CoupledArms {
        arms: [mut a, mut b],
        view,
    } = CoupledArms::new(&params, &object, &hole, 1).unwrap();
    let close = |x: f64, y: f64| (x - y).abs() < 1e-12;
    step(&mut a, 5, &ArmCommand::Hold);
    let c = view.clocks();
    assert!(
        c.scene == 0.0 && close(c.arms[0], 0.01) && c.arms[1] == 0.0,
        "{c:?}"
    );
    step(&mut b, 3, &ArmCommand::Hold);
    assert!(close(view.clocks().scene, 0.006), "{:?}", view.clocks());
    step(&mut b, 4, &ArmCommand::Hold);
    let c = view.clocks();
    assert!(close(c.scene, 0.01) && close(c.arms[1], 0.014), "{c:?}");
    step(&mut a, 100, &ArmCommand::Hold);
    assert!(close(view.clocks().scene, 0.014), "{:?}", view.clocks());
    // A hold latches the joints where the hold began: after 0.2 s they are still there.
    step(&mut b, 96, &ArmCommand::Hold);
    let drift = (a.joints() - view.initial_joints()[0]).amax();
    assert!(drift < 1e-3, "arm 0 drifted {drift} rad");
    assert!(a.fault().is_none() && view.fault().is_none());
}

#[test]
fn a_step_target_is_tracked_within_the_joint_speed_limit() {
    let (params, object, hole) = setup();
    let CoupledArms {
        arms: [mut a, mut b],
        view,
    } = CoupledArms::new(&params, &object, &hole, 1).unwrap();
    let chain = params.layout.chain();
    let q0 = view.initial_joints();
    // Both arms told at once to hold the peg 5 cm higher: a step of their targets.
    let mut lifted = object;
    lifted.translation.z += 0.05;
    let q1 = chain.joint_targets(&chain.ee_poses(&lifted), &q0).unwrap();
    let vmax = JointLimits::UR5E.max_velocity;
    let mut fastest: f64 = 0.0;
    for _ in 0..250 {
        a.step(CONTROL_PERIOD, &ArmCommand::Servo(q1[0]));
        b.step(CONTROL_PERIOD, &ArmCommand::Servo(q1[1]));
        for arm in [&a, &b] {
            let qd = arm.joint_velocities();
            fastest = fastest.max((0..6).map(|j| qd[j].abs() / vmax[j]).fold(0.0, f64::max));
        }
    }
    let reached = (a.joints() - q1[0]).amax().max((b.joints() - q1[1]).amax());
    let rise = view.peg_pose().translation.z - object.translation.z;
    eprintln!(
        "step target: fastest joint at {:.1} % of its limit; after 0.5 s {reached:.2e} rad from the target, peg up {:.1} mm",
        fastest * 100.0,
        rise * 1e3
    );
    assert!(fastest <= 1.02, "a joint ran at {fastest} of its limit");
    assert!(reached < 2e-3, "{reached} rad from the target");
    assert!((rise - 0.05).abs() < 2e-3, "peg up {rise}");
}

#[test]
fn a_non_finite_target_is_a_fault_of_the_model() {
    let (params, object, hole) = setup();
    let CoupledArms {
        arms: [mut a, mut b],
        view,
    } = CoupledArms::new(&params, &object, &hole, 1).unwrap();
    let mut q = view.initial_joints()[0];
    q[3] = f64::NAN;
    a.step(CONTROL_PERIOD, &ArmCommand::Servo(q));
    b.step(CONTROL_PERIOD, &ArmCommand::Hold);
    let fault = b.fault().expect("the scene refused the target").to_owned();
    assert!(fault.contains("not finite"), "{fault}");
    assert_eq!(view.fault().as_deref(), Some(fault.as_str()));
    // The scene stops; the models keep reporting the last good state.
    let before = view.clocks().scene;
    step(&mut a, 10, &ArmCommand::Hold);
    step(&mut b, 10, &ArmCommand::Hold);
    assert_eq!(view.clocks().scene, before);
    assert!(a.joints().iter().all(|x| x.is_finite()));
    assert!(a.fault().is_some());
}
