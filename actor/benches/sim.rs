//! Criterion benches of one physics step of the full scene (both arms, peg, hole), with the peg
//! held in the air and with it pressed against the bore's wall (contacts active).

use actor::params::SceneParams;
use actor::sim::Scene;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Vector3};

fn params() -> SceneParams {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml");
    SceneParams::from_config(&lac_wire::config::load(path.as_ref()).expect("config loads"))
}

/// Joint targets holding the peg at `object`, then one physics step.
fn follow(scene: &mut Scene, object: &Isometry3<f64>) {
    let chain = *scene.chain();
    let q = chain
        .joint_targets(&chain.ee_poses(object), &scene.joint_targets())
        .expect("reachable");
    scene.set_joint_targets(&q).expect("finite");
    scene.step().expect("stable");
}

/// A scene with the peg 20 mm into the hole, pressed 2 mm sideways against the wall.
fn pressed(params: &SceneParams) -> Scene {
    let mut object = Isometry3::translation(0.0, 0.0, 0.45);
    let mut scene = Scene::new(params, &object, &Isometry3::translation(0.0, 0.0, 0.25), 0)
        .expect("scene builds");
    let down = Vector3::new(0.0, 0.0, -0.07 / 1500.0);
    for _ in 0..1500 {
        object.translation.vector += down;
        follow(&mut scene, &object);
    }
    let side = Vector3::new(0.0, 0.002 / 200.0, 0.0);
    for _ in 0..200 {
        object.translation.vector += side;
        follow(&mut scene, &object);
    }
    scene
}

fn bench(c: &mut Criterion) {
    let params = params();
    let mut free = Scene::new(
        &params,
        &Isometry3::translation(0.0, 0.0, 0.45),
        &Isometry3::translation(0.0, 0.0, 0.25),
        0,
    )
    .expect("scene builds");
    c.bench_function("scene_step/free", |b| {
        b.iter(|| free.step().expect("stable"))
    });
    let mut contact = pressed(&params);
    assert!(
        contact.env_wrench().force.norm() > 1.0,
        "the peg touches the wall"
    );
    c.bench_function("scene_step/contact", |b| {
        b.iter(|| contact.step().expect("stable"))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
