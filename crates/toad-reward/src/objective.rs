use serde::{Deserialize, Serialize};
use toad_kin::{ComfortLimits, ComfortStep, Control};

/// Which of the six comfort sub-terms C_comf sums (all by default; the ablations switch them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ComfortTerms {
    /// Longitudinal acceleration outside (min, max).
    pub lon_accel: bool,
    /// |Lateral acceleration| above its bound.
    pub lat_accel: bool,
    /// |Longitudinal jerk| above its bound.
    pub lon_jerk: bool,
    /// Jerk magnitude above its bound.
    pub jerk: bool,
    /// |Yaw rate| above its bound.
    pub yaw_rate: bool,
    /// |Yaw acceleration| above its bound.
    pub yaw_accel: bool,
}

impl ComfortTerms {
    /// Every term on.
    pub const ALL: ComfortTerms = ComfortTerms {
        lon_accel: true,
        lat_accel: true,
        lon_jerk: true,
        jerk: true,
        yaw_rate: true,
        yaw_accel: true,
    };
}

impl Default for ComfortTerms {
    fn default() -> Self {
        Self::ALL
    }
}

#[inline]
fn hinge_sq(excess: f64) -> f64 {
    // Branch-free (max is one instruction); NaN excess counts 0 either way.
    let e = excess.max(0.0);
    e * e
}

/// C_comf: the sum over steps of squared violations of `limits` by the quantities in `profile`
/// (zero inside the limits, quadratic in the excess outside).
pub fn comfort_cost(profile: &[ComfortStep], limits: &ComfortLimits, terms: ComfortTerms) -> f64 {
    let mut total = 0.0;
    for step in profile {
        total += comfort_step_cost(step, limits, terms);
    }
    total
}

/// One step's share of C_comf: the squared violations of `limits` by `q` (summed in step order
/// by [`comfort_cost`]).
#[inline]
pub fn comfort_step_cost(q: &ComfortStep, limits: &ComfortLimits, terms: ComfortTerms) -> f64 {
    // A switched-off term adds +0.0 instead of being skipped: the same value bit for bit (every
    // term is +0, positive or +∞, so the sum is never −0 or NaN), and branch-free, so loops over
    // many samples vectorise.
    let term = |on: bool, cost: f64| if on { cost } else { 0.0 };
    let mut c = 0.0;
    c += term(
        terms.lon_accel,
        hinge_sq(q.lon_accel - limits.max_lon_accel) + hinge_sq(limits.min_lon_accel - q.lon_accel),
    );
    c += term(
        terms.lat_accel,
        hinge_sq(q.lat_accel.abs() - limits.max_abs_lat_accel),
    );
    c += term(
        terms.lon_jerk,
        hinge_sq(q.lon_jerk.abs() - limits.max_abs_lon_jerk),
    );
    c += term(terms.jerk, hinge_sq(q.jerk - limits.max_abs_jerk));
    c += term(
        terms.yaw_rate,
        hinge_sq(q.yaw_rate.abs() - limits.max_abs_yaw_rate),
    );
    c += term(
        terms.yaw_accel,
        hinge_sq(q.yaw_accel.abs() - limits.max_abs_yaw_accel),
    );
    c
}

/// C_anchor: the mean squared deviation of `controls` from the anchor u_base over its 2·n_p
/// entries (the public reference averages rather than sums, and λa = 0.5 was tuned that way).
///
/// # Panics
/// In debug builds, when the lengths differ.
pub fn anchor_cost(controls: &[Control], anchor: &[Control]) -> f64 {
    debug_assert_eq!(controls.len(), anchor.len());
    if controls.is_empty() {
        return 0.0;
    }
    let sum: f64 = controls
        .iter()
        .zip(anchor)
        .map(|(u, a)| {
            let (da, dw) = (u.accel - a.accel, u.yaw_rate - a.yaw_rate);
            da * da + dw * dw
        })
        .sum();
    sum / (2 * controls.len()) as f64
}

/// The mean squared deviation of two flat parameter vectors (the anchor term of a search that
/// samples something other than controls, e.g. poses).
pub fn mean_squared_deviation(x: &[f64], anchor: &[f64]) -> f64 {
    debug_assert_eq!(x.len(), anchor.len());
    if x.is_empty() {
        return 0.0;
    }
    x.iter()
        .zip(anchor)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        / x.len() as f64
}

/// The weights and switches of J(u) = S(BM(u, v0)) − λa·C_anchor(u) − λc·C_comf(u).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Objective {
    /// λa, the anchor weight (paper: 0.5).
    pub anchor_weight: f64,
    /// λc, the comfort weight (paper: 0.05).
    pub comfort_weight: f64,
    /// Whether S enters J (off for the "regularisers only" ablation).
    pub use_scorer: bool,
    /// Whether λa·C_anchor enters J.
    pub use_anchor: bool,
    /// Whether λc·C_comf enters J (and the final choice).
    pub use_comfort: bool,
    /// Which comfort sub-terms C_comf sums.
    pub comfort_terms: ComfortTerms,
    /// The comfort limits C_comf measures violations of.
    pub limits: ComfortLimits,
}

impl Default for Objective {
    fn default() -> Self {
        Self {
            anchor_weight: 0.5,
            comfort_weight: 0.05,
            use_scorer: true,
            use_anchor: true,
            use_comfort: true,
            comfort_terms: ComfortTerms::ALL,
            limits: ComfortLimits::NUPLAN,
        }
    }
}

impl Objective {
    /// J from its three parts. A score the scorer could not give (NaN, ±∞) makes J NaN, which
    /// every consumer ranks below all finite values.
    #[inline]
    pub fn value(&self, score: f64, anchor_cost: f64, comfort_cost: f64) -> f64 {
        self.selection_value(score, comfort_cost)
            - if self.use_anchor {
                self.anchor_weight * anchor_cost
            } else {
                0.0
            }
    }

    /// S − λc·C_comf, the value the final choice between τ_mean and τ_base maximises (no anchor
    /// term: the mean is not penalised for leaving the anchor). NaN when S is not finite.
    #[inline]
    pub fn selection_value(&self, score: f64, comfort_cost: f64) -> f64 {
        let s = if self.use_scorer {
            if score.is_finite() { score } else { f64::NAN }
        } else {
            0.0
        };
        s - if self.use_comfort {
            self.comfort_weight * comfort_cost
        } else {
            0.0
        }
    }

    /// C_comf of `profile` under this objective's limits and terms.
    pub fn comfort_cost(&self, profile: &[ComfortStep]) -> f64 {
        comfort_cost(profile, &self.limits, self.comfort_terms)
    }

    /// C_comf(u) of a control sequence `controls` whose end-of-step speeds are `speeds`, driven
    /// after `last_control` at speed `v0` with steps of `dt` seconds: the sum of
    /// [`Self::comfort_step_cost`] over the steps' [`ComfortStep::between`], in step order. Equal
    /// bit for bit to [`Self::comfort_cost`] of toad-kin's `comfort_profile_into`, without the
    /// profile buffer.
    pub fn comfort_cost_of(
        &self,
        controls: &[Control],
        speeds: &[f64],
        v0: f64,
        last_control: Control,
        dt: f64,
    ) -> f64 {
        debug_assert_eq!(controls.len(), speeds.len());
        let inv_dt = 1.0 / dt;
        let mut previous = last_control;
        let mut previous_lat = ComfortStep::initial_lat_accel(v0, last_control);
        let mut total = 0.0;
        for (&u, &v) in controls.iter().zip(speeds) {
            let q = ComfortStep::between(previous, previous_lat, u, v, inv_dt);
            total += self.comfort_step_cost(&q);
            previous = u;
            previous_lat = q.lat_accel;
        }
        total
    }

    /// One step's share of C_comf under this objective's limits and terms.
    #[inline]
    pub fn comfort_step_cost(&self, step: &ComfortStep) -> f64 {
        comfort_step_cost(step, &self.limits, self.comfort_terms)
    }

    /// Checks the weights: finite and non-negative.
    pub fn validate(&self) -> Result<(), crate::RewardError> {
        for (name, w) in [
            ("anchor_weight", self.anchor_weight),
            ("comfort_weight", self.comfort_weight),
        ] {
            if !(w.is_finite() && w >= 0.0) {
                return Err(crate::RewardError::BadWeight { name, value: w });
            }
        }
        Ok(())
    }
}

/// Orders values with every non-finite value below every finite one: `true` when `a` ranks
/// strictly above `b`.
#[inline]
pub fn ranks_above(a: f64, b: f64) -> bool {
    match (a.is_finite(), b.is_finite()) {
        (true, true) => a > b,
        (true, false) => true,
        _ => false,
    }
}
