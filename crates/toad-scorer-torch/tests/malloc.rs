//! `MallocSettings::KEEP_FREED` in a process of its own: after it, a batched call of the folded
//! DrivoR-size head no longer maps its intermediates in again page by page. Under glibc's
//! default that call took about 12 000 minor page faults per call on an AMD EPYC
//! (docs/scorer-contract.md, "Memory between calls"); once both thresholds are set it takes none.
//!
//! The settings are process-wide and glibc's main arena (the main thread's heap) is where a
//! planner's calls and `examples/call_gap.rs` run, so this is a test binary without libtest's
//! harness (`harness = false` in Cargo.toml): its checks run in order, on the main thread.

#[path = "../benches/support.rs"]
mod support;

use toad_reward::TrajectoryBatch;
use toad_scorer_torch::{MAX_MMAP_THRESHOLD, MAX_TRIM_THRESHOLD, MallocSettings, TorchScorerError};

const FRAMES: usize = 16;
const PER_FRAME: usize = 64;

/// The minor page faults of each of `calls` calls of `call`.
fn faults_per_call(calls: usize, mut call: impl FnMut()) -> Vec<u64> {
    (0..calls)
        .map(|_| {
            let before = support::minor_faults();
            call();
            support::faults_since(before).expect("/proc/self/stat (Linux)")
        })
        .collect()
}

fn main() {
    thresholds_beyond_glibcs_range_are_refused_with_the_limit();
    println!("test thresholds_beyond_glibcs_range_are_refused_with_the_limit ... ok");
    keep_freed_stops_a_batched_call_faulting_its_memory_in_again();
    println!("test keep_freed_stops_a_batched_call_faulting_its_memory_in_again ... ok");
}

fn keep_freed_stops_a_batched_call_faulting_its_memory_in_again() {
    // The benches' loading: 2 intra-op threads, the golden observation encoded once per frame.
    let (mut scorer, features) = support::load("drivor_folded", FRAMES);
    let frames: Vec<_> = features.iter().collect();
    let poses = support::fan_poses(FRAMES, PER_FRAME);
    let batch = TrajectoryBatch::new(&poses, 8).expect("whole trajectories");
    let mut scores = vec![0.0; FRAMES * PER_FRAME];
    let mut call = || {
        scorer
            .score_frames_batch(&frames, batch, &mut scores)
            .expect("scores");
    };

    faults_per_call(3, &mut call);
    let mut default = faults_per_call(5, &mut call);
    MallocSettings::KEEP_FREED
        .apply()
        .expect("glibc takes the settings");
    // The first calls after it may still grow the heap to the calls' size.
    faults_per_call(3, &mut call);
    let mut kept = faults_per_call(5, &mut call);
    default.sort_unstable();
    kept.sort_unstable();
    eprintln!("page faults per call: glibc's default {default:?}, KEEP_FREED {kept:?}");
    // A page or two of new small allocations is no refault; 12 000 pages per call is.
    assert!(
        kept[kept.len() / 2] <= 16,
        "with KEEP_FREED the call still faults {kept:?} pages (glibc's default: {default:?})"
    );
}

fn thresholds_beyond_glibcs_range_are_refused_with_the_limit() {
    let too_wide_mmap = MallocSettings {
        mmap_threshold: MAX_MMAP_THRESHOLD + 1,
        ..MallocSettings::KEEP_FREED
    };
    let err = too_wide_mmap.apply().expect_err("above 32 MiB");
    assert!(matches!(err, TorchScorerError::Malloc(_)), "{err:?}");
    assert!(err.to_string().contains("33554432"), "{err}");

    let too_wide_trim = MallocSettings {
        trim_threshold: MAX_TRIM_THRESHOLD + 1,
        ..MallocSettings::KEEP_FREED
    };
    let err = too_wide_trim.apply().expect_err("above an int");
    assert!(matches!(err, TorchScorerError::Malloc(_)), "{err:?}");
    assert!(
        err.to_string().contains(&MAX_TRIM_THRESHOLD.to_string()),
        "{err}"
    );
}
