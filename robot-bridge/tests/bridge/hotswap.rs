//! Hot-swap: every kind of bad weights message refused with its reason while the old policy
//! keeps running, and a good one swapped in between control cycles on another thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use controller::task::Spaces;
use lac_wire::msg::{Weights, decode_weights, encode_weights};
use lac_wire::signing::{self, SigningKey};
use learner::service::weights_message;
use learner::{Learner, LearnerParams, Policy};
use robot_bridge::hotswap::{Rejection, WeightsCheck, swap_channel};

const SPACES: Spaces = Spaces {
    motion_dim: 38,
    force_steps: 25,
    force_channels: 3,
    action_dim: 9,
};

fn params(hidden: usize) -> LearnerParams {
    LearnerParams {
        actor_hidden: vec![hidden, hidden],
        critic_hidden: vec![hidden, hidden],
        replay_capacity: 1000,
        ..LearnerParams::paper()
    }
}

/// A freshly initialised policy of `spaces` and trunk width `hidden`; `seed` tells weights apart.
fn policy(spaces: Spaces, hidden: usize, seed: u64) -> Policy {
    Policy::from_learner(&Learner::new(&params(hidden), spaces, seed).expect("learner"))
}

fn key() -> SigningKey {
    SigningKey::from_bytes(&[7; 32])
}

/// A signed weights message of `policy` at `version`.
fn message(policy: &Policy, version: u64) -> Vec<u8> {
    weights_message(policy, version, version, Some(&key())).expect("encode")
}

/// The deterministic action of `policy` on a fixed observation.
fn act(policy: &mut Policy) -> Vec<f64> {
    let motion: Vec<f64> = (0..SPACES.motion_dim)
        .map(|i| (i as f64 * 0.37).sin())
        .collect();
    let forces: Vec<f64> = (0..SPACES.force_steps * SPACES.force_channels)
        .map(|i| (i as f64 * 0.11).cos())
        .collect();
    let mut out = vec![0.0; SPACES.action_dim];
    policy.act(&motion, &forces, &mut out).expect("act");
    out
}

#[test]
fn a_newer_signed_policy_is_accepted_and_becomes_current() {
    let running = policy(SPACES, 32, 1);
    let mut check = WeightsCheck::new(&running, 100, key().verifying_key());
    let mut next = policy(SPACES, 32, 2);
    let (version, mut accepted) = check.check(&message(&next, 200)).expect("accepted");
    assert_eq!(version, 200);
    assert_eq!(check.current(), 200);
    assert_eq!(
        act(&mut accepted),
        act(&mut next),
        "the weights that were sent"
    );
    let err = check
        .check(&message(&next, 200))
        .expect_err("the same version again");
    assert!(
        matches!(
            err,
            Rejection::NotNewer {
                version: 200,
                current: 200
            }
        ),
        "{err}"
    );
}

#[test]
fn every_bad_message_is_refused_with_its_reason_and_the_version_stays() {
    let running = policy(SPACES, 32, 1);
    let mut check = WeightsCheck::new(&running, 100, key().verifying_key());
    let good = policy(SPACES, 32, 2);

    let mut unsigned = decode_weights(&message(&good, 101)).expect("decode");
    unsigned.signature = None;
    let other_key = SigningKey::from_bytes(&[8; 32]);
    let wrongly_signed = weights_message(&good, 102, 102, Some(&other_key)).expect("encode");
    let older = message(&good, 99);
    let wider = message(&policy(SPACES, 64, 3), 103);
    let other_spaces = Spaces {
        motion_dim: 37,
        ..SPACES
    };
    let reshaped = message(&policy(other_spaces, 32, 4), 104);
    // NaN in the first weight of the safetensors data, rehashed and signed as the learner
    // would: only the weights check can catch it.
    let mut nan = decode_weights(&message(&good, 105)).expect("decode");
    let header = u64::from_le_bytes(nan.safetensors[..8].try_into().expect("8 bytes")) as usize;
    nan.safetensors[8 + header..12 + header].copy_from_slice(&f32::NAN.to_le_bytes());
    let mut nan = Weights::new(105, 105, "sac", nan.spaces, nan.safetensors);
    signing::sign(&mut nan, &key());
    let mut truncated = message(&good, 106);
    truncated.truncate(truncated.len() / 2);

    let cases: [(&str, Vec<u8>, &str); 7] = [
        ("unsigned", encode_weights(&unsigned), "signature"),
        ("signed by another key", wrongly_signed, "signature"),
        ("older", older, "not_newer"),
        ("wider networks", wider, "architecture"),
        ("other shapes", reshaped, "shapes"),
        ("a NaN weight", encode_weights(&nan), "policy"),
        ("truncated", truncated, "decode"),
    ];
    for (what, bytes, kind) in cases {
        let err = check.check(&bytes).expect_err(what);
        assert_eq!(err.kind(), kind, "{what}: {err}");
        assert_eq!(check.current(), 100, "{what} moved the version");
    }
    let err = check
        .check(&encode_weights(&unsigned))
        .expect_err("unsigned");
    assert_eq!(
        err.to_string(),
        "weights version 101: the weights are not signed"
    );
    let err = check.check(&encode_weights(&nan)).expect_err("nan");
    assert!(err.to_string().contains("not finite"), "{err}");
    // After all that, a good one still goes in.
    assert_eq!(check.check(&message(&good, 107)).expect("accepted").0, 107);
}

#[test]
fn the_control_thread_swaps_between_cycles_and_the_old_policy_is_freed_elsewhere() {
    let first = policy(SPACES, 32, 1);
    let mut second = policy(SPACES, 32, 2);
    let expected_second = act(&mut second);
    let (mut swapper, mut active) = swap_channel(first, 1);
    let stop = Arc::new(AtomicBool::new(false));
    let stop_ctl = Arc::clone(&stop);
    // The control thread: a swap check, then the policy, every cycle, until told to stop.
    let control = std::thread::spawn(move || {
        let mut seen = vec![(active.version(), act(active.policy()))];
        let deadline = Instant::now() + Duration::from_secs(20);
        while !stop_ctl.load(Ordering::SeqCst) && Instant::now() < deadline {
            if active.swap_if_offered().is_some() {
                seen.push((active.version(), act(active.policy())));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        seen
    });
    swapper.offer(2, second);
    let deadline = Instant::now() + Duration::from_secs(10);
    // Wait until the control thread retired the first policy and it was freed here.
    while swapper.freed() < 1 && Instant::now() < deadline {
        swapper.flush();
        std::thread::sleep(Duration::from_millis(1));
    }
    stop.store(true, Ordering::SeqCst);
    let seen = control.join().expect("control thread");
    assert_eq!(
        swapper.freed(),
        1,
        "the retired policy was freed by the swapper"
    );
    assert_eq!(
        seen.len(),
        2,
        "one swap: {:?}",
        seen.iter().map(|s| s.0).collect::<Vec<_>>()
    );
    assert_eq!(seen[1], (2, expected_second));
    assert_ne!(seen[0].1, seen[1].1, "the two policies act differently");
}

#[test]
fn offers_not_yet_taken_are_replaced_by_newer_ones() {
    let (mut swapper, mut active) = swap_channel(policy(SPACES, 32, 1), 1);
    swapper.offer(2, policy(SPACES, 32, 2));
    // The control thread has not looked yet: 3 waits behind 2, then 4 replaces 3.
    swapper.offer(3, policy(SPACES, 32, 3));
    swapper.offer(4, policy(SPACES, 32, 4));
    assert!(!swapper.flush(), "one offer is in flight, one pending");
    assert_eq!(active.swap_if_offered(), Some(2));
    assert!(swapper.flush(), "the pending offer went out");
    assert_eq!(active.swap_if_offered(), Some(4));
    assert_eq!(active.swap_if_offered(), None);
    assert_eq!(active.version(), 4);
    swapper.flush();
    assert_eq!(swapper.freed(), 2);
}
