//! What the lockstep benches share: the fixture heads, their golden observation, and the
//! planner proposals every frame starts from.

// Each bench that includes this module uses part of it.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::PathBuf;

use toad::{Control, Horizon, KinematicModel, Scorer, Trajectory};
use toad_scorer_torch::tch::Tensor;
use toad_scorer_torch::{TorchFeatures, TorchScorer};

/// A file of fixtures/scorers.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/scorers")
        .join(name)
}

/// The golden observation of a fixture head (the inputs of its `encode`). The packed bf16 head
/// has no golden of its own (make_packed.py scripts it on any CPU, but can run it only where
/// oneDNN has bf16 products); it computes drivor_bf16's function and reads that golden.
pub fn observation(head: &str) -> Vec<Tensor> {
    let golden = match head {
        "drivor_bf16_packed" => "drivor_bf16",
        other => other,
    };
    let golden: HashMap<String, Tensor> =
        Tensor::read_safetensors(fixture(&format!("{golden}.golden.safetensors")))
            .expect("golden file")
            .into_iter()
            .collect();
    (0..)
        .map_while(|i| {
            golden
                .get(&format!("observation.{i}"))
                .map(Tensor::shallow_clone)
        })
        .collect()
}

/// The head on 2 intra-op threads and its golden observation encoded once per frame.
pub fn load(head: &str, frames: usize) -> (TorchScorer, Vec<TorchFeatures>) {
    try_load(head, frames).unwrap_or_else(|e| panic!("{head}.pt does not load: {e}"))
}

/// [`load`], or why the head does not load on this machine (the bf16 head's dry run fails
/// where oneDNN has no bf16 inner product, below AVX-512): the benches then skip the head and
/// say so in their results ([`record_skipped`]) rather than fail.
pub fn try_load(head: &str, frames: usize) -> Result<(TorchScorer, Vec<TorchFeatures>), String> {
    let mut scorer = TorchScorer::options()
        .intra_op_threads(2)
        .load(fixture(&format!("{head}.pt")))
        .map_err(|e| load_failure(&e.to_string()))?;
    let observation = observation(head);
    let features = (0..frames)
        .map(|_| scorer.encode(&observation).expect("encodes"))
        .collect();
    Ok((scorer, features))
}

/// A load error's first line and the TorchScript interpreter's reason, without libtorch's
/// traceback and backtrace lines.
fn load_failure(message: &str) -> String {
    let line = message.lines().next().unwrap_or_default();
    // The TorchScript interpreter's own reason is on the line after its traceback.
    match message.lines().find(|l| l.starts_with("RuntimeError: ")) {
        Some(reason) => format!("{line} {}", reason.trim_start_matches("RuntimeError: ")),
        None => line.to_string(),
    }
}

/// Where criterion keeps the results of benchmark group `group`.
pub fn criterion_dir(group: &str) -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target"));
    target.join("criterion").join(group)
}

/// Marks criterion group `group` as skipped on this machine, with the reason, and removes its
/// results from earlier runs, so a report never shows another machine's figures as this one's.
pub fn record_skipped(group: &str, reason: &str) {
    let dir = criterion_dir(group);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("criterion directory");
    std::fs::write(dir.join(SKIPPED), format!("{reason}\n")).expect("skip marker");
    eprintln!("{group}: skipped on this machine: {reason}");
}

/// The file [`record_skipped`] writes in a group's directory (`cargo xtask bench-latency` reads
/// it).
pub const SKIPPED: &str = "skipped.txt";

/// The ego speed of frame `frame` (m/s).
pub fn speed(frame: usize) -> f64 {
    5.0 + 0.1 * frame as f64
}

/// The constant controls of frame `frame`'s 16 proposals: a fan of accelerations and yaw rates.
pub fn proposal_controls(frame: usize) -> Vec<Vec<Control>> {
    (0..16)
        .map(|i| {
            let accel = -1.5 + 0.2 * i as f64 + 0.01 * frame as f64;
            let yaw_rate = 0.02 * (i as f64 - 8.0);
            vec![Control::new(accel, yaw_rate); 8]
        })
        .collect()
}

/// 16 proposals of a planner at `speed`: [`proposal_controls`] rolled out by BM.
pub fn proposals(speed: f64, frame: usize) -> Vec<Trajectory> {
    let model = KinematicModel::new(Horizon::NAVSIM);
    proposal_controls(frame)
        .into_iter()
        .map(|controls| {
            Trajectory::new(
                model
                    .rollout(&controls, speed)
                    .expect("finite")
                    .into_parts()
                    .0,
            )
        })
        .collect()
}

/// The process's minor page faults so far (field 10 of /proc/self/stat, Linux), each a page the
/// kernel mapped in on first touch: what memory handed back to the OS costs when it is used
/// again. `None` where /proc is not there.
pub fn minor_faults() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let after_name = &stat[stat.rfind(')')? + 1..];
    after_name.split_whitespace().nth(7)?.parse().ok()
}

/// `frames` frames of `per_frame` trajectories each for a multi-frame call: a fan of constant
/// accelerations and yaw rates from 5 m/s, rolled out by BM over 8 steps (all poses in a row).
pub fn fan_poses(frames: usize, per_frame: usize) -> Vec<toad_kin::Pose> {
    let model = KinematicModel::new(Horizon::NAVSIM);
    let mut poses = Vec::with_capacity(frames * per_frame * 8);
    for f in 0..frames {
        for i in 0..per_frame {
            let accel = -1.5 + 0.05 * i as f64 + 0.01 * f as f64;
            let yaw_rate = 0.005 * (i as f64 - 32.0);
            let controls = vec![Control::new(accel, yaw_rate); 8];
            let rollout = model.rollout(&controls, 5.0).expect("finite controls");
            poses.extend(rollout.into_parts().0);
        }
    }
    poses
}

/// The minor page faults since `before` (a [`minor_faults`] reading), where both are known.
pub fn faults_since(before: Option<u64>) -> Option<u64> {
    Some(minor_faults()? - before?)
}

/// glibc's malloc settings a bench records beside its results: read by glibc once, when the
/// process starts (`cargo xtask bench-latency` sets both for its TorchScript benches, as
/// docs/scorer-contract.md advises, and compares them with glibc's default in a stage of its own).
pub const MALLOC_ENV: [&str; 2] = ["MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_"];

/// [`MALLOC_ENV`] as this process got them: each name with its value, or null where unset.
pub fn malloc_env() -> serde_json::Value {
    MALLOC_ENV
        .iter()
        .map(|name| {
            (
                name.to_string(),
                serde_json::json!(std::env::var(name).ok()),
            )
        })
        .collect::<serde_json::Map<_, _>>()
        .into()
}
