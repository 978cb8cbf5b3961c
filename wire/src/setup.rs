//! From the validated config to the controller's own parameter types, converted by hand here so
//! the controller stays free of serde and of this crate.

use crate::config::{
    Config, DenseRewardForm, ImpedanceScale, OuterImpedanceMode, PlannerSearch, SearchResidualMode,
};
use controller::action::{self, ActionMap, Bounds, OuterImpedance, ResidualAxes};
use controller::double_loop::DoubleLoopParams;
use controller::grasp::ObjectModel;
use controller::impedance::ImpedanceParams;
use controller::insertion::SearchParams;
use controller::layout::DualArmLayout;
use controller::planner::PlannerParams;
use controller::task::{DenseReward, RewardParams};
use nalgebra::{Vector3, Vector6};

/// The arms' layout: `[layout]`, with the grasp radius the peg's radius.
pub fn layout(cfg: &Config) -> DualArmLayout {
    DualArmLayout {
        base_separation: cfg.layout.base_separation,
        tool_length: cfg.layout.tool_length,
        grasp_radius: cfg.sim.peg_radius,
        grasp_height: cfg.layout.grasp_height,
    }
}

/// The held peg's mass properties under the configured gravity.
pub fn object_model(cfg: &Config) -> ObjectModel {
    ObjectModel::cylinder(
        cfg.sim.peg_mass,
        cfg.sim.peg_radius,
        cfg.sim.peg_length,
        Vector3::new(0.0, 0.0, cfg.sim.gravity),
    )
}

/// The policy's action mapping, with the outer loop's variant from `controller.outer_impedance`.
pub fn action_map(cfg: &Config) -> ActionMap {
    let c = &cfg.controller;
    ActionMap {
        max_step: c.max_step,
        damping: Bounds {
            min: c.outer_damping_range[0],
            max: c.outer_damping_range[1],
        },
        stiffness: Bounds {
            min: c.outer_stiffness_range[0],
            max: c.outer_stiffness_range[1],
        },
        scale: match c.impedance_scale {
            ImpedanceScale::Log => action::ImpedanceScale::Log,
            ImpedanceScale::Linear => action::ImpedanceScale::Linear,
        },
        outer: match c.outer_impedance {
            OuterImpedanceMode::Variable => OuterImpedance::Variable,
            OuterImpedanceMode::Fixed => OuterImpedance::Fixed {
                b: Vector3::from(c.fixed_damping),
                k: Vector3::from(c.fixed_stiffness),
            },
            OuterImpedanceMode::Off => OuterImpedance::Off,
        },
    }
}

/// Everything fixed about the double loop: rates, object, impedances, actions and planner.
pub fn double_loop_params(cfg: &Config) -> DoubleLoopParams {
    let c = &cfg.controller;
    let high = f64::from(cfg.task.high_level_hz);
    DoubleLoopParams {
        dt: cfg.sim.dt,
        substeps: (cfg.task.low_level_hz / cfg.task.high_level_hz) as usize,
        object: object_model(cfg),
        env_point: Vector3::new(0.0, 0.0, -0.5 * cfg.sim.peg_length),
        outer_mass: Vector3::from(c.outer_mass),
        inner: ImpedanceParams {
            m: Vector6::from(c.inner_mass),
            b: Vector6::from(c.inner_damping),
            k: Vector6::from(c.inner_stiffness),
        },
        actions: action_map(cfg),
        planner: PlannerParams {
            kp: c.planner_kp,
            kd: c.planner_kd,
            max_step: c.planner_max_speed / high,
        },
    }
}

/// The planner's search for a hole off its nominal place, or `None` with it off.
pub fn search_params(cfg: &Config) -> Option<SearchParams> {
    let c = &cfg.controller;
    let high = f64::from(cfg.task.high_level_hz);
    match c.planner_search {
        PlannerSearch::Off => None,
        PlannerSearch::Spiral => Some(SearchParams {
            approach_lead: c.search_approach_speed / high / c.planner_kp,
            pitch: c.search_pitch,
            step: c.search_speed / high,
            press: c.search_press,
            radius: c.search_radius,
            stall_steps: ((c.search_stall_time * high).round() as usize).max(1),
            residual: match c.search_residual {
                SearchResidualMode::Full => ResidualAxes::Full,
                SearchResidualMode::Axial => ResidualAxes::Axial,
            },
        }),
    }
}

/// The reward's constants (paper Eq. 12).
pub fn reward_params(cfg: &Config) -> RewardParams {
    let t = &cfg.task;
    RewardParams {
        dense: match t.dense_reward {
            DenseRewardForm::Eq12 => DenseReward::Eq12,
            DenseRewardForm::Progress => DenseReward::Progress {
                weight: t.progress_weight,
            },
        },
        contact_weight: t.contact_weight,
        distance_scale: t.distance_scale,
        force_scale: t.force_scale,
        success_bonus: t.success_bonus,
        time_bonus: t.time_bonus,
        unsafe_penalty: t.unsafe_penalty,
        action_cost: t.action_cost,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> Config {
        crate::config::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml").as_ref())
            .expect("shipped config loads")
    }

    #[test]
    fn shipped_config_gives_the_paper_rates() {
        let p = double_loop_params(&shipped());
        assert_eq!(p.substeps, 25);
        assert!((p.dt - 0.002).abs() < 1e-15);
        assert_eq!(p.actions.dim(), 9);
        // The shipped layout holds the peg at the task's target centre.
        let cfg = shipped();
        let object = nalgebra::Isometry3::translation(
            cfg.task.target_center[0],
            cfg.task.target_center[1],
            cfg.task.target_center[2],
        );
        assert!(layout(&cfg).joints_for(&object).is_ok());
    }

    #[test]
    fn outer_impedance_mode_selects_the_variant() {
        let mut cfg = shipped();
        cfg.controller.outer_impedance = OuterImpedanceMode::Fixed;
        let map = action_map(&cfg);
        assert_eq!(map.dim(), 3);
        assert_eq!(
            map.outer,
            OuterImpedance::Fixed {
                b: Vector3::from(cfg.controller.fixed_damping),
                k: Vector3::from(cfg.controller.fixed_stiffness),
            }
        );
        cfg.controller.outer_impedance = OuterImpedanceMode::Off;
        assert_eq!(action_map(&cfg).outer, OuterImpedance::Off);
    }
}
