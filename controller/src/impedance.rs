//! Position-based impedance (paper Eqs. 5 and 6): the discretised second-order filter from a
//! force error to a position adjustment, one independent axis per component.
//!
//! `M δẍ + B δẋ + K δx = E` discretised by the bilinear (Tustin) transform at period T gives
//! exactly the paper's recursion:
//!
//! `δX(t) = T²/ω₁ (E(t) + 2E(t-1) + E(t-2)) - ω₂/ω₁ δX(t-1) - ω₃/ω₁ δX(t-2)`,
//! `ω₁ = 4M + 2BT + KT²`, `ω₂ = -8M + 2KT²`, `ω₃ = 4M - 2BT + KT²`.
//!
//! The state is the last two outputs and inputs, so M, B and K may change at any step: the new
//! output is a weighted sum of the past ones (weights summing to 1 - 4KT²/ω₁ plus the force
//! term), with no jump. The steady state is `δX = E/K`.

use crate::error::ControlError;
use nalgebra::SVector;

/// Per-axis inertia, damping and stiffness of an impedance model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImpedanceParams<const N: usize> {
    /// Desired inertia M, per axis (kg, or kg·m² for rotations).
    pub m: SVector<f64, N>,
    /// Desired damping B, per axis (N·s/m, or N·m·s/rad).
    pub b: SVector<f64, N>,
    /// Desired stiffness K, per axis (N/m, or N·m/rad).
    pub k: SVector<f64, N>,
}

impl<const N: usize> ImpedanceParams<N> {
    /// Checks every entry is finite, M and K positive and B non-negative.
    pub fn check(&self) -> Result<(), ControlError> {
        for i in 0..N {
            check_param("M", self.m[i], f64::MIN_POSITIVE)?;
            check_param("B", self.b[i], 0.0)?;
            check_param("K", self.k[i], f64::MIN_POSITIVE)?;
        }
        Ok(())
    }
}

fn check_param(name: &'static str, v: f64, min: f64) -> Result<(), ControlError> {
    if !v.is_finite() {
        return Err(ControlError::NonFinite { input: name });
    }
    if v < min {
        return Err(ControlError::OutOfRange {
            name,
            value: v,
            min,
            max: f64::INFINITY,
        });
    }
    Ok(())
}

/// The discretised impedance filter of paper Eq. 6, N axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImpedanceFilter<const N: usize> {
    dt: f64,
    dx1: SVector<f64, N>,
    dx2: SVector<f64, N>,
    e1: SVector<f64, N>,
    e2: SVector<f64, N>,
}

impl<const N: usize> ImpedanceFilter<N> {
    /// A filter at rest with sampling period `dt` seconds.
    ///
    /// # Panics
    /// If `dt` is not finite and positive: a period is fixed at construction from a validated
    /// config, so a bad one is a programming error.
    pub fn new(dt: f64) -> Self {
        assert!(
            dt.is_finite() && dt > 0.0,
            "impedance period must be positive, got {dt}"
        );
        Self {
            dt,
            dx1: SVector::zeros(),
            dx2: SVector::zeros(),
            e1: SVector::zeros(),
            e2: SVector::zeros(),
        }
    }

    /// Back to rest: zero adjustment, zero force history.
    pub fn reset(&mut self) {
        *self = Self::new(self.dt);
    }

    /// The last output δX(t-1).
    pub fn output(&self) -> SVector<f64, N> {
        self.dx1
    }

    /// The sampling period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// One step: the adjustment δX(t) for the force error `e` = E(t) under `params`. A non-finite
    /// input or invalid parameter returns an error and leaves the state untouched.
    pub fn step(
        &mut self,
        e: &SVector<f64, N>,
        params: &ImpedanceParams<N>,
    ) -> Result<SVector<f64, N>, ControlError> {
        if e.iter().any(|x| !x.is_finite()) {
            return Err(ControlError::NonFinite {
                input: "force error",
            });
        }
        params.check()?;
        let t = self.dt;
        let t2 = t * t;
        let mut dx = SVector::<f64, N>::zeros();
        for i in 0..N {
            let (m, b, k) = (params.m[i], params.b[i], params.k[i]);
            let w1 = 4.0 * m + 2.0 * b * t + k * t2;
            let w2 = -8.0 * m + 2.0 * k * t2;
            let w3 = 4.0 * m - 2.0 * b * t + k * t2;
            dx[i] =
                (t2 * (e[i] + 2.0 * self.e1[i] + self.e2[i]) - w2 * self.dx1[i] - w3 * self.dx2[i])
                    / w1;
        }
        if dx.iter().any(|x| !x.is_finite()) {
            return Err(ControlError::NonFinite {
                input: "impedance output",
            });
        }
        self.dx2 = self.dx1;
        self.dx1 = dx;
        self.e2 = self.e1;
        self.e1 = *e;
        Ok(dx)
    }
}
