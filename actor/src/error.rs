//! The actor's structured errors.

use controller::ControlError;
use controller::error::IkError;
use thiserror::Error;

/// Why the simulation could not be built or stepped.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// No joint angles hold the object at its start pose.
    #[error("arm {arm} cannot reach the object's start pose: {source}")]
    Unreachable {
        /// Arm index, 0 or 1.
        arm: usize,
        /// Why inverse kinematics failed.
        source: IkError,
    },
    /// A joint target held a NaN or an infinity; nothing was sent to the motors.
    #[error("joint target {joint} of arm {arm} is not finite")]
    NonFiniteTarget {
        /// Arm index, 0 or 1.
        arm: usize,
        /// Joint index, 0 to 5.
        joint: usize,
    },
    /// The physics produced a NaN or an infinity (rapier quarantined a body).
    #[error("the physics diverged: {what} is not finite")]
    Diverged {
        /// What went non-finite.
        what: &'static str,
    },
}

/// Why an environment reset or step failed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EnvError {
    /// The simulation failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The controller rejected an input (a non-finite action, a wrong action length) or could
    /// not solve a step (an unreachable pose). Nothing reached a motor.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// `step` was called before `reset`, or after the episode ended.
    #[error("no episode is running: call reset first")]
    NotRunning,
}
