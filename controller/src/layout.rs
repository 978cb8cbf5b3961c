//! The standard dual-arm layout: two UR5e arms facing each other across the object, each
//! gripping it rigidly from its own side. The simulation, the robot bridge, the tests and the
//! benches all build their closed chain from this one description.

use crate::chain::ClosedChain;
use crate::error::IkError;
use crate::ur::{Joints, Ur5e};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::PI;

/// Where the arms stand and how they hold the object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DualArmLayout {
    /// Distance between the two bases along world x, m. Arm 0 stands at `-x`, arm 1 at `+x`.
    pub base_separation: f64,
    /// Flange to tool centre point along the flange's z, m (the gripper).
    pub tool_length: f64,
    /// Distance from the object's axis to each tool centre point, m (the object's radius).
    pub grasp_radius: f64,
    /// Height of the grasp points above the object's centroid along its axis, m.
    pub grasp_height: f64,
}

impl Default for DualArmLayout {
    fn default() -> Self {
        Self {
            base_separation: 1.1,
            tool_length: 0.1,
            grasp_radius: 0.02,
            grasp_height: 0.05,
        }
    }
}

/// A seed that picks the shoulder-left, elbow-up, wrist-down branch for the layout's poses.
pub const ELBOW_UP_SEED: [f64; 6] = [0.0, -1.4, 1.6, -1.8, -1.57, 0.0];

impl DualArmLayout {
    /// The closed chain: bases on world x facing each other (arm 1 turned by π about z), tool
    /// centre points on the object's ±x sides with their z axes pointing at its axis and their x
    /// axes along it.
    pub fn chain(&self) -> ClosedChain {
        let half = 0.5 * self.base_separation;
        let tool = Isometry3::translation(0.0, 0.0, self.tool_length);
        let base0 = Isometry3::translation(-half, 0.0, 0.0);
        let base1 = Isometry3::from_parts(
            Translation3::new(half, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI),
        );
        let grasp = |side: f64| {
            // z toward the axis, x along the axis (up), y completing the frame.
            let z = Vector3::new(side, 0.0, 0.0);
            let x = Vector3::z();
            let y = z.cross(&x);
            let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
            Isometry3::from_parts(
                Translation3::new(-side * self.grasp_radius, 0.0, self.grasp_height),
                UnitQuaternion::from_rotation_matrix(&rot),
            )
        };
        ClosedChain {
            arms: [Ur5e::new(base0, tool), Ur5e::new(base1, tool)],
            grasp: [grasp(1.0), grasp(-1.0)],
        }
    }

    /// Joint angles holding the object at `object`, on the elbow-up branch.
    pub fn joints_for(&self, object: &Isometry3<f64>) -> Result<[Joints; 2], IkError> {
        let chain = self.chain();
        let ee = chain.ee_poses(object);
        let seed = Joints::from_row_slice(&ELBOW_UP_SEED);
        Ok([
            chain.arms[0].inverse_nearest(&ee[0], &seed)?,
            chain.arms[1].inverse_nearest(&ee[1], &seed)?,
        ])
    }
}
