//! Shared helpers: small shapes and parameters, and the directional finite-difference check.

use controller::task::Spaces;
use learner::matmul::MatRef;
use learner::{LearnerParams, Rng};

/// Small shapes for fast tests (hidden sizes not multiples of the SIMD width on purpose).
pub const SPACES: Spaces = Spaces {
    motion_dim: 5,
    force_steps: 6,
    force_channels: 3,
    action_dim: 3,
};

/// Small networks with the paper's algorithm settings.
pub fn small_params() -> LearnerParams {
    LearnerParams {
        lstm_hidden: 5,
        force_features: 3,
        actor_hidden: vec![12, 10],
        critic_hidden: vec![11, 9],
        batch_size: 8,
        replay_capacity: 500,
        warmup_steps: 20,
        ..LearnerParams::paper()
    }
}

/// `n` standard normal values.
pub fn normals(rng: &mut Rng, n: usize) -> Vec<f32> {
    let mut v = vec![0.0; n];
    rng.fill_normal(&mut v);
    v
}

/// The values of a view, row by row (batch-major), whatever its layout.
pub fn rows_of(m: MatRef<'_>) -> Vec<f32> {
    (0..m.rows())
        .flat_map(|i| (0..m.cols()).map(move |j| m.at(i, j)))
        .collect()
}

/// Σ c ⊙ y in f64.
pub fn weighted(c: &[f32], y: &[f32]) -> f64 {
    c.iter()
        .zip(y)
        .map(|(&a, &b)| f64::from(a) * f64::from(b))
        .sum()
}

/// Checks the analytic gradient `grad` of `loss` at `x` along a random direction confined to
/// `range`, against the central difference with step `h`:
/// `|fd - g·v| <= tol · max(|g·v|, |g_range| |v| / √n)`. Returns the relative error.
#[allow(clippy::too_many_arguments)]
pub fn directional(
    what: &str,
    x: &mut [f32],
    grad: &[f32],
    range: std::ops::Range<usize>,
    loss: &mut dyn FnMut(&[f32]) -> f64,
    seed: u64,
    h: f32,
    tol: f64,
) -> f64 {
    let mut rng = Rng::seed_from(seed);
    let n = range.len();
    let v = normals(&mut rng, n);
    let an: f64 = grad[range.clone()]
        .iter()
        .zip(&v)
        .map(|(&g, &d)| f64::from(g) * f64::from(d))
        .sum();
    let base: Vec<f32> = x.to_vec();
    for (xi, &d) in x[range.clone()].iter_mut().zip(&v) {
        *xi += h * d;
    }
    let plus = loss(x);
    x.copy_from_slice(&base);
    for (xi, &d) in x[range.clone()].iter_mut().zip(&v) {
        *xi -= h * d;
    }
    let minus = loss(x);
    x.copy_from_slice(&base);
    let fd = (plus - minus) / (2.0 * f64::from(h));
    let g_norm = grad[range]
        .iter()
        .map(|&g| f64::from(g).powi(2))
        .sum::<f64>()
        .sqrt();
    let v_norm = v.iter().map(|&d| f64::from(d).powi(2)).sum::<f64>().sqrt();
    let scale = an.abs().max(g_norm * v_norm / (n as f64).sqrt());
    let err = (fd - an).abs() / scale.max(f64::MIN_POSITIVE);
    assert!(
        err <= tol,
        "{what}: finite difference {fd:.6e} vs analytic {an:.6e} (relative error {err:.2e} > {tol:.0e})"
    );
    assert!(scale > 0.0, "{what}: the gradient is identically zero");
    err
}

/// A fresh directory for one test under the system's temporary directory.
pub fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("lac-learner-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// [`directional`] at steps 3e-4, 1e-3, 3e-3 and 1e-2, passing if the best is within `tol`.
pub fn best_directional(
    what: &str,
    x: &mut [f32],
    grad: &[f32],
    range: std::ops::Range<usize>,
    loss: &mut dyn FnMut(&[f32]) -> f64,
    seed: u64,
    tol: f64,
) -> f64 {
    let best = [3e-4f32, 1e-3, 3e-3, 1e-2]
        .into_iter()
        .map(|h| directional(what, x, grad, range.clone(), loss, seed, h, f64::INFINITY))
        .fold(f64::INFINITY, f64::min);
    assert!(
        best <= tol,
        "{what}: best relative error {best:.2e} > {tol:.0e}"
    );
    best
}
