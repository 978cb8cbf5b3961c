//! The command line: clap definitions of `lac`'s global options and subcommands.

use std::path::PathBuf;

use clap::{ArgAction, Args, Parser, Subcommand};

/// LAC: learning-based adaptive compliance for a dual-arm UR5e peg-in-hole task.
#[derive(Parser, Debug)]
#[command(name = "lac", version)]
pub struct Cli {
    /// Config file [default: configs/lac.toml in the current directory, else in the nearest
    /// directory above the `lac` executable that has one]
    #[arg(long, global = true, value_name = "FILE")]
    pub config: Option<PathBuf>,

    /// Log more: -v info, -vv debug, -vvv trace (default warn; RUST_LOG adds per-target filters)
    #[arg(short, long, global = true, action = ArgAction::Count)]
    pub verbose: u8,

    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Train a policy: the learner and actor processes over Zenoh on loopback (`--local`: one
    /// process, no transport)
    Train(TrainArgs),
    /// Run the learner process: the Zenoh router (or a client of one), training, weights
    Learner(LearnerArgs),
    /// Run one simulation actor process, a client of the learner's router
    Actor(ActorArgs),
    /// Serve the live web dashboard of runs' telemetry (HTTP on loopback by default)
    Dashboard(DashboardArgs),
    /// Evaluate a policy in simulation on a fixed set of seeded episodes
    Eval(EvalArgs),
    /// Plot runs' evaluation curves (PNG, SVG and a merged CSV), mean ± std over the runs
    Plot(PlotArgs),
    /// Run the paper's experiments on the trained checkpoints of its five algorithms and write
    /// `report.md` (its tables, its numbers beside ours, which claims hold), `report.json` and
    /// figures
    Report(ReportArgs),
    /// Summarise a recorded episode (MCAP) and re-simulate it from its recorded actions, under
    /// its recorded config (exit 3 if it differs)
    Replay(ReplayArgs),
    /// Measure a component's speed against a baseline run in the same command
    Bench(BenchArgs),
    /// Run a policy on two UR e-Series arms over RTDE (or `lac ur-sim`'s emulated ones): the
    /// double loop at 500 Hz, the policy at 20 Hz, signed weights hot-swapped live
    Bridge(BridgeArgs),
    /// Run two emulated UR e-Series controllers for the bridge, both arms and the peg in one
    /// simulated scene (RTDE, script and dashboard servers on loopback)
    UrSim(UrSimArgs),
    /// Write an ed25519 key pair: the learner signs weights with the secret key, the robot
    /// bridge runs only weights that verify against the public one
    Keygen(KeygenArgs),
    /// Check or show the config
    #[command(subcommand)]
    Config(ConfigCommand),
}

/// `lac config ...`.
#[derive(Subcommand, Debug)]
pub enum ConfigCommand {
    /// Load and validate the config, then print `ok: <path>`
    Check,
    /// Load and validate the config, then print it
    Show,
}

/// `lac report`.
#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Where the runs are: <RUNS>/<run.name>/seed-<N>/, as `lac train` writes them.
    #[arg(long, default_value = "runs")]
    pub runs: PathBuf,
    /// Folder to write report.md, report.json and figures/ in.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Evaluation episodes per scenario and checkpoint (the paper: 20).
    #[arg(long, default_value_t = 20)]
    pub episodes: usize,
    /// Seed of the first evaluation episode (`lac eval`'s default).
    #[arg(long, default_value_t = 1_000_000)]
    pub seed: u64,
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
}

/// `lac keygen`.
#[derive(Args, Debug)]
pub struct KeygenArgs {
    /// Directory to write the key pair in.
    #[arg(long, default_value = "keys")]
    pub out: PathBuf,
    /// File name of the pair: <OUT>/<NAME>.key (secret, mode 0600) and <OUT>/<NAME>.pub.
    #[arg(long, default_value = "learner")]
    pub name: String,
}

/// `lac bridge`.
#[derive(Args, Debug)]
pub struct BridgeArgs {
    /// The two controllers' addresses, arm 0's first, each on UR's standard ports (RTDE 30004,
    /// script 30002, dashboard 29999).
    #[arg(
        long,
        value_name = "IP,IP",
        value_delimiter = ',',
        default_value = "127.0.0.2,127.0.0.3",
        conflicts_with = "port_base"
    )]
    pub arms: Vec<std::net::IpAddr>,
    /// Both controllers on 127.0.0.1, ports N to N+5, as `lac ur-sim --port-base N` serves them.
    #[arg(long, value_name = "N")]
    pub port_base: Option<u16>,
    /// Command the arms: arm the safety supervisor for the first episode (later ones, and any
    /// after a fault, wait for `arm` on stdin).
    #[arg(long, conflicts_with = "dry_run")]
    pub arm: bool,
    /// Compute and check everything, command nothing (no program is sent).
    #[arg(long)]
    pub dry_run: bool,
    /// Power the arms on and release their brakes through the dashboard servers first, as an
    /// operator does on the pendant.
    #[arg(long)]
    pub power_up: bool,
    /// The policy to start with: a learner checkpoint (`learner.safetensors`) [default: the
    /// learner's latest signed weights, fetched over Zenoh; needs --public-key].
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// The learner's public key (`lac keygen`): join the run's Zenoh, take every newer policy
    /// signed by it (hot-swap) and publish the bridge's telemetry. Without it, the bridge runs
    /// the checkpoint alone.
    #[arg(long, value_name = "FILE")]
    pub public_key: Option<PathBuf>,
    /// The learner's router.
    #[arg(long, default_value = DEFAULT_ENDPOINT)]
    pub connect: String,
    /// Episodes to run, then exit.
    #[arg(long, default_value_t = 1)]
    pub episodes: u64,
    /// The fully inserted peg's centroid, world m [default: task.target_center].
    #[arg(long, value_name = "X,Y,Z", value_delimiter = ',')]
    pub goal: Option<Vec<f64>>,
    /// The largest hole-position error to expect, mm: the tip counts as in the bore up to this
    /// far beyond the bore's radius from the nominal axis.
    #[arg(long, value_name = "MM", default_value_t = 0.0)]
    pub hole_error_mm: f64,
    /// State older than this stops commanding, ms (the freshness limit).
    #[arg(long, value_name = "MS", default_value_t = 50.0)]
    pub max_state_age_ms: f64,
    /// Record every episode to DIR/bridge-<episode>.mcap (the simulated episodes' format).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// Zenoh settings.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// `lac ur-sim`.
#[derive(Args, Debug)]
pub struct UrSimArgs {
    /// The two controllers' loopback addresses, arm 0's first, each on UR's standard ports
    /// (RTDE 30004, script 30002, dashboard 29999).
    #[arg(
        long,
        value_name = "IP,IP",
        value_delimiter = ',',
        default_value = "127.0.0.2,127.0.0.3",
        conflicts_with = "port_base"
    )]
    pub ips: Vec<std::net::Ipv4Addr>,
    /// Both controllers on 127.0.0.1 instead, on ports N to N+5 (arm 0: RTDE N, script N+1,
    /// dashboard N+2; arm 1: N+3, N+4, N+5), for machines without 127.0.0.2.
    #[arg(long, value_name = "N")]
    pub port_base: Option<u16>,
    /// Two uncoupled kinematic arms instead of the coupled scene: no physics, no contact, zero
    /// force.
    #[arg(long)]
    pub kinematic: bool,
    /// Delay from an input's arrival to its registers changing, ms.
    #[arg(long, value_name = "MS", default_value_t = 0.0)]
    pub latency_ms: f64,
    /// Standard deviation of the force sensor's noise on each force component, N (torques
    /// keep 0.01 N·m).
    #[arg(long, value_name = "N", default_value_t = 0.3)]
    pub force_noise: f64,
    /// Seed of the force sensors' noise (arm 0 uses it, arm 1 the next) and of the scene.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Exit when the process with this id is gone.
    #[arg(long, hide = true)]
    pub parent_pid: Option<u32>,
}

/// `lac plot`.
#[derive(Args, Debug)]
pub struct PlotArgs {
    /// Run directories, each holding a `curve.csv` (e.g. runs/lac/seed-1 runs/lac/seed-2).
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Output path without extension: writes <OUT>.png, <OUT>.svg and <OUT>.csv.
    #[arg(long, default_value = "results/curves")]
    pub out: PathBuf,
    /// What to plot against environment steps.
    #[arg(long, value_enum, default_value = "success")]
    pub metric: PlotMetric,
    /// The figure's title [default: the metric and the number of runs].
    #[arg(long)]
    pub title: Option<String>,
}

/// What `lac plot` draws.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlotMetric {
    /// Evaluation success rate, %.
    Success,
    /// Mean evaluation return.
    Return,
    /// Mean evaluation episode length (assembly steps).
    Steps,
}

/// `lac bench <target>`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// What to measure.
    #[arg(value_enum)]
    pub target: BenchTarget,
    /// Print one JSON object on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Steps to time: control steps (controller, default 20000) or high-level environment
    /// steps (env, default 2000).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Seconds to time: the update rate (learner, default 10), or each rate and baseline
    /// (transport, default 5, the whole bench then taking 20-30 s).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Threads for the learner's update (learner, default 1).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Rounds the learner's `--seconds` are split into, alternating with PyTorch's (learner,
    /// default 5): each figure is the median round, so a slow phase of the machine hits both.
    #[arg(long)]
    pub rounds: Option<usize>,
    /// Force samples per observation the learner's LSTM runs over (learner, default the
    /// config's low_level_hz / high_level_hz, 25 in lac.toml); the learner issue's speed
    /// target is stated for 10.
    #[arg(long)]
    pub force_steps: Option<usize>,
    /// Episodes of each kind, without and with hot-swaps (bridge, default 3).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Assembly trials with a hole error in `task.hole_error_mm` the bridge does not know
    /// (bridge, default none).
    #[arg(long)]
    pub trials: Option<usize>,
    /// The policy to run: a learner checkpoint (bridge) [default: a fresh policy, a small
    /// residual on the planner].
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Seed of the trials' hole errors (bridge, default 7).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Record each trial to DIR/bridge-<trial>.mcap (bridge).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
}

/// The benchmark targets.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchTarget {
    /// One double-loop step for both arms, closed-form IK against iterative IK.
    Controller,
    /// High-level environment steps per second, scripted policy, against the bare scene.
    Env,
    /// LAC updates per second, beside PyTorch on the identical update when torch is found.
    Learner,
    /// Transport throughput and latency.
    Transport,
    /// The bridge's control-period jitter on two emulated arms, with and without hot-swaps;
    /// with --trials, assembly trials with a hole error.
    Bridge,
}

/// `lac eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A built-in policy to run.
    #[arg(long, value_enum, conflicts_with = "checkpoint")]
    pub policy: Option<EvalPolicy>,
    /// A trained policy: a learner checkpoint (`learner.safetensors`), run on its mean action.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<std::path::PathBuf>,
    /// The test scenario (paper V.B).
    #[arg(long, value_enum, default_value = "nominal")]
    pub scenario: EvalScenario,
    /// Episodes to run.
    #[arg(long, default_value_t = 20)]
    pub episodes: usize,
    /// Seed of the first episode; episode i uses seed + i.
    #[arg(long, default_value_t = 1_000_000)]
    pub seed: u64,
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Record every episode to DIR/<scenario>-<seed>.mcap (MCAP; plays back in Foxglove).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// Also list every episode, in seed order: its seed, outcome, steps and maximum contact force.
    #[arg(long)]
    pub per_episode: bool,
}

/// `lac replay`.
#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The recording (`lac eval --record`).
    #[arg(value_name = "FILE.mcap")]
    pub file: PathBuf,
    /// Print one JSON object on stdout instead of the summary's lines.
    #[arg(long)]
    pub json: bool,
}

/// The policies `lac eval` can run.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvalPolicy {
    /// The PD planner with fixed impedance and no learned action.
    Scripted,
}

impl EvalPolicy {
    /// The name in reports.
    pub fn name(self) -> &'static str {
        match self {
            EvalPolicy::Scripted => "scripted",
        }
    }
}

/// The scenarios of paper V.B.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvalScenario {
    /// Random targets, the hole where the agent expects it, the default mount.
    Nominal,
    /// A 1-5 mm error of the hole's centre across its axis (paper test 1).
    HoleError,
    /// Each of the four material environments in turn (paper test 2, Tables II and III).
    Materials,
    /// Each material with the hole-centre error as well (not in the paper): both tests at once.
    MaterialsHoleError,
}

impl EvalScenario {
    /// The name in reports.
    pub fn name(self) -> &'static str {
        match self {
            EvalScenario::Nominal => "nominal",
            EvalScenario::HoleError => "hole-error",
            EvalScenario::Materials => "materials",
            EvalScenario::MaterialsHoleError => "materials-hole-error",
        }
    }
}

/// `lac train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// One process: environment and learner together, no transport.
    #[arg(long)]
    pub local: bool,
    /// Environment steps to train for [default: sac.max_env_steps].
    #[arg(long)]
    pub steps: Option<u64>,
    /// Run seed [default: run.seed].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run directory for checkpoints and curves [default: runs/<run.name>/seed-<seed>].
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
    /// Continue from the run directory's checkpoint when there is one.
    #[arg(long)]
    pub resume: bool,
    /// Evaluate the deterministic policy every this many environment steps.
    #[arg(long, default_value_t = 5_000)]
    pub eval_every: u64,
    /// Evaluation episodes.
    #[arg(long, default_value_t = 20)]
    pub eval_episodes: usize,
    /// Seed of the evaluation seed set (the same set at every evaluation).
    #[arg(long, default_value_t = 1_000_000)]
    pub eval_seed: u64,
    /// Keep, beside the last checkpoint, the policy that scores best on a validation set (every
    /// test scenario, seeds `lac eval` does not use) as `selected.safetensors`, the scores in
    /// `selection.csv`; validated at the evaluations from --select-from on.
    #[arg(long, requires = "local")]
    pub select: bool,
    /// The fraction of the step budget from which evaluations also validate (0 to 1).
    #[arg(long, default_value_t = 0.5, requires = "select")]
    pub select_from: f64,
    /// Validation episodes per scenario.
    #[arg(long, default_value_t = 10, requires = "select")]
    pub select_episodes: usize,
    /// Seed of the validation seed set (not `lac eval`'s 1000000, so the test seeds stay
    /// unseen).
    #[arg(long, default_value_t = 2_000_000, requires = "select")]
    pub select_seed: u64,
    /// The config whose test scenarios validate [default: the training config]: the one the
    /// policy will be evaluated with, when that differs from training's (a recipe trained with
    /// one search and tested with another). Its observation and action spaces must be
    /// training's.
    #[arg(long, value_name = "FILE", requires = "select")]
    pub select_config: Option<PathBuf>,
    /// Record a sample of the training episodes to DIR/train-<episode>.mcap (`--local`) or
    /// DIR/train-actor<id>-<episode>.mcap (each actor's): the format of `lac eval --record`,
    /// scenario `train`, which `lac replay` re-simulates from its seed.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// Record the episodes whose index in the run is a multiple of this (0, N, 2N, ...).
    #[arg(long, value_name = "N", default_value_t = 100, requires = "record")]
    pub record_every: u64,
    /// Actor processes of the distributed trainer [default: the cores left after the
    /// learner's, at least 1].
    #[arg(long)]
    pub actors: Option<u32>,
    /// Where the learner's router listens (distributed trainer).
    #[arg(long, default_value = DEFAULT_ENDPOINT)]
    pub listen: String,
    /// Do not start the dashboard (distributed trainer).
    #[arg(long)]
    pub no_dashboard: bool,
    /// The learner signs every weights message with this secret key (`lac keygen`), as the
    /// robot bridge requires (distributed trainer) [default: unsigned]
    #[arg(long, value_name = "FILE", conflicts_with = "local")]
    pub signing_key: Option<PathBuf>,
    /// Where the dashboard serves HTTP (distributed trainer).
    #[arg(long, default_value = DEFAULT_DASHBOARD, conflicts_with = "no_dashboard")]
    pub dashboard_listen: std::net::SocketAddr,
}

/// The dashboard's HTTP address by default: loopback only.
pub const DEFAULT_DASHBOARD: &str = "127.0.0.1:8080";

/// `lac dashboard`.
#[derive(Args, Debug)]
pub struct DashboardArgs {
    /// Serve HTTP on this address (any may be given; the default is loopback only).
    #[arg(long, default_value = DEFAULT_DASHBOARD)]
    pub listen: std::net::SocketAddr,
    /// The runs' Zenoh router (the learner's).
    #[arg(long, default_value = DEFAULT_ENDPOINT)]
    pub connect: String,
    /// Follow these runs by name (repeat it, or separate with commas) [default: every run]
    #[arg(long = "run", value_name = "NAME", value_delimiter = ',')]
    pub runs: Vec<String>,
    /// Zenoh settings.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// The learner's router on one machine: loopback, Zenoh's usual port.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// How a process opens Zenoh: a config file and endpoint overrides (as zenoh's examples do).
#[derive(Args, Debug, Clone)]
pub struct ZenohArgs {
    /// A Zenoh config file (JSON5; see configs/zenoh/) [default: none, the built-in loopback
    /// settings]
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Exit when the process with this id is gone (what `lac train` gives its children, so
    /// none outlives it).
    #[arg(long, hide = true)]
    pub parent_pid: Option<u32>,
}

/// `lac learner`.
#[derive(Args, Debug)]
pub struct LearnerArgs {
    /// Listen as the router on this endpoint [default: tcp/127.0.0.1:7447 unless --connect].
    #[arg(long)]
    pub listen: Option<String>,
    /// Be a client of an external router at this endpoint instead of the router.
    #[arg(long, conflicts_with = "listen")]
    pub connect: Option<String>,
    /// Environment steps (inserted transitions) to train for [default: sac.max_env_steps].
    #[arg(long)]
    pub steps: Option<u64>,
    /// Run seed [default: run.seed].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run directory for checkpoints and curves [default: runs/<run.name>/seed-<seed>]; a
    /// checkpoint there is resumed.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Evaluate the deterministic policy every this many inserted transitions (0: never).
    #[arg(long, default_value_t = 5_000)]
    pub eval_every: u64,
    /// Evaluation episodes.
    #[arg(long, default_value_t = 20)]
    pub eval_episodes: usize,
    /// Seed of the evaluation seed set.
    #[arg(long, default_value_t = 1_000_000)]
    pub eval_seed: u64,
    /// Updates between weight broadcasts.
    #[arg(long, default_value_t = 100)]
    pub weights_every: u64,
    /// Seconds between checkpoints.
    #[arg(long, default_value_t = 60.0)]
    pub checkpoint_every: f64,
    /// Inserted transitions the learner may run ahead of its updates before it pauses actors.
    #[arg(long, default_value_t = 2_000)]
    pub max_insert_lead: u64,
    /// Sign every weights message with this secret key (`lac keygen`), as the robot bridge
    /// requires [default: unsigned]
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// Zenoh settings.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// `lac actor`.
#[derive(Args, Debug)]
pub struct ActorArgs {
    /// This actor's id (its episodes derive from the run seed and it).
    #[arg(long, default_value_t = 0)]
    pub id: u32,
    /// The learner's router.
    #[arg(long, default_value = DEFAULT_ENDPOINT)]
    pub connect: String,
    /// Run seed [default: run.seed].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Stop after this many episodes [default: when the learner says so].
    #[arg(long)]
    pub episodes: Option<u64>,
    /// Most transitions per published batch.
    #[arg(long, default_value_t = 50)]
    pub batch_len: usize,
    /// Record a sample of this actor's episodes to DIR/train-actor<id>-<episode>.mcap (the
    /// format of `lac eval --record`, scenario `train`).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// Record the episodes whose index is a multiple of this (0, N, 2N, ...).
    #[arg(long, value_name = "N", default_value_t = 100, requires = "record")]
    pub record_every: u64,
    /// Zenoh settings.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}
