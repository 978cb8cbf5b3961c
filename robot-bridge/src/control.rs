//! The bridge's control loop: the simulation's double loop and policy, driven by two arms'
//! measured state instead of a rapier scene.
//!
//! [`ControlLoop::cycle`] is one low-level period (500 Hz on e-Series controllers), given both
//! arms' newest [`RobotState`]s:
//!
//! 1. **Measure.** Joints and joint speeds from `actual_q` and `actual_qd`; each arm's wrench on
//!    the object from its `actual_TCP_force` ([`frames::wrist_wrench`]); both brought to the
//!    same instant (below); the object's pose from both arms' kinematics (the closed chain), and
//!    the environment's wrench on it, `F_env`, from the two wrist wrenches and the object model
//!    (paper Eq. 2, solved for `F_L`, quasi-statically: the desired trajectory is piecewise
//!    linear, as in the controller).
//! 2. **Policy**, every `substeps` cycles (20 Hz): the running policy's mean action on the same
//!    observation the simulation builds ([`controller::insertion`]), the depth measured from the
//!    kinematics against the nominal hole; the staged planner target; `set_action`.
//! 3. **Control.** [`DoubleLoop::step`] gives both arms' joint targets.
//! 4. **Check.** The task's own limits end the episode as in training (F_max, the chain's
//!    residual, the internal force); the [`Supervisor`] gates the targets (a hold or a stop,
//!    with its reason), and a hot-swapped policy, if one was offered, takes over between two
//!    cycles ([`ActivePolicy::swap_if_offered`]).
//!
//! # Two controllers, two instants
//! The two arms' controllers are not synchronised: each samples its arm on its own 2 ms clock,
//! and a cycle gets one state that arrived just now and one up to a period older (or, when its
//! controller sent nothing new that period, the same state again, older still). `F_env` is the
//! sum of the two wrist wrenches, where the arms' internal squeeze cancels only if both are
//! read at the same instant: read a period apart, the squeeze's oscillation after a contact
//! (about 20 Hz, 10 N at each wrist on the emulated arms) leaked into `F_env` as a force of
//! 5-10 N that no contact made, and `F_max` tripped on it. So each wrist wrench is carried
//! forward by its state's age (at most one period) to the cycle's instant, along its change
//! between that arm's last two readings over the controller time between them (`timestamp`).
//! The joints are not: carried along `actual_qd` as well, the emulated trials did worse (14.6
//! successes of 20 against 16.0, 6 runs each), and a period's skew moves the object's pose
//! from the kinematics by about 0.1 mm. The simulation measures both arms at once and needs
//! none of this.
//!
//! Nothing here does IO, reads a clock or allocates after construction: time arrives as the
//! states' ages, and the caller ([`crate::run`]) moves bytes.

use crate::client::RobotState;
use crate::frames::{self, ur_base};
use crate::hotswap::ActivePolicy;
use crate::safety::{Cycle, Gate, Limits, Supervisor, Trip};
use actor::env::EnvParams;
use controller::action::FULL_ACTION_DIM;
use controller::chain::ClosedChain;
use controller::double_loop::{DoubleLoop, DoubleLoopParams, Measured};
use controller::error::ControlError;
use controller::grasp::GraspDecomposition;
use controller::insertion::{
    FORCE_CHANNELS, FORCE_SCALE, ForceWindow, Insertion, InsertionParams, MOTION_DIM, MotionInput,
    depth_in_bore, internal_force, motion_state, unsafe_outcome,
};
use controller::se3::Wrench;
use controller::task::{Outcome, RewardInput, RewardParams, reward};
use controller::ur::{JointLimits, Joints};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use thiserror::Error;

/// Everything fixed about the bridge's control.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlParams {
    /// The double loop, as in training.
    pub control: DoubleLoopParams,
    /// The insertion's rules, as in training.
    pub task: InsertionParams,
    /// The reward's constants (the bridge reports the return it would have been given).
    pub reward: RewardParams,
    /// Both arms and their grasps.
    pub chain: ClosedChain,
    /// The peg's pose fully inserted in the nominal hole.
    pub goal: Isometry3<f64>,
    /// The nominal hole's mouth.
    pub mouth: Isometry3<f64>,
    /// The distance from the nominal hole's axis within which the tip counts as in the bore, m:
    /// the bore's radius plus the largest hole-position error the bridge expects (the robot
    /// does not know where the real hole is; the simulation measures against the real one).
    pub depth_radius: f64,
    /// The supervisor's limits.
    pub limits: Limits,
    /// Compute and check everything, command nothing.
    pub dry_run: bool,
}

impl ControlParams {
    /// The training environment's control towards the fully inserted peg centroid `goal`:
    /// the nominal hole below it, the tip counted in the bore up to `hole_error` (m) off its
    /// axis, the supervisor's F_max and grasp limit the task's own, a workspace box 5 cm around
    /// the box targets are drawn from and the peg's start above it, and state older than
    /// `max_state_age` (s) a stop.
    pub fn from_env(
        env: &EnvParams,
        goal: &Vector3<f64>,
        hole_error: f64,
        max_state_age: f64,
        dry_run: bool,
    ) -> Self {
        let margin = Vector3::repeat(0.05);
        let start = env.start_pose().translation.vector;
        let low = env.target_center - 0.5 * env.target_box - margin;
        let high = (env.target_center + 0.5 * env.target_box).sup(&start) + margin;
        Self {
            control: env.control,
            task: env.task,
            reward: env.reward,
            chain: env.scene.layout.chain(),
            goal: Isometry3::translation(goal.x, goal.y, goal.z),
            mouth: env.nominal_mouth(goal),
            depth_radius: env.scene.hole.bore_radius(env.scene.peg.radius) + hole_error,
            limits: Limits {
                joints: JointLimits::UR5E,
                workspace: (low, high),
                max_contact_force: env.task.f_max,
                max_grasp_force: env.task.internal_force_max,
                max_state_age,
            },
            dry_run,
        }
    }
}

/// Why the control loop cannot go on.
#[derive(Debug, Error)]
pub enum ControlLoopError {
    /// An arm's state holds a NaN or an infinity.
    #[error("arm {arm}: the controller's state is not finite ({field})")]
    NonFiniteState {
        /// The arm.
        arm: usize,
        /// The field.
        field: &'static str,
    },
    /// The controller refused a measurement or an action.
    #[error("control: {0}")]
    Control(#[from] ControlError),
    /// The policy could not act on the observation.
    #[error("policy: {0}")]
    Policy(#[from] learner::LearnerError),
    /// The policy's action is not finite.
    #[error("the policy's action is not finite: {0:?}")]
    NonFiniteAction(Vec<f64>),
}

/// What one cycle measured, planned and decided: the record of a bridge run at the low-level
/// rate (telemetry, MCAP).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleRecord {
    /// Cycles since the episode started.
    pub cycle: u64,
    /// High-level steps taken.
    pub step: usize,
    /// The estimated environment wrench on the peg, world frame, about its tip.
    pub f_env: Wrench,
    /// The wrench each end-effector applies to the peg, world frame, about its tool centre
    /// point.
    pub wrist: [Wrench; 2],
    /// Both arms' measured joints, rad.
    pub q: [Joints; 2],
    /// The joint targets the control law wanted, rad.
    pub target: [Joints; 2],
    /// The peg's pose from both arms' kinematics.
    pub object: Isometry3<f64>,
    /// The insertion depth by kinematics, against the nominal hole, m.
    pub depth: f64,
    /// The largest internal force between the grippers, N.
    pub grasp_force: f64,
    /// The outer impedance in force `(B_d, K_d)`, `None` with the outer loop off.
    pub impedance: Option<(Vector3<f64>, Vector3<f64>)>,
    /// The running policy's version.
    pub policy_version: u64,
    /// The supervisor's answer.
    pub gate: Gate,
    /// The supervisor's mode after it.
    pub mode: crate::safety::Mode,
    /// The policy swapped in before this cycle, if one was.
    pub swapped: Option<u64>,
    /// The episode's outcome after this cycle.
    pub outcome: Outcome,
    /// Whether the policy acted in this cycle.
    pub policy_step: bool,
    /// The motion state the policy acted on (scaled, as it saw it), from the last policy step.
    pub motion: [f64; MOTION_DIM],
    /// The policy's raw action from the last policy step; the first `action_dim` entries.
    pub action: [f64; FULL_ACTION_DIM],
    /// Entries of the action.
    pub action_dim: usize,
    /// Action entries clipped to [-1, 1] at the last policy step.
    pub clipped: usize,
    /// The reward of the high-level step this cycle ended, if it ended one.
    pub reward: Option<f64>,
}

/// One episode's control on two arms, running the policy it borrows (so that a policy swapped
/// in during one episode runs the next).
pub struct ControlLoop<'p> {
    p: ControlParams,
    bases: [UnitQuaternion<f64>; 2],
    control: DoubleLoop,
    insertion: Insertion,
    supervisor: Supervisor,
    policy: &'p mut ActivePolicy,
    measured: Measured,
    qd: [Joints; 2],
    /// Each arm's last two wrist readings, unaligned, with their controller timestamps.
    wrists: [WristTrack; 2],
    object: Isometry3<f64>,
    residual: f64,
    depth: f64,
    grasp_force: f64,
    /// The last `task.f_max_window` F_env samples, and their mean: the force F_max judges.
    force_window: ForceWindow,
    judged_force: Vector3<f64>,
    motion: Vec<f64>,
    /// The last `substeps` F_env samples, scaled, as a ring starting at `head`.
    history: Vec<f64>,
    head: usize,
    /// The force history in order, oldest first, for the policy.
    forces: Vec<f64>,
    action: Vec<f64>,
    target: [Joints; 2],
    prev_distance: f64,
    residual_sq: f64,
    cycle: u64,
    substep: usize,
    step: usize,
    outcome: Outcome,
    max_force: f64,
    clipped: usize,
    last_clipped: usize,
    episode_return: f64,
}

impl std::fmt::Debug for ControlLoop<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlLoop")
            .field("cycle", &self.cycle)
            .field("step", &self.step)
            .field("outcome", &self.outcome)
            .field("supervisor", &self.supervisor)
            .finish_non_exhaustive()
    }
}

/// Both arms' state, checked finite.
fn checked(states: &[RobotState; 2]) -> Result<(), ControlLoopError> {
    for (arm, s) in states.iter().enumerate() {
        for (field, values) in [
            ("actual_q", &s.actual_q),
            ("actual_qd", &s.actual_qd),
            ("actual_TCP_force", &s.actual_tcp_force),
        ] {
            if values.iter().any(|v| !v.is_finite()) {
                return Err(ControlLoopError::NonFiniteState { arm, field });
            }
        }
    }
    Ok(())
}

/// One arm's last two distinct wrist readings, each with its controller `timestamp`, s: the
/// change a reading is carried forward along.
#[derive(Debug, Clone, Copy, Default)]
struct WristTrack {
    previous: Option<(f64, Wrench)>,
    latest: Option<(f64, Wrench)>,
}

impl WristTrack {
    /// Takes the reading `wrist` stamped `timestamp` and returns the newest reading carried
    /// forward by `age` s. A repeated timestamp is the same package read again (a cycle on
    /// which its arm sent nothing new), so it is carried further; a timestamp that went back is
    /// a restarted controller, and starts the track over.
    fn aligned(&mut self, timestamp: f64, wrist: Wrench, age: f64) -> Wrench {
        let (t1, w1) = match self.latest {
            Some(latest) if timestamp == latest.0 => latest,
            Some(latest) if timestamp > latest.0 => {
                self.previous = Some(latest);
                (timestamp, wrist)
            }
            _ => {
                self.previous = None;
                (timestamp, wrist)
            }
        };
        self.latest = Some((t1, w1));
        match self.previous {
            Some((t0, w0)) => {
                // No further than the last change reaches: a controller whose clock stepped
                // by less than a period must not scale it up.
                let k = (age / (t1 - t0)).min(1.0);
                let change = w1 - w0;
                Wrench::new(w1.force + change.force * k, w1.torque + change.torque * k)
            }
            None => w1,
        }
    }
}

impl<'p> ControlLoop<'p> {
    /// An episode starting from both arms' current state, under `policy`, disarmed.
    ///
    /// # Errors
    /// A state that is not finite.
    pub fn new(
        p: ControlParams,
        policy: &'p mut ActivePolicy,
        states: &[RobotState; 2],
    ) -> Result<ControlLoop<'p>, ControlLoopError> {
        checked(states)?;
        let bases = p.chain.arms.map(|arm| ur_base(&arm.base).rotation);
        let q = states.map(|s| Joints::from_row_slice(&s.actual_q));
        let object = p.chain.object_from_joints(&q).pose;
        let control = DoubleLoop::new(p.chain, p.control, &object);
        let insertion = Insertion::new(&p.task, p.goal, &p.mouth.translation.vector);
        let supervisor = Supervisor::standard(&p.limits, p.dry_run);
        let n = p.control.substeps;
        let mut this = ControlLoop {
            bases,
            control,
            insertion,
            supervisor,
            policy,
            measured: Measured {
                q,
                wrist: [Wrench::zero(); 2],
                env: Wrench::zero(),
            },
            qd: [Joints::zeros(); 2],
            wrists: [WristTrack::default(); 2],
            object,
            residual: 0.0,
            depth: 0.0,
            grasp_force: 0.0,
            force_window: ForceWindow::new(p.task.f_max_window),
            judged_force: Vector3::zeros(),
            motion: Vec::with_capacity(MOTION_DIM),
            history: vec![0.0; n * FORCE_CHANNELS],
            head: 0,
            forces: vec![0.0; n * FORCE_CHANNELS],
            action: vec![0.0; p.control.actions.dim()],
            target: q,
            prev_distance: 0.0,
            residual_sq: 0.0,
            cycle: 0,
            substep: 0,
            step: 0,
            outcome: Outcome::Running,
            max_force: 0.0,
            clipped: 0,
            last_clipped: 0,
            episode_return: 0.0,
            p,
        };
        this.measure(states, [0.0; 2]);
        // As in the simulation, the window fills from the first cycle on.
        this.force_window.clear();
        // The first observation repeats the first reading, as a reset's does.
        let sample = this.measured.env.force * FORCE_SCALE;
        for chunk in this.history.chunks_exact_mut(FORCE_CHANNELS) {
            chunk.copy_from_slice(sample.as_slice());
        }
        Ok(this)
    }

    /// Both arms' states, their wrenches carried forward by the states' ages (see the module
    /// docs).
    fn measure(&mut self, states: &[RobotState; 2], state_age: [f64; 2]) {
        for (arm, s) in states.iter().enumerate() {
            // Older than a period, a state is stale, and the supervisor's to judge.
            let age = state_age[arm].clamp(0.0, self.p.control.dt);
            self.measured.q[arm] = Joints::from_row_slice(&s.actual_q);
            self.qd[arm] = Joints::from_row_slice(&s.actual_qd);
            let wrist = frames::wrist_wrench(&self.bases[arm], &s.actual_tcp_force);
            self.measured.wrist[arm] = self.wrists[arm].aligned(s.timestamp, wrist, age);
        }
        let estimate = self.p.chain.object_from_joints(&self.measured.q);
        self.object = estimate.pose;
        self.residual = estimate.residual_m;
        let grasp = GraspDecomposition::at_pose(&self.object, &self.p.chain.grasp);
        // The simulation's estimate when `sim.env_force = "wrists"`: one definition for both.
        self.measured.env =
            self.control
                .env_from_wrists(&self.object, &grasp, &self.measured.wrist);
        let tip = self.object * nalgebra::Point3::from(self.p.control.env_point);
        self.depth = depth_in_bore(&self.p.mouth, &tip.coords, self.p.depth_radius);
        self.grasp_force = internal_force(&grasp, &self.measured.wrist);
        self.judged_force = self.force_window.push(&self.measured.env.force);
    }

    fn safety_cycle(&self, state_age: [f64; 2], target: [Joints; 2]) -> Cycle {
        Cycle {
            dt: self.p.control.dt,
            state_age,
            q: self.measured.q,
            target,
            object_position: self.object.translation.vector,
            contact_force: self.judged_force,
            grasp_force: self.grasp_force,
        }
    }

    /// Arms the supervisor on the last measurement, holding the arms where they are.
    ///
    /// # Errors
    /// The limiter that would trip at once.
    pub fn arm(&mut self, state_age: [f64; 2]) -> Result<(), crate::safety::ArmError> {
        let cycle = self.safety_cycle(state_age, self.measured.q);
        self.supervisor.arm(&cycle)
    }

    /// Disarms: nothing more is commanded.
    pub fn disarm(&mut self) {
        self.supervisor.disarm();
    }

    /// The supervisor.
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// The joints last measured, rad.
    pub fn joints(&self) -> &[Joints; 2] {
        &self.measured.q
    }

    /// The running policy's version.
    pub fn policy_version(&self) -> u64 {
        self.policy.version()
    }

    /// The episode's outcome so far.
    pub fn outcome(&self) -> Outcome {
        self.outcome
    }

    /// High-level steps taken.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// The largest `|F_env|` estimated so far, N.
    pub fn max_force(&self) -> f64 {
        self.max_force
    }

    /// The sum of the rewards so far.
    pub fn episode_return(&self) -> f64 {
        self.episode_return
    }

    /// Action entries clipped to [-1, 1] so far.
    pub fn clipped(&self) -> usize {
        self.clipped
    }

    /// The insertion depth by kinematics at the last cycle, m.
    pub fn depth(&self) -> f64 {
        self.depth
    }

    /// A cycle without a fresh state: the supervisor sees the last one with its age, and its
    /// freshness limit stops commanding once the age passes it.
    pub fn stale(&mut self, state_age: [f64; 2]) -> Gate {
        let cycle = self.safety_cycle(state_age, self.target);
        self.supervisor.gate(&cycle)
    }

    /// One low-level cycle on both arms' newest states, `state_age` s old (see the module docs).
    /// Once the episode has ended, the targets stay where they were and the supervisor holds
    /// them.
    ///
    /// # Errors
    /// A state that is not finite, or a policy or controller failure; the caller stops
    /// commanding.
    pub fn cycle(
        &mut self,
        states: &[RobotState; 2],
        state_age: [f64; 2],
    ) -> Result<CycleRecord, ControlLoopError> {
        checked(states)?;
        let swapped = self.policy.swap_if_offered();
        self.measure(states, state_age);
        let n = self.p.control.substeps;
        let f = self.measured.env.force;
        self.max_force = self.max_force.max(f.norm());
        let running = self.outcome == Outcome::Running;
        let mut policy_step = false;
        let mut step_reward = None;
        if running && self.cycle > 0 {
            let at = self.head * FORCE_CHANNELS;
            self.history[at..at + FORCE_CHANNELS].copy_from_slice((f * FORCE_SCALE).as_slice());
            self.head = (self.head + 1) % n;
        }
        if running && self.substep == n {
            // A high-level step has ended: success and the time limit, as the simulation checks
            // them at the end of its step.
            self.substep = 0;
            self.step += 1;
            self.outcome = if self.depth >= self.p.task.insertion_depth {
                Outcome::Success
            } else if self.step >= self.p.task.episode_steps {
                Outcome::TimeLimit
            } else {
                Outcome::Running
            };
            step_reward = Some(self.step_reward());
        }
        if self.outcome == Outcome::Running && self.substep == 0 {
            self.act()?;
            policy_step = true;
        }
        if self.outcome == Outcome::Running {
            match self.control.step(&self.measured) {
                Ok(out) => self.target = out.q_target,
                Err(ControlError::Ik { .. }) => {
                    // A step cut short counts, as in the simulation.
                    self.outcome = Outcome::Unreachable;
                    self.step += 1;
                    step_reward = Some(self.step_reward());
                }
                Err(e) => return Err(e.into()),
            }
        }
        if self.outcome == Outcome::Running
            && let Some(o) = unsafe_outcome(
                &self.p.task,
                &self.judged_force,
                self.residual,
                self.grasp_force,
            )
        {
            self.outcome = o;
            self.step += 1;
            step_reward = Some(self.step_reward());
        }
        if self.outcome == Outcome::Running {
            self.substep += 1;
        }
        let cycle = self.safety_cycle(state_age, self.target);
        let gate = self.supervisor.gate(&cycle);
        let record = CycleRecord {
            cycle: self.cycle,
            step: self.step,
            f_env: self.measured.env,
            wrist: self.measured.wrist,
            q: self.measured.q,
            target: self.target,
            object: self.object,
            depth: self.depth,
            grasp_force: self.grasp_force,
            impedance: self.control.action().impedance,
            policy_version: self.policy.version(),
            gate,
            mode: self.supervisor.mode(),
            swapped,
            outcome: self.outcome,
            policy_step,
            motion: std::array::from_fn(|i| self.motion.get(i).copied().unwrap_or(0.0)),
            action: std::array::from_fn(|i| self.action.get(i).copied().unwrap_or(0.0)),
            action_dim: self.action.len(),
            clipped: self.last_clipped,
            reward: step_reward,
        };
        self.cycle += 1;
        Ok(record)
    }

    /// The policy's action on the current observation, set on the double loop with the staged
    /// target.
    fn act(&mut self) -> Result<(), ControlLoopError> {
        let n = self.p.control.substeps;
        for k in 0..n {
            let from = ((self.head + k) % n) * FORCE_CHANNELS;
            let to = k * FORCE_CHANNELS;
            self.forces[to..to + FORCE_CHANNELS]
                .copy_from_slice(&self.history[from..from + FORCE_CHANNELS]);
        }
        let input = MotionInput {
            measured: &self.measured,
            qd: &self.qd,
            goal: self.insertion.goal(),
            depth: self.depth,
            t: self.step,
            episode_steps: self.p.task.episode_steps,
        };
        motion_state(&self.p.chain, &input, &mut self.motion);
        self.policy
            .policy()
            .act(&self.motion, &self.forces, &mut self.action)?;
        if self.action.iter().any(|a| !a.is_finite()) {
            return Err(ControlLoopError::NonFiniteAction(self.action.clone()));
        }
        self.prev_distance = self.insertion.distance(&self.object);
        self.residual_sq = self
            .action
            .iter()
            .take(3)
            .map(|a| a.clamp(-1.0, 1.0).powi(2))
            .sum();
        let target = self.insertion.target(&self.p.task, &self.object);
        let axes = self.insertion.residual_axes(&self.p.task);
        self.clipped += self
            .control
            .set_action(&target, &self.object, &self.action, axes)?;
        Ok(())
    }

    fn step_reward(&mut self) -> f64 {
        let r = reward(
            &self.p.reward,
            self.outcome,
            RewardInput {
                prev_distance: self.prev_distance,
                distance: self.insertion.distance(&self.object),
                force: self.measured.env.force.norm(),
                residual_sq: self.residual_sq,
            },
            self.step,
            self.p.task.episode_steps,
        );
        self.episode_return += r;
        r
    }

    /// The trip latched, if the supervisor holds or stopped.
    pub fn trip(&self) -> Option<Trip> {
        match self.supervisor.mode() {
            crate::safety::Mode::Held(t) | crate::safety::Mode::Stopped(t) => Some(t),
            _ => None,
        }
    }
}
