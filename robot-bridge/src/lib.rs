//! The robot bridge: the only crate that speaks RTDE to UR controllers.
//!
//! - [`rtde`]: the RTDE protocol (version 2) as bytes and types: packages, recipes, values, and a
//!   framing reader robust to partial reads.
//! - [`client`]: a blocking RTDE client over TCP, as the bridge uses it against each arm.
//! - [`link`]: one arm as the bridge drives it: state in, joint targets out, the servo program
//!   and the dashboard server.
//! - [`frames`]: UR base frames and the TCP wrench in the controller's convention.
//! - [`control`]: the control loop, the simulation's double loop and policy on measured state,
//!   with the supervisor and the hot-swap between cycles; no IO.
//! - [`run`]: one episode on two arms, the control loop paced by their RTDE streams.
//! - [`hotswap`]: weights messages checked off the control thread (signature, version, shapes,
//!   finite values) and swapped in between two control cycles without waiting or allocating.
//! - [`safety`]: the safety supervisor, composable limiters that hold or stop the command path,
//!   with arm / disarm and a dry run.
//! - [`emulator`]: a UR e-Series controller emulator, the server side of the same protocol plus a
//!   script port and a dashboard server, to test the bridge without robots; with
//!   [`emulator::coupled`], two of them share one simulated scene in which both arms hold the
//!   peg.
//!
//! A client reading one emulated arm's state over loopback:
//!
//! ```
//! use robot_bridge::client::{ClientConfig, RobotState, RtdeClient, STATE_OUTPUTS};
//! use robot_bridge::emulator::{Emulator, EmulatorConfig};
//! use std::net::Ipv4Addr;
//!
//! let arm = Emulator::start(EmulatorConfig::on_loopback(Ipv4Addr::LOCALHOST)).unwrap();
//! let mut client = RtdeClient::connect(arm.rtde_addr(), ClientConfig::default()).unwrap();
//! assert!(client.controller_version().unwrap().is_e_series());
//! let recipe = client.setup_outputs(&STATE_OUTPUTS, 500.0).unwrap();
//! client.start().unwrap();
//! let package = client.receive().unwrap();
//! let state = RobotState::from_values(&recipe, &package.values).unwrap();
//! assert_eq!(state.robot_mode, 3); // powered off until the dashboard powers it on
//! assert_eq!(state.actual_q, arm.status().q);
//! ```
//!
//! The codec alone, bytes in and out:
//!
//! ```
//! use robot_bridge::rtde::{ClientPackage, PROTOCOL_VERSION};
//! let mut bytes = Vec::new();
//! ClientPackage::RequestProtocolVersion { version: PROTOCOL_VERSION }.encode(&mut bytes).unwrap();
//! assert_eq!(bytes, [0, 5, b'V', 0, 2]);
//! assert_eq!(
//!     ClientPackage::decode(&bytes).unwrap(),
//!     ClientPackage::RequestProtocolVersion { version: 2 }
//! );
//! ```
#![deny(missing_docs)]

pub mod client;
pub mod control;
pub mod emulator;
pub mod frames;
pub mod hotswap;
pub mod link;
pub mod rtde;
pub mod run;
pub mod safety;
