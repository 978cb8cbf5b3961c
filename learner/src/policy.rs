//! The policy for one observation at a time: what the simulation actors, the robot bridge and
//! the training loop's exploration run. Its buffers are allocated once, so [`Policy::act`] and
//! [`Policy::explore`] do not allocate.

use std::collections::BTreeMap;
use std::path::Path;

use controller::task::Spaces;

use crate::checkpoint::{architecture, policy_bytes, read_actor, read_policy_bytes};
use crate::config::{Algorithm, LearnerParams};
use crate::error::{CheckpointError, LearnerError};
use crate::learner::Learner;
use crate::matmul::Par;
use crate::nets::{Actor, ActorCache, ActorMode};
use crate::params::ParamStore;
use crate::rng::Rng;

/// Batch-1 buffers of an actor forward, in f32.
#[derive(Debug, Clone)]
struct Inference {
    cache: ActorCache,
    motion: Vec<f32>,
    forces: Vec<f32>,
    eps: Vec<f32>,
}

/// How exploratory an action is.
#[derive(Debug)]
enum Pick<'a> {
    /// `tanh(μ)`.
    Mean,
    /// SAC: a sample of the policy; TD3: `tanh(μ)` plus Gaussian noise of this standard
    /// deviation, clipped to [-1, 1].
    Explore(&'a mut Rng, f64),
}

impl Inference {
    fn new(actor: &Actor, spaces: &Spaces) -> Self {
        Self {
            cache: actor.cache(1),
            motion: vec![0.0; spaces.motion_dim],
            forces: vec![0.0; spaces.force_steps * spaces.force_channels],
            eps: vec![0.0; spaces.action_dim],
        }
    }

    fn run(
        &mut self,
        actor: &Actor,
        p: &[f32],
        motion: &[f64],
        forces: &[f64],
        pick: Pick<'_>,
        out: &mut [f64],
    ) -> Result<(), LearnerError> {
        for (what, expected, found) in [
            ("motion", self.motion.len(), motion.len()),
            ("forces", self.forces.len(), forces.len()),
            ("action", self.eps.len(), out.len()),
        ] {
            if expected != found {
                return Err(LearnerError::Shape {
                    what,
                    expected,
                    found,
                });
            }
        }
        for (d, &s) in self.motion.iter_mut().zip(motion) {
            *d = s as f32;
        }
        for (d, &s) in self.forces.iter_mut().zip(forces) {
            *d = s as f32;
        }
        let mut noise = None;
        let mode = match pick {
            Pick::Explore(rng, _) if actor.stochastic() => {
                rng.fill_normal(&mut self.eps);
                ActorMode::Sample(&self.eps)
            }
            Pick::Explore(rng, std) => {
                noise = Some((rng, std));
                ActorMode::Mean
            }
            Pick::Mean => ActorMode::Mean,
        };
        actor.forward(
            p,
            &self.motion,
            &self.forces,
            1,
            mode,
            &mut self.cache,
            Par::SEQ,
        );
        for (o, &a) in out.iter_mut().zip(&self.cache.action) {
            *o = f64::from(a);
        }
        if let Some((rng, std)) = noise {
            for o in out.iter_mut() {
                *o = (*o + std * rng.normal()).clamp(-1.0, 1.0);
            }
        }
        Ok(())
    }
}

/// A trained actor, owning a copy of its weights.
#[derive(Debug, Clone)]
pub struct Policy {
    actor: Actor,
    store: ParamStore,
    spaces: Spaces,
    algorithm: Algorithm,
    exploration_noise: f64,
    /// The architecture metadata of its files.
    arch: BTreeMap<String, String>,
    inference: Inference,
}

impl Policy {
    /// The learner's current actor.
    pub fn from_learner(learner: &Learner) -> Self {
        let spaces = learner.spaces();
        Self::build(
            learner.actor().clone(),
            learner.actor_params().clone(),
            spaces,
            learner.params(),
        )
    }

    fn build(actor: Actor, store: ParamStore, spaces: Spaces, params: &LearnerParams) -> Self {
        let inference = Inference::new(&actor, &spaces);
        Self {
            actor,
            store,
            spaces,
            algorithm: params.algorithm,
            exploration_noise: params.td3.exploration_noise,
            arch: architecture(params, &spaces),
            inference,
        }
    }

    /// The policy as a safetensors file in memory (format `lac-policy/1`: the `actor.*`
    /// tensors under their PyTorch names and the architecture metadata), as weights messages
    /// carry it.
    ///
    /// # Errors
    /// A weight that is NaN or infinite.
    pub fn to_safetensors(&self) -> Result<Vec<u8>, CheckpointError> {
        policy_bytes(&self.store, &self.arch)
    }

    /// A policy from [`to_safetensors`](Self::to_safetensors)'s bytes, built from their
    /// metadata alone; every weight must be finite.
    ///
    /// # Errors
    /// A malformed file, a missing tensor or metadata entry, a non-finite weight.
    pub fn from_safetensors(bytes: Vec<u8>) -> Result<Self, CheckpointError> {
        let file = read_policy_bytes("<policy message>", bytes)?;
        Ok(Self::build(
            file.actor,
            file.store,
            file.spaces,
            &file.params,
        ))
    }

    /// Whether `other` has this policy's architecture (networks, shapes, algorithm).
    pub fn same_architecture(&self, other: &Policy) -> bool {
        self.arch == other.arch
    }

    /// Copies `other`'s weights in (no allocation).
    ///
    /// # Errors
    /// [`LearnerError::Shape`] when the architectures differ.
    pub fn copy_weights_from(&mut self, other: &Policy) -> Result<(), LearnerError> {
        if !self.same_architecture(other) {
            return Err(LearnerError::Shape {
                what: "policy weights",
                expected: self.store.data().len(),
                found: other.store.data().len(),
            });
        }
        self.store.data_mut().copy_from_slice(other.store.data());
        Ok(())
    }

    /// The actor of a learner checkpoint, or of a policy file
    /// ([`to_safetensors`](Self::to_safetensors)'s bytes written out), built from the file's
    /// metadata alone.
    ///
    /// # Errors
    /// IO and format errors.
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let file = read_actor(path)?;
        Ok(Self::build(
            file.actor,
            file.store,
            file.spaces,
            &file.params,
        ))
    }

    /// Copies the learner's current actor weights in (no allocation).
    ///
    /// # Panics
    /// If the learner's actor has another layout.
    pub fn sync(&mut self, learner: &Learner) {
        self.store
            .data_mut()
            .copy_from_slice(learner.actor_params().data());
    }

    /// The observation and action shapes.
    pub fn spaces(&self) -> Spaces {
        self.spaces
    }

    /// The algorithm that trained it.
    pub fn algorithm(&self) -> Algorithm {
        self.algorithm
    }

    /// The weights (`actor.*`).
    pub fn params(&self) -> &ParamStore {
        &self.store
    }

    /// The deterministic action `tanh(μ(s))` for one observation, into `out`.
    ///
    /// # Errors
    /// A length that does not match the spaces.
    pub fn act(
        &mut self,
        motion: &[f64],
        forces: &[f64],
        out: &mut [f64],
    ) -> Result<(), LearnerError> {
        self.inference.run(
            &self.actor,
            self.store.data(),
            motion,
            forces,
            Pick::Mean,
            out,
        )
    }

    /// An exploratory action: a sample of the SAC policy, or TD3's action plus Gaussian noise
    /// of the configured standard deviation, clipped to [-1, 1].
    ///
    /// # Errors
    /// A length that does not match the spaces.
    pub fn explore(
        &mut self,
        motion: &[f64],
        forces: &[f64],
        rng: &mut Rng,
        out: &mut [f64],
    ) -> Result<(), LearnerError> {
        let pick = Pick::Explore(rng, self.exploration_noise);
        self.inference
            .run(&self.actor, self.store.data(), motion, forces, pick, out)
    }
}
