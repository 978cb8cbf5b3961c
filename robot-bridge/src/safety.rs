//! The safety supervisor: composable limiters around the bridge's command path, and the
//! armed / held / stopped state that decides whether a joint command goes out at all.
//!
//! Every control cycle the bridge describes what it measured and what it wants to command in a
//! [`Cycle`], and asks the [`Supervisor`] to [`gate`](Supervisor::gate) it. Each [`Limiter`]
//! looks at the cycle and may trip with a [`Fault`]; the fault's [`Response`] says what follows:
//!
//! - [`Response::Hold`], a protective hold: the arms keep the last command that passed every
//!   limiter (they stand still) until an operator re-arms. Joint position and speed limits, the
//!   object's workspace box, the contact force above F_max, the internal grasp force above its
//!   limit and a non-finite target all hold.
//! - [`Response::Stop`]: nothing more is commanded, so the controller's RTDE watchdog takes over
//!   (the bridge's program stops). State older than its limit stops: commanding on stale state
//!   is commanding blind.
//!
//! The supervisor starts [`Mode::Disarmed`] and commands only once told to [`arm`](Supervisor::arm);
//! every trip is latched with its reason until the next `arm`, and a [`Gate`] reports the trip
//! in the cycle it happened, once, for the log. In dry-run mode everything is computed and
//! checked the same way, but the decision is never a command.
//!
//! Nothing here allocates after construction, reads a clock or does IO: time comes in the
//! [`Cycle`], so the supervisor can sit on the control thread and be tested cycle by cycle.

use std::fmt;

use controller::ur::{JointLimits, Joints};
use nalgebra::Vector3;

/// What the bridge knows and wants in one control cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cycle {
    /// The control period, s.
    pub dt: f64,
    /// Age of each arm's newest state when the cycle runs, s.
    pub state_age: [f64; 2],
    /// Measured joint positions of each arm, rad.
    pub q: [Joints; 2],
    /// The joint targets the control law wants to command, rad.
    pub target: [Joints; 2],
    /// The object's position from both arms' kinematics, base frame, m.
    pub object_position: Vector3<f64>,
    /// The estimated contact force on the object (F_env's force part), N.
    pub contact_force: Vector3<f64>,
    /// The magnitude of the internal (squeezing) force between the grippers, N.
    pub grasp_force: f64,
}

/// What follows a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Response {
    /// Protective hold: keep the last safe command; re-arming is needed.
    Hold,
    /// Stop commanding; re-arming is needed.
    Stop,
}

/// Why a limiter tripped. Every value is the one that tripped it, beside the limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// A joint target is NaN or infinite.
    NonFiniteTarget {
        /// Arm 0 or 1.
        arm: usize,
        /// Joint 0-5.
        joint: usize,
    },
    /// A joint target outside the joint's position limits.
    JointPosition {
        /// Arm 0 or 1.
        arm: usize,
        /// Joint 0-5.
        joint: usize,
        /// The target, rad.
        value: f64,
        /// Lower limit, rad.
        min: f64,
        /// Upper limit, rad.
        max: f64,
    },
    /// A joint target that moves faster than the joint's speed limit from the last command.
    JointVelocity {
        /// Arm 0 or 1.
        arm: usize,
        /// Joint 0-5.
        joint: usize,
        /// The commanded speed, rad/s.
        value: f64,
        /// The limit, rad/s.
        limit: f64,
    },
    /// The object outside its workspace box.
    Workspace {
        /// 0, 1 or 2 for x, y or z.
        axis: usize,
        /// The object's coordinate, m.
        value: f64,
        /// Lower bound, m.
        min: f64,
        /// Upper bound, m.
        max: f64,
    },
    /// The contact force on the object above F_max (or not finite).
    ContactForce {
        /// Its magnitude, N.
        value: f64,
        /// F_max, N.
        limit: f64,
    },
    /// The internal grasp force above its limit (or not finite).
    GraspForce {
        /// Its magnitude, N.
        value: f64,
        /// The limit, N.
        limit: f64,
    },
    /// An arm's newest state is older than allowed.
    StaleState {
        /// Arm 0 or 1.
        arm: usize,
        /// Its age, s.
        age: f64,
        /// The limit, s.
        limit: f64,
    },
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const AXES: [&str; 3] = ["x", "y", "z"];
        match *self {
            Fault::NonFiniteTarget { arm, joint } => {
                write!(f, "arm {arm} joint {joint}: the target is not finite")
            }
            Fault::JointPosition {
                arm,
                joint,
                value,
                min,
                max,
            } => write!(
                f,
                "arm {arm} joint {joint}: target {value:.4} rad outside [{min:.4}, {max:.4}]"
            ),
            Fault::JointVelocity {
                arm,
                joint,
                value,
                limit,
            } => write!(
                f,
                "arm {arm} joint {joint}: commanded speed {value:.3} rad/s over the limit {limit:.3}"
            ),
            Fault::Workspace {
                axis,
                value,
                min,
                max,
            } => write!(
                f,
                "object {} = {value:.4} m outside the workspace [{min:.4}, {max:.4}]",
                AXES[axis]
            ),
            Fault::ContactForce { value, limit } => {
                write!(f, "contact force {value:.2} N over F_max {limit:.2} N")
            }
            Fault::GraspForce { value, limit } => {
                write!(
                    f,
                    "internal grasp force {value:.2} N over the limit {limit:.2} N"
                )
            }
            Fault::StaleState { arm, age, limit } => write!(
                f,
                "arm {arm}: newest state {:.1} ms old, limit {:.1} ms",
                age * 1e3,
                limit * 1e3
            ),
        }
    }
}

/// A fault and what follows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trip {
    /// The limiter that tripped ([`Limiter::name`]).
    pub limiter: &'static str,
    /// Why.
    pub fault: Fault,
    /// Hold or stop.
    pub response: Response,
}

impl fmt::Display for Trip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self.response {
            Response::Hold => "protective hold",
            Response::Stop => "stop",
        };
        write!(f, "{what} by {}: {}", self.limiter, self.fault)
    }
}

/// One check on the command path.
pub trait Limiter: Send {
    /// A short name for logs.
    fn name(&self) -> &'static str;

    /// Checks a cycle; `Err` trips the supervisor. Called every cycle while armed, before the
    /// command goes out.
    ///
    /// # Errors
    /// The fault found, with its response.
    fn check(&mut self, cycle: &Cycle) -> Result<(), (Fault, Response)>;

    /// Forgets what earlier cycles taught it (the supervisor re-arms). Nothing by default.
    fn reset(&mut self) {}
}

/// Joint position limits on the targets, and non-finite targets: a hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointPositionLimiter {
    /// The limits (the UR5e's, narrowed as wanted).
    pub limits: JointLimits,
}

impl Limiter for JointPositionLimiter {
    fn name(&self) -> &'static str {
        "joint position"
    }

    fn check(&mut self, cycle: &Cycle) -> Result<(), (Fault, Response)> {
        for (arm, target) in cycle.target.iter().enumerate() {
            for joint in 0..6 {
                let value = target[joint];
                if !value.is_finite() {
                    return Err((Fault::NonFiniteTarget { arm, joint }, Response::Hold));
                }
                let (min, max) = (self.limits.min[joint], self.limits.max[joint]);
                if value < min || value > max {
                    let fault = Fault::JointPosition {
                        arm,
                        joint,
                        value,
                        min,
                        max,
                    };
                    return Err((fault, Response::Hold));
                }
            }
        }
        Ok(())
    }
}

/// Joint speed limits on the commanded motion: the change of each target from the last
/// commanded one (the measured joints on the first cycle after arming) over the period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointVelocityLimiter {
    /// Per-joint speed limits, rad/s.
    pub max_velocity: [f64; 6],
    last: Option<[Joints; 2]>,
}

impl JointVelocityLimiter {
    /// A limiter at these speeds.
    pub fn new(max_velocity: [f64; 6]) -> Self {
        Self {
            max_velocity,
            last: None,
        }
    }
}

impl Limiter for JointVelocityLimiter {
    fn name(&self) -> &'static str {
        "joint velocity"
    }

    fn check(&mut self, cycle: &Cycle) -> Result<(), (Fault, Response)> {
        let from = self.last.unwrap_or(cycle.q);
        for (arm, (target, from)) in cycle.target.iter().zip(&from).enumerate() {
            let steps = target.iter().zip(from.iter()).zip(self.max_velocity);
            for (joint, ((to, from), limit)) in steps.enumerate() {
                let value = ((to - from) / cycle.dt).abs();
                if value.is_nan() || value > limit {
                    let fault = Fault::JointVelocity {
                        arm,
                        joint,
                        value,
                        limit,
                    };
                    return Err((fault, Response::Hold));
                }
            }
        }
        self.last = Some(cycle.target);
        Ok(())
    }

    fn reset(&mut self) {
        self.last = None;
    }
}

/// The object must stay inside an axis-aligned box of the base frame: a hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkspaceLimiter {
    /// Lower corner, m.
    pub min: Vector3<f64>,
    /// Upper corner, m.
    pub max: Vector3<f64>,
}

impl Limiter for WorkspaceLimiter {
    fn name(&self) -> &'static str {
        "workspace"
    }

    fn check(&mut self, cycle: &Cycle) -> Result<(), (Fault, Response)> {
        for axis in 0..3 {
            let value = cycle.object_position[axis];
            let (min, max) = (self.min[axis], self.max[axis]);
            // Written so that NaN trips too.
            if !(value >= min && value <= max) {
                let fault = Fault::Workspace {
                    axis,
                    value,
                    min,
                    max,
                };
                return Err((fault, Response::Hold));
            }
        }
        Ok(())
    }
}

/// The contact force on the object above F_max: a hold (the paper's safety termination).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactForceLimiter {
    /// F_max, N.
    pub max: f64,
}

impl Limiter for ContactForceLimiter {
    fn name(&self) -> &'static str {
        "contact force"
    }

    fn check(&mut self, cycle: &Cycle) -> Result<(), (Fault, Response)> {
        let value = cycle.contact_force.norm();
        if value.partial_cmp(&self.max).is_none_or(|o| o.is_gt()) {
            return Err((
                Fault::ContactForce {
                    value,
                    limit: self.max,
                },
                Response::Hold,
            ));
        }
        Ok(())
    }
}

/// The internal grasp force (the arms squeezing or pulling the peg) above a limit: a hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspForceLimiter {
    /// The limit, N.
    pub max: f64,
}

impl Limiter for GraspForceLimiter {
    fn name(&self) -> &'static str {
        "grasp force"
    }

    fn check(&mut self, cycle: &Cycle) -> Result<(), (Fault, Response)> {
        let value = cycle.grasp_force;
        if value.partial_cmp(&self.max).is_none_or(|o| o.is_gt()) {
            return Err((
                Fault::GraspForce {
                    value,
                    limit: self.max,
                },
                Response::Hold,
            ));
        }
        Ok(())
    }
}

/// No fresh state from an arm for longer than a limit: stop commanding.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreshnessLimiter {
    /// The oldest state the bridge commands on, s.
    pub max_age: f64,
}

impl Limiter for FreshnessLimiter {
    fn name(&self) -> &'static str {
        "state freshness"
    }

    fn check(&mut self, cycle: &Cycle) -> Result<(), (Fault, Response)> {
        for (arm, &age) in cycle.state_age.iter().enumerate() {
            if age.partial_cmp(&self.max_age).is_none_or(|o| o.is_gt()) {
                let fault = Fault::StaleState {
                    arm,
                    age,
                    limit: self.max_age,
                };
                return Err((fault, Response::Stop));
            }
        }
        Ok(())
    }
}

/// Where the supervisor stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// Not commanding until armed (the state at start).
    Disarmed,
    /// Commanding what passes every limiter.
    Armed,
    /// A protective hold: the last safe command is repeated.
    Held(Trip),
    /// Nothing is commanded.
    Stopped(Trip),
}

/// What to do with the cycle's command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Send these joint targets.
    Command([Joints; 2]),
    /// Dry run: these would have been sent; send nothing.
    DryRun([Joints; 2]),
    /// Send nothing.
    Idle,
}

/// The supervisor's answer for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gate {
    /// What to send.
    pub decision: Decision,
    /// The trip that happened in this cycle, if one did (reported once, for the log).
    pub tripped: Option<Trip>,
}

/// Why [`Supervisor::arm`] refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ArmError {
    /// The last cycle seen would trip a limiter: arming would trip at once.
    #[error("cannot arm: {0}")]
    WouldTrip(Trip),
}

/// The limiters and the mode.
pub struct Supervisor {
    limiters: Vec<Box<dyn Limiter>>,
    mode: Mode,
    dry_run: bool,
    last_safe: Option<[Joints; 2]>,
    trips: u64,
}

impl fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<_> = self.limiters.iter().map(|l| l.name()).collect();
        f.debug_struct("Supervisor")
            .field("limiters", &names)
            .field("mode", &self.mode)
            .field("dry_run", &self.dry_run)
            .field("trips", &self.trips)
            .finish()
    }
}

/// The limits of [`Supervisor::standard`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Joint position and speed limits.
    pub joints: JointLimits,
    /// The object's workspace box, lower and upper corner, m.
    pub workspace: (Vector3<f64>, Vector3<f64>),
    /// F_max, N.
    pub max_contact_force: f64,
    /// The internal grasp force limit, N.
    pub max_grasp_force: f64,
    /// The oldest state commanded on, s.
    pub max_state_age: f64,
}

impl Supervisor {
    /// A disarmed supervisor over `limiters`, checked in order; `dry_run` never commands.
    pub fn new(limiters: Vec<Box<dyn Limiter>>, dry_run: bool) -> Self {
        Self {
            limiters,
            mode: Mode::Disarmed,
            dry_run,
            last_safe: None,
            trips: 0,
        }
    }

    /// Every limiter of this module, in the order freshness, joint position, joint velocity,
    /// workspace, contact force, grasp force.
    pub fn standard(limits: &Limits, dry_run: bool) -> Self {
        let limiters: Vec<Box<dyn Limiter>> = vec![
            Box::new(FreshnessLimiter {
                max_age: limits.max_state_age,
            }),
            Box::new(JointPositionLimiter {
                limits: limits.joints,
            }),
            Box::new(JointVelocityLimiter::new(limits.joints.max_velocity)),
            Box::new(WorkspaceLimiter {
                min: limits.workspace.0,
                max: limits.workspace.1,
            }),
            Box::new(ContactForceLimiter {
                max: limits.max_contact_force,
            }),
            Box::new(GraspForceLimiter {
                max: limits.max_grasp_force,
            }),
        ];
        Self::new(limiters, dry_run)
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Whether this supervisor never commands.
    pub fn dry_run(&self) -> bool {
        self.dry_run
    }

    /// Trips since construction.
    pub fn trips(&self) -> u64 {
        self.trips
    }

    /// Arms, clearing a latched hold or stop, if `cycle` (the newest state, with the command
    /// the control law wants) passes every limiter. The limiters forget earlier cycles first.
    ///
    /// # Errors
    /// The trip the cycle would cause; the mode is unchanged.
    pub fn arm(&mut self, cycle: &Cycle) -> Result<(), ArmError> {
        self.reset_limiters();
        let trip = self.first_trip(cycle);
        // The check taught the limiters this cycle; the first armed cycle starts afresh.
        self.reset_limiters();
        if let Some(trip) = trip {
            return Err(ArmError::WouldTrip(trip));
        }
        self.mode = Mode::Armed;
        self.last_safe = None;
        Ok(())
    }

    /// Disarms: nothing more is commanded until the next [`arm`](Self::arm).
    pub fn disarm(&mut self) {
        self.mode = Mode::Disarmed;
        self.last_safe = None;
    }

    fn reset_limiters(&mut self) {
        for l in &mut self.limiters {
            l.reset();
        }
    }

    /// The most severe trip of `cycle` (the first limiter's, among equals).
    fn first_trip(&mut self, cycle: &Cycle) -> Option<Trip> {
        let mut worst: Option<Trip> = None;
        for l in &mut self.limiters {
            if let Err((fault, response)) = l.check(cycle) {
                let trip = Trip {
                    limiter: l.name(),
                    fault,
                    response,
                };
                if worst.is_none_or(|w| response > w.response) {
                    worst = Some(trip);
                }
            }
        }
        worst
    }

    /// Decides what this cycle sends. While armed, every limiter checks the cycle: the target
    /// goes out if all pass; otherwise the trip is latched (a hold repeats the last safe
    /// command, a stop sends nothing). Disarmed or stopped, nothing is sent; held, the last safe
    /// command is repeated (and nothing if none had passed yet).
    pub fn gate(&mut self, cycle: &Cycle) -> Gate {
        let mut tripped = None;
        if self.mode == Mode::Armed {
            match self.first_trip(cycle) {
                None => self.last_safe = Some(cycle.target),
                Some(trip) => {
                    self.trips += 1;
                    tripped = Some(trip);
                    self.mode = match trip.response {
                        Response::Hold => Mode::Held(trip),
                        Response::Stop => Mode::Stopped(trip),
                    };
                }
            }
        }
        let send = match self.mode {
            Mode::Armed | Mode::Held(_) => self.last_safe,
            Mode::Disarmed | Mode::Stopped(_) => None,
        };
        let decision = match send {
            Some(targets) if self.dry_run => Decision::DryRun(targets),
            Some(targets) => Decision::Command(targets),
            None => Decision::Idle,
        };
        Gate { decision, tripped }
    }
}
