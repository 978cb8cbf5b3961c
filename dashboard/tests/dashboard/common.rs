//! What every dashboard test needs: a Zenoh router on a free loopback port, a client session to
//! publish from, a dashboard following it, and the known telemetry a replayer publishes.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use dashboard::{Dashboard, DashboardConfig};
use lac_transport::zenoh::Wait as _;
use lac_transport::{TransportConfig, zenoh::Session};
use lac_wire::keys;
use lac_wire::msg::{
    self, ActorLag, BridgeMode, BridgeTelemetry, EpisodeTelemetry, EvalTelemetry, ForceSample,
    ForceTelemetry, Heartbeat, LearnerTelemetry, Outcome, Telemetry,
};
use serde_json::Value;

use crate::http;

/// A router and a publishing client on loopback.
pub struct Net {
    pub endpoint: String,
    _router: Session,
    pub publisher: Session,
}

impl Net {
    pub fn new() -> Net {
        let endpoint = format!("tcp/127.0.0.1:{}", lac_transport::free_loopback_port());
        let router = lac_transport::open(&TransportConfig::router(&endpoint)).expect("router");
        let publisher =
            lac_transport::open(&TransportConfig::client(&endpoint)).expect("publisher");
        Net {
            endpoint,
            _router: router,
            publisher,
        }
    }

    /// A dashboard on `listen` following `runs`, once it receives what is published.
    pub fn dashboard(&self, listen: SocketAddr, runs: &[&str], probe_run: &str) -> Dashboard {
        let cfg = DashboardConfig::new(
            listen,
            &self.endpoint,
            runs.iter().map(|r| (*r).to_owned()).collect(),
        );
        let dashboard = Dashboard::start(cfg).expect("the dashboard starts");
        self.wait_ready(dashboard.local_addr(), probe_run);
        dashboard
    }

    /// Publishes actor 0's heartbeat in `run` until the dashboard at `addr` shows it: from
    /// then on, the dashboard's subscriptions reach the publisher.
    pub fn wait_ready(&self, addr: SocketAddr, run: &str) {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            self.put(&keys::heartbeat(run, 0), &heartbeat(0, 0));
            let series = http::get_json(addr, &format!("/api/series?run={run}"));
            if !series["runs"][run]["fleet"]["0"]["heartbeat"].is_null() {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "the dashboard at {addr} saw no heartbeat within 20 s"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Publishes raw bytes on `key` with telemetry QoS.
    pub fn put_raw(&self, key: &str, bytes: Vec<u8>) {
        lac_transport::telemetry_publisher(&self.publisher, key)
            .expect("publisher")
            .put(bytes)
            .wait()
            .expect("put");
    }

    /// Publishes one telemetry message on `key`.
    pub fn put(&self, key: &str, t: &Telemetry) {
        self.put_raw(key, msg::encode_json(t).expect("finite"));
    }
}

/// Polls `ok` on `/api/stats` until it holds, within `limit`; the last stats.
pub fn until_stats(
    addr: SocketAddr,
    limit: Duration,
    what: &str,
    ok: impl Fn(&Value) -> bool,
) -> Value {
    let deadline = Instant::now() + limit;
    loop {
        let stats = http::get_json(addr, "/api/stats");
        if ok(&stats) {
            return stats;
        }
        assert!(
            Instant::now() < deadline,
            "no {what} within {limit:?}; stats: {stats:#}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

pub fn heartbeat(actor: u32, env_steps: u64) -> Telemetry {
    Telemetry::Heartbeat(Heartbeat {
        actor,
        policy_version: 7,
        env_steps,
        episodes: env_steps / 100,
        steps_per_s: 38.5,
        paused: false,
        wall_time_s: msg::unix_time_s(),
    })
}

/// Episode `index` of `actor`: 100 steps each, return `10 * actor + index`, every fifth a
/// success, episode 3 a force-limit stop.
pub fn episode(actor: u32, index: u64) -> Telemetry {
    let outcome = if index % 5 == 4 {
        Outcome::Success
    } else if index == 3 {
        Outcome::ForceLimit
    } else {
        Outcome::TimeLimit
    };
    Telemetry::Episode(EpisodeTelemetry {
        actor,
        episode: index,
        env_steps: 100 * (index + 1),
        episode_return: 10.0 * f64::from(actor) + index as f64 + 0.5,
        steps: 100,
        outcome,
        success: outcome == Outcome::Success,
        max_force_n: 20.0 + index as f64,
        policy_version: index,
        wall_time_s: msg::unix_time_s(),
    })
}

/// Learner statistics number `i`.
pub fn learner(i: u64) -> Telemetry {
    Telemetry::Learner(LearnerTelemetry {
        updates: 1000 * i,
        updates_per_s: 60.0 + i as f64 + 0.5,
        env_steps: 500 * i,
        replay_len: 400 * i,
        samples_per_insert: 32.0,
        target_samples_per_insert: 32.0,
        critic_loss: Some(0.75),
        actor_loss: Some(-12.5),
        alpha: Some(0.0625),
        entropy: Some(1.25),
        q_mean: Some(14.25 + i as f64),
        weights_version: 10 * i,
        actors: vec![
            ActorLag {
                actor: 0,
                policy_version: 10 * i,
                lag: 0,
                last_seen_s: 0.25,
            },
            ActorLag {
                actor: 1,
                policy_version: 10 * i,
                lag: 2,
                last_seen_s: 0.5,
            },
        ],
        dropped: Default::default(),
        wall_time_s: msg::unix_time_s(),
    })
}

pub fn eval(i: u64) -> Telemetry {
    Telemetry::Eval(EvalTelemetry {
        env_steps: 500 * i,
        updates: 1000 * i,
        episodes: 20,
        success_rate: 0.25 * i as f64,
        mean_return: 100.0 + i as f64,
        mean_steps: 97.5,
        policy_version: 10 * i,
        wall_time_s: msg::unix_time_s(),
    })
}

/// Step `step` of episode 0 of `actor`: `n` samples, F_env z = `step + k`, depth `step` mm.
pub fn forces(actor: u32, step: u32, n: usize) -> Telemetry {
    let samples = (0..n)
        .map(|k| {
            let t = 0.05 * f64::from(step) + 0.01 * k as f64;
            ForceSample {
                t_s: t,
                f_env_n: [0.5, -1.25, f64::from(step) + k as f64],
                wrist_force_n: [[1.0, 2.0, -3.0], [-1.0, -2.0, 3.5]],
                depth_m: 0.001 * f64::from(step),
                stiffness_n_per_m: [400.0, 400.0, 250.0 + f64::from(step)],
                damping_ns_per_m: [40.0, 40.0, 31.5],
            }
        })
        .collect();
    Telemetry::Forces(ForceTelemetry {
        actor,
        episode: 0,
        step,
        dt_s: 0.002,
        decimation: 5,
        samples,
    })
}

/// The robot bridge armed at `step` of its episode 1 with policy 41: |F_env| `5 * step` N,
/// depth `step` mm, period jitter p99 41.5 µs.
pub fn bridge(step: u32) -> BridgeTelemetry {
    let k = f64::from(step);
    BridgeTelemetry {
        mode: BridgeMode::Armed,
        dry_run: false,
        reason: None,
        episode: 1,
        step,
        outcome: None,
        policy_version: 41,
        rejected_weights: 0,
        swaps: 1,
        f_env_n: [3.0 * k, 0.0, -4.0 * k],
        depth_m: 0.001 * k,
        max_force_n: 5.0 * k,
        cycles: 25 * u64::from(step),
        period_jitter_us_p99: 41.5,
        wall_time_s: msg::unix_time_s(),
    }
}

/// The JSON of `t` without its field `field`: a message every decoder refuses as `malformed`.
pub fn without_field(t: &Telemetry, field: &str) -> Vec<u8> {
    let mut value: Value =
        serde_json::from_slice(&msg::encode_json(t).expect("finite")).expect("JSON");
    let removed = value
        .as_object_mut()
        .and_then(|fields| fields.remove(field));
    assert!(removed.is_some(), "no field {field} to remove");
    serde_json::to_vec(&value).expect("JSON")
}
