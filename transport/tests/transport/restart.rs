//! Surviving a router restart: a client opened before any router connects once one starts, and
//! its subscriber receives again from a new router on the same port.

use std::time::{Duration, Instant};

use lac_transport::zenoh::Wait;
use lac_transport::{
    Inbox, Presence, PresenceEvent, TransportConfig, declare_alive, free_loopback_port, open,
    reliable_publisher,
};

use crate::common::{PATIENCE, loopback, open_within, put_until_received};

/// Waits for `key` to show as Joined on `presence`.
fn await_joined(presence: &Presence, key: &str) {
    let deadline = Instant::now() + PATIENCE;
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        if presence.recv_timeout(left) == Some(PresenceEvent::Joined(key.to_owned())) {
            return;
        }
    }
    panic!("{key} did not join in time");
}

#[test]
fn a_client_waits_for_its_router_and_survives_a_router_restart() {
    let endpoint = loopback(free_loopback_port());

    // The client starts first: its open waits for a router (the retrying connect)...
    let (tx, rx) = std::sync::mpsc::channel();
    let client_cfg = TransportConfig::client(&endpoint);
    std::thread::spawn(move || {
        let _ = tx.send(open(&client_cfg));
    });
    assert!(
        rx.recv_timeout(Duration::from_millis(300)).is_err(),
        "a client with no router to reach returned from open"
    );

    // ...and returns once one listens.
    let first = open(&TransportConfig::router(&endpoint)).expect("first router");
    let up = Instant::now();
    let actor = rx
        .recv_timeout(PATIENCE)
        .expect("the client connects once the router is up")
        .expect("client opens");
    let connected = up.elapsed();
    let inbox = Inbox::new(&actor, "lac/test/restart/**", 16).expect("inbox");
    let _token = declare_alive(&actor, "lac/test/restart/alive").expect("token");

    let presence = Presence::new(&first, "lac/test/restart/alive").expect("presence");
    await_joined(&presence, "lac/test/restart/alive");
    let publisher = reliable_publisher(&first, "lac/test/restart/weights").expect("publisher");
    put_until_received(&publisher, &inbox, b"from the first router");
    drop(publisher);
    drop(presence);

    // The learner restarts: the router goes, and a new one comes up on the same port.
    first.close().wait().expect("close the first router");
    let restarted = Instant::now();
    let second = open_within(TransportConfig::router(&endpoint), PATIENCE)
        .expect("the second router opens in time")
        .expect("a new router binds the same port");

    // The client reconnects by itself and declares its subscriber and token again.
    let presence = Presence::new(&second, "lac/test/restart/alive").expect("presence");
    await_joined(&presence, "lac/test/restart/alive");
    let publisher = reliable_publisher(&second, "lac/test/restart/weights").expect("publisher");
    let msg = put_until_received(&publisher, &inbox, b"from the second router");
    assert_eq!(msg.key, "lac/test/restart/weights");
    eprintln!(
        "restart: client connected {connected:?} after the first router came up; received from \
         the second router {:?} after the first closed",
        restarted.elapsed()
    );
}
