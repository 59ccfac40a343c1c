//! The deadline: a clock, and the rule that decides whether one more CEM iteration (and, at the
//! end, the final selection) still fits in the budget.
//!
//! An iteration is only started when its predicted cost *plus* the final selection's predicted
//! cost fit in what is left, so the call as a whole ends within the budget; when not even the
//! selection fits, τ_base is returned unscored. Predictions come from the costs measured in this
//! call (its dearest iteration), else from the optimiser's previous calls, else from
//! [`ToadConfig::iteration_estimate`](crate::ToadConfig::iteration_estimate).
//!
//! Across calls a stage's cost is the smaller of the last two measurements (scaled up to a larger
//! batch, never down), so one preempted call does not make the next ones give up; a stage that a
//! call did not measure has its remembered cost shrunk by 1/8 (never below the configured
//! estimate), so a remembered outlier cannot lock the search out for good.

use std::fmt;
use std::time::{Duration, Instant};

/// A monotonic clock: the time since a fixed, arbitrary origin.
///
/// The optimiser reads it to enforce [`ToadConfig::deadline`](crate::ToadConfig::deadline) and to
/// report [`Outcome::elapsed`](crate::Outcome::elapsed). [`SystemClock`] is the default; a test can
/// install a deterministic one with [`Optimizer::with_clock`](crate::Optimizer::with_clock).
pub trait Clock: fmt::Debug + Send + Sync {
    /// Time since this clock's origin; never decreases.
    fn now(&self) -> Duration;
}

/// The wall clock ([`Instant`]).
#[derive(Debug, Clone, Copy)]
pub struct SystemClock {
    origin: Instant,
}

impl SystemClock {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for SystemClock {
    fn now(&self) -> Duration {
        self.origin.elapsed()
    }
}

/// Why the search stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Stop {
    /// All K iterations ran (the smoothing and re-scoring baselines run none and report this).
    Completed,
    /// The deadline: one more iteration plus the final selection would not have fit. The final
    /// selection ran on the iterations done so far.
    Deadline,
    /// The deadline left no time even for the final selection: τ_base was returned at once,
    /// unscored (still never worse than the base).
    DeadlineBeforeSelection,
    /// The scorer failed (see [`Outcome::scorer_error`](crate::Outcome::scorer_error)); τ_base was
    /// returned.
    ScorerFailed,
}

/// A measured cost and the number of trajectories scored in it.
#[derive(Debug, Clone, Copy)]
struct Cost {
    time: Duration,
    rows: usize,
}

impl Cost {
    /// The predicted cost of a stage scoring `rows` trajectories: linear in the rows when the batch
    /// grew, unchanged when it shrank (a scorer's fixed per-call cost does not shrink with it).
    fn predict(self, rows: usize) -> Duration {
        if rows <= self.rows || self.rows == 0 {
            self.time
        } else {
            self.time.mul_f64(rows as f64 / self.rows as f64)
        }
    }
}

/// The last two measurements of one stage.
#[derive(Debug, Clone, Copy, Default)]
struct StageMemory {
    last: [Option<Cost>; 2],
}

impl StageMemory {
    /// The prediction for `rows` trajectories: the smaller of the last two measurements.
    fn predict(&self, rows: usize) -> Option<Duration> {
        self.last.iter().flatten().map(|c| c.predict(rows)).min()
    }

    fn push(&mut self, cost: Cost) {
        self.last = [Some(cost), self.last[0]];
    }

    /// Shrinks the remembered costs by 1/8, not below `floor`.
    fn decay(&mut self, floor: Duration) {
        for cost in self.last.iter_mut().flatten() {
            cost.time = cost.time.mul_f64(7.0 / 8.0).max(floor.min(cost.time));
        }
    }
}

/// What one optimiser remembers between calls: the costs of its last iterations and selections.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct CostMemory {
    iteration: StageMemory,
    selection: StageMemory,
}

/// The stopping rule of one call.
#[derive(Debug)]
pub(crate) struct Budget {
    deadline: Option<Duration>,
    start: Duration,
    /// The dearest iteration measured in this call.
    iteration: Option<Duration>,
    /// The prediction of one iteration before any ran in this call.
    prior_iteration: Option<Duration>,
    /// The prediction of the final selection.
    selection: Option<Duration>,
    /// The configured estimate (the floor of a remembered cost's decay).
    estimate: Option<Duration>,
    /// Trajectories scored per iteration and in the final selection.
    iteration_rows: usize,
    selection_rows: usize,
}

impl Budget {
    /// The rule for a call that began at `start`, with `iteration_rows` trajectories per iteration
    /// and `selection_rows` in the final selection.
    pub(crate) fn new(
        deadline: Option<Duration>,
        estimate: Option<Duration>,
        memory: &CostMemory,
        start: Duration,
        iteration_rows: usize,
        selection_rows: usize,
    ) -> Self {
        Self {
            deadline,
            start,
            iteration: None,
            prior_iteration: memory.iteration.predict(iteration_rows).or(estimate),
            selection: memory.selection.predict(selection_rows),
            estimate,
            iteration_rows,
            selection_rows,
        }
    }

    /// Whether work predicted to cost `cost` fits in what is left at `now`: always without a
    /// deadline, never once it has passed, and whenever time is left if there is no prediction.
    fn fits(&self, now: Duration, cost: Option<Duration>) -> bool {
        let Some(deadline) = self.deadline else {
            return true;
        };
        let remaining = deadline.saturating_sub(now.saturating_sub(self.start));
        !remaining.is_zero() && cost.is_none_or(|c| c <= remaining)
    }

    /// The predicted cost of the final selection: measured before, else one iteration's (scoring
    /// 2 trajectories per frame costs at most scoring M of them).
    fn selection_cost(&self) -> Option<Duration> {
        self.selection.or(self.iteration).or(self.prior_iteration)
    }

    /// Whether one more iteration and then the final selection fit in what is left at `now`.
    /// Without any prediction (the first call of an optimiser with no configured estimate) an
    /// iteration is started whenever time is left.
    pub(crate) fn iteration_fits(&self, now: Duration) -> bool {
        let iteration = self.iteration.or(self.prior_iteration);
        let with_selection = iteration.map(|i| i + self.selection_cost().unwrap_or(i));
        self.fits(now, with_selection)
    }

    /// Whether the final selection fits in what is left at `now`.
    pub(crate) fn selection_fits(&self, now: Duration) -> bool {
        self.fits(now, self.selection_cost())
    }

    /// Records one iteration that took `time`.
    pub(crate) fn record_iteration(&mut self, time: Duration) {
        self.iteration = Some(self.iteration.map_or(time, |t| t.max(time)));
    }

    /// Updates `memory` with this call's measurements (`selection`: the final selection's time,
    /// when it ran and the scorer did not fail).
    pub(crate) fn remember(&self, memory: &mut CostMemory, selection: Option<Duration>) {
        let floor = self.estimate.unwrap_or(Duration::ZERO);
        for (stage, time, rows) in [
            (&mut memory.iteration, self.iteration, self.iteration_rows),
            (&mut memory.selection, selection, self.selection_rows),
        ] {
            match time {
                Some(time) => stage.push(Cost { time, rows }),
                None => stage.decay(floor),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn an_iteration_starts_only_when_it_and_the_selection_fit() {
        let mut budget = Budget::new(Some(10 * MS), None, &CostMemory::default(), MS, 64, 2);
        // Nothing measured yet: the first iteration runs while time is left.
        assert!(budget.iteration_fits(2 * MS));
        budget.record_iteration(3 * MS);
        // 3 ms iteration + 3 ms selection (no selection measured: one iteration's cost).
        assert!(budget.iteration_fits(5 * MS)); // 6 ms left
        assert!(!budget.iteration_fits(6 * MS)); // 5 ms left
        assert!(budget.selection_fits(8 * MS)); // 3 ms left
        assert!(!budget.selection_fits(9 * MS));
        // No deadline: always.
        let free = Budget::new(None, None, &CostMemory::default(), MS, 64, 2);
        assert!(free.iteration_fits(Duration::MAX));
        assert!(free.selection_fits(Duration::MAX));
    }

    #[test]
    fn the_previous_call_predicts_the_first_iteration_scaled_to_a_larger_batch_only() {
        let mut memory = CostMemory::default();
        let mut first = Budget::new(Some(20 * MS), None, &memory, Duration::ZERO, 64, 2);
        first.record_iteration(2 * MS);
        first.record_iteration(4 * MS);
        first.remember(&mut memory, Some(MS));
        // Same batch: 4 ms (the dearest) + 1 ms.
        let same = Budget::new(Some(5 * MS), None, &memory, Duration::ZERO, 64, 2);
        assert!(same.iteration_fits(Duration::ZERO));
        assert!(!same.iteration_fits(Duration::from_micros(1)));
        // Four times the rows: 16 ms + 4 ms.
        let larger = Budget::new(Some(20 * MS), None, &memory, Duration::ZERO, 256, 8);
        assert!(larger.iteration_fits(Duration::ZERO));
        assert!(!larger.iteration_fits(Duration::from_micros(1)));
        // A smaller batch keeps the measured cost.
        let smaller = Budget::new(Some(5 * MS), None, &memory, Duration::ZERO, 16, 1);
        assert!(!smaller.iteration_fits(Duration::from_micros(1)));
    }

    #[test]
    fn one_outlier_does_not_lock_the_search_out() {
        let mut memory = CostMemory::default();
        let calls = [(MS, MS), (9 * MS, 9 * MS)]; // a normal call, then a preempted one
        for (iteration, selection) in calls {
            let mut budget = Budget::new(Some(20 * MS), None, &memory, Duration::ZERO, 64, 2);
            budget.record_iteration(iteration);
            budget.remember(&mut memory, Some(selection));
        }
        // The smaller of the last two: 1 ms + 1 ms fits in 2 ms.
        let next = Budget::new(Some(2 * MS), None, &memory, Duration::ZERO, 64, 2);
        assert!(next.iteration_fits(Duration::ZERO));

        // Two outliers in a row: calls that cannot measure shrink them until a stage fits again.
        let mut memory = CostMemory::default();
        for _ in 0..2 {
            let mut budget = Budget::new(Some(20 * MS), None, &memory, Duration::ZERO, 64, 2);
            budget.record_iteration(8 * MS);
            budget.remember(&mut memory, Some(8 * MS));
        }
        let mut skipped = 0;
        loop {
            let budget = Budget::new(Some(2 * MS), None, &memory, Duration::ZERO, 64, 2);
            if budget.selection_fits(Duration::ZERO) {
                break;
            }
            budget.remember(&mut memory, None);
            skipped += 1;
        }
        // 8 ms · (7/8)^11 ≈ 1.8 ms.
        assert_eq!(skipped, 11);

        // With a configured estimate the shrinking stops there.
        let mut memory = CostMemory::default();
        let mut budget = Budget::new(Some(20 * MS), Some(3 * MS), &memory, Duration::ZERO, 64, 2);
        budget.record_iteration(8 * MS);
        budget.remember(&mut memory, Some(8 * MS));
        for _ in 0..100 {
            let budget = Budget::new(Some(2 * MS), Some(3 * MS), &memory, Duration::ZERO, 64, 2);
            assert!(!budget.selection_fits(Duration::ZERO));
            budget.remember(&mut memory, None);
        }
        let budget = Budget::new(Some(3 * MS), Some(3 * MS), &memory, Duration::ZERO, 64, 2);
        assert!(budget.selection_fits(Duration::ZERO));
    }

    #[test]
    fn a_configured_estimate_predicts_the_first_call() {
        let budget = Budget::new(
            Some(5 * MS),
            Some(2 * MS),
            &CostMemory::default(),
            MS,
            64,
            2,
        );
        assert!(budget.iteration_fits(2 * MS)); // 4 ms left: 2 + 2
        assert!(!budget.iteration_fits(Duration::from_micros(2001)));
        assert!(budget.selection_fits(4 * MS));
        assert!(!budget.selection_fits(Duration::from_micros(4001)));
    }

    #[test]
    fn a_passed_deadline_fits_nothing() {
        let budget = Budget::new(Some(MS), None, &CostMemory::default(), MS, 64, 2);
        assert!(!budget.iteration_fits(2 * MS));
        assert!(!budget.selection_fits(2 * MS));
        let zero = Budget::new(
            Some(Duration::ZERO),
            None,
            &CostMemory::default(),
            MS,
            64,
            2,
        );
        assert!(!zero.iteration_fits(MS));
        assert!(!zero.selection_fits(MS));
    }
}
