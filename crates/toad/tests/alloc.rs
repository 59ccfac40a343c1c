//! No heap allocation inside the iteration loop after the first call: a call with K = 60
//! allocates exactly as often as one with K = 5 (what is allocated is the returned outcome).
// A global allocator can only be written with `unsafe`; this test binary is the one place.
#![allow(unsafe_code)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::{fan, goal_reward};
use toad::{FnScorer, Optimizer, Problem, SearchSpace, ToadConfig};

struct CountingAllocator;

// Per thread: the test harness's own thread prints and allocates while a test runs, and a
// process-wide count picked that up now and then (4 extra allocations in about 1 run of 6).
// A const-initialised Cell has no destructor, so reading it never allocates.
thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count_one() {
    // `try_with` so that allocations during thread teardown do not panic.
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

fn allocations_so_far() -> usize {
    ALLOCATIONS.with(Cell::get)
}

// SAFETY: every call forwards to the system allocator with the caller's arguments unchanged.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations_of(config: &ToadConfig) -> usize {
    let proposals = fan(8.0, 32, 1.0, 0.01, 1);
    let problem = Problem::new(&proposals, 3, 8.0);
    let mut scorer = FnScorer::new(goal_reward(35.0, 2.0));
    let mut toad = Optimizer::new(config.clone()).unwrap();
    toad.optimize(&mut scorer, &(), &problem).unwrap(); // first call sizes the buffers
    let before = allocations_so_far();
    let out = toad.optimize(&mut scorer, &(), &problem).unwrap();
    let after = allocations_so_far();
    drop(out);
    after - before
}

#[test]
fn the_iteration_loop_does_not_allocate() {
    for space in [SearchSpace::Controls, SearchSpace::POSES] {
        let few = allocations_of(&ToadConfig {
            iterations: 5,
            space,
            ..ToadConfig::default()
        });
        let many = allocations_of(&ToadConfig {
            iterations: 60,
            space,
            ..ToadConfig::default()
        });
        assert_eq!(few, many, "{space:?}: allocations grow with K");
        assert!(few <= 12, "{space:?}: {few} allocations per call");
    }
}
