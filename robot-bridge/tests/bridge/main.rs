//! The robot bridge's one integration-test binary: the RTDE codec, then the client against the
//! emulator over loopback TCP, the safety supervisor and hot-swap.

mod codec;
mod emulator;
mod hotswap;
mod safety;
mod standard_client;
mod support;
