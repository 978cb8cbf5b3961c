//! The double-loop impedance controller as one step (paper Fig. 2 and Algorithm 1).
//!
//! High level (20 Hz, [`DoubleLoop::set_action`]): the PD planner gives the sub-goal `X_g`, the
//! policy adds `a_x` (`X_d^o = X_g + a_x`) and sets the outer impedance `a_p`. Within a
//! high-level period the desired object position ramps linearly from the last sub-goal to the
//! new one, so the arms never see a step.
//!
//! Low level (500 Hz, [`DoubleLoop::step`]):
//! 1. the outer impedance (Eq. 8) turns the environment force into an object adjustment,
//!    `X_o = X_d^o + X_e^o`;
//! 2. the closed chain (Eq. 1) gives each end-effector's desired pose `X_d^i`, the shared-force
//!    decomposition (Eq. 4) its desired wrench `F_d^i`;
//! 3. the inner impedance (Eq. 9) adjusts each end-effector by `F_d^i - F_i`,
//!    `X_i = X_d^i ⊕ X_e^i`;
//! 4. closed-form inverse kinematics, nearest to the measured joints, gives the joint targets.
//!
//! The desired trajectory is piecewise linear, so its acceleration inside a period is zero and
//! the inertial wrench fed forward is zero; gravity and the environment wrench are shared.

use crate::action::{Action, ActionMap, FULL_ACTION_DIM, ResidualAxes};
use crate::chain::{ClosedChain, ObjectEstimate};
use crate::error::ControlError;
use crate::grasp::{GraspDecomposition, ObjectModel, arm_demand, env_from_wrists};
use crate::impedance::{ImpedanceFilter, ImpedanceParams};
use crate::planner::{PdPlanner, PlannerParams};
use crate::se3::{Wrench, displace, pose_is_finite};
use crate::ur::Joints;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};

/// Everything fixed about one double loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DoubleLoopParams {
    /// Low-level period, s.
    pub dt: f64,
    /// Low-level steps per high-level step (25 for 500 Hz under 20 Hz).
    pub substeps: usize,
    /// The held object.
    pub object: ObjectModel,
    /// Where the environment's wrench acts, object frame (the peg's tip).
    pub env_point: Vector3<f64>,
    /// Outer-loop desired inertia `M_d^o` per axis, kg (fixed, paper IV.C).
    pub outer_mass: Vector3<f64>,
    /// Inner-loop impedance per end-effector axis `[x y z rx ry rz]`.
    pub inner: ImpedanceParams<6>,
    /// The policy's action mapping, including the outer loop's variant.
    pub actions: ActionMap,
    /// The PD planner.
    pub planner: PlannerParams,
}

/// What the arms measured at this low-level step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// Both arms' joint angles, rad.
    pub q: [Joints; 2],
    /// The wrench each end-effector applies to the object, world frame, about its grasp point.
    pub wrist: [Wrench; 2],
    /// The environment's wrench on the object, world frame, about the contact point
    /// ([`DoubleLoopParams::env_point`]).
    pub env: Wrench,
}

/// Everything one low-level step computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutput {
    /// The object's pose from both arms' kinematics.
    pub object: ObjectEstimate,
    /// `X_d^o`, the planned object pose at this step.
    pub object_desired: Isometry3<f64>,
    /// `X_o`, the compliant object pose after the outer loop.
    pub object_compliant: Isometry3<f64>,
    /// `X_e^o`, the outer loop's adjustment, m.
    pub outer_offset: Vector3<f64>,
    /// `X_d^i`, each end-effector's pose on the compliant object.
    pub ee_desired: [Isometry3<f64>; 2],
    /// `F_d^i`, each end-effector's desired wrench on the object.
    pub wrench_desired: [Wrench; 2],
    /// `X_i`, each end-effector's commanded pose after the inner loop.
    pub ee_commanded: [Isometry3<f64>; 2],
    /// `q_d`, both arms' joint targets, rad.
    pub q_target: [Joints; 2],
}

/// The double loop's state between steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DoubleLoop {
    params: DoubleLoopParams,
    chain: ClosedChain,
    planner: PdPlanner,
    outer: ImpedanceFilter<3>,
    inner: [ImpedanceFilter<6>; 2],
    ramp_from: Vector3<f64>,
    ramp_to: Vector3<f64>,
    ramp_step: usize,
    orientation: UnitQuaternion<f64>,
    action: Action,
}

impl DoubleLoop {
    /// A loop at rest holding the object at `object`, the pose it will keep until the first
    /// [`DoubleLoop::set_action`].
    pub fn new(chain: ClosedChain, params: DoubleLoopParams, object: &Isometry3<f64>) -> Self {
        let p = object.translation.vector;
        let (action, _) = params
            .actions
            .map(&[0.0; FULL_ACTION_DIM][..params.actions.dim()])
            .expect("the zero action is always valid");
        Self {
            params,
            chain,
            planner: PdPlanner::new(params.planner),
            outer: ImpedanceFilter::new(params.dt),
            inner: [ImpedanceFilter::new(params.dt); 2],
            ramp_from: p,
            ramp_to: p,
            ramp_step: params.substeps,
            orientation: object.rotation,
            action,
        }
    }

    /// The closed chain this loop drives.
    pub fn chain(&self) -> &ClosedChain {
        &self.chain
    }

    /// The fixed parameters.
    pub fn params(&self) -> &DoubleLoopParams {
        &self.params
    }

    /// The action in force.
    pub fn action(&self) -> &Action {
        &self.action
    }

    /// A new high-level step: the planner's sub-goal toward `target` from the object's measured
    /// pose `object`, plus the policy's `raw` action, of whose position change only `axes` act
    /// (the action in force, [`DoubleLoop::action`], has the others zeroed). Returns how many
    /// raw entries were clipped. On error nothing changes and the previous action stays in
    /// force.
    pub fn set_action(
        &mut self,
        target: &Isometry3<f64>,
        object: &Isometry3<f64>,
        raw: &[f64],
        axes: ResidualAxes,
    ) -> Result<usize, ControlError> {
        if !pose_is_finite(target) {
            return Err(ControlError::NonFinite { input: "target" });
        }
        if !pose_is_finite(object) {
            return Err(ControlError::NonFinite {
                input: "object pose",
            });
        }
        let (mut action, clipped) = self.params.actions.map(raw)?;
        action.dx = axes.apply(action.dx);
        let x_g = self
            .planner
            .step(&object.translation.vector, &target.translation.vector);
        self.ramp_from = self.desired_position();
        self.ramp_to = x_g + action.dx;
        self.ramp_step = 0;
        self.orientation = target.rotation;
        self.action = action;
        Ok(clipped)
    }

    /// One low-level step. On error (a non-finite input, an unreachable pose) the state is left
    /// as it was, so the caller can hold its last command.
    pub fn step(&mut self, m: &Measured) -> Result<StepOutput, ControlError> {
        check_measured(m)?;
        let object = self.chain.object_from_joints(&m.q);
        let next_step = (self.ramp_step + 1).min(self.params.substeps);
        let desired_p = self.ramp_at(next_step);
        let object_desired = Isometry3::from_parts(Translation3::from(desired_p), self.orientation);

        // Outer loop (Eq. 8): the object yields to the environment's force.
        let mut outer = self.outer;
        let outer_offset = match self.action.impedance {
            Some((b, k)) => {
                let params = ImpedanceParams {
                    m: self.params.outer_mass,
                    b,
                    k,
                };
                outer.step(&m.env.force, &params)?
            }
            None => Vector3::zeros(),
        };
        let object_compliant = Isometry3::from_parts(
            Translation3::from(desired_p + outer_offset),
            self.orientation,
        );

        // Closed chain (Eq. 1) and shared force (Eq. 4) on the compliant object.
        let ee_desired = self.chain.ee_poses(&object_compliant);
        let grasp = GraspDecomposition::at_pose(&object_compliant, &self.chain.grasp);
        let r_env = object_compliant.rotation * self.params.env_point;
        let demand = arm_demand(&Wrench::zero(), &self.params.object, &m.env, &r_env);
        let wrench_desired = grasp.shared(&demand);

        // Inner loops (Eq. 9): each end-effector yields to its force error.
        let mut inner = self.inner;
        let mut ee_commanded = ee_desired;
        for i in 0..2 {
            let e: Vector6<f64> = (wrench_desired[i] - m.wrist[i]).to_vector();
            let dx = inner[i].step(&e, &self.params.inner)?;
            ee_commanded[i] = displace(&ee_desired[i], &dx);
        }

        let q_target = self.chain.joint_targets(&ee_commanded, &m.q)?;

        self.outer = outer;
        self.inner = inner;
        self.ramp_step = next_step;
        Ok(StepOutput {
            object,
            object_desired,
            object_compliant,
            outer_offset,
            ee_desired,
            wrench_desired,
            ee_commanded,
            q_target,
        })
    }

    /// `F_env` as a robot without a sensor at the contact estimates it, about
    /// [`DoubleLoopParams::env_point`]: paper Eq. 2 from both wrist wrenches, the object's
    /// inertial wrench neglected (the robot bridge's estimate). `object` is the pose the joints
    /// give ([`ClosedChain::object_from_joints`]) and `grasp` its decomposition
    /// (`GraspDecomposition::at_pose(object, &chain.grasp)`), which the caller has already
    /// computed for its other checks.
    pub fn env_from_wrists(
        &self,
        object: &Isometry3<f64>,
        grasp: &GraspDecomposition,
        wrist: &[Wrench; 2],
    ) -> Wrench {
        let r_env = object.rotation * self.params.env_point;
        env_from_wrists(grasp, wrist, &Wrench::zero(), &self.params.object, &r_env)
    }

    /// Back to rest at `object`: filters, planner and ramp cleared, zero action.
    pub fn reset(&mut self, object: &Isometry3<f64>) {
        *self = Self::new(self.chain, self.params, object);
    }

    fn desired_position(&self) -> Vector3<f64> {
        self.ramp_at(self.ramp_step)
    }

    fn ramp_at(&self, step: usize) -> Vector3<f64> {
        let s = step as f64 / self.params.substeps as f64;
        self.ramp_from + (self.ramp_to - self.ramp_from) * s
    }
}

fn check_measured(m: &Measured) -> Result<(), ControlError> {
    if m.q.iter().any(|q| q.iter().any(|x| !x.is_finite())) {
        return Err(ControlError::NonFinite { input: "joints" });
    }
    if !m.wrist.iter().all(Wrench::is_finite) {
        return Err(ControlError::NonFinite {
            input: "wrist wrench",
        });
    }
    if !m.env.is_finite() {
        return Err(ControlError::NonFinite {
            input: "environment wrench",
        });
    }
    Ok(())
}
