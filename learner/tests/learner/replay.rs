//! The replay buffer: a ring over preallocated rows, sampled uniformly with a seeded generator.

use learner::{Batch, ReplayBuffer, Rng, Transition};

use crate::common::{SPACES, temp_dir};

fn push(replay: &mut ReplayBuffer, k: usize) {
    let f = SPACES.force_steps * SPACES.force_channels;
    let motion = vec![k as f64; SPACES.motion_dim];
    let forces: Vec<f64> = (0..f).map(|j| (k * 100 + j) as f64).collect();
    let action = vec![0.5; SPACES.action_dim];
    let next = vec![k as f64 + 0.5; SPACES.motion_dim];
    replay.push(&Transition {
        motion: &motion,
        forces: &forces,
        action: &action,
        reward: k as f64,
        next_motion: &next,
        next_forces: &forces,
        terminated: k % 2 == 1,
    });
}

#[test]
fn the_ring_overwrites_the_oldest_and_keeps_whole_force_histories() {
    let mut replay = ReplayBuffer::new(3, SPACES);
    for k in 0..5 {
        push(&mut replay, k);
    }
    assert_eq!(
        (replay.len(), replay.capacity(), replay.write_index()),
        (3, 3, 2)
    );
    let mut batch = Batch::zeros(64, &SPACES);
    replay.sample(&mut Rng::seed_from(1), &mut batch);
    let f = SPACES.force_steps * SPACES.force_channels;
    let mut seen = [false; 5];
    for row in 0..64 {
        let k = batch.reward[row] as usize;
        assert!(
            (2..5).contains(&k),
            "transition {k} should have been overwritten"
        );
        seen[k] = true;
        assert_eq!(batch.done[row], if k % 2 == 1 { 1.0 } else { 0.0 });
        assert_eq!(batch.motion[row * SPACES.motion_dim], k as f32);
        assert_eq!(batch.next_motion[row * SPACES.motion_dim], k as f32 + 0.5);
        let hist = &batch.forces[row * f..(row + 1) * f];
        assert!(
            hist.iter()
                .enumerate()
                .all(|(j, &v)| v == (k * 100 + j) as f32)
        );
    }
    assert_eq!(seen, [false, false, true, true, true]);
}

#[test]
fn sampling_is_determined_by_the_seed() {
    let mut replay = ReplayBuffer::new(100, SPACES);
    for k in 0..100 {
        push(&mut replay, k);
    }
    let draw = |seed| {
        let mut b = Batch::zeros(32, &SPACES);
        replay.sample(&mut Rng::seed_from(seed), &mut b);
        b
    };
    assert_eq!(draw(5), draw(5));
    assert_ne!(draw(5).reward, draw(6).reward);
}

#[test]
fn replay_files_round_trip() {
    let dir = temp_dir("replay");
    let path = dir.join("replay.safetensors");
    let mut replay = ReplayBuffer::new(10, SPACES);
    for k in 0..13 {
        push(&mut replay, k);
    }
    replay.save(&path).unwrap();
    let back = ReplayBuffer::load(&path, 10, SPACES).unwrap();
    assert_eq!(back, replay);
    let err = ReplayBuffer::load(&path, 11, SPACES)
        .unwrap_err()
        .to_string();
    assert!(err.contains("capacity"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
