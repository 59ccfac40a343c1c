//! Shared builders for the optimiser's tests.
#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use toad::{
    BatchFnScorer, Control, Horizon, KinematicModel, Pose, RewardError, Scorer, Trajectory,
    TrajectoryBatch,
};

/// Proposals rolled out from `base` controls plus per-proposal offsets, with optional pose noise.
pub fn fan(v0: f64, count: usize, spread: f64, noise: f64, seed: u64) -> Vec<Trajectory> {
    let model = KinematicModel::new(Horizon::NAVSIM);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let mut next = move || rng.random_range(-1.0..1.0);
    (0..count)
        .map(|_| {
            let a = spread * next();
            let w = 0.1 * spread * next();
            let controls: Vec<Control> =
                (0..8).map(|_| Control::new(a + 0.2 * next(), w)).collect();
            let mut poses = model.rollout(&controls, v0).unwrap().into_parts().0;
            for p in &mut poses {
                p.x += noise * next();
                p.y += noise * next();
                p.heading += 0.1 * noise * next();
            }
            Trajectory::new(poses)
        })
        .collect()
}

/// A deterministic reward over poses: prefers ending near (x_goal, y_goal) with a small heading.
pub fn goal_reward(x_goal: f64, y_goal: f64) -> impl FnMut(&[Pose]) -> f64 {
    move |poses: &[Pose]| {
        let end = poses[poses.len() - 1];
        -((end.x - x_goal).powi(2) + (end.y - y_goal).powi(2)) / 10.0 - end.heading.powi(2)
    }
}

/// A scorer that fails on its `fail_on`-th call (0-based), and rates by `goal_reward` otherwise.
pub fn failing_scorer(fail_on: usize) -> impl Scorer<Observation = (), Features = ()> {
    let mut calls = 0;
    let mut rate = goal_reward(30.0, 2.0);
    BatchFnScorer::new(move |batch: TrajectoryBatch<'_>, scores: &mut [f64]| {
        let call = calls;
        calls += 1;
        if call == fail_on {
            return Err(RewardError::scorer("backend exploded"));
        }
        for (s, t) in scores.iter_mut().zip(batch.iter()) {
            *s = rate(t);
        }
        Ok(())
    })
}

/// Bitwise equality of two pose sequences.
pub fn same_bits(a: &[Pose], b: &[Pose]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(p, q)| {
            p.x.to_bits() == q.x.to_bits()
                && p.y.to_bits() == q.y.to_bits()
                && p.heading.to_bits() == q.heading.to_bits()
        })
}
