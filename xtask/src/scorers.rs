//! `cargo xtask train-scorers`: exports the two training sets from toad-sim, trains the
//! generalising and the fixed-vocabulary scorer with `fixtures/learned/train.py` in
//! target/torch-venv, and exports both to TorchScript with a manifest under fixtures/learned/.
//!
//! The two sets differ only in which trajectories they hold (same scenes, same architecture,
//! same budget, fixed seeds):
//! - generalising: per scene the imitation planner's 16 proposals, 16 control-space and 15
//!   position-space perturbations around them, 16 samples drawn as a TOAD search's population
//!   around one of them would be, and the expert (64 rows);
//! - fixed-vocabulary: 64 trajectories of the standard vocabulary, nothing else.

use std::path::Path;
use std::process::Command;

use anyhow::{Context, Result};
use toad_sim::{
    DatasetConfig, ImitationFlaws, PerturbationBases, Split, Subset, Vocabulary, export_dataset,
};

/// Proposals of the on-the-fly planner, here and in the ablation (`crate::ablate`).
pub const IMITATION_PROPOSALS: usize = 16;
/// Seed of the imitation planner whose proposals the generalising set holds. The ablation's
/// planner uses another seed, and other scenes (the test subsets).
const TRAIN_PLANNER_SEED: u64 = 0x7EA1;
/// Perception seed of the exported tokens.
const PERCEPTION_SEED: u64 = 0x5EE;
/// Trajectories per scene in both sets.
const PER_SCENE: usize = 64;

/// The two training sets, by name.
pub fn dataset(kind: &str, subset: Subset, n_scenes: usize) -> DatasetConfig {
    let split = Split::Navtest;
    let common = DatasetConfig {
        split,
        n_scenes,
        seed: subset.base_seed(split),
        perception_seed: PERCEPTION_SEED,
        ..DatasetConfig::default()
    };
    if kind == "vocabulary" {
        DatasetConfig {
            from_vocabulary: PER_SCENE,
            control_perturbations: 0,
            position_perturbations: 0,
            include_expert: false,
            ..common
        }
    } else {
        DatasetConfig {
            from_vocabulary: 0,
            bases: PerturbationBases::Imitation {
                proposals: IMITATION_PROPOSALS,
                flaws: ImitationFlaws::default(),
                seed: TRAIN_PLANNER_SEED,
            },
            control_perturbations: 16,
            search_samples: 16,
            position_perturbations: PER_SCENE - IMITATION_PROPOSALS - 16 - 16 - 1,
            include_expert: true,
            ..common
        }
    }
}

/// Exports the data into target/learned-data and trains both scorers into fixtures/learned.
pub fn train(
    root: &Path,
    scenes: usize,
    val_scenes: usize,
    epochs: usize,
    only: Option<&str>,
) -> Result<()> {
    let data = root.join("target/learned-data");
    std::fs::create_dir_all(&data)?;
    let vocabulary = Vocabulary::standard()?;
    let kinds = match only {
        Some(kind) => vec![kind],
        None => vec!["generalising", "vocabulary"],
    };
    for &kind in &kinds {
        for (subset, n, tag) in [
            (Subset::Train, scenes, "train"),
            (Subset::Val, val_scenes, "val"),
        ] {
            let path = data.join(format!("{kind}.{tag}.safetensors"));
            let cfg = dataset(kind, subset, n);
            assert_eq!(
                cfg.per_scene(),
                PER_SCENE,
                "both sets have 64 rows per scene"
            );
            let rows = export_dataset(&path, &cfg, &vocabulary)
                .with_context(|| format!("exporting {}", path.display()))?;
            eprintln!("train-scorers: {rows} rows → {}", path.display());
        }
    }
    let python = crate::fixtures::venv(root)?;
    let script = root.join("fixtures/learned/train.py");
    let mut cmd = Command::new(&python);
    cmd.arg(&script)
        .arg("--data")
        .arg(&data)
        .arg("--out")
        .arg(root.join("fixtures/learned"))
        .arg("--epochs")
        .arg(epochs.to_string());
    if let Some(kind) = only {
        // Alone, one model gets both cores.
        cmd.args(["--only", kind, "--threads", "2"]);
    }
    crate::run(&mut cmd)
}
