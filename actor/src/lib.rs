//! The actor: the dual-arm peg-in-hole simulation on rapier, its sensors, and the
//! reinforcement-learning environment that runs the double-loop controller over it.
//!
//! - [`sim::Scene`]: the physics scene. Two UR5e multibodies hold one peg through fixed joints
//!   (a closed chain) over a hole on a spring-damper mount; every sensor (joints, wrist
//!   wrenches, environment wrench, insertion depth) is read from the physics.
//! - [`params::SceneParams`]: the scene's plain parameters, from the validated config.
//! - [`env::PegInHoleEnv`]: the task as a [`controller::task::Env`] over the scene, with the
//!   double-loop controller between the policy and the arms.
//! - [`scripted::ScriptedPolicy`]: the PD planner with a fixed impedance and no learned action.
//!
//! This crate is the only one that speaks rapier; the `controller` crate knows nothing of it.
//! Kinematics and control stay in nalgebra f64, rapier runs in f32, and the conversion happens
//! only inside [`sim`].
//!
//! ```
//! use actor::params::SceneParams;
//! use actor::sim::Scene;
//! use nalgebra::Isometry3;
//!
//! let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml");
//! let cfg = lac_wire::config::load(path.as_ref())?;
//! let params = SceneParams::from_config(&cfg);
//! let object = Isometry3::translation(0.0, 0.0, 0.45);
//! let hole = Isometry3::translation(0.0, 0.0, 0.2);
//! let mut scene = Scene::new(&params, &object, &hole, 1)?;
//! for _ in 0..50 {
//!     scene.step()?;
//! }
//! // Each arm carries half the peg's weight.
//! let lift = scene.wrist_wrenches()[0].force.z;
//! assert!((lift - 0.5 * params.peg.mass * 9.81).abs() < 0.2);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod convert;
pub mod env;
pub mod error;
mod hole;
pub mod params;
pub mod scripted;
pub mod sensors;
pub mod service;
pub mod sim;

pub use error::{EnvError, SimError};
