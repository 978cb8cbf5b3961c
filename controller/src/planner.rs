//! The PD position-error planner of the paper's hybrid policy: `X_d^o = X_g + a_x`, where `X_g`
//! moves the object toward its target at the high-level rate.

use nalgebra::Vector3;

/// Gains and limits of the PD planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerParams {
    /// Proportional gain, fraction of the error covered per high-level step.
    pub kp: f64,
    /// Derivative gain on the change of the error between high-level steps.
    pub kd: f64,
    /// Largest sub-goal displacement per high-level step, m.
    pub max_step: f64,
}

/// The PD planner's state: the previous error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdPlanner {
    /// Gains and limits.
    pub params: PlannerParams,
    prev_error: Option<Vector3<f64>>,
}

impl PdPlanner {
    /// A planner with no history.
    pub fn new(params: PlannerParams) -> Self {
        Self {
            params,
            prev_error: None,
        }
    }

    /// Forgets the error history (a new episode).
    pub fn reset(&mut self) {
        self.prev_error = None;
    }

    /// The next sub-goal `X_g` from the object's measured position toward `target`:
    /// `X_g = x + clamp(kp e + kd (e - e_prev))`, the step's length clamped to `max_step`.
    pub fn step(&mut self, position: &Vector3<f64>, target: &Vector3<f64>) -> Vector3<f64> {
        let e = target - position;
        let de = self.prev_error.map_or(Vector3::zeros(), |p| e - p);
        self.prev_error = Some(e);
        let mut u = e * self.params.kp + de * self.params.kd;
        let n = u.norm();
        if n > self.params.max_step {
            u *= self.params.max_step / n;
        }
        position + u
    }
}
