//! The robot bridge's one integration-test binary: the RTDE codec, then the client against the
//! emulator over loopback TCP, both emulated arms coupled in one scene, the safety supervisor,
//! hot-swap, the control loop end to end on the coupled emulator, that it aligns the two arms'
//! wrist readings in time, and that its cycle does not allocate.

mod align;
mod alloc;
mod codec;
mod coupled;
mod emulator;
mod episode;
mod hotswap;
mod safety;
mod standard_client;
mod support;
