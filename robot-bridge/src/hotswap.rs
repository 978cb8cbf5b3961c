//! Live policy hot-swap: weights checked off the control thread, then swapped in between two
//! control cycles without the control thread waiting, locking or touching the allocator.
//!
//! Two halves:
//!
//! - [`WeightsCheck`], on a thread of its own (the one that receives weights messages): decodes
//!   a message (the frame and its hash), verifies the learner's ed25519 signature, insists on a
//!   newer version than the last accepted, on the running config's shapes and network
//!   architecture, and on every weight being finite; then builds the [`Policy`]. Every refusal
//!   is a [`Rejection`] that says why; the running policy is untouched.
//! - [`swap_channel`]'s two ends: the checking thread [`offers`](Swapper::offer) an accepted
//!   policy, already built and boxed; the control thread calls
//!   [`ActivePolicy::swap_if_offered`] between cycles, which takes it with a non-blocking
//!   channel receive and moves two pointers. The replaced policy goes back to the checking
//!   side to be freed there, so the control thread never frees a policy either.

use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError, TrySendError};

use lac_wire::msg::{self, DecodeError, WireSpaces};
use lac_wire::signing::{self, SignatureError, VerifyingKey};
use learner::Policy;
use learner::error::CheckpointError;
use learner::service::wire_spaces;

/// Why a weights message was not swapped in.
#[derive(Debug, thiserror::Error)]
pub enum Rejection {
    /// Not a weights frame, or its hash does not match its bytes.
    #[error("undecodable weights: {0}")]
    Decode(#[from] DecodeError),
    /// Unsigned, or not signed by the learner's key.
    #[error("weights version {version}: {source}")]
    Signature {
        /// The version the message claims.
        version: u64,
        /// Why the signature does not hold.
        source: SignatureError,
    },
    /// Not newer than the policy accepted last.
    #[error("weights version {version} is not newer than the running version {current}")]
    NotNewer {
        /// The message's version.
        version: u64,
        /// The version accepted last.
        current: u64,
    },
    /// Observation or action shapes other than the running config's.
    #[error("weights version {version}: shapes {found} differ from the running {expected}")]
    Shapes {
        /// The message's version.
        version: u64,
        /// The message's shapes.
        found: WireSpaces,
        /// The running shapes.
        expected: WireSpaces,
    },
    /// The policy file is malformed or holds a non-finite weight.
    #[error("weights version {version}: {source}")]
    Policy {
        /// The message's version.
        version: u64,
        /// What the policy file lacks.
        source: CheckpointError,
    },
    /// Networks of another architecture (layer widths, encoder, algorithm).
    #[error("weights version {version}: the networks differ from the running policy's")]
    Architecture {
        /// The message's version.
        version: u64,
    },
}

impl Rejection {
    /// A short name of the reason, for counters.
    pub fn kind(&self) -> &'static str {
        match self {
            Rejection::Decode(_) => "decode",
            Rejection::Signature { .. } => "signature",
            Rejection::NotNewer { .. } => "not_newer",
            Rejection::Shapes { .. } => "shapes",
            Rejection::Policy { .. } => "policy",
            Rejection::Architecture { .. } => "architecture",
        }
    }
}

/// Checks weights messages against the running policy and the learner's public key.
pub struct WeightsCheck {
    reference: Policy,
    spaces: WireSpaces,
    key: VerifyingKey,
    current: u64,
}

impl std::fmt::Debug for WeightsCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WeightsCheck")
            .field("spaces", &self.spaces)
            .field("current", &self.current)
            .finish_non_exhaustive()
    }
}

impl WeightsCheck {
    /// A check against `running` (its shapes and architecture), running at `version`, for
    /// weights signed by `key`.
    pub fn new(running: &Policy, version: u64, key: VerifyingKey) -> Self {
        Self {
            spaces: wire_spaces(&running.spaces()),
            reference: running.clone(),
            key,
            current: version,
        }
    }

    /// The version accepted last (or the one given at construction).
    pub fn current(&self) -> u64 {
        self.current
    }

    /// Checks one message; an accepted one becomes the current version and its policy is
    /// returned with its version.
    ///
    /// # Errors
    /// Why the message was refused; the current version stays.
    pub fn check(&mut self, bytes: &[u8]) -> Result<(u64, Policy), Rejection> {
        let weights = msg::decode_weights(bytes)?;
        let version = weights.policy_version;
        signing::verify(&weights, &self.key)
            .map_err(|source| Rejection::Signature { version, source })?;
        if version <= self.current {
            return Err(Rejection::NotNewer {
                version,
                current: self.current,
            });
        }
        if weights.spaces != self.spaces {
            return Err(Rejection::Shapes {
                version,
                found: weights.spaces,
                expected: self.spaces,
            });
        }
        let policy = Policy::from_safetensors(weights.safetensors)
            .map_err(|source| Rejection::Policy { version, source })?;
        if !policy.same_architecture(&self.reference) {
            return Err(Rejection::Architecture { version });
        }
        self.current = version;
        Ok((version, policy))
    }
}

/// The checking thread's end of a [`swap_channel`].
#[derive(Debug)]
pub struct Swapper {
    offers: SyncSender<(u64, Box<Policy>)>,
    retired: Receiver<Box<Policy>>,
    pending: Option<(u64, Box<Policy>)>,
    freed: u64,
}

/// The control thread's end of a [`swap_channel`]: the running policy.
#[derive(Debug)]
pub struct ActivePolicy {
    policy: Box<Policy>,
    version: u64,
    offers: Receiver<(u64, Box<Policy>)>,
    retired: SyncSender<Box<Policy>>,
}

/// The two ends of a hot-swap, starting with `policy` at `version`.
pub fn swap_channel(policy: Policy, version: u64) -> (Swapper, ActivePolicy) {
    // One offer in flight, and room for the policies it retires: the checking side frees the
    // retired ones before each offer, so at most two wait at any time.
    let (offers_tx, offers_rx) = mpsc::sync_channel(1);
    let (retired_tx, retired_rx) = mpsc::sync_channel(2);
    (
        Swapper {
            offers: offers_tx,
            retired: retired_rx,
            pending: None,
            freed: 0,
        },
        ActivePolicy {
            policy: Box::new(policy),
            version,
            offers: offers_rx,
            retired: retired_tx,
        },
    )
}

impl Swapper {
    /// Offers `policy` at `version` to the control thread. If an earlier offer has not been
    /// taken yet, this one replaces it (the newest wins) and goes out at the next
    /// [`offer`](Self::offer) or [`flush`](Self::flush). Frees the policies the control thread
    /// retired.
    pub fn offer(&mut self, version: u64, policy: Policy) {
        self.pending = Some((version, Box::new(policy)));
        self.flush();
    }

    /// Frees retired policies and sends a pending offer if the control thread has taken the
    /// last one; whether nothing is left pending.
    pub fn flush(&mut self) -> bool {
        while let Ok(old) = self.retired.try_recv() {
            drop(old);
            self.freed += 1;
        }
        if let Some(offer) = self.pending.take() {
            match self.offers.try_send(offer) {
                Ok(()) => {}
                Err(TrySendError::Full(offer)) => self.pending = Some(offer),
                // The control side is gone: nothing will ever take it.
                Err(TrySendError::Disconnected(_)) => {}
            }
        }
        self.pending.is_none()
    }

    /// Policies retired by the control thread and freed here so far.
    pub fn freed(&self) -> u64 {
        self.freed
    }
}

impl ActivePolicy {
    /// Swaps in the offered policy, if there is one: a non-blocking receive and a pointer swap,
    /// no lock and no allocation. Call it between two control cycles. Returns the new version.
    pub fn swap_if_offered(&mut self) -> Option<u64> {
        match self.offers.try_recv() {
            Ok((version, policy)) => {
                let old = std::mem::replace(&mut self.policy, policy);
                self.version = version;
                // The checking side frees it. Only if that side is gone (the bridge shutting
                // down) is it freed here.
                if let Err(TrySendError::Full(old) | TrySendError::Disconnected(old)) =
                    self.retired.try_send(old)
                {
                    drop(old);
                }
                Some(version)
            }
            Err(TryRecvError::Empty | TryRecvError::Disconnected) => None,
        }
    }

    /// The running policy.
    pub fn policy(&mut self) -> &mut Policy {
        &mut self.policy
    }

    /// Its version.
    pub fn version(&self) -> u64 {
        self.version
    }
}
