//! The `lac` command: one thin binary over the LAC crates.
//!
//! `main` runs [`run`] and turns its outcome into an exit code: 0 on success, 1 on an error
//! (printed as `error: ...`), 3 for a replay that differs from its recording.

mod bench;
mod bench_bridge;
mod bench_transport;
mod bridge;
mod bridge_record;
mod cli;
mod config_file;
mod dashboard;
mod distributed;
mod eval;
mod logging;
mod plot;
mod priority;
mod replay;
mod report;
mod run_record;
mod select;
mod stats;
mod train;
mod train_record;
mod ur_sim;

use std::io::Write;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;

use cli::{Cli, Command, ConfigCommand};

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {}", logging::error_line(err.as_ref()));
            ExitCode::FAILURE
        }
    }
}

/// Parses the command line, sets up logging and runs the subcommand.
fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    logging::init(cli.verbose);
    match cli.command {
        Command::Config(command) => config(command, cli.config.as_deref()),
        Command::Train(args) => train::run(&args, cli.config.as_deref()),
        Command::Learner(args) => distributed::learner(&args, cli.config.as_deref()),
        Command::Actor(args) => distributed::actor(&args, cli.config.as_deref()),
        Command::Dashboard(args) => dashboard::run(&args),
        Command::Eval(args) => eval::run(&args, cli.config.as_deref()),
        Command::Plot(args) => plot::run(&args),
        Command::Report(args) => report::run(&args, cli.config.as_deref()),
        Command::Replay(args) => replay::run(&args),
        Command::Bench(args) => bench::run(&args, cli.config.as_deref()),
        Command::Bridge(args) => bridge::run(&args, cli.config.as_deref()),
        Command::UrSim(args) => ur_sim::run(&args, cli.config.as_deref()),
        Command::Keygen(args) => keygen(&args),
    }
}

/// `lac keygen`: a new key pair, never over an existing one.
fn keygen(args: &cli::KeygenArgs) -> Result<ExitCode> {
    let key = lac_wire::signing::generate()?;
    let (secret, public) = lac_wire::signing::write_key_pair(&args.out, &args.name, &key)?;
    print(format_args!(
        "secret key: {} (give it to the learner: --signing-key)\npublic key: {} (give it to \
         the robot bridge)",
        secret.display(),
        public.display()
    ))?;
    Ok(ExitCode::SUCCESS)
}

/// `lac config check` and `lac config show`.
fn config(command: ConfigCommand, explicit: Option<&std::path::Path>) -> Result<ExitCode> {
    let path = config_file::locate(explicit)?;
    tracing::info!(path = %path.display(), "loading config");
    let config = lac_wire::config::load(&path)?;
    match command {
        ConfigCommand::Check => print(format_args!("ok: {}", path.display()))?,
        ConfigCommand::Show => print(format_args!("{config:#?}"))?,
    }
    Ok(ExitCode::SUCCESS)
}

/// Prints one line on stdout; a reader that went away (`lac config show | head`) is no error.
pub(crate) fn print(line: std::fmt::Arguments<'_>) -> Result<()> {
    match writeln!(std::io::stdout().lock(), "{line}") {
        Err(err) if err.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        written => written.context("cannot write to stdout"),
    }
}
