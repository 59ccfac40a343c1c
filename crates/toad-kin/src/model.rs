use crate::types::first_non_finite_pose;
use crate::{Control, Horizon, KinError, Pose, wrap_angle};

/// The kinematic model BM and its inverse BM⁻¹ on a fixed [`Horizon`].
///
/// # Discretisation (BM)
///
/// Step k (k = 1..n_p, length dt) holds u_k = (a_k, ω_k) constant. With c_0 = v_0 and θ_0 = 0:
///
/// ```text
/// c_k  = c_{k−1} + a_k·dt            unclamped cumulative speed
/// v_k  = max(c_k, 0)                 speed at the end of step k (never negative)
/// θ_k  = θ_{k−1} + ω_k·dt
/// x_k  = x_{k−1} + ½(v_{k−1} + v_k)·cos(½(θ_{k−1} + θ_k))·dt
/// y_k  = y_{k−1} + ½(v_{k−1} + v_k)·sin(½(θ_{k−1} + θ_k))·dt
/// ```
///
/// with v_0 the current speed. This is the public TOAD reference's rollout (it clamps the
/// cumulative sum, not each step). Headings are not wrapped.
///
/// # Inverse (BM⁻¹)
///
/// The reference recovers speeds by finite differences (|Δxy|/dt), which is not the inverse of its
/// own rollout: rolling the recovered controls out does not give the trajectory back. BM⁻¹ here
/// solves the rollout's equations exactly, step by step:
///
/// 1. ω_k = wrap(θ_k − θ_{k−1})/dt (exact whenever |ω_k·dt| < π);
/// 2. the mid-step speed m_k is the displacement projected on the mid-step heading,
///    m_k = ⟨Δp_k, (cos θ̄_k, sin θ̄_k)⟩/dt with θ̄_k = θ_{k−1} + ω_k·dt/2;
/// 3. v_k = max(2·m_k − v_{k−1}, 0) and a_k = (v_k − v_{k−1})/dt.
///
/// On every trajectory BM produces, this returns controls that reproduce it, and the original
/// controls wherever the speed stayed positive (where it touched zero, many control sequences give
/// the same motion and the one that keeps c_k = v_k is returned). On a trajectory BM cannot
/// produce, each step is projected onto what the model can do: the sideways part of the motion
/// (slip) is dropped, and motion against the heading becomes a stop. The result is always finite
/// for finite input (also at v_0 = 0 and on stationary trajectories), and BM∘BM⁻¹ is idempotent.
/// Position noise δ changes each speed by at most 2·Σ|δ|/dt, which is the conditioning of the
/// midpoint rule, not of this solver: any exact inverse has it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicModel {
    horizon: Horizon,
}

/// A rolled-out trajectory with the speed at the end of each step.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    poses: Vec<Pose>,
    speeds: Vec<f64>,
}

impl Rollout {
    /// The poses at t = dt, …, n_p·dt.
    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// v_k, the speed at the end of each step.
    pub fn speeds(&self) -> &[f64] {
        &self.speeds
    }

    /// Splits into poses and speeds.
    pub fn into_parts(self) -> (Vec<Pose>, Vec<f64>) {
        (self.poses, self.speeds)
    }
}

impl KinematicModel {
    /// The model on `horizon`.
    pub const fn new(horizon: Horizon) -> Self {
        Self { horizon }
    }

    /// The horizon this model rolls out over.
    pub const fn horizon(&self) -> Horizon {
        self.horizon
    }

    /// BM(u, v0): rolls `controls` out from speed `v0`, allocating the result.
    pub fn rollout(&self, controls: &[Control], v0: f64) -> Result<Rollout, KinError> {
        let n = self.horizon.steps();
        let mut poses = vec![Pose::default(); n];
        let mut speeds = vec![0.0; n];
        self.rollout_into(controls, v0, &mut poses, &mut speeds)?;
        Ok(Rollout { poses, speeds })
    }

    /// BM(u, v0) into caller-owned buffers (no allocation). `poses` and `speeds` must have one
    /// entry per step.
    pub fn rollout_into(
        &self,
        controls: &[Control],
        v0: f64,
        poses: &mut [Pose],
        speeds: &mut [f64],
    ) -> Result<(), KinError> {
        check_speed(v0)?;
        self.horizon.check_len("controls", controls.len())?;
        self.horizon.check_len("poses", poses.len())?;
        self.horizon.check_len("speeds", speeds.len())?;
        if let Some((index, c)) = controls.iter().enumerate().find(|(_, c)| !c.is_finite()) {
            let value = if c.accel.is_finite() { c.yaw_rate } else { c.accel };
            return Err(KinError::NonFinite {
                what: "control",
                index,
                value,
            });
        }
        self.rollout_unchecked(controls, v0, poses, speeds);
        Ok(())
    }

    /// BM without input validation, for hot loops whose inputs are valid by construction.
    ///
    /// Lengths must match the horizon (checked only in debug builds); non-finite input gives
    /// non-finite output rather than an error.
    #[inline]
    pub fn rollout_unchecked(
        &self,
        controls: &[Control],
        v0: f64,
        poses: &mut [Pose],
        speeds: &mut [f64],
    ) {
        let n = self.horizon.steps();
        debug_assert!(controls.len() == n && poses.len() == n && speeds.len() == n);
        let dt = self.horizon.dt();
        let (mut x, mut y, mut theta) = (0.0_f64, 0.0_f64, 0.0_f64);
        // (cos θ, sin θ) carried by rotation: one small-angle evaluation per step instead of a
        // full sin/cos of the absolute heading.
        let (mut cos_t, mut sin_t) = (1.0_f64, 0.0_f64);
        let mut cumulative = v0;
        let mut v_prev = v0;
        for k in 0..n {
            let u = controls[k];
            cumulative += u.accel * dt;
            let v = cumulative.max(0.0);
            let half = 0.5 * u.yaw_rate * dt;
            let (sh, ch) = sin_cos(half);
            let (cos_mid, sin_mid) = (cos_t * ch - sin_t * sh, sin_t * ch + cos_t * sh);
            let step = 0.5 * (v_prev + v) * dt;
            x += step * cos_mid;
            y += step * sin_mid;
            theta += u.yaw_rate * dt;
            (cos_t, sin_t) = (cos_mid * ch - sin_mid * sh, sin_mid * ch + cos_mid * sh);
            poses[k] = Pose::new(x, y, theta);
            speeds[k] = v;
            v_prev = v;
        }
    }

    /// BM⁻¹(τ, v0): the controls that roll out to `poses` from speed `v0` (see the type's
    /// documentation for trajectories the model cannot produce exactly).
    pub fn invert(&self, poses: &[Pose], v0: f64) -> Result<Vec<Control>, KinError> {
        let mut controls = vec![Control::default(); self.horizon.steps()];
        self.invert_into(poses, v0, &mut controls)?;
        Ok(controls)
    }

    /// BM⁻¹ into a caller-owned buffer (no allocation).
    pub fn invert_into(
        &self,
        poses: &[Pose],
        v0: f64,
        controls: &mut [Control],
    ) -> Result<(), KinError> {
        check_speed(v0)?;
        self.horizon.check_len("poses", poses.len())?;
        self.horizon.check_len("controls", controls.len())?;
        if let Some((index, value)) = first_non_finite_pose(poses) {
            return Err(KinError::NonFinite {
                what: "pose",
                index,
                value,
            });
        }
        self.invert_unchecked(poses, v0, controls);
        Ok(())
    }

    /// BM⁻¹ without input validation (lengths checked in debug builds only).
    #[inline]
    pub fn invert_unchecked(&self, poses: &[Pose], v0: f64, controls: &mut [Control]) {
        let n = self.horizon.steps();
        debug_assert!(poses.len() == n && controls.len() == n);
        let dt = self.horizon.dt();
        let inv_dt = 1.0 / dt;
        let mut prev = Pose::default();
        let (mut cos_t, mut sin_t) = (1.0_f64, 0.0_f64);
        let mut v_prev = v0;
        for k in 0..n {
            let p = poses[k];
            let turn = wrap_angle(p.heading - prev.heading);
            let (sh, ch) = sin_cos(0.5 * turn);
            let (cos_mid, sin_mid) = (cos_t * ch - sin_t * sh, sin_t * ch + cos_t * sh);
            let mid_speed = ((p.x - prev.x) * cos_mid + (p.y - prev.y) * sin_mid) * inv_dt;
            let v = (2.0 * mid_speed - v_prev).max(0.0);
            controls[k] = Control::new((v - v_prev) * inv_dt, turn * inv_dt);
            (cos_t, sin_t) = (cos_mid * ch - sin_mid * sh, sin_mid * ch + cos_mid * sh);
            v_prev = v;
            prev = p;
        }
    }
}

fn check_speed(v0: f64) -> Result<(), KinError> {
    if !v0.is_finite() {
        return Err(KinError::NonFinite {
            what: "initial speed",
            index: 0,
            value: v0,
        });
    }
    if v0 < 0.0 {
        return Err(KinError::NegativeSpeed { speed: v0 });
    }
    Ok(())
}

/// sin and cos of an angle; a Taylor polynomial (error below 1e-16) for the small per-step angles
/// the model sees, the library functions otherwise.
#[inline]
fn sin_cos(a: f64) -> (f64, f64) {
    if a.abs() > 0.5 {
        return a.sin_cos();
    }
    let a2 = a * a;
    let sin = a
        * (1.0
            - a2 / 6.0
                * (1.0
                    - a2 / 20.0
                        * (1.0
                            - a2 / 42.0
                                * (1.0 - a2 / 72.0 * (1.0 - a2 / 110.0 * (1.0 - a2 / 156.0))))));
    let cos = 1.0
        - a2 / 2.0
            * (1.0
                - a2 / 12.0
                    * (1.0
                        - a2 / 30.0
                            * (1.0 - a2 / 56.0 * (1.0 - a2 / 90.0 * (1.0 - a2 / 132.0 * (1.0 - a2 / 182.0))))));
    (sin, cos)
}

#[cfg(test)]
mod tests {
    use super::sin_cos;

    #[test]
    fn small_angle_sin_cos_matches_libm() {
        for i in -1000..=1000 {
            let a = i as f64 * 0.0005;
            let (s, c) = sin_cos(a);
            assert!((s - a.sin()).abs() < 2e-16, "sin({a})");
            assert!((c - a.cos()).abs() < 2e-16, "cos({a})");
        }
        let (s, c) = sin_cos(2.0);
        assert_eq!((s, c), 2.0_f64.sin_cos());
    }
}
