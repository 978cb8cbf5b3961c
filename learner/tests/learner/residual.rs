//! The residual start and the critic's burn-in: a residual actor starts near the zero action
//! with the configured spread, and burn-in updates train the critics and nothing else.

use learner::bench::random_replay;
use learner::{Algorithm, Batch, Learner, LearnerParams, Policy, Rng};

use crate::common::{SPACES, small_params};

#[test]
fn a_residual_actor_starts_at_zero_with_the_configured_spread() {
    let params = LearnerParams {
        residual_init: Some(-1.6),
        actor_hidden: vec![64, 64],
        ..small_params()
    };
    let learner = Learner::new(&params, SPACES, 4).unwrap();
    let mut policy = Policy::from_learner(&learner);
    let mut default = Policy::from_learner(&Learner::new(&small_params(), SPACES, 4).unwrap());
    let mut rng = Rng::seed_from(2);
    let mut obs_rng = Rng::seed_from(3);
    let (mut a, mut b) = (vec![0.0; SPACES.action_dim], vec![0.0; SPACES.action_dim]);
    let (mut largest_mean, mut largest_default, mut sq, mut n) = (0.0f64, 0.0f64, 0.0, 0);
    for _ in 0..200 {
        let motion: Vec<f64> = (0..SPACES.motion_dim)
            .map(|_| 2.0 * obs_rng.normal())
            .collect();
        let forces: Vec<f64> = (0..SPACES.force_steps * SPACES.force_channels)
            .map(|_| 2.0 * obs_rng.normal())
            .collect();
        policy.act(&motion, &forces, &mut a).unwrap();
        default.act(&motion, &forces, &mut b).unwrap();
        largest_mean = a.iter().fold(largest_mean, |m, v| m.max(v.abs()));
        largest_default = b.iter().fold(largest_default, |m, v| m.max(v.abs()));
        policy.explore(&motion, &forces, &mut rng, &mut b).unwrap();
        for (x, m) in b.iter().zip(&a) {
            sq += (x - m).powi(2);
            n += 1;
        }
    }
    let spread = (sq / f64::from(n)).sqrt();
    println!(
        "residual: |mean| ≤ {largest_mean:.4} (default {largest_default:.3}), spread {spread:.3}"
    );
    assert!(
        largest_mean < 0.05,
        "the mean action starts at {largest_mean}"
    );
    assert!(
        largest_default > 0.1,
        "the default start is not near zero: {largest_default}"
    );
    // σ = e^-1.6 ≈ 0.20 before the squash, slightly less after it.
    assert!(
        (0.17..0.21).contains(&spread),
        "exploration spread {spread}"
    );
}

#[test]
fn burn_in_updates_train_the_critics_only() {
    for algorithm in [Algorithm::Sac, Algorithm::Td3] {
        let params = LearnerParams {
            algorithm,
            critic_burn_in: 3,
            ..small_params()
        };
        let mut learner = Learner::new(&params, SPACES, 5).unwrap();
        let replay = random_replay(SPACES, 64, 1);
        let mut batch = Batch::zeros(params.batch_size, &SPACES);
        let (actor0, critic0, alpha0) = (
            learner.actor_params().clone(),
            learner.critic_params().clone(),
            learner.alpha(),
        );
        for _ in 0..3 {
            replay.sample(learner.rng_mut(), &mut batch);
            let report = learner.update(&batch).unwrap();
            assert_eq!(report.actor_loss, None);
        }
        assert_eq!(learner.updates(), 3);
        assert_eq!(
            learner.actor_params(),
            &actor0,
            "{algorithm:?}: the actor moved"
        );
        assert_eq!(learner.alpha(), alpha0);
        assert_ne!(
            learner.critic_params(),
            &critic0,
            "{algorithm:?}: the critics did not learn"
        );
        // The critics' targets follow during burn-in.
        assert_ne!(
            learner.critic_target_params().data(),
            critic0.data(),
            "{algorithm:?}: targets stayed"
        );
        // Then the actor learns (TD3: on its policy_delay-th update).
        for _ in 0..params.td3.policy_delay {
            replay.sample(learner.rng_mut(), &mut batch);
            learner.update(&batch).unwrap();
        }
        assert_ne!(
            learner.actor_params(),
            &actor0,
            "{algorithm:?}: the actor never started"
        );
    }
}
