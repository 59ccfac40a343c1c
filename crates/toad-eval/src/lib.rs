//! Experiments on toad-sim with the learned TorchScript scorers: the paper's ablation tables and the scorer-quality report.
//!
//! This crate links libtorch (through toad-scorer-torch), so it is not a default workspace
//! member; `cargo xtask ablate` and `cargo xtask scorers` provision libtorch and run its
//! binary. The pieces a planner engineer may reuse are the learned-scorer adapters:
//! [`SceneScorer`] (a [`toad_scorer_torch::TorchScorer`] that perceives a toad-sim scene and
//! scores in sets of the training size), [`LearnedRanker`] (the same as a planner's ranker) and
//! [`Recording`] (a scorer wrapper that keeps every trajectory a search asks about).

mod ablate;
pub mod closed_loop;
pub mod inverse;
mod learned;
pub mod plot;
pub mod predicted;
mod quality;
mod reference;
pub mod reward_quality;
mod search_data;
pub mod sources;
pub mod synthetic;
pub mod two_stage;

pub use ablate::{
    AblationFigures, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, IMITATION_PROPOSALS, PLANNER_SEED,
    Reward, SceneRecord, Selection, Shard, ShardError, VOCABULARY_SETTINGS_TABLE, ablate,
    ablate_records, ablation_figures, bootstrap_interval, cem_evolution,
    markdown as ablation_markdown, merge, metric_name, metric_of, pick_scenes, read_records,
    vocabulary_settings, write_csv, write_jsonl,
};
pub use learned::{
    Learned, LearnedRanker, PerWorker, PooledRanker, Recording, SceneScorer, ScorerPool,
    TRAINED_SET_SIZE, WEIGHTS_V1, WEIGHTS_V2,
};
pub use quality::report as scorer_report;
pub use search_data::{ROWS_PER_SCENE, SearchData, search_data, split_path};
