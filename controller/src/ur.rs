//! UR5e kinematics: forward kinematics from the DH parameters, the geometric Jacobian and
//! closed-form inverse kinematics with all (up to 8) solutions, for an arm on any base transform.
//!
//! The DH convention is the standard one (`A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(α_i)`), with Universal
//! Robots' published UR5e parameters. The base transform places DH frame 0 in the world; a real
//! UR controller's base frame is DH frame 0 turned by π about z (its `actual_TCP_pose` differs
//! from plain DH by that flip), which the robot bridge accounts for, not this module.
//!
//! The inverse is Hawkins' closed form ("Analytic inverse kinematics for the Universal Robots
//! UR-5/UR-10 arms", 2013), re-derived for the standard DH frames: q1 from the wrist-centre
//! offset d4, q5 from the flange height along joint 2's axis, q6 from the orientation, then the
//! planar 2R problem for q2 and q3 and q4 from the remaining rotation.

use crate::error::IkError;
use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// A joint motion larger than this (rad) from the current joints means a change of branch.
pub const BRANCH_JUMP: f64 = std::f64::consts::FRAC_PI_2;

/// Six joint angles, rad.
pub type Joints = Vector6<f64>;

/// Standard Denavit-Hartenberg parameters of a six-joint arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhParams {
    /// Link offsets d_i, m.
    pub d: [f64; 6],
    /// Link lengths a_i, m.
    pub a: [f64; 6],
    /// Link twists α_i, rad.
    pub alpha: [f64; 6],
}

impl DhParams {
    /// The UR5e, as Universal Robots publishes it.
    pub const UR5E: DhParams = DhParams {
        d: [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996],
        a: [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0],
        alpha: [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0],
    };
}

/// UR5e link masses, kg, link 1 to link 6 (Universal Robots' published values).
pub const UR5E_LINK_MASSES: [f64; 6] = [3.761, 8.058, 2.846, 1.37, 1.3, 0.365];

/// Joint position and velocity limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower position limits, rad.
    pub min: [f64; 6],
    /// Upper position limits, rad.
    pub max: [f64; 6],
    /// Speed limits, rad/s.
    pub max_velocity: [f64; 6],
}

impl JointLimits {
    /// The UR5e: ±360° on every joint but the elbow, which is ±180° in practice; 180°/s each.
    pub const UR5E: JointLimits = JointLimits {
        min: [-TAU, -TAU, -PI, -TAU, -TAU, -TAU],
        max: [TAU, TAU, PI, TAU, TAU, TAU],
        max_velocity: [PI; 6],
    };

    /// The first joint outside its position limits, if any.
    pub fn violation(&self, q: &Joints) -> Option<IkError> {
        (0..6).find_map(|j| {
            (q[j] < self.min[j] || q[j] > self.max[j]).then_some(IkError::OutOfLimit {
                joint: j,
                position: q[j],
                min: self.min[j],
                max: self.max[j],
            })
        })
    }
}

/// The solutions of one inverse-kinematics query, at most 8, each joint wrapped to (-π, π].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolutions {
    solutions: [Joints; 8],
    len: usize,
    singular: usize,
    min_sin_q5: f64,
}

impl IkSolutions {
    /// The solutions found.
    pub fn as_slice(&self) -> &[Joints] {
        &self.solutions[..self.len]
    }

    /// How many solutions were found.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when none was found.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// How many (q1, q5) branches were left out because they sit at the wrist singularity.
    pub fn singular_branches(&self) -> usize {
        self.singular
    }

    fn push(&mut self, q: Joints) {
        self.solutions[self.len] = q;
        self.len += 1;
    }
}

/// A UR5e on a base transform, with a tool transform from the flange to the tool centre point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ur5e {
    /// DH parameters.
    pub dh: DhParams,
    /// DH frame 0 in the world.
    pub base: Isometry3<f64>,
    /// Tool centre point in the flange (DH frame 6).
    pub tool: Isometry3<f64>,
    /// Joint limits used by [`Ur5e::inverse_nearest`].
    pub limits: JointLimits,
    /// |sin q5| below this is a wrist singularity, where q6 is not determined.
    pub wrist_singularity_eps: f64,
}

impl Default for Ur5e {
    fn default() -> Self {
        Self::new(Isometry3::identity(), Isometry3::identity())
    }
}

/// `A_i = Rz(q) Tz(d) Tx(a) Rx(α)`.
fn dh_transform(q: f64, d: f64, a: f64, alpha: f64) -> Isometry3<f64> {
    let (s, c) = q.sin_cos();
    let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), alpha);
    Isometry3::from_parts(Translation3::new(a * c, a * s, d), rot)
}

/// Wraps an angle to (-π, π].
pub fn wrap_angle(x: f64) -> f64 {
    let y = (x + PI).rem_euclid(TAU) - PI;
    if y <= -PI { y + TAU } else { y }
}

impl Ur5e {
    /// A UR5e with the given base and tool transforms, UR5e limits and a 1e-3 wrist threshold.
    pub fn new(base: Isometry3<f64>, tool: Isometry3<f64>) -> Self {
        Self {
            dh: DhParams::UR5E,
            base,
            tool,
            limits: JointLimits::UR5E,
            wrist_singularity_eps: 1e-3,
        }
    }

    /// The flange (DH frame 6) in the base frame.
    pub fn flange_in_base(&self, q: &Joints) -> Isometry3<f64> {
        let dh = &self.dh;
        let mut t = Isometry3::identity();
        for i in 0..6 {
            t *= dh_transform(q[i], dh.d[i], dh.a[i], dh.alpha[i]);
        }
        t
    }

    /// The tool centre point in the world.
    pub fn forward(&self, q: &Joints) -> Isometry3<f64> {
        self.base * self.flange_in_base(q) * self.tool
    }

    /// DH frames 0 to 6 in the world (frame 0 the base, frame 6 the flange); frame i is rigidly
    /// attached to link i, and joint i+1 turns about frame i's z axis.
    pub fn frames(&self, q: &Joints) -> [Isometry3<f64>; 7] {
        let dh = &self.dh;
        let mut out = [self.base; 7];
        for i in 0..6 {
            out[i + 1] = out[i] * dh_transform(q[i], dh.d[i], dh.a[i], dh.alpha[i]);
        }
        out
    }

    /// The geometric Jacobian at the tool centre point, world frame: `[v; ω] = J q̇`.
    pub fn jacobian(&self, q: &Joints) -> Matrix6<f64> {
        let frames = self.frames(q);
        let tcp = (frames[6] * self.tool).translation.vector;
        let mut j = Matrix6::zeros();
        for (i, frame) in frames.iter().take(6).enumerate() {
            let z = frame.rotation * Vector3::z();
            let p = frame.translation.vector;
            let v = z.cross(&(tcp - p));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        j
    }

    /// All closed-form solutions placing the tool centre point at `pose` (world), each joint
    /// wrapped to (-π, π]; limits are not applied here. Branches at a wrist singularity are left
    /// out; if every branch was singular the error says so.
    pub fn inverse_all(&self, pose: &Isometry3<f64>) -> Result<IkSolutions, IkError> {
        if !crate::se3::pose_is_finite(pose) {
            return Err(IkError::NonFinite);
        }
        let t06 = self.base.inverse() * pose * self.tool.inverse();
        let DhParams { d, a, .. } = self.dh;
        let (d1, a2, a3, d4, d5, d6) = (d[0], a[1], a[2], d[3], d[4], d[5]);
        let r06 = t06.rotation.to_rotation_matrix();
        let p06 = t06.translation.vector;
        let z6 = r06.matrix().column(2).into_owned();
        let x6 = r06.matrix().column(0).into_owned();
        let y6 = r06.matrix().column(1).into_owned();
        let p05 = p06 - d6 * z6;

        let r = p05.x.hypot(p05.y);
        if r < d4.abs() {
            return Err(IkError::Unreachable {
                reason: "wrist centre inside the shoulder offset cylinder (|p05_xy| < d4)",
            });
        }
        let psi = p05.y.atan2(p05.x);
        let phi = (d4 / r).clamp(-1.0, 1.0).acos();
        let mut out = IkSolutions {
            solutions: [Joints::zeros(); 8],
            len: 0,
            singular: 0,
            min_sin_q5: f64::INFINITY,
        };
        let mut wrist_unreachable = 0usize;
        let mut elbow_unreachable = 0usize;
        for q1 in [psi + phi + FRAC_PI_2, psi - phi + FRAC_PI_2] {
            let (s1, c1) = q1.sin_cos();
            let c5 = (p06.x * s1 - p06.y * c1 - d4) / d6;
            if c5.abs() > 1.0 + 1e-12 {
                wrist_unreachable += 1;
                continue;
            }
            let q5a = c5.clamp(-1.0, 1.0).acos();
            for q5 in [q5a, -q5a] {
                let s5 = q5.sin();
                if s5.abs() < self.wrist_singularity_eps {
                    out.singular += 1;
                    out.min_sin_q5 = out.min_sin_q5.min(s5.abs());
                    continue;
                }
                let xs = x6.x * s1 - x6.y * c1;
                let ys = y6.x * s1 - y6.y * c1;
                let q6 = (-ys / s5).atan2(xs / s5);
                // T14 = A1⁻¹ T06 A6⁻¹ A5⁻¹: joints 2-4 form a planar chain in frame 1's xy plane.
                let a1 = dh_transform(q1, d1, 0.0, self.dh.alpha[0]);
                let a5 = dh_transform(q5, d5, 0.0, self.dh.alpha[4]);
                let a6 = dh_transform(q6, d6, 0.0, self.dh.alpha[5]);
                let t14 = a1.inverse() * t06 * a6.inverse() * a5.inverse();
                let p14 = t14.translation.vector;
                let c3 = (p14.x * p14.x + p14.y * p14.y - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
                if c3.abs() > 1.0 + 1e-12 {
                    elbow_unreachable += 1;
                    continue;
                }
                let q3a = c3.clamp(-1.0, 1.0).acos();
                for q3 in [q3a, -q3a] {
                    let (s3, c3) = q3.sin_cos();
                    let q2 = p14.y.atan2(p14.x) - (a3 * s3).atan2(a2 + a3 * c3);
                    let r14 = t14.rotation.to_rotation_matrix();
                    let q234 = r14[(1, 0)].atan2(r14[(0, 0)]);
                    let q4 = q234 - q2 - q3;
                    out.push(Joints::new(
                        wrap_angle(q1),
                        wrap_angle(q2),
                        wrap_angle(q3),
                        wrap_angle(q4),
                        wrap_angle(q5),
                        wrap_angle(q6),
                    ));
                }
            }
        }
        if out.is_empty() {
            return Err(if out.singular > 0 {
                IkError::WristSingular {
                    sin_q5: out.min_sin_q5,
                }
            } else if wrist_unreachable > 0 && elbow_unreachable == 0 {
                IkError::Unreachable {
                    reason: "flange offset along joint 2's axis exceeds d6 (|cos q5| > 1)",
                }
            } else {
                IkError::Unreachable {
                    reason: "wrist centre beyond the elbow's reach (|cos q3| > 1)",
                }
            });
        }
        Ok(out)
    }

    /// The solution for `pose` nearest to `current` (least squared joint motion) among those
    /// inside the joint limits, choosing for each joint the 2π-equivalent nearest to its current
    /// angle.
    ///
    /// When a branch was left out at the wrist singularity and the nearest remaining solution is
    /// more than [`BRANCH_JUMP`] from `current` on some joint, the singular branch was the one
    /// the arm is on: that is reported as [`IkError::WristSingular`] instead of a jump.
    pub fn inverse_nearest(
        &self,
        pose: &Isometry3<f64>,
        current: &Joints,
    ) -> Result<Joints, IkError> {
        let all = self.inverse_all(pose)?;
        let mut best: Option<(f64, Joints)> = None;
        let mut first_violation = None;
        for sol in all.as_slice() {
            match self.unwrap_near(sol, current) {
                Ok(q) => {
                    let cost = (q - current).norm_squared();
                    if best.is_none_or(|(c, _)| cost < c) {
                        best = Some((cost, q));
                    }
                }
                Err(e) => {
                    first_violation.get_or_insert(e);
                }
            }
        }
        match (best, first_violation) {
            (Some((_, q)), _) if all.singular > 0 && (q - current).amax() > BRANCH_JUMP => {
                Err(IkError::WristSingular {
                    sin_q5: all.min_sin_q5,
                })
            }
            (Some((_, q)), _) => Ok(q),
            (None, Some(e)) => Err(e),
            (None, None) => unreachable!("inverse_all returns at least one solution"),
        }
    }

    /// Iterative inverse kinematics by damped least squares from `seed` (the generic method of
    /// kinematics libraries such as KDL, for arms without a closed form): at most `max_iter`
    /// Newton steps `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e` until the pose error is below 1e-10. The closed
    /// form is the one the controller uses; this is its baseline in `lac bench controller`.
    pub fn inverse_iterative(
        &self,
        pose: &Isometry3<f64>,
        seed: &Joints,
        max_iter: usize,
    ) -> Result<Joints, IkError> {
        if !crate::se3::pose_is_finite(pose) {
            return Err(IkError::NonFinite);
        }
        const LAMBDA2: f64 = 1e-6;
        let mut q = *seed;
        for _ in 0..max_iter {
            let e = crate::se3::pose_error(pose, &self.forward(&q));
            if e.norm_squared() < 1e-20 {
                return Ok(q);
            }
            let j = self.jacobian(&q);
            let jjt = j * j.transpose() + Matrix6::identity() * LAMBDA2;
            let step = jjt.cholesky().map(|c| j.transpose() * c.solve(&e));
            match step {
                Some(dq) => q += dq,
                None => break,
            }
        }
        Err(IkError::Unreachable {
            reason: "damped least squares did not converge",
        })
    }

    /// `sol` with each joint moved by a multiple of 2π to the value nearest `current` inside the
    /// limits.
    fn unwrap_near(&self, sol: &Joints, current: &Joints) -> Result<Joints, IkError> {
        let mut q = *sol;
        for j in 0..6 {
            let (lo, hi) = (self.limits.min[j], self.limits.max[j]);
            let base = sol[j] + TAU * ((current[j] - sol[j]) / TAU).round();
            let pick = [base, base - TAU, base + TAU]
                .into_iter()
                .filter(|x| *x >= lo && *x <= hi)
                .min_by(|x, y| (x - current[j]).abs().total_cmp(&(y - current[j]).abs()));
            match pick {
                Some(x) => q[j] = x,
                None => {
                    return Err(IkError::OutOfLimit {
                        joint: j,
                        position: base,
                        min: lo,
                        max: hi,
                    });
                }
            }
        }
        Ok(q)
    }
}
