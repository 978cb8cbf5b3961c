//! Finding the config file: `--config FILE`, else `configs/lac.toml` here or above the executable.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// Where the config lives relative to the workspace root (and to the current directory).
const DEFAULT: &str = "configs/lac.toml";

/// The config file to use.
///
/// An explicit `--config FILE` is used as given (relative to the current directory). Without it,
/// `configs/lac.toml` in the current directory; if there is none, `configs/lac.toml` in the nearest
/// directory above the running executable that has one, so `target/debug/lac` finds the
/// workspace's config from anywhere.
pub fn locate(explicit: Option<&Path>) -> Result<PathBuf> {
    if let Some(path) = explicit {
        return Ok(path.to_owned());
    }
    let here = PathBuf::from(DEFAULT);
    if here.is_file() {
        return Ok(here);
    }
    let exe = std::env::current_exe().context("cannot find the running executable")?;
    if let Some(found) = exe
        .ancestors()
        .skip(1)
        .map(|dir| dir.join(DEFAULT))
        .find(|candidate| candidate.is_file())
    {
        return Ok(found);
    }
    bail!(
        "no {DEFAULT} in the current directory or above {}: pass --config FILE",
        exe.display()
    )
}
