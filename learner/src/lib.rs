//! The learner: SAC with an LSTM force encoder, TD3 and the paper's ablations.
//!
//! Not built yet (issue 4). This crate holds no code until then.
