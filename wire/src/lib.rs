//! What crosses a process boundary in LAC: the TOML config schema and its validation, the
//! hand-written conversion from it to the controller's parameter types ([`setup`]), and the
//! messages of distributed training ([`msg`]: versioned binary transitions and weights, JSON
//! telemetry, heartbeats and control) with the Zenoh key expressions they travel on ([`keys`]),
//! and the ed25519 signatures on weights with their key files ([`signing`]).
//!
//! Every LAC process reads the same config file, `configs/lac.toml`, through [`config::load`],
//! which parses it into a typed [`config::Config`] and validates it once: unknown keys, values out
//! of range and broken cross-field rules are errors that name the dotted key.
//!
//! ```
//! use std::path::Path;
//!
//! let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml"));
//! let config = lac_wire::config::load(path)?;
//! assert_eq!(config.task.high_level_hz, 20);
//!
//! let err = lac_wire::config::from_str("[run]\nnmae = \"x\"\n", "inline").unwrap_err();
//! assert!(err.to_string().starts_with("inline: unknown key `run.nmae`"));
//! # Ok::<(), lac_wire::config::ConfigError>(())
//! ```

pub mod config;
pub mod keys;
pub mod msg;
pub mod setup;
pub mod signing;
