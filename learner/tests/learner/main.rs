//! The learner's integration tests: one binary, one module per concern.

mod alloc;
mod bench;
mod checkpoint;
mod common;
mod gradients;
mod guard;
mod kernels;
mod optim;
mod point_mass;
mod reference;
mod replay;
mod residual;
