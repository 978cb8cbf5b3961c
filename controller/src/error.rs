//! The controller's structured errors.

use thiserror::Error;

/// Why inverse kinematics found no usable solution.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum IkError {
    /// The target is out of reach: `reason` names the closed-form step that has no real solution.
    #[error("pose unreachable: {reason}")]
    Unreachable {
        /// Which step failed (shoulder offset, wrist, elbow).
        reason: &'static str,
    },
    /// The wrist is singular (|sin q5| below the threshold): q6 is not determined.
    #[error("wrist singularity: |sin q5| = {sin_q5:.2e}")]
    WristSingular {
        /// The value of |sin q5| at the target.
        sin_q5: f64,
    },
    /// Every solution violates a joint limit.
    #[error("joint {joint} at {position:.4} rad is outside [{min:.4}, {max:.4}] in every solution")]
    OutOfLimit {
        /// Joint index, 0-based.
        joint: usize,
        /// The position of the nearest solution's offending joint.
        position: f64,
        /// Lower limit, rad.
        min: f64,
        /// Upper limit, rad.
        max: f64,
    },
    /// The target pose holds a NaN or an infinity.
    #[error("target pose is not finite")]
    NonFinite,
}

/// Errors of a controller step. A step that returns an error leaves its state as it was, so the
/// caller can hold the last good command.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ControlError {
    /// An input held a NaN or an infinity.
    #[error("input `{input}` is not finite")]
    NonFinite {
        /// Which input.
        input: &'static str,
    },
    /// Inverse kinematics failed for one arm.
    #[error("arm {arm}: {source}")]
    Ik {
        /// Arm index, 0 or 1.
        arm: usize,
        /// Why.
        source: IkError,
    },
    /// A parameter was outside its allowed range.
    #[error("parameter `{name}` = {value} is out of range [{min}, {max}]")]
    OutOfRange {
        /// Which parameter.
        name: &'static str,
        /// The value given.
        value: f64,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// The action vector had the wrong number of entries for the loop's variant.
    #[error("action has {got} entries, this variant takes {expected}")]
    ActionShape {
        /// Entries expected.
        expected: usize,
        /// Entries given.
        got: usize,
    },
}
