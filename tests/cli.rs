//! End-to-end tests of the `lac` binary: help, `config check`, `lac report` on runs it finds,
//! the short runs of the others, and `lac ur-sim` serving two controllers until SIGTERM.

use std::io::{BufRead, BufReader};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use robot_bridge::client::{ClientConfig, RobotState, RtdeClient, STATE_OUTPUTS};

fn workspace_root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the lac crate sits in the workspace")
}

/// Runs `lac` with `args` in `dir`.
fn lac_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lac"))
        .args(args)
        .current_dir(dir)
        .env_remove("RUST_LOG")
        .output()
        .expect("lac runs")
}

/// Runs `lac` with `args` from the workspace root.
fn lac(args: &[&str]) -> Output {
    lac_in(workspace_root(), args)
}

fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// A fresh directory under the system temp dir, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(label: &str) -> Self {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("lac-cli-{}-{n}-{label}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir can be made");
        Self(dir)
    }

    /// Writes the shipped config with its one line starting `old` replaced by `new`.
    fn edited_config(&self, old: &str, new: &str) -> PathBuf {
        self.edited_config_lines(&[(old, new)])
    }

    /// Writes the shipped config with each one line starting `old` replaced by its `new`.
    fn edited_config_lines(&self, edits: &[(&str, &str)]) -> PathBuf {
        let shipped = std::fs::read_to_string(workspace_root().join("configs/lac.toml"))
            .expect("shipped config is readable");
        for (old, _) in edits {
            assert_eq!(
                shipped.lines().filter(|line| line.starts_with(old)).count(),
                1,
                "expected one line starting with {old:?}"
            );
        }
        let edited: Vec<&str> = shipped
            .lines()
            .map(|line| {
                edits
                    .iter()
                    .find(|(old, _)| line.starts_with(old))
                    .map_or(line, |(_, new)| new)
            })
            .collect();
        let path = self.0.join("lac.toml");
        std::fs::write(&path, edited.join("\n")).expect("temp config can be written");
        path
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn help_lists_every_subcommand() {
    let output = lac(&["--help"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let help = stdout(&output);
    for name in [
        "config",
        "train",
        "learner",
        "actor",
        "eval",
        "dashboard",
        "replay",
        "plot",
        "keygen",
        "ur-sim",
        "bridge",
        "bench",
        "report",
    ] {
        assert!(
            help.lines()
                .any(|line| line.trim_start().starts_with(&format!("{name} "))),
            "`lac --help` does not list `{name}`:\n{help}"
        );
    }
}

#[test]
fn keygen_writes_a_key_pair_once_and_refuses_to_overwrite_it() {
    let scratch = Scratch::new("keygen");
    let out = scratch.0.join("keys");
    let out_arg = out.to_str().expect("utf-8 path");
    let first = lac(&["keygen", "--out", out_arg, "--name", "lab"]);
    assert!(first.status.success(), "{}", stderr(&first));
    let (secret, public) = (out.join("lab.key"), out.join("lab.pub"));
    assert_eq!(
        stdout(&first),
        format!(
            "secret key: {} (give it to the learner: --signing-key)\npublic key: {} (give it to \
             the robot bridge)\n",
            secret.display(),
            public.display()
        )
    );
    let key = lac_wire::signing::read_signing_key(&secret).expect("a secret key file");
    let read_public = lac_wire::signing::read_verifying_key(&public).expect("a public key file");
    assert_eq!(key.verifying_key(), read_public);

    let again = lac(&["keygen", "--out", out_arg, "--name", "lab"]);
    assert_eq!(again.status.code(), Some(1));
    assert_eq!(
        stderr(&again),
        format!(
            "error: {}: exists already; remove it or choose another name\n",
            secret.display()
        )
    );
    let unchanged = lac_wire::signing::read_signing_key(&secret).expect("still there");
    assert_eq!(unchanged.to_bytes(), key.to_bytes());
}

#[test]
fn config_check_accepts_the_shipped_config() {
    let output = lac(&["config", "check", "--config", "configs/lac.toml"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(stdout(&output), "ok: configs/lac.toml\n");
}

#[test]
fn config_check_finds_the_workspace_config_from_elsewhere() {
    let elsewhere = Scratch::new("elsewhere");
    let output = lac_in(&elsewhere.0, &["config", "check"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let expected = workspace_root().join("configs/lac.toml");
    assert_eq!(stdout(&output), format!("ok: {}\n", expected.display()));
}

/// `lac config check` on the shipped config with one line edited fails with exit code 1 and
/// exactly the message `message` after the file's path.
fn assert_config_check_fails(label: &str, edit: (&str, &str), message: &str) {
    let scratch = Scratch::new(label);
    let path = scratch.edited_config(edit.0, edit.1);
    let output = lac(&[
        "config",
        "check",
        "--config",
        path.to_str().expect("utf-8 path"),
    ]);
    assert_eq!(output.status.code(), Some(1));
    assert_eq!(
        stderr(&output),
        format!("error: {}: {message}\n", path.display())
    );
}

#[test]
fn config_check_names_a_misspelt_key() {
    assert_config_check_fails(
        "misspelt",
        ("outer_mass =", "outr_mass = [1.0, 1.0, 1.0]"),
        "unknown key `controller.outr_mass`",
    );
}

#[test]
fn config_check_names_an_out_of_range_key_and_its_range() {
    assert_config_check_fails(
        "gamma",
        ("gamma =", "gamma = 1.5"),
        "`sac.gamma` = 1.5 is out of range: allowed (0, 1)",
    );
}

#[test]
fn config_check_names_a_missing_file() {
    let output = lac(&["config", "check", "--config", "configs/missing.toml"]);
    assert_eq!(output.status.code(), Some(1));
    let err = stderr(&output);
    assert!(
        err.starts_with("error: cannot read config configs/missing.toml: "),
        "{err}"
    );
}

/// A run directory `runs/<name>/seed-<seed>` with a two-row `curve.csv` and, when asked, a
/// fresh checkpoint of the shipped config's networks.
fn fake_run(runs: &Path, name: &str, seed: u64, checkpoint: bool) {
    let dir = runs.join(name).join(format!("seed-{seed}"));
    std::fs::create_dir_all(&dir).expect("run dir");
    std::fs::write(
        dir.join("curve.csv"),
        "env_steps,updates,wall_s,eval_success_rate,eval_mean_return,eval_mean_steps\n\
         5000,0,10.0,1.0000,180.0,50.00\n10000,5000,40.0,0.9000,160.0,60.00\n",
    )
    .expect("curve");
    if checkpoint {
        fresh_checkpoint(&dir.join("learner.safetensors"));
    }
}

#[test]
fn report_evaluates_the_runs_it_finds_and_says_what_is_missing() {
    let scratch = Scratch::new("report");
    let runs = scratch.0.join("runs");
    fake_run(&runs, "lac", 1, true);
    fake_run(&runs, "lac", 2, false);
    // Seed 2 says which commit trained it (`run.json`, as `lac train` writes it); seed 1 is
    // from before that record.
    let record = serde_json::json!({"sessions": [{
        "git_commit": "0123456789abcdef0123456789abcdef01234567",
        "started_unix_s": 1_700_000_000u64,
        "argv": ["lac", "train", "--local"],
        "config": "configs/lac.toml",
        "seed": 2,
    }]});
    std::fs::write(runs.join("lac/seed-2/run.json"), record.to_string()).expect("run.json");
    // Seed 1 also has a policy that validation selected (`lac train --select`): the report
    // evaluates that one, not the last checkpoint.
    let seed_1 = runs.join("lac/seed-1");
    let selected = learner::Policy::load(&seed_1.join("learner.safetensors")).expect("policy");
    std::fs::write(
        seed_1.join("selected.safetensors"),
        selected.to_safetensors().expect("bytes"),
    )
    .expect("selected");
    std::fs::write(
        seed_1.join("selection.csv"),
        "env_steps,worst_success,mean_success,mean_return,nominal_success,selected\n\
         5000,0.9,0.9,150.0,0.9,1\n7000,1.0,1.0,170.0,1.0,1\n10000,0.8,0.8,120.0,0.8,0\n",
    )
    .expect("selection.csv");
    // The project's recipe's LAC, a curve without a checkpoint: drawn, not evaluated; the same
    // for LAC trained on the materials' corners, with the whole residual and the axial one, and
    // for the latter's fixed-impedance ablation (its LSTM ablation has no run at all).
    fake_run(&runs, "lac-bridge-materials", 1, false);
    fake_run(&runs, "lac-bridge-corners", 1, false);
    fake_run(&runs, "lac-bridge-corners-train-axial", 1, false);
    fake_run(&runs, "lac-bridge-corners-train-axial-fixed-imp", 1, false);
    let out = scratch.0.join("results");
    let output = lac(&[
        "report",
        "--runs",
        runs.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--episodes",
        "2",
    ]);
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).expect("json"))
            .expect("valid JSON");
    let algorithms = report["algorithms"].as_array().expect("algorithms");
    let names: Vec<&str> = algorithms
        .iter()
        .filter_map(|a| a["name"].as_str())
        .collect();
    assert_eq!(
        names,
        [
            "LAC",
            "TD3",
            "SAC",
            "LAC w/ fixed Imp",
            "LAC w/o LSTM",
            "LAC trained with hole errors",
            "LAC with the planner's search",
            "LAC, project recipe",
            "LAC w/ fixed Imp, project recipe",
            "LAC w/o LSTM, project recipe",
            "LAC, corners recipe",
            "LAC, corners recipe trained with the axial search",
            "LAC w/ fixed Imp, corners recipe trained with the axial search",
            "LAC w/o LSTM, corners recipe trained with the axial search",
            "LAC, force-priced recipe",
            "LAC w/ fixed Imp, force-priced recipe",
            "LAC w/o LSTM, force-priced recipe"
        ],
        "the paper's five, in its order, then what goes beyond it"
    );
    let lac_runs = algorithms[0]["runs"].as_array().expect("runs");
    assert_eq!(lac_runs.len(), 2, "{lac_runs:?}");
    assert!(
        lac_runs[0]["checkpoint"]
            .as_str()
            .is_some_and(|c| c.ends_with("selected.safetensors")),
        "{lac_runs:?}"
    );
    assert_eq!(lac_runs[0]["selected_env_steps"], 7000, "{lac_runs:?}");
    assert!(
        lac_runs[1]["checkpoint"].is_null(),
        "seed 2 has a curve only"
    );
    let scenarios: Vec<&str> = algorithms[0]["scenarios"]
        .as_array()
        .expect("scenarios")
        .iter()
        .filter_map(|s| s["scenario"].as_str())
        .collect();
    assert_eq!(
        scenarios,
        [
            "nominal",
            "hole-error",
            "material:kl_bl",
            "material:kl_bs",
            "material:ks_bl",
            "material:ks_bs",
            "material:kl_bl+hole-error",
            "material:kl_bs+hole-error",
            "material:ks_bl+hole-error",
            "material:ks_bs+hole-error"
        ]
    );
    for s in algorithms[0]["scenarios"].as_array().expect("scenarios") {
        assert_eq!(s["pooled"]["trials"], 2, "one checkpoint, 2 episodes: {s}");
        assert_eq!(s["per_seed"][0][0], 1, "{s}");
    }
    for a in &algorithms[1..6] {
        assert_eq!(a["runs"].as_array().map(Vec::len), Some(0), "{a}");
    }
    // The search runs LAC's own checkpoints (lac-search.toml's run.name is LAC's).
    assert_eq!(algorithms[6]["runs"], algorithms[0]["runs"]);
    assert_eq!(
        algorithms[6]["scenarios"].as_array().map(Vec::len),
        Some(10)
    );
    // The nominal figures are `lac eval`'s on the same checkpoint, scenario and seeds.
    let checkpoint = runs.join("lac/seed-1/learner.safetensors");
    let eval = lac(&[
        "eval",
        "--checkpoint",
        checkpoint.to_str().expect("utf-8"),
        "--episodes",
        "2",
        "--json",
    ]);
    assert_eq!(eval.status.code(), Some(0), "{}", stderr(&eval));
    let eval: serde_json::Value = serde_json::from_str(&stdout(&eval)).expect("eval JSON");
    let nominal = &algorithms[0]["scenarios"][0]["pooled"];
    for key in ["successes", "max_force_mean", "steps_mean"] {
        assert_eq!(nominal[key], eval[key], "{key}");
    }
    // The tables say what is not trained, and which claims could not be tested.
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(md.contains("| TD3 | `td3.toml` | not trained"), "{md}");
    assert!(
        md.contains(
            "| LAC | `lac.toml` | 1, 2 | 1 | s1: selected at 7k | s1: not recorded, s2: \
             `0123456` |"
        ),
        "{md}"
    );
    assert!(
        md.contains("not tested: no checkpoint of LAC w/ fixed Imp"),
        "{md}"
    );
    // Beyond the paper: each material with the hole error, LAC's row with its 2 trials each.
    let (_, both) = md
        .split_once("## Hole-centre error on each material (not in the paper)")
        .expect("the materials-with-hole-error table");
    let lac_row = both
        .lines()
        .find(|l| l.starts_with("| LAC |"))
        .expect("LAC's row");
    assert_eq!(lac_row.matches("/2, ").count(), 4, "{lac_row}");
    // LAC's hole-error rate has its Wilson interval, in the table and in the JSON; a claim
    // about the ablations, untested, has none.
    assert!(
        md.contains("| holds here? | 95 % intervals (trials pooled over seeds) |"),
        "{md}"
    );
    let claims = report["claims"].as_array().expect("claims");
    let claim = |start: &str| {
        claims
            .iter()
            .find(|c| c["claim"].as_str().is_some_and(|t| t.starts_with(start)))
            .unwrap_or_else(|| panic!("no claim {start:?}"))
    };
    let rate = claim("LAC succeeds in at least 18");
    assert_eq!(rate["evidence"][0]["unit"], "%", "{rate}");
    let i = &rate["evidence"][0]["interval"];
    let (lo, hi) = (i["lo"].as_f64().expect("lo"), i["hi"].as_f64().expect("hi"));
    assert!(0.0 <= lo && lo < hi && hi <= 100.0, "{rate}");
    assert!(rate["resolution"].is_string(), "{rate}");
    let force = claim("LAC's maximum contact force");
    assert_eq!(
        force["evidence"].as_array().map(Vec::len),
        Some(0),
        "{force}"
    );
    assert!(force["resolution"].is_null(), "{force}");
    // The project's recipe has its own LAC and ablations; none of them is evaluated here.
    assert!(
        md.contains(
            "| V.B, hole error, project recipe | LAC succeeds in at least 18 of 20 trials with a \
             1-5 mm hole-centre error. | - | not tested: no checkpoint of LAC, project recipe |"
        ),
        "{md}"
    );
    assert_eq!(algorithms[7]["runs"].as_array().map(Vec::len), Some(1));
    for a in &algorithms[8..10] {
        assert_eq!(a["runs"].as_array().map(Vec::len), Some(0), "{a}");
    }
    for a in &algorithms[10..13] {
        assert_eq!(a["runs"].as_array().map(Vec::len), Some(1), "{a}");
        assert_eq!(a["scenarios"].as_array().map(Vec::len), Some(0), "{a}");
    }
    assert_eq!(algorithms[13]["runs"].as_array().map(Vec::len), Some(0));
    // The corners recipe trained with the axial search is a family of its own, judged on its
    // own ablations.
    assert!(
        md.contains(
            "| V.B, hole error, corners recipe trained with the axial search | LAC's maximum \
             contact force is lower than the ablations'. | - | not tested: no checkpoint of \
             LAC, corners recipe trained with the axial search, LAC w/ fixed Imp, corners recipe \
             trained with the axial search, LAC w/o LSTM, corners recipe trained with the axial \
             search |"
        ),
        "{md}"
    );
    assert!(
        md.contains("(18/20)"),
        "the paper's hole-error successes beside ours: {md}"
    );
    // The results folder keeps the runs it was made of, and makes the same report alone.
    assert!(out.join("runs/lac/seed-1/selected.safetensors").is_file());
    assert!(out.join("runs/lac/seed-1/selection.csv").is_file());
    assert!(!out.join("runs/lac/seed-1/policy.safetensors").exists());
    assert!(out.join("runs/lac/seed-2/curve.csv").is_file());
    assert!(out.join("runs/lac/seed-2/run.json").is_file());
    assert!(!out.join("runs/lac/seed-1/run.json").exists());
    assert!(!out.join("runs/lac/seed-2/policy.safetensors").exists());
    let again = scratch.0.join("again");
    let output = lac(&[
        "report",
        "--runs",
        out.join("runs").to_str().expect("utf-8"),
        "--out",
        again.to_str().expect("utf-8"),
        "--episodes",
        "2",
    ]);
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let second: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(again.join("report.json")).expect("json"))
            .expect("valid JSON");
    assert_eq!(
        second["algorithms"][0]["scenarios"], algorithms[0]["scenarios"],
        "the same numbers from the kept policies"
    );
    assert_eq!(second["claims"], report["claims"]);
    assert_eq!(
        second["algorithms"][0]["runs"][0]["selected_env_steps"], 7000,
        "the kept run is still the selected policy"
    );
    assert_eq!(
        second["algorithms"][0]["runs"][1]["trained_at"],
        serde_json::json!(["0123456789abcdef0123456789abcdef01234567"]),
        "the kept run still says what trained it"
    );
    let kept = |dir: &Path| std::fs::read(dir.join("runs/lac/seed-1/selected.safetensors"));
    assert_eq!(
        kept(&again).expect("kept again"),
        kept(&out).expect("kept"),
        "a kept policy file has the same bytes on every report"
    );
    for figure in [
        "training-return",
        "training-success",
        "recipe-training-success",
        "corners-training-success",
        "nominal-depth",
        "nominal-force",
    ] {
        let png = std::fs::read(out.join("figures").join(format!("{figure}.png"))).expect(figure);
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{figure}");
        assert!(
            md.contains(&format!("figures/{figure}.png")),
            "{figure} in the report"
        );
    }
    // The search runs LAC's checkpoints: LAC's curve is drawn once, under LAC's name.
    let svg = std::fs::read_to_string(out.join("figures/training-success.svg")).expect("svg");
    assert!(svg.contains("LAC (2 seeds)"), "LAC's band in the legend");
    assert!(!svg.contains("planner"), "a second copy of LAC's curve");
    assert!(
        !svg.contains("recipe"),
        "the recipe's curves have a figure of their own"
    );
    let svg =
        std::fs::read_to_string(out.join("figures/recipe-training-success.svg")).expect("svg");
    assert!(svg.contains("LAC, project recipe (1 seed)"), "{svg}");
    assert!(svg.contains("LAC, corners recipe (1 seed)"), "{svg}");
    assert!(!svg.contains("axial"), "a figure of its own: {svg}");
    let svg =
        std::fs::read_to_string(out.join("figures/corners-training-success.svg")).expect("svg");
    for label in [
        "LAC, corners recipe trained with the axial search (1 seed)",
        "LAC w/ fixed Imp, corners recipe trained with the axial search (1 seed)",
    ] {
        assert!(svg.contains(label), "{label}: {svg}");
    }
    assert!(!svg.contains("LSTM"), "no run, no band: {svg}");
    assert!(
        md.contains("LAC, corners recipe (not in the paper): LAC under the project's recipe"),
        "the corners recipe is described where its curve is drawn: {md}"
    );
    assert!(
        md.contains(
            "The corners recipe trained with the axial search (not in the paper): the same \
             recipe trained with the axial search it is tested with, LAC and both ablations"
        ),
        "{md}"
    );
}

#[test]
fn report_refuses_no_runs_and_a_checkpoint_of_another_config() {
    let scratch = Scratch::new("report-bad");
    let runs = scratch.0.join("runs");
    let out = scratch.0.join("results");
    let args = |runs: &Path| {
        lac(&[
            "report",
            "--runs",
            runs.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
            "--episodes",
            "1",
        ])
    };
    let output = args(&runs);
    assert_eq!(output.status.code(), Some(1));
    let err = stderr(&output);
    assert!(
        err.contains("no runs under") && err.contains("runs"),
        "{err}"
    );
    // LAC's networks (9 actions) where the fixed-impedance ablation's (3) belong.
    fake_run(&runs, "lac-fixed-imp", 1, true);
    let output = args(&runs);
    assert_eq!(output.status.code(), Some(1));
    let err = stderr(&output);
    assert!(
        err.contains("lac-fixed-imp/seed-1/learner.safetensors under lac-fixed-imp.toml")
            && err.contains("trained for"),
        "{err}"
    );
    assert!(!out.join("report.md").exists(), "nothing written");
    // A run record that is not one is named, not skipped.
    let runs = scratch.0.join("runs-2");
    fake_run(&runs, "lac", 1, false);
    std::fs::write(runs.join("lac/seed-1/run.json"), "{\"sessions\": 3}").expect("write");
    let output = args(&runs);
    assert_eq!(output.status.code(), Some(1));
    let err = stderr(&output);
    assert!(
        err.contains("lac/seed-1/run.json is not a run record"),
        "{err}"
    );
    assert!(!out.join("report.md").exists(), "nothing written");
}

#[test]
fn bench_controller_prints_one_json_object_with_its_baseline() {
    let output = lac(&["bench", "controller", "--json", "--steps", "500"]);
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let out = stdout(&output);
    assert_eq!(out.lines().count(), 1, "{out}");
    let report: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
    for key in [
        "double_loop_step_us_p50",
        "double_loop_step_us_p99",
        "ik_closed_form_us_p50",
        "ik_iterative_us_p50",
        "ik_speedup_vs_iterative",
    ] {
        let v = report[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} missing: {out}"));
        assert!(v.is_finite() && v > 0.0, "{key} = {v}");
    }
}

#[test]
fn eval_scripted_reports_its_episodes_as_one_json_object() {
    let output = lac(&[
        "eval",
        "--policy",
        "scripted",
        "--scenario",
        "nominal",
        "--episodes",
        "2",
        "--json",
    ]);
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let out = stdout(&output);
    assert_eq!(out.lines().count(), 1, "{out}");
    let report: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
    assert_eq!(report["trials"], 2);
    assert_eq!(report["scenario"], "nominal");
    let successes = report["successes"].as_u64().expect("successes");
    assert!(successes <= 2);
    let force = report["max_force_mean"].as_f64().expect("max_force_mean");
    assert!(force.is_finite() && force >= 0.0, "{force}");
    assert!(
        report.get("episodes").is_none(),
        "only with --per-episode: {report}"
    );
}

#[test]
fn eval_runs_each_material_with_the_hole_error_too() {
    let run = |scenario: &str| -> serde_json::Value {
        let output = lac(&[
            "eval",
            "--policy",
            "scripted",
            "--scenario",
            scenario,
            "--episodes",
            "1",
            "--seed",
            "2000001",
            "--json",
            "--per-episode",
        ]);
        assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
        serde_json::from_str(&stdout(&output)).expect("one JSON object")
    };
    let both = run("materials-hole-error");
    let names: Vec<&str> = both["scenarios"]
        .as_array()
        .expect("one per material")
        .iter()
        .filter_map(|s| s["scenario"].as_str())
        .collect();
    assert_eq!(
        names,
        [
            "material:kl_bl+hole-error",
            "material:kl_bs+hole-error",
            "material:ks_bl+hole-error",
            "material:ks_bs+hole-error"
        ]
    );
    // The same seed on the same mount, with and without the hole moved: another episode.
    let plain = run("materials");
    let episode = |v: &serde_json::Value| v["scenarios"][0]["episodes"][0].clone();
    assert_ne!(
        episode(&both)["max_force"],
        episode(&plain)["max_force"],
        "{both} {plain}"
    );
}

#[test]
fn eval_per_episode_lists_each_seed_with_what_the_summary_counts() {
    // The scripted policy's hole-error episodes from `seed`, with the per-episode list.
    let per_episode = |episodes: &str, seed: &str| -> serde_json::Value {
        let output = lac(&[
            "eval",
            "--policy",
            "scripted",
            "--scenario",
            "hole-error",
            "--episodes",
            episodes,
            "--seed",
            seed,
            "--json",
            "--per-episode",
        ]);
        assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
        serde_json::from_str(&stdout(&output)).expect("one JSON object")
    };
    let report = per_episode("3", "2000000");
    let episodes = report["episodes"].as_array().expect("episodes");
    let seeds: Vec<u64> = episodes.iter().filter_map(|e| e["seed"].as_u64()).collect();
    assert_eq!(seeds, [2_000_000, 2_000_001, 2_000_002], "{report}");
    let known = [
        "success",
        "force_limit",
        "chain_violated",
        "time_limit",
        "unreachable",
    ];
    for e in episodes {
        let outcome = e["outcome"].as_str().expect("outcome");
        assert!(known.contains(&outcome), "{e}");
        assert_eq!(
            report["outcomes"][outcome].as_u64().map(|n| n > 0),
            Some(true),
            "the summary counts {outcome}: {report}"
        );
    }
    let successes = episodes
        .iter()
        .filter(|e| e["outcome"] == "success")
        .count() as u64;
    assert_eq!(report["successes"].as_u64(), Some(successes), "{report}");
    let forces: Vec<f64> = episodes
        .iter()
        .filter_map(|e| e["max_force"].as_f64())
        .collect();
    assert_eq!(forces.len(), 3, "{report}");
    let mean = forces.iter().sum::<f64>() / forces.len() as f64;
    let reported = report["max_force_mean"].as_f64().expect("max_force_mean");
    assert!((mean - reported).abs() < 1e-9, "{mean} vs {reported}");
    // One episode rerun alone by its seed ends the same way.
    let alone = per_episode("1", "2000001");
    assert_eq!(alone["episodes"][0], episodes[1]);
}

#[test]
fn bench_env_prints_env_and_physics_rates_beside_the_bare_scene() {
    let output = lac(&["bench", "env", "--json", "--steps", "50"]);
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let out = stdout(&output);
    let report: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
    assert_eq!(report["high_level_steps"], 50);
    let env = report["env_steps_per_s"].as_f64().expect("env_steps_per_s");
    let physics = report["physics_steps_per_s"]
        .as_f64()
        .expect("physics_steps_per_s");
    // 25 low-level steps per high-level step at 500 Hz under 20 Hz.
    assert!((physics / env - 25.0).abs() < 1e-9, "{physics} vs {env}");
    assert!(
        report["baseline_scene_steps_per_s"]
            .as_f64()
            .expect("baseline")
            > 0.0
    );
}

/// `lac.toml` with small networks and a short warm-up, so updates run within seconds.
fn small_learner_config(scratch: &Scratch) -> PathBuf {
    scratch.edited_config_lines(&[
        ("actor_hidden =", "actor_hidden = [32, 32]"),
        ("critic_hidden =", "critic_hidden = [32, 32]"),
        ("batch_size =", "batch_size = 16"),
        ("replay_capacity =", "replay_capacity = 2000"),
        ("warmup_steps =", "warmup_steps = 60"),
    ])
}

/// `lac --config CONFIG train --local` for `steps` into `out`, evaluating one episode every
/// 100 steps, then `extra`.
fn train_local_args<'a>(
    config: &'a str,
    steps: &'a str,
    out: &'a str,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut args = vec![
        "--config",
        config,
        "train",
        "--local",
        "--steps",
        steps,
        "--eval-every",
        "100",
        "--eval-episodes",
        "1",
        "--out",
        out,
    ];
    args.extend_from_slice(extra);
    args
}

/// `--resume` if `resume`, as `train_local_args`' extra arguments.
fn resume_flag(resume: bool) -> &'static [&'static str] {
    if resume { &["--resume"] } else { &[] }
}

#[test]
fn train_local_learns_checkpoints_and_resumes() {
    let scratch = Scratch::new("train");
    let config = small_learner_config(&scratch);
    let out = scratch.0.join("run");
    let config = config.to_str().expect("utf-8 path");
    let out_s = out.to_str().expect("utf-8 path");
    let run = |config: &str, steps: &str, resume: bool| {
        lac(&train_local_args(config, steps, out_s, resume_flag(resume)))
    };
    let train = |config: &str, steps: &str, resume: bool| {
        let output = run(config, steps, resume);
        assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
        serde_json::from_str::<serde_json::Value>(&stdout(&output)).expect("one JSON summary")
    };
    let record = || -> serde_json::Value {
        let text = std::fs::read_to_string(out.join("run.json")).expect("run.json");
        serde_json::from_str(&text).expect("run.json is JSON")
    };
    let first = train(config, "150", false);
    // The run records the config it trains under, verbatim, and who trained it.
    assert_eq!(
        std::fs::read(out.join("config.toml")).expect("config.toml"),
        std::fs::read(config).expect("config")
    );
    let sessions = record()["sessions"].clone();
    assert_eq!(sessions.as_array().map(Vec::len), Some(1), "{sessions}");
    assert_eq!(
        sessions[0]["git_commit"],
        env!("LAC_GIT_COMMIT"),
        "{sessions}"
    );
    assert_eq!(sessions[0]["seed"], 1, "{sessions}");
    assert_eq!(sessions[0]["config"], config, "{sessions}");
    assert!(
        sessions[0]["argv"]
            .as_array()
            .is_some_and(|a| a.iter().any(|x| x == "--local")),
        "{sessions}"
    );
    let steps = first["env_steps"].as_u64().expect("env_steps");
    assert!(steps >= 150, "{first}");
    assert!(first["updates"].as_u64().expect("updates") > 0, "{first}");
    assert!(out.join("learner.safetensors").exists() && out.join("replay.safetensors").exists());
    let curve = std::fs::read_to_string(out.join("curve.csv")).expect("curve.csv");
    assert!(curve.lines().count() >= 2, "{curve}");
    // Resuming continues from the checkpoint's counters, not from zero, under the same
    // settings (a comment more in the file is the same config).
    let commented = scratch.0.join("commented.toml");
    let text = std::fs::read_to_string(config).expect("config");
    std::fs::write(&commented, format!("# the same settings\n{text}")).expect("write");
    let second = train(commented.to_str().expect("utf-8 path"), "250", true);
    assert!(
        second["env_steps"].as_u64().expect("env_steps") >= 250,
        "{second}"
    );
    assert!(
        second["updates"].as_u64() > first["updates"].as_u64(),
        "{second} vs {first}"
    );
    // The curve's wall-clock goes on across the resume: the run's training time.
    let curve = std::fs::read_to_string(out.join("curve.csv")).expect("curve.csv");
    let walls: Vec<f64> = curve
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .nth(2)
                .expect("wall_s")
                .parse()
                .expect("seconds")
        })
        .collect();
    assert!(walls.windows(2).all(|w| w[0] <= w[1]), "{curve}");
    assert!(
        second["wall_s"].as_f64() >= walls.first().copied(),
        "{second} vs {curve}"
    );
    let episodes = std::fs::read_to_string(out.join("episodes.csv")).expect("episodes.csv");
    assert_eq!(
        episodes
            .lines()
            .filter(|l| l.starts_with("episode,"))
            .count(),
        1
    );
    let sessions = record()["sessions"].clone();
    assert_eq!(sessions.as_array().map(Vec::len), Some(2), "{sessions}");
    assert_eq!(
        std::fs::read(out.join("config.toml")).expect("config.toml"),
        std::fs::read(config).expect("config"),
        "the run keeps the config it started with"
    );
    // Other settings are refused, naming the section, and the run is left as it was.
    let other = scratch.0.join("other.toml");
    std::fs::write(&other, text.replace("batch_size = 16", "batch_size = 32")).expect("write");
    let checkpoint_before = std::fs::read(out.join("learner.safetensors")).expect("checkpoint");
    let refused = run(other.to_str().expect("utf-8 path"), "350", true);
    assert_eq!(refused.status.code(), Some(1), "{}", stderr(&refused));
    let message = stderr(&refused);
    assert!(
        message.contains("is not the config the run") && message.contains("[sac] differ"),
        "{message}"
    );
    assert_eq!(record()["sessions"], sessions);
    assert_eq!(
        std::fs::read(out.join("learner.safetensors")).expect("checkpoint"),
        checkpoint_before
    );
    // The checkpoint evaluates on its mean action.
    let checkpoint = out.join("learner.safetensors");
    let output = lac(&[
        "--config",
        config,
        "eval",
        "--checkpoint",
        checkpoint.to_str().expect("utf-8 path"),
        "--episodes",
        "2",
        "--json",
    ]);
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let report: serde_json::Value = serde_json::from_str(&stdout(&output)).expect("JSON");
    assert_eq!(report["trials"], 2, "{report}");
}

#[test]
fn a_run_under_a_config_that_extends_another_resumes_from_its_own_directory() {
    // The run directory is not beside the configs: the `extends` path, relative to the config,
    // means nothing from there, so the run keeps its config with the chain laid out.
    let scratch = Scratch::new("extends");
    let base = small_learner_config(&scratch);
    let configs = scratch.0.join("configs");
    std::fs::create_dir_all(&configs).expect("configs folder");
    std::fs::rename(&base, configs.join("base.toml")).expect("moved");
    let config = configs.join("derived.toml");
    std::fs::write(
        &config,
        "extends = \"base.toml\"\n\n[task]\nepisode_steps = 40\n",
    )
    .expect("written");
    let out = scratch.0.join("runs/derived");
    let (config, out_s) = (
        config.to_str().expect("utf-8 path"),
        out.to_str().expect("utf-8 path"),
    );
    let train = |steps: &str, resume: bool| {
        let output = lac(&train_local_args(config, steps, out_s, resume_flag(resume)));
        assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
        serde_json::from_str::<serde_json::Value>(&stdout(&output)).expect("one JSON summary")
    };
    let first = train("100", false);
    let stored = std::fs::read_to_string(out.join("config.toml")).expect("config.toml");
    assert!(!stored.contains("extends"), "{stored}");
    assert!(stored.contains("episode_steps = 40"), "{stored}");
    let second = train("160", true);
    assert!(
        second["env_steps"].as_u64() > first["env_steps"].as_u64(),
        "{second} after {first}"
    );
}

#[test]
fn train_local_select_keeps_the_policy_that_validates_best() {
    let scratch = Scratch::new("select");
    let config = small_learner_config(&scratch);
    let out = scratch.0.join("run");
    let config = config.to_str().expect("utf-8 path");
    let out_s = out.to_str().expect("utf-8 path");
    let train_into =
        |out: &str, steps: &str, extra: &[&str]| lac(&train_local_args(config, steps, out, extra));
    let train = |steps: &str, extra: &[&str]| train_into(out_s, steps, extra);
    let output = train("300", &["--select", "--select-from", "1.5"]);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("--select-from must be within 0 to 1"),
        "{}",
        stderr(&output)
    );
    let output = train(
        "300",
        &["--select", "--select-from", "0", "--select-episodes", "1"],
    );
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let summary: serde_json::Value = serde_json::from_str(&stdout(&output)).expect("JSON");
    let csv = std::fs::read_to_string(out.join("selection.csv")).expect("selection.csv");
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some(
            "env_steps,worst_success,mean_success,mean_return,nominal_success,hole-error_success,\
             material:kl_bl_success,material:kl_bs_success,material:ks_bl_success,\
             material:ks_bs_success,selected"
        ),
        "every test scenario is validated"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|c| c.parse().expect("a number")).collect())
        .collect();
    let curve = std::fs::read_to_string(out.join("curve.csv")).expect("curve.csv");
    assert_eq!(rows.len(), curve.lines().count() - 1, "one per evaluation");
    // The selected row is the best score, (worst, mean, return) in that order, the later on a
    // tie; the summary names it.
    let key = |r: &Vec<f64>| (r[1], r[2], r[3]);
    let best = rows
        .iter()
        .max_by(|a, b| key(a).partial_cmp(&key(b)).expect("finite"))
        .expect("rows");
    let selected = rows
        .iter()
        .rev()
        .find(|r| r[10] == 1.0)
        .expect("a selected row");
    assert_eq!(selected[0], best[0], "{csv}");
    assert_eq!(
        summary["selected_env_steps"].as_f64(),
        Some(selected[0]),
        "{summary}"
    );
    for r in &rows {
        let worst = r[4..10].iter().copied().fold(f64::INFINITY, f64::min);
        assert_eq!(r[1], worst, "{csv}");
    }
    let output = lac(&[
        "--config",
        config,
        "eval",
        "--checkpoint",
        out.join("selected.safetensors").to_str().expect("utf-8"),
        "--episodes",
        "1",
        "--json",
    ]);
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    // Resuming appends to the scores, the best so far still counting; a file a run left
    // without its header (stopped before its first validation) starts over with one.
    let output = train(
        "450",
        &[
            "--resume",
            "--select",
            "--select-from",
            "0",
            "--select-episodes",
            "1",
        ],
    );
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let resumed = std::fs::read_to_string(out.join("selection.csv")).expect("selection.csv");
    assert!(resumed.starts_with(&csv), "{resumed}");
    assert!(resumed.lines().count() > csv.lines().count(), "{resumed}");
    assert_eq!(resumed.matches("env_steps,").count(), 1, "{resumed}");
    let mut running = key(best);
    for line in resumed.lines().skip(csv.lines().count()) {
        let r: Vec<f64> = line
            .split(',')
            .map(|c| c.parse().expect("a number"))
            .collect();
        assert_eq!(
            r[10] == 1.0,
            key(&r) >= running,
            "against the best before: {resumed}"
        );
        if r[10] == 1.0 {
            running = key(&r);
        }
    }
    std::fs::write(out.join("selection.csv"), "").expect("truncate");
    let output = train(
        "550",
        &[
            "--resume",
            "--select",
            "--select-from",
            "0",
            "--select-episodes",
            "1",
        ],
    );
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let restarted = std::fs::read_to_string(out.join("selection.csv")).expect("selection.csv");
    assert!(
        restarted.starts_with("env_steps,worst_success,"),
        "{restarted}"
    );
    assert!(restarted.lines().count() >= 2, "{restarted}");
    // Another config's scenarios validate when given (the one the policy will be tested with),
    // and one whose spaces differ from training's is refused.
    let stiff = scratch.0.join("stiff.toml");
    std::fs::write(
        &stiff,
        "extends = \"lac.toml\"\n\n[[sim.materials]]\nname = \"stiff\"\n\
         mount_stiffness = 200000.0\nmount_damping = 100.0\n",
    )
    .expect("write stiff.toml");
    let other = scratch.0.join("other");
    let output = train_into(
        other.to_str().expect("utf-8"),
        "200",
        &[
            "--select",
            "--select-from",
            "0",
            "--select-episodes",
            "1",
            "--select-config",
            stiff.to_str().expect("utf-8"),
        ],
    );
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let csv = std::fs::read_to_string(other.join("selection.csv")).expect("selection.csv");
    assert!(
        csv.starts_with(
            "env_steps,worst_success,mean_success,mean_return,nominal_success,\
             hole-error_success,material:stiff_success,selected\n"
        ),
        "{csv}"
    );
    let fixed = scratch.0.join("fixed.toml");
    std::fs::write(
        &fixed,
        "extends = \"lac.toml\"\n\n[controller]\nouter_impedance = \"fixed\"\n",
    )
    .expect("write fixed.toml");
    let output = train(
        "550",
        &[
            "--resume",
            "--select",
            "--select-config",
            fixed.to_str().expect("utf-8"),
        ],
    );
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("are not the training config's"),
        "{}",
        stderr(&output)
    );
    // Validation needs the local trainer.
    let output = lac(&["--config", config, "train", "--select", "--steps", "10"]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    assert!(stderr(&output).contains("--local"), "{}", stderr(&output));
}

#[test]
fn eval_needs_a_policy_or_a_checkpoint_and_names_a_bad_one() {
    let output = lac(&["eval", "--episodes", "1"]);
    assert_eq!(output.status.code(), Some(1));
    assert!(stderr(&output).contains("--policy scripted or --checkpoint FILE"));
    let output = lac(&[
        "eval",
        "--checkpoint",
        "configs/lac.toml",
        "--episodes",
        "1",
    ]);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("cannot load the policy in configs/lac.toml"),
        "{}",
        stderr(&output)
    );
    // A missing file: the operating system's words once, though the checkpoint error quotes
    // them and also gives them as its cause.
    let output = lac(&[
        "eval",
        "--checkpoint",
        "results/missing.safetensors",
        "--episodes",
        "1",
    ]);
    assert_eq!(output.status.code(), Some(1));
    let err = stderr(&output);
    assert!(err.contains("results/missing.safetensors"), "{err}");
    assert_eq!(err.matches("(os error 2)").count(), 1, "{err}");
}

#[test]
fn bench_learner_prints_the_update_rate() {
    let output = lac(&[
        "bench",
        "learner",
        "--json",
        "--seconds",
        "0.5",
        "--force-steps",
        "10",
    ]);
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let report: serde_json::Value =
        serde_json::from_str(&stdout(&output)).expect("one JSON object");
    assert!(report["updates_per_s"].as_f64().expect("updates_per_s") > 0.0);
    assert_eq!(report["force_steps"], 10, "{report}");
    // Either PyTorch's figure and the ratio, or the reason there is none.
    assert!(
        report["ratio"].is_number() || report["torch_skipped"].is_string(),
        "{report}"
    );
}

#[test]
fn bench_learner_names_a_force_history_length_out_of_range() {
    let output = lac(&["bench", "learner", "--json", "--force-steps", "0"]);
    assert_ne!(output.status.code(), Some(0));
    let err = stderr(&output);
    assert!(
        err.contains("--force-steps") && err.contains("1..=1000"),
        "{err}"
    );
}

#[test]
fn bench_transport_prints_its_figures() {
    let output = lac(&["bench", "transport", "--json", "--seconds", "0.5"]);
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let out = stdout(&output);
    assert_eq!(out.lines().count(), 1, "one line of JSON: {out}");
    let report: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
    let number = |key: &str| {
        let value = report[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} is a number: {report}"));
        assert!(value.is_finite() && value > 0.0, "{key} = {value}");
        value
    };
    for key in [
        "transitions_per_s",
        "codec_transitions_per_s",
        "transport_over_codec",
        "target_transitions_per_s",
        "weights_latency_ms_p50",
        "weights_latency_ms_p99",
        "env_steps_per_s_1_actor",
        "env_steps_per_s_2_actors",
        "actors_scaling",
        "cores",
    ] {
        number(key);
    }
    assert_eq!(number("target_transitions_per_s"), 50_000.0);
    assert!(number("weights_latency_ms_p50") <= number("weights_latency_ms_p99"));
    assert!(number("weights_bytes") > 100_000.0, "{report}");
    assert!(number("weights_rounds") >= 100.0, "{report}");
    let ratio = number("env_steps_per_s_2_actors") / number("env_steps_per_s_1_actor");
    assert!((number("actors_scaling") - ratio).abs() < 1e-9, "{report}");
    assert!(report["transitions_target_met"].is_boolean(), "{report}");
}

/// A port N with N to N+5 free on 127.0.0.1, as far as binding each of them now tells.
fn free_port_range() -> u16 {
    for _ in 0..100 {
        let base = lac_transport::free_loopback_port();
        let free = base < u16::MAX - 6
            && (0..6).all(|i| TcpListener::bind((Ipv4Addr::LOCALHOST, base + i)).is_ok());
        if free {
            return base;
        }
    }
    panic!("no six consecutive free ports on 127.0.0.1");
}

/// A running `lac` process, killed if still running when dropped, and its stdout's lines.
struct Running {
    child: Child,
    lines: mpsc::Receiver<String>,
}

/// The test's effective user id, from `/proc/self/status`.
fn effective_uid() -> u32 {
    let status = std::fs::read_to_string("/proc/self/status").expect("own status");
    let uid = status
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .expect("a Uid line");
    uid.split_whitespace()
        .nth(1)
        .and_then(|e| e.parse().ok())
        .expect("the effective uid")
}

/// One thread of a running process, from `/proc/PID/task/TID/stat`.
#[derive(Debug)]
struct ThreadSched {
    name: String,
    /// The scheduling policy: 0 `SCHED_OTHER`, 1 `SCHED_FIFO`.
    policy: u32,
    rt_priority: u32,
}

impl Running {
    /// Every thread of the process with its scheduling policy and real-time priority.
    fn threads(&self) -> Vec<ThreadSched> {
        let dir = format!("/proc/{}/task", self.child.id());
        std::fs::read_dir(&dir)
            .expect("the process's threads")
            .filter_map(|entry| std::fs::read_to_string(entry.ok()?.path().join("stat")).ok())
            .map(|stat| {
                // `pid (comm) state ...`: the comm may hold spaces, the fields after it do not;
                // rt_priority and policy are fields 40 and 41.
                let open = stat.find('(').expect("comm");
                let close = stat.rfind(')').expect("comm");
                let fields: Vec<&str> = stat[close + 2..].split(' ').collect();
                ThreadSched {
                    name: stat[open + 1..close].to_owned(),
                    rt_priority: fields[37].parse().expect("rt_priority"),
                    policy: fields[38].parse().expect("policy"),
                }
            })
            .collect()
    }

    fn start(args: &[&str]) -> Running {
        let mut child = Command::new(env!("CARGO_BIN_EXE_lac"))
            .args(args)
            .current_dir(workspace_root())
            .env_remove("RUST_LOG")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("lac starts");
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Running { child, lines }
    }

    /// The next line on stdout, waiting up to a minute (a cold start on a loaded machine).
    fn line(&self) -> String {
        self.lines
            .recv_timeout(Duration::from_secs(60))
            .expect("a line on stdout within a minute")
    }

    /// Writes `line` and a newline to the process's stdin.
    fn type_line(&mut self, line: &str) {
        use std::io::Write as _;
        let stdin = self.child.stdin.as_mut().expect("piped stdin");
        writeln!(stdin, "{line}").expect("stdin takes the line");
        stdin.flush().expect("stdin flushes");
    }

    /// Waits up to a minute for the process to exit by itself; its exit code.
    fn wait(mut self) -> Option<i32> {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            if let Some(status) = self.child.try_wait().expect("waitable") {
                return status.code();
            }
            assert!(
                Instant::now() < deadline,
                "lac did not exit within a minute"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Sends SIGTERM and waits up to 10 s for the exit code.
    fn terminate(mut self) -> Option<i32> {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).expect("SIGTERM");
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(status) = self.child.try_wait().expect("waitable") {
                return status.code();
            }
            assert!(
                Instant::now() < deadline,
                "lac did not exit within 10 s of SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The shipped config's nominal environment, whose scene `lac ur-sim` builds.
fn nominal_env() -> actor::env::EnvParams {
    let cfg = lac_wire::config::load(&workspace_root().join("configs/lac.toml")).expect("config");
    actor::env::EnvParams::from_config(&cfg, actor::env::Scenario::NOMINAL)
}

/// Both arms' joints holding the peg at the nominal episode's start, on the layout's elbow-up
/// branch: where `lac ur-sim` starts them.
fn start_joints() -> [[f64; 6]; 2] {
    let env = nominal_env();
    let q = env
        .scene
        .layout
        .joints_for(&env.start_pose())
        .expect("reachable");
    q.map(|q| std::array::from_fn(|j| q[j]))
}

/// The next state package of `client`.
fn state(client: &mut RtdeClient) -> RobotState {
    let package = client.receive().expect("a state package");
    RobotState::from_values(client.output_recipe().unwrap(), &package.values).unwrap()
}

/// Starts `lac ur-sim --port-base N` plus `extra`, checks the two lines naming each arm's three
/// addresses, and returns the process with an RTDE client streaming each arm's state.
fn ur_sim_on_free_ports(extra: &[&str]) -> (Running, u16, [RtdeClient; 2]) {
    let base = free_port_range();
    let base_s = base.to_string();
    let mut args = vec!["ur-sim", "--port-base", &base_s];
    args.extend_from_slice(extra);
    let sim = Running::start(&args);
    for arm in 0..2u16 {
        let at = |i: u16| SocketAddr::from((Ipv4Addr::LOCALHOST, base + 3 * arm + i));
        assert_eq!(
            sim.line(),
            format!(
                "arm {arm}: RTDE {}, script {}, dashboard {}",
                at(0),
                at(1),
                at(2)
            )
        );
    }
    let clients = [0u16, 3].map(|offset| {
        let addr = SocketAddr::from((Ipv4Addr::LOCALHOST, base + offset));
        let mut client = RtdeClient::connect(addr, ClientConfig::default()).expect("RTDE connects");
        assert!(client.controller_version().unwrap().is_e_series());
        client.setup_outputs(&STATE_OUTPUTS, 500.0).unwrap();
        client.start().unwrap();
        client
    });
    (sim, base, clients)
}

#[test]
fn ur_sim_serves_two_coupled_controllers_until_sigterm() {
    let (sim, base, mut clients) = ur_sim_on_free_ports(&[]);
    let expected = start_joints();
    let scene = nominal_env().scene;
    let half_weight = 0.5 * scene.peg.mass * scene.gravity.abs();
    for (arm, client) in clients.iter_mut().enumerate() {
        let s = state(client);
        // Powered off, as a real controller starts.
        assert_eq!(s.robot_mode, 3, "arm {arm}");
        // The scene's joints are f32 and sag under the peg by well under a milliradian.
        let off = (0..6)
            .map(|j| (s.actual_q[j] - expected[arm][j]).abs())
            .fold(0.0, f64::max);
        assert!(
            off < 1e-3,
            "arm {arm}: {:?} vs {:?}",
            s.actual_q,
            expected[arm]
        );
        // The physics is on: over 0.1 s, the tool carries its half of the peg (down along the
        // base's z; the noise is 0.3 N).
        let fz = (0..50)
            .map(|_| state(client).actual_tcp_force[2])
            .sum::<f64>()
            / 50.0;
        assert!((fz + half_weight).abs() < 0.3, "arm {arm}: fz {fz}");
    }
    // The controllers' threads, and the connection threads their servers started, run
    // real-time below the bridge's loop where the system grants it (root here); the rest of
    // the process does not.
    if effective_uid() == 0 {
        let threads = sim.threads();
        let controllers: Vec<_> = threads
            .iter()
            .filter(|t| t.name.starts_with("ur-sim"))
            .collect();
        assert!(
            controllers.iter().any(|t| t.name == "ur-sim control")
                && controllers.iter().any(|t| t.name == "ur-sim rtde"),
            "{threads:?}"
        );
        for t in &controllers {
            assert_eq!((t.policy, t.rt_priority), (1, 70), "{t:?}");
        }
        let main = threads
            .iter()
            .find(|t| t.name == "lac")
            .expect("main thread");
        assert_eq!((main.policy, main.rt_priority), (0, 0), "{main:?}");
    }
    // Each dashboard answers as a UR's does.
    for offset in [2u16, 5] {
        let stream = TcpStream::connect((Ipv4Addr::LOCALHOST, base + offset)).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let mut greeting = String::new();
        BufReader::new(stream).read_line(&mut greeting).unwrap();
        assert_eq!(
            greeting.trim_end(),
            robot_bridge::emulator::dashboard::GREETING
        );
    }
    assert_eq!(sim.terminate(), Some(0));
}

#[test]
fn ur_sim_kinematic_starts_at_the_same_joints_with_no_force() {
    let (sim, _, mut clients) = ur_sim_on_free_ports(&["--kinematic", "--force-noise", "0"]);
    let expected = start_joints();
    for (arm, client) in clients.iter_mut().enumerate() {
        let s = state(client);
        assert_eq!(s.actual_q, expected[arm], "arm {arm}");
        assert_eq!(&s.actual_tcp_force[..3], &[0.0; 3], "arm {arm}");
    }
    assert_eq!(sim.terminate(), Some(0));
}

#[test]
fn ur_sim_refuses_a_non_loopback_address_and_names_it() {
    let output = lac(&["ur-sim", "--ips", "192.168.1.10,127.0.0.3"]);
    assert_eq!(output.status.code(), Some(1));
    let err = stderr(&output);
    assert!(
        err.contains("192.168.1.10:30004 is not a loopback address"),
        "{err}"
    );
    assert_eq!(stdout(&output), "", "nothing was started");
}

/// A learner checkpoint of the shipped config's networks, freshly initialised (its mean action
/// is a small residual on the planner), written to `path`.
fn fresh_checkpoint(path: &Path) {
    let cfg = lac_wire::config::load(&workspace_root().join("configs/lac.toml")).expect("config");
    let env = nominal_env();
    let spaces = controller::task::Env::spaces(&actor::env::PegInHoleEnv::new(env));
    let params = learner::LearnerParams {
        replay_capacity: 1,
        ..learner::LearnerParams::from_config(&cfg.sac)
    };
    learner::Learner::new(&params, spaces, 5)
        .expect("learner")
        .save(path, &Default::default())
        .expect("checkpoint written");
}

#[test]
fn bridge_runs_an_episode_on_ur_sim_and_prints_its_report() {
    let (sim, base, _clients) = ur_sim_on_free_ports(&[]);
    let scratch = Scratch::new("bridge");
    let checkpoint = scratch.0.join("learner.safetensors");
    fresh_checkpoint(&checkpoint);
    let base_s = base.to_string();
    let recordings = scratch.0.join("recordings");
    let bridge = Running::start(&[
        "bridge",
        "--port-base",
        &base_s,
        "--arm",
        "--power-up",
        "--checkpoint",
        checkpoint.to_str().expect("utf-8 path"),
        "--record",
        recordings.to_str().expect("utf-8 path"),
        // The freshness stop is the fault test's and the safety tests' to assert. Here the
        // host's preemption must not end the episode: a 55 ms stall tripped the default 50 ms
        // limit in CI.
        "--max-state-age-ms",
        "1000",
    ]);
    let report: serde_json::Value =
        serde_json::from_str(&bridge.line()).expect("one JSON line per episode");
    // The episode ran to an outcome. Success itself is the library's end-to-end test's to
    // assert: here the emulated arms share two cores with other work, and the F_env estimate
    // from two wrist wrenches read out of phase can glitch past F_max (53 N at step 4 was seen
    // with trainings in the background).
    assert_eq!(report["episode"], 1, "{report}");
    assert_ne!(report["outcome"], "Running", "{report}");
    let steps = report["steps"].as_u64().expect("steps");
    assert!((1..=200).contains(&steps), "{report}");
    if report["success"] == true {
        assert!(
            report["depth_m"].as_f64().expect("depth") >= 0.03,
            "{report}"
        );
    }
    // Timing is `lac bench bridge`'s to measure: here the emulator shares two cores with the
    // other tests, so only the count is checked.
    let cycles = report["cycles"].as_u64().expect("cycles");
    assert!(
        report["missed_cycles"].as_u64().expect("missed") < cycles,
        "{report}"
    );
    let skipped = report["skipped_packages"]
        .as_array()
        .expect("skipped packages");
    assert!(
        skipped.len() == 2 && skipped.iter().all(|s| s.as_u64().is_some()),
        "{report}"
    );
    let clean = report["trip"].is_null();
    assert_eq!(bridge.wait(), Some(if clean { 0 } else { 1 }), "{report}");
    assert_eq!(sim.terminate(), Some(0));
    // The episode is in MCAP, every message valid against its schema, a sample per cycle and
    // a step per policy step.
    let rec =
        lac_record::read_file(&recordings.join("bridge-001.mcap")).expect("a valid recording");
    assert_eq!(rec.meta.scenario, "bridge");
    assert_eq!(rec.summary.low_level_samples as u64, cycles, "{report}");
    assert_eq!(rec.summary.steps as u64, steps, "{report}");
    assert_eq!(
        format!("{:?}", rec.summary.outcome),
        report["outcome"].as_str().expect("outcome")
    );
    assert_eq!(rec.steps.len() as u64, steps);
}

#[test]
fn bridge_needs_to_be_told_to_arm_or_dry_run_and_what_to_run() {
    let output = lac(&["bridge", "--port-base", "40000"]);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("--arm commands the arms, --dry-run computes without commanding"),
        "{}",
        stderr(&output)
    );
    let output = lac(&["bridge", "--port-base", "40000", "--dry-run"]);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("--checkpoint FILE, or --public-key FILE"),
        "{}",
        stderr(&output)
    );
    let output = lac(&["bridge", "--arms", "127.0.0.2", "--arm"]);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("--arms takes two addresses"),
        "{}",
        stderr(&output)
    );
}

/// A policy of the shipped config's networks, freshly initialised from `seed`.
fn fresh_policy(seed: u64) -> learner::Policy {
    let cfg = lac_wire::config::load(&workspace_root().join("configs/lac.toml")).expect("config");
    let spaces = controller::task::Env::spaces(&actor::env::PegInHoleEnv::new(nominal_env()));
    let params = learner::LearnerParams {
        replay_capacity: 1,
        ..learner::LearnerParams::from_config(&cfg.sac)
    };
    learner::Policy::from_learner(&learner::Learner::new(&params, spaces, seed).expect("learner"))
}

/// The next bridge telemetry message on `inbox`, within 30 s.
fn bridge_telemetry(inbox: &lac_transport::Inbox) -> lac_wire::msg::BridgeTelemetry {
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline {
        if let Some(m) = inbox.recv_timeout(Duration::from_millis(100)) {
            match lac_wire::msg::decode_telemetry(&m.payload).expect("valid telemetry") {
                lac_wire::msg::Telemetry::Bridge(b) => return b,
                other => panic!("not bridge telemetry: {other:?}"),
            }
        }
    }
    panic!("no bridge telemetry within 30 s");
}

#[test]
fn bridge_fetches_signed_weights_swaps_a_newer_policy_live_and_reports_on_zenoh() {
    use lac_transport::zenoh::Wait as _;
    let (sim, base, _clients) = ur_sim_on_free_ports(&[]);
    let scratch = Scratch::new("bridge-zenoh");
    let key = lac_wire::signing::SigningKey::from_bytes(&[3; 32]);
    let (_, public) =
        lac_wire::signing::write_key_pair(&scratch.0, "learner", &key).expect("key pair");
    // The learner's side, as `lac learner` has it: a router on loopback, the latest weights
    // served to a late joiner, newer ones published.
    let endpoint = format!("tcp/127.0.0.1:{}", lac_transport::free_loopback_port());
    let router = lac_transport::open(&lac_transport::TransportConfig::router(&endpoint))
        .expect("router on loopback");
    let run = "lac";
    let latest = lac_transport::Latest::new(&router, &lac_wire::keys::weights(run)).unwrap();
    let message = |policy: &learner::Policy, version: u64, key| {
        learner::service::weights_message(policy, version, version, key).expect("weights")
    };
    latest.set(message(&fresh_policy(1), 1, Some(&key)));
    let weights =
        lac_transport::reliable_publisher(&router, &lac_wire::keys::weights(run)).unwrap();
    let telemetry =
        lac_transport::Inbox::new(&router, &lac_wire::keys::telemetry_bridge(run), 1024).unwrap();
    let base_s = base.to_string();
    // A dry run: the whole control loop and the swap run, the arms stay put, and the episode
    // lasts its full 200 steps (10 s), whatever the machine's load.
    let bridge = Running::start(&[
        "bridge",
        "--port-base",
        &base_s,
        "--dry-run",
        "--public-key",
        public.to_str().expect("utf-8 path"),
        "--connect",
        &endpoint,
        // Not the freshness limiter's test: a 55 ms host stall tripped the default 50 ms limit
        // in CI and ended this episode before its time limit.
        "--max-state-age-ms",
        "1000",
    ]);
    // Running on the fetched version 1.
    let first = bridge_telemetry(&telemetry);
    assert_eq!(first.policy_version, 1, "{first:?}");
    assert_eq!(first.mode, lac_wire::msg::BridgeMode::Armed, "{first:?}");
    assert!(first.dry_run, "{first:?}");
    // An unsigned version 3 is refused while the arms run on; then a signed version 2 is
    // swapped in.
    weights
        .put(message(&fresh_policy(3), 3, None))
        .wait()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while bridge_telemetry(&telemetry).rejected_weights == 0 {
        assert!(
            Instant::now() < deadline,
            "the unsigned weights were never refused"
        );
    }
    weights
        .put(message(&fresh_policy(2), 2, Some(&key)))
        .wait()
        .unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&bridge.line()).expect("one JSON line per episode");
    assert_eq!(report["outcome"], "TimeLimit", "{report}");
    assert_eq!(report["policy_version"], 2, "{report}");
    assert_eq!(report["swaps"], 1, "{report}");
    assert_eq!(bridge.wait(), Some(0));
    let mut last = bridge_telemetry(&telemetry);
    while let Some(m) = telemetry.try_recv() {
        if let Ok(lac_wire::msg::Telemetry::Bridge(b)) = lac_wire::msg::decode_telemetry(&m.payload)
        {
            last = b;
        }
    }
    assert_eq!(last.policy_version, 2, "{last:?}");
    assert_eq!((last.swaps, last.rejected_weights), (1, 1), "{last:?}");
    assert_eq!(
        last.outcome,
        Some(lac_wire::msg::Outcome::TimeLimit),
        "{last:?}"
    );
    assert_eq!(sim.terminate(), Some(0));
}

#[test]
fn bench_bridge_prints_the_period_jitter_with_and_without_swaps() {
    let output = lac(&["bench", "bridge", "--json", "--episodes", "1"]);
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    let report: serde_json::Value =
        serde_json::from_str(&stdout(&output)).expect("one JSON object");
    let number = |k: &str| {
        report[k]
            .as_f64()
            .unwrap_or_else(|| panic!("{k} in {report}"))
    };
    assert!(number("period_jitter_us_p99") >= 0.0, "{report}");
    assert!(number("period_jitter_us_p99_swap") >= 0.0, "{report}");
    let extra = number("period_jitter_us_p99_swap") - number("period_jitter_us_p99");
    assert!(
        (number("extra_jitter_us_p99") - extra).abs() < 1e-6,
        "{report}"
    );
    assert_eq!(report["period_us"], 2000.0, "{report}");
    // Policies were swapped in during the episode, and the three bad messages refused.
    assert!(number("swaps") >= 1.0, "{report}");
    for kind in ["policy", "architecture", "signature"] {
        assert_eq!(report["rejected"][kind], 1, "{report}");
    }
    assert!(
        report["successes_swap"].as_u64().is_some_and(|s| s <= 1),
        "{report}"
    );
}

/// Polls arm `offset`'s dashboard (port `base + offset`) with `command` until the reply is
/// `want`, within 30 s.
fn dashboard_until(base: u16, offset: u16, command: &str, want: &str) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let reply = TcpStream::connect((Ipv4Addr::LOCALHOST, base + offset))
            .ok()
            .and_then(|s| {
                s.set_read_timeout(Some(Duration::from_secs(2))).ok()?;
                let mut writer = s.try_clone().ok()?;
                let mut reader = BufReader::new(s);
                let mut line = String::new();
                reader.read_line(&mut line).ok()?;
                std::io::Write::write_all(&mut writer, format!("{command}\n").as_bytes()).ok()?;
                line.clear();
                reader.read_line(&mut line).ok()?;
                Some(line.trim_end().to_owned())
            });
        if reply.as_deref() == Some(want) {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "`{command}` never answered {want:?} (last {reply:?})"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn bridge_stops_when_the_controllers_go_and_waits_disarmed_after_they_return() {
    let scratch = Scratch::new("bridge-fault");
    let checkpoint = scratch.0.join("learner.safetensors");
    fresh_checkpoint(&checkpoint);
    let (sim, base, clients) = ur_sim_on_free_ports(&[]);
    drop(clients);
    let base_s = base.to_string();
    let mut bridge = Running::start(&[
        "bridge",
        "--port-base",
        &base_s,
        "--arm",
        "--power-up",
        "--episodes",
        "2",
        "--checkpoint",
        checkpoint.to_str().expect("utf-8 path"),
    ]);
    // Mid-episode (the servo program playing), both controllers go.
    dashboard_until(base, 2, "running", "Program running: true");
    assert_eq!(sim.terminate(), Some(0));
    // The bridge stops and says why: a closed connection, or, if the silence came first, the
    // freshness limiter's stop.
    let first: serde_json::Value = serde_json::from_str(&bridge.line()).expect("JSON");
    assert_eq!(first["episode"], 1, "{first}");
    let closed = first["error"].as_str().is_some_and(|e| e.contains("arm"));
    let stale = first["trip"]
        .as_str()
        .is_some_and(|t| t.contains("state freshness"));
    assert!(closed || stale, "{first}");
    // They come back on the same ports: the bridge reconnects and powers them up, but runs
    // nothing until told to arm.
    let sim = Running::start(&["ur-sim", "--port-base", &base_s]);
    dashboard_until(base, 2, "robotmode", "Robotmode: RUNNING");
    dashboard_until(base, 5, "robotmode", "Robotmode: RUNNING");
    for offset in [2, 5] {
        dashboard_until(base, offset, "running", "Program running: false");
    }
    bridge.type_line("arm");
    let second: serde_json::Value = serde_json::from_str(&bridge.line()).expect("JSON");
    // The second episode ran to an outcome (whether it succeeds is the load's business here).
    assert_eq!(second["episode"], 2, "{second}");
    assert!(second["error"].is_null(), "{second}");
    assert!(second["cycles"].as_u64().is_some_and(|c| c > 0), "{second}");
    // One of the two episodes failed: the exit code says so.
    assert_eq!(bridge.wait(), Some(1));
    assert_eq!(sim.terminate(), Some(0));
}
