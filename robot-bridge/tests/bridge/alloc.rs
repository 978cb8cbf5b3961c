//! The bridge's control cycle does not allocate: policy steps, the supervisor's gate and a
//! hot-swap included. A counting allocator wraps the system one for this test binary, counting
//! per thread, so other tests running in parallel do not disturb the count.
#![allow(unsafe_code)]

use crate::support::{fresh_policy, shipped_env};
use robot_bridge::client::RobotState;
use robot_bridge::control::{ControlLoop, ControlParams};
use robot_bridge::hotswap::swap_channel;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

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
fn control_cycles_with_policy_steps_and_a_swap_do_not_allocate() {
    let env = shipped_env();
    let policy = |seed| fresh_policy(&env, seed);
    let (mut swapper, mut active) = swap_channel(policy(1), 1);
    let control = ControlParams::from_env(&env, &env.target_center, 0.0, 0.05, false);
    // Both arms holding the peg at the start pose, each sensor reading half its weight down
    // its base's z, as at rest.
    let q = env.scene.layout.joints_for(&env.start_pose()).unwrap();
    let half = 0.5 * env.scene.peg.mass * env.scene.gravity.abs();
    let mut states = q.map(|q| RobotState {
        timestamp: 0.0,
        actual_q: std::array::from_fn(|j| q[j]),
        actual_qd: [0.0; 6],
        actual_tcp_pose: [0.0; 6],
        actual_tcp_force: [0.0, 0.0, -half, 0.0, 0.0, 0.0],
        robot_mode: 7,
        safety_mode: 1,
        runtime_state: 2,
        robot_status_bits: 3,
    });
    let mut control = ControlLoop::new(control, &mut active, &states).unwrap();
    control.arm([0.0; 2]).unwrap();
    // The warm-up cycle grows nothing later cycles need; the swap's offer is built here.
    control.cycle(&states, [0.0; 2]).unwrap();
    swapper.offer(2, policy(2));
    let before = allocations();
    let mut policy_steps = 0;
    let mut swapped = None;
    for _ in 0..200 {
        let r = control.cycle(&states, [0.0; 2]).unwrap();
        policy_steps += usize::from(r.policy_step);
        swapped = swapped.or(r.swapped);
        // The arms follow: next cycle's joints are this one's targets.
        for (state, target) in states.iter_mut().zip(&r.target) {
            state.actual_q = std::array::from_fn(|j| target[j]);
        }
    }
    assert_eq!(allocations() - before, 0, "the control cycle allocated");
    assert_eq!(policy_steps, 8);
    assert_eq!(swapped, Some(2));
    assert_eq!(control.policy_version(), 2);
}
