//! The Zenoh key expressions of distributed training, as plain string builders.
//!
//! Every key lives under `lac/<run>/`, where `<run>` is the config's `run.name` (1-64 characters
//! of `[a-z0-9_-]`, checked by [`crate::config`], so it never holds a `/` or a wildcard) and
//! `<actor>` is an actor's id in decimal without leading zeros. `docs/telemetry.md` says for each
//! key who publishes, with which QoS, and what the payload is.
//!
//! | key | payload |
//! | --- | --- |
//! | `lac/<run>/transitions/<actor>` | [`crate::msg::TransitionBatch`], binary |
//! | `lac/<run>/weights` | [`crate::msg::Weights`], binary; publication and queryable |
//! | `lac/<run>/actors/<actor>/heartbeat` | [`crate::msg::Heartbeat`], JSON |
//! | `lac/<run>/actors/<actor>/alive` | liveliness token, no payload |
//! | `lac/<run>/telemetry/episode/<actor>` | [`crate::msg::EpisodeTelemetry`], JSON |
//! | `lac/<run>/telemetry/forces/<actor>` | [`crate::msg::ForceTelemetry`], JSON |
//! | `lac/<run>/telemetry/learner` | [`crate::msg::LearnerTelemetry`], JSON |
//! | `lac/<run>/telemetry/eval` | [`crate::msg::EvalTelemetry`], JSON |
//! | `lac/<run>/control` | [`crate::msg::Control`], JSON |
//! | `lac/<run>/learner/alive` | the learner's liveliness token, no payload |
//!
//! ```
//! use lac_wire::keys;
//!
//! assert_eq!(keys::transitions("demo", 3), "lac/demo/transitions/3");
//! assert_eq!(keys::actor_from_key("lac/demo/actors/3/heartbeat"), Some(3));
//! assert_eq!(keys::actor_from_key("lac/demo/telemetry/learner"), None);
//! ```

/// The first segment of every LAC key.
pub const PREFIX: &str = "lac";

/// `lac/<run>/learner/alive`: the learner's liveliness token; actors wait while it is gone.
pub fn learner_alive(run: &str) -> String {
    format!("{PREFIX}/{run}/learner/alive")
}

/// `lac/<run>/transitions/<actor>`: the batches of transitions actor `actor` publishes.
pub fn transitions(run: &str, actor: u32) -> String {
    format!("{PREFIX}/{run}/transitions/{actor}")
}

/// `lac/<run>/transitions/*`: every actor's transitions, what the learner subscribes to.
pub fn transitions_all(run: &str) -> String {
    format!("{PREFIX}/{run}/transitions/*")
}

/// `lac/<run>/weights`: the learner publishes each new policy here, and its queryable answers a
/// query here with the latest one (how an actor that starts late gets weights at once).
pub fn weights(run: &str) -> String {
    format!("{PREFIX}/{run}/weights")
}

/// `lac/<run>/actors/<actor>/heartbeat`: actor `actor`'s periodic heartbeat.
pub fn heartbeat(run: &str, actor: u32) -> String {
    format!("{PREFIX}/{run}/actors/{actor}/heartbeat")
}

/// `lac/<run>/actors/*/heartbeat`: every actor's heartbeat.
pub fn heartbeats_all(run: &str) -> String {
    format!("{PREFIX}/{run}/actors/*/heartbeat")
}

/// `lac/<run>/actors/<actor>/alive`: actor `actor`'s liveliness token, held while it runs.
pub fn alive(run: &str, actor: u32) -> String {
    format!("{PREFIX}/{run}/actors/{actor}/alive")
}

/// `lac/<run>/actors/*/alive`: every actor's liveliness token.
pub fn alive_all(run: &str) -> String {
    format!("{PREFIX}/{run}/actors/*/alive")
}

/// `lac/<run>/telemetry/episode/<actor>`: one message per episode actor `actor` finishes.
pub fn telemetry_episode(run: &str, actor: u32) -> String {
    format!("{PREFIX}/{run}/telemetry/episode/{actor}")
}

/// `lac/<run>/telemetry/forces/<actor>`: actor `actor`'s low-level force samples.
pub fn telemetry_forces(run: &str, actor: u32) -> String {
    format!("{PREFIX}/{run}/telemetry/forces/{actor}")
}

/// `lac/<run>/telemetry/learner`: the learner's periodic statistics.
pub fn telemetry_learner(run: &str) -> String {
    format!("{PREFIX}/{run}/telemetry/learner")
}

/// `lac/<run>/telemetry/eval`: the results of each evaluation round.
pub fn telemetry_eval(run: &str) -> String {
    format!("{PREFIX}/{run}/telemetry/eval")
}

/// `lac/<run>/telemetry/bridge`: the robot bridge's periodic state.
pub fn telemetry_bridge(run: &str) -> String {
    format!("{PREFIX}/{run}/telemetry/bridge")
}

/// `lac/<run>/telemetry/**`: all telemetry (not heartbeats, which live under `actors/`).
pub fn telemetry_all(run: &str) -> String {
    format!("{PREFIX}/{run}/telemetry/**")
}

/// `lac/<run>/control`: operator commands to the whole run.
pub fn control(run: &str) -> String {
    format!("{PREFIX}/{run}/control")
}

/// The actor id in a concrete (wildcard-free) key built by [`transitions`], [`heartbeat`],
/// [`alive`], [`telemetry_episode`] or [`telemetry_forces`]; `None` for any other key, including
/// keys of the right shape whose run is not a valid run name or whose id is not a `u32` in
/// canonical decimal (no sign, no leading zeros).
pub fn actor_from_key(key: &str) -> Option<u32> {
    let segments: Vec<&str> = key.split('/').collect();
    let id = match segments.as_slice() {
        [PREFIX, run, "transitions", id] if valid_run(run) => id,
        [PREFIX, run, "actors", id, "heartbeat" | "alive"] if valid_run(run) => id,
        [PREFIX, run, "telemetry", "episode" | "forces", id] if valid_run(run) => id,
        _ => return None,
    };
    parse_id(id)
}

/// Whether `run` is a run name: 1-64 characters of `[a-z0-9_-]`.
fn valid_run(run: &str) -> bool {
    (1..=64).contains(&run.len())
        && run
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

/// `id` as a `u32` if it is one in canonical decimal.
fn parse_id(id: &str) -> Option<u32> {
    let canonical = !id.is_empty()
        && id.bytes().all(|b| b.is_ascii_digit())
        && (id == "0" || !id.starts_with('0'));
    if canonical { id.parse().ok() } else { None }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builders_give_the_documented_keys() {
        assert_eq!(transitions("r1", 7), "lac/r1/transitions/7");
        assert_eq!(transitions_all("r1"), "lac/r1/transitions/*");
        assert_eq!(weights("r1"), "lac/r1/weights");
        assert_eq!(heartbeat("r1", 7), "lac/r1/actors/7/heartbeat");
        assert_eq!(heartbeats_all("r1"), "lac/r1/actors/*/heartbeat");
        assert_eq!(alive("r1", 7), "lac/r1/actors/7/alive");
        assert_eq!(alive_all("r1"), "lac/r1/actors/*/alive");
        assert_eq!(telemetry_episode("r1", 7), "lac/r1/telemetry/episode/7");
        assert_eq!(telemetry_forces("r1", 7), "lac/r1/telemetry/forces/7");
        assert_eq!(telemetry_learner("r1"), "lac/r1/telemetry/learner");
        assert_eq!(telemetry_eval("r1"), "lac/r1/telemetry/eval");
        assert_eq!(telemetry_all("r1"), "lac/r1/telemetry/**");
        assert_eq!(control("r1"), "lac/r1/control");
    }

    #[test]
    fn actor_from_key_reads_every_per_actor_key() {
        let run = "peg_in-hole-01";
        for actor in [0, 1, 42, u32::MAX] {
            assert_eq!(actor_from_key(&transitions(run, actor)), Some(actor));
            assert_eq!(actor_from_key(&heartbeat(run, actor)), Some(actor));
            assert_eq!(actor_from_key(&alive(run, actor)), Some(actor));
            assert_eq!(actor_from_key(&telemetry_episode(run, actor)), Some(actor));
            assert_eq!(actor_from_key(&telemetry_forces(run, actor)), Some(actor));
        }
    }

    #[test]
    fn actor_from_key_refuses_keys_without_an_actor() {
        for key in [
            weights("r"),
            control("r"),
            telemetry_learner("r"),
            telemetry_eval("r"),
            transitions_all("r"),
            heartbeats_all("r"),
            alive_all("r"),
            telemetry_all("r"),
        ] {
            assert_eq!(actor_from_key(&key), None, "{key}");
        }
    }

    #[test]
    fn actor_from_key_refuses_malformed_keys() {
        for key in [
            "",
            "lac",
            "lac/r/transitions",
            "lac/r/transitions/",
            "lac/r/transitions/3/",
            "lac/r/transitions/3/extra",
            "/lac/r/transitions/3",
            "lax/r/transitions/3",
            "lac//transitions/3",
            "lac/R/transitions/3",
            "lac/r*/transitions/3",
            "lac/r/transition/3",
            "lac/r/transitions/-3",
            "lac/r/transitions/+3",
            "lac/r/transitions/03",
            "lac/r/transitions/3a",
            "lac/r/transitions/4294967296",
            "lac/r/actors/3",
            "lac/r/actors/3/heartbeats",
            "lac/r/actors/heartbeat/3",
            "lac/r/telemetry/episode",
            "lac/r/telemetry/learner/3",
            "lac/r/telemetry/forces/3/4",
        ] {
            assert_eq!(actor_from_key(key), None, "{key:?}");
        }
        let long = "a".repeat(65);
        assert_eq!(actor_from_key(&transitions(&long, 1)), None);
        assert_eq!(actor_from_key(&transitions(&long[..64], 1)), Some(1));
    }
}
