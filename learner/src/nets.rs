//! The networks of paper IV.C: a force encoder (LSTM, then a linear layer to a few features)
//! whose output is concatenated with the motion state, feeding the actor MLP or a critic MLP.
//!
//! Parameter names follow what a PyTorch user would write, so a checkpoint loads into
//! `torch.nn` modules by name: `actor.lstm.*` and `actor.force_proj.*` (the encoder, attributes
//! of the actor itself), `actor.mlp.{0,2}` (an `nn.Sequential` trunk), `actor.mu` and
//! `actor.log_std` (the heads); `critic1.lstm.*`, `critic1.force_proj.*`, `critic1.mlp.{0,2,4}`.
//! Each network has its own encoder (no sharing), as in Algorithm 1.

use controller::task::Spaces;

use crate::config::{EncoderKind, LearnerParams};
use crate::layers::mlp::ParamGrads;
use crate::layers::tanh_gaussian::{squash, squash_backward};
use crate::layers::{Linear, Lstm, LstmCache, Mlp, MlpCache, SquashCache, TanhGaussian};
use crate::matmul::{MatMut, MatRef, Par};
use crate::params::VarBuilder;

/// Turns a batch of force histories `[batch, steps, channels]` into features `[batch, F]`.
#[derive(Debug, Clone)]
pub enum ForceEncoder {
    /// LSTM over the history, then `force_proj` from the last hidden state ("LSTM/MLP 16/3").
    Lstm {
        /// The recurrent layer.
        lstm: Lstm,
        /// The linear layer to the features.
        proj: Linear,
        /// History length.
        steps: usize,
    },
    /// The last sample of the history as it is (LAC w/o LSTM).
    LastSample {
        /// Channels per sample.
        channels: usize,
        /// History length.
        steps: usize,
    },
}

/// What an encoder's forward keeps for its backward.
#[derive(Debug, Clone)]
pub struct EncoderCache {
    lstm: Option<LstmCache>,
    dh: Vec<f32>,
}

impl ForceEncoder {
    /// Registers the encoder's parameters (`lstm.*`, `force_proj.*`) under `vb`.
    pub fn new(vb: &mut VarBuilder<'_>, spaces: &Spaces, params: &LearnerParams) -> Self {
        let (steps, channels) = (spaces.force_steps, spaces.force_channels);
        match params.encoder {
            EncoderKind::Lstm => {
                let lstm = Lstm::new(&mut vb.pp("lstm"), channels, params.lstm_hidden);
                let proj = Linear::new(
                    &mut vb.pp("force_proj"),
                    params.lstm_hidden,
                    params.force_features,
                );
                ForceEncoder::Lstm { lstm, proj, steps }
            }
            EncoderKind::LastSample => ForceEncoder::LastSample { channels, steps },
        }
    }

    /// Width of the features.
    pub fn features(&self) -> usize {
        match self {
            ForceEncoder::Lstm { proj, .. } => proj.out_dim(),
            ForceEncoder::LastSample { channels, .. } => *channels,
        }
    }

    /// A cache for up to `batch` histories.
    pub fn cache(&self, batch: usize) -> EncoderCache {
        match self {
            ForceEncoder::Lstm { lstm, steps, .. } => EncoderCache {
                lstm: Some(lstm.cache(batch, *steps)),
                dh: vec![0.0; batch * lstm.hidden()],
            },
            ForceEncoder::LastSample { .. } => EncoderCache {
                lstm: None,
                dh: Vec::new(),
            },
        }
    }

    /// Features of `batch` histories `forces` into `out: [batch, F]` (usually columns of an MLP
    /// input).
    pub fn forward(
        &self,
        p: &[f32],
        forces: &[f32],
        batch: usize,
        cache: &mut EncoderCache,
        mut out: MatMut<'_>,
        par: Par,
    ) {
        match self {
            ForceEncoder::Lstm { lstm, proj, .. } => {
                let lstm_cache = cache.lstm.as_mut().expect("an LSTM encoder's cache");
                let h = lstm.forward_seq(p, forces, batch, lstm_cache);
                proj.forward(p, MatRef::new(h, batch, lstm.hidden()), out, par);
            }
            ForceEncoder::LastSample { channels, steps } => {
                let (c_n, row) = (*channels, steps * channels);
                let last = MatRef::strided(&forces[(steps - 1) * c_n..], batch, c_n, row, 1);
                for b in 0..batch {
                    for c in 0..c_n {
                        out.set(b, c, last.at(b, c));
                    }
                }
            }
        }
    }

    /// Parameter gradients from the feature gradient `dfeat: [batch, F]` of the last forward.
    pub fn backward(
        &self,
        p: &[f32],
        g: &mut [f32],
        cache: &mut EncoderCache,
        dfeat: &[f32],
        batch: usize,
        par: Par,
    ) {
        if let ForceEncoder::Lstm { lstm, proj, .. } = self {
            let lstm_cache = cache.lstm.as_mut().expect("an LSTM encoder's cache");
            let hidden = lstm.hidden();
            let h = MatRef::new(lstm_cache.h_last(batch), batch, hidden);
            let dfeat = MatRef::new(dfeat, batch, proj.out_dim());
            proj.backward_params(g, h, dfeat, par);
            let dh = &mut cache.dh[..batch * hidden];
            proj.backward_input(p, dfeat, 0, MatMut::new(dh, batch, hidden), false, par);
            lstm.backward_seq(p, g, lstm_cache, dh, batch, par);
        }
    }

    /// Whether the encoder has parameters (and so a backward worth running).
    pub fn learns(&self) -> bool {
        matches!(self, ForceEncoder::Lstm { .. })
    }
}

/// How the actor turns its head outputs into actions.
#[derive(Debug, Clone, Copy)]
pub enum ActorMode<'a> {
    /// `a = tanh(μ + σ ε)` with this noise `ε: [batch, action]`, and its log-density (SAC).
    Sample(&'a [f32]),
    /// `a = tanh(μ)`: TD3, and evaluation of either.
    Mean,
}

/// Encoder + MLP trunk + heads: the policy network.
#[derive(Debug, Clone)]
pub struct Actor {
    motion_dim: usize,
    action_dim: usize,
    encoder: ForceEncoder,
    trunk: Mlp,
    mu: Linear,
    log_std: Option<Linear>,
    head: TanhGaussian,
}

/// Buffers of an actor pass for up to `batch` rows.
#[derive(Debug, Clone)]
pub struct ActorCache {
    batch: usize,
    x0: Vec<f32>,
    enc: EncoderCache,
    trunk: MlpCache,
    mu: Vec<f32>,
    log_std: Vec<f32>,
    /// A head's output feature-major, before it is laid out batch-major in `mu` or `log_std`.
    head_fm: Vec<f32>,
    squash: SquashCache,
    sampled: bool,
    /// The actions of the last forward, `[batch, action]`.
    pub action: Vec<f32>,
    /// Their log-densities (after a [`ActorMode::Sample`] forward), `[batch]`.
    pub logp: Vec<f32>,
    dmu: Vec<f32>,
    dls: Vec<f32>,
    dhid: Vec<f32>,
    dfeat: Vec<f32>,
}

impl Actor {
    /// Registers the actor under `vb` (conventionally `actor`): with a `log_std` head when
    /// `stochastic` (SAC), without (TD3).
    pub fn new(
        vb: &mut VarBuilder<'_>,
        spaces: &Spaces,
        params: &LearnerParams,
        stochastic: bool,
    ) -> Self {
        let encoder = ForceEncoder::new(vb, spaces, params);
        let mut dims = vec![spaces.motion_dim + encoder.features()];
        dims.extend(&params.actor_hidden);
        let trunk = Mlp::new(&mut vb.pp("mlp"), &dims, true);
        let last = trunk.out_dim();
        let mu = Linear::new(&mut vb.pp("mu"), last, spaces.action_dim);
        let log_std =
            stochastic.then(|| Linear::new(&mut vb.pp("log_std"), last, spaces.action_dim));
        Self {
            motion_dim: spaces.motion_dim,
            action_dim: spaces.action_dim,
            encoder,
            trunk,
            mu,
            log_std,
            head: TanhGaussian::new(spaces.action_dim),
        }
    }

    /// Action width.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Whether the actor has a `log_std` head (SAC).
    pub fn stochastic(&self) -> bool {
        self.log_std.is_some()
    }

    /// Buffers for up to `batch` rows.
    pub fn cache(&self, batch: usize) -> ActorCache {
        let a = self.action_dim;
        ActorCache {
            batch,
            x0: vec![0.0; batch * self.trunk.in_dim()],
            enc: self.encoder.cache(batch),
            trunk: self.trunk.cache(batch),
            mu: vec![0.0; batch * a],
            log_std: vec![0.0; batch * a],
            head_fm: vec![0.0; batch * a],
            squash: self.head.cache(batch),
            sampled: false,
            action: vec![0.0; batch * a],
            logp: vec![0.0; batch],
            dmu: vec![0.0; batch * a],
            dls: vec![0.0; batch * a],
            dhid: vec![0.0; batch * self.trunk.out_dim()],
            dfeat: vec![0.0; batch * self.encoder.features()],
        }
    }

    /// Actions for `batch` rows of `motion: [batch, M]` and `forces: [batch, T·C]`, into
    /// `cache.action` (and `cache.logp` when sampling).
    ///
    /// # Panics
    /// If the batch exceeds the cache's, or sampling is asked of a deterministic actor.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        p: &[f32],
        motion: &[f32],
        forces: &[f32],
        batch: usize,
        mode: ActorMode<'_>,
        cache: &mut ActorCache,
        par: Par,
    ) {
        assert!(
            batch <= cache.batch,
            "batch {batch} > cache {}",
            cache.batch
        );
        let (m, d, a) = (self.motion_dim, self.trunk.in_dim(), self.action_dim);
        let x0 = &mut cache.x0[..batch * d];
        for (row, src) in x0.chunks_exact_mut(d).zip(motion.chunks_exact(m)) {
            row[..m].copy_from_slice(src);
        }
        let f = self.encoder.features();
        let feat = MatMut::strided(&mut x0[m..], batch, f, d, 1);
        self.encoder
            .forward(p, forces, batch, &mut cache.enc, feat, par);
        let hid = self
            .trunk
            .forward(p, MatRef::new(x0, batch, d), &mut cache.trunk, par);
        let n = batch * a;
        head_forward(&self.mu, p, hid, &mut cache.head_fm, &mut cache.mu, par);
        match mode {
            ActorMode::Sample(eps) => {
                let log_std = self
                    .log_std
                    .as_ref()
                    .expect("sampling needs a log_std head");
                head_forward(log_std, p, hid, &mut cache.head_fm, &mut cache.log_std, par);
                self.head.sample(
                    &cache.mu[..n],
                    &cache.log_std[..n],
                    &eps[..n],
                    &mut cache.squash,
                    &mut cache.action[..n],
                    &mut cache.logp[..batch],
                );
                cache.sampled = true;
            }
            ActorMode::Mean => {
                squash(&cache.mu[..n], &mut cache.action[..n]);
                cache.sampled = false;
            }
        }
    }

    /// Parameter gradients into `g` from the gradient `da: [batch, action]` of the last
    /// forward's actions and, after a sampling forward, `dlogp: [batch]` of their log-densities.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        p: &[f32],
        g: &mut [f32],
        cache: &mut ActorCache,
        da: &[f32],
        dlogp: Option<&[f32]>,
        batch: usize,
        par: Par,
    ) {
        let (m, d, a) = (self.motion_dim, self.trunk.in_dim(), self.action_dim);
        let n = batch * a;
        let hidden = self.trunk.out_dim();
        // Feature-major, as the trunk keeps its activations.
        let mut dhid = MatMut::strided(&mut cache.dhid[..batch * hidden], batch, hidden, 1, batch);
        if cache.sampled {
            let dlogp = dlogp.expect("a sampled forward's backward needs dlogp");
            self.head.backward(
                &cache.squash,
                &da[..n],
                &dlogp[..batch],
                &mut cache.dmu[..n],
                &mut cache.dls[..n],
            );
        } else {
            squash_backward(&cache.action[..n], &da[..n], &mut cache.dmu[..n]);
            cache.dls[..n].fill(0.0);
        }
        let hid = cache.trunk.output();
        let dmu = MatRef::new(&cache.dmu[..n], batch, a);
        let dls = MatRef::new(&cache.dls[..n], batch, a);
        self.mu.backward_params(g, hid, dmu, par);
        self.mu.backward_input(p, dmu, 0, dhid.rb_mut(), false, par);
        if let Some(log_std) = &self.log_std {
            log_std.backward_params(g, hid, dls, par);
            if cache.sampled {
                log_std.backward_input(p, dls, 0, dhid, true, par);
            }
        }
        let f = self.encoder.features();
        let dfeat = self
            .encoder
            .learns()
            .then(|| (m, MatMut::new(&mut cache.dfeat[..batch * f], batch, f)));
        let x0 = MatRef::new(&cache.x0[..batch * d], batch, d);
        let dhid = MatRef::strided(&cache.dhid[..batch * hidden], batch, hidden, 1, batch);
        self.trunk.backward(
            p,
            g,
            x0,
            &mut cache.trunk,
            dhid,
            dfeat,
            ParamGrads::Yes,
            par,
        );
        let dfeat = &cache.dfeat[..batch * f];
        self.encoder
            .backward(p, g, &mut cache.enc, dfeat, batch, par);
    }
}

/// A head's output `[batch, out]` for the trunk's feature-major `hid`, batch-major into `out`:
/// computed feature-major into `scratch` first, where `gemm` runs its full-height kernel over
/// the batch instead of a padded one over the few outputs.
fn head_forward(
    head: &Linear,
    p: &[f32],
    hid: MatRef<'_>,
    scratch: &mut [f32],
    out: &mut [f32],
    par: Par,
) {
    let (batch, a) = (hid.rows(), head.out_dim());
    let n = batch * a;
    head.forward(
        p,
        hid,
        MatMut::strided(&mut scratch[..n], batch, a, 1, batch),
        par,
    );
    MatMut::new(&mut out[..n], batch, a).copy_from(MatRef::strided(
        &scratch[..n],
        batch,
        a,
        1,
        batch,
    ));
}

/// Encoder + MLP from `[motion, features, action]` to one value: a Q network.
#[derive(Debug, Clone)]
pub struct Critic {
    motion_dim: usize,
    action_dim: usize,
    encoder: ForceEncoder,
    mlp: Mlp,
}

/// Buffers of a critic pass for up to `batch` rows.
#[derive(Debug, Clone)]
pub struct CriticCache {
    batch: usize,
    x0: Vec<f32>,
    enc: EncoderCache,
    mlp: MlpCache,
    dfeat: Vec<f32>,
    /// The gradient of the action input after [`Critic::backward_action`], `[batch, action]`.
    pub daction: Vec<f32>,
}

impl Critic {
    /// Registers a critic under `vb` (conventionally `critic1`, `critic2`).
    pub fn new(vb: &mut VarBuilder<'_>, spaces: &Spaces, params: &LearnerParams) -> Self {
        let encoder = ForceEncoder::new(vb, spaces, params);
        let mut dims = vec![spaces.motion_dim + encoder.features() + spaces.action_dim];
        dims.extend(&params.critic_hidden);
        dims.push(1);
        let mlp = Mlp::new(&mut vb.pp("mlp"), &dims, false);
        Self {
            motion_dim: spaces.motion_dim,
            action_dim: spaces.action_dim,
            encoder,
            mlp,
        }
    }

    /// Buffers for up to `batch` rows.
    pub fn cache(&self, batch: usize) -> CriticCache {
        CriticCache {
            batch,
            x0: vec![0.0; batch * self.mlp.in_dim()],
            enc: self.encoder.cache(batch),
            mlp: self.mlp.cache(batch),
            dfeat: vec![0.0; batch * self.encoder.features()],
            daction: vec![0.0; batch * self.action_dim],
        }
    }

    /// Q values `[batch]` of `batch` rows of motion, forces and actions.
    ///
    /// # Panics
    /// If the batch exceeds the cache's.
    #[allow(clippy::too_many_arguments)]
    pub fn forward<'c>(
        &self,
        p: &[f32],
        motion: &[f32],
        forces: &[f32],
        action: &[f32],
        batch: usize,
        cache: &'c mut CriticCache,
        par: Par,
    ) -> &'c [f32] {
        assert!(
            batch <= cache.batch,
            "batch {batch} > cache {}",
            cache.batch
        );
        let (m, d, a) = (self.motion_dim, self.mlp.in_dim(), self.action_dim);
        let f = self.encoder.features();
        let x0 = &mut cache.x0[..batch * d];
        for ((row, mo), ac) in x0
            .chunks_exact_mut(d)
            .zip(motion.chunks_exact(m))
            .zip(action.chunks_exact(a))
        {
            row[..m].copy_from_slice(mo);
            row[m + f..].copy_from_slice(ac);
        }
        let feat = MatMut::strided(&mut x0[m..], batch, f, d, 1);
        self.encoder
            .forward(p, forces, batch, &mut cache.enc, feat, par);
        self.mlp
            .forward(p, MatRef::new(x0, batch, d), &mut cache.mlp, par);
        cache.mlp.output_values()
    }

    /// Parameter gradients (MLP and encoder) into `g` from `dq: [batch]` for the last forward.
    pub fn backward_params(
        &self,
        p: &[f32],
        g: &mut [f32],
        cache: &mut CriticCache,
        dq: &[f32],
        batch: usize,
        par: Par,
    ) {
        let (m, d, f) = (self.motion_dim, self.mlp.in_dim(), self.encoder.features());
        let dfeat = self
            .encoder
            .learns()
            .then(|| (m, MatMut::new(&mut cache.dfeat[..batch * f], batch, f)));
        let x0 = MatRef::new(&cache.x0[..batch * d], batch, d);
        self.mlp.backward(
            p,
            g,
            x0,
            &mut cache.mlp,
            MatRef::new(&dq[..batch], batch, 1),
            dfeat,
            ParamGrads::Yes,
            par,
        );
        let dfeat = &cache.dfeat[..batch * f];
        self.encoder
            .backward(p, g, &mut cache.enc, dfeat, batch, par);
    }

    /// The gradient of the action input for the rows `rows` of the last forward, from their
    /// `dq: [rows.len()]`, into the first `rows.len()` rows of `cache.daction` in the order of
    /// `rows`: [`backward_action`](Self::backward_action) for a subset, at its cost.
    pub fn backward_action_rows(
        &self,
        p: &[f32],
        cache: &mut CriticCache,
        rows: &[usize],
        dq: &[f32],
        par: Par,
    ) {
        let (d, a, k) = (self.mlp.in_dim(), self.action_dim, rows.len());
        let dact = MatMut::new(&mut cache.daction[..k * a], k, a);
        let dq = MatRef::new(&dq[..k], k, 1);
        self.mlp
            .backward_input_rows(p, &mut cache.mlp, rows, dq, d - a, dact, par);
    }

    /// The gradient of the action input from `dq: [batch]` for the last forward, into
    /// `cache.daction` (no parameter gradients: the actor's update).
    pub fn backward_action(
        &self,
        p: &[f32],
        cache: &mut CriticCache,
        dq: &[f32],
        batch: usize,
        par: Par,
    ) {
        let (d, a) = (self.mlp.in_dim(), self.action_dim);
        let first = d - a;
        let x0 = MatRef::new(&cache.x0[..batch * d], batch, d);
        let dact = MatMut::new(&mut cache.daction[..batch * a], batch, a);
        self.mlp.backward(
            p,
            &mut [],
            x0,
            &mut cache.mlp,
            MatRef::new(&dq[..batch], batch, 1),
            Some((first, dact)),
            ParamGrads::No,
            par,
        );
    }
}
