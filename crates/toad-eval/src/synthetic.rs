//! Synthetic rewards with a controlled error around the oracle: the true metric plus σ times an
//! error that is either independent per trajectory or a smooth function of the trajectory.
//!
//! The two kinds bracket what a learned scorer's error can look like. An i.i.d. error (as
//! [`OracleScorer::noisy`]) is the same for one trajectory every time it is asked, but two
//! trajectories a centimetre apart get independent errors, so the search cannot climb it. A
//! network's error is smooth: nearby trajectories get nearby errors, and an optimiser finds and
//! follows the direction in which the error grows. The smooth error here is a random smooth
//! function of the trajectory, drawn once per scene:
//!
//! ```text
//! g(τ) = √(2/J) · Σ_j cos(w_j · φ(τ) + b_j),   w_j ~ N(0, I/ℓ²),  b_j ~ U[0, 2π),  J = 64
//! φ(τ) = (x_1, y_1, L_θ·θ_1, …, x_8, y_8, L_θ·θ_8) / √8      (metres; L_θ = 5 m)
//! ```
//!
//! For a fixed τ, g(τ) has mean 0 and variance 1 over the draw of (w, b); for fixed (w, b) its
//! covariance between two trajectories approaches exp(−d²/(2ℓ²)) with d = ‖φ(τ) − φ(τ')‖, the
//! RMS distance of their poses (headings counted as the lateral offset they make over 5 m). With
//! ℓ = 2 m, trajectories whose poses are 0.5 m apart (RMS) have errors correlated at 0.97, 2 m
//! at 0.61 and 6 m at 0.01: about the spread of one CEM search's samples at urban speeds, so
//! within a search the error is a landscape with a few bumps the search can climb.

use std::cell::RefCell;
use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use toad::{Pose, RewardError, Scorer, TrajectoryBatch};
use toad_sim::{MetricKind, OracleScorer, SceneEval};

/// Number of random Fourier features J.
pub const SMOOTH_FEATURES: usize = 64;
/// Correlation length ℓ of the smooth error, in metres of RMS pose distance.
pub const SMOOTH_LENGTH: f64 = 2.0;
/// The length a heading difference counts as (m per rad) in φ.
pub const HEADING_LENGTH: f64 = 5.0;
/// Poses per trajectory φ is defined for (NAVSIM's 8 at 0.5 s).
const POSES: usize = 8;
/// Dimensions of φ.
const DIMS: usize = 3 * POSES;

/// How a synthetic reward errs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// Independent N(0, 1) per trajectory ([`iid_error`]: a deterministic function of seed,
    /// scene and the trajectory's bits, as [`OracleScorer::noisy`]'s noise).
    Iid,
    /// The smooth random function g(τ) of the module docs, drawn per scene.
    Smooth,
}

impl ErrorKind {
    /// Both, in table order.
    pub const ALL: [ErrorKind; 2] = [ErrorKind::Iid, ErrorKind::Smooth];

    /// A name for tables and legends.
    pub fn label(self) -> &'static str {
        match self {
            ErrorKind::Iid => "i.i.d.",
            ErrorKind::Smooth => "smooth",
        }
    }
}

/// A fixed random smooth function of a trajectory with unit variance (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct SmoothError {
    /// J × 24 frequencies, row-major.
    frequencies: Vec<f64>,
    /// J phases.
    phases: Vec<f64>,
}

impl SmoothError {
    /// The function for `seed` (one per scene: the caller mixes the scene's seed in).
    pub fn new(seed: u64) -> Self {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let frequencies = (0..SMOOTH_FEATURES * DIMS)
            .map(|_| {
                let z: f64 = StandardNormal.sample(&mut rng);
                z / SMOOTH_LENGTH
            })
            .collect();
        let phases = (0..SMOOTH_FEATURES)
            .map(|_| rng.random_range(0.0..std::f64::consts::TAU))
            .collect();
        Self {
            frequencies,
            phases,
        }
    }

    /// The function drawn for `scene` under `seed`.
    pub fn for_scene(seed: u64, scene: &SceneEval) -> Self {
        Self::new(mix(seed, scene.id.seed))
    }

    /// g(τ) for 8 poses; `None` for another length (φ is defined for NAVSIM's horizon).
    pub fn value(&self, poses: &[Pose]) -> Option<f64> {
        let phi = features(poses)?;
        let mut sum = 0.0;
        for (w, b) in self.frequencies.chunks_exact(DIMS).zip(&self.phases) {
            let dot: f64 = w.iter().zip(&phi).map(|(a, x)| a * x).sum();
            sum += (dot + b).cos();
        }
        Some((2.0 / SMOOTH_FEATURES as f64).sqrt() * sum)
    }
}

/// φ(τ): the flattened poses in metres, headings as lateral metres over [`HEADING_LENGTH`],
/// scaled by 1/√8 so that ‖φ(τ) − φ(τ')‖ is an RMS distance per pose.
fn features(poses: &[Pose]) -> Option<[f64; DIMS]> {
    if poses.len() != POSES {
        return None;
    }
    let scale = 1.0 / (POSES as f64).sqrt();
    let mut phi = [0.0; DIMS];
    for (k, p) in poses.iter().enumerate() {
        phi[3 * k] = scale * p.x;
        phi[3 * k + 1] = scale * p.y;
        phi[3 * k + 2] = scale * HEADING_LENGTH * p.heading;
    }
    Some(phi)
}

/// Mixes the reward's seed with a scene's (SplitMix64's finaliser).
fn mix(seed: u64, scene_seed: u64) -> u64 {
    let mut z = (seed ^ scene_seed.rotate_left(17)).wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The i.i.d. error's z ~ N(0, 1) for one trajectory: a deterministic function of the seed, the
/// scene's seed and the trajectory's bits (the law of [`OracleScorer::noisy`]'s noise; its own
/// stream, so that the truth is computed once per trajectory).
pub fn iid_error(seed: u64, scene_seed: u64, poses: &[Pose]) -> f64 {
    let mut h = mix(seed ^ 0x1D1D_0000, scene_seed);
    for p in poses {
        for v in [p.x, p.y, p.heading] {
            h = mix(h, v.to_bits());
        }
    }
    StandardNormal.sample(&mut Pcg64Mcg::seed_from_u64(h))
}

/// The true metric plus σ times an error of one [`ErrorKind`]: a [`Scorer`] over toad-sim
/// scenes that stands in for a learned scorer of known quality. A trajectory the oracle cannot
/// score gets 0 (plus the error), as [`OracleScorer`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyntheticReward {
    /// The true metric it perturbs.
    pub metric: MetricKind,
    /// How it errs.
    pub kind: ErrorKind,
    /// σ, in metric units (score points / 100).
    pub sigma: f64,
    /// Seed of the error (the same seed gives the same error field at every σ).
    pub seed: u64,
}

/// Per-frame features of a [`SyntheticReward`]: the scene, for the smooth error its g, and the
/// true metric of every trajectory scored so far in call order (an experiment that needs the
/// truth of the samples reads it here instead of simulating them a second time).
#[derive(Debug, Clone)]
pub struct SyntheticFeatures {
    scene: Arc<SceneEval>,
    smooth: Option<SmoothError>,
    truths: RefCell<Vec<f64>>,
}

impl SyntheticFeatures {
    /// The true metric of every trajectory scored with these features, in call order.
    pub fn truths(&self) -> Vec<f64> {
        self.truths.borrow().clone()
    }
}

impl SyntheticReward {
    /// A reward for `metric` erring by σ·`kind`.
    pub fn new(metric: MetricKind, kind: ErrorKind, sigma: f64, seed: u64) -> Self {
        Self {
            metric,
            kind,
            sigma,
            seed,
        }
    }
}

impl Scorer for SyntheticReward {
    type Observation = SceneEval;
    type Features = SyntheticFeatures;

    fn encode(&mut self, scene: &SceneEval) -> Result<SyntheticFeatures, RewardError> {
        if !(self.sigma.is_finite() && self.sigma >= 0.0) {
            return Err(RewardError::scorer(format!(
                "synthetic reward: σ must be finite and ≥ 0, got {}",
                self.sigma
            )));
        }
        let smooth = (self.kind == ErrorKind::Smooth && self.sigma > 0.0)
            .then(|| SmoothError::for_scene(self.seed, scene));
        Ok(SyntheticFeatures {
            scene: Arc::new(scene.clone()),
            smooth,
            truths: RefCell::new(Vec::new()),
        })
    }

    fn score(
        &mut self,
        features: &SyntheticFeatures,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        batch.check_scores(scores)?;
        let scene = &features.scene;
        let mut truths = features.truths.borrow_mut();
        for (s, t) in scores.iter_mut().zip(batch.iter()) {
            let truth = OracleScorer::exact(self.metric).score_one(scene, t);
            let error = if self.sigma == 0.0 {
                0.0
            } else {
                match &features.smooth {
                    // A horizon φ is not defined for cannot be judged: NaN ranks last.
                    Some(g) => g.value(t).map_or(f64::NAN, |g| self.sigma * g),
                    None => self.sigma * iid_error(self.seed, scene.id.seed, t),
                }
            };
            truths.push(truth);
            *s = truth + error;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trajectory from a speed, yaw rate and lateral offset (a circular arc shifted sideways).
    fn arc(speed: f64, yaw_rate: f64, offset: f64) -> Vec<Pose> {
        let (mut x, mut y, mut h) = (0.0, offset, 0.0);
        (0..POSES)
            .map(|_| {
                h += 0.5 * yaw_rate;
                x += 0.5 * speed * h.cos();
                y += 0.5 * speed * h.sin();
                Pose::new(x, y, h)
            })
            .collect()
    }

    fn uniform(state: &mut Pcg64Mcg, lo: f64, hi: f64) -> f64 {
        state.random_range(lo..hi)
    }

    fn correlation(pairs: &[(f64, f64)]) -> f64 {
        let n = pairs.len() as f64;
        let (ma, mb) = (
            pairs.iter().map(|p| p.0).sum::<f64>() / n,
            pairs.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let cov: f64 = pairs.iter().map(|p| (p.0 - ma) * (p.1 - mb)).sum();
        let va: f64 = pairs.iter().map(|p| (p.0 - ma).powi(2)).sum();
        let vb: f64 = pairs.iter().map(|p| (p.1 - mb).powi(2)).sum();
        cov / (va * vb).sqrt()
    }

    #[test]
    fn the_smooth_error_is_deterministic_and_depends_on_the_seed() {
        let t = arc(10.0, 0.1, 0.3);
        let a = SmoothError::new(42).value(&t).unwrap();
        let b = SmoothError::new(42).value(&t).unwrap();
        let c = SmoothError::new(43).value(&t).unwrap();
        assert_eq!(a.to_bits(), b.to_bits());
        assert_ne!(a, c);
        assert_eq!(SmoothError::new(42).value(&t[..7]), None, "φ needs 8 poses");
    }

    #[test]
    fn the_smooth_error_has_unit_variance_over_spread_out_trajectories_and_over_seeds() {
        // Over trajectories far apart relative to ℓ (speeds 0–30 m/s, offsets ±10 m), for one
        // fixed function.
        let g = SmoothError::new(7);
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let values: Vec<f64> = (0..4000)
            .map(|_| {
                let t = arc(
                    uniform(&mut rng, 0.0, 30.0),
                    uniform(&mut rng, -0.3, 0.3),
                    uniform(&mut rng, -10.0, 10.0),
                );
                g.value(&t).unwrap()
            })
            .collect();
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        assert!(mean.abs() < 0.15, "mean {mean}");
        assert!(
            (0.8..1.2).contains(&var),
            "variance over trajectories {var}"
        );
        // At one trajectory, over functions (seeds).
        let t = arc(12.0, 0.05, 0.0);
        let values: Vec<f64> = (0..4000)
            .map(|s| SmoothError::new(s).value(&t).unwrap())
            .collect();
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        assert!(mean.abs() < 0.06, "mean over seeds {mean}");
        assert!((0.9..1.1).contains(&var), "variance over seeds {var}");
    }

    #[test]
    fn nearby_trajectories_get_nearby_errors_and_far_ones_uncorrelated_errors() {
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        let (mut near, mut far, mut steps) = (Vec::new(), Vec::new(), Vec::new());
        for seed in 0..600 {
            let g = SmoothError::new(seed);
            let (v, w, o) = (
                uniform(&mut rng, 2.0, 25.0),
                uniform(&mut rng, -0.2, 0.2),
                uniform(&mut rng, -2.0, 2.0),
            );
            let base = g.value(&arc(v, w, o)).unwrap();
            // 10 cm sideways: d = 0.1 m, expected correlation exp(−0.1²/8) ≈ 0.999.
            let close = g.value(&arc(v, w, o + 0.1)).unwrap();
            // 12 m sideways: d = 12 m, exp(−18) ≈ 0.
            let distant = g.value(&arc(v, w, o + 12.0)).unwrap();
            near.push((base, close));
            far.push((base, distant));
            steps.push((base - close).abs());
        }
        let (near, far) = (correlation(&near), correlation(&far));
        assert!(near > 0.99, "near correlation {near}");
        assert!(far.abs() < 0.12, "far correlation {far}");
        let mean_step = steps.iter().sum::<f64>() / steps.len() as f64;
        assert!(
            mean_step < 0.08,
            "a 10 cm shift moves g by {mean_step} on average"
        );
    }

    #[test]
    fn at_the_correlation_length_the_errors_are_correlated_as_the_kernel_says() {
        // d = ℓ = 2 m sideways: exp(−1/2) ≈ 0.61.
        let mut pairs = Vec::new();
        for seed in 0..3000 {
            let g = SmoothError::new(seed);
            pairs.push((
                g.value(&arc(10.0, 0.0, 0.0)).unwrap(),
                g.value(&arc(10.0, 0.0, SMOOTH_LENGTH)).unwrap(),
            ));
        }
        let r = correlation(&pairs);
        assert!((r - (-0.5f64).exp()).abs() < 0.06, "correlation {r}");
    }

    #[test]
    fn a_bad_sigma_is_an_error_not_a_panic() {
        let scene = toad_sim::Benchmark::new(toad_sim::Split::Navtest, 1, 5)
            .scene(0)
            .unwrap();
        let scene = toad_sim::SceneEval::new(scene).unwrap();
        for sigma in [f64::NAN, -0.1, f64::INFINITY] {
            let mut r = SyntheticReward::new(MetricKind::Pdms, ErrorKind::Smooth, sigma, 1);
            assert!(r.encode(&scene).is_err(), "σ = {sigma}");
        }
    }

    #[test]
    fn the_reward_is_truth_plus_sigma_times_the_error() {
        let scene = toad_sim::Benchmark::new(toad_sim::Split::Navtest, 1, 5)
            .scene(0)
            .unwrap();
        let scene = toad_sim::SceneEval::new(scene).unwrap();
        let t = arc(scene.ego.speed.max(1.0), 0.0, 0.0);
        let truth = OracleScorer::exact(MetricKind::Pdms).score_one(&scene, &t);
        let batch = TrajectoryBatch::new(&t, POSES).unwrap();
        let g = SmoothError::for_scene(9, &scene).value(&t).unwrap();
        for (kind, sigma) in [(ErrorKind::Smooth, 0.0), (ErrorKind::Smooth, 0.2)] {
            let mut r = SyntheticReward::new(MetricKind::Pdms, kind, sigma, 9);
            let f = r.encode(&scene).unwrap();
            let mut s = [0.0];
            r.score(&f, batch, &mut s).unwrap();
            assert!(
                (s[0] - (truth + sigma * g)).abs() < 1e-12,
                "{kind:?} σ {sigma}"
            );
        }
        let mut iid = SyntheticReward::new(MetricKind::Pdms, ErrorKind::Iid, 0.2, 9);
        let f = iid.encode(&scene).unwrap();
        let (mut a, mut b) = ([0.0], [0.0]);
        iid.score(&f, batch, &mut a).unwrap();
        iid.score(&f, batch, &mut b).unwrap();
        let expected = truth + 0.2 * iid_error(9, scene.id.seed, &t);
        assert_eq!(
            a[0].to_bits(),
            b[0].to_bits(),
            "same trajectory, same score"
        );
        assert_eq!(a[0].to_bits(), expected.to_bits());
        assert_eq!(
            f.truths(),
            vec![truth, truth],
            "the truth of each call, in order"
        );
        // Another trajectory, an independent error.
        let mut u = t.clone();
        u[7].y += 1e-9;
        assert_ne!(
            iid_error(9, scene.id.seed, &t),
            iid_error(9, scene.id.seed, &u)
        );
    }
}
