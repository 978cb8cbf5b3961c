//! Object dynamics and the shared-force decomposition (paper Eqs. 2 and 4).
//!
//! Newton-Euler for the held object, about its centroid, in the world frame:
//! `Γ_1 F_1 + Γ_2 F_2 + G + Γ_L F_L = F_I`, where `F_i` is the wrench arm i applies at its grasp
//! point, `F_L` the environment's wrench at its contact point, `G = [m g; 0]` gravity and
//! `F_I = [m a; I α + ω × I ω]` the inertial wrench. `Γ = [[I, 0], [[r]×, I]]` moves a wrench from
//! its point of application to the centroid, with `r` the vector **from the centroid to the
//! point**. (The paper defines r the other way round and writes a transpose where the cross
//! product belongs; the equations here are the physically consistent reading.)
//!
//! The arms must supply `W = F_I - G - Γ_L F_L`. The shared-force mode (Eq. 4) splits it with the
//! pseudo-inverse of `[Γ_1 Γ_2]`, the minimum-norm split, which has no internal (squeezing)
//! component; the internal part of measured wrenches is their projection on the null space.

use crate::se3::{Wrench, skew};
use nalgebra::{Isometry3, Matrix3, Matrix6, SMatrix, SVector, Vector3, Vector6};

/// Mass properties of the held object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectModel {
    /// Mass, kg.
    pub mass: f64,
    /// Inertia about the centroid in the object frame, kg·m².
    pub inertia: Matrix3<f64>,
    /// Gravity, m/s² (world frame).
    pub gravity: Vector3<f64>,
}

impl ObjectModel {
    /// A solid cylinder of `mass` kg, `radius` and `length` m, its axis along the object frame's
    /// z, under `gravity`.
    pub fn cylinder(mass: f64, radius: f64, length: f64, gravity: Vector3<f64>) -> Self {
        let ixx = mass * (3.0 * radius * radius + length * length) / 12.0;
        let izz = 0.5 * mass * radius * radius;
        Self {
            mass,
            inertia: Matrix3::from_diagonal(&Vector3::new(ixx, ixx, izz)),
            gravity,
        }
    }

    /// Gravity's wrench at the centroid, `G = [m g; 0]`.
    pub fn gravity_wrench(&self) -> Wrench {
        Wrench::new(self.gravity * self.mass, Vector3::zeros())
    }

    /// The inertial wrench `F_I = [m a; I α + ω × (I ω)]` for the object at `pose` moving with
    /// angular velocity `omega` and accelerations `accel`, `alpha` (world frame).
    pub fn inertial_wrench(
        &self,
        pose: &Isometry3<f64>,
        omega: &Vector3<f64>,
        accel: &Vector3<f64>,
        alpha: &Vector3<f64>,
    ) -> Wrench {
        let r = pose.rotation.to_rotation_matrix();
        let i_world = r.matrix() * self.inertia * r.matrix().transpose();
        Wrench::new(
            accel * self.mass,
            i_world * alpha + omega.cross(&(i_world * omega)),
        )
    }
}

/// `Γ = [[I, 0], [[r]×, I]]`: moves a wrench applied at `r` (from the centroid) to the centroid.
pub fn grasp_matrix(r: &Vector3<f64>) -> Matrix6<f64> {
    let mut g = Matrix6::identity();
    g.fixed_view_mut::<3, 3>(3, 0).copy_from(&skew(r));
    g
}

/// The two grasp matrices and the pseudo-inverse of `[Γ_1 Γ_2]` for one object pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspDecomposition {
    /// `Γ_1` and `Γ_2`.
    pub gamma: [Matrix6<f64>; 2],
    /// `[Γ_1 Γ_2]^# = Gᵀ (G Gᵀ)⁻¹`, 12×6.
    pinv: SMatrix<f64, 12, 6>,
}

impl GraspDecomposition {
    /// For grasp points `r[i]` (world frame, from the centroid). `G Gᵀ = Σ Γ_i Γ_iᵀ` is always
    /// positive definite (each Γ_i is invertible), so the pseudo-inverse always exists.
    pub fn new(r: &[Vector3<f64>; 2]) -> Self {
        let gamma = [grasp_matrix(&r[0]), grasp_matrix(&r[1])];
        let ggt = gamma[0] * gamma[0].transpose() + gamma[1] * gamma[1].transpose();
        let inv = ggt
            .cholesky()
            .expect("G Gᵀ is positive definite for any grasp points")
            .inverse();
        let mut pinv = SMatrix::<f64, 12, 6>::zeros();
        pinv.fixed_view_mut::<6, 6>(0, 0)
            .copy_from(&(gamma[0].transpose() * inv));
        pinv.fixed_view_mut::<6, 6>(6, 0)
            .copy_from(&(gamma[1].transpose() * inv));
        Self { gamma, pinv }
    }

    /// For an object at `pose` held at `grasp` (each tool centre point in the object frame).
    pub fn at_pose(pose: &Isometry3<f64>, grasp: &[Isometry3<f64>; 2]) -> Self {
        Self::new(&[
            pose.rotation * grasp[0].translation.vector,
            pose.rotation * grasp[1].translation.vector,
        ])
    }

    /// The shared-force split of the wrench `demand` the arms must apply at the centroid
    /// (paper Eq. 4): each arm's wrench at its grasp point.
    pub fn shared(&self, demand: &Wrench) -> [Wrench; 2] {
        let f: SVector<f64, 12> = self.pinv * demand.to_vector();
        split(&f)
    }

    /// The resultant `Γ_1 F_1 + Γ_2 F_2` at the centroid.
    pub fn resultant(&self, f: &[Wrench; 2]) -> Wrench {
        Wrench::from_vector(&(self.gamma[0] * f[0].to_vector() + self.gamma[1] * f[1].to_vector()))
    }

    /// The internal (squeezing) part of the arms' wrenches: `(I - G^# G) [F_1; F_2]`, which
    /// produces no resultant on the object.
    pub fn internal(&self, f: &[Wrench; 2]) -> [Wrench; 2] {
        let shared = self.shared(&self.resultant(f));
        [f[0] - shared[0], f[1] - shared[1]]
    }
}

/// The wrench the arms must apply at the centroid: `W = F_I - G - Γ_L F_L`, for the environment
/// wrench `env` applied at `r_env` (world frame, from the centroid).
pub fn arm_demand(
    inertial: &Wrench,
    model: &ObjectModel,
    env: &Wrench,
    r_env: &Vector3<f64>,
) -> Wrench {
    let env_at_centroid = Wrench::from_vector(&(grasp_matrix(r_env) * env.to_vector()));
    *inertial - model.gravity_wrench() - env_at_centroid
}

/// The environment's wrench on the object, at `r_env` (world frame, from the centroid), from
/// the wrenches the arms measure at their grasp points: paper Eq. 2 solved for `F_L`,
/// `F_L = Γ_L⁻¹ (F_I - G - Γ_1 F_1 - Γ_2 F_2)`, with `Γ_L⁻¹ = Γ(-r_env)`. The inverse of
/// [`arm_demand`] followed by [`GraspDecomposition::shared`]: what a robot without a sensor at
/// the contact estimates `F_env` with.
pub fn env_from_wrists(
    grasp: &GraspDecomposition,
    wrist: &[Wrench; 2],
    inertial: &Wrench,
    model: &ObjectModel,
    r_env: &Vector3<f64>,
) -> Wrench {
    let at_centroid = *inertial - model.gravity_wrench() - grasp.resultant(wrist);
    Wrench::from_vector(&(grasp_matrix(&-r_env) * at_centroid.to_vector()))
}

fn split(f: &SVector<f64, 12>) -> [Wrench; 2] {
    let a: Vector6<f64> = f.fixed_rows::<6>(0).into_owned();
    let b: Vector6<f64> = f.fixed_rows::<6>(6).into_owned();
    [Wrench::from_vector(&a), Wrench::from_vector(&b)]
}
