//! From an 8 × 0.5 s trajectory to 41 simulated ego states at 0.1 s, as NAVSIM's
//! `PDMSimulator`: an LQR tracker (nuPlan's parameters) on a kinematic bicycle (Pacifica).
//!
//! 1. The origin and the 8 poses are linearly interpolated (heading unwrapped) at 0.1 s: 41
//!    reference poses (velocities in the poses are ignored, as in NAVSIM).
//! 2. Reference speed and curvature profiles are fitted once over those poses by nuPlan's
//!    regularised least squares (jerk penalty 1e-4, curvature-rate penalty 1e-2, initial-curvature
//!    penalty 1e-10).
//! 3. For each of the 40 steps the tracker computes (acceleration, steering rate): a one-step
//!    longitudinal LQR towards the reference speed 1 s (10 steps) ahead, a one-step lateral LQR
//!    on [lateral error, heading error, steering angle] linearised over the 10-step horizon with
//!    the curvature feed-forward, or the stopping P-controller below 0.2 m/s.
//! 4. The kinematic bicycle propagates with the first-order command lags and forward Euler.

use std::sync::OnceLock;

use toad_kin::{Pose, wrap_angle};

use crate::geometry::Vec2;
use crate::linalg::solve_spd;

/// Simulated states per trajectory: t = 0, 0.1, …, 4.0 s.
pub const SIM_STATES: usize = 41;
/// Simulation step (s).
pub const SIM_DT: f64 = 0.1;

/// The ego vehicle's dimensions (rear-axle referenced, as nuPlan's `VehicleParameters`). A
/// [`crate::Scene`] carries its own ([`crate::Scene::vehicle`]); the generator's scenes and
/// older scene files use nuPlan's Chrysler Pacifica, [`VehicleParams::PACIFICA`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Rear axle to front axle (m).
    pub wheel_base: f64,
    /// Rear axle to front bumper (m).
    pub front_length: f64,
    /// Rear axle to rear bumper (m).
    pub rear_length: f64,
    /// Overall width (m).
    pub width: f64,
}

impl VehicleParams {
    /// `get_pacifica_parameters()`.
    pub const PACIFICA: VehicleParams = VehicleParams {
        wheel_base: 3.089,
        front_length: 4.049,
        rear_length: 1.127,
        width: 2.297,
    };

    /// The longest dimension accepted (m): a long articulated truck is about 25 m.
    pub const MAX_DIMENSION: f64 = 30.0;

    /// Checks that the dimensions describe a vehicle: every one finite, positive and at most
    /// [`VehicleParams::MAX_DIMENSION`], and the front axle inside the body (wheel base below
    /// the rear-axle-to-front-bumper length). The error says which rule failed.
    pub fn validate(&self) -> Result<(), String> {
        let dims = [
            ("wheel_base", self.wheel_base),
            ("front_length", self.front_length),
            ("rear_length", self.rear_length),
            ("width", self.width),
        ];
        for (name, value) in dims {
            if !(value.is_finite() && value > 0.0 && value <= Self::MAX_DIMENSION) {
                return Err(format!(
                    "vehicle {name} = {value} m must be finite and in (0, {}] m",
                    Self::MAX_DIMENSION
                ));
            }
        }
        if self.wheel_base >= self.front_length {
            return Err(format!(
                "vehicle wheel_base = {} m must be shorter than front_length = {} m (the front \
                 axle lies inside the body)",
                self.wheel_base, self.front_length
            ));
        }
        Ok(())
    }

    /// Overall length (m).
    pub fn length(&self) -> f64 {
        self.front_length + self.rear_length
    }

    /// Rear axle to the geometric centre (m): 1.461 for the Pacifica.
    pub fn rear_axle_to_center(&self) -> f64 {
        0.5 * self.length() - self.rear_length
    }
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self::PACIFICA
    }
}

/// One simulated ego state (rear axle).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EgoSimState {
    /// Rear-axle x (m).
    pub x: f64,
    /// Rear-axle y (m).
    pub y: f64,
    /// Heading (rad), wrapped to [−π, π].
    pub heading: f64,
    /// Longitudinal speed (m/s; not clipped, as in nuPlan).
    pub speed: f64,
    /// Longitudinal acceleration after the command lag (m/s²).
    pub accel: f64,
    /// Front-wheel steering angle (rad).
    pub steering: f64,
    /// Applied steering rate (rad/s).
    pub steering_rate: f64,
    /// Yaw rate v·tan δ / L (rad/s).
    pub yaw_rate: f64,
    /// Yaw acceleration, finite difference of the yaw rate (rad/s²).
    pub yaw_accel: f64,
}

/// The 41 simulated states of one trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Simulation {
    /// States at t = 0, 0.1, …, 4.0 s.
    pub states: Vec<EgoSimState>,
}

// nuPlan's lqr_tracker.yaml and the bicycle model's constructor defaults.
const Q_LON: f64 = 10.0;
const R_LON: f64 = 1.0;
const Q_LAT: [f64; 3] = [1.0, 10.0, 0.0];
const R_LAT: f64 = 1.0;
const HORIZON: usize = 10;
const JERK_PENALTY: f64 = 1e-4;
const CURVATURE_RATE_PENALTY: f64 = 1e-2;
const INITIAL_CURVATURE_PENALTY: f64 = 1e-10;
const STOP_GAIN: f64 = 0.5;
const STOP_VELOCITY: f64 = 0.2;
const MAX_STEERING: f64 = std::f64::consts::FRAC_PI_3;
const ACCEL_TAU: f64 = 0.2;
const STEER_TAU: f64 = 0.05;

/// Number of displacements the profiles are fitted on (40) and their unknowns (1 + 39).
const NF: usize = SIM_STATES - 1;

/// The data-independent operator of the velocity fit: the normal matrix of
/// min Σ‖d_k − v_k·dt·u_k‖² + λ‖Δa‖² does not depend on the headings u_k (they are unit vectors),
/// so its inverse times Cᵀ is computed once; per trajectory only w_k = ⟨d_k, u_k⟩ changes.
fn velocity_operator() -> &'static Vec<f64> {
    static OP: OnceLock<Vec<f64>> = OnceLock::new();
    OP.get_or_init(|| {
        let dt = SIM_DT;
        // C[k][0] = 1, C[k][j] = dt for 1 ≤ j ≤ k (v_k = v0 + Σ_{j<k} a_j dt).
        let c = |k: usize, j: usize| -> f64 {
            if j == 0 {
                1.0
            } else if j <= k {
                dt
            } else {
                0.0
            }
        };
        let mut g = vec![0.0; NF * NF];
        for r in 0..NF {
            for s in 0..NF {
                let mut acc = 0.0;
                for k in 0..NF {
                    acc += c(k, r) * c(k, s);
                }
                g[r * NF + s] = dt * dt * acc;
            }
        }
        add_difference_penalty(&mut g, JERK_PENALTY);
        // Column k of the operator: G⁻¹ · dt · C[k, :]ᵀ.
        let mut op = vec![0.0; NF * NF];
        for k in 0..NF {
            let rhs: Vec<f64> = (0..NF).map(|r| dt * c(k, r)).collect();
            let col = solve_spd(&g, &rhs, NF).expect("the velocity normal matrix is finite");
            for r in 0..NF {
                op[r * NF + k] = col[r];
            }
        }
        op
    })
}

/// Adds λ·DᵀD for the first-difference operator D on unknowns 1..NF (the derivatives).
fn add_difference_penalty(g: &mut [f64], lambda: f64) {
    for i in 1..NF - 1 {
        // (x_{i+1} − x_i)²
        let (a, b) = (i, i + 1);
        g[a * NF + a] += lambda;
        g[b * NF + b] += lambda;
        g[a * NF + b] -= lambda;
        g[b * NF + a] -= lambda;
    }
}

/// Reference poses at 0.1 s: the origin and the 8 poses interpolated linearly (heading unwrapped).
fn interpolate_reference(poses: &[Pose], dt_in: f64) -> [Pose; SIM_STATES] {
    let mut knots = Vec::with_capacity(poses.len() + 1);
    knots.push(Pose::default());
    let mut prev_h = 0.0;
    for p in poses {
        let h = prev_h + wrap_angle(p.heading - prev_h);
        knots.push(Pose::new(p.x, p.y, h));
        prev_h = h;
    }
    let mut out = [Pose::default(); SIM_STATES];
    let last = knots.len() - 1;
    for (i, o) in out.iter_mut().enumerate() {
        let t = i as f64 * SIM_DT / dt_in;
        let k = (t.floor() as usize).min(last.saturating_sub(1));
        let f = (t - k as f64).clamp(0.0, 1.0);
        let (a, b) = (knots[k], knots[(k + 1).min(last)]);
        *o = Pose::new(
            a.x + f * (b.x - a.x),
            a.y + f * (b.y - a.y),
            a.heading + f * (b.heading - a.heading),
        );
    }
    out
}

/// The headings of the first [`NF`] reference poses as unit vectors.
fn reference_directions(refp: &[Pose; SIM_STATES]) -> [Vec2; NF] {
    std::array::from_fn(|k| Vec2::from_angle(refp[k].heading))
}

/// nuPlan's `get_velocity_curvature_profiles_with_derivatives_from_poses` on 41 poses:
/// returns (speed profile, curvature profile), 40 values each.
/// `directions[k]` is `refp[k]`'s heading as a unit vector ([`reference_directions`]).
fn fit_profiles(refp: &[Pose; SIM_STATES], directions: &[Vec2; NF]) -> ([f64; NF], [f64; NF]) {
    let dt = SIM_DT;
    let op = velocity_operator();
    let mut w = [0.0; NF];
    for k in 0..NF {
        let (dx, dy) = (refp[k + 1].x - refp[k].x, refp[k + 1].y - refp[k].y);
        let (s, c) = (directions[k].y, directions[k].x);
        w[k] = dx * c + dy * s;
    }
    let mut sol = [0.0; NF];
    for r in 0..NF {
        let row = &op[r * NF..(r + 1) * NF];
        sol[r] = row.iter().zip(&w).map(|(a, b)| a * b).sum();
    }
    let mut v = [0.0; NF];
    v[0] = sol[0];
    for k in 1..NF {
        v[k] = v[k - 1] + sol[k] * dt;
    }
    (v, fit_curvature(refp, &v))
}

/// nuPlan's curvature fit: min Σ_k (v_k·dt·κ_k − Δθ_k)² + ε·κ_0² + λ·Σ_j κ̇_j², with
/// κ_k = κ_0 + Σ_{j<k} κ̇_j·dt (ε = 1e-10 the initial-curvature penalty, λ = 1e-2 the
/// curvature-rate penalty). Solved in the curvatures themselves (κ̇_j = (κ_{j+1} − κ_j)/dt), where
/// the same objective has a tridiagonal normal matrix: O(n) instead of a dense 40 × 40 solve.
fn fit_curvature(refp: &[Pose; SIM_STATES], v: &[f64; NF]) -> [f64; NF] {
    let dt = SIM_DT;
    let c = CURVATURE_RATE_PENALTY / (dt * dt);
    let mut diag = [0.0; NF];
    let mut rhs = [0.0; NF];
    for k in 0..NF {
        let s = v[k] * dt;
        let y = wrap_angle(refp[k + 1].heading - refp[k].heading);
        let deg = if k == 0 || k == NF - 1 { 1.0 } else { 2.0 };
        diag[k] = s * s + c * deg;
        rhs[k] = s * y;
    }
    diag[0] += INITIAL_CURVATURE_PENALTY;
    // Thomas algorithm; the matrix is symmetric positive definite (off-diagonal −c).
    let mut cp = [0.0; NF];
    let mut dp = [0.0; NF];
    cp[0] = -c / diag[0];
    dp[0] = rhs[0] / diag[0];
    for k in 1..NF {
        let m = diag[k] + c * cp[k - 1];
        cp[k] = -c / m;
        dp[k] = (rhs[k] + c * dp[k - 1]) / m;
    }
    let mut kappa = [0.0; NF];
    kappa[NF - 1] = dp[NF - 1];
    for k in (0..NF - 1).rev() {
        kappa[k] = dp[k] - cp[k] * kappa[k + 1];
    }
    if kappa.iter().all(|k| k.is_finite()) {
        kappa
    } else {
        [0.0; NF]
    }
}

/// The same fit in nuPlan's own unknowns (κ_0, κ̇_0 … κ̇_38) with a dense solve: the reference
/// the tridiagonal version is tested against.
#[cfg(test)]
fn fit_curvature_dense(refp: &[Pose; SIM_STATES], v: &[f64; NF]) -> [f64; NF] {
    let dt = SIM_DT;
    let mut g = vec![0.0; NF * NF];
    let mut rhs = vec![0.0; NF];
    for k in 0..NF {
        // Row k of A: scale at column 0, scale·dt at columns 1..=k.
        let scale = v[k] * dt;
        let y = wrap_angle(refp[k + 1].heading - refp[k].heading);
        let row: Vec<f64> = (0..NF)
            .map(|j| {
                if j == 0 {
                    scale
                } else if j <= k {
                    scale * dt
                } else {
                    0.0
                }
            })
            .collect();
        for r in 0..NF {
            rhs[r] += row[r] * y;
            for q in 0..NF {
                g[r * NF + q] += row[r] * row[q];
            }
        }
    }
    g[0] += INITIAL_CURVATURE_PENALTY;
    for j in 1..NF {
        g[j * NF + j] += CURVATURE_RATE_PENALTY;
    }
    let sol = solve_spd(&g, &rhs, NF).unwrap();
    let mut kappa = [0.0; NF];
    kappa[0] = sol[0];
    for k in 1..NF {
        kappa[k] = kappa[k - 1] + sol[k] * dt;
    }
    kappa
}

/// Simulates `poses` (8 poses at `dt_in` = 0.5 s in the t = 0 frame) from `initial`.
///
/// `initial` must be finite (the scorer checks the trajectory and the scene beforehand).
pub fn simulate(
    initial: &EgoSimState,
    poses: &[Pose],
    dt_in: f64,
    vehicle: &VehicleParams,
) -> Simulation {
    simulate_with_directions(initial, poses, dt_in, vehicle, &mut Vec::new())
}

/// [`simulate`], also writing into `directions` each state's heading as a unit vector
/// (`Vec2::from_angle`, bit for bit): the bicycle model computes them for its steps, and the
/// footprint tests would compute them again.
pub(crate) fn simulate_with_directions(
    initial: &EgoSimState,
    poses: &[Pose],
    dt_in: f64,
    vehicle: &VehicleParams,
    directions: &mut Vec<Vec2>,
) -> Simulation {
    let refp = interpolate_reference(poses, dt_in);
    // The profile fit and the tracking errors both read them.
    let ref_directions = reference_directions(&refp);
    let (v_ref, kappa) = fit_profiles(&refp, &ref_directions);
    let dt = SIM_DT;
    let lw = vehicle.wheel_base;
    let mut states = Vec::with_capacity(SIM_STATES);
    states.push(*initial);
    directions.clear();
    let mut s = *initial;
    // tan of the current steering angle: each step's yaw rate reads it and the next step's
    // motion reads it again.
    let mut tan_steering = s.steering.tan();
    for t in 0..SIM_STATES - 1 {
        // Tracking errors with respect to the reference at the current time.
        let r = refp[t];
        let (sr, cr) = (ref_directions[t].y, ref_directions[t].x);
        let (ex, ey) = (s.x - r.x, s.y - r.y);
        let lat_err = -ex * sr + ey * cr;
        let head_err = wrap_angle(s.heading - r.heading);
        let v0 = s.speed;
        let vr = v_ref[(t + HORIZON).min(NF - 1)];
        let (accel_cmd, steer_rate_cmd) = if vr <= STOP_VELOCITY && v0 <= STOP_VELOCITY {
            (-STOP_GAIN * (v0 - vr), 0.0)
        } else {
            let b = HORIZON as f64 * dt;
            let a = -(b * Q_LON) / (b * Q_LON * b + R_LON) * (v0 - vr);
            // Lateral: compose the 10 linearised steps with the input held constant.
            let x0 = [lat_err, head_err, s.steering];
            let (bm, mut e) = lateral_prediction(v0, a, lw, &kappa, t, x0);
            e[1] = wrap_angle(e[1]);
            e[2] = wrap_angle(e[2]);
            let btqb: f64 = (0..3).map(|i| bm[i] * Q_LAT[i] * bm[i]).sum();
            let btqe: f64 = (0..3).map(|i| bm[i] * Q_LAT[i] * e[i]).sum();
            (a, -btqe / (btqb + R_LAT))
        };
        let direction = Vec2::from_angle(s.heading);
        directions.push(direction);
        (s, tan_steering) = propagate(&s, direction, tan_steering, accel_cmd, steer_rate_cmd, lw);
        states.push(s);
    }
    directions.push(Vec2::from_angle(s.heading));
    Simulation { states }
}

/// One step (`SIM_DT`) of nuPlan's kinematic bicycle model (§1.4 of the facts) from `s`, whose
/// heading is `direction` (cos, sin) and steering angle's tan is `tan_steering`; returns the
/// next state and its steering angle's tan.
fn propagate(
    s: &EgoSimState,
    direction: Vec2,
    tan_steering: f64,
    accel_cmd: f64,
    steer_rate_cmd: f64,
    lw: f64,
) -> (EgoSimState, f64) {
    let dt = SIM_DT;
    let a_new = s.accel + dt / (dt + ACCEL_TAU) * (accel_cmd - s.accel);
    let ideal = s.steering + dt * steer_rate_cmd;
    let tmp = s.steering + dt / (dt + STEER_TAU) * (ideal - s.steering);
    let steer_rate = (tmp - s.steering) / dt;
    let (sh, ch) = (direction.y, direction.x);
    let yaw = s.speed * tan_steering / lw;
    let x = s.x + s.speed * ch * dt;
    let y = s.y + s.speed * sh * dt;
    let heading = wrap_angle(s.heading + yaw * dt);
    let speed = s.speed + a_new * dt;
    let steering = (s.steering + steer_rate * dt).clamp(-MAX_STEERING, MAX_STEERING);
    let next_tan = steering.tan();
    let yaw_rate = speed * next_tan / lw;
    let next = EgoSimState {
        x,
        y,
        heading,
        speed,
        accel: a_new,
        steering,
        steering_rate: steer_rate,
        yaw_rate,
        yaw_accel: (yaw_rate - s.yaw_rate) / dt,
    };
    (next, next_tan)
}

/// The lateral error predicted [`HORIZON`] steps ahead from `x0` = (lateral error, heading
/// error, steering) at speed `v0` under acceleration `a`, along the curvatures `kappa` from step
/// `t`: the input's effect `bm` and the free response plus the curvatures' drift `e`. Each step
/// is `[[1, v·dt, 0], [0, 1, v·dt/L], [0, 0, 1]]`, so their product keeps that unit upper
/// triangular shape (its zeros are +0.0 throughout) and only its three free entries are
/// carried. The arithmetic is the plain 3 × 3 products' (`lateral_prediction_by_matrices`, kept
/// for the tests) less the multiplications by one and by those zeros' known value, so the
/// result is the same bit for bit, signed zeros included.
fn lateral_prediction(
    v0: f64,
    a: f64,
    lw: f64,
    kappa: &[f64; NF],
    t: usize,
    x0: [f64; 3],
) -> ([f64; 3], [f64; 3]) {
    let dt = SIM_DT;
    // The product's (0, 1), (0, 2) and (1, 2) entries.
    let (mut m01, mut m02, mut m12) = (0.0f64, 0.0f64, 0.0f64);
    let mut bm = [0.0f64; 3];
    let mut gm = [0.0f64; 3];
    // One step applied to a vector, as matvec3 with the step's ones and zeros.
    let step = |p: f64, q: f64, x: [f64; 3]| {
        [
            (x[0] + p * x[1]) + 0.0 * x[2],
            (0.0 * x[0] + x[1]) + q * x[2],
            (0.0 * x[0] + 0.0 * x[1]) + x[2],
        ]
    };
    for i in 0..HORIZON {
        let vi = v0 + a * dt * i as f64;
        let ki = kappa[(t + i).min(NF - 1)];
        let (p, q) = (vi * dt, vi * dt / lw);
        (m01, m02, m12) = (
            (m01 + p) + 0.0,
            (m02 + p * m12) + 0.0,
            (0.0 * m02 + m12) + q,
        );
        bm = step(p, q, bm);
        bm[2] += dt;
        gm = step(p, q, gm);
        gm[1] -= vi * ki * dt;
    }
    let e = [
        ((x0[0] + m01 * x0[1]) + m02 * x0[2]) + gm[0],
        ((0.0 * x0[0] + x0[1]) + m12 * x0[2]) + gm[1],
        ((0.0 * x0[0] + 0.0 * x0[1]) + x0[2]) + gm[2],
    ];
    (bm, e)
}

/// [`lateral_prediction`] by full 3 × 3 products, as nuPlan's tracker writes it.
#[cfg(test)]
fn lateral_prediction_by_matrices(
    v0: f64,
    a: f64,
    lw: f64,
    kappa: &[f64; NF],
    t: usize,
    x0: [f64; 3],
) -> ([f64; 3], [f64; 3]) {
    let dt = SIM_DT;
    let mut am = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut bm = [0.0; 3];
    let mut gm = [0.0; 3];
    for i in 0..HORIZON {
        let vi = v0 + a * dt * i as f64;
        let ki = kappa[(t + i).min(NF - 1)];
        let step = [
            [1.0, vi * dt, 0.0],
            [0.0, 1.0, vi * dt / lw],
            [0.0, 0.0, 1.0],
        ];
        am = matmul3(&step, &am);
        bm = matvec3(&step, &bm);
        bm[2] += dt;
        gm = matvec3(&step, &gm);
        gm[1] -= vi * ki * dt;
    }
    let mut e = matvec3(&am, &x0);
    for i in 0..3 {
        e[i] += gm[i];
    }
    (bm, e)
}

#[cfg(test)]
fn matmul3(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut o = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            o[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    o
}

#[cfg(test)]
fn matvec3(a: &[[f64; 3]; 3], x: &[f64; 3]) -> [f64; 3] {
    [
        a[0][0] * x[0] + a[0][1] * x[1] + a[0][2] * x[2],
        a[1][0] * x[0] + a[1][1] * x[1] + a[1][2] * x[2],
        a[2][0] * x[0] + a[2][1] * x[1] + a[2][2] * x[2],
    ]
}

/// The initial simulation state of an ego with `speed`, `accel` and `yaw_rate` at the origin;
/// the steering angle is `steering` (the scene's), clipped to ±π/3.
pub fn initial_state(
    speed: f64,
    accel: f64,
    steering: f64,
    vehicle: &VehicleParams,
) -> EgoSimState {
    let steering = steering.clamp(-MAX_STEERING, MAX_STEERING);
    EgoSimState {
        speed,
        accel,
        steering,
        yaw_rate: speed * steering.tan() / vehicle.wheel_base,
        ..EgoSimState::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use toad_kin::{Control, Horizon, KinematicModel};

    /// A value that is often exactly ±0 (where signed zeros could tell two arithmetics apart).
    fn often_zero(range: f64) -> impl Strategy<Value = f64> {
        prop_oneof![Just(0.0), Just(-0.0), -range..range,]
    }

    proptest! {
        /// The tracker's lateral prediction carried in three entries is the plain 3 × 3
        /// products' bit for bit (signed zeros included), at rest, reversing and at speed.
        #[test]
        fn lateral_prediction_is_the_matrix_products_bit_for_bit(
            v0 in often_zero(40.0),
            a in often_zero(5.0),
            lw in 2.0f64..4.0,
            kappa in prop_oneof![
                Just(vec![0.0; NF]),
                Just(vec![-0.0; NF]),
                prop::collection::vec(often_zero(0.3), NF),
            ],
            t in 0usize..NF,
            x0 in [often_zero(3.0), often_zero(1.0), often_zero(0.6)],
        ) {
            let kappa: [f64; NF] = kappa.try_into().unwrap();
            let fast = lateral_prediction(v0, a, lw, &kappa, t, x0);
            let plain = lateral_prediction_by_matrices(v0, a, lw, &kappa, t, x0);
            let bits = |(b, e): ([f64; 3], [f64; 3])| [b, e].map(|v| v.map(f64::to_bits));
            prop_assert_eq!(bits(fast), bits(plain));
        }
    }

    fn straight(v: f64) -> Vec<Pose> {
        (1..=8)
            .map(|k| Pose::new(v * 0.5 * k as f64, 0.0, 0.0))
            .collect()
    }

    #[test]
    fn velocity_fit_recovers_a_constant_speed_and_a_ramp() {
        let p = straight(10.0);
        let refp = interpolate_reference(&p, 0.5);
        let (v, kappa) = fit_profiles(&refp, &reference_directions(&refp));
        for k in 0..NF {
            assert!((v[k] - 10.0).abs() < 1e-6, "v[{k}] = {}", v[k]);
            assert!(kappa[k].abs() < 1e-9);
        }
        // Uniform acceleration: x = 5t + t² → v ≈ 5 + 2t at the mid-step.
        let mut refp = [Pose::default(); SIM_STATES];
        for (i, r) in refp.iter_mut().enumerate() {
            let t = i as f64 * 0.1;
            *r = Pose::new(5.0 * t + t * t, 0.0, 0.0);
        }
        let (v, _) = fit_profiles(&refp, &reference_directions(&refp));
        for k in 1..NF - 1 {
            let t = k as f64 * 0.1;
            assert!(
                (v[k] - (5.0 + 2.0 * t + 0.1)).abs() < 0.02,
                "v[{k}] = {}",
                v[k]
            );
        }
    }

    #[test]
    fn tridiagonal_curvature_fit_equals_nuplans_parameterisation() {
        let model = KinematicModel::new(Horizon::NAVSIM);
        let u: Vec<Control> = (0..8)
            .map(|k| {
                Control::new(
                    if k < 4 { -1.0 } else { 0.5 },
                    0.3 * ((k as f64) * 0.9).sin(),
                )
            })
            .collect();
        let r = model.rollout(&u, 7.0).unwrap();
        let refp = interpolate_reference(r.poses(), 0.5);
        let (v, _) = fit_profiles(&refp, &reference_directions(&refp));
        let fast = fit_curvature(&refp, &v);
        let dense = fit_curvature_dense(&refp, &v);
        for k in 0..NF {
            assert!(
                (fast[k] - dense[k]).abs() < 1e-7,
                "κ[{k}]: {} vs {}",
                fast[k],
                dense[k]
            );
        }
        // Standing still: all-zero speeds give zero curvature, not NaN.
        let still = [Pose::default(); SIM_STATES];
        assert!(fit_curvature(&still, &[0.0; NF]).iter().all(|k| *k == 0.0));
    }

    #[test]
    fn curvature_fit_recovers_a_circle() {
        let r = 50.0;
        let v = 10.0;
        let mut refp = [Pose::default(); SIM_STATES];
        for (i, p) in refp.iter_mut().enumerate() {
            let th = v * i as f64 * 0.1 / r;
            *p = Pose::new(r * th.sin(), r * (1.0 - th.cos()), th);
        }
        let (_, kappa) = fit_profiles(&refp, &reference_directions(&refp));
        for k in 2..NF - 2 {
            assert!((kappa[k] - 1.0 / r).abs() < 2e-4, "κ[{k}] = {}", kappa[k]);
        }
    }

    #[test]
    fn tracker_follows_a_constant_speed_straight_line() {
        let veh = VehicleParams::PACIFICA;
        let sim = simulate(
            &initial_state(10.0, 0.0, 0.0, &veh),
            &straight(10.0),
            0.5,
            &veh,
        );
        assert_eq!(sim.states.len(), SIM_STATES);
        let last = sim.states[40];
        assert!((last.x - 40.0).abs() < 0.5, "x = {}", last.x);
        assert!(last.y.abs() < 1e-9 && last.heading.abs() < 1e-9);
        assert!(sim.states.iter().all(|s| (s.speed - 10.0).abs() < 0.2));
    }

    #[test]
    fn tracker_follows_a_curve_and_a_stop() {
        let veh = VehicleParams::PACIFICA;
        let model = KinematicModel::new(Horizon::NAVSIM);
        // Constant yaw rate 0.2 rad/s at 8 m/s.
        let r = model.rollout(&[Control::new(0.0, 0.2); 8], 8.0).unwrap();
        let init = initial_state(8.0, 0.0, (0.2 * veh.wheel_base / 8.0_f64).atan(), &veh);
        let sim = simulate(&init, r.poses(), 0.5, &veh);
        let end = r.poses()[7];
        let last = sim.states[40];
        let err = (last.x - end.x).hypot(last.y - end.y);
        assert!(err < 1.0, "curve end error {err}");
        assert!((last.heading - end.heading).abs() < 0.05);
        // Stopping from 6 m/s with −3 m/s² (the reference stops at 6 m, t = 2 s). The tracker
        // aims at the speed 1 s ahead with gain 10/11 behind a 0.2 s lag, so it brakes late
        // and overshoots by about 2 m: NAVSIM's tracker does the same.
        let r = model.rollout(&[Control::new(-3.0, 0.0); 8], 6.0).unwrap();
        let sim = simulate(&initial_state(6.0, 0.0, 0.0, &veh), r.poses(), 0.5, &veh);
        let last = sim.states[40];
        assert!(last.x > 6.0 && last.x < 9.0, "stopped at {}", last.x);
        assert!(last.speed.abs() < 0.3, "speed {}", last.speed);
        let min_x = sim.states.iter().map(|s| s.x).fold(f64::INFINITY, f64::min);
        assert!(min_x >= 0.0, "no reversing");
    }

    #[test]
    fn bicycle_step_matches_the_documented_equations() {
        let s = EgoSimState {
            speed: 5.0,
            accel: 1.0,
            steering: 0.1,
            heading: 0.3,
            ..Default::default()
        };
        let n = propagate(
            &s,
            Vec2::from_angle(s.heading),
            s.steering.tan(),
            2.0,
            0.5,
            3.089,
        )
        .0;
        let a_new = 1.0 + 0.1 / 0.3 * (2.0 - 1.0);
        assert!((n.accel - a_new).abs() < 1e-12);
        assert!((n.speed - (5.0 + a_new * 0.1)).abs() < 1e-12);
        let rate = ((0.1 + 0.1 / 0.15 * 0.05) - 0.1) / 0.1;
        assert!((n.steering_rate - rate).abs() < 1e-12);
        assert!((n.x - 5.0 * 0.3_f64.cos() * 0.1).abs() < 1e-12);
        assert!((n.heading - (0.3 + 5.0 * 0.1_f64.tan() / 3.089 * 0.1)).abs() < 1e-12);
        // Steering saturates at π/3.
        let s = EgoSimState {
            steering: 1.04,
            ..Default::default()
        };
        let n = propagate(
            &s,
            Vec2::from_angle(s.heading),
            s.steering.tan(),
            0.0,
            10.0,
            3.089,
        )
        .0;
        assert!((n.steering - MAX_STEERING).abs() < 1e-12);
    }
}
