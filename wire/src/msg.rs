//! The versioned messages of distributed training: binary transitions and weights, JSON
//! telemetry, heartbeats and control.
//!
//! These are wire types, separate from the crates' own (which are not `Serialize`); their users
//! convert by hand. `docs/telemetry.md` documents every message field by field, with its unit,
//! and the key it travels on ([`crate::keys`]).
//!
//! **Binary** ([`TransitionBatch`], [`Weights`]): a frame of 4 magic bytes ([`TRANSITIONS_MAGIC`]
//! or [`WEIGHTS_MAGIC`]), the [`WIRE_VERSION`] as a little-endian `u16`, then the message in
//! [postcard](https://postcard.jamesmunns.com/wire-format); nothing may follow it. Decoding
//! validates everything: a decoded batch has every array the length its `len` and spaces say and
//! every float finite, and decoded weights match their SHA-256.
//!
//! **JSON** ([`Telemetry`], [`Control`]): one object with `"v": 1` ([`JSON_VERSION`]) and a
//! `"type"` tag, readable from any language. [`encode_json`] refuses a non-finite number rather
//! than let it become `null`; readers ignore fields they do not know, so fields can be added
//! without a new version.
//!
//! Every decoder refuses input over [`MAX_MESSAGE_BYTES`] before parsing, never panics, and
//! fails with a [`DecodeError`] whose [`DecodeError::kind`] is a stable counter label.
//!
//! ```
//! use lac_wire::msg::{self, Control, Heartbeat, Telemetry, TransitionBatch, WireSpaces};
//!
//! let spaces = WireSpaces { motion_dim: 2, force_steps: 1, force_channels: 1, action_dim: 1 };
//! let batch = TransitionBatch {
//!     actor: 0, episode: 0, seq: 0, policy_version: 0, spaces, len: 1,
//!     motion: vec![0.0, 1.0], forces: vec![0.5], action: vec![-1.0], reward: vec![0.25],
//!     next_motion: vec![0.0, 1.5], next_forces: vec![0.75], terminated: vec![false],
//!     episode_end: false,
//! };
//! let bytes = msg::encode_transitions(&batch);
//! assert_eq!(&bytes[..6], b"LACT\x01\x00");
//! assert_eq!(msg::decode_transitions(&bytes, Some(spaces))?, batch);
//!
//! let stop = Control::Stop { reason: "done".to_owned() };
//! let json = msg::encode_json(&stop).expect("finite");
//! assert_eq!(json, br#"{"v":1,"type":"stop","reason":"done"}"#);
//! assert_eq!(msg::decode_control(&json)?, stop);
//!
//! let err = msg::decode_telemetry(br#"{"v":2,"type":"heartbeat"}"#).unwrap_err();
//! assert_eq!(err.kind(), "wrong_version");
//! # Ok::<(), msg::DecodeError>(())
//! ```

use std::collections::BTreeMap;
use std::fmt::{self, Display, Write as _};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize, ser};
use sha2::{Digest, Sha256};

/// Version of the binary frames, written after the magic; a decoder accepts only its own.
pub const WIRE_VERSION: u16 = 1;

/// Version of the JSON messages, their `"v"` field; a decoder accepts only its own.
pub const JSON_VERSION: u16 = 1;

/// The largest message any decoder accepts, bytes (16 MiB); larger input is refused unread.
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;

/// The most transitions one [`TransitionBatch`] may hold.
pub const MAX_BATCH_LEN: u32 = 100_000;

/// The magic that opens a transitions frame.
pub const TRANSITIONS_MAGIC: [u8; 4] = *b"LACT";

/// The magic that opens a weights frame.
pub const WEIGHTS_MAGIC: [u8; 4] = *b"LACW";

/// Bytes before a frame's postcard body: the magic and the version.
pub const HEADER_BYTES: usize = 6;

/// The algorithms [`Weights::algorithm`] may name.
pub const ALGORITHMS: [&str; 2] = ["sac", "td3"];

/// Why a message could not be decoded. [`DecodeError::kind`] names the variant.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// The input is larger than [`MAX_MESSAGE_BYTES`]; it was not read.
    #[error("message of {len} bytes exceeds the {max}-byte limit")]
    Oversized {
        /// Bytes received.
        len: usize,
        /// The limit, [`MAX_MESSAGE_BYTES`].
        max: usize,
    },
    /// The input ends early: shorter than a frame header, or the body or JSON stops midway.
    #[error("message of {len} bytes is truncated")]
    Truncated {
        /// Bytes received.
        len: usize,
    },
    /// The frame opens with other magic, e.g. a weights frame handed to the transitions decoder.
    #[error(
        "bad magic b\"{}\", expected b\"{}\"",
        .found.escape_ascii(),
        .expected.escape_ascii()
    )]
    BadMagic {
        /// The first four bytes received.
        found: [u8; 4],
        /// The magic of the kind of message being decoded.
        expected: [u8; 4],
    },
    /// The frame's version or the JSON's `"v"` is not this decoder's.
    #[error("message version {found}, expected {expected}")]
    WrongVersion {
        /// The version received.
        found: u16,
        /// The version this decoder reads ([`WIRE_VERSION`] or [`JSON_VERSION`]).
        expected: u16,
    },
    /// The body is not a valid message: postcard's or serde_json's error text.
    #[error("malformed message: {0}")]
    Malformed(String),
    /// Bytes follow a complete postcard body.
    #[error("{extra} bytes trail the message")]
    TrailingBytes {
        /// How many.
        extra: usize,
    },
    /// An array's length disagrees with the batch's `len` and spaces.
    #[error("`{field}` has {found} elements, expected {expected}")]
    Shape {
        /// The array's field name.
        field: &'static str,
        /// The length `len` and the spaces call for (saturated at `usize::MAX`).
        expected: usize,
        /// Its length.
        found: usize,
    },
    /// The batch's spaces are not the ones the decoder was told to expect.
    #[error("spaces {found}, expected {expected}")]
    SpacesMismatch {
        /// The spaces the receiver works with.
        expected: WireSpaces,
        /// The spaces in the message.
        found: WireSpaces,
    },
    /// A float is NaN or infinite.
    #[error("`{field}`[{index}] is not finite")]
    NonFinite {
        /// The array's field name.
        field: &'static str,
        /// The index of the first non-finite element in that array.
        index: usize,
    },
    /// The weights' safetensors do not match their `sha256`.
    #[error("the safetensors do not match their sha256")]
    HashMismatch,
    /// A value breaks a rule of its message other than shape or finiteness.
    #[error("`{field}` {reason}")]
    Invalid {
        /// The field at fault.
        field: &'static str,
        /// The rule it breaks.
        reason: &'static str,
    },
}

impl DecodeError {
    /// A short stable name of the variant, e.g. for a counter label: `oversized`, `truncated`,
    /// `bad_magic`, `wrong_version`, `malformed`, `trailing`, `shape`, `spaces`, `non_finite`,
    /// `hash` or `invalid`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Oversized { .. } => "oversized",
            Self::Truncated { .. } => "truncated",
            Self::BadMagic { .. } => "bad_magic",
            Self::WrongVersion { .. } => "wrong_version",
            Self::Malformed(_) => "malformed",
            Self::TrailingBytes { .. } => "trailing",
            Self::Shape { .. } => "shape",
            Self::SpacesMismatch { .. } => "spaces",
            Self::NonFinite { .. } => "non_finite",
            Self::HashMismatch => "hash",
            Self::Invalid { .. } => "invalid",
        }
    }
}

/// Why a JSON message could not be encoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// A number is NaN or infinite, which JSON cannot carry (serde_json would write `null`).
    #[error("`{path}` is not finite: JSON cannot carry it")]
    NonFinite {
        /// Where, e.g. `max_force_n` or `samples[3].f_env_n[2]`.
        path: String,
    },
    /// The encoded message is larger than [`MAX_MESSAGE_BYTES`], so no decoder would read it.
    #[error("message of {len} bytes exceeds the {max}-byte limit")]
    Oversized {
        /// Bytes encoded.
        len: usize,
        /// The limit, [`MAX_MESSAGE_BYTES`].
        max: usize,
    },
    /// serde_json failed (it does not for these types).
    #[error("cannot encode: {0}")]
    Json(String),
}

// ---------------------------------------------------------------------------------------------
// Binary messages
// ---------------------------------------------------------------------------------------------

/// The shapes of the observation and the action, which the sender and the receiver must share.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct WireSpaces {
    /// Length of the motion part of an observation (poses, twists, depth, ...).
    pub motion_dim: u32,
    /// Samples in an observation's force history.
    pub force_steps: u32,
    /// Channels of each force sample.
    pub force_channels: u32,
    /// Length of an action.
    pub action_dim: u32,
}

impl WireSpaces {
    /// Floats in one observation's force history, `force_steps * force_channels`.
    pub fn force_len(&self) -> usize {
        (self.force_steps as usize).saturating_mul(self.force_channels as usize)
    }
}

impl Display for WireSpaces {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "(motion {}, forces {}x{}, action {})",
            self.motion_dim, self.force_steps, self.force_channels, self.action_dim
        )
    }
}

/// Consecutive transitions of one episode of one actor, in flat row-major arrays.
///
/// Transition `i`'s motion is `motion[i * motion_dim..(i + 1) * motion_dim]`, its force history
/// `forces[i * f..(i + 1) * f]` with `f` = [`WireSpaces::force_len`] (oldest sample first, each
/// sample's channels together), and likewise for the others. [`TransitionBatch::validate`] states
/// the rules a decoded batch is known to keep.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct TransitionBatch {
    /// The sending actor's id.
    pub actor: u32,
    /// The actor-local index of the episode the transitions belong to, from 0.
    pub episode: u64,
    /// The actor's batch sequence number: 0 for its first batch, then one more per batch, with no
    /// gap while the actor lives, so a receiver can count what it lost.
    pub seq: u64,
    /// The [`Weights::policy_version`] of the policy that chose the actions.
    pub policy_version: u64,
    /// The shapes of the arrays.
    pub spaces: WireSpaces,
    /// How many transitions: 1 to [`MAX_BATCH_LEN`].
    pub len: u32,
    /// The observations' motion parts, `len * motion_dim`.
    pub motion: Vec<f32>,
    /// The observations' force histories, `len * force_steps * force_channels`.
    pub forces: Vec<f32>,
    /// The actions taken, in the policy's `[-1, 1]` coordinates, `len * action_dim`.
    pub action: Vec<f32>,
    /// The rewards received, `len`.
    pub reward: Vec<f32>,
    /// The next observations' motion parts, `len * motion_dim`.
    pub next_motion: Vec<f32>,
    /// The next observations' force histories, `len * force_steps * force_channels`.
    pub next_forces: Vec<f32>,
    /// Whether each transition ended in a terminal state (no bootstrapping), `len`; only the
    /// last may be `true`.
    pub terminated: Vec<bool>,
    /// Whether the batch's last transition ends its episode, terminated or truncated by the time
    /// limit; `true` whenever the last transition is terminated.
    pub episode_end: bool,
}

impl TransitionBatch {
    /// A batch of `spaces` holding no transition yet: `len` 0, which no decoder accepts, so fill
    /// it before sending.
    pub fn empty(actor: u32, episode: u64, policy_version: u64, spaces: WireSpaces) -> Self {
        TransitionBatch {
            actor,
            episode,
            seq: 0,
            policy_version,
            spaces,
            len: 0,
            motion: Vec::new(),
            forces: Vec::new(),
            action: Vec::new(),
            reward: Vec::new(),
            next_motion: Vec::new(),
            next_forces: Vec::new(),
            terminated: Vec::new(),
            episode_end: false,
        }
    }

    /// Drops the batch's transitions, keeping its header and its buffers' capacity.
    pub fn clear(&mut self) {
        for v in [
            &mut self.motion,
            &mut self.forces,
            &mut self.action,
            &mut self.reward,
            &mut self.next_motion,
            &mut self.next_forces,
        ] {
            v.clear();
        }
        self.terminated.clear();
        self.len = 0;
        self.episode_end = false;
    }

    /// Appends one transition, converting to the wire's `f32`: the observation `(motion,
    /// forces)`, the action taken, the reward and the next observation. The lengths are checked
    /// where it matters, by [`TransitionBatch::validate`] before sending and after receiving.
    pub fn push_step(
        &mut self,
        obs: (&[f64], &[f64]),
        action: &[f64],
        reward: f64,
        next: (&[f64], &[f64]),
        terminated: bool,
    ) {
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<_>>();
        self.motion.extend(f32s(obs.0));
        self.forces.extend(f32s(obs.1));
        self.action.extend(f32s(action));
        self.reward.push(reward as f32);
        self.next_motion.extend(f32s(next.0));
        self.next_forces.extend(f32s(next.1));
        self.terminated.push(terminated);
        self.len += 1;
    }
}

impl TransitionBatch {
    /// Checks what [`decode_transitions`] guarantees of a batch: the spaces are `expected` (when
    /// given), `len` is 1 to [`MAX_BATCH_LEN`], every array has the length `len` and the spaces
    /// call for, every float is finite, only the last transition may be terminated, and a
    /// terminated last transition has `episode_end` set. An actor may call it before sending.
    pub fn validate(&self, expected: Option<WireSpaces>) -> Result<(), DecodeError> {
        if let Some(expected) = expected
            && expected != self.spaces
        {
            return Err(DecodeError::SpacesMismatch {
                expected,
                found: self.spaces,
            });
        }
        if !(1..=MAX_BATCH_LEN).contains(&self.len) {
            return Err(DecodeError::Invalid {
                field: "len",
                reason: "must be 1 to 100000",
            });
        }
        let len = self.len as usize;
        let motion = len.saturating_mul(self.spaces.motion_dim as usize);
        let forces = len.saturating_mul(self.spaces.force_len());
        let action = len.saturating_mul(self.spaces.action_dim as usize);
        let floats: [(&'static str, &[f32], usize); 6] = [
            ("motion", &self.motion, motion),
            ("forces", &self.forces, forces),
            ("action", &self.action, action),
            ("reward", &self.reward, len),
            ("next_motion", &self.next_motion, motion),
            ("next_forces", &self.next_forces, forces),
        ];
        for (field, values, expected) in floats {
            shape(field, values.len(), expected)?;
        }
        shape("terminated", self.terminated.len(), len)?;
        for (field, values, _) in floats {
            if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                return Err(DecodeError::NonFinite { field, index });
            }
        }
        if let Some((&last, before)) = self.terminated.split_last() {
            if before.contains(&true) {
                return Err(DecodeError::Invalid {
                    field: "terminated",
                    reason: "is true before the batch's last transition",
                });
            }
            if last && !self.episode_end {
                return Err(DecodeError::Invalid {
                    field: "episode_end",
                    reason: "must be true when the last transition is terminated",
                });
            }
        }
        Ok(())
    }
}

fn shape(field: &'static str, found: usize, expected: usize) -> Result<(), DecodeError> {
    if found == expected {
        Ok(())
    } else {
        Err(DecodeError::Shape {
            field,
            expected,
            found,
        })
    }
}

/// A policy the learner publishes: the actor network's weights as a safetensors file.
///
/// Build it with [`Weights::new`], which hashes the file; [`decode_weights`] checks the hash.
/// Its `Debug` shows the hash and the sizes, not the bytes.
#[derive(Serialize, Deserialize, Clone, PartialEq)]
pub struct Weights {
    /// The version of this policy: the learner's update count when it published them, which
    /// only grows, across restarts too.
    pub policy_version: u64,
    /// The learner's gradient updates when the weights were taken.
    pub updates: u64,
    /// The algorithm that trained them, one of [`ALGORITHMS`] (`"sac"` or `"td3"`).
    pub algorithm: String,
    /// The shapes the policy reads and writes.
    pub spaces: WireSpaces,
    /// SHA-256 of `safetensors`.
    pub sha256: [u8; 32],
    /// The actor network's weights as a safetensors file, under the learner's checkpoint names.
    pub safetensors: Vec<u8>,
    /// The learner's ed25519 signature over the version, the update count and `sha256` (see
    /// [`crate::signing`]), or `None` from a learner without a key. Decoding does not check it:
    /// the robot bridge does, the other subscribers ignore it.
    pub signature: Option<Vec<u8>>,
}

impl Weights {
    /// Weights with `sha256` computed from `safetensors` and no signature.
    pub fn new(
        policy_version: u64,
        updates: u64,
        algorithm: impl Into<String>,
        spaces: WireSpaces,
        safetensors: Vec<u8>,
    ) -> Self {
        Self {
            policy_version,
            updates,
            algorithm: algorithm.into(),
            spaces,
            sha256: sha256(&safetensors),
            safetensors,
            signature: None,
        }
    }

    /// Whether `sha256` is the hash of `safetensors`.
    pub fn hash_matches(&self) -> bool {
        sha256(&self.safetensors) == self.sha256
    }
}

impl fmt::Debug for Weights {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        struct Hex<'a>(&'a [u8]);
        impl fmt::Debug for Hex<'_> {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                self.0.iter().try_for_each(|b| write!(f, "{b:02x}"))
            }
        }
        struct Bytes(usize);
        impl fmt::Debug for Bytes {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "<{} bytes>", self.0)
            }
        }
        f.debug_struct("Weights")
            .field("policy_version", &self.policy_version)
            .field("updates", &self.updates)
            .field("algorithm", &self.algorithm)
            .field("spaces", &self.spaces)
            .field("sha256", &Hex(&self.sha256))
            .field("safetensors", &Bytes(self.safetensors.len()))
            .field(
                "signature",
                &self.signature.as_ref().map(|s| Bytes(s.len())),
            )
            .finish()
    }
}

/// SHA-256 of `bytes`.
pub fn sha256(bytes: &[u8]) -> [u8; 32] {
    Sha256::digest(bytes).into()
}

/// `batch` as a transitions frame. It does not validate: a batch that breaks
/// [`TransitionBatch::validate`] encodes, and its receiver refuses it.
pub fn encode_transitions(batch: &TransitionBatch) -> Vec<u8> {
    let floats = batch.motion.len()
        + batch.forces.len()
        + batch.action.len()
        + batch.reward.len()
        + batch.next_motion.len()
        + batch.next_forces.len();
    encode_frame(
        TRANSITIONS_MAGIC,
        batch,
        64 + 4 * floats + batch.terminated.len(),
    )
}

/// Decodes and validates a transitions frame (see [`TransitionBatch::validate`]); with
/// `expected`, a batch of other spaces is [`DecodeError::SpacesMismatch`].
pub fn decode_transitions(
    bytes: &[u8],
    expected: Option<WireSpaces>,
) -> Result<TransitionBatch, DecodeError> {
    let batch: TransitionBatch = decode_frame(bytes, TRANSITIONS_MAGIC)?;
    batch.validate(expected)?;
    Ok(batch)
}

/// `weights` as a weights frame, as they are: it does not rehash.
pub fn encode_weights(weights: &Weights) -> Vec<u8> {
    let capacity = 128
        + weights.algorithm.len()
        + weights.safetensors.len()
        + weights.signature.as_ref().map_or(0, Vec::len);
    encode_frame(WEIGHTS_MAGIC, weights, capacity)
}

/// Decodes a weights frame and checks the hash ([`DecodeError::HashMismatch`]) and the
/// algorithm (one of [`ALGORITHMS`], else [`DecodeError::Invalid`]). The safetensors file itself
/// is not parsed here, nor the signature checked.
pub fn decode_weights(bytes: &[u8]) -> Result<Weights, DecodeError> {
    let weights: Weights = decode_frame(bytes, WEIGHTS_MAGIC)?;
    if !weights.hash_matches() {
        return Err(DecodeError::HashMismatch);
    }
    if !ALGORITHMS.contains(&weights.algorithm.as_str()) {
        return Err(DecodeError::Invalid {
            field: "algorithm",
            reason: "must be \"sac\" or \"td3\"",
        });
    }
    Ok(weights)
}

fn encode_frame<T: Serialize>(magic: [u8; 4], body: &T, capacity: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_BYTES + capacity);
    out.extend_from_slice(&magic);
    out.extend_from_slice(&WIRE_VERSION.to_le_bytes());
    // postcard fails only on a full fixed-size buffer, a sequence of unknown length or a custom
    // serialiser error; a growing Vec and these derived types have none of them.
    postcard::to_extend(body, out).expect("postcard encodes wire structs into a Vec")
}

fn decode_frame<T: DeserializeOwned>(bytes: &[u8], magic: [u8; 4]) -> Result<T, DecodeError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError::Oversized {
            len: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    let [m0, m1, m2, m3, v0, v1, body @ ..] = bytes else {
        return Err(DecodeError::Truncated { len: bytes.len() });
    };
    let found = [*m0, *m1, *m2, *m3];
    if found != magic {
        return Err(DecodeError::BadMagic {
            found,
            expected: magic,
        });
    }
    let version = u16::from_le_bytes([*v0, *v1]);
    if version != WIRE_VERSION {
        return Err(DecodeError::WrongVersion {
            found: version,
            expected: WIRE_VERSION,
        });
    }
    let (value, rest) = postcard::take_from_bytes::<T>(body).map_err(|err| match err {
        postcard::Error::DeserializeUnexpectedEnd => DecodeError::Truncated { len: bytes.len() },
        err => DecodeError::Malformed(err.to_string()),
    })?;
    if !rest.is_empty() {
        return Err(DecodeError::TrailingBytes { extra: rest.len() });
    }
    Ok(value)
}

// ---------------------------------------------------------------------------------------------
// JSON messages
// ---------------------------------------------------------------------------------------------

/// Telemetry and heartbeats: one JSON object tagged by `"type"`.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Telemetry {
    /// `"episode"`: an actor finished an episode.
    Episode(EpisodeTelemetry),
    /// `"forces"`: an actor's low-level force samples.
    Forces(ForceTelemetry),
    /// `"learner"`: the learner's periodic statistics.
    Learner(LearnerTelemetry),
    /// `"eval"`: the result of an evaluation round.
    Eval(EvalTelemetry),
    /// `"heartbeat"`: an actor's periodic sign of life.
    Heartbeat(Heartbeat),
    /// `"bridge"`: the robot bridge's periodic state.
    Bridge(BridgeTelemetry),
}

/// How an episode ended.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// `"success"`: the peg reached the insertion depth.
    Success,
    /// `"force_limit"`: a contact or internal force passed its limit.
    ForceLimit,
    /// `"chain_violated"`: the closed chain's residual passed its limit (the grasp was lost).
    ChainViolated,
    /// `"time_limit"`: the episode ran out of steps.
    TimeLimit,
    /// `"unreachable"`: the demanded pose was beyond the arms (inverse kinematics failed).
    Unreachable,
}

/// `"episode"`: one finished episode of one actor.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct EpisodeTelemetry {
    /// The actor's id.
    pub actor: u32,
    /// The actor-local episode index, from 0.
    pub episode: u64,
    /// The actor's total environment steps (high-level), this episode's included.
    pub env_steps: u64,
    /// The episode's undiscounted return (JSON `"return"`).
    #[serde(rename = "return")]
    pub episode_return: f64,
    /// High-level steps in the episode.
    pub steps: u32,
    /// How it ended.
    pub outcome: Outcome,
    /// Whether it succeeded (`outcome` is `success`).
    pub success: bool,
    /// The largest contact force magnitude `|F_env|` in the episode, N.
    pub max_force_n: f64,
    /// The policy version that acted at the episode's end.
    pub policy_version: u64,
    /// When the episode ended, seconds since the Unix epoch.
    pub wall_time_s: f64,
}

/// One low-level sample in a [`ForceTelemetry`]; vectors are world-frame `[x, y, z]`.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct ForceSample {
    /// Time since the episode's start, s.
    pub t_s: f64,
    /// The contact force the hole's mount measures, N.
    pub f_env_n: [f64; 3],
    /// Each arm's wrist force, the force it applies to the object, N: `[arm 0, arm 1]`.
    pub wrist_force_n: [[f64; 3]; 2],
    /// Insertion depth of the peg's tip below the hole's mouth, m.
    pub depth_m: f64,
    /// The outer impedance's translational stiffness in force, N/m.
    pub stiffness_n_per_m: [f64; 3],
    /// The outer impedance's translational damping, N·s/m.
    pub damping_ns_per_m: [f64; 3],
}

/// `"forces"`: the low-level samples of one high-level step of one actor.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct ForceTelemetry {
    /// The actor's id.
    pub actor: u32,
    /// The actor-local episode index.
    pub episode: u64,
    /// The high-level step within the episode the samples belong to, from 0.
    pub step: u32,
    /// The low-level control period, s (1 / `task.low_level_hz`).
    pub dt_s: f64,
    /// Low-level periods between consecutive samples: 1 sends every sample.
    pub decimation: u32,
    /// The samples, oldest first.
    pub samples: Vec<ForceSample>,
}

/// One actor as the learner sees it, in a [`LearnerTelemetry`].
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct ActorLag {
    /// The actor's id.
    pub actor: u32,
    /// The policy version in the actor's last heartbeat or transitions.
    pub policy_version: u64,
    /// The learner's weights version minus `policy_version` (negative if the actor is ahead,
    /// e.g. after the learner resumed from an older checkpoint).
    pub lag: i64,
    /// Seconds since the learner last heard from the actor.
    pub last_seen_s: f64,
}

/// `"learner"`: the learner's periodic statistics.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct LearnerTelemetry {
    /// Gradient updates so far.
    pub updates: u64,
    /// Updates per second over the last reporting period.
    pub updates_per_s: f64,
    /// Transitions inserted into the replay buffer so far.
    pub env_steps: u64,
    /// Transitions in the replay buffer now.
    pub replay_len: u64,
    /// Achieved sampled transitions per inserted transition (updates × batch size / inserted);
    /// 0 before any insert.
    pub samples_per_insert: f64,
    /// The samples-per-insert ratio the learner aims at.
    pub target_samples_per_insert: f64,
    /// Mean critic loss over the period; `null` before the first update.
    pub critic_loss: Option<f64>,
    /// Mean actor loss over the period; `null` before the first actor update.
    pub actor_loss: Option<f64>,
    /// SAC's entropy temperature α; `null` for TD3.
    pub alpha: Option<f64>,
    /// Mean policy entropy estimate (−log π), nats; `null` for TD3 or before the first update.
    pub entropy: Option<f64>,
    /// Mean Q value over the period's minibatches; `null` before the first update.
    pub q_mean: Option<f64>,
    /// The latest published [`Weights::policy_version`].
    pub weights_version: u64,
    /// Every actor heard from, by id.
    pub actors: Vec<ActorLag>,
    /// Transition messages dropped since the start, by [`DecodeError::kind`] (plus whatever
    /// other reasons the learner counts, e.g. a sequence gap).
    pub dropped: BTreeMap<String, u64>,
    /// When the statistics were taken, seconds since the Unix epoch.
    pub wall_time_s: f64,
}

/// `"eval"`: the result of one evaluation round (deterministic policy, fresh seeds).
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct EvalTelemetry {
    /// Transitions inserted when the evaluated weights were taken.
    pub env_steps: u64,
    /// Gradient updates when the evaluated weights were taken.
    pub updates: u64,
    /// Episodes evaluated.
    pub episodes: u32,
    /// Fraction of them that succeeded, 0 to 1.
    pub success_rate: f64,
    /// Mean undiscounted return.
    pub mean_return: f64,
    /// Mean high-level steps per episode.
    pub mean_steps: f64,
    /// The policy version evaluated.
    pub policy_version: u64,
    /// When the round finished, seconds since the Unix epoch.
    pub wall_time_s: f64,
}

/// `"heartbeat"`: an actor's periodic sign of life.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Heartbeat {
    /// The actor's id.
    pub actor: u32,
    /// The policy version it acts with.
    pub policy_version: u64,
    /// Its total environment steps (high-level).
    pub env_steps: u64,
    /// Its finished episodes.
    pub episodes: u64,
    /// Its environment steps per second over the last period.
    pub steps_per_s: f64,
    /// Whether it is paused by [`Control::PauseActors`].
    pub paused: bool,
    /// When it was sent, seconds since the Unix epoch.
    pub wall_time_s: f64,
}

/// Where the robot bridge's safety supervisor stands.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[serde(rename_all = "snake_case")]
pub enum BridgeMode {
    /// `"disarmed"`: not commanding until an operator arms it.
    Disarmed,
    /// `"armed"`: commanding the arms.
    Armed,
    /// `"held"`: a protective hold, the last safe targets repeated.
    Held,
    /// `"stopped"`: nothing commanded; the controllers' watchdogs stop their programs.
    Stopped,
}

/// `"bridge"`: the robot bridge's state, sent about ten times a second while it runs.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct BridgeTelemetry {
    /// The supervisor's mode.
    pub mode: BridgeMode,
    /// Computing and checking only, never commanding.
    pub dry_run: bool,
    /// Why the last hold or stop tripped, or why the last episode could not run.
    pub reason: Option<String>,
    /// Episodes started since the bridge started, this one included.
    pub episode: u64,
    /// High-level steps into the episode.
    pub step: u32,
    /// How the episode ended, while it has not restarted.
    pub outcome: Option<Outcome>,
    /// The running policy's version.
    pub policy_version: u64,
    /// Weights messages refused (bad signature, not newer, wrong shapes, non-finite).
    pub rejected_weights: u64,
    /// Policies swapped in since the bridge started.
    pub swaps: u64,
    /// The contact force estimated from both wrists, N, world `[x, y, z]`.
    pub f_env_n: [f64; 3],
    /// Insertion depth by kinematics against the nominal hole, m.
    pub depth_m: f64,
    /// The largest `|F_env|` this episode, N.
    pub max_force_n: f64,
    /// Control cycles this episode.
    pub cycles: u64,
    /// The control period's 99th-percentile deviation from the controller's, over the last
    /// report interval, µs.
    pub period_jitter_us_p99: f64,
    /// When it was sent, seconds since the Unix epoch.
    pub wall_time_s: f64,
}

/// Commands to the whole run, tagged by `"type"`.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Control {
    /// `"stop"`: every process of the run finishes cleanly and exits.
    Stop {
        /// Why, for the logs.
        reason: String,
    },
    /// `"pause_actors"`: actors stop (`true`) or resume (`false`) stepping; they keep their
    /// heartbeats.
    PauseActors {
        /// Whether to pause.
        paused: bool,
    },
}

macro_rules! into_telemetry {
    ($($variant:ident($ty:ty)),* $(,)?) => {$(
        impl From<$ty> for Telemetry {
            fn from(msg: $ty) -> Self {
                Self::$variant(msg)
            }
        }
    )*};
}

into_telemetry!(
    Episode(EpisodeTelemetry),
    Forces(ForceTelemetry),
    Learner(LearnerTelemetry),
    Eval(EvalTelemetry),
    Heartbeat(Heartbeat),
    Bridge(BridgeTelemetry),
);

mod sealed {
    pub trait Sealed {}
    impl Sealed for super::Telemetry {}
    impl Sealed for super::Control {}
}

/// A top-level JSON message: [`Telemetry`] or [`Control`].
pub trait JsonMessage: Serialize + sealed::Sealed {}

impl JsonMessage for Telemetry {}
impl JsonMessage for Control {}

/// The object on the wire: `"v"`, then the message's `"type"` and fields.
#[derive(Serialize)]
struct Envelope<'a, T> {
    v: u16,
    #[serde(flatten)]
    msg: &'a T,
}

/// Only the version, read before the rest so that a newer message is
/// [`DecodeError::WrongVersion`] rather than malformed.
#[derive(Deserialize)]
struct VersionProbe {
    v: u16,
}

/// `msg` as compact JSON with `"v"` first, then `"type"`, then the fields in declaration order;
/// refuses a NaN or infinity anywhere ([`EncodeError::NonFinite`]) and a result over
/// [`MAX_MESSAGE_BYTES`].
pub fn encode_json<T: JsonMessage>(msg: &T) -> Result<Vec<u8>, EncodeError> {
    let mut check = FiniteCheck::default();
    msg.serialize(&mut check).map_err(|err| match err {
        CheckError::NonFinite(path) => EncodeError::NonFinite { path },
        CheckError::Other(message) => EncodeError::Json(message),
    })?;
    let bytes = serde_json::to_vec(&Envelope {
        v: JSON_VERSION,
        msg,
    })
    .map_err(|err| EncodeError::Json(err.to_string()))?;
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(EncodeError::Oversized {
            len: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    Ok(bytes)
}

/// Decodes a telemetry or heartbeat message; unknown fields are ignored.
pub fn decode_telemetry(bytes: &[u8]) -> Result<Telemetry, DecodeError> {
    decode_json(bytes)
}

/// Decodes a control message; unknown fields are ignored.
pub fn decode_control(bytes: &[u8]) -> Result<Control, DecodeError> {
    decode_json(bytes)
}

fn decode_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError::Oversized {
            len: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    let json_error = |err: serde_json::Error| match err.classify() {
        serde_json::error::Category::Eof => DecodeError::Truncated { len: bytes.len() },
        _ => DecodeError::Malformed(err.to_string()),
    };
    let VersionProbe { v } = serde_json::from_slice(bytes).map_err(json_error)?;
    if v != JSON_VERSION {
        return Err(DecodeError::WrongVersion {
            found: v,
            expected: JSON_VERSION,
        });
    }
    serde_json::from_slice(bytes).map_err(json_error)
}

/// Seconds since the Unix epoch now, for the `wall_time_s` fields (0 if the clock is before it).
pub fn unix_time_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |elapsed| elapsed.as_secs_f64())
}

// ---------------------------------------------------------------------------------------------
// The finiteness check: a serializer that writes nothing and fails at the first non-finite float
// ---------------------------------------------------------------------------------------------

/// Walks a value through serde and fails at the first NaN or infinity, naming its path.
#[derive(Default)]
struct FiniteCheck {
    path: String,
}

enum PathSegment<'s> {
    Field(&'s str),
    Index(usize),
}

impl FiniteCheck {
    fn float(&self, finite: bool) -> Result<(), CheckError> {
        if finite {
            Ok(())
        } else {
            Err(CheckError::NonFinite(self.path.clone()))
        }
    }

    fn nested<T: ?Sized + Serialize>(
        &mut self,
        segment: PathSegment<'_>,
        value: &T,
    ) -> Result<(), CheckError> {
        let len = self.path.len();
        match segment {
            PathSegment::Field(name) => {
                if !self.path.is_empty() {
                    self.path.push('.');
                }
                self.path.push_str(name);
            }
            PathSegment::Index(index) => {
                // Writing into a String cannot fail.
                let _ = write!(self.path, "[{index}]");
            }
        }
        let result = value.serialize(&mut *self);
        self.path.truncate(len);
        result
    }
}

#[derive(Debug)]
enum CheckError {
    NonFinite(String),
    Other(String),
}

impl Display for CheckError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite(path) => write!(f, "`{path}` is not finite"),
            Self::Other(message) => f.write_str(message),
        }
    }
}

impl std::error::Error for CheckError {}

impl ser::Error for CheckError {
    fn custom<T: Display>(msg: T) -> Self {
        Self::Other(msg.to_string())
    }
}

/// A sequence, tuple, map or struct being walked; `index` counts elements and map entries.
struct Compound<'a> {
    check: &'a mut FiniteCheck,
    index: usize,
}

impl Compound<'_> {
    fn element<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), CheckError> {
        let index = self.index;
        self.index += 1;
        self.check.nested(PathSegment::Index(index), value)
    }
}

macro_rules! ignore_scalars {
    ($($method:ident($ty:ty)),* $(,)?) => {$(
        fn $method(self, _: $ty) -> Result<(), CheckError> {
            Ok(())
        }
    )*};
}

impl<'a> ser::Serializer for &'a mut FiniteCheck {
    type Ok = ();
    type Error = CheckError;
    type SerializeSeq = Compound<'a>;
    type SerializeTuple = Compound<'a>;
    type SerializeTupleStruct = Compound<'a>;
    type SerializeTupleVariant = Compound<'a>;
    type SerializeMap = Compound<'a>;
    type SerializeStruct = Compound<'a>;
    type SerializeStructVariant = Compound<'a>;

    ignore_scalars!(
        serialize_bool(bool),
        serialize_i8(i8),
        serialize_i16(i16),
        serialize_i32(i32),
        serialize_i64(i64),
        serialize_i128(i128),
        serialize_u8(u8),
        serialize_u16(u16),
        serialize_u32(u32),
        serialize_u64(u64),
        serialize_u128(u128),
        serialize_char(char),
        serialize_str(&str),
        serialize_bytes(&[u8]),
        serialize_unit_struct(&'static str),
    );

    fn serialize_f32(self, v: f32) -> Result<(), CheckError> {
        self.float(v.is_finite())
    }

    fn serialize_f64(self, v: f64) -> Result<(), CheckError> {
        self.float(v.is_finite())
    }

    fn serialize_none(self) -> Result<(), CheckError> {
        Ok(())
    }

    fn serialize_some<T: ?Sized + Serialize>(self, value: &T) -> Result<(), CheckError> {
        value.serialize(self)
    }

    fn serialize_unit(self) -> Result<(), CheckError> {
        Ok(())
    }

    fn serialize_unit_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
    ) -> Result<(), CheckError> {
        Ok(())
    }

    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _name: &'static str,
        value: &T,
    ) -> Result<(), CheckError> {
        value.serialize(self)
    }

    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _name: &'static str,
        _index: u32,
        variant: &'static str,
        value: &T,
    ) -> Result<(), CheckError> {
        self.nested(PathSegment::Field(variant), value)
    }

    fn serialize_seq(self, _len: Option<usize>) -> Result<Compound<'a>, CheckError> {
        Ok(Compound {
            check: self,
            index: 0,
        })
    }

    fn serialize_tuple(self, len: usize) -> Result<Compound<'a>, CheckError> {
        self.serialize_seq(Some(len))
    }

    fn serialize_tuple_struct(
        self,
        _name: &'static str,
        len: usize,
    ) -> Result<Compound<'a>, CheckError> {
        self.serialize_seq(Some(len))
    }

    fn serialize_tuple_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        len: usize,
    ) -> Result<Compound<'a>, CheckError> {
        self.serialize_seq(Some(len))
    }

    fn serialize_map(self, len: Option<usize>) -> Result<Compound<'a>, CheckError> {
        self.serialize_seq(len)
    }

    fn serialize_struct(self, _name: &'static str, len: usize) -> Result<Compound<'a>, CheckError> {
        self.serialize_seq(Some(len))
    }

    fn serialize_struct_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        len: usize,
    ) -> Result<Compound<'a>, CheckError> {
        self.serialize_seq(Some(len))
    }
}

impl ser::SerializeSeq for Compound<'_> {
    type Ok = ();
    type Error = CheckError;

    fn serialize_element<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), CheckError> {
        self.element(value)
    }

    fn end(self) -> Result<(), CheckError> {
        Ok(())
    }
}

impl ser::SerializeTuple for Compound<'_> {
    type Ok = ();
    type Error = CheckError;

    fn serialize_element<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), CheckError> {
        self.element(value)
    }

    fn end(self) -> Result<(), CheckError> {
        Ok(())
    }
}

impl ser::SerializeTupleStruct for Compound<'_> {
    type Ok = ();
    type Error = CheckError;

    fn serialize_field<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), CheckError> {
        self.element(value)
    }

    fn end(self) -> Result<(), CheckError> {
        Ok(())
    }
}

impl ser::SerializeTupleVariant for Compound<'_> {
    type Ok = ();
    type Error = CheckError;

    fn serialize_field<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), CheckError> {
        self.element(value)
    }

    fn end(self) -> Result<(), CheckError> {
        Ok(())
    }
}

impl ser::SerializeMap for Compound<'_> {
    type Ok = ();
    type Error = CheckError;

    fn serialize_key<T: ?Sized + Serialize>(&mut self, key: &T) -> Result<(), CheckError> {
        self.check.nested(PathSegment::Index(self.index), key)
    }

    fn serialize_value<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), CheckError> {
        self.element(value)
    }

    fn end(self) -> Result<(), CheckError> {
        Ok(())
    }
}

impl ser::SerializeStruct for Compound<'_> {
    type Ok = ();
    type Error = CheckError;

    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        key: &'static str,
        value: &T,
    ) -> Result<(), CheckError> {
        self.check.nested(PathSegment::Field(key), value)
    }

    fn end(self) -> Result<(), CheckError> {
        Ok(())
    }
}

impl ser::SerializeStructVariant for Compound<'_> {
    type Ok = ();
    type Error = CheckError;

    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        key: &'static str,
        value: &T,
    ) -> Result<(), CheckError> {
        self.check.nested(PathSegment::Field(key), value)
    }

    fn end(self) -> Result<(), CheckError> {
        Ok(())
    }
}
