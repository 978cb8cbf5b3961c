//! Inference does not allocate: a counting allocator wraps the system one for this test
//! binary, counting per thread so tests running in parallel do not disturb each other.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use learner::bench::LAC_SPACES;
use learner::{Algorithm, EncoderKind, Learner, LearnerParams, Policy, Rng};

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: every call is forwarded unchanged to the system allocator; the counter is a
// const-initialised thread-local Cell, which neither allocates nor re-enters the allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

#[test]
fn counting_allocator_sees_an_allocation() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 64]);
    assert!(allocations() > before);
    drop(v);
}

#[test]
fn policy_inference_does_not_allocate() {
    for (algorithm, encoder) in [
        (Algorithm::Sac, EncoderKind::Lstm),
        (Algorithm::Td3, EncoderKind::Lstm),
        (Algorithm::Sac, EncoderKind::LastSample),
    ] {
        let params = LearnerParams {
            algorithm,
            encoder,
            replay_capacity: 10,
            ..LearnerParams::paper()
        };
        let learner = Learner::new(&params, LAC_SPACES, 3).unwrap();
        let mut policy = Policy::from_learner(&learner);
        let motion = vec![0.1; LAC_SPACES.motion_dim];
        let forces = vec![2.0; LAC_SPACES.force_steps * LAC_SPACES.force_channels];
        let mut action = vec![0.0; LAC_SPACES.action_dim];
        let mut rng = Rng::seed_from(1);
        policy.act(&motion, &forces, &mut action).unwrap();
        policy
            .explore(&motion, &forces, &mut rng, &mut action)
            .unwrap();
        let before = allocations();
        for _ in 0..20 {
            policy.act(&motion, &forces, &mut action).unwrap();
            policy
                .explore(&motion, &forces, &mut rng, &mut action)
                .unwrap();
            policy.sync(&learner);
        }
        assert_eq!(
            allocations(),
            before,
            "{algorithm:?}/{encoder:?}: act, explore or sync allocated"
        );
        assert!(action.iter().all(|a| a.abs() <= 1.0));
    }
}

#[test]
fn replay_pushes_and_sampling_do_not_allocate() {
    let spaces = crate::common::SPACES;
    let mut replay = learner::ReplayBuffer::new(64, spaces);
    let f = spaces.force_steps * spaces.force_channels;
    let (motion, forces, action) = (
        vec![1.0; spaces.motion_dim],
        vec![2.0; f],
        vec![0.1; spaces.action_dim],
    );
    let mut batch = learner::Batch::zeros(16, &spaces);
    let mut rng = Rng::seed_from(4);
    let before = allocations();
    for k in 0..200 {
        replay.push(&learner::Transition {
            motion: &motion,
            forces: &forces,
            action: &action,
            reward: k as f64,
            next_motion: &motion,
            next_forces: &forces,
            terminated: false,
        });
        replay.sample(&mut rng, &mut batch);
    }
    assert_eq!(
        allocations(),
        before,
        "the replay allocated after construction"
    );
}
