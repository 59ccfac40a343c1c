//! `cargo xtask fuzz <target> --time <s>`: the coverage-guided fuzz targets of `fuzz/` (cargo-fuzz
//! and libFuzzer on the nightly toolchain, both installed on first use), seeded with the
//! project's own inputs, and docs/fuzzing.md regenerated from every target's last run.
//!
//! The stable, bounded versions of the same harnesses run in `cargo xtask test` (toad-fuzz's
//! tests/seeded.rs and toad-scorer-torch's tests/fuzz.rs).

use std::fmt::Write as _;
use std::fs;
use std::path::Path;
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use toad_sim::{Benchmark, Split};

use crate::{cargo, cpu_pages::machine_description, run};

/// The targets, what each one feeds, and where its seed corpus comes from.
pub const TARGETS: [(&str, &str); 3] = [
    (
        "scene",
        "`Scene::from_bytes`, perception and scoring (seeds: generated scenes of both splits)",
    ),
    (
        "optimize",
        "`optimize` and `optimize_frames` with drawn problems, configurations and scorer behaviours",
    ),
    (
        "torchscript",
        "the TorchScript loader and a scoring call (seeds: every module of fixtures/scorers)",
    ),
];

/// What earlier runs found, and how it was fixed (the table below shows only each target's last
/// run).
const EARLIER_FINDINGS: &[&str] = &[
    "2026-12-16, scene: a scene whose ego yaw rate was finite in f64 (−2e57) passed \
     `Scene::validate`, and its observation's float32 ego token became −∞. Scenes now bound \
     accelerations and yaw rates (100), headings and steering angles (1e4 rad) and the \
     perception-noise scale (100); regression test in toad-sim's tests/scenes.rs.",
    "2026-12-16, optimize: a case with M in the thousands and no deadline took more than 10 s \
     under the sanitizer (legitimate work, K·M rollouts); the harness now sets a deadline \
     whenever K > 12 or M > 48.",
    "2026-12-16, optimize (second run): with M = 44 702 and every J tied, one refit took 0.5 s \
     (1 s under the sanitizer): toad-cem's elite ranking counted ranks among all tied \
     candidates, quadratic in M. Above 256 candidates it now selects in O(M) (the same order, \
     tested against a full sort on large tied and non-finite populations); the case takes 13 ms.",
    "2026-12-16, torchscript: a mutated module declaring a 31 GB tensor made the sanitizer's \
     allocator abort inside libtorch's loader. Without the sanitizer libtorch throws \
     std::bad_alloc and `load_bytes` returns `Corrupt` (15 ms, 288 MB peak RSS, checked by \
     hand); the target now runs with allocator_may_return_null=1 and no libFuzzer malloc limit, \
     so that it sees what production sees (the 4 GiB RSS limit stays).",
];

/// Runs `target` for `seconds` and regenerates docs/fuzzing.md.
pub fn fuzz(root: &Path, target: &str, seconds: u64) -> Result<()> {
    if !TARGETS.iter().any(|(t, _)| *t == target) {
        bail!(
            "unknown fuzz target {target:?}; the targets are {}",
            TARGETS.map(|(t, _)| t).join(", ")
        );
    }
    ensure_tools(root)?;
    let corpus = root.join("target/fuzz/corpus").join(target);
    fs::create_dir_all(&corpus)?;
    seed_corpus(root, target, &corpus)?;
    let artifacts = root.join("target/fuzz/artifacts").join(target);
    fs::create_dir_all(&artifacts)?;

    let mut cmd = Command::new("cargo");
    cmd.current_dir(root)
        .env_remove("RUSTUP_TOOLCHAIN")
        .env_remove("CARGO")
        .args(["+nightly", "fuzz", "run", "--fuzz-dir", "fuzz", target])
        .args(if target == "torchscript" {
            &["--features", "torch"][..]
        } else {
            &[]
        })
        .arg(&corpus)
        .arg(format!(
            "--target-dir={}",
            root.join("target/fuzz/build").display()
        ))
        .args([
            "--",
            &format!("-max_total_time={seconds}"),
            &format!("-artifact_prefix={}/", artifacts.display()),
            // Hangs and memory blow-ups are findings too.
            "-timeout=10",
            "-rss_limit_mb=4096",
            "-print_final_stats=1",
        ]);
    if target == "torchscript" {
        crate::libtorch::ensure(root)?.apply(&mut cmd);
        // LeakSanitizer reports a few hundred bytes per input, allocated through tch's
        // `CModule::method_is` (argument IValues) and inside libtorch's allocator, and stops at
        // the first input. Off for this target; -rss_limit_mb still catches memory that grows.
        // A module may declare a tensor far larger than memory: libtorch's loader then throws
        // std::bad_alloc, which the loader reports as a corrupt module. The sanitizer's allocator
        // aborts instead unless it may return null, and libFuzzer's malloc limit (the RSS limit
        // by default) would stop at the request itself: let both behave as production does.
        cmd.args(["-detect_leaks=0", "-malloc_limit_mb=1048576"])
            .env(
                "ASAN_OPTIONS",
                "detect_leaks=0:detect_odr_violation=0:allocator_may_return_null=1",
            );
    }
    eprintln!("$ {cmd:?}");
    let output = cmd
        .stdin(Stdio::null())
        .output()
        .context("could not start cargo fuzz")?;
    let log = String::from_utf8_lossy(&output.stderr).into_owned();
    fs::write(root.join(format!("target/fuzz/{target}.log")), &log)?;
    let runs = final_stat(&log, "stat::number_of_executed_units:").unwrap_or(0);
    let crashes = fs::read_dir(&artifacts)?.count();
    let summary = serde_json::json!({
        "target": target,
        "seconds": seconds,
        "runs": runs,
        "findings": crashes,
        "exit": output.status.code(),
        "machine": machine_description(),
        "date": date(),
    });
    fs::write(
        root.join(format!("target/fuzz/{target}.json")),
        serde_json::to_string_pretty(&summary)?,
    )?;
    report(root)?;
    if !output.status.success() || crashes > 0 {
        bail!(
            "the {target} fuzzer found {crashes} input(s) that break a law (in {}); see target/fuzz/{target}.log",
            artifacts.display()
        );
    }
    println!("{target}: {runs} inputs in {seconds} s, nothing found");
    Ok(())
}

/// Installs the nightly toolchain and cargo-fuzz when missing.
fn ensure_tools(root: &Path) -> Result<()> {
    let succeeds = |cmd: &mut Command| {
        cmd.stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if !succeeds(Command::new("rustup").args(["run", "nightly", "rustc", "--version"])) {
        run(Command::new("rustup").args([
            "toolchain",
            "install",
            "nightly",
            "--profile",
            "minimal",
        ]))?;
    }
    if !succeeds(
        Command::new("cargo")
            .args(["+nightly", "fuzz", "--version"])
            .env_remove("RUSTUP_TOOLCHAIN"),
    ) {
        run(cargo(root).args(["install", "cargo-fuzz", "--locked"]))?;
    }
    Ok(())
}

/// Writes the project's own inputs for `target` into its corpus (once).
fn seed_corpus(root: &Path, target: &str, corpus: &Path) -> Result<()> {
    if fs::read_dir(corpus)?.next().is_some() {
        return Ok(());
    }
    match target {
        "scene" => {
            for split in [Split::Navtest, Split::Navhard] {
                for (i, scene) in Benchmark::new(split, 7, 2026)
                    .generate_all()?
                    .iter()
                    .enumerate()
                {
                    fs::write(corpus.join(format!("{split:?}-{i}")), scene.to_bytes()?)?;
                }
            }
        }
        "torchscript" => {
            for dir in ["fixtures/scorers", "fixtures/scorers/bad"] {
                for entry in fs::read_dir(root.join(dir))? {
                    let path = entry?.path();
                    if path.extension().is_some_and(|e| e == "pt") {
                        let name = path.file_name().context("a file name")?;
                        fs::copy(&path, corpus.join(name))?;
                    }
                }
            }
        }
        _ => {}
    }
    Ok(())
}

/// The value of libFuzzer's `-print_final_stats` line `name value`.
fn final_stat(log: &str, name: &str) -> Option<u64> {
    log.lines()
        .rev()
        .find_map(|l| l.strip_prefix(name))
        .and_then(|v| v.trim().parse().ok())
}

fn date() -> String {
    Command::new("date")
        .arg("+%Y-%m-%d")
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_default()
}

/// docs/fuzzing.md from the summaries of the last run of each target.
fn report(root: &Path) -> Result<()> {
    let mut table = String::new();
    writeln!(
        table,
        "| target | what it feeds | run | inputs executed | findings | machine |"
    )?;
    writeln!(table, "|---|---|---|---|---|---|")?;
    for (target, what) in TARGETS {
        let path = root.join(format!("target/fuzz/{target}.json"));
        let Ok(text) = fs::read_to_string(&path) else {
            writeln!(table, "| {target} | {what} | not run yet | — | — | — |")?;
            continue;
        };
        let s: serde_json::Value = serde_json::from_str(&text)?;
        writeln!(
            table,
            "| {target} | {what} | {} s on {} | {} | {} | {} |",
            s["seconds"],
            s["date"].as_str().unwrap_or("?"),
            s["runs"],
            s["findings"],
            s["machine"].as_str().unwrap_or("?")
        )?;
    }
    let earlier: String = EARLIER_FINDINGS
        .iter()
        .map(|f| format!("- {f}\n"))
        .collect();
    let doc = format!(
        "# Fuzzing\n\n\
         Generated by `cargo xtask fuzz <target> --time <seconds>` (cargo-fuzz with libFuzzer on the\n\
         nightly toolchain; both are installed on first use); do not edit by hand. Each row is the\n\
         last run of that target on this checkout's machine.\n\n\
         A finding is an input that makes a harness panic, hang for more than 10 s or use more than\n\
         4 GiB: the harnesses (crates/toad-fuzz) accept any result or typed error, and check the\n\
         optimiser's laws on every outcome (finite poses and controls; τ_mean only when it beat\n\
         τ_base; τ_base whenever the scorer failed). Findings are written to target/fuzz/artifacts/.\n\
         LeakSanitizer is off for the torchscript target: it reports a few hundred bytes per input\n\
         allocated through tch's `CModule::method_is` (its argument IValues) and inside libtorch's\n\
         allocator, outside this project's code, and stops at the first input; the 4 GiB RSS limit\n\
         still catches memory that grows with the inputs.\n\n\
         {table}\n\
         Found by earlier runs and fixed:\n\n{earlier}\n\
         The same harnesses run bounded and seeded on stable in `cargo xtask test`: toad-fuzz's\n\
         tests/seeded.rs (600 mutated scene files, 4 000 drawn optimiser cases; `TOAD_FUZZ_SCALE=n`\n\
         multiplies them) and toad-scorer-torch's tests/fuzz.rs (about 700 mutated module files).\n"
    );
    fs::write(root.join("docs/fuzzing.md"), doc)?;
    println!("wrote docs/fuzzing.md");
    Ok(())
}
