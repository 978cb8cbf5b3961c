//! The learner's errors: bad numbers stop training with the step and the tensor that went wrong.

use std::path::PathBuf;

/// Why an update or a setup failed.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// A loss came out NaN or infinite; the step that would have used it was not applied.
    #[error("update {update}: the {loss} loss is {value}; the step was not applied")]
    NonFiniteLoss {
        /// `critic`, `actor` or `alpha`.
        loss: &'static str,
        /// The value.
        value: f64,
        /// Updates completed before this one.
        update: u64,
    },
    /// A gradient held NaN or infinity; the step was not applied.
    #[error(
        "update {update}: the gradient of `{parameter}` is not finite; the step was not applied"
    )]
    NonFiniteGradient {
        /// The first parameter whose gradient is not finite.
        parameter: String,
        /// Updates completed before this one.
        update: u64,
    },
    /// A weight became NaN or infinite after a step.
    #[error("update {update}: weight `{parameter}` is not finite")]
    NonFiniteWeight {
        /// The first parameter holding a non-finite value.
        parameter: String,
        /// Updates completed before this one.
        update: u64,
    },
    /// A hyperparameter is out of range.
    #[error("learner parameter `{key}`: {reason}")]
    InvalidParams {
        /// The parameter's name.
        key: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// An input has the wrong length.
    #[error("{what}: expected {expected} values, got {found}")]
    Shape {
        /// Which input.
        what: &'static str,
        /// The length expected.
        expected: usize,
        /// The length given.
        found: usize,
    },
}

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    #[error("checkpoint {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a valid safetensors file.
    #[error("checkpoint {}: {source}", path.display())]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// What the safetensors reader said.
        #[source]
        source: safetensors::SafeTensorError,
    },
    /// A tensor or a metadata entry is missing or malformed.
    #[error("checkpoint {}: {reason}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is missing or wrong.
        reason: String,
    },
    /// The checkpoint was written for different networks or shapes than asked for.
    #[error("checkpoint {}: `{key}` is {found} in the file but {expected} here", path.display())]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// The metadata key that differs.
        key: String,
        /// The value in the file.
        found: String,
        /// The value asked for.
        expected: String,
    },
    /// Refused to write weights holding NaN or infinity over a good checkpoint.
    #[error("not saving checkpoint {}: `{parameter}` is not finite", path.display())]
    NonFinite {
        /// The file that was kept.
        path: PathBuf,
        /// The first parameter holding a non-finite value.
        parameter: String,
    },
}
