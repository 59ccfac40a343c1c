use serde::{Deserialize, Serialize};

use crate::{Control, KinError, KinematicModel};

/// The six comfort quantities of one step, the motion-comfort signals nuPlan and NAVSIM check.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ComfortStep {
    /// Longitudinal acceleration a_k (m/s²).
    pub lon_accel: f64,
    /// Lateral acceleration v_k·ω_k (m/s²), with v_k the speed at the end of the step.
    pub lat_accel: f64,
    /// Longitudinal jerk (a_k − a_{k−1})/dt (m/s³).
    pub lon_jerk: f64,
    /// Jerk magnitude: the norm of the longitudinal jerk and of the lateral acceleration's rate
    /// of change (m/s³).
    pub jerk: f64,
    /// Yaw rate ω_k (rad/s).
    pub yaw_rate: f64,
    /// Yaw acceleration (ω_k − ω_{k−1})/dt (rad/s²).
    pub yaw_accel: f64,
}

/// The comfort limits of nuPlan's `ego_is_comfortable` (the same numbers in NAVSIM's PDM scorer).
///
/// The limits are open intervals: a quantity equal to a bound is outside.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComfortLimits {
    /// Lower bound on longitudinal acceleration (m/s²), −4.05.
    pub min_lon_accel: f64,
    /// Upper bound on longitudinal acceleration (m/s²), 2.40.
    pub max_lon_accel: f64,
    /// Bound on |lateral acceleration| (m/s²), 4.89.
    pub max_abs_lat_accel: f64,
    /// Bound on |longitudinal jerk| (m/s³), 4.13.
    pub max_abs_lon_jerk: f64,
    /// Bound on the jerk magnitude (m/s³), 8.37.
    pub max_abs_jerk: f64,
    /// Bound on |yaw rate| (rad/s), 0.95.
    pub max_abs_yaw_rate: f64,
    /// Bound on |yaw acceleration| (rad/s²), 1.93.
    pub max_abs_yaw_accel: f64,
}

impl ComfortLimits {
    /// nuPlan's limits.
    pub const NUPLAN: ComfortLimits = ComfortLimits {
        min_lon_accel: -4.05,
        max_lon_accel: 2.40,
        max_abs_lat_accel: 4.89,
        max_abs_lon_jerk: 4.13,
        max_abs_jerk: 8.37,
        max_abs_yaw_rate: 0.95,
        max_abs_yaw_accel: 1.93,
    };

    /// Checks that every limit is finite, the acceleration bounds are ordered and every
    /// magnitude bound is positive (what clamping to [`ComfortLimits::control_box`] needs).
    pub fn validate(&self) -> Result<(), KinError> {
        let bad = |name: &'static str, value: f64, expected: &'static str| {
            Err(KinError::BadComfortLimit {
                name,
                value,
                expected,
            })
        };
        if !self.min_lon_accel.is_finite() {
            return bad("min_lon_accel", self.min_lon_accel, "finite");
        }
        if !(self.max_lon_accel.is_finite() && self.max_lon_accel > self.min_lon_accel) {
            return bad(
                "max_lon_accel",
                self.max_lon_accel,
                "finite and above min_lon_accel",
            );
        }
        for (name, value) in [
            ("max_abs_lat_accel", self.max_abs_lat_accel),
            ("max_abs_lon_jerk", self.max_abs_lon_jerk),
            ("max_abs_jerk", self.max_abs_jerk),
            ("max_abs_yaw_rate", self.max_abs_yaw_rate),
            ("max_abs_yaw_accel", self.max_abs_yaw_accel),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return bad(name, value, "finite and > 0");
            }
        }
        Ok(())
    }

    /// True when every quantity of `step` lies strictly inside the limits.
    pub fn contains(&self, step: &ComfortStep) -> bool {
        step.lon_accel > self.min_lon_accel
            && step.lon_accel < self.max_lon_accel
            && step.lat_accel.abs() < self.max_abs_lat_accel
            && step.lon_jerk.abs() < self.max_abs_lon_jerk
            && step.jerk.abs() < self.max_abs_jerk
            && step.yaw_rate.abs() < self.max_abs_yaw_rate
            && step.yaw_accel.abs() < self.max_abs_yaw_accel
    }

    /// The control box [margin·min, margin·max] for acceleration and ±margin·max for yaw rate,
    /// as `(lower, upper)`. The reference clamps samples to this box with margin 1.5.
    pub fn control_box(&self, margin: f64) -> (Control, Control) {
        (
            Control::new(margin * self.min_lon_accel, -margin * self.max_abs_yaw_rate),
            Control::new(margin * self.max_lon_accel, margin * self.max_abs_yaw_rate),
        )
    }
}

impl Default for ComfortLimits {
    fn default() -> Self {
        Self::NUPLAN
    }
}

/// Comfort quantities along a control sequence.
///
/// `last_control` is the control executed just before t = 0: it is the k = 0 history of the
/// jerk and yaw-acceleration differences, so a plan that starts with a sudden change is charged
/// for it. The lateral acceleration before t = 0 is taken as v_0·ω_last (the public reference uses
/// 0 there, which charges a car already in a steady turn for the lateral acceleration it has).
impl KinematicModel {
    /// The comfort quantities of each step of `controls` rolled out from `v0` (allocates).
    pub fn comfort_profile(
        &self,
        controls: &[Control],
        v0: f64,
        last_control: Control,
    ) -> Result<Vec<ComfortStep>, KinError> {
        let rollout = self.rollout(controls, v0)?;
        last_control.check_finite("last executed control", 0)?;
        let mut out = vec![ComfortStep::default(); controls.len()];
        self.comfort_profile_into(controls, rollout.speeds(), v0, last_control, &mut out);
        Ok(out)
    }

    /// Comfort quantities from controls and the speeds their rollout gives, into `out`
    /// (no allocation, no validation; lengths checked in debug builds only).
    #[inline]
    pub fn comfort_profile_into(
        &self,
        controls: &[Control],
        speeds: &[f64],
        v0: f64,
        last_control: Control,
        out: &mut [ComfortStep],
    ) {
        let n = self.horizon().steps();
        debug_assert!(controls.len() == n && speeds.len() == n && out.len() == n);
        let inv_dt = 1.0 / self.horizon().dt();
        let mut prev = last_control;
        let mut prev_lat = ComfortStep::initial_lat_accel(v0, last_control);
        for k in 0..n {
            out[k] = ComfortStep::between(prev, prev_lat, controls[k], speeds[k], inv_dt);
            prev = controls[k];
            prev_lat = out[k].lat_accel;
        }
    }
}

impl ComfortStep {
    /// The lateral acceleration before t = 0, the history of the first step's lateral jerk:
    /// v0·ω_last.
    #[inline]
    pub fn initial_lat_accel(v0: f64, last_control: Control) -> f64 {
        v0 * last_control.yaw_rate
    }

    /// The quantities of one step with control `control` ending at speed `speed`, after a step
    /// with control `previous` and lateral acceleration `previous_lat_accel`; `inv_dt` is 1/dt.
    /// The single definition every comfort computation uses.
    #[inline]
    pub fn between(
        previous: Control,
        previous_lat_accel: f64,
        control: Control,
        speed: f64,
        inv_dt: f64,
    ) -> ComfortStep {
        let lat = speed * control.yaw_rate;
        let lon_jerk = (control.accel - previous.accel) * inv_dt;
        let lat_jerk = (lat - previous_lat_accel) * inv_dt;
        ComfortStep {
            lon_accel: control.accel,
            lat_accel: lat,
            lon_jerk,
            // Not hypot: its overflow care costs more than the whole step, and jerks are small.
            jerk: (lon_jerk * lon_jerk + lat_jerk * lat_jerk).sqrt(),
            yaw_rate: control.yaw_rate,
            yaw_accel: (control.yaw_rate - previous.yaw_rate) * inv_dt,
        }
    }
}
