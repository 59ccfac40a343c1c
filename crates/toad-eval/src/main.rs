//! `toad-eval ablate|scorers`: writes docs/results/ablation.md or docs/scorers.md.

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
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let (text, path) = match cli.command {
        Cmd::Ablate { scenes } => (
            toad_eval::ablate(&cli.root, scenes, &cli.machine)?,
            cli.root.join("docs/results/ablation.md"),
        ),
        Cmd::Scorers { scenes } => (
            toad_eval::scorer_report(&cli.root, scenes, &cli.machine)?,
            cli.root.join("docs/scorers.md"),
        ),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&path, &text).with_context(|| format!("writing {}", path.display()))?;
    print!("{text}");
    eprintln!("wrote {}", path.display());
    Ok(())
}
