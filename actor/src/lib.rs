//! The actor: the dual-arm peg-in-hole simulation (rapier) and the loop that runs it.
//!
//! Not built yet: the simulation is issue 3, the distributed actor process issue 5. This crate
//! holds no code until then, so nothing can call into a pretence of it.
