//! The layer library: each layer is a plain struct holding its parameters' [`Slot`]s, with a
//! `forward` that caches what its `backward` needs and a `backward` that writes parameter
//! gradients (into a buffer laid out like the store) and, when asked, input gradients.
//!
//! Conventions: activations are row-major `[batch, features]`; a backward *writes* (does not
//! accumulate) each parameter gradient, since every parameter is used once per pass.
//!
//! [`Slot`]: crate::params::Slot

pub mod adam;
pub mod linear;
pub mod lstm;
pub mod mlp;
pub mod tanh_gaussian;

pub use adam::{Adam, AdamState};
pub use linear::Linear;
pub use lstm::{Lstm, LstmCache, LstmState};
pub use mlp::{Mlp, MlpCache};
pub use tanh_gaussian::{LOG_STD_MAX, LOG_STD_MIN, SquashCache, TanhGaussian};
