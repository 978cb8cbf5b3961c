//! `lac report`: the paper's experiments (section V) on the checkpoints `lac train` wrote, as
//! `report.md` (the paper's tables with its own numbers beside ours, and which of its claims
//! hold here), `report.json` (every figure of every table, per seed) and PNG/SVG figures.
//!
//! The five algorithms are the paper's, each the config of that name beside the config `lac`
//! was given (`configs/lac.toml`, `td3.toml`, `sac.toml`, `lac-fixed-imp.toml`,
//! `lac-no-lstm.toml`). A run of one is a directory `<runs>/<run.name>/seed-<N>/` as `lac train`
//! writes it: its `curve.csv` feeds the training curves, its `learner.safetensors` the
//! evaluations (nominal, hole error, the four materials, and, not in the paper, the four
//! materials with the hole error: `lac eval`'s scenarios and seeds; a
//! `policy.safetensors`, the actor alone, does as well; a `selected.safetensors`, the policy
//! `lac train --select` validated best, goes first, and the runs table says so; its `run.json`,
//! when it has one, gives the commits it was trained at). The report
//! keeps what it is made of
//! under `<out>/runs/` in that layout, curves and policies, so that it can be made again from
//! the results folder alone (`lac report --runs results/runs`). An
//! algorithm without runs is reported as not trained, never left out silently. Beside them, and
//! in none of the paper's training claims, LAC trained with hole errors (`lac-hole-error.toml`),
//! LAC's own checkpoints under the planner's spiral search (`lac-search.toml`), and the project's
//! recipe: LAC and its two ablations trained across the materials with the wrists' F_env, hole
//! errors and the spiral search (`lac-bridge-materials*.toml`), evaluated with the axial search
//! (`lac-bridge-axial*.toml`), and LAC alone under that recipe with half of its training mounts
//! at the materials' corners (`lac-bridge-corners.toml`, evaluated with
//! `lac-bridge-corners-axial.toml`); and that corners recipe trained with the axial search it is
//! tested with, LAC and its two ablations (`lac-bridge-corners-train-axial*.toml`); and that
//! recipe with a spiral twice as fast and contact force priced at ten times the paper's weight,
//! LAC and its two ablations (`lac-bridge-force*.toml`). The paper's test claims (nominal, V.B)
//! are checked on the paper's recipe, the project's, the corners recipe trained with the axial
//! search and the force-priced recipe, each LAC against its own ablations.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use actor::env::{EnvParams, LowLevelSample, PegInHoleEnv};
use anyhow::{Context, Result, bail};
use lac_record::HighLevel;
use lac_wire::config::Config;
use serde::Serialize;

use crate::cli::{EvalScenario, ReportArgs};
use crate::eval::{self, Agent, Episode, Plan, Sink, Summary};
use crate::plot::{self, Band, BandPoint, Chart, EvalRow, Series, XTicks};
use crate::run_record;
use crate::select::{self, SELECTED_FILE, SELECTION_CSV};
use crate::stats::{self, Side};

/// The paper's five algorithms (section V.A) in its order, and their configs.
const ALGORITHMS: [(&str, &str); 5] = [
    ("LAC", "lac.toml"),
    ("TD3", "td3.toml"),
    ("SAC", "sac.toml"),
    ("LAC w/ fixed Imp", "lac-fixed-imp.toml"),
    ("LAC w/o LSTM", "lac-no-lstm.toml"),
];

/// Beyond the paper: variants it does not train, reported beside its five but in none of its
/// training claims; the third field names the config whose runs (`run.name`) a variant
/// evaluates instead of its own (the search is a planner change: it runs LAC's checkpoints; the
/// axial search is one too, and runs the checkpoints trained across the materials).
const BEYOND: [(&str, &str, Option<&str>); 12] = [
    ("LAC trained with hole errors", "lac-hole-error.toml", None),
    (
        "LAC with the planner's search",
        "lac-search.toml",
        Some("lac.toml"),
    ),
    (
        RECIPE[0],
        "lac-bridge-axial.toml",
        Some("lac-bridge-materials.toml"),
    ),
    (
        RECIPE[1],
        "lac-bridge-axial-fixed-imp.toml",
        Some("lac-bridge-materials-fixed-imp.toml"),
    ),
    (
        RECIPE[2],
        "lac-bridge-axial-no-lstm.toml",
        Some("lac-bridge-materials-no-lstm.toml"),
    ),
    (
        CORNERS,
        "lac-bridge-corners-axial.toml",
        Some("lac-bridge-corners.toml"),
    ),
    (
        AXIAL_CORNERS[0],
        "lac-bridge-corners-train-axial.toml",
        None,
    ),
    (
        AXIAL_CORNERS[1],
        "lac-bridge-corners-train-axial-fixed-imp.toml",
        None,
    ),
    (
        AXIAL_CORNERS[2],
        "lac-bridge-corners-train-axial-no-lstm.toml",
        None,
    ),
    (FORCE[0], "lac-bridge-force.toml", None),
    (FORCE[1], "lac-bridge-force-fixed-imp.toml", None),
    (FORCE[2], "lac-bridge-force-no-lstm.toml", None),
];

/// LAC under the project's recipe with half of the training mounts at the materials' corners,
/// trained with the whole residual (`lac-bridge-corners.toml`), by its report name; its
/// ablations are not trained that way.
const CORNERS: &str = "LAC, corners recipe";

/// LAC, LAC w/ fixed Imp and LAC w/o LSTM under the corners recipe trained with the axial search
/// they are tested with (`lac-bridge-corners-train-axial*.toml`), by their report names.
const AXIAL_CORNERS: [&str; 3] = [
    "LAC, corners recipe trained with the axial search",
    "LAC w/ fixed Imp, corners recipe trained with the axial search",
    "LAC w/o LSTM, corners recipe trained with the axial search",
];

/// LAC, LAC w/ fixed Imp and LAC w/o LSTM under the corners recipe trained with the axial
/// search, with the spiral at 20 mm/s and contact force priced at ten times the paper's weight
/// (`lac-bridge-force*.toml`), by their report names.
const FORCE: [&str; 3] = [
    "LAC, force-priced recipe",
    "LAC w/ fixed Imp, force-priced recipe",
    "LAC w/o LSTM, force-priced recipe",
];

/// LAC, LAC w/ fixed Imp and LAC w/o LSTM under the project's recipe, by their report names.
const RECIPE: [&str; 3] = [
    "LAC, project recipe",
    "LAC w/ fixed Imp, project recipe",
    "LAC w/o LSTM, project recipe",
];

/// LAC and the two ablations the paper tests for generalisation (V.B), under one recipe.
#[derive(Debug, Clone, Copy)]
struct Family {
    /// LAC, LAC w/ fixed Imp, LAC w/o LSTM, by their names in the report.
    names: [&'static str; 3],
    /// Which recipe, `None` for the paper's own.
    recipe: Option<&'static str>,
}

/// The algorithms the paper tests for generalisation (V.B): LAC and its two ablations.
const GENERALISATION: [&str; 3] = ["LAC", "LAC w/ fixed Imp", "LAC w/o LSTM"];

/// The paper's tests are checked four times: on the paper's recipe; on the project's (trained
/// across the materials with the wrists' F_env, hole errors and the spiral search, evaluated
/// with the axial search); on the corners recipe trained with the axial search; and on that
/// recipe with force priced. In each all three are trained and evaluated the same way.
const FAMILIES: [Family; 4] = [
    Family {
        names: GENERALISATION,
        recipe: None,
    },
    Family {
        names: RECIPE,
        recipe: Some("project recipe"),
    },
    Family {
        names: AXIAL_CORNERS,
        recipe: Some("corners recipe trained with the axial search"),
    },
    Family {
        names: FORCE,
        recipe: Some("force-priced recipe"),
    },
];

/// The paper's hole-error successes of 20 (V.B, first scenario).
fn paper_hole_successes(algorithm: &str) -> Option<u32> {
    match algorithm {
        "LAC" => Some(18),
        "LAC w/ fixed Imp" => Some(13),
        "LAC w/o LSTM" => Some(14),
        _ => None,
    }
}

/// The paper's Tables II (max contact force, N) and III (assembly steps; `None`: did not
/// complete), by material name as `configs/lac.toml` names them.
fn paper_material(algorithm: &str, material: &str) -> Option<(f64, Option<f64>)> {
    let column = ["kl_bl", "kl_bs", "ks_bl", "ks_bs"]
        .iter()
        .position(|m| *m == material)?;
    let (force, steps): ([f64; 4], [Option<f64>; 4]) = match algorithm {
        "LAC" => (
            [12.776, 5.454, 13.668, 3.260],
            [Some(124.0), Some(128.0), Some(127.0), Some(123.0)],
        ),
        "LAC w/ fixed Imp" => (
            [27.366, 21.812, 13.962, 8.815],
            [None, None, Some(201.0), Some(127.0)],
        ),
        "LAC w/o LSTM" => (
            [14.447, 7.063, 14.620, 7.597],
            [Some(142.0), Some(138.0), Some(147.0), Some(130.0)],
        ),
        _ => return None,
    };
    Some((force[column], steps[column]))
}

/// One training run of an algorithm.
#[derive(Debug, Clone, Serialize)]
struct Run {
    seed: u64,
    dir: PathBuf,
    /// Its evaluation curve, when it has a `curve.csv`.
    #[serde(skip)]
    curve: Option<Vec<EvalRow>>,
    /// Its checkpoint, when it has one.
    checkpoint: Option<PathBuf>,
    /// The environment steps of the checkpoint when it is the one validation selected
    /// (`selected.safetensors`, `lac train --select`), not the last.
    selected_env_steps: Option<u64>,
    /// Environment steps and wall-clock seconds at the curve's last row.
    env_steps: Option<f64>,
    wall_s: Option<f64>,
    /// The commits its training ran on (`run.json`), `None` for a run from before that record.
    trained_at: Option<Vec<String>>,
}

/// One scenario's evaluations of an algorithm: pooled over its checkpoints, and per seed.
#[derive(Debug, Clone, Serialize)]
struct ScenarioResult {
    scenario: String,
    pooled: Summary,
    per_seed: Vec<(u64, Summary)>,
}

/// Everything the report says of one algorithm.
#[derive(Debug, Clone, Serialize)]
struct AlgorithmResult {
    name: &'static str,
    /// One of the paper's five (else beyond it).
    in_paper: bool,
    config: PathBuf,
    run_name: String,
    runs: Vec<Run>,
    scenarios: Vec<ScenarioResult>,
    /// The mean ± std of the evaluation return over its curves, by evaluation index.
    #[serde(skip)]
    return_band: Vec<BandPoint>,
    #[serde(skip)]
    success_band: Vec<BandPoint>,
}

impl AlgorithmResult {
    fn scenario(&self, name: &str) -> Option<&Summary> {
        self.scenarios
            .iter()
            .find(|s| s.scenario == name)
            .map(|s| &s.pooled)
    }

    fn evaluated(&self) -> bool {
        !self.scenarios.is_empty()
    }
}

/// The nominal episode traced for the depth and force figures.
struct Trace {
    algorithm: &'static str,
    checkpoint: PathBuf,
    seed: u64,
    episode: Episode,
    /// Per low-level sample: high-level step (fractional), depth (m), F_env (N).
    samples: Vec<(f64, f64, [f64; 3])>,
    /// The high-level step at which the peg first touched anything (|F_env| above 1 N).
    first_contact: Option<f64>,
}

/// A sink that keeps depth and contact force of every low-level sample.
struct TraceSink {
    high_level_hz: f64,
    samples: Vec<(f64, f64, [f64; 3])>,
}

impl Sink for TraceSink {
    fn low_level(&mut self, s: &LowLevelSample) -> Result<()> {
        let f = s.f_env.force;
        self.samples
            .push((s.t_s * self.high_level_hz, s.depth, [f.x, f.y, f.z]));
        Ok(())
    }

    fn high_level(&mut self, _: &HighLevel<'_>) -> Result<()> {
        Ok(())
    }
}

/// Runs `lac report`.
pub fn run(args: &ReportArgs, config: Option<&Path>) -> Result<ExitCode> {
    let started = Instant::now();
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let base = crate::config_file::locate(config)?;
    let config_dir = base.parent().unwrap_or(Path::new(".")).to_owned();
    let plan_of = |first_seed| Plan {
        episodes: args.episodes,
        first_seed,
        threads: args.threads.unwrap_or_else(eval::all_cores),
    };
    let mut results = Vec::new();
    let mut trace = None;
    let all = ALGORITHMS
        .into_iter()
        .map(|(name, file)| (name, file, None))
        .chain(BEYOND);
    for (name, file, runs_of) in all {
        let path = config_dir.join(file);
        let cfg = lac_wire::config::load(&path)
            .with_context(|| format!("the config of {name}, {}", path.display()))?;
        let run_name = match runs_of {
            Some(other) => {
                let path = config_dir.join(other);
                lac_wire::config::load(&path)
                    .with_context(|| format!("the config of {name}'s runs, {}", path.display()))?
                    .run
                    .name
            }
            None => cfg.run.name.clone(),
        };
        let runs = find_runs(&args.runs.join(&run_name))?;
        let curves: Vec<&Vec<EvalRow>> = runs.iter().filter_map(|r| r.curve.as_ref()).collect();
        let band_of = |metric: crate::cli::PlotMetric| -> Result<Vec<BandPoint>> {
            let series: Vec<Series> = curves
                .iter()
                .zip(runs.iter().filter(|r| r.curve.is_some()))
                .map(|(c, r)| Series {
                    label: format!("seed {}", r.seed),
                    points: c
                        .iter()
                        .map(|row| (row.env_steps, row.value(metric)))
                        .collect(),
                })
                .collect();
            let band = plot::band(&series);
            plot::check_aligned(&series, &band).with_context(|| format!("{name}'s curves"))?;
            Ok(band)
        };
        let return_band = band_of(crate::cli::PlotMetric::Return)?;
        let success_band = band_of(crate::cli::PlotMetric::Success)?;
        let mut scenarios = Vec::new();
        for kind in [
            EvalScenario::Nominal,
            EvalScenario::HoleError,
            EvalScenario::Materials,
            EvalScenario::MaterialsHoleError,
        ] {
            for (scenario_name, scenario) in eval::scenarios(&cfg, kind) {
                let params = EnvParams::from_config(&cfg, scenario);
                let mut pooled = Vec::new();
                let mut per_seed = Vec::new();
                for run in &runs {
                    let Some(checkpoint) = &run.checkpoint else {
                        continue;
                    };
                    let agent = Agent::trained(checkpoint)?;
                    agent
                        .check_fits(&params)
                        .with_context(|| format!("{} under {}", checkpoint.display(), file))?;
                    let label = format!("{name} seed {} {scenario_name}", run.seed);
                    let episodes =
                        eval::run_episodes(&params, &agent, plan_of(args.seed), &label, None)?;
                    per_seed.push((run.seed, Summary::of(&episodes)));
                    pooled.extend(episodes);
                    if trace.is_none() && kind == EvalScenario::Nominal {
                        trace = Some(traced(&cfg, &params, agent, name, checkpoint, args.seed)?);
                    }
                }
                if !per_seed.is_empty() {
                    scenarios.push(ScenarioResult {
                        scenario: scenario_name,
                        pooled: Summary::of(&pooled),
                        per_seed,
                    });
                }
            }
        }
        results.push(AlgorithmResult {
            name,
            in_paper: ALGORITHMS.iter().any(|a| a.0 == name),
            config: path,
            run_name,
            runs,
            scenarios,
            return_band,
            success_band,
        });
    }
    if results.iter().all(|a| a.runs.is_empty()) {
        bail!(
            "no runs under {}: train with `lac train` (runs/<run.name>/seed-<N>/) or pass --runs DIR",
            args.runs.display()
        );
    }
    let kept = keep_runs(&args.out.join("runs"), &results)?;
    let figures = args.out.join("figures");
    let mut written = write_figures(&figures, &results, trace.as_ref())?;
    let base_cfg = lac_wire::config::load(&base)?;
    let claims = claims(&results, &base_cfg);
    let md = args.out.join("report.md");
    let text = markdown(&Page {
        args,
        results: &results,
        trace: trace.as_ref(),
        claims: &claims,
        cfg: &base_cfg,
        wall_s: started.elapsed().as_secs_f64(),
    });
    std::fs::write(&md, text).with_context(|| format!("cannot write {}", md.display()))?;
    let json = args.out.join("report.json");
    let value = serde_json::json!({
        "git_commit": env!("LAC_GIT_COMMIT"),
        "episodes": args.episodes,
        "first_seed": args.seed,
        "algorithms": results,
        "claims": claims,
    });
    std::fs::write(&json, serde_json::to_string_pretty(&value)? + "\n")
        .with_context(|| format!("cannot write {}", json.display()))?;
    written.extend([md, json]);
    if let Some(kept) = kept {
        written.push(kept);
    }
    for path in written {
        crate::print(format_args!("wrote {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The runs in `dir`: its `seed-<N>` folders in seed order, each with what it holds. A missing
/// `dir` is no runs.
fn find_runs(dir: &Path) -> Result<Vec<Run>> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(Vec::new());
    };
    let mut runs = Vec::new();
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot list {}", dir.display()))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(seed) = name
            .strip_prefix("seed-")
            .and_then(|s| s.parse::<u64>().ok())
        else {
            continue;
        };
        let path = entry.path();
        let curve = if path.join("curve.csv").is_file() {
            Some(plot::read_curve(&path)?)
        } else {
            None
        };
        let checkpoint = [SELECTED_FILE, "learner.safetensors", "policy.safetensors"]
            .iter()
            .map(|f| path.join(f))
            .find(|c| c.is_file());
        if curve.is_none() && checkpoint.is_none() {
            continue;
        }
        let selected_env_steps = match &checkpoint {
            Some(c) if c.ends_with(SELECTED_FILE) => {
                let csv = path.join(SELECTION_CSV);
                let at = select::selected_at(&csv)?;
                Some(at.with_context(|| {
                    format!("{}: no row selects {}", csv.display(), c.display())
                })?)
            }
            _ => None,
        };
        let last = curve.as_ref().and_then(|c| c.last().copied());
        let trained_at =
            run_record::read(&path)?.map(|r| r.commits().into_iter().map(str::to_owned).collect());
        runs.push(Run {
            seed,
            dir: path,
            curve,
            checkpoint,
            selected_env_steps,
            env_steps: last.map(|r| r.env_steps),
            wall_s: last.map(|r| r.wall_s),
            trained_at,
        });
    }
    runs.sort_by_key(|r| r.seed);
    Ok(runs)
}

/// Copies what the report is made of into `dir` as runs of their own (`<run.name>/seed-<N>/`:
/// `curve.csv`, and the actor alone as `policy.safetensors`, a tenth of a checkpoint), so that
/// `lac report --runs <dir>` makes the same report from the results folder alone. Nothing is
/// copied when the runs are read from `dir` itself; the folder written, if any.
fn keep_runs(dir: &Path, results: &[AlgorithmResult]) -> Result<Option<PathBuf>> {
    let same = |run: &Path, to: &Path| match (run.canonicalize(), to.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    let mut wrote = false;
    for a in results {
        for run in &a.runs {
            let to = dir.join(&a.run_name).join(format!("seed-{}", run.seed));
            if same(&run.dir, &to) {
                continue;
            }
            std::fs::create_dir_all(&to)
                .with_context(|| format!("cannot create {}", to.display()))?;
            let kept = [
                "curve.csv",
                run_record::RECORD_FILE,
                run_record::CONFIG_FILE,
            ];
            for file in kept.iter().filter(|f| run.dir.join(f).is_file()) {
                let (from, into) = (run.dir.join(file), to.join(file));
                std::fs::copy(&from, &into).with_context(|| {
                    format!("cannot copy {} to {}", from.display(), into.display())
                })?;
            }
            if let Some(checkpoint) = &run.checkpoint {
                let policy = learner::Policy::load(checkpoint)
                    .with_context(|| format!("cannot load {}", checkpoint.display()))?;
                // A selected policy keeps its name and the scores that selected it.
                let into = if run.selected_env_steps.is_some() {
                    let (from, into) = (run.dir.join(SELECTION_CSV), to.join(SELECTION_CSV));
                    std::fs::copy(&from, &into).with_context(|| {
                        format!("cannot copy {} to {}", from.display(), into.display())
                    })?;
                    to.join(SELECTED_FILE)
                } else {
                    to.join("policy.safetensors")
                };
                std::fs::write(&into, policy.to_safetensors()?)
                    .with_context(|| format!("cannot write {}", into.display()))?;
            }
            wrote = true;
        }
    }
    Ok(wrote.then(|| dir.to_owned()))
}

/// The first nominal episode of `agent`, traced.
fn traced(
    cfg: &Config,
    params: &EnvParams,
    mut agent: Agent,
    algorithm: &'static str,
    checkpoint: &Path,
    seed: u64,
) -> Result<Trace> {
    let mut env = PegInHoleEnv::new(params.clone());
    env.set_tracing(true);
    let mut sink = TraceSink {
        high_level_hz: f64::from(cfg.task.high_level_hz),
        samples: Vec::new(),
    };
    let episode = eval::run_episode(&mut env, &mut agent, seed, Some(&mut sink))?;
    let first_contact = sink
        .samples
        .iter()
        .find(|s| s.2.iter().map(|f| f * f).sum::<f64>().sqrt() > 1.0)
        .map(|s| s.0);
    Ok(Trace {
        algorithm,
        checkpoint: checkpoint.to_owned(),
        seed,
        episode,
        samples: sink.samples,
        first_contact,
    })
}

/// The training curves (the paper's Fig. 6, return and success) and the traced nominal
/// episode's depth and contact force (Figs. 7 and 8); the paths written.
fn write_figures(
    dir: &Path,
    results: &[AlgorithmResult],
    trace: Option<&Trace>,
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let labels: Vec<String> = results
        .iter()
        .map(|a| {
            let n = a.runs.iter().filter(|r| r.curve.is_some()).count();
            format!("{} ({n} seed{})", a.name, if n == 1 { "" } else { "s" })
        })
        .collect();
    // The project's recipes get figures of their own: one chart of fourteen bands would reuse
    // colours. 0: the paper's recipe and the variants beside it, 1: the project's recipe and
    // the corners recipe, 2: the corners recipe trained with the axial search, 3: that recipe
    // with force priced.
    let figure_of = |a: &AlgorithmResult| {
        if FORCE.contains(&a.name) {
            3
        } else if AXIAL_CORNERS.contains(&a.name) {
            2
        } else if FAMILIES[1].names.contains(&a.name) || a.name == CORNERS {
            1
        } else {
            0
        }
    };
    for (figure, stem, title, axis, success) in [
        (
            0,
            "training-return",
            "Mean evaluation return during training (mean ± std over seeds)",
            "mean evaluation return",
            false,
        ),
        (
            0,
            "training-success",
            "Evaluation success during training (mean ± std over seeds)",
            "evaluation success (%)",
            true,
        ),
        (
            1,
            "recipe-training-success",
            "The project's recipe: evaluation success during training (mean ± std over seeds)",
            "evaluation success (%)",
            true,
        ),
        (
            2,
            "corners-training-success",
            "Corners recipe, axial search in training: evaluation success (mean ± std over seeds)",
            "evaluation success (%)",
            true,
        ),
        (
            3,
            "force-training-success",
            "Force-priced recipe: evaluation success during training (mean ± std over seeds)",
            "evaluation success (%)",
            true,
        ),
    ] {
        let bands: Vec<Band<'_>> = results
            .iter()
            .enumerate()
            // A variant that runs another's checkpoints (the search runs LAC's) trained as that
            // one did: its curve would be drawn over the other's.
            .filter(|(i, a)| {
                figure_of(a) == figure
                    && !a.return_band.is_empty()
                    && !results[..*i].iter().any(|b| b.run_name == a.run_name)
            })
            .map(|(i, a)| Band {
                label: &labels[i],
                points: if success {
                    &a.success_band
                } else {
                    &a.return_band
                },
                colour: Some(i),
            })
            .collect();
        if bands.is_empty() {
            continue;
        }
        let chart = Chart {
            title,
            x_label: "environment steps",
            y_label: axis,
            series: &[],
            bands: &bands,
            x_ticks: XTicks::Thousands,
            y_range: success.then_some((0.0, 102.0)),
        };
        written.extend(plot::write_chart(&dir.join(stem), &chart)?);
    }
    if let Some(t) = trace {
        let depth = [Series {
            label: "insertion depth".into(),
            points: t.samples.iter().map(|s| (s.0, 1e3 * s.1)).collect(),
        }];
        let title = format!(
            "{}: insertion depth, nominal episode {}",
            t.algorithm, t.seed
        );
        written.extend(plot::write_chart(
            &dir.join("nominal-depth"),
            &Chart {
                title: &title,
                x_label: "high-level step",
                y_label: "insertion depth (mm)",
                series: &depth,
                bands: &[],
                x_ticks: XTicks::Plain,
                y_range: None,
            },
        )?);
        let forces: Vec<Series> = ["x", "y", "z"]
            .iter()
            .enumerate()
            .map(|(k, axis)| Series {
                label: format!("F_env {axis}"),
                points: t.samples.iter().map(|s| (s.0, s.2[k])).collect(),
            })
            .collect();
        let title = format!("{}: contact force, nominal episode {}", t.algorithm, t.seed);
        written.extend(plot::write_chart(
            &dir.join("nominal-force"),
            &Chart {
                title: &title,
                x_label: "high-level step",
                y_label: "contact force F_env (N)",
                series: &forces,
                bands: &[],
                x_ticks: XTicks::Plain,
                y_range: None,
            },
        )?);
    }
    Ok(written)
}

/// Whether one of the paper's claims holds here.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Verdict {
    Holds,
    DoesNotHold,
    /// Not tested: what is missing.
    Untested(String),
}

/// One of the paper's claims (or the issue's targets) checked against our numbers.
#[derive(Debug, Clone, Serialize)]
struct Claim {
    /// Where it is from.
    section: &'static str,
    /// The recipe it is checked on, `None` for the paper's.
    recipe: Option<&'static str>,
    /// The claim, as the paper makes it.
    claim: String,
    /// Our numbers behind the verdict.
    ours: String,
    verdict: Verdict,
    /// The 95 % intervals behind a test claim's verdict, empty where it has none (the training
    /// claims, over three curves, and the claims about every trial or a spread).
    #[serde(flatten)]
    evidence: Intervals,
}

/// A claim's intervals, serialised as `evidence` (each one) beside `resolution` (what they
/// settle, derived from them when written, so never stored apart from them).
#[derive(Debug, Clone, Default)]
struct Intervals(Vec<Evidence>);

impl Serialize for Intervals {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap as _;
        let mut m = s.serialize_map(Some(2))?;
        m.serialize_entry("evidence", &self.0)?;
        m.serialize_entry("resolution", &resolution(&self.0))?;
        m.end()
    }
}

/// One 95 % interval behind a claim, over the evaluation trials of its checkpoints (pooled over
/// seeds), and the side of a threshold the claim needs it on.
#[derive(Debug, Clone, Serialize)]
struct Evidence {
    /// What is estimated: an ablation LAC is compared with, a material, LAC itself, or (for the
    /// claims about fixed impedance and damping) what the interval compares.
    label: String,
    /// The unit of the interval: `N` (a difference of mean max forces, usually LAC's minus the
    /// ablation's), `steps` (of mean assembly steps), `pp` (LAC's success rate minus the
    /// ablation's, in percentage points) or `%` (a success rate).
    unit: &'static str,
    interval: stats::Interval,
    threshold: f64,
    /// The claim needs the estimate above the threshold (`true`) or below it.
    needs_above: bool,
}

impl Evidence {
    /// Whether the interval settles this comparison for the claim (`Some(true)`), against it
    /// (`Some(false)`) or not at all.
    fn settles(&self) -> Option<bool> {
        match self.interval.side(self.threshold) {
            Side::Above => Some(self.needs_above),
            Side::Below => Some(!self.needs_above),
            Side::Across => None,
        }
    }

    /// `w/o LSTM +0.6 N [-1.2, +2.4]`, or for a rate `kl_bl 96.7 % [88.6, 99.1]`.
    fn render(&self) -> String {
        let i = self.interval;
        match self.unit {
            "%" => format!(
                "{} {:.1} % [{:.1}, {:.1}]",
                self.label, i.estimate, i.lo, i.hi
            ),
            unit => format!(
                "{} {:+.1} {unit} [{:+.1}, {:+.1}]",
                self.label, i.estimate, i.lo, i.hi
            ),
        }
    }
}

/// What a claim's intervals settle, the claim holding for every comparison it makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Resolution {
    /// Every interval lies on the claim's side of its threshold.
    Holds,
    /// At least one lies on the other side.
    DoesNotHold,
    /// Neither: some interval spans its threshold and none is against the claim.
    NotResolved,
}

/// What `evidence` settles, `None` if it is empty.
fn resolution(evidence: &[Evidence]) -> Option<Resolution> {
    if evidence.is_empty() {
        return None;
    }
    let settled: Vec<Option<bool>> = evidence.iter().map(Evidence::settles).collect();
    Some(if settled.contains(&Some(false)) {
        Resolution::DoesNotHold
    } else if settled.iter().all(|s| *s == Some(true)) {
        Resolution::Holds
    } else {
        Resolution::NotResolved
    })
}

/// The report's cell for a claim's intervals: each, then what they settle, with the counts
/// when there are several.
fn evidence_cell(claim: &Claim) -> String {
    let evidence = &claim.evidence.0;
    let Some(r) = resolution(evidence) else {
        return "-".into();
    };
    let items: Vec<String> = evidence.iter().map(Evidence::render).collect();
    let mut cell = items.join(", ");
    let _ = write!(
        cell,
        "; {}",
        match r {
            Resolution::Holds => "resolved: holds",
            Resolution::DoesNotHold => "resolved: does not hold",
            Resolution::NotResolved => "not resolved",
        }
    );
    if evidence.len() > 1 {
        let count = |want| evidence.iter().filter(|e| e.settles() == want).count();
        let _ = write!(
            cell,
            " ({} of {} for the claim, {} against)",
            count(Some(true)),
            evidence.len(),
            count(Some(false))
        );
    }
    cell
}

/// The two ablations of a family, in its order after LAC, as the intervals name them.
const ABLATION_LABELS: [&str; 2] = ["w/ fixed Imp", "w/o LSTM"];

/// A summary's maximum contact forces, over all its trials.
fn force_sample(s: &Summary) -> stats::Sample {
    stats::Sample {
        mean: s.max_force_mean,
        population_std: s.max_force_std,
        n: s.trials,
    }
}

/// A summary's assembly steps, over its successful trials (`None` without any).
fn steps_sample(s: &Summary) -> Option<stats::Sample> {
    Some(stats::Sample {
        mean: s.steps_mean?,
        population_std: s.steps_std?,
        n: s.successes,
    })
}

/// `a`'s mean minus `b`'s in `unit` (`N` or `steps`): the claim needs it above zero if
/// `needs_above`, else below.
fn difference_evidence(
    label: &str,
    unit: &'static str,
    a: stats::Sample,
    b: stats::Sample,
    needs_above: bool,
) -> Option<Evidence> {
    Some(Evidence {
        label: label.to_owned(),
        unit,
        interval: stats::mean_difference(a, b)?,
        threshold: 0.0,
        needs_above,
    })
}

/// LAC's max force minus an ablation's: the claim needs it below zero.
fn force_evidence(label: &str, lac: &Summary, other: &Summary) -> Option<Evidence> {
    difference_evidence(label, "N", force_sample(lac), force_sample(other), false)
}

/// LAC's mean assembly steps minus an ablation's: the claim needs it below zero.
fn steps_evidence(label: &str, lac: &Summary, other: &Summary) -> Option<Evidence> {
    difference_evidence(
        label,
        "steps",
        steps_sample(lac)?,
        steps_sample(other)?,
        false,
    )
}

/// LAC's success rate minus an ablation's, in percentage points: the claim needs it above zero.
fn success_evidence(label: &str, lac: &Summary, other: &Summary) -> Option<Evidence> {
    let d = stats::rate_difference(lac.successes, lac.trials, other.successes, other.trials)?;
    Some(Evidence {
        label: label.to_owned(),
        unit: "pp",
        interval: percent(d),
        threshold: 0.0,
        needs_above: true,
    })
}

/// A success rate in percent: the claim needs it at `at_least` (a fraction) or above.
fn rate_evidence(label: &str, s: &Summary, at_least: f64) -> Option<Evidence> {
    Some(Evidence {
        label: label.to_owned(),
        unit: "%",
        interval: percent(stats::wilson(s.successes, s.trials)?),
        threshold: 100.0 * at_least,
        needs_above: true,
    })
}

/// An interval of a fraction in percent (or percentage points).
fn percent(i: stats::Interval) -> stats::Interval {
    stats::Interval {
        estimate: 100.0 * i.estimate,
        lo: 100.0 * i.lo,
        hi: 100.0 * i.hi,
    }
}

/// Which checkpoint of each run the tests evaluated: the last one, or the one validation
/// selected (`lac train --select`) at the steps given.
fn checkpoints_evaluated(runs: &[Run]) -> String {
    let with: Vec<&Run> = runs.iter().filter(|r| r.checkpoint.is_some()).collect();
    if with.is_empty() {
        return "-".into();
    }
    if with.iter().all(|r| r.selected_env_steps.is_none()) {
        return "last".into();
    }
    with.iter()
        .map(|r| match r.selected_env_steps {
            Some(at) => format!("s{}: selected at {:.0}k", r.seed, at as f64 / 1e3),
            None => format!("s{}: last", r.seed),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The commits `runs` were trained on, short: one for all when they agree, else per seed;
/// runs from before `run.json` are "not recorded".
fn trained_at(runs: &[Run]) -> String {
    let each = |r: &Run| match &r.trained_at {
        Some(commits) if !commits.is_empty() => commits
            .iter()
            .map(|c| format!("`{}`", &c[..c.len().min(7)]))
            .collect::<Vec<_>>()
            .join(" + "),
        _ => "not recorded".to_owned(),
    };
    let all: Vec<String> = runs.iter().map(each).collect();
    match all.first() {
        None => "-".into(),
        Some(first) if all.iter().all(|a| a == first) => first.clone(),
        Some(_) => runs
            .iter()
            .zip(&all)
            .map(|(r, a)| format!("s{}: {a}", r.seed))
            .collect::<Vec<_>>()
            .join(", "),
    }
}

/// The mean of a band's last `n` points (the converged value of a curve).
fn tail_mean(band: &[BandPoint], n: usize) -> Option<f64> {
    let tail = &band[band.len().saturating_sub(n)..];
    (!tail.is_empty()).then(|| tail.iter().map(|b| b.mean).sum::<f64>() / tail.len() as f64)
}

/// How much a band's mean moves from one evaluation to the next over its second half: the mean
/// absolute difference.
fn fluctuation(band: &[BandPoint]) -> Option<f64> {
    let half = &band[band.len() / 2..];
    (half.len() >= 2).then(|| {
        half.windows(2)
            .map(|w| (w[1].mean - w[0].mean).abs())
            .sum::<f64>()
            / (half.len() - 1) as f64
    })
}

/// The mean of a band's first quarter (at least one point): how fast it rises.
fn early_mean(band: &[BandPoint]) -> Option<f64> {
    let head = &band[..band.len().div_ceil(4)];
    (!head.is_empty()).then(|| head.iter().map(|b| b.mean).sum::<f64>() / head.len() as f64)
}

/// A verdict from a condition.
fn verdict(holds: bool) -> Verdict {
    if holds {
        Verdict::Holds
    } else {
        Verdict::DoesNotHold
    }
}

/// Success rate of a summary.
fn rate(s: &Summary) -> f64 {
    s.successes as f64 / s.trials.max(1) as f64
}

/// The paper's claims about the training curves and the tests, each with our verdict.
fn claims(results: &[AlgorithmResult], cfg: &Config) -> Vec<Claim> {
    let by = |name: &str| results.iter().find(|a| a.name == name);
    let lac = by("LAC");
    let trained: Vec<&AlgorithmResult> = results
        .iter()
        .filter(|a| a.in_paper && !a.return_band.is_empty())
        .collect();
    let curve_missing = |names: &[&str]| -> Option<String> {
        let missing: Vec<&str> = names
            .iter()
            .copied()
            .filter(|n| by(n).is_none_or(|a| a.return_band.is_empty()))
            .collect();
        (!missing.is_empty()).then(|| format!("no training curve of {}", missing.join(", ")))
    };
    let mut out = Vec::new();
    let mut push = |section, claim: &str, ours: String, v: Verdict| {
        out.push(Claim {
            section,
            recipe: None,
            claim: claim.to_owned(),
            ours,
            verdict: v,
            evidence: Intervals::default(),
        });
    };

    // Training (paper Fig. 6): final values are the mean of the last 5 evaluations' band.
    let finals: Vec<String> = trained
        .iter()
        .map(|a| {
            format!(
                "{} {:.1}",
                a.name,
                tail_mean(&a.return_band, 5).unwrap_or(f64::NAN)
            )
        })
        .collect();
    let all = ALGORITHMS.map(|a| a.0);
    let (ours, v) = match (lac, curve_missing(&["LAC"])) {
        (Some(l), None) => {
            let best = tail_mean(&l.return_band, 5).unwrap_or(f64::NAN);
            let others: Vec<&&AlgorithmResult> =
                trained.iter().filter(|a| a.name != "LAC").collect();
            let v = if others.is_empty() {
                Verdict::Untested("no other algorithm's curve".into())
            } else {
                verdict(
                    others
                        .iter()
                        .all(|a| tail_mean(&a.return_band, 5).is_some_and(|f| f < best)),
                )
            };
            let v = match (&v, curve_missing(&all)) {
                (Verdict::Holds, Some(m)) => Verdict::Untested(format!("holds so far; {m}")),
                _ => v,
            };
            (
                format!(
                    "return, mean of the last 5 evaluations: {}",
                    finals.join(", ")
                ),
                v,
            )
        }
        (_, m) => (String::new(), Verdict::Untested(m.unwrap_or_default())),
    };
    push(
        "V.A, Fig. 6",
        "LAC converges to the largest reward of the five algorithms.",
        ours,
        v,
    );
    // A statistic of LAC's and the two ablations' return curves, and the claim that LAC's is
    // below both of theirs.
    let lac_below =
        |what: &str, stat: fn(&[BandPoint]) -> Option<f64>| match curve_missing(&GENERALISATION) {
            Some(m) => (String::new(), Verdict::Untested(m)),
            None => {
                let x: Vec<(&str, f64)> = GENERALISATION
                    .iter()
                    .map(|n| {
                        let value = by(n).and_then(|a| stat(&a.return_band));
                        (*n, value.unwrap_or(f64::NAN))
                    })
                    .collect();
                let listed: Vec<String> = x.iter().map(|(n, v)| format!("{n} {v:.1}")).collect();
                (
                    format!("{what}: {}", listed.join(", ")),
                    verdict(x[1..].iter().all(|o| o.1 > x[0].1)),
                )
            }
        };
    let (ours, v) = lac_below(
        "mean change of the return between evaluations over the second half",
        fluctuation,
    );
    push(
        "V.A, Fig. 6",
        "LAC's reward is more stable than the ablations' (theirs fluctuate violently).",
        ours,
        v,
    );
    let (ours, v) = lac_below("mean return over the first quarter of training", early_mean);
    push(
        "V.A, Fig. 6",
        "The two ablations' rewards rise faster than LAC's at first.",
        ours,
        v,
    );
    let (ours, v) = match curve_missing(&["LAC", "TD3"]) {
        Some(m) => (String::new(), Verdict::Untested(m)),
        None => {
            let l = tail_mean(&lac.expect("LAC has a curve").return_band, 5).unwrap_or(f64::NAN);
            let t = by("TD3")
                .and_then(|a| tail_mean(&a.return_band, 5))
                .unwrap_or(f64::NAN);
            (
                format!("final return TD3 {t:.1}, LAC {l:.1}"),
                verdict(t < l),
            )
        }
    };
    push("V.A, Fig. 6", "TD3's reward stays low.", ours, v);
    let (ours, v) = match curve_missing(&["LAC", "SAC"]) {
        Some(m) => (String::new(), Verdict::Untested(m)),
        None => {
            let band = &by("SAC").expect("SAC has a curve").return_band;
            let peak = band
                .iter()
                .map(|b| b.mean)
                .fold(f64::NEG_INFINITY, f64::max);
            let low = band.iter().map(|b| b.mean).fold(f64::INFINITY, f64::min);
            let last = tail_mean(band, 5).unwrap_or(f64::NAN);
            let l = tail_mean(&lac.expect("LAC has a curve").return_band, 5).unwrap_or(f64::NAN);
            (
                format!("SAC peaks at {peak:.1}, ends at {last:.1} (LAC {l:.1})"),
                verdict(last < l && peak - last > 0.2 * (peak - low).max(1e-9)),
            )
        }
    };
    push(
        "V.A, Fig. 6",
        "SAC without the outer impedance rises first, then declines and stays low.",
        ours,
        v,
    );

    for family in &FAMILIES {
        test_claims(results, cfg, family, &mut out);
    }
    out
}

/// The paper's claims about its tests (nominal, V.B) for one family: its LAC and two ablations.
fn test_claims(results: &[AlgorithmResult], cfg: &Config, family: &Family, out: &mut Vec<Claim>) {
    let by = |name: &str| results.iter().find(|a| a.name == name);
    let [lac_name, fixed_name, _] = family.names;
    let lac = by(lac_name);
    let eval_missing = |names: &[&str]| -> Option<String> {
        let missing: Vec<&str> = names
            .iter()
            .copied()
            .filter(|n| by(n).is_none_or(|a| !a.evaluated()))
            .collect();
        (!missing.is_empty()).then(|| format!("no checkpoint of {}", missing.join(", ")))
    };
    let mut push = |section, claim: &str, ours: String, v: Verdict, evidence: Vec<Evidence>| {
        out.push(Claim {
            section,
            recipe: family.recipe,
            claim: claim.to_owned(),
            ours,
            verdict: v,
            evidence: Intervals(evidence),
        });
    };

    // Nominal: the issue's floor, 20/20 (the paper's simulated test succeeds).
    let (ours, v) = match lac.and_then(|a| a.scenario("nominal")) {
        Some(s) => (
            format!("{}/{}", s.successes, s.trials),
            verdict(s.successes == s.trials),
        ),
        None => (
            String::new(),
            Verdict::Untested(format!("no checkpoint of {lac_name}")),
        ),
    };
    push(
        "V.A, Figs. 7-8",
        "LAC inserts the peg in every nominal test (20/20).",
        ours,
        v,
        Vec::new(),
    );

    // Hole error (V.B, first scenario).
    let hole: Vec<(&str, Option<&Summary>)> = family
        .names
        .iter()
        .map(|n| (*n, by(n).and_then(|a| a.scenario("hole-error"))))
        .collect();
    let (ours, v, evidence) = match lac.and_then(|a| a.scenario("hole-error")) {
        Some(s) => (
            format!("{}/{}", s.successes, s.trials),
            verdict(rate(s) >= 0.9),
            rate_evidence("LAC", s, 0.9).into_iter().collect(),
        ),
        None => (
            String::new(),
            Verdict::Untested(format!("no checkpoint of {lac_name}")),
            Vec::new(),
        ),
    };
    push(
        "V.B, hole error",
        "LAC succeeds in at least 18 of 20 trials with a 1-5 mm hole-centre error.",
        ours,
        v,
        evidence,
    );
    let hole_ours = hole
        .iter()
        .filter_map(|(n, s)| {
            s.map(|s| {
                format!(
                    "{n} {}/{} at {:.1} N",
                    s.successes, s.trials, s.max_force_mean
                )
            })
        })
        .collect::<Vec<_>>()
        .join(", ");
    let ((v_most, e_most), (v_force, e_force)) = match eval_missing(&family.names) {
        Some(m) => (
            (Verdict::Untested(m.clone()), Vec::new()),
            (Verdict::Untested(m), Vec::new()),
        ),
        None => {
            let s: Vec<&Summary> = hole.iter().map(|h| h.1.expect("evaluated")).collect();
            let each = |f: fn(&str, &Summary, &Summary) -> Option<Evidence>| -> Vec<Evidence> {
                ABLATION_LABELS
                    .iter()
                    .zip(&s[1..])
                    .filter_map(|(label, x)| f(label, s[0], x))
                    .collect()
            };
            (
                (
                    verdict(s[1..].iter().all(|x| rate(s[0]) > rate(x))),
                    each(success_evidence),
                ),
                (
                    verdict(
                        s[1..]
                            .iter()
                            .all(|x| s[0].max_force_mean < x.max_force_mean),
                    ),
                    each(force_evidence),
                ),
            )
        }
    };
    push(
        "V.B, hole error",
        "LAC succeeds most often (paper: 18, w/o LSTM 14, w/ fixed Imp 13 of 20).",
        hole_ours.clone(),
        v_most,
        e_most,
    );
    push(
        "V.B, hole error",
        "LAC's maximum contact force is lower than the ablations'.",
        hole_ours,
        v_force,
        e_force,
    );
    let (ours, (v_fixed, e_fixed), v_balance) = match eval_missing(&family.names) {
        Some(m) => (
            String::new(),
            (Verdict::Untested(m.clone()), Vec::new()),
            Verdict::Untested(m),
        ),
        None => {
            let s: Vec<&Summary> = hole.iter().map(|h| h.1.expect("evaluated")).collect();
            (force_and_steps(&s), fixed_impedance_worst(&s), balance(&s))
        }
    };
    push(
        "V.B, hole error",
        "LAC w/ fixed Imp has the largest maximum contact force and the most assembly steps of the three.",
        ours.clone(),
        v_fixed,
        e_fixed,
    );
    push(
        "V.B, hole error",
        "LAC better balances assembly speed and contact force: an ablation faster than LAC presses harder (paper: w/o LSTM slightly faster, at a larger force; here: no ablation has both the lower force and the fewer steps).",
        ours,
        v_balance,
        Vec::new(),
    );

    // Materials (V.B, second scenario, Tables II and III).
    let materials: Vec<String> = cfg
        .sim
        .materials
        .iter()
        .map(|m| format!("material:{}", m.name))
        .collect();
    let lac_materials: Option<Vec<&Summary>> = lac.and_then(|a| {
        materials
            .iter()
            .map(|m| a.scenario(m))
            .collect::<Option<Vec<_>>>()
    });
    let (ours, v_done, v_steps, e_done) = match &lac_materials {
        Some(s) => {
            let done = s.iter().all(|x| rate(x) >= 0.9);
            let steps: Vec<f64> = s.iter().filter_map(|x| x.steps_mean).collect();
            let spread = if steps.len() == s.len() && !steps.is_empty() {
                let mean = steps.iter().sum::<f64>() / steps.len() as f64;
                let (lo, hi) = steps
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                        (l.min(x), h.max(x))
                    });
                Some((hi - lo) / mean)
            } else {
                None
            };
            (
                format!(
                    "successes {}; steps {}; spread (max - min) / mean {}",
                    s.iter()
                        .map(|x| format!("{}/{}", x.successes, x.trials))
                        .collect::<Vec<_>>()
                        .join(", "),
                    steps
                        .iter()
                        .map(|x| format!("{x:.1}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                    spread.map_or("-".into(), |x| format!("{:.1} %", 100.0 * x))
                ),
                verdict(done),
                verdict(spread.is_some_and(|x| x <= 0.10)),
                s.iter()
                    .zip(&materials)
                    .filter_map(|(x, m)| rate_evidence(m.trim_start_matches("material:"), x, 0.9))
                    .collect(),
            )
        }
        None => {
            let m = Verdict::Untested(format!("no checkpoint of {lac_name}"));
            (String::new(), m.clone(), m, Vec::new())
        }
    };
    push(
        "V.B, Tables II-III",
        "LAC completes the assembly in all four material environments (here: at least 90 % of trials in each).",
        ours.clone(),
        v_done,
        e_done,
    );
    push(
        "V.B, Table III",
        "LAC's assembly steps stay stable across the materials (here: within 10 % of their mean).",
        ours,
        v_steps,
        Vec::new(),
    );
    let (ours, v, evidence) = match eval_missing(&family.names) {
        Some(m) => (String::new(), Verdict::Untested(m), Vec::new()),
        None => {
            let mut lowest = true;
            let mut parts = Vec::new();
            let mut evidence = Vec::new();
            for m in &materials {
                let s: Vec<Option<&Summary>> = family
                    .names
                    .iter()
                    .map(|n| by(n).and_then(|a| a.scenario(m)))
                    .collect();
                let f: Vec<f64> = s
                    .iter()
                    .map(|x| x.map_or(f64::NAN, |x| x.max_force_mean))
                    .collect();
                lowest &= f[1..].iter().all(|x| f[0] < *x);
                if let Some(lac) = s[0] {
                    let short = m.trim_start_matches("material:");
                    evidence.extend(ABLATION_LABELS.iter().zip(&s[1..]).filter_map(
                        |(label, x)| force_evidence(&format!("{short} {label}"), lac, (*x)?),
                    ));
                }
                parts.push(format!(
                    "{}: {}",
                    m.trim_start_matches("material:"),
                    f.iter()
                        .map(|x| format!("{x:.1}"))
                        .collect::<Vec<_>>()
                        .join(" / ")
                ));
            }
            (
                format!(
                    "max force N, LAC / w/ fixed Imp / w/o LSTM: {}",
                    parts.join("; ")
                ),
                verdict(lowest),
                evidence,
            )
        }
    };
    push(
        "V.B, Table II",
        "LAC has the lowest maximum contact force in every material environment.",
        ours,
        v,
        evidence,
    );
    let lookup = |n: &str, m: &str| by(n).and_then(|a| a.scenario(m));
    let orderings: [(&str, &str, MaterialOrdering); 2] = [
        (
            "V.B, Table III",
            "LAC needs the fewest assembly steps in every material environment.",
            fewest_steps,
        ),
        (
            "V.B, Table II",
            "All three algorithms press harder in the large-damping environments than in the small-damping ones of the same stiffness.",
            damping_raises_force,
        ),
    ];
    for (section, claim, check) in orderings {
        let (ours, v, evidence) = match eval_missing(&family.names) {
            Some(m) => (String::new(), Verdict::Untested(m), Vec::new()),
            None => check(&materials, &family.names, &lookup),
        };
        push(section, claim, ours, v, evidence);
    }
    let stiff: Vec<&String> = materials.iter().filter(|m| m.contains(":kl_")).collect();
    let (ours, v) = match (by(fixed_name).filter(|a| a.evaluated()), stiff.is_empty()) {
        (Some(a), false) => {
            let s: Vec<&Summary> = stiff.iter().filter_map(|m| a.scenario(m)).collect();
            (
                s.iter()
                    .zip(&stiff)
                    .map(|(x, m)| {
                        format!(
                            "{}: {}/{}, {:.1} N",
                            m.trim_start_matches("material:"),
                            x.successes,
                            x.trials,
                            x.max_force_mean
                        )
                    })
                    .collect::<Vec<_>>()
                    .join("; "),
                verdict(
                    s.iter()
                        .all(|x| rate(x) < 0.5 || x.max_force_mean > cfg.task.f_max),
                ),
            )
        }
        (None, _) => (
            String::new(),
            Verdict::Untested(format!("no checkpoint of {fixed_name}")),
        ),
        (_, true) => (
            String::new(),
            Verdict::Untested("no kl_* material in the config".into()),
        ),
    };
    push(
        "V.B, Tables II-III",
        "LAC w/ fixed Imp exceeds the force limit and cannot complete the assembly in the large-stiffness environments.",
        ours,
        v,
        Vec::new(),
    );
}

/// A family's scenario summaries by algorithm and scenario name.
type Lookup<'a> = dyn Fn(&str, &str) -> Option<&'a Summary> + 'a;

/// A claim about the materials' ordering, checked on the config's materials and a family's
/// names: our numbers, the verdict and the intervals.
type MaterialOrdering =
    for<'a> fn(&[String], &[&str; 3], &Lookup<'a>) -> (String, Verdict, Vec<Evidence>);

/// Mean assembly steps for ordering: a summary without a success did not complete, which
/// ranks behind any number of steps (as the paper's "None" in Table III).
fn steps_rank(s: &Summary) -> f64 {
    s.steps_mean.unwrap_or(f64::INFINITY)
}

/// `max force N, LAC / w/ fixed Imp / w/o LSTM: 17.4 / 17.7 / 16.2; steps: 99.6 / - / 111.9`
/// for a family's summaries of one scenario (`-`: no success).
fn force_and_steps(s: &[&Summary]) -> String {
    let join = |f: &dyn Fn(&Summary) -> String| s.iter().map(|x| f(x)).collect::<Vec<_>>();
    format!(
        "max force N, LAC / w/ fixed Imp / w/o LSTM: {}; steps: {}",
        join(&|x| format!("{:.1}", x.max_force_mean)).join(" / "),
        join(&|x| x.steps_mean.map_or("-".into(), |v| format!("{v:.1}"))).join(" / "),
    )
}

/// The paper's reading of its Fig. 9 on a family's hole-error summaries (LAC, w/ fixed Imp,
/// w/o LSTM): fixed impedance's mean max force and mean steps both above the other two's, with
/// the intervals of fixed impedance's minus each other's (the steps' where both succeeded).
fn fixed_impedance_worst(s: &[&Summary]) -> (Verdict, Vec<Evidence>) {
    let fixed = s[1];
    let others = [(s[0], "vs LAC"), (s[2], "vs w/o LSTM")];
    let holds = others
        .iter()
        .all(|(x, _)| fixed.max_force_mean > x.max_force_mean && steps_rank(fixed) > steps_rank(x));
    let forces = others.iter().filter_map(|(x, label)| {
        difference_evidence(label, "N", force_sample(fixed), force_sample(x), true)
    });
    let steps = others.iter().filter_map(|(x, label)| {
        difference_evidence(label, "steps", steps_sample(fixed)?, steps_sample(x)?, true)
    });
    (verdict(holds), forces.chain(steps).collect())
}

/// Whether LAC balances speed and force on a family's summaries of one scenario: no ablation
/// has both the lower mean max force and the fewer mean steps.
fn balance(s: &[&Summary]) -> Verdict {
    let lac = s[0];
    verdict(
        s[1..]
            .iter()
            .all(|x| !(x.max_force_mean < lac.max_force_mean && steps_rank(x) < steps_rank(lac))),
    )
}

/// The family's summaries of `material`, by the family's names, or what is missing.
fn material_summaries<'a>(
    material: &str,
    names: &[&str; 3],
    lookup: &Lookup<'a>,
) -> Result<[&'a Summary; 3], Verdict> {
    let short = material.trim_start_matches("material:");
    let mut out = Vec::with_capacity(3);
    for n in names {
        out.push(
            lookup(n, material)
                .ok_or_else(|| Verdict::Untested(format!("no {short} evaluation of {n}")))?,
        );
    }
    Ok([out[0], out[1], out[2]])
}

/// Table III's ordering: in every material LAC's mean steps below both ablations' (an
/// ablation with no success did not complete), with LAC's minus each ablation's intervals.
fn fewest_steps(
    materials: &[String],
    names: &[&str; 3],
    lookup: &Lookup<'_>,
) -> (String, Verdict, Vec<Evidence>) {
    if materials.is_empty() {
        return (
            String::new(),
            Verdict::Untested("no material in the config".into()),
            Vec::new(),
        );
    }
    let (mut parts, mut evidence, mut fewest) = (Vec::new(), Vec::new(), true);
    for m in materials {
        let s = match material_summaries(m, names, lookup) {
            Ok(s) => s,
            Err(v) => return (String::new(), v, Vec::new()),
        };
        let short = m.trim_start_matches("material:");
        fewest &= s[1..].iter().all(|x| steps_rank(s[0]) < steps_rank(x));
        evidence.extend(
            ABLATION_LABELS
                .iter()
                .zip(&s[1..])
                .filter_map(|(label, x)| steps_evidence(&format!("{short} {label}"), s[0], x)),
        );
        let steps: Vec<String> = s
            .iter()
            .map(|x| x.steps_mean.map_or("-".into(), |v| format!("{v:.1}")))
            .collect();
        parts.push(format!("{short}: {}", steps.join(" / ")));
    }
    (
        format!("steps, LAC / w/ fixed Imp / w/o LSTM: {}", parts.join("; ")),
        verdict(fewest),
        evidence,
    )
}

/// Table II's damping ordering: for each algorithm of the family and each stiffness with both a
/// large- and a small-damping material (`<k>_bl`, `<k>_bs`), the mean max force with large
/// damping above that with small, with the intervals of large's minus small's.
fn damping_raises_force(
    materials: &[String],
    names: &[&str; 3],
    lookup: &Lookup<'_>,
) -> (String, Verdict, Vec<Evidence>) {
    let pairs: Vec<(&str, &String, &String)> = materials
        .iter()
        .filter_map(|large| {
            let stiffness = large.strip_suffix("_bl")?;
            let small = materials
                .iter()
                .find(|m| m.strip_suffix("_bs") == Some(stiffness))?;
            Some((stiffness.trim_start_matches("material:"), large, small))
        })
        .collect();
    if pairs.is_empty() {
        let why =
            "no pair of large- and small-damping materials (`<k>_bl`, `<k>_bs`) in the config";
        return (String::new(), Verdict::Untested(why.into()), Vec::new());
    }
    let labels = ["LAC", ABLATION_LABELS[0], ABLATION_LABELS[1]];
    let (mut parts, mut evidence, mut higher) = (vec![Vec::new(); 3], Vec::new(), true);
    for (stiffness, large, small) in &pairs {
        let (l, s) = match (
            material_summaries(large, names, lookup),
            material_summaries(small, names, lookup),
        ) {
            (Ok(l), Ok(s)) => (l, s),
            (Err(v), _) | (_, Err(v)) => return (String::new(), v, Vec::new()),
        };
        for (i, label) in labels.iter().enumerate() {
            let d = l[i].max_force_mean - s[i].max_force_mean;
            higher &= d > 0.0;
            parts[i].push(format!("{stiffness} {d:+.1}"));
            evidence.extend(difference_evidence(
                &format!("{label} {stiffness}"),
                "N",
                force_sample(l[i]),
                force_sample(s[i]),
                true,
            ));
        }
    }
    let listed: Vec<String> = labels
        .iter()
        .zip(&parts)
        .map(|(label, p)| format!("{label} {}", p.join(", ")))
        .collect();
    (
        format!(
            "max force with large minus small damping, N: {}",
            listed.join("; ")
        ),
        verdict(higher),
        evidence,
    )
}

/// What the markdown is made of.
struct Page<'a> {
    args: &'a ReportArgs,
    results: &'a [AlgorithmResult],
    trace: Option<&'a Trace>,
    claims: &'a [Claim],
    cfg: &'a Config,
    wall_s: f64,
}

/// `mean ± std` with `digits` decimals, or `-`.
fn pm(mean: Option<f64>, std: Option<f64>, digits: usize) -> String {
    match (mean, std) {
        (Some(m), Some(s)) if m.is_finite() => format!("{m:.digits$} ± {s:.digits$}"),
        _ => "-".into(),
    }
}

/// `successes/trials`, with the per-seed counts when there are several seeds.
fn successes(r: &ScenarioResult) -> String {
    let mut s = format!("{}/{}", r.pooled.successes, r.pooled.trials);
    if r.per_seed.len() > 1 {
        let seeds: Vec<String> = r
            .per_seed
            .iter()
            .map(|(seed, x)| format!("s{seed} {}", x.successes))
            .collect();
        let _ = write!(s, " ({})", seeds.join(", "));
    }
    s
}

/// How the unsuccessful trials ended: `12 at F_max, 1 time limit`, or `-`.
fn failures(o: &eval::Outcomes) -> String {
    let parts: Vec<String> = [
        (o.force_limit, "at F_max"),
        (o.chain_violated, "chain violated"),
        (o.unreachable, "unreachable"),
        (o.time_limit, "time limit"),
    ]
    .iter()
    .filter(|(n, _)| *n > 0)
    .map(|(n, what)| format!("{n} {what}"))
    .collect();
    if parts.is_empty() {
        "-".into()
    } else {
        parts.join(", ")
    }
}

fn markdown(c: &Page<'_>) -> String {
    let mut m = String::new();
    let evaluated: Vec<&AlgorithmResult> = c.results.iter().filter(|a| a.evaluated()).collect();
    let _ = writeln!(m, "# LAC: the paper's experiments reproduced\n");
    let _ = writeln!(
        m,
        "Written by `lac report` (commit `{}`) from the runs under `{}`: {} evaluation episodes \
         per scenario and checkpoint, seeds {} on (the seeds `lac eval` uses), on {} worker \
         thread(s), in {:.0} s. The paper's numbers are in parentheses or their own column. \
         Every figure is also in `report.json`, per seed.\n",
        env!("LAC_GIT_COMMIT"),
        c.args.runs.display(),
        c.args.episodes,
        c.args.seed,
        c.args.threads.unwrap_or_else(eval::all_cores),
        c.wall_s
    );

    let _ = writeln!(m, "## The runs\n");
    let _ = writeln!(
        m,
        "| algorithm | config | seeds with a curve | seeds with a checkpoint | checkpoint evaluated | trained at commit | env steps (last evaluation) | wall-clock (s) | evaluation success, mean of the last 5 |"
    );
    let _ = writeln!(m, "| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for a in c.results {
        let seeds = |f: &dyn Fn(&Run) -> bool| {
            let s: Vec<String> = a
                .runs
                .iter()
                .filter(|r| f(r))
                .map(|r| r.seed.to_string())
                .collect();
            if s.is_empty() {
                "-".into()
            } else {
                s.join(", ")
            }
        };
        let list = |f: &dyn Fn(&Run) -> Option<f64>| {
            let s: Vec<String> = a
                .runs
                .iter()
                .filter_map(|r| f(r).map(|x| format!("{x:.0}")))
                .collect();
            if s.is_empty() {
                "-".into()
            } else {
                s.join(", ")
            }
        };
        let config = a
            .config
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        let name = if a.in_paper {
            a.name.to_owned()
        } else {
            format!("{} (not in the paper)", a.name)
        };
        if a.runs.is_empty() {
            let _ = writeln!(
                m,
                "| {name} | `{config}` | not trained: no `{}/{}/seed-<N>/` | - | - | - | - | - | - |",
                c.args.runs.display(),
                a.run_name
            );
            continue;
        }
        let _ = writeln!(
            m,
            "| {name} | `{config}` | {} | {} | {} | {} | {} | {} | {} |",
            seeds(&|r| r.curve.is_some()),
            seeds(&|r| r.checkpoint.is_some()),
            checkpoints_evaluated(&a.runs),
            trained_at(&a.runs),
            list(&|r| r.env_steps),
            list(&|r| r.wall_s),
            tail_mean(&a.success_band, 5).map_or("-".into(), |x| format!("{x:.0} %")),
        );
    }

    let _ = writeln!(m, "\n## What holds and what does not\n");
    let _ = writeln!(
        m,
        "Each test claim that compares rates, mean forces or mean steps has its 95 % \
         confidence intervals beside it, over the evaluation trials of the checkpoints (pooled \
         over seeds): LAC's success rate (Wilson's score interval), LAC's rate minus an \
         ablation's in percentage points (Newcombe's hybrid score interval), and differences of \
         mean max force (over all trials) or mean assembly steps (over the successful ones) \
         (Welch's t interval): LAC's minus an ablation's, fixed impedance's minus the other \
         two's (\"vs\"), or with large damping minus small. They say whether these trained policies differ, not \
         whether a new training seed would: seed-to-seed variation is not in them. \
         \"resolved: holds\" means every interval lies on the claim's side, \"resolved: does \
         not hold\" that one lies on the other; each interval is at 95 %, not corrected for \
         their number.\n"
    );
    let _ = writeln!(
        m,
        "| | the paper says | ours | holds here? | 95 % intervals (trials pooled over seeds) |"
    );
    let _ = writeln!(m, "| --- | --- | --- | --- | --- |");
    for claim in c.claims {
        let v = match &claim.verdict {
            Verdict::Holds => "yes".to_owned(),
            Verdict::DoesNotHold => "**no**".to_owned(),
            Verdict::Untested(why) => format!("not tested: {why}"),
        };
        let section = match claim.recipe {
            Some(r) => format!("{}, {r}", claim.section),
            None => claim.section.to_owned(),
        };
        let _ = writeln!(
            m,
            "| {section} | {} | {} | {v} | {} |",
            claim.claim,
            if claim.ours.is_empty() {
                "-"
            } else {
                &claim.ours
            },
            evidence_cell(claim)
        );
    }

    let _ = writeln!(m, "\n## Training (paper Fig. 6)\n");
    let _ = writeln!(
        m,
        "Deterministic evaluation every few thousand environment steps on the trainer's fixed \
         seed set; the band is the standard deviation over seeds.\n\n\
         ![training return](figures/training-return.png)\n\n\
         ![training success](figures/training-success.png)\n"
    );
    let recipe_curves = c
        .results
        .iter()
        .any(|a| FAMILIES[1].names.contains(&a.name) && !a.return_band.is_empty());
    if recipe_curves {
        let _ = writeln!(
            m,
            "The project's recipe (not in the paper): LAC and the two ablations trained across \
             the materials' mounts, on F_env as the wrists estimate it, with F_max over 10 ms, \
             the planner's spiral search and the hole 1-5 mm off in half of the episodes \
             (`lac-bridge-materials*.toml`), then evaluated with the axial search \
             (`lac-bridge-axial*.toml`). The paper's test claims above are checked on it too, \
             each row marked \"project recipe\"; the training claims are the paper's five \
             algorithms' alone.\n\n\
             ![recipe training success](figures/recipe-training-success.png)\n"
        );
    }
    let drawn = |name: &str| {
        c.results
            .iter()
            .any(|a| a.name == name && !a.return_band.is_empty())
    };
    if drawn(CORNERS) {
        let _ = writeln!(
            m,
            "{CORNERS} (not in the paper): LAC under the project's recipe with half of its \
             training mounts at the corners of the mount ranges, which are the four test \
             materials (`lac-bridge-corners.toml`), each run's policy selected on validation \
             seeds under the axial-search test config it is evaluated with \
             (`lac-bridge-corners-axial.toml`). Its ablations are not trained that way, so no \
             claim is checked on it; it has a row in every test table.\n"
        );
    }
    if AXIAL_CORNERS.iter().any(|n| drawn(n)) {
        let _ = writeln!(
            m,
            "The corners recipe trained with the axial search (not in the paper): the same \
             recipe trained with the axial search it is tested with, LAC and both ablations \
             (`lac-bridge-corners-train-axial*.toml`, each its own test config), each \
             checkpoint validated on 20 episodes per scenario instead of 10. The paper's test \
             claims are checked on it too, each row marked \"corners recipe trained with the \
             axial search\".\n\n\
             ![corners training success](figures/corners-training-success.png)\n"
        );
    }
    if FORCE.iter().any(|n| drawn(n)) {
        let _ = writeln!(
            m,
            "The force-priced recipe (not in the paper): the corners recipe trained with the \
             axial search, with the spiral at 20 mm/s and a reward that prices contact force at \
             ten times the paper's weight, 0.5 x tanh(F/20 N) a step (`lac-bridge-force*.toml`, \
             each its own test config). Under the paper's weight the force term costs under 5 \
             an episode against a success worth 100-200, so no policy gains by pressing less; \
             here it does, and the question is whether varying the impedance lets LAC press less \
             than its ablations. The paper's test claims are checked on it too, each row marked \
             \"force-priced recipe\".\n\n\
             ![force training success](figures/force-training-success.png)\n"
        );
    }

    let _ = writeln!(m, "## Nominal test (paper V.A, Figs. 7 and 8)\n");
    let _ = writeln!(
        m,
        "Random targets, the hole where the policy expects it. The paper's simulated LAC episode \
         touches the hole at step 30 and reaches the success depth at step 123; on the real \
         robot it succeeded 17 of 20 times, at 19.7 N maximum force and 141 steps.\n"
    );
    let _ = writeln!(
        m,
        "| algorithm | successes | max contact force (N) | assembly steps |\n| --- | --- | --- | --- |"
    );
    for a in &evaluated {
        if let Some(r) = a.scenarios.iter().find(|s| s.scenario == "nominal") {
            let _ = writeln!(
                m,
                "| {} | {} | {} | {} |",
                a.name,
                successes(r),
                pm(
                    Some(r.pooled.max_force_mean),
                    Some(r.pooled.max_force_std),
                    1
                ),
                pm(r.pooled.steps_mean, r.pooled.steps_std, 1)
            );
        }
    }
    if let Some(t) = c.trace {
        let _ = writeln!(
            m,
            "\n{} (`{}`), nominal episode seed {}: {:?} after {} steps, maximum contact force \
             {:.1} N, first contact (|F_env| > 1 N) at step {}.\n\n\
             ![depth](figures/nominal-depth.png)\n\n![force](figures/nominal-force.png)",
            t.algorithm,
            t.checkpoint.display(),
            t.seed,
            t.episode.outcome,
            t.episode.steps,
            t.episode.max_force,
            t.first_contact.map_or("-".into(), |s| format!("{s:.1}"))
        );
    }

    let _ = writeln!(m, "\n## Hole-centre error of 1-5 mm (paper V.B, Fig. 9)\n");
    let _ = writeln!(
        m,
        "The hole's centre moved by {}-{} mm across its axis, in a random direction; the policy \
         is not told. The paper gives successes; its forces and steps are only in a figure.\n",
        c.cfg.task.hole_error_mm[0], c.cfg.task.hole_error_mm[1]
    );
    let _ = writeln!(
        m,
        "| algorithm | successes (paper) | max contact force (N) | assembly steps | failures |\n| --- | --- | --- | --- | --- |"
    );
    for a in &evaluated {
        if let Some(r) = a.scenarios.iter().find(|s| s.scenario == "hole-error") {
            let paper = paper_hole_successes(a.name).map_or("-".into(), |p| format!("{p}/20"));
            let _ = writeln!(
                m,
                "| {} | {} ({paper}) | {} | {} | {} |",
                a.name,
                successes(r),
                pm(
                    Some(r.pooled.max_force_mean),
                    Some(r.pooled.max_force_std),
                    1
                ),
                pm(r.pooled.steps_mean, r.pooled.steps_std, 1),
                failures(&r.pooled.outcomes)
            );
        }
    }

    let materials: Vec<&str> = c
        .cfg
        .sim
        .materials
        .iter()
        .map(|x| x.name.as_str())
        .collect();
    for (title, force) in [
        ("Maximum contact force, N (paper Table II)", true),
        ("Assembly steps (paper Table III)", false),
    ] {
        let _ = writeln!(m, "\n## {title}\n");
        let _ = writeln!(
            m,
            "Ours: mean ± std ({}); the paper's in parentheses, `None` where it did not complete. \
             Mount stiffness K large (l) 1e5 or small (s) 5e3 N/m, damping B large 2000 or small \
             50 N·s/m.\n",
            if force {
                "over every trial"
            } else {
                "over the successful trials; successes after the steps"
            }
        );
        material_head(&mut m, &materials);
        for a in &evaluated {
            let _ = write!(m, "| {} |", a.name);
            for name in &materials {
                let key = format!("material:{name}");
                let ours = a.scenarios.iter().find(|s| s.scenario == key);
                let paper = paper_material(a.name, name);
                let cell = match (ours, force) {
                    (Some(r), true) => format!(
                        "{} ({})",
                        pm(
                            Some(r.pooled.max_force_mean),
                            Some(r.pooled.max_force_std),
                            1
                        ),
                        paper.map_or("-".into(), |p| format!("{:.1}", p.0))
                    ),
                    (Some(r), false) => format!(
                        "{}, {}/{} ({})",
                        pm(r.pooled.steps_mean, r.pooled.steps_std, 1),
                        r.pooled.successes,
                        r.pooled.trials,
                        paper.map_or("-".into(), |p| p
                            .1
                            .map_or("None".into(), |s| format!("{s:.0}")))
                    ),
                    (None, _) => "-".into(),
                };
                let _ = write!(m, " {cell} |");
            }
            let _ = writeln!(m);
        }
    }
    let _ = writeln!(
        m,
        "\n## Hole-centre error on each material (not in the paper)\n"
    );
    let _ = writeln!(
        m,
        "Both of the paper's tests at once: the hole {}-{} mm off on each material's mount \
         (`lac eval --scenario materials-hole-error`). Successes, then the maximum contact force, \
         mean ± std over every trial, N.\n",
        c.cfg.task.hole_error_mm[0], c.cfg.task.hole_error_mm[1]
    );
    material_head(&mut m, &materials);
    for a in &evaluated {
        let _ = write!(m, "| {} |", a.name);
        for name in &materials {
            let key = format!("material:{name}+hole-error");
            let cell = a
                .scenarios
                .iter()
                .find(|s| s.scenario == key)
                .map_or("-".into(), |r| {
                    format!(
                        "{}/{}, {}",
                        r.pooled.successes,
                        r.pooled.trials,
                        pm(
                            Some(r.pooled.max_force_mean),
                            Some(r.pooled.max_force_std),
                            1
                        )
                    )
                });
            let _ = write!(m, " {cell} |");
        }
        let _ = writeln!(m);
    }
    let _ = writeln!(
        m,
        "\nTo make it again from this folder alone: `lac report --runs {0}/runs --out DIR` (the \
         curves and the policies, actors only, it was made from are kept there). From scratch: \
         train each algorithm (`lac train --config configs/<file> --seed N`, or `--local`), then \
         `lac report`.",
        c.args.out.display()
    );
    m
}

/// The head of a table with one column per material: `| algorithm | kl_bl | ... |` and its rule.
fn material_head(m: &mut String, materials: &[&str]) {
    let _ = write!(m, "| algorithm |");
    for name in materials {
        let _ = write!(m, " {name} |");
    }
    let _ = writeln!(m, "\n| --- |{}", " --- |".repeat(materials.len()));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn band(ys: &[f64]) -> Vec<BandPoint> {
        ys.iter()
            .enumerate()
            .map(|(i, &y)| BandPoint {
                x: 5000.0 * (i + 1) as f64,
                mean: y,
                std: 0.0,
            })
            .collect()
    }

    #[test]
    fn curve_statistics_read_the_right_part_of_a_band() {
        let b = band(&[0.0, 10.0, 20.0, 30.0, 10.0, 30.0, 10.0, 30.0]);
        assert_eq!(tail_mean(&b, 2), Some(20.0));
        assert_eq!(tail_mean(&b, 100), Some(17.5), "all of a short band");
        assert_eq!(tail_mean(&[], 5), None);
        // Second half: 10, 30, 10, 30: every step moves 20.
        assert_eq!(fluctuation(&b), Some(20.0));
        assert_eq!(fluctuation(&band(&[1.0])), None);
        // First quarter of 8: the first 2.
        assert_eq!(early_mean(&b), Some(5.0));
        assert_eq!(early_mean(&band(&[7.0])), Some(7.0));
    }

    fn summary(successes: usize, force: f64, steps: f64) -> Summary {
        Summary {
            trials: 20,
            successes,
            max_force_mean: force,
            max_force_std: 1.0,
            steps_mean: Some(steps),
            steps_std: Some(1.0),
            outcomes: eval::Outcomes {
                success: successes,
                force_limit: 20 - successes,
                chain_violated: 0,
                unreachable: 0,
                time_limit: 0,
            },
        }
    }

    fn algorithm(
        name: &'static str,
        curve: &[f64],
        scenarios: &[(String, Summary)],
    ) -> AlgorithmResult {
        AlgorithmResult {
            name,
            in_paper: true,
            config: PathBuf::from("x.toml"),
            run_name: name.to_lowercase(),
            runs: Vec::new(),
            scenarios: scenarios
                .iter()
                .map(|(s, x)| ScenarioResult {
                    scenario: s.clone(),
                    pooled: *x,
                    per_seed: vec![(1, *x)],
                })
                .collect(),
            return_band: band(curve),
            success_band: band(curve),
        }
    }

    fn config() -> Config {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/lac.toml");
        lac_wire::config::load(&root).expect("the shipped config")
    }

    fn find<'a>(claims: &'a [Claim], start: &str) -> &'a Claim {
        claims
            .iter()
            .find(|c| c.claim.starts_with(start))
            .unwrap_or_else(|| panic!("no claim {start:?}"))
    }

    #[test]
    fn the_claims_follow_the_numbers_and_say_what_is_missing() {
        let cfg = config();
        let materials = |force: f64, steps: [f64; 4], successes: usize| -> Vec<(String, Summary)> {
            cfg.sim
                .materials
                .iter()
                .zip(steps)
                .map(|(m, s)| (format!("material:{}", m.name), summary(successes, force, s)))
                .collect()
        };
        let with = |base: &[(&str, Summary)], extra: Vec<(String, Summary)>| {
            let mut v: Vec<(String, Summary)> =
                base.iter().map(|(n, s)| ((*n).to_owned(), *s)).collect();
            v.extend(extra);
            v
        };
        let lac_m = materials(10.0, [100.0, 104.0, 98.0, 101.0], 20);
        let fixed_m = materials(60.0, [150.0, 150.0, 150.0, 150.0], 5);
        let nolstm_m = materials(12.0, [120.0, 140.0, 130.0, 125.0], 19);
        let lac_s = with(
            &[
                ("nominal", summary(20, 10.0, 50.0)),
                ("hole-error", summary(18, 15.0, 60.0)),
            ],
            lac_m,
        );
        let fixed_s = with(&[("hole-error", summary(13, 25.0, 80.0))], fixed_m);
        let nolstm_s = with(&[("hole-error", summary(14, 20.0, 55.0))], nolstm_m);
        let results = vec![
            algorithm(
                "LAC",
                &[0.0, 50.0, 100.0, 150.0, 170.0, 170.0, 171.0, 170.0],
                &lac_s,
            ),
            algorithm(
                "LAC w/ fixed Imp",
                &[20.0, 80.0, 90.0, 100.0, 60.0, 120.0, 40.0, 110.0],
                &fixed_s,
            ),
            algorithm(
                "LAC w/o LSTM",
                &[30.0, 90.0, 120.0, 130.0, 90.0, 140.0, 100.0, 150.0],
                &nolstm_s,
            ),
        ];
        let claims = claims(&results, &cfg);
        assert_eq!(find(&claims, "LAC inserts").verdict, Verdict::Holds);
        assert_eq!(
            find(&claims, "LAC succeeds in at least 18").verdict,
            Verdict::Holds
        );
        assert_eq!(find(&claims, "LAC succeeds most").verdict, Verdict::Holds);
        assert_eq!(
            find(&claims, "LAC's maximum contact").verdict,
            Verdict::Holds
        );
        assert_eq!(find(&claims, "LAC completes").verdict, Verdict::Holds);
        assert_eq!(
            find(&claims, "LAC's assembly steps").verdict,
            Verdict::Holds,
            "6 % spread"
        );
        assert_eq!(find(&claims, "LAC has the lowest").verdict, Verdict::Holds);
        assert_eq!(
            find(&claims, "LAC w/ fixed Imp exceeds").verdict,
            Verdict::Holds
        );
        assert_eq!(
            find(&claims, "LAC's reward is more stable").verdict,
            Verdict::Holds
        );
        // The intervals: 18 of 20 cannot show a rate of at least 90 %, and 20 of 20 in each
        // material cannot either; forces 5-50 N apart at a 1 N spread over 20 trials are
        // resolved, 4 materials times 2 ablations; the spread and the curves have none.
        let resolved = |start| resolution(&find(&claims, start).evidence.0);
        assert_eq!(
            resolved("LAC succeeds in at least 18"),
            Some(Resolution::NotResolved)
        );
        assert_eq!(resolved("LAC completes"), Some(Resolution::NotResolved));
        assert_eq!(find(&claims, "LAC completes").evidence.0.len(), 4);
        assert_eq!(resolved("LAC's maximum contact"), Some(Resolution::Holds));
        assert_eq!(resolved("LAC has the lowest"), Some(Resolution::Holds));
        assert_eq!(find(&claims, "LAC has the lowest").evidence.0.len(), 8);
        assert_eq!(resolved("LAC's assembly steps"), None);
        assert_eq!(resolved("LAC's reward is more stable"), None);
        assert_eq!(find(&claims, "The two ablations").verdict, Verdict::Holds);
        // Three of five trained: the largest-reward claim holds so far but is not settled.
        let largest = find(&claims, "LAC converges");
        assert!(
            matches!(&largest.verdict, Verdict::Untested(w) if w.contains("holds so far") && w.contains("TD3")),
            "{largest:?}"
        );
        assert!(
            matches!(&find(&claims, "TD3's").verdict, Verdict::Untested(w) if w.contains("TD3"))
        );

        // Worse numbers turn the verdicts.
        let mut worse = results.clone();
        worse[0].scenarios[1].pooled = summary(17, 30.0, 60.0);
        worse[0].scenarios[2].pooled.steps_mean = Some(130.0);
        let claims = super::claims(&worse, &cfg);
        assert_eq!(
            find(&claims, "LAC succeeds in at least 18").verdict,
            Verdict::DoesNotHold
        );
        assert_eq!(
            find(&claims, "LAC succeeds most").verdict,
            Verdict::Holds,
            "17 > 14 > 13"
        );
        assert_eq!(
            find(&claims, "LAC's maximum contact").verdict,
            Verdict::DoesNotHold
        );
        assert_eq!(
            find(&claims, "LAC's assembly steps").verdict,
            Verdict::DoesNotHold
        );

        // Nothing evaluated: every test claim says what is missing.
        let bare = vec![algorithm("LAC", &[1.0, 2.0], &[])];
        for c in super::claims(&bare, &cfg)
            .iter()
            .filter(|c| !c.section.contains("Fig. 6"))
        {
            assert!(matches!(c.verdict, Verdict::Untested(_)), "{c:?}");
        }
    }

    #[test]
    fn the_speed_force_and_damping_orderings_follow_the_numbers() {
        let cfg = config();
        // Per material (kl_bl, kl_bs, ks_bl, ks_bs): max force and steps.
        let family = |hole: Summary, forces: [f64; 4], steps: [f64; 4]| {
            let mut v = vec![("hole-error".to_owned(), hole)];
            v.extend(cfg.sim.materials.iter().enumerate().map(|(i, m)| {
                (
                    format!("material:{}", m.name),
                    summary(20, forces[i], steps[i]),
                )
            }));
            v
        };
        let results = |lac: Summary, fixed: Summary, nolstm: Summary, fixed_kl_bl: f64| {
            vec![
                algorithm(
                    "LAC",
                    &[1.0],
                    &family(lac, [13.0, 5.0, 14.0, 3.0], [124.0, 128.0, 127.0, 123.0]),
                ),
                algorithm(
                    "LAC w/ fixed Imp",
                    &[1.0],
                    &family(
                        fixed,
                        [fixed_kl_bl, 22.0, 14.0, 9.0],
                        [200.0, 200.0, 201.0, 127.0],
                    ),
                ),
                algorithm(
                    "LAC w/o LSTM",
                    &[1.0],
                    &family(nolstm, [14.0, 7.0, 15.0, 8.0], [142.0, 138.0, 147.0, 130.0]),
                ),
            ]
        };
        // The paper's reading: fixed impedance worst on both, w/o LSTM faster but harder.
        let paper = results(
            summary(18, 15.0, 60.0),
            summary(13, 25.0, 80.0),
            summary(14, 20.0, 55.0),
            27.0,
        );
        let claims = claims(&paper, &cfg);
        let fixed = find(&claims, "LAC w/ fixed Imp has the largest");
        assert_eq!(fixed.verdict, Verdict::Holds);
        assert!(
            fixed
                .ours
                .contains("15.0 / 25.0 / 20.0; steps: 60.0 / 80.0 / 55.0")
        );
        assert_eq!(fixed.evidence.0.len(), 4, "force and steps against both");
        assert_eq!(resolution(&fixed.evidence.0), Some(Resolution::Holds));
        assert_eq!(find(&claims, "LAC better balances").verdict, Verdict::Holds);
        let fewest = find(&claims, "LAC needs the fewest");
        assert_eq!(fewest.verdict, Verdict::Holds);
        assert_eq!(fewest.evidence.0.len(), 8);
        assert_eq!(resolution(&fewest.evidence.0), Some(Resolution::Holds));
        let damping = find(&claims, "All three algorithms press harder");
        assert_eq!(damping.verdict, Verdict::Holds);
        assert_eq!(damping.evidence.0.len(), 6, "3 algorithms x 2 stiffnesses");
        assert!(
            damping.ours.contains("LAC kl +8.0, ks +11.0"),
            "{}",
            damping.ours
        );

        // An ablation both gentler and faster breaks the balance; fixed impedance no longer
        // the slowest breaks the other; fixed impedance gentler with large damping at kl
        // breaks the damping ordering; a material LAC is slower in breaks the steps one.
        let mut worse = results(
            summary(18, 15.0, 60.0),
            summary(13, 25.0, 50.0),
            summary(14, 14.0, 55.0),
            21.0,
        );
        worse[0].scenarios[1].pooled.steps_mean = Some(150.0);
        let claims = super::claims(&worse, &cfg);
        assert_eq!(
            find(&claims, "LAC w/ fixed Imp has the largest").verdict,
            Verdict::DoesNotHold
        );
        assert_eq!(
            find(&claims, "LAC better balances").verdict,
            Verdict::DoesNotHold
        );
        assert_eq!(
            find(&claims, "LAC needs the fewest").verdict,
            Verdict::DoesNotHold
        );
        assert_eq!(
            find(&claims, "All three algorithms press harder").verdict,
            Verdict::DoesNotHold
        );

        // An ablation that never succeeds did not complete: it is the slowest, and the
        // intervals leave out the steps they cannot compare.
        let mut none = results(
            summary(18, 15.0, 60.0),
            summary(0, 25.0, 80.0),
            summary(14, 20.0, 55.0),
            27.0,
        );
        none[1].scenarios[0].pooled.steps_mean = None;
        none[1].scenarios[0].pooled.steps_std = None;
        let claims = super::claims(&none, &cfg);
        let fixed = find(&claims, "LAC w/ fixed Imp has the largest");
        assert_eq!(fixed.verdict, Verdict::Holds);
        assert_eq!(fixed.evidence.0.len(), 2, "the forces only");
        assert!(
            fixed.ours.contains("steps: 60.0 / - / 55.0"),
            "{}",
            fixed.ours
        );
    }

    #[test]
    fn intervals_settle_a_claim_only_when_they_clear_its_threshold() {
        let force = |mean: f64, std: f64| Summary {
            trials: 60,
            successes: 50,
            max_force_std: std,
            ..summary(20, mean, 40.0)
        };
        // The corners family's hole-error forces: 17.6 ± 4.4 N against 17.0 ± 5.4 N over 60
        // trials each is a difference of +0.6 N that the trials cannot place on either side.
        let tie = force_evidence("w/o LSTM", &force(17.6, 4.4), &force(17.0, 5.4)).expect("n");
        assert_eq!(tie.settles(), None);
        assert!(
            tie.render().starts_with("w/o LSTM +0.6 N [-"),
            "{}",
            tie.render()
        );
        let below = force_evidence("w/ fixed Imp", &force(10.0, 2.0), &force(20.0, 2.0));
        let above = force_evidence("w/ fixed Imp", &force(30.0, 2.0), &force(20.0, 2.0));
        let (below, above) = (below.expect("n"), above.expect("n"));
        assert_eq!(
            (below.settles(), above.settles()),
            (Some(true), Some(false))
        );
        assert_eq!(
            resolution(std::slice::from_ref(&below)),
            Some(Resolution::Holds)
        );
        assert_eq!(
            resolution(&[below.clone(), tie.clone()]),
            Some(Resolution::NotResolved)
        );
        assert_eq!(
            resolution(&[tie.clone(), above]),
            Some(Resolution::DoesNotHold)
        );
        assert_eq!(resolution(&[]), None);
        let claim = Claim {
            section: "V.B, hole error",
            recipe: None,
            claim: "LAC's maximum contact force is lower than the ablations'.".into(),
            ours: String::new(),
            verdict: Verdict::DoesNotHold,
            evidence: Intervals(vec![below, tie]),
        };
        let cell = evidence_cell(&claim);
        assert!(
            cell.starts_with("w/ fixed Imp -10.0 N [-10.7, -9.3], w/o LSTM"),
            "{cell}"
        );
        assert!(
            cell.ends_with("; not resolved (1 of 2 for the claim, 0 against)"),
            "{cell}"
        );
        // A rate: 60 of 60 clears 90 %, 53 of 60 does not, 40 of 60 falls below it.
        let rate = |k| {
            let of_60 = Summary {
                trials: 60,
                successes: k,
                ..summary(0, 10.0, 40.0)
            };
            rate_evidence("LAC", &of_60, 0.9).expect("trials")
        };
        assert_eq!(rate(60).settles(), Some(true));
        assert_eq!(rate(53).settles(), None);
        assert_eq!(rate(40).settles(), Some(false));
        assert_eq!(rate(53).render(), "LAC 88.3 % [77.8, 94.2]");
        // A difference of rates in percentage points: 18 against 13 of 20 is not resolved.
        let d = success_evidence(
            "w/ fixed Imp",
            &summary(18, 1.0, 1.0),
            &summary(13, 1.0, 1.0),
        );
        let d = d.expect("trials");
        assert_eq!(d.settles(), None);
        assert!(
            d.render().starts_with("w/ fixed Imp +25.0 pp ["),
            "{}",
            d.render()
        );
    }

    #[test]
    fn each_recipe_is_judged_on_its_own_lac_and_ablations() {
        let cfg = config();
        let material_runs = |successes: usize, force: f64| -> Vec<(String, Summary)> {
            cfg.sim
                .materials
                .iter()
                .map(|m| {
                    (
                        format!("material:{}", m.name),
                        summary(successes, force, 60.0),
                    )
                })
                .collect()
        };
        let evaluated = |name: &'static str, hole: usize, force: f64| {
            let mut s = vec![
                ("nominal".to_owned(), summary(20, force, 50.0)),
                ("hole-error".to_owned(), summary(hole, force, 70.0)),
            ];
            s.extend(material_runs(20, force));
            algorithm(name, &[1.0, 2.0], &s)
        };
        let [recipe_lac, recipe_fixed, recipe_nolstm] = FAMILIES[1].names;
        // The paper's LAC fails its hole-error test; the recipe's LAC passes, at a lower force
        // than the recipe's ablations.
        let results = vec![
            evaluated("LAC", 10, 40.0),
            evaluated("LAC w/ fixed Imp", 15, 30.0),
            evaluated("LAC w/o LSTM", 12, 35.0),
            evaluated(recipe_lac, 19, 20.0),
            evaluated(recipe_fixed, 17, 25.0),
            evaluated(recipe_nolstm, 16, 30.0),
        ];
        // The corners recipe's LAC passes too, but one of its ablations presses less; the
        // force-priced recipe's LAC presses least but fails as often as its fixed impedance.
        let [corners_lac, corners_fixed, corners_nolstm] = FAMILIES[2].names;
        let [force_lac, force_fixed, force_nolstm] = FAMILIES[3].names;
        let results: Vec<AlgorithmResult> = results
            .into_iter()
            .chain([
                evaluated(corners_lac, 19, 30.0),
                evaluated(corners_fixed, 18, 25.0),
                evaluated(corners_nolstm, 15, 35.0),
                evaluated(force_lac, 18, 10.0),
                evaluated(force_fixed, 18, 25.0),
                evaluated(force_nolstm, 16, 20.0),
            ])
            .collect();
        let claims = claims(&results, &cfg);
        let of = |recipe: Option<&str>, start: &str| -> Verdict {
            claims
                .iter()
                .find(|c| c.recipe == recipe && c.claim.starts_with(start))
                .unwrap_or_else(|| panic!("no claim {start:?} for {recipe:?}"))
                .verdict
                .clone()
        };
        let recipe = FAMILIES[1].recipe;
        for start in ["LAC succeeds in at least 18", "LAC's maximum contact"] {
            assert_eq!(of(None, start), Verdict::DoesNotHold, "{start}");
            assert_eq!(of(recipe, start), Verdict::Holds, "{start}");
        }
        assert_eq!(of(recipe, "LAC completes"), Verdict::Holds);
        assert_eq!(of(recipe, "LAC has the lowest"), Verdict::Holds);
        let corners = FAMILIES[2].recipe;
        assert_eq!(of(corners, "LAC succeeds in at least 18"), Verdict::Holds);
        assert_eq!(of(corners, "LAC succeeds most often"), Verdict::Holds);
        assert_eq!(of(corners, "LAC's maximum contact"), Verdict::DoesNotHold);
        let force = FAMILIES[3].recipe;
        assert_eq!(of(force, "LAC succeeds in at least 18"), Verdict::Holds);
        assert_eq!(of(force, "LAC succeeds most often"), Verdict::DoesNotHold);
        assert_eq!(of(force, "LAC's maximum contact"), Verdict::Holds);
        // The training claims are the paper's five algorithms' alone.
        assert!(
            claims
                .iter()
                .filter(|c| c.recipe.is_some())
                .all(|c| !c.section.contains("Fig. 6"))
        );

        // Without the recipe's ablations its comparisons say what is missing.
        let lac_only: Vec<AlgorithmResult> = results
            .into_iter()
            .filter(|a| ![recipe_fixed, recipe_nolstm, corners_nolstm].contains(&a.name))
            .collect();
        let claims = super::claims(&lac_only, &cfg);
        let missing = claims
            .iter()
            .find(|c| c.recipe == recipe && c.claim.starts_with("LAC's maximum contact"))
            .expect("the recipe's force claim");
        assert!(
            matches!(&missing.verdict, Verdict::Untested(w) if w.contains(recipe_fixed)),
            "{missing:?}"
        );
        let missing = claims
            .iter()
            .find(|c| c.recipe == corners && c.claim.starts_with("LAC's maximum contact"))
            .expect("the corners recipe's force claim");
        assert!(
            matches!(&missing.verdict,
                Verdict::Untested(w) if w.contains(corners_nolstm) && !w.contains(corners_fixed)),
            "{missing:?}"
        );
    }

    #[test]
    fn failures_say_how_the_trials_ended() {
        let mut o = summary(5, 50.0, 40.0).outcomes;
        o.force_limit = 12;
        o.time_limit = 3;
        assert_eq!(failures(&o), "12 at F_max, 3 time limit");
        assert_eq!(failures(&summary(20, 5.0, 40.0).outcomes), "-");
    }

    #[test]
    fn the_paper_tables_are_keyed_by_the_shipped_material_names() {
        let cfg = config();
        let names: Vec<&str> = cfg.sim.materials.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["kl_bl", "kl_bs", "ks_bl", "ks_bs"]);
        assert_eq!(paper_material("LAC", "ks_bs"), Some((3.260, Some(123.0))));
        assert_eq!(
            paper_material("LAC w/ fixed Imp", "kl_bl"),
            Some((27.366, None))
        );
        assert_eq!(paper_material("TD3", "kl_bl"), None);
        assert_eq!(paper_hole_successes("LAC w/o LSTM"), Some(14));
    }
}
