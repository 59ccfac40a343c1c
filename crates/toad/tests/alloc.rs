//! No heap allocation inside the iteration loop after the first call: a call with K = 60
//! allocates exactly as often as one with K = 5 (what is allocated is the returned outcome).
// A global allocator can only be written with `unsafe`; this test binary is the one place.
#![allow(unsafe_code)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use common::{fan, goal_reward};
use toad::{FnScorer, Optimizer, Problem, SearchSpace, ToadConfig};

struct CountingAllocator;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call forwards to the system allocator with the caller's arguments unchanged.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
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
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let out = toad.optimize(&mut scorer, &(), &problem).unwrap();
    let after = ALLOCATIONS.load(Ordering::Relaxed);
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
