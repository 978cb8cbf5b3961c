//! The peg-in-hole task as a reinforcement-learning environment, independent of what runs it:
//! the environment trait (in the spirit of Gymnasium), the observation layout and the reward of
//! paper Eq. 12. The rapier simulation implements [`Env`]; the robot bridge produces the same
//! observation shapes on hardware.

/// Sizes of an environment's observation and action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Spaces {
    /// Entries of the motion state `m_t` (everything but the force history).
    pub motion_dim: usize,
    /// Low-level samples in the force history `f_t`.
    pub force_steps: usize,
    /// Channels per force sample.
    pub force_channels: usize,
    /// Entries of the action, each in [-1, 1].
    pub action_dim: usize,
}

/// One observation: the motion state and the force history of the last high-level step.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Motion state `m_t`, length [`Spaces::motion_dim`].
    pub motion: Vec<f64>,
    /// Force history `f_t`, `force_steps × force_channels`, oldest sample first, row-major.
    pub forces: Vec<f64>,
}

/// Why an episode ended, if it did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Still running.
    Running,
    /// The peg reached the target depth.
    Success,
    /// The contact force exceeded `F_max`.
    ForceLimit,
    /// The closed chain broke: pose residual or internal wrench beyond its threshold.
    ChainViolated,
    /// The step budget ran out.
    TimeLimit,
    /// The controller could not command the arms: the demanded pose is out of reach, at a
    /// singularity or beyond the joint limits. A safety stop: nothing was sent to the arms.
    Unreachable,
}

impl Outcome {
    /// True for the terminal outcomes that end an episode as a failure of safety.
    pub fn is_unsafe(self) -> bool {
        matches!(
            self,
            Outcome::ForceLimit | Outcome::ChainViolated | Outcome::Unreachable
        )
    }
}

/// What one high-level step returned, besides the observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfo {
    /// The reward.
    pub reward: f64,
    /// The episode ended by success or a safety stop (no bootstrapping past it).
    pub terminated: bool,
    /// The episode ended by the time limit (bootstrapping continues).
    pub truncated: bool,
    /// Why, if it ended.
    pub outcome: Outcome,
    /// Largest |F_env| seen during this step, N.
    pub max_force: f64,
    /// Insertion depth at the end of the step, m.
    pub depth: f64,
    /// Raw action entries clipped into [-1, 1] this step.
    pub clipped: usize,
}

/// An episodic environment with a fixed observation and action layout.
pub trait Env {
    /// The error a step or reset can fail with.
    type Error: std::error::Error + Send + Sync + 'static;

    /// Observation and action sizes.
    fn spaces(&self) -> Spaces;

    /// Starts an episode from `seed`: the same seed gives the same episode.
    fn reset(&mut self, seed: u64) -> Result<Observation, Self::Error>;

    /// Applies `action` (length [`Spaces::action_dim`]) for one high-level step.
    fn step(&mut self, action: &[f64]) -> Result<(Observation, StepInfo), Self::Error>;
}

/// The form of the reward's dense term, paid on every step that does not end the episode by
/// success or a safety stop.
///
/// Eq. 12's literal dense term, `1.05 − tanh(d) − 0.05·tanh(F)`, is positive wherever the peg
/// is: about +1 per step near the hole. A step that truncates at the time limit bootstraps, so
/// the critic values "keep going without finishing" at about `1/(1 − γ)` = 200 steps of it,
/// the same as the success bonus plus the time bonus (at most 200). Measured here: SAC under
/// that reward learns to stop short of the success depth (it jams the peg sideways in the
/// bore), and evaluation success falls from the planner's 65-80 % to 0-20 %. The progress form
/// pays for getting closer instead of for being close, so waiting earns nothing and success is
/// worth its whole bonus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DenseReward {
    /// Paper Eq. 12: `1.05 − tanh(d/s_d) − w·tanh(|F|/s_F)`.
    Eq12,
    /// `k·(tanh(d_prev/s_d) − tanh(d/s_d)) − w·tanh(|F|/s_F)`: the distance term telescopes
    /// over an episode (at most `k` in all), so only getting closer pays.
    Progress {
        /// The weight `k`.
        weight: f64,
    },
}

/// The reward's constants (paper Eq. 12).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardParams {
    /// The form of the dense term.
    pub dense: DenseReward,
    /// Weight of the contact-force term (0.05 in the paper).
    pub contact_weight: f64,
    /// Length that divides the distance inside tanh, m (the paper's literal form is 1 m).
    pub distance_scale: f64,
    /// Force that divides |F_env| inside tanh, N (the paper's literal form is 1 N).
    pub force_scale: f64,
    /// Bonus on success (100).
    pub success_bonus: f64,
    /// Extra bonus scaled by the time left, `(1 - t/T)` (100).
    pub time_bonus: f64,
    /// Reward of a safety stop (-10).
    pub unsafe_penalty: f64,
    /// Weight of the cost `‖a_x‖²` of the policy's position action on every step that does not
    /// end the episode (not in the paper; 0 turns it off).
    pub action_cost: f64,
}

/// The distances and force a step's reward is computed from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardInput {
    /// Distance from the peg to its fully inserted goal before the step, m.
    pub prev_distance: f64,
    /// That distance after the step, m.
    pub distance: f64,
    /// `|F_env|` after the step, N.
    pub force: f64,
    /// `‖a_x‖²` of the step's position action in the policy's units (each entry in [-1, 1]).
    pub residual_sq: f64,
}

/// The reward of paper Eq. 12 (with the dense term `p.dense`) for a step ending in `outcome` at
/// high-level step `t` of `t_max`.
///
/// Eq. 12 writes `d` for two things. This crate reads the dense term's `d` as the distance from
/// the peg to its fully inserted goal (so the term keeps improving during insertion) and the
/// success condition's `d` as the insertion depth, `d ≥ d_s`.
pub fn reward(
    p: &RewardParams,
    outcome: Outcome,
    input: RewardInput,
    t: usize,
    t_max: usize,
) -> f64 {
    let closeness = |d: f64| (d / p.distance_scale).tanh();
    match outcome {
        Outcome::Success => p.success_bonus + (1.0 - t as f64 / t_max as f64) * p.time_bonus,
        Outcome::ForceLimit | Outcome::ChainViolated | Outcome::Unreachable => p.unsafe_penalty,
        Outcome::Running | Outcome::TimeLimit => {
            let contact = p.contact_weight * (input.force / p.force_scale).tanh()
                + p.action_cost * input.residual_sq;
            match p.dense {
                DenseReward::Eq12 => 1.05 - closeness(input.distance) - contact,
                DenseReward::Progress { weight } => {
                    weight * (closeness(input.prev_distance) - closeness(input.distance)) - contact
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: RewardParams = RewardParams {
        dense: DenseReward::Eq12,
        contact_weight: 0.05,
        distance_scale: 1.0,
        force_scale: 1.0,
        success_bonus: 100.0,
        time_bonus: 100.0,
        unsafe_penalty: -10.0,
        action_cost: 0.0,
    };

    fn at(prev_distance: f64, distance: f64, force: f64) -> RewardInput {
        RewardInput {
            prev_distance,
            distance,
            force,
            residual_sq: 0.0,
        }
    }

    #[test]
    fn eq12_dense_term() {
        let r = reward(&P, Outcome::Running, at(0.5, 0.1, 2.0), 10, 200);
        assert!((r - (1.05 - 0.1f64.tanh() - 0.05 * 2.0f64.tanh())).abs() < 1e-15);
    }

    #[test]
    fn eq12_success_grows_as_time_shortens() {
        let early = reward(&P, Outcome::Success, at(0.0, 0.0, 0.0), 50, 200);
        let late = reward(&P, Outcome::Success, at(0.0, 0.0, 0.0), 150, 200);
        assert_eq!(early, 175.0);
        assert_eq!(late, 125.0);
    }

    #[test]
    fn eq12_unsafe_is_the_penalty() {
        assert_eq!(
            reward(&P, Outcome::ForceLimit, at(0.0, 0.0, 99.0), 3, 200),
            -10.0
        );
        assert_eq!(
            reward(&P, Outcome::ChainViolated, at(0.0, 0.0, 0.0), 3, 200),
            -10.0
        );
        assert!(Outcome::ForceLimit.is_unsafe() && !Outcome::Success.is_unsafe());
    }

    #[test]
    fn progress_pays_for_getting_closer_not_for_waiting() {
        let p = RewardParams {
            dense: DenseReward::Progress { weight: 10.0 },
            distance_scale: 0.05,
            force_scale: 10.0,
            ..P
        };
        let waiting = reward(&p, Outcome::Running, at(0.01, 0.01, 0.0), 10, 200);
        assert_eq!(waiting, 0.0);
        let closer = reward(&p, Outcome::Running, at(0.02, 0.01, 0.0), 10, 200);
        let back = reward(&p, Outcome::Running, at(0.01, 0.02, 0.0), 11, 200);
        assert!(closer > 0.0);
        assert!((closer + back).abs() < 1e-15, "a round trip earns nothing");
        let pushing = reward(&p, Outcome::Running, at(0.01, 0.01, 10.0), 10, 200);
        assert!((pushing + 0.05 * 1.0f64.tanh()).abs() < 1e-15);
        // The residual's cost: w·‖a_x‖², on running steps only.
        let costly = RewardParams {
            action_cost: 0.5,
            ..p
        };
        let moving = RewardInput {
            residual_sq: 0.25,
            ..at(0.01, 0.01, 0.0)
        };
        assert_eq!(reward(&costly, Outcome::Running, moving, 10, 200), -0.125);
        assert_eq!(reward(&costly, Outcome::Success, moving, 50, 200), 175.0);
        // Success and safety stops do not depend on the dense form.
        assert_eq!(
            reward(&p, Outcome::Success, at(0.1, 0.0, 0.0), 50, 200),
            175.0
        );
        assert_eq!(
            reward(&p, Outcome::ForceLimit, at(0.0, 0.0, 99.0), 3, 200),
            -10.0
        );
    }
}
