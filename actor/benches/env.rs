//! Criterion bench of one high-level environment step (25 low-level steps of the double loop
//! and the physics) under the scripted policy, episodes restarting when they end.

use actor::env::{EnvParams, PegInHoleEnv, Scenario};
use actor::scripted::ScriptedPolicy;
use controller::task::Env;
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml");
    let cfg = lac_wire::config::load(path.as_ref()).expect("config loads");
    let mut env = PegInHoleEnv::new(EnvParams::from_config(&cfg, Scenario::NOMINAL));
    let policy = ScriptedPolicy::from_config(&cfg);
    let mut seed = 0;
    let mut obs = env.reset(seed).expect("reset");
    c.bench_function("env_step/scripted", |b| {
        b.iter(|| {
            let (next, info) = env.step(policy.act(&obs)).expect("step");
            obs = if info.terminated || info.truncated {
                seed += 1;
                env.reset(seed).expect("reset")
            } else {
                next
            };
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
