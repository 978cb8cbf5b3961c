//! The tanh-squashed Gaussian policy head of SAC: `a = tanh(μ + σ ε)` with `ε ~ N(0, I)` drawn
//! outside (the reparameterisation), its log-density, and the gradient of both.
//!
//! `log π(a) = Σ_j [-ε_j²/2 - log σ_j - log(2π)/2 - 2 (log 2 - u_j - softplus(-2 u_j))]` with
//! `u = μ + σ ε`; the last term is `log(1 - tanh² u)` in a form that stays finite for large |u|
//! (Spinning Up's). `log σ` is the head's output clamped to [`LOG_STD_MIN`, `LOG_STD_MAX`].

/// Lower clamp of `log σ`.
pub const LOG_STD_MIN: f32 = -20.0;
/// Upper clamp of `log σ`.
pub const LOG_STD_MAX: f32 = 2.0;

use crate::simd;

const HALF_LOG_TAU: f32 = 0.918_938_5;
const LN_2: f32 = std::f32::consts::LN_2;

/// A tanh-squashed diagonal Gaussian over `dim` actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TanhGaussian {
    dim: usize,
}

/// What [`TanhGaussian::sample`] keeps for [`TanhGaussian::backward`].
#[derive(Debug, Clone)]
pub struct SquashCache {
    batch: usize,
    /// `σ ε`, `[batch, dim]`.
    std_eps: Vec<f32>,
    /// The squashed action, `[batch, dim]`.
    action: Vec<f32>,
    /// Whether the raw `log σ` lay inside the clamp (where the clamp passes gradient).
    inside: Vec<bool>,
    /// Each action entry's term of the log-density, `[batch, dim]`.
    terms: Vec<f32>,
}

impl TanhGaussian {
    /// A head over `dim` actions.
    pub fn new(dim: usize) -> Self {
        Self { dim }
    }

    /// Action width.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// A cache for up to `batch` rows.
    pub fn cache(&self, batch: usize) -> SquashCache {
        let n = batch * self.dim;
        SquashCache {
            batch,
            std_eps: vec![0.0; n],
            action: vec![0.0; n],
            inside: vec![false; n],
            terms: vec![0.0; n],
        }
    }

    /// Samples `a = tanh(μ + σ ε)` for `batch` rows of `mu`, `log_std` (raw head outputs) and
    /// `eps`, writing the actions to `action` and their log-densities to `logp: [batch]`.
    pub fn sample(
        &self,
        mu: &[f32],
        log_std: &[f32],
        eps: &[f32],
        cache: &mut SquashCache,
        action: &mut [f32],
        logp: &mut [f32],
    ) {
        let (d, batch) = (self.dim, logp.len());
        assert!(
            batch <= cache.batch,
            "batch {batch} > cache {}",
            cache.batch
        );
        let n = batch * d;
        let (mu, log_std, eps) = (&mu[..n], &log_std[..n], &eps[..n]);
        let (std_eps, squashed) = (&mut cache.std_eps[..n], &mut cache.action[..n]);
        let (inside, terms) = (&mut cache.inside[..n], &mut cache.terms[..n]);
        let action = &mut action[..n];
        // One pass over every entry, vectorised (the rational tanh and the polynomial exp and
        // softplus of `simd`), then the per-row sums.
        simd::vectorized(
            #[inline(always)]
            || {
                for j in 0..n {
                    let raw = log_std[j];
                    inside[j] = (LOG_STD_MIN..=LOG_STD_MAX).contains(&raw);
                    let ls = raw.clamp(LOG_STD_MIN, LOG_STD_MAX);
                    let se = simd::exp(ls) * eps[j];
                    let u = mu[j] + se;
                    let a = simd::tanh(u);
                    std_eps[j] = se;
                    squashed[j] = a;
                    action[j] = a;
                    terms[j] = (-0.5 * eps[j]).mul_add(eps[j], -ls - HALF_LOG_TAU)
                        - 2.0 * (LN_2 - u - simd::softplus(-2.0 * u));
                }
            },
        );
        for (lp, row) in logp.iter_mut().zip(terms.chunks_exact(d)) {
            *lp = row.iter().sum();
        }
    }

    /// Gradients of the raw head outputs from the gradient `da` of the actions and `dlogp` of the
    /// log-densities (per row), for the last [`sample`](Self::sample); the noise is held fixed.
    pub fn backward(
        &self,
        cache: &SquashCache,
        da: &[f32],
        dlogp: &[f32],
        dmu: &mut [f32],
        dlog_std: &mut [f32],
    ) {
        let d = self.dim;
        for (b, &dl) in dlogp.iter().enumerate() {
            for j in b * d..(b + 1) * d {
                let a = cache.action[j];
                // d/du of the action and of log π (the Gaussian part does not depend on u once
                // ε is fixed; the squash correction gives 2 tanh u).
                let du = da[j] * (1.0 - a * a) + dl * 2.0 * a;
                dmu[j] = du;
                let dls = du * cache.std_eps[j] - dl;
                dlog_std[j] = if cache.inside[j] { dls } else { 0.0 };
            }
        }
    }
}

/// The deterministic squash of TD3 and of evaluation: `a = tanh(μ)`.
pub fn squash(mu: &[f32], action: &mut [f32]) {
    for (a, &m) in action.iter_mut().zip(mu) {
        *a = m.tanh();
    }
}

/// Backward of [`squash`]: `dμ = da (1 - a²)` from the squashed actions `action`.
pub fn squash_backward(action: &[f32], da: &[f32], dmu: &mut [f32]) {
    for ((d, &a), &g) in dmu.iter_mut().zip(action).zip(da) {
        *d = g * (1.0 - a * a);
    }
}
