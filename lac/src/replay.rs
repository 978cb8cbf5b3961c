//! `lac replay FILE.mcap`: reads and checks a recording (`lac-record`: every checksum, every
//! message against its schema), prints its summary, then re-simulates the episode from its
//! recorded actions (the environment rebuilt from the recorded config, scenario and seed; a
//! training episode's scenario `train` is the training environment) and
//! confirms that every step comes out bitwise the same: the observations, rewards, forces,
//! depths and the outcome. Exit 0 when it does, 3 when it differs, 1 on an error.

use std::process::ExitCode;

use actor::env::{EnvParams, PegInHoleEnv};
use anyhow::{Context, Result};
use controller::task::{Env, Outcome};
use lac_record::Recording;

use crate::cli::ReplayArgs;
use crate::train_record::TRAIN_SCENARIO;
use crate::{eval, print};

/// The scenario `lac bridge` records its episodes under.
pub(crate) const BRIDGE_SCENARIO: &str = "bridge";

/// Why a bridge recording is not re-simulated.
const NOT_SIMULATED: &str = "a `lac bridge` recording of two arms, not of the simulation (the hole is where the arms \
     found it, not where a seed put it)";

/// The exit code of a replay that differs from its recording.
const DIFFERS: u8 = 3;

/// Runs `lac replay`.
pub fn run(args: &ReplayArgs) -> Result<ExitCode> {
    let file = &args.file;
    let rec = lac_record::read_file(file).with_context(|| format!("{}", file.display()))?;
    let bytes = std::fs::metadata(file).map_or(0, |m| m.len());
    // A bridge recording is of arms (real or emulated), not of the simulation: there is
    // nothing to re-simulate it against.
    let on_arms = rec.meta.scenario == BRIDGE_SCENARIO;
    let difference = if on_arms {
        None
    } else {
        resimulate(&rec).with_context(|| {
            format!(
                "cannot re-simulate {} (seed {}, scenario {})",
                file.display(),
                rec.meta.seed,
                rec.meta.scenario
            )
        })?
    };
    let s = &rec.summary;
    let outcome = lac_record::outcome_name(s.outcome);
    let duration = rec.time_range_s.1 - rec.time_range_s.0;
    if args.json {
        let channels: serde_json::Map<String, serde_json::Value> = rec
            .channels
            .iter()
            .map(|c| {
                (
                    c.topic.clone(),
                    serde_json::json!({ "schema": c.schema, "messages": c.messages }),
                )
            })
            .collect();
        let json = serde_json::json!({
            "file": file.display().to_string(),
            "bytes": bytes,
            "seed": rec.meta.seed,
            "scenario": rec.meta.scenario,
            "policy": rec.meta.policy,
            "policy_version": rec.meta.policy_version,
            "git_commit": rec.meta.git_commit,
            "software": rec.meta.software,
            "outcome": outcome,
            "success": s.outcome == Outcome::Success,
            "steps": s.steps,
            "low_level_samples": s.low_level_samples,
            "max_force": s.max_force,
            "total_reward": s.total_reward,
            "duration_s": duration,
            "messages": rec.messages,
            "channels": channels,
            "replay": if on_arms {
                serde_json::json!({ "simulated": false, "reason": NOT_SIMULATED })
            } else {
                serde_json::json!({ "simulated": true, "same": difference.is_none(), "difference": difference })
            },
        });
        print(format_args!("{json}"))?;
    } else {
        print(format_args!(
            "recording  {} ({:.1} kB)",
            file.display(),
            bytes as f64 / 1e3
        ))?;
        print(format_args!(
            "episode    seed {}, scenario {}, policy {} ({}), commit {}, {}",
            rec.meta.seed,
            rec.meta.scenario,
            rec.meta.policy,
            rec.meta.policy_version,
            rec.meta.git_commit,
            rec.meta.software
        ))?;
        print(format_args!(
            "result     {outcome} (success: {}) after {} steps, max force {:.2} N, total reward \
             {:.3}",
            s.outcome == Outcome::Success,
            s.steps,
            s.max_force,
            s.total_reward
        ))?;
        print(format_args!(
            "duration   {duration:.3} s, {} low-level samples",
            s.low_level_samples
        ))?;
        print(format_args!(
            "channels   {}, {} messages, every one valid against its schema",
            rec.channels.len(),
            rec.messages
        ))?;
        for c in &rec.channels {
            print(format_args!(
                "  {:<18} {:<24} {:>8}",
                c.topic, c.schema, c.messages
            ))?;
        }
        match &difference {
            None if on_arms => print(format_args!("replay     not re-simulated: {NOT_SIMULATED}"))?,
            None => print(format_args!(
                "replay     same: {} steps bitwise equal, {outcome}",
                s.steps
            ))?,
            Some(d) => print(format_args!("replay     DIFFERS: {d}"))?,
        }
    }
    Ok(match difference {
        None => ExitCode::SUCCESS,
        Some(_) => ExitCode::from(DIFFERS),
    })
}

/// Re-simulates `rec` from its actions; the first difference from the recording, if any.
fn resimulate(rec: &Recording) -> Result<Option<String>> {
    let cfg = lac_wire::config::from_str(&rec.meta.config_toml, "the recorded config")?;
    // A training episode ran in the training environment (its hole error and mount draws).
    let params = if rec.meta.scenario == TRAIN_SCENARIO {
        EnvParams::training(&cfg)
    } else {
        EnvParams::from_config(&cfg, eval::scenario_named(&cfg, &rec.meta.scenario)?)
    };
    let mut env = PegInHoleEnv::new(params);
    let mut obs = env.reset(rec.meta.seed)?;
    for (i, step) in rec.steps.iter().enumerate() {
        let recorded = &step.observation;
        for (what, a, b) in [
            ("motion state", &recorded.motion, &obs.motion),
            ("force history", &recorded.forces, &obs.forces),
        ] {
            if let Some(d) = first_difference(a, b) {
                return Ok(Some(format!("step {i}: the observation's {what} {d}")));
            }
        }
        let (next, info) = match env.step(&step.action) {
            Ok(out) => out,
            Err(err) => {
                return Ok(Some(format!(
                    "step {i}: the environment refused the recorded action: {err}"
                )));
            }
        };
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
        let checks = [
            ("reward", same(step.reward, info.reward)),
            ("maximum force", same(step.max_force, info.max_force)),
            ("depth", same(step.depth, info.depth)),
            ("outcome", step.outcome == info.outcome),
            ("terminated", step.terminated == info.terminated),
            ("truncated", step.truncated == info.truncated),
            ("clipped count", step.clipped == info.clipped),
        ];
        if let Some((what, _)) = checks.iter().find(|(_, ok)| !ok) {
            return Ok(Some(format!(
                "step {i}: the {what} differs (recorded: reward {}, max force {}, depth {}, {}; \
                 replayed: reward {}, max force {}, depth {}, {})",
                step.reward,
                step.max_force,
                step.depth,
                lac_record::outcome_name(step.outcome),
                info.reward,
                info.max_force,
                info.depth,
                lac_record::outcome_name(info.outcome)
            )));
        }
        obs = next;
    }
    Ok(None)
}

/// Where `replayed` first differs from `recorded`, bit for bit.
fn first_difference(recorded: &[f64], replayed: &[f64]) -> Option<String> {
    if recorded.len() != replayed.len() {
        return Some(format!(
            "has {} entries recorded, {} replayed",
            recorded.len(),
            replayed.len()
        ));
    }
    recorded
        .iter()
        .zip(replayed)
        .position(|(a, b)| a.to_bits() != b.to_bits())
        .map(|j| {
            format!(
                "differs at entry {j}: recorded {}, replayed {}",
                recorded[j], replayed[j]
            )
        })
}
