//! `Latest` and `fetch_latest`: nothing before the first value, the newest one after it, to a
//! session that joined late.

use std::time::{Duration, Instant};

use lac_transport::{Latest, fetch_latest};

use crate::common::{client, router};

#[test]
fn nothing_is_served_before_the_first_set_and_within_the_timeout() {
    let (router, endpoint) = router();
    let _latest = Latest::new(&router, "lac/test/latest/empty").expect("latest");
    let asker = client(&endpoint);
    let timeout = Duration::from_secs(2);
    let started = Instant::now();
    let got = fetch_latest(&asker, "lac/test/latest/empty", timeout).expect("fetch");
    let elapsed = started.elapsed();
    assert_eq!(got, None);
    assert!(
        elapsed < timeout + Duration::from_millis(500),
        "took {elapsed:?}"
    );
    eprintln!("fetch_latest before any set: None after {elapsed:?}");
    // Nobody there at all: None too, within the timeout.
    let started = Instant::now();
    let got = fetch_latest(&asker, "lac/test/latest/nobody", Duration::from_millis(500));
    assert_eq!(got.expect("fetch"), None);
    assert!(started.elapsed() < Duration::from_secs(2));
}

#[test]
fn a_late_joiner_gets_the_newest_value() {
    let (router, endpoint) = router();
    let latest = Latest::new(&router, "lac/test/latest/weights").expect("latest");
    assert_eq!(latest.key(), "lac/test/latest/weights");
    latest.set(vec![1; 1000]);
    let newest: Vec<u8> = (0..300_000u32).map(|i| (i % 251) as u8).collect();
    latest.set(newest.clone());

    let late = client(&endpoint);
    let mut times = Vec::new();
    for _ in 0..20 {
        let started = Instant::now();
        let got = fetch_latest(&late, "lac/test/latest/weights", Duration::from_secs(5))
            .expect("fetch")
            .expect("a value is served");
        times.push(started.elapsed());
        assert!(got == newest, "not the newest value");
    }
    times.sort();
    eprintln!(
        "fetch_latest of 300 KB through the router: p50 {:?}, max {:?}",
        times[times.len() / 2],
        times[times.len() - 1]
    );
    assert!(times[times.len() / 2] < Duration::from_secs(1));

    // A newer value replaces it for the next asker.
    latest.set(b"v3".to_vec());
    let got =
        fetch_latest(&late, "lac/test/latest/weights", Duration::from_secs(5)).expect("fetch");
    assert_eq!(got.as_deref(), Some(&b"v3"[..]));
}
