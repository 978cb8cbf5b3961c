//! Adam against PyTorch's arithmetic, and subnormals flushed to zero.

use learner::layers::{Adam, AdamState};
use learner::simd;

#[test]
fn adam_matches_torch_arithmetic_with_bias_correction() {
    let opt = Adam::with_lr(1e-3);
    let grads = [[0.5f32, -2.0, 1e-3], [0.4, -1.0, -1e-3], [-0.3, 0.0, 2.0]];
    let mut p = [1.0f32, -0.5, 0.25];
    let mut state = AdamState::new(3);
    let (mut m, mut v, mut q) = ([0.0f64; 3], [0.0f64; 3], p.map(f64::from));
    for (t, g) in grads.iter().enumerate() {
        assert!(
            state.step(&opt, &mut p, g),
            "finite parameters reported non-finite"
        );
        let t = t as i32 + 1;
        for j in 0..3 {
            let gj = f64::from(g[j]);
            m[j] = 0.9 * m[j] + 0.1 * gj;
            v[j] = 0.999 * v[j] + 0.001 * gj * gj;
            let denom = v[j].sqrt() / (1.0 - 0.999f64.powi(t)).sqrt() + 1e-8;
            q[j] -= 1e-3 / (1.0 - 0.9f64.powi(t)) * m[j] / denom;
            assert!(
                (f64::from(p[j]) - q[j]).abs() < 1e-7,
                "step {t}, param {j}: {} vs {}",
                p[j],
                q[j]
            );
        }
    }
    assert_eq!(state.t, 3);
}

#[test]
fn adam_flushes_subnormal_moments_and_weights_to_zero() {
    // Moments just above the smallest normal float decay below it on the next zero-gradient
    // step: without the flush they would turn subnormal.
    let opt = Adam::with_lr(1e-3);
    let mut state = AdamState::new(4);
    state.m.copy_from_slice(&[1.2e-38, -1.5e-38, 2e-38, 0.0]);
    state
        .v
        .copy_from_slice(&[1.18e-38, 1.5e-38, 1.3e-38, 1e-30]);
    let mut p = [1e-39f32, 0.5, -3e-39, 1.0];
    for _ in 0..200 {
        assert!(state.step(&opt, &mut p, &[0.0; 4]));
        for x in state.m.iter().chain(&state.v).chain(&p) {
            assert!(!x.is_subnormal(), "subnormal {x:e} survived a step");
        }
    }
    assert_eq!(p[0], 0.0);
    assert_eq!(state.v[0], 0.0);
}

#[test]
fn adam_reports_a_parameter_that_turned_non_finite() {
    let opt = Adam::with_lr(1e-3);
    let mut state = AdamState::new(40);
    let mut p = [0.5f32; 40];
    // One parameter non-finite (a step of at most lr cannot push a finite one past f32::MAX),
    // past the first vector of 16 and short of the tail.
    p[33] = f32::INFINITY;
    assert!(!state.step(&opt, &mut p, &[1.0; 40]));
    assert_eq!(p[33], f32::INFINITY);
    let mut q = [0.5f32; 40];
    assert!(state.step(&opt, &mut q, &[1.0; 40]));
}

#[test]
fn polyak_averages_and_flushes() {
    let mut target = [1.0f32, 1.18e-38, 0.0];
    simd::polyak(&mut target, &[3.0, 0.0, 1.0], 0.995);
    assert!((target[0] - (0.995 + 0.005 * 3.0)).abs() < 1e-6);
    assert_eq!(target[1], 0.0, "0.995 · 1.18e-38 is subnormal");
    assert!((target[2] - 0.005).abs() < 1e-8);
}
