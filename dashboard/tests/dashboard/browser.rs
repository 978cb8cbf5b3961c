//! The page in a real headless Chromium against a telemetry replayer: history first, then live
//! points, the numbers shown equal to those published (the robot bridge's panel and its trip
//! reason among them), a reload without duplicates, and a reconnection after the server
//! restarts. Saves a screenshot as the test's artifact.

use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use lac_wire::keys;
use lac_wire::msg::{BridgeMode, BridgeTelemetry, Outcome, Telemetry};
use serde_json::{Value, json};

use crate::common::{Net, bridge, episode, eval, forces, heartbeat, learner, without_field};
use crate::http;
use crate::webdriver::Browser;

const RUN: &str = "browser";
/// A second seed of the same config, for the comparison chart.
const SEED_2: &str = "browser-s2";
const WAIT: Duration = Duration::from_secs(20);

fn field(name: &str) -> String {
    format!("return document.querySelector('[data-field=\"{name}\"]').textContent")
}

fn points(chart: &str) -> String {
    format!("return document.getElementById('chart-{chart}').dataset.points")
}

fn expect_fields(browser: &Browser, fields: &[(&str, &str)]) {
    for (name, value) in fields {
        browser.wait_for(&field(name), &json!(value), WAIT);
    }
}

fn expect_points(browser: &Browser, charts: &[(&str, usize)]) {
    for (chart, n) in charts {
        browser.wait_for(&points(chart), &json!(n.to_string()), WAIT);
    }
}

/// Polls `script` (an expression) until it is `expected`.
fn expect_js(browser: &Browser, script: &str, expected: Value) {
    browser.wait_for(&format!("return {script}"), &expected, WAIT);
}

/// A held bridge: a contact force trip at step 4, after a second policy swapped in.
const TRIP: &str = "contact force: |F_env| 61.2 N > 50 N";

fn held_bridge() -> BridgeTelemetry {
    BridgeTelemetry {
        mode: BridgeMode::Held,
        reason: Some(TRIP.to_owned()),
        outcome: Some(Outcome::ForceLimit),
        policy_version: 42,
        swaps: 2,
        rejected_weights: 1,
        max_force_n: 61.2,
        period_jitter_us_p99: 57.25,
        ..bridge(4)
    }
}

/// Waits until the dashboard at `addr` has made `seq` updates.
fn until_seq(addr: SocketAddr, seq: u64) {
    crate::common::until_stats(addr, WAIT, &format!("seq {seq}"), |s| {
        s["seq"].as_u64() >= Some(seq)
    });
}

#[test]
fn chromium_shows_the_telemetry_live_after_a_reload_and_after_a_server_restart() {
    let browser = Browser::start();
    let net = Net::new();
    let listen: SocketAddr = format!("127.0.0.1:{}", lac_transport::free_loopback_port())
        .parse()
        .expect("address");
    let dashboard = net.dashboard(listen, &[RUN, SEED_2], RUN);
    let _tokens = [
        lac_transport::declare_alive(&net.publisher, &keys::alive(RUN, 0)).expect("token"),
        lac_transport::declare_alive(&net.publisher, &keys::alive(RUN, 1)).expect("token"),
        lac_transport::declare_alive(&net.publisher, &keys::learner_alive(RUN)).expect("token"),
    ];

    // History, before any page is open.
    for actor in 0..2 {
        for i in 0..6 {
            net.put(&keys::telemetry_episode(RUN, actor), &episode(actor, i));
        }
    }
    for i in 1..=4 {
        net.put(&keys::telemetry_learner(RUN), &learner(i));
    }
    for i in 1..=2 {
        net.put(&keys::telemetry_eval(RUN), &eval(i));
    }
    for step in 0..3 {
        net.put(&keys::telemetry_forces(RUN, 1), &forces(1, step, 5));
    }
    net.put(&keys::heartbeat(RUN, 1), &heartbeat(1, 600));
    for i in 0..3 {
        net.put(&keys::telemetry_episode(SEED_2, 0), &episode(0, i));
    }
    for step in 1..=3 {
        net.put(&keys::telemetry_bridge(RUN), &bridge(step).into());
    }
    // The probe heartbeat, 3 tokens, and 12 + 4 + 2 + 3 + 1 + 3 + 3 messages.
    until_seq(dashboard.local_addr(), 1 + 3 + 28);

    browser.goto(&dashboard.url());
    browser.wait_for(
        "return document.getElementById('status').textContent",
        &json!("live"),
        WAIT,
    );
    expect_points(
        &browser,
        &[
            ("return", 12),
            ("success", 12),
            ("updates", 4),
            ("loss", 4),
            ("alpha", 4),
            ("q", 4),
            ("replay", 4),
            ("spi", 4),
            ("fenv", 15),
            ("wrist", 15),
            ("depth", 15),
            ("k", 15),
            ("b", 15),
            ("bridge", 3),
        ],
    );
    expect_fields(
        &browser,
        &[
            ("episode.count", "12"),
            ("episode.return", "15.5"),
            ("episode.outcome", "time_limit"),
            ("eval.success_rate", "50 %"),
            ("eval.mean_return", "102"),
            ("learner.updates", "4000"),
            ("learner.updates_per_s", "64.5"),
            ("learner.critic_loss", "0.75"),
            ("learner.actor_loss", "-12.5"),
            ("learner.alpha", "0.0625"),
            ("learner.entropy", "1.25"),
            ("learner.q_mean", "18.25"),
            ("learner.replay_len", "1600"),
            ("learner.samples_per_insert", "32"),
            ("learner.weights_version", "40"),
            ("learner.dropped", "0"),
            ("learner.alive", "alive"),
            ("forces.count", "15"),
            ("forces.source", "actor 1, episode 0, step 2"),
            ("forces.f_env_z", "6"),
            ("forces.depth_mm", "2"),
            ("forces.k_z", "252"),
            ("forces.b_z", "31.5"),
            ("bridge.mode", "armed"),
            ("bridge.dry_run", "no"),
            ("bridge.episode", "1"),
            ("bridge.step", "3"),
            ("bridge.outcome", "in progress"),
            ("bridge.policy_version", "41"),
            ("bridge.swaps", "1"),
            ("bridge.rejected_weights", "0"),
            ("bridge.depth_mm", "3 mm"),
            ("bridge.f_env_norm", "15 N"),
            ("bridge.max_force", "15 N"),
            ("bridge.jitter_p99", "41.5 µs"),
            ("bridge.cycles", "75"),
        ],
    );
    expect_js(
        &browser,
        "document.getElementById('bridge-details').hidden",
        json!(false),
    );
    expect_js(
        &browser,
        "document.getElementById('bridge-reason').hidden",
        json!(true),
    );
    expect_js(
        &browser,
        "document.getElementById('chart-bridge').dataset.series",
        json!("|F_env| (N)|depth (mm)"),
    );
    // Two seeds of one config: the comparison chart, mean ± std over them.
    browser.wait_for(
        "const c = document.getElementById('chart-compare'); \
         return [c.hidden, c.dataset.groups, c.dataset.points]",
        &json!([false, RUN, "60"]),
        WAIT,
    );
    let cell = |actor: u32, col: &str| {
        format!(
            "return document.querySelector('#fleet tr[data-actor=\"{actor}\"] \
             td[data-col=\"{col}\"]').textContent"
        )
    };
    browser.wait_for(
        "return document.querySelectorAll('#fleet tbody tr').length",
        &json!(2),
        WAIT,
    );
    for (col, value) in [
        ("alive", "true"),
        ("steps_per_s", "38.5"),
        ("lag", "2"),
        ("env_steps", "600"),
        ("policy_version", "7"),
    ] {
        browser.wait_for(&cell(1, col), &json!(value), WAIT);
    }
    // Episodes 3 (force limit) and 4 (success) of each actor.
    browser.wait_for(
        "return document.querySelectorAll('#events li').length",
        &json!(4),
        WAIT,
    );
    browser.wait_for(
        "return document.querySelector('#events li').dataset.outcome",
        &json!("success"),
        WAIT,
    );

    // Live: points pushed while the page is open, and bad telemetry that changes nothing.
    let seq = http::get_json(dashboard.local_addr(), "/api/stats")["seq"]
        .as_u64()
        .expect("seq");
    for actor in 0..2 {
        for i in 6..8 {
            net.put(&keys::telemetry_episode(RUN, actor), &episode(actor, i));
        }
    }
    net.put_raw(&keys::telemetry_learner(RUN), b"not json".to_vec());
    net.put(&keys::telemetry_learner(RUN), &learner(5));
    // A bridge state without its mode, then the bridge holding on a contact force trip.
    net.put_raw(
        &keys::telemetry_bridge(RUN),
        without_field(&Telemetry::from(held_bridge()), "mode"),
    );
    net.put(&keys::telemetry_bridge(RUN), &held_bridge().into());
    until_seq(dashboard.local_addr(), seq + 6);
    expect_points(&browser, &[("return", 16), ("updates", 5), ("bridge", 4)]);
    expect_fields(
        &browser,
        &[
            ("episode.count", "16"),
            ("learner.updates_per_s", "65.5"),
            ("stats.dropped_total", "2"),
            ("stats.dropped", "(malformed 2)"),
            ("bridge.mode", "held"),
            ("bridge.reason_label", "held:"),
            ("bridge.reason", TRIP),
            ("bridge.step", "4"),
            ("bridge.outcome", "force_limit"),
            ("bridge.policy_version", "42"),
            ("bridge.swaps", "2"),
            ("bridge.rejected_weights", "1"),
            ("bridge.depth_mm", "4 mm"),
            ("bridge.f_env_norm", "20 N"),
            ("bridge.max_force", "61.2 N"),
            ("bridge.jitter_p99", "57.25 µs"),
        ],
    );
    // The trip stands out: the mode and the reason in the alert style.
    expect_js(
        &browser,
        "[document.getElementById('bridge-mode').dataset.mode, \
         document.getElementById('bridge-reason').hidden, \
         document.getElementById('bridge-reason').dataset.alert, \
         getComputedStyle(document.getElementById('bridge-reason')).backgroundColor]",
        json!(["held", false, "true", "rgb(170, 51, 51)"]),
    );
    let png = browser.screenshot();
    assert!(png.starts_with(b"\x89PNG"), "a PNG screenshot");
    let target = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .expect("the target directory");
    let shot = target.join("dashboard-screenshot.png");
    std::fs::write(&shot, &png).expect("screenshot written");
    println!("screenshot: {} ({} bytes)", shot.display(), png.len());

    // A reload shows the history once, then goes on live.
    browser.refresh();
    browser.wait_for(
        "return document.getElementById('status').textContent",
        &json!("live"),
        WAIT,
    );
    expect_points(
        &browser,
        &[("return", 16), ("updates", 5), ("fenv", 15), ("bridge", 4)],
    );
    expect_fields(
        &browser,
        &[
            ("episode.count", "16"),
            ("bridge.mode", "held"),
            ("bridge.reason", TRIP),
        ],
    );
    net.put(&keys::telemetry_episode(RUN, 0), &episode(0, 8));
    expect_points(&browser, &[("return", 17)]);

    // The server restarts: the page reconnects by itself and shows the new server's series
    // only, without the old points.
    dashboard.shutdown();
    browser.wait_for(
        "return document.getElementById('status').dataset.state",
        &json!("reconnecting"),
        WAIT,
    );
    let dashboard = net.dashboard(listen, &[RUN], RUN);
    for i in 0..3 {
        net.put(&keys::telemetry_episode(RUN, 0), &episode(0, i));
    }
    browser.wait_for(
        "return document.getElementById('status').textContent",
        &json!("live"),
        WAIT,
    );
    expect_points(&browser, &[("return", 3), ("updates", 0), ("bridge", 0)]);
    expect_fields(&browser, &[("bridge.status", "no robot bridge running")]);
    expect_js(
        &browser,
        "document.getElementById('bridge-details').hidden",
        json!(true),
    );
    browser.wait_for(
        "return document.getElementById('chart-compare').hidden",
        &json!(true),
        WAIT,
    );
    expect_fields(
        &browser,
        &[("episode.count", "3"), ("learner.updates", "–")],
    );
    let shown: Value = browser.eval("return document.body.dataset.seq");
    assert!(shown.as_str().is_some(), "the page shows its seq: {shown}");
    dashboard.shutdown();
}
