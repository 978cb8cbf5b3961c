//! The control step does not allocate: a counting allocator wraps the system one for this test
//! binary, counting per thread so tests running in parallel do not disturb each other.
#![allow(unsafe_code)]

use crate::common::params;
use controller::action::{OuterImpedance, ResidualAxes};
use controller::double_loop::{DoubleLoop, Measured};
use controller::layout::DualArmLayout;
use controller::se3::Wrench;
use nalgebra::{Isometry3, Vector3};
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
fn counting_allocator_sees_an_allocation() {
    // Guards the guard: a Vec on this thread is counted.
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 64]);
    assert!(allocations() > before);
    drop(v);
}

#[test]
fn control_steps_do_not_allocate() {
    let layout = DualArmLayout::default();
    let object = Isometry3::translation(0.0, 0.0, 0.35);
    let mut q = layout.joints_for(&object).unwrap();
    let mut dl = DoubleLoop::new(layout.chain(), params(OuterImpedance::Variable), &object);
    let target = Isometry3::translation(0.03, -0.02, 0.33);
    let action = [0.2, -0.1, 0.3, 0.5, -0.5, 0.0, 0.3, 0.3, -0.3];
    let wrist = [
        Wrench::new(Vector3::new(0.2, 0.0, 4.9), Vector3::zeros()),
        Wrench::new(Vector3::new(-0.2, 0.0, 4.9), Vector3::zeros()),
    ];
    let env = Wrench::new(Vector3::new(0.5, 1.0, 3.0), Vector3::zeros());
    let before = allocations();
    for i in 0..500 {
        if i % 25 == 0 {
            let pose = dl.chain().object_from_joints(&q).pose;
            dl.set_action(&target, &pose, &action, ResidualAxes::Full)
                .unwrap();
        }
        q = dl.step(&Measured { q, wrist, env }).unwrap().q_target;
    }
    assert_eq!(allocations() - before, 0, "the control loop allocated");
}
