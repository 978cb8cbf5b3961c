//! Conversions at the rapier boundary: the controller's nalgebra f64 poses and vectors to and
//! from rapier's glam f32 ones.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::math::{Pose, Rotation, Vector};

/// An f64 isometry as a rapier pose.
pub(crate) fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        to_vector(&iso.translation.vector),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// A rapier pose as an f64 isometry.
pub(crate) fn to_isometry(pose: &Pose) -> Isometry3<f64> {
    let r = pose.rotation;
    Isometry3::from_parts(
        Translation3::from(to_vector3(pose.translation)),
        UnitQuaternion::new_normalize(Quaternion::new(
            f64::from(r.w),
            f64::from(r.x),
            f64::from(r.y),
            f64::from(r.z),
        )),
    )
}

/// An f64 vector as a rapier vector.
pub(crate) fn to_vector(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// A rapier vector as an f64 vector.
pub(crate) fn to_vector3(v: Vector) -> Vector3<f64> {
    Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_round_trip_keeps_f32_precision() {
        let iso = Isometry3::new(Vector3::new(0.3, -0.2, 0.45), Vector3::new(0.4, -1.1, 2.0));
        let back = to_isometry(&to_pose(&iso));
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-7);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-6);
        let p = Vector3::new(0.1, 0.2, 0.3);
        assert!(
            ((iso * nalgebra::Point3::from(p)).coords
                - to_vector3(to_pose(&iso).transform_point(to_vector(&p))))
            .norm()
                < 1e-6
        );
    }
}
