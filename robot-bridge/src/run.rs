//! One episode on two arms: the [`ControlLoop`] fed by two RTDE [`Link`]s, paced by the
//! controllers' state stream.
//!
//! The sequence:
//! 1. read both arms' state and start the control loop from it (disarmed);
//! 2. unless in dry run, write each arm's measured joints as its first target, send the servo
//!    program ([`crate::link::servo_program`]) and keep writing them until both programs play;
//! 3. arm the supervisor, which refuses if the state would trip a limiter at once;
//! 4. every cycle: wait for arm 0's next state, taking arm 1's as it arrives meanwhile (one
//!    `poll(2)` on both sockets), run the cycle, write the targets the supervisor lets through.
//!    Arm 0's controller paces the loop; arm 1's newest state goes into the cycle with its age,
//!    for the control loop to bring its wrist wrench to the cycle's instant. Each read skips to
//!    the newest package a controller sent ([`Link::read`]), so a cycle that ran late costs
//!    that cycle only;
//! 5. stop at the episode's end, a trip, a stale state (arm 0 silent for its read timeout, or
//!    either arm's state older than the freshness limit) or a broken connection. The bridge
//!    then writes nothing more, so the program's RTDE watchdog stops it: an arm never runs on
//!    after the bridge stops.
//!
//! The period between two cycles' writes is recorded for the jitter figures.

use crate::client::RobotState;
use crate::control::{ControlLoop, ControlLoopError, ControlParams, CycleRecord};
use crate::hotswap::ActivePolicy;
use crate::link::{Link, LinkError};
use crate::safety::{ArmError, Decision, Trip};
use controller::task::Outcome;
use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use std::os::fd::AsFd;
use std::time::{Duration, Instant};
use thiserror::Error;

/// The runtime state of a playing program.
const PLAYING: u32 = 2;

/// How an episode is run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// How long both programs may take to start playing.
    pub start_timeout: Duration,
    /// Timeout of the script port's connection.
    pub io_timeout: Duration,
    /// Cycles before the episode is cut short whatever its state (`None`: the task's own
    /// length decides).
    pub max_cycles: Option<u64>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            start_timeout: Duration::from_secs(2),
            io_timeout: Duration::from_secs(1),
            max_cycles: None,
        }
    }
}

/// Why an episode could not run or was cut short.
#[derive(Debug, Error)]
pub enum RunError {
    /// An arm's link failed.
    #[error("arm {arm}: {source}")]
    Link {
        /// The arm.
        arm: usize,
        /// Why.
        source: LinkError,
    },
    /// The control loop failed.
    #[error("{0}")]
    Control(#[from] ControlLoopError),
    /// The supervisor refused to arm.
    #[error("{0}")]
    Arm(#[from] ArmError),
    /// The controllers do not run at the control loop's rate.
    #[error(
        "arm {arm}'s controller runs at {controller_hz} Hz, the config's low-level loop at {config_hz} Hz: set task.low_level_hz to the controller's rate"
    )]
    RateMismatch {
        /// The arm.
        arm: usize,
        /// Its controller's rate, Hz.
        controller_hz: f64,
        /// The control loop's, Hz.
        config_hz: f64,
    },
    /// Waiting on the two links' sockets failed.
    #[error("cannot wait on the arms' sockets: {0}")]
    Wait(#[source] std::io::Error),
    /// A program did not start playing.
    #[error(
        "arm {arm}: the servo program did not start within {timeout:?} (runtime state {state})"
    )]
    NotPlaying {
        /// The arm.
        arm: usize,
        /// The wait.
        timeout: Duration,
        /// The runtime state last read.
        state: u32,
    },
}

/// How an episode on the arms went.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeReport {
    /// The task's outcome (`Running` if a trip, a stale state or `max_cycles` ended it first).
    pub outcome: Outcome,
    /// The trip that ended it, if one did (a stale state is the freshness limiter's).
    pub trip: Option<Trip>,
    /// High-level steps taken.
    pub steps: usize,
    /// Control cycles run.
    pub cycles: u64,
    /// The largest estimated `|F_env|`, N.
    pub max_force: f64,
    /// The insertion depth by kinematics at the end, m.
    pub depth: f64,
    /// The return the simulation's reward would have given.
    pub episode_return: f64,
    /// The policy's version at the end.
    pub policy_version: u64,
    /// Each policy swapped in: `(cycle, version)`.
    pub swaps: Vec<(u64, u64)>,
    /// The time between successive cycles' writes, s (one per commanded cycle after the
    /// first).
    pub periods: Vec<f64>,
    /// From arm 0's state arriving to the targets written, s, per commanded cycle: the
    /// bridge's own share of each period.
    pub latencies: Vec<f64>,
    /// The controller's period, s.
    pub nominal_period: f64,
    /// Each arm's state packages skipped in the episode as older than one already received
    /// (see [`Link::read`]): how often the loop fell behind a controller.
    pub skipped: [u64; 2],
}

impl EpisodeReport {
    /// Cycles whose period exceeded 1.5 times the controller's: a target the controller did
    /// not get in time.
    pub fn missed_cycles(&self) -> usize {
        let late = 1.5 * self.nominal_period;
        self.periods.iter().filter(|p| **p > late).count()
    }
}

/// The 99th percentile of `|period - nominal|` over `periods` (s), in µs; 0 for no periods.
pub fn jitter_p99_us(periods: &[f64], nominal: f64) -> f64 {
    let mut deviations: Vec<f64> = periods.iter().map(|p| (p - nominal).abs() * 1e6).collect();
    deviations.sort_by(f64::total_cmp);
    match deviations.len() {
        0 => 0.0,
        n => deviations[(n * 99 / 100).min(n - 1)],
    }
}

fn link_err(arm: usize) -> impl Fn(LinkError) -> RunError {
    move |source| RunError::Link { arm, source }
}

/// Waits for arm 0's next state, taking arm 1's as it arrives meanwhile, each with the instant
/// it was read (see the module docs). `false` if arm 0 sent nothing within its read timeout.
fn next_states(
    links: &mut [Link; 2],
    states: &mut [RobotState; 2],
    received: &mut [Instant; 2],
) -> Result<bool, RunError> {
    let deadline = Instant::now() + links[0].read_timeout();
    loop {
        for arm in [1, 0] {
            if let Some(s) = links[arm].poll().map_err(link_err(arm))? {
                states[arm] = s;
                received[arm] = Instant::now();
                if arm == 0 {
                    return Ok(true);
                }
            }
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(false);
        }
        // poll(2) counts whole milliseconds: round up, so a wait never ends early.
        let ms = u16::try_from(left.as_micros().div_ceil(1000)).unwrap_or(u16::MAX);
        let mut fds = [
            PollFd::new(links[0].as_fd(), PollFlags::POLLIN),
            PollFd::new(links[1].as_fd(), PollFlags::POLLIN),
        ];
        match poll(&mut fds, PollTimeout::from(ms)) {
            Ok(_) | Err(Errno::EINTR) => {}
            Err(e) => return Err(RunError::Wait(e.into())),
        }
    }
}

/// When a cycle ran, as the bridge's clock saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleTiming {
    /// The time since the previous cycle's write, s (`None` for the first write, and for a
    /// cycle that wrote nothing).
    pub period: Option<f64>,
    /// From arm 0's state arriving to the targets written, s (0 if nothing was written).
    pub latency: f64,
}

/// Runs one episode on `links` under `policy` (see the module docs). `observe` sees every
/// cycle's record and timing and returns whether to go on: `false` ends the episode there (an
/// operator's stop), with the outcome as it stands.
///
/// # Errors
/// A link that fails (other than a read timeout, which stops the episode with the freshness
/// limiter's trip), a control failure, or arming refused.
pub fn run_episode(
    links: &mut [Link; 2],
    params: ControlParams,
    policy: &mut ActivePolicy,
    options: &RunOptions,
    observe: &mut dyn FnMut(&CycleRecord, &CycleTiming) -> bool,
) -> Result<EpisodeReport, RunError> {
    let dry_run = params.dry_run;
    let config_hz = 1.0 / params.control.dt;
    for (arm, link) in links.iter().enumerate() {
        if (link.rate() - config_hz).abs() > 1e-6 * config_hz {
            return Err(RunError::RateMismatch {
                arm,
                controller_hz: link.rate(),
                config_hz,
            });
        }
    }
    let capacity = (params.task.episode_steps + 1) * params.control.substeps + 16;
    let skipped_before = [links[0].skipped(), links[1].skipped()];
    let nominal_period = 1.0 / links[0].rate();
    let states = [
        links[0].read().map_err(link_err(0))?,
        links[1].read().map_err(link_err(1))?,
    ];
    let mut control = ControlLoop::new(params, policy, &states)?;
    if !dry_run {
        start_programs(links, &control, options)?;
    }
    control.arm([0.0; 2])?;
    let mut report = EpisodeReport {
        outcome: Outcome::Running,
        trip: None,
        steps: 0,
        cycles: 0,
        max_force: 0.0,
        depth: 0.0,
        episode_return: 0.0,
        policy_version: control.policy_version(),
        swaps: Vec::with_capacity(16),
        periods: Vec::with_capacity(capacity),
        latencies: Vec::with_capacity(capacity),
        nominal_period,
        skipped: [0; 2],
    };
    let mut last_write: Option<Instant> = None;
    let mut received = [Instant::now(); 2];
    let mut states = states;
    let mut cycles = 0;
    loop {
        let stale = !next_states(links, &mut states, &mut received)?;
        let now = Instant::now();
        let ages = received.map(|r| now.duration_since(r).as_secs_f64());
        if stale {
            let gate = control.stale(ages);
            if gate.tripped.is_some() || matches!(gate.decision, Decision::Idle) {
                report.trip = control.trip();
                break;
            }
            continue;
        }
        let record = control.cycle(&states, ages)?;
        let mut timing = CycleTiming {
            period: None,
            latency: 0.0,
        };
        if let Decision::Command(q) = record.gate.decision {
            for (arm, link) in links.iter_mut().enumerate() {
                link.write(&q[arm]).map_err(link_err(arm))?;
            }
            let written = Instant::now();
            timing.latency = written.duration_since(now).as_secs_f64();
            if report.latencies.len() < report.latencies.capacity() {
                report.latencies.push(timing.latency);
            }
            if let Some(last) = last_write {
                let period = written.duration_since(last).as_secs_f64();
                timing.period = Some(period);
                if report.periods.len() < report.periods.capacity() {
                    report.periods.push(period);
                }
            }
            last_write = Some(written);
        }
        if let Some(version) = record.swapped
            && report.swaps.len() < report.swaps.capacity()
        {
            report.swaps.push((record.cycle, version));
        }
        cycles = record.cycle + 1;
        let go_on = observe(&record, &timing);
        let limit = options.max_cycles.is_some_and(|m| record.cycle + 1 >= m);
        if !go_on || record.gate.tripped.is_some() || record.outcome != Outcome::Running || limit {
            report.trip = control.trip();
            break;
        }
    }
    report.outcome = control.outcome();
    report.steps = control.steps();
    report.max_force = control.max_force();
    report.depth = control.depth();
    report.episode_return = control.episode_return();
    report.policy_version = control.policy_version();
    report.cycles = cycles;
    report.skipped = [0, 1].map(|arm| links[arm].skipped() - skipped_before[arm]);
    Ok(report)
}

/// Writes each arm's measured joints as its target, sends the servo programs, and keeps the
/// targets fed until both programs play.
fn start_programs(
    links: &mut [Link; 2],
    control: &ControlLoop,
    options: &RunOptions,
) -> Result<(), RunError> {
    let hold = *control.joints();
    for (arm, link) in links.iter_mut().enumerate() {
        link.write(&hold[arm]).map_err(link_err(arm))?;
    }
    for (arm, link) in links.iter().enumerate() {
        link.start_program(options.io_timeout)
            .map_err(link_err(arm))?;
    }
    let deadline = Instant::now() + options.start_timeout;
    let mut playing = [false; 2];
    while !playing.iter().all(|p| *p) {
        for (arm, link) in links.iter_mut().enumerate() {
            let state = link.read().map_err(link_err(arm))?;
            link.write(&hold[arm]).map_err(link_err(arm))?;
            playing[arm] = state.runtime_state == PLAYING;
            if !playing[arm] && Instant::now() > deadline {
                return Err(RunError::NotPlaying {
                    arm,
                    timeout: options.start_timeout,
                    state: state.runtime_state,
                });
            }
        }
    }
    Ok(())
}
