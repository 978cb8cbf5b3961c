//! The scripted policy: the PD planner alone, with the outer impedance held at fixed values and
//! no learned position change. It speaks the learned policy's action language, so it runs on
//! any of the outer loop's variants.

use controller::action::{ActionMap, OuterImpedance};
use controller::task::Observation;
use nalgebra::Vector3;

/// A policy that always gives the same raw action: zero position change, fixed impedance.
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptedPolicy {
    action: Vec<f64>,
}

impl ScriptedPolicy {
    /// For actions mapped by `map`, holding the outer damping at `b` and stiffness at `k` when
    /// the policy sets them ([`OuterImpedance::Variable`]); with a fixed or no outer impedance
    /// the action is all zeros.
    pub fn new(map: &ActionMap, b: &Vector3<f64>, k: &Vector3<f64>) -> Self {
        let action = match map.outer {
            OuterImpedance::Variable => map.unmap(&Vector3::zeros(), b, k).to_vec(),
            OuterImpedance::Fixed { .. } | OuterImpedance::Off => vec![0.0; map.dim()],
        };
        Self { action }
    }

    /// The baseline's impedance from the config (`controller.fixed_damping`,
    /// `controller.fixed_stiffness`).
    pub fn from_config(cfg: &lac_wire::config::Config) -> Self {
        let c = &cfg.controller;
        Self::new(
            &lac_wire::setup::action_map(cfg),
            &Vector3::from(c.fixed_damping),
            &Vector3::from(c.fixed_stiffness),
        )
    }

    /// The action for `observation` (always the same).
    pub fn act(&self, _observation: &Observation) -> &[f64] {
        &self.action
    }
}
