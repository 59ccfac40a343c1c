//! `toad-eval ablate|ablate-merge|scorers|reward-quality|inverse|two-stage|closed-loop|search-data`: writes
//! docs/results/ablation.{md,csv,jsonl} (or a shard's records), docs/scorers.md (with the reward-quality section),
//! docs/results/reward_quality.md, docs/results/inverse.md, docs/results/two_stage.md,
//! docs/results/closed_loop.md, or search-in-the-loop training data.

use std::path::{Path, PathBuf};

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
    /// Write the report here instead of its place under docs/ (ablate, ablate-merge, scorers;
    /// ablate's records go to the same stem's .csv and .jsonl).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// The paper's tables; writes docs/results/ablation.md and its per-scene records
    /// docs/results/ablation.csv and ablation.jsonl (with --out, that file and the same stem's
    /// .csv and .jsonl). With --shard i/n, only scene k with k mod n = i, and only the records:
    /// target/ablate/ablation.shard-i-of-n.{csv,jsonl} (with --out, its stem), no Markdown.
    Ablate {
        /// Test scenes per split.
        #[arg(long, default_value_t = 140)]
        scenes: usize,
        /// Run only shard i of n (0-based) of the scenes and write its records.
        #[arg(long)]
        shard: Option<toad_eval::Shard>,
        /// The scenes' subset: `test` for the page, `val` to choose settings on (records only,
        /// as with --shard).
        #[arg(long, default_value = "test", value_parser = ["val", "test"])]
        subset: String,
        /// Only this planner's tables (repeatable; records only, as with --shard).
        #[arg(long, value_parser = ["imitation", "vocabulary", "single"])]
        planner: Vec<String>,
    },
    /// Merges the records of `ablate --shard` runs (.jsonl or .csv files; every shard once) and
    /// writes docs/results/ablation.md with the merged ablation.csv and ablation.jsonl (with
    /// --out, that file and its stem's), as one run on all scenes would.
    AblateMerge {
        /// The shard files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// Ranking quality and calibration of both scorers, then the reward-quality curve with
    /// them placed on it; writes docs/scorers.md, docs/results/reward_quality.{md,svg,png}.
    Scorers {
        /// Test scenes per split.
        #[arg(long, default_value_t = 200)]
        scenes: usize,
        /// Scenes per split of the reward-quality section.
        #[arg(long, default_value_t = 120)]
        quality_scenes: usize,
        /// Subset the reward-quality scenes come from.
        #[arg(long, default_value = "val", value_parser = ["train", "val", "test"])]
        quality_subset: String,
    },
    /// The reward-quality curve alone (synthetic rewards, plus the learned scorers that load);
    /// writes docs/results/reward_quality.{md,svg,png}.
    RewardQuality {
        /// Scenes per split.
        #[arg(long, default_value_t = 120)]
        scenes: usize,
        /// Subset the scenes come from.
        #[arg(long, default_value = "val", value_parser = ["train", "val", "test"])]
        subset: String,
        /// Leave the learned scorers out (the synthetic rewards only).
        #[arg(long)]
        no_learned: bool,
        /// σ grid of the i.i.d. error (comma-separated; default 0,0.02,0.05,0.1,0.2,0.4,0.8).
        #[arg(long, value_delimiter = ',')]
        iid_sigmas: Option<Vec<f64>>,
        /// σ grid of the smooth error (comma-separated; default 0,0.05,0.1,0.2,0.4,0.8,1.6).
        #[arg(long, value_delimiter = ',')]
        smooth_sigmas: Option<Vec<f64>>,
        /// The command line to name in the page.
        #[arg(long)]
        command_line: Option<String>,
    },
    /// Exact against smoothed BM⁻¹ for the imitation, single and vocabulary planners on val
    /// scenes, with the noisy oracle and the generalising scorer (when it loads) as rewards;
    /// writes docs/results/inverse.md.
    Inverse {
        /// Validation scenes per split.
        #[arg(long, default_value_t = 100)]
        scenes: usize,
        /// Leave the learned scorers out (the noisy oracle rewards and ranks).
        #[arg(long)]
        no_learned: bool,
        /// The command line to name in the page.
        #[arg(long)]
        command_line: Option<String>,
    },
    /// The fixed-vocabulary preset (`ToadConfig::fixed_vocabulary`) against other K and λa, for
    /// the vocabulary planner with the generalising scorer as reward, on validation scenes of
    /// both splits; writes docs/results/vocabulary_settings.md.
    VocabularySettings {
        /// Validation scenes per split.
        #[arg(long, default_value_t = 140)]
        scenes: usize,
        /// The command line to name in the page.
        #[arg(long)]
        command_line: Option<String>,
    },
    /// Two-stage EPDMS with EC on navhard scene pairs: vanilla, TOAD and TOAD with each
    /// frame-to-frame warm start, with the noisy oracle and the generalising scorer (when it
    /// loads) as rewards; writes docs/results/two_stage.md.
    TwoStage {
        /// Validation scene pairs.
        #[arg(long, default_value_t = 140)]
        scenes: usize,
        /// Leave the learned scorers out (the noisy oracle rewards and ranks).
        #[arg(long)]
        no_learned: bool,
        /// The command line to name in the page.
        #[arg(long)]
        command_line: Option<String>,
    },
    /// The closed-loop table: the imitation and single planners drive toad-sim's episodes with
    /// and without TOAD (and warm-started), noisy oracle and generalising scorer as rewards;
    /// writes docs/results/closed_loop.md and its replay pictures.
    ClosedLoop {
        /// Test episodes per split.
        #[arg(long, default_value_t = 27)]
        episodes: usize,
        /// Duration of each episode (s, 15–30).
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// Leave the learned scorers out (the noisy oracle rewards and ranks).
        #[arg(long)]
        no_learned: bool,
        /// The command line to name in the page.
        #[arg(long)]
        command_line: Option<String>,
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
        Cmd::Ablate {
            scenes,
            shard,
            subset,
            planner,
        } if shard.is_some() || subset != "test" || !planner.is_empty() => {
            let subset = if subset == "val" {
                toad_sim::Subset::Val
            } else {
                toad_sim::Subset::Test
            };
            let selection = toad_eval::Selection::planners(subset, &planner)?;
            let shard = shard.unwrap_or(toad_eval::Shard::WHOLE);
            let records = toad_eval::ablate_records(&cli.root, scenes, shard, selection)?;
            let base = cli
                .out
                .unwrap_or_else(|| cli.root.join("target/ablate/ablation.md"));
            let stem = base.file_stem().unwrap_or_default().to_string_lossy();
            let mut tag = shard.tag();
            if subset == toad_sim::Subset::Val {
                tag = format!("val.{tag}");
            }
            if !planner.is_empty() {
                tag = format!("{}.{tag}", planner.join("-"));
            }
            let path = |ext: &str| base.with_file_name(format!("{stem}.{tag}.{ext}"));
            toad_eval::write_csv(&path("csv"), &records)?;
            toad_eval::write_jsonl(&path("jsonl"), &records)?;
            if shard == toad_eval::Shard::WHOLE {
                // All scenes of a selection: its tables, for reading (not the page).
                let footer = format!(
                    "Selected tables only (`--subset`, `--planner`), on {}.",
                    cli.machine
                );
                let page = toad_eval::ablation_markdown(
                    &records,
                    &footer,
                    &toad_eval::AblationFigures::default(),
                )?;
                std::fs::write(path("md"), page)
                    .with_context(|| format!("writing {}", path("md").display()))?;
            }
            return Ok(());
        }
        Cmd::Ablate { scenes, .. } => {
            let path = cli
                .out
                .clone()
                .unwrap_or_else(|| cli.root.join("docs/results/ablation.md"));
            let (records, page) =
                toad_eval::ablate(&cli.root, scenes, &cli.machine, &page_dir(&path))?;
            write_records(&path, &records)?;
            (page, path)
        }
        Cmd::AblateMerge { files } => {
            let mut records = Vec::new();
            for f in &files {
                records.extend(toad_eval::read_records(f)?);
            }
            let records = toad_eval::merge(records)?;
            let footer = format!(
                "Merged from {} shard files (`cargo xtask ablate merge`) on {}; the wall time per \
                 frame is in the ms / frame column and the per-scene records.",
                files.len(),
                cli.machine
            );
            let path = cli
                .out
                .clone()
                .unwrap_or_else(|| cli.root.join("docs/results/ablation.md"));
            let mut figures = toad_eval::ablation_figures(&records, &page_dir(&path))?;
            (figures.evolution, figures.notes) =
                toad_eval::cem_evolution(&cli.root, &records, &page_dir(&path))?;
            for w in figures.warnings() {
                eprintln!("warning: {w}");
            }
            let page = toad_eval::ablation_markdown(&records, &footer, &figures)?;
            write_records(&path, &records)?;
            (page, path)
        }
        Cmd::Scorers {
            scenes,
            quality_scenes,
            quality_subset,
        } => {
            let mut text = toad_eval::scorer_report(&cli.root, scenes, &cli.machine)?;
            if let Some(path) = &cli.out {
                // A rerun into another file (`--isa-check`) compares the scorer tables; the
                // reward-quality curve and its figures stay those of the run under docs/.
                return write(path, &text);
            }
            let command = format!(
                "cargo xtask scorers --scenes {scenes} --quality-scenes {quality_scenes} \
                 --quality-subset {quality_subset}"
            );
            let config = quality_config(quality_scenes, &quality_subset);
            let rendered = reward_quality(&cli.root, &config, true, &command, &cli.machine)?;
            text.push('\n');
            text.push_str(&rendered.section);
            write(
                &cli.root.join(toad_eval::reward_quality::PAGE),
                &rendered.page,
            )?;
            (text, cli.root.join("docs/scorers.md"))
        }
        Cmd::RewardQuality {
            scenes,
            subset,
            no_learned,
            iid_sigmas,
            smooth_sigmas,
            command_line,
        } => {
            let command = command_line.unwrap_or_else(|| {
                format!("toad-eval reward-quality --scenes {scenes} --subset {subset}")
            });
            let mut config = quality_config(scenes, &subset);
            if let Some(s) = iid_sigmas {
                config.iid_sigmas = s;
            }
            if let Some(s) = smooth_sigmas {
                config.smooth_sigmas = s;
            }
            let rendered = reward_quality(&cli.root, &config, !no_learned, &command, &cli.machine)?;
            (
                rendered.page,
                cli.root.join(toad_eval::reward_quality::PAGE),
            )
        }
        Cmd::Inverse {
            scenes,
            no_learned,
            command_line,
        } => {
            use toad_eval::inverse::{InverseConfig, Rankers, measure, noisy_oracle};
            use toad_eval::sources::learned;
            let config = InverseConfig {
                scenes,
                ..InverseConfig::default()
            };
            let generalising = learned(&cli.root, toad_eval::Learned::Generalising);
            let vocabulary = learned(&cli.root, toad_eval::Learned::Vocabulary);
            // The ablation's rankers when both learned scorers load; else the noisy oracle
            // ranks (and the page says so).
            let loads = |s: &toad_eval::reward_quality::RewardSource| {
                [toad_sim::Split::Navtest, toad_sim::Split::Navhard]
                    .into_iter()
                    .all(|split| s.make(split).is_ok())
            };
            let rankers = if !no_learned && loads(&generalising) && loads(&vocabulary) {
                Rankers {
                    imitation: learned(&cli.root, toad_eval::Learned::Generalising),
                    vocabulary: learned(&cli.root, toad_eval::Learned::Vocabulary),
                }
            } else {
                Rankers {
                    imitation: noisy_oracle("noisy oracle (σ = 0.05)"),
                    vocabulary: noisy_oracle("noisy oracle (σ = 0.05)"),
                }
            };
            let mut rewards = vec![noisy_oracle("noisy oracle (σ = 0.05)")];
            if !no_learned {
                rewards.push(generalising);
            }
            let report = measure(&config, rankers, rewards)?;
            let command =
                command_line.unwrap_or_else(|| format!("toad-eval inverse --scenes {scenes}"));
            (
                report.markdown(&command, &cli.machine)?,
                cli.root.join("docs/results/inverse.md"),
            )
        }
        Cmd::VocabularySettings {
            scenes,
            command_line,
        } => {
            let command = command_line
                .unwrap_or_else(|| format!("toad-eval vocabulary-settings --scenes {scenes}"));
            let (_, page) =
                toad_eval::vocabulary_settings(&cli.root, scenes, &cli.machine, &command)?;
            (page, cli.root.join("docs/results/vocabulary_settings.md"))
        }
        Cmd::TwoStage {
            scenes,
            no_learned,
            command_line,
        } => {
            use toad_eval::two_stage::{TwoStageConfig, measure};
            let config = TwoStageConfig {
                scenes,
                ..TwoStageConfig::default()
            };
            let (ranker, rewards) = ranker_and_rewards(&cli.root, no_learned);
            let report = measure(&config, ranker, rewards)?;
            let command =
                command_line.unwrap_or_else(|| format!("toad-eval two-stage --scenes {scenes}"));
            (
                report.markdown(&command, &cli.machine)?,
                cli.root.join("docs/results/two_stage.md"),
            )
        }
        Cmd::ClosedLoop {
            episodes,
            seconds,
            no_learned,
            command_line,
        } => {
            use toad_eval::closed_loop::{ClosedLoopConfig, measure};
            let config = ClosedLoopConfig {
                episodes,
                seconds,
                ..ClosedLoopConfig::default()
            };
            let (ranker, rewards) = ranker_and_rewards(&cli.root, no_learned);
            let page = cli
                .out
                .clone()
                .unwrap_or_else(|| cli.root.join("docs/results/closed_loop.md"));
            let replays = page_dir(&page).join("closed_loop");
            std::fs::create_dir_all(&replays)
                .with_context(|| format!("creating {}", replays.display()))?;
            let report = measure(&config, ranker, rewards, Some(&replays))?;
            let command = command_line.unwrap_or_else(|| {
                format!("toad-eval closed-loop --episodes {episodes} --seconds {seconds}")
            });
            (
                report.markdown(&command, &cli.machine, Some("closed_loop"))?,
                page,
            )
        }
    };
    let path = cli.out.unwrap_or(path);
    write(&path, &text)?;
    print!("{text}");
    Ok(())
}

/// The imitation planner's ranker and the rewards of the two-stage and closed-loop tables: the
/// generalising scorer ranks, and the noisy oracle and it are the rewards, when it loads (and
/// `no_learned` is off); else the noisy oracle ranks and is the only reward.
fn ranker_and_rewards(
    root: &Path,
    no_learned: bool,
) -> (
    toad_eval::reward_quality::RewardSource,
    Vec<toad_eval::reward_quality::RewardSource>,
) {
    use toad_eval::inverse::noisy_oracle;
    use toad_eval::sources::learned;
    let oracle = || noisy_oracle("noisy oracle (σ = 0.05)");
    let generalising = learned(root, toad_eval::Learned::Generalising);
    if no_learned || generalising.make(toad_sim::Split::Navhard).is_err() {
        return (oracle(), vec![oracle()]);
    }
    let ranker = learned(root, toad_eval::Learned::Generalising);
    (ranker, vec![oracle(), generalising])
}

/// The directory of the page `md` (its figures go there; `.` for a bare file name).
fn page_dir(md: &Path) -> PathBuf {
    match md.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// The per-scene records next to the page `md`: the same stem's .csv and .jsonl.
fn write_records(md: &Path, records: &[toad_eval::SceneRecord]) -> Result<()> {
    toad_eval::write_csv(&md.with_extension("csv"), records)?;
    toad_eval::write_jsonl(&md.with_extension("jsonl"), records)
}

fn write(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// The default reward-quality configuration on `scenes` scenes of `subset` per split.
fn quality_config(scenes: usize, subset: &str) -> toad_eval::reward_quality::QualityConfig {
    let subset = match subset {
        "train" => toad_sim::Subset::Train,
        "test" => toad_sim::Subset::Test,
        _ => toad_sim::Subset::Val,
    };
    toad_eval::reward_quality::QualityConfig {
        scenes,
        subset,
        ..Default::default()
    }
}

/// The reward-quality run, with the learned scorers that load when `with_learned`.
fn reward_quality(
    root: &Path,
    config: &toad_eval::reward_quality::QualityConfig,
    with_learned: bool,
    command: &str,
    machine: &str,
) -> Result<toad_eval::reward_quality::Rendered> {
    let mut others = if with_learned {
        toad_eval::sources::all_learned(root)
    } else {
        Vec::new()
    };
    // The perceived world needs no libtorch: it is on the curve in every run.
    others.extend(
        toad_eval::predicted::Motion::ALL.map(toad_eval::reward_quality::RewardSource::predicted),
    );
    toad_eval::reward_quality::run(root, config, others, command, machine)
}
