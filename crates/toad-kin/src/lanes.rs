//! BM over many control sequences at once. [`RolloutLanes`] advances W rollouts in lockstep, one
//! step at a time, so the per-step arithmetic is straight-line code over lanes that vectorises;
//! every lane performs exactly the operations of [`KinematicModel::rollout_trusted`], in the
//! same order, so the results are bit-identical to rolling each sequence out on its own.
//! [`KinematicModel::rollout_rows`] drives it over a row-major matrix of sequences; callers that
//! hold a population dimension-major (one contiguous slice per control dimension) feed it
//! directly and fuse their own per-step work into the same pass.

use std::f64::consts::PI;

use crate::model::{SMALL_ANGLE, half_turn_slack, sin_cos, sin_cos_small};
use crate::{Control, KinematicModel, Pose, Trajectory, wrap_angle};

/// Rows rolled out together by [`KinematicModel::rollout_rows`].
pub const LANES: usize = 8;

/// W rollouts of BM from one starting speed, advanced together step by step.
///
/// After each [`step`](RolloutLanes::step), [`x`](RolloutLanes::x), [`y`](RolloutLanes::y),
/// [`heading`](RolloutLanes::heading) and [`speed`](RolloutLanes::speed) hold each lane's pose and
/// end-of-step speed v_k, bit-identical to [`KinematicModel::rollout_trusted`] of that lane's
/// controls.
#[derive(Debug, Clone, Copy)]
pub struct RolloutLanes<const W: usize> {
    dt: f64,
    half_dt: f64,
    x: [f64; W],
    y: [f64; W],
    heading: [f64; W],
    /// (cos θ, sin θ) carried by rotation, as in the single rollout.
    cos_t: [f64; W],
    sin_t: [f64; W],
    /// The unclamped cumulative speed c_k.
    cumulative: [f64; W],
    /// v_k = max(c_k, 0).
    speed: [f64; W],
}

impl<const W: usize> RolloutLanes<W> {
    /// W rollouts on `model`'s horizon, all at the origin with speed `v0`.
    #[inline(always)]
    pub fn new(model: &KinematicModel, v0: f64) -> Self {
        let dt = model.horizon().dt();
        Self {
            dt,
            half_dt: 0.5 * dt,
            x: [0.0; W],
            y: [0.0; W],
            heading: [0.0; W],
            cos_t: [1.0; W],
            sin_t: [0.0; W],
            cumulative: [v0; W],
            speed: [v0; W],
        }
    }

    /// One step of every lane with its control (a_k, ω_k) = (`accel[l]`, `yaw_rate[l]`).
    #[inline(always)]
    pub fn step(&mut self, accel: &[f64; W], yaw_rate: &[f64; W]) {
        let dt = self.dt;
        let mut turn = [0.0; W];
        for l in 0..W {
            turn[l] = yaw_rate[l] * dt;
        }
        let mut sh = [0.0; W];
        let mut ch = [0.0; W];
        for l in 0..W {
            (sh[l], ch[l]) = sin_cos_small(0.5 * turn[l]);
        }
        // Lanes whose half turn is too large for the polynomial take the library path, exactly as
        // the single rollout does (`sin_cos` keeps the polynomial for the others).
        if turn
            .iter()
            .fold(false, |far, t| far | ((0.5 * t).abs() > SMALL_ANGLE))
        {
            for l in 0..W {
                (sh[l], ch[l]) = sin_cos(0.5 * turn[l]);
            }
        }
        for l in 0..W {
            self.cumulative[l] += accel[l] * dt;
            // max(c, 0), letting NaN through.
            let c = self.cumulative[l];
            let v = if c < 0.0 { 0.0 } else { c };
            let (sf, cf) = (2.0 * sh[l] * ch[l], ch[l] * ch[l] - sh[l] * sh[l]);
            let (cos_t, sin_t) = (self.cos_t[l], self.sin_t[l]);
            let cos_mid = cos_t * ch[l] - sin_t * sh[l];
            let sin_mid = sin_t * ch[l] + cos_t * sh[l];
            let step = (self.speed[l] + v) * self.half_dt;
            self.x[l] += step * cos_mid;
            self.y[l] += step * sin_mid;
            self.heading[l] += turn[l];
            self.cos_t[l] = cos_t * cf - sin_t * sf;
            self.sin_t[l] = sin_t * cf + cos_t * sf;
            self.speed[l] = v;
        }
    }

    /// x_k of every lane.
    #[inline(always)]
    pub fn x(&self) -> &[f64; W] {
        &self.x
    }

    /// y_k of every lane.
    #[inline(always)]
    pub fn y(&self) -> &[f64; W] {
        &self.y
    }

    /// θ_k of every lane.
    #[inline(always)]
    pub fn heading(&self) -> &[f64; W] {
        &self.heading
    }

    /// v_k, the speed at the end of the step, of every lane.
    #[inline(always)]
    pub fn speed(&self) -> &[f64; W] {
        &self.speed
    }
}

impl KinematicModel {
    /// BM of every row of `controls`, a row-major matrix of control sequences laid out
    /// `[a_1, ω_1, a_2, ω_2, …]` (2·n_p values per row), all from speed `v0`. Poses and speeds are
    /// written row-major, n_p per row. No validation beyond debug-build length checks; the
    /// result equals [`KinematicModel::rollout_trusted`] on each row bit for bit.
    pub fn rollout_rows(&self, controls: &[f64], v0: f64, poses: &mut [Pose], speeds: &mut [f64]) {
        let n = self.horizon().steps();
        let d = 2 * n;
        let rows = controls.len() / d;
        debug_assert!(
            controls.len() == rows * d && poses.len() == rows * n && speeds.len() == rows * n
        );
        for first in (0..rows).step_by(LANES) {
            // A last, partial group computes on zero lanes and stores only its own rows.
            let count = LANES.min(rows - first);
            let mut lanes = RolloutLanes::<LANES>::new(self, v0);
            for k in 0..n {
                let mut accel = [0.0; LANES];
                let mut yaw_rate = [0.0; LANES];
                for l in 0..count {
                    accel[l] = controls[(first + l) * d + 2 * k];
                    yaw_rate[l] = controls[(first + l) * d + 2 * k + 1];
                }
                lanes.step(&accel, &yaw_rate);
                for l in 0..count {
                    poses[(first + l) * n + k] =
                        Pose::new(lanes.x[l], lanes.y[l], lanes.heading[l]);
                    speeds[(first + l) * n + k] = lanes.speed[l];
                }
            }
        }
    }
}

impl KinematicModel {
    /// BM⁻¹ of every trajectory of `trajectories` from speed `v0`, written row-major into
    /// `controls` (n_p per trajectory), W trajectories in lockstep. No validation beyond
    /// debug-build length checks; the result equals [`KinematicModel::invert_trusted`] of each
    /// trajectory bit for bit. A lane whose trajectory has a half-turn step (the rare branch of
    /// the inverse) is redone with `invert_trusted` itself. Pick W for the vector width the
    /// caller is compiled for (4 or 8 doubles); the function is inlined into its caller.
    #[inline(always)]
    pub fn invert_lanes<const W: usize>(
        &self,
        trajectories: &[Trajectory],
        v0: f64,
        controls: &mut [Control],
    ) {
        let n = self.horizon().steps();
        debug_assert!(
            controls.len() == trajectories.len() * n && trajectories.iter().all(|t| t.len() == n)
        );
        let inv_dt = 1.0 / self.horizon().dt();
        for (group, out) in trajectories.chunks(W).zip(controls.chunks_mut(W * n)) {
            // A partial group repeats its first trajectory in the spare lanes and stores only
            // its own.
            let lanes: [&[Pose]; W] =
                std::array::from_fn(|l| group[if l < group.len() { l } else { 0 }].poses());
            let mut previous = [Pose::default(); W];
            let (mut cos_t, mut sin_t) = ([1.0_f64; W], [0.0_f64; W]);
            let mut v_prev = [v0; W];
            let mut half_turn = [false; W];
            for k in 0..n {
                let mut pose = [Pose::default(); W];
                for (p, lane) in pose.iter_mut().zip(&lanes) {
                    *p = lane[k];
                }
                let mut turn = [0.0; W];
                for l in 0..W {
                    turn[l] = pose[l].heading - previous[l].heading;
                }
                // `wrap_angle` returns angles in (−π, π] unchanged, the usual case.
                if turn
                    .iter()
                    .fold(false, |out, &t| out | !(t > -PI && t <= PI))
                {
                    for t in &mut turn {
                        *t = wrap_angle(*t);
                    }
                }
                let mut sh = [0.0; W];
                let mut ch = [0.0; W];
                for l in 0..W {
                    (sh[l], ch[l]) = sin_cos_small(0.5 * turn[l]);
                }
                if turn
                    .iter()
                    .fold(false, |far, t| far | ((0.5 * t).abs() > SMALL_ANGLE))
                {
                    for l in 0..W {
                        (sh[l], ch[l]) = sin_cos(0.5 * turn[l]);
                    }
                }
                let mut accel = [0.0; W];
                for l in 0..W {
                    let (dx, dy) = (pose[l].x - previous[l].x, pose[l].y - previous[l].y);
                    let cos_mid = cos_t[l] * ch[l] - sin_t[l] * sh[l];
                    let sin_mid = sin_t[l] * ch[l] + cos_t[l] * sh[l];
                    let along = dx * cos_mid + dy * sin_mid;
                    half_turn[l] |=
                        PI - turn[l].abs() <= half_turn_slack(pose[l].heading, previous[l].heading);
                    // max(2·m − v_{k−1}, 0), letting NaN through.
                    let unclamped = 2.0 * along * inv_dt - v_prev[l];
                    let v = if unclamped < 0.0 { 0.0 } else { unclamped };
                    accel[l] = (v - v_prev[l]) * inv_dt;
                    let (sf, cf) = (2.0 * sh[l] * ch[l], ch[l] * ch[l] - sh[l] * sh[l]);
                    (cos_t[l], sin_t[l]) =
                        (cos_t[l] * cf - sin_t[l] * sf, sin_t[l] * cf + cos_t[l] * sf);
                    v_prev[l] = v;
                }
                for l in 0..group.len() {
                    out[l * n + k] = Control::new(accel[l], turn[l] * inv_dt);
                }
                previous = pose;
            }
            for (l, t) in group.iter().enumerate() {
                if half_turn[l] {
                    self.invert_trusted(t.poses(), v0, &mut out[l * n..(l + 1) * n]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::{Control, Horizon, KinematicModel, Pose};

    /// A seeded stream of uniform numbers in [−1, 1).
    fn symmetric(seed: u64) -> impl FnMut() -> f64 {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        move || rng.random_range(-1.0..1.0)
    }

    fn same(a: &[Pose], b: &[Pose]) -> bool {
        a.iter().zip(b).all(|(p, q)| {
            p.x.to_bits() == q.x.to_bits()
                && p.y.to_bits() == q.y.to_bits()
                && p.heading.to_bits() == q.heading.to_bits()
        })
    }

    #[test]
    fn invert_lanes_equals_single_inverses_bit_for_bit() {
        use std::f64::consts::PI;
        let mut next = symmetric(777);
        for (steps, dt, count) in [
            (8, 0.5, 64),
            (8, 0.5, 13),
            (3, 0.1, 9),
            (12, 1.0, 3),
            (1, 0.5, 5),
        ] {
            let model = KinematicModel::new(Horizon::new(steps, dt).unwrap());
            // Rollouts with large turns, noisy poses, wrapped headings, exact half turns and
            // motion against the heading.
            let trajectories: Vec<crate::Trajectory> = (0..count)
                .map(|i| {
                    let u: Vec<Control> = (0..steps)
                        .map(|_| Control::new(4.0 * next(), 3.0 * next()))
                        .collect();
                    let mut p = model.rollout(&u, 5.0).unwrap().into_parts().0;
                    for q in &mut p {
                        match i % 5 {
                            1 => {
                                q.x += 0.3 * next();
                                q.y += 0.3 * next();
                            }
                            2 => q.heading += 7.0 * next(),
                            4 => q.x = -q.x,
                            _ => {}
                        }
                    }
                    if i % 5 == 3 {
                        // An exact half turn at one step.
                        let k = steps / 2;
                        p[k].heading = if k == 0 { 0.0 } else { p[k - 1].heading } + PI;
                    }
                    crate::Trajectory::new(p)
                })
                .collect();
            let mut half_turns = 0;
            let mut lanes = vec![Control::default(); count * steps];
            model.invert_lanes::<4>(&trajectories, 5.0, &mut lanes);
            let mut wide = vec![Control::default(); count * steps];
            model.invert_lanes::<8>(&trajectories, 5.0, &mut wide);
            for (i, t) in trajectories.iter().enumerate() {
                let mut single = vec![Control::default(); steps];
                model.invert_trusted(t.poses(), 5.0, &mut single);
                let bits = |c: &[Control]| {
                    c.iter()
                        .flat_map(|u| [u.accel.to_bits(), u.yaw_rate.to_bits()])
                        .collect::<Vec<_>>()
                };
                half_turns += single
                    .iter()
                    .filter(|u| (u.yaw_rate * dt).abs() == PI)
                    .count();
                let rows = i * steps..(i + 1) * steps;
                assert_eq!(
                    bits(&lanes[rows.clone()]),
                    bits(&single),
                    "trajectory {i} of {count}"
                );
                assert_eq!(
                    bits(&wide[rows]),
                    bits(&single),
                    "trajectory {i} of {count}"
                );
            }
            assert!(
                count < 5 || half_turns > 0,
                "the half-turn branch is exercised"
            );
        }
    }

    #[test]
    fn rows_equal_single_rollouts_bit_for_bit() {
        let mut next = symmetric(12345);
        for (steps, dt, rows) in [
            (8, 0.5, 64),
            (8, 0.5, 13),
            (3, 0.1, 9),
            (12, 1.0, 17),
            (1, 0.5, 5),
        ] {
            let model = KinematicModel::new(Horizon::new(steps, dt).unwrap());
            // Include large turns (library path), braking through zero, and a few NaNs.
            let mut flat: Vec<f64> = (0..rows * 2 * steps)
                .map(|j| {
                    if j % 2 == 0 {
                        6.0 * next()
                    } else {
                        2.5 * next()
                    }
                })
                .collect();
            flat[7] = f64::NAN;
            let v0 = 3.0;
            let mut poses = vec![Pose::default(); rows * steps];
            let mut speeds = vec![0.0; rows * steps];
            model.rollout_rows(&flat, v0, &mut poses, &mut speeds);
            for r in 0..rows {
                let u: Vec<Control> = flat[r * 2 * steps..(r + 1) * 2 * steps]
                    .chunks_exact(2)
                    .map(|c| Control::new(c[0], c[1]))
                    .collect();
                let mut p = vec![Pose::default(); steps];
                let mut s = vec![0.0; steps];
                model.rollout_trusted(&u, v0, &mut p, &mut s);
                assert!(
                    same(&p, &poses[r * steps..(r + 1) * steps]),
                    "row {r} of {rows}"
                );
                let sb: Vec<u64> = s.iter().map(|v| v.to_bits()).collect();
                let rb: Vec<u64> = speeds[r * steps..(r + 1) * steps]
                    .iter()
                    .map(|v| v.to_bits())
                    .collect();
                assert_eq!(sb, rb);
            }
        }
    }
}
