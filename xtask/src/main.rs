//! Project automation for toad-rs: `cargo xtask <command>` (see `cargo xtask --help`).

mod ablation_cost;
mod bench_latency;
mod cpu_pages;
mod eval;
mod fixtures;
mod flags;
mod fuzz;
mod heap_trim;
mod isa;
mod libtorch;
mod peer_report;
mod scorers;

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use clap::Parser;

use flags::{Cli, Cmd};

fn main() -> Result<()> {
    let cli = Cli::parse();
    dispatch(&workspace_root(), cli.command)
}

/// The pages `regenerate` writes, in order: each command with its defaults, so that the
/// defaults live in one place (flags.rs). `ablate` also writes the closed-loop table.
const REGENERATED: &[&str] = &[
    "ablate",
    "scorers",
    "inverse",
    "vocabulary-settings",
    "two-stage",
];

/// Runs `cargo xtask <args…>` within this process.
fn run_subcommand(root: &Path, args: &[&str]) -> Result<()> {
    let cli = Cli::try_parse_from(std::iter::once("xtask").chain(args.iter().copied()))?;
    let start = std::time::Instant::now();
    eprintln!("regenerate: cargo xtask {}", args.join(" "));
    dispatch(root, cli.command)
        .with_context(|| format!("regenerate: `cargo xtask {}` failed", args.join(" ")))?;
    eprintln!(
        "regenerate: cargo xtask {} done in {:.1} min",
        args.join(" "),
        start.elapsed().as_secs_f64() / 60.0
    );
    Ok(())
}

fn dispatch(root: &Path, command: Cmd) -> Result<()> {
    let root = root.to_path_buf();
    match command {
        Cmd::Regenerate { retrain } => {
            if retrain {
                run_subcommand(&root, &["train-scorers"])?;
            }
            for page in REGENERATED {
                run_subcommand(&root, &[page])?;
            }
            Ok(())
        }
        Cmd::Test => run_tests(&root),
        Cmd::Fuzz { target, time } => fuzz::fuzz(&root, &target, time),
        Cmd::Ablate {
            action: Some(flags::AblateAction::Merge { files }),
            ..
        } => eval::ablate_merge(&root, &files),
        Cmd::Ablate {
            action: None,
            scenes,
            isa_check,
            shard,
            subset,
            planner,
        } => eval::ablate(
            &root,
            scenes,
            isa_check,
            shard.as_deref(),
            &subset,
            &planner,
        ),
        Cmd::Scorers {
            scenes,
            isa_check,
            quality_scenes,
            quality_subset,
            only_reward_quality,
        } => eval::scorers(
            &root,
            scenes,
            quality_scenes,
            &quality_subset,
            only_reward_quality,
            isa_check,
        ),
        Cmd::Inverse { scenes } => eval::inverse(&root, scenes),
        Cmd::VocabularySettings { scenes } => eval::vocabulary_settings(&root, scenes),
        Cmd::TwoStage { scenes } => eval::two_stage(&root, scenes),
        Cmd::ClosedLoop { episodes, seconds } => eval::closed_loop(&root, episodes, seconds),
        Cmd::BenchLatency {
            quick,
            report_only,
            libraries_only,
            peer_only,
            closed_loop_only,
            heap_trim_only,
        } => {
            if heap_trim_only {
                heap_trim::heap_trim_only(&root, quick)
            } else if closed_loop_only {
                bench_latency::closed_loop_only(&root, quick)
            } else if peer_only {
                bench_latency::peer_only(&root, quick)
            } else if libraries_only {
                bench_latency::libraries_only(&root, quick)
            } else {
                bench_latency::bench_latency(&root, quick, report_only)
            }
        }
        Cmd::TrainScorers {
            scenes,
            val_scenes,
            members,
            steps,
            rounds,
            search_scenes,
            round_report_scenes,
            round_steps,
            rank_weight,
            aux_weight,
            distil,
            only,
            closing_negatives,
            experiment,
            round0_from,
            seed,
        } => scorers::train(
            &root,
            &scorers::Recipe {
                scenes,
                val_scenes,
                members,
                steps,
                rounds,
                search_scenes,
                round_report_scenes,
                round_steps,
                rank_weight,
                aux_weight,
                distil,
                only,
                closing_negatives,
                experiment,
                round0_from,
                seed,
            },
        ),
        Cmd::Fixtures { check } => fixtures::fixtures(&root, check),
        Cmd::Libtorch => {
            let lt = libtorch::ensure(&root)?;
            println!("export LIBTORCH={}", lt.root.display());
            println!("export LD_LIBRARY_PATH={}", lt.lib_dir.display());
            Ok(())
        }
    }
}

/// The workspace root: the parent of this crate's manifest directory.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives one level below the workspace root")
        .to_path_buf()
}

/// A `cargo` command run from the workspace root, with the toolchain cargo that runs us.
pub fn cargo(root: &Path) -> Command {
    let mut cmd = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    cmd.current_dir(root);
    cmd
}

/// Runs `cmd`, failing with its command line when it exits non-zero.
pub fn run(cmd: &mut Command) -> Result<()> {
    let line = format!("{cmd:?}");
    eprintln!("$ {line}");
    let status = cmd
        .status()
        .with_context(|| format!("could not start {line}"))?;
    if !status.success() {
        bail!("{line} failed with {status}");
    }
    Ok(())
}

fn run_tests(root: &Path) -> Result<()> {
    run(cargo(root).args(["fmt", "--all", "--check"]))?;
    run(cargo(root).args(["clippy", "--all-targets", "--", "-D", "warnings"]))?;
    run(cargo(root).args(["test"]))?;
    let lt = libtorch::ensure(root)?;
    // The crates that link libtorch (not default members, so the steps above skip them).
    let torch_crates = ["-p", "toad-scorer-torch", "-p", "toad-eval"];
    run(lt
        .apply(&mut cargo(root))
        .arg("clippy")
        .args(torch_crates)
        .args(["--all-targets", "--", "-D", "warnings"]))?;
    run(lt.apply(&mut cargo(root)).arg("test").args(torch_crates))?;
    // The goldens once more with the kernels of an AVX2-only CPU (see isa.rs), so that a
    // tolerance that holds only for this machine's instruction set fails here.
    isa::check_caps_take_effect(root, &lt)?;
    let mut capped = cargo(root);
    lt.apply(&mut capped)
        .args(["test", "-p", "toad-scorer-torch"]);
    for t in isa::GOLDEN_TESTS {
        capped.args(["--test", t]);
    }
    run(isa::capped(&mut capped))?;
    // The API docs build without broken or private links, for every crate.
    run(lt
        .apply(&mut cargo(root))
        .env("RUSTDOCFLAGS", "-D warnings")
        .args(["doc", "--no-deps", "--workspace", "--exclude", "xtask"]))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_regenerated_page_is_a_command_that_parses_with_its_defaults() {
        for page in REGENERATED.iter().chain(&["train-scorers"]) {
            let cli = Cli::try_parse_from(["xtask", page])
                .unwrap_or_else(|e| panic!("`cargo xtask {page}` does not parse: {e}"));
            assert!(
                !matches!(cli.command, Cmd::Regenerate { .. }),
                "{page} would recurse"
            );
        }
        let cli = Cli::try_parse_from(["xtask", "regenerate", "--retrain"]).unwrap();
        assert!(matches!(cli.command, Cmd::Regenerate { retrain: true }));
    }
}
