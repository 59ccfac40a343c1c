//! Runs a PyTorch-trained scorer head, exported as TorchScript, as TOAD's reward on CPU.
//!
//! [`TorchScorer`] loads a TorchScript module that follows the contract of
//! `docs/scorer-contract.md` (an `encode` run once per frame, a `forward` scoring `[M, n_p, 3]`
//! float32 trajectories in the ego rear-axle frame, higher is better, and optionally
//! `sub_scores` and a multi-frame `forward_frames`), checks it with a dry run, and implements
//! [`toad_reward::Scorer`] on top of it through [tch](https://docs.rs/tch) and libtorch 2.15.0.
//!
//! An ensemble module (N members, `num_members` and `member_scores`) is also a
//! [`toad_reward::MemberScorer`] scoring every member in one call, so that
//! `toad_reward::Ensemble::new(scorer, kappa)` is a reward of mean − κ·std over the members. A
//! module may declare the observation layout it reads (`observation_layout`), and
//! [`LoadOptions::expect_observation_layout`] refuses one made for other observations.
//!
//! Where a head is exported several ways (float32, a bf16 network, …), [`select_fastest`] picks
//! at load the one that is fastest on this machine among those whose ranking agrees with the
//! reference export (Spearman ρ ≥ 0.99 by default), and reports each one's time and agreement.
//!
//! Building needs libtorch: `cargo xtask libtorch` installs it under `target/` and prints the
//! `LIBTORCH` and `LD_LIBRARY_PATH` to use; `cargo xtask test` does it by itself. This crate's
//! build script bakes the libtorch library folder into its own test, bench and example binaries
//! as an rpath, so they start without `LD_LIBRARY_PATH`; a binary of another crate that links
//! this one needs `LD_LIBRARY_PATH` (or an rpath of its own).
//!
//! On glibc, [`MallocSettings::KEEP_FREED`]`.apply()` at start-up keeps a big call's freed
//! intermediates mapped for the next call, where glibc's default may return them to the
//! operating system and fault them in again page by page (docs/scorer-contract.md, "Memory
//! between calls").
//!
//! Calls run under `no_grad` (tch 0.27 has no inference-mode guard) with the module in eval
//! mode. Errors are [`TorchScorerError`]s; through the [`toad_reward::Scorer`] trait they become
//! `RewardError::Scorer` with the typed error as their source.
//!
//! ```
//! use toad_kin::Pose;
//! use toad_reward::{Scorer, TrajectoryBatch};
//! use toad_scorer_torch::{TorchScorer, tch::Tensor};
//!
//! let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scorers/small.pt");
//! let mut scorer = TorchScorer::options().intra_op_threads(1).load(path)?;
//! assert_eq!(scorer.steps(), 8);
//!
//! // The small fixture's observation: 16 scene tokens of width 32, and an 11-value ego status.
//! let observation = [Tensor::zeros([16, 32], tch::kind::FLOAT_CPU), Tensor::zeros([11], tch::kind::FLOAT_CPU)];
//! let features = scorer.encode(&observation)?;
//!
//! // Two trajectories of 8 poses: one straight ahead at 5 m/s, one standing still.
//! let mut poses: Vec<Pose> = (1..=8).map(|t| Pose::new(2.5 * t as f64, 0.0, 0.0)).collect();
//! poses.extend([Pose::default(); 8]);
//! let mut scores = [0.0; 2];
//! scorer.score(&features, TrajectoryBatch::new(&poses, 8)?, &mut scores)?;
//! assert!(scores.iter().all(|s| s.is_finite()));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod error;
mod malloc;
mod scorer;
mod select;

pub use error::TorchScorerError;
pub use malloc::{MAX_MMAP_THRESHOLD, MAX_TRIM_THRESHOLD, MallocSettings};
pub use scorer::{
    LoadOptions, MAX_MEMBERS, MAX_POSES, ScoreStats, TorchFeatures, TorchScorer,
    set_intra_op_threads, set_jit_profiling,
};
pub use select::{SelectOptions, Selection, Variant, VariantReport, select_fastest};
/// The tch version this crate is built on, for making observation tensors.
pub use tch;
