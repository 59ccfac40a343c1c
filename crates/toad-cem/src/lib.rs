//! A model-agnostic Cross-Entropy Method (CEM) that maximises a batch objective over R^d with a
//! diagonal Gaussian N(μ, diag(σ²)), seeded, optionally box-bounded, with a per-dimension std
//! floor ε and smoothing α.
//!
//! Each iteration draws M samples x = μ + σ·ξ (clamped to the bounds), lets the caller value the
//! whole population in one call, keeps the E highest-valued rows (the elites) and refits
//! μ ← α·mean(elites) + (1−α)·μ, σ ← α·max(std(elites), ε) + (1−α)·σ (TOAD §3; the paper uses
//! M = 64, E = 8, α = 1, see [`CemConfig::default`]). The crate knows nothing about driving:
//! the caller maps R^d to whatever it optimises.
//!
//! ```
//! use toad_cem::{Cem, CemConfig, PerSample};
//!
//! // Maximise −‖x − c‖² over R^4 from a warm start near c.
//! let c = [1.0, -2.0, 0.5, 3.0];
//! let mut objective = PerSample::new(|x: &[f64]| {
//!     -x.iter().zip(&c).map(|(a, b)| (a - b) * (a - b)).sum::<f64>()
//! });
//! let mut cem = Cem::new(CemConfig::default(), &[0.5, -1.5, 0.0, 2.5], &[0.5; 4], 42)?
//!     .with_floor(&[1e-9; 4])?
//!     .with_bounds(&[-5.0; 4], &[5.0; 4])?;
//! let stats = cem.run(&mut objective, 30).expect("the objective cannot fail");
//! assert!(stats.last().unwrap().best_value > -1e-6);
//! for (mu, target) in cem.mean().iter().zip(&c) {
//!     assert!((mu - target).abs() < 1e-3);
//! }
//! # Ok::<(), toad_cem::CemError>(())
//! ```
//!
//! For a loop of its own (e.g. to repair samples before evaluating them) call
//! [`Cem::sample`], evaluate, then [`Cem::refit`]. Nothing allocates after construction except
//! the statistics vector of [`Cem::run`]; [`Cem::reset`] reuses a CEM for a new problem of the
//! same size.

mod batch_objective;
mod cem;
mod config;
mod error;
mod normal;
mod stats;
mod ziggurat_tables;

pub use batch_objective::{BatchObjective, Counting, FnObjective, PerSample};
pub use cem::{Cem, Layout};
pub use config::CemConfig;
pub use error::{CemError, RunError};
pub use stats::IterationStats;
