//! Both emulated arms in one rapier scene, coupled by the peg they hold: two [`ArmModel`]s over
//! one shared [`actor::sim::Scene`], so that two emulated controllers, each on its own 500 Hz
//! thread, feel each other through the closed chain as two real UR5e arms holding one peg do.
//!
//! # Lock-step
//! Each arm keeps its own clock, advanced by `dt` on each [`ArmModel::step`], and its latest
//! joint target. The scene advances one physics step (`SceneParams::dt`) at a time, with both
//! arms' latest targets, while a whole step still fits before the smaller of the two clocks: the
//! physics runs at the pace of the slower controller and never ahead of either. A controller
//! that stops stepping stops the physics for both. Clocks are integer nanoseconds, so no
//! rounding lets the scene creep ahead over a long run. The scene sits behind a mutex held only
//! for the step; joints, velocities and the wrench are read at the end of each arm's step and
//! served from that copy.
//!
//! # Commands
//! `ArmCommand::Servo(q)` is the arm's target. `ArmCommand::Hold` holds the joints where they
//! were when the hold started (the target is latched then, until the next `Servo`). The target
//! the scene's joint servos get moves towards the command by at most the UR5e's joint speed
//! limit (180°/s) per physics step, as `servoj` tracks within the arm's limits; the servos are
//! the scene's ([`actor::params::ServoParams`]).
//!
//! # The force sensor's convention
//! [`ArmModel::tcp_wrench`] is what a UR's `actual_TCP_force` reads: the wrench the environment
//! applies to the tool (here the peg, through the grasp), force and torque about the tool centre
//! point, both in the arm's UR base frame ([`ur_base`]: DH frame 0 turned by π about z). The
//! scene reports, in the controller's convention, the world-frame wrench each arm applies to the
//! peg about its TCP (`Scene::wrist_wrenches`); the reading is its opposite, rotated into the
//! base frame: `F_tcp = -R_baseᵀ F_arm`. Reading it back, the wrench arm `i` applies to the
//! object in the world is `-R_base F_tcp`. No payload is configured, so nothing is compensated:
//! at rest each arm reads its share of the peg's weight, `(0, 0, -m g / 2)` in a base frame
//! whose z is up. The emulator adds the sensor's noise; the scene's own sensor noise is unused.

use super::EmulatorConfig;
use super::arm::{ArmCommand, ArmModel};
use actor::SimError;
use actor::params::SceneParams;
use actor::sim::Scene;
use controller::ur::{JointLimits, Joints};
use nalgebra::{Isometry3, UnitQuaternion};
use std::sync::{Arc, Mutex, MutexGuard};

pub use crate::frames::ur_base;

/// Seconds to the clocks' integer nanoseconds.
fn nanos(seconds: f64) -> u64 {
    (seconds * 1e9).round() as u64
}

/// The shared scene and the two arms' clocks and commands.
struct World {
    scene: Scene,
    /// One physics step, ns.
    period_ns: u64,
    /// Simulated time, ns: physics steps taken × `period_ns`.
    scene_ns: u64,
    /// Each arm's clock, ns.
    clocks_ns: [u64; 2],
    /// Each arm's latest target, rad.
    commands: [Joints; 2],
    /// The targets the scene's servos have, rad: the commands, rate-limited.
    servo: [Joints; 2],
    /// Why the scene stopped, if it did.
    fault: Option<String>,
    /// The largest |F_env| (the mount's force on the hole, no sensor noise) over the steps so
    /// far, N.
    peak_env_force: f64,
}

impl World {
    /// Physics steps while a whole one fits before both arms' clocks.
    fn advance(&mut self) {
        let horizon = self.clocks_ns[0].min(self.clocks_ns[1]);
        let max_velocity = JointLimits::UR5E.max_velocity;
        let dt = self.period_ns as f64 * 1e-9;
        while self.fault.is_none() && self.scene_ns + self.period_ns <= horizon {
            for (servo, command) in self.servo.iter_mut().zip(&self.commands) {
                for j in 0..6 {
                    let reach = max_velocity[j] * dt;
                    servo[j] += (command[j] - servo[j]).clamp(-reach, reach);
                }
            }
            let stepped = self
                .scene
                .set_joint_targets(&self.servo)
                .and_then(|()| self.scene.step());
            if let Err(e) = stepped {
                self.fault = Some(e.to_string());
                return;
            }
            self.scene_ns += self.period_ns;
            self.peak_env_force = self
                .peak_env_force
                .max(self.scene.env_wrench().force.norm());
        }
    }

    /// What arm `arm` measures now.
    fn read(&self, arm: usize, base: &UnitQuaternion<f64>) -> Reading {
        let wrench = self.scene.wrist_wrenches()[arm];
        let to_base = base.inverse();
        let force = to_base * -wrench.force;
        let torque = to_base * -wrench.torque;
        Reading {
            q: self.scene.joints()[arm],
            qd: self.scene.joint_velocities()[arm],
            wrench: [force.x, force.y, force.z, torque.x, torque.y, torque.z],
        }
    }
}

/// What both arms share: the world behind its lock, and what never changes.
struct Shared {
    world: Mutex<World>,
    /// Each arm's UR base frame in the world.
    bases: [Isometry3<f64>; 2],
    /// The tool centre point in the flange, the same for both arms.
    tool: Isometry3<f64>,
    initial: [Joints; 2],
}

impl Shared {
    fn world(&self) -> MutexGuard<'_, World> {
        self.world.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// One arm's measurement at the end of its last step.
#[derive(Debug, Clone, Copy)]
struct Reading {
    q: Joints,
    qd: Joints,
    wrench: [f64; 6],
}

/// One arm of the coupled pair, the [`ArmModel`] its emulated controller steps.
pub struct CoupledArm {
    arm: usize,
    shared: Arc<Shared>,
    /// The latched target of a hold in progress.
    hold: Option<Joints>,
    reading: Reading,
    fault: Option<String>,
}

impl std::fmt::Debug for CoupledArm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CoupledArm")
            .field("arm", &self.arm)
            .field("q", &self.reading.q)
            .finish_non_exhaustive()
    }
}

impl ArmModel for CoupledArm {
    fn step(&mut self, dt: f64, command: &ArmCommand) {
        let target = match command {
            ArmCommand::Servo(q) => {
                self.hold = None;
                *q
            }
            ArmCommand::Hold => *self.hold.get_or_insert(self.reading.q),
        };
        let base = self.shared.bases[self.arm].rotation;
        let mut world = self.shared.world();
        world.clocks_ns[self.arm] += nanos(dt);
        world.commands[self.arm] = target;
        world.advance();
        self.reading = world.read(self.arm, &base);
        if self.fault.is_none() {
            self.fault.clone_from(&world.fault);
        }
    }

    fn joints(&self) -> Joints {
        self.reading.q
    }

    fn joint_velocities(&self) -> Joints {
        self.reading.qd
    }

    fn tcp_wrench(&self) -> [f64; 6] {
        self.reading.wrench
    }

    fn fault(&self) -> Option<&str> {
        self.fault.as_deref()
    }
}

/// The simulated time and each arm's clock, read together, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clocks {
    /// Simulated time: physics steps taken × the scene's step.
    pub scene: f64,
    /// Each arm's clock: the sum of the `dt` it was stepped by.
    pub arms: [f64; 2],
}

/// A read-only view of the shared scene, for the operator and tests.
#[derive(Clone)]
pub struct CoupledView {
    shared: Arc<Shared>,
}

impl std::fmt::Debug for CoupledView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CoupledView")
            .field("clocks", &self.clocks())
            .finish_non_exhaustive()
    }
}

impl CoupledView {
    /// Both arms' joints when the scene was built (the layout's elbow-up branch holding the
    /// peg at its start pose), rad.
    pub fn initial_joints(&self) -> [Joints; 2] {
        self.shared.initial
    }

    /// `configs` (arm 0's first) with what the coupled arms fix: the initial joints and the TCP
    /// (the layout's tool), so that each controller's `initial_q` is its arm's in the scene and
    /// `actual_TCP_pose` is the point the wrench is about.
    pub fn emulator_configs(&self, configs: [EmulatorConfig; 2]) -> [EmulatorConfig; 2] {
        let mut arm = 0;
        configs.map(|config| {
            let q = self.shared.initial[arm];
            arm += 1;
            EmulatorConfig {
                initial_q: std::array::from_fn(|j| q[j]),
                tcp: self.shared.tool,
                ..config
            }
        })
    }

    /// Each arm's UR base frame in the world ([`ur_base`] of its layout placement).
    pub fn ur_bases(&self) -> [Isometry3<f64>; 2] {
        self.shared.bases
    }

    /// The simulated time and both arms' clocks, read under the scene's lock.
    pub fn clocks(&self) -> Clocks {
        let world = self.shared.world();
        Clocks {
            scene: world.scene_ns as f64 * 1e-9,
            arms: world.clocks_ns.map(|ns| ns as f64 * 1e-9),
        }
    }

    /// The peg's pose (its centroid frame) as simulated, world.
    pub fn peg_pose(&self) -> Isometry3<f64> {
        self.shared.world().scene.peg_pose()
    }

    /// The hole's wrench on the peg as simulated (the mount's, no sensor noise), world frame,
    /// about the peg's tip: what the bridge estimates from the two wrist wrenches, less the
    /// contact transients the hole block's mass and mount filter out.
    pub fn env_wrench(&self) -> controller::Wrench {
        self.shared.world().scene.env_wrench()
    }

    /// The largest |F_env| the scene has simulated since it was built, N: the mount's force on
    /// the hole ([`env_wrench`](Self::env_wrench), per physics step, no sensor noise), the
    /// signal training observes and checks F_max against. The bridge's estimate from the wrists
    /// also sees the contact's transients, which the hole block's mass and mount filter out.
    pub fn peak_env_force(&self) -> f64 {
        self.shared.world().peak_env_force
    }

    /// The insertion depth as simulated, against the real hole, m.
    pub fn depth(&self) -> f64 {
        self.shared.world().scene.depth()
    }

    /// Why the scene stopped stepping, if it did (the physics diverged).
    pub fn fault(&self) -> Option<String> {
        self.shared.world().fault.clone()
    }
}

/// Both arms' models over one scene, and a view of it.
#[derive(Debug)]
pub struct CoupledArms {
    /// Arm 0's and arm 1's models: give each to its own emulated controller
    /// (`Emulator::start_with_arm`).
    pub arms: [CoupledArm; 2],
    /// The shared scene, read-only.
    pub view: CoupledView,
}

impl CoupledArms {
    /// Both arms in one scene (`Scene::new(params, object, hole, seed)`): the peg at `object`,
    /// held on the layout's elbow-up branch, the hole's mouth at `hole`. `seed` seeds the
    /// scene's own sensor noise, which the emulator does not read (its force sensor adds its
    /// own). Fails if an arm cannot reach the object's start pose.
    pub fn new(
        params: &SceneParams,
        object: &Isometry3<f64>,
        hole: &Isometry3<f64>,
        seed: u64,
    ) -> Result<CoupledArms, SimError> {
        let scene = Scene::new(params, object, hole, seed)?;
        let chain = *scene.chain();
        let initial = scene.joints();
        let bases = chain.arms.map(|arm| ur_base(&arm.base));
        let world = World {
            period_ns: nanos(params.dt).max(1),
            scene_ns: 0,
            clocks_ns: [0; 2],
            commands: initial,
            servo: initial,
            fault: None,
            peak_env_force: 0.0,
            scene,
        };
        let first = [0, 1].map(|arm| world.read(arm, &bases[arm].rotation));
        let shared = Arc::new(Shared {
            world: Mutex::new(world),
            bases,
            tool: chain.arms[0].tool,
            initial,
        });
        let arms = [0, 1].map(|arm| CoupledArm {
            arm,
            shared: Arc::clone(&shared),
            hold: None,
            reading: first[arm],
            fault: None,
        });
        Ok(CoupledArms {
            arms,
            view: CoupledView { shared },
        })
    }
}

/// Two running emulated controllers over one coupled scene.
#[derive(Debug)]
pub struct CoupledPair {
    /// The shared scene, read-only.
    pub view: CoupledView,
    /// Arm 0's controller, then arm 1's.
    pub emulators: [super::Emulator; 2],
}

impl CoupledPair {
    /// Builds the scene ([`CoupledArms::new`]) and starts a controller for each arm on
    /// `configs` (their initial joints and TCP replaced by the scene's,
    /// [`CoupledView::emulator_configs`]).
    ///
    /// # Errors
    /// An arm that cannot reach the start pose, or a controller that cannot start (its
    /// config invalid, its ports taken).
    pub fn start(
        params: &SceneParams,
        object: &Isometry3<f64>,
        hole: &Isometry3<f64>,
        seed: u64,
        configs: [EmulatorConfig; 2],
    ) -> Result<CoupledPair, super::EmulatorError> {
        let CoupledArms { arms, view } = CoupledArms::new(params, object, hole, seed)
            .map_err(|e| super::EmulatorError::Scene(e.to_string()))?;
        configs.iter().try_for_each(EmulatorConfig::validate)?;
        let [c0, c1] = view.emulator_configs(configs);
        let [a0, a1] = arms;
        let e0 = super::Emulator::start_with_arm(c0, Box::new(a0))?;
        let e1 = super::Emulator::start_with_arm(c1, Box::new(a1))?;
        Ok(CoupledPair {
            view,
            emulators: [e0, e1],
        })
    }
}
