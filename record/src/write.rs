//! The episode writer: one MCAP file per episode, zstd chunks, JSON messages.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use controller::Wrench;
use controller::task::{Observation, Outcome, StepInfo};
use controller::ur::Joints;
use mcap::records::{MessageHeader, Metadata};
use mcap::write::{WriteOptions, Writer};
use nalgebra::{Isometry3, Vector3};
use serde::Serialize;

use crate::msg::{self, Time, time};
use crate::scene::{DualArmScene, FRAMES, frame_transform};
use crate::schema::{self, CHANNELS, topic};
use crate::{RecordError, scene};

/// What a recording says about its episode, as the `lac.episode` metadata record: everything
/// needed to re-simulate it from its recorded actions, and where it came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodeMeta {
    /// The config the episode ran under, as TOML text complete in itself (no `extends`).
    pub config_toml: String,
    /// The episode's seed (`reset(seed)`).
    pub seed: u64,
    /// The scenario's name (e.g. `nominal`, `hole-error`, `material:steel`).
    pub scenario: String,
    /// What acted: `scripted`, or the checkpoint's path.
    pub policy: String,
    /// Which version of it (e.g. the checkpoint's SHA-256).
    pub policy_version: String,
    /// The git commit the recording program was built from, or `unknown`.
    pub git_commit: String,
    /// The recording program and its version.
    pub software: String,
}

impl EpisodeMeta {
    /// As a metadata record's map.
    pub(crate) fn to_map(&self) -> BTreeMap<String, String> {
        [
            ("format", schema::FORMAT.to_owned()),
            ("config", self.config_toml.clone()),
            ("seed", self.seed.to_string()),
            ("scenario", self.scenario.clone()),
            ("policy", self.policy.clone()),
            ("policy_version", self.policy_version.clone()),
            ("git_commit", self.git_commit.clone()),
            ("software", self.software.clone()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect()
    }
}

/// How the episode went, as the `lac.summary` metadata record the writer adds when finished.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeSummary {
    /// High-level steps recorded.
    pub steps: usize,
    /// Low-level samples recorded.
    pub low_level_samples: usize,
    /// The last step's outcome ([`Outcome::Running`] if it did not end the episode, or no step
    /// was recorded).
    pub outcome: Outcome,
    /// Largest |F_env| over the steps, N.
    pub max_force: f64,
    /// Sum of the steps' rewards.
    pub total_reward: f64,
}

/// One low-level sample: the state at F_env's rate, world frame throughout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowLevel {
    /// Time since the episode's start, s.
    pub t_s: f64,
    /// The environment's wrench on the object, about the peg's tip.
    pub f_env: Wrench,
    /// The wrench each end-effector applies to the object, about its grasp point.
    pub wrist: [Wrench; 2],
    /// Both arms' joint angles, rad.
    pub q: [Joints; 2],
    /// Both tool centre points.
    pub tcp: [Isometry3<f64>; 2],
    /// The object's (the peg's) pose, its centroid.
    pub object: Isometry3<f64>,
    /// The hole's mouth.
    pub hole: Isometry3<f64>,
    /// Insertion depth, m.
    pub depth: f64,
    /// The outer impedance in force `(B_d, K_d)` per axis, `None` with the outer loop off.
    pub impedance: Option<(Vector3<f64>, Vector3<f64>)>,
}

/// One high-level step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HighLevel<'a> {
    /// The step's index, from 0; steps are recorded in order.
    pub step: usize,
    /// When the action was applied, s.
    pub t_start_s: f64,
    /// When the step ended, s.
    pub t_end_s: f64,
    /// The observation the action was chosen on.
    pub observation: &'a Observation,
    /// The raw action.
    pub action: &'a [f64],
    /// The step's reward.
    pub reward: f64,
    /// The outcome after the step.
    pub outcome: Outcome,
    /// The step ended the episode by success or a safety stop.
    pub terminated: bool,
    /// The step ended the episode by the time limit.
    pub truncated: bool,
    /// Largest |F_env| during the step, N.
    pub max_force: f64,
    /// Insertion depth at the step's end, m.
    pub depth: f64,
    /// Action entries clipped into [-1, 1].
    pub clipped: usize,
}

impl<'a> HighLevel<'a> {
    /// Step `step` of a simulated episode, from `t_start_s` to `t_end_s`: `action` chosen on
    /// `observation`, and what the environment returned for it.
    pub fn of_step(
        step: usize,
        (t_start_s, t_end_s): (f64, f64),
        observation: &'a Observation,
        action: &'a [f64],
        info: &StepInfo,
    ) -> Self {
        Self {
            step,
            t_start_s,
            t_end_s,
            observation,
            action,
            reward: info.reward,
            outcome: info.outcome,
            terminated: info.terminated,
            truncated: info.truncated,
            max_force: info.max_force,
            depth: info.depth,
            clipped: info.clipped,
        }
    }
}

/// The channel ids, in [`CHANNELS`] order.
#[derive(Debug, Clone, Copy)]
struct Channels {
    f_env: u16,
    wrist: [u16; 2],
    tcp: [u16; 2],
    object: u16,
    depth: u16,
    impedance: u16,
    joints: [u16; 2],
    tf: u16,
    scene: u16,
    observation: u16,
    action: u16,
    reward: u16,
}

/// Writes one episode to an MCAP file: zstd chunks, JSON messages with `jsonschema` schemas.
///
/// Messages are written as they come; [`finish`](Self::finish) adds the summary and the index.
/// A writer dropped unfinished leaves a valid MCAP file without the `lac.summary` record, which
/// [`read_file`](crate::read_file) refuses as unfinished; a process killed while writing
/// leaves one without its footer, which it reports as truncated.
pub struct EpisodeWriter<W: Write + Seek> {
    mcap: Writer<W>,
    channels: Channels,
    scene: DualArmScene,
    sequence: u32,
    buf: Vec<u8>,
    summary: EpisodeSummary,
}

impl EpisodeWriter<BufWriter<File>> {
    /// Creates (or replaces) the file at `path` and writes the metadata and the scene.
    ///
    /// # Errors
    /// The file cannot be created or written.
    pub fn create(
        path: &Path,
        meta: &EpisodeMeta,
        scene: &DualArmScene,
    ) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.to_owned(),
            source,
        })?;
        Self::new(BufWriter::new(file), meta, scene)
    }
}

impl<W: Write + Seek> EpisodeWriter<W> {
    /// A writer onto `w`; writes the metadata and the scene.
    ///
    /// # Errors
    /// Writing fails.
    pub fn new(w: W, meta: &EpisodeMeta, scene: &DualArmScene) -> Result<Self, RecordError> {
        // One thread: episodes are recorded in parallel already, one writer per worker.
        let mut mcap = WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .profile("")
            .library(concat!("lac-record ", env!("CARGO_PKG_VERSION")))
            .create(w)?;
        let mut schemas = BTreeMap::new();
        let mut ids = Vec::with_capacity(CHANNELS.len());
        for (topic, schema) in CHANNELS {
            let schema_id = match schemas.get(schema.name) {
                Some(&id) => id,
                None => {
                    let id = mcap.add_schema(
                        schema.name,
                        schema::SCHEMA_ENCODING,
                        schema.text.as_bytes(),
                    )?;
                    schemas.insert(schema.name, id);
                    id
                }
            };
            ids.push(mcap.add_channel(
                schema_id,
                topic,
                schema::MESSAGE_ENCODING,
                &BTreeMap::new(),
            )?);
        }
        let channels = Channels {
            f_env: ids[0],
            wrist: [ids[1], ids[2]],
            tcp: [ids[3], ids[4]],
            object: ids[5],
            depth: ids[6],
            impedance: ids[7],
            joints: [ids[8], ids[9]],
            tf: ids[10],
            scene: ids[11],
            observation: ids[12],
            action: ids[13],
            reward: ids[14],
        };
        debug_assert_eq!(CHANNELS[14].0, topic::REWARD);
        mcap.write_metadata(&Metadata {
            name: schema::META_EPISODE.to_owned(),
            metadata: meta.to_map(),
        })?;
        let mut writer = Self {
            mcap,
            channels,
            scene: *scene,
            sequence: 0,
            buf: Vec::with_capacity(1024),
            summary: EpisodeSummary {
                steps: 0,
                low_level_samples: 0,
                outcome: Outcome::Running,
                max_force: 0.0,
                total_reward: 0.0,
            },
        };
        let start = Time { sec: 0, nsec: 0 };
        let update = scene.update(start);
        writer.put(writer.channels.scene, start, &update)?;
        Ok(writer)
    }

    /// Serialises `msg` and writes it on `channel` at `log_time`.
    fn put<T: Serialize>(
        &mut self,
        channel: u16,
        log_time: Time,
        msg: &T,
    ) -> Result<(), RecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg)?;
        let t = log_time.nanos();
        self.mcap.write_to_known_channel(
            &MessageHeader {
                channel_id: channel,
                sequence: self.sequence,
                log_time: t,
                publish_time: t,
            },
            &self.buf,
        )?;
        self.sequence = self.sequence.wrapping_add(1);
        Ok(())
    }

    /// Records one low-level sample: both wrist wrenches, F_env, both end-effector poses, the
    /// object's pose, the depth, the impedance, both arms' joints and every frame of the scene.
    ///
    /// # Errors
    /// A value that is not finite or a time out of range (nothing of the sample is written
    /// then); writing fails.
    pub fn low_level(&mut self, s: &LowLevel) -> Result<(), RecordError> {
        check_low_level(s)?;
        let ts = time(s.t_s)?;
        let wrench = |w: &Wrench| msg::Wrench {
            timestamp: ts,
            frame_id: scene::WORLD,
            force: (&w.force).into(),
            torque: (&w.torque).into(),
        };
        let pose = |p: &Isometry3<f64>| msg::PoseInFrame {
            timestamp: ts,
            frame_id: scene::WORLD,
            pose: p.into(),
        };
        let ch = self.channels;
        self.put(ch.f_env, ts, &wrench(&s.f_env))?;
        for arm in 0..2 {
            self.put(ch.wrist[arm], ts, &wrench(&s.wrist[arm]))?;
        }
        for arm in 0..2 {
            self.put(ch.tcp[arm], ts, &pose(&s.tcp[arm]))?;
        }
        self.put(ch.object, ts, &pose(&s.object))?;
        self.put(
            ch.depth,
            ts,
            &msg::Depth {
                timestamp: ts,
                depth: s.depth,
            },
        )?;
        self.put(
            ch.impedance,
            ts,
            &msg::Impedance {
                timestamp: ts,
                outer_loop: s.impedance.is_some(),
                damping: s.impedance.as_ref().map(|(b, _)| b.into()),
                stiffness: s.impedance.as_ref().map(|(_, k)| k.into()),
            },
        )?;
        for arm in 0..2 {
            self.put(
                ch.joints[arm],
                ts,
                &msg::JointPositions {
                    timestamp: ts,
                    arm: arm as u8,
                    position: s.q[arm].as_slice(),
                },
            )?;
        }
        let transforms: [_; FRAMES] = self.scene.transforms(&s.q, &s.object, &s.hole);
        for t in &transforms {
            self.put(ch.tf, ts, &frame_transform(t, ts))?;
        }
        self.summary.low_level_samples += 1;
        Ok(())
    }

    /// Records one high-level step: its observation and action at its start, its reward and
    /// outcome at its end.
    ///
    /// # Errors
    /// A value that is not finite or a time out of range (nothing of the step is written
    /// then); writing fails.
    pub fn high_level(&mut self, s: &HighLevel<'_>) -> Result<(), RecordError> {
        let o = s.observation;
        finite("the observation's motion state", &o.motion)?;
        finite("the observation's force history", &o.forces)?;
        finite("the action", s.action)?;
        finite(
            "the reward, maximum force or depth",
            &[s.reward, s.max_force, s.depth],
        )?;
        let (start, end) = (time(s.t_start_s)?, time(s.t_end_s)?);
        let ch = self.channels;
        self.put(
            ch.observation,
            start,
            &msg::Observation {
                timestamp: start,
                step: s.step,
                motion: &o.motion,
                forces: &o.forces,
            },
        )?;
        self.put(
            ch.action,
            start,
            &msg::Action {
                timestamp: start,
                step: s.step,
                action: s.action,
            },
        )?;
        self.put(
            ch.reward,
            end,
            &msg::Reward {
                timestamp: end,
                step: s.step,
                reward: s.reward,
                outcome: msg::outcome_name(s.outcome),
                terminated: s.terminated,
                truncated: s.truncated,
                max_force: s.max_force,
                depth: s.depth,
                clipped: s.clipped,
            },
        )?;
        let sum = &mut self.summary;
        sum.steps += 1;
        sum.outcome = s.outcome;
        sum.max_force = sum.max_force.max(s.max_force);
        sum.total_reward += s.reward;
        Ok(())
    }

    /// What has been recorded so far.
    pub fn summary(&self) -> &EpisodeSummary {
        &self.summary
    }

    /// Writes the summary record and the file's index and footer, and returns the output.
    ///
    /// # Errors
    /// Writing fails.
    pub fn finish(mut self) -> Result<W, RecordError> {
        let s = self.summary;
        let map = [
            ("steps", s.steps.to_string()),
            ("low_level_samples", s.low_level_samples.to_string()),
            ("outcome", msg::outcome_name(s.outcome).to_owned()),
            ("max_force", s.max_force.to_string()),
            ("total_reward", s.total_reward.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        self.mcap.write_metadata(&Metadata {
            name: schema::META_SUMMARY.to_owned(),
            metadata: map,
        })?;
        self.mcap.finish()?;
        let mut w = self.mcap.into_inner();
        w.flush().map_err(mcap::McapError::Io)?;
        Ok(w)
    }
}

/// Refuses a sample with any value that is not finite.
fn check_low_level(s: &LowLevel) -> Result<(), RecordError> {
    let wrench = |w: &Wrench| w.force.iter().chain(w.torque.iter()).all(|x| x.is_finite());
    let pose = |p: &Isometry3<f64>| {
        p.translation.vector.iter().all(|x| x.is_finite())
            && p.rotation.coords.iter().all(|x| x.is_finite())
    };
    if !wrench(&s.f_env) {
        return Err(RecordError::NonFinite { what: "F_env" });
    }
    if !s.wrist.iter().all(wrench) {
        return Err(RecordError::NonFinite {
            what: "a wrist wrench",
        });
    }
    if !s.q.iter().all(|q| q.iter().all(|x| x.is_finite())) {
        return Err(RecordError::NonFinite {
            what: "a joint angle",
        });
    }
    if !(s.tcp.iter().all(pose) && pose(&s.object) && pose(&s.hole)) {
        return Err(RecordError::NonFinite { what: "a pose" });
    }
    if !s.depth.is_finite() {
        return Err(RecordError::NonFinite { what: "the depth" });
    }
    if let Some((b, k)) = &s.impedance
        && !b.iter().chain(k.iter()).all(|x| x.is_finite())
    {
        return Err(RecordError::NonFinite {
            what: "the impedance",
        });
    }
    Ok(())
}

fn finite(what: &'static str, xs: &[f64]) -> Result<(), RecordError> {
    if xs.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(RecordError::NonFinite { what })
    }
}
