//! The paired statistics of the ablation tables: a variant against vanilla on the same scenes.
//!
//! - the paired difference's mean and standard error (sample standard deviation of the
//!   per-scene differences over √n);
//! - a percentile bootstrap 95 % interval of that mean: [`BOOTSTRAP_RESAMPLES`] resamples of
//!   the n per-scene differences, drawn with replacement by a [`Pcg64Mcg`] seeded with
//!   [`BOOTSTRAP_SEED`] (the same draws for every row, so rows are resampled over the same
//!   scenes), the 2.5 % and 97.5 % quantiles of the resampled means (linear interpolation
//!   between order statistics).

use rand::{RngCore, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// Resamples of the bootstrap interval.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;
/// Seed of the bootstrap's generator (every table, every row).
pub const BOOTSTRAP_SEED: u64 = 0x0B00_7575;

/// Mean and standard error of the per-scene differences `d` (NaN, NaN without any; the
/// standard error is 0 for one difference).
pub fn mean_stderr(d: &[f64]) -> (f64, f64) {
    let n = d.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = d.iter().sum::<f64>() / n as f64;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n as f64 - 1.0).max(1.0);
    (mean, (var / n as f64).sqrt())
}

/// A percentile bootstrap interval of the mean of `d`: `resamples` means of `d.len()` draws
/// with replacement, their `(1 − level) / 2` and `(1 + level) / 2` quantiles. `None` with fewer
/// than two values or no resamples (no interval to speak of).
pub fn bootstrap_interval(
    d: &[f64],
    resamples: usize,
    level: f64,
    seed: u64,
) -> Option<(f64, f64)> {
    let n = d.len();
    if n < 2 || resamples == 0 || !(0.0..1.0).contains(&level) {
        return None;
    }
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| {
            let sum: f64 = (0..n).map(|_| d[index_below(&mut rng, n)]).sum();
            sum / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let tail = (1.0 - level) / 2.0;
    Some((quantile(&means, tail), quantile(&means, 1.0 - tail)))
}

/// The ablation's interval: 95 %, [`BOOTSTRAP_RESAMPLES`] resamples, [`BOOTSTRAP_SEED`].
pub fn bootstrap95(d: &[f64]) -> Option<(f64, f64)> {
    bootstrap_interval(d, BOOTSTRAP_RESAMPLES, 0.95, BOOTSTRAP_SEED)
}

/// Whether an interval lies wholly on one side of 0.
pub fn excludes_zero(interval: Option<(f64, f64)>) -> bool {
    interval.is_some_and(|(lo, hi)| lo > 0.0 || hi < 0.0)
}

/// A uniform index in `0..n` from one 64-bit draw (multiply and shift: spelled out here rather
/// than left to `rand`'s range sampling, so the draws are the same whatever its version).
fn index_below(rng: &mut Pcg64Mcg, n: usize) -> usize {
    ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize
}

/// The `q` quantile of sorted values, linearly interpolated between order statistics.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (pos - lo as f64) * (sorted[hi] - sorted[lo])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn differences() -> Vec<f64> {
        // A spread of differences, mostly positive.
        (0..40)
            .map(|i| ((i * 37) % 23) as f64 / 23.0 - 0.3)
            .collect()
    }

    #[test]
    fn the_interval_is_the_same_for_a_seed_and_moves_with_it() {
        let d = differences();
        let a = bootstrap_interval(&d, 2000, 0.95, 5).unwrap();
        assert_eq!(a, bootstrap_interval(&d, 2000, 0.95, 5).unwrap());
        assert_ne!(a, bootstrap_interval(&d, 2000, 0.95, 6).unwrap());
        assert_eq!(bootstrap95(&d), bootstrap95(&d));
    }

    #[test]
    fn the_interval_holds_the_mean() {
        let d = differences();
        let (mean, se) = mean_stderr(&d);
        let (lo, hi) = bootstrap95(&d).unwrap();
        assert!(lo < mean && mean < hi, "{lo} {mean} {hi}");
        // About ±1.96 standard errors wide, as the normal approximation has it.
        let width = (hi - lo) / (2.0 * se);
        assert!((1.6..2.3).contains(&width), "{width}");
    }

    #[test]
    fn a_constant_difference_gives_a_zero_width_interval_at_it() {
        let d = vec![0.125; 17];
        assert_eq!(bootstrap95(&d), Some((0.125, 0.125)));
        assert!(excludes_zero(bootstrap95(&d)));
        let zero = vec![0.0; 17];
        assert_eq!(bootstrap95(&zero), Some((0.0, 0.0)));
        assert!(!excludes_zero(bootstrap95(&zero)));
    }

    #[test]
    fn a_clearly_positive_difference_excludes_zero_and_a_centred_one_does_not() {
        let positive: Vec<f64> = differences().iter().map(|x| x + 0.5).collect();
        let interval = bootstrap95(&positive);
        assert!(excludes_zero(interval), "{interval:?}");
        assert!(interval.unwrap().0 > 0.0);
        let centred: Vec<f64> = (0..40)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        assert!(!excludes_zero(bootstrap95(&centred)));
    }

    #[test]
    fn too_little_data_gives_no_interval() {
        assert_eq!(bootstrap95(&[]), None);
        assert_eq!(bootstrap95(&[0.3]), None);
        assert_eq!(bootstrap_interval(&[0.1, 0.2], 0, 0.95, 1), None);
        assert!(!excludes_zero(None));
        let (m, se) = mean_stderr(&[0.3]);
        assert_eq!((m, se), (0.3, 0.0));
        assert!(mean_stderr(&[]).0.is_nan());
    }

    #[test]
    fn indices_stay_below_n() {
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        for n in [1, 2, 3, 140] {
            assert!((0..1000).all(|_| index_below(&mut rng, n) < n));
        }
    }
}
