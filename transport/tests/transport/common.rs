//! Helpers shared by the tests: loopback routers and clients opened within a deadline.

use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use lac_transport::zenoh::Session;
use lac_transport::zenoh::Wait;
use lac_transport::zenoh::pubsub::Publisher;
use lac_transport::{Inbox, Msg, TransportConfig, TransportError, free_loopback_port, open};

/// How long any single wait in these tests may take before the test fails.
pub const PATIENCE: Duration = Duration::from_secs(10);

/// `tcp/127.0.0.1:PORT`.
pub fn loopback(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// A router on a fresh loopback port, and the endpoint clients connect to. Retries a few ports
/// in case another test took the one `free_loopback_port` offered.
pub fn router() -> (Session, String) {
    let mut last = None;
    for _ in 0..5 {
        let endpoint = loopback(free_loopback_port());
        match open(&TransportConfig::router(&endpoint)) {
            Ok(session) => return (session, endpoint),
            Err(err) => last = Some(err),
        }
    }
    panic!("no router could be opened on loopback: {last:?}");
}

/// Runs `open(cfg)` on its own thread and waits up to `within` for it (a client's `open` waits
/// for its router); `None` if it has not returned by then.
pub fn open_within(
    cfg: TransportConfig,
    within: Duration,
) -> Option<Result<Session, TransportError>> {
    let (tx, rx) = mpsc::channel();
    thread::spawn(move || {
        let _ = tx.send(open(&cfg));
    });
    rx.recv_timeout(within).ok()
}

/// A client of the router at `endpoint`, connected within [`PATIENCE`].
pub fn client(endpoint: &str) -> Session {
    open_within(TransportConfig::client(endpoint), PATIENCE)
        .expect("the client reaches its router in time")
        .expect("the client opens")
}

/// Waits until `publisher` has a matching subscriber (the router knows of it), within
/// [`PATIENCE`].
pub fn await_matching(publisher: &Publisher<'_>) {
    let listener = publisher
        .matching_listener()
        .wait()
        .expect("matching listener");
    if publisher
        .matching_status()
        .wait()
        .expect("matching status")
        .matching()
    {
        return;
    }
    let deadline = Instant::now() + PATIENCE;
    while let Ok(Some(status)) = listener.recv_deadline(deadline) {
        if status.matching() {
            return;
        }
    }
    panic!("no subscriber matched {} in time", publisher.key_expr());
}

/// Puts `payload` every 100 ms until `inbox` yields it (for routes that come up at an unknown
/// moment, e.g. after a reconnect), within [`PATIENCE`]; returns what arrived.
pub fn put_until_received(publisher: &Publisher<'_>, inbox: &Inbox, payload: &[u8]) -> Msg {
    let deadline = Instant::now() + PATIENCE;
    while Instant::now() < deadline {
        publisher.put(payload.to_vec()).wait().expect("put");
        if let Some(msg) = inbox.recv_timeout(Duration::from_millis(100))
            && msg.payload == payload
        {
            return msg;
        }
    }
    panic!(
        "{} never arrived at {}",
        publisher.key_expr(),
        inbox.key_expr()
    );
}
