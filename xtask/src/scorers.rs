//! `cargo xtask train-scorers`: exports toad-sim training sets, trains the generalising and the
//! fixed-vocabulary scorer with `fixtures/learned/train.py` in target/torch-venv, and publishes
//! both (TorchScript, goldens, manifest) under fixtures/learned/.
//!
//! Both scorers share the architecture, the budget per round and the seeds; they differ in the
//! trajectories they learn from, the paper's Tab. 2 contrast:
//! - **generalising** (DrivoR's recipe, plus search in the loop): per scene the imitation
//!   planner's 16 proposals, control- and position-space perturbations around them, samples
//!   drawn as a TOAD population around one of them, hard negatives (drifting off the road,
//!   braking to a crawl), the expert and a few vocabulary entries; then rounds of search in
//!   the loop — TOAD with the current scorer as its reward on training scenes, from the
//!   proposals of every planner it serves, every sample it scored labelled with the true
//!   sub-metrics and added (on vocabulary scenes with the entries it rates best, what
//!   re-scoring with it would pick), the members fine-tuned on the union;
//! - **fixed-vocabulary** (GTRS / Hydra-MDP's recipe): 64 entries of the standard vocabulary
//!   per scene, nothing else, and no search.
//!
//! Scenes come from the train subsets of both splits (the ablation's tables use the test
//! subsets; the recipe was chosen on the val subsets, whose own-search figures each round's
//! report records).

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result};
use toad_sim::{
    ImitationFlaws, Split, Subset, Vocabulary,
    export::{DatasetConfig, PerturbationBases, export_dataset},
};

/// Proposals of the on-the-fly planner, here and in the ablation (`toad-eval`).
pub const IMITATION_PROPOSALS: usize = 16;
/// Seed of the imitation planner whose proposals the generalising set holds. The ablation's
/// planner uses another seed, and other scenes (the test subsets).
const TRAIN_PLANNER_SEED: u64 = 0x7EA1;
/// Perception seed of the exported tokens.
const PERCEPTION_SEED: u64 = 0x5EE;
/// Trajectories per scene in every set.
const PER_SCENE: usize = 64;
/// Vocabulary entries (a seeded random draw) per scene in the generalising scorer's round-0 set.
const GENERALISING_VOCABULARY_ROWS: usize = 8;

/// The recipe: sizes, rounds and budgets (what `--help` and the manifest report).
#[derive(Debug, Clone)]
pub struct Recipe {
    /// Train scenes per split for the round-0 sets.
    pub scenes: usize,
    /// Validation scenes per split.
    pub val_scenes: usize,
    /// Members of each scorer's ensemble.
    pub members: usize,
    /// Training steps of round 0 (batches of 16 scenes × 64 trajectories).
    pub steps: usize,
    /// Rounds of search in the loop for the generalising scorer.
    pub rounds: usize,
    /// Train scenes per split searched in each round.
    pub search_scenes: usize,
    /// Validation scenes per split of the reports before the last round's (experiments use
    /// `val_scenes` for every report).
    pub round_report_scenes: usize,
    /// Fine-tuning steps per round.
    pub round_steps: usize,
    /// Weight of the pairwise ranking term next to the BCEs (0: none).
    pub rank_weight: f64,
    /// Weight of the auxiliary perceived-world heads next to the BCEs (0: none).
    pub aux_weight: f64,
    /// Share of the perceived-world label in the heads' targets (0: none).
    pub distil: f64,
    /// Retrain one scorer only.
    pub only: Option<String>,
    /// Closing-in hard negatives per scene in the generalising scorer's round-0 sets (in place
    /// of as many position-space perturbations; `DatasetConfig::closing_negatives`).
    pub closing_negatives: usize,
    /// An experiment on the recipe: its rounds, search data and validation reports go to
    /// target/experiments/NAME and nothing is published.
    pub experiment: Option<String>,
    /// Another experiment whose round-0 generalising ensemble this one starts from.
    pub round0_from: Option<String>,
    /// The members' base seed, when not train.py's.
    pub seed: Option<u64>,
}

/// Exports the set `cfg` at `path` unless the file there was written from the same config by
/// the same build of the generator (its `<path>.config` records both), so that experiments on
/// the recipe share their round-0 sets while any change to the code that makes them (scenes,
/// planners, labels) exports them afresh.
fn export_once(path: &Path, cfg: &DatasetConfig, vocabulary: &Vocabulary) -> Result<()> {
    export_unless_current(path, cfg, generator_build()?, || {
        export_dataset(path, cfg, vocabulary)
            .with_context(|| format!("exporting {}", path.display()))
    })
}

/// [`export_once`] for a given build fingerprint, `export` writing the set and returning its
/// row count.
fn export_unless_current(
    path: &Path,
    cfg: &DatasetConfig,
    build: u64,
    export: impl FnOnce() -> Result<usize>,
) -> Result<()> {
    let record = path.with_extension("config");
    let wanted = export_record(cfg, build);
    if path.exists() && std::fs::read_to_string(&record).ok().as_deref() == Some(&wanted) {
        eprintln!("train-scorers: {} is up to date", path.display());
        return Ok(());
    }
    let _ = std::fs::remove_file(&record);
    let rows = export()?;
    std::fs::write(&record, wanted)?;
    eprintln!("train-scorers: {rows} rows → {}", path.display());
    Ok(())
}

/// What a round-0 set's `.config` file records: its config and the build that wrote it.
fn export_record(cfg: &DatasetConfig, build: u64) -> String {
    format!("{cfg:?} generator build {build:016x}")
}

/// A fingerprint of this xtask executable, which links the whole generator: the version number
/// alone would let a set made by older scene or label code pass as current.
fn generator_build() -> Result<u64> {
    use std::hash::{Hash, Hasher};
    static BUILD: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    if let Some(build) = BUILD.get() {
        return Ok(*build);
    }
    let exe = std::env::current_exe().context("locating the xtask executable")?;
    let bytes = std::fs::read(&exe).with_context(|| format!("reading {}", exe.display()))?;
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    bytes.hash(&mut hasher);
    Ok(*BUILD.get_or_init(|| hasher.finish()))
}

/// The training sets of round 0, by name and split.
pub fn dataset(
    kind: &str,
    split: Split,
    subset: Subset,
    n_scenes: usize,
    closing_negatives: usize,
) -> Result<DatasetConfig> {
    // The generalising scorer's rows left for position-space perturbations, which closing
    // negatives replace one for one.
    let positions = PER_SCENE - GENERALISING_VOCABULARY_ROWS - IMITATION_PROPOSALS - 8 - 16 - 8 - 1;
    if closing_negatives > positions {
        anyhow::bail!(
            "--closing-negatives {closing_negatives}: closing negatives take the place of the \
             {positions} position-space perturbations of a scene's {PER_SCENE} rows, so at most \
             {positions}"
        );
    }
    let common = DatasetConfig {
        split,
        n_scenes,
        seed: subset.base_seed(split),
        perception_seed: PERCEPTION_SEED,
        ..DatasetConfig::default()
    };
    Ok(if kind == "vocabulary" {
        DatasetConfig {
            from_vocabulary: PER_SCENE,
            control_perturbations: 0,
            position_perturbations: 0,
            include_expert: false,
            ..common
        }
    } else {
        DatasetConfig {
            // A few vocabulary entries per scene: the generalising scorer is every planner's
            // reward, a fixed-vocabulary planner's too, so it must judge such trajectories.
            from_vocabulary: GENERALISING_VOCABULARY_ROWS,
            bases: PerturbationBases::Imitation {
                proposals: IMITATION_PROPOSALS,
                flaws: ImitationFlaws::default(),
                seed: TRAIN_PLANNER_SEED,
            },
            control_perturbations: 8,
            search_samples: 16,
            hard_negatives: 8,
            closing_negatives,
            position_perturbations: positions - closing_negatives,
            include_expert: true,
            ..common
        }
    })
}

fn split_name(split: Split) -> &'static str {
    match split {
        Split::Navtest => "navtest",
        Split::Navhard => "navhard",
    }
}

/// Runs `train.py` with `args` in the torch venv.
fn train_py(root: &Path, python: &Path, args: &[String]) -> Result<()> {
    crate::run(
        Command::new(python)
            .arg(root.join("fixtures/learned/train.py"))
            .args(args),
    )
}

/// Runs `toad-eval search-data` (release, libtorch on the path).
fn search_data(root: &Path, args: &[String]) -> Result<()> {
    let lt = crate::libtorch::ensure(root)?;
    let mut cmd = crate::cargo(root);
    lt.apply(&mut cmd)
        .args(["run", "--quiet", "--release", "-p", "toad-eval", "--"])
        .arg("--root")
        .arg(root)
        .arg("search-data")
        .args(args);
    crate::run(&mut cmd)
}

fn strings(items: &[&str]) -> Vec<String> {
    items.iter().map(|s| (*s).to_string()).collect()
}

/// Exports the data, trains both scorers round by round, and publishes them.
pub fn train(root: &Path, recipe: &Recipe) -> Result<()> {
    let start = Instant::now();
    if recipe.round0_from.is_some() && recipe.only.as_deref() != Some("generalising") {
        anyhow::bail!(
            "--round0-from applies to the generalising scorer only: add --only generalising"
        );
    }
    let data = root.join("target/learned-data");
    let work = match &recipe.experiment {
        Some(name) => root.join("target/experiments").join(name),
        None => root.join("target/learned-work"),
    };
    std::fs::create_dir_all(&data)?;
    std::fs::create_dir_all(&work)?;
    // Search data of an earlier run belongs to other scorers.
    for dir in [&data, &work] {
        for entry in std::fs::read_dir(dir)? {
            let path = entry?.path();
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
            if name.is_some_and(|n| n.starts_with("search.r")) {
                std::fs::remove_file(&path)?;
            }
        }
    }
    let vocabulary = Vocabulary::standard()?;
    let kinds: Vec<&str> = match recipe.only.as_deref() {
        Some(kind) => vec![kind],
        None => vec!["generalising", "vocabulary"],
    };
    for &kind in &kinds {
        for split in [Split::Navtest, Split::Navhard] {
            for (subset, n, tag) in [
                (Subset::Train, recipe.scenes, "train"),
                (Subset::Val, recipe.val_scenes, "val"),
            ] {
                let path = data.join(format!("{kind}.{}.{tag}.safetensors", split_name(split)));
                let cfg = dataset(kind, split, subset, n, recipe.closing_negatives)?;
                assert_eq!(
                    cfg.per_scene(),
                    PER_SCENE,
                    "every set has 64 rows per scene"
                );
                export_once(&path, &cfg, &vocabulary)?;
            }
        }
    }
    let python = crate::fixtures::venv(root)?;
    let members = recipe.members.to_string();
    let seeds = [
        "--perception-seed".to_string(),
        PERCEPTION_SEED.to_string(),
        "--planner-seed".to_string(),
        TRAIN_PLANNER_SEED.to_string(),
    ];
    for &kind in &kinds {
        let kind_start = Instant::now();
        let val = [format!("{kind}.*.val.safetensors")];
        let mut train = vec![format!("{kind}.*.train.safetensors")];
        let rounds = if kind == "generalising" {
            recipe.rounds
        } else {
            0
        };
        // With --round0-from (checked above to be the generalising scorer's alone) round 0 is
        // copied, not trained.
        let first_round = match &recipe.round0_from {
            Some(from) => {
                let from = root.join("target/experiments").join(from);
                copy_round_zero(&from, &work, recipe.members)?;
                1
            }
            None => 0,
        };
        for round in first_round..=rounds {
            if round > 0 {
                // Search in the loop with the previous round's ensemble: label what it visits.
                let stem = work.join(format!("search.r{round}"));
                let module = work.join(format!("{kind}.r{}.pt", round - 1));
                let mut args = vec![
                    "--module".to_string(),
                    module.display().to_string(),
                    "--subset".into(),
                    "train".into(),
                    "--scenes".into(),
                    recipe.search_scenes.to_string(),
                    "--out".into(),
                    stem.display().to_string(),
                ];
                args.extend(seeds.iter().cloned());
                search_data(root, &args)?;
                // train.py joins patterns to --data; an absolute one stands for itself.
                train.push(
                    work.join(format!("search.r{round}.*.safetensors"))
                        .display()
                        .to_string(),
                );
            }
            let mut args = strings(&["fit", "--kind", kind, "--data"]);
            args.push(data.display().to_string());
            args.extend(["--work".into(), work.display().to_string()]);
            args.push("--train".into());
            args.extend(train.iter().cloned());
            args.push("--val".into());
            args.extend(val.iter().cloned());
            args.extend(strings(&[
                "--round",
                &round.to_string(),
                "--members",
                &members,
                "--rank-weight",
                &recipe.rank_weight.to_string(),
                "--aux-weight",
                &recipe.aux_weight.to_string(),
                "--distil",
                &recipe.distil.to_string(),
            ]));
            if let Some(seed) = recipe.seed {
                args.extend(["--seed".into(), seed.to_string()]);
            }
            let steps = if round == 0 {
                recipe.steps
            } else {
                args.push("--init".into());
                recipe.round_steps
            };
            args.extend(["--steps".into(), steps.to_string()]);
            train_py(root, &python, &args)?;
            // How the round's scorer judges its own search's samples on validation scenes.
            let report_scenes = if round == rounds || recipe.experiment.is_some() {
                recipe.val_scenes
            } else {
                recipe.round_report_scenes
            };
            let mut report = vec![
                "--module".to_string(),
                work.join(format!("{kind}.r{round}.pt"))
                    .display()
                    .to_string(),
                "--subset".into(),
                "val".into(),
                "--scenes".into(),
                report_scenes.to_string(),
                "--report".into(),
                work.join(format!("{kind}.r{round}.report.json"))
                    .display()
                    .to_string(),
            ];
            report.extend(seeds.iter().cloned());
            search_data(root, &report)?;
        }
        if recipe.experiment.is_some() {
            eprintln!(
                "train-scorers: experiment {kind} done in {:.1} min; reports in {}",
                kind_start.elapsed().as_secs_f64() / 60.0,
                work.display()
            );
            continue;
        }
        let mut args = strings(&["publish", "--kind", kind, "--data"]);
        args.push(data.display().to_string());
        args.extend(["--work".into(), work.display().to_string()]);
        args.extend([
            "--out".into(),
            root.join("fixtures/learned").display().to_string(),
        ]);
        args.extend(strings(&["--round", &rounds.to_string(), "--golden-from"]));
        args.push(format!("{kind}.navtest.val.safetensors"));
        args.extend([
            "--total-seconds".into(),
            format!("{:.0}", kind_start.elapsed().as_secs_f64()),
        ]);
        if recipe.only.is_none() && Some(&kind) == kinds.last() {
            // The whole run so far (exports, every scorer): what the time budget is about.
            args.extend([
                "--run-seconds".into(),
                format!("{:.0}", start.elapsed().as_secs_f64()),
            ]);
        }
        train_py(root, &python, &args)?;
    }
    eprintln!(
        "train-scorers: done in {:.1} min",
        start.elapsed().as_secs_f64() / 60.0
    );
    Ok(())
}

/// Copies the round-0 generalising ensemble of the experiment in `from` (module, normaliser,
/// members' states, record and validation report) into `work`.
fn copy_round_zero(from: &Path, work: &Path, members: usize) -> Result<()> {
    let mut files: Vec<String> = ["pt", "norm.pt", "json", "report.json"]
        .iter()
        .map(|ext| format!("generalising.r0.{ext}"))
        .collect();
    files.extend((0..members).map(|m| format!("generalising.r0.m{m}.state")));
    for name in &files {
        let source = from.join(name);
        if !source.is_file() {
            anyhow::bail!(
                "--round0-from: {} is missing; run that experiment's round 0 with --members \
                 {members} first",
                source.display()
            );
        }
    }
    for name in &files {
        std::fs::copy(from.join(name), work.join(name))?;
    }
    eprintln!("train-scorers: round 0 from {}", from.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closing negatives replace position perturbations one for one: up to the seven a
    /// generalising scene has, every set keeps 64 rows; one more is a typed error (it used to
    /// wrap around to billions of rows and exhaust memory).
    #[test]
    fn closing_negatives_beyond_the_position_rows_are_refused() {
        for closing in 0..=7 {
            let cfg = dataset("generalising", Split::Navhard, Subset::Train, 1, closing).unwrap();
            assert_eq!(cfg.per_scene(), PER_SCENE);
            assert_eq!(cfg.closing_negatives, closing);
        }
        let err = dataset("generalising", Split::Navhard, Subset::Train, 1, 8).unwrap_err();
        assert!(err.to_string().contains("at most 7"), "{err}");
    }

    /// A set is reused for the same config and build only: another build (changed scene or
    /// label code) or another config exports it afresh.
    #[test]
    fn round_zero_sets_are_reused_only_by_the_build_that_wrote_them() {
        let dir = std::env::temp_dir().join(format!("toad-export-once-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("set.safetensors");
        let cfg = dataset("vocabulary", Split::Navtest, Subset::Val, 1, 0).unwrap();
        let other = dataset("vocabulary", Split::Navtest, Subset::Val, 2, 0).unwrap();
        let exports = std::cell::Cell::new(0);
        let export = |cfg: &DatasetConfig, build: u64| {
            export_unless_current(&path, cfg, build, || {
                exports.set(exports.get() + 1);
                std::fs::write(&path, b"rows")?;
                Ok(1)
            })
            .unwrap()
        };

        export(&cfg, 1);
        assert_eq!(exports.get(), 1, "no set yet: exported");
        export(&cfg, 1);
        assert_eq!(exports.get(), 1, "same config and build: reused");
        export(&cfg, 2);
        assert_eq!(exports.get(), 2, "another build: exported again");
        export(&other, 2);
        assert_eq!(exports.get(), 3, "another config: exported again");
        let record = std::fs::read_to_string(path.with_extension("config")).unwrap();
        assert_eq!(record, export_record(&other, 2));
        std::fs::remove_file(&path).unwrap();
        export(&other, 2);
        assert_eq!(exports.get(), 4, "a record without its set: exported again");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// `--round0-from` copies every file round 1 reads (the members' states among them) and
    /// refuses, naming the file, an experiment that lacks one (e.g. run with fewer members).
    #[test]
    fn round_zero_is_copied_whole_or_refused() {
        let root = std::env::temp_dir().join(format!("toad-round0-{}", std::process::id()));
        let (from, work) = (root.join("from"), root.join("work"));
        std::fs::create_dir_all(&from).unwrap();
        std::fs::create_dir_all(&work).unwrap();
        // Round 0 of a two-member run.
        let files = [
            "pt",
            "norm.pt",
            "json",
            "report.json",
            "m0.state",
            "m1.state",
        ];
        for name in files {
            std::fs::write(from.join(format!("generalising.r0.{name}")), name).unwrap();
        }
        copy_round_zero(&from, &work, 2).unwrap();
        for name in files {
            let copied = std::fs::read_to_string(work.join(format!("generalising.r0.{name}")));
            assert_eq!(copied.unwrap(), name);
        }
        let err = copy_round_zero(&from, &root.join("other"), 3).unwrap_err();
        assert!(
            err.to_string()
                .contains("generalising.r0.m2.state is missing"),
            "{err}"
        );
        std::fs::remove_dir_all(&root).unwrap();
    }
}
