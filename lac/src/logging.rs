//! Logging: `tracing` to stderr, filtered by `RUST_LOG` and raised by `-v`.

use std::io::IsTerminal;

use tracing_subscriber::EnvFilter;
use tracing_subscriber::filter::LevelFilter;

/// Installs the global subscriber.
///
/// `RUST_LOG` sets the filter (default `warn`); each `-v` raises the level for every target: one
/// gives `info`, two `debug`, three or more `trace`.
pub fn init(verbose: u8) {
    let filter = EnvFilter::builder()
        .with_default_directive(LevelFilter::WARN.into())
        .from_env_lossy();
    let filter = match verbose {
        0 => filter,
        1 => filter.add_directive(LevelFilter::INFO.into()),
        2 => filter.add_directive(LevelFilter::DEBUG.into()),
        _ => filter.add_directive(LevelFilter::TRACE.into()),
    };
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}
