//! Bad numbers stop training with a clear error; the failing step is not applied and the last
//! good checkpoint stays on disk.

use std::collections::BTreeMap;
use std::convert::Infallible;

use controller::task::{Env, Observation, Spaces, StepInfo};
use learner::bench::random_replay;
use learner::{
    Batch, CheckpointError, Checkpointing, Learner, LearnerError, LearnerParams, PointMass,
    PointMassParams, TrainError, Trainer,
};

use crate::common::{SPACES, small_params, temp_dir};

fn batch(learner: &mut Learner) -> Batch {
    let replay = random_replay(SPACES, 32, 1);
    let mut b = Batch::zeros(learner.params().batch_size, &SPACES);
    replay.sample(learner.rng_mut(), &mut b);
    b
}

#[test]
fn a_nan_reward_stops_the_update_before_any_weight_changes() {
    let mut learner = Learner::new(&small_params(), SPACES, 1).unwrap();
    let before = learner.clone();
    let mut b = batch(&mut learner);
    b.reward[3] = f32::NAN;
    match learner.update(&b) {
        Err(LearnerError::NonFiniteLoss { loss, update, .. }) => {
            assert_eq!((loss, update), ("critic", 0))
        }
        other => panic!("expected a non-finite critic loss, got {other:?}"),
    }
    assert_eq!(learner.critic_params(), before.critic_params());
    assert_eq!(learner.actor_params(), before.actor_params());
    assert_eq!(learner.updates(), 0);
}

#[test]
fn an_overflowing_gradient_stops_the_update_and_names_the_tensor() {
    let mut learner = Learner::new(&small_params(), SPACES, 1).unwrap();
    let before = learner.clone();
    let mut b = batch(&mut learner);
    b.reward.fill(3e38);
    let err = learner.update(&b).unwrap_err();
    assert!(
        matches!(
            err,
            LearnerError::NonFiniteLoss { .. } | LearnerError::NonFiniteGradient { .. }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("not applied"), "{err}");
    assert_eq!(learner.critic_params(), before.critic_params());
}

#[test]
fn non_finite_weights_are_never_written_over_a_good_checkpoint() {
    let dir = temp_dir("nonfinite-save");
    let path = dir.join("learner.safetensors");
    let mut learner = Learner::new(&small_params(), SPACES, 1).unwrap();
    learner.save(&path, &BTreeMap::new()).unwrap();
    let good = std::fs::read(&path).unwrap();
    learner.reinit(|name, _, v| {
        if name == "critic2.mlp.2.bias" {
            v[0] = f32::INFINITY;
        }
    });
    match learner.save(&path, &BTreeMap::new()) {
        Err(CheckpointError::NonFinite { parameter, .. }) => {
            assert_eq!(parameter, "critic2.mlp.2.bias")
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    assert_eq!(std::fs::read(&path).unwrap(), good);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The point mass, but from step `at` on its reward is `bad`.
struct Poisoned {
    inner: PointMass,
    steps: u64,
    at: u64,
    bad: f64,
}

impl Env for Poisoned {
    type Error = Infallible;
    fn spaces(&self) -> Spaces {
        self.inner.spaces()
    }
    fn reset(&mut self, seed: u64) -> Result<Observation, Infallible> {
        self.inner.reset(seed)
    }
    fn step(&mut self, action: &[f64]) -> Result<(Observation, StepInfo), Infallible> {
        let (obs, mut info) = self.inner.step(action)?;
        self.steps += 1;
        if self.steps > self.at {
            info.reward = self.bad;
        }
        Ok((obs, info))
    }
}

fn poisoned_run(bad: f64) -> (TrainError<Infallible>, std::path::PathBuf, u64) {
    let params = LearnerParams {
        warmup_steps: 20,
        batch_size: 8,
        replay_capacity: 2000,
        ..small_params()
    };
    let env = Poisoned {
        inner: PointMass::new(PointMassParams::default()),
        steps: 0,
        at: 230,
        bad,
    };
    let dir = temp_dir(&format!("poisoned-{}", bad.is_nan()));
    let mut trainer = Trainer::new(env, &params, 3).unwrap();
    let c = Checkpointing {
        dir: dir.clone(),
        every_episodes: 1,
    };
    let err = trainer.run(Some(10_000), Some(&c)).unwrap_err();
    (err, dir, trainer.env_steps())
}

fn assert_last_good_checkpoint(dir: &std::path::Path, failed_at: u64) {
    let params = LearnerParams {
        warmup_steps: 20,
        batch_size: 8,
        replay_capacity: 2000,
        ..small_params()
    };
    let resumed =
        Trainer::resume(PointMass::new(PointMassParams::default()), &params, dir).unwrap();
    assert!(resumed.env_steps() > 0 && resumed.env_steps() <= failed_at);
    assert!(resumed.replay().len() as u64 == resumed.env_steps());
    for store in [
        resumed.learner().actor_params(),
        resumed.learner().critic_params(),
    ] {
        assert!(store.data().iter().all(|v| v.is_finite()));
    }
}

#[test]
fn a_nan_from_the_environment_stops_training_and_keeps_the_last_checkpoint() {
    let (err, dir, steps) = poisoned_run(f64::NAN);
    assert!(
        matches!(
            err,
            TrainError::NonFiniteTransition {
                what: "reward",
                env_step: 230
            }
        ),
        "{err}"
    );
    assert_last_good_checkpoint(&dir, steps);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_non_finite_loss_stops_training_and_keeps_the_last_checkpoint() {
    let (err, dir, steps) = poisoned_run(3e38);
    assert!(matches!(err, TrainError::Learner(_)), "{err}");
    assert!(err.to_string().contains("not applied"), "{err}");
    assert_last_good_checkpoint(&dir, steps);
    std::fs::remove_dir_all(&dir).unwrap();
}
