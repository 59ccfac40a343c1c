//! The command line of `cargo xtask`: every subcommand and flag, with what it writes and how
//! long it takes (the `--help` text).

use std::path::PathBuf;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "cargo xtask", about = "toad-rs project automation")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Cmd,
}

#[derive(Subcommand)]
pub enum Cmd {
    /// Runs every check CI runs: rustfmt, clippy -D warnings, all tests (the golden tests a second
    /// time with libtorch's kernels capped at AVX2), the API docs. Writes only under target/
    /// (libtorch is installed there on first use unless LIBTORCH points at one); about 12 minutes
    /// on a fresh 2-core machine.
    Test,
    /// Runs the paper's tables on the synthetic benchmark with the learned scorers and writes
    /// docs/results/ablation.md with its per-scene records, docs/results/ablation.csv and
    /// ablation.jsonl (one line per table, row and scene; the page is computed from them), its
    /// figures next to it (ablation_sweeps, ablation_cost, cem_evolution; .svg and .png) and the
    /// run's cost section of this CPU kind's performance page, then the closed-loop table
    /// (docs/results/closed_loop.md, as `cargo xtask closed-loop`); libtorch is installed under
    /// target/ on first use. About 35–45 minutes at 140 test scenes per split on 2 cores (the
    /// ablation twice with --isa-check). With --shard i/n it runs only scene k with
    /// k mod n = i and writes only that shard's records, target/ablate/ablation.shard-i-of-n.csv
    /// and .jsonl (about 1/n of that); `cargo xtask ablate merge <files…>` then writes the page.
    #[command(args_conflicts_with_subcommands = true)]
    Ablate {
        #[command(subcommand)]
        action: Option<AblateAction>,
        /// Scenes per split (the first of the subset).
        #[arg(long, default_value_t = 140)]
        scenes: usize,
        /// Run it again with libtorch's kernels capped at AVX2 and append how far the figures
        /// moved (doubles the time).
        #[arg(long, conflicts_with = "shard")]
        isa_check: bool,
        /// Run only shard i of n (0-based: scene k with k mod n = i; e.g. a SLURM array's
        /// $SLURM_ARRAY_TASK_ID/8) and write its records under target/ablate/, no Markdown.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
        /// Scenes from this subset: `val` to choose settings on (the page is for `test`);
        /// records and their tables under target/ablate/, not the page.
        #[arg(long, default_value = "test", value_parser = ["val", "test"], conflicts_with = "isa_check")]
        subset: String,
        /// Only this planner's tables (repeatable: imitation, vocabulary, single); records and
        /// their tables under target/ablate/, not the page. The vocabulary planner's two tables
        /// take about 10 minutes per 100 scenes on 2 cores.
        #[arg(long, value_parser = ["imitation", "vocabulary", "single"], conflicts_with = "isa_check")]
        planner: Vec<String>,
    },
    /// Regenerates every results page the learned scorers or toad-sim's metric feed, in order,
    /// each with its defaults: with --retrain first `train-scorers`, then `ablate` (and its
    /// closed-loop table), `scorers`, `inverse`, `vocabulary-settings` and `two-stage`. What a
    /// change to the scorers or the metric must be followed by, so that no page is left from an
    /// older run; about 60 minutes on 2 cores, plus about 100 with --retrain. Stops at the first
    /// failure.
    Regenerate {
        /// Retrain both learned scorers first (`cargo xtask train-scorers` with its defaults).
        #[arg(long)]
        retrain: bool,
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
    /// Measures the fixed-vocabulary preset (`ToadConfig::fixed_vocabulary`) against the same
    /// with another K (5, 20, 100) or λa (2, 8), for the vocabulary planner with the
    /// generalising scorer as reward, on validation scenes of both splits; writes
    /// docs/results/vocabulary_settings.md. About 15 minutes on 2 cores at 140 scenes per split.
    VocabularySettings {
        /// Validation scenes per split.
        #[arg(long, default_value_t = 140)]
        scenes: usize,
    },
    /// Two-stage EPDMS with EC on validation scene pairs of the navhard-like split: vanilla,
    /// TOAD and TOAD with each frame-to-frame warm start (`ToadConfig::warm_start`), with the
    /// noisy oracle and the generalising scorer as rewards; writes docs/results/two_stage.md.
    TwoStage {
        /// Validation scene pairs.
        #[arg(long, default_value_t = 140)]
        scenes: usize,
    },
    /// The closed-loop table (HUGSIM-style scores): the imitation and single planners drive
    /// toad-sim's test episodes with and without TOAD and with the warm start; writes
    /// docs/results/closed_loop.md and its replay pictures in docs/results/closed_loop/.
    ClosedLoop {
        /// Test episodes per split.
        #[arg(long, default_value_t = crate::eval::CLOSED_LOOP_DEFAULT.0)]
        episodes: usize,
        /// Duration of each episode (s, 15–30).
        #[arg(long, default_value_t = crate::eval::CLOSED_LOOP_DEFAULT.1)]
        seconds: f64,
    },
    /// Runs the latency benchmarks (criterion: the search, the deadline grid quiet and under load,
    /// toad-sim's scoring, the TorchScript heads, the lockstep frames; then the search side by
    /// side with a PyTorch loop of the reference's semantics on the same heads, in
    /// target/torch-venv, installed on first use, and that grid at K = 5 under three glibc malloc
    /// settings; the other TorchScript benches run with both of glibc's thresholds set, as
    /// docs/scorer-contract.md advises) and regenerates this CPU kind's performance
    /// page from target/criterion (docs/performance.md with AMX, docs/performance-avx2.md on a
    /// CPU without AVX-512, …; each links the others); about 40 minutes on 2 cores (38.9 min on
    /// an AMD EPYC, 2026-12-25, the malloc-settings stage included; the machine should be
    /// otherwise idle). A head this CPU cannot run is reported as not run.
    BenchLatency {
        /// Shorter measurement (noisier figures).
        #[arg(long)]
        quick: bool,
        /// Only regenerate this CPU kind's page from the last results.
        #[arg(long)]
        report_only: bool,
        /// Run only the library-choice benches (solvers, polygon index; about 1 minute) and
        /// rewrite only their section of this CPU kind's page.
        #[arg(long, conflicts_with = "report_only")]
        libraries_only: bool,
        /// Run only the side-by-side bench against the PyTorch loop (about 10 minutes on 2
        /// cores, 10.1 measured on an AMD EPYC, 2026-12-25; installs target/torch-venv on first
        /// use) and rewrite only its section of this CPU kind's page.
        #[arg(long, conflicts_with_all = ["report_only", "libraries_only"])]
        peer_only: bool,
        /// Run only the closed-loop episode benches (about 1 minute) and rewrite only their
        /// section of this CPU kind's page.
        #[arg(long, conflicts_with_all = ["report_only", "libraries_only", "peer_only"])]
        closed_loop_only: bool,
        /// Run only the comparison of glibc's malloc settings (the side-by-side grid at K = 5
        /// in 9 processes rotating between glibc's default, MALLOC_TRIM_THRESHOLD_ alone, and
        /// it with MALLOC_MMAP_THRESHOLD_, for the Rust bench and its PyTorch child alike; times
        /// and page faults per search; 9.5 minutes on 2 cores, AMD EPYC, 2026-12-25) and rewrite
        /// only its section of this CPU kind's page.
        #[arg(long, conflicts_with_all = ["report_only", "libraries_only", "peer_only", "closed_loop_only"])]
        heap_trim_only: bool,
    },
    /// Exports toad-sim training sets and trains the generalising and the fixed-vocabulary
    /// scorers (fixtures/learned/) with PyTorch in target/torch-venv: round 0 on the exported
    /// sets, then rounds of search in the loop for the generalising scorer (TOAD with the current
    /// scorer on training scenes, its samples labelled and added), a validation report of every
    /// round's own-search figures, and the final ensembles with goldens and manifest. Writes
    /// target/learned-data, target/learned-work and fixtures/learned; about 90 minutes on 2 cores
    /// (89.4 measured on an AMD EPYC, 2026-12-24; the manifest records each run's).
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
        /// Rounds of search in the loop (generalising scorer). Two, chosen on validation scenes:
        /// the first round cut the own-search top-1 regret and every head's Brier score while ρ
        /// stayed level; a second one (measured with 2 members, round 0 of 3000 steps, 2 seeds,
        /// from the same round-0 ensembles via --round0-from; own-search figures on 250 val
        /// scenes per split, round 1 → round 2) raised navtest's ρ 0.481 ± 0.013 → 0.500 ±
        /// 0.015, cut its regret 3.82 → 2.64 and raised its TOAD gain 8.48 → 9.47, up on both
        /// seeds; on navhard ρ stayed level (0.469 → 0.469), the regret fell 6.39 → 5.90 and the
        /// gain moved 10.50 ± 0.68 → 9.60 ± 0.89 (one seed up, one down). With four members on
        /// 2 cores (AMD EPYC) the second round took 28.6 minutes (search of 2000 scenes per
        /// split, fine-tuning, report) and both scorers 96.8 (76.7 + 20.1), before the
        /// speed-ups that brought the whole run to 89.4 (docs/scorers.md).
        #[arg(long, default_value_t = 2)]
        rounds: usize,
        /// Training scenes per split searched per round. On validation scenes (as for
        /// --rounds, 2 seeds) one round of 4000 against 2000 lowered navhard's own-search ρ
        /// (0.451 ± 0.008 against 0.469 ± 0.003) and TOAD gain (8.97 against 10.50), left
        /// navtest's level (ρ 0.483 against 0.481) and cut the regret on both: the same search
        /// budget spent on a second round did better, so 2000 stays.
        #[arg(long, default_value_t = 2000)]
        search_scenes: usize,
        /// Validation scenes per split of the reports of the rounds before the last (the
        /// last round's, and every report of an --experiment, use --val-scenes): they are the
        /// rounds' diagnostics, not the published scorer's figures nor how a recipe is chosen,
        /// and half the scenes keep the whole run inside its 90-minute budget on 2 cores.
        #[arg(long, default_value_t = 125)]
        round_report_scenes: usize,
        /// Fine-tuning steps per member per round.
        #[arg(long, default_value_t = 1000)]
        round_steps: usize,
        /// Weight of a pairwise ranking term (gap-weighted logistic loss on the aggregate's order
        /// within each scene's 64 rows) next to the six BCEs, in every round; 0 trains on the
        /// BCEs alone. On validation scenes, weight 1 in the search round left the own-search ρ
        /// level (0.478 against 0.475 on navtest, 0.420 against 0.415 on navhard) and raised
        /// the navhard top-1 regret (6.6 against 5.6), so it is off by default.
        #[arg(long, default_value_t = 0.0)]
        rank_weight: f64,
        /// Weight of six auxiliary heads learning the sub-scores in the perceived world (the
        /// exact metric with the perceived agents at constant velocity, the sets'
        /// `perceived_targets`) next to the six true BCEs, in every round; training only, the
        /// exported scorers keep the six contract heads. On validation scenes (round 0, 2 members
        /// × 1000 steps, 250 scenes per split, own-search ρ, mean ± s.e. over seeds) weight 1
        /// lowered navtest's ρ (0.369 ± 0.004 over 2 seeds against 0.396 ± 0.006 over 3) and left
        /// navhard's level (0.400 ± 0.004 against 0.406 ± 0.009), so it is off (0).
        #[arg(long, default_value_t = 0.0)]
        aux_weight: f64,
        /// Share α of the perceived-world label in the six heads' targets, (1 − α)·truth +
        /// α·perceived, in every round: a lower-variance target at the motion model's bias. On
        /// validation scenes (as for --aux-weight, 3 seeds) α = 0.5 cut the TTC head's Brier
        /// score but lowered ρ on both splits (navtest 0.379 ± 0.007, navhard 0.362 ± 0.003), so
        /// it is off (0: the truth alone).
        #[arg(long, default_value_t = 0.0)]
        distil: f64,
        /// Retrain one scorer only (`generalising` or `vocabulary`); the other one's files and
        /// manifest entry stay.
        #[arg(long, value_parser = ["generalising", "vocabulary"])]
        only: Option<String>,
        /// Closing-in hard negatives per scene (source 12) in the generalising scorer's round-0
        /// sets, in place of as many position-space perturbations: the base's controls with an
        /// acceleration bias, failing TTC where something is ahead (at most 7, the scene's
        /// position-space rows). On validation scenes (round 0, 2 members × 3000 steps, 2
        /// seeds) 4 raised navhard's own-search ρ (0.458 ± 0.006 against 0.429 ± 0.017) and
        /// left navtest's level (0.478 ± 0.003 against 0.473 ± 0.007), but raised the top-1
        /// regret on both (10.4 / 6.1 against 8.8 / 5.0) and lowered navtest's TOAD gain (7.3
        /// against 8.0); 2 did the same (navhard ρ 0.459 ± 0.022, regret 10.4 / 5.5, navhard's
        /// gain up, 8.2 ± 0.4 against 7.2 ± 0.3, navtest's down, 7.0 ± 0.4 against 8.0 ± 0.7),
        /// so it is off (0, the committed recipe).
        #[arg(long, default_value_t = 0)]
        closing_negatives: usize,
        /// An experiment on the recipe (choose it on validation scenes): the rounds, their search
        /// data and validation reports go to target/experiments/NAME, nothing is published, and
        /// round-0 sets already exported with the same settings are reused.
        #[arg(long, value_name = "NAME")]
        experiment: Option<String>,
        /// With --experiment and --only generalising: start from experiment NAME's round-0
        /// ensemble (its files are copied, its validation report kept) instead of training
        /// round 0 again, so that variations of the later rounds cost only those rounds. NAME
        /// must have been run with the same round-0 settings and member count.
        #[arg(long, value_name = "NAME", requires = "experiment")]
        round0_from: Option<String>,
        /// Base seed of the members' initialisation and batches (train.py's own by default):
        /// experiments repeat a recipe over seeds to tell its effect from the seed's.
        #[arg(long)]
        seed: Option<u64>,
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

/// `cargo xtask ablate merge`.
#[derive(Subcommand)]
pub enum AblateAction {
    /// Merges the records of `cargo xtask ablate --shard i/n` runs (every shard's .jsonl or .csv
    /// once; overlaps and missing scenes are refused) and writes docs/results/ablation.md with
    /// the merged docs/results/ablation.csv and ablation.jsonl, equal to a one-machine run's but
    /// for the wall times and the closing line. Seconds, plus building toad-eval.
    Merge {
        /// The shard files (e.g. target/ablate/ablation.shard-*-of-8.jsonl).
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
}
