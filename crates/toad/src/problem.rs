use toad_kin::{Control, Horizon, Trajectory};

use crate::ToadError;

/// One frame's planning problem: the base planner's output and the ego's current motion.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// 𝒯, the planner's N ≥ 1 proposals, all on the same time grid.
    pub proposals: &'a [Trajectory],
    /// The index of τ_base in `proposals`.
    pub base_index: usize,
    /// v0, the current ego speed (m/s, ≥ 0).
    pub speed: f64,
    /// The control executed just before t = 0 (the history of the jerk terms).
    pub last_control: Control,
    /// The proposals' time step in seconds (NAVSIM: 0.5).
    pub dt: f64,
}

impl<'a> Problem<'a> {
    /// The fastest ego speed accepted, m/s (360 km/h: above any road vehicle).
    pub const MAX_SPEED: f64 = 100.0;
    /// The largest |x| or |y| of a pose accepted, m (poses are in the ego frame: 100 km).
    pub const MAX_COORDINATE: f64 = 1.0e5;
    /// The largest |heading| accepted, rad (headings may be unwrapped, not unbounded).
    pub const MAX_HEADING: f64 = 1.0e4;
    /// The accepted time steps, s.
    pub const DT_RANGE: (f64, f64) = (1.0e-3, 10.0);
    /// The most poses per proposal accepted.
    pub const MAX_POSES: usize = 1000;
    /// The largest |a| (m/s²) or |ω| (rad/s) of the last executed control accepted.
    pub const MAX_LAST_CONTROL: f64 = 100.0;

    /// A problem on NAVSIM's grid (dt = 0.5 s) with no prior control (a = ω = 0).
    pub fn new(proposals: &'a [Trajectory], base_index: usize, speed: f64) -> Self {
        Self {
            proposals,
            base_index,
            speed,
            last_control: Control::default(),
            dt: Horizon::NAVSIM.dt(),
        }
    }

    /// Sets the last executed control.
    pub fn with_last_control(mut self, control: Control) -> Self {
        self.last_control = control;
        self
    }

    /// Sets the time step.
    pub fn with_dt(mut self, dt: f64) -> Self {
        self.dt = dt;
        self
    }

    /// τ_base.
    ///
    /// # Panics
    /// When the base index is out of range (see [`Problem::validate`]).
    pub fn base(&self) -> &'a Trajectory {
        &self.proposals[self.base_index]
    }

    /// Checks the problem and returns its horizon. Beyond finiteness, every value must lie in the
    /// ranges a planner can meet (the `MAX_*` and [`Problem::DT_RANGE`] constants): within them
    /// every output of the optimiser is finite.
    pub fn validate(&self) -> Result<Horizon, ToadError> {
        let first = self.proposals.first().ok_or(ToadError::NoProposals)?;
        if self.base_index >= self.proposals.len() {
            return Err(ToadError::BaseIndexOutOfRange {
                index: self.base_index,
                count: self.proposals.len(),
            });
        }
        if first.is_empty() {
            return Err(ToadError::EmptyProposal { index: 0 });
        }
        let horizon = Horizon::new(first.len(), self.dt)?;
        let out_of_range = |what: &'static str, value: f64, range: &'static str| {
            Err(ToadError::OutOfRange { what, value, range })
        };
        if !(Self::DT_RANGE.0..=Self::DT_RANGE.1).contains(&self.dt) {
            return out_of_range("time step dt", self.dt, "1e-3 ..= 10 s");
        }
        if first.len() > Self::MAX_POSES {
            return out_of_range("poses per proposal", first.len() as f64, "1 ..= 1000");
        }
        for (index, t) in self.proposals.iter().enumerate() {
            if t.len() != first.len() {
                return Err(ToadError::ProposalLength {
                    index,
                    expected: first.len(),
                    got: t.len(),
                });
            }
            if let Some((pose, value)) = t.first_non_finite() {
                return Err(ToadError::NonFinitePose {
                    proposal: index,
                    pose,
                    value,
                });
            }
            for p in t.poses() {
                if p.x.abs().max(p.y.abs()) > Self::MAX_COORDINATE {
                    let value = if p.x.abs() > p.y.abs() { p.x } else { p.y };
                    return out_of_range("pose coordinate", value, "|x|, |y| <= 1e5 m");
                }
                if p.heading.abs() > Self::MAX_HEADING {
                    return out_of_range("pose heading", p.heading, "|heading| <= 1e4 rad");
                }
            }
        }
        toad_kin::check_speed(self.speed)?;
        if self.speed > Self::MAX_SPEED {
            return out_of_range("ego speed v0", self.speed, "0 ..= 100 m/s");
        }
        self.last_control.check_finite("last executed control", 0)?;
        for value in [self.last_control.accel, self.last_control.yaw_rate] {
            if value.abs() > Self::MAX_LAST_CONTROL {
                return out_of_range(
                    "last executed control",
                    value,
                    "|a| <= 100 m/s², |ω| <= 100 rad/s",
                );
            }
        }
        Ok(horizon)
    }
}
