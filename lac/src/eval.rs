//! `lac eval`: runs a policy (the scripted baseline, or a trained checkpoint on its mean action)
//! for a fixed set of seeded episodes in a test scenario, on all cores, and reports successes,
//! maximum contact force and assembly steps.

use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use actor::env::{EnvParams, MountChoice, PegInHoleEnv, Scenario};
use actor::scripted::ScriptedPolicy;
use anyhow::{Context, Result, bail};
use controller::task::{Env, Outcome};
use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::{EvalArgs, EvalPolicy, EvalScenario};

/// What acts in an evaluation: the scripted baseline or a trained actor (mean action).
#[derive(Debug, Clone)]
enum Agent {
    Scripted(ScriptedPolicy),
    Trained(Box<learner::Policy>),
}

impl Agent {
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
struct Episode {
    outcome: Outcome,
    max_force: f64,
    steps: usize,
}

/// Mean and population standard deviation, or `None` for no samples.
fn mean_std(xs: &[f64]) -> Option<(f64, f64)> {
    if xs.is_empty() {
        return None;
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    Some((mean, var.sqrt()))
}

/// Runs `lac eval`.
pub fn run(args: &EvalArgs, config: Option<&std::path::Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let scenario = match &args.scenario {
        EvalScenario::Nominal => Scenario::NOMINAL,
        EvalScenario::HoleError => Scenario {
            hole_error: true,
            mount: MountChoice::Default,
        },
        EvalScenario::Materials => Scenario {
            hole_error: false,
            mount: MountChoice::AnyMaterial,
        },
    };
    let mut scenarios = vec![(args.scenario.name().to_owned(), scenario)];
    if let EvalScenario::Materials = args.scenario {
        // One line per material, as the paper's Tables II and III.
        scenarios = cfg
            .sim
            .materials
            .iter()
            .enumerate()
            .map(|(i, m)| {
                (
                    format!("material:{}", m.name),
                    Scenario {
                        hole_error: false,
                        mount: MountChoice::Material(i),
                    },
                )
            })
            .collect();
    }
    let (policy, policy_name) = match (&args.checkpoint, args.policy) {
        (Some(path), _) => (
            Agent::Trained(Box::new(learner::Policy::load(path).with_context(
                || format!("cannot load the policy in {}", path.display()),
            )?)),
            path.display().to_string(),
        ),
        (None, Some(p @ EvalPolicy::Scripted)) => (
            Agent::Scripted(ScriptedPolicy::from_config(&cfg)),
            p.name().to_owned(),
        ),
        (None, None) => bail!("say what to evaluate: --policy scripted or --checkpoint FILE"),
    };
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let mut reports = Vec::new();
    for (name, scenario) in scenarios {
        let params = EnvParams::from_config(&cfg, scenario);
        let started = Instant::now();
        if let Agent::Trained(p) = &policy {
            let (want, have) = (p.spaces(), PegInHoleEnv::new(params.clone()).spaces());
            if want != have {
                bail!(
                    "the checkpoint's policy was trained for {want:?}, this config's task has \
                     {have:?} (pass the config it was trained with)"
                );
            }
        }
        let episodes = run_episodes(&params, &policy, args, threads, &name)?;
        reports.push(report(
            &name,
            &policy_name,
            args,
            &episodes,
            started.elapsed().as_secs_f64(),
        ));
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

/// Runs the episodes with seeds `args.seed + i` on `threads` workers, each with its own
/// environment. Results come back in seed order, whatever the scheduling.
fn run_episodes(
    params: &EnvParams,
    policy: &Agent,
    args: &EvalArgs,
    threads: usize,
    name: &str,
) -> Result<Vec<Episode>> {
    let bar = ProgressBar::new(args.episodes as u64).with_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} episodes, {elapsed}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(name.to_owned());
    let next = AtomicUsize::new(0);
    let results = Mutex::new(vec![None; args.episodes]);
    std::thread::scope(|s| -> Result<()> {
        let workers: Vec<_> = (0..threads.min(args.episodes))
            .map(|_| {
                s.spawn(|| -> Result<()> {
                    let mut env = PegInHoleEnv::new(params.clone());
                    let mut agent = policy.clone();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= args.episodes {
                            return Ok(());
                        }
                        let seed = args.seed + i as u64;
                        let episode = run_episode(&mut env, &mut agent, seed)
                            .with_context(|| format!("episode with seed {seed}"))?;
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

fn run_episode(env: &mut PegInHoleEnv, agent: &mut Agent, seed: u64) -> Result<Episode> {
    let mut obs = env.reset(seed)?;
    let mut max_force: f64 = 0.0;
    let mut steps = 0;
    let mut action = Vec::new();
    loop {
        agent.act(&obs, &mut action)?;
        let (next, info) = env.step(&action)?;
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

fn report(
    name: &str,
    policy: &str,
    args: &EvalArgs,
    episodes: &[Episode],
    wall_s: f64,
) -> serde_json::Value {
    let successes: Vec<&Episode> = episodes
        .iter()
        .filter(|e| e.outcome == Outcome::Success)
        .collect();
    let forces: Vec<f64> = episodes.iter().map(|e| e.max_force).collect();
    let steps: Vec<f64> = successes.iter().map(|e| e.steps as f64).collect();
    let count = |o: Outcome| episodes.iter().filter(|e| e.outcome == o).count();
    let (fm, fs) = mean_std(&forces).unwrap_or((f64::NAN, f64::NAN));
    let steps_stats = mean_std(&steps);
    serde_json::json!({
        "policy": policy,
        "scenario": name,
        "trials": episodes.len(),
        "successes": successes.len(),
        "max_force_mean": fm,
        "max_force_std": fs,
        "steps_mean": steps_stats.map(|s| s.0),
        "steps_std": steps_stats.map(|s| s.1),
        "outcomes": {
            "success": count(Outcome::Success),
            "force_limit": count(Outcome::ForceLimit),
            "chain_violated": count(Outcome::ChainViolated),
            "unreachable": count(Outcome::Unreachable),
            "time_limit": count(Outcome::TimeLimit),
        },
        "first_seed": args.seed,
        "wall_s": wall_s,
    })
}
