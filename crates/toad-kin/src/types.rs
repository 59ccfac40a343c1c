use serde::{Deserialize, Serialize};

use crate::KinError;

/// A planar pose in the ego rear-axle frame at t = 0: x forward, y left (metres), heading in radians
/// counter-clockwise from the x axis.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[repr(C)]
pub struct Pose {
    /// Forward position in metres.
    pub x: f64,
    /// Leftward position in metres.
    pub y: f64,
    /// Heading in radians (not necessarily wrapped).
    pub heading: f64,
}

impl Pose {
    /// A pose from its three coordinates.
    pub const fn new(x: f64, y: f64, heading: f64) -> Self {
        Self { x, y, heading }
    }

    /// True when all three coordinates are finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.heading.is_finite()
    }
}

/// One step of a control sequence u_t = (a_t, ω_t), held constant over the step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[repr(C)]
pub struct Control {
    /// Longitudinal acceleration a in m/s².
    pub accel: f64,
    /// Yaw rate ω in rad/s.
    pub yaw_rate: f64,
}

impl Control {
    /// A control from its acceleration (m/s²) and yaw rate (rad/s).
    pub const fn new(accel: f64, yaw_rate: f64) -> Self {
        Self { accel, yaw_rate }
    }

    /// True when both components are finite.
    pub fn is_finite(&self) -> bool {
        self.accel.is_finite() && self.yaw_rate.is_finite()
    }

    /// `Ok` when both components are finite; otherwise a [`KinError::NonFinite`] naming `what`,
    /// `index` and the bad component.
    pub fn check_finite(&self, what: &'static str, index: usize) -> Result<(), KinError> {
        if self.is_finite() {
            return Ok(());
        }
        let value = if self.accel.is_finite() {
            self.yaw_rate
        } else {
            self.accel
        };
        Err(KinError::NonFinite { what, index, value })
    }
}

/// The time grid of a trajectory: `steps` poses at t = dt, 2·dt, …, steps·dt.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawHorizon", into = "RawHorizon")]
pub struct Horizon {
    steps: usize,
    dt: f64,
}

#[derive(Serialize, Deserialize)]
struct RawHorizon {
    steps: usize,
    dt: f64,
}

impl TryFrom<RawHorizon> for Horizon {
    type Error = KinError;
    fn try_from(raw: RawHorizon) -> Result<Self, KinError> {
        Horizon::new(raw.steps, raw.dt)
    }
}

impl From<Horizon> for RawHorizon {
    fn from(h: Horizon) -> Self {
        RawHorizon {
            steps: h.steps,
            dt: h.dt,
        }
    }
}

impl Horizon {
    /// NAVSIM's output grid: 8 poses every 0.5 s (4 s).
    pub const NAVSIM: Horizon = Horizon { steps: 8, dt: 0.5 };

    /// A horizon of `steps` poses every `dt` seconds.
    pub fn new(steps: usize, dt: f64) -> Result<Self, KinError> {
        if steps == 0 {
            return Err(KinError::EmptyHorizon);
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(KinError::BadTimeStep { dt });
        }
        Ok(Self { steps, dt })
    }

    /// Number of poses n_p (and of controls).
    pub const fn steps(&self) -> usize {
        self.steps
    }

    /// Step length in seconds.
    pub const fn dt(&self) -> f64 {
        self.dt
    }

    /// Total duration in seconds.
    pub fn duration(&self) -> f64 {
        self.steps as f64 * self.dt
    }

    pub(crate) fn check_len(&self, what: &'static str, got: usize) -> Result<(), KinError> {
        if got == self.steps {
            Ok(())
        } else {
            Err(KinError::LengthMismatch {
                what,
                expected: self.steps,
                got,
            })
        }
    }
}

impl Default for Horizon {
    fn default() -> Self {
        Self::NAVSIM
    }
}

/// A trajectory: n_p future poses in the ego frame, the first at t = dt (the current pose, the
/// origin, is implicit).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Trajectory {
    poses: Vec<Pose>,
}

impl Trajectory {
    /// A trajectory from its poses.
    pub fn new(poses: Vec<Pose>) -> Self {
        Self { poses }
    }

    /// A trajectory from `[x, y, heading]` rows, the layout of NAVSIM's `Trajectory.poses`.
    pub fn from_rows(rows: &[[f64; 3]]) -> Self {
        Self {
            poses: rows.iter().map(|r| Pose::new(r[0], r[1], r[2])).collect(),
        }
    }

    /// The poses.
    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// Mutable access to the poses.
    pub fn poses_mut(&mut self) -> &mut [Pose] {
        &mut self.poses
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// True when there are no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The index and value of the first non-finite coordinate, if any.
    pub fn first_non_finite(&self) -> Option<(usize, f64)> {
        first_non_finite_pose(&self.poses)
    }

    /// Consumes the trajectory and returns its poses.
    pub fn into_poses(self) -> Vec<Pose> {
        self.poses
    }
}

impl From<Vec<Pose>> for Trajectory {
    fn from(poses: Vec<Pose>) -> Self {
        Self::new(poses)
    }
}

pub(crate) fn first_non_finite_pose(poses: &[Pose]) -> Option<(usize, f64)> {
    // A branch-free (vectorised) screen first; the search only when something is off.
    let bad = poses.iter().fold(false, |bad, p| {
        bad | !(p.x.is_finite() & p.y.is_finite() & p.heading.is_finite())
    });
    if !bad {
        return None;
    }
    poses.iter().enumerate().find_map(|(i, p)| {
        [p.x, p.y, p.heading]
            .into_iter()
            .find(|v| !v.is_finite())
            .map(|v| (i, v))
    })
}

/// Wraps an angle to (−π, π]. Angles already in (−π, π] are returned unchanged (bit for bit);
/// NaN and ±∞ give NaN.
#[inline]
pub fn wrap_angle(angle: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    // Shifting by π and back would round away the low bits of small angles (1e-20 → 0), and the
    // remainder is slow; most angles the model sees are in range already.
    if angle > -PI && angle <= PI {
        return angle;
    }
    let wrapped = (angle + PI).rem_euclid(TAU) - PI;
    if wrapped <= -PI { PI } else { wrapped }
}
