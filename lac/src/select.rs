//! Checkpoint selection for `lac train --local --select`: from a fraction of the budget on, every
//! evaluation also runs the deterministic policy on a validation set, every test scenario of
//! the config (nominal, hole error, each material) on seeds `lac eval` does not use, and keeps
//! the policy that scored best as `selected.safetensors`, each score a row of `selection.csv`.
//!
//! A score is (the worst scenario's success rate, the mean success rate, the mean return),
//! compared in that order: a policy that fails one material is worse than one that is a little
//! slower everywhere. A tie goes to the later policy, which has trained longer.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use actor::env::{EnvParams, PegInHoleEnv};
use anyhow::{Context, Result, bail};
use lac_wire::config::Config;
use learner::{Policy, evaluate};

use crate::cli::EvalScenario;
use crate::eval::scenarios;

/// The file the selected policy (the actor alone) is written to, in the run directory.
pub const SELECTED_FILE: &str = "selected.safetensors";
/// The file of the validation scores, one row per validation.
pub const SELECTION_CSV: &str = "selection.csv";

/// A validation's score, ordered lexicographically in field order.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
struct Score {
    worst_success: f64,
    mean_success: f64,
    mean_return: f64,
}

/// The validation set and the best score so far.
pub struct Selection {
    envs: Vec<(String, PegInHoleEnv)>,
    episodes: usize,
    seed: u64,
    from_steps: u64,
    dir: PathBuf,
    best: Option<Score>,
    selected_at: Option<u64>,
    csv: std::io::BufWriter<std::fs::File>,
}

impl Selection {
    /// The validation of `cfg`'s test scenarios, `episodes` each from `seed`, from `from_steps`
    /// environment steps on. Resuming, the scores already in `dir`'s `selection.csv` count.
    ///
    /// # Errors
    /// No episodes, or `selection.csv` unreadable or not as this function writes it.
    pub fn new(
        cfg: &Config,
        dir: &Path,
        episodes: usize,
        seed: u64,
        from_steps: u64,
        resuming: bool,
    ) -> Result<Self> {
        if episodes == 0 {
            bail!("--select-episodes must be at least 1");
        }
        let envs: Vec<(String, PegInHoleEnv)> = [
            EvalScenario::Nominal,
            EvalScenario::HoleError,
            EvalScenario::Materials,
        ]
        .into_iter()
        .flat_map(|s| scenarios(cfg, s))
        .map(|(name, s)| (name, PegInHoleEnv::new(EnvParams::from_config(cfg, s))))
        .collect();
        let path = dir.join(SELECTION_CSV);
        let (mut best, mut selected_at) = (None, None);
        // A file without its header (a run stopped before its first validation) starts over.
        let existing = resuming && std::fs::metadata(&path).is_ok_and(|m| m.len() > 0);
        if existing {
            for (steps, score) in read_scores(&path)? {
                if best.is_none_or(|b| score >= b) {
                    (best, selected_at) = (Some(score), Some(steps));
                }
            }
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(existing)
            .write(true)
            .truncate(!existing)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        let mut csv = std::io::BufWriter::new(file);
        if !existing {
            let names: Vec<String> = envs.iter().map(|(n, _)| format!("{n}_success")).collect();
            writeln!(
                csv,
                "env_steps,worst_success,mean_success,mean_return,{},selected",
                names.join(",")
            )?;
        }
        Ok(Self {
            envs,
            episodes,
            seed,
            from_steps,
            dir: dir.to_owned(),
            best,
            selected_at,
            csv,
        })
    }

    /// Validates `policy` at `env_steps` when that is past the start, keeping it when it scores
    /// at least as well as the best so far. Whether it was kept.
    ///
    /// # Errors
    /// An episode failing, or the policy or the row not written.
    pub fn consider(&mut self, policy: &mut Policy, env_steps: u64) -> Result<bool> {
        if env_steps < self.from_steps {
            return Ok(false);
        }
        let mut rates = Vec::with_capacity(self.envs.len());
        let mut returns = 0.0;
        for (name, env) in &mut self.envs {
            let e = evaluate(env, policy, self.episodes, self.seed)
                .with_context(|| format!("validation on {name}"))?;
            rates.push(e.success_rate);
            returns += e.mean_reward;
        }
        let n = rates.len() as f64;
        let score = Score {
            worst_success: rates.iter().copied().fold(f64::INFINITY, f64::min),
            mean_success: rates.iter().sum::<f64>() / n,
            mean_return: returns / n,
        };
        let keep = self.best.is_none_or(|b| score >= b);
        if keep {
            let path = self.dir.join(SELECTED_FILE);
            let bytes = policy.to_safetensors()?;
            learner::checkpoint::replace_file(&path, |out| out.write_all(&bytes))
                .with_context(|| format!("cannot write {}", path.display()))?;
            (self.best, self.selected_at) = (Some(score), Some(env_steps));
        }
        let rates: Vec<String> = rates.iter().map(|r| format!("{r:.4}")).collect();
        writeln!(
            self.csv,
            "{env_steps},{:.4},{:.4},{:.4},{},{}",
            score.worst_success,
            score.mean_success,
            score.mean_return,
            rates.join(","),
            u8::from(keep)
        )?;
        self.csv.flush()?;
        Ok(keep)
    }

    /// The environment steps of the selected policy, if one was.
    pub fn selected_at(&self) -> Option<u64> {
        self.selected_at
    }
}

/// The environment steps of the policy a run's `selection.csv` selected last, if any.
///
/// # Errors
/// The file unreadable or not as [`Selection`] writes it.
pub fn selected_at(path: &Path) -> Result<Option<u64>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    let Some(col) = header.split(',').position(|c| c == "selected") else {
        bail!("{}: no `selected` column in {header:?}", path.display());
    };
    let mut at = None;
    for (i, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        let field = |k: usize| {
            cells
                .get(k)
                .copied()
                .with_context(|| format!("{} line {}: too few columns", path.display(), i + 2))
        };
        if field(col)? == "1" {
            let steps = field(0)?.parse::<u64>().with_context(|| {
                format!(
                    "{} line {}: env_steps is not a count",
                    path.display(),
                    i + 2
                )
            })?;
            at = Some(steps);
        }
    }
    Ok(at)
}

/// Every row's environment steps and score.
fn read_scores(path: &Path) -> Result<Vec<(u64, Score)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let cells: Vec<&str> = line.split(',').collect();
        let bad = || {
            format!(
                "{} line {}: not a selection row: {line:?}",
                path.display(),
                i + 1
            )
        };
        let num = |k: usize| -> Result<f64> {
            let x: f64 = cells.get(k).with_context(bad)?.parse().with_context(bad)?;
            Ok(x)
        };
        let steps = cells
            .first()
            .and_then(|c| c.parse::<u64>().ok())
            .with_context(bad)?;
        rows.push((
            steps,
            Score {
                worst_success: num(1)?,
                mean_success: num(2)?,
                mean_return: num(3)?,
            },
        ));
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_worse_scenario_outweighs_a_better_mean() {
        let slow_everywhere = Score {
            worst_success: 0.9,
            mean_success: 0.9,
            mean_return: 100.0,
        };
        let fails_one = Score {
            worst_success: 0.5,
            mean_success: 0.95,
            mean_return: 180.0,
        };
        assert!(slow_everywhere > fails_one);
        let same_rates_more_return = Score {
            mean_return: 101.0,
            ..slow_everywhere
        };
        assert!(same_rates_more_return > slow_everywhere);
    }

    #[test]
    fn the_selected_row_is_read_back_and_a_bad_file_is_named() {
        let dir = std::env::temp_dir().join(format!("lac-select-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join(SELECTION_CSV);
        std::fs::write(
            &path,
            "env_steps,worst_success,mean_success,mean_return,nominal_success,selected\n\
             100,0.5,0.5,10.0,0.5,1\n200,0.4,0.4,9.0,0.4,0\n300,0.6,0.6,11.0,0.6,1\n",
        )
        .expect("write");
        assert_eq!(selected_at(&path).expect("read"), Some(300));
        let scores = read_scores(&path).expect("scores");
        assert_eq!(scores.len(), 3);
        assert_eq!(scores[1].0, 200);
        assert!(scores[2].1 > scores[0].1);
        std::fs::write(&path, "env_steps,worst_success\n100,x\n").expect("write");
        let err = selected_at(&path).expect_err("no selected column");
        assert!(err.to_string().contains("selected"), "{err}");
        let err = read_scores(&path).expect_err("not a number");
        assert!(format!("{err:#}").contains("line 2"), "{err:#}");
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
