//! `lac dashboard`: the live web dashboard as a process, serving until SIGINT, SIGTERM or its
//! parent (`lac train`) going away.

use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

use ::dashboard::{Dashboard, DashboardConfig, Limits};
use anyhow::{Result, bail};
use lac_transport::{Role, TransportConfig};

use crate::cli::DashboardArgs;

/// `lac dashboard`.
pub fn run(args: &DashboardArgs) -> Result<ExitCode> {
    for run in &args.runs {
        let valid = (1..=64).contains(&run.len())
            && run
                .bytes()
                .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
        if !valid {
            bail!("--run {run:?}: a run name is 1-64 characters of [a-z0-9_-]");
        }
    }
    let stop = crate::distributed::stop_flag(args.zenoh.parent_pid)?;
    let cfg = DashboardConfig {
        listen: args.listen,
        transport: TransportConfig {
            file: args.zenoh.zenoh_config.clone(),
            role: Role::Client,
            listen: Vec::new(),
            connect: vec![args.connect.clone()],
        },
        runs: args.runs.clone(),
        limits: Limits::default(),
    };
    let dashboard = Dashboard::start(cfg)?;
    let following = if args.runs.is_empty() {
        "every run".to_owned()
    } else {
        format!("run(s) {}", args.runs.join(", "))
    };
    eprintln!(
        "lac dashboard: {} (following {following} through {})",
        dashboard.url(),
        args.connect
    );
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(100));
    }
    dashboard.shutdown();
    Ok(ExitCode::SUCCESS)
}
