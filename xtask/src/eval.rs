//! `cargo xtask ablate` and `cargo xtask scorers`: run the toad-eval binary (which links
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

/// Ranking quality and calibration of both learned scorers → docs/scorers.md.
pub fn scorers(root: &Path, scenes: usize) -> Result<()> {
    toad_eval(
        root,
        &["scorers".into(), "--scenes".into(), scenes.to_string()],
    )
}
