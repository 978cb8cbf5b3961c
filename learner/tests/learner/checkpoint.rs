//! Checkpoints: an exact round trip, exact resumption (N updates, save, load, M more equals N+M
//! straight through), refusal of mismatched networks, the policy read from a file, and files
//! that are byte-reproducible and what the safetensors crate itself would write, and files
//! replaced whole or not at all.

use learner::bench::random_replay;
use learner::{
    Algorithm, Batch, CheckpointError, EncoderKind, Learner, LearnerParams, PointMass,
    PointMassParams, Policy, Rng, Trainer,
};
use std::collections::BTreeMap;

use crate::common::{SPACES, small_params, temp_dir};

fn run(learner: &mut Learner, updates: usize, seed: u64) {
    let replay = random_replay(SPACES, 64, seed);
    let mut batch = Batch::zeros(learner.params().batch_size, &SPACES);
    for _ in 0..updates {
        let rng = learner.rng_mut();
        replay.sample(rng, &mut batch);
        learner.update(&batch).unwrap();
    }
}

fn same(a: &Learner, b: &Learner) {
    assert_eq!(a.updates(), b.updates());
    assert_eq!(a.actor_params(), b.actor_params());
    assert_eq!(a.critic_params(), b.critic_params());
    assert_eq!(a.critic_target_params(), b.critic_target_params());
    assert_eq!(a.actor_target_params(), b.actor_target_params());
    assert_eq!(a.alpha(), b.alpha());
}

#[test]
fn resuming_from_a_checkpoint_continues_exactly() {
    for (algorithm, encoder) in [
        (Algorithm::Sac, EncoderKind::Lstm),
        (Algorithm::Td3, EncoderKind::Lstm),
        (Algorithm::Sac, EncoderKind::LastSample),
    ] {
        let params = LearnerParams {
            algorithm,
            encoder,
            ..small_params()
        };
        let dir = temp_dir(&format!("resume-{}-{}", algorithm.name(), encoder.name()));
        let path = dir.join("learner.safetensors");
        let mut straight = Learner::new(&params, SPACES, 5).unwrap();
        run(&mut straight, 3, 1);
        straight.save(&path, &BTreeMap::new()).unwrap();
        let (mut resumed, _) = Learner::load(&path, &params, SPACES).unwrap();
        same(&straight, &resumed);
        run(&mut straight, 5, 2);
        run(&mut resumed, 5, 2);
        same(&straight, &resumed);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn a_checkpoint_for_other_networks_is_refused() {
    let params = small_params();
    let dir = temp_dir("mismatch");
    let path = dir.join("learner.safetensors");
    Learner::new(&params, SPACES, 1)
        .unwrap()
        .save(&path, &BTreeMap::new())
        .unwrap();
    let other = LearnerParams {
        lstm_hidden: 6,
        ..params.clone()
    };
    match Learner::load(&path, &other, SPACES) {
        Err(CheckpointError::Mismatch {
            key,
            found,
            expected,
            ..
        }) => {
            assert_eq!(
                (key.as_str(), found.as_str(), expected.as_str()),
                ("lstm_hidden", "5", "6")
            );
        }
        other => panic!("expected a mismatch, got {other:?}"),
    }
    let td3 = LearnerParams {
        algorithm: Algorithm::Td3,
        ..params
    };
    let err = Learner::load(&path, &td3, SPACES).unwrap_err().to_string();
    assert!(err.contains("algorithm") && err.contains("sac"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_policy_read_from_a_checkpoint_acts_like_the_learners_actor() {
    let params = small_params();
    let dir = temp_dir("policy");
    let path = dir.join("learner.safetensors");
    let mut learner = Learner::new(&params, SPACES, 2).unwrap();
    run(&mut learner, 2, 3);
    learner.save(&path, &BTreeMap::new()).unwrap();
    let mut loaded = Policy::load(&path).unwrap();
    let mut live = Policy::from_learner(&learner);
    assert_eq!(loaded.spaces(), SPACES);
    let mut rng = Rng::seed_from(1);
    let f = SPACES.force_steps * SPACES.force_channels;
    for _ in 0..5 {
        let motion: Vec<f64> = (0..SPACES.motion_dim).map(|_| rng.normal()).collect();
        let forces: Vec<f64> = (0..f).map(|_| 3.0 * rng.normal()).collect();
        let (mut a, mut b) = (vec![0.0; 3], vec![0.0; 3]);
        loaded.act(&motion, &forces, &mut a).unwrap();
        live.act(&motion, &forces, &mut b).unwrap();
        assert_eq!(a, b);
    }
    let err = loaded
        .act(&[0.0; 2], &vec![0.0; f], &mut [0.0; 3])
        .unwrap_err()
        .to_string();
    assert!(err.contains("motion: expected 5 values, got 2"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

fn trainer_params() -> LearnerParams {
    LearnerParams {
        warmup_steps: 30,
        batch_size: 8,
        replay_capacity: 1000,
        ..small_params()
    }
}

#[test]
fn a_resumed_training_run_continues_exactly() {
    let params = trainer_params();
    let env = || PointMass::new(PointMassParams::default());
    let dir = temp_dir("trainer");
    let mut straight = Trainer::new(env(), &params, 9).unwrap();
    straight.run_episodes(2).unwrap();
    straight.save(&dir).unwrap();
    let later = straight.run_episodes(2).unwrap();
    let mut resumed = Trainer::resume(env(), &params, &dir).unwrap();
    let again = resumed.run_episodes(2).unwrap();
    assert_eq!(later, again);
    assert_eq!(straight.env_steps(), resumed.env_steps());
    assert_eq!(straight.replay(), resumed.replay());
    same(straight.learner(), resumed.learner());
    assert!(
        straight.learner().updates() > 0,
        "the run should have updated"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn two_threads_give_bitwise_the_same_updates_as_one() {
    for algorithm in [Algorithm::Sac, Algorithm::Td3] {
        let one = LearnerParams {
            algorithm,
            ..small_params()
        };
        let two = LearnerParams {
            threads: 2,
            ..one.clone()
        };
        let (mut a, mut b) = (
            Learner::new(&one, SPACES, 4).unwrap(),
            Learner::new(&two, SPACES, 4).unwrap(),
        );
        run(&mut a, 4, 6);
        run(&mut b, 4, 6);
        same(&a, &b);
    }
}

#[test]
fn a_policy_travels_as_bytes_and_bad_bytes_are_refused() {
    let params = small_params();
    let mut learner = Learner::new(&params, SPACES, 9).unwrap();
    run(&mut learner, 2, 3);
    let mut policy = Policy::from_learner(&learner);
    let bytes = policy.to_safetensors().unwrap();
    let mut back = Policy::from_safetensors(bytes.clone()).unwrap();
    assert!(back.same_architecture(&policy));
    assert_eq!(back.params(), policy.params());
    let motion = vec![0.3; SPACES.motion_dim];
    let forces = vec![-0.2; SPACES.force_steps * SPACES.force_channels];
    let (mut a, mut b) = (vec![0.0; SPACES.action_dim], vec![0.0; SPACES.action_dim]);
    policy.act(&motion, &forces, &mut a).unwrap();
    back.act(&motion, &forces, &mut b).unwrap();
    assert_eq!(a, b);

    // A fresh learner's policy takes the trained weights in place.
    let mut fresh = Policy::from_learner(&Learner::new(&params, SPACES, 1).unwrap());
    fresh.copy_weights_from(&back).unwrap();
    assert_eq!(fresh.params(), policy.params());
    let other = LearnerParams {
        actor_hidden: vec![8],
        ..small_params()
    };
    let mut wider = Policy::from_learner(&Learner::new(&other, SPACES, 1).unwrap());
    assert!(!wider.same_architecture(&policy));
    assert!(wider.copy_weights_from(&policy).is_err());

    // Truncated, garbage and NaN-holding files are errors, not panics.
    for cut in [0, 7, 8, bytes.len() / 2, bytes.len() - 1] {
        assert!(
            Policy::from_safetensors(bytes[..cut].to_vec()).is_err(),
            "cut at {cut}"
        );
    }
    assert!(Policy::from_safetensors(vec![0xAB; 300]).is_err());
    let mut nan = bytes.clone();
    let n = nan.len();
    nan[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
    let err = Policy::from_safetensors(nan).unwrap_err();
    assert!(err.to_string().contains("not finite"), "{err}");
    // A learner checkpoint is not a policy message.
    let dir = temp_dir("policy-bytes");
    let path = dir.join("learner.safetensors");
    learner.save(&path, &BTreeMap::new()).unwrap();
    let err = Policy::from_safetensors(std::fs::read(&path).unwrap()).unwrap_err();
    assert!(matches!(err, CheckpointError::Mismatch { .. }), "{err}");
    // A policy written to a file loads like a checkpoint's actor; with a NaN it does not.
    let file = dir.join("policy.safetensors");
    std::fs::write(&file, &bytes).unwrap();
    let mut loaded = Policy::load(&file).unwrap();
    assert!(loaded.same_architecture(&policy));
    assert_eq!(loaded.params(), Policy::load(&path).unwrap().params());
    loaded.act(&motion, &forces, &mut b).unwrap();
    assert_eq!(a, b);
    let mut nan = bytes.clone();
    nan[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&file, &nan).unwrap();
    let err = Policy::load(&file).unwrap_err();
    assert!(err.to_string().contains("not finite"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `bytes` parsed by the safetensors crate and written again by it: the header as JSON and the
/// data section, to compare with a file this crate wrote.
fn rewritten_by_safetensors(bytes: &[u8]) -> (serde_json::Value, Vec<u8>) {
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes).unwrap();
    let file = safetensors::SafeTensors::deserialize(bytes).unwrap();
    let again = safetensors::serialize(file.tensors(), header.metadata().clone()).unwrap();
    split(&again)
}

/// A safetensors file's header as JSON and its data section.
fn split(bytes: &[u8]) -> (serde_json::Value, Vec<u8>) {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    (header, bytes[8 + n..].to_vec())
}

#[test]
fn the_same_weights_give_the_same_bytes_as_the_safetensors_crate_lays_them_out() {
    let params = small_params();
    let mut learner = Learner::new(&params, SPACES, 4).unwrap();
    run(&mut learner, 2, 5);
    // Policies: two conversions of one learner, byte for byte (the safetensors crate's own
    // writer orders the metadata by a fresh hash map each time).
    let bytes = Policy::from_learner(&learner).to_safetensors().unwrap();
    let again = Policy::from_learner(&learner).to_safetensors().unwrap();
    assert!(bytes == again, "two conversions of one learner differ");
    assert_eq!(split(&bytes), rewritten_by_safetensors(&bytes));
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    assert_eq!(n % 8, 0, "the header is padded to 8 bytes");
    assert!(bytes[8..].starts_with(b"{\"__metadata__\":{"));
    // Learner checkpoints and replay files, saved twice.
    let dir = temp_dir("reproducible");
    let extra = BTreeMap::from([("run".to_owned(), "r".to_owned())]);
    let replay = random_replay(SPACES, 16, 2);
    for name in ["a", "b"] {
        learner
            .save(&dir.join(format!("learner-{name}.safetensors")), &extra)
            .unwrap();
        replay
            .save(&dir.join(format!("replay-{name}.safetensors")))
            .unwrap();
    }
    for kind in ["learner", "replay"] {
        let a = std::fs::read(dir.join(format!("{kind}-a.safetensors"))).unwrap();
        let b = std::fs::read(dir.join(format!("{kind}-b.safetensors"))).unwrap();
        assert!(a == b, "{kind}: two saves differ");
        assert_eq!(split(&a), rewritten_by_safetensors(&a), "{kind}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_failed_write_leaves_the_old_file_and_no_temporary_one() {
    use learner::checkpoint::replace_file;
    use std::io::Write;
    let dir = temp_dir("replace-file");
    let path = dir.join("learner.safetensors");
    replace_file(&path, |out| out.write_all(b"first")).expect("written");
    assert_eq!(std::fs::read(&path).unwrap(), b"first");

    // The writer fails part-way, after some bytes have gone out.
    let err = replace_file(&path, |out| {
        out.write_all(b"half of the sec")?;
        Err(std::io::Error::other("disk full"))
    })
    .expect_err("the writer's error");
    assert_eq!(err.to_string(), "disk full");
    assert_eq!(
        std::fs::read(&path).unwrap(),
        b"first",
        "the old file stays"
    );
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["learner.safetensors"], "no temporary file left");

    replace_file(&path, |out| out.write_all(b"second")).expect("written");
    assert_eq!(std::fs::read(&path).unwrap(), b"second");
    // A file in a directory that does not exist: the file system's error, nothing written.
    let missing = dir.join("no-such-dir").join("x.safetensors");
    let err = replace_file(&missing, |out| out.write_all(b"x")).expect_err("no directory");
    assert_eq!(err.kind(), std::io::ErrorKind::NotFound);
    std::fs::remove_dir_all(&dir).unwrap();
}
