//! The newest value of something, served to whoever asks: a queryable and its get.

use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use zenoh::Session;
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::key_expr::KeyExpr;
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, Queryable};

use crate::{TransportError, key_expr};

/// A queryable on one key answering every query with the bytes last given to [`Latest::set`],
/// and not at all before the first `set`.
///
/// For state a late joiner needs at once rather than at the next publication: an actor that
/// starts, or reconnects, asks for the current weights with [`fetch_latest`]. The bytes are held
/// once and shared by the replies (no copy per query). Undeclared when dropped.
#[derive(Debug)]
pub struct Latest {
    value: Arc<Mutex<Option<ZBytes>>>,
    queryable: Queryable<()>,
}

impl Latest {
    /// Declares the queryable on `key` (one key, no wildcards: replies are sent on it).
    pub fn new(session: &Session, key: &str) -> Result<Latest, TransportError> {
        let reply_key: KeyExpr<'static> = key_expr(key)?;
        let value: Arc<Mutex<Option<ZBytes>>> = Arc::default();
        let served = Arc::clone(&value);
        let queryable = session
            .declare_queryable(reply_key.clone())
            .callback(move |query| {
                let latest = served
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .clone();
                // No value yet: no reply, and the query ends for the asker with nothing.
                if let Some(bytes) = latest {
                    // A failed reply (the asker gone) only concerns the asker.
                    let _ = query.reply(reply_key.clone(), bytes).wait();
                }
            })
            .wait()
            .map_err(|err| TransportError::zenoh("declare queryable", key, err))?;
        Ok(Latest { value, queryable })
    }

    /// Replaces the value served from now on.
    pub fn set(&self, bytes: Vec<u8>) {
        *self.value.lock().unwrap_or_else(PoisonError::into_inner) = Some(ZBytes::from(bytes));
    }

    /// The key served.
    pub fn key(&self) -> &str {
        self.queryable.key_expr().as_str()
    }
}

/// Asks `key` for its latest value and returns the first reply's payload, or `None` if no
/// queryable answered within `timeout` (none there, or one with nothing set yet, which ends
/// the query at once rather than at the timeout).
///
/// The query and its reply use [`CongestionControl::Block`], so a large value (300 KB of
/// weights, fragmented) is not dropped on the way. An error reply from the queryable is an
/// error.
pub fn fetch_latest(
    session: &Session,
    key: &str,
    timeout: Duration,
) -> Result<Option<Vec<u8>>, TransportError> {
    let deadline = Instant::now() + timeout;
    let replies = session
        .get(key_expr(key)?)
        .consolidation(ConsolidationMode::None)
        .congestion_control(CongestionControl::Block)
        .timeout(timeout)
        .wait()
        .map_err(|err| TransportError::zenoh("get", key, err))?;
    // Disconnected (Err) means the query ended with no reply left.
    let Ok(Some(reply)) = replies.recv_deadline(deadline) else {
        return Ok(None);
    };
    match reply.result() {
        Ok(sample) => Ok(Some(sample.payload().to_bytes().into_owned())),
        Err(err) => Err(TransportError::zenoh(
            "get",
            key,
            format!(
                "error reply: {}",
                err.payload()
                    .try_to_string()
                    .unwrap_or_else(|_| "(not UTF-8)".into())
            ),
        )),
    }
}
