//! The dashboard's memory: every run's telemetry in bounded series, and the counters of what
//! was received and what was dropped.
//!
//! [`Store::ingest`] takes one Zenoh message (its key and raw payload), decodes it with
//! `lac-wire`, checks that it belongs under its key, and files it; it returns the [`Update`] to
//! push to browsers, or counts the message as dropped by its decode-error label. Nothing here
//! knows HTTP or Zenoh sessions: it is bytes and keys in, series out.

use std::collections::{BTreeMap, VecDeque};

use lac_wire::keys;
use lac_wire::msg::{
    self, BridgeTelemetry, EpisodeTelemetry, EvalTelemetry, ForceSample, ForceTelemetry, Heartbeat,
    LearnerTelemetry, Outcome, Telemetry,
};
use serde::Serialize;

/// How many points each series keeps; the oldest go first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Episodes kept per actor.
    pub episodes_per_actor: usize,
    /// Learner statistics kept per run (one a second: 10 000 is close to three hours).
    pub learner: usize,
    /// Evaluation rounds kept per run.
    pub eval: usize,
    /// Low-level force samples kept per run.
    pub force_samples: usize,
    /// Events (successes, safety terminations) kept per run.
    pub events: usize,
    /// Robot bridge states kept per run (ten a second: 6 000 is ten minutes).
    pub bridge: usize,
    /// Runs kept at most; telemetry of a further run is dropped as `too_many_runs`.
    pub runs: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            episodes_per_actor: 10_000,
            learner: 10_000,
            eval: 1_000,
            force_samples: 5_000,
            events: 1_000,
            bridge: 6_000,
            runs: 64,
        }
    }
}

/// A bounded FIFO that forgets its oldest element when full; serialized as a JSON array,
/// oldest first.
#[derive(Debug, Clone)]
pub struct Ring<T> {
    items: VecDeque<T>,
    capacity: usize,
}

impl<T> Ring<T> {
    fn new(capacity: usize) -> Self {
        Ring {
            items: VecDeque::new(),
            capacity: capacity.max(1),
        }
    }

    fn push(&mut self, item: T) {
        if self.items.len() == self.capacity {
            self.items.pop_front();
        }
        self.items.push_back(item);
    }

    /// The elements, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &T> {
        self.items.iter()
    }

    /// How many elements it holds.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }
}

impl<T: Serialize> Serialize for Ring<T> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_seq(&self.items)
    }
}

/// An episode as the dashboard keeps it: the actor's message and the run's total.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodePoint {
    /// The message as the actor sent it.
    #[serde(flatten)]
    pub episode: EpisodeTelemetry,
    /// The run's environment steps when the episode arrived: the sum of every actor's latest
    /// reported `env_steps` (episodes and heartbeats), the x axis all actors share with the
    /// learner's and the evaluation's `env_steps`.
    pub run_env_steps: u64,
}

/// One low-level force sample with the step it belongs to.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ForcePoint {
    /// The actor's id.
    pub actor: u32,
    /// The actor-local episode index.
    pub episode: u64,
    /// The high-level step within the episode.
    pub step: u32,
    /// The sample.
    #[serde(flatten)]
    pub sample: ForceSample,
}

/// Something a researcher wants to see in a list: an episode that succeeded or was stopped for
/// safety (a time limit is no event).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    /// The actor's id.
    pub actor: u32,
    /// The actor-local episode index.
    pub episode: u64,
    /// How the episode ended (`success`, `force_limit`, `chain_violated`, `unreachable`).
    pub outcome: Outcome,
    /// The largest contact force in the episode, N.
    pub max_force_n: f64,
    /// The run's environment steps then.
    pub run_env_steps: u64,
    /// When the episode ended, s since the Unix epoch.
    pub wall_time_s: f64,
}

/// One actor as the fleet table shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct FleetEntry {
    /// Whether its liveliness token is held now (`None`: never seen).
    pub alive: Option<bool>,
    /// Its last heartbeat.
    pub heartbeat: Option<Heartbeat>,
    /// Its policy lag as the learner last reported it (weights version minus its version).
    pub lag: Option<i64>,
    /// Its latest `env_steps` (from a heartbeat or an episode).
    pub env_steps: u64,
}

/// Everything kept of one run.
#[derive(Debug, Clone, Serialize)]
pub struct RunSeries {
    /// Finished episodes by actor, oldest first.
    pub episodes: BTreeMap<u32, Ring<EpisodePoint>>,
    /// Learner statistics, oldest first.
    pub learner: Ring<LearnerTelemetry>,
    /// Evaluation rounds, oldest first.
    pub eval: Ring<EvalTelemetry>,
    /// Low-level force samples of the steps actors chose to show, oldest first.
    pub forces: Ring<ForcePoint>,
    /// Successes and safety terminations, oldest first.
    pub events: Ring<Event>,
    /// Every actor heard of, by id.
    pub fleet: BTreeMap<u32, FleetEntry>,
    /// Whether the learner's liveliness token is held (`None`: never seen).
    pub learner_alive: Option<bool>,
    /// The robot bridge's states, oldest first.
    pub bridge: Ring<BridgeTelemetry>,
    /// The robot bridge's latest state (`None`: no bridge has reported in this run).
    pub bridge_latest: Option<BridgeTelemetry>,
}

impl RunSeries {
    fn new(limits: &Limits) -> Self {
        RunSeries {
            episodes: BTreeMap::new(),
            learner: Ring::new(limits.learner),
            eval: Ring::new(limits.eval),
            forces: Ring::new(limits.force_samples),
            events: Ring::new(limits.events),
            fleet: BTreeMap::new(),
            learner_alive: None,
            bridge: Ring::new(limits.bridge),
            bridge_latest: None,
        }
    }

    fn run_env_steps(&self) -> u64 {
        self.fleet.values().map(|f| f.env_steps).sum()
    }

    /// Episodes kept, all actors together.
    pub fn episode_count(&self) -> usize {
        self.episodes.values().map(|r| r.items.len()).sum()
    }
}

/// What one accepted message changed, as pushed to browsers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Update {
    /// The store's message counter after this one: a browser that holds a snapshot taken at
    /// `seq` applies only updates with a larger `seq`.
    pub seq: u64,
    /// The run it belongs to.
    pub run: String,
    /// What changed.
    #[serde(flatten)]
    pub change: Change,
}

/// The part of a run one message changed.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", content = "data", rename_all = "snake_case")]
pub enum Change {
    /// A finished episode (and the event it makes, if any).
    Episode {
        /// The episode.
        point: EpisodePoint,
        /// The success or safety stop it was, if it was one.
        event: Option<Event>,
    },
    /// Force samples.
    Forces(Vec<ForcePoint>),
    /// Learner statistics (lags in the fleet updated from them).
    Learner(LearnerTelemetry),
    /// An evaluation round.
    Eval(EvalTelemetry),
    /// An actor's heartbeat.
    Heartbeat(Heartbeat),
    /// The robot bridge's state.
    Bridge(BridgeTelemetry),
    /// A liveliness token came or went: an actor's (`actor` set) or the learner's.
    Presence {
        /// The actor, or `None` for the learner.
        actor: Option<u32>,
        /// Whether the token is held now.
        alive: bool,
    },
}

/// Counters of what came in, for `/api/stats`.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Counters {
    /// Messages received, accepted or not.
    pub received: u64,
    /// Messages accepted, by type.
    pub accepted: BTreeMap<String, u64>,
    /// Messages dropped, by reason: a `lac-wire` decode-error label (`malformed`, `truncated`,
    /// `wrong_version`, ...), `key_mismatch` (a message under another type's or actor's key),
    /// `unknown_key` (a key no telemetry lives under) or `too_many_runs`.
    pub dropped: BTreeMap<String, u64>,
}

impl Counters {
    /// Messages dropped, all reasons together.
    pub fn dropped_total(&self) -> u64 {
        self.dropped.values().sum()
    }
}

/// Every run's series and the counters.
#[derive(Debug)]
pub struct Store {
    limits: Limits,
    runs: BTreeMap<String, RunSeries>,
    counters: Counters,
    seq: u64,
}

/// Where a key says a message comes from.
enum Source {
    Episode(u32),
    Forces(u32),
    Learner,
    Eval,
    Heartbeat(u32),
    Bridge,
}

/// The run and source a key names, for the keys the dashboard subscribes to.
fn parse_key(key: &str) -> Option<(&str, Source)> {
    let mut parts = key.split('/');
    let (Some(keys::PREFIX), Some(run)) = (parts.next(), parts.next()) else {
        return None;
    };
    let rest: Vec<&str> = parts.collect();
    let source = match rest.as_slice() {
        ["telemetry", "learner"] => Source::Learner,
        ["telemetry", "eval"] => Source::Eval,
        ["telemetry", "bridge"] => Source::Bridge,
        ["telemetry", "episode", _] => Source::Episode(keys::actor_from_key(key)?),
        ["telemetry", "forces", _] => Source::Forces(keys::actor_from_key(key)?),
        ["actors", _, "heartbeat"] => Source::Heartbeat(keys::actor_from_key(key)?),
        _ => return None,
    };
    Some((run, source))
}

impl Store {
    /// An empty store keeping at most `limits`.
    pub fn new(limits: Limits) -> Self {
        Store {
            limits,
            runs: BTreeMap::new(),
            counters: Counters::default(),
            seq: 0,
        }
    }

    /// The message counter: how many updates the store has made.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// The counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Every run's series, by name.
    pub fn runs(&self) -> &BTreeMap<String, RunSeries> {
        &self.runs
    }

    fn drop_as(&mut self, reason: &str) -> Option<Update> {
        *self.counters.dropped.entry(reason.to_owned()).or_default() += 1;
        None
    }

    fn run_mut(&mut self, run: &str) -> Option<&mut RunSeries> {
        if !self.runs.contains_key(run) && self.runs.len() >= self.limits.runs {
            return None;
        }
        let limits = self.limits;
        Some(
            self.runs
                .entry(run.to_owned())
                .or_insert_with(|| RunSeries::new(&limits)),
        )
    }

    /// Files one message received on `key`; the update for browsers, or `None` when it was
    /// dropped (and counted).
    pub fn ingest(&mut self, key: &str, payload: &[u8]) -> Option<Update> {
        self.counters.received += 1;
        let Some((run, source)) = parse_key(key) else {
            return self.drop_as("unknown_key");
        };
        let telemetry = match msg::decode_telemetry(payload) {
            Ok(t) => t,
            Err(err) => return self.drop_as(err.kind()),
        };
        let matches = match (&source, &telemetry) {
            (Source::Episode(a), Telemetry::Episode(e)) => *a == e.actor,
            (Source::Forces(a), Telemetry::Forces(f)) => *a == f.actor,
            (Source::Heartbeat(a), Telemetry::Heartbeat(h)) => *a == h.actor,
            (Source::Learner, Telemetry::Learner(_))
            | (Source::Eval, Telemetry::Eval(_))
            | (Source::Bridge, Telemetry::Bridge(_)) => true,
            _ => false,
        };
        if !matches {
            return self.drop_as("key_mismatch");
        }
        let run = run.to_owned();
        let limits = self.limits;
        let Some(series) = self.run_mut(&run) else {
            return self.drop_as("too_many_runs");
        };
        let (type_name, change) = match telemetry {
            Telemetry::Episode(episode) => {
                let entry = series.fleet.entry(episode.actor).or_default();
                entry.env_steps = entry.env_steps.max(episode.env_steps);
                let point = EpisodePoint {
                    run_env_steps: series.run_env_steps(),
                    episode,
                };
                let event = (point.episode.outcome != Outcome::TimeLimit).then_some(Event {
                    actor: point.episode.actor,
                    episode: point.episode.episode,
                    outcome: point.episode.outcome,
                    max_force_n: point.episode.max_force_n,
                    run_env_steps: point.run_env_steps,
                    wall_time_s: point.episode.wall_time_s,
                });
                series
                    .episodes
                    .entry(point.episode.actor)
                    .or_insert_with(|| Ring::new(limits.episodes_per_actor))
                    .push(point.clone());
                if let Some(event) = &event {
                    series.events.push(event.clone());
                }
                ("episode", Change::Episode { point, event })
            }
            Telemetry::Forces(forces) => {
                let ForceTelemetry {
                    actor,
                    episode,
                    step,
                    samples,
                    ..
                } = forces;
                let points: Vec<ForcePoint> = samples
                    .into_iter()
                    .map(|sample| ForcePoint {
                        actor,
                        episode,
                        step,
                        sample,
                    })
                    .collect();
                for p in &points {
                    series.forces.push(p.clone());
                }
                ("forces", Change::Forces(points))
            }
            Telemetry::Learner(learner) => {
                for lag in &learner.actors {
                    series.fleet.entry(lag.actor).or_default().lag = Some(lag.lag);
                }
                series.learner.push(learner.clone());
                ("learner", Change::Learner(learner))
            }
            Telemetry::Eval(eval) => {
                series.eval.push(eval.clone());
                ("eval", Change::Eval(eval))
            }
            Telemetry::Bridge(bridge) => {
                series.bridge.push(bridge.clone());
                series.bridge_latest = Some(bridge.clone());
                ("bridge", Change::Bridge(bridge))
            }
            Telemetry::Heartbeat(heartbeat) => {
                let entry = series.fleet.entry(heartbeat.actor).or_default();
                entry.env_steps = entry.env_steps.max(heartbeat.env_steps);
                entry.heartbeat = Some(heartbeat.clone());
                ("heartbeat", Change::Heartbeat(heartbeat))
            }
        };
        *self
            .counters
            .accepted
            .entry(type_name.to_owned())
            .or_default() += 1;
        self.seq += 1;
        Some(Update {
            seq: self.seq,
            run,
            change,
        })
    }

    /// Records that a liveliness token under `key` (an actor's `alive` or the learner's) came
    /// (`alive`) or went; `None` for a key of neither kind.
    pub fn presence(&mut self, key: &str, alive: bool) -> Option<Update> {
        let mut parts = key.split('/');
        let (Some(keys::PREFIX), Some(run)) = (parts.next(), parts.next()) else {
            return None;
        };
        let run = run.to_owned();
        let actor = if key == keys::learner_alive(&run) {
            None
        } else {
            Some(keys::actor_from_key(key).filter(|_| key.ends_with("/alive"))?)
        };
        let series = self.run_mut(&run)?;
        match actor {
            Some(id) => series.fleet.entry(id).or_default().alive = Some(alive),
            None => series.learner_alive = Some(alive),
        }
        self.seq += 1;
        Some(Update {
            seq: self.seq,
            run,
            change: Change::Presence { actor, alive },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(actor: u32, index: u64, env_steps: u64, outcome: Outcome) -> Vec<u8> {
        msg::encode_json(&Telemetry::Episode(EpisodeTelemetry {
            actor,
            episode: index,
            env_steps,
            episode_return: index as f64,
            steps: 10,
            outcome,
            success: outcome == Outcome::Success,
            max_force_n: 1.0,
            policy_version: 0,
            wall_time_s: 1.0,
        }))
        .expect("finite")
    }

    #[test]
    fn series_are_bounded_and_keep_the_newest() {
        let mut store = Store::new(Limits {
            episodes_per_actor: 3,
            ..Limits::default()
        });
        for i in 0..5 {
            let key = keys::telemetry_episode("r", 1);
            assert!(
                store
                    .ingest(&key, &episode(1, i, 10 * (i + 1), Outcome::TimeLimit))
                    .is_some()
            );
        }
        let kept: Vec<u64> = store.runs()["r"].episodes[&1]
            .iter()
            .map(|p| p.episode.episode)
            .collect();
        assert_eq!(kept, [2, 3, 4]);
        assert_eq!(store.seq(), 5);
    }

    #[test]
    fn run_env_steps_add_up_every_actors_latest() {
        let mut store = Store::new(Limits::default());
        store.ingest(
            &keys::telemetry_episode("r", 0),
            &episode(0, 0, 100, Outcome::TimeLimit),
        );
        let update = store
            .ingest(
                &keys::telemetry_episode("r", 1),
                &episode(1, 0, 40, Outcome::Success),
            )
            .expect("accepted");
        let Change::Episode { point, event } = update.change else {
            panic!("an episode: {update:?}");
        };
        assert_eq!(point.run_env_steps, 140);
        assert_eq!(event.map(|e| e.outcome), Some(Outcome::Success));
    }

    #[test]
    fn bad_messages_are_counted_by_reason() {
        let mut store = Store::new(Limits::default());
        let key = keys::telemetry_episode("r", 1);
        assert!(store.ingest(&key, b"{not json").is_none());
        assert!(store.ingest(&key, br#"{"v":9,"type":"episode"}"#).is_none());
        assert!(
            store
                .ingest(&key, &episode(2, 0, 1, Outcome::TimeLimit))
                .is_none()
        );
        assert!(
            store
                .ingest("lac/r/other", &episode(1, 0, 1, Outcome::TimeLimit))
                .is_none()
        );
        let dropped = &store.counters().dropped;
        assert_eq!(dropped["malformed"], 1);
        assert_eq!(dropped["wrong_version"], 1);
        assert_eq!(dropped["key_mismatch"], 1);
        assert_eq!(dropped["unknown_key"], 1);
        assert_eq!(store.counters().received, 4);
        assert_eq!(store.seq(), 0);
        assert!(store.runs().is_empty());
    }

    fn bridge(step: u32, mode: msg::BridgeMode, reason: Option<&str>) -> BridgeTelemetry {
        BridgeTelemetry {
            mode,
            dry_run: false,
            reason: reason.map(str::to_owned),
            episode: 1,
            step,
            outcome: None,
            policy_version: 4,
            rejected_weights: 0,
            swaps: 1,
            f_env_n: [0.0, 0.0, f64::from(step)],
            depth_m: 0.001 * f64::from(step),
            max_force_n: f64::from(step),
            cycles: 25 * u64::from(step),
            period_jitter_us_p99: 12.5,
            wall_time_s: 1.0 + f64::from(step),
        }
    }

    fn bridge_json(b: BridgeTelemetry) -> Vec<u8> {
        msg::encode_json(&Telemetry::Bridge(b)).expect("finite")
    }

    #[test]
    fn bridge_states_are_bounded_and_the_latest_is_kept() {
        let mut store = Store::new(Limits {
            bridge: 2,
            ..Limits::default()
        });
        let key = keys::telemetry_bridge("r");
        for step in 0..3 {
            let update = store
                .ingest(
                    &key,
                    &bridge_json(bridge(step, msg::BridgeMode::Armed, None)),
                )
                .expect("accepted");
            assert_eq!(
                update.change,
                Change::Bridge(bridge(step, msg::BridgeMode::Armed, None))
            );
            assert_eq!(update.run, "r");
        }
        let held = bridge(3, msg::BridgeMode::Held, Some("contact force above 50 N"));
        store.ingest(&key, &bridge_json(held.clone()));
        let run = &store.runs()["r"];
        let steps: Vec<u32> = run.bridge.iter().map(|b| b.step).collect();
        assert_eq!(steps, [2, 3]);
        assert_eq!(run.bridge_latest.as_ref(), Some(&held));
        assert_eq!(store.counters().accepted["bridge"], 4);
        assert_eq!(store.seq(), 4);
        let json = serde_json::to_value(run).expect("serializes");
        assert_eq!(json["bridge"].as_array().map(Vec::len), Some(2));
        assert_eq!(json["bridge_latest"]["mode"], "held");
        assert_eq!(json["bridge_latest"]["reason"], "contact force above 50 N");
    }

    #[test]
    fn bridge_messages_belong_under_the_bridge_key_only() {
        let mut store = Store::new(Limits::default());
        let state = bridge_json(bridge(0, msg::BridgeMode::Armed, None));
        // A bridge state under the learner's key, a learner's statistics under the bridge's.
        assert!(
            store
                .ingest(&keys::telemetry_learner("r"), &state)
                .is_none()
        );
        let learner = msg::encode_json(&Telemetry::Learner(LearnerTelemetry {
            updates: 0,
            updates_per_s: 0.0,
            env_steps: 0,
            replay_len: 0,
            samples_per_insert: 0.0,
            target_samples_per_insert: 32.0,
            critic_loss: None,
            actor_loss: None,
            alpha: None,
            entropy: None,
            q_mean: None,
            weights_version: 0,
            actors: Vec::new(),
            dropped: BTreeMap::new(),
            wall_time_s: 1.0,
        }))
        .expect("finite");
        assert!(
            store
                .ingest(&keys::telemetry_bridge("r"), &learner)
                .is_none()
        );
        assert!(store.ingest("lac/r/telemetry/bridge/0", &state).is_none());
        // A bridge state without its depth.
        let mut partial: serde_json::Value = serde_json::from_slice(&state).expect("json");
        partial
            .as_object_mut()
            .expect("an object")
            .remove("depth_m");
        let partial = serde_json::to_vec(&partial).expect("json");
        assert!(
            store
                .ingest(&keys::telemetry_bridge("r"), &partial)
                .is_none()
        );
        let dropped = &store.counters().dropped;
        assert_eq!(dropped["key_mismatch"], 2);
        assert_eq!(dropped["unknown_key"], 1);
        assert_eq!(dropped["malformed"], 1);
        assert!(store.counters().accepted.is_empty());
        assert!(store.runs().is_empty());
    }

    #[test]
    fn presence_marks_actors_and_the_learner() {
        let mut store = Store::new(Limits::default());
        assert!(store.presence(&keys::alive("r", 3), true).is_some());
        assert!(store.presence(&keys::learner_alive("r"), true).is_some());
        assert!(store.presence(&keys::alive("r", 3), false).is_some());
        assert!(store.presence("lac/r/actors/3/heartbeat", true).is_none());
        let run = &store.runs()["r"];
        assert_eq!(run.fleet[&3].alive, Some(false));
        assert_eq!(run.learner_alive, Some(true));
    }
}
