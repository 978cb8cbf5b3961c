//! Learning in CI: SAC with the LSTM encoder learns the point-mass task, whose goal is visible
//! only through the force history, within 60 s on one core.

use std::time::Instant;

use learner::{EncoderKind, LearnerParams, PointMass, PointMassParams, Policy, Trainer, evaluate};

#[test]
fn sac_with_the_lstm_encoder_learns_the_point_mass_within_a_minute() {
    let start = Instant::now();
    let params = LearnerParams {
        encoder: EncoderKind::Lstm,
        lstm_hidden: 16,
        force_features: 3,
        actor_hidden: vec![64, 64],
        critic_hidden: vec![64, 64],
        actor_lr: 1e-3,
        critic_lr: 1e-3,
        alpha_lr: 1e-3,
        gamma: 0.95,
        polyak: 0.995,
        batch_size: 64,
        replay_capacity: 20_000,
        warmup_steps: 1000,
        ..LearnerParams::paper()
    };
    let task = PointMassParams::default();
    let mut untrained = Policy::from_learner(
        &Trainer::new(PointMass::new(task), &params, 1)
            .unwrap()
            .learner()
            .clone(),
    );
    let before = evaluate(&mut PointMass::new(task), &mut untrained, 50, 99).unwrap();

    let mut trainer = Trainer::new(PointMass::new(task), &params, 1).unwrap();
    trainer.run(Some(8000), None).unwrap();
    let mut policy = Policy::from_learner(trainer.learner());
    let after = evaluate(&mut PointMass::new(task), &mut policy, 50, 99).unwrap();
    let elapsed = start.elapsed().as_secs_f64();
    eprintln!(
        "point mass: success {:.2} -> {:.2}, reward {:.1} -> {:.1}, {elapsed:.1} s",
        before.success_rate, after.success_rate, before.mean_reward, after.mean_reward
    );
    assert!(
        before.success_rate < 0.3,
        "the untrained policy already succeeds: {before:?}"
    );
    assert!(after.success_rate >= 0.9, "not learned: {after:?}");
    assert!(elapsed < 60.0, "took {elapsed:.1} s");
}
