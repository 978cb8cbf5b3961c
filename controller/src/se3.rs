//! Small SE(3) helpers: wrenches, skew matrices, pose differences and finiteness checks.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3, Vector6};

/// A force and a torque, in the world frame, the torque about the point of application.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wrench {
    /// Force, N.
    pub force: Vector3<f64>,
    /// Torque, N·m.
    pub torque: Vector3<f64>,
}

impl Wrench {
    /// The zero wrench.
    pub fn zero() -> Self {
        Self::default()
    }

    /// A wrench from its force and torque.
    pub fn new(force: Vector3<f64>, torque: Vector3<f64>) -> Self {
        Self { force, torque }
    }

    /// `[force; torque]` as one 6-vector.
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.force.x,
            self.force.y,
            self.force.z,
            self.torque.x,
            self.torque.y,
            self.torque.z,
        )
    }

    /// The inverse of [`Wrench::to_vector`].
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self {
            force: v.fixed_rows::<3>(0).into_owned(),
            torque: v.fixed_rows::<3>(3).into_owned(),
        }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.force
            .iter()
            .chain(self.torque.iter())
            .all(|x| x.is_finite())
    }
}

impl std::ops::Add for Wrench {
    type Output = Wrench;
    fn add(self, rhs: Wrench) -> Wrench {
        Wrench::new(self.force + rhs.force, self.torque + rhs.torque)
    }
}

impl std::ops::Sub for Wrench {
    type Output = Wrench;
    fn sub(self, rhs: Wrench) -> Wrench {
        Wrench::new(self.force - rhs.force, self.torque - rhs.torque)
    }
}

impl std::ops::Neg for Wrench {
    type Output = Wrench;
    fn neg(self) -> Wrench {
        Wrench::new(-self.force, -self.torque)
    }
}

/// The skew-symmetric matrix `[v]×`, so that `skew(a) * b == a.cross(&b)`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The difference `a ⊖ b` as `[Δp; Δθ]`: translation `a.p - b.p` and the rotation vector of
/// `a.R * b.Rᵀ` (world frame). Zero when the poses agree.
pub fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> Vector6<f64> {
    let dp = a.translation.vector - b.translation.vector;
    let dr = (a.rotation * b.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// The pose `pose` displaced by `delta = [Δp; Δθ]` (world frame): the inverse of [`pose_error`],
/// so that `pose_error(&displace(b, &d), b) == d` for rotations under π.
pub fn displace(pose: &Isometry3<f64>, delta: &Vector6<f64>) -> Isometry3<f64> {
    let dp = Vector3::new(delta[0], delta[1], delta[2]);
    let dr = UnitQuaternion::from_scaled_axis(Vector3::new(delta[3], delta[4], delta[5]));
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + dp),
        dr * pose.rotation,
    )
}

/// Translation distance (m) and rotation angle (rad) between two poses.
pub fn pose_distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let dp = (a.translation.vector - b.translation.vector).norm();
    let dr = a.rotation.angle_to(&b.rotation);
    (dp, dr)
}

/// True when translation and rotation hold only finite numbers.
pub fn pose_is_finite(p: &Isometry3<f64>) -> bool {
    p.translation.vector.iter().all(|x| x.is_finite())
        && p.rotation.coords.iter().all(|x| x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skew_is_cross_product() {
        let a = Vector3::new(0.3, -1.2, 2.0);
        let b = Vector3::new(-0.7, 0.4, 1.1);
        assert!((skew(&a) * b - a.cross(&b)).norm() < 1e-15);
    }

    #[test]
    fn displace_inverts_pose_error() {
        let b = Isometry3::new(Vector3::new(0.1, 0.2, 0.3), Vector3::new(0.4, -0.2, 0.9));
        let d = Vector6::new(0.01, -0.02, 0.005, 0.1, -0.05, 0.2);
        let a = displace(&b, &d);
        assert!((pose_error(&a, &b) - d).norm() < 1e-12);
    }

    #[test]
    fn wrench_vector_round_trip() {
        let w = Wrench::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(4.0, 5.0, 6.0));
        assert_eq!(Wrench::from_vector(&w.to_vector()), w);
        assert!(w.is_finite());
        assert!(!Wrench::new(Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros()).is_finite());
    }
}
