//! Poses, trajectories and controls in the ego rear-axle frame, the kinematic model BM with its exact
//! inverse BM⁻¹, and the comfort quantities derived from a control sequence.
//!
//! The model is the one the public TOAD reference rolls out (a unicycle in acceleration and yaw rate,
//! integrated at the step midpoint, speed clamped at zero). See [`KinematicModel`] for the
//! discretisation and for what the inverse does with trajectories the model cannot produce exactly.
//!
//! ```
//! use toad_kin::{Control, Horizon, KinematicModel};
//!
//! let model = KinematicModel::new(Horizon::NAVSIM);
//! let controls = vec![Control::new(0.5, 0.05); 8];
//! let rollout = model.rollout(&controls, 6.0)?;
//! let recovered = model.invert(rollout.poses(), 6.0)?;
//! for (u, r) in controls.iter().zip(&recovered) {
//!     assert!((u.accel - r.accel).abs() < 1e-9 && (u.yaw_rate - r.yaw_rate).abs() < 1e-9);
//! }
//! # Ok::<(), toad_kin::KinError>(())
//! ```

mod comfort;
mod error;
mod lanes;
mod model;
mod smoothed;
mod types;

pub use comfort::{ComfortLimits, ComfortStep};
pub use error::KinError;
pub use lanes::{LANES, RolloutLanes};
pub use model::{KinematicModel, Rollout, check_speed};
pub use smoothed::SmoothedInverse;
pub use types::{Control, Horizon, Pose, Trajectory, wrap_angle};
