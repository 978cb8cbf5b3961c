//! Integration tests of `lac-transport` over real Zenoh sessions, on loopback only.
//!
//! Every session listens on or connects to `127.0.0.1` (ports from `free_loopback_port`),
//! with multicast scouting and gossip off; every wait is on an event with a deadline.

mod common;
mod configs;
mod latest;
mod presence;
mod pubsub;
mod refusals;
mod restart;
mod tls;
