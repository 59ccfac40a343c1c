//! After construction, sampling, refitting, stepping, resetting and the in-place setters never
//! touch the heap.
//!
//! A global allocator counts the allocations made on the current thread.

#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use toad_cem::{BatchObjective, Cem, CemConfig};

struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn note_allocation() {
    // `try_with` so that allocations during thread teardown do not panic.
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

// SAFETY: every call is forwarded unchanged to the system allocator; the counter is a
// const-initialised thread-local that never allocates itself.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract, which we pass on.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: as for `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: as for `alloc`; `ptr` and `layout` come from this allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by this allocator (i.e. by `System`) with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

/// A batch objective with no allocation of its own.
struct Sphere;

impl BatchObjective for Sphere {
    type Error = ();

    fn evaluate(&mut self, samples: &[f64], dim: usize, values: &mut [f64]) -> Result<(), ()> {
        for (v, row) in values.iter_mut().zip(samples.chunks_exact(dim)) {
            *v = -row.iter().map(|x| x * x).sum::<f64>();
        }
        Ok(())
    }
}

#[test]
fn the_hot_loop_does_not_allocate() {
    let dim = 16;
    let config = CemConfig::default();
    let mut cem = Cem::new(config, &vec![0.5; dim], &vec![1.0; dim], 3)
        .unwrap()
        .with_floor(&vec![0.01; dim])
        .unwrap()
        .with_bounds(&vec![-3.0; dim], &vec![3.0; dim])
        .unwrap();
    let mut values = vec![0.0; config.population];
    let mean = vec![-0.25; dim];
    let std = vec![0.5; dim];
    let floor = vec![0.02; dim];
    let (lower, upper) = (vec![-2.0; dim], vec![2.5; dim]);
    let mut objective = Sphere;
    // The counter works: this allocation is seen.
    let before = allocations();
    let probe = vec![0u8; 32];
    assert!(allocations() > before);
    drop(probe);

    let before = allocations();
    let mut checksum = 0.0;
    for round in 0..50 {
        for _ in 0..20 {
            let samples = cem.sample();
            for (v, row) in values.iter_mut().zip(samples.chunks_exact(dim)) {
                *v = if row[0] > 2.5 {
                    f64::NAN
                } else {
                    row[1] - row[0].abs()
                };
            }
            checksum += cem.refit(&values).unwrap().best_value;
        }
        checksum += cem.step(&mut objective).unwrap().elite_spread;
        cem.reset(&mean, &std, round).unwrap();
        cem.set_floor(&floor).unwrap();
        cem.set_bounds(&lower, &upper).unwrap();
        cem.set_config(config).unwrap();
    }
    assert_eq!(allocations() - before, 0, "allocations in the hot loop");
    assert!(checksum.is_finite());
    // The E == M path (a full sort) does not allocate either.
    let mut all = Cem::new(
        CemConfig {
            population: 8,
            elites: 8,
            smoothing: 0.5,
        },
        &[0.0; 3],
        &[1.0; 3],
        1,
    )
    .unwrap();
    let before = allocations();
    for _ in 0..100 {
        all.sample();
        all.refit(&[3.0, 1.0, f64::NAN, 2.0, 2.0, 0.0, 5.0, -1.0])
            .unwrap();
    }
    assert_eq!(allocations() - before, 0);
    // Neither does the ranking path for large E (a quickselect above 32 elites).
    let mut many = Cem::new(
        CemConfig {
            population: 64,
            elites: 40,
            smoothing: 1.0,
        },
        &[0.0; 4],
        &[1.0; 4],
        2,
    )
    .unwrap();
    let values: Vec<f64> = (0..64).map(|i| f64::from((i * 37) % 64)).collect();
    let before = allocations();
    for _ in 0..100 {
        many.sample();
        many.refit(&values).unwrap();
    }
    assert_eq!(allocations() - before, 0);
}
