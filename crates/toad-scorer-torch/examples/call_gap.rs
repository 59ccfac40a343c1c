//! How much of a multi-frame scoring call is spent outside the module: one TorchScript fixture
//! head (default `drivor_folded`) scoring B frames (default 16) × 64 trajectories per call, 3 calls of
//! warm-up then 9 timed, each call's wall time against its `stats().module_time`, and the minor
//! page faults each call takes (memory the process had returned to the OS, mapped in again).
//!
//! ```text
//! cargo run --release -p toad-scorer-torch --example call_gap [--keep-freed] [head] [B]
//! MALLOC_TRIM_THRESHOLD_=4000000000 MALLOC_MMAP_THRESHOLD_=33554432 \
//!     cargo run --release -p toad-scorer-torch --example call_gap
//! ```
//! `--keep-freed` applies `MallocSettings::KEEP_FREED` in the process before the head loads, the
//! in-process form of the second line's settings (docs/scorer-contract.md, "Memory between
//! calls", says what they change).

#[path = "../benches/support.rs"]
mod support;

use std::time::Instant;

use toad_reward::TrajectoryBatch;
use toad_scorer_torch::{MallocSettings, TorchFeatures};

const PER_FRAME: usize = 64;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (flags, positional): (Vec<String>, Vec<String>) =
        std::env::args().skip(1).partition(|a| a.starts_with("--"));
    match flags.as_slice() {
        [] => {}
        [flag] if flag == "--keep-freed" => MallocSettings::KEEP_FREED.apply()?,
        other => return Err(format!("unknown options {other:?}: only --keep-freed").into()),
    }
    let head = positional
        .first()
        .cloned()
        .unwrap_or_else(|| "drivor_folded".into());
    let frames_per_call: usize = match positional.get(1) {
        Some(b) => b
            .parse()
            .map_err(|_| format!("frames per call: a count, not {b:?}"))?,
        None => 16,
    };
    // The benches' loading: 2 intra-op threads, the golden observation encoded once per frame.
    let (mut scorer, features) = support::try_load(&head, frames_per_call)?;
    let frames: Vec<&TorchFeatures> = features.iter().collect();
    let poses = support::fan_poses(frames_per_call, PER_FRAME);
    let batch = TrajectoryBatch::new(&poses, 8)?;
    let mut scores = vec![0.0; frames_per_call * PER_FRAME];
    for _ in 0..3 {
        scorer.score_frames_batch(&frames, batch, &mut scores)?;
    }
    let (mut gaps, mut walls, mut faults) = (Vec::new(), Vec::new(), Vec::new());
    for call in 0..9 {
        let module_before = scorer.stats().module_time;
        let faults_before = support::minor_faults();
        let start = Instant::now();
        scorer.score_frames_batch(&frames, batch, &mut scores)?;
        let wall = start.elapsed();
        let call_faults = support::faults_since(faults_before);
        let module = scorer.stats().module_time - module_before;
        let gap = (wall - module).as_secs_f64() * 1e3;
        println!(
            "call {call}: {:.3} ms, in the module {:.3} ms, outside it {gap:.3} ms, {} page faults",
            wall.as_secs_f64() * 1e3,
            module.as_secs_f64() * 1e3,
            call_faults.map_or("?".into(), |f| f.to_string()),
        );
        gaps.push(gap);
        walls.push(wall.as_secs_f64() * 1e3);
        faults.extend(call_faults.map(|f| f as f64));
    }
    println!(
        "{head}, {frames_per_call} × {PER_FRAME} per call{}: median {:.3} ms; outside the module, median \
         {:.3} ms, largest {:.3} ms; minor page faults per call, median {}",
        if flags.is_empty() {
            ""
        } else {
            ", KEEP_FREED applied"
        },
        median(&mut walls),
        median(&mut gaps),
        gaps[gaps.len() - 1],
        if faults.is_empty() {
            "?".into()
        } else {
            format!("{:.0}", median(&mut faults))
        }
    );
    Ok(())
}

/// The median of `values` (sorted in place).
fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}
