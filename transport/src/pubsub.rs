//! Publishers with LAC's two kinds of quality of service, a bounded inbox of raw messages, and a
//! subscriber that keeps only the newest one.

use std::time::Duration;

use zenoh::Session;
use zenoh::Wait;
use zenoh::handlers::{FifoChannelHandler, RingChannelHandler};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;

use crate::{TransportError, key_expr};

/// A publisher on `key` for data that must all arrive: transitions and weights.
///
/// Reliable (Zenoh's default reliability, and TCP and TLS links are reliable anyway),
/// [`CongestionControl::Block`] so that no message, and no fragment of a large one, is dropped
/// when a queue is full, and [`Priority::DataHigh`] so that it overtakes telemetry.
/// `put` blocks while the queue is full (at most Zenoh's
/// `transport/link/tx/queue/congestion_control/block/wait_before_close`, 5 s, after which the
/// congested link is closed).
pub fn reliable_publisher(
    session: &Session,
    key: &str,
) -> Result<Publisher<'static>, TransportError> {
    session
        .declare_publisher(key_expr(key)?)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::DataHigh)
        .wait()
        .map_err(|err| TransportError::zenoh("declare publisher", key, err))
}

/// A publisher on `key` for data that may be lost: telemetry, heartbeats.
///
/// [`CongestionControl::Drop`] (a `put` never waits on a full queue; the message is dropped) and
/// [`Priority::DataLow`] (it yields to everything else). Keep these messages under 64 KiB: a
/// larger one is fragmented, and under load some fragment is dropped and the message with it.
pub fn telemetry_publisher(
    session: &Session,
    key: &str,
) -> Result<Publisher<'static>, TransportError> {
    session
        .declare_publisher(key_expr(key)?)
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::DataLow)
        .wait()
        .map_err(|err| TransportError::zenoh("declare publisher", key, err))
}

/// One received message: the key it was published on and its payload, undecoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Msg {
    /// The concrete key the message was published on.
    pub key: String,
    /// The payload as published.
    pub payload: Vec<u8>,
}

impl Msg {
    fn from_sample(sample: &Sample) -> Msg {
        Msg {
            key: sample.key_expr().as_str().to_owned(),
            payload: sample.payload().to_bytes().into_owned(),
        }
    }
}

/// A subscriber on a key expression whose messages wait in a bounded FIFO, in arrival order,
/// until taken with [`Inbox::recv_timeout`] or [`Inbox::try_recv`].
///
/// A full FIFO is not overwritten: Zenoh's receiving task waits for room, which holds back
/// everything arriving on that session and, through the router, the senders (see the crate's
/// pitfalls). Undeclared when dropped.
#[derive(Debug)]
pub struct Inbox {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
}

impl Inbox {
    /// Subscribes to `key_expr` (wildcards allowed: `lac/transitions/**`), holding up to
    /// `capacity` messages (at least one).
    pub fn new(
        session: &Session,
        key_expr: &str,
        capacity: usize,
    ) -> Result<Inbox, TransportError> {
        let subscriber = session
            .declare_subscriber(crate::key_expr(key_expr)?)
            .with(zenoh::handlers::FifoChannel::new(capacity.max(1)))
            .wait()
            .map_err(|err| TransportError::zenoh("declare subscriber", key_expr, err))?;
        Ok(Inbox { subscriber })
    }

    /// The oldest waiting message, waiting up to `timeout` for one; `None` if none came (or the
    /// session is closed).
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Msg> {
        match self.subscriber.handler().recv_timeout(timeout) {
            Ok(Some(sample)) => Some(Msg::from_sample(&sample)),
            Ok(None) | Err(_) => None,
        }
    }

    /// The oldest waiting message, if any, without waiting.
    pub fn try_recv(&self) -> Option<Msg> {
        match self.subscriber.handler().try_recv() {
            Ok(Some(sample)) => Some(Msg::from_sample(&sample)),
            Ok(None) | Err(_) => None,
        }
    }

    /// The key expression subscribed to.
    pub fn key_expr(&self) -> &str {
        self.subscriber.key_expr().as_str()
    }
}

/// A subscriber that keeps only the newest message on its key expression: each arrival replaces
/// the one waiting, so a receiver that does not read for a while never holds anything back.
///
/// For state where only the latest value matters, such as policy weights: an actor paused
/// between episodes, or busy in one, lets the weights it missed go instead of filling an
/// [`Inbox`], which would stall Zenoh's receiving task and, with it, every other message to
/// the session (a pause being lifted, say). Undeclared when dropped.
#[derive(Debug)]
pub struct Newest {
    subscriber: Subscriber<RingChannelHandler<Sample>>,
}

impl Newest {
    /// Subscribes to `key_expr` (wildcards allowed), keeping the newest message only.
    pub fn new(session: &Session, key_expr: &str) -> Result<Newest, TransportError> {
        let subscriber = session
            .declare_subscriber(crate::key_expr(key_expr)?)
            .with(zenoh::handlers::RingChannel::new(1))
            .wait()
            .map_err(|err| TransportError::zenoh("declare subscriber", key_expr, err))?;
        Ok(Newest { subscriber })
    }

    /// The newest message that arrived since the last take, waiting up to `timeout` for one;
    /// `None` if none came (or the session is closed).
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Msg> {
        match self.subscriber.handler().recv_timeout(timeout) {
            Ok(Some(sample)) => Some(Msg::from_sample(&sample)),
            Ok(None) | Err(_) => None,
        }
    }

    /// The newest message that arrived since the last take, if any, without waiting.
    pub fn try_recv(&self) -> Option<Msg> {
        match self.subscriber.handler().try_recv() {
            Ok(Some(sample)) => Some(Msg::from_sample(&sample)),
            Ok(None) | Err(_) => None,
        }
    }

    /// The key expression subscribed to.
    pub fn key_expr(&self) -> &str {
        self.subscriber.key_expr().as_str()
    }
}
