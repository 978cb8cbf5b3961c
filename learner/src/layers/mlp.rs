//! A stack of linear layers with ReLU between them: PyTorch's `nn.Sequential(Linear, ReLU, ...)`,
//! so the linear layers are named `0`, `2`, `4`, ...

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

/// What [`Mlp::forward`] keeps for [`Mlp::backward`], sized for a batch.
#[derive(Debug, Clone)]
pub struct MlpCache {
    batch: usize,
    outs: Vec<Vec<f32>>,
    grad: [Vec<f32>; 2],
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
    /// The first `len` values of the last layer's output of the last forward.
    pub fn output(&self, len: usize) -> &[f32] {
        &self.outs[self.outs.len() - 1][..len]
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
            outs: self
                .layers
                .iter()
                .map(|l| vec![0.0; batch * l.out_dim()])
                .collect(),
            grad: [vec![0.0; batch * widest], vec![0.0; batch * widest]],
        }
    }

    /// The output `[batch, out]` for the input `x: [batch, in]`.
    ///
    /// # Panics
    /// If the batch exceeds the cache's.
    pub fn forward<'c>(
        &self,
        p: &[f32],
        x: MatRef<'_>,
        cache: &'c mut MlpCache,
        par: Par,
    ) -> &'c [f32] {
        let batch = x.rows();
        assert!(
            batch <= cache.batch,
            "batch {batch} > cache {}",
            cache.batch
        );
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            let (before, rest) = cache.outs.split_at_mut(i);
            let y = &mut rest[0][..batch * layer.out_dim()];
            let input = match i {
                0 => x,
                _ => MatRef::new(&before[i - 1], batch, layer.in_dim()),
            };
            layer.forward(p, input, MatMut::new(y, batch, layer.out_dim()), par);
            if i < last || self.relu_last {
                simd::relu(y);
            }
        }
        &cache.outs[last][..batch * self.out_dim()]
    }

    /// Backward from the output gradient `dout: [batch, out]` of the last
    /// [`forward`](Self::forward) on `x`: parameter gradients into `g` if `grads` says so, and
    /// the gradient of input columns `first..first + dx.cols()` into `dx` if given.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        p: &[f32],
        g: &mut [f32],
        x: MatRef<'_>,
        cache: &mut MlpCache,
        dout: &[f32],
        dx: Option<(usize, MatMut<'_>)>,
        grads: ParamGrads,
        par: Par,
    ) {
        let batch = x.rows();
        let last = self.layers.len() - 1;
        let [cur, prev] = &mut cache.grad;
        let n_out = batch * self.out_dim();
        cur[..n_out].copy_from_slice(&dout[..n_out]);
        if self.relu_last {
            simd::relu_backward(&mut cur[..n_out], &cache.outs[last][..n_out]);
        }
        for (i, layer) in self.layers.iter().enumerate().rev() {
            let dy = &cur[..batch * layer.out_dim()];
            let input = match i {
                0 => x,
                _ => MatRef::new(&cache.outs[i - 1], batch, layer.in_dim()),
            };
            if grads == ParamGrads::Yes {
                layer.backward_params(g, input, dy, par);
            }
            if i > 0 {
                let n_in = batch * layer.in_dim();
                layer.backward_input(
                    p,
                    dy,
                    0,
                    MatMut::new(&mut prev[..n_in], batch, layer.in_dim()),
                    false,
                    par,
                );
                simd::relu_backward(&mut prev[..n_in], &cache.outs[i - 1][..n_in]);
                std::mem::swap(cur, prev);
            }
        }
        if let Some((first, dx)) = dx {
            let dy = &cur[..batch * self.layers[0].out_dim()];
            self.layers[0].backward_input(p, dy, first, dx, false, par);
        }
    }
}
