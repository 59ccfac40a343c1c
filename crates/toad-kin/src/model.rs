use crate::types::first_non_finite_pose;
use std::f64::consts::PI;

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
/// A step whose heading change is a half turn (|wrap(θ_k − θ_{k−1})| = π up to the rounding of the
/// headings) is ambiguous: the headings cannot tell a left half turn from a right one, and
/// rounding in BM can turn one into the other. Such a step is read as the half turn (ω_k·dt = ±π)
/// whose mid-step heading the displacement points forward along (+π when it points along neither).
///
/// On every trajectory BM produces, this returns controls that reproduce it, and the original
/// controls wherever the speed stayed positive (where it touched zero, many control sequences give
/// the same motion and the one that keeps c_k = v_k is returned). On a trajectory BM cannot
/// produce, each step is projected onto what the model can do: the sideways part of the motion
/// (slip) is dropped, and motion against the heading becomes a stop. The result is finite for
/// finite input that does not overflow (|Δp|/dt and the speeds within f64 range), also at v_0 = 0
/// and on stationary trajectories, and BM∘BM⁻¹ is idempotent.
///
/// Position noise δ_j on pose j (δ_0 = 0, headings exact) changes the speed v_k by at most
/// 2·Σ_{j≤k} (|δ_j| + |δ_{j−1}|)/dt ≤ 4·Σ_j |δ_j|/dt, and the bound is attained (a single pose
/// moved back by ε along a straight path changes v_2 by 4ε/dt): each m_k moves by at most
/// (|δ_k| + |δ_{k−1}|)/dt, and v_k = max(2·m_k − v_{k−1}, 0) doubles that and carries the previous
/// error on. This is the conditioning of the midpoint rule, not of this solver: any exact inverse
/// has it.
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
        for (index, c) in controls.iter().enumerate() {
            c.check_finite("control", index)?;
        }
        self.rollout_trusted(controls, v0, poses, speeds);
        Ok(())
    }

    /// BM on input the caller vouches for ("trusted": validated once upstream, or valid by
    /// construction, as a search's clamped samples are), for hot loops. Safe for any input — it
    /// skips the checks, not memory safety: [`Self::rollout_into`] is the same with the checks.
    ///
    /// Lengths must match the horizon (checked only in debug builds; extra entries are ignored,
    /// missing ones leave the outputs short); non-finite input gives non-finite output rather
    /// than an error.
    #[inline]
    pub fn rollout_trusted(
        &self,
        controls: &[Control],
        v0: f64,
        poses: &mut [Pose],
        speeds: &mut [f64],
    ) {
        let n = self.horizon.steps();
        debug_assert!(controls.len() == n && poses.len() == n && speeds.len() == n);
        let dt = self.horizon.dt();
        let half_dt = 0.5 * dt;
        let (mut x, mut y, mut theta) = (0.0_f64, 0.0_f64, 0.0_f64);
        // (cos θ, sin θ) carried by rotation: one small-angle polynomial per step instead of a
        // full sin/cos of the absolute heading. The step's rotation comes from its half angle by
        // the double-angle formulas, off the loop-carried dependency chain.
        let (mut cos_t, mut sin_t) = (1.0_f64, 0.0_f64);
        let mut cumulative = v0;
        let mut v_prev = v0;
        for ((u, pose), speed) in controls.iter().zip(poses.iter_mut()).zip(speeds.iter_mut()) {
            cumulative += u.accel * dt;
            // max(c, 0), letting NaN through.
            let v = if cumulative < 0.0 { 0.0 } else { cumulative };
            let turn = u.yaw_rate * dt;
            let (sh, ch) = sin_cos(0.5 * turn);
            let (sf, cf) = (2.0 * sh * ch, ch * ch - sh * sh);
            let (cos_mid, sin_mid) = (cos_t * ch - sin_t * sh, sin_t * ch + cos_t * sh);
            let step = (v_prev + v) * half_dt;
            x += step * cos_mid;
            y += step * sin_mid;
            theta += turn;
            (cos_t, sin_t) = (cos_t * cf - sin_t * sf, sin_t * cf + cos_t * sf);
            *pose = Pose::new(x, y, theta);
            *speed = v;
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
        self.invert_trusted(poses, v0, controls);
        Ok(())
    }

    /// BM⁻¹ on input the caller vouches for, like [`Self::rollout_trusted`]: [`Self::invert_into`]
    /// without the checks (lengths checked in debug builds only; non-finite poses give
    /// non-finite controls).
    #[inline]
    pub fn invert_trusted(&self, poses: &[Pose], v0: f64, controls: &mut [Control]) {
        let n = self.horizon.steps();
        debug_assert!(poses.len() == n && controls.len() == n);
        let inv_dt = 1.0 / self.horizon.dt();
        let mut prev = Pose::default();
        let (mut cos_t, mut sin_t) = (1.0_f64, 0.0_f64);
        let mut v_prev = v0;
        for (p, control) in poses.iter().zip(controls.iter_mut()) {
            let (dx, dy) = (p.x - prev.x, p.y - prev.y);
            let mut turn = wrap_angle(p.heading - prev.heading);
            let (mut sh, mut ch) = sin_cos(0.5 * turn);
            let (cos_mid, sin_mid) = (cos_t * ch - sin_t * sh, sin_t * ch + cos_t * sh);
            let mut along = dx * cos_mid + dy * sin_mid;
            if PI - turn.abs() <= half_turn_slack(p.heading, prev.heading) {
                // A half turn up to rounding: take the side the displacement points forward along
                // (the left one, +π, when it points along neither), at exactly ±π. The mid-step
                // heading is then θ_{k−1} ± π/2, the direction ±(−sin θ_{k−1}, cos θ_{k−1}).
                along = dy * cos_t - dx * sin_t;
                (sh, ch, turn) = (1.0, 0.0, PI);
                if along < 0.0 {
                    (sh, along, turn) = (-1.0, -along, -PI);
                }
            }
            // max(2·m − v_{k−1}, 0), letting NaN through.
            let unclamped = 2.0 * along * inv_dt - v_prev;
            let v = if unclamped < 0.0 { 0.0 } else { unclamped };
            *control = Control::new((v - v_prev) * inv_dt, turn * inv_dt);
            let (sf, cf) = (2.0 * sh * ch, ch * ch - sh * sh);
            (cos_t, sin_t) = (cos_t * cf - sin_t * sf, sin_t * cf + cos_t * sf);
            v_prev = v;
            prev = *p;
        }
    }
}

/// How far from π a wrapped heading difference may be and still be a half turn up to rounding:
/// a few ulps of the headings it was computed from (and of π), but never more than 1e-9 rad, so
/// that absurdly large headings (beyond ~5e5 rad, where a heading's ulp exceeds that) do not make
/// every step a half turn.
#[inline]
pub(crate) fn half_turn_slack(heading: f64, prev_heading: f64) -> f64 {
    (8.0 * f64::EPSILON * (PI + heading.abs() + prev_heading.abs())).min(1e-9)
}

/// `Ok` for a speed the model can start from: finite and ≥ 0 (the model drives forward only).
pub fn check_speed(v0: f64) -> Result<(), KinError> {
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
/// the model sees, the library functions otherwise. The coefficients are the reciprocal
/// factorials, so evaluating it takes multiplications and additions only (no divisions).
#[inline]
pub(crate) fn sin_cos(a: f64) -> (f64, f64) {
    if a.abs() > SMALL_ANGLE {
        return a.sin_cos();
    }
    sin_cos_small(a)
}

/// Angles up to this size take the polynomial path of [`sin_cos`].
pub(crate) const SMALL_ANGLE: f64 = 0.5;

/// The polynomial of [`sin_cos`], branch-free (so loops over many angles vectorise); accurate for
/// |a| ≤ [`SMALL_ANGLE`].
#[inline]
pub(crate) fn sin_cos_small(a: f64) -> (f64, f64) {
    // (-1)^k / (2k+1)! and (-1)^k / (2k)! for k = 1..: the sine through a^13, the cosine
    // through a^14; the first omitted terms are below 2.3e-17 and 7e-19 at |a| = 0.5.
    const S: [f64; 6] = [
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
        1.0 / 6_227_020_800.0,
    ];
    const C: [f64; 7] = [
        -1.0 / 2.0,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
        1.0 / 479_001_600.0,
        -1.0 / 87_178_291_200.0,
    ];
    let a2 = a * a;
    let ps = S[0] + a2 * (S[1] + a2 * (S[2] + a2 * (S[3] + a2 * (S[4] + a2 * S[5]))));
    let pc = C[0] + a2 * (C[1] + a2 * (C[2] + a2 * (C[3] + a2 * (C[4] + a2 * (C[5] + a2 * C[6])))));
    (a + a * a2 * ps, 1.0 + a2 * pc)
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
