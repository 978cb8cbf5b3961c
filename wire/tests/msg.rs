//! The wire messages: round trips, the golden JSON text, the documented binary layout, and every
//! way a decoder must refuse input (with the right error kind, never a panic).

use std::collections::BTreeMap;

use lac_wire::msg::{
    self, ActorLag, BridgeMode, BridgeTelemetry, Control, DecodeError, EncodeError,
    EpisodeTelemetry, EvalTelemetry, ForceSample, ForceTelemetry, Heartbeat, LearnerTelemetry,
    MAX_MESSAGE_BYTES, Outcome, Telemetry, TransitionBatch, Weights, WireSpaces,
};
use proptest::prelude::*;

const SPACES: WireSpaces = WireSpaces {
    motion_dim: 3,
    force_steps: 2,
    force_channels: 2,
    action_dim: 2,
};

/// A valid batch of `len` transitions whose last one terminates its episode.
fn batch(len: u32) -> TransitionBatch {
    let n = len as usize;
    let ramp = |count: usize, offset: f32| -> Vec<f32> {
        (0..count).map(|i| offset + i as f32 * 0.125).collect()
    };
    let mut terminated = vec![false; n];
    terminated[n - 1] = true;
    TransitionBatch {
        actor: 7,
        episode: 11,
        seq: 5,
        policy_version: 42,
        spaces: SPACES,
        len,
        motion: ramp(n * 3, 0.5),
        forces: ramp(n * 4, -2.0),
        action: ramp(n * 2, -1.0),
        reward: ramp(n, 0.25),
        next_motion: ramp(n * 3, 0.75),
        next_forces: ramp(n * 4, -1.5),
        terminated,
        episode_end: true,
    }
}

fn weights() -> Weights {
    Weights::new(
        42,
        12_000,
        "sac",
        SPACES,
        b"not really safetensors, but bytes all the same".to_vec(),
    )
}

fn episode() -> EpisodeTelemetry {
    EpisodeTelemetry {
        actor: 3,
        episode: 12,
        env_steps: 2400,
        episode_return: 187.5,
        steps: 143,
        outcome: Outcome::Success,
        success: true,
        max_force_n: 23.25,
        policy_version: 41,
        wall_time_s: 1767225600.5,
    }
}

fn heartbeat() -> Heartbeat {
    Heartbeat {
        actor: 3,
        policy_version: 41,
        env_steps: 2400,
        episodes: 12,
        steps_per_s: 38.5,
        paused: false,
        wall_time_s: 1767225600.5,
    }
}

fn bridge() -> BridgeTelemetry {
    BridgeTelemetry {
        mode: BridgeMode::Held,
        dry_run: false,
        reason: Some("contact force: |F| 61.2 N above 50 N".to_owned()),
        episode: 2,
        step: 37,
        outcome: Some(Outcome::ForceLimit),
        policy_version: 41,
        rejected_weights: 3,
        swaps: 1,
        f_env_n: [0.5, -1.25, 61.2],
        depth_m: 0.0125,
        max_force_n: 61.2,
        cycles: 925,
        period_jitter_us_p99: 41.5,
        wall_time_s: 1767225600.5,
    }
}

fn forces() -> ForceTelemetry {
    let sample = |t_s: f64| ForceSample {
        t_s,
        f_env_n: [0.5, -1.25, 12.0],
        wrist_force_n: [[1.0, 2.0, -3.0], [-1.0, -2.0, 3.5]],
        depth_m: 0.0125,
        stiffness_n_per_m: [400.0, 400.0, 250.0],
        damping_ns_per_m: [40.0, 40.0, 31.5],
    };
    ForceTelemetry {
        actor: 3,
        episode: 12,
        step: 57,
        dt_s: 0.002,
        decimation: 5,
        samples: vec![sample(2.85), sample(2.86)],
    }
}

fn learner() -> LearnerTelemetry {
    LearnerTelemetry {
        updates: 12_000,
        updates_per_s: 61.5,
        env_steps: 48_000,
        replay_len: 48_000,
        samples_per_insert: 32.0,
        target_samples_per_insert: 32.0,
        critic_loss: Some(0.75),
        actor_loss: Some(-12.5),
        alpha: Some(0.0625),
        entropy: None,
        q_mean: Some(14.25),
        weights_version: 42,
        actors: vec![
            ActorLag {
                actor: 0,
                policy_version: 42,
                lag: 0,
                last_seen_s: 0.25,
            },
            ActorLag {
                actor: 1,
                policy_version: 40,
                lag: 2,
                last_seen_s: 1.5,
            },
        ],
        dropped: BTreeMap::from([("non_finite".to_owned(), 2), ("shape".to_owned(), 1)]),
        wall_time_s: 1767225600.5,
    }
}

fn eval() -> EvalTelemetry {
    EvalTelemetry {
        env_steps: 48_000,
        updates: 12_000,
        episodes: 20,
        success_rate: 0.85,
        mean_return: 150.25,
        mean_steps: 97.5,
        policy_version: 42,
        wall_time_s: 1767225600.5,
    }
}

fn all_telemetry() -> Vec<Telemetry> {
    vec![
        episode().into(),
        forces().into(),
        learner().into(),
        eval().into(),
        heartbeat().into(),
        bridge().into(),
        Telemetry::Bridge(BridgeTelemetry {
            mode: BridgeMode::Armed,
            reason: None,
            outcome: None,
            ..bridge()
        }),
        Telemetry::Episode(EpisodeTelemetry {
            outcome: Outcome::ForceLimit,
            success: false,
            ..episode()
        }),
        Telemetry::Episode(EpisodeTelemetry {
            outcome: Outcome::ChainViolated,
            success: false,
            ..episode()
        }),
        Telemetry::Episode(EpisodeTelemetry {
            outcome: Outcome::TimeLimit,
            success: false,
            ..episode()
        }),
        Telemetry::Learner(LearnerTelemetry {
            critic_loss: None,
            actor_loss: None,
            alpha: None,
            q_mean: None,
            actors: Vec::new(),
            dropped: BTreeMap::new(),
            ..learner()
        }),
    ]
}

fn all_control() -> Vec<Control> {
    vec![
        Control::Stop {
            reason: "operator: enough".to_owned(),
        },
        Control::PauseActors { paused: true },
        Control::PauseActors { paused: false },
    ]
}

fn kind<T: std::fmt::Debug>(result: Result<T, DecodeError>) -> &'static str {
    result.expect_err("the decoder must refuse this").kind()
}

// --- round trips ------------------------------------------------------------------------------

#[test]
fn transitions_round_trip() {
    for len in [1, 2, 17] {
        let sent = batch(len);
        let bytes = msg::encode_transitions(&sent);
        assert_eq!(&bytes[..6], b"LACT\x01\x00");
        assert_eq!(msg::decode_transitions(&bytes, None), Ok(sent.clone()));
        assert_eq!(msg::decode_transitions(&bytes, Some(SPACES)), Ok(sent));
    }
    let truncated_episode = TransitionBatch {
        terminated: vec![false; 2],
        episode_end: true,
        ..batch(2)
    };
    let mid_episode = TransitionBatch {
        terminated: vec![false; 2],
        episode_end: false,
        ..batch(2)
    };
    for sent in [truncated_episode, mid_episode] {
        let bytes = msg::encode_transitions(&sent);
        assert_eq!(msg::decode_transitions(&bytes, Some(SPACES)), Ok(sent));
    }
}

#[test]
fn a_full_size_batch_fits_the_limit() {
    let spaces = WireSpaces {
        motion_dim: 20,
        force_steps: 10,
        force_channels: 6,
        action_dim: 9,
    };
    let len = 2_000_usize;
    let zeros = |per: usize| vec![0.0; len * per];
    let sent = TransitionBatch {
        actor: 0,
        episode: 0,
        seq: 0,
        policy_version: 0,
        spaces,
        len: len as u32,
        motion: zeros(20),
        forces: zeros(60),
        action: zeros(9),
        reward: zeros(1),
        next_motion: zeros(20),
        next_forces: zeros(60),
        terminated: vec![false; len],
        episode_end: false,
    };
    let bytes = msg::encode_transitions(&sent);
    assert!(bytes.len() < MAX_MESSAGE_BYTES);
    assert_eq!(msg::decode_transitions(&bytes, Some(spaces)), Ok(sent));
}

#[test]
fn weights_round_trip() {
    let sent = weights();
    assert!(sent.hash_matches());
    assert_eq!(sent.sha256, msg::sha256(&sent.safetensors));
    let bytes = msg::encode_weights(&sent);
    assert_eq!(&bytes[..6], b"LACW\x01\x00");
    assert_eq!(msg::decode_weights(&bytes), Ok(sent.clone()));

    let signed = Weights {
        signature: Some(vec![0xAB; 64]),
        algorithm: "td3".to_owned(),
        ..Weights::new(43, 12_500, "td3", SPACES, Vec::new())
    };
    assert_eq!(
        msg::decode_weights(&msg::encode_weights(&signed)),
        Ok(signed)
    );
}

#[test]
fn weights_debug_shows_sizes_not_bytes() {
    let shown = format!("{:?}", Weights::new(1, 2, "td3", SPACES, vec![0; 1000]));
    assert!(shown.contains("safetensors: <1000 bytes>"), "{shown}");
    assert!(shown.contains("sha256: 541b3e9d"), "{shown}");
    assert!(shown.contains("signature: None"), "{shown}");
}

#[test]
fn sha256_is_the_standard_one() {
    // FIPS 180-2's "abc" example.
    let digest: String = msg::sha256(b"abc")
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(
        digest,
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    );
}

#[test]
fn every_json_message_round_trips() {
    for sent in all_telemetry() {
        let bytes = msg::encode_json(&sent).expect("finite");
        assert!(bytes.starts_with(b"{\"v\":1,\"type\":\""), "{sent:?}");
        assert_eq!(msg::decode_telemetry(&bytes), Ok(sent));
    }
    for sent in all_control() {
        let bytes = msg::encode_json(&sent).expect("finite");
        assert!(bytes.starts_with(b"{\"v\":1,\"type\":\""), "{sent:?}");
        assert_eq!(msg::decode_control(&bytes), Ok(sent));
    }
}

// --- the documented format --------------------------------------------------------------------

const EPISODE_JSON: &str = r#"{"v":1,"type":"episode","actor":3,"episode":12,"env_steps":2400,"return":187.5,"steps":143,"outcome":"success","success":true,"max_force_n":23.25,"policy_version":41,"wall_time_s":1767225600.5}"#;

const HEARTBEAT_JSON: &str = r#"{"v":1,"type":"heartbeat","actor":3,"policy_version":41,"env_steps":2400,"episodes":12,"steps_per_s":38.5,"paused":false,"wall_time_s":1767225600.5}"#;

#[test]
fn golden_episode_json() {
    let bytes = msg::encode_json(&Telemetry::from(episode())).expect("finite");
    assert_eq!(String::from_utf8(bytes).expect("utf-8"), EPISODE_JSON);
    assert_eq!(
        msg::decode_telemetry(EPISODE_JSON.as_bytes()),
        Ok(episode().into())
    );
}

#[test]
fn golden_heartbeat_json() {
    let bytes = msg::encode_json(&Telemetry::from(heartbeat())).expect("finite");
    assert_eq!(String::from_utf8(bytes).expect("utf-8"), HEARTBEAT_JSON);
    assert_eq!(
        msg::decode_telemetry(HEARTBEAT_JSON.as_bytes()),
        Ok(heartbeat().into())
    );
}

fn telemetry_doc() -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/telemetry.md");
    std::fs::read_to_string(path).expect("docs/telemetry.md is readable")
}

/// The lines of every fenced block in `doc` opened with ```` ```lang ````.
fn blocks<'a>(doc: &'a str, lang: &str) -> Vec<Vec<&'a str>> {
    let fence = format!("```{lang}");
    let mut found = Vec::new();
    let mut lines = doc.lines();
    while let Some(line) = lines.next() {
        if line.trim_end() == fence {
            found.push(
                lines
                    .by_ref()
                    .take_while(|l| l.trim_end() != "```")
                    .collect(),
            );
        }
    }
    found
}

#[test]
fn the_docs_show_the_golden_text_and_every_json_example_is_exact() {
    let doc = telemetry_doc();
    let examples: Vec<String> = blocks(&doc, "json")
        .into_iter()
        .map(|lines| lines.join("\n"))
        .collect();
    assert!(examples.iter().any(|e| e == EPISODE_JSON));
    assert!(examples.iter().any(|e| e == HEARTBEAT_JSON));
    let mut types = Vec::new();
    for example in &examples {
        let reencoded = match msg::decode_telemetry(example.as_bytes()) {
            Ok(telemetry) => msg::encode_json(&telemetry),
            Err(_) => msg::encode_json(
                &msg::decode_control(example.as_bytes())
                    .unwrap_or_else(|err| panic!("{example}: {err}")),
            ),
        }
        .expect("finite");
        assert_eq!(
            String::from_utf8(reencoded).expect("utf-8"),
            *example,
            "a documented example is not exactly what encode_json writes"
        );
        let value: serde_json::Value = serde_json::from_str(example).expect("json");
        types.push(value["type"].as_str().expect("a type tag").to_owned());
    }
    types.sort();
    assert_eq!(
        types,
        [
            "bridge",
            "episode",
            "eval",
            "forces",
            "heartbeat",
            "learner",
            "pause_actors",
            "stop"
        ]
    );
}

/// A tiny batch whose every byte `docs/telemetry.md` spells out.
fn tiny_batch() -> TransitionBatch {
    TransitionBatch {
        actor: 1,
        episode: 2,
        seq: 300,
        policy_version: 4,
        spaces: WireSpaces {
            motion_dim: 2,
            force_steps: 1,
            force_channels: 1,
            action_dim: 1,
        },
        len: 1,
        motion: vec![0.0, 1.0],
        forces: vec![-2.0],
        action: vec![0.5],
        reward: vec![1.0],
        next_motion: vec![0.0, 1.0],
        next_forces: vec![-2.0],
        terminated: vec![true],
        episode_end: true,
    }
}

#[test]
fn the_documented_binary_example_is_exact() {
    let hex: String = msg::encode_transitions(&tiny_batch())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ");
    let doc = telemetry_doc();
    let documented: Vec<String> = blocks(&doc, "text")
        .into_iter()
        .filter(|lines| lines.first().is_some_and(|l| l.starts_with("4c 41 43 54")))
        .map(|lines| {
            lines
                .iter()
                .map(|l| l.split('#').next().unwrap_or("").trim())
                .filter(|l| !l.is_empty())
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    assert_eq!(documented, [hex]);
}

// --- refusals ---------------------------------------------------------------------------------

#[test]
fn every_strict_prefix_is_truncated() {
    let bytes = msg::encode_transitions(&batch(2));
    for end in 0..bytes.len() {
        assert_eq!(
            msg::decode_transitions(&bytes[..end], Some(SPACES)),
            Err(DecodeError::Truncated { len: end }),
            "prefix of {end} bytes"
        );
    }
    let bytes = msg::encode_weights(&weights());
    for end in 0..bytes.len() {
        assert_eq!(kind(msg::decode_weights(&bytes[..end])), "truncated");
    }
    // JSON cut short is `truncated`, except that serde_json calls a number cut after its `.` or
    // `-` invalid, which is `malformed`.
    let json = msg::encode_json(&Telemetry::from(learner())).expect("finite");
    for end in 0..json.len() {
        let cut_number = matches!(json[..end].last(), Some(b'.' | b'-'));
        let expected = if cut_number { "malformed" } else { "truncated" };
        assert_eq!(kind(msg::decode_telemetry(&json[..end])), expected);
    }
}

#[test]
fn oversized_input_is_refused_unread() {
    let mut bytes = msg::encode_transitions(&batch(1));
    bytes.resize(MAX_MESSAGE_BYTES + 1, 0);
    let oversized = DecodeError::Oversized {
        len: MAX_MESSAGE_BYTES + 1,
        max: MAX_MESSAGE_BYTES,
    };
    assert_eq!(
        msg::decode_transitions(&bytes, None),
        Err(oversized.clone())
    );
    assert_eq!(msg::decode_weights(&bytes), Err(oversized.clone()));
    assert_eq!(msg::decode_telemetry(&bytes), Err(oversized.clone()));
    assert_eq!(msg::decode_control(&bytes), Err(oversized));

    let huge = Weights::new(0, 0, "sac", SPACES, vec![0; MAX_MESSAGE_BYTES]);
    assert_eq!(
        kind(msg::decode_weights(&msg::encode_weights(&huge))),
        "oversized"
    );
}

#[test]
fn wrong_magic_names_what_was_found() {
    let weights_frame = msg::encode_weights(&weights());
    let err = msg::decode_transitions(&weights_frame, None).expect_err("not transitions");
    assert_eq!(
        err,
        DecodeError::BadMagic {
            found: *b"LACW",
            expected: *b"LACT"
        }
    );
    assert_eq!(err.kind(), "bad_magic");
    assert_eq!(err.to_string(), r#"bad magic b"LACW", expected b"LACT""#);

    let transitions_frame = msg::encode_transitions(&batch(1));
    assert_eq!(kind(msg::decode_weights(&transitions_frame)), "bad_magic");
    let mut garbage = transitions_frame;
    garbage[..4].copy_from_slice(&[0, 0xff, b'\n', b'x']);
    assert_eq!(
        msg::decode_transitions(&garbage, None)
            .expect_err("bad magic")
            .to_string(),
        r#"bad magic b"\x00\xff\nx", expected b"LACT""#
    );
}

#[test]
fn wrong_versions_are_refused() {
    let mut bytes = msg::encode_transitions(&batch(1));
    bytes[4..6].copy_from_slice(&2_u16.to_le_bytes());
    assert_eq!(
        msg::decode_transitions(&bytes, None),
        Err(DecodeError::WrongVersion {
            found: 2,
            expected: 1
        })
    );
    let mut bytes = msg::encode_weights(&weights());
    bytes[4..6].copy_from_slice(&0x0100_u16.to_le_bytes());
    assert_eq!(
        msg::decode_weights(&bytes),
        Err(DecodeError::WrongVersion {
            found: 256,
            expected: 1
        })
    );
    let newer = EPISODE_JSON.replacen(r#""v":1"#, r#""v":2"#, 1);
    assert_eq!(
        msg::decode_telemetry(newer.as_bytes()),
        Err(DecodeError::WrongVersion {
            found: 2,
            expected: 1
        })
    );
    // A newer version is reported as such even when the rest means nothing to this decoder.
    let future = br#"{"type":"stop_everything","v":7,"why":[1,2,3]}"#;
    assert_eq!(kind(msg::decode_control(future)), "wrong_version");
}

#[test]
fn trailing_bytes_are_refused() {
    let mut bytes = msg::encode_transitions(&batch(2));
    bytes.push(0);
    assert_eq!(
        msg::decode_transitions(&bytes, None),
        Err(DecodeError::TrailingBytes { extra: 1 })
    );
    let mut bytes = msg::encode_weights(&weights());
    bytes.extend_from_slice(b"abc");
    assert_eq!(
        msg::decode_weights(&bytes),
        Err(DecodeError::TrailingBytes { extra: 3 })
    );
    let json = format!("{EPISODE_JSON}{{}}");
    assert_eq!(kind(msg::decode_telemetry(json.as_bytes())), "malformed");
}

#[test]
fn malformed_bodies_are_refused() {
    // The frame's last byte is `episode_end`; a bool must be 0 or 1.
    let mut bytes = msg::encode_transitions(&batch(1));
    *bytes.last_mut().expect("non-empty") = 2;
    assert_eq!(kind(msg::decode_transitions(&bytes, None)), "malformed");

    // The algorithm string is not UTF-8.
    let mut bytes = msg::encode_weights(&weights());
    let at = bytes
        .windows(3)
        .position(|w| w == b"sac")
        .expect("the algorithm is in the frame");
    bytes[at] = 0xff;
    assert_eq!(kind(msg::decode_weights(&bytes)), "malformed");

    for json in [
        &b"not json"[..],
        b"{}",
        b"[]",
        b"null",
        br#"{"type":"episode"}"#,
        br#"{"v":"1","type":"heartbeat"}"#,
        br#"{"v":1.0,"type":"heartbeat"}"#,
        br#"{"v":-1,"type":"heartbeat"}"#,
        br#"{"v":1,"type":"nonsense"}"#,
        br#"{"v":1,"type":"heartbeat","actor":3}"#,
        br#"{"v":1,"v":1,"type":"stop","reason":"x"}"#,
        br#"{"v":1,"type":"stop","reason":"x"} x"#,
    ] {
        let shown = String::from_utf8_lossy(json);
        assert_eq!(kind(msg::decode_telemetry(json)), "malformed", "{shown}");
    }
    let with_nan = EPISODE_JSON.replace("23.25", "NaN");
    assert_eq!(
        kind(msg::decode_telemetry(with_nan.as_bytes())),
        "malformed"
    );
    let overflowing = EPISODE_JSON.replace("23.25", "1e400");
    assert_eq!(
        kind(msg::decode_telemetry(overflowing.as_bytes())),
        "malformed"
    );
    let null = EPISODE_JSON.replace("23.25", "null");
    assert_eq!(kind(msg::decode_telemetry(null.as_bytes())), "malformed");
    let bad_outcome = EPISODE_JSON.replace(r#""success","#, r#""crashed","#);
    assert_eq!(
        kind(msg::decode_telemetry(bad_outcome.as_bytes())),
        "malformed"
    );

    // Each decoder reads only its own messages.
    assert_eq!(
        kind(msg::decode_control(EPISODE_JSON.as_bytes())),
        "malformed"
    );
    let stop = msg::encode_json(&all_control()[0]).expect("finite");
    assert_eq!(kind(msg::decode_telemetry(&stop)), "malformed");
}

#[test]
fn unknown_json_fields_are_ignored() {
    let extended = EPISODE_JSON.replacen(r#""actor":3,"#, r#""actor":3,"new_field":[1,{}],"#, 1);
    assert_eq!(
        msg::decode_telemetry(extended.as_bytes()),
        Ok(episode().into())
    );
}

#[test]
fn every_shape_mismatch_names_its_field() {
    type Edit = fn(&mut TransitionBatch);
    let cases: [(&str, Edit, usize, usize); 7] = [
        ("motion", |b| b.motion.push(0.0), 6, 7),
        ("forces", |b| b.forces.truncate(7), 8, 7),
        ("action", |b| b.action.clear(), 4, 0),
        ("reward", |b| b.reward.push(1.0), 2, 3),
        ("next_motion", |b| b.next_motion.truncate(5), 6, 5),
        ("next_forces", |b| b.next_forces.extend([0.0; 4]), 8, 12),
        ("terminated", |b| b.terminated.insert(0, false), 2, 3),
    ];
    for (field, edit, expected, found) in cases {
        let mut sent = batch(2);
        edit(&mut sent);
        let bytes = msg::encode_transitions(&sent);
        assert_eq!(
            msg::decode_transitions(&bytes, Some(SPACES)),
            Err(DecodeError::Shape {
                field,
                expected,
                found
            })
        );
    }
    // Spaces whose products overflow cannot be satisfied, and do not panic.
    let huge = TransitionBatch {
        spaces: WireSpaces {
            motion_dim: u32::MAX,
            force_steps: u32::MAX,
            force_channels: u32::MAX,
            action_dim: u32::MAX,
        },
        len: msg::MAX_BATCH_LEN,
        ..batch(1)
    };
    assert_eq!(
        kind(msg::decode_transitions(
            &msg::encode_transitions(&huge),
            None
        )),
        "shape"
    );
}

#[test]
fn other_spaces_are_refused_when_spaces_are_expected() {
    let other = WireSpaces {
        action_dim: 3,
        ..SPACES
    };
    let bytes = msg::encode_transitions(&batch(1));
    assert_eq!(
        msg::decode_transitions(&bytes, Some(other)),
        Err(DecodeError::SpacesMismatch {
            expected: other,
            found: SPACES
        })
    );
    assert_eq!(kind(msg::decode_transitions(&bytes, Some(other))), "spaces");
}

#[test]
fn non_finite_floats_are_refused_with_field_and_index() {
    type Field = fn(&mut TransitionBatch) -> &mut Vec<f32>;
    let fields: [(&str, Field); 6] = [
        ("motion", |b| &mut b.motion),
        ("forces", |b| &mut b.forces),
        ("action", |b| &mut b.action),
        ("reward", |b| &mut b.reward),
        ("next_motion", |b| &mut b.next_motion),
        ("next_forces", |b| &mut b.next_forces),
    ];
    for (field, get) in fields {
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut sent = batch(2);
            get(&mut sent)[1] = bad;
            let bytes = msg::encode_transitions(&sent);
            assert_eq!(
                msg::decode_transitions(&bytes, Some(SPACES)),
                Err(DecodeError::NonFinite { field, index: 1 }),
                "{field} = {bad}"
            );
        }
    }
}

#[test]
fn inconsistent_batches_are_invalid() {
    let empty = TransitionBatch {
        len: 0,
        motion: Vec::new(),
        forces: Vec::new(),
        action: Vec::new(),
        reward: Vec::new(),
        next_motion: Vec::new(),
        next_forces: Vec::new(),
        terminated: Vec::new(),
        ..batch(1)
    };
    let too_long = TransitionBatch {
        len: msg::MAX_BATCH_LEN + 1,
        ..batch(1)
    };
    let terminated_early = TransitionBatch {
        terminated: vec![true, false],
        ..batch(2)
    };
    let terminated_without_end = TransitionBatch {
        episode_end: false,
        ..batch(2)
    };
    for (sent, field) in [
        (empty, "len"),
        (too_long, "len"),
        (terminated_early, "terminated"),
        (terminated_without_end, "episode_end"),
    ] {
        let err = msg::decode_transitions(&msg::encode_transitions(&sent), None)
            .expect_err("inconsistent");
        assert_eq!(err.kind(), "invalid");
        assert!(
            matches!(err, DecodeError::Invalid { field: f, .. } if f == field),
            "{err}"
        );
        assert!(sent.validate(None).is_err());
    }
}

#[test]
fn tampered_weights_fail_the_hash() {
    let sent = weights();
    let mut bytes = msg::encode_weights(&sent);
    // The frame ends with the safetensors, then the signature's `None` tag.
    let at = bytes.len() - 2;
    bytes[at] ^= 0x01;
    assert_eq!(msg::decode_weights(&bytes), Err(DecodeError::HashMismatch));

    let mut forged = sent.clone();
    forged.safetensors.push(0);
    assert!(!forged.hash_matches());
    assert_eq!(
        msg::decode_weights(&msg::encode_weights(&forged)),
        Err(DecodeError::HashMismatch)
    );
    forged.sha256[0] ^= 0xff;
    assert_eq!(
        kind(msg::decode_weights(&msg::encode_weights(&forged))),
        "hash"
    );
}

#[test]
fn unknown_algorithms_are_invalid() {
    let sent = Weights::new(1, 1, "ppo", SPACES, vec![1, 2, 3]);
    assert_eq!(
        msg::decode_weights(&msg::encode_weights(&sent)),
        Err(DecodeError::Invalid {
            field: "algorithm",
            reason: "must be \"sac\" or \"td3\""
        })
    );
}

#[test]
fn encode_json_refuses_non_finite_numbers_and_names_them() {
    let cases: [(Telemetry, &str); 5] = [
        (
            EpisodeTelemetry {
                max_force_n: f64::NAN,
                ..episode()
            }
            .into(),
            "max_force_n",
        ),
        (
            Heartbeat {
                steps_per_s: f64::INFINITY,
                ..heartbeat()
            }
            .into(),
            "steps_per_s",
        ),
        (
            {
                let mut f = forces();
                f.samples[1].f_env_n[2] = f64::NAN;
                f.into()
            },
            "samples[1].f_env_n[2]",
        ),
        (
            {
                let mut f = forces();
                f.samples[0].wrist_force_n[1][0] = f64::NEG_INFINITY;
                f.into()
            },
            "samples[0].wrist_force_n[1][0]",
        ),
        (
            {
                let mut l = learner();
                l.critic_loss = Some(f64::NAN);
                l.actors[1].last_seen_s = f64::NAN;
                l.into()
            },
            "critic_loss",
        ),
    ];
    for (message, path) in cases {
        assert_eq!(
            msg::encode_json(&message),
            Err(EncodeError::NonFinite {
                path: path.to_owned()
            })
        );
    }
    let mut l = learner();
    l.actors[1].last_seen_s = f64::NAN;
    assert_eq!(
        msg::encode_json(&Telemetry::from(l))
            .expect_err("non-finite")
            .to_string(),
        "`actors[1].last_seen_s` is not finite: JSON cannot carry it"
    );
}

#[test]
fn kinds_are_the_documented_labels() {
    let errors = [
        (DecodeError::Oversized { len: 1, max: 0 }, "oversized"),
        (DecodeError::Truncated { len: 0 }, "truncated"),
        (
            DecodeError::BadMagic {
                found: [0; 4],
                expected: *b"LACT",
            },
            "bad_magic",
        ),
        (
            DecodeError::WrongVersion {
                found: 2,
                expected: 1,
            },
            "wrong_version",
        ),
        (DecodeError::Malformed(String::new()), "malformed"),
        (DecodeError::TrailingBytes { extra: 1 }, "trailing"),
        (
            DecodeError::Shape {
                field: "motion",
                expected: 1,
                found: 0,
            },
            "shape",
        ),
        (
            DecodeError::SpacesMismatch {
                expected: SPACES,
                found: SPACES,
            },
            "spaces",
        ),
        (
            DecodeError::NonFinite {
                field: "motion",
                index: 0,
            },
            "non_finite",
        ),
        (DecodeError::HashMismatch, "hash"),
        (
            DecodeError::Invalid {
                field: "len",
                reason: "",
            },
            "invalid",
        ),
    ];
    for (err, label) in errors {
        assert_eq!(err.kind(), label);
    }
}

// --- never a panic ----------------------------------------------------------------------------

fn valid_frames() -> Vec<Vec<u8>> {
    let mut signed = weights();
    signed.signature = Some(vec![7; 64]);
    vec![
        msg::encode_transitions(&batch(3)),
        msg::encode_transitions(&tiny_batch()),
        msg::encode_weights(&weights()),
        msg::encode_weights(&signed),
        EPISODE_JSON.as_bytes().to_vec(),
        msg::encode_json(&Telemetry::from(learner())).expect("finite"),
        msg::encode_json(&Telemetry::from(forces())).expect("finite"),
        msg::encode_json(&all_control()[0]).expect("finite"),
    ]
}

fn decode_all(bytes: &[u8]) {
    let _ = msg::decode_transitions(bytes, None);
    let _ = msg::decode_transitions(bytes, Some(SPACES));
    let _ = msg::decode_weights(bytes);
    let _ = msg::decode_telemetry(bytes);
    let _ = msg::decode_control(bytes);
}

proptest! {
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        decode_all(&bytes);
    }

    #[test]
    fn random_bodies_behind_a_valid_header_never_panic(
        weights_frame in any::<bool>(),
        body in proptest::collection::vec(any::<u8>(), 0..512),
    ) {
        let mut bytes = if weights_frame { b"LACW\x01\x00".to_vec() } else { b"LACT\x01\x00".to_vec() };
        bytes.extend_from_slice(&body);
        decode_all(&bytes);
        if let Ok(weights) = msg::decode_weights(&bytes) {
            prop_assert!(weights.hash_matches());
        }
    }

    #[test]
    fn bit_flips_of_valid_messages_never_panic(
        which in 0..8_usize,
        flips in proptest::collection::vec((any::<proptest::sample::Index>(), 0..8_u8), 1..6),
    ) {
        let mut bytes = valid_frames().swap_remove(which);
        for (index, bit) in flips {
            let at = index.index(bytes.len());
            bytes[at] ^= 1 << bit;
        }
        decode_all(&bytes);
        // A flipped transitions frame that still decodes is still a valid batch.
        if let Ok(batch) = msg::decode_transitions(&bytes, None) {
            prop_assert!(batch.validate(None).is_ok());
        }
        if let Ok(weights) = msg::decode_weights(&bytes) {
            prop_assert!(weights.hash_matches());
        }
    }
}
