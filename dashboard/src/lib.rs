//! The live web dashboard: the only crate that speaks HTTP.
//!
//! Not built yet (issue 7). This crate holds no code until then.
