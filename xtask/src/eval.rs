//! `cargo xtask ablate`, `scorers` and `inverse`: run the toad-eval binary (which links
//! libtorch, so it is built here, after libtorch is provisioned, rather than inside xtask).
//!
//! With `--isa-check` the report is made a second time with libtorch's kernels capped at AVX2
//! (see isa.rs) into target/isa-check/, the two are compared cell by cell, and the report gets a
//! section saying how far a rerun on other kernels moved its figures.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// Runs `toad-eval <args>` in release mode with libtorch on the library path.
fn toad_eval(root: &Path, args: &[String], capped: bool) -> Result<()> {
    let lt = crate::libtorch::ensure(root)?;
    let machine = crate::cpu_pages::machine_description();
    let mut cmd = crate::cargo(root);
    lt.apply(&mut cmd)
        .args(["run", "--quiet", "--release", "-p", "toad-eval", "--"])
        .arg("--root")
        .arg(root)
        .args(["--machine", &machine])
        .args(args);
    if capped {
        crate::isa::capped(&mut cmd);
    }
    crate::run(&mut cmd)
}

/// Runs a report (`ablate` or `scorers` with `--scenes`) into `doc`; with `isa_check`, again
/// under the AVX2 caps, and appends the comparison.
fn report(
    root: &Path,
    command: &str,
    scenes: usize,
    extra: &[String],
    doc: &str,
    isa_check: bool,
) -> Result<()> {
    let mut args = vec![command.to_string(), "--scenes".into(), scenes.to_string()];
    args.extend_from_slice(extra);
    toad_eval(root, &args, false)?;
    if !isa_check {
        return Ok(());
    }
    let other = root
        .join("target/isa-check")
        .join(Path::new(doc).file_name().context("a report file name")?);
    let mut capped = vec!["--out".to_string(), other.display().to_string()];
    capped.extend(args);
    toad_eval(root, &capped, true)?;
    let path = root.join(doc);
    let native = std::fs::read_to_string(&path)?;
    let rerun = std::fs::read_to_string(&other)?;
    let section = compare_reports(&native, &rerun);
    std::fs::write(&path, native + &section)?;
    eprintln!("{command}: appended the AVX2-kernel comparison to {doc}");
    Ok(())
}

/// The paper's tables with the learned scorers → docs/results/ablation.{md,csv,jsonl}; with
/// `shard` (`i/n`, checked by toad-eval), that shard's records →
/// target/ablate/ablation.shard-i-of-n.{csv,jsonl}.
pub fn ablate(
    root: &Path,
    scenes: usize,
    isa_check: bool,
    shard: Option<&str>,
    subset: &str,
    planners: &[String],
) -> Result<()> {
    if shard.is_some() || subset != "test" || !planners.is_empty() {
        let mut args = vec![
            "ablate".to_string(),
            "--scenes".into(),
            scenes.to_string(),
            "--subset".into(),
            subset.into(),
        ];
        if let Some(shard) = shard {
            args.extend(["--shard".into(), shard.into()]);
        }
        for p in planners {
            args.extend(["--planner".into(), p.clone()]);
        }
        return toad_eval(root, &args, false);
    }
    report(
        root,
        "ablate",
        scenes,
        &[],
        "docs/results/ablation.md",
        isa_check,
    )?;
    // The run's cost, from the page and records just written.
    crate::ablation_cost::refresh(root)?;
    // Tab. 4's analogue: the closed-loop table, so that one command gives every table.
    closed_loop(root, CLOSED_LOOP_DEFAULT.0, CLOSED_LOOP_DEFAULT.1)
}

/// Episodes per split and their duration (s) of the closed-loop table `ablate` writes (as
/// `cargo xtask closed-loop` with no arguments).
pub const CLOSED_LOOP_DEFAULT: (usize, f64) = (27, 20.0);

/// Shards' records → docs/results/ablation.{md,csv,jsonl}.
pub fn ablate_merge(root: &Path, files: &[PathBuf]) -> Result<()> {
    let mut args = vec!["ablate-merge".to_string()];
    for f in files {
        // toad-eval runs in the workspace root: name the files absolutely.
        let path = std::path::absolute(f)
            .with_context(|| format!("resolving the shard file {}", f.display()))?;
        if !path.is_file() {
            bail!(
                "{} is not a file: pass the .jsonl (or .csv) files `cargo xtask ablate --shard \
                 i/n` wrote (under target/ablate/ by default)",
                path.display()
            );
        }
        args.push(path.display().to_string());
    }
    toad_eval(root, &args, false)?;
    crate::ablation_cost::refresh(root)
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
    isa_check: bool,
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
            false,
        );
    }
    report(
        root,
        "scorers",
        scenes,
        &[
            "--quality-scenes".into(),
            quality_scenes.to_string(),
            "--quality-subset".into(),
            quality_subset.into(),
        ],
        "docs/scorers.md",
        isa_check,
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
        false,
    )
}

/// The fixed-vocabulary preset against other K and λa → docs/results/vocabulary_settings.md.
pub fn vocabulary_settings(root: &Path, scenes: usize) -> Result<()> {
    toad_eval(
        root,
        &[
            "vocabulary-settings".into(),
            "--scenes".into(),
            scenes.to_string(),
            "--command-line".into(),
            format!("cargo xtask vocabulary-settings --scenes {scenes}"),
        ],
        false,
    )
}

/// Two-stage EPDMS with EC and the warm start → docs/results/two_stage.md.
pub fn two_stage(root: &Path, scenes: usize) -> Result<()> {
    toad_eval(
        root,
        &[
            "two-stage".into(),
            "--scenes".into(),
            scenes.to_string(),
            "--command-line".into(),
            format!("cargo xtask two-stage --scenes {scenes}"),
        ],
        false,
    )
}

/// The closed-loop table and its replays → docs/results/closed_loop.md, docs/results/closed_loop/.
pub fn closed_loop(root: &Path, episodes: usize, seconds: f64) -> Result<()> {
    toad_eval(
        root,
        &[
            "closed-loop".into(),
            "--episodes".into(),
            episodes.to_string(),
            "--seconds".into(),
            seconds.to_string(),
            "--command-line".into(),
            format!("cargo xtask closed-loop --episodes {episodes} --seconds {seconds}"),
        ],
        false,
    )
}

/// The numbers in a table cell ("+3.2 ± 1.1 ▲" → 3.2, 1.1; "12 %" → 12; "[-0.4, +2.1] *" →
/// -0.4, 2.1).
fn numbers(cell: &str) -> Vec<f64> {
    cell.split(|c: char| {
        c.is_whitespace() || matches!(c, '±' | '(' | ')' | '%' | '×' | '[' | ']' | ',')
    })
    .filter_map(|w| w.trim_start_matches('+').parse::<f64>().ok())
    .collect()
}

/// Whether a column holds a timing (which a rerun moves for other reasons than arithmetic).
fn is_timing(header: &str) -> bool {
    let h = header.to_lowercase();
    h.contains("ms") || h.contains("time") || h.contains("min")
}

/// Compares two runs of one report table by table: the largest difference of any figure that
/// is not a timing, and how many figures moved at all.
pub fn compare_reports(native: &str, rerun: &str) -> String {
    let mut compared = 0usize;
    let mut moved = 0usize;
    let mut per_table: Vec<(String, f64, usize)> = Vec::new();
    let mut heading = String::new();
    let mut header: Vec<String> = Vec::new();
    let mut mismatched = 0usize;
    for (a, b) in native.lines().zip(rerun.lines()) {
        if let Some(h) = a.strip_prefix("#") {
            heading = h.trim_start_matches('#').trim().to_string();
            header.clear();
            continue;
        }
        if !a.starts_with('|') || a.starts_with("|---") {
            continue;
        }
        let cells_a: Vec<&str> = a.trim_matches('|').split('|').collect();
        let cells_b: Vec<&str> = b.trim_matches('|').split('|').collect();
        if header.is_empty() {
            header = cells_a.iter().map(|c| c.trim().to_string()).collect();
            continue;
        }
        if cells_a.len() != cells_b.len() {
            mismatched += 1;
            continue;
        }
        for (i, (x, y)) in cells_a.iter().zip(&cells_b).enumerate() {
            if header.get(i).is_some_and(|h| is_timing(h)) {
                continue;
            }
            let (nx, ny) = (numbers(x), numbers(y));
            if nx.len() != ny.len() {
                mismatched += 1;
                continue;
            }
            for (p, q) in nx.iter().zip(&ny) {
                compared += 1;
                let d = (p - q).abs();
                if d > 0.0 {
                    moved += 1;
                }
                match per_table.iter_mut().find(|t| t.0 == heading) {
                    Some(t) => {
                        t.1 = t.1.max(d);
                        t.2 += usize::from(d > 0.0);
                    }
                    None => per_table.push((heading.clone(), d, usize::from(d > 0.0))),
                }
            }
        }
    }
    let mut out = String::new();
    let _ = writeln!(
        out,
        "\n## On other kernels\n\n\
         Generated with `--isa-check`: the report was made a second time on the same machine with \
         libtorch's kernels capped at AVX2 (`ATEN_CPU_CAPABILITY=avx2`, \
         `MKL_ENABLE_INSTRUCTIONS=AVX2`, `ONEDNN_MAX_CPU_ISA=AVX2`; what an AVX2-only CPU runs), \
         and the two were compared figure by figure (timings left out). {moved} of {compared} \
         figures moved{}; the largest change per table, in the table's own units:\n",
        if mismatched > 0 {
            format!(", and {mismatched} cells changed shape")
        } else {
            String::new()
        }
    );
    let _ = writeln!(out, "| table | figures that moved | largest change |");
    let _ = writeln!(out, "|---|---|---|");
    for (t, d, n) in &per_table {
        let _ = writeln!(out, "| {t} | {n} | {d:.3} |");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_come_out_of_formatted_cells() {
        assert_eq!(numbers(" +3.2 ± 1.1 ▲ "), vec![3.2, 1.1]);
        assert_eq!(numbers("12 %"), vec![12.0]);
        assert_eq!(numbers("9.6 (34 %)"), vec![9.6, 34.0]);
        assert!(numbers("vanilla").is_empty());
        assert_eq!(numbers(" [-0.4, +2.1] * "), vec![-0.4, 2.1]);
        assert!(numbers("—").is_empty());
    }

    #[test]
    fn the_comparison_finds_the_moved_figure_and_skips_timings() {
        let a = "# T\n| variant | score | ms / frame |\n|---|---|---|\n| x | 70.1 | 3.0 |\n| y | 60.0 | 4.0 |\n";
        let b = "# T\n| variant | score | ms / frame |\n|---|---|---|\n| x | 70.3 | 9.0 |\n| y | 60.0 | 1.0 |\n";
        let s = compare_reports(a, b);
        assert!(s.contains("1 of 2 figures moved"), "{s}");
        assert!(s.contains("| T | 1 | 0.200 |"), "{s}");
    }
}
