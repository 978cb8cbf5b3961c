//! The JSON API against real Zenoh: published telemetry comes back as the same numbers (the
//! robot bridge's states too, in the series and the event stream), bad messages are counted
//! and dropped, and ten event streams at once get every update without slowing the publisher.

use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use lac_transport::zenoh::Wait as _;
use lac_wire::keys;
use lac_wire::msg::{self, BridgeMode, BridgeTelemetry, Outcome, Telemetry};
use serde_json::{Value, json};

use crate::common::{
    Net, bridge, episode, eval, forces, heartbeat, learner, until_stats, without_field,
};
use crate::http::{self, EventStream};

const RUN: &str = "api";

fn any_port() -> std::net::SocketAddr {
    "127.0.0.1:0".parse().expect("an address")
}

#[test]
fn the_api_returns_what_was_published_and_counts_bad_telemetry() {
    let net = Net::new();
    let dashboard = net.dashboard(any_port(), &[], RUN);
    let addr = dashboard.local_addr();
    let before = http::get_json(addr, "/api/stats");
    let received_before = before["received"].as_u64().expect("received");

    for actor in 0..2 {
        for i in 0..5 {
            net.put(&keys::telemetry_episode(RUN, actor), &episode(actor, i));
        }
    }
    for i in 1..=3 {
        net.put(&keys::telemetry_learner(RUN), &learner(i));
    }
    for i in 1..=2 {
        net.put(&keys::telemetry_eval(RUN), &eval(i));
    }
    for step in 0..2 {
        net.put(&keys::telemetry_forces(RUN, 1), &forces(1, step, 3));
    }
    net.put(&keys::heartbeat(RUN, 1), &heartbeat(1, 500));
    // A second seed of the same config, and three bad messages.
    net.put(&keys::telemetry_episode("api-s2", 0), &episode(0, 0));
    net.put_raw(
        &keys::telemetry_episode(RUN, 0),
        b"{\"v\":1,\"type\":".to_vec(),
    );
    net.put_raw(
        &keys::telemetry_learner(RUN),
        br#"{"v":2,"type":"learner"}"#.to_vec(),
    );
    net.put(&keys::telemetry_episode(RUN, 0), &episode(1, 9));
    let published = 10 + 3 + 2 + 2 + 1 + 1 + 3;

    let stats = until_stats(addr, Duration::from_secs(10), "every message", |s| {
        // The total alone is not enough: readiness probes (actor 0's heartbeats) still on
        // their way at `before` count too, so it can be reached before the last bad message
        // is in. Each kind this test alone publishes must be complete as well.
        let a = &s["accepted"];
        s["received"].as_u64() >= Some(received_before + published)
            && a["episode"] == 11
            && a["learner"] == 3
            && a["eval"] == 2
            && a["forces"] == 2
            && s["dropped_total"] == 3
    });
    assert_eq!(
        stats["dropped"],
        json!({"key_mismatch": 1, "truncated": 1, "wrong_version": 1}),
        "{stats:#}"
    );
    assert_eq!(stats["zenoh_connected"], true);

    let series = http::get_json(addr, &format!("/api/series?run={RUN}"));
    let run = &series["runs"][RUN];
    assert!(series["runs"]["api-s2"].is_null(), "only the run asked for");
    assert_eq!(run["group"], RUN);
    for actor in 0..2u32 {
        let episodes = run["episodes"][actor.to_string()]
            .as_array()
            .expect("episodes");
        let returns: Vec<f64> = episodes
            .iter()
            .map(|e| e["return"].as_f64().expect("return"))
            .collect();
        let expected: Vec<f64> = (0..5)
            .map(|i| 10.0 * f64::from(actor) + f64::from(i) + 0.5)
            .collect();
        assert_eq!(returns, expected, "actor {actor}");
        assert_eq!(episodes[4]["outcome"], "success");
    }
    // The run's total steps: actor 0's 500 (its heartbeat's 0 is older) plus actor 1's.
    let last = run["episodes"]["1"][4]["run_env_steps"].as_u64();
    assert_eq!(last, Some(1000), "{:#}", run["episodes"]["1"]);
    let learner_points = run["learner"].as_array().expect("learner");
    assert_eq!(learner_points.len(), 3);
    assert_eq!(learner_points[2]["updates_per_s"], 63.5);
    assert_eq!(learner_points[2]["q_mean"], 17.25);
    assert_eq!(learner_points[2]["alpha"], 0.0625);
    assert_eq!(run["eval"][1]["success_rate"], 0.5);
    let forces = run["forces"].as_array().expect("forces");
    assert_eq!(forces.len(), 6);
    assert_eq!(forces[5]["step"], 1);
    assert_eq!(forces[5]["f_env_n"], json!([0.5, -1.25, 3.0]));
    assert_eq!(forces[5]["stiffness_n_per_m"][2], 251.0);
    let events: Vec<(u64, &str)> = run["events"]
        .as_array()
        .expect("events")
        .iter()
        .map(|e| {
            (
                e["actor"].as_u64().unwrap_or(99),
                e["outcome"].as_str().unwrap_or(""),
            )
        })
        .collect();
    assert_eq!(
        events,
        [
            (0, "force_limit"),
            (0, "success"),
            (1, "force_limit"),
            (1, "success")
        ]
    );
    assert_eq!(run["fleet"]["1"]["heartbeat"]["steps_per_s"], 38.5);
    assert_eq!(run["fleet"]["1"]["lag"], 2);

    let runs = http::get_json(addr, "/api/runs");
    let names: Vec<(&str, &str, u64)> = runs
        .as_array()
        .expect("runs")
        .iter()
        .map(|r| {
            (
                r["name"].as_str().unwrap_or(""),
                r["group"].as_str().unwrap_or(""),
                r["episodes"].as_u64().unwrap_or(0),
            )
        })
        .collect();
    assert_eq!(names, [("api", "api", 10), ("api-s2", "api", 1)]);

    let page = http::request(addr, "GET", "/", None).expect("the page");
    assert_eq!(page.status, 200);
    assert!(page.text().contains("<script src=\"/uPlot.iife.min.js\">"));
    let uplot = http::request(addr, "GET", "/uPlot.iife.min.js", None).expect("uPlot");
    assert!(
        uplot.text().contains("uPlot"),
        "the vendored library is served"
    );
    dashboard.shutdown();
}

#[test]
fn the_api_serves_the_bridge_series_and_drops_bridge_messages_that_do_not_belong() {
    const BRIDGE_RUN: &str = "api-bridge";
    let net = Net::new();
    let dashboard = net.dashboard(any_port(), &[BRIDGE_RUN], BRIDGE_RUN);
    let addr = dashboard.local_addr();
    let mut stream = EventStream::open(addr);

    let key = keys::telemetry_bridge(BRIDGE_RUN);
    let held = BridgeTelemetry {
        mode: BridgeMode::Held,
        reason: Some("contact force: |F_env| 61.2 N > 50 N".to_owned()),
        outcome: Some(Outcome::ForceLimit),
        policy_version: 42,
        period_jitter_us_p99: 57.25,
        ..bridge(4)
    };
    for step in 1..=3 {
        net.put(&key, &bridge(step).into());
    }
    net.put(&key, &held.into());
    // Under the learner's key, under a key below the bridge's, and without its depth.
    net.put(&keys::telemetry_learner(BRIDGE_RUN), &bridge(5).into());
    net.put(&format!("{key}/0"), &bridge(6).into());
    net.put_raw(&key, without_field(&Telemetry::from(bridge(7)), "depth_m"));

    let stats = until_stats(addr, Duration::from_secs(10), "every bridge message", |s| {
        s["accepted"]["bridge"] == 4 && s["dropped_total"] == 3
    });
    assert_eq!(
        stats["dropped"],
        json!({"key_mismatch": 1, "malformed": 1, "unknown_key": 1}),
        "{stats:#}"
    );

    let series = http::get_json(addr, &format!("/api/series?run={BRIDGE_RUN}"));
    let run = &series["runs"][BRIDGE_RUN];
    let steps: Vec<u64> = run["bridge"]
        .as_array()
        .expect("the bridge series")
        .iter()
        .map(|b| b["step"].as_u64().expect("step"))
        .collect();
    assert_eq!(steps, [1, 2, 3, 4]);
    assert_eq!(run["bridge"][0]["mode"], "armed");
    assert_eq!(run["bridge"][0]["reason"], Value::Null);
    assert_eq!(run["bridge"][2]["f_env_n"], json!([9.0, 0.0, -12.0]));
    assert_eq!(run["bridge"][2]["depth_m"], 0.003);
    let latest = &run["bridge_latest"];
    assert_eq!(latest, &run["bridge"][3]);
    assert_eq!(latest["mode"], "held");
    assert_eq!(latest["reason"], "contact force: |F_env| 61.2 N > 50 N");
    assert_eq!(latest["outcome"], "force_limit");
    assert_eq!(latest["policy_version"], 42);
    assert_eq!(latest["period_jitter_us_p99"], 57.25);
    assert_eq!(
        run["learner"],
        json!([]),
        "a bridge state is no learner statistic"
    );

    let runs = http::get_json(addr, "/api/runs");
    assert_eq!(runs[0]["name"], BRIDGE_RUN);
    assert_eq!(runs[0]["bridge"], 4);

    // Browsers get each state as a `bridge` update, the held one last.
    let mut pushed = Vec::new();
    while pushed.len() < 4 {
        let event = stream.next().expect("an update within the read timeout");
        let v: Value = serde_json::from_str(&event.data).unwrap_or(Value::Null);
        if event.name == "update" && v["kind"] == "bridge" {
            assert_eq!(v["run"], BRIDGE_RUN);
            pushed.push(v["data"].clone());
        }
    }
    assert_eq!(pushed[3], *latest);
    assert_eq!(
        pushed
            .iter()
            .map(|b| b["step"].as_u64().unwrap_or(0))
            .collect::<Vec<_>>(),
        steps
    );
    dashboard.shutdown();
}

/// Puts `n` episodes, as fast as the publisher takes them or one per `pace`; puts per second.
fn publish_rate(net: &Net, n: u64, first: u64, pace: Option<Duration>) -> f64 {
    let publisher =
        lac_transport::telemetry_publisher(&net.publisher, &keys::telemetry_episode(RUN, 5))
            .expect("publisher");
    let payloads: Vec<Vec<u8>> = (first..first + n)
        .map(|i| msg::encode_json(&episode(5, i)).expect("finite"))
        .collect();
    let start = Instant::now();
    for (i, p) in payloads.into_iter().enumerate() {
        if let Some(pace) = pace {
            let due = start + pace * i as u32;
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
        publisher.put(p).wait().expect("put");
    }
    n as f64 / start.elapsed().as_secs_f64()
}

/// The store's `seq` once it has stopped growing for half a second.
fn settled_seq(addr: std::net::SocketAddr) -> u64 {
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut last = u64::MAX;
    loop {
        let seq = http::get_json(addr, "/api/stats")["seq"]
            .as_u64()
            .expect("seq");
        if seq == last {
            return seq;
        }
        assert!(Instant::now() < deadline, "the dashboard never settled");
        last = seq;
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// An event stream that is requested and then never read: a browser tab that hangs.
fn stalled_stream(addr: std::net::SocketAddr) -> std::net::TcpStream {
    let mut stream = std::net::TcpStream::connect(addr).expect("connect");
    std::io::Write::write_all(
        &mut stream,
        format!("GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes(),
    )
    .expect("request");
    stream
}

#[test]
fn ten_event_streams_get_every_update_and_stalled_ones_do_not_slow_the_publisher() {
    const CLIENTS: usize = 10;
    const MESSAGES: u64 = 5000;
    /// Far above any run's telemetry rate (tens a second), low enough that Drop loses none.
    const PACE: Duration = Duration::from_micros(500);
    let net = Net::new();
    let dashboard = net.dashboard(any_port(), &[RUN], RUN);
    let addr = dashboard.local_addr();

    // Ten browsers that never read: nothing they do may reach the publisher.
    // The best of three rounds each: this machine's other load makes one round noisy.
    let best_of_3 = |first: u64| {
        (0..3)
            .map(|round| publish_rate(&net, MESSAGES, first + round * MESSAGES, None))
            .fold(0.0, f64::max)
    };
    let seq_start = settled_seq(addr);
    let alone = best_of_3(0);
    let seq_alone = settled_seq(addr);
    let stalled: Vec<_> = (0..CLIENTS).map(|_| stalled_stream(addr)).collect();
    until_stats(addr, Duration::from_secs(10), "ten stalled streams", |s| {
        s["sse_clients"].as_u64() == Some(CLIENTS as u64)
    });
    let beside_stalled = best_of_3(3 * MESSAGES);
    let seq_stalled = settled_seq(addr);
    drop(stalled);
    until_stats(
        addr,
        Duration::from_secs(20),
        "the stalled streams gone",
        |s| s["sse_clients"] == 0,
    );

    // Ten browsers that read: each gets every update once, in order.
    let ready = Arc::new(Barrier::new(CLIENTS + 1));
    let readers: Vec<_> = (0..CLIENTS)
        .map(|_| {
            let ready = Arc::clone(&ready);
            std::thread::spawn(move || {
                let mut stream = EventStream::open(addr);
                ready.wait();
                let (mut updates, mut resyncs) = (Vec::new(), 0);
                // Until the dashboard shuts down and ends the stream.
                while let Some(event) = stream.next() {
                    match event.name.as_str() {
                        "update" => {
                            let v: Value = serde_json::from_str(&event.data).expect("json");
                            updates.push(v["seq"].as_u64().expect("seq"));
                        }
                        "resync" => resyncs += 1,
                        _ => {}
                    }
                }
                (updates, resyncs)
            })
        })
        .collect();
    ready.wait();
    until_stats(addr, Duration::from_secs(10), "ten event streams", |s| {
        s["sse_clients"].as_u64() == Some(CLIENTS as u64)
    });
    let seq_before = settled_seq(addr);
    let paced = publish_rate(&net, MESSAGES, 6 * MESSAGES, Some(PACE));
    let seq_after = settled_seq(addr);
    let delivered = seq_after - seq_before;
    println!(
        "publisher, best of 3 x {MESSAGES} puts: {alone:.0} puts/s alone, {beside_stalled:.0} \
         puts/s beside {CLIENTS} stalled event streams (the dashboard accepted {} and {} of \
         the {} puts of each: Drop sheds what it cannot take), then {paced:.0} puts/s paced to \
         {CLIENTS} streams read (accepted {delivered} of {MESSAGES}, each delivered to all)",
        seq_alone - seq_start,
        seq_stalled - seq_alone,
        3 * MESSAGES
    );
    dashboard.shutdown();
    assert!(
        seq_stalled > seq_alone,
        "nothing reached the dashboard beside stalled streams"
    );
    assert!(
        delivered >= MESSAGES * 9 / 10,
        "the dashboard lost paced messages: {delivered} of {MESSAGES}"
    );
    let expected: Vec<u64> = (seq_before + 1..=seq_after).collect();
    for (i, reader) in readers.into_iter().enumerate() {
        let (updates, resyncs) = reader.join().expect("reader");
        assert_eq!(resyncs, 0, "stream {i} fell behind");
        assert!(
            updates == expected,
            "stream {i}: {} updates, not every one of {}..={} once in order",
            updates.len(),
            seq_before + 1,
            seq_after
        );
    }
    // A publisher held back by the stalled streams would all but stop (they never read): the
    // bound is far below the rate alone because the test shares two cores with the rest of the
    // suite (0.08 and 0.39 of the rate alone seen under full CI runs, 0.8-2.3 on an idle
    // machine).
    assert!(
        beside_stalled > 0.02 * alone,
        "stalled browsers slowed the publisher: {beside_stalled:.0} puts/s against {alone:.0}"
    );
}
