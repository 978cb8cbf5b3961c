//! The mapping from the policy's output in [-1, 1]^n to the paper's action `{a_x, a_p}`.
//!
//! `a_x` (the object's position change per high-level step) scales linearly to
//! `[-max_step, max_step]` per axis. `a_p = (B_d, K_d)` per axis maps into configured bounds
//! `[a_p^min, a_p^max]`, by default on a **logarithmic** scale: stiffness and damping span two
//! orders of magnitude and what matters physically is their ratio (natural frequency goes as
//! √(K/M), damping ratio as B/√(KM)); a linear map would spend almost all of the policy's range
//! on the stiff end and leave the soft settings a sliver near -1. A linear scale is available.
//!
//! Bad input: a non-finite entry is an error (nothing is commanded); entries outside [-1, 1]
//! are clipped and counted, so the caller can report them.

use crate::error::ControlError;
use nalgebra::Vector3;

/// How a policy output in [-1, 1] maps onto an impedance range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImpedanceScale {
    /// `min + (u+1)/2 (max - min)`.
    Linear,
    /// `exp(ln min + (u+1)/2 (ln max - ln min))`.
    Log,
}

/// A closed range `[min, max]` with `0 < min < max`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Lower bound.
    pub min: f64,
    /// Upper bound.
    pub max: f64,
}

impl Bounds {
    fn map(&self, u: f64, scale: ImpedanceScale) -> f64 {
        let s = 0.5 * (u + 1.0);
        match scale {
            ImpedanceScale::Linear => self.min + s * (self.max - self.min),
            ImpedanceScale::Log => (self.min.ln() + s * (self.max.ln() - self.min.ln())).exp(),
        }
    }

    fn unmap(&self, v: f64, scale: ImpedanceScale) -> f64 {
        let s = match scale {
            ImpedanceScale::Linear => (v - self.min) / (self.max - self.min),
            ImpedanceScale::Log => (v.ln() - self.min.ln()) / (self.max.ln() - self.min.ln()),
        };
        (2.0 * s - 1.0).clamp(-1.0, 1.0)
    }
}

/// What the outer impedance loop does: the paper's method and its two baselines.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OuterImpedance {
    /// The policy chooses B and K every high-level step (LAC): 9 actions.
    Variable,
    /// B and K are constant (LAC w/ fixed Imp): 3 actions.
    Fixed {
        /// Damping, N·s/m per axis.
        b: Vector3<f64>,
        /// Stiffness, N/m per axis.
        k: Vector3<f64>,
    },
    /// No outer impedance: the object follows the planner (the SAC baseline): 3 actions.
    Off,
}

/// The policy's action after mapping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Action {
    /// `a_x`: the object's position change for this high-level step, m.
    pub dx: Vector3<f64>,
    /// `a_p = (B_d, K_d)` in force, or `None` with the outer loop off.
    pub impedance: Option<(Vector3<f64>, Vector3<f64>)>,
}

/// Which entries of `a_x` act in a high-level step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResidualAxes {
    /// All three: the paper's action.
    Full,
    /// Only z, the hole's axis (world z): the planner alone moves the object across it. Not in
    /// the paper; the planner's search asks for it while it walks its spiral
    /// ([`crate::insertion::SearchParams::residual`]).
    Axial,
}

impl ResidualAxes {
    /// `dx` with the entries that do not act zeroed.
    pub fn apply(self, dx: Vector3<f64>) -> Vector3<f64> {
        match self {
            ResidualAxes::Full => dx,
            ResidualAxes::Axial => Vector3::new(0.0, 0.0, dx.z),
        }
    }
}

/// Maps raw policy outputs to [`Action`]s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionMap {
    /// Largest |a_x| per axis, m per high-level step.
    pub max_step: f64,
    /// Damping bounds, N·s/m.
    pub damping: Bounds,
    /// Stiffness bounds, N/m.
    pub stiffness: Bounds,
    /// Scale of the impedance mapping.
    pub scale: ImpedanceScale,
    /// The outer loop's variant.
    pub outer: OuterImpedance,
}

/// Actions taken by the [`OuterImpedance::Variable`] variant: `[Δx Δy Δz Bx By Bz Kx Ky Kz]`.
pub const FULL_ACTION_DIM: usize = 9;

impl ActionMap {
    /// The number of raw actions this variant takes (9, or 3 with fixed or no outer impedance).
    pub fn dim(&self) -> usize {
        match self.outer {
            OuterImpedance::Variable => FULL_ACTION_DIM,
            OuterImpedance::Fixed { .. } | OuterImpedance::Off => 3,
        }
    }

    /// Maps `raw` (length [`ActionMap::dim`]) to an action, and how many entries were clipped
    /// into [-1, 1].
    pub fn map(&self, raw: &[f64]) -> Result<(Action, usize), ControlError> {
        if raw.len() != self.dim() {
            return Err(ControlError::ActionShape {
                expected: self.dim(),
                got: raw.len(),
            });
        }
        if raw.iter().any(|x| !x.is_finite()) {
            return Err(ControlError::NonFinite { input: "action" });
        }
        let clipped = raw.iter().filter(|x| x.abs() > 1.0).count();
        let u = |i: usize| raw[i].clamp(-1.0, 1.0);
        let dx = Vector3::new(u(0), u(1), u(2)) * self.max_step;
        let impedance = match self.outer {
            OuterImpedance::Variable => Some((
                Vector3::from_fn(|i, _| self.damping.map(u(3 + i), self.scale)),
                Vector3::from_fn(|i, _| self.stiffness.map(u(6 + i), self.scale)),
            )),
            OuterImpedance::Fixed { b, k } => Some((b, k)),
            OuterImpedance::Off => None,
        };
        Ok((Action { dx, impedance }, clipped))
    }

    /// The raw output in [-1, 1]^9 that maps to position change `dx` and impedance `(b, k)`
    /// (clamped into range): how a scripted policy speaks the learned policy's language.
    pub fn unmap(
        &self,
        dx: &Vector3<f64>,
        b: &Vector3<f64>,
        k: &Vector3<f64>,
    ) -> [f64; FULL_ACTION_DIM] {
        let mut raw = [0.0; FULL_ACTION_DIM];
        for i in 0..3 {
            raw[i] = (dx[i] / self.max_step).clamp(-1.0, 1.0);
            raw[3 + i] = self.damping.unmap(b[i], self.scale);
            raw[6 + i] = self.stiffness.unmap(k[i], self.scale);
        }
        raw
    }
}
