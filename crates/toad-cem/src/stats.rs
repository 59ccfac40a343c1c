use serde::{Deserialize, Serialize};

/// What one [`Cem::refit`](crate::Cem::refit) saw and did.
///
/// Values are ranked with non-finite ones (NaN, +∞, −∞) below every finite one, ties broken by
/// the lower row index.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationStats {
    /// The value of the best-ranked row (non-finite only when every value is).
    pub best_value: f64,
    /// The row index of the best-ranked sample.
    pub best_index: usize,
    /// The mean of the finite values of the population; NaN if there are none.
    pub mean_value: f64,
    /// The mean of the finite values among the E elites; NaN if there are none.
    pub elite_mean_value: f64,
    /// The value of the E-th ranked row (the weakest elite).
    pub worst_elite_value: f64,
    /// How many of the M values were non-finite.
    pub non_finite: usize,
    /// The mean over dimensions of the refitted σ.
    pub elite_spread: f64,
}
