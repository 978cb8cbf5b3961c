//! Who is there: liveliness tokens and a subscriber that sees them come and go.

use std::time::Duration;

use zenoh::Session;
use zenoh::Wait;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::sample::{Sample, SampleKind};

use crate::{TransportError, key_expr};

/// How many presence events wait unread before Zenoh's receiving task waits for room.
const PRESENCE_CAPACITY: usize = 1024;

/// Declares that this session is alive under `key` (e.g. `lac/alive/actor/3`), for as long as
/// the returned token (and the session) lives.
///
/// Dropping the token, closing the session or the process dying removes it: a closed or killed
/// process's token goes within milliseconds, but a hung one's only when its link lease expires
/// (`transport/link/tx/lease`, 10 s), so pair this with an application heartbeat where a hang
/// matters.
pub fn declare_alive(session: &Session, key: &str) -> Result<LivelinessToken, TransportError> {
    session
        .liveliness()
        .declare_token(key_expr(key)?)
        .wait()
        .map_err(|err| TransportError::zenoh("declare liveliness token", key, err))
}

/// A change in who holds a liveliness token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PresenceEvent {
    /// A token appeared under this key (or was already there when the [`Presence`] started).
    Joined(String),
    /// The token under this key went away.
    Left(String),
}

/// The liveliness tokens under a key expression, as events: every token alive at declaration
/// first (history), then each one that appears or goes.
///
/// Undeclared when dropped.
#[derive(Debug)]
pub struct Presence {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
}

impl Presence {
    /// Watches the tokens under `key_expr` (e.g. `lac/alive/**`).
    pub fn new(session: &Session, key_expr: &str) -> Result<Presence, TransportError> {
        let subscriber = session
            .liveliness()
            .declare_subscriber(crate::key_expr(key_expr)?)
            .history(true)
            .with(FifoChannel::new(PRESENCE_CAPACITY))
            .wait()
            .map_err(|err| TransportError::zenoh("declare liveliness subscriber", key_expr, err))?;
        Ok(Presence { subscriber })
    }

    /// The next event, waiting up to `timeout`; `None` if none came (or the session is closed).
    pub fn recv_timeout(&self, timeout: Duration) -> Option<PresenceEvent> {
        match self.subscriber.handler().recv_timeout(timeout) {
            Ok(Some(sample)) => Some(event(&sample)),
            Ok(None) | Err(_) => None,
        }
    }

    /// The next event, if one is waiting.
    pub fn try_recv(&self) -> Option<PresenceEvent> {
        match self.subscriber.handler().try_recv() {
            Ok(Some(sample)) => Some(event(&sample)),
            Ok(None) | Err(_) => None,
        }
    }
}

fn event(sample: &Sample) -> PresenceEvent {
    let key = sample.key_expr().as_str().to_owned();
    match sample.kind() {
        SampleKind::Put => PresenceEvent::Joined(key),
        SampleKind::Delete => PresenceEvent::Left(key),
    }
}
