//! Closed-chain kinematics (paper Eq. 1): two arms rigidly holding one object.
//!
//! With fixed grasp transforms `T_L_e^i` (arm i's tool centre point in the object frame), the
//! object's pose fixes both end-effector poses, `T_b_e^i = T_b_W · T_W_L · T_L_e^i`. The reverse
//! gives two estimates of the object's pose, one per arm; their disagreement (the residual)
//! measures how far the closed-chain constraint is violated.

use crate::error::ControlError;
use crate::se3::pose_distance;
use crate::ur::{Joints, Ur5e};
use nalgebra::{Isometry3, Translation3};

/// Two arms and the grasp transforms that close the chain through the object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosedChain {
    /// The arms, each on its own base transform.
    pub arms: [Ur5e; 2],
    /// Each arm's tool centre point in the object frame, `T_L_e^i`.
    pub grasp: [Isometry3<f64>; 2],
}

/// The object's pose as the two arms' kinematics see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectEstimate {
    /// The mean of the two estimates (midpoint, half-way slerp).
    pub pose: Isometry3<f64>,
    /// The estimate through each arm.
    pub per_arm: [Isometry3<f64>; 2],
    /// Distance between the two estimates' origins, m.
    pub residual_m: f64,
    /// Angle between the two estimates' orientations, rad.
    pub residual_rad: f64,
}

impl ClosedChain {
    /// Both tool centre points in the world for an object pose.
    pub fn ee_poses(&self, object: &Isometry3<f64>) -> [Isometry3<f64>; 2] {
        [object * self.grasp[0], object * self.grasp[1]]
    }

    /// Both tool centre points in their own arm's base frame (paper Eq. 1).
    pub fn ee_in_base(&self, object: &Isometry3<f64>) -> [Isometry3<f64>; 2] {
        let w = self.ee_poses(object);
        [
            self.arms[0].base.inverse() * w[0],
            self.arms[1].base.inverse() * w[1],
        ]
    }

    /// The object's pose from both arms' measured joints.
    pub fn object_from_joints(&self, q: &[Joints; 2]) -> ObjectEstimate {
        let per_arm = [
            self.arms[0].forward(&q[0]) * self.grasp[0].inverse(),
            self.arms[1].forward(&q[1]) * self.grasp[1].inverse(),
        ];
        let (residual_m, residual_rad) = pose_distance(&per_arm[0], &per_arm[1]);
        let mid = (per_arm[0].translation.vector + per_arm[1].translation.vector) * 0.5;
        let rot = per_arm[0].rotation.slerp(&per_arm[1].rotation, 0.5);
        ObjectEstimate {
            pose: Isometry3::from_parts(Translation3::from(mid), rot),
            per_arm,
            residual_m,
            residual_rad,
        }
    }

    /// Joint targets placing each tool centre point at `ee_world`, nearest to `current`.
    pub fn joint_targets(
        &self,
        ee_world: &[Isometry3<f64>; 2],
        current: &[Joints; 2],
    ) -> Result<[Joints; 2], ControlError> {
        let mut out = [Joints::zeros(); 2];
        for arm in 0..2 {
            out[arm] = self.arms[arm]
                .inverse_nearest(&ee_world[arm], &current[arm])
                .map_err(|source| ControlError::Ik { arm, source })?;
        }
        Ok(out)
    }
}
