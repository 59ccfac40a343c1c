//! The two baselines of the paper's Tab. 2, as plain functions: "smoothing" projects τ_base onto
//! what BM can drive, "re-scoring" picks the proposal the scorer likes best. Neither searches.

use toad_kin::{Control, KinematicModel, SmoothedInverse};
use toad_reward::{Scorer, TrajectoryBatch, ranks_above};

use crate::outcome::finite_or_nan;
use crate::space::{Dynamics, clamp_control};
use crate::{Choice, Outcome, Problem, Stop, ToadConfig, ToadError, Trajectory};

/// The "smoothing" baseline: BM(clamp(BM⁻¹(τ_base)), v0), with `config`'s inverse and clamp
/// margin, returned whatever it scores (it may be worse than τ_base). Only when the projection is
/// not finite does τ_base come back.
pub fn smooth(config: &ToadConfig, problem: &Problem<'_>) -> Result<Outcome, ToadError> {
    config.validate()?;
    let horizon = problem.validate()?;
    let n = horizon.steps();
    let dynamics = Dynamics::of(problem, horizon);
    let mut base_controls = vec![Control::default(); n];
    let mut smoothed = SmoothedInverse::new();
    dynamics.invert(
        config.inverse,
        &mut smoothed,
        problem.base().poses(),
        &mut base_controls,
    )?;
    let controls: Vec<Control> = base_controls
        .iter()
        .map(|&u| clamp_control(config, u))
        .collect();
    let mut poses = vec![Default::default(); n];
    let mut speeds = vec![0.0; n];
    dynamics
        .model
        .rollout_trusted(&controls, problem.speed, &mut poses, &mut speeds);
    let finite = poses.iter().all(|p: &toad_kin::Pose| p.is_finite())
        && controls.iter().all(Control::is_finite);
    Ok(if finite {
        Outcome::new(Trajectory::new(poses), controls, Choice::Smoothed)
    } else {
        Outcome::new(problem.base().clone(), base_controls, Choice::Base)
    })
}

/// The "re-scoring" baseline: S over all proposals (one scorer call), the best one returned as
/// it is; τ_base on ties and when the scorer fails (its error is then in the outcome).
pub fn rescore<S: Scorer>(
    scorer: &mut S,
    features: &S::Features,
    problem: &Problem<'_>,
) -> Result<Outcome, ToadError> {
    let horizon = problem.validate()?;
    let n = horizon.steps();
    let poses: Vec<_> = problem
        .proposals
        .iter()
        .flat_map(|t| t.poses().iter().copied())
        .collect();
    let count = problem.proposals.len();
    let mut scores = vec![f64::NAN; count];
    let batch = TrajectoryBatch::new(&poses, n).expect("validated proposals have n_p poses");
    let result = scorer.score(features, batch, &mut scores);
    let base = problem.base_index;
    let mut best = base;
    if result.is_ok() {
        for (i, &s) in scores.iter().enumerate() {
            if ranks_above(s, scores[best]) {
                best = i;
            }
        }
    }
    let trajectory = problem.proposals[best].clone();
    let controls = KinematicModel::new(horizon)
        .invert(trajectory.poses(), problem.speed)
        .expect("validated proposals invert");
    let choice = if best == base {
        Choice::Base
    } else {
        Choice::Proposal(best)
    };
    let mut outcome = Outcome::new(trajectory, controls, choice);
    outcome.evaluations = count;
    match result {
        Ok(()) => outcome.base_score = finite_or_nan(scores[base]),
        Err(e) => {
            outcome.stop = Stop::ScorerFailed;
            outcome.scorer_error = Some(e.into());
        }
    }
    Ok(outcome)
}
