//! A run directory's record of how it was made: `config.toml`, the config file it trains
//! under (verbatim, or with its `extends` chain laid out, so it reads on its own), and
//! `run.json`, one entry per start or resume of its training (the commit the binary was built
//! from, the command line, the seed, when), so that a checkpoint found later says what produced
//! it, and a resume under different settings is refused.

use std::io::Write as _;
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use lac_wire::config::Config;
use serde::{Deserialize, Serialize};

/// The config a run trains under: a verbatim copy of the file it was started with, or of a file
/// that `extends` another, the chain laid out as one text.
pub const CONFIG_FILE: &str = "config.toml";
/// The run's sessions, as [`RunRecord`] in JSON.
pub const RECORD_FILE: &str = "run.json";

/// One start or resume of a run's training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Session {
    /// The commit the `lac` binary was built from (`unknown` outside a git checkout;
    /// uncommitted changes are not marked).
    pub git_commit: String,
    /// When the session started, in seconds since the Unix epoch.
    pub started_unix_s: u64,
    /// The command line, program name first.
    pub argv: Vec<String>,
    /// The config file as it was given.
    pub config: String,
    /// The training seed.
    pub seed: u64,
}

/// Every session of a run, oldest first.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The sessions, oldest first.
    pub sessions: Vec<Session>,
}

impl RunRecord {
    /// The distinct commits the run was trained with, in the order they first appear.
    pub fn commits(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for s in &self.sessions {
            if !out.contains(&s.git_commit.as_str()) {
                out.push(&s.git_commit);
            }
        }
        out
    }
}

/// Records a session of training into `dir` under `cfg`, read from the file `config`: a fresh
/// run (`resuming` false) gets `config.toml` and a `run.json` of this session alone; a resumed
/// one must be under the config it started with (the same settings; comments and layout may
/// differ; a run from before these records gets its `config.toml` now) and has this session
/// appended.
pub fn begin(dir: &Path, config: &Path, cfg: &Config, seed: u64, resuming: bool) -> Result<()> {
    let stored = dir.join(CONFIG_FILE);
    if resuming && stored.is_file() {
        let before = lac_wire::config::load(&stored).with_context(|| {
            format!(
                "cannot read the config the run in {} started with (delete {} to resume \
                 under {} regardless)",
                dir.display(),
                stored.display(),
                config.display()
            )
        })?;
        let differ = differing_sections(&before, cfg);
        if !differ.is_empty() {
            bail!(
                "{} is not the config the run in {} started with ({}): its [{}] differ; a \
                 resumed run goes on under its own config: pass that file with --config, or \
                 --out for a new run",
                config.display(),
                dir.display(),
                stored.display(),
                differ.join("], [")
            );
        }
    } else {
        // Complete in itself, so a resume can read it wherever the run directory is: a config
        // that `extends` another is stored with the chain laid out.
        let text = crate::eval::config_text(config, cfg)?;
        write_atomically(&stored, text.as_bytes())?;
    }
    let mut record = if resuming {
        read(dir)?.unwrap_or_default()
    } else {
        RunRecord::default()
    };
    record.sessions.push(Session {
        git_commit: env!("LAC_GIT_COMMIT").to_owned(),
        started_unix_s: SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
        argv: std::env::args().collect(),
        config: config.display().to_string(),
        seed,
    });
    let json = serde_json::to_string_pretty(&record)? + "\n";
    write_atomically(&dir.join(RECORD_FILE), json.as_bytes())
}

/// The sections in which `a` and `b` differ, by their TOML names.
fn differing_sections(a: &Config, b: &Config) -> Vec<&'static str> {
    [
        ("run", a.run == b.run),
        ("task", a.task == b.task),
        ("controller", a.controller == b.controller),
        ("layout", a.layout == b.layout),
        ("sim", a.sim == b.sim),
        ("sac", a.sac == b.sac),
    ]
    .into_iter()
    .filter_map(|(name, same)| (!same).then_some(name))
    .collect()
}

/// The record of the run in `dir`: `None` for a run from before these records (no
/// `run.json`), an error naming the file if it is unreadable or malformed.
pub fn read(dir: &Path) -> Result<Option<RunRecord>> {
    let path = dir.join(RECORD_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let record = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a run record", path.display()))?;
    Ok(Some(record))
}

/// Writes `bytes` to `path` through a synced temporary file beside it
/// ([`learner::checkpoint::replace_file`]), so that a reader never sees half a file.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    learner::checkpoint::replace_file(path, |out| out.write_all(bytes))
        .with_context(|| format!("cannot write {}", path.display()))
}
