//! Element-wise kernels, compiled for the best instruction set the CPU has (AVX-512, AVX2+FMA,
//! or plain SSE2) and picked at run time through `pulp`, without `unsafe` here.
//!
//! The helpers marked `#[inline(always)]` are meant to be called inside [`vectorized`], where
//! they inline into the dispatched copy and auto-vectorise; `mul_add` there is one FMA
//! instruction (outside, on a baseline build, it would be a slow library call).

/// Runs `f` compiled for the best instruction set available.
#[inline(always)]
pub fn vectorized<R>(f: impl FnOnce() -> R) -> R {
    pulp::Arch::new().dispatch(f)
}

/// Lanes of the partial sums in [`dot`] and [`sum`]: one AVX-512 register.
const LANES: usize = 16;

/// Dot product of two equally long slices, with `LANES` (16) partial sums.
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; LANES];
    let (ha, ta) = a.split_at(n - n % LANES);
    let (hb, tb) = b.split_at(n - n % LANES);
    for (ca, cb) in ha.chunks_exact(LANES).zip(hb.chunks_exact(LANES)) {
        for l in 0..LANES {
            acc[l] = ca[l].mul_add(cb[l], acc[l]);
        }
    }
    let mut s = acc.iter().sum::<f32>();
    for (&x, &y) in ta.iter().zip(tb) {
        s = x.mul_add(y, s);
    }
    s
}

/// Sum of a slice, with `LANES` (16) partial sums.
pub fn sum(x: &[f32]) -> f32 {
    vectorized(
        #[inline(always)]
        || {
            let mut acc = [0.0f32; LANES];
            let chunks = x.chunks_exact(LANES);
            let tail = chunks.remainder();
            for c in chunks {
                for l in 0..LANES {
                    acc[l] += c[l];
                }
            }
            acc.iter().sum::<f32>() + tail.iter().sum::<f32>()
        },
    )
}

/// tanh to within about 3e-7 relative: Eigen's rational approximation `p(x) / q(x)`, clamped
/// where tanh rounds to ±1 in f32.
#[inline(always)]
#[allow(clippy::excessive_precision)] // Eigen's coefficients as published.
pub fn tanh(x: f32) -> f32 {
    let x = x.clamp(-7.905_311, 7.905_311);
    let x2 = x * x;
    let mut p = x2.mul_add(-2.760_768_5e-16, 2.000_187_9e-13);
    p = x2.mul_add(p, -8.604_671_5e-11);
    p = x2.mul_add(p, 5.122_297e-8);
    p = x2.mul_add(p, 1.485_722_4e-5);
    p = x2.mul_add(p, 6.372_619_3e-4);
    p = x2.mul_add(p, 4.893_524_6e-3);
    p *= x;
    let mut q = x2.mul_add(1.198_258_4e-6, 1.185_347e-4);
    q = x2.mul_add(q, 2.268_434_6e-3);
    q = x2.mul_add(q, 4.893_525e-3);
    p / q
}

/// `e^x` to within about 2 ulp for `x` in [-87.3, 88.3] (clamped there: the result stays a
/// normal float): Cephes' `expf`, `x = n ln 2 + r` with `|r| <= ln 2 / 2`, a degree-7
/// polynomial in `r`, and `2^n` built in the exponent bits. Vectorises, where the library's
/// `expf` is a call per value.
#[inline(always)]
#[allow(clippy::excessive_precision)] // Cephes' coefficients as published.
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_375;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Adding and subtracting 1.5·2^23 rounds to the nearest integer, in any vector width.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.3, 88.3);
    let n = x.mul_add(LOG2E, ROUND) - ROUND;
    let r = n.mul_add(-LN2_LO, n.mul_add(-LN2_HI, x));
    let mut p = r.mul_add(1.987_569_15e-4, 1.398_199_95e-3);
    p = r.mul_add(p, 8.333_451_9e-3);
    p = r.mul_add(p, 4.166_579_59e-2);
    p = r.mul_add(p, 1.666_666_55e-1);
    p = r.mul_add(p, 5.000_000_12e-1);
    let e = (p * r).mul_add(r, r) + 1.0;
    e * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// `log(1 + e^x)`, the softplus, to within about 3e-7 relative: `max(x, 0) + log1p(e^-|x|)`,
/// the logarithm as `2 atanh(s)` with `s = y / (2 + y) <= 1/3`, a series in `s²` to the 13th
/// power (its remainder is under 1e-8).
#[inline(always)]
pub fn softplus(x: f32) -> f32 {
    let y = exp(-x.abs());
    let s = y / (2.0 + y);
    let w = s * s;
    let mut q = w.mul_add(1.0 / 13.0, 1.0 / 11.0);
    q = w.mul_add(q, 1.0 / 9.0);
    q = w.mul_add(q, 1.0 / 7.0);
    q = w.mul_add(q, 1.0 / 5.0);
    q = w.mul_add(q, 1.0 / 3.0);
    q = w.mul_add(q, 1.0);
    x.max(0.0) + 2.0 * s * q
}

/// The logistic function through [`tanh`], to within about 1e-7 absolute.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    0.5f32.mul_add(tanh(0.5 * x), 0.5)
}

/// `x`, or zero if `x` is subnormal: keeps optimiser state and weights out of the slow path
/// that subnormal operands take through the FPU.
#[inline(always)]
pub fn flush(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x }
}

/// Backward of ReLU in place: `dy` is zeroed where the output `y` was not positive.
pub fn relu_backward(dy: &mut [f32], y: &[f32]) {
    vectorized(
        #[inline(always)]
        || {
            for (d, &v) in dy.iter_mut().zip(y) {
                *d = if v > 0.0 { *d } else { 0.0 };
            }
        },
    );
}

/// `out[r, :] = bias[r] + Σ_k w[r, k] z[k, :]` for `m` output rows over `n` columns, where
/// rows of `out` and `z` are `out_rs` and `z_rs` apart and `w: [m, k]` is row-major: the
/// LSTM's products in its batch-minor layout, where the batch is the vector dimension. A tile of
/// 2 rows accumulates in registers while each `z` row is loaded once for both: 128 columns
/// (16 of AVX-512's 32 registers) or, with AVX2's 16 registers, 32 columns (8 registers; a
/// 128-column tile there spills every accumulator and runs 2.5x slower).
#[allow(clippy::too_many_arguments)]
pub fn affine_cols_major(
    out: &mut [f32],
    out_rs: usize,
    w: &[f32],
    z: &[f32],
    z_rs: usize,
    bias: Option<&[f32]>,
    m: usize,
    k: usize,
    n: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(w.len() >= m * k, "affine_cols_major: weights too short");
    assert!(
        out.len() >= (m - 1) * out_rs + n,
        "affine_cols_major: output too short"
    );
    assert!(
        k == 0 || z.len() >= (k - 1) * z_rs + n,
        "affine_cols_major: input too short"
    );
    assert!(
        bias.is_none_or(|b| b.len() >= m),
        "affine_cols_major: bias too short"
    );
    crate::matmul::count_product(m, k, n);
    let wide = wide_registers();
    vectorized(
        #[inline(always)]
        || {
            let mut b0 = 0;
            if wide {
                while b0 + 128 <= n {
                    cm_rows::<128>(out, out_rs, w, z, z_rs, bias, m, k, b0);
                    b0 += 128;
                }
            }
            while b0 + 32 <= n {
                cm_rows::<32>(out, out_rs, w, z, z_rs, bias, m, k, b0);
                b0 += 32;
            }
            while b0 + 8 <= n {
                cm_rows::<8>(out, out_rs, w, z, z_rs, bias, m, k, b0);
                b0 += 8;
            }
            while b0 < n {
                cm_rows::<1>(out, out_rs, w, z, z_rs, bias, m, k, b0);
                b0 += 1;
            }
        },
    );
}

/// The rate, in FLOP/s (a fused multiply-add counting two), at which this thread runs
/// independent fused multiply-adds for about `seconds`: the ceiling a matrix product on one core
/// can approach, measured rather than taken from a data sheet (a shared machine's clock drifts).
/// Ten independent chains cover the latency of two FMA units, in AVX-512 or AVX2 registers;
/// `None` where neither is available (the products then run at a fraction of any such peak).
pub fn fma_rate(seconds: f64) -> Option<f64> {
    let start = std::time::Instant::now();
    let (mut flops, mut check) = (0u64, 0.0f32);
    while flops == 0 || start.elapsed().as_secs_f64() < seconds {
        let (f, c) = fma_chains(1 << 16)?;
        flops += f;
        check += c;
    }
    std::hint::black_box(check);
    Some(flops as f64 / start.elapsed().as_secs_f64())
}

/// `iters` rounds of ten independent FMA chains of one register each (`x ← 0.999 x + 0.001`,
/// which stays near 1: no subnormals, no overflow); the FLOPs done and a checksum.
#[cfg(target_arch = "x86_64")]
fn fma_chains(iters: usize) -> Option<(u64, f32)> {
    use pulp::x86::{V3, V4};
    use std::hint::black_box;
    const CHAINS: usize = 10;
    if let Some(simd) = V4::try_new() {
        return Some(simd.vectorize(
            #[inline(always)]
            || {
                let (a, b) = (
                    simd.splat_f32x16(black_box(0.999)),
                    simd.splat_f32x16(0.001),
                );
                let mut acc = [simd.splat_f32x16(0.5); CHAINS];
                for _ in 0..iters {
                    for x in &mut acc {
                        *x = simd.mul_add_f32x16(*x, a, b);
                    }
                }
                let sum = acc
                    .iter()
                    .flat_map(|&x| pulp::cast::<_, [f32; 16]>(x))
                    .sum();
                ((2 * 16 * CHAINS * iters) as u64, sum)
            },
        ));
    }
    let simd = V3::try_new()?;
    Some(simd.vectorize(
        #[inline(always)]
        || {
            let (a, b) = (simd.splat_f32x8(black_box(0.999)), simd.splat_f32x8(0.001));
            let mut acc = [simd.splat_f32x8(0.5); CHAINS];
            for _ in 0..iters {
                for x in &mut acc {
                    *x = simd.mul_add_f32x8(*x, a, b);
                }
            }
            let sum = acc.iter().flat_map(|&x| pulp::cast::<_, [f32; 8]>(x)).sum();
            ((2 * 8 * CHAINS * iters) as u64, sum)
        },
    ))
}

/// No FMA registers known off x86-64.
#[cfg(not(target_arch = "x86_64"))]
fn fma_chains(_iters: usize) -> Option<(u64, f32)> {
    None
}

/// Whether [`vectorized`] runs on 32 registers of 16 lanes (pulp's x86-64-v4, AVX-512).
fn wide_registers() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        pulp::x86::V4::try_new().is_some()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Columns `b0..b0 + NB` of every row of [`affine_cols_major`], two rows at a time.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn cm_rows<const NB: usize>(
    out: &mut [f32],
    out_rs: usize,
    w: &[f32],
    z: &[f32],
    z_rs: usize,
    bias: Option<&[f32]>,
    m: usize,
    k: usize,
    b0: usize,
) {
    let mut r0 = 0;
    while r0 + 2 <= m {
        cm_tile::<2, NB>(out, out_rs, w, z, z_rs, bias, k, r0, b0);
        r0 += 2;
    }
    if r0 < m {
        cm_tile::<1, NB>(out, out_rs, w, z, z_rs, bias, k, r0, b0);
    }
}

/// Rows `r0..r0 + R`, columns `b0..b0 + NB` of [`affine_cols_major`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn cm_tile<const R: usize, const NB: usize>(
    out: &mut [f32],
    out_rs: usize,
    w: &[f32],
    z: &[f32],
    z_rs: usize,
    bias: Option<&[f32]>,
    k: usize,
    r0: usize,
    b0: usize,
) {
    let mut acc = [[0.0f32; NB]; R];
    if let Some(bias) = bias {
        for (r, row) in acc.iter_mut().enumerate() {
            *row = [bias[r0 + r]; NB];
        }
    }
    let ws: [&[f32]; R] = std::array::from_fn(|r| &w[(r0 + r) * k..(r0 + r + 1) * k]);
    for kk in 0..k {
        let zr: &[f32; NB] = z[kk * z_rs + b0..kk * z_rs + b0 + NB]
            .try_into()
            .expect("an NB-wide block");
        for r in 0..R {
            let wv = ws[r][kk];
            for l in 0..NB {
                acc[r][l] = wv.mul_add(zr[l], acc[r][l]);
            }
        }
    }
    for (r, row) in acc.iter().enumerate() {
        let at = (r0 + r) * out_rs + b0;
        let o: &mut [f32; NB] = (&mut out[at..at + NB])
            .try_into()
            .expect("an NB-wide block");
        *o = *row;
    }
}

/// Column sums of the `rows × out.len()` matrix `x` whose rows start `rs` apart, written to
/// `out`.
pub fn col_sums(x: &[f32], rows: usize, rs: usize, out: &mut [f32]) {
    let cols = out.len();
    vectorized(
        #[inline(always)]
        || {
            out.fill(0.0);
            for i in 0..rows {
                for (o, &v) in out.iter_mut().zip(&x[i * rs..i * rs + cols]) {
                    *o += v;
                }
            }
        },
    );
}

/// Whether every value is finite.
pub fn all_finite(x: &[f32]) -> bool {
    vectorized(
        #[inline(always)]
        || {
            let mut ok = true;
            for chunk in x.chunks(1024) {
                let mut bad = 0u32;
                for &v in chunk {
                    bad |= u32::from(!v.is_finite());
                }
                ok &= bad == 0;
            }
            ok
        },
    )
}

/// `target = polyak · target + (1 - polyak) · source`, element-wise, subnormals flushed.
pub fn polyak(target: &mut [f32], source: &[f32], polyak: f32) {
    let rest = 1.0 - polyak;
    vectorized(
        #[inline(always)]
        || {
            for (t, &s) in target.iter_mut().zip(source) {
                *t = flush(t.mul_add(polyak, rest * s));
            }
        },
    );
}
