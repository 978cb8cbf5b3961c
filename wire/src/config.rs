//! The LAC config: typed TOML sections, loaded with serde and validated once.
//!
//! [`load`] and [`from_str`] parse a file into a [`Config`] and run [`Config::validate`], so a
//! `Config` they return is known good. Every key is required; keys the schema does not know are
//! reported all at once with their full dotted paths. The shipped `configs/lac.toml` documents
//! every key with its unit and paper reference.
//!
//! Adding a key is one field in its section struct plus one line in that section's `check_*`
//! function: the checks destructure every section, so a field without a check does not compile.

use std::collections::HashSet;
use std::fmt::{self, Display};
use std::path::{Path, PathBuf};

use serde::Deserialize;

/// Why a config could not be loaded.
///
/// Every variant names where the text came from (`origin`, a path or a caller-chosen label), and
/// the ones about a single key name it with its dotted path, e.g. `sac.gamma` or
/// `sim.materials[2].name`.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {}", path.display())]
    Io {
        /// The file that could not be read.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid TOML, or a value has the wrong type, or a key is missing.
    #[error("{origin}: {message}")]
    Parse {
        /// Where the text came from.
        origin: String,
        /// The TOML parser's message, which names the line and key.
        message: String,
    },
    /// Keys the schema does not know, e.g. misspellings.
    #[error("{origin}: unknown {}", KeyList(keys))]
    UnknownKeys {
        /// Where the text came from.
        origin: String,
        /// Every unknown key, as a full dotted path.
        keys: Vec<String>,
    },
    /// A value outside its allowed range.
    #[error("{origin}: `{key}` = {value} is out of range: allowed {allowed}")]
    OutOfRange {
        /// Where the text came from.
        origin: String,
        /// The key, as a full dotted path.
        key: String,
        /// The value found.
        value: String,
        /// The allowed range in interval notation, e.g. `(0, 1]`.
        allowed: String,
    },
    /// A value that breaks a rule other than a plain range, often one tying two keys together.
    #[error("{origin}: `{key}` {reason}")]
    Invalid {
        /// Where the text came from.
        origin: String,
        /// The key, as a full dotted path.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// Renders `key `a`` or `keys `a`, `b``.
struct KeyList<'a>(&'a [String]);

impl Display for KeyList<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(if self.0.len() == 1 { "key " } else { "keys " })?;
        for (i, key) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "`{key}`")?;
        }
        Ok(())
    }
}

/// Reads, parses and validates the config file at `path`; errors name the path.
///
/// A file may start from another: a top-level `extends = "lac.toml"` (relative to the file's
/// folder) loads that file first and lays this one's keys over it, tables merged key by key and
/// every other value replaced. That is how `configs/td3.toml` and the other ablations differ from
/// `configs/lac.toml` in the keys that make them what they are and nothing else.
///
/// Errors in a file that extends none keep the line numbers of the file itself; in one that does,
/// type errors point into the merged text.
pub fn load(path: &Path) -> Result<Config, ConfigError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_owned(),
        source,
    })?;
    if !text
        .lines()
        .any(|line| line.trim_start().starts_with("extends"))
    {
        return from_str(&text, &origin);
    }
    let table = load_table(path, &mut Vec::new())?;
    from_str(&table.to_string(), &origin)
}

/// The config file at `path` as one TOML text complete in itself, its `extends` chain laid out
/// as [`load`] does (what a recording keeps so that a replay needs no other file). Not
/// validated: [`from_str`] on the text is.
pub fn resolved_text(path: &Path) -> Result<String, ConfigError> {
    Ok(load_table(path, &mut Vec::new())?.to_string())
}

/// The file at `path` as a TOML table with its `extends` chain resolved; `chain` holds the
/// files (canonical paths) that extend it, to stop a cycle by naming it. A chain may be as long
/// as it likes otherwise.
fn load_table(path: &Path, chain: &mut Vec<PathBuf>) -> Result<toml::Table, ConfigError> {
    let origin = path.display().to_string();
    let io_err = |source| ConfigError::Io {
        path: path.to_owned(),
        source,
    };
    let text = std::fs::read_to_string(path).map_err(io_err)?;
    let mut table: toml::Table =
        text.parse()
            .map_err(|err: toml::de::Error| ConfigError::Parse {
                origin: origin.clone(),
                message: err.to_string().trim_end().to_owned(),
            })?;
    let Some(base) = table.remove("extends") else {
        return Ok(table);
    };
    let invalid = |reason: String| ConfigError::Invalid {
        origin: origin.clone(),
        key: "extends".to_owned(),
        reason,
    };
    let base = base
        .as_str()
        .ok_or_else(|| invalid("must be a file name, e.g. \"lac.toml\"".to_owned()))?;
    let base_path = path.parent().unwrap_or(Path::new(".")).join(base);
    chain.push(std::fs::canonicalize(path).map_err(io_err)?);
    if let Ok(canonical) = std::fs::canonicalize(&base_path)
        && let Some(first) = chain.iter().position(|p| *p == canonical)
    {
        let names: Vec<String> = chain[first..]
            .iter()
            .chain([&canonical])
            .map(|p| p.display().to_string())
            .collect();
        return Err(invalid(format!(
            "= {base:?} closes a cycle: {}",
            names.join(" extends ")
        )));
    }
    let mut merged = load_table(&base_path, chain)?;
    chain.pop();
    merge(&mut merged, table);
    Ok(merged)
}

/// Lays `over` onto `base`: tables merge key by key, anything else replaces.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// Parses and validates config `text`; errors name `origin` (a path or any label).
///
/// Unknown keys are reported in preference to other parse errors, since a misspelt key usually
/// also leaves a required key missing. All of them are reported when the rest of the text
/// parses; otherwise those met before the first other error (sections are read in key order, and
/// each section is read whole before its missing keys are noticed).
pub fn from_str(text: &str, origin: &str) -> Result<Config, ConfigError> {
    let parse_error = |err: toml::de::Error| ConfigError::Parse {
        origin: origin.to_owned(),
        message: err.to_string().trim_end().to_owned(),
    };
    let deserializer = toml::Deserializer::parse(text).map_err(parse_error)?;
    let mut unknown = Vec::new();
    let parsed = serde_ignored::deserialize(deserializer, |path| unknown.push(dotted(&path)));
    if !unknown.is_empty() {
        return Err(ConfigError::UnknownKeys {
            origin: origin.to_owned(),
            keys: unknown,
        });
    }
    let config: Config = parsed.map_err(parse_error)?;
    config.validate_as(origin)?;
    Ok(config)
}

/// Renders a serde path as `a.b[2].c`.
fn dotted(path: &serde_ignored::Path<'_>) -> String {
    use serde_ignored::Path;
    match path {
        Path::Root => String::new(),
        Path::Seq { parent, index } => format!("{}[{index}]", dotted(parent)),
        Path::Map { parent, key } => match dotted(parent) {
            parent if parent.is_empty() => key.clone(),
            parent => format!("{parent}.{key}"),
        },
        Path::Some { parent }
        | Path::NewtypeStruct { parent }
        | Path::NewtypeVariant { parent } => dotted(parent),
    }
}

/// The whole config: one field per TOML section.
#[derive(Deserialize, Debug, Clone, PartialEq)]
pub struct Config {
    /// `[run]`: naming and seeding a run.
    pub run: RunConfig,
    /// `[task]`: the peg-in-hole task, its rates and its reward (paper IV.D, V.A).
    pub task: TaskConfig,
    /// `[controller]`: the double-loop impedance controller and the PD planner.
    pub controller: ControllerConfig,
    /// `[layout]`: where the two arms stand and how they hold the peg.
    pub layout: LayoutConfig,
    /// `[sim]`: the physics simulation and its test environments.
    pub sim: SimConfig,
    /// `[sac]`: the learner's hyperparameters (paper Table I).
    pub sac: SacConfig,
}

/// `[run]`: naming and seeding a run.
#[derive(Deserialize, Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// Name of the run: 1-64 characters of `[a-z0-9_-]`.
    pub name: String,
    /// Seed for the run's random number generators.
    pub seed: u64,
}

/// `[task]`: the dual-arm peg-in-hole task (paper IV.D, V.A).
#[derive(Deserialize, Debug, Clone, PartialEq)]
pub struct TaskConfig {
    /// Rate of the high-level policy, Hz (paper IV.C: 20 Hz).
    pub high_level_hz: u32,
    /// Rate of the low-level impedance loop, Hz; an integer multiple of `high_level_hz`.
    pub low_level_hz: u32,
    /// High-level steps per episode (Table I: 200).
    pub episode_steps: u32,
    /// Centre of the box target positions are drawn from, m, world frame.
    pub target_center: [f64; 3],
    /// Size of that box along x, y, z, m (paper V.A: 0.1, 0.3, 0.12).
    pub target_box: [f64; 3],
    /// Range `[min, max]` of the random hole-centre error on the y-z plane, mm (paper V.B: 1 to 5).
    pub hole_error_mm: [f64; 2],
    /// Fraction of training episodes whose hole is off by `hole_error_mm` (not in the paper,
    /// which trains on the nominal task only: 0), 0 to 1.
    pub train_hole_error_fraction: f64,
    /// Insertion depth that counts as success (the reward's d_s), m.
    pub insertion_depth: f64,
    /// Contact force above which a step is unsafe (F_max), N.
    pub f_max: f64,
    /// Low-level samples whose mean force `f_max` judges, 1 to 64 (paper: 1).
    pub f_max_window: u32,
    /// Weight of the contact-force term of the reward (paper: 0.05).
    pub contact_weight: f64,
    /// Reward on success (paper: 100).
    pub success_bonus: f64,
    /// Largest extra reward for finishing early, scaled by `1 - t/T` (paper: 100).
    pub time_bonus: f64,
    /// Reward for an unsafe step, which ends the episode (paper: -10).
    pub unsafe_penalty: f64,
    /// Largest closed-chain residual before the grasp counts as lost, m.
    pub chain_residual_max: f64,
    /// Largest internal force between the grippers before a step is unsafe, N.
    pub internal_force_max: f64,
    /// Length dividing the distance inside the reward's tanh, m (the paper's literal form: 1).
    pub distance_scale: f64,
    /// Force dividing |F_env| inside the reward's tanh, N (the paper's literal form: 1).
    pub force_scale: f64,
    /// The reward's dense term: `eq12` (the paper's literal form) or `progress`.
    pub dense_reward: DenseRewardForm,
    /// Weight of the progress form's distance term, no unit.
    pub progress_weight: f64,
    /// Weight of the cost of the policy's position action, ‖a_x‖² per step, no unit.
    pub action_cost: f64,
}

/// The form of the reward's dense term (see `controller::task::DenseReward` for why two).
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum DenseRewardForm {
    /// Paper Eq. 12: `1.05 − tanh(d/s_d) − w·tanh(|F|/s_F)` every step.
    Eq12,
    /// `k·(tanh(d_prev/s_d) − tanh(d/s_d)) − w·tanh(|F|/s_F)`: only getting closer pays.
    Progress,
}

/// What the outer impedance loop does: the paper's method and two of its baselines.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum OuterImpedanceMode {
    /// The policy sets damping and stiffness every high-level step (LAC).
    Variable,
    /// Damping and stiffness stay at `fixed_damping`, `fixed_stiffness` (LAC w/ fixed Imp).
    Fixed,
    /// No outer impedance: the object follows the plan (the SAC baseline).
    Off,
}

/// `[layout]`: where the arms stand and how they hold the peg.
#[derive(Deserialize, Debug, Clone, PartialEq)]
pub struct LayoutConfig {
    /// Distance between the two arms' bases along world x, m.
    pub base_separation: f64,
    /// Flange to tool centre point (the gripper), m.
    pub tool_length: f64,
    /// Height of the grasp points above the peg's centroid along its axis, m.
    pub grasp_height: f64,
}

/// How a policy output maps onto an impedance range.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum ImpedanceScale {
    /// Evenly in the logarithm of the value.
    Log,
    /// Evenly in the value.
    Linear,
}

/// `[controller]`: the double-loop impedance controller and the PD planner (paper III.B, IV.B).
#[derive(Deserialize, Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// What the outer impedance loop does.
    pub outer_impedance: OuterImpedanceMode,
    /// Desired inertia of the outer (object) impedance along x, y, z, kg.
    pub outer_mass: [f64; 3],
    /// Limits `[min, max]` of the outer damping the policy may set, N·s/m.
    pub outer_damping_range: [f64; 2],
    /// Limits `[min, max]` of the outer stiffness the policy may set, N/m.
    pub outer_stiffness_range: [f64; 2],
    /// How policy outputs map onto those ranges.
    pub impedance_scale: ImpedanceScale,
    /// Outer damping along x, y, z for the fixed-impedance baseline, N·s/m; inside its range.
    pub fixed_damping: [f64; 3],
    /// Outer stiffness along x, y, z for the fixed-impedance baseline, N/m; inside its range.
    pub fixed_stiffness: [f64; 3],
    /// Desired inertia of each arm's inner impedance: x, y, z in kg, then rotations in kg·m².
    pub inner_mass: [f64; 6],
    /// Inner damping: x, y, z in N·s/m, then rotations in N·m·s/rad.
    pub inner_damping: [f64; 6],
    /// Inner stiffness: x, y, z in N/m, then rotations in N·m/rad.
    pub inner_stiffness: [f64; 6],
    /// Largest object position change per high-level step, m.
    pub max_step: f64,
    /// Proportional gain of the PD position planner, per high-level step.
    pub planner_kp: f64,
    /// Derivative gain of the PD position planner, per high-level step.
    pub planner_kd: f64,
    /// Speed limit of the PD position planner, m/s.
    pub planner_max_speed: f64,
    /// What the planner does when the committed peg stalls on the hole's face (not in the
    /// paper: `off`).
    pub planner_search: PlannerSearch,
    /// Speed of the searching planner's descent through the 10 mm above the mouth, m/s.
    pub search_approach_speed: f64,
    /// Radial distance between the search spiral's turns, m.
    pub search_pitch: f64,
    /// Speed along the search spiral, m/s.
    pub search_speed: f64,
    /// How far below the peg's height the planner's target presses while searching, m.
    pub search_press: f64,
    /// The search spiral's largest radius, m.
    pub search_radius: f64,
    /// Time without descending that makes a stall, s; at least one high-level step.
    pub search_stall_time: f64,
    /// Which entries of the policy's position action act while the planner walks the spiral
    /// (not in the paper: `full`).
    pub search_residual: SearchResidualMode,
}

/// What the planner does when the committed peg stalls on the hole's face.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum PlannerSearch {
    /// Keeps heading for the goal (the paper's planner).
    Off,
    /// Walks an Archimedean spiral around the nominal axis (`controller::insertion`).
    Spiral,
}

/// Which entries of the policy's position action act while the planner walks its spiral.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum SearchResidualMode {
    /// All three, as on every other step.
    Full,
    /// Only the one along the hole's axis: the spiral alone moves the peg across the face.
    Axial,
}

/// `[sim]`: the physics simulation.
#[derive(Deserialize, Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Physics time step, s; equals `1 / task.low_level_hz`.
    pub dt: f64,
    /// Rapier steps of `dt / substeps` per physics step, each with one solver iteration and
    /// fresh contacts; the sensors average over them.
    pub substeps: u32,
    /// Gravity along world z, m/s².
    pub gravity: f64,
    /// Mass of the peg, kg.
    pub peg_mass: f64,
    /// Radius of the peg, m.
    pub peg_radius: f64,
    /// Length of the peg, m.
    pub peg_length: f64,
    /// Diametral clearance between peg and hole, m.
    pub hole_clearance: f64,
    /// Depth of the hole, m.
    pub hole_depth: f64,
    /// Coulomb friction coefficient between peg and hole.
    pub friction: f64,
    /// Stiffness of the hole's mount in the default environment, N/m.
    pub mount_stiffness: f64,
    /// Damping of the hole's mount in the default environment, N·s/m.
    pub mount_damping: f64,
    /// Range `[min, max]` of the mount stiffness training episodes draw from, log-uniformly,
    /// N/m; contains `mount_stiffness`. A range of width 0 (with `train_mount_damping`'s) draws
    /// nothing: every training episode has the default mount.
    pub train_mount_stiffness: [f64; 2],
    /// Range `[min, max]` of the mount damping training episodes draw from, log-uniformly,
    /// N·s/m; contains `mount_damping`.
    pub train_mount_damping: [f64; 2],
    /// Fraction of training episodes, in `[0, 1]`, whose mount is a corner of those ranges (each
    /// of stiffness and damping at one end of its range, the four corners equally likely)
    /// instead of a log-uniform draw. Above 0 it needs a range of non-zero width.
    pub train_mount_corner_fraction: f64,
    /// What the simulation reports as `F_env`, the observation's force and the wrench `F_max`
    /// is checked against.
    pub env_force: EnvForce,
    /// Standard deviation of the noise on each measured force component, N.
    pub force_noise_std: f64,
    /// Constant bias on the measured force along x, y, z, N.
    pub force_bias: [f64; 3],
    /// Test environments (paper V.B, Tables II and III); at least one, names unique.
    pub materials: Vec<Material>,
}

/// Where the simulation's `F_env` comes from.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum EnvForce {
    /// The mount's exact wrench on the hole block: a sensor under the hole, seen through the
    /// block's mass and spring.
    Mount,
    /// Estimated from both wrist wrenches and the object model (paper Eq. 2), as the robot
    /// bridge estimates it on real arms.
    Wrists,
}

/// One test environment: how the hole is mounted (`[[sim.materials]]`).
#[derive(Deserialize, Debug, Clone, PartialEq)]
pub struct Material {
    /// Name, unique among the materials: 1-64 characters of `[a-z0-9_-]`.
    pub name: String,
    /// Stiffness of the hole's mount, N/m.
    pub mount_stiffness: f64,
    /// Damping of the hole's mount, N·s/m.
    pub mount_damping: f64,
}

/// The optimizer the learner uses.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Optimizer {
    /// Adam (Table I).
    Adam,
}

/// The reinforcement-learning algorithm.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum AlgorithmKind {
    /// Soft Actor-Critic with automatic entropy tuning (LAC and its SAC ablations).
    Sac,
    /// Twin Delayed DDPG on the same networks (the paper's TD3 baseline).
    Td3,
}

/// How the force history reaches the networks.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum EncoderKind {
    /// An LSTM over the whole history, then a linear layer (LAC).
    Lstm,
    /// Only the last force sample (LAC w/o LSTM).
    Last,
}

/// `[sac]`: Soft Actor-Critic with an LSTM force encoder (paper IV.C, Table I).
#[derive(Deserialize, Debug, Clone, PartialEq)]
pub struct SacConfig {
    /// The algorithm: `sac` (LAC) or `td3` (the TD3 baseline).
    pub algorithm: AlgorithmKind,
    /// The force encoder: `lstm` (LAC) or `last` (LAC w/o LSTM).
    pub encoder: EncoderKind,
    /// Hidden size of the LSTM over the force sequence (Table I: 16).
    pub lstm_hidden: usize,
    /// Size of the force feature vector after the LSTM (Table I: 3).
    pub force_features: usize,
    /// Hidden layer widths of the actor (Table I: 256, 256).
    pub actor_hidden: Vec<usize>,
    /// Hidden layer widths of each critic (Table I: 256, 256).
    pub critic_hidden: Vec<usize>,
    /// Actor learning rate (Table I: 1e-3).
    pub actor_lr: f64,
    /// Critic learning rate (Table I: 5e-4).
    pub critic_lr: f64,
    /// Learning rate of the entropy temperature.
    pub alpha_lr: f64,
    /// Optimizer (Table I: Adam).
    pub optimizer: Optimizer,
    /// Replay buffer capacity, transitions (Table I: 1e6).
    pub replay_capacity: usize,
    /// Discount γ (Table I: 0.995).
    pub gamma: f64,
    /// Polyak factor 1 - τ of the target networks (Table I: 0.995).
    pub polyak: f64,
    /// Minibatch size, transitions (Table I: 128).
    pub batch_size: usize,
    /// Environment steps of a training run (Table I: 1e6).
    pub max_env_steps: u64,
    /// Whether the entropy temperature is tuned automatically.
    pub auto_entropy: bool,
    /// Starting entropy temperature.
    pub initial_alpha: f64,
    /// Environment steps with random actions before learning starts.
    pub warmup_steps: u64,
    /// How warm-up actions are drawn: `uniform` in [-1, 1] or `gaussian` around 0.
    pub warmup_actions: WarmupActions,
    /// Standard deviation of the `gaussian` warm-up actions (clipped to [-1, 1]).
    pub warmup_action_std: f64,
    /// How the actor's output heads start: `default` or `residual`.
    pub actor_init: ActorInit,
    /// `log σ` of every action entry of a `residual` actor at the start.
    pub initial_log_std: f64,
    /// Updates that train the critics only, before the actor and α start learning.
    pub critic_burn_in: u64,
}

/// How the actor's output heads are initialised.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum ActorInit {
    /// PyTorch's default initialisation of every layer.
    Default,
    /// The mean head scaled down to start near zero and `log σ` at `sac.initial_log_std`: the
    /// policy starts as a small residual on the PD planner.
    Residual,
}

/// How the warm-up's random actions are drawn.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum WarmupActions {
    /// Uniform in [-1, 1] on every entry (the usual SAC warm-up).
    Uniform,
    /// A Gaussian around 0, clipped to [-1, 1]: for the hybrid policy, the planner's own motion
    /// and mid-range impedance with perturbations around them.
    Gaussian,
}

impl Config {
    /// Checks every range and cross-field rule; errors name the origin `config`.
    ///
    /// [`load`] and [`from_str`] already call this (naming the file instead); call it again after
    /// changing a config in code.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_as("config")
    }

    fn validate_as(&self, origin: &str) -> Result<(), ConfigError> {
        let section = |name: &str| Check {
            origin,
            section: name.to_owned(),
        };
        let Config {
            run,
            task,
            controller,
            layout,
            sim,
            sac,
        } = self;
        check_run(&section("run"), run)?;
        check_task(&section("task"), task)?;
        check_controller(&section("controller"), controller)?;
        check_layout(&section("layout"), layout)?;
        check_sim(&section("sim"), sim, task)?;
        check_sac(&section("sac"), sac)
    }
}

fn check_run(c: &Check<'_>, run: &RunConfig) -> Result<(), ConfigError> {
    let RunConfig { name, seed: _ } = run;
    c.name("name", name)
}

fn check_task(c: &Check<'_>, task: &TaskConfig) -> Result<(), ConfigError> {
    let TaskConfig {
        high_level_hz,
        low_level_hz,
        episode_steps,
        target_center,
        target_box,
        hole_error_mm,
        train_hole_error_fraction,
        insertion_depth,
        f_max,
        f_max_window,
        contact_weight,
        success_bonus,
        time_bonus,
        unsafe_penalty,
        chain_residual_max,
        internal_force_max,
        distance_scale,
        force_scale,
        dense_reward: _,
        progress_weight,
        action_cost,
    } = *task;
    c.range("high_level_hz", high_level_hz, closed(1, 1000))?;
    c.range("low_level_hz", low_level_hz, closed(1, 10_000))?;
    c.rule("low_level_hz", low_level_hz % high_level_hz == 0, || {
        format!(
            "= {low_level_hz} is not an integer multiple of `task.high_level_hz` = {high_level_hz}"
        )
    })?;
    c.range("episode_steps", episode_steps, closed(1, 100_000))?;
    c.each("target_center", &target_center, closed(-2.0, 2.0))?;
    c.each("target_box", &target_box, closed(0.0, 2.0))?;
    c.ordered("hole_error_mm", hole_error_mm, closed(0.0, 20.0), false)?;
    c.range(
        "train_hole_error_fraction",
        train_hole_error_fraction,
        closed(0.0, 1.0),
    )?;
    c.range("insertion_depth", insertion_depth, left_open(0.0, 0.2))?;
    c.range("f_max", f_max, left_open(0.0, 1e4))?;
    c.range("f_max_window", f_max_window, closed(1, 64))?;
    c.range("contact_weight", contact_weight, closed(0.0, 10.0))?;
    c.range("success_bonus", success_bonus, closed(0.0, 1e4))?;
    c.range("time_bonus", time_bonus, closed(0.0, 1e4))?;
    c.range("unsafe_penalty", unsafe_penalty, closed(-1e4, 0.0))?;
    c.range(
        "chain_residual_max",
        chain_residual_max,
        left_open(0.0, 0.1),
    )?;
    c.range(
        "internal_force_max",
        internal_force_max,
        left_open(0.0, 1e4),
    )?;
    c.range("distance_scale", distance_scale, left_open(0.0, 10.0))?;
    c.range("force_scale", force_scale, left_open(0.0, 1e3))?;
    c.range("progress_weight", progress_weight, closed(0.0, 1e4))?;
    c.range("action_cost", action_cost, closed(0.0, 1e3))
}

fn check_layout(c: &Check<'_>, layout: &LayoutConfig) -> Result<(), ConfigError> {
    let LayoutConfig {
        base_separation,
        tool_length,
        grasp_height,
    } = *layout;
    c.range("base_separation", base_separation, left_open(0.2, 2.0))?;
    c.range("tool_length", tool_length, closed(0.0, 0.5))?;
    c.range("grasp_height", grasp_height, closed(-0.5, 0.5))
}

fn check_controller(c: &Check<'_>, controller: &ControllerConfig) -> Result<(), ConfigError> {
    let ControllerConfig {
        outer_impedance: _,
        outer_mass,
        outer_damping_range,
        outer_stiffness_range,
        impedance_scale: _,
        fixed_damping,
        fixed_stiffness,
        inner_mass,
        inner_damping,
        inner_stiffness,
        max_step,
        planner_kp,
        planner_kd,
        planner_max_speed,
        planner_search: _,
        search_approach_speed,
        search_pitch,
        search_speed,
        search_press,
        search_radius,
        search_stall_time,
        search_residual: _,
    } = *controller;
    let (mass, damping, stiffness) = (
        left_open(0.0, 1e3),
        left_open(0.0, 1e6),
        left_open(0.0, 1e7),
    );
    c.each("outer_mass", &outer_mass, mass)?;
    c.ordered("outer_damping_range", outer_damping_range, damping, true)?;
    c.ordered(
        "outer_stiffness_range",
        outer_stiffness_range,
        stiffness,
        true,
    )?;
    c.inside(
        "fixed_damping",
        &fixed_damping,
        "outer_damping_range",
        outer_damping_range,
    )?;
    c.inside(
        "fixed_stiffness",
        &fixed_stiffness,
        "outer_stiffness_range",
        outer_stiffness_range,
    )?;
    c.each("inner_mass", &inner_mass, mass)?;
    c.each("inner_damping", &inner_damping, damping)?;
    c.each("inner_stiffness", &inner_stiffness, stiffness)?;
    c.range("max_step", max_step, left_open(0.0, 0.05))?;
    c.range("planner_kp", planner_kp, left_open(0.0, 1.0))?;
    c.range("planner_kd", planner_kd, closed(0.0, 1.0))?;
    c.range("planner_max_speed", planner_max_speed, left_open(0.0, 1.0))?;
    c.range(
        "search_approach_speed",
        search_approach_speed,
        left_open(0.0, 1.0),
    )?;
    c.range("search_pitch", search_pitch, left_open(0.0, 0.05))?;
    c.range("search_speed", search_speed, left_open(0.0, 1.0))?;
    c.range("search_press", search_press, closed(0.0, 0.05))?;
    c.range("search_radius", search_radius, left_open(0.0, 0.1))?;
    c.range("search_stall_time", search_stall_time, left_open(0.0, 10.0))
}

fn check_sim(c: &Check<'_>, sim: &SimConfig, task: &TaskConfig) -> Result<(), ConfigError> {
    let SimConfig {
        dt,
        substeps,
        gravity,
        peg_mass,
        peg_radius,
        peg_length,
        hole_clearance,
        hole_depth,
        friction,
        mount_stiffness,
        mount_damping,
        train_mount_stiffness,
        train_mount_damping,
        train_mount_corner_fraction,
        env_force: _,
        force_noise_std,
        force_bias,
        ref materials,
    } = *sim;
    c.range("dt", dt, left_open(0.0, 0.01))?;
    let period = 1.0 / f64::from(task.low_level_hz);
    c.rule("dt", (dt - period).abs() <= 1e-9, || {
        format!("= {dt} must equal 1 / `task.low_level_hz` = {period}")
    })?;
    c.range("substeps", substeps, closed(1, 64))?;
    c.range("gravity", gravity, closed(-20.0, 0.0))?;
    c.range("peg_mass", peg_mass, left_open(0.0, 5.0))?;
    c.range("peg_radius", peg_radius, left_open(0.0, 0.2))?;
    c.range("peg_length", peg_length, left_open(0.0, 2.0))?;
    c.range("hole_clearance", hole_clearance, left_open(0.0, 0.02))?;
    c.range("hole_depth", hole_depth, left_open(0.0, 0.5))?;
    c.range("friction", friction, closed(0.0, 2.0))?;
    let (mount_k, mount_b) = (left_open(0.0, 1e8), closed(0.0, 1e6));
    c.range("mount_stiffness", mount_stiffness, mount_k)?;
    c.range("mount_damping", mount_damping, mount_b)?;
    c.ordered(
        "train_mount_stiffness",
        train_mount_stiffness,
        mount_k,
        false,
    )?;
    c.contains(
        "train_mount_stiffness",
        train_mount_stiffness,
        "mount_stiffness",
        mount_stiffness,
    )?;
    // Log-uniform: a damping range that draws needs a lower end above 0.
    c.ordered("train_mount_damping", train_mount_damping, mount_b, false)?;
    c.rule(
        "train_mount_damping",
        train_mount_damping[0] > 0.0 || train_mount_damping[1] == 0.0,
        || "must start above 0 when it is a range (drawn log-uniformly)".to_owned(),
    )?;
    c.contains(
        "train_mount_damping",
        train_mount_damping,
        "mount_damping",
        mount_damping,
    )?;
    c.range(
        "train_mount_corner_fraction",
        train_mount_corner_fraction,
        closed(0.0, 1.0),
    )?;
    let draws = train_mount_stiffness[0] < train_mount_stiffness[1]
        || train_mount_damping[0] < train_mount_damping[1];
    c.rule(
        "train_mount_corner_fraction",
        train_mount_corner_fraction == 0.0 || draws,
        || {
            format!(
                "= {train_mount_corner_fraction} needs `sim.train_mount_stiffness` or \
                 `sim.train_mount_damping` to be a range of non-zero width (there are no corners \
                 to draw)"
            )
        },
    )?;
    c.range("force_noise_std", force_noise_std, closed(0.0, 100.0))?;
    c.each("force_bias", &force_bias, closed(-100.0, 100.0))?;
    c.rule("materials", !materials.is_empty(), || {
        "must list at least one material".to_owned()
    })?;
    let mut names = HashSet::new();
    for (i, material) in materials.iter().enumerate() {
        let Material {
            name,
            mount_stiffness,
            mount_damping,
        } = material;
        let c = c.within(&format!("materials[{i}]"));
        c.name("name", name)?;
        c.rule("name", names.insert(name.as_str()), || {
            format!("= {name:?} is used by an earlier material: names must be unique")
        })?;
        c.range("mount_stiffness", *mount_stiffness, mount_k)?;
        c.range("mount_damping", *mount_damping, mount_b)?;
    }
    Ok(())
}

fn check_sac(c: &Check<'_>, sac: &SacConfig) -> Result<(), ConfigError> {
    let SacConfig {
        algorithm: _,
        encoder: _,
        lstm_hidden,
        force_features,
        ref actor_hidden,
        ref critic_hidden,
        actor_lr,
        critic_lr,
        alpha_lr,
        optimizer: _,
        replay_capacity,
        gamma,
        polyak,
        batch_size,
        max_env_steps,
        auto_entropy: _,
        initial_alpha,
        warmup_steps,
        warmup_actions: _,
        warmup_action_std,
        actor_init: _,
        initial_log_std,
        critic_burn_in,
    } = *sac;
    c.range("lstm_hidden", lstm_hidden, closed(1, 1024))?;
    c.range("force_features", force_features, closed(1, 256))?;
    c.layers("actor_hidden", actor_hidden)?;
    c.layers("critic_hidden", critic_hidden)?;
    c.range("actor_lr", actor_lr, open(0.0, 1.0))?;
    c.range("critic_lr", critic_lr, open(0.0, 1.0))?;
    c.range("alpha_lr", alpha_lr, open(0.0, 1.0))?;
    c.range("replay_capacity", replay_capacity, closed(1, 100_000_000))?;
    c.range("gamma", gamma, open(0.0, 1.0))?;
    c.range("polyak", polyak, open(0.0, 1.0))?;
    c.range("batch_size", batch_size, closed(1, 65_536))?;
    c.range("max_env_steps", max_env_steps, closed(1, 10_000_000_000))?;
    c.range("initial_alpha", initial_alpha, left_open(0.0, 10.0))?;
    c.range("warmup_steps", warmup_steps, closed(0, 10_000_000))?;
    c.range("warmup_action_std", warmup_action_std, left_open(0.0, 10.0))?;
    c.range("initial_log_std", initial_log_std, closed(-5.0, 2.0))?;
    c.range("critic_burn_in", critic_burn_in, closed(0, 10_000_000))
}

/// An interval of allowed values; each end open or closed.
#[derive(Clone, Copy)]
struct Interval<T> {
    lo: T,
    hi: T,
    lo_open: bool,
    hi_open: bool,
}

/// `[lo, hi]`.
fn closed<T>(lo: T, hi: T) -> Interval<T> {
    Interval {
        lo,
        hi,
        lo_open: false,
        hi_open: false,
    }
}

/// `(lo, hi)`.
fn open<T>(lo: T, hi: T) -> Interval<T> {
    Interval {
        lo,
        hi,
        lo_open: true,
        hi_open: true,
    }
}

/// `(lo, hi]`.
fn left_open<T>(lo: T, hi: T) -> Interval<T> {
    Interval {
        lo,
        hi,
        lo_open: true,
        hi_open: false,
    }
}

impl<T: PartialOrd> Interval<T> {
    /// Whether `value` lies inside; NaN never does.
    fn contains(&self, value: &T) -> bool {
        let above = if self.lo_open {
            *value > self.lo
        } else {
            *value >= self.lo
        };
        let below = if self.hi_open {
            *value < self.hi
        } else {
            *value <= self.hi
        };
        above && below
    }
}

impl<T: Display> Display for Interval<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (open, close) = (
            if self.lo_open { '(' } else { '[' },
            if self.hi_open { ')' } else { ']' },
        );
        write!(f, "{open}{}, {}{close}", self.lo, self.hi)
    }
}

/// The validation helpers for one section; each returns the error for the first key that fails.
///
/// Keys are given relative to the section (`gamma` in `sac`) and reported in full (`sac.gamma`).
struct Check<'a> {
    origin: &'a str,
    section: String,
}

impl<'a> Check<'a> {
    /// The helpers for a table nested in this section, e.g. `materials[2]` in `sim`.
    fn within(&self, table: &str) -> Check<'a> {
        Check {
            origin: self.origin,
            section: self.key(table),
        }
    }

    /// The full dotted path of `key`.
    fn key(&self, key: &str) -> String {
        format!("{}.{key}", self.section)
    }

    /// `key` = `value` must lie in `allowed`.
    fn range<T: PartialOrd + Display>(
        &self,
        key: &str,
        value: T,
        allowed: Interval<T>,
    ) -> Result<(), ConfigError> {
        if allowed.contains(&value) {
            return Ok(());
        }
        Err(ConfigError::OutOfRange {
            origin: self.origin.to_owned(),
            key: self.key(key),
            value: value.to_string(),
            allowed: allowed.to_string(),
        })
    }

    /// Every element `key[i]` must lie in `allowed`.
    fn each<T: PartialOrd + Display + Copy>(
        &self,
        key: &str,
        values: &[T],
        allowed: Interval<T>,
    ) -> Result<(), ConfigError> {
        for (i, value) in values.iter().enumerate() {
            self.range(&format!("{key}[{i}]"), *value, allowed)?;
        }
        Ok(())
    }

    /// `key` = `[min, max]`: both in `allowed`, and `min < max` if `strict`, else `min <= max`.
    fn ordered(
        &self,
        key: &str,
        [min, max]: [f64; 2],
        allowed: Interval<f64>,
        strict: bool,
    ) -> Result<(), ConfigError> {
        self.each(key, &[min, max], allowed)?;
        let (ok, relation) = if strict {
            (min < max, "<")
        } else {
            (min <= max, "<=")
        };
        self.rule(key, ok, || {
            format!("= [{min}, {max}] must have min {relation} max")
        })
    }

    /// Every element `key[i]` must lie inside the range `range_key` = `[min, max]`.
    fn inside(
        &self,
        key: &str,
        values: &[f64],
        range_key: &str,
        [min, max]: [f64; 2],
    ) -> Result<(), ConfigError> {
        for (i, value) in values.iter().enumerate() {
            self.rule(
                &format!("{key}[{i}]"),
                closed(min, max).contains(value),
                || {
                    format!(
                        "= {value} is outside `{}` = [{min}, {max}]",
                        self.key(range_key)
                    )
                },
            )?;
        }
        Ok(())
    }

    /// The range `key` = `[min, max]` must contain `value_key` = `value`.
    fn contains(
        &self,
        key: &str,
        [min, max]: [f64; 2],
        value_key: &str,
        value: f64,
    ) -> Result<(), ConfigError> {
        self.rule(key, closed(min, max).contains(&value), || {
            format!(
                "= [{min}, {max}] must contain `{}` = {value}",
                self.key(value_key)
            )
        })
    }

    /// `key` lists hidden layer widths: at least one, each in `[1, 4096]`.
    fn layers(&self, key: &str, widths: &[usize]) -> Result<(), ConfigError> {
        self.rule(key, !widths.is_empty(), || {
            "must list at least one layer width".to_owned()
        })?;
        self.each(key, widths, closed(1, 4096))
    }

    /// `key` = `value` must be a name: 1-64 characters of `[a-z0-9_-]`.
    fn name(&self, key: &str, value: &str) -> Result<(), ConfigError> {
        let allowed =
            |b: u8| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-';
        let ok = (1..=64).contains(&value.len()) && value.bytes().all(allowed);
        self.rule(key, ok, || {
            format!("= {value:?} must be 1-64 characters of [a-z0-9_-]")
        })
    }

    /// `key` breaks a rule unless `ok`; `reason` says how.
    fn rule(
        &self,
        key: &str,
        ok: bool,
        reason: impl FnOnce() -> String,
    ) -> Result<(), ConfigError> {
        if ok {
            return Ok(());
        }
        Err(ConfigError::Invalid {
            origin: self.origin.to_owned(),
            key: self.key(key),
            reason: reason(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml");

    fn shipped_text() -> String {
        std::fs::read_to_string(SHIPPED).expect("configs/lac.toml is readable")
    }

    /// The shipped config with the line starting `old` (after trimming) replaced by `new`.
    fn edited(old: &str, new: &str) -> String {
        let text = shipped_text();
        let mut found = 0;
        let lines: Vec<&str> = text
            .lines()
            .map(|line| {
                if line.trim_start().starts_with(old) {
                    found += 1;
                    new
                } else {
                    line
                }
            })
            .collect();
        assert_eq!(found, 1, "expected one line starting with {old:?}");
        lines.join("\n")
    }

    fn error_of(text: &str) -> String {
        from_str(text, "lac.toml")
            .expect_err("config should be rejected")
            .to_string()
    }

    #[test]
    fn shipped_config_loads_and_validates() {
        let config = load(Path::new(SHIPPED)).expect("shipped config is valid");
        config.validate().expect("and stays valid");
        assert_eq!(config.task.high_level_hz, 20);
        assert_eq!(config.sac.actor_hidden, vec![256, 256]);
        assert_eq!(config.controller.impedance_scale, ImpedanceScale::Log);
        let names: Vec<&str> = config
            .sim
            .materials
            .iter()
            .map(|m| m.name.as_str())
            .collect();
        assert_eq!(names, ["kl_bl", "kl_bs", "ks_bl", "ks_bs"]);
    }

    #[test]
    fn unknown_nested_keys_are_all_reported_with_full_paths() {
        let text = edited(
            "outer_mass =",
            "outer_mass = [1.0, 1.0, 1.0]\nouter_mas = 1.0",
        ) + "\n[[sim.materials]]\nname = \"x\"\nmount_stiffness = 1.0\nmount_damping = 1.0\ncolour = 3\n";
        let err = from_str(&text, "lac.toml").unwrap_err();
        let ConfigError::UnknownKeys { keys, .. } = &err else {
            panic!("expected UnknownKeys, got {err}");
        };
        assert_eq!(keys, &["controller.outer_mas", "sim.materials[4].colour"]);
        assert_eq!(
            err.to_string(),
            "lac.toml: unknown keys `controller.outer_mas`, `sim.materials[4].colour`"
        );
    }

    #[test]
    fn misspelt_key_is_reported_before_the_key_it_leaves_missing() {
        let text = edited("outer_mass =", "outr_mass = [1.0, 1.0, 1.0]");
        assert_eq!(
            error_of(&text),
            "lac.toml: unknown key `controller.outr_mass`"
        );
    }

    #[test]
    fn type_errors_keep_the_toml_message() {
        let err = error_of(&edited("gamma =", "gamma = \"high\""));
        assert!(
            err.starts_with("lac.toml: TOML parse error at line"),
            "{err}"
        );
        assert!(err.contains("gamma"), "{err}");
        assert!(err.contains("invalid type"), "{err}");
    }

    #[test]
    fn missing_key_is_a_parse_error() {
        let err = error_of(&edited("polyak =", ""));
        assert!(err.contains("missing field `polyak`"), "{err}");
    }

    #[test]
    fn range_errors_name_the_key_and_the_range() {
        let cases = [
            (
                "gamma =",
                "gamma = 1.5",
                "`sac.gamma` = 1.5 is out of range: allowed (0, 1)",
            ),
            (
                "high_level_hz =",
                "high_level_hz = 0",
                "`task.high_level_hz` = 0 is out of range: allowed [1, 1000]",
            ),
            (
                "insertion_depth =",
                "insertion_depth = 0.3",
                "`task.insertion_depth` = 0.3 is out of range: allowed (0, 0.2]",
            ),
            (
                "unsafe_penalty =",
                "unsafe_penalty = 1.0",
                "`task.unsafe_penalty` = 1 is out of range: allowed [-10000, 0]",
            ),
            (
                "target_center =",
                "target_center = [0.0, 3.0, 0.0]",
                "`task.target_center[1]` = 3 is out of range: allowed [-2, 2]",
            ),
            (
                "friction =",
                "friction = nan",
                "`sim.friction` = NaN is out of range: allowed [0, 2]",
            ),
            (
                "search_pitch =",
                "search_pitch = 0.0",
                "`controller.search_pitch` = 0 is out of range: allowed (0, 0.05]",
            ),
            (
                "train_mount_corner_fraction =",
                "train_mount_corner_fraction = 1.5",
                "`sim.train_mount_corner_fraction` = 1.5 is out of range: allowed [0, 1]",
            ),
            (
                "actor_hidden =",
                "actor_hidden = [256, 0]",
                "`sac.actor_hidden[1]` = 0 is out of range: allowed [1, 4096]",
            ),
        ];
        for (old, new, expected) in cases {
            assert_eq!(error_of(&edited(old, new)), format!("lac.toml: {expected}"));
        }
    }

    #[test]
    fn cross_field_rules_name_the_key() {
        let cases = [
            (
                "low_level_hz =",
                "low_level_hz = 510",
                "`task.low_level_hz` = 510 is not an integer multiple",
            ),
            (
                "dt =",
                "dt = 0.001",
                "`sim.dt` = 0.001 must equal 1 / `task.low_level_hz` = 0.002",
            ),
            (
                "fixed_damping =",
                "fixed_damping = [400.0, 10.0, 400.0]",
                "`controller.fixed_damping[1]` = 10 is outside `controller.outer_damping_range`",
            ),
            (
                "fixed_stiffness =",
                "fixed_stiffness = [1000.0, 1000.0, 6000.0]",
                "`controller.fixed_stiffness[2]` = 6000 is outside",
            ),
            (
                "outer_damping_range =",
                "outer_damping_range = [500.0, 500.0]",
                "`controller.outer_damping_range` = [500, 500] must have min < max",
            ),
            (
                "train_mount_stiffness =",
                "train_mount_stiffness = [5000.0, 10000.0]",
                "`sim.train_mount_stiffness` = [5000, 10000] must contain `sim.mount_stiffness` = 20000",
            ),
            (
                "train_mount_damping =",
                "train_mount_damping = [0.0, 2000.0]",
                "`sim.train_mount_damping` must start above 0 when it is a range",
            ),
            (
                "train_mount_corner_fraction =",
                "train_mount_corner_fraction = 0.25",
                "`sim.train_mount_corner_fraction` = 0.25 needs `sim.train_mount_stiffness` or \
                 `sim.train_mount_damping` to be a range of non-zero width",
            ),
            (
                "hole_error_mm =",
                "hole_error_mm = [5.0, 1.0]",
                "`task.hole_error_mm` = [5, 1] must have min <= max",
            ),
            (
                "name = \"ks_bs\"",
                "name = \"kl_bl\"",
                "`sim.materials[3].name` = \"kl_bl\" is used by an earlier material",
            ),
            (
                "name = \"lac\"",
                "name = \"LAC run\"",
                "`run.name` = \"LAC run\" must be 1-64 characters",
            ),
            (
                "critic_hidden =",
                "critic_hidden = []",
                "`sac.critic_hidden` must list at least one layer width",
            ),
        ];
        for (old, new, expected) in cases {
            let err = from_str(&edited(old, new), "lac.toml").unwrap_err();
            assert!(matches!(err, ConfigError::Invalid { .. }), "{err}");
            let err = err.to_string();
            assert!(err.starts_with(&format!("lac.toml: {expected}")), "{err}");
        }
    }

    #[test]
    fn materials_must_not_be_empty() {
        let text = shipped_text();
        let start = text
            .find("[[sim.materials]]")
            .expect("shipped config has materials");
        let end = text.find("[sac]").expect("shipped config has [sac]");
        let without = format!("{}materials = []\n{}", &text[..start], &text[end..]);
        assert_eq!(
            error_of(&without),
            "lac.toml: `sim.materials` must list at least one material"
        );
    }

    #[test]
    fn unreadable_file_names_the_path() {
        let err = load(Path::new("/nonexistent/lac.toml")).unwrap_err();
        assert!(matches!(err, ConfigError::Io { .. }));
        assert_eq!(err.to_string(), "cannot read config /nonexistent/lac.toml");
    }

    #[test]
    fn every_shipped_config_loads_and_the_ablations_differ_where_they_say() {
        let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs"));
        let lac = load(&dir.join("lac.toml")).expect("lac.toml");
        let load_named = |name: &str| load(&dir.join(name)).unwrap_or_else(|e| panic!("{e}"));
        let td3 = load_named("td3.toml");
        assert_eq!(td3.sac.algorithm, AlgorithmKind::Td3);
        assert_eq!(
            (td3.sac.encoder, &td3.controller),
            (lac.sac.encoder, &lac.controller)
        );
        let sac = load_named("sac.toml");
        assert_eq!(sac.controller.outer_impedance, OuterImpedanceMode::Off);
        assert_eq!(sac.sac, lac.sac);
        let fixed = load_named("lac-fixed-imp.toml");
        assert_eq!(fixed.controller.outer_impedance, OuterImpedanceMode::Fixed);
        let no_lstm = load_named("lac-no-lstm.toml");
        assert_eq!(no_lstm.sac.encoder, EncoderKind::Last);
        assert_eq!(lac.task.dense_reward, DenseRewardForm::Progress);
        let eq12 = load_named("lac-eq12.toml");
        assert_eq!(eq12.task.dense_reward, DenseRewardForm::Eq12);
        assert_eq!(
            (eq12.task.distance_scale, eq12.task.force_scale),
            (1.0, 1.0)
        );
        assert_eq!((&eq12.sac, &eq12.sim), (&lac.sac, &lac.sim));
        // The search runs LAC's checkpoints: the same networks and task, its planner only, and
        // a run of its own so that training with it never writes into LAC's.
        assert_eq!(lac.controller.planner_search, PlannerSearch::Off);
        let search = load_named("lac-search.toml");
        assert_eq!(search.controller.planner_search, PlannerSearch::Spiral);
        assert_ne!(search.run.name, lac.run.name);
        assert_eq!(
            (&search.task, &search.sim, &search.sac),
            (&lac.task, &lac.sim, &lac.sac)
        );
        let planner_only = ControllerConfig {
            planner_search: PlannerSearch::Off,
            ..search.controller.clone()
        };
        assert_eq!(planner_only, lac.controller);
        // The bridge's variants change only how F_env is measured and which mounts train.
        assert_eq!(lac.sim.env_force, EnvForce::Mount);
        let search_hole = load_named("lac-search-hole-error.toml");
        let bridge = load_named("lac-bridge.toml");
        assert_eq!(
            (bridge.sim.env_force, bridge.sim.force_noise_std),
            (EnvForce::Wrists, 0.3)
        );
        let measured_as_mount = SimConfig {
            env_force: EnvForce::Mount,
            force_noise_std: 0.0,
            ..bridge.sim.clone()
        };
        assert_eq!(measured_as_mount, search_hole.sim);
        assert_eq!(bridge.task.f_max_window, 5, "F_max judges 10 ms");
        let judged_per_sample = TaskConfig {
            f_max_window: 1,
            ..bridge.task.clone()
        };
        assert_eq!(
            (&judged_per_sample, &bridge.controller, &bridge.sac),
            (&search_hole.task, &search_hole.controller, &search_hole.sac)
        );
        let materials = load_named("lac-bridge-materials.toml");
        for m in &materials.sim.materials {
            let [k, b] = [
                materials.sim.train_mount_stiffness,
                materials.sim.train_mount_damping,
            ];
            assert!(
                closed(k[0], k[1]).contains(&m.mount_stiffness),
                "{}",
                m.name
            );
            assert!(closed(b[0], b[1]).contains(&m.mount_damping), "{}", m.name);
        }
        // The axial search changes the residual during the spiral only; every other config
        // keeps the whole residual.
        let axial = load_named("lac-bridge-axial.toml");
        assert_eq!(axial.controller.search_residual, SearchResidualMode::Axial);
        let whole = ControllerConfig {
            search_residual: SearchResidualMode::Full,
            ..axial.controller.clone()
        };
        assert_eq!(
            (&whole, &axial.task, &axial.sim, &axial.sac),
            (
                &materials.controller,
                &materials.task,
                &materials.sim,
                &materials.sac
            )
        );
        // The corners recipe differs from the materials one in its training mounts alone, and
        // its axial test from it in the residual alone.
        let corners = load_named("lac-bridge-corners.toml");
        assert_eq!(materials.sim.train_mount_corner_fraction, 0.0);
        assert_eq!(corners.sim.train_mount_corner_fraction, 0.5);
        let drawn_alone = SimConfig {
            train_mount_corner_fraction: 0.0,
            ..corners.sim.clone()
        };
        assert_eq!(
            (
                &drawn_alone,
                &corners.task,
                &corners.controller,
                &corners.sac
            ),
            (
                &materials.sim,
                &materials.task,
                &materials.controller,
                &materials.sac
            )
        );
        let corners_axial = load_named("lac-bridge-corners-axial.toml");
        assert_eq!(
            (
                &corners_axial.controller,
                &corners_axial.task,
                &corners_axial.sac
            ),
            (&axial.controller, &axial.task, &axial.sac)
        );
        assert_eq!(corners_axial.sim, corners.sim);
        // The corners recipe trained as tested is its axial test config under a run name of
        // its own: the same task, mounts, controller and learner.
        let train_axial = load_named("lac-bridge-corners-train-axial.toml");
        assert_eq!(
            (
                &train_axial.task,
                &train_axial.sim,
                &train_axial.controller,
                &train_axial.sac
            ),
            (
                &corners_axial.task,
                &corners_axial.sim,
                &corners_axial.controller,
                &corners_axial.sac
            )
        );
        // Its ablations differ from it where the paper's differ from LAC, and nowhere else.
        let axial_fixed = load_named("lac-bridge-corners-train-axial-fixed-imp.toml");
        let axial_no_lstm = load_named("lac-bridge-corners-train-axial-no-lstm.toml");
        let variable = ControllerConfig {
            outer_impedance: train_axial.controller.outer_impedance,
            ..axial_fixed.controller.clone()
        };
        assert_eq!(
            axial_fixed.controller.outer_impedance,
            OuterImpedanceMode::Fixed
        );
        assert_eq!(
            (
                &variable,
                &axial_fixed.task,
                &axial_fixed.sim,
                &axial_fixed.sac
            ),
            (
                &train_axial.controller,
                &train_axial.task,
                &train_axial.sim,
                &train_axial.sac
            )
        );
        let lstm = SacConfig {
            encoder: train_axial.sac.encoder,
            ..axial_no_lstm.sac.clone()
        };
        assert_eq!(axial_no_lstm.sac.encoder, EncoderKind::Last);
        assert_eq!(
            (
                &lstm,
                &axial_no_lstm.task,
                &axial_no_lstm.sim,
                &axial_no_lstm.controller
            ),
            (
                &train_axial.sac,
                &train_axial.task,
                &train_axial.sim,
                &train_axial.controller
            )
        );
        // The fast search runs the train-axial policies with the spiral twice as fast, under
        // their run (so the bridge follows their learner's weights), and differs nowhere else.
        let fast = load_named("lac-bridge-corners-fast-search.toml");
        assert_eq!(
            fast.controller.search_speed,
            2.0 * train_axial.controller.search_speed
        );
        let trained_speed = ControllerConfig {
            search_speed: train_axial.controller.search_speed,
            ..fast.controller.clone()
        };
        assert_eq!(
            (&trained_speed, &fast.task, &fast.sim, &fast.sac, &fast.run),
            (
                &train_axial.controller,
                &train_axial.task,
                &train_axial.sim,
                &train_axial.sac,
                &train_axial.run
            )
        );
        // The force-weighted recipe is the train-axial one with the fast spiral and a heavier,
        // wider force term, under its own run; its two ablations differ from it only where
        // their names say.
        let force = load_named("lac-bridge-force.toml");
        assert_eq!(force.controller, fast.controller);
        assert!(force.task.contact_weight >= 10.0 * train_axial.task.contact_weight);
        assert!(force.task.force_scale > train_axial.task.force_scale);
        let priced_alike = TaskConfig {
            contact_weight: train_axial.task.contact_weight,
            force_scale: train_axial.task.force_scale,
            ..force.task.clone()
        };
        assert_eq!(
            (&priced_alike, &force.sim, &force.sac),
            (&train_axial.task, &train_axial.sim, &train_axial.sac)
        );
        let force_fixed = load_named("lac-bridge-force-fixed-imp.toml");
        assert_eq!(
            force_fixed.controller,
            ControllerConfig {
                outer_impedance: OuterImpedanceMode::Fixed,
                ..force.controller.clone()
            }
        );
        let force_no_lstm = load_named("lac-bridge-force-no-lstm.toml");
        assert_eq!(force_no_lstm.sac.encoder, EncoderKind::Last);
        for c in [&force_fixed, &force_no_lstm] {
            assert_eq!((&c.task, &c.sim), (&force.task, &force.sim));
        }
        assert_eq!(force_no_lstm.controller, force.controller);
        assert_eq!(force_fixed.sac, force.sac);
        let names = [
            &force.run.name,
            &force_fixed.run.name,
            &force_no_lstm.run.name,
            &train_axial.run.name,
        ];
        for (i, a) in names.iter().enumerate() {
            for b in &names[i + 1..] {
                assert_ne!(a, b);
            }
        }
        assert_eq!(lac.controller.search_residual, SearchResidualMode::Full);
        for c in [
            &search_hole,
            &bridge,
            &materials,
            &axial,
            &corners,
            &corners_axial,
            &train_axial,
            &axial_fixed,
            &axial_no_lstm,
        ] {
            assert_ne!(c.run.name, lac.run.name);
        }
        assert_ne!(axial.run.name, materials.run.name);
        assert_ne!(corners.run.name, materials.run.name);
        assert_ne!(corners_axial.run.name, corners.run.name);
        assert_ne!(train_axial.run.name, corners.run.name);
        assert_ne!(train_axial.run.name, corners_axial.run.name);
        assert_ne!(axial_fixed.run.name, train_axial.run.name);
        assert_ne!(axial_no_lstm.run.name, train_axial.run.name);
        assert_ne!(axial_no_lstm.run.name, axial_fixed.run.name);
        for c in [&td3, &sac, &fixed, &no_lstm] {
            assert_ne!(c.run.name, lac.run.name);
            assert_eq!(
                (&c.task, &c.sim, &c.layout),
                (&lac.task, &lac.sim, &lac.layout)
            );
        }
    }

    #[test]
    fn extends_merges_tables_and_names_the_key_of_a_bad_base() {
        let dir = std::env::temp_dir().join(format!("lac-wire-extends-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml");
        std::fs::copy(shipped, dir.join("base.toml")).expect("copy");
        std::fs::write(
            dir.join("over.toml"),
            "extends = \"base.toml\"\n[sac]\ngamma = 0.9\n",
        )
        .expect("write");
        let c = load(&dir.join("over.toml")).expect("merged config");
        assert_eq!(c.sac.gamma, 0.9);
        assert_eq!(
            c.sac.batch_size, 128,
            "the rest of [sac] comes from the base"
        );
        // An override is validated like any key.
        std::fs::write(
            dir.join("bad.toml"),
            "extends = \"base.toml\"\n[sac]\ngamma = 2.0\n",
        )
        .expect("write");
        let err = load(&dir.join("bad.toml")).unwrap_err().to_string();
        assert!(err.contains("`sac.gamma` = 2 is out of range"), "{err}");
        // A file extending itself is stopped, naming the key.
        std::fs::write(dir.join("loop.toml"), "extends = \"loop.toml\"\n").expect("write");
        let err = load(&dir.join("loop.toml")).unwrap_err().to_string();
        assert!(err.contains("`extends`") && err.contains("cycle"), "{err}");
        // A longer cycle names every file in it, and only those.
        std::fs::write(dir.join("entry.toml"), "extends = \"ping.toml\"\n").expect("write");
        std::fs::write(dir.join("ping.toml"), "extends = \"pong.toml\"\n").expect("write");
        std::fs::write(dir.join("pong.toml"), "extends = \"./ping.toml\"\n").expect("write");
        let err = load(&dir.join("entry.toml")).unwrap_err().to_string();
        assert!(
            err.contains("pong.toml") && err.contains("closes a cycle") && !err.contains("entry"),
            "{err}"
        );
        assert_eq!(err.matches("ping.toml").count(), 3, "{err}");
        // A long chain without a cycle loads (the shipped ablations are 8 files deep).
        for i in 0..16 {
            let base = if i == 0 {
                "base.toml".to_owned()
            } else {
                format!("c{}.toml", i - 1)
            };
            let text = format!("extends = \"{base}\"\n[sac]\ngamma = 0.{}\n", 80 + i);
            std::fs::write(dir.join(format!("c{i}.toml")), text).expect("write");
        }
        let c = load(&dir.join("c15.toml")).expect("a 17-file chain");
        assert_eq!(c.sac.gamma, 0.95);
        // `extends` is a file name, not anything else.
        std::fs::write(dir.join("num.toml"), "extends = 3\n").expect("write");
        let err = load(&dir.join("num.toml")).unwrap_err().to_string();
        assert!(err.contains("`extends`"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
