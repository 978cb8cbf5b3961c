//! Large reliable messages through a router, in order and complete, under load; telemetry;
//! the 300 KB round trip; a newest-only subscriber left unread.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use lac_transport::zenoh::Wait;
use lac_transport::{Inbox, Newest, reliable_publisher, telemetry_publisher};

use crate::common::{PATIENCE, await_matching, client, router};

const MESSAGES: u32 = 200;
const SIZE: usize = 300_000;

/// Message `seq`: its number, then bytes that depend on it, so that a mixed-up or truncated
/// message shows.
fn message(seq: u32) -> Vec<u8> {
    let mut payload = vec![0u8; SIZE];
    payload[..4].copy_from_slice(&seq.to_le_bytes());
    for (i, byte) in payload.iter_mut().enumerate().skip(4) {
        *byte = (i as u32).wrapping_mul(31).wrapping_add(seq) as u8;
    }
    payload
}

/// Keeps one core busy until dropped (at most a minute).
struct Busy(Arc<AtomicBool>, Option<thread::JoinHandle<()>>);

impl Busy {
    fn start() -> Busy {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let handle = thread::spawn(move || {
            let until = Instant::now() + Duration::from_secs(60);
            let mut x = 1u64;
            while !flag.load(Ordering::Relaxed) && Instant::now() < until {
                for _ in 0..10_000 {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                }
                std::hint::black_box(x);
            }
        });
        Busy(stop, Some(handle))
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
        if let Some(handle) = self.1.take() {
            let _ = handle.join();
        }
    }
}

#[test]
fn reliable_300kb_messages_all_arrive_in_order_through_the_router() {
    let (_router, endpoint) = router();
    let sender = client(&endpoint);
    let receiver = client(&endpoint);
    // A small inbox, drained by a thread: the whole chain runs under back-pressure.
    let inbox = Inbox::new(&receiver, "lac/test/transitions/*", 16).expect("inbox");
    let publisher = reliable_publisher(&sender, "lac/test/transitions/actor-0").expect("publisher");
    await_matching(&publisher);

    let _busy = Busy::start();
    let started = Instant::now();
    let drain = thread::spawn(move || {
        let mut seen = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(30);
        while seen.len() < MESSAGES as usize && Instant::now() < deadline {
            if let Some(msg) = inbox.recv_timeout(Duration::from_millis(200)) {
                assert_eq!(msg.key, "lac/test/transitions/actor-0");
                let seq = u32::from_le_bytes(msg.payload[..4].try_into().expect("4 bytes"));
                assert!(msg.payload == message(seq), "message {seq} arrived damaged");
                seen.push(seq);
            }
        }
        seen
    });
    for seq in 0..MESSAGES {
        publisher.put(message(seq)).wait().expect("put");
    }
    let seen = drain.join().expect("drain thread");
    let elapsed = started.elapsed();
    assert_eq!(
        seen,
        (0..MESSAGES).collect::<Vec<_>>(),
        "all, once, in order"
    );
    eprintln!(
        "{MESSAGES} x {SIZE} B reliable through a router under one busy core: {elapsed:?} \
         ({:.0} MB/s)",
        (MESSAGES as f64 * SIZE as f64) / elapsed.as_secs_f64() / 1e6
    );
}

#[test]
fn telemetry_arrives_and_keeps_its_order() {
    let (_router, endpoint) = router();
    let sender = client(&endpoint);
    let receiver = client(&endpoint);
    let inbox = Inbox::new(&receiver, "lac/test/telemetry/**", 256).expect("inbox");
    let publisher = telemetry_publisher(&sender, "lac/test/telemetry/actor-0").expect("publisher");
    await_matching(&publisher);
    for seq in 0u32..100 {
        publisher
            .put(seq.to_le_bytes().to_vec())
            .wait()
            .expect("put");
    }
    // Telemetry may be dropped under congestion, but what arrives is in order and the last one
    // sent is not held back.
    let mut seen = Vec::new();
    while let Some(msg) = inbox.recv_timeout(Duration::from_secs(2)) {
        seen.push(u32::from_le_bytes(
            msg.payload[..].try_into().expect("4 bytes"),
        ));
        if seen.last() == Some(&99) {
            break;
        }
    }
    assert!(!seen.is_empty(), "no telemetry arrived");
    assert!(
        seen.windows(2).all(|w| w[0] < w[1]),
        "out of order: {seen:?}"
    );
    eprintln!("telemetry: {} of 100 arrived", seen.len());
    assert!(inbox.try_recv().is_none());
}

#[test]
fn a_300kb_round_trip_between_two_clients() {
    let (_router, endpoint) = router();
    let a = client(&endpoint);
    let b = client(&endpoint);
    let a_inbox = Inbox::new(&a, "lac/test/rtt/pong", 4).expect("inbox");
    let b_inbox = Inbox::new(&b, "lac/test/rtt/ping", 4).expect("inbox");
    let ping = reliable_publisher(&a, "lac/test/rtt/ping").expect("publisher");
    let pong = reliable_publisher(&b, "lac/test/rtt/pong").expect("publisher");
    await_matching(&ping);
    await_matching(&pong);

    const ROUNDS: usize = 50;
    let echo = thread::spawn(move || {
        for _ in 0..ROUNDS {
            let msg = b_inbox.recv_timeout(PATIENCE).expect("ping arrives");
            pong.put(msg.payload).wait().expect("pong");
        }
    });
    let payload = message(7);
    let mut times = Vec::with_capacity(ROUNDS);
    for _ in 0..ROUNDS {
        let sent = Instant::now();
        ping.put(payload.clone()).wait().expect("ping");
        let back = a_inbox.recv_timeout(PATIENCE).expect("pong arrives");
        times.push(sent.elapsed());
        assert!(back.payload == payload);
    }
    echo.join().expect("echo thread");
    times.sort();
    eprintln!(
        "300 KB round trip client -> router -> client -> router -> client: p50 {:?}, p90 {:?}, \
         max {:?}",
        times[ROUNDS / 2],
        times[ROUNDS * 9 / 10],
        times[ROUNDS - 1]
    );
}

/// What a paused actor does with weights: it reads none for a while. The weights it missed
/// must not hold back the next control message on the same session, and the one it then
/// reads is the newest. (With an 8-deep `Inbox` in place of `Newest`, the control message
/// does not arrive: Zenoh's receiving task waits for room in the full FIFO.)
#[test]
fn weights_left_unread_in_a_newest_subscriber_hold_nothing_back() {
    const WEIGHTS: u32 = 40;
    let (_router, endpoint) = router();
    let learner = client(&endpoint);
    let actor = client(&endpoint);
    let weights = Newest::new(&actor, "lac/test/weights").expect("newest");
    let control = Inbox::new(&actor, "lac/test/control", 64).expect("inbox");
    let weights_pub = reliable_publisher(&learner, "lac/test/weights").expect("publisher");
    let control_pub = reliable_publisher(&learner, "lac/test/control").expect("publisher");
    await_matching(&weights_pub);
    await_matching(&control_pub);

    // Puts in a thread, so that a stalled receiver fails the test at the deadline below
    // instead of blocking it in `put`.
    let sender = thread::spawn(move || {
        for seq in 0..WEIGHTS {
            weights_pub.put(message(seq)).wait().expect("put weights");
        }
        control_pub
            .put(b"resume".to_vec())
            .wait()
            .expect("put control");
    });
    let resumed = control.recv_timeout(PATIENCE);
    assert_eq!(
        resumed.map(|m| m.payload),
        Some(b"resume".to_vec()),
        "the control message was held back behind {WEIGHTS} unread weights"
    );
    sender.join().expect("sender thread");
    // Same session, same priority: the control message came after every weights message.
    let newest = weights.try_recv().expect("the newest weights wait");
    assert!(
        newest.payload == message(WEIGHTS - 1),
        "not the newest weights"
    );
    assert_eq!(weights.key_expr(), "lac/test/weights");
    assert!(weights.try_recv().is_none(), "only the newest is kept");
}
