//! `toad-eval ablate|scorers|search-data`: writes docs/results/ablation.md or docs/scorers.md,
//! or search-in-the-loop training data.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "toad-eval",
    about = "Experiments with the learned scorers on toad-sim"
)]
struct Cli {
    /// The workspace root (holds fixtures/learned and docs/).
    #[arg(long)]
    root: PathBuf,
    /// The machine, as the reports name it.
    #[arg(long, default_value = "unknown machine")]
    machine: String,
    /// Write the report here instead of its place under docs/ (ablate, scorers).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// The paper's tables; writes docs/results/ablation.md.
    Ablate {
        /// Test scenes per split.
        #[arg(long, default_value_t = 140)]
        scenes: usize,
    },
    /// Ranking quality and calibration of both scorers; writes docs/scorers.md.
    Scorers {
        /// Test scenes per split.
        #[arg(long, default_value_t = 200)]
        scenes: usize,
    },
    /// Runs TOAD with a scorer module on train or val scenes of both splits and labels every
    /// sample it scored (training data for the next round of `cargo xtask train-scorers`);
    /// with --report, also writes how well the scorer judged its own search's samples.
    SearchData {
        /// The scorer module (TorchScript, toad-sim observation layout).
        #[arg(long)]
        module: PathBuf,
        /// `train` or `val` scenes.
        #[arg(long, value_parser = ["train", "val"])]
        subset: String,
        /// Scenes per split.
        #[arg(long)]
        scenes: usize,
        /// Perception seed of the tokens (the training set's).
        #[arg(long)]
        perception_seed: u64,
        /// Seed of the imitation planner (the training set's).
        #[arg(long)]
        planner_seed: u64,
        /// File stem of the output; one `<stem>.<split>.safetensors` per split.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Where the JSON report goes.
        #[arg(long)]
        report: Option<PathBuf>,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let (text, path) = match cli.command {
        Cmd::SearchData {
            module,
            subset,
            scenes,
            perception_seed,
            planner_seed,
            out,
            report,
        } => {
            let subset = if subset == "train" {
                toad_sim::Subset::Train
            } else {
                toad_sim::Subset::Val
            };
            return toad_eval::search_data(&toad_eval::SearchData {
                module,
                splits: vec![toad_sim::Split::Navtest, toad_sim::Split::Navhard],
                subset,
                scenes,
                perception_seed,
                planner_seed,
                out,
                report,
            });
        }
        Cmd::Ablate { scenes } => (
            toad_eval::ablate(&cli.root, scenes, &cli.machine)?,
            cli.root.join("docs/results/ablation.md"),
        ),
        Cmd::Scorers { scenes } => (
            toad_eval::scorer_report(&cli.root, scenes, &cli.machine)?,
            cli.root.join("docs/scorers.md"),
        ),
    };
    let path = cli.out.unwrap_or(path);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&path, &text).with_context(|| format!("writing {}", path.display()))?;
    print!("{text}");
    eprintln!("wrote {}", path.display());
    Ok(())
}
