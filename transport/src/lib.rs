//! The one place LAC processes open Zenoh sessions, and the few messaging patterns they use.
//!
//! Every session comes from [`open`] (or [`open_client_within`], a client that gives up after a
//! timeout), which starts from a Zenoh config file (or an empty config),
//! applies the process's [`Role`] and endpoints, and keeps the network to what was named: it
//! forces multicast scouting and gossip off and refuses a config that turns multicast scouting
//! on or listens on an all-interfaces address. The session is a plain [`zenoh::Session`]; the
//! helpers here take it by reference and add only what LAC needs on top:
//!
//! - [`reliable_publisher`] for transitions and weights (never dropped, high priority) and
//!   [`telemetry_publisher`] for telemetry and heartbeats (dropped under congestion, low
//!   priority);
//! - [`Inbox`], a subscriber behind a bounded FIFO that hands out raw bytes, and [`Newest`], one
//!   that keeps only the newest message (for weights);
//! - [`Latest`] and [`fetch_latest`], a queryable serving the newest value of something (the
//!   policy weights) to whoever asks, late joiners included;
//! - [`declare_alive`] and [`Presence`], liveliness tokens and who holds them.
//!
//! Everything is synchronous (Zenoh's [`Wait`](zenoh::Wait) API): callers are plain threads.
//! Zenoh runs its own runtime threads behind the session.
//!
//! ```no_run
//! use std::time::Duration;
//! use lac_transport::{Inbox, TransportConfig, open, reliable_publisher, zenoh::Wait};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
//! // The learner: the router everyone connects to.
//! let learner = open(&TransportConfig::router("tcp/127.0.0.1:7447"))?;
//! let transitions = Inbox::new(&learner, "lac/transitions/*", 64)?;
//! // An actor: a client of it (this `open` waits until the router is there).
//! let actor = open(&TransportConfig::client("tcp/127.0.0.1:7447"))?;
//! let publisher = reliable_publisher(&actor, "lac/transitions/0")?;
//! publisher.put(vec![0u8; 300_000]).wait()?;
//! if let Some(msg) = transitions.recv_timeout(Duration::from_secs(1)) {
//!     assert_eq!(msg.key, "lac/transitions/0");
//! }
//! # Ok(())
//! # }
//! ```
//!
//! # Pitfalls this crate settles
//!
//! - A client's `open` fails by default when nothing listens yet; clients here retry forever
//!   (`connect/timeout_ms: -1`), so `open` returns once the router is reachable and the session
//!   reconnects by itself after the router restarts (subscribers, queryables and liveliness
//!   tokens are declared again on the new router without any help).
//! - Messages above `transport/link/tx/batch_size` (64 KiB) are fragmented, and Zenoh's default
//!   congestion control (Drop) loses them under load: [`reliable_publisher`] and
//!   [`fetch_latest`] use Block.
//! - A Block message waits for room in a full queue at most
//!   `transport/link/tx/queue/congestion_control/block/wait_before_close` (5 s), then the link
//!   is closed. A receiver that stops draining its
//!   [`Inbox`] fills it, the FIFO then holds back Zenoh's receiving task, and the sender's
//!   queue backs up: drain inboxes promptly, or size them for the backlog you accept. Where only
//!   the latest value matters, subscribe with [`Newest`], which never holds anything back. (An
//!   actor that kept weights in an 8-deep inbox while paused stalled the unpause behind them.)

mod config;
mod error;
mod latest;
mod presence;
mod pubsub;

pub use config::{
    LOCAL_JSON5, Role, TransportConfig, free_loopback_port, open, open_client_within, resolve,
};
pub use error::TransportError;
pub use latest::{Latest, fetch_latest};
pub use presence::{Presence, PresenceEvent, declare_alive};
pub use pubsub::{Inbox, Msg, Newest, reliable_publisher, telemetry_publisher};

/// The Zenoh crate this one is built on, for naming its types (`Session`, `Publisher`, ...)
/// without a dependency of one's own that could drift from this one.
pub use zenoh;

use zenoh::key_expr::KeyExpr;

/// `key` as an owned key expression, or an error naming it.
fn key_expr(key: &str) -> Result<KeyExpr<'static>, TransportError> {
    KeyExpr::try_from(key.to_owned()).map_err(|err| TransportError::KeyExpr {
        key: key.to_owned(),
        message: err.to_string(),
    })
}
