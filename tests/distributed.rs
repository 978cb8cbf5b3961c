//! Distributed training with the real processes over loopback Zenoh: `lac train` with two
//! actors, each recording a sample of its episodes; malformed transitions counted and dropped; an actor killed with SIGKILL rejoining;
//! a learner stopped and restarted resuming from its checkpoint with growing weight versions.
//! Small networks and budgets keep each test to seconds; every wait has a deadline.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use lac_transport::zenoh::Wait as _;
use lac_transport::{Inbox, TransportConfig};
use lac_wire::keys;
use lac_wire::msg::{self, LearnerTelemetry, Telemetry, TransitionBatch, WireSpaces};

const RUN: &str = "dist-test";

fn lac() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lac"))
}

/// A fresh directory holding a small-network config extending the shipped one.
fn setup(name: &str) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("lac-dist-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/lac.toml");
    let config = dir.join("tiny.toml");
    std::fs::write(
        &config,
        format!(
            "extends = {:?}\n[run]\nname = \"{RUN}\"\n[sac]\nwarmup_steps = 300\n\
             critic_burn_in = 0\nactor_hidden = [32, 32]\ncritic_hidden = [32, 32]\n\
             batch_size = 32\nreplay_capacity = 50000\n",
            shipped.display().to_string()
        ),
    )
    .expect("config");
    // The learner signs its weights with a key from `lac keygen`, as it does for a robot bridge.
    let keygen = lac()
        .args(["keygen", "--out"])
        .arg(dir.join("keys"))
        .output()
        .expect("lac keygen runs");
    assert!(keygen.status.success(), "lac keygen: {keygen:?}");
    (dir, config)
}

/// The secret key `setup` made in `dir`.
fn signing_key(dir: &Path) -> PathBuf {
    dir.join("keys/learner.key")
}

/// A child process killed when the test ends, however it ends.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Proc {
    fn terminate(&mut self) {
        let pid = nix::unistd::Pid::from_raw(self.0.id() as i32);
        nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).expect("SIGTERM");
    }

    /// Waits for the exit within `limit`; its stdout.
    fn finish(mut self, limit: Duration) -> (std::process::ExitStatus, String) {
        let deadline = Instant::now() + limit;
        loop {
            if let Some(status) = self.0.try_wait().expect("wait") {
                let mut out = String::new();
                if let Some(mut s) = self.0.stdout.take() {
                    std::io::Read::read_to_string(&mut s, &mut out).expect("stdout");
                }
                return (status, out);
            }
            assert!(
                Instant::now() < deadline,
                "the process did not exit in {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

fn learner(config: &Path, port: u16, out: &Path, steps: u64) -> Proc {
    let keys = config.parent().expect("the config's directory");
    let child = lac()
        .arg("--config")
        .arg(config)
        .arg("learner")
        .arg("--signing-key")
        .arg(signing_key(keys))
        .args(["--listen", &format!("tcp/127.0.0.1:{port}"), "--out"])
        .arg(out)
        .args(["--steps", &steps.to_string(), "--eval-every", "0"])
        .args(["--checkpoint-every", "0.5", "--weights-every", "20"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("lac learner starts");
    Proc(child)
}

fn actor(config: &Path, port: u16, id: u32) -> Proc {
    let child = lac()
        .arg("--config")
        .arg(config)
        .args(["actor", "--id", &id.to_string()])
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .stdout(Stdio::piped())
        .spawn()
        .expect("lac actor starts");
    Proc(child)
}

/// A client session of the learner's router and its statistics.
struct Watch {
    _session: lac_transport::zenoh::Session,
    stats: Inbox,
}

impl Watch {
    fn new(port: u16) -> (Self, lac_transport::zenoh::Session) {
        let cfg = TransportConfig::client(&format!("tcp/127.0.0.1:{port}"));
        let session = lac_transport::open(&cfg).expect("client session");
        let stats = Inbox::new(&session, &keys::telemetry_learner(RUN), 256).expect("subscribe");
        let publisher = lac_transport::open(&cfg).expect("second client session");
        (
            Watch {
                _session: session,
                stats,
            },
            publisher,
        )
    }

    /// Forgets the messages received so far.
    fn drain(&self) {
        while self.stats.try_recv().is_some() {}
    }

    /// The first statistics message satisfying `ok` within `limit`.
    fn until(
        &self,
        limit: Duration,
        what: &str,
        ok: impl Fn(&LearnerTelemetry) -> bool,
    ) -> LearnerTelemetry {
        let deadline = Instant::now() + limit;
        let mut last = None;
        while Instant::now() < deadline {
            if let Some(m) = self.stats.recv_timeout(Duration::from_millis(200))
                && let Ok(Telemetry::Learner(t)) = msg::decode_telemetry(&m.payload)
            {
                if ok(&t) {
                    return t;
                }
                last = Some(t);
            }
        }
        panic!("no learner statistics with {what} within {limit:?}; last: {last:#?}");
    }
}

fn json_lines(out: &str) -> Vec<serde_json::Value> {
    out.lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

#[test]
fn two_actors_train_with_the_learner_over_loopback() {
    let (dir, config) = setup("train");
    let port = lac_transport::free_loopback_port();
    let out = dir.join("run");
    let rec = dir.join("rec");
    let child = lac()
        .arg("--config")
        .arg(&config)
        .args(["train", "--steps", "1500", "--actors", "2", "--signing-key"])
        .arg(signing_key(&dir))
        .arg("--record")
        .arg(&rec)
        .args(["--record-every", "2"])
        .args(["--listen", &format!("tcp/127.0.0.1:{port}"), "--out"])
        .arg(&out)
        .args(["--eval-every", "1000", "--eval-episodes", "2"])
        // Its own dashboard port: the default 8080 may be taken, and then only the dashboard
        // would fail.
        .arg("--dashboard-listen")
        .arg(format!("127.0.0.1:{}", lac_transport::free_loopback_port()))
        .stdout(Stdio::piped())
        .spawn()
        .expect("lac train starts");
    let (status, stdout) = Proc(child).finish(Duration::from_secs(240));
    assert!(status.success(), "lac train: {status}\n{stdout}");
    let lines = json_lines(&stdout);
    let learner = lines
        .iter()
        .find(|v| v.get("updates").is_some())
        .unwrap_or_else(|| panic!("no learner summary in {stdout}"));
    let inserted = learner["env_steps"].as_u64().expect("env_steps");
    let updates = learner["updates"].as_u64().expect("updates");
    assert!(inserted >= 1500, "{learner}");
    assert_eq!(
        updates,
        inserted - 300,
        "one update per transition after warm-up: {learner}"
    );
    assert_eq!(
        learner["weights_version"].as_u64(),
        Some(updates),
        "{learner}"
    );
    assert_eq!(learner["dropped"], serde_json::json!({}), "{learner}");
    let actors: Vec<_> = lines.iter().filter(|v| v.get("actor").is_some()).collect();
    assert_eq!(actors.len(), 2, "{stdout}");
    for a in &actors {
        assert!(a["episodes"].as_u64().unwrap_or(0) > 0, "{a}");
        assert!(
            a["policy_version"].as_u64().unwrap_or(0) > 0,
            "{a}: never got weights"
        );
        assert_eq!(a["rejected_weights"].as_u64(), Some(0), "{a}");
    }
    // Each actor recorded its even-numbered episodes (one a stop cut short is removed), and
    // each recording re-simulates the same from its seed in the training environment.
    let mut names: Vec<String> = std::fs::read_dir(&rec)
        .expect("the recording folder")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    for a in &actors {
        let id = a["actor"].as_u64().expect("the actor's id");
        let prefix = format!("train-actor{id}-");
        let episodes: Vec<u64> = names
            .iter()
            .filter_map(|n| n.strip_prefix(&prefix)?.strip_suffix(".mcap")?.parse().ok())
            .collect();
        assert!(
            !episodes.is_empty(),
            "actor {id} recorded nothing: {names:?}"
        );
        let ran = a["episodes"].as_u64().expect("episodes");
        for k in episodes {
            assert!(k % 2 == 0 && k < ran, "episode {k} of {ran}: {names:?}");
            let path = rec.join(format!("{prefix}{k}.mcap"));
            let replay = lac()
                .args(["replay", "--json"])
                .arg(&path)
                .output()
                .expect("lac replay runs");
            let text = String::from_utf8_lossy(&replay.stdout);
            assert!(replay.status.success(), "{}: {text}", path.display());
            let summary: serde_json::Value = serde_json::from_str(&text).expect("JSON");
            assert_eq!(summary["replay"]["same"], true, "{summary}");
            assert_eq!(summary["scenario"], "train", "{summary}");
            let seed = learner::episode_seed(actor::service::actor_seed(1, id as u32), k);
            assert_eq!(summary["seed"], seed, "{summary}");
        }
    }
    assert_eq!(
        names.len(),
        names
            .iter()
            .filter(|n| n.starts_with("train-actor"))
            .count(),
        "{names:?}"
    );
    let curve = std::fs::read_to_string(out.join("curve.csv")).expect("curve.csv");
    assert!(curve.lines().count() >= 2, "no evaluation row: {curve}");
    assert!(
        learner::train::learner_file(&out).exists(),
        "no final checkpoint"
    );
    // The learner recorded what trained the run: its config and the commit.
    assert!(out.join("config.toml").is_file(), "no config.toml");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).expect("run.json"))
            .expect("run.json is JSON");
    assert_eq!(
        record["sessions"][0]["git_commit"],
        env!("LAC_GIT_COMMIT"),
        "{record}"
    );
    assert!(
        record["sessions"][0]["argv"]
            .as_array()
            .is_some_and(|a| a.iter().any(|x| x == "learner")),
        "the learner's own command line: {record}"
    );
    // No process of the run outlives the launcher.
    let needle = out.display().to_string();
    for entry in std::fs::read_dir("/proc").expect("/proc") {
        let path = entry.expect("entry").path().join("cmdline");
        if let Ok(cmdline) = std::fs::read(&path) {
            let cmdline = String::from_utf8_lossy(&cmdline).replace('\0', " ");
            assert!(
                !cmdline.contains(&needle) || !cmdline.contains("lac"),
                "orphan: {cmdline}"
            );
        }
    }
    std::fs::remove_dir_all(&dir).expect("clean up");
}

const SPACES: WireSpaces = WireSpaces {
    motion_dim: 38,
    force_steps: 25,
    force_channels: 3,
    action_dim: 9,
};

fn valid_batch(len: u32) -> TransitionBatch {
    let n = len as usize;
    let s = SPACES;
    TransitionBatch {
        actor: 77,
        episode: 0,
        seq: 0,
        policy_version: 0,
        spaces: s,
        len,
        motion: vec![0.1; n * s.motion_dim as usize],
        forces: vec![0.0; n * s.force_len()],
        action: vec![0.0; n * s.action_dim as usize],
        reward: vec![0.5; n],
        next_motion: vec![0.1; n * s.motion_dim as usize],
        next_forces: vec![0.0; n * s.force_len()],
        terminated: vec![false; n],
        episode_end: false,
    }
}

#[test]
fn malformed_transitions_are_counted_and_dropped() {
    let (dir, config) = setup("malformed");
    let port = lac_transport::free_loopback_port();
    let mut learner = learner(&config, port, &dir.join("run"), 1_000_000);
    let (watch, session) = Watch::new(port);
    watch.until(Duration::from_secs(60), "a first message", |_| true);
    let key = keys::transitions(RUN, 77);
    let publisher = lac_transport::reliable_publisher(&session, &key).expect("publisher");
    let good = msg::encode_transitions(&valid_batch(10));
    let mut wrong_version = good.clone();
    wrong_version[4] = 9;
    let mut wrong_magic = good.clone();
    wrong_magic[0] = b'X';
    // The frame's last byte is the `episode_end` bool: 7 is no bool.
    let mut malformed = good.clone();
    *malformed.last_mut().expect("bytes") = 7;
    let mut nan = valid_batch(10);
    nan.reward[3] = f32::NAN;
    let other_shape = TransitionBatch {
        spaces: WireSpaces {
            motion_dim: 5,
            ..SPACES
        },
        motion: vec![0.0; 50],
        next_motion: vec![0.0; 50],
        ..valid_batch(10)
    };
    let bad: Vec<(&str, Vec<u8>)> = vec![
        ("malformed", malformed),
        ("truncated", b"LACT\x01\x00garbage".to_vec()),
        ("truncated", good[..good.len() / 2].to_vec()),
        ("truncated", good[..3].to_vec()),
        ("wrong_version", wrong_version),
        ("bad_magic", wrong_magic),
        ("oversized", vec![0u8; msg::MAX_MESSAGE_BYTES + 1]),
        ("non_finite", msg::encode_transitions(&nan)),
        ("spaces", msg::encode_transitions(&other_shape)),
    ];
    for (_, bytes) in &bad {
        publisher.put(bytes.clone()).wait().expect("put");
    }
    let t = watch.until(Duration::from_secs(30), "every bad message counted", |t| {
        t.dropped.values().sum::<u64>() == bad.len() as u64
    });
    for (kind, _) in &bad {
        assert!(
            t.dropped.contains_key(*kind),
            "{kind} not counted: {:?}",
            t.dropped
        );
    }
    assert_eq!(t.env_steps, 0, "a bad message was stored: {t:#?}");
    // The learner still takes good input.
    publisher.put(good).wait().expect("put");
    watch.until(Duration::from_secs(30), "the good batch stored", |t| {
        t.env_steps == 10
    });
    learner.terminate();
    let (status, out) = learner.finish(Duration::from_secs(30));
    assert!(status.success(), "learner: {status}\n{out}");
    assert!(learner::train::learner_file(&dir.join("run")).exists());
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn actors_pause_while_the_learner_falls_behind() {
    // Wide networks and big batches make the learner far slower than two actors: the rate
    // limiter pauses them, so inserts stay within the allowed lead of the updates.
    let (dir, config) = setup("pause");
    let slow = dir.join("slow.toml");
    std::fs::write(
        &slow,
        format!(
            "extends = {:?}\n[sac]\nactor_hidden = [256, 256]\ncritic_hidden = [256, 256]\n\
             batch_size = 512\n",
            config.display().to_string()
        ),
    )
    .expect("config");
    let port = lac_transport::free_loopback_port();
    let child = lac()
        .arg("--config")
        .arg(&slow)
        .args([
            "learner",
            "--listen",
            &format!("tcp/127.0.0.1:{port}"),
            "--out",
        ])
        .arg(dir.join("run"))
        .args([
            "--steps",
            "1000000",
            "--eval-every",
            "0",
            "--max-insert-lead",
            "200",
        ])
        .stdout(Stdio::piped())
        .spawn()
        .expect("lac learner starts");
    let _learner = Proc(child);
    let (watch, session) = Watch::new(port);
    let heartbeats =
        Inbox::new(&session, &keys::heartbeats_all(RUN), 256).expect("heartbeat subscriber");
    let _actors = [actor(&slow, port, 0), actor(&slow, port, 1)];
    let deadline = Instant::now() + Duration::from_secs(90);
    let mut paused = false;
    while !paused {
        assert!(Instant::now() < deadline, "no actor reported a pause");
        if let Some(m) = heartbeats.recv_timeout(Duration::from_millis(200))
            && let Ok(Telemetry::Heartbeat(h)) = msg::decode_telemetry(&m.payload)
        {
            paused = h.paused;
        }
    }
    // While paused, the lead stays bounded: the allowance, plus what was in flight (each actor
    // finishes its episode: at most 200 steps).
    let t = watch.until(Duration::from_secs(30), "updates after the pause", |t| {
        t.updates > 0
    });
    let later = watch.until(Duration::from_secs(30), "a later message", |u| {
        u.wall_time_s > t.wall_time_s + 2.0
    });
    let lead = later.env_steps - 300 - later.updates;
    assert!(
        lead <= 200 + 2 * 200,
        "inserts ran {lead} ahead of the updates: {later:#?}"
    );
    assert!(later.updates > t.updates, "the learner stopped learning");
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn a_killed_actor_rejoins_and_a_restarted_learner_resumes() {
    let (dir, config) = setup("faults");
    let port = lac_transport::free_loopback_port();
    let out = dir.join("run");
    let mut first = learner(&config, port, &out, 1_000_000);
    let (watch, session) = Watch::new(port);
    let mut a = actor(&config, port, 0);
    let before = watch.until(Duration::from_secs(90), "updates and weights", |t| {
        t.updates > 200 && t.weights_version > 0
    });
    // The weights a late joiner (a robot bridge) fetches carry the learner's signature.
    let latest = lac_transport::fetch_latest(&session, &keys::weights(RUN), Duration::from_secs(5))
        .expect("fetch")
        .expect("the learner serves its latest weights");
    let weights = lac_wire::msg::decode_weights(&latest).expect("weights decode");
    let public =
        lac_wire::signing::read_verifying_key(&dir.join("keys/learner.pub")).expect("public key");
    assert_eq!(lac_wire::signing::verify(&weights, &public), Ok(()));
    // SIGKILL mid-episode: whatever was unsent is lost, nothing partial is stored.
    a.0.kill().expect("SIGKILL");
    a.0.wait().expect("reaped");
    let _a = actor(&config, port, 0);
    let rejoined = watch.until(Duration::from_secs(90), "the restarted actor's data", |t| {
        t.env_steps > before.env_steps + 300 && t.updates > before.updates
    });
    assert!(
        rejoined.dropped.is_empty(),
        "dropped: {:?}",
        rejoined.dropped
    );
    let lag = rejoined
        .actors
        .iter()
        .find(|a| a.actor == 0)
        .expect("actor 0 listed");
    assert!(lag.policy_version > 0, "{lag:?}");

    // Stop the learner (final checkpoint); the actor waits; a new learner resumes.
    first.terminate();
    let (status, stdout) = first.finish(Duration::from_secs(30));
    assert!(status.success(), "{status}\n{stdout}");
    let stopped = json_lines(&stdout)
        .into_iter()
        .find(|v| v.get("updates").is_some())
        .expect("learner summary");
    let version = stopped["weights_version"].as_u64().expect("version");
    watch.drain();
    let mut second = learner(&config, port, &out, 1_000_000);
    let resumed = watch.until(Duration::from_secs(90), "a resumed learner", |_| true);
    assert!(
        resumed.updates >= stopped["updates"].as_u64().expect("updates"),
        "the restarted learner did not resume: {resumed:#?} after {stopped}"
    );
    watch.until(
        Duration::from_secs(90),
        "newer weights after the restart",
        |t| t.weights_version > version && t.env_steps > resumed.env_steps,
    );
    // The run's record has both learners' sessions; the second stops as cleanly, before the
    // folder goes (a running learner still writes into it).
    second.terminate();
    let (status, stdout) = second.finish(Duration::from_secs(30));
    assert!(status.success(), "{status}\n{stdout}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).expect("run.json"))
            .expect("run.json is JSON");
    assert_eq!(
        record["sessions"].as_array().map(Vec::len),
        Some(2),
        "{record}"
    );
    std::fs::remove_dir_all(&dir).expect("clean up");
}
