use thiserror::Error;

/// Errors of scoring and of the objective.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum RewardError {
    /// The poses of a batch do not split into trajectories of the stated length.
    #[error("a batch of {poses} poses does not split into trajectories of {steps} poses")]
    BatchShape {
        /// Number of poses passed.
        poses: usize,
        /// Poses per trajectory.
        steps: usize,
    },
    /// The score buffer does not have one slot per trajectory.
    #[error("the score buffer has {got} slots for {expected} trajectories")]
    ScoresLength {
        /// Number of trajectories.
        expected: usize,
        /// Slots in the buffer.
        got: usize,
    },
    /// A multi-frame batch does not split evenly over its frames.
    #[error("{trajectories} trajectories do not split evenly over {frames} frames")]
    FrameSplit {
        /// Number of frames.
        frames: usize,
        /// Number of trajectories.
        trajectories: usize,
    },
    /// The scorer's backend failed (a network error, a bad observation, …).
    #[error("the scorer failed: {message}")]
    Scorer {
        /// What went wrong, for a person.
        message: String,
        /// The underlying error, when there is one.
        #[source]
        source: Option<Box<dyn std::error::Error + Send + Sync + 'static>>,
    },
    /// A weight of the objective is negative or not finite.
    #[error("the objective weight {name} must be finite and non-negative (got {value})")]
    BadWeight {
        /// Which weight.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// An ensemble's κ (the weight of the members' standard deviation) is negative or not
    /// finite.
    #[error(
        "the ensemble's kappa must be finite and non-negative (got {value}): 0 scores the members' mean, larger values penalise their disagreement"
    )]
    Kappa {
        /// The value given.
        value: f64,
    },
    /// An ensemble was made of no members (or of a scorer that reports none).
    #[error(
        "an ensemble needs at least one member; for a TorchScript module, export num_members() and member_scores (docs/scorer-contract.md)"
    )]
    NoMembers,
    /// A kinematic computation inside the objective got bad input.
    #[error(transparent)]
    Kin(#[from] toad_kin::KinError),
}

impl RewardError {
    /// A scorer failure described by `message`.
    pub fn scorer(message: impl Into<String>) -> Self {
        Self::Scorer {
            message: message.into(),
            source: None,
        }
    }

    /// A scorer failure caused by `source`.
    pub fn scorer_source(
        message: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Self::Scorer {
            message: message.into(),
            source: Some(Box::new(source)),
        }
    }
}
