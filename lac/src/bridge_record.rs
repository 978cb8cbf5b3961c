//! Bridge runs to MCAP, one file per episode, in the format of the simulated episodes
//! (`lac-record`): every control cycle as a low-level sample, every policy step as a
//! high-level one. The recorder runs off the control thread, on the cycles the control loop
//! hands over.
//!
//! What differs from a simulated episode: the object's pose, the depth and F_env are the
//! bridge's estimates (the arms' kinematics, the nominal hole, Eq. 2 on the wrist wrenches),
//! the hole drawn is the nominal one, and the scenario is `bridge`, which `lac replay`
//! cannot re-simulate. The force history of each recorded observation is rebuilt from the
//! cycles' F_env exactly as the control loop builds it (the last `substeps` estimates, the
//! first reading repeated at the start).

use std::collections::VecDeque;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use controller::insertion::FORCE_SCALE;
use controller::task::{Observation, Outcome};
use lac_record::{DualArmScene, EpisodeMeta, EpisodeWriter, HighLevel, LowLevel};
use robot_bridge::control::{ControlParams, CycleRecord};

/// The step a policy action opened, until its reward closes it.
struct Open {
    observation: Observation,
    action: Vec<f64>,
    t_start_s: f64,
    clipped: usize,
    max_force: f64,
}

/// One episode's writer and what it needs between cycles.
struct Episode {
    writer: EpisodeWriter<BufWriter<File>>,
    path: PathBuf,
    history: VecDeque<[f64; 3]>,
    open: Option<Open>,
    steps: usize,
    running: bool,
}

/// Writes each episode the bridge runs to `<dir>/bridge-<episode>.mcap`.
pub struct EpisodeRecorder {
    dir: PathBuf,
    meta: EpisodeMeta,
    scene: DualArmScene,
    params: ControlParams,
    episode: Option<Episode>,
    episodes: u64,
    written: Vec<PathBuf>,
}

impl EpisodeRecorder {
    /// A recorder into `dir` (created), for episodes of `params`.
    ///
    /// # Errors
    /// The folder cannot be created.
    pub fn new(
        dir: &Path,
        meta: EpisodeMeta,
        scene: DualArmScene,
        params: ControlParams,
    ) -> Result<Self> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the recording folder {}", dir.display()))?;
        Ok(Self {
            dir: dir.to_owned(),
            meta,
            scene,
            params,
            episode: None,
            episodes: 0,
            written: Vec::new(),
        })
    }

    /// Records one cycle; a cycle numbered 0 starts a new episode (and file).
    ///
    /// # Errors
    /// A file that cannot be created or written, or a value the format refuses.
    pub fn record(&mut self, r: &CycleRecord) -> Result<()> {
        if r.cycle == 0 {
            self.finish()?;
            self.episodes += 1;
            let path = self.dir.join(format!("bridge-{:03}.mcap", self.episodes));
            let meta = EpisodeMeta {
                seed: self.episodes,
                ..self.meta.clone()
            };
            let writer = EpisodeWriter::create(&path, &meta, &self.scene)?;
            let first = (r.f_env.force * FORCE_SCALE).into();
            self.episode = Some(Episode {
                writer,
                path,
                history: std::iter::repeat_n(first, self.params.control.substeps).collect(),
                open: None,
                steps: 0,
                running: true,
            });
        }
        let Some(e) = self.episode.as_mut() else {
            return Ok(());
        };
        let p = &self.params;
        let t_s = r.cycle as f64 * p.control.dt;
        if e.running && r.cycle > 0 {
            e.history.pop_front();
            e.history.push_back((r.f_env.force * FORCE_SCALE).into());
        }
        let tcp = [0, 1].map(|arm| p.chain.arms[arm].forward(&r.q[arm]));
        e.writer.low_level(&LowLevel {
            t_s,
            f_env: r.f_env,
            wrist: r.wrist,
            q: r.q,
            tcp,
            object: r.object,
            hole: p.mouth,
            depth: r.depth,
            impedance: r.impedance,
        })?;
        let force = r.f_env.force.norm();
        if let Some(open) = e.open.as_mut() {
            open.max_force = open.max_force.max(force);
        }
        if let Some(reward) = r.reward
            && let Some(open) = e.open.take()
        {
            e.writer.high_level(&HighLevel {
                step: e.steps,
                t_start_s: open.t_start_s,
                t_end_s: t_s,
                observation: &open.observation,
                action: &open.action,
                reward,
                outcome: r.outcome,
                terminated: matches!(
                    r.outcome,
                    Outcome::Success
                        | Outcome::ForceLimit
                        | Outcome::ChainViolated
                        | Outcome::Unreachable
                ),
                truncated: r.outcome == Outcome::TimeLimit,
                max_force: open.max_force,
                depth: r.depth,
                clipped: open.clipped,
            })?;
            e.steps += 1;
        }
        if r.policy_step {
            e.open = Some(Open {
                observation: Observation {
                    motion: r.motion.to_vec(),
                    forces: e.history.iter().flatten().copied().collect(),
                },
                action: r.action[..r.action_dim].to_vec(),
                t_start_s: t_s,
                clipped: r.clipped,
                max_force: force,
            });
        }
        e.running = r.outcome == Outcome::Running;
        Ok(())
    }

    /// Finishes the episode being written, if there is one.
    ///
    /// # Errors
    /// Writing the file's end fails.
    pub fn finish(&mut self) -> Result<()> {
        if let Some(e) = self.episode.take() {
            e.writer
                .finish()
                .with_context(|| format!("cannot finish {}", e.path.display()))?;
            self.written.push(e.path);
        }
        Ok(())
    }

    /// The files finished so far.
    pub fn written(&self) -> &[PathBuf] {
        &self.written
    }
}
