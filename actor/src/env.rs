//! The peg-in-hole task as a [`controller::task::Env`]: episodes on the rapier [`Scene`], driven
//! by the double-loop controller at 500 Hz under a 20 Hz policy.
//!
//! # An episode
//! [`PegInHoleEnv::reset`] draws, from its seed alone, the target (the peg's centroid when fully
//! inserted, uniform in `task.target_box` around `task.target_center`), the hole's mount (one of
//! the scenario's) and, in the hole-error scenario (and in a `task.train_hole_error_fraction` of
//! training episodes, [`EnvParams::training`]), an error of the hole's centre across its axis
//! (uniform in direction, its size uniform in `task.hole_error_mm`); training episodes under a
//! `sim.train_mount_stiffness` or `sim.train_mount_damping` range of non-zero width draw the
//! mount from those ranges instead, log-uniformly. It then builds a fresh scene:
//! the bore's bottom where the fully inserted tip would be, the peg at a fixed start above every
//! possible mouth, and lets it settle. A reset rebuilds the whole world rather than rewinding
//! one, so no solver cache or contact history can carry over: the same seed gives bitwise the
//! same episode whatever ran before.
//!
//! [`PegInHoleEnv::step`] sets the action ([`DoubleLoop::set_action`]) with the planner's target,
//! then runs 25 low-level steps of: measure the sensors, [`DoubleLoop::step`], set the joint
//! targets, one physics step. The planner's target is staged, as a person would insert: a funnel
//! over the (nominal) hole, its height above the mouth falling with the peg's distance from the
//! hole's axis, until the tip is down at the mouth; then the fully inserted goal
//! ([`Insertion::target`]). The agent
//! knows only the nominal hole; in the hole-error scenario it must find the real one by touch.
//!
//! # Observation
//! The motion state of [`controller::insertion`] ([`MOTION_DIM`] entries from the arms'
//! measured joints and sensors, the depth measured against the real hole), and the force
//! history: `F_env` at each of the step's 25 low-level samples, oldest first, 3 channels (the
//! reset observation repeats the settled reading). `F_env` is `sim.env_force`'s: the mount's
//! exact wrench ([`Scene::env_wrench`]) or the robot bridge's estimate from the two wrists
//! ([`DoubleLoop::env_from_wrists`]), noise included either way.
//!
//! # Reward and termination
//! [`controller::task::reward`] with the distance from the peg to the goal at the start and the
//! end of the step and `|F_env|` at its end. A step ends the episode, in this order of
//! precedence: unsafe (`|F_env|`, averaged over the last `task.f_max_window` samples, above
//! `task.f_max`, the arms' two estimates of the peg more
//! than `task.chain_residual_max` apart, or an internal force above `task.internal_force_max`:
//! [`controller::insertion::unsafe_outcome`]), checked at every low-level sample, which stops the step there, or a demanded pose the arms'
//! inverse kinematics cannot reach (`Unreachable`); success (depth at least
//! `task.insertion_depth`); the time limit (`task.episode_steps`, truncation).

use crate::error::EnvError;
use crate::params::{MountParams, SceneParams};
use crate::sim::Scene;
use controller::chain::ObjectEstimate;
use controller::double_loop::{DoubleLoop, DoubleLoopParams, Measured};
use controller::error::ControlError;
use controller::grasp::GraspDecomposition;
use controller::insertion::{
    ForceWindow, Insertion, InsertionParams, MotionInput, internal_force, motion_state,
    unsafe_outcome as unsafe_outcome_of,
};
use controller::se3::Wrench;
use controller::task::{
    Env, Observation, Outcome, RewardInput, RewardParams, Spaces, StepInfo, reward,
};
use controller::ur::Joints;
use lac_wire::config::{Config, EnvForce};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, RngExt, SeedableRng};

pub use controller::insertion::{FORCE_CHANNELS, FORCE_SCALE, MOTION_DIM, MOTION_SCALE};

/// Which hole an episode draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MountChoice {
    /// The default environment: `sim.mount_stiffness`, `sim.mount_damping`.
    Default,
    /// One of `sim.materials`, by index.
    Material(usize),
    /// Any of `sim.materials`, drawn per episode.
    AnyMaterial,
}

/// The test scenario: paper V.B's hole-position error and material environments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Scenario {
    /// Move the hole's centre by a random error across its axis (`task.hole_error_mm`).
    pub hole_error: bool,
    /// Which mount the hole gets.
    pub mount: MountChoice,
}

impl Scenario {
    /// The training scenario: the default mount, no hole error.
    pub const NOMINAL: Scenario = Scenario {
        hole_error: false,
        mount: MountChoice::Default,
    };
}

/// Everything fixed about the environment.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvParams {
    /// The scene (its mount is replaced by the episode's draw).
    pub scene: SceneParams,
    /// The double loop.
    pub control: DoubleLoopParams,
    /// The reward's constants.
    pub reward: RewardParams,
    /// The insertion's rules: episode length, success depth, safety limits, the planner's
    /// staging.
    pub task: InsertionParams,
    /// Centre of the box targets are drawn from, m, world.
    pub target_center: Vector3<f64>,
    /// Size of that box, m.
    pub target_box: Vector3<f64>,
    /// Range `[min, max]` of the hole-centre error, m, or `None` for no error.
    pub hole_error: Option<[f64; 2]>,
    /// Fraction of episodes that get the hole error (with `hole_error` set): 1 in the test
    /// scenario, `task.train_hole_error_fraction` in training. Below 1, each episode draws one
    /// extra number for it; at 1 none, so test episodes are the same draws either way.
    pub hole_error_fraction: f64,
    /// The mounts an episode draws from, uniformly.
    pub mounts: Vec<MountParams>,
    /// Ranges an episode draws its mount from instead, log-uniformly: training under
    /// `sim.train_mount_stiffness` and `sim.train_mount_damping` of non-zero width.
    pub mount_ranges: Option<MountRanges>,
    /// Where `F_env` comes from (`sim.env_force`).
    pub env_force: EnvForce,
    /// Height of the tip at the start above the highest mouth the box allows, m (default 20 mm).
    pub start_clearance: f64,
    /// Physics steps the scene rests after a reset before the first action (default 100).
    pub settle_steps: usize,
}

impl EnvParams {
    /// The environment the config describes, in `scenario`.
    ///
    /// # Panics
    /// If `scenario` names a material index `sim.materials` does not have.
    pub fn from_config(cfg: &Config, scenario: Scenario) -> Self {
        let t = &cfg.task;
        let scene = SceneParams::from_config(cfg);
        let material = |i: usize| {
            let m = &cfg.sim.materials[i];
            MountParams::new(m.mount_stiffness, m.mount_damping)
        };
        let mounts = match scenario.mount {
            MountChoice::Default => vec![scene.mount],
            MountChoice::Material(i) => vec![material(i)],
            MountChoice::AnyMaterial => (0..cfg.sim.materials.len()).map(material).collect(),
        };
        Self {
            scene,
            control: lac_wire::setup::double_loop_params(cfg),
            reward: lac_wire::setup::reward_params(cfg),
            task: InsertionParams {
                peg_half_length: 0.5 * scene.peg.length,
                episode_steps: t.episode_steps as usize,
                insertion_depth: t.insertion_depth,
                f_max: t.f_max,
                f_max_window: t.f_max_window as usize,
                chain_residual_max: t.chain_residual_max,
                internal_force_max: t.internal_force_max,
                approach_clearance: 0.01,
                align_tolerance: 0.001,
                funnel_width: 0.002,
                commit_height: 0.001,
                search: lac_wire::setup::search_params(cfg),
            },
            target_center: Vector3::from(t.target_center),
            target_box: Vector3::from(t.target_box),
            hole_error: scenario
                .hole_error
                .then_some([1e-3 * t.hole_error_mm[0], 1e-3 * t.hole_error_mm[1]]),
            hole_error_fraction: 1.0,
            mounts,
            mount_ranges: None,
            env_force: cfg.sim.env_force,
            start_clearance: 0.02,
            settle_steps: 100,
        }
    }

    /// The environment training episodes run in: the nominal scenario, with the hole off by
    /// `task.hole_error_mm` in a `task.train_hole_error_fraction` of them, and the mount drawn
    /// from `sim.train_mount_stiffness` and `sim.train_mount_damping` when either has a
    /// non-zero width.
    pub fn training(cfg: &Config) -> Self {
        let fraction = cfg.task.train_hole_error_fraction;
        let mut params = Self::from_config(cfg, Scenario::NOMINAL);
        if fraction > 0.0 {
            let mm = cfg.task.hole_error_mm;
            params.hole_error = Some([1e-3 * mm[0], 1e-3 * mm[1]]);
            params.hole_error_fraction = fraction;
        }
        let (k, b) = (cfg.sim.train_mount_stiffness, cfg.sim.train_mount_damping);
        if k[0] < k[1] || b[0] < b[1] {
            params.mount_ranges = Some(MountRanges {
                stiffness: k,
                damping: b,
                corner_fraction: cfg.sim.train_mount_corner_fraction,
            });
        }
        params
    }

    /// The peg's start pose: upright over the box's centre, its tip `start_clearance` above the
    /// highest mouth a target can put.
    pub fn start_pose(&self) -> Isometry3<f64> {
        let c = &self.target_center;
        let z = c.z + 0.5 * self.target_box.z + self.scene.hole.depth + self.start_clearance;
        Isometry3::translation(c.x, c.y, z)
    }

    /// The hole's mouth for a fully inserted peg centroid at `goal`, before any hole error: the
    /// fully inserted tip rests on the bottom, so the mouth is a bore's depth above it, upright.
    /// The nominal episode's hole is `nominal_mouth(&target_center)`.
    pub fn nominal_mouth(&self, goal: &Vector3<f64>) -> Isometry3<f64> {
        let tip = goal + self.scene.peg.tip();
        let mouth = tip + Vector3::new(0.0, 0.0, self.scene.hole.depth);
        Isometry3::from_parts(Translation3::from(mouth), UnitQuaternion::identity())
    }
}

/// Ranges of the hole's mount, drawn log-uniformly (a range of width 0 is that value), or in a
/// fraction of the draws at their corners.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MountRanges {
    /// `[min, max]` of the translational stiffness, N/m; `min > 0`.
    pub stiffness: [f64; 2],
    /// `[min, max]` of the translational damping, N·s/m; `min > 0` unless both are 0.
    pub damping: [f64; 2],
    /// Fraction of the draws, in `[0, 1]`, that take a corner (`sim.train_mount_corner_fraction`).
    pub corner_fraction: f64,
}

impl MountRanges {
    /// One mount. With `corner_fraction` above 0, one number decides whether this draw is a
    /// corner and a second picks which of the four; otherwise (and always at 0, so the draws are
    /// those of plain ranges) stiffness, then damping, each log-uniform in its range.
    pub fn draw(&self, rng: &mut StdRng) -> MountParams {
        if self.corner_fraction > 0.0 && rng.random::<f64>() < self.corner_fraction {
            let corner = rng.random_range(0..4usize);
            return MountParams::new(self.stiffness[corner & 1], self.damping[corner >> 1]);
        }
        // Both draws happen whatever the widths, so one range's width never shifts the other's.
        let mut log_uniform = |[lo, hi]: [f64; 2]| {
            let u = rng.random::<f64>();
            if lo < hi { lo * (hi / lo).powf(u) } else { lo }
        };
        let stiffness = log_uniform(self.stiffness);
        let damping = log_uniform(self.damping);
        MountParams::new(stiffness, damping)
    }
}

/// What one reset drew.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeSetup {
    /// The peg's pose fully inserted in the nominal hole: the goal the agent knows.
    pub goal: Isometry3<f64>,
    /// The hole's mouth as built (the nominal mouth moved by the hole error).
    pub hole: Isometry3<f64>,
    /// The hole-centre error across its axis, m (zero without the error).
    pub hole_error: Vector3<f64>,
    /// The mount the hole got.
    pub mount: MountParams,
}

/// One low-level sample of a step, what [`PegInHoleEnv::trace`] keeps when tracing is on: the
/// record of an episode at F_env's rate (MCAP files, the dashboard's force panel).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowLevelSample {
    /// Simulated time since the episode's reset, s (the settling before it not counted).
    pub t_s: f64,
    /// The environment's wrench on the peg, world frame, about its tip.
    pub f_env: Wrench,
    /// The wrench each end-effector applies to the peg, world frame, about its grasp point.
    pub wrist: [Wrench; 2],
    /// Both arms' joint angles, rad.
    pub q: [Joints; 2],
    /// Both tool centre points, world frame.
    pub tcp: [Isometry3<f64>; 2],
    /// The peg's pose as simulated (its centroid), world frame.
    pub peg: Isometry3<f64>,
    /// The hole's mouth as simulated, world frame.
    pub hole: Isometry3<f64>,
    /// Insertion depth, m (0 unless the tip is inside the bore).
    pub depth: f64,
    /// The outer impedance in force `(B_d, K_d)` per axis (N·s/m, N/m), `None` with the outer
    /// loop off.
    pub impedance: Option<(Vector3<f64>, Vector3<f64>)>,
}

/// A running episode.
struct Episode {
    scene: Scene,
    control: DoubleLoop,
    setup: EpisodeSetup,
    /// The planner's staging over the nominal hole.
    insertion: Insertion,
    /// High-level steps taken.
    t: usize,
    /// The scene's time at the end of the reset, s.
    t0: f64,
    /// The last measurement.
    measured: Measured,
    /// The last `task.f_max_window` samples of `F_env`, which `F_max` judges.
    force_window: ForceWindow,
    /// The episode has ended (or a step failed): further steps are refused.
    done: bool,
}

/// The dual-arm peg-in-hole environment on the rapier scene.
pub struct PegInHoleEnv {
    params: EnvParams,
    episode: Option<Episode>,
    /// The last step's low-level samples, kept only while `tracing`.
    trace: Vec<LowLevelSample>,
    tracing: bool,
}

impl PegInHoleEnv {
    /// An environment with no episode yet: call [`Env::reset`] first.
    pub fn new(params: EnvParams) -> Self {
        Self {
            params,
            episode: None,
            trace: Vec::new(),
            tracing: false,
        }
    }

    /// Keep (or stop keeping) every low-level sample of each step, for [`Self::trace`]. Off by
    /// default: training has no use for it.
    pub fn set_tracing(&mut self, on: bool) {
        self.tracing = on;
        if on {
            self.trace.reserve(self.params.control.substeps);
        } else {
            self.trace.clear();
        }
    }

    /// The low-level samples of the last step, or the reset's settled state after a reset, oldest
    /// first; empty unless tracing is on. A step a safety stop cut short has fewer than
    /// `substeps` samples.
    pub fn trace(&self) -> &[LowLevelSample] {
        &self.trace
    }

    /// The fixed parameters.
    pub fn params(&self) -> &EnvParams {
        &self.params
    }

    /// The running (or just ended) episode's scene, for inspection.
    pub fn scene(&self) -> Option<&Scene> {
        self.episode.as_ref().map(|e| &e.scene)
    }

    /// What the last reset drew.
    pub fn setup(&self) -> Option<&EpisodeSetup> {
        self.episode.as_ref().map(|e| &e.setup)
    }

    /// Draws an episode's target, hole error and mount from `rng`.
    fn draw(&self, rng: &mut StdRng) -> EpisodeSetup {
        let p = &self.params;
        let u = Vector3::from_fn(|_, _| rng.random::<f64>() - 0.5);
        let target = p.target_center + p.target_box.component_mul(&u);
        let hole_error = match p.hole_error {
            Some([lo, hi])
                if p.hole_error_fraction >= 1.0 || rng.random::<f64>() < p.hole_error_fraction =>
            {
                let angle = std::f64::consts::TAU * rng.random::<f64>();
                let size = lo + (hi - lo) * rng.random::<f64>();
                Vector3::new(size * angle.cos(), size * angle.sin(), 0.0)
            }
            _ => Vector3::zeros(),
        };
        let mut mount = p.mounts[rng.random_range(0..p.mounts.len())];
        if let Some(ranges) = &p.mount_ranges {
            mount = ranges.draw(rng);
        }
        let goal = Isometry3::translation(target.x, target.y, target.z);
        let mut hole = p.nominal_mouth(&target);
        hole.translation.vector += hole_error;
        EpisodeSetup {
            goal,
            hole,
            hole_error,
            mount,
        }
    }
}

/// The sensors now, with `F_env` from `source`, and the object's pose as the joints give it
/// with its grasp decomposition.
fn measure(
    scene: &mut Scene,
    control: &DoubleLoop,
    source: EnvForce,
) -> (Measured, ObjectEstimate, GraspDecomposition) {
    let mut measured = scene.measure();
    let estimate = scene.chain().object_from_joints(&measured.q);
    let grasp = GraspDecomposition::at_pose(&estimate.pose, &scene.chain().grasp);
    if source == EnvForce::Wrists {
        measured.env = control.env_from_wrists(&estimate.pose, &grasp, &measured.wrist);
    }
    (measured, estimate, grasp)
}

/// The state of `episode` now, as a trace sample.
fn sample(episode: &Episode) -> LowLevelSample {
    let scene = &episode.scene;
    LowLevelSample {
        t_s: scene.time() - episode.t0,
        f_env: episode.measured.env,
        wrist: episode.measured.wrist,
        q: episode.measured.q,
        tcp: scene.tcp_poses(),
        peg: scene.peg_pose(),
        hole: scene.hole_pose(),
        depth: scene.depth(),
        impedance: episode.control.action().impedance,
    }
}

/// The observation of `episode` with force history `forces`.
fn observe(episode: &Episode, forces: Vec<f64>, episode_steps: usize) -> Observation {
    let qd = episode.scene.joint_velocities();
    let mut motion = Vec::with_capacity(MOTION_DIM);
    let input = MotionInput {
        measured: &episode.measured,
        qd: &qd,
        goal: &episode.setup.goal,
        depth: episode.scene.depth(),
        t: episode.t,
        episode_steps,
    };
    motion_state(episode.scene.chain(), &input, &mut motion);
    let forces = forces.into_iter().map(|f| f * FORCE_SCALE).collect();
    Observation { motion, forces }
}

impl Env for PegInHoleEnv {
    type Error = EnvError;

    fn spaces(&self) -> Spaces {
        Spaces {
            motion_dim: MOTION_DIM,
            force_steps: self.params.control.substeps,
            force_channels: FORCE_CHANNELS,
            action_dim: self.params.control.actions.dim(),
        }
    }

    fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        self.episode = None;
        let mut rng = StdRng::seed_from_u64(seed);
        let setup = self.draw(&mut rng);
        let p = &self.params;
        let scene_params = SceneParams {
            mount: setup.mount,
            ..p.scene
        };
        let start = p.start_pose();
        let mut scene = Scene::new(&scene_params, &start, &setup.hole, rng.next_u64())?;
        for _ in 0..p.settle_steps {
            scene.step()?;
        }
        let mouth_nominal = setup.hole.translation.vector - setup.hole_error;
        let insertion = Insertion::new(&p.task, setup.goal, &mouth_nominal);
        let control = DoubleLoop::new(*scene.chain(), p.control, &start);
        let (measured, ..) = measure(&mut scene, &control, p.env_force);
        let t0 = scene.time();
        let episode = Episode {
            scene,
            control,
            setup,
            insertion,
            t: 0,
            t0,
            measured,
            force_window: ForceWindow::new(p.task.f_max_window),
            done: false,
        };
        self.trace.clear();
        if self.tracing {
            self.trace.push(sample(&episode));
        }
        let sample = measured.env.force;
        let forces = (0..p.control.substeps)
            .flat_map(|_| sample.iter().copied())
            .collect();
        let obs = observe(&episode, forces, p.task.episode_steps);
        self.episode = Some(episode);
        Ok(obs)
    }

    fn step(&mut self, action: &[f64]) -> Result<(Observation, StepInfo), EnvError> {
        let p = &self.params;
        let episode = self
            .episode
            .as_mut()
            .filter(|e| !e.done)
            .ok_or(EnvError::NotRunning)?;

        let object = episode
            .scene
            .chain()
            .object_from_joints(&episode.measured.q)
            .pose;
        let prev_distance = episode.insertion.distance(&object);
        let target = episode.insertion.target(&p.task, &object);
        // A rejected action changes nothing: the episode goes on as it was.
        let axes = episode.insertion.residual_axes(&p.task);
        let clipped = episode.control.set_action(&target, &object, action, axes)?;

        // From here a failure leaves the scene part-way through the step: the episode is over.
        episode.done = true;
        self.trace.clear();
        let n = p.control.substeps;
        let mut forces = Vec::with_capacity(n * FORCE_CHANNELS);
        let mut max_force: f64 = 0.0;
        let mut unsafe_outcome = None;
        for _ in 0..n {
            // The pose the policy drove the object to is beyond the arms: a safety stop, the
            // arms keep their last targets.
            let out = match episode.control.step(&episode.measured) {
                Ok(out) => out,
                Err(ControlError::Ik { arm, source }) => {
                    tracing::debug!("arm {arm}: {source}: the episode ends");
                    unsafe_outcome = Some(Outcome::Unreachable);
                    break;
                }
                Err(e) => return Err(e.into()),
            };
            episode.scene.set_joint_targets(&out.q_target)?;
            episode.scene.step()?;
            let (measured, estimate, grasp) =
                measure(&mut episode.scene, &episode.control, p.env_force);
            episode.measured = measured;
            if self.tracing {
                self.trace.push(sample(episode));
            }
            let f = episode.measured.env.force;
            forces.extend_from_slice(f.as_slice());
            max_force = max_force.max(f.norm());
            let squeeze = internal_force(&grasp, &episode.measured.wrist);
            let judged = episode.force_window.push(&f);
            unsafe_outcome = unsafe_outcome_of(&p.task, &judged, estimate.residual_m, squeeze);
            if unsafe_outcome.is_some() {
                break;
            }
        }
        // A safety stop ends the step early: the history repeats its last sample (the last
        // measurement when the stop came before the first physics step).
        if forces.is_empty() {
            forces.extend_from_slice(episode.measured.env.force.as_slice());
        }
        while forces.len() < n * FORCE_CHANNELS {
            let last = forces.len() - FORCE_CHANNELS;
            forces.extend_from_within(last..last + FORCE_CHANNELS);
        }
        episode.t += 1;

        let depth = episode.scene.depth();
        let outcome = if let Some(o) = unsafe_outcome {
            o
        } else if depth >= p.task.insertion_depth {
            Outcome::Success
        } else if episode.t >= p.task.episode_steps {
            Outcome::TimeLimit
        } else {
            Outcome::Running
        };
        episode.done = outcome != Outcome::Running;
        let object = episode
            .scene
            .chain()
            .object_from_joints(&episode.measured.q)
            .pose;
        let distance = episode.insertion.distance(&object);
        let force = episode.measured.env.force.norm();
        let info = StepInfo {
            reward: reward(
                &p.reward,
                outcome,
                RewardInput {
                    prev_distance,
                    distance,
                    force,
                    residual_sq: action
                        .iter()
                        .take(3)
                        .map(|a| a.clamp(-1.0, 1.0).powi(2))
                        .sum(),
                },
                episode.t,
                p.task.episode_steps,
            ),
            terminated: matches!(
                outcome,
                Outcome::Success
                    | Outcome::ForceLimit
                    | Outcome::ChainViolated
                    | Outcome::Unreachable
            ),
            truncated: outcome == Outcome::TimeLimit,
            outcome,
            max_force,
            depth,
            clipped,
        };
        Ok((observe(episode, forces, p.task.episode_steps), info))
    }
}
