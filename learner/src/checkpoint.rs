//! Checkpoints as safetensors files: weights under PyTorch-style names, the Adam moments beside
//! them, and everything else (step counts, α, the generator's state, the update counter, the
//! architecture) in the file's string metadata. Files are written to a temporary name, synced
//! and renamed ([`replace_file`]), so neither a crash nor a power cut leaves a half-written
//! checkpoint in place of a good one, and weights holding NaN or infinity are never written.
//! The header is written here, its entries in key order, so the same contents always give the
//! same bytes.
//!
//! Tensor names: `actor.*`, `critic1.*`, `critic2.*`, `critic1_target.*`, `critic2_target.*`,
//! `actor_target.*` (TD3), `log_alpha`; Adam's moments as `optim.{actor,critic}.exp_avg.<name>`
//! and `optim.{actor,critic}.exp_avg_sq.<name>`, and `optim.alpha.exp_avg`, `optim.alpha.exp_avg_sq`.
//! In PyTorch: `actor.load_state_dict({k[6:]: v for k, v in load_file(p).items() if
//! k.startswith("actor.")})`.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

use controller::task::Spaces;
use safetensors::{Dtype, SafeTensors};

use crate::config::{Algorithm, EncoderKind, LearnerParams};
use crate::error::CheckpointError;
use crate::layers::AdamState;
use crate::learner::Learner;
use crate::params::ParamStore;
use crate::replay::ReplayBuffer;
use crate::rng::Rng;

/// The `format` metadata entry of learner checkpoints.
pub const LEARNER_FORMAT: &str = "lac-learner/1";
/// The `format` metadata entry of policy files: the actor alone, as weights messages carry it.
pub const POLICY_FORMAT: &str = "lac-policy/1";
/// The `format` metadata entry of replay files.
pub const REPLAY_FORMAT: &str = "lac-replay/1";

/// An owned f32 tensor: its shape and its values as little-endian bytes.
struct F32Tensor {
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl F32Tensor {
    fn new(shape: Vec<usize>, data: &[f32]) -> Self {
        Self {
            shape,
            bytes: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }
}

/// The safetensors header of `tensors` (sorted by name, as the format's crate lays out tensors
/// of one dtype) and `meta`, padded with spaces to a multiple of 8 bytes.
///
/// Written here rather than by `safetensors::serialize`, which takes the metadata as a std
/// `HashMap` and so orders it differently in every process: with the entries in key order, the
/// same weights and metadata always give the same bytes (a policy's hash, a kept file's diff).
fn header(tensors: &mut [(String, F32Tensor)], meta: &BTreeMap<String, String>) -> Vec<u8> {
    tensors.sort_by(|(a, _), (b, _)| a.cmp(b));
    let mut json = serde_json::Map::new();
    json.insert("__metadata__".into(), serde_json::json!(meta));
    let mut offset = 0;
    for (name, tensor) in tensors.iter() {
        let end = offset + tensor.bytes.len();
        json.insert(
            name.clone(),
            serde_json::json!({
                "dtype": "F32",
                "shape": tensor.shape,
                "data_offsets": [offset, end],
            }),
        );
        offset = end;
    }
    let mut bytes = serde_json::Value::Object(json).to_string().into_bytes();
    bytes.resize(bytes.len().next_multiple_of(8), b' ');
    bytes
}

/// `tensors` and `meta` as a safetensors file to `out`: the header's length (8 bytes, little
/// endian), the header, the tensors' data in the header's order.
fn encode(
    mut tensors: Vec<(String, F32Tensor)>,
    meta: &BTreeMap<String, String>,
    out: &mut impl Write,
) -> std::io::Result<()> {
    let header = header(&mut tensors, meta);
    out.write_all(&(header.len() as u64).to_le_bytes())?;
    out.write_all(&header)?;
    for (_, tensor) in &tensors {
        out.write_all(&tensor.bytes)?;
    }
    out.flush()
}

/// Writes `tensors` and `meta` to `path` ([`replace_file`]).
fn write(
    path: &Path,
    tensors: Vec<(String, F32Tensor)>,
    meta: BTreeMap<String, String>,
) -> Result<(), CheckpointError> {
    replace_file(path, |out| encode(tensors, &meta, out)).map_err(|source| CheckpointError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Replaces `path` with what `write` writes, so that `path` holds the old contents or the new
/// ones, whole, whatever stops the process or the machine part-way.
///
/// The contents go to `path` + `.tmp` (buffered), are flushed and synced to the disk, then
/// renamed over `path`, and the directory is synced so that the rename is on the disk too. A
/// rename alone survives a crashed process but not a power cut: a file system may put the
/// rename on the disk before the data it names. Copying and syncing a 142 MB replay buffer took
/// 0.36 s on the project's virtual disk, against minutes between checkpoints. If `write` or
/// any step fails, the temporary file is removed and `path` is left as it was.
///
/// # Errors
/// What `write` returns, or the file system's error.
pub fn replace_file<F>(path: &Path, write: F) -> std::io::Result<()>
where
    F: FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
{
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let written = (|| {
        let mut out = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        write(&mut out)?;
        let file = out
            .into_inner()
            .map_err(std::io::IntoInnerError::into_error)?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        // The temporary file is the only thing written; the error says why.
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    sync_dir(path)
}

/// Syncs the directory holding `path`, so that a rename into it is on the disk.
#[cfg(unix)]
fn sync_dir(path: &Path) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::File::open(dir)?.sync_all()
}

/// Directories cannot be opened to sync them here; the rename is as durable as the platform
/// makes it.
#[cfg(not(unix))]
fn sync_dir(_path: &Path) -> std::io::Result<()> {
    Ok(())
}

/// A read checkpoint file: its bytes and parsed header, to look tensors and metadata up in.
struct Reader {
    path: PathBuf,
    bytes: Vec<u8>,
    data_start: usize,
    header: safetensors::tensor::Metadata,
    meta: HashMap<String, String>,
}

impl Reader {
    fn open(path: &Path) -> Result<Self, CheckpointError> {
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_bytes(path, bytes)
    }

    /// `bytes` as a safetensors file; `path` names it in errors.
    fn from_bytes(path: &Path, bytes: Vec<u8>) -> Result<Self, CheckpointError> {
        let st_err = |source| CheckpointError::Safetensors {
            path: path.to_owned(),
            source,
        };
        // Full validation once (offsets, sizes), then the header is enough to find tensors.
        SafeTensors::deserialize(&bytes).map_err(st_err)?;
        let (n, header) = SafeTensors::read_metadata(&bytes).map_err(st_err)?;
        let meta = header.metadata().clone().unwrap_or_default();
        Ok(Self {
            path: path.to_owned(),
            bytes,
            data_start: 8 + n,
            header,
            meta,
        })
    }

    fn format_error(&self, reason: String) -> CheckpointError {
        CheckpointError::Format {
            path: self.path.clone(),
            reason,
        }
    }

    fn meta(&self, key: &str) -> Result<&str, CheckpointError> {
        self.meta
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| self.format_error(format!("metadata `{key}` is missing")))
    }

    fn meta_u64(&self, key: &str) -> Result<u64, CheckpointError> {
        let v = self.meta(key)?;
        v.parse()
            .map_err(|_| self.format_error(format!("metadata `{key}` = {v:?} is not an integer")))
    }

    /// Checks metadata `key` equals `expected`.
    fn expect(&self, key: &str, expected: &str) -> Result<(), CheckpointError> {
        let found = self.meta(key)?;
        if found == expected {
            Ok(())
        } else {
            Err(CheckpointError::Mismatch {
                path: self.path.clone(),
                key: key.to_owned(),
                found: found.to_owned(),
                expected: expected.to_owned(),
            })
        }
    }

    /// Reads the f32 tensor `name` of `shape` into `out`.
    fn read_into(
        &self,
        name: &str,
        shape: &[usize],
        out: &mut [f32],
    ) -> Result<(), CheckpointError> {
        let info = self
            .header
            .info(name)
            .ok_or_else(|| self.format_error(format!("tensor `{name}` is missing")))?;
        if info.dtype != Dtype::F32 || info.shape != shape {
            return Err(self.format_error(format!(
                "tensor `{name}` is {:?} {:?}, expected F32 {shape:?}",
                info.dtype, info.shape
            )));
        }
        let (start, end) = info.data_offsets;
        let data = &self.bytes[self.data_start + start..self.data_start + end];
        for (o, b) in out.iter_mut().zip(data.chunks_exact(4)) {
            *o = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        Ok(())
    }

    fn read_store(&self, store: &mut ParamStore) -> Result<(), CheckpointError> {
        let infos = store.infos().to_vec();
        for info in infos {
            self.read_into(&info.name, &info.shape, info.slot.of_mut(store.data_mut()))?;
        }
        Ok(())
    }

    fn read_adam(
        &self,
        group: &str,
        store: &ParamStore,
        state: &mut AdamState,
    ) -> Result<(), CheckpointError> {
        for info in store.infos() {
            let m = info.slot.of_mut(&mut state.m);
            self.read_into(
                &format!("optim.{group}.exp_avg.{}", info.name),
                &info.shape,
                m,
            )?;
            let v = info.slot.of_mut(&mut state.v);
            self.read_into(
                &format!("optim.{group}.exp_avg_sq.{}", info.name),
                &info.shape,
                v,
            )?;
        }
        state.t = self.meta_u64(&format!("optim.{group}.step"))?;
        Ok(())
    }
}

fn store_tensors(store: &ParamStore, out: &mut Vec<(String, F32Tensor)>) {
    for info in store.infos() {
        out.push((
            info.name.clone(),
            F32Tensor::new(info.shape.clone(), info.slot.of(store.data())),
        ));
    }
}

fn adam_tensors(
    group: &str,
    store: &ParamStore,
    state: &AdamState,
    out: &mut Vec<(String, F32Tensor)>,
) {
    for info in store.infos() {
        let shape = info.shape.clone();
        out.push((
            format!("optim.{group}.exp_avg.{}", info.name),
            F32Tensor::new(shape.clone(), info.slot.of(&state.m)),
        ));
        out.push((
            format!("optim.{group}.exp_avg_sq.{}", info.name),
            F32Tensor::new(shape, info.slot.of(&state.v)),
        ));
    }
}

fn join(widths: &[usize]) -> String {
    widths
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

/// The metadata that fixes the networks' shapes, checked on load.
pub(crate) fn architecture(params: &LearnerParams, spaces: &Spaces) -> BTreeMap<String, String> {
    [
        ("algorithm", params.algorithm.name().to_owned()),
        ("encoder", params.encoder.name().to_owned()),
        ("motion_dim", spaces.motion_dim.to_string()),
        ("force_steps", spaces.force_steps.to_string()),
        ("force_channels", spaces.force_channels.to_string()),
        ("action_dim", spaces.action_dim.to_string()),
        ("lstm_hidden", params.lstm_hidden.to_string()),
        ("force_features", params.force_features.to_string()),
        ("actor_hidden", join(&params.actor_hidden)),
        ("critic_hidden", join(&params.critic_hidden)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect()
}

impl Learner {
    /// Saves the learner to `path` (see the module doc for the layout), with `extra` entries
    /// added to the metadata (a trainer's counters; keys must not clash with the learner's).
    ///
    /// # Errors
    /// IO errors, and [`CheckpointError::NonFinite`] if a weight is NaN or infinite, in which
    /// case the file at `path` is left as it was.
    pub fn save(
        &self,
        path: &Path,
        extra: &BTreeMap<String, String>,
    ) -> Result<(), CheckpointError> {
        let mut stores = vec![&self.actor_p, &self.critic_p, &self.critic_target];
        stores.extend(self.actor_target.as_ref());
        for store in &stores {
            if let Some(parameter) = store.first_non_finite() {
                return Err(CheckpointError::NonFinite {
                    path: path.to_owned(),
                    parameter: parameter.to_owned(),
                });
            }
        }
        let mut tensors = Vec::new();
        for store in stores {
            store_tensors(store, &mut tensors);
        }
        adam_tensors("actor", &self.actor_p, &self.actor_opt, &mut tensors);
        adam_tensors("critic", &self.critic_p, &self.critic_opt, &mut tensors);
        tensors.push((
            "log_alpha".into(),
            F32Tensor::new(vec![1], &[self.log_alpha]),
        ));
        tensors.push((
            "optim.alpha.exp_avg".into(),
            F32Tensor::new(vec![1], &self.alpha_opt.m),
        ));
        tensors.push((
            "optim.alpha.exp_avg_sq".into(),
            F32Tensor::new(vec![1], &self.alpha_opt.v),
        ));

        let mut meta = architecture(self.params(), &self.spaces());
        let rng = self.rng.state().map(|w| format!("{w:016x}")).join(",");
        for (k, v) in [
            ("format", LEARNER_FORMAT.to_owned()),
            ("updates", self.updates.to_string()),
            ("rng", rng),
            ("optim.actor.step", self.actor_opt.t.to_string()),
            ("optim.critic.step", self.critic_opt.t.to_string()),
            ("optim.alpha.step", self.alpha_opt.t.to_string()),
        ] {
            meta.insert(k.to_owned(), v);
        }
        for (k, v) in extra {
            meta.entry(k.clone()).or_insert_with(|| v.clone());
        }
        write(path, tensors, meta)
    }

    /// Loads a learner saved by [`save`](Self::save) for these `params` and `spaces`, and the
    /// file's whole metadata (where a trainer finds its `extra` entries).
    ///
    /// # Errors
    /// IO and format errors, and [`CheckpointError::Mismatch`] if the file's networks differ
    /// from what `params` and `spaces` describe.
    pub fn load(
        path: &Path,
        params: &LearnerParams,
        spaces: Spaces,
    ) -> Result<(Self, HashMap<String, String>), CheckpointError> {
        let file = Reader::open(path)?;
        file.expect("format", LEARNER_FORMAT)?;
        for (k, v) in architecture(params, &spaces) {
            file.expect(&k, &v)?;
        }
        let mut learner =
            Learner::new(params, spaces, 0).map_err(|e| file.format_error(e.to_string()))?;
        file.read_store(&mut learner.actor_p)?;
        file.read_store(&mut learner.critic_p)?;
        file.read_store(&mut learner.critic_target)?;
        if let Some(target) = learner.actor_target.as_mut() {
            file.read_store(target)?;
        }
        let (actor_p, critic_p) = (learner.actor_p.clone(), learner.critic_p.clone());
        file.read_adam("actor", &actor_p, &mut learner.actor_opt)?;
        file.read_adam("critic", &critic_p, &mut learner.critic_opt)?;
        let mut la = [0.0f32];
        file.read_into("log_alpha", &[1], &mut la)?;
        learner.log_alpha = la[0];
        file.read_into("optim.alpha.exp_avg", &[1], &mut learner.alpha_opt.m)?;
        file.read_into("optim.alpha.exp_avg_sq", &[1], &mut learner.alpha_opt.v)?;
        learner.alpha_opt.t = file.meta_u64("optim.alpha.step")?;
        learner.updates = file.meta_u64("updates")?;
        learner.rng = parse_rng(file.meta("rng")?)
            .ok_or_else(|| file.format_error("metadata `rng` is malformed".into()))?;
        Ok((learner, file.meta))
    }
}

fn parse_rng(s: &str) -> Option<Rng> {
    let words: Vec<u64> = s
        .split(',')
        .map(|w| u64::from_str_radix(w, 16).ok())
        .collect::<Option<_>>()?;
    Rng::from_state(words.try_into().ok()?)
}

/// The actor's architecture and weights read from a learner checkpoint, for [`crate::Policy`].
pub(crate) struct ActorFile {
    pub params: LearnerParams,
    pub spaces: Spaces,
    pub store: ParamStore,
    pub actor: crate::nets::Actor,
}

fn parse_widths(file: &Reader, key: &str) -> Result<Vec<usize>, CheckpointError> {
    let v = file.meta(key)?;
    v.split(',')
        .map(|w| w.parse().ok())
        .collect::<Option<_>>()
        .ok_or_else(|| file.format_error(format!("metadata `{key}` = {v:?} is malformed")))
}

/// Reads the actor of the learner checkpoint, or of the policy file ([`POLICY_FORMAT`], every
/// weight finite), at `path`, building it from the file's metadata.
pub(crate) fn read_actor(path: &Path) -> Result<ActorFile, CheckpointError> {
    let file = Reader::open(path)?;
    if file.meta("format")? == POLICY_FORMAT {
        let actor = actor_of(&file)?;
        return match first_non_finite(&actor.store) {
            Some(parameter) => Err(file.format_error(format!("`{parameter}` is not finite"))),
            None => Ok(actor),
        };
    }
    file.expect("format", LEARNER_FORMAT)?;
    actor_of(&file)
}

/// Reads a policy file ([`POLICY_FORMAT`]) held in memory; `label` names it in errors. Every
/// weight must be finite.
pub(crate) fn read_policy_bytes(label: &str, bytes: Vec<u8>) -> Result<ActorFile, CheckpointError> {
    let file = Reader::from_bytes(Path::new(label), bytes)?;
    file.expect("format", POLICY_FORMAT)?;
    let actor = actor_of(&file)?;
    match first_non_finite(&actor.store) {
        Some(parameter) => Err(file.format_error(format!("`{parameter}` is not finite"))),
        None => Ok(actor),
    }
}

/// The name of the first parameter of `store` holding NaN or infinity.
fn first_non_finite(store: &ParamStore) -> Option<String> {
    store
        .infos()
        .iter()
        .find(|info| info.slot.of(store.data()).iter().any(|v| !v.is_finite()))
        .map(|info| info.name.clone())
}

/// A policy file in memory: the actor's tensors (`actor.*`) and the architecture metadata of
/// a learner checkpoint, format [`POLICY_FORMAT`].
pub(crate) fn policy_bytes(
    store: &ParamStore,
    arch: &BTreeMap<String, String>,
) -> Result<Vec<u8>, CheckpointError> {
    if let Some(parameter) = first_non_finite(store) {
        return Err(CheckpointError::NonFinite {
            path: PathBuf::from("<policy>"),
            parameter,
        });
    }
    let mut tensors = Vec::new();
    store_tensors(store, &mut tensors);
    let mut meta = arch.clone();
    meta.insert("format".into(), POLICY_FORMAT.into());
    let mut bytes = Vec::new();
    encode(tensors, &meta, &mut bytes).map_err(|source| CheckpointError::Io {
        path: PathBuf::from("<policy>"),
        source,
    })?;
    Ok(bytes)
}

/// Builds the actor a checkpoint or policy file describes and reads its weights.
fn actor_of(file: &Reader) -> Result<ActorFile, CheckpointError> {
    let usize_of = |key: &str| file.meta_u64(key).map(|v| v as usize);
    let spaces = Spaces {
        motion_dim: usize_of("motion_dim")?,
        force_steps: usize_of("force_steps")?,
        force_channels: usize_of("force_channels")?,
        action_dim: usize_of("action_dim")?,
    };
    let algorithm = Algorithm::from_name(file.meta("algorithm")?)
        .ok_or_else(|| file.format_error("unknown algorithm".into()))?;
    let encoder = EncoderKind::from_name(file.meta("encoder")?)
        .ok_or_else(|| file.format_error("unknown encoder".into()))?;
    let params = LearnerParams {
        algorithm,
        encoder,
        lstm_hidden: usize_of("lstm_hidden")?,
        force_features: usize_of("force_features")?,
        actor_hidden: parse_widths(file, "actor_hidden")?,
        critic_hidden: parse_widths(file, "critic_hidden")?,
        ..LearnerParams::paper()
    };
    let mut store = ParamStore::new();
    let mut unused = Rng::seed_from(0);
    let stochastic = algorithm == Algorithm::Sac;
    let actor = crate::nets::Actor::new(
        &mut store.builder("actor", &mut unused),
        &spaces,
        &params,
        stochastic,
    );
    file.read_store(&mut store)?;
    Ok(ActorFile {
        params,
        spaces,
        store,
        actor,
    })
}

impl ReplayBuffer {
    /// Saves the filled part of the buffer and its write position to `path` (safetensors:
    /// `motion`, `forces`, `action`, `reward`, `done`, `next_motion`, `next_forces`).
    ///
    /// # Errors
    /// IO errors.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let tensors = self
            .fields()
            .into_iter()
            .map(|(name, data, width)| {
                (
                    name.to_owned(),
                    F32Tensor::new(vec![self.len(), width], data),
                )
            })
            .collect();
        let s = self.spaces();
        let meta = [
            ("format", REPLAY_FORMAT.to_owned()),
            ("len", self.len().to_string()),
            ("next", self.write_index().to_string()),
            ("capacity", self.capacity().to_string()),
            ("motion_dim", s.motion_dim.to_string()),
            ("force_steps", s.force_steps.to_string()),
            ("force_channels", s.force_channels.to_string()),
            ("action_dim", s.action_dim.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        write(path, tensors, meta)
    }

    /// Loads a buffer saved by [`save`](Self::save), which must match `capacity` and `spaces`.
    ///
    /// # Errors
    /// IO and format errors, or a mismatch of capacity or shapes.
    pub fn load(path: &Path, capacity: usize, spaces: Spaces) -> Result<Self, CheckpointError> {
        let file = Reader::open(path)?;
        file.expect("format", REPLAY_FORMAT)?;
        file.expect("capacity", &capacity.to_string())?;
        for (k, v) in [
            ("motion_dim", spaces.motion_dim),
            ("force_steps", spaces.force_steps),
            ("force_channels", spaces.force_channels),
            ("action_dim", spaces.action_dim),
        ] {
            file.expect(k, &v.to_string())?;
        }
        let len = file.meta_u64("len")? as usize;
        let next = file.meta_u64("next")? as usize;
        if len > capacity || next >= capacity || (len < capacity && next != len) {
            return Err(file.format_error(format!(
                "len {len} and next {next} do not fit capacity {capacity}"
            )));
        }
        let mut buffer = ReplayBuffer::new(capacity, spaces);
        let mut result = Ok(());
        buffer.restore(len, next, &mut |name, width, out| {
            if result.is_ok() {
                result = file.read_into(name, &[len, width], out);
            }
        });
        result.map(|()| buffer)
    }
}
