//! The robot bridge's one integration-test binary: the RTDE codec, then the client against the
//! emulator over loopback TCP, both emulated arms coupled in one scene, the safety supervisor
//! and hot-swap.

mod alloc;
mod codec;
mod coupled;
mod emulator;
mod episode;
mod hotswap;
mod safety;
mod standard_client;
mod support;
