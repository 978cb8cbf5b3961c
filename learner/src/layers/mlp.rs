//! A stack of linear layers with ReLU between them: PyTorch's `nn.Sequential(Linear, ReLU, ...)`,
//! so the linear layers are named `0`, `2`, `4`, ...
//!
//! Every layer's output is kept feature-major, `[out][batch]` (each feature's batch
//! contiguous): `gemm` then multiplies the activations as they lie and packs no weights, where a
//! batch-major output made it pack the whole weight matrix on every forward (a 256x256 layer at
//! batch 128 takes 97 µs so against 120 µs). The input, and the gradients handed in and out,
//! may have any layout.

use crate::layers::Linear;
use crate::matmul::{MatMut, MatRef, Par};
use crate::params::VarBuilder;
use crate::simd;

/// A multilayer perceptron.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Linear>,
    relu_last: bool,
}

/// What [`Mlp::forward`] keeps for [`Mlp::backward`], sized for a batch: every layer's output
/// and two gradient buffers, each feature-major for the batch of the last forward.
#[derive(Debug, Clone)]
pub struct MlpCache {
    batch: usize,
    rows: usize,
    outs: Vec<Vec<f32>>,
    grad: [Vec<f32>; 2],
    /// Every layer's output for a subset of the rows, gathered by
    /// [`Mlp::backward_input_rows`].
    gathered: Vec<Vec<f32>>,
}

/// The feature-major `[cols][rows]` matrix at the start of `data`, as a `rows × cols` view.
fn feature_major(data: &[f32], rows: usize, cols: usize) -> MatRef<'_> {
    MatRef::strided(data, rows, cols, 1, rows)
}

/// [`feature_major`], mutable.
fn feature_major_mut(data: &mut [f32], rows: usize, cols: usize) -> MatMut<'_> {
    MatMut::strided(data, rows, cols, 1, rows)
}

/// Which gradients an [`Mlp::backward`] computes besides the input's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamGrads {
    /// Parameter gradients too.
    Yes,
    /// Only the input gradient (a critic differentiated with respect to the action).
    No,
}

impl MlpCache {
    /// The last layer's output of the last forward, `[batch, out]` (a feature-major view).
    pub fn output(&self) -> MatRef<'_> {
        let out = &self.outs[self.outs.len() - 1];
        feature_major(out, self.rows, out.len() / self.batch.max(1))
    }

    /// The values of [`output`](Self::output) as they lie, `[out][batch]`: for a one-wide last
    /// layer, one value per row.
    pub fn output_values(&self) -> &[f32] {
        let out = &self.outs[self.outs.len() - 1];
        &out[..self.rows * (out.len() / self.batch.max(1))]
    }
}

impl Mlp {
    /// Layers of widths `dims[0] → dims[1] → ... → dims[n]`, with ReLU after every layer but the
    /// last, and after the last too if `relu_last` (a trunk feeding heads).
    ///
    /// # Panics
    /// If `dims` has fewer than two entries.
    pub fn new(vb: &mut VarBuilder<'_>, dims: &[usize], relu_last: bool) -> Self {
        assert!(dims.len() >= 2, "an MLP needs an input and an output width");
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, w)| Linear::new(&mut vb.pp(&(2 * i).to_string()), w[0], w[1]))
            .collect();
        Self { layers, relu_last }
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.layers[0].in_dim()
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].out_dim()
    }

    /// The linear layers, in order.
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }

    /// A cache for batches of up to `batch` rows.
    pub fn cache(&self, batch: usize) -> MlpCache {
        let widest = self.layers.iter().map(Linear::out_dim).max().unwrap_or(0);
        MlpCache {
            batch,
            rows: 0,
            outs: self
                .layers
                .iter()
                .map(|l| vec![0.0; batch * l.out_dim()])
                .collect(),
            grad: [vec![0.0; batch * widest], vec![0.0; batch * widest]],
            gathered: self
                .layers
                .iter()
                .map(|l| vec![0.0; batch * l.out_dim()])
                .collect(),
        }
    }

    /// The output `[batch, out]` (a feature-major view into the cache) for the input
    /// `x: [batch, in]`.
    ///
    /// # Panics
    /// If the batch exceeds the cache's.
    pub fn forward<'c>(
        &self,
        p: &[f32],
        x: MatRef<'_>,
        cache: &'c mut MlpCache,
        par: Par,
    ) -> MatRef<'c> {
        let batch = x.rows();
        assert!(
            batch <= cache.batch,
            "batch {batch} > cache {}",
            cache.batch
        );
        cache.rows = batch;
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            let (before, rest) = cache.outs.split_at_mut(i);
            let y = feature_major_mut(&mut rest[0], batch, layer.out_dim());
            let input = match i {
                0 => x,
                _ => feature_major(&before[i - 1], batch, layer.in_dim()),
            };
            layer.forward_act(p, input, y, i < last || self.relu_last, par);
        }
        cache.output()
    }

    /// Backward from the output gradient `dout: [batch, out]` of the last
    /// [`forward`](Self::forward) on `x`: parameter gradients into `g` if `grads` says so, and
    /// the gradient of input columns `first..first + dx.cols()` into `dx` if given.
    ///
    /// # Panics
    /// If `x` has another number of rows than the last forward's input.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        p: &[f32],
        g: &mut [f32],
        x: MatRef<'_>,
        cache: &mut MlpCache,
        dout: MatRef<'_>,
        dx: Option<(usize, MatMut<'_>)>,
        grads: ParamGrads,
        par: Par,
    ) {
        let batch = x.rows();
        assert_eq!(
            batch, cache.rows,
            "backward on another batch than the forward's"
        );
        let x = (grads == ParamGrads::Yes).then_some((g, x));
        self.backward_on(p, x, &cache.outs, &mut cache.grad, batch, dout, dx, par);
    }

    /// The input gradient of columns `first..first + dx.cols()` for the rows `rows` of the last
    /// [`forward`](Self::forward), from their output gradients `dout: [rows.len(), out]`, into
    /// `dx: [rows.len(), cols]` in the order of `rows`: what [`backward`](Self::backward)
    /// without parameter gradients gives those rows, at the cost of `rows.len()` rows instead of
    /// the batch. (The actor's update, where each row's gradient flows into one of two critics.)
    ///
    /// # Panics
    /// If a row is not one of the last forward's.
    #[allow(clippy::too_many_arguments)]
    pub fn backward_input_rows(
        &self,
        p: &[f32],
        cache: &mut MlpCache,
        rows: &[usize],
        dout: MatRef<'_>,
        first: usize,
        dx: MatMut<'_>,
        par: Par,
    ) {
        let (batch, k) = (cache.rows, rows.len());
        assert!(
            rows.iter().all(|&r| r < batch),
            "a row outside the last forward's {batch}"
        );
        if k == 0 {
            return;
        }
        let outs = self.layers.iter().zip(&cache.outs).zip(&mut cache.gathered);
        for ((layer, out), gathered) in outs {
            let features = out.chunks_exact(batch).zip(gathered.chunks_exact_mut(k));
            for (src, dst) in features.take(layer.out_dim()) {
                for (d, &r) in dst.iter_mut().zip(rows) {
                    *d = src[r];
                }
            }
        }
        let dx = Some((first, dx));
        self.backward_on(p, None, &cache.gathered, &mut cache.grad, k, dout, dx, par);
    }

    /// The backward pass over `batch` rows whose layer outputs are `outs` (feature-major): with
    /// `params`, their gradients into its `g` from the input `x`.
    #[allow(clippy::too_many_arguments)]
    fn backward_on(
        &self,
        p: &[f32],
        mut params: Option<(&mut [f32], MatRef<'_>)>,
        outs: &[Vec<f32>],
        [cur, prev]: &mut [Vec<f32>; 2],
        batch: usize,
        dout: MatRef<'_>,
        dx: Option<(usize, MatMut<'_>)>,
        par: Par,
    ) {
        let last = self.layers.len() - 1;
        let n_out = batch * self.out_dim();
        feature_major_mut(&mut cur[..n_out], batch, self.out_dim()).copy_from(dout);
        if self.relu_last {
            simd::relu_backward(&mut cur[..n_out], &outs[last][..n_out]);
        }
        for (i, layer) in self.layers.iter().enumerate().rev() {
            let dy = feature_major(cur, batch, layer.out_dim());
            if let Some((g, x)) = params.as_mut() {
                let input = match i {
                    0 => *x,
                    _ => feature_major(&outs[i - 1], batch, layer.in_dim()),
                };
                layer.backward_params(g, input, dy, par);
            }
            if i > 0 {
                let n_in = batch * layer.in_dim();
                layer.backward_input(
                    p,
                    dy,
                    0,
                    feature_major_mut(&mut prev[..n_in], batch, layer.in_dim()),
                    false,
                    par,
                );
                simd::relu_backward(&mut prev[..n_in], &outs[i - 1][..n_in]);
                std::mem::swap(cur, prev);
            }
        }
        if let Some((first, dx)) = dx {
            let dy = feature_major(cur, batch, self.layers[0].out_dim());
            self.layers[0].backward_input(p, dy, first, dx, false, par);
        }
    }
}
