//! What every experiment shares: the noisy oracle that serves as the reference reward, and the
//! names of the sub-metric columns the tables report.

use toad_sim::{MetricKind, OracleScorer};

/// σ of the noisy oracle: the true metric plus N(0, σ²), in metric units (score points / 100).
pub const ORACLE_NOISE: f64 = 0.05;
/// The seed of that noise in the reference rows.
pub const ORACLE_SEED: u64 = 7;

/// The reference reward of the ablation and the inverse study: `metric` plus seeded noise.
pub fn noisy_oracle(metric: MetricKind) -> OracleScorer {
    OracleScorer::noisy(metric, ORACLE_NOISE, ORACLE_SEED)
}

/// The sub-metric columns of every table (v1 TTC and EP under PDMS, v2 under EPDMS), and the
/// scorer heads reported against them.
pub const SUB_METRIC_NAMES: [&str; 5] = ["NC", "DAC", "TTC", "EP", "C"];
