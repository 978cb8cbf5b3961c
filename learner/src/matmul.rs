//! Matrix products over strided views of `f32` slices: the one place the learner calls `gemm`.
//!
//! [`MatRef`] and [`MatMut`] check at construction that every element they address lies inside
//! their slice (and, for [`MatMut`], that no two elements share a location), so [`matmul`] can
//! hand raw pointers to `gemm` soundly. Products with a single row, as in batch-1 inference, use
//! a small kernel here instead, which never allocates (`gemm` allocates packing buffers).
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicU64, Ordering};

use crate::simd;

/// FLOPs of every matrix product this process has run, two per multiply-add.
static PRODUCT_FLOPS: AtomicU64 = AtomicU64::new(0);

/// FLOPs (two per multiply-add) of every matrix product this process has run so far: every
/// [`matmul`] and the LSTM's own products ([`simd::affine_cols_major`]), on every thread. The
/// difference over a span of work is what that work asked of the FMA units, which with
/// [`simd::fma_rate`] bounds how fast it can run.
pub fn product_flops() -> u64 {
    PRODUCT_FLOPS.load(Ordering::Relaxed)
}

/// Adds the `m × k × n` product's FLOPs to [`product_flops`].
pub(crate) fn count_product(m: usize, k: usize, n: usize) {
    PRODUCT_FLOPS.fetch_add(2 * (m * k * n) as u64, Ordering::Relaxed);
}

/// How many threads a product may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Par(usize);

impl Par {
    /// One thread: the caller's.
    pub const SEQ: Par = Par(1);

    /// Up to `threads` threads (1 or 0 mean the caller's only) from rayon's global pool.
    pub fn threads(threads: usize) -> Self {
        Par(threads.max(1))
    }

    /// The thread count.
    pub fn get(self) -> usize {
        self.0
    }

    fn gemm(self) -> gemm::Parallelism {
        if self.0 <= 1 {
            gemm::Parallelism::None
        } else {
            gemm::Parallelism::Rayon(self.0)
        }
    }
}

/// Highest offset the element (rows-1, cols-1) of a strided view reaches, or `None` if empty.
fn last_offset(rows: usize, cols: usize, rs: usize, cs: usize) -> Option<usize> {
    (rows > 0 && cols > 0).then(|| (rows - 1) * rs + (cols - 1) * cs)
}

/// A read-only strided matrix view: element (i, j) is `data[i * row_stride + j * col_stride]`.
#[derive(Debug, Clone, Copy)]
pub struct MatRef<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> MatRef<'a> {
    /// The row-major `rows × cols` matrix at the start of `data`.
    ///
    /// # Panics
    /// If `data` is shorter than `rows * cols`.
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols, 1)
    }

    /// A view with explicit strides.
    ///
    /// # Panics
    /// If an element lies outside `data`.
    pub fn strided(data: &'a [f32], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        if let Some(last) = last_offset(rows, cols, rs, cs) {
            assert!(
                last < data.len(),
                "{rows}x{cols} view with strides ({rs}, {cs}) overruns a slice of {}",
                data.len()
            );
        }
        Self {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }

    /// The transpose (a view, no copy).
    pub fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            ..self
        }
    }

    /// Columns `start..start + len` of this view.
    ///
    /// # Panics
    /// If the range exceeds the view.
    pub fn cols_range(self, start: usize, len: usize) -> Self {
        assert!(start + len <= self.cols, "column range out of the view");
        if len == 0 || self.rows == 0 {
            return Self { cols: 0, ..self };
        }
        Self::strided(
            &self.data[start * self.cs..],
            self.rows,
            len,
            self.rs,
            self.cs,
        )
    }

    /// Rows of the view.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns of the view.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Element (i, j).
    pub fn at(&self, i: usize, j: usize) -> f32 {
        self.data[i * self.rs + j * self.cs]
    }
}

/// A mutable strided matrix view whose elements occupy distinct locations.
#[derive(Debug)]
pub struct MatMut<'a> {
    data: &'a mut [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> MatMut<'a> {
    /// The row-major `rows × cols` matrix at the start of `data`.
    ///
    /// # Panics
    /// If `data` is shorter than `rows * cols`.
    pub fn new(data: &'a mut [f32], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols, 1)
    }

    /// A view with explicit strides.
    ///
    /// # Panics
    /// If an element lies outside `data` or two elements share a location.
    pub fn strided(data: &'a mut [f32], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        if let Some(last) = last_offset(rows, cols, rs, cs) {
            assert!(
                last < data.len(),
                "{rows}x{cols} view with strides ({rs}, {cs}) overruns a slice of {}",
                data.len()
            );
            let distinct = rows == 1 && (cols == 1 || cs >= 1)
                || cols == 1 && rs >= 1
                || cs >= 1 && rs >= cols * cs
                || rs >= 1 && cs >= rows * rs;
            assert!(
                distinct,
                "{rows}x{cols} view with strides ({rs}, {cs}) overlaps itself"
            );
        }
        Self {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }

    /// Rows of the view.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns of the view.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// A shorter-lived view of the same elements.
    pub fn rb_mut(&mut self) -> MatMut<'_> {
        MatMut {
            data: self.data,
            rows: self.rows,
            cols: self.cols,
            rs: self.rs,
            cs: self.cs,
        }
    }

    /// Sets element (i, j).
    pub fn set(&mut self, i: usize, j: usize, v: f32) {
        assert!(
            i < self.rows && j < self.cols,
            "({i}, {j}) outside the view"
        );
        self.data[i * self.rs + j * self.cs] = v;
    }

    /// Copies `src`, of the same shape, into this view.
    ///
    /// # Panics
    /// If the shapes differ.
    pub fn copy_from(&mut self, src: MatRef<'_>) {
        let (rows, cols) = (self.rows, self.cols);
        assert!(
            src.rows == rows && src.cols == cols,
            "copy_from: ({}x{}) into ({rows}x{cols})",
            src.rows,
            src.cols
        );
        if rows == 0 || cols == 0 {
            return;
        }
        let dense = |rs: usize, cs: usize| (cs == 1 && rs == cols) || (rs == 1 && cs == rows);
        if (self.rs, self.cs) == (src.rs, src.cs) && dense(self.rs, self.cs) {
            self.data[..rows * cols].copy_from_slice(&src.data[..rows * cols]);
            return;
        }
        for i in 0..rows {
            for j in 0..cols {
                self.data[i * self.rs + j * self.cs] = src.data[i * src.rs + j * src.cs];
            }
        }
    }

    /// Adds `row` (length [`cols`](Self::cols)) to every row, then applies ReLU if `relu`: a
    /// bias and its activation in one pass, vectorised along whichever dimension is contiguous.
    pub fn add_row(&mut self, row: &[f32], relu: bool) {
        assert_eq!(row.len(), self.cols, "add_row: row length");
        let (rows, cols, rs, cs) = (self.rows, self.cols, self.rs, self.cs);
        if rows == 0 || cols == 0 {
            return;
        }
        let data = &mut *self.data;
        let lo = if relu { 0.0 } else { f32::NEG_INFINITY };
        simd::vectorized(
            #[inline(always)]
            || {
                if cs == 1 {
                    for i in 0..rows {
                        for (y, &b) in data[i * rs..i * rs + cols].iter_mut().zip(row) {
                            *y = (*y + b).max(lo);
                        }
                    }
                } else if rs == 1 {
                    for (j, &b) in row.iter().enumerate() {
                        for y in &mut data[j * cs..j * cs + rows] {
                            *y = (*y + b).max(lo);
                        }
                    }
                } else {
                    for i in 0..rows {
                        for (j, &b) in row.iter().enumerate() {
                            let y = &mut data[i * rs + j * cs];
                            *y = (*y + b).max(lo);
                        }
                    }
                }
            },
        );
    }
}

impl MatRef<'_> {
    /// The sum of every column into `out` (length [`cols`](Self::cols)).
    pub fn col_sums(&self, out: &mut [f32]) {
        assert_eq!(out.len(), self.cols, "col_sums: output length");
        let (rows, cols, rs, cs) = (self.rows, self.cols, self.rs, self.cs);
        out.fill(0.0);
        if rows == 0 || cols == 0 {
            return;
        }
        if cs == 1 {
            simd::col_sums(&self.data[..(rows - 1) * rs + cols], rows, rs, out);
        } else if rs == 1 {
            for (j, o) in out.iter_mut().enumerate() {
                *o = simd::sum(&self.data[j * cs..j * cs + rows]);
            }
        } else {
            for (j, o) in out.iter_mut().enumerate() {
                *o = (0..rows).map(|i| self.data[i * rs + j * cs]).sum();
            }
        }
    }
}

/// `c = a · b`, or `c += a · b` when `accumulate`.
///
/// # Panics
/// If the shapes do not agree.
pub fn matmul(c: MatMut<'_>, a: MatRef<'_>, b: MatRef<'_>, accumulate: bool, par: Par) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert!(
        b.rows == k && c.rows == m && c.cols == n,
        "matmul shapes: ({m}x{k}) · ({}x{n}) into ({}x{})",
        b.rows,
        c.rows,
        c.cols
    );
    if m == 0 || n == 0 {
        return;
    }
    count_product(m, k, n);
    if m == 1 {
        return row_times(c, a, b, accumulate);
    }
    if k == 1 {
        return outer(c, a, b, accumulate);
    }
    // SAFETY: the views were checked at construction to address only elements inside their
    // slices, and `c`'s elements are distinct; `c` is borrowed mutably, so it aliases neither
    // `a` nor `b`. Strides fit in isize because every offset fits in a slice length.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.data.as_mut_ptr(),
            c.cs as isize,
            c.rs as isize,
            accumulate,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            par.gemm(),
        );
    }
}

/// `c (m × n) (+)= a (m × 1) · b (1 × n)`, an outer product, along whichever dimension of `c`
/// is contiguous (`gemm` would run its micro-kernel over a depth of one).
fn outer(c: MatMut<'_>, a: MatRef<'_>, b: MatRef<'_>, accumulate: bool) {
    let (m, n) = (c.rows, c.cols);
    let (crs, ccs) = (c.rs, c.cs);
    let out = c.data;
    simd::vectorized(
        #[inline(always)]
        || {
            if crs == 1 && a.rs == 1 {
                // Column j of c is b[j] times the contiguous column a.
                let col = &a.data[..m];
                for j in 0..n {
                    let bj = b.data[j * b.cs];
                    let dst = &mut out[j * ccs..j * ccs + m];
                    if accumulate {
                        for (d, &x) in dst.iter_mut().zip(col) {
                            *d = x.mul_add(bj, *d);
                        }
                    } else {
                        for (d, &x) in dst.iter_mut().zip(col) {
                            *d = x * bj;
                        }
                    }
                }
                return;
            }
            for i in 0..m {
                let ai = a.data[i * a.rs];
                for j in 0..n {
                    let d = &mut out[i * crs + j * ccs];
                    let v = ai * b.data[j * b.cs];
                    *d = if accumulate { *d + v } else { v };
                }
            }
        },
    );
}

/// `c (1 × n) (+)= a (1 × k) · b (k × n)` without allocating.
fn row_times(c: MatMut<'_>, a: MatRef<'_>, b: MatRef<'_>, accumulate: bool) {
    let (k, n) = (a.cols, b.cols);
    simd::vectorized(
        #[inline(always)]
        || {
            if b.cs == 1 && c.cs == 1 {
                // c += a[p] · row p of b: contiguous rows, vectorised across columns.
                let out = &mut c.data[..n];
                if !accumulate {
                    out.fill(0.0);
                }
                for p in 0..k {
                    let ap = a.data[p * a.cs];
                    let row = &b.data[p * b.rs..p * b.rs + n];
                    for (o, &x) in out.iter_mut().zip(row) {
                        *o = ap.mul_add(x, *o);
                    }
                }
                return;
            }
            for j in 0..n {
                let mut s = 0.0f32;
                if b.rs == 1 && a.cs == 1 {
                    let col = &b.data[j * b.cs..j * b.cs + k];
                    s = simd::dot(&a.data[..k], col);
                } else {
                    for p in 0..k {
                        s += a.data[p * a.cs] * b.data[p * b.rs + j * b.cs];
                    }
                }
                let out = &mut c.data[j * c.cs];
                *out = if accumulate { *out + s } else { s };
            }
        },
    );
}
