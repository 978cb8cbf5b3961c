//! Logging: `tracing` to stderr, filtered by `RUST_LOG` and raised by `-v`; errors as one line.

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

/// `err` and its causes on one line, `outer: inner: ...`, each cause once.
///
/// Most of the workspace's library errors quote their source in their own message and also
/// return it as their `source()`; `{:#}` would then print the operating system's words twice
/// (`checkpoint x: No such file or directory (os error 2): No such file or directory (os error
/// 2)`). A cause whose text already ends the line is left out.
pub fn error_line(err: &(dyn std::error::Error + 'static)) -> String {
    let mut line = String::new();
    for cause in std::iter::successors(Some(err), |e| e.source()) {
        let text = cause.to_string();
        if line.ends_with(text.as_str()) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

#[cfg(test)]
mod tests {
    use super::error_line;

    #[derive(Debug, thiserror::Error)]
    #[error("checkpoint x: {source}")]
    struct Quoting {
        source: std::io::Error,
    }

    fn missing() -> std::io::Error {
        std::io::Error::new(std::io::ErrorKind::NotFound, "no such file")
    }

    #[test]
    fn a_cause_the_message_already_quotes_is_printed_once() {
        let err =
            anyhow::Error::new(Quoting { source: missing() }).context("cannot load the policy");
        assert_eq!(
            error_line(err.as_ref()),
            "cannot load the policy: checkpoint x: no such file"
        );
    }

    #[test]
    fn causes_the_message_does_not_quote_are_all_printed() {
        let err = anyhow::Error::new(missing())
            .context("reading a.toml")
            .context("loading the config");
        assert_eq!(
            error_line(err.as_ref()),
            "loading the config: reading a.toml: no such file"
        );
    }
}
