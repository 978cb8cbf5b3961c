//! Shared fixtures: the bench's parameters and proptest strategies.

use controller::action::{ActionMap, Bounds, ImpedanceScale, OuterImpedance};
use controller::double_loop::DoubleLoopParams;
use controller::grasp::ObjectModel;
use controller::impedance::ImpedanceParams;
use controller::planner::PlannerParams;
use controller::ur::Joints;
use nalgebra::{Isometry3, Vector3, Vector6};
use proptest::prelude::*;

/// Double-loop parameters matching `configs/lac.toml`'s defaults.
pub fn params(outer: OuterImpedance) -> DoubleLoopParams {
    DoubleLoopParams {
        dt: 0.002,
        substeps: 25,
        object: ObjectModel::cylinder(1.0, 0.02, 0.3, Vector3::new(0.0, 0.0, -9.81)),
        env_point: Vector3::new(0.0, 0.0, -0.15),
        outer_mass: Vector3::repeat(1.0),
        inner: ImpedanceParams {
            m: Vector6::new(2.0, 2.0, 2.0, 0.2, 0.2, 0.2),
            b: Vector6::new(800.0, 800.0, 800.0, 40.0, 40.0, 40.0),
            k: Vector6::new(4000.0, 4000.0, 4000.0, 200.0, 200.0, 200.0),
        },
        actions: ActionMap {
            max_step: 0.004,
            damping: Bounds {
                min: 50.0,
                max: 2000.0,
            },
            stiffness: Bounds {
                min: 50.0,
                max: 5000.0,
            },
            scale: ImpedanceScale::Log,
            outer,
        },
        planner: PlannerParams {
            kp: 0.3,
            kd: 0.05,
            max_step: 0.005,
        },
    }
}

/// Joint vectors away from the wrist singularity (|sin q5| > 0.05) and a straight elbow.
pub fn joints() -> impl Strategy<Value = Joints> {
    (
        -3.1f64..3.1,
        -3.1f64..3.1,
        prop_oneof![-3.0f64..-0.1, 0.1f64..3.0],
        -3.1f64..3.1,
        prop_oneof![-3.09f64..-0.05, 0.05f64..3.09],
        -3.1f64..3.1,
    )
        .prop_map(|(a, b, c, d, e, f)| Joints::new(a, b, c, d, e, f))
}

/// An arbitrary rigid transform within a metre of the origin.
pub fn isometry() -> impl Strategy<Value = Isometry3<f64>> {
    (
        prop::array::uniform3(-1.0f64..1.0),
        prop::array::uniform3(-3.0f64..3.0),
    )
        .prop_map(|(t, r)| Isometry3::new(Vector3::from(t), Vector3::from(r)))
}
