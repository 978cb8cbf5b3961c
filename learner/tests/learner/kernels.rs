//! The numeric kernels against plain loops: strided products, the small-k affine kernel, the
//! fast tanh, and the generator's known answers; the FLOP count of products and the FMA peak.

use learner::Rng;
use learner::matmul::{MatMut, MatRef, Par, matmul};
use learner::simd;

use crate::common::normals;

fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f64> {
    let mut c = vec![0.0; m * n];
    for i in 0..m {
        for j in 0..n {
            c[i * n + j] = (0..k)
                .map(|p| f64::from(a[i * k + p]) * f64::from(b[p * n + j]))
                .sum();
        }
    }
    c
}

#[test]
fn matmul_matches_plain_loops_in_every_layout() {
    let mut rng = Rng::seed_from(1);
    for &(m, k, n) in &[
        (1, 7, 5),
        (3, 1, 4),
        (17, 33, 9),
        (128, 19, 64),
        (64, 130, 1),
        (128, 1, 256),
    ] {
        let a = normals(&mut rng, m * k);
        let b = normals(&mut rng, k * n);
        let want = naive(&a, &b, m, k, n);
        let at: Vec<f32> = (0..k * m).map(|x| a[(x % m) * k + x / m]).collect();
        let bt: Vec<f32> = (0..n * k).map(|x| b[(x % k) * n + x / k]).collect();
        let a_cm = MatRef::strided(&at, m, k, 1, m);
        for (a_view, b_view) in [
            (MatRef::new(&a, m, k), MatRef::new(&b, k, n)),
            (MatRef::new(&at, k, m).t(), MatRef::new(&bt, n, k).t()),
            (a_cm, MatRef::new(&b, k, n)),
        ] {
            // c row-major, then column-major (the feature-major activations).
            for (crs, ccs) in [(n, 1), (1, m)] {
                for accumulate in [false, true] {
                    let mut c = vec![1.0f32; m * n];
                    matmul(
                        MatMut::strided(&mut c, m, n, crs, ccs),
                        a_view,
                        b_view,
                        accumulate,
                        Par::SEQ,
                    );
                    for i in 0..m {
                        for j in 0..n {
                            let got = c[i * crs + j * ccs];
                            let w = want[i * n + j] + if accumulate { 1.0 } else { 0.0 };
                            assert!(
                                (f64::from(got) - w).abs() < 1e-4 * (1.0 + w.abs()),
                                "({m},{k},{n}) c strides ({crs},{ccs}) [{i},{j}]: {got} vs {w}"
                            );
                        }
                    }
                }
            }
        }
    }
}

#[test]
#[should_panic(expected = "overruns")]
fn a_view_past_its_slice_is_refused() {
    let data = [0.0f32; 10];
    MatRef::strided(&data, 3, 4, 4, 1);
}

#[test]
#[should_panic(expected = "overlaps")]
fn an_overlapping_mutable_view_is_refused() {
    let mut data = [0.0f32; 10];
    MatMut::strided(&mut data, 3, 3, 1, 1);
}

#[test]
fn the_batch_minor_affine_kernel_matches_plain_loops() {
    let mut rng = Rng::seed_from(2);
    // (rows m, depth k, columns n, row stride of z and out): the LSTM's shapes, a remainder row,
    // column blocks of 128 (AVX-512), 32, 8 and 1 (171 = 128 + 32 + 8 + 3), and strided rows.
    for &(m, k, n, stride) in &[
        (64, 19, 128, 3200),
        (16, 64, 128, 128),
        (5, 3, 171, 171),
        (3, 8, 7, 20),
        (2, 5, 47, 60),
    ] {
        let w = normals(&mut rng, m * k);
        let z = normals(&mut rng, (k - 1) * stride + n);
        let bias = normals(&mut rng, m);
        let mut out = vec![0.0; (m - 1) * stride + n];
        simd::affine_cols_major(&mut out, stride, &w, &z, stride, Some(&bias), m, k, n);
        for r in 0..m {
            for b in 0..n {
                let want: f64 = f64::from(bias[r])
                    + (0..k)
                        .map(|kk| f64::from(w[r * k + kk]) * f64::from(z[kk * stride + b]))
                        .sum::<f64>();
                let got = f64::from(out[r * stride + b]);
                assert!(
                    (got - want).abs() < 1e-4 * (1.0 + want.abs()),
                    "({m},{k},{n})[{r},{b}]: {got} vs {want}"
                );
            }
        }
    }
}

#[test]
fn every_product_adds_its_flops_to_the_count() {
    // Other tests of this binary may run products at the same time (cargo test's threads), so
    // the count grows by at least, not exactly, these products' FLOPs; nextest runs each test
    // in a process of its own, where it is exact.
    let (a, b) = (vec![1.0f32; 7 * 300], vec![1.0f32; 300 * 5]);
    let mut c = vec![0.0f32; 7 * 5];
    let before = learner::matmul::product_flops();
    matmul(
        MatMut::new(&mut c, 7, 5),
        MatRef::new(&a, 7, 300),
        MatRef::new(&b, 300, 5),
        false,
        Par::SEQ,
    );
    let mut row = vec![0.0f32; 5];
    let single = MatRef::new(&a[..300], 1, 300);
    matmul(
        MatMut::new(&mut row, 1, 5),
        single,
        MatRef::new(&b, 300, 5),
        false,
        Par::SEQ,
    );
    let mut out = vec![0.0f32; 4 * 9];
    simd::affine_cols_major(&mut out, 9, &a[..4 * 6], &b[..6 * 9], 9, None, 4, 6, 9);
    let grown = learner::matmul::product_flops() - before;
    assert!(c.iter().all(|&x| x == 300.0) && row.iter().all(|&x| x == 300.0));
    assert!(grown >= 2 * (7 * 300 * 5 + 300 * 5 + 4 * 6 * 9), "{grown}");
}

#[cfg(target_arch = "x86_64")]
#[test]
fn the_fma_peak_is_measured_where_avx2_is() {
    let rate = simd::fma_rate(0.05);
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // At least a 1 GHz core with one 8-lane FMA unit: 16 GFLOP/s.
        assert!(rate.is_some_and(|r| r > 16e9), "{rate:?}");
    }
}

#[test]
fn fast_tanh_and_sigmoid_are_accurate() {
    let mut worst = (0.0f64, 0.0f64);
    for i in -20_000..=20_000 {
        let x = i as f32 * 1e-3;
        let t = f64::from(simd::tanh(x));
        let want = f64::from(x).tanh();
        worst.0 = worst.0.max((t - want).abs() / want.abs().max(1e-30));
        let s = f64::from(simd::sigmoid(x));
        worst.1 = worst.1.max((s - 1.0 / (1.0 + (-f64::from(x)).exp())).abs());
    }
    assert!(worst.0 < 1e-6, "tanh relative error {:.2e}", worst.0);
    assert!(worst.1 < 2e-7, "sigmoid absolute error {:.2e}", worst.1);
}

#[test]
fn fast_exp_and_softplus_are_accurate() {
    let (mut exp_worst, mut sp_worst) = (0.0f64, 0.0f64);
    for i in -90_000..=90_000 {
        let x = i as f32 * 1e-3;
        let xd = f64::from(x);
        if (-87.3..=88.3).contains(&xd) {
            let e = f64::from(simd::exp(x));
            exp_worst = exp_worst.max((e - xd.exp()).abs() / xd.exp());
        }
        let sp = f64::from(simd::softplus(x));
        let want = xd.max(0.0) + (-xd.abs()).exp().ln_1p();
        sp_worst = sp_worst.max((sp - want).abs() / want.max(1e-30));
    }
    assert!(exp_worst < 5e-7, "exp relative error {exp_worst:.2e}");
    assert!(sp_worst < 1e-6, "softplus relative error {sp_worst:.2e}");
    // Clamped at the ends: finite, normal, never zero or infinite.
    assert!(simd::exp(-1000.0).is_normal() && simd::exp(1000.0).is_finite());
    let floor = simd::softplus(-1000.0);
    assert!(floor > 0.0 && (f64::from(floor) / (-87.3f64).exp() - 1.0).abs() < 1e-5);
}

#[test]
fn xoshiro_gives_the_reference_outputs() {
    // xoshiro256++ from state {1, 2, 3, 4}: the reference implementation's first outputs.
    let mut r = Rng::from_state([1, 2, 3, 4]).unwrap();
    assert_eq!(r.next_u64(), 41943041);
    assert_eq!(r.next_u64(), 58720359);
    assert_eq!(r.next_u64(), 3588806011781223);
    assert!(Rng::from_state([0; 4]).is_none());
}

#[test]
fn normal_samples_have_unit_variance_and_below_is_uniform() {
    let mut r = Rng::seed_from(9);
    let v = normals(&mut r, 100_001);
    let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
    let var = v
        .iter()
        .map(|&x| (f64::from(x) - mean).powi(2))
        .sum::<f64>()
        / v.len() as f64;
    assert!(
        mean.abs() < 0.01 && (var - 1.0).abs() < 0.02,
        "mean {mean}, variance {var}"
    );
    let mut counts = [0u32; 7];
    for _ in 0..70_000 {
        counts[r.below(7)] += 1;
    }
    assert!(
        counts.iter().all(|&c| (9_500..10_500).contains(&c)),
        "{counts:?}"
    );
}
