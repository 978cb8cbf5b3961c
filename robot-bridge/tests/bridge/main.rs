//! The robot bridge's one integration-test binary: the RTDE codec, then the client against the
//! emulator over loopback TCP, and the safety supervisor.

mod codec;
mod emulator;
mod safety;
mod standard_client;
mod support;
