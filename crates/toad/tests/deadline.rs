//! The deadline on a deterministic clock: a scorer whose calls cost a controlled time advances a
//! fake clock, so the stopping rule, the budget of the whole call and the never-worse rule are
//! checked exactly, without sleeping.
mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use common::{failing_scorer, fan, goal_reward, same_bits};
use proptest::prelude::*;
use toad::{
    BatchFnScorer, Choice, Clock, Counting, FrameRequest, Optimizer, Pose, Problem, Scorer, Stop,
    ToadConfig, Trajectory, TrajectoryBatch,
};

/// A clock that only moves when told to.
#[derive(Debug, Default)]
struct FakeClock {
    nanos: AtomicU64,
}

impl FakeClock {
    fn advance(&self, by: Duration) {
        self.nanos.fetch_add(by.as_nanos() as u64, Ordering::SeqCst);
    }
}

impl Clock for FakeClock {
    fn now(&self) -> Duration {
        Duration::from_nanos(self.nanos.load(Ordering::SeqCst))
    }
}

/// Rates by `goal_reward`; every call (one for all frames, like a batched backend) costs
/// `per_call + per_row · rows` on the fake clock. Counted, so tests can read the calls made.
fn timed_scorer(
    clock: &Arc<FakeClock>,
    per_call: Duration,
    per_row: Duration,
) -> Counting<impl Scorer<Observation = (), Features = ()> + use<>> {
    let clock = Arc::clone(clock);
    let mut rate = goal_reward(34.0, 2.5);
    Counting::new(BatchFnScorer::new(
        move |batch: TrajectoryBatch<'_>, scores: &mut [f64]| {
            clock.advance(call_cost(per_call, per_row, batch.len()));
            for (s, t) in scores.iter_mut().zip(batch.iter()) {
                *s = rate(t);
            }
            Ok(())
        },
    ))
}

/// What one call of `timed_scorer` costs for `rows` trajectories.
fn call_cost(per_call: Duration, per_row: Duration, rows: usize) -> Duration {
    per_call + per_row * rows as u32
}

const MS: Duration = Duration::from_millis(1);
const US: Duration = Duration::from_micros(1);

fn proposals() -> Vec<Trajectory> {
    fan(8.0, 8, 1.0, 0.02, 21)
}

fn deadline_config(budget: Duration, estimate: Option<Duration>) -> ToadConfig {
    ToadConfig {
        iterations: 100,
        deadline: Some(budget),
        iteration_estimate: estimate,
        ..ToadConfig::default()
    }
}

#[test]
fn the_search_stops_when_the_next_iteration_and_the_selection_would_not_fit() {
    let clock = Arc::new(FakeClock::default());
    let proposals = proposals();
    let problem = Problem::new(&proposals, 0, 8.0);
    // 1 ms per call whatever the batch; a 3.5 ms budget and no estimate.
    let mut scorer = timed_scorer(&clock, MS, Duration::ZERO);
    let mut toad = Optimizer::with_clock(
        deadline_config(Duration::from_micros(3500), None),
        clock.clone(),
    )
    .unwrap();
    let out = toad.optimize(&mut scorer, &(), &problem).unwrap();
    // Iteration 1 runs unpredicted (t = 1 ms); iteration 2 fits with the selection (1 + 1 + 1 ≤
    // 3.5); a third would not (2 + 1 + 1 > 3.5); the selection ends at 3 ms.
    assert_eq!(out.iterations.len(), 2);
    assert_eq!(out.stop, Stop::Deadline);
    assert!(out.deadline_hit());
    assert_eq!(out.elapsed, 3 * MS);
    assert_eq!(scorer.calls(), 3);
    assert_eq!(out.evaluations, 2 * 64 + 2);

    // The next call predicts from this one (1 ms per iteration, 1 ms for the selection) and
    // stops at the same place.
    let before = clock.now();
    let again = toad.optimize(&mut scorer, &(), &problem).unwrap();
    assert_eq!(again.iterations.len(), 2);
    assert_eq!(clock.now() - before, 3 * MS);
}

#[test]
fn a_binding_deadline_only_truncates_the_search() {
    let clock = Arc::new(FakeClock::default());
    let proposals = proposals();
    let problem = Problem::new(&proposals, 2, 8.0);
    let mut scorer = timed_scorer(&clock, MS, Duration::ZERO);
    let mut timed = Optimizer::with_clock(
        deadline_config(Duration::from_micros(4500), Some(MS)),
        clock,
    )
    .unwrap();
    let cut = timed.optimize(&mut scorer, &(), &problem).unwrap();
    assert_eq!(cut.iterations.len(), 3); // 3 + 1 ≤ 4.5 < 4 + 1
    let mut plain = Optimizer::new(ToadConfig {
        iterations: 3,
        ..ToadConfig::default()
    })
    .unwrap();
    let full = plain.optimize(&mut common_scorer(), &(), &problem).unwrap();
    assert_eq!(full.stop, Stop::Completed);
    assert_eq!(cut.choice, full.choice);
    assert!(same_bits(cut.trajectory.poses(), full.trajectory.poses()));
    assert_eq!(cut.mean_value.to_bits(), full.mean_value.to_bits());
}

/// The same reward as `timed_scorer`, without a clock.
fn common_scorer() -> toad::FnScorer<impl FnMut(&[Pose]) -> f64> {
    toad::FnScorer::new(goal_reward(34.0, 2.5))
}

#[test]
fn no_time_for_the_selection_returns_the_base_at_once() {
    let clock = Arc::new(FakeClock::default());
    let proposals = proposals();
    let problem = Problem::new(&proposals, 5, 8.0);
    let mut scorer = timed_scorer(&clock, 2 * MS, Duration::ZERO);
    let mut toad = Optimizer::with_clock(deadline_config(MS, Some(2 * MS)), clock.clone()).unwrap();
    let out = toad.optimize(&mut scorer, &(), &problem).unwrap();
    assert_eq!(out.stop, Stop::DeadlineBeforeSelection);
    assert_eq!(out.choice, Choice::Base);
    assert!(same_bits(out.trajectory.poses(), proposals[5].poses()));
    assert_eq!(scorer.calls(), 0);
    assert_eq!(out.evaluations, 0);
    assert_eq!(out.elapsed, Duration::ZERO);
    assert!(out.base_value.is_nan() && out.mean_value.is_nan());
}

#[test]
fn the_outcome_says_why_the_search_stopped() {
    let proposals = proposals();
    let problem = Problem::new(&proposals, 0, 8.0);
    let mut toad = Optimizer::new(ToadConfig::default()).unwrap();
    let done = toad.optimize(&mut common_scorer(), &(), &problem).unwrap();
    assert_eq!(done.stop, Stop::Completed);
    assert_eq!(done.iterations.len(), 5);
    assert!(!done.deadline_hit());
    for fail_on in [1, 5] {
        let mut failing = failing_scorer(fail_on);
        let out = toad.optimize(&mut failing, &(), &problem).unwrap();
        assert_eq!(out.stop, Stop::ScorerFailed, "failing on call {fail_on}");
        assert_eq!(out.choice, Choice::Base);
        assert!(out.scorer_error.is_some());
    }
}

#[test]
fn the_lockstep_call_shares_one_budget_and_scales_its_prediction_with_the_batch() {
    let clock = Arc::new(FakeClock::default());
    let proposals = proposals();
    // 0.2 ms per call and 10 µs per trajectory: one frame's iteration costs 0.84 ms, four
    // frames' 2.76 ms.
    let mut scorer = timed_scorer(&clock, Duration::from_micros(200), 10 * US);
    let budget = 9 * MS;
    let mut toad = Optimizer::with_clock(deadline_config(budget, None), clock.clone()).unwrap();
    // A first single-frame call teaches the optimiser its costs at B = 1.
    let single = toad
        .optimize(&mut scorer, &(), &Problem::new(&proposals, 0, 8.0))
        .unwrap();
    assert!(single.elapsed <= budget, "{:?}", single.elapsed);
    let requests: Vec<FrameRequest<'_, ()>> = (0..4)
        .map(|b| FrameRequest {
            features: &(),
            problem: Problem::new(&proposals, b, 8.0),
            seed: b as u64,
        })
        .collect();
    let before = clock.now();
    let outcomes = toad.optimize_frames(&mut scorer, &requests);
    let spent = clock.now() - before;
    // The B = 1 costs scaled ×4 (0.84 → 3.36 ms per iteration, 0.22 → 0.88 ms for the selection)
    // predict the first iteration conservatively; after it the measured 2.76 ms takes over.
    assert!(spent <= budget, "{spent:?}");
    let runs: Vec<usize> = outcomes
        .iter()
        .map(|o| o.as_ref().unwrap().iterations.len())
        .collect();
    assert!(runs.iter().all(|&r| r == runs[0] && r >= 2), "{runs:?}");
    for o in &outcomes {
        let o = o.as_ref().unwrap();
        assert_eq!(o.stop, Stop::Deadline);
        assert_eq!(o.elapsed, spent);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// With a prediction available (a configured estimate on the first call, the first call's
    /// measurements on the second), the whole call ends within its budget, it stops no earlier
    /// than it must, and it is never worse than τ_base.
    #[test]
    fn the_call_ends_within_its_budget_and_stays_never_worse(
        per_call_us in 50u64..5_000,
        per_row_us in 0u64..40,
        budget_us in 200u64..30_000,
        base in 0usize..8,
    ) {
        let clock = Arc::new(FakeClock::default());
        let proposals = proposals();
        let problem = Problem::new(&proposals, base, 8.0);
        let (per_call, per_row) = (Duration::from_micros(per_call_us), Duration::from_micros(per_row_us));
        let mut scorer = timed_scorer(&clock, per_call, per_row);
        let iteration = call_cost(per_call, per_row, 64);
        let budget = Duration::from_micros(budget_us);
        let mut toad = Optimizer::with_clock(
            deadline_config(budget, Some(iteration)),
            clock.clone(),
        )
        .unwrap();
        for call in 0..2 {
            let before = clock.now();
            let out = toad.optimize(&mut scorer, &(), &problem).unwrap();
            let spent = clock.now() - before;
            prop_assert_eq!(spent, out.elapsed);
            prop_assert!(spent <= budget, "call {}: {:?} > {:?}", call, spent, budget);
            match out.stop {
                Stop::Deadline if call == 1 => {
                    // Tight on the second call: one more iteration would have overrun.
                    prop_assert!(spent + iteration > budget);
                }
                Stop::DeadlineBeforeSelection => {
                    // Only when the prediction of the selection (one iteration's cost, before
                    // a selection was measured) exceeds the whole budget.
                    prop_assert!(iteration > budget);
                    prop_assert_eq!(out.evaluations, 0);
                }
                Stop::Completed => prop_assert_eq!(out.iterations.len(), 100),
                _ => {}
            }
            match out.choice {
                Choice::Base => prop_assert!(same_bits(out.trajectory.poses(), proposals[base].poses())),
                Choice::Mean => prop_assert!(out.mean_value > out.base_value),
                other => prop_assert!(false, "unexpected choice {:?}", other),
            }
        }
    }
}
