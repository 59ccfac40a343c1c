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

    /// Checks the problem and returns its horizon.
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
        }
        toad_kin::check_speed(self.speed)?;
        self.last_control.check_finite("last executed control", 0)?;
        Ok(horizon)
    }
}
