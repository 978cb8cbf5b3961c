//! A one-layer LSTM, PyTorch's `nn.LSTM(input, hidden, batch_first=True)`: gates in the order
//! i, f, g, o, weights `weight_ih_l0: [4H, I]`, `weight_hh_l0: [4H, H]` and two biases, with
//! backpropagation through time.
//!
//! Per step, `a = [x_t, h_{t-1}] [W_ih | W_hh]ᵀ + b_ih + b_hh`; `i, f, o = σ(a_i, a_f, a_o)`,
//! `g = tanh(a_g)`; `c_t = f c_{t-1} + i g`; `h_t = o tanh(c_t)`. The state starts at zero.
//!
//! Inside [`Lstm::forward_seq`] and [`Lstm::backward_seq`] everything is batch-minor,
//! `[step][unit][batch]`: the batch is the vector dimension, so the gate products are long
//! broadcast-FMA runs, and a step's cell update is five long vector loops over all units and rows
//! (independent lanes, which hides the latency of its rational functions and divisions).
//! Inputs and outputs stay batch-major, as elsewhere.

use crate::matmul::{MatMut, MatRef, Par, matmul};
use crate::params::{Slot, VarBuilder};
use crate::simd;

/// An LSTM layer.
#[derive(Debug, Clone)]
pub struct Lstm {
    input: usize,
    hidden: usize,
    w_ih: Slot,
    w_hh: Slot,
    b_ih: Slot,
    b_hh: Slot,
}

/// The recurrent state of a batch, explicit (candle-nn's `LSTMState`): `h` and `c`, each
/// `[batch, hidden]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LstmState {
    /// Hidden state.
    pub h: Vec<f32>,
    /// Cell state.
    pub c: Vec<f32>,
}

/// What [`Lstm::forward_seq`] keeps for [`Lstm::backward_seq`], sized for a batch and a
/// sequence length. Per-step arrays are `[step][unit][batch]` for the batch of the last forward.
#[derive(Debug, Clone)]
pub struct LstmCache {
    batch: usize,
    steps: usize,
    /// `[W_ih | W_hh]`, `[4H, I + H]`.
    w_cat: Vec<f32>,
    /// `W_hhᵀ`, `[H, 4H]`.
    w_hh_t: Vec<f32>,
    /// `b_ih + b_hh`.
    bias: Vec<f32>,
    /// Step inputs `[x_t, h_{t-1}]`, `[T][I + H][B]`.
    z: Vec<f32>,
    /// Activated gates, `[T][4H][B]`.
    gates: Vec<f32>,
    /// Cell states `c_t`, `[T][H][B]`.
    c: Vec<f32>,
    /// `tanh(c_t)`, `[T][H][B]`.
    tc: Vec<f32>,
    /// The last hidden state `h_T`: `[H][B]`, and batch-major `[B, H]`.
    h_t: Vec<f32>,
    h_last: Vec<f32>,
    /// Pre-activation gradients, `[T][4H][B]`.
    da: Vec<f32>,
    /// Gradients flowing back into `h` and `c`, `[H][B]` each.
    dh: Vec<f32>,
    dc: Vec<f32>,
    /// Gradient of `[W_ih | W_hh]`, column-major.
    dw: Vec<f32>,
}

impl LstmCache {
    /// The last hidden state of the last forward, for its first `batch` rows.
    pub fn h_last(&self, batch: usize) -> &[f32] {
        &self.h_last[..batch * self.h_last.len() / self.batch]
    }
}

impl Lstm {
    /// Registers `weight_ih_l0`, `weight_hh_l0`, `bias_ih_l0` and `bias_hh_l0` under `vb`,
    /// initialised like PyTorch (uniform in ±1/√hidden).
    pub fn new(vb: &mut VarBuilder<'_>, input: usize, hidden: usize) -> Self {
        let bound = 1.0 / (hidden as f32).sqrt();
        let w_ih = vb.uniform("weight_ih_l0", &[4 * hidden, input], bound);
        let w_hh = vb.uniform("weight_hh_l0", &[4 * hidden, hidden], bound);
        let b_ih = vb.uniform("bias_ih_l0", &[4 * hidden], bound);
        let b_hh = vb.uniform("bias_hh_l0", &[4 * hidden], bound);
        Self {
            input,
            hidden,
            w_ih,
            w_hh,
            b_ih,
            b_hh,
        }
    }

    /// Input width.
    pub fn input(&self) -> usize {
        self.input
    }

    /// Hidden width.
    pub fn hidden(&self) -> usize {
        self.hidden
    }

    /// The zero state for `batch` sequences.
    pub fn zero_state(&self, batch: usize) -> LstmState {
        LstmState {
            h: vec![0.0; batch * self.hidden],
            c: vec![0.0; batch * self.hidden],
        }
    }

    /// One step for `x: [batch, input]`, advancing `state` in place; `scratch` holds at least
    /// `batch · 6 · hidden` values. Does not allocate.
    ///
    /// # Panics
    /// If `scratch` or `state` are too short for the batch.
    pub fn step(
        &self,
        p: &[f32],
        x: MatRef<'_>,
        state: &mut LstmState,
        scratch: &mut [f32],
        par: Par,
    ) {
        let (batch, h4) = (x.rows(), 4 * self.hidden);
        let (gates, tc) = scratch[..batch * 6 * self.hidden].split_at_mut(batch * h4);
        for row in gates.chunks_exact_mut(h4) {
            for ((g, &bi), &bh) in row.iter_mut().zip(self.b_ih.of(p)).zip(self.b_hh.of(p)) {
                *g = bi + bh;
            }
        }
        let w_ih = MatRef::new(self.w_ih.of(p), h4, self.input);
        let w_hh = MatRef::new(self.w_hh.of(p), h4, self.hidden);
        matmul(MatMut::new(gates, batch, h4), x, w_ih.t(), true, par);
        let h_prev = MatRef::new(&state.h, batch, self.hidden);
        matmul(MatMut::new(gates, batch, h4), h_prev, w_hh.t(), true, par);
        let hd = self.hidden;
        let rows = gates
            .chunks_exact_mut(h4)
            .zip(state.c.chunks_exact_mut(hd))
            .zip(state.h.chunks_exact_mut(hd))
            .zip(tc.chunks_exact_mut(2 * hd));
        for (((row, c), h), tc) in rows {
            let (gi, rest) = row.split_at_mut(hd);
            let (gf, rest) = rest.split_at_mut(hd);
            let (gg, go) = rest.split_at_mut(hd);
            let (tc, c_prev) = tc.split_at_mut(hd);
            c_prev.copy_from_slice(c);
            cell_run::<true>([gi, gf, gg, go], c_prev, c, tc, h);
        }
    }

    /// A cache for up to `batch` sequences of `steps` steps.
    pub fn cache(&self, batch: usize, steps: usize) -> LstmCache {
        let (h, k) = (self.hidden, self.input + self.hidden);
        let per_step = steps * batch;
        LstmCache {
            batch,
            steps,
            w_cat: vec![0.0; 4 * h * k],
            w_hh_t: vec![0.0; 4 * h * h],
            bias: vec![0.0; 4 * h],
            z: vec![0.0; k * per_step],
            gates: vec![0.0; 4 * h * per_step],
            c: vec![0.0; h * per_step],
            tc: vec![0.0; h * per_step],
            h_t: vec![0.0; h * batch],
            h_last: vec![0.0; batch * h],
            da: vec![0.0; 4 * h * per_step],
            dh: vec![0.0; h * batch],
            dc: vec![0.0; h * batch],
            dw: vec![0.0; 4 * h * k],
        }
    }

    /// Runs `batch` sequences from the zero state and returns the last hidden state
    /// `[batch, hidden]`. `xs` holds each sequence's steps contiguously, oldest first:
    /// `[batch, steps, input]` (the replay's layout).
    ///
    /// # Panics
    /// If the batch or the length exceed the cache's, or `xs` is too short.
    pub fn forward_seq<'c>(
        &self,
        p: &[f32],
        xs: &[f32],
        batch: usize,
        cache: &'c mut LstmCache,
    ) -> &'c [f32] {
        let (i_n, h, t_n, n) = (self.input, self.hidden, cache.steps, batch);
        let (k, h4) = (i_n + h, 4 * h);
        assert!(
            batch <= cache.batch,
            "batch {batch} > cache {}",
            cache.batch
        );
        assert!(xs.len() >= batch * t_n * i_n, "sequence buffer too short");
        let (w_ih, w_hh) = (self.w_ih.of(p), self.w_hh.of(p));
        for r in 0..h4 {
            let row = &mut cache.w_cat[r * k..(r + 1) * k];
            row[..i_n].copy_from_slice(&w_ih[r * i_n..(r + 1) * i_n]);
            row[i_n..].copy_from_slice(&w_hh[r * h..(r + 1) * h]);
        }
        for ((b, &bi), &bh) in cache
            .bias
            .iter_mut()
            .zip(self.b_ih.of(p))
            .zip(self.b_hh.of(p))
        {
            *b = bi + bh;
        }
        // Inputs into rows 0..I of each step's z, the zero state into rows I.. of step 0.
        let (kn, hn) = (k * n, h * n);
        let xs = &xs[..n * t_n * i_n];
        for t in 0..t_n {
            for ch in 0..i_n {
                let src = xs[t * i_n + ch..].iter().step_by(t_n * i_n);
                for (d, &x) in cache.z[t * kn + ch * n..][..n].iter_mut().zip(src) {
                    *d = x;
                }
            }
        }
        cache.z[i_n * n..kn].fill(0.0);
        for t in 0..t_n {
            let gates = &mut cache.gates[t * 4 * hn..(t + 1) * 4 * hn];
            let z = &cache.z[t * kn..(t + 1) * kn];
            simd::affine_cols_major(gates, n, &cache.w_cat, z, n, Some(&cache.bias), h4, k, n);
            let (before, now) = cache.c.split_at_mut(t * hn);
            let c_prev = (t > 0).then(|| &before[(t - 1) * hn..]);
            let c = &mut now[..hn];
            let tc = &mut cache.tc[t * hn..(t + 1) * hn];
            let h_out = if t + 1 < t_n {
                &mut cache.z[(t + 1) * kn + i_n * n..(t + 2) * kn]
            } else {
                &mut cache.h_t[..hn]
            };
            cell_step(gates, c_prev, c, tc, h_out);
        }
        for b in 0..n {
            for j in 0..h {
                cache.h_last[b * h + j] = cache.h_t[j * n + b];
            }
        }
        &cache.h_last[..n * h]
    }

    /// Backpropagation through time from the gradient `dh_last: [batch, hidden]` of the last
    /// hidden state of the last [`forward_seq`](Self::forward_seq): writes the parameter
    /// gradients into `g`. (The input is data here, so its gradient is not computed.)
    pub fn backward_seq(
        &self,
        p: &[f32],
        g: &mut [f32],
        cache: &mut LstmCache,
        dh_last: &[f32],
        batch: usize,
        par: Par,
    ) {
        let (i_n, h, t_n, n) = (self.input, self.hidden, cache.steps, batch);
        let (k, h4) = (i_n + h, 4 * h);
        let w_hh = self.w_hh.of(p);
        for r in 0..h4 {
            for j in 0..h {
                cache.w_hh_t[j * h4 + r] = w_hh[r * h + j];
            }
        }
        for b in 0..n {
            for j in 0..h {
                cache.dh[j * n + b] = dh_last[b * h + j];
            }
        }
        cache.dc[..h * n].fill(0.0);
        let (kn, hn) = (k * n, h * n);
        for t in (0..t_n).rev() {
            let gates = &cache.gates[t * 4 * hn..(t + 1) * 4 * hn];
            let c_prev = (t > 0).then(|| &cache.c[(t - 1) * hn..t * hn]);
            let tc = &cache.tc[t * hn..(t + 1) * hn];
            let da = &mut cache.da[t * 4 * hn..(t + 1) * 4 * hn];
            cell_step_backward(gates, c_prev, tc, &cache.dh[..hn], &mut cache.dc[..hn], da);
            if t > 0 {
                // dh_{t-1} = W_hhᵀ da_t.
                simd::affine_cols_major(&mut cache.dh, n, &cache.w_hh_t, da, n, None, h, h4, n);
            }
        }
        // dW = Σ_t da_t z_tᵀ, `[4H, B] · [B, I + H]` per step, into a column-major `dw`: `gemm`
        // then runs its kernel down the 4H = 64 rows, where row-major it ran down the 19
        // columns padded to 32.
        for t in 0..t_n {
            matmul(
                MatMut::strided(&mut cache.dw, h4, k, 1, h4),
                MatRef::new(&cache.da[t * 4 * hn..(t + 1) * 4 * hn], h4, n),
                MatRef::new(&cache.z[t * kn..(t + 1) * kn], k, n).t(),
                t > 0,
                par,
            );
        }
        let dw = MatRef::strided(&cache.dw, h4, k, 1, h4);
        MatMut::new(self.w_ih.of_mut(g), h4, i_n).copy_from(dw.cols_range(0, i_n));
        MatMut::new(self.w_hh.of_mut(g), h4, h).copy_from(dw.cols_range(i_n, h));
        let db = self.b_ih.of_mut(g);
        for (r, d) in db.iter_mut().enumerate() {
            *d = (0..t_n)
                .map(|t| simd::sum(&cache.da[t * 4 * hn + r * n..][..n]))
                .sum();
        }
        let (src, dst) = (self.b_ih.offset, self.b_hh.offset);
        g.copy_within(src..src + h4, dst);
    }
}

/// The cell update of one step for every unit and row: `gates` (`[4H][B]`, the blocks of i, f,
/// g and o) are activated in place; `c` gets `c_t` from `c_prev` (zero if `None`), `tc` gets
/// `tanh(c_t)` and `h_out` gets `h_t` (each `[H][B]`).
fn cell_step(
    gates: &mut [f32],
    c_prev: Option<&[f32]>,
    c: &mut [f32],
    tc: &mut [f32],
    h_out: &mut [f32],
) {
    let hn = c.len();
    let (gi, rest) = gates.split_at_mut(hn);
    let (gf, rest) = rest.split_at_mut(hn);
    let (gg, go) = rest.split_at_mut(hn);
    let gates = [gi, gf, gg, go];
    simd::vectorized(
        #[inline(always)]
        || match c_prev {
            Some(cp) => cell_run::<true>(gates, cp, c, tc, h_out),
            None => cell_run::<false>(gates, &[], c, tc, h_out),
        },
    );
}

/// Backward of [`cell_step`]: from the gradients `dh` of `h_t` and `dc` of `c_t`, writes the
/// pre-activation gradients `da` (`[4H][B]`) and replaces `dc` by the gradient of `c_{t-1}`.
fn cell_step_backward(
    gates: &[f32],
    c_prev: Option<&[f32]>,
    tc: &[f32],
    dh: &[f32],
    dc: &mut [f32],
    da: &mut [f32],
) {
    let hn = dc.len();
    let (gi, rest) = gates.split_at(hn);
    let (gf, rest) = rest.split_at(hn);
    let (gg, go) = rest.split_at(hn);
    let (di, rest) = da.split_at_mut(hn);
    let (df, rest) = rest.split_at_mut(hn);
    let (dg, do_) = rest.split_at_mut(hn);
    let (das, gates) = ([di, df, dg, do_], [gi, gf, gg, go]);
    simd::vectorized(
        #[inline(always)]
        || match c_prev {
            Some(cp) => cell_back_run::<true>(das, gates, tc, cp, dh, dc),
            None => cell_back_run::<false>(das, gates, tc, &[], dh, dc),
        },
    );
}

/// The loops of [`cell_step`], a function of their own so that their slices are known not to
/// alias (and the loops vectorise); `c_prev` is read only if `PREV` (zero otherwise). Each gate
/// block is activated in a loop of its own: one rational and its division in flight fit AVX2's
/// 16 registers, where the four gates at once (sharing one division) spilled; the LSTM forward
/// is 1.15x faster so.
#[inline(always)]
fn cell_run<const PREV: bool>(
    [gi, gf, gg, go]: [&mut [f32]; 4],
    c_prev: &[f32],
    c: &mut [f32],
    tc: &mut [f32],
    h_out: &mut [f32],
) {
    let n = c.len();
    let (gi, gf, gg, go) = (&mut gi[..n], &mut gf[..n], &mut gg[..n], &mut go[..n]);
    let (tc, h_out) = (&mut tc[..n], &mut h_out[..n]);
    let c_prev = if PREV { &c_prev[..n] } else { c_prev };
    for v in gi.iter_mut() {
        *v = simd::sigmoid(*v);
    }
    for v in gf.iter_mut() {
        *v = simd::sigmoid(*v);
    }
    for v in gg.iter_mut() {
        *v = simd::tanh(*v);
    }
    for v in go.iter_mut() {
        *v = simd::sigmoid(*v);
    }
    for b in 0..n {
        let (i, f, g, o) = (gi[b], gf[b], gg[b], go[b]);
        let cp = if PREV { c_prev[b] } else { 0.0 };
        let cn = f.mul_add(cp, i * g);
        c[b] = cn;
        let th = simd::tanh(cn);
        tc[b] = th;
        h_out[b] = o * th;
    }
}

/// The loop of [`cell_step_backward`] (see [`cell_run`] for why it is a function).
#[inline(always)]
fn cell_back_run<const PREV: bool>(
    [di, df, dg, do_]: [&mut [f32]; 4],
    [gi, gf, gg, go]: [&[f32]; 4],
    tc: &[f32],
    c_prev: &[f32],
    dh: &[f32],
    dc: &mut [f32],
) {
    let n = dc.len();
    let (di, df, dg, do_) = (&mut di[..n], &mut df[..n], &mut dg[..n], &mut do_[..n]);
    let (gi, gf, gg, go, tc, dh) = (&gi[..n], &gf[..n], &gg[..n], &go[..n], &tc[..n], &dh[..n]);
    let c_prev = if PREV { &c_prev[..n] } else { c_prev };
    for b in 0..n {
        let (i, f, g, o, th) = (gi[b], gf[b], gg[b], go[b], tc[b]);
        let cp = if PREV { c_prev[b] } else { 0.0 };
        let dct = (dh[b] * o).mul_add(1.0 - th * th, dc[b]);
        di[b] = dct * g * i * (1.0 - i);
        df[b] = dct * cp * f * (1.0 - f);
        dg[b] = dct * i * (1.0 - g * g);
        do_[b] = dh[b] * th * o * (1.0 - o);
        dc[b] = dct * f;
    }
}
