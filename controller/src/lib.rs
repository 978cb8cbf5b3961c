//! Pure math for LAC: UR5e kinematics, closed-chain kinematics, the shared-force decomposition
//! and the double-loop impedance controller of the paper (Eqs. 1-9).
//!
//! Everything is `nalgebra` f64 on stack-allocated types: no IO, no allocation in a control step,
//! no knowledge of Zenoh, rapier, tokio, serde or RTDE. Callers (the simulation, the robot bridge)
//! feed measured joints and wrenches in and take joint targets out.
//!
//! Conventions used throughout:
//! - Poses are [`Isometry3`](nalgebra::Isometry3) in the world frame unless a name says otherwise
//!   (`T_b_e`: end-effector in base).
//! - A [`Wrench`] is `[force; torque]` in the world frame, the torque taken about the point the
//!   wrench is applied at (the grasp point for an end-effector, the contact point for the
//!   environment).
//! - The wrench of arm *i* is the one the end-effector applies **to the object**.
//!
//! ```
//! use controller::ur::{Ur5e, Joints};
//! let arm = Ur5e::default();
//! let q = Joints::new(0.3, -1.2, 1.5, -1.9, -1.57, 0.2);
//! let pose = arm.forward(&q);
//! let back = arm.inverse_nearest(&pose, &q).unwrap();
//! assert!((back - q).amax() < 1e-9);
//! ```
#![deny(missing_docs)]

pub mod action;
pub mod chain;
pub mod double_loop;
pub mod error;
pub mod grasp;
pub mod impedance;
pub mod insertion;
pub mod layout;
pub mod planner;
pub mod se3;
pub mod task;
pub mod ur;

pub use error::ControlError;
pub use se3::Wrench;
