//! `MallocSettings::KEEP_FREED` in a process of its own: after it, a batched call of the folded
//! DrivoR-size head no longer maps its intermediates in again page by page. Under glibc's
//! default that call took about 12 000 minor page faults per call on an AMD EPYC
//! (docs/scorer-contract.md, "Memory between calls"); once both thresholds are set it takes none.
//!
//! The settings are process-wide and glibc's main arena (the main thread's heap) is where a
//! planner's calls and `examples/call_gap.rs` run, so this is a test binary without libtest's
//! harness (`harness = false` in Cargo.toml): its checks run in order, on the main thread.

mod common;

use common::{fixture, golden, observation};
use toad_kin::{Control, Horizon, KinematicModel, Pose};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::{
    MAX_MMAP_THRESHOLD, MAX_TRIM_THRESHOLD, MallocSettings, TorchScorer, TorchScorerError,
};

const FRAMES: usize = 16;
const PER_FRAME: usize = 64;

/// The process's minor page faults so far (field 10 of /proc/self/stat, after the command
/// name's closing parenthesis).
fn minor_faults() -> u64 {
    let stat = std::fs::read_to_string("/proc/self/stat").expect("/proc/self/stat (Linux)");
    let after_name = &stat[stat.rfind(')').expect("stat has a command name") + 2..];
    after_name
        .split(' ')
        .nth(7)
        .and_then(|f| f.parse().ok())
        .expect("minflt field")
}

/// The minor page faults of each of `calls` calls of `call`.
fn faults_per_call(calls: usize, mut call: impl FnMut()) -> Vec<u64> {
    (0..calls)
        .map(|_| {
            let before = minor_faults();
            call();
            minor_faults() - before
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
    let mut scorer = TorchScorer::options()
        .intra_op_threads(2)
        .load(fixture("drivor_folded.pt"))
        .expect("loads");
    let g = golden("drivor_folded");
    let observation = observation(&g, "observation.");
    let features: Vec<_> = (0..FRAMES)
        .map(|_| scorer.encode(&observation).expect("encodes"))
        .collect();
    let frames: Vec<_> = features.iter().collect();
    // 16 frames × a fan of 64 constant-control rollouts from 5 m/s.
    let model = KinematicModel::new(Horizon::NAVSIM);
    let mut poses: Vec<Pose> = Vec::new();
    for f in 0..FRAMES {
        for i in 0..PER_FRAME {
            let controls = vec![
                Control::new(
                    -1.5 + 0.05 * i as f64 + 0.01 * f as f64,
                    0.005 * (i as f64 - 32.0)
                );
                8
            ];
            poses.extend(
                model
                    .rollout(&controls, 5.0)
                    .expect("finite")
                    .into_parts()
                    .0,
            );
        }
    }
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
