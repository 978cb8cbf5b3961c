//! The emulated arm's dynamics behind a small trait, so a physics-backed model (both arms in one
//! rapier scene, coupled by the peg) can replace the kinematic one without touching the servers.

use controller::ur::{JointLimits, Joints};

/// What the controller asks of the arm in one control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ArmCommand {
    /// No program is commanding: bring the joints to rest and hold.
    Hold,
    /// `servoj` towards these joint positions, rad.
    Servo(Joints),
}

/// An arm as the controller emulator sees it: stepped once per control period.
pub trait ArmModel: Send {
    /// Advances the arm by `dt` seconds under `command`.
    fn step(&mut self, dt: f64, command: &ArmCommand);
    /// Joint positions, rad.
    fn joints(&self) -> Joints;
    /// Joint velocities, rad/s.
    fn joint_velocities(&self) -> Joints;
    /// The true wrench at the tool centre point, base frame, `[force; torque]` (N, N·m), before
    /// the sensor's noise: what `actual_TCP_force` reads, the wrench the environment applies to
    /// the tool, torque about the TCP.
    fn tcp_wrench(&self) -> [f64; 6];
    /// Why the model can no longer follow commands (its physics diverged), if it cannot: the
    /// controller trips a protective stop naming it. None by default.
    fn fault(&self) -> Option<&str> {
        None
    }
}

/// Parameters of [`KinematicArm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicArmParams {
    /// Time constant of the first-order approach to a servo target, s.
    pub time_constant: f64,
    /// Per-joint speed limits, rad/s.
    pub max_velocity: [f64; 6],
    /// Per-joint acceleration limit, rad/s².
    pub max_acceleration: f64,
}

impl Default for KinematicArmParams {
    /// 20 ms time constant, the UR5e's 180°/s on every joint, 40 rad/s².
    fn default() -> Self {
        Self {
            time_constant: 0.02,
            max_velocity: JointLimits::UR5E.max_velocity,
            max_acceleration: 40.0,
        }
    }
}

/// A rigid arm with no contact: each joint approaches its target at first order, its speed
/// limited to the joint's limit and to what still lets it stop at the target under the
/// acceleration limit (`|v| ≤ √(2 a |e|)`), its acceleration limited too. The true wrench is zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicArm {
    params: KinematicArmParams,
    q: Joints,
    qd: Joints,
}

impl KinematicArm {
    /// An arm at rest at `q`.
    pub fn new(params: KinematicArmParams, q: Joints) -> Self {
        Self {
            params,
            q,
            qd: Joints::zeros(),
        }
    }
}

impl ArmModel for KinematicArm {
    fn step(&mut self, dt: f64, command: &ArmCommand) {
        let p = &self.params;
        let dv = p.max_acceleration * dt;
        for j in 0..6 {
            let wanted = match command {
                ArmCommand::Hold => 0.0,
                ArmCommand::Servo(target) => {
                    let e = target[j] - self.q[j];
                    let stop = (2.0 * p.max_acceleration * e.abs()).sqrt();
                    (e / p.time_constant).clamp(-stop, stop)
                }
            };
            let wanted = wanted.clamp(-p.max_velocity[j], p.max_velocity[j]);
            self.qd[j] += (wanted - self.qd[j]).clamp(-dv, dv);
            self.q[j] += self.qd[j] * dt;
        }
    }

    fn joints(&self) -> Joints {
        self.q
    }

    fn joint_velocities(&self) -> Joints {
        self.qd
    }

    fn tcp_wrench(&self) -> [f64; 6] {
        [0.0; 6]
    }
}
