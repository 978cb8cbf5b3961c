//! Criterion bench of one full double-loop step for both arms (closed-form IK included), beside
//! the kinematics it is built from.

use controller::action::{ActionMap, Bounds, ImpedanceScale, OuterImpedance, ResidualAxes};
use controller::double_loop::{DoubleLoop, DoubleLoopParams, Measured};
use controller::grasp::ObjectModel;
use controller::impedance::ImpedanceParams;
use controller::layout::DualArmLayout;
use controller::planner::PlannerParams;
use controller::se3::Wrench;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Vector3, Vector6};
use std::hint::black_box;

fn params() -> DoubleLoopParams {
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
            outer: OuterImpedance::Variable,
        },
        planner: PlannerParams {
            kp: 0.3,
            kd: 0.05,
            max_step: 0.005,
        },
    }
}

fn bench(c: &mut Criterion) {
    let layout = DualArmLayout::default();
    let object = Isometry3::translation(0.0, 0.0, 0.35);
    let q = layout.joints_for(&object).expect("layout reachable");
    let mut dl = DoubleLoop::new(layout.chain(), params(), &object);
    let target = Isometry3::translation(0.02, 0.01, 0.30);
    dl.set_action(
        &target,
        &object,
        &[0.1, -0.2, 0.3, 0.0, 0.5, -0.5, 0.2, 0.2, 0.2],
        ResidualAxes::Full,
    )
    .expect("valid action");
    let m = Measured {
        q,
        wrist: [
            Wrench::new(Vector3::new(0.5, 0.0, 4.9), Vector3::new(0.0, 0.1, 0.0)),
            Wrench::new(Vector3::new(-0.5, 0.0, 4.9), Vector3::new(0.0, -0.1, 0.0)),
        ],
        env: Wrench::new(Vector3::new(0.0, 1.0, 2.0), Vector3::zeros()),
    };
    let arm = layout.chain().arms[0];
    c.bench_function("double_loop_step_both_arms", |b| {
        b.iter(|| {
            let mut d = dl;
            black_box(d.step(black_box(&m)).expect("step"))
        })
    });
    c.bench_function("ur5e_forward", |b| {
        b.iter(|| black_box(arm.forward(black_box(&q[0]))))
    });
    let pose = arm.forward(&q[0]);
    c.bench_function("ur5e_inverse_nearest", |b| {
        b.iter(|| black_box(arm.inverse_nearest(black_box(&pose), &q[0]).expect("ik")))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
