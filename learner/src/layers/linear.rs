//! The affine layer `y = x Wᵀ + b`, PyTorch's `nn.Linear` with `weight: [out, in]`.

use crate::matmul::{MatMut, MatRef, Par, matmul};
use crate::params::{Slot, VarBuilder};

/// A fully connected layer.
#[derive(Debug, Clone)]
pub struct Linear {
    in_dim: usize,
    out_dim: usize,
    weight: Slot,
    bias: Slot,
}

impl Linear {
    /// Registers `weight` `[out_dim, in_dim]` and `bias` `[out_dim]` under `vb`, initialised like
    /// PyTorch (uniform in ±1/√in_dim).
    pub fn new(vb: &mut VarBuilder<'_>, in_dim: usize, out_dim: usize) -> Self {
        let bound = 1.0 / (in_dim as f32).sqrt();
        let weight = vb.uniform("weight", &[out_dim, in_dim], bound);
        let bias = vb.uniform("bias", &[out_dim], bound);
        Self {
            in_dim,
            out_dim,
            weight,
            bias,
        }
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.in_dim
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }

    /// The weight as a `[out, in]` view of the parameters `p`.
    pub fn weight<'a>(&self, p: &'a [f32]) -> MatRef<'a> {
        MatRef::new(self.weight.of(p), self.out_dim, self.in_dim)
    }

    /// `y = x Wᵀ + b` for `x: [batch, in]` into `y: [batch, out]`, each in any layout.
    pub fn forward(&self, p: &[f32], x: MatRef<'_>, y: MatMut<'_>, par: Par) {
        self.forward_act(p, x, y, false, par);
    }

    /// [`forward`](Self::forward), then ReLU in the same pass over `y` if `relu`.
    pub fn forward_act(&self, p: &[f32], x: MatRef<'_>, mut y: MatMut<'_>, relu: bool, par: Par) {
        matmul(y.rb_mut(), x, self.weight(p).t(), false, par);
        y.add_row(self.bias.of(p), relu);
    }

    /// Parameter gradients from the input `x` and the output gradient `dy: [batch, out]`:
    /// `dW = dyᵀ x` and `db = Σ_rows dy`, written into `g` (laid out like the store).
    pub fn backward_params(&self, g: &mut [f32], x: MatRef<'_>, dy: MatRef<'_>, par: Par) {
        matmul(
            MatMut::new(self.weight.of_mut(g), self.out_dim, self.in_dim),
            dy.t(),
            x,
            false,
            par,
        );
        dy.col_sums(self.bias.of_mut(g));
    }

    /// Input gradient for input columns `first..first + dx.cols()`: `dx = dy W[:, cols]`, or
    /// `dx += dy W[:, cols]` when `accumulate`.
    pub fn backward_input(
        &self,
        p: &[f32],
        dy: MatRef<'_>,
        first: usize,
        dx: MatMut<'_>,
        accumulate: bool,
        par: Par,
    ) {
        let cols = dx.cols();
        matmul(
            dx,
            dy,
            self.weight(p).cols_range(first, cols),
            accumulate,
            par,
        );
    }
}
