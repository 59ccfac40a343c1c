//! `cargo xtask ablate`, `scorers` and `inverse`: run the toad-eval binary (which links
//! libtorch, so it is built here, after libtorch is provisioned, rather than inside xtask).

use std::path::Path;

use anyhow::Result;

/// Runs `toad-eval <args>` in release mode with libtorch on the library path.
fn toad_eval(root: &Path, args: &[String]) -> Result<()> {
    let lt = crate::libtorch::ensure(root)?;
    let machine = crate::bench_latency::machine_description();
    crate::run(
        lt.apply(&mut crate::cargo(root))
            .args(["run", "--quiet", "--release", "-p", "toad-eval", "--"])
            .arg("--root")
            .arg(root)
            .args(["--machine", &machine])
            .args(args),
    )
}

/// The paper's tables with the learned scorers → docs/results/ablation.md.
pub fn ablate(root: &Path, scenes: usize) -> Result<()> {
    toad_eval(
        root,
        &["ablate".into(), "--scenes".into(), scenes.to_string()],
    )
}

/// Ranking quality and calibration of both learned scorers and the reward-quality curve →
/// docs/scorers.md and docs/results/reward_quality.{md,svg,png}; with `only_reward_quality`,
/// the curve alone.
pub fn scorers(
    root: &Path,
    scenes: usize,
    quality_scenes: usize,
    quality_subset: &str,
    only_reward_quality: bool,
) -> Result<()> {
    if only_reward_quality {
        let command = format!(
            "cargo xtask scorers --only-reward-quality --quality-scenes {quality_scenes} \
             --quality-subset {quality_subset}"
        );
        return toad_eval(
            root,
            &[
                "reward-quality".into(),
                "--scenes".into(),
                quality_scenes.to_string(),
                "--subset".into(),
                quality_subset.into(),
                "--command-line".into(),
                command,
            ],
        );
    }
    toad_eval(
        root,
        &[
            "scorers".into(),
            "--scenes".into(),
            scenes.to_string(),
            "--quality-scenes".into(),
            quality_scenes.to_string(),
            "--quality-subset".into(),
            quality_subset.into(),
        ],
    )
}

/// Exact against smoothed BM⁻¹ → docs/results/inverse.md.
pub fn inverse(root: &Path, scenes: usize) -> Result<()> {
    toad_eval(
        root,
        &[
            "inverse".into(),
            "--scenes".into(),
            scenes.to_string(),
            "--command-line".into(),
            format!("cargo xtask inverse --scenes {scenes}"),
        ],
    )
}
