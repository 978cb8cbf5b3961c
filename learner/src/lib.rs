//! The learner: SAC with an LSTM force encoder (paper IV.C, Table I, Algorithm 1), TD3 on the
//! same networks, and the ablation without the LSTM, on a small purpose-built layer library.
//!
//! # Overview
//!
//! - [`layers`]: linear, ReLU (inside [`layers::Mlp`]), an LSTM with backpropagation through
//!   time, the tanh-squashed Gaussian head with its log-density, Adam with bias correction and
//!   subnormals flushed to zero. Each layer is a plain struct with `forward` and `backward`;
//!   parameters live in one flat [`params::ParamStore`] per network under PyTorch names.
//! - [`nets`]: the force encoder, the actor and the critics.
//! - [`Learner`]: the networks, targets, optimisers and the SAC and TD3 updates, each step
//!   guarded against NaN and infinity.
//! - [`ReplayBuffer`]: whole force histories in preallocated contiguous memory, seeded sampling.
//! - [`checkpoint`]: safetensors checkpoints loadable into `torch.nn` modules, with the optimiser
//!   state, α, counters and generator state, so a resumed run continues exactly.
//! - [`Trainer`]: Algorithm 1's loop over any [`controller::task::Env`]; [`PointMass`], a small
//!   task it learns in seconds; [`Policy`], allocation-free inference for actors and the bridge.
//! - [`mod@bench`]: the update rate, and PyTorch's on the identical update in the same run.
//!
//! Everything is `f32`: the networks, the replay and the optimiser state (the environment's
//! `f64` observations are rounded on the way in).
//!
//! # Matrix products
//!
//! Products go through `gemm` 0.19 (with its AVX-512 kernels), chosen by measuring it against
//! `matrixmultiply` 0.3.11 on this update's shapes on one core of the development machine (a
//! Sapphire Rapids Xeon): for the 128×256·256×256 products of every layout the update uses,
//! gemm ran at 124-167 GFLOP/s, matrixmultiply at 102-141; on the thin products (the 256→1
//! critic output, the 3-wide LSTM input) gemm was 1.3-12× faster. `gemm`'s interface takes raw
//! pointers, so [`matmul`] wraps it in bounds-checked strided views; that module is the crate's
//! only `unsafe`. The LSTM's per-step products are too small for a general multiply (packing
//! costs more than multiplying); they use [`simd::affine_cols_major`] over a batch-minor layout.
//! Element-wise kernels are dispatched at run time to the CPU's best instruction set through
//! `pulp`.
//!
//! Build note: `gemm` runs about 3× slower with debug assertions and overflow checks on (cargo's
//! dev profile keeps them on for dependencies even at `opt-level = 3`); benchmarks need
//! `debug-assertions = false` and `overflow-checks = false` for dependencies, or `--release`.
//!
//! # Speed
//!
//! One SAC update with the LSTM encoder at the paper's shapes (motion 37, force history 25 × 3,
//! action 9, LSTM 16/3, actor and critics 256-256, batch 128) runs 0.397 GFLOP of matrix
//! products (counted by [`matmul::product_flops`]; 0.334 over a 10-step history). On one core
//! of a Sapphire Rapids Xeon (AVX-512; release build, `lac bench learner`) it ran at 156-162
//! updates/s, 3.25-3.56× PyTorch 2.15 on the identical update in the same run (47 updates/s;
//! [`bench::compare`]); over a 10-step history, the learner issue's shape, at 197-268
//! updates/s over 12 runs on two days, 3.3-4.1× PyTorch in the same run (49-80 updates/s: the
//! shared machine's speed moves both). On one core of an AMD EPYC (AVX2 and FMA, no AVX-512,
//! whose FMA peak [`simd::fma_rate`] measures at 86-92 GFLOP/s), 94-119 updates/s at 25 steps
//! (3.6-3.9× PyTorch 2.16 in the same runs) and 115-164 at 10 (2.8-4.1×, at least 3.2× in 9 of
//! 10 runs), the products at 43-58 % of that peak;
//! 250 updates/s at 10 steps would need 93 % of the peak for the whole update there, so
//! `lac bench learner` prints the roofline beside the rate. On one core of an AMD EPYC with
//! AVX-512 (FMA peak 204-220 GFLOP/s measured), 315-360 updates/s at 10 steps over 3 runs of
//! 5-7 rounds (5.4-5.5× PyTorch 2.16 in the same runs, 57-68 updates/s; the products at
//! 54-59 % of the peak) and 259 at 25 steps (5.2×). The MLPs keep their activations
//! feature-major (see [`layers::Mlp`]), which spared `gemm` packing every weight matrix on every
//! forward (+5 %). With a 10-step history about 53 % of an update is `gemm`'s kernel (at
//! 140-180 GFLOP/s on the Xeon, 80-88 on the EPYC), 20 % the LSTM (8 forward and 3 backward
//! passes), 7 % packing, 4 % Adam.
//! With [`LearnerParams::threads`] ≥ 2 the two critics run side by side: no gain at batch 128
//! on the shared two-core Xeon, 1.0-1.2× on the AVX2 EPYC, 1.3× at batch 512; 477 updates/s
//! at 10 steps on the AVX-512 EPYC (about 1.4× its one-thread runs).
//!
//! # Example
//!
//! ```
//! use learner::{LearnerParams, PointMass, PointMassParams, Trainer};
//!
//! let mut params = LearnerParams::paper();
//! params.actor_hidden = vec![32, 32];
//! params.critic_hidden = vec![32, 32];
//! params.batch_size = 16;
//! params.replay_capacity = 1000;
//! params.warmup_steps = 50;
//! let mut trainer = Trainer::new(PointMass::new(PointMassParams::default()), &params, 7)?;
//! trainer.run(Some(100), None)?;
//! assert_eq!(trainer.env_steps(), 100);
//! assert_eq!(trainer.learner().updates(), 51);
//! # Ok::<(), learner::TrainError<std::convert::Infallible>>(())
//! ```
#![deny(missing_docs)]

pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod error;
pub mod layers;
pub mod learner;
pub mod matmul;
pub mod nets;
pub mod params;
pub mod point_mass;
pub mod policy;
pub mod replay;
pub mod rng;
pub mod service;
pub mod simd;
pub mod train;

pub use config::{Algorithm, EncoderKind, LearnerParams, Td3Params, WarmupActions};
pub use error::{CheckpointError, LearnerError};
pub use learner::{Learner, UpdateReport};
pub use point_mass::{PointMass, PointMassParams};
pub use policy::Policy;
pub use replay::{Batch, ReplayBuffer, Transition};
pub use rng::Rng;
pub use train::{
    Checkpointing, Episode, Evaluation, StepReport, TrainError, Trainer, episode_seed, evaluate,
    learner_file, replay_file,
};
