//! The learner: the networks, their optimisers and the SAC and TD3 updates (Algorithm 1, lines
//! 22-27).
//!
//! A SAC update, Haarnoja et al. 2018 as Stable-Baselines3 and Spinning Up write it:
//! 1. critics: `y = r + γ (1 - d) (min_i Q'_i(s', a') - α log π(a'|s'))` with `a' ~ π(·|s')`;
//!    loss `Σ_i mean((Q_i(s, a) - y)²)`; one Adam step;
//! 2. actor, against the updated critics: `mean(α log π(ã|s) - min_i Q_i(s, ã))`, `ã ~ π(·|s)`
//!    reparameterised; one Adam step;
//! 3. α (if tuned): loss `-mean(log α · (log π(ã|s) + H̄))`, H̄ = `-action_dim` by default;
//! 4. targets: `θ' ← ρ θ' + (1 - ρ) θ` with ρ the Polyak factor.
//!
//! α in steps 1 and 2 is the value before step 3. A TD3 update (Fujimoto et al. 2018): critics
//! against `y = r + γ (1 - d) min_i Q'_i(s', clip(μ'(s') + clip(σ ε, ±c), ±1))`; every
//! `policy_delay`-th update, the actor on `-mean(Q_1(s, μ(s)))` and all targets (actor too).
//!
//! Before each Adam step the loss and every gradient are checked: a NaN or infinity stops the
//! update with an error naming the tensor, and that step is not applied.

use controller::task::Spaces;

use crate::config::{Algorithm, LearnerParams};
use crate::error::LearnerError;
use crate::layers::{Adam, AdamState};
use crate::matmul::Par;
use crate::nets::{Actor, ActorCache, ActorMode, Critic, CriticCache};
use crate::params::ParamStore;
use crate::replay::Batch;
use crate::rng::Rng;
use crate::simd;

/// What one update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateReport {
    /// Critic loss `Σ_i mean((Q_i - y)²)`.
    pub critic_loss: f64,
    /// Actor loss, if the actor was updated.
    pub actor_loss: Option<f64>,
    /// α loss, if α was tuned.
    pub alpha_loss: Option<f64>,
    /// α used by this update (SAC; 0 for TD3).
    pub alpha: f64,
    /// Mean of `-log π(ã|s)` over the batch (SAC; 0 for TD3).
    pub entropy: f64,
    /// Mean of `Q_1(s, a)` over the batch.
    pub q_mean: f64,
}

/// Buffers of one update, allocated once for the batch size.
#[derive(Debug, Clone)]
struct Workspace {
    actor: ActorCache,
    critics: [CriticCache; 2],
    eps: Vec<f32>,
    eps_next: Vec<f32>,
    next_action: Vec<f32>,
    next_logp: Vec<f32>,
    target_q: [Vec<f32>; 2],
    y: Vec<f32>,
    dq: [Vec<f32>; 2],
    /// The actor step's rows per critic: those where it is the smaller (ties in both).
    min_rows: [Vec<usize>; 2],
    da: Vec<f32>,
    dlogp: Vec<f32>,
}

/// The networks, their optimiser states and the update counter of one training run.
#[derive(Debug, Clone)]
pub struct Learner {
    params: LearnerParams,
    spaces: Spaces,
    actor: Actor,
    critics: [Critic; 2],
    pub(crate) actor_p: ParamStore,
    pub(crate) critic_p: ParamStore,
    pub(crate) critic_target: ParamStore,
    pub(crate) actor_target: Option<ParamStore>,
    actor_g: Vec<f32>,
    critic_g: Vec<f32>,
    pub(crate) log_alpha: f32,
    pub(crate) actor_opt: AdamState,
    pub(crate) critic_opt: AdamState,
    pub(crate) alpha_opt: AdamState,
    pub(crate) rng: Rng,
    pub(crate) updates: u64,
    /// Where each critic's parameters lie in the critic stores (each critic addresses its own
    /// part from zero).
    critic_parts: [std::ops::Range<usize>; 2],
    ws: Workspace,
}

/// Runs `a` and `b`, on two threads of rayon's pool when `parallel`.
fn join2<A: Send, B: Send>(
    parallel: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if parallel {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
}

/// An error naming the `which` loss if `loss` is not finite.
fn check(loss: f64, which: &'static str, update: u64) -> Result<(), LearnerError> {
    if loss.is_finite() {
        Ok(())
    } else {
        Err(LearnerError::NonFiniteLoss {
            loss: which,
            value: loss,
            update,
        })
    }
}

/// An error naming the first parameter of `store` whose gradient is not finite.
fn check_grads(grads: &[f32], store: &ParamStore, update: u64) -> Result<(), LearnerError> {
    if simd::all_finite(grads) {
        return Ok(());
    }
    let parameter = store
        .infos()
        .iter()
        .find(|i| !simd::all_finite(i.slot.of(grads)))
        .map_or_else(String::new, |i| i.name.clone());
    Err(LearnerError::NonFiniteGradient { parameter, update })
}

/// An error naming the first parameter of `store` holding a non-finite value, unless the
/// optimiser step that wrote them found them all `finite`.
fn check_weights(finite: bool, store: &ParamStore, update: u64) -> Result<(), LearnerError> {
    if finite {
        return Ok(());
    }
    match store.first_non_finite() {
        None => Ok(()),
        Some(name) => Err(LearnerError::NonFiniteWeight {
            parameter: name.to_owned(),
            update,
        }),
    }
}

impl Learner {
    /// Fresh networks for `spaces`, initialised from `seed` (PyTorch's default initialisation
    /// scheme, drawn from this crate's generator), targets equal to their online networks.
    pub fn new(params: &LearnerParams, spaces: Spaces, seed: u64) -> Result<Self, LearnerError> {
        params.validate()?;
        for (what, v) in [
            ("spaces.motion_dim", spaces.motion_dim),
            ("spaces.force_steps", spaces.force_steps),
            ("spaces.force_channels", spaces.force_channels),
            ("spaces.action_dim", spaces.action_dim),
        ] {
            if v == 0 {
                return Err(LearnerError::InvalidParams {
                    key: what,
                    reason: "must be at least 1".into(),
                });
            }
        }
        let mut rng = Rng::seed_from(seed);
        let mut init = rng.fork();
        let stochastic = params.algorithm == Algorithm::Sac;
        let mut actor_p = ParamStore::new();
        let actor = Actor::new(
            &mut actor_p.builder("actor", &mut init),
            &spaces,
            params,
            stochastic,
        );
        if let Some(log_std) = params.residual_init {
            residual_init(&mut actor_p, log_std as f32);
        }
        let (mut c1, mut c2) = (ParamStore::new(), ParamStore::new());
        let critics = [
            Critic::new(&mut c1.builder("critic1", &mut init), &spaces, params),
            Critic::new(&mut c2.builder("critic2", &mut init), &spaces, params),
        ];
        let critic_parts = [0..c1.len(), c1.len()..c1.len() + c2.len()];
        let critic_p = c1.concat(&c2);
        let critic_target = critic_p
            .renamed("critic1.", "critic1_target.")
            .renamed("critic2.", "critic2_target.");
        let actor_target = (params.algorithm == Algorithm::Td3)
            .then(|| actor_p.renamed("actor.", "actor_target."));
        let b = params.batch_size;
        let a = spaces.action_dim;
        let ws = Workspace {
            actor: actor.cache(b),
            critics: [critics[0].cache(b), critics[1].cache(b)],
            eps: vec![0.0; b * a],
            eps_next: vec![0.0; b * a],
            next_action: vec![0.0; b * a],
            next_logp: vec![0.0; b],
            target_q: [vec![0.0; b], vec![0.0; b]],
            y: vec![0.0; b],
            dq: [vec![0.0; b], vec![0.0; b]],
            min_rows: [vec![0; b], vec![0; b]],
            da: vec![0.0; b * a],
            dlogp: vec![0.0; b],
        };
        Ok(Self {
            params: params.clone(),
            spaces,
            actor_g: vec![0.0; actor_p.len()],
            critic_g: vec![0.0; critic_p.len()],
            actor_opt: AdamState::new(actor_p.len()),
            critic_opt: AdamState::new(critic_p.len()),
            alpha_opt: AdamState::new(1),
            log_alpha: (params.initial_alpha as f32).ln(),
            actor,
            critics,
            actor_p,
            critic_p,
            critic_target,
            actor_target,
            rng,
            updates: 0,
            critic_parts,
            ws,
        })
    }

    /// Sets every online parameter (actor, critics) by `init(name, shape, values)` and copies
    /// the online networks into their targets, as a fresh learner has them. For initialisation
    /// schemes of one's own, and for references that fill weights by formula.
    pub fn reinit(&mut self, mut init: impl FnMut(&str, &[usize], &mut [f32])) {
        for store in [&mut self.actor_p, &mut self.critic_p] {
            let infos = store.infos().to_vec();
            for info in infos {
                init(&info.name, &info.shape, info.slot.of_mut(store.data_mut()));
            }
        }
        self.critic_target
            .data_mut()
            .copy_from_slice(self.critic_p.data());
        if let Some(target) = self.actor_target.as_mut() {
            target.data_mut().copy_from_slice(self.actor_p.data());
        }
    }

    /// The hyperparameters.
    pub fn params(&self) -> &LearnerParams {
        &self.params
    }

    /// The observation and action shapes.
    pub fn spaces(&self) -> Spaces {
        self.spaces
    }

    /// Updates done.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The actor network (its layout; the values are in [`actor_params`](Self::actor_params)).
    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    /// The actor's parameters (`actor.*`).
    pub fn actor_params(&self) -> &ParamStore {
        &self.actor_p
    }

    /// Both critics' parameters (`critic1.*`, `critic2.*`).
    pub fn critic_params(&self) -> &ParamStore {
        &self.critic_p
    }

    /// The target critics' parameters (`critic1_target.*`, `critic2_target.*`).
    pub fn critic_target_params(&self) -> &ParamStore {
        &self.critic_target
    }

    /// The target actor's parameters (`actor_target.*`, TD3 only).
    pub fn actor_target_params(&self) -> Option<&ParamStore> {
        self.actor_target.as_ref()
    }

    /// The actor's gradient from the last update that updated the actor, laid out like
    /// [`actor_params`](Self::actor_params).
    pub fn actor_grads(&self) -> &[f32] {
        &self.actor_g
    }

    /// Both critics' gradient from the last update, laid out like
    /// [`critic_params`](Self::critic_params).
    pub fn critic_grads(&self) -> &[f32] {
        &self.critic_g
    }

    /// The entropy temperature α.
    pub fn alpha(&self) -> f64 {
        if self.params.auto_entropy {
            f64::from(self.log_alpha.exp())
        } else {
            self.params.initial_alpha
        }
    }

    /// The entropy target H̄ of the α tuning.
    pub fn target_entropy(&self) -> f64 {
        self.params
            .target_entropy
            .unwrap_or(-(self.spaces.action_dim as f64))
    }

    /// The generator that draws the update noise (and, in [`crate::Trainer`], the minibatches).
    pub fn rng_mut(&mut self) -> &mut Rng {
        &mut self.rng
    }

    /// Whether the two critics run on two threads.
    fn parallel(&self) -> bool {
        self.params.threads > 1
    }

    /// One update on `batch` (of `batch_size` rows), drawing the policy noise from the
    /// learner's generator.
    ///
    /// # Errors
    /// A non-finite loss, gradient or weight; the step that found it was not applied (earlier
    /// steps of the same update were: discard the learner and resume from a checkpoint).
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateReport, LearnerError> {
        let n = batch.len() * self.spaces.action_dim;
        let (mut eps_next, mut eps) = (
            std::mem::take(&mut self.ws.eps_next),
            std::mem::take(&mut self.ws.eps),
        );
        self.rng.fill_normal(&mut eps_next[..n]);
        if self.params.algorithm == Algorithm::Sac {
            self.rng.fill_normal(&mut eps[..n]);
        }
        let report = self.update_with_noise(batch, &eps_next[..n], &eps[..n]);
        self.ws.eps_next = eps_next;
        self.ws.eps = eps;
        report
    }

    /// One update with given noise: `eps_next` for the next actions (SAC's sample, TD3's
    /// smoothing noise before scaling) and `eps` for the actor's sample (SAC; ignored by TD3),
    /// each `[batch, action]` standard normal. What [`update`](Self::update) does after drawing
    /// them; public so that references can reproduce an update exactly.
    ///
    /// # Errors
    /// As [`update`](Self::update).
    ///
    /// # Panics
    /// If the batch size differs from `batch_size` or the noise is too short.
    pub fn update_with_noise(
        &mut self,
        batch: &Batch,
        eps_next: &[f32],
        eps: &[f32],
    ) -> Result<UpdateReport, LearnerError> {
        assert_eq!(batch.len(), self.params.batch_size, "batch size");
        match self.params.algorithm {
            Algorithm::Sac => self.sac(batch, eps_next, eps),
            Algorithm::Td3 => self.td3(batch, eps_next),
        }
    }

    /// Critic targets `y` into the workspace, given next actions already in `ws.next_action`
    /// and the entropy term `α log π(a'|s')` (zero for TD3).
    fn targets(&mut self, batch: &Batch, alpha_logp: bool, alpha: f32) {
        let b = batch.len();
        let [r1, r2] = self.critic_parts.clone();
        let data = self.critic_target.data();
        let [c1, c2] = &self.critics;
        let [w1, w2] = &mut self.ws.critics;
        let [q1, q2] = &mut self.ws.target_q;
        let next = &self.ws.next_action;
        let (nm, nf) = (&batch.next_motion, &batch.next_forces);
        join2(
            self.params.threads > 1,
            || q1[..b].copy_from_slice(c1.forward(&data[r1], nm, nf, next, b, w1, Par::SEQ)),
            || q2[..b].copy_from_slice(c2.forward(&data[r2], nm, nf, next, b, w2, Par::SEQ)),
        );
        let gamma = self.params.gamma as f32;
        for j in 0..b {
            let mut v = self.ws.target_q[0][j].min(self.ws.target_q[1][j]);
            if alpha_logp {
                v -= alpha * self.ws.next_logp[j];
            }
            self.ws.y[j] = batch.reward[j] + gamma * (1.0 - batch.done[j]) * v;
        }
    }

    /// The critic step against the targets in the workspace; returns (loss, mean Q_1).
    fn critic_step(&mut self, batch: &Batch) -> Result<(f64, f64), LearnerError> {
        let b = batch.len();
        let parallel = self.parallel();
        let [r1, r2] = self.critic_parts.clone();
        self.critic_forward(batch, &batch.action, false);
        let mut loss = 0.0f64;
        let mut q_mean = 0.0f64;
        for i in 0..2 {
            let q = &self.ws.target_q[i];
            let mut sq = 0.0f64;
            for ((&qj, &y), dq) in q[..b].iter().zip(&self.ws.y).zip(&mut self.ws.dq[i]) {
                let e = qj - y;
                sq += f64::from(e) * f64::from(e);
                *dq = 2.0 * e / b as f32;
                if i == 0 {
                    q_mean += f64::from(qj);
                }
            }
            loss += sq / b as f64;
        }
        check(loss, "critic", self.updates)?;
        let data = self.critic_p.data();
        let (g1, g2) = self.critic_g.split_at_mut(r2.start);
        let [c1, c2] = &self.critics;
        let [w1, w2] = &mut self.ws.critics;
        let [d1, d2] = &self.ws.dq;
        join2(
            parallel,
            || c1.backward_params(&data[r1], g1, w1, d1, b, Par::SEQ),
            || c2.backward_params(&data[r2], g2, w2, d2, b, Par::SEQ),
        );
        check_grads(&self.critic_g, &self.critic_p, self.updates)?;
        let opt = Adam::with_lr(self.params.critic_lr);
        let finite = self
            .critic_opt
            .step(&opt, self.critic_p.data_mut(), &self.critic_g);
        check_weights(finite, &self.critic_p, self.updates)?;
        Ok((loss, q_mean / b as f64))
    }

    /// Both online critics on `(s, action)` of the batch, Q values into `ws.target_q`
    /// (`action` is the batch's or, with `actor_action`, the actor's last actions).
    fn critic_forward(&mut self, batch: &Batch, action: &[f32], actor_action: bool) {
        let b = batch.len();
        let [r1, r2] = self.critic_parts.clone();
        let data = self.critic_p.data();
        let [c1, c2] = &self.critics;
        let [w1, w2] = &mut self.ws.critics;
        let [q1, q2] = &mut self.ws.target_q;
        let action = if actor_action {
            &self.ws.actor.action[..]
        } else {
            action
        };
        let (m, f) = (&batch.motion, &batch.forces);
        join2(
            self.params.threads > 1,
            || q1[..b].copy_from_slice(c1.forward(&data[r1], m, f, action, b, w1, Par::SEQ)),
            || q2[..b].copy_from_slice(c2.forward(&data[r2], m, f, action, b, w2, Par::SEQ)),
        );
    }

    fn sac(
        &mut self,
        batch: &Batch,
        eps_next: &[f32],
        eps: &[f32],
    ) -> Result<UpdateReport, LearnerError> {
        let b = batch.len();
        let par = Par::SEQ;
        let alpha = self.alpha() as f32;
        self.actor.forward(
            self.actor_p.data(),
            &batch.next_motion,
            &batch.next_forces,
            b,
            ActorMode::Sample(eps_next),
            &mut self.ws.actor,
            par,
        );
        let n = b * self.spaces.action_dim;
        self.ws.next_action[..n].copy_from_slice(&self.ws.actor.action[..n]);
        self.ws.next_logp[..b].copy_from_slice(&self.ws.actor.logp[..b]);
        self.targets(batch, true, alpha);
        let (critic_loss, q_mean) = self.critic_step(batch)?;
        if self.updates < self.params.critic_burn_in {
            return Ok(self.critic_only(critic_loss, q_mean, alpha));
        }

        // Actor, against the updated critics.
        self.actor.forward(
            self.actor_p.data(),
            &batch.motion,
            &batch.forces,
            b,
            ActorMode::Sample(eps),
            &mut self.ws.actor,
            par,
        );
        self.critic_forward(batch, &[], true);
        let mut actor_loss = 0.0f64;
        let mut logp_sum = 0.0f64;
        let inv_b = 1.0 / b as f32;
        let mut counts = [0usize; 2];
        for j in 0..b {
            let (q1, q2) = (self.ws.target_q[0][j], self.ws.target_q[1][j]);
            let logp = self.ws.actor.logp[j];
            actor_loss += f64::from(alpha * logp - q1.min(q2));
            logp_sum += f64::from(logp);
            // d/dQ_i of -min(Q1, Q2): to the smaller one; split evenly on a tie (as torch.min).
            // A critic is differentiated on the rows it has a gradient from, about half each.
            let to = match q1.partial_cmp(&q2) {
                Some(std::cmp::Ordering::Less) => [Some(-inv_b), None],
                Some(std::cmp::Ordering::Greater) => [None, Some(-inv_b)],
                _ => [Some(-0.5 * inv_b); 2],
            };
            for (i, d) in to.into_iter().enumerate() {
                if let Some(d) = d {
                    self.ws.min_rows[i][counts[i]] = j;
                    self.ws.dq[i][counts[i]] = d;
                    counts[i] += 1;
                }
            }
            self.ws.dlogp[j] = alpha * inv_b;
        }
        actor_loss /= b as f64;
        let logp_mean = logp_sum / b as f64;
        check(actor_loss, "actor", self.updates)?;
        self.min_critic_action_grad(b, counts);
        self.actor.backward(
            self.actor_p.data(),
            &mut self.actor_g,
            &mut self.ws.actor,
            &self.ws.da,
            Some(&self.ws.dlogp),
            b,
            par,
        );
        check_grads(&self.actor_g, &self.actor_p, self.updates)?;
        let opt = Adam::with_lr(self.params.actor_lr);
        let finite = self
            .actor_opt
            .step(&opt, self.actor_p.data_mut(), &self.actor_g);
        check_weights(finite, &self.actor_p, self.updates)?;

        // Temperature.
        let alpha_loss = if self.params.auto_entropy {
            let shifted = logp_mean + self.target_entropy();
            let loss = -f64::from(self.log_alpha) * shifted;
            check(loss, "alpha", self.updates)?;
            let grad = [-(shifted as f32)];
            let opt = Adam::with_lr(self.params.alpha_lr);
            let mut la = [self.log_alpha];
            if !self.alpha_opt.step(&opt, &mut la, &grad) {
                return Err(LearnerError::NonFiniteWeight {
                    parameter: "log_alpha".to_owned(),
                    update: self.updates,
                });
            }
            self.log_alpha = la[0];
            Some(loss)
        } else {
            None
        };

        simd::polyak(
            self.critic_target.data_mut(),
            self.critic_p.data(),
            self.params.polyak as f32,
        );
        self.updates += 1;
        Ok(UpdateReport {
            critic_loss,
            actor_loss: Some(actor_loss),
            alpha_loss,
            alpha: f64::from(alpha),
            entropy: -logp_mean,
            q_mean,
        })
    }

    /// The end of an update during the critic's burn-in: the critic targets follow, the actor
    /// and α stay as they are.
    fn critic_only(&mut self, critic_loss: f64, q_mean: f64, alpha: f32) -> UpdateReport {
        simd::polyak(
            self.critic_target.data_mut(),
            self.critic_p.data(),
            self.params.polyak as f32,
        );
        self.updates += 1;
        UpdateReport {
            critic_loss,
            actor_loss: None,
            alpha_loss: None,
            alpha: f64::from(alpha),
            entropy: 0.0,
            q_mean,
        }
    }

    /// The action gradient of `min(Q1, Q2)` into `ws.da`, from each critic's `counts` rows in
    /// `ws.min_rows` and their gradients in `ws.dq`.
    fn min_critic_action_grad(&mut self, b: usize, [k1, k2]: [usize; 2]) {
        let (n, a) = (b * self.spaces.action_dim, self.spaces.action_dim);
        let [r1, r2] = self.critic_parts.clone();
        let data = self.critic_p.data();
        let [c1, c2] = &self.critics;
        let [w1, w2] = &mut self.ws.critics;
        let [d1, d2] = &self.ws.dq;
        let [rows1, rows2] = &self.ws.min_rows;
        join2(
            self.params.threads > 1,
            || c1.backward_action_rows(&data[r1], w1, &rows1[..k1], &d1[..k1], Par::SEQ),
            || c2.backward_action_rows(&data[r2], w2, &rows2[..k2], &d2[..k2], Par::SEQ),
        );
        let da = &mut self.ws.da[..n];
        da.fill(0.0);
        for (w, rows) in [(&*w1, &rows1[..k1]), (&*w2, &rows2[..k2])] {
            for (&r, g) in rows.iter().zip(w.daction.chunks_exact(a)) {
                for (d, &g) in da[r * a..(r + 1) * a].iter_mut().zip(g) {
                    *d += g;
                }
            }
        }
    }

    /// The action gradient of `Q1` (from `ws.dq[0]`) into `ws.da`: TD3's actor step.
    fn critic_action_grad(&mut self, b: usize) {
        let n = b * self.spaces.action_dim;
        let r1 = self.critic_parts[0].clone();
        let data = self.critic_p.data();
        let w1 = &mut self.ws.critics[0];
        self.critics[0].backward_action(&data[r1], w1, &self.ws.dq[0], b, Par::SEQ);
        self.ws.da[..n].copy_from_slice(&w1.daction[..n]);
    }

    fn td3(&mut self, batch: &Batch, eps_next: &[f32]) -> Result<UpdateReport, LearnerError> {
        let b = batch.len();
        let par = Par::SEQ;
        let target = self.actor_target.as_ref().expect("TD3 has a target actor");
        self.actor.forward(
            target.data(),
            &batch.next_motion,
            &batch.next_forces,
            b,
            ActorMode::Mean,
            &mut self.ws.actor,
            par,
        );
        let n = b * self.spaces.action_dim;
        let (sigma, clip) = (
            self.params.td3.policy_noise as f32,
            self.params.td3.noise_clip as f32,
        );
        for ((out, &a), &e) in self.ws.next_action[..n]
            .iter_mut()
            .zip(&self.ws.actor.action[..n])
            .zip(&eps_next[..n])
        {
            *out = (a + (sigma * e).clamp(-clip, clip)).clamp(-1.0, 1.0);
        }
        self.targets(batch, false, 0.0);
        let (critic_loss, q_mean) = self.critic_step(batch)?;
        if self.updates < self.params.critic_burn_in {
            return Ok(self.critic_only(critic_loss, q_mean, 0.0));
        }
        self.updates += 1;
        let mut report = UpdateReport {
            critic_loss,
            actor_loss: None,
            alpha_loss: None,
            alpha: 0.0,
            entropy: 0.0,
            q_mean,
        };
        if !self.updates.is_multiple_of(self.params.td3.policy_delay) {
            return Ok(report);
        }
        self.actor.forward(
            self.actor_p.data(),
            &batch.motion,
            &batch.forces,
            b,
            ActorMode::Mean,
            &mut self.ws.actor,
            par,
        );
        let r1 = self.critic_parts[0].clone();
        let q = self.critics[0].forward(
            &self.critic_p.data()[r1],
            &batch.motion,
            &batch.forces,
            &self.ws.actor.action,
            b,
            &mut self.ws.critics[0],
            Par::SEQ,
        );
        let actor_loss = -q[..b].iter().map(|&v| f64::from(v)).sum::<f64>() / b as f64;
        check(actor_loss, "actor", self.updates - 1)?;
        self.ws.dq[0][..b].fill(-1.0 / b as f32);
        self.critic_action_grad(b);
        self.actor.backward(
            self.actor_p.data(),
            &mut self.actor_g,
            &mut self.ws.actor,
            &self.ws.da,
            None,
            b,
            par,
        );
        check_grads(&self.actor_g, &self.actor_p, self.updates - 1)?;
        let opt = Adam::with_lr(self.params.actor_lr);
        let finite = self
            .actor_opt
            .step(&opt, self.actor_p.data_mut(), &self.actor_g);
        check_weights(finite, &self.actor_p, self.updates - 1)?;
        let rho = self.params.polyak as f32;
        simd::polyak(self.critic_target.data_mut(), self.critic_p.data(), rho);
        let target = self.actor_target.as_mut().expect("TD3 has a target actor");
        simd::polyak(target.data_mut(), self.actor_p.data(), rho);
        report.actor_loss = Some(actor_loss);
        Ok(report)
    }
}

/// Starts the actor as a residual on whatever drives the environment without it: the mean
/// head's weights and biases scaled down 100-fold (the mean action starts within about 0.01 of
/// zero), the log-σ head's weights too, with every bias at `log_std` (every action entry starts
/// with σ = e^log_std before the squash).
fn residual_init(actor: &mut ParamStore, log_std: f32) {
    let infos = actor.infos().to_vec();
    for info in infos {
        let values = info.slot.of_mut(actor.data_mut());
        if info.name.starts_with("actor.mu.") {
            values.iter_mut().for_each(|v| *v *= 0.01);
        } else if info.name == "actor.log_std.weight" {
            values.iter_mut().for_each(|v| *v *= 0.01);
        } else if info.name == "actor.log_std.bias" {
            values.fill(log_std);
        }
    }
}
