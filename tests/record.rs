//! `lac eval --record`, `lac train --record` and `lac replay` through the real `lac` binary:
//! recordings of short scripted and training episodes read back with the `mcap` crate (every message checked against its schema
//! here, not only by `lac-record`), counts against the episode's steps, `lac replay` confirming
//! the recorded outcome from the recorded config, and catching a tampered action or seed, a
//! corrupted file and a truncated one.

use std::collections::{BTreeMap, HashMap};
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde_json::Value;

/// Low-level samples per high-level step (`task.low_level_hz / task.high_level_hz`).
const SUBSTEPS: u64 = 25;

/// Frames per low-level sample: eight per arm, the peg and the hole.
const FRAMES: u64 = 18;

const LOW_LEVEL_TOPICS: [&str; 10] = [
    "/lac/f_env",
    "/lac/wrist/0",
    "/lac/wrist/1",
    "/lac/tcp/0",
    "/lac/tcp/1",
    "/lac/object",
    "/lac/depth",
    "/lac/impedance",
    "/lac/joints/0",
    "/lac/joints/1",
];

fn workspace_root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the lac crate sits in the workspace")
}

fn lac(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lac"))
        .args(args)
        .current_dir(workspace_root())
        .env_remove("RUST_LOG")
        .output()
        .expect("lac runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A fresh directory under the system temp dir, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(label: &str) -> Self {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let dir =
            std::env::temp_dir().join(format!("lac-record-{}-{n}-{label}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir can be made");
        Self(dir)
    }

    /// A config that extends the shipped one with episodes of `steps` high-level steps: a
    /// replay must take the recorded config, not the shipped one, to come out the same.
    fn short_config(&self, steps: u32) -> PathBuf {
        let shipped = workspace_root().join("configs/lac.toml");
        let path = self.0.join("short.toml");
        std::fs::write(
            &path,
            format!(
                "extends = {:?}\n[task]\nepisode_steps = {steps}\n",
                shipped.display().to_string()
            ),
        )
        .expect("config can be written");
        path
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs `lac eval --policy scripted --json --record <dir>/rec` with `extra` arguments; the
/// report and the recording folder.
fn eval_recording(scratch: &Scratch, config: &Path, extra: &[&str]) -> (Value, PathBuf) {
    let dir = scratch.path("rec");
    let mut args = vec![
        "eval",
        "--config",
        config.to_str().expect("utf-8 path"),
        "--policy",
        "scripted",
        "--json",
        "--record",
        dir.to_str().expect("utf-8 path"),
    ];
    args.extend_from_slice(extra);
    let out = lac(&args);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let report = serde_json::from_str(&text(&out.stdout)).expect("one JSON object");
    (report, dir)
}

/// The files in `dir`, by name.
fn files(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .expect("recording folder")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// What a file holds, read with the `mcap` crate alone.
struct Read {
    counts: BTreeMap<String, u64>,
    /// Each high-level topic's messages in order.
    high_level: BTreeMap<String, Vec<Value>>,
    /// The first low-level sample's frame transforms and TCP poses.
    first_tf: Vec<Value>,
    first_tcp: [Option<Value>; 2],
    metadata: BTreeMap<String, BTreeMap<String, String>>,
}

/// Reads `bytes` with the `mcap` crate and checks every message against its channel's schema
/// with `jsonschema` and its timestamp against its log time.
fn read_and_validate(bytes: &[u8]) -> Read {
    let mut validators = HashMap::new();
    let mut read = Read {
        counts: BTreeMap::new(),
        high_level: BTreeMap::new(),
        first_tf: Vec::new(),
        first_tcp: [None, None],
        metadata: BTreeMap::new(),
    };
    for message in mcap::MessageStream::new(bytes).expect("an MCAP file") {
        let m = message.expect("a whole message");
        let topic = m.channel.topic.clone();
        assert_eq!(m.channel.message_encoding, "json", "{topic}");
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema", "{topic}");
        let validator = validators.entry(schema.id).or_insert_with(|| {
            let value: Value = serde_json::from_slice(&schema.data).expect("schema is JSON");
            jsonschema::validator_for(&value).expect("schema compiles")
        });
        let value: Value = serde_json::from_slice(&m.data).expect("message is JSON");
        if let Err(err) = validator.validate(&value) {
            panic!("{topic} message {}: {err}", m.sequence);
        }
        let ts = value
            .get("timestamp")
            .or_else(|| value["entities"].get(0).map(|e| &e["timestamp"]))
            .expect("a timestamp");
        let ns =
            ts["sec"].as_u64().expect("sec") * 1_000_000_000 + ts["nsec"].as_u64().expect("nsec");
        assert_eq!(ns, m.log_time, "{topic}");
        if m.log_time == 0 {
            match topic.as_str() {
                "/tf" => read.first_tf.push(value.clone()),
                "/lac/tcp/0" => read.first_tcp[0] = Some(value.clone()),
                "/lac/tcp/1" => read.first_tcp[1] = Some(value.clone()),
                _ => {}
            }
        }
        if matches!(
            topic.as_str(),
            "/lac/observation" | "/lac/action" | "/lac/reward"
        ) {
            read.high_level
                .entry(topic.clone())
                .or_default()
                .push(value);
        }
        *read.counts.entry(topic).or_insert(0) += 1;
    }
    let summary = mcap::Summary::read(bytes)
        .expect("summary")
        .expect("has a summary");
    for index in &summary.metadata_indexes {
        let m = mcap::read::metadata(bytes, index).expect("metadata");
        read.metadata.insert(m.name, m.metadata);
    }
    read
}

fn pose(v: &Value, translation: &str, rotation: &str) -> Isometry3<f64> {
    let f = |o: &Value, k: &str| o[k].as_f64().expect("a number");
    let (t, r) = (&v[translation], &v[rotation]);
    Isometry3::from_parts(
        Translation3::new(f(t, "x"), f(t, "y"), f(t, "z")),
        UnitQuaternion::from_quaternion(Quaternion::new(
            f(r, "w"),
            f(r, "x"),
            f(r, "y"),
            f(r, "z"),
        )),
    )
}

/// `lac replay --json` of `path`, which must exit 0 with the episode re-simulated the same;
/// its summary.
fn replayed_the_same(path: &Path) -> Value {
    let out = lac(&["replay", path.to_str().expect("utf-8"), "--json"]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    let summary: Value = serde_json::from_str(&text(&out.stdout)).expect("JSON");
    assert_eq!(summary["replay"]["same"], true, "{summary}");
    summary
}

/// Checks the recording at `path` of an episode of `episode_steps` at most, seeded `seed`, in
/// `scenario`, run by `policy` (the `lac.episode` metadata's name); its steps.
fn check_episode(path: &Path, seed: u64, scenario: &str, policy: &str, episode_steps: u64) -> u64 {
    let bytes = std::fs::read(path).expect("recording");
    let read = read_and_validate(&bytes);
    let steps = read.counts["/lac/reward"];
    assert!((1..=episode_steps).contains(&steps), "{steps} steps");
    for t in ["/lac/observation", "/lac/action"] {
        assert_eq!(read.counts[t], steps, "{t}");
    }
    let rewards = &read.high_level["/lac/reward"];
    for (i, r) in rewards.iter().enumerate() {
        assert_eq!(r["step"], i as u64);
        let ends = r["terminated"] == true || r["truncated"] == true;
        assert_eq!(ends, i as u64 + 1 == steps, "step {i}: {r}");
    }
    // One sample after the reset, then 25 per step (fewer only in a step a safety stop cut).
    let last = &rewards[steps as usize - 1];
    let samples = read.counts["/lac/f_env"];
    let unsafe_stop = matches!(
        last["outcome"].as_str(),
        Some("force_limit" | "chain_violated" | "unreachable")
    );
    if unsafe_stop {
        assert!(samples <= 1 + SUBSTEPS * steps && samples > SUBSTEPS * (steps - 1));
    } else {
        assert_eq!(samples, 1 + SUBSTEPS * steps, "{}", path.display());
    }
    for t in LOW_LEVEL_TOPICS {
        assert_eq!(read.counts[t], samples, "{t}");
    }
    assert_eq!(read.counts["/tf"], FRAMES * samples);
    assert_eq!(read.counts["/scene"], 1);
    assert_eq!(read.counts.len(), LOW_LEVEL_TOPICS.len() + 5);

    let episode = &read.metadata["lac.episode"];
    assert_eq!(episode["seed"], seed.to_string());
    assert_eq!(episode["scenario"], scenario);
    assert_eq!(episode["policy"], policy);
    assert_eq!(episode["format"], "lac-record/1");
    // The commit the binary was built from: this checkout's, or "unknown" outside git.
    let head = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(workspace_root())
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned());
    assert_eq!(
        episode["git_commit"],
        head.as_deref().unwrap_or("unknown"),
        "the recording's commit"
    );
    // The config is complete in itself: the extended file's keys with the override.
    let config = &episode["config"];
    assert!(!config.contains("extends"), "{config}");
    assert!(
        config.contains(&format!("episode_steps = {episode_steps}")),
        "{config}"
    );
    assert!(config.contains("[sac]"), "{config}");
    let summary = &read.metadata["lac.summary"];
    assert_eq!(summary["steps"], steps.to_string());
    assert_eq!(summary["low_level_samples"], samples.to_string());
    assert_eq!(
        summary["outcome"],
        last["outcome"].as_str().expect("outcome")
    );

    // The frame tree from world to each tool centre point lands on the recorded TCP pose (the
    // simulation's, in f32, from the link bodies; the tree's from the joints in f64).
    assert_eq!(read.first_tf.len() as u64, FRAMES);
    for arm in 0..2 {
        let mut frame = format!("arm{arm}/tcp");
        let mut composed = Isometry3::identity();
        while frame != "world" {
            let t = read
                .first_tf
                .iter()
                .find(|t| t["child_frame_id"] == frame.as_str())
                .unwrap_or_else(|| panic!("no transform to {frame}"));
            composed = pose(t, "translation", "rotation") * composed;
            frame = t["parent_frame_id"].as_str().expect("parent").to_owned();
        }
        let tcp = read.first_tcp[arm].as_ref().expect("a TCP pose at 0");
        let recorded = pose(&tcp["pose"], "position", "orientation");
        let error = (composed.translation.vector - recorded.translation.vector).norm();
        assert!(
            error < 1e-4,
            "arm {arm}: the frame tree is {error} m off the TCP"
        );
        assert!(composed.rotation.angle_to(&recorded.rotation) < 1e-3);
    }
    steps
}

#[test]
fn eval_record_writes_one_valid_file_per_episode_and_replay_confirms_each() {
    let scratch = Scratch::new("nominal");
    let config = scratch.short_config(30);
    let (report, dir) = eval_recording(
        &scratch,
        &config,
        &["--episodes", "2", "--threads", "2", "--seed", "11"],
    );
    assert_eq!(report["trials"], 2);
    assert_eq!(files(&dir), ["nominal-11.mcap", "nominal-12.mcap"]);
    for seed in [11u64, 12] {
        let path = dir.join(format!("nominal-{seed}.mcap"));
        let steps = check_episode(&path, seed, "nominal", "scripted", 30);

        let summary = replayed_the_same(&path);
        assert_eq!(summary["steps"], steps);
        assert_eq!(summary["seed"], seed);
        assert_eq!(
            summary["channels"]["/tf"]["schema"],
            "foxglove.FrameTransform"
        );
        assert_eq!(
            summary["channels"]["/scene"]["schema"],
            "foxglove.SceneUpdate"
        );
        assert!(summary["max_force"].as_f64().expect("max force") >= 0.0);

        let out = lac(&["replay", path.to_str().expect("utf-8")]);
        assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
        let lines = text(&out.stdout);
        assert!(
            lines.contains(&format!("replay     same: {steps} steps bitwise equal")),
            "{lines}"
        );
    }
}

#[test]
fn train_record_writes_every_other_training_episode_and_replay_confirms_each() {
    let scratch = Scratch::new("train");
    // The corners recipe trains with hole errors and mounts drawn per episode, so a replay that
    // rebuilt the nominal environment instead of training's would differ from the first step.
    let shipped = workspace_root().join("configs/lac-bridge-corners-train-axial.toml");
    let config = scratch.path("train.toml");
    std::fs::write(
        &config,
        format!(
            "extends = {:?}\n[task]\nepisode_steps = 20\n[sac]\nactor_hidden = [32, 32]\n\
             critic_hidden = [32, 32]\nbatch_size = 16\nreplay_capacity = 2000\n\
             warmup_steps = 30\n",
            shipped.display().to_string()
        ),
    )
    .expect("config can be written");
    let (run, rec) = (scratch.path("run"), scratch.path("rec"));
    let out = lac(&[
        "--config",
        config.to_str().expect("utf-8 path"),
        "train",
        "--local",
        "--steps",
        "100",
        "--eval-every",
        "100",
        "--eval-episodes",
        "1",
        "--seed",
        "3",
        "--out",
        run.to_str().expect("utf-8 path"),
        "--record",
        rec.to_str().expect("utf-8 path"),
        "--record-every",
        "2",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let summary: Value = serde_json::from_str(&text(&out.stdout)).expect("one JSON summary");
    // No sample of no episodes: refused before training starts, naming the flag.
    let zero = lac(&[
        "--config",
        config.to_str().expect("utf-8 path"),
        "train",
        "--local",
        "--steps",
        "10",
        "--out",
        scratch.path("zero").to_str().expect("utf-8 path"),
        "--record",
        scratch.path("zero-rec").to_str().expect("utf-8 path"),
        "--record-every",
        "0",
    ]);
    assert_eq!(zero.status.code(), Some(1));
    assert!(
        text(&zero.stderr).contains("--record-every must be at least 1, not 0"),
        "{}",
        text(&zero.stderr)
    );

    // Where each episode of the run started, from its log: index, first env step, steps.
    let log = std::fs::read_to_string(run.join("episodes.csv")).expect("episodes.csv");
    let mut episodes = Vec::new();
    for line in log.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (end, steps): (u64, u64) = (
            f[1].parse().expect("env_steps"),
            f[2].parse().expect("steps"),
        );
        episodes.push((f[0].parse::<u64>().expect("index"), end - steps, steps));
    }
    assert!(episodes.len() >= 5, "{log}");
    let recorded: Vec<_> = episodes.iter().filter(|(i, _, _)| i % 2 == 0).collect();
    let mut expected: Vec<String> = recorded
        .iter()
        .map(|(i, _, _)| format!("train-{i}.mcap"))
        .collect();
    expected.sort();
    assert_eq!(files(&rec), expected);
    assert_eq!(summary["recorded_episodes"], recorded.len(), "{summary}");

    for &&(index, start, steps) in &recorded {
        let path = rec.join(format!("train-{index}.mcap"));
        let warm_up = start < 30;
        let policy = if warm_up {
            "warm-up: random actions (sac.warmup_actions) from its first step"
        } else {
            "training: the policy's exploratory action"
        };
        let seed = learner::episode_seed(3, index);
        assert_eq!(check_episode(&path, seed, "train", policy, 20), steps);
        let meta = read_and_validate(&std::fs::read(&path).expect("recording")).metadata;
        // The policy that acted: none in warm-up, else the learner after its updates so far
        // (one per step from the 30th on).
        let version = if warm_up {
            "none".to_owned()
        } else {
            format!("updates:{}", start + 1 - 30)
        };
        assert_eq!(meta["lac.episode"]["policy_version"], version);

        assert_eq!(replayed_the_same(&path)["steps"], steps);
    }
}

/// A copy of the recording `bytes` with every message passed through `edit_message` (topic,
/// JSON) and every metadata record through `edit_metadata` (name, map), written with the
/// `mcap` crate's own writer.
fn rewrite(
    bytes: &[u8],
    mut edit_message: impl FnMut(&str, &mut Value),
    mut edit_metadata: impl FnMut(&str, &mut BTreeMap<String, String>),
) -> Vec<u8> {
    let mut out = mcap::WriteOptions::new()
        .create(Cursor::new(Vec::new()))
        .expect("writer");
    let summary = mcap::Summary::read(bytes)
        .expect("summary")
        .expect("summary");
    for index in &summary.metadata_indexes {
        let mut m = mcap::read::metadata(bytes, index).expect("metadata");
        edit_metadata(&m.name, &mut m.metadata);
        out.write_metadata(&m).expect("metadata written");
    }
    let mut ids = HashMap::new();
    for message in mcap::MessageStream::new(bytes).expect("stream") {
        let m = message.expect("message");
        let c = &m.channel;
        let id = *ids.entry(c.id).or_insert_with(|| {
            let s = c.schema.as_ref().expect("schema");
            let schema = out
                .add_schema(&s.name, &s.encoding, &s.data)
                .expect("schema");
            out.add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)
                .expect("channel")
        });
        let mut value: Value = serde_json::from_slice(&m.data).expect("JSON");
        edit_message(&c.topic, &mut value);
        let data = serde_json::to_vec(&value).expect("JSON");
        out.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            },
            &data,
        )
        .expect("message written");
    }
    out.finish().expect("finished");
    out.into_inner().into_inner()
}

fn replay(path: &Path) -> Output {
    lac(&["replay", path.to_str().expect("utf-8")])
}

/// Replays the recording `bytes` with its `lac.episode` metadata's `key` set to `value`,
/// checks that it differs (exit 3) and returns what the replay printed.
fn replay_differs_with(scratch: &Scratch, bytes: &[u8], key: &str, value: &str) -> String {
    let path = scratch.path(&format!("{key}.mcap"));
    let edited = rewrite(
        bytes,
        |_, _| {},
        |name, m| {
            if name == "lac.episode" {
                m.insert(key.to_owned(), value.to_owned());
            }
        },
    );
    std::fs::write(&path, edited).expect("written");
    let out = replay(&path);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(3), "{stdout}{}", text(&out.stderr));
    stdout
}

#[test]
fn replay_catches_a_tampered_action_and_a_tampered_seed() {
    let scratch = Scratch::new("tamper");
    let config = scratch.short_config(12);
    let (_, dir) = eval_recording(
        &scratch,
        &config,
        &["--episodes", "1", "--scenario", "hole-error", "--seed", "5"],
    );
    let path = dir.join("hole-error-5.mcap");
    let steps = check_episode(&path, 5, "hole-error", "scripted", 12);
    assert!(
        steps > 4,
        "the episode must outlast the tampered step: {steps} steps"
    );
    let bytes = std::fs::read(&path).expect("recording");

    // Copied unchanged, the recording replays the same: the rewrite itself changes nothing.
    let copy = scratch.path("copy.mcap");
    std::fs::write(&copy, rewrite(&bytes, |_, _| {}, |_, _| {})).expect("written");
    assert_eq!(replay(&copy).status.code(), Some(0));

    // Step 3's first action entry nudged: what that step returns (its reward, or else the next
    // observation) no longer matches, and nothing before it differs.
    let tampered = scratch.path("action.mcap");
    let edited = rewrite(
        &bytes,
        |topic, v| {
            if topic == "/lac/action" && v["step"] == 3 {
                let a = v["action"][0].as_f64().expect("a number");
                v["action"][0] = Value::from(if a > 0.0 { a - 0.25 } else { a + 0.25 });
            }
        },
        |_, _| {},
    );
    std::fs::write(&tampered, edited).expect("written");
    let out = replay(&tampered);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(3), "{stdout}{}", text(&out.stderr));
    assert!(
        stdout.contains("replay     DIFFERS: step 3: the reward differs")
            || stdout.contains("replay     DIFFERS: step 4: the observation's"),
        "{stdout}"
    );

    // Another seed draws another episode: it differs from the first observation on.
    let stdout = replay_differs_with(&scratch, &bytes, "seed", "6");
    assert!(
        stdout.contains("replay     DIFFERS: step 0: the observation's"),
        "{stdout}"
    );
}

#[test]
fn materials_record_one_file_each_and_a_damaged_file_is_a_clear_error() {
    let scratch = Scratch::new("materials");
    let config = scratch.short_config(4);
    let (report, dir) = eval_recording(
        &scratch,
        &config,
        &["--episodes", "1", "--scenario", "materials", "--seed", "9"],
    );
    let scenarios = report["scenarios"]
        .as_array()
        .expect("one report per material");
    let names = files(&dir);
    assert_eq!(names.len(), scenarios.len(), "{names:?}");
    for s in scenarios {
        let scenario = s["scenario"].as_str().expect("name");
        let material = scenario.strip_prefix("material:").expect("material:<name>");
        let file = format!("material-{material}-9.mcap");
        assert!(names.contains(&file), "{file} in {names:?}");
        check_episode(&dir.join(&file), 9, scenario, "scripted", 4);
    }
    let path = dir.join(&names[0]);
    replayed_the_same(&path);

    let bytes = std::fs::read(&path).expect("recording");
    let corrupted = scratch.path("corrupted.mcap");
    let mut bad = bytes.clone();
    bad[bytes.len() / 2] ^= 0x10;
    std::fs::write(&corrupted, &bad).expect("written");
    let out = replay(&corrupted);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.contains("the recording is corrupted"),
        "{stderr}"
    );
    assert_eq!(text(&out.stdout), "");

    let truncated = scratch.path("truncated.mcap");
    std::fs::write(&truncated, &bytes[..bytes.len() * 2 / 3]).expect("written");
    let out = replay(&truncated);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("the recording is truncated"), "{stderr}");

    let missing = scratch.path("missing.mcap");
    let out = replay(&missing);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("cannot read"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn a_material_with_the_hole_error_records_under_its_own_name_and_replays_the_same() {
    let scratch = Scratch::new("materials-hole-error");
    // Long enough to reach the face: before it, a hole moved across changes nothing observed.
    let config = scratch.short_config(60);
    let (report, dir) = eval_recording(
        &scratch,
        &config,
        &[
            "--episodes",
            "1",
            "--scenario",
            "materials-hole-error",
            "--seed",
            "9",
        ],
    );
    let scenarios = report["scenarios"].as_array().expect("one per material");
    let names = files(&dir);
    assert_eq!(names.len(), scenarios.len(), "{names:?}");
    for s in scenarios {
        let scenario = s["scenario"].as_str().expect("name");
        let material = scenario
            .strip_prefix("material:")
            .and_then(|m| m.strip_suffix("+hole-error"))
            .expect("material:<name>+hole-error");
        let file = format!("material-{material}+hole-error-9.mcap");
        assert!(names.contains(&file), "{file} in {names:?}");
        check_episode(&dir.join(&file), 9, scenario, "scripted", 60);
        // The replay finds the scenario by its recorded name, hole error and mount both.
        replayed_the_same(&dir.join(&file));
    }
    // Renamed the plain material, the same episode replays differently: the name carries the
    // hole error.
    let bytes = std::fs::read(dir.join("material-kl_bl+hole-error-9.mcap")).expect("recording");
    let stdout = replay_differs_with(&scratch, &bytes, "scenario", "material:kl_bl");
    assert!(stdout.contains("replay     DIFFERS: step "), "{stdout}");
}
