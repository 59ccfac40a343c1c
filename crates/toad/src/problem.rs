use toad_kin::{Control, Horizon, Pose, Trajectory};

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
    /// The previous frame's solution in this frame's ego frame and time grid (see
    /// [`Problem::shift_previous`]), for [`crate::WarmStart`]; `None` for none.
    pub previous: Option<&'a Trajectory>,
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
            previous: None,
        }
    }

    /// Sets the previous frame's solution, already in this frame's ego frame and time grid
    /// ([`Problem::shift_previous`] makes it from the previous frame's result). It enters the
    /// search as [`crate::ToadConfig::warm_start`] says.
    pub fn with_previous(mut self, previous: &'a Trajectory) -> Self {
        self.previous = Some(previous);
        self
    }

    /// The previous frame's solution as this frame sees it: `previous` (poses at t = dt … n·dt in
    /// the previous frame's ego frame) seen from `ego`, the ego's pose now in that frame, and
    /// `steps` steps later (the frames are `steps`·dt apart): its first `steps` poses are
    /// dropped, the rest moved into the current ego frame, and the last `steps` poses continue
    /// its final step (the same displacement in the last pose's frame, the same heading change).
    ///
    /// Errors: `steps` of 0 or not below the trajectory's length, or a non-finite `ego`.
    pub fn shift_previous(
        previous: &Trajectory,
        ego: Pose,
        steps: usize,
    ) -> Result<Trajectory, ToadError> {
        let n = previous.len();
        if steps == 0 || steps >= n {
            return Err(ToadError::BadWarmStart {
                reason: format!(
                    "a shift of {steps} steps: the frames must be 1 ..= {} steps apart",
                    n.saturating_sub(1)
                ),
            });
        }
        if !ego.is_finite() {
            return Err(ToadError::BadWarmStart {
                reason: "the ego pose the shift starts from is not finite".into(),
            });
        }
        let (sin, cos) = ego.heading.sin_cos();
        let local = |p: &Pose| {
            let (dx, dy) = (p.x - ego.x, p.y - ego.y);
            Pose::new(
                cos * dx + sin * dy,
                -sin * dx + cos * dy,
                p.heading - ego.heading,
            )
        };
        let mut poses: Vec<Pose> = previous.poses()[steps..].iter().map(local).collect();
        // The final step, in the frame of the pose it starts from, repeated.
        let (a, b) = (previous.poses()[n - 2], previous.poses()[n - 1]);
        let (s, c) = a.heading.sin_cos();
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        let (forward, left) = (c * dx + s * dy, -s * dx + c * dy);
        let turn = b.heading - a.heading;
        let mut last = *previous.poses().last().expect("n >= 2");
        for _ in 0..steps {
            let (s, c) = last.heading.sin_cos();
            last = Pose::new(
                last.x + c * forward - s * left,
                last.y + s * forward + c * left,
                last.heading + turn,
            );
            poses.push(local(&last));
        }
        Ok(Trajectory::new(poses))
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
        if let Some(previous) = self.previous {
            if previous.len() != first.len() {
                return Err(ToadError::BadWarmStart {
                    reason: format!(
                        "has {} poses, the proposals {}: shift it onto this frame's grid \
                         (Problem::shift_previous)",
                        previous.len(),
                        first.len()
                    ),
                });
            }
            let in_range = |p: &Pose| {
                p.is_finite()
                    && p.x.abs().max(p.y.abs()) <= Self::MAX_COORDINATE
                    && p.heading.abs() <= Self::MAX_HEADING
            };
            if let Some(k) = previous.poses().iter().position(|p| !in_range(p)) {
                return Err(ToadError::BadWarmStart {
                    reason: format!(
                        "pose {k} is not finite or out of the accepted range \
                         (|x|, |y| <= 1e5 m, |heading| <= 1e4 rad)"
                    ),
                });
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
