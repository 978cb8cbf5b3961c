//! Presence: a client's liveliness token shows as Joined, also to a late watcher, and as Left
//! once its session is closed.

use std::time::{Duration, Instant};

use lac_transport::{Presence, PresenceEvent, declare_alive};

use crate::common::{PATIENCE, client, router};

/// The next event about `key`, skipping others, within [`PATIENCE`].
fn next_about(presence: &Presence, key: &str) -> PresenceEvent {
    let deadline = Instant::now() + PATIENCE;
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        match presence.recv_timeout(left) {
            Some(PresenceEvent::Joined(k) | PresenceEvent::Left(k)) if k != key => {}
            Some(event) => return event,
            None => break,
        }
    }
    panic!("no presence event about {key} in time");
}

#[test]
fn a_token_joins_and_leaves_with_its_session() {
    let (router, endpoint) = router();
    let watcher = Presence::new(&router, "lac/test/alive/**").expect("presence");
    let actor = client(&endpoint);
    let _token = declare_alive(&actor, "lac/test/alive/actor/1").expect("token");
    let key = "lac/test/alive/actor/1".to_owned();
    assert_eq!(
        next_about(&watcher, &key),
        PresenceEvent::Joined(key.clone())
    );

    // A watcher that starts after the token exists sees it from history.
    let other = client(&endpoint);
    let late = Presence::new(&other, "lac/test/alive/**").expect("presence");
    assert_eq!(next_about(&late, &key), PresenceEvent::Joined(key.clone()));

    let closed = Instant::now();
    drop(actor);
    assert_eq!(next_about(&watcher, &key), PresenceEvent::Left(key.clone()));
    let after = closed.elapsed();
    eprintln!("liveliness Left {after:?} after the client's session was dropped");
    assert!(after < Duration::from_secs(5));
    assert_eq!(next_about(&late, &key), PresenceEvent::Left(key));
}
