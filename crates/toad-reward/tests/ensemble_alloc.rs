//! An ensemble in the optimiser's hot loop: once warmed up, scoring allocates nothing.
// A global allocator can only be written with `unsafe`; this test binary is the one place.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use toad_kin::Pose;
use toad_reward::{Ensemble, FnScorer, Members, Scorer, TrajectoryBatch};

struct CountingAllocator;

// Per thread, so that the test harness's own allocations while the test runs are not counted.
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

#[test]
fn scoring_allocates_nothing_once_warmed_up() {
    let members: Vec<_> = (0..4)
        .map(|k| FnScorer::new(move |t: &[Pose]| t[7].x - k as f64 * t[7].y.abs()))
        .collect();
    let mut reward = Ensemble::new(Members::new(members).unwrap(), 1.0).unwrap();
    let frames: Vec<_> = (0..3).map(|_| reward.encode(&()).unwrap()).collect();
    let refs: Vec<_> = frames.iter().collect();
    let poses: Vec<Pose> = (0..3 * 64 * 8)
        .map(|i| Pose::new(i as f64 * 0.1, (i % 7) as f64 * 0.2, 0.0))
        .collect();
    let all = TrajectoryBatch::new(&poses, 8).unwrap();
    let mut scores = vec![0.0; all.len()];
    // Warm-up: the largest call sizes the buffers.
    reward.score_frames(&refs, all, &mut scores).unwrap();

    let before = allocations_so_far();
    for _ in 0..10 {
        reward.score_frames(&refs, all, &mut scores).unwrap();
        reward
            .score(&frames[0], all.slice(0, 64), &mut scores[..64])
            .unwrap();
        reward
            .score(&frames[1], all.slice(0, 2), &mut scores[..2])
            .unwrap();
    }
    let after = allocations_so_far();
    assert_eq!(
        after - before,
        0,
        "scoring allocated {} times",
        after - before
    );
    assert!(scores.iter().all(|s| s.is_finite()));
}
