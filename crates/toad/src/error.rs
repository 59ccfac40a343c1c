use thiserror::Error;

/// Why the optimiser refused a call. A failing scorer is not an error: the outcome then holds
/// τ_base and the scorer's error.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ToadError {
    /// The planner gave no trajectory.
    #[error("no proposals: the planner must give at least one trajectory (τ_base)")]
    NoProposals,
    /// The base index does not name a proposal.
    #[error("the base index {index} is out of range for {count} proposals")]
    BaseIndexOutOfRange {
        /// The index given.
        index: usize,
        /// The number of proposals.
        count: usize,
    },
    /// A proposal has no poses.
    #[error("proposal {index} has no poses")]
    EmptyProposal {
        /// Which proposal.
        index: usize,
    },
    /// Proposals of different lengths.
    #[error(
        "proposal {index} has {got} poses but proposal 0 has {expected}; all proposals must share \
         one time grid"
    )]
    ProposalLength {
        /// Which proposal.
        index: usize,
        /// The length of proposal 0.
        expected: usize,
        /// Its length.
        got: usize,
    },
    /// A pose is NaN or infinite.
    #[error("proposal {proposal}, pose {pose} has a non-finite coordinate ({value})")]
    NonFinitePose {
        /// Which proposal.
        proposal: usize,
        /// Which pose within it.
        pose: usize,
        /// The bad value.
        value: f64,
    },
    /// The previous frame's solution given for the warm start does not fit this frame.
    #[error("the previous frame's solution (the warm start) {reason}")]
    BadWarmStart {
        /// What is wrong and what to do.
        reason: String,
    },
    /// A value is finite but outside the range the optimiser accepts (see [`crate::Problem`]'s
    /// constants); within the ranges every output is finite.
    #[error(
        "{what} = {value} is out of the accepted range ({range}); check the planner's units and frame"
    )]
    OutOfRange {
        /// What was out of range.
        what: &'static str,
        /// The value.
        value: f64,
        /// The accepted range.
        range: &'static str,
    },
    /// The buffers for this call would not fit in memory.
    #[error(
        "the search buffers for {frames} frame(s) × M = {samples} samples × {poses} poses do not fit in memory;          optimise fewer frames per call or lower M"
    )]
    OutOfMemory {
        /// Frames in the call.
        frames: usize,
        /// M.
        samples: usize,
        /// Poses per trajectory.
        poses: usize,
    },
    /// A frame of a multi-frame call has another number of poses than the first valid frame.
    #[error(
        "this frame's proposals have {got} poses but the batch's have {expected}; frames optimised together must share n_p"
    )]
    FrameHorizon {
        /// n_p of the batch.
        expected: usize,
        /// n_p of this frame.
        got: usize,
    },
    /// A configuration value is out of its range.
    #[error("config field {name} = {value} is invalid: it must be {expected}")]
    BadConfig {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// More elites than samples.
    #[error(
        "elites E = {elites} exceeds samples M = {samples}; E must be at most M (paper: E = M/8)"
    )]
    TooManyElites {
        /// E.
        elites: usize,
        /// M.
        samples: usize,
    },
    /// Bad kinematic input: time step, speed, last control.
    #[error(transparent)]
    Kin(#[from] toad_kin::KinError),
    /// Bad objective settings.
    #[error(transparent)]
    Reward(#[from] toad_reward::RewardError),
    /// Bad CEM settings.
    #[error(transparent)]
    Cem(#[from] toad_cem::CemError),
}
