//! `lac eval`: runs a policy (the scripted baseline, or a trained checkpoint on its mean action)
//! for a fixed set of seeded episodes in a test scenario, on all cores, and reports successes,
//! maximum contact force and assembly steps; with `--record DIR`, writes every episode to
//! `DIR/<scenario>-<seed>.mcap` (`lac-record`), the environment tracing its low-level samples.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use actor::env::{EnvParams, LowLevelSample, MountChoice, PegInHoleEnv, Scenario};
use actor::scripted::ScriptedPolicy;
use anyhow::{Context, Result, bail};
use controller::task::{Env, Outcome};
use indicatif::{ProgressBar, ProgressStyle};
use lac_record::{
    DualArmScene, EpisodeMeta, EpisodeWriter, HighLevel, HoleShape, LowLevel, PegShape,
};
use lac_wire::config::Config;

use crate::cli::{EvalArgs, EvalPolicy, EvalScenario};

/// What acts in an evaluation: the scripted baseline or a trained actor (mean action).
#[derive(Debug, Clone)]
pub(crate) enum Agent {
    /// The PD planner with fixed impedance.
    Scripted(ScriptedPolicy),
    /// A trained actor on its mean action.
    Trained(Box<learner::Policy>),
}

impl Agent {
    /// The actor of the learner checkpoint at `path`.
    pub(crate) fn trained(path: &Path) -> Result<Self> {
        Ok(Agent::Trained(Box::new(
            learner::Policy::load(path)
                .with_context(|| format!("cannot load the policy in {}", path.display()))?,
        )))
    }

    /// Fails, naming both, unless this agent acts on the observations and actions of `params`'
    /// task.
    pub(crate) fn check_fits(&self, params: &EnvParams) -> Result<()> {
        if let Agent::Trained(p) = self {
            let (want, have) = (p.spaces(), PegInHoleEnv::new(params.clone()).spaces());
            if want != have {
                bail!(
                    "the checkpoint's policy was trained for {want:?}, this config's task has \
                     {have:?} (pass the config it was trained with)"
                );
            }
        }
        Ok(())
    }

    fn act(&mut self, obs: &controller::task::Observation, out: &mut Vec<f64>) -> Result<()> {
        match self {
            Agent::Scripted(p) => {
                out.clear();
                out.extend_from_slice(p.act(obs));
            }
            Agent::Trained(p) => {
                out.resize(p.spaces().action_dim, 0.0);
                p.act(&obs.motion, &obs.forces, out)?;
            }
        }
        Ok(())
    }
}
use crate::{config_file, print};

/// One episode's result.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Episode {
    /// How it ended.
    pub outcome: Outcome,
    /// The largest contact force of any step, N.
    pub max_force: f64,
    /// High-level steps taken.
    pub steps: usize,
}

/// Which episodes to run and on how many threads.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Plan {
    /// Episodes; episode i has seed `first_seed + i`.
    pub episodes: usize,
    /// The first episode's seed.
    pub first_seed: u64,
    /// Worker threads.
    pub threads: usize,
}

/// Mean and population standard deviation, or `None` for no samples.
pub(crate) fn mean_std(xs: &[f64]) -> Option<(f64, f64)> {
    if xs.is_empty() {
        return None;
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    Some((mean, var.sqrt()))
}

/// The scenarios `scenario` stands for, each with its name in reports and recordings: one, or
/// one per material (`material:<name>`, with the hole error `material:<name>+hole-error`).
pub(crate) fn scenarios(cfg: &Config, scenario: EvalScenario) -> Vec<(String, Scenario)> {
    let materials = |hole_error: bool| -> Vec<(String, Scenario)> {
        let suffix = if hole_error { "+hole-error" } else { "" };
        cfg.sim
            .materials
            .iter()
            .enumerate()
            .map(|(i, m)| {
                (
                    format!("material:{}{suffix}", m.name),
                    Scenario {
                        hole_error,
                        mount: MountChoice::Material(i),
                    },
                )
            })
            .collect()
    };
    match scenario {
        EvalScenario::Nominal => vec![(scenario.name().to_owned(), Scenario::NOMINAL)],
        EvalScenario::HoleError => vec![(
            scenario.name().to_owned(),
            Scenario {
                hole_error: true,
                mount: MountChoice::Default,
            },
        )],
        // One line per material, as the paper's Tables II and III.
        EvalScenario::Materials => materials(false),
        EvalScenario::MaterialsHoleError => materials(true),
    }
}

/// The scenario a report or recording names (`nominal`, `hole-error`, `material:<name>`,
/// `material:<name>+hole-error`).
pub(crate) fn scenario_named(cfg: &Config, name: &str) -> Result<Scenario> {
    [
        EvalScenario::Nominal,
        EvalScenario::HoleError,
        EvalScenario::Materials,
        EvalScenario::MaterialsHoleError,
    ]
    .into_iter()
    .flat_map(|s| scenarios(cfg, s))
    .find(|(n, _)| n == name)
    .map(|(_, s)| s)
    .with_context(|| format!("no scenario {name:?} in this config"))
}

/// Runs `lac eval`.
pub fn run(args: &EvalArgs, config: Option<&std::path::Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let (policy, policy_name) = match (&args.checkpoint, args.policy) {
        (Some(path), _) => (Agent::trained(path)?, path.display().to_string()),
        (None, Some(p @ EvalPolicy::Scripted)) => (
            Agent::Scripted(ScriptedPolicy::from_config(&cfg)),
            p.name().to_owned(),
        ),
        (None, None) => bail!("say what to evaluate: --policy scripted or --checkpoint FILE"),
    };
    let plan = Plan {
        episodes: args.episodes,
        first_seed: args.seed,
        threads: args.threads.unwrap_or_else(all_cores),
    };
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let record = match &args.record {
        Some(dir) => Some(Record::new(dir, &path, &cfg, args, &policy_name)?),
        None => None,
    };
    let mut reports = Vec::new();
    for (name, scenario) in scenarios(&cfg, args.scenario) {
        let params = EnvParams::from_config(&cfg, scenario);
        let started = Instant::now();
        policy.check_fits(&params)?;
        let episodes = run_episodes(&params, &policy, plan, &name, record.as_ref())?;
        let mut json = serde_json::json!({ "policy": policy_name, "scenario": name });
        let fields = json.as_object_mut().expect("an object");
        if let serde_json::Value::Object(summary) = serde_json::to_value(Summary::of(&episodes))? {
            fields.extend(summary);
        }
        fields.insert("first_seed".into(), args.seed.into());
        fields.insert("wall_s".into(), started.elapsed().as_secs_f64().into());
        if args.per_episode {
            fields.insert("episodes".into(), per_episode(&episodes, args.seed));
        }
        reports.push(json);
    }
    let json = if reports.len() == 1 {
        reports.pop().expect("one report")
    } else {
        serde_json::json!({ "policy": policy_name, "scenarios": reports })
    };
    if args.json {
        print(format_args!("{json}"))?;
    } else {
        print(format_args!("{}", serde_json::to_string_pretty(&json)?))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `--per-episode`: each episode's seed (`first_seed + i`), outcome, steps and maximum force, so
/// a failure can be rerun alone (`--seed S --episodes 1 --record DIR`).
fn per_episode(episodes: &[Episode], first_seed: u64) -> serde_json::Value {
    episodes
        .iter()
        .zip(first_seed..)
        .map(|(e, seed)| {
            serde_json::json!({
                "seed": seed,
                "outcome": lac_record::outcome_name(e.outcome),
                "steps": e.steps,
                "max_force": e.max_force,
            })
        })
        .collect()
}

/// Where and with what metadata `--record` writes each episode.
#[derive(Debug, Clone)]
pub(crate) struct Record {
    dir: PathBuf,
    /// The metadata every episode shares (its seed and scenario are set per episode).
    meta: EpisodeMeta,
}

impl Record {
    fn new(dir: &Path, config: &Path, cfg: &Config, args: &EvalArgs, policy: &str) -> Result<Self> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the recording folder {}", dir.display()))?;
        let policy_version = match &args.checkpoint {
            Some(path) => {
                let bytes = std::fs::read(path)
                    .with_context(|| format!("cannot read {}", path.display()))?;
                let hash: String = lac_wire::msg::sha256(&bytes)
                    .iter()
                    .map(|b| format!("{b:02x}"))
                    .collect();
                format!("sha256:{hash}")
            }
            None => policy.to_owned(),
        };
        Ok(Self {
            dir: dir.to_owned(),
            meta: EpisodeMeta {
                config_toml: config_text(config, cfg)?,
                seed: 0,
                scenario: String::new(),
                policy: policy.to_owned(),
                policy_version,
                git_commit: env!("LAC_GIT_COMMIT").to_owned(),
                software: concat!("lac ", env!("CARGO_PKG_VERSION")).to_owned(),
            },
        })
    }

    /// The file of the episode with `seed` in `scenario` (a `:` in its name becomes `-`).
    fn path(&self, scenario: &str, seed: u64) -> PathBuf {
        self.dir
            .join(format!("{}-{seed}.mcap", scenario.replace(':', "-")))
    }
}

/// The config at `path` as TOML text complete in itself: the file as it is, or with its
/// `extends` chain laid out by `lac_wire::config::resolved_text`. Checked: the text parses to
/// exactly `cfg`, so a replay rebuilds the very environment that ran.
pub(crate) fn config_text(path: &Path, cfg: &Config) -> Result<String> {
    let raw =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let text = if raw.lines().any(|l| l.trim_start().starts_with("extends")) {
        lac_wire::config::resolved_text(path)?
    } else {
        raw
    };
    let reparsed = lac_wire::config::from_str(&text, &path.display().to_string())?;
    if reparsed != *cfg {
        bail!(
            "the config {} does not reproduce itself as one TOML text: cannot record it",
            path.display()
        );
    }
    Ok(text)
}

/// The scene Foxglove draws for episodes of `params`.
pub(crate) fn scene(params: &EnvParams) -> DualArmScene {
    let s = &params.scene;
    DualArmScene {
        chain: s.layout.chain(),
        // A UR5e's links are about 90 mm across (the simulation's inertia uses 45 mm).
        link_radius: 0.045,
        peg: PegShape {
            radius: s.peg.radius,
            length: s.peg.length,
        },
        hole: HoleShape {
            bore_radius: s.hole.bore_radius(s.peg.radius),
            depth: s.hole.depth,
            wall: s.hole.wall,
            bottom: s.hole.bottom,
            face: s.hole.face,
            // The simulation's face plates are 10 mm thick.
            face_thickness: 0.01,
            segments: s.hole.segments,
        },
    }
}

/// A traced sample in the recorder's terms.
pub(crate) fn low_level(s: &LowLevelSample) -> LowLevel {
    LowLevel {
        t_s: s.t_s,
        f_env: s.f_env,
        wrist: s.wrist,
        q: s.q,
        tcp: s.tcp,
        object: s.peg,
        hole: s.hole,
        depth: s.depth,
        impedance: s.impedance,
    }
}

/// The machine's cores (1 when it cannot tell).
pub(crate) fn all_cores() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
}

/// Runs `plan`'s episodes on its workers, each with its own environment, under a progress bar
/// named `name`. Results come back in seed order, whatever the scheduling.
pub(crate) fn run_episodes(
    params: &EnvParams,
    policy: &Agent,
    plan: Plan,
    name: &str,
    record: Option<&Record>,
) -> Result<Vec<Episode>> {
    let scene = scene(params);
    let bar = ProgressBar::new(plan.episodes as u64).with_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} episodes, {elapsed}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(name.to_owned());
    let next = AtomicUsize::new(0);
    let results = Mutex::new(vec![None; plan.episodes]);
    std::thread::scope(|s| -> Result<()> {
        let workers: Vec<_> = (0..plan.threads.clamp(1, plan.episodes.max(1)))
            .map(|_| {
                s.spawn(|| -> Result<()> {
                    let mut env = PegInHoleEnv::new(params.clone());
                    env.set_tracing(record.is_some());
                    let mut agent = policy.clone();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= plan.episodes {
                            return Ok(());
                        }
                        let seed = plan.first_seed + i as u64;
                        let mut writer = match record {
                            Some(r) => {
                                let meta = EpisodeMeta {
                                    seed,
                                    scenario: name.to_owned(),
                                    ..r.meta.clone()
                                };
                                Some(EpisodeWriter::create(&r.path(name, seed), &meta, &scene)?)
                            }
                            None => None,
                        };
                        let sink = writer.as_mut().map(|w| w as &mut dyn Sink);
                        let episode = run_episode(&mut env, &mut agent, seed, sink)
                            .with_context(|| format!("episode with seed {seed}"))?;
                        if let Some(w) = writer {
                            w.finish()?;
                        }
                        tracing::debug!(seed, ?episode, "episode done");
                        results.lock().expect("no worker panicked")[i] = Some(episode);
                        bar.inc(1);
                    }
                })
            })
            .collect();
        for w in workers {
            w.join().expect("worker panicked")?;
        }
        Ok(())
    })?;
    bar.finish_and_clear();
    Ok(results
        .into_inner()
        .expect("no worker panicked")
        .into_iter()
        .map(|e| e.expect("every episode ran"))
        .collect())
}

/// Where an episode's samples and steps go as it runs: a recording, or a trace in memory.
pub(crate) trait Sink {
    /// One low-level sample, in time order.
    fn low_level(&mut self, s: &LowLevelSample) -> Result<()>;
    /// One high-level step, after its low-level samples.
    fn high_level(&mut self, h: &HighLevel<'_>) -> Result<()>;
}

impl<W: std::io::Write + std::io::Seek> Sink for EpisodeWriter<W> {
    fn low_level(&mut self, s: &LowLevelSample) -> Result<()> {
        Ok(EpisodeWriter::low_level(self, &low_level(s))?)
    }

    fn high_level(&mut self, h: &HighLevel<'_>) -> Result<()> {
        Ok(EpisodeWriter::high_level(self, h)?)
    }
}

/// One episode; with a sink, every step and low-level sample handed to it (the environment
/// must be tracing).
pub(crate) fn run_episode(
    env: &mut PegInHoleEnv,
    agent: &mut Agent,
    seed: u64,
    mut sink: Option<&mut dyn Sink>,
) -> Result<Episode> {
    let mut obs = env.reset(seed)?;
    let mut t = 0.0;
    if let Some(w) = &mut sink {
        for s in env.trace() {
            w.low_level(s)?;
            t = s.t_s;
        }
    }
    let mut max_force: f64 = 0.0;
    let mut steps = 0;
    let mut action = Vec::new();
    loop {
        agent.act(&obs, &mut action)?;
        let (next, info) = env.step(&action)?;
        if let Some(w) = &mut sink {
            let t_start_s = t;
            for s in env.trace() {
                w.low_level(s)?;
                t = s.t_s;
            }
            w.high_level(&HighLevel::of_step(
                steps,
                (t_start_s, t),
                &obs,
                &action,
                &info,
            ))?;
        }
        steps += 1;
        max_force = max_force.max(info.max_force);
        if info.terminated || info.truncated {
            return Ok(Episode {
                outcome: info.outcome,
                max_force,
                steps,
            });
        }
        obs = next;
    }
}

/// Outcome counts of a set of episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub(crate) struct Outcomes {
    pub success: usize,
    pub force_limit: usize,
    pub chain_violated: usize,
    pub unreachable: usize,
    pub time_limit: usize,
}

/// What `lac eval` reports of a set of episodes: successes, the maximum contact force over all
/// of them and the assembly steps of the successful ones, mean and population std.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct Summary {
    pub trials: usize,
    pub successes: usize,
    pub max_force_mean: f64,
    pub max_force_std: f64,
    pub steps_mean: Option<f64>,
    pub steps_std: Option<f64>,
    pub outcomes: Outcomes,
}

impl Summary {
    /// The summary of `episodes` (NaN forces for none).
    pub(crate) fn of(episodes: &[Episode]) -> Self {
        let forces: Vec<f64> = episodes.iter().map(|e| e.max_force).collect();
        let steps: Vec<f64> = episodes
            .iter()
            .filter(|e| e.outcome == Outcome::Success)
            .map(|e| e.steps as f64)
            .collect();
        let count = |o: Outcome| episodes.iter().filter(|e| e.outcome == o).count();
        let (fm, fs) = mean_std(&forces).unwrap_or((f64::NAN, f64::NAN));
        let steps_stats = mean_std(&steps);
        Summary {
            trials: episodes.len(),
            successes: count(Outcome::Success),
            max_force_mean: fm,
            max_force_std: fs,
            steps_mean: steps_stats.map(|s| s.0),
            steps_std: steps_stats.map(|s| s.1),
            outcomes: Outcomes {
                success: count(Outcome::Success),
                force_limit: count(Outcome::ForceLimit),
                chain_violated: count(Outcome::ChainViolated),
                unreachable: count(Outcome::Unreachable),
                time_limit: count(Outcome::TimeLimit),
            },
        }
    }
}
