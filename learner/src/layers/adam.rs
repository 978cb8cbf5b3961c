//! Adam (Kingma and Ba) with bias correction, PyTorch's `torch.optim.Adam` arithmetic, and
//! subnormals flushed to zero.
//!
//! Once training settles, moments of parameters whose gradient stays zero decay geometrically
//! into subnormal floats, and arithmetic on subnormals takes a slow path through the FPU (one
//! hand-written Adam slowed down 38x). Every moment and parameter is flushed to zero below
//! `f32::MIN_POSITIVE` as it is written.

use crate::simd;

/// Adam's hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    /// Decay of the first moment (0.9).
    pub beta1: f64,
    /// Decay of the second moment (0.999).
    pub beta2: f64,
    /// Added to the root of the second moment (1e-8).
    pub eps: f64,
}

impl Adam {
    /// PyTorch's defaults with learning rate `lr`.
    pub fn with_lr(lr: f64) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// The moments and step count of one parameter group.
#[derive(Debug, Clone, PartialEq)]
pub struct AdamState {
    /// First moments (PyTorch's `exp_avg`).
    pub m: Vec<f32>,
    /// Second moments (`exp_avg_sq`).
    pub v: Vec<f32>,
    /// Steps taken.
    pub t: u64,
}

impl AdamState {
    /// Zero moments for `len` parameters.
    pub fn new(len: usize) -> Self {
        Self {
            m: vec![0.0; len],
            v: vec![0.0; len],
            t: 0,
        }
    }

    /// One step on `params` with gradients `grads`, as `torch.optim.Adam` does it:
    /// `m ← β1 m + (1-β1) g`, `v ← β2 v + (1-β2) g²`,
    /// `p ← p - (lr / (1-β1^t)) · m / (√v / √(1-β2^t) + ε)`. Returns whether every updated
    /// parameter is finite (checked in the same pass, so a caller need not read them again).
    ///
    /// # Panics
    /// If the lengths differ.
    #[must_use = "a non-finite parameter must stop training"]
    pub fn step(&mut self, opt: &Adam, params: &mut [f32], grads: &[f32]) -> bool {
        assert!(
            params.len() == self.m.len() && grads.len() == self.m.len(),
            "Adam: parameter, gradient and state lengths differ"
        );
        self.t += 1;
        let t = self.t as i32;
        let bc1 = 1.0 - opt.beta1.powi(t);
        let bc2 = 1.0 - opt.beta2.powi(t);
        let step = (opt.lr / bc1) as f32;
        let inv_sqrt_bc2 = (1.0 / bc2.sqrt()) as f32;
        let (b1, b2, eps) = (opt.beta1 as f32, opt.beta2 as f32, opt.eps as f32);
        let (c1, c2) = (1.0 - b1, 1.0 - b2);
        let (m, v) = (&mut self.m, &mut self.v);
        simd::vectorized(
            #[inline(always)]
            || {
                let mut bad = 0u32;
                for (((p, &g), m), v) in params
                    .iter_mut()
                    .zip(grads)
                    .zip(m.iter_mut())
                    .zip(v.iter_mut())
                {
                    let mn = simd::flush(m.mul_add(b1, c1 * g));
                    let vn = simd::flush(v.mul_add(b2, c2 * g * g));
                    *m = mn;
                    *v = vn;
                    let denom = vn.sqrt().mul_add(inv_sqrt_bc2, eps);
                    let pn = simd::flush(*p - step * mn / denom);
                    *p = pn;
                    bad |= u32::from(!pn.is_finite());
                }
                bad == 0
            },
        )
    }
}
