//! UR frame conventions: the base frame a UR controller reports poses and wrenches in, and the
//! measured TCP wrench turned into the controller crate's convention (the wrench an arm applies
//! to the object, world frame).

use controller::se3::Wrench;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// A UR controller's base frame for an arm whose DH frame 0 is at `dh_base`: turned by π about
/// its z (the frame `actual_TCP_pose` and `actual_TCP_force` are expressed in).
pub fn ur_base(dh_base: &Isometry3<f64>) -> Isometry3<f64> {
    dh_base
        * Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
        )
}

/// The wrench an arm applies to the object it holds, world frame, about its tool centre point,
/// from the controller's `actual_TCP_force` (the wrench the environment applies to the tool,
/// in the base frame `base`): `-R_base F_tcp`.
pub fn wrist_wrench(base: &UnitQuaternion<f64>, tcp_force: &[f64; 6]) -> Wrench {
    let force = Vector3::new(tcp_force[0], tcp_force[1], tcp_force[2]);
    let torque = Vector3::new(tcp_force[3], tcp_force[4], tcp_force[5]);
    Wrench::new(-(base * force), -(base * torque))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_base_is_turned_half_a_turn_about_z() {
        let base = ur_base(&Isometry3::translation(1.0, 2.0, 3.0));
        let x = base.rotation * Vector3::x();
        assert!((x + Vector3::x()).norm() < 1e-12);
        assert_eq!(base.translation.vector, Vector3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn a_tool_pulled_down_by_the_weight_it_holds_pushes_it_up() {
        // At rest the sensor reads the held weight's share, down in a base frame whose z is up:
        // the arm pushes the object up.
        let base = ur_base(&Isometry3::identity()).rotation;
        let w = wrist_wrench(&base, &[0.0, 0.0, -4.9, 0.1, 0.0, 0.0]);
        assert!((w.force - Vector3::new(0.0, 0.0, 4.9)).norm() < 1e-12);
        assert!((w.torque - Vector3::new(0.1, 0.0, 0.0)).norm() < 1e-12);
    }
}
