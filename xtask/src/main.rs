//! Project automation for toad-rs: `cargo xtask <command>` (see `cargo xtask --help`).

mod bench_latency;
mod eval;
mod fixtures;
mod fuzz;
mod isa;
mod libtorch;
mod scorers;

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "cargo xtask", about = "toad-rs project automation")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Runs every check CI runs: rustfmt, clippy -D warnings, all tests (the golden tests a second
    /// time with libtorch's kernels capped at AVX2), the API docs. Writes only under target/
    /// (libtorch is installed there on first use unless LIBTORCH points at one); about 12 minutes
    /// on a fresh 2-core machine.
    Test,
    /// Runs the paper's tables on the synthetic benchmark with the learned scorers and writes
    /// docs/results/ablation.md (libtorch is installed under target/ on first use); about 26
    /// minutes at 140 test scenes per split on 2 cores (twice that with --isa-check).
    Ablate {
        /// Test scenes per split.
        #[arg(long, default_value_t = 140)]
        scenes: usize,
        /// Run it again with libtorch's kernels capped at AVX2 and append how far the figures
        /// moved (doubles the time).
        #[arg(long)]
        isa_check: bool,
    },
    /// Measures ranking quality and calibration of the learned scorers and places them on the
    /// reward-quality curve (synthetic rewards of known error: ρ on own-search samples against
    /// TOAD's gain); writes docs/scorers.md and docs/results/reward_quality.{md,svg,png}. The
    /// curve alone (--only-reward-quality, 120 val scenes per split, learned scorers that load)
    /// takes about 10 minutes on 2 cores.
    Scorers {
        /// Test scenes per split.
        #[arg(long, default_value_t = 200)]
        scenes: usize,
        /// Run it again with libtorch's kernels capped at AVX2 and append how far the scorer
        /// tables moved (the reward-quality curve is not rerun).
        #[arg(long)]
        isa_check: bool,
        /// Scenes per split of the reward-quality curve.
        #[arg(long, default_value_t = 120)]
        quality_scenes: usize,
        /// Subset of the reward-quality scenes.
        #[arg(long, default_value = "val", value_parser = ["train", "val", "test"])]
        quality_subset: String,
        /// Only the reward-quality curve (synthetic rewards and the learned scorers that load):
        /// writes docs/results/reward_quality.{md,svg,png}, leaves docs/scorers.md alone.
        #[arg(long)]
        only_reward_quality: bool,
    },
    /// Measures TOAD's BM⁻¹ choice: exact against smoothed (jerk weights 0.1, 0.3, 1, 3) for the
    /// imitation, single and vocabulary planners on val scenes of both splits, with the noisy
    /// oracle (σ = 0.05) and the generalising scorer (when it loads) as rewards; writes
    /// docs/results/inverse.md. With the oracle only, about 15 minutes on 2 cores at the default
    /// 100 scenes per split (the vocabulary planner's K = 100 searches dominate).
    Inverse {
        /// Validation scenes per split.
        #[arg(long, default_value_t = 100)]
        scenes: usize,
    },
    /// Runs the latency benchmarks (criterion: the search, the deadline grid quiet and under load,
    /// toad-sim's scoring, the TorchScript heads, the lockstep frames) and regenerates
    /// docs/performance.md from target/criterion; about 18 minutes on 2 cores (the machine
    /// should be otherwise idle).
    BenchLatency {
        /// Shorter measurement (noisier figures).
        #[arg(long)]
        quick: bool,
        /// Only regenerate docs/performance.md from the last results.
        #[arg(long)]
        report_only: bool,
        /// Run only the library-choice benches (solvers, polygon index; about 1 minute) and
        /// rewrite only their section of docs/performance.md.
        #[arg(long, conflicts_with = "report_only")]
        libraries_only: bool,
    },
    /// Exports toad-sim training sets and trains the generalising and the fixed-vocabulary
    /// scorers (fixtures/learned/) with PyTorch in target/torch-venv: round 0 on the exported
    /// sets, then rounds of search in the loop for the generalising scorer (TOAD with the current
    /// scorer on training scenes, its samples labelled and added), a validation report of every
    /// round's own-search figures, and the final ensembles with goldens and manifest. Writes
    /// target/learned-data, target/learned-work and fixtures/learned; about an hour on 2 cores.
    TrainScorers {
        /// Training scenes per split (train subsets) of the round-0 sets.
        #[arg(long, default_value_t = 5000)]
        scenes: usize,
        /// Validation scenes per split (val subsets).
        #[arg(long, default_value_t = 250)]
        val_scenes: usize,
        /// Members of each scorer's ensemble.
        #[arg(long, default_value_t = 4)]
        members: usize,
        /// Round-0 training steps per member (batches of 16 scenes × 64 trajectories).
        #[arg(long, default_value_t = 3000)]
        steps: usize,
        /// Rounds of search in the loop (generalising scorer). One: on validation scenes the
        /// first round cut the own-search top-1 regret and every head's Brier score while ρ
        /// stayed level, and a round costs about 25 minutes on 2 cores, which a second round
        /// would take past the 90-minute budget for both scorers.
        #[arg(long, default_value_t = 1)]
        rounds: usize,
        /// Training scenes per split searched per round.
        #[arg(long, default_value_t = 2000)]
        search_scenes: usize,
        /// Fine-tuning steps per member per round.
        #[arg(long, default_value_t = 1000)]
        round_steps: usize,
        /// Retrain one scorer only (`generalising` or `vocabulary`); the other one's files and
        /// manifest entry stay.
        #[arg(long, value_parser = ["generalising", "vocabulary"])]
        only: Option<String>,
    },
    /// Installs libtorch 2.15.0 for tch (once, under target/libtorch, from the PyPI wheel; about a
    /// minute) and prints the environment to use it.
    Libtorch,
    /// Runs one coverage-guided fuzz target of fuzz/ (scene, optimize, torchscript) with
    /// cargo-fuzz on the nightly toolchain (both installed on first use, a few minutes), seeded
    /// with the project's own inputs; writes target/fuzz/<target>.{log,json} and regenerates
    /// docs/fuzzing.md. Takes --time seconds plus the build (about 3 minutes the first time).
    Fuzz {
        /// The target: scene, optimize or torchscript.
        target: String,
        /// How long to fuzz, in seconds.
        #[arg(long, default_value_t = 600)]
        time: u64,
    },
    /// Regenerates the TorchScript scorer fixtures (fixtures/scorers/) with PyTorch in
    /// target/torch-venv (made on first use, several minutes); the export itself takes under a
    /// minute.
    Fixtures {
        /// Regenerate into target/fixtures-check and compare with the committed files instead.
        #[arg(long)]
        check: bool,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let root = workspace_root();
    match cli.command {
        Cmd::Test => run_tests(&root),
        Cmd::Fuzz { target, time } => fuzz::fuzz(&root, &target, time),
        Cmd::Ablate { scenes, isa_check } => eval::ablate(&root, scenes, isa_check),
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
        Cmd::BenchLatency {
            quick,
            report_only,
            libraries_only,
        } => {
            if libraries_only {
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
            round_steps,
            only,
        } => scorers::train(
            &root,
            &scorers::Recipe {
                scenes,
                val_scenes,
                members,
                steps,
                rounds,
                search_scenes,
                round_steps,
                only,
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
