//! The robot bridge: the only crate that speaks RTDE to UR controllers.
//!
//! Not built yet (issue 8). This crate holds no code until then.
