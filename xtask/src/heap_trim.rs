//! glibc's malloc settings, side by side: the peer bench's K = 5 grid in processes that rotate
//! between glibc's default, `MALLOC_TRIM_THRESHOLD_` alone, and it with `MALLOC_MMAP_THRESHOLD_`
//! (set for the Rust bench and its PyTorch child alike), and the section of the performance page
//! that compares them.
//!
//! glibc reads the settings once, when a process starts, so the variants cannot alternate within
//! one process as the peer bench's Rust and PyTorch calls do; whole processes rotate instead
//! (A B C, B C A, C A B), so that a drift of the machine's speed over the run weighs on each
//! alike. Besides times, each cell records the minor page faults per search call: the mechanism
//! itself, counted by the kernel, which this shared machine's noise does not move.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result};
use serde_json::Value;

use crate::bench_latency::{human, replace_section};
use crate::cpu_pages::performance_doc;
use crate::peer_report::{
    BATCHED_FRAMES, BATCHED_ITERATIONS, field, peer_head, search_calls, search_total,
};
use crate::{cargo, run};

/// Heading of the section, which `--heap-trim-only` replaces in place.
pub(crate) const HEAP_TRIM_HEADING: &str =
    "## glibc's malloc settings, side by side (MALLOC_TRIM_THRESHOLD_, MALLOC_MMAP_THRESHOLD_)";

/// The trim threshold of the variants that set it: 4 GB, more than any call frees, so glibc
/// keeps the freed top of its heap for the next call instead of handing it back to the OS.
const TRIM: &str = "4000000000";
/// The mmap threshold of the last variant: 32 MiB, glibc's largest on 64-bit Linux. Setting the
/// trim threshold alone also switches off glibc's dynamic mmap threshold, which otherwise rises
/// to the size of the largest block freed, so without it every block over 128 KiB is mapped
/// fresh (and faulted in) on each allocation again.
const MMAP: &str = "33554432";
/// The variants, as the environment each process gets (both names removed first).
const VARIANTS: [&[(&str, &str)]; 3] = [
    &[],
    &[("MALLOC_TRIM_THRESHOLD_", TRIM)],
    &[
        ("MALLOC_TRIM_THRESHOLD_", TRIM),
        ("MALLOC_MMAP_THRESHOLD_", MMAP),
    ],
];
/// The names the bench records (its summary's `malloc_env`), in this order.
const NAMES: [&str; 2] = ["MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_"];
/// The settings docs/scorer-contract.md advises (both thresholds; what
/// `toad_scorer_torch::MallocSettings::KEEP_FREED` sets in-process), under which
/// `bench-latency` runs its other TorchScript benches: the figures a planner that follows the
/// contract gets. This stage compares them with glibc's default.
pub(crate) const RECOMMENDED: &[(&str, &str)] = VARIANTS[2];
/// Rounds of the rotation (each runs every variant once) of a full run, and of `--quick`.
const ROUNDS: usize = 3;
const QUICK_ROUNDS: usize = 1;
/// Seconds per grid cell in each process (the peer bench's `TOAD_PEER_BUDGET_S`).
const BUDGET_S: &str = "5";
const QUICK_BUDGET_S: &str = "1";
/// The heads compared (a head this CPU cannot run is skipped by the bench) and the grid's K.
const HEADS: &str =
    "small,drivor,drivor_folded,drivor_packed,drivor_bf16,drivor_bf16_packed,drivor_int8";
const ITERATIONS: &str = "5";
/// The target of "Where the time goes": a search call within this factor of its module time.
const MODULE_TARGET: f64 = 1.01;

/// Where the processes' summaries go: one JSON file per process, named by its place.
fn summary_dir(root: &Path) -> PathBuf {
    root.join("target/criterion/heap-trim")
}

/// The variants (indices into [`VARIANTS`]) in the order the processes run: the rotation A B C,
/// B C A, C A B, A B C, …
fn schedule(rounds: usize) -> Vec<usize> {
    let n = VARIANTS.len();
    (0..rounds)
        .flat_map(|r| (0..n).map(move |i| (r + i) % n))
        .collect()
}

/// A variant's name on the page: the settings it makes, or glibc's default.
fn label(env: &[(&str, &str)]) -> String {
    settings_text(env.iter().copied()).unwrap_or_else(|| "glibc's default".into())
}

/// Malloc settings as the page writes them (`` `NAME=value` ``, joined by "and"); `None` for
/// none set.
pub(crate) fn settings_text<'a>(set: impl Iterator<Item = (&'a str, &'a str)>) -> Option<String> {
    let parts: Vec<String> = set.map(|(k, v)| format!("`{k}={v}`")).collect();
    (!parts.is_empty()).then(|| parts.join(" and "))
}

/// `cmd` with exactly the malloc settings `env` (a bench's PyTorch child inherits them), none
/// inherited from the caller's environment.
pub(crate) fn with_malloc_settings<'a>(
    cmd: &'a mut Command,
    env: &[(&str, &str)],
) -> &'a mut Command {
    // glibc's tunables can set the same thresholds; no process should inherit them.
    cmd.env_remove("GLIBC_TUNABLES");
    for name in NAMES {
        cmd.env_remove(name);
    }
    for (name, value) in env {
        cmd.env(name, value);
    }
    cmd
}

/// The malloc settings a bench recorded (`malloc_env`: each name with its value or null) as
/// the page writes them; results from before the benches recorded them ran with glibc's
/// default.
pub(crate) fn recorded_settings(malloc_env: &Value) -> String {
    settings_text(
        NAMES
            .iter()
            .filter_map(|&name| Some((name, malloc_env[name].as_str()?))),
    )
    .unwrap_or_else(|| "glibc's default malloc settings".into())
}

/// Runs the rotating processes, each writing its summary to [`summary_dir`].
pub(crate) fn run_processes(root: &Path, quick: bool) -> Result<()> {
    let lt = crate::libtorch::ensure(root)?;
    let python = crate::fixtures::venv(root)?;
    let dir = summary_dir(root);
    // Summaries of an earlier run, perhaps with more rounds, would mix into this one's.
    if dir.exists() {
        fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    fs::create_dir_all(&dir)?;
    let (rounds, budget) = if quick {
        (QUICK_ROUNDS, QUICK_BUDGET_S)
    } else {
        (ROUNDS, BUDGET_S)
    };
    let order = schedule(rounds);
    for (place, &variant) in order.iter().enumerate() {
        let mut cmd = cargo(root);
        lt.apply(&mut cmd)
            .args(["bench", "-p", "toad-scorer-torch", "--bench", "peer"])
            .env("TOAD_PEER_PYTHON", &python)
            .env("TOAD_PEER_SUMMARY", dir.join(format!("{place}.json")))
            .env("TOAD_PEER_HEADS", HEADS)
            .env("TOAD_PEER_ITERATIONS", ITERATIONS)
            .env("TOAD_PEER_GRID_ONLY", "1")
            .env("TOAD_PEER_BUDGET_S", budget);
        with_malloc_settings(&mut cmd, VARIANTS[variant]);
        eprintln!(
            "malloc settings: process {} of {} ({})",
            place + 1,
            order.len(),
            label(VARIANTS[variant])
        );
        run(&mut cmd)?;
    }
    Ok(())
}

/// The summaries of the last run, in the order they ran.
fn read_summaries(root: &Path) -> Result<Vec<Value>> {
    let dir = summary_dir(root);
    let mut files: Vec<(usize, PathBuf)> = fs::read_dir(&dir)
        .with_context(|| {
            format!(
                "no {} (run `cargo xtask bench-latency --heap-trim-only`)",
                dir.display()
            )
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|p| {
            let place = p.file_stem()?.to_str()?.parse().ok()?;
            Some((place, p))
        })
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|(_, p)| {
            let text = fs::read_to_string(&p)?;
            serde_json::from_str(&text).with_context(|| format!("malformed {}", p.display()))
        })
        .collect()
}

/// Runs the comparison and rewrites only its section of this CPU kind's page.
pub fn heap_trim_only(root: &Path, quick: bool) -> Result<()> {
    run_processes(root, quick)?;
    let path = performance_doc(root);
    let doc = fs::read_to_string(&path).with_context(|| {
        format!(
            "no {} (run `cargo xtask bench-latency` once)",
            path.display()
        )
    })?;
    let section = section(&read_summaries(root)?)?;
    fs::write(&path, replace_section(&doc, HEAP_TRIM_HEADING, &section))?;
    println!("wrote {}", path.display());
    Ok(())
}

/// The section from the last run's summaries, for the full report.
pub(crate) fn section_of_last_run(root: &Path) -> Result<String> {
    section(&read_summaries(root)?)
}

/// The median (of an even count, the mean of the middle two).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n.is_multiple_of(2) {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    } else {
        v[n / 2]
    }
}

/// One (head, B) cell's figures in every process of one variant.
#[derive(Default)]
struct Across {
    rust: Vec<f64>,
    module: Vec<f64>,
    pytorch: Vec<f64>,
    /// Minor page faults per search call, each process's median (where it counted them).
    rust_faults: Vec<f64>,
    pytorch_faults: Vec<f64>,
    /// Share of the roofline at B × 64 rows (the batched target's measure), where the process
    /// sampled a roofline and counted the head's FLOPs.
    share: Vec<f64>,
}

impl Across {
    fn add(&mut self, summary: &Value, cell: &Value) -> Result<()> {
        let (rust, frames) = (field(cell, "rust_s")?, field(cell, "frames")?);
        self.rust.push(rust);
        self.module.push(field(cell, "rust_in_module_s")?);
        self.pytorch.push(field(cell, "pytorch_s")?);
        self.rust_faults.extend(cell["rust_minor_faults"].as_f64());
        self.pytorch_faults
            .extend(cell["pytorch_minor_faults"].as_f64());
        let head = cell["head"].as_str().unwrap_or_default();
        // The head's FLOPs per call have the keys of the calls timed alone (head, frames,
        // trajectories), so the batched target's sum of the search's calls reads them as is.
        let head_flops = summary["head_flops"]
            .as_array()
            .map_or(&[][..], Vec::as_slice);
        if let (Some(pair), Some(rate)) = (
            search_calls(head_flops, head, frames),
            cell["roofline"]["gflops"].as_f64(),
        ) {
            let flops = search_total(pair, field(cell, "iterations")?, "flops")?;
            self.share.push(flops / rust * 1e-9 / rate);
        }
        Ok(())
    }

    fn module_ratios(&self) -> Vec<f64> {
        self.rust
            .iter()
            .zip(&self.module)
            .map(|(r, m)| r / m)
            .collect()
    }

    /// Call / module time over the processes, as "median (least–largest)".
    fn module_ratio(&self) -> String {
        let (mid, least, largest) = spread(self.module_ratios());
        format!("{mid:.3} ({least:.3}–{largest:.3})")
    }

    fn meets_module_target(&self) -> bool {
        median(self.module_ratios()) <= MODULE_TARGET
    }
}

/// Page faults over the processes, as "median (least–largest)", or a dash where none counted.
fn faults_text(v: &[f64]) -> String {
    if v.is_empty() {
        return "—".into();
    }
    let (mid, least, largest) = spread(v.to_vec());
    format!("{mid:.0} ({least:.0}–{largest:.0})")
}

/// The median, least and largest of the processes' figures `v` (not empty).
fn spread(v: Vec<f64>) -> (f64, f64, f64) {
    let (least, largest) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    (median(v), least, largest)
}

/// The variant a summary ran under: the index in [`VARIANTS`] whose settings match the
/// `malloc_env` it recorded.
fn variant_of(summary: &Value) -> Result<usize> {
    let env = &summary["malloc_env"];
    VARIANTS
        .iter()
        .position(|variant| {
            NAMES.iter().all(|name| {
                let wanted = variant.iter().find(|(k, _)| k == name).map(|(_, v)| *v);
                env[name].as_str() == wanted
            })
        })
        .with_context(|| format!("a summary of malloc settings {env} that no variant makes"))
}

/// The section: per head, B and variant, the medians over the variant's processes.
fn section(summaries: &[Value]) -> Result<String> {
    // (head, frames) in the order the bench ran them, and each variant's figures.
    let mut keys: Vec<(String, f64)> = Vec::new();
    let mut figures: Vec<Vec<Across>> = (0..VARIANTS.len()).map(|_| Vec::new()).collect();
    let mut processes = vec![0usize; VARIANTS.len()];
    let mut skipped: Vec<String> = Vec::new();
    for summary in summaries {
        let v = variant_of(summary)?;
        processes[v] += 1;
        for cell in summary["cells"]
            .as_array()
            .context("heap-trim summary without cells")?
        {
            let head = cell["head"]
                .as_str()
                .context("cell without head")?
                .to_string();
            let key = (head, field(cell, "frames")?);
            let i = match keys.iter().position(|k| *k == key) {
                Some(i) => i,
                None => {
                    keys.push(key);
                    for f in &mut figures {
                        f.push(Across::default());
                    }
                    keys.len() - 1
                }
            };
            figures[v][i].add(summary, cell)?;
        }
        for skip in summary["skipped"].as_array().into_iter().flatten() {
            let head = skip["head"].as_str().unwrap_or_default().to_string();
            if !skipped.contains(&head) {
                skipped.push(head);
            }
        }
    }
    anyhow::ensure!(
        processes.iter().all(|&n| n > 0),
        "the malloc-settings run needs processes of every variant ({processes:?} of {}): run \
         `cargo xtask bench-latency --heap-trim-only` again",
        VARIANTS.len()
    );
    let labels: Vec<String> = VARIANTS.iter().map(|v| label(v)).collect();
    let mut s = format!(
        "{HEAP_TRIM_HEADING}\n\n\
         glibc's malloc hands the freed top of its heap back to the OS past a threshold, and \
         serves blocks over another threshold by fresh mappings; either way the pages are faulted \
         in again when next used (docs/scorer-contract.md, \"Memory between calls\"). Both \
         thresholds rise by default as large blocks are freed, and setting either one in the \
         environment switches that rise off. Here the side-by-side grid of the section above \
         (K = {ITERATIONS}, the Rust search and the PyTorch loop alternating within each \
         process) runs under three settings, set for the Rust bench and its PyTorch child alike, \
         in processes that rotate between them ({counts}); glibc reads the settings once per \
         process, so they cannot alternate within one. Each figure is the median over a \
         variant's processes of each process's median (least and largest process in \
         parentheses where given). Page faults are the minor faults per search call, counted by \
         the kernel (the Rust process's from /proc/self/stat, the PyTorch process's from \
         getrusage): the mechanism itself, which this machine's noise does not move.\n\n\
         | head | B | setting | Rust search | vs default | call / module time | page faults per Rust search | PyTorch loop | vs default | page faults per PyTorch search |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
        counts = labels
            .iter()
            .zip(&processes)
            .map(|(l, n)| format!("{n} with {l}"))
            .collect::<Vec<_>>()
            .join(", "),
    );
    let mut meets = vec![0usize; VARIANTS.len()];
    let mut shares = String::new();
    for (i, (head, frames)) in keys.iter().enumerate() {
        let base = &figures[0][i];
        if base.rust.is_empty() {
            continue;
        }
        let what = peer_head(head).0;
        let (rust_base, torch_base) = (median(base.rust.clone()), median(base.pytorch.clone()));
        let mut share_row = format!("| {what} |");
        for (v, label) in labels.iter().enumerate() {
            let f = &figures[v][i];
            if f.rust.is_empty() {
                continue;
            }
            let (rust, torch) = (median(f.rust.clone()), median(f.pytorch.clone()));
            writeln!(
                s,
                "| {what} | {frames} | {label} | {} | {:.3} | {} | {} | {} | {:.3} | {} |",
                human(rust * 1e9),
                rust / rust_base,
                f.module_ratio(),
                faults_text(&f.rust_faults),
                human(torch * 1e9),
                torch / torch_base,
                faults_text(&f.pytorch_faults),
            )?;
            meets[v] += usize::from(f.meets_module_target());
            if f.share.is_empty() {
                share_row.push_str(" — |");
            } else {
                write!(share_row, " {:.0} % |", 100.0 * median(f.share.clone()))?;
            }
        }
        if *frames == BATCHED_FRAMES && head.starts_with("drivor") && !base.share.is_empty() {
            shares.push_str(&share_row);
            shares.push('\n');
        }
    }
    let met = labels
        .iter()
        .zip(&meets)
        .map(|(l, n)| format!("{n} with {l}"))
        .collect::<Vec<_>>()
        .join(", ");
    writeln!(
        s,
        "\nCall ≤ {MODULE_TARGET} × module time (the target of \"Where the time goes\"), by the \
         median over processes, in cells out of {}: {met}.\n",
        keys.len()
    )?;
    if !shares.is_empty() {
        writeln!(
            s,
            "The batched target's measure under each setting (K = {BATCHED_ITERATIONS}, B = \
             {BATCHED_FRAMES}: the FLOPs of the search's scorer calls over the whole Rust call, \
             against the roofline sampled beside it in the same process; those products allocate \
             their results under the same setting, so a setting that slows them lowers the \
             roofline too, and a share can pass 100 %):\n\n\
             | head | {} |\n|---|{}\n{shares}",
            labels.join(" | "),
            "---|".repeat(labels.len()),
        )?;
    }
    for head in skipped {
        writeln!(
            s,
            "Not run: {} (`{head}.pt`) does not load on this CPU.\n",
            peer_head(&head).0
        )?;
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A summary of one process under `variant` with one cell (the folded head at B = 16).
    fn summary(variant: usize, rust: f64, module: f64, pytorch: f64, faults: f64) -> Value {
        let env: serde_json::Map<String, Value> = NAMES
            .iter()
            .map(|name| {
                let value = VARIANTS[variant]
                    .iter()
                    .find(|(k, _)| k == name)
                    .map(|(_, v)| *v);
                (name.to_string(), json!(value))
            })
            .collect();
        json!({
            "malloc_env": env,
            "cells": [
                {"head": "drivor_folded", "iterations": 5, "frames": 16, "rust_s": rust,
                 "rust_in_module_s": module, "pytorch_s": pytorch,
                 "rust_minor_faults": faults, "pytorch_minor_faults": 2.0 * faults,
                 "roofline": {"dtype": "float32", "gflops": 100.0}},
            ],
            "head_flops": [
                {"head": "drivor_folded", "frames": 16, "trajectories": 64, "flops": 10e9},
                {"head": "drivor_folded", "frames": 16, "trajectories": 2, "flops": 0.5e9},
            ],
            "skipped": [{"head": "drivor_bf16", "reason": "no AVX-512"}],
        })
    }

    #[test]
    fn the_schedule_rotates_through_every_variant_each_round() {
        assert_eq!(schedule(3), [0, 1, 2, 1, 2, 0, 2, 0, 1]);
        for v in 0..VARIANTS.len() {
            assert_eq!(schedule(2).iter().filter(|&&x| x == v).count(), 2);
        }
    }

    #[test]
    fn a_summary_is_told_apart_by_the_settings_it_recorded() {
        for v in 0..VARIANTS.len() {
            assert_eq!(variant_of(&summary(v, 1.0, 1.0, 1.0, 0.0)).unwrap(), v);
        }
        let mut odd = summary(0, 1.0, 1.0, 1.0, 0.0);
        odd["malloc_env"]["MALLOC_MMAP_THRESHOLD_"] = json!("65536");
        let err = variant_of(&odd).unwrap_err().to_string();
        assert!(err.contains("no variant makes"), "{err}");
    }

    #[test]
    fn the_section_compares_each_setting_with_the_default_over_processes() {
        let summaries = [
            summary(0, 0.60, 0.58, 0.62, 11000.0),
            summary(1, 0.90, 0.899, 0.80, 35000.0),
            summary(2, 0.55, 0.549, 0.60, 0.0),
            summary(1, 0.94, 0.93, 0.84, 36000.0),
            summary(2, 0.57, 0.566, 0.61, 0.0),
            summary(0, 0.64, 0.60, 0.66, 0.0),
        ];
        let s = section(&summaries).unwrap();
        assert!(s.contains("(2 with glibc's default, 2 with `MALLOC_TRIM_THRESHOLD_=4000000000`, 2 with `MALLOC_TRIM_THRESHOLD_=4000000000` and `MALLOC_MMAP_THRESHOLD_=33554432`)"), "{s}");
        // Default: medians of two are the mean of the two. Call / module 0.60 / 0.58 = 1.034,
        // 0.64 / 0.60 = 1.067; faults 11000 and 0.
        assert!(
            s.contains("| DrivoR-size head, folded, float32 | 16 | glibc's default | 620.000 ms | 1.000 | 1.051 (1.034–1.067) | 5500 (0–11000) | 640.000 ms | 1.000 | 11000 (0–22000) |"),
            "{s}"
        );
        // Trim alone: 0.92 s against 0.62 s (1.484); PyTorch 0.82 against 0.64 (1.281).
        assert!(
            s.contains("| `MALLOC_TRIM_THRESHOLD_=4000000000` | 920.000 ms | 1.484 |"),
            "{s}"
        );
        assert!(
            s.contains("| 35500 (35000–36000) | 820.000 ms | 1.281 |"),
            "{s}"
        );
        // Both: 0.56 s (0.903), call / module 1.002 and 1.007, no faults.
        assert!(
            s.contains("`MALLOC_MMAP_THRESHOLD_=33554432` | 560.000 ms | 0.903 | 1.004 (1.002–1.007) | 0 (0–0) | 605.000 ms | 0.945 | 0 (0–0) |"),
            "{s}"
        );
        assert!(
            s.contains("in cells out of 1: 0 with glibc's default, 1 with `MALLOC_TRIM_THRESHOLD_=4000000000`, 1 with"),
            "{s}"
        );
        // Share per process: (5 × 10 + 0.5) GFLOP over the call at 100 GFLOP/s: 84.2 % and
        // 78.9 % (82 %); trim alone 56.1 % and 53.7 % (55 %); both 91.8 % and 88.6 % (90 %).
        assert!(
            s.contains("| DrivoR-size head, folded, float32 | 82 % | 55 % | 90 % |"),
            "{s}"
        );
        assert!(
            s.contains("Not run: DrivoR-size head, bfloat16 network"),
            "{s}"
        );
    }

    #[test]
    fn a_process_gets_exactly_the_settings_asked_for() {
        let mut cmd = Command::new("true");
        cmd.env("MALLOC_TRIM_THRESHOLD_", "1")
            .env("GLIBC_TUNABLES", "x");
        with_malloc_settings(&mut cmd, RECOMMENDED);
        let envs: Vec<(String, Option<String>)> = cmd
            .get_envs()
            .map(|(k, v)| {
                let text = |s: &std::ffi::OsStr| s.to_string_lossy().into_owned();
                (text(k), v.map(text))
            })
            .collect();
        for (name, value) in [
            ("MALLOC_TRIM_THRESHOLD_", Some(TRIM)),
            ("MALLOC_MMAP_THRESHOLD_", Some(MMAP)),
            ("GLIBC_TUNABLES", None),
        ] {
            let got = envs
                .iter()
                .find(|(k, _)| k == name)
                .map(|(_, v)| v.as_deref());
            assert_eq!(got, Some(value), "{name} in {envs:?}");
        }
        with_malloc_settings(&mut cmd, VARIANTS[0]);
        assert!(
            cmd.get_envs()
                .filter(|(k, _)| NAMES.iter().any(|n| k == n))
                .all(|(_, v)| v.is_none()),
            "glibc's default removes both"
        );
    }

    #[test]
    fn recorded_settings_read_as_the_page_writes_them() {
        assert_eq!(
            recorded_settings(&Value::Null),
            "glibc's default malloc settings"
        );
        let unset = json!({"MALLOC_TRIM_THRESHOLD_": null, "MALLOC_MMAP_THRESHOLD_": null});
        assert_eq!(recorded_settings(&unset), "glibc's default malloc settings");
        let both = json!({"MALLOC_TRIM_THRESHOLD_": TRIM, "MALLOC_MMAP_THRESHOLD_": MMAP});
        assert_eq!(
            recorded_settings(&both),
            "`MALLOC_TRIM_THRESHOLD_=4000000000` and `MALLOC_MMAP_THRESHOLD_=33554432`"
        );
    }

    #[test]
    fn a_run_without_every_variant_is_refused() {
        let err = section(&[summary(0, 0.6, 0.58, 0.62, 0.0)]).unwrap_err();
        assert!(
            err.to_string().contains("needs processes of every variant"),
            "{err}"
        );
    }
}
