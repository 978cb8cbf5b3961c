//! Ed25519 signatures on weights messages, and the key files `lac keygen` writes.
//!
//! The learner signs every weights message it publishes with its secret key; the robot bridge
//! runs only weights whose signature verifies against the learner's public key, so a policy
//! reaches a robot only from the learner its operator trusts. What is signed is
//! [`signed_bytes`]: a context string, the policy version, the update count and the SHA-256 of
//! the safetensors file (so neither the weights nor their version can be changed, nor an old
//! policy replayed under a newer version).
//!
//! Key files are one line of text each, a label and 32 bytes in hex: `lac-ed25519-secret <hex>`
//! in `<name>.key` (written with mode 0600) and `lac-ed25519-public <hex>` in `<name>.pub`.
//!
//! ```
//! use lac_wire::msg::{Weights, WireSpaces};
//! use lac_wire::signing::{self, SignatureError};
//!
//! let key = signing::generate().unwrap();
//! let spaces = WireSpaces { motion_dim: 38, force_steps: 25, force_channels: 3, action_dim: 9 };
//! let mut weights = Weights::new(7, 700, "sac", spaces, vec![1, 2, 3]);
//! assert_eq!(signing::verify(&weights, &key.verifying_key()), Err(SignatureError::Unsigned));
//! signing::sign(&mut weights, &key);
//! assert_eq!(signing::verify(&weights, &key.verifying_key()), Ok(()));
//! weights.policy_version = 8; // relabelled: the signature no longer holds
//! assert_eq!(signing::verify(&weights, &key.verifying_key()), Err(SignatureError::Invalid));
//! ```

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use ed25519_dalek::{Signature, Signer as _, Verifier as _};
pub use ed25519_dalek::{SigningKey, VerifyingKey};

use crate::msg::Weights;

/// The context string that starts [`signed_bytes`], so a weights signature means nothing else.
pub const CONTEXT: &[u8; 13] = b"lac-weights/1";

/// The label of a secret key file's line.
pub const SECRET_LABEL: &str = "lac-ed25519-secret";

/// The label of a public key file's line.
pub const PUBLIC_LABEL: &str = "lac-ed25519-public";

/// Why a signature does not hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SignatureError {
    /// The message carries no signature.
    #[error("the weights are not signed")]
    Unsigned,
    /// The signature is not 64 bytes.
    #[error("the signature is {len} bytes, not 64")]
    Malformed {
        /// Its length.
        len: usize,
    },
    /// The signature does not verify against the key.
    #[error("the signature does not verify against the learner's public key")]
    Invalid,
}

/// Why a key could not be made, written or read.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The system's random source failed.
    #[error("cannot draw a random key: {0}")]
    Random(String),
    /// Reading or writing a key file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file exists already (keys are not overwritten).
    #[error("{}: exists already; remove it or choose another name", path.display())]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// The file is not a key file of the expected kind.
    #[error("{}: not a {expected} key file: expected one line `{label} <64 hex digits>`", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// "secret" or "public".
        expected: &'static str,
        /// The label expected.
        label: &'static str,
    },
    /// The public key's bytes are not a valid ed25519 point.
    #[error("{}: the bytes are not a valid ed25519 public key", path.display())]
    InvalidKey {
        /// The file.
        path: PathBuf,
    },
}

/// What a weights signature covers: [`CONTEXT`], the policy version and the update count
/// (little-endian `u64`s) and the SHA-256 of the safetensors file.
pub fn signed_bytes(weights: &Weights) -> [u8; 61] {
    let mut out = [0u8; 61];
    out[..13].copy_from_slice(CONTEXT);
    out[13..21].copy_from_slice(&weights.policy_version.to_le_bytes());
    out[21..29].copy_from_slice(&weights.updates.to_le_bytes());
    out[29..].copy_from_slice(&weights.sha256);
    out
}

/// Signs `weights` (replacing any signature).
pub fn sign(weights: &mut Weights, key: &SigningKey) {
    let signature = key.sign(&signed_bytes(weights));
    weights.signature = Some(signature.to_bytes().to_vec());
}

/// Checks `weights`' signature against `key`.
///
/// # Errors
/// No signature, one of the wrong length, or one that does not verify.
pub fn verify(weights: &Weights, key: &VerifyingKey) -> Result<(), SignatureError> {
    let bytes = weights
        .signature
        .as_deref()
        .ok_or(SignatureError::Unsigned)?;
    let bytes: &[u8; 64] = bytes
        .try_into()
        .map_err(|_| SignatureError::Malformed { len: bytes.len() })?;
    key.verify(&signed_bytes(weights), &Signature::from_bytes(bytes))
        .map_err(|_| SignatureError::Invalid)
}

/// A new secret key from the operating system's random source.
///
/// # Errors
/// The random source failing.
pub fn generate() -> Result<SigningKey, KeyError> {
    let mut secret = [0u8; 32];
    getrandom::fill(&mut secret).map_err(|e| KeyError::Random(e.to_string()))?;
    Ok(SigningKey::from_bytes(&secret))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().fold(String::with_capacity(64), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

fn unhex(text: &str) -> Option<[u8; 32]> {
    if text.len() != 64 || !text.is_ascii() {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

fn write_new(path: &Path, text: &str, secret: bool) -> Result<(), KeyError> {
    let io = |source| KeyError::Io {
        path: path.to_owned(),
        source,
    };
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    if secret {
        use std::os::unix::fs::OpenOptionsExt as _;
        options.mode(0o600);
    }
    #[cfg(not(unix))]
    let _ = secret;
    let mut file = options.open(path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::AlreadyExists {
            KeyError::Exists {
                path: path.to_owned(),
            }
        } else {
            io(source)
        }
    })?;
    file.write_all(text.as_bytes()).map_err(io)?;
    file.sync_all().map_err(io)
}

/// Writes `key` to `<dir>/<name>.key` (mode 0600) and its public half to `<dir>/<name>.pub`,
/// creating `dir`; returns the two paths. Existing files are not overwritten.
///
/// # Errors
/// A file that exists, IO errors.
pub fn write_key_pair(
    dir: &Path,
    name: &str,
    key: &SigningKey,
) -> Result<(PathBuf, PathBuf), KeyError> {
    std::fs::create_dir_all(dir).map_err(|source| KeyError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let (secret, public) = (
        dir.join(format!("{name}.key")),
        dir.join(format!("{name}.pub")),
    );
    for path in [&secret, &public] {
        if path.exists() {
            return Err(KeyError::Exists { path: path.clone() });
        }
    }
    write_new(
        &secret,
        &format!("{SECRET_LABEL} {}\n", hex(key.as_bytes())),
        true,
    )?;
    write_new(
        &public,
        &format!("{PUBLIC_LABEL} {}\n", hex(key.verifying_key().as_bytes())),
        false,
    )?;
    Ok((secret, public))
}

fn read_key_line(
    path: &Path,
    label: &'static str,
    expected: &'static str,
) -> Result<[u8; 32], KeyError> {
    let text = std::fs::read_to_string(path).map_err(|source| KeyError::Io {
        path: path.to_owned(),
        source,
    })?;
    let format = || KeyError::Format {
        path: path.to_owned(),
        expected,
        label,
    };
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let line = lines.next().ok_or_else(format)?;
    if lines.next().is_some() {
        return Err(format());
    }
    let (found, digits) = line.trim().split_once(' ').ok_or_else(format)?;
    if found != label {
        return Err(format());
    }
    unhex(digits.trim()).ok_or_else(format)
}

/// Reads a secret key file (`<name>.key`).
///
/// # Errors
/// IO errors; a file that is not a secret key file.
pub fn read_signing_key(path: &Path) -> Result<SigningKey, KeyError> {
    Ok(SigningKey::from_bytes(&read_key_line(
        path,
        SECRET_LABEL,
        "secret",
    )?))
}

/// Reads a public key file (`<name>.pub`).
///
/// # Errors
/// IO errors; a file that is not a public key file, or whose bytes are not a valid key.
pub fn read_verifying_key(path: &Path) -> Result<VerifyingKey, KeyError> {
    let bytes = read_key_line(path, PUBLIC_LABEL, "public")?;
    VerifyingKey::from_bytes(&bytes).map_err(|_| KeyError::InvalidKey {
        path: path.to_owned(),
    })
}
