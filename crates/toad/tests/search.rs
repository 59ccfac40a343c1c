//! Behaviour of the optimiser on analytic rewards: it improves, it is deterministic, the
//! baselines do what they say, and the outcome reports the search.
mod common;

use std::time::Duration;

use common::{failing_scorer, fan, goal_reward, same_bits};
use toad::{
    Choice, Control, Counting, FnScorer, Horizon, Init, Inverse, KinematicModel, Optimizer,
    Problem, SearchSpace, Stop, ToadConfig, ZeroScorer,
};

#[test]
fn search_moves_toward_the_reward_and_beats_the_base() {
    let proposals = fan(8.0, 16, 1.0, 0.0, 1);
    let problem = Problem::new(&proposals, 0, 8.0);
    let mut scorer = FnScorer::new(goal_reward(36.0, 3.0));
    let mut toad = Optimizer::new(ToadConfig::default()).unwrap();
    let out = toad.optimize(&mut scorer, &(), &problem).unwrap();
    assert_eq!(out.choice, Choice::Mean);
    assert!(
        out.mean_value > out.base_value + 0.1,
        "{} vs {}",
        out.mean_value,
        out.base_value
    );
    let end = out.trajectory.poses()[7];
    let base_end = proposals[0].poses()[7];
    let dist = |x: f64, y: f64| ((x - 36.0).powi(2) + (y - 3.0).powi(2)).sqrt();
    assert!(dist(end.x, end.y) < dist(base_end.x, base_end.y));
    assert_eq!(out.iterations.len(), 5);
    // The best J of the last iteration is at least the first's: elites carry the search.
    assert!(out.iterations[4].best_value >= out.iterations[0].best_value - 1e-9);
}

#[test]
fn one_seed_gives_bit_identical_results_and_another_seed_differs() {
    let proposals = fan(6.0, 8, 1.0, 0.01, 2);
    let problem = Problem::new(&proposals, 3, 6.0).with_last_control(Control::new(0.3, 0.02));
    let run = |seed: u64| {
        let mut toad = Optimizer::new(ToadConfig {
            seed,
            ..ToadConfig::default()
        })
        .unwrap();
        let mut scorer = FnScorer::new(goal_reward(30.0, -2.0));
        toad.optimize(&mut scorer, &(), &problem).unwrap()
    };
    let (a, b, c) = (run(7), run(7), run(8));
    assert!(same_bits(a.trajectory.poses(), b.trajectory.poses()));
    assert_eq!(a.mean_value.to_bits(), b.mean_value.to_bits());
    for (x, y) in a.iterations.iter().zip(&b.iterations) {
        assert_eq!(x.best_value.to_bits(), y.best_value.to_bits());
        assert_eq!(x.elite_spread.to_bits(), y.elite_spread.to_bits());
    }
    assert_ne!(a.mean_value.to_bits(), c.mean_value.to_bits());
}

#[test]
fn reusing_an_optimizer_gives_the_same_result_as_a_fresh_one() {
    let p1 = fan(6.0, 8, 1.0, 0.0, 3);
    let p2 = fan(12.0, 20, 2.0, 0.02, 4);
    let mut reused = Optimizer::new(ToadConfig::default()).unwrap();
    let mut scorer = FnScorer::new(goal_reward(40.0, 1.0));
    reused
        .optimize(&mut scorer, &(), &Problem::new(&p1, 0, 6.0))
        .unwrap();
    let second = reused
        .optimize(&mut scorer, &(), &Problem::new(&p2, 5, 12.0))
        .unwrap();
    let mut fresh = Optimizer::new(ToadConfig::default()).unwrap();
    let alone = fresh
        .optimize(&mut scorer, &(), &Problem::new(&p2, 5, 12.0))
        .unwrap();
    assert!(same_bits(
        second.trajectory.poses(),
        alone.trajectory.poses()
    ));
}

#[test]
fn a_failing_scorer_returns_the_base_with_the_error() {
    let proposals = fan(8.0, 8, 1.0, 0.0, 5);
    let problem = Problem::new(&proposals, 2, 8.0);
    for fail_on in [0, 2, 5] {
        // Call 5 is the final scoring of τ_mean and τ_base (calls 0–4 are the iterations).
        let mut scorer = failing_scorer(fail_on);
        let mut toad = Optimizer::new(ToadConfig::default()).unwrap();
        let out = toad.optimize(&mut scorer, &(), &problem).unwrap();
        assert_eq!(out.choice, Choice::Base, "fail_on {fail_on}");
        assert!(same_bits(out.trajectory.poses(), proposals[2].poses()));
        let message = out.scorer_error.expect("error recorded").to_string();
        assert!(message.contains("backend exploded"), "{message}");
    }
}

#[test]
fn the_scorer_is_asked_once_per_iteration_and_once_at_the_end() {
    let proposals = fan(8.0, 8, 1.0, 0.0, 6);
    let mut scorer = Counting::new(ZeroScorer);
    let mut toad = Optimizer::new(ToadConfig {
        iterations: 7,
        samples: 32,
        elites: 4,
        ..ToadConfig::default()
    })
    .unwrap();
    let out = toad
        .optimize(&mut scorer, &(), &Problem::new(&proposals, 0, 8.0))
        .unwrap();
    assert_eq!(scorer.calls(), 8);
    assert_eq!(scorer.trajectories(), 7 * 32 + 2);
    assert_eq!(out.evaluations, 7 * 32 + 2);
}

#[test]
fn smoothing_returns_the_projected_base_even_when_it_is_worse() {
    let proposals = fan(8.0, 4, 1.0, 0.05, 7);
    let problem = Problem::new(&proposals, 1, 8.0);
    let config = ToadConfig {
        inverse: Inverse::Exact,
        ..ToadConfig::default()
    };
    let out = toad::smooth(&config, &problem).unwrap();
    assert_eq!(out.choice, Choice::Smoothed);
    assert!(out.iterations.is_empty());
    // Independently: BM(clamp(BM⁻¹(τ_base))) with toad-kin's allocating API.
    let model = KinematicModel::new(Horizon::NAVSIM);
    let u: Vec<Control> = model
        .invert(proposals[1].poses(), 8.0)
        .unwrap()
        .into_iter()
        .map(|c| Control::new(c.accel.clamp(-6.075, 3.6), c.yaw_rate.clamp(-1.425, 1.425)))
        .collect();
    let expected = model.rollout(&u, 8.0).unwrap();
    for (p, q) in out.trajectory.poses().iter().zip(expected.poses()) {
        assert!((p.x - q.x).abs() < 1e-12 && (p.y - q.y).abs() < 1e-12);
    }
    // Noisy poses are not in BM's image: the projection moved them.
    assert!(!same_bits(out.trajectory.poses(), proposals[1].poses()));
}

#[test]
fn rescoring_returns_the_best_proposal_unchanged() {
    let proposals = fan(8.0, 30, 2.0, 0.0, 8);
    let mut rate = goal_reward(20.0, 0.0);
    let best = (0..proposals.len())
        .max_by(|&a, &b| rate(proposals[a].poses()).total_cmp(&rate(proposals[b].poses())))
        .unwrap();
    let base = if best == 0 { 1 } else { 0 };
    let out = toad::rescore(
        &mut FnScorer::new(goal_reward(20.0, 0.0)),
        &(),
        &Problem::new(&proposals, base, 8.0),
    )
    .unwrap();
    assert_eq!(out.choice, Choice::Proposal(best));
    assert!(same_bits(out.trajectory.poses(), proposals[best].poses()));
    assert_eq!(out.evaluations, 30);
}

#[test]
fn a_passed_deadline_stops_the_search_and_stays_never_worse() {
    let proposals = fan(8.0, 8, 1.0, 0.0, 9);
    let config = ToadConfig {
        deadline: Some(Duration::ZERO),
        ..ToadConfig::default()
    };
    let mut toad = Optimizer::new(config).unwrap();
    let out = toad
        .optimize(
            &mut FnScorer::new(goal_reward(30.0, 1.0)),
            &(),
            &Problem::new(&proposals, 0, 8.0),
        )
        .unwrap();
    // No time for anything: τ_base at once, unscored.
    assert!(out.deadline_hit());
    assert_eq!(out.stop, Stop::DeadlineBeforeSelection);
    assert!(out.iterations.is_empty());
    assert_eq!(out.evaluations, 0);
    assert_eq!(out.choice, Choice::Base);
    assert!(same_bits(out.trajectory.poses(), proposals[0].poses()));
    // A generous deadline changes nothing.
    let mut relaxed = Optimizer::new(ToadConfig {
        deadline: Some(Duration::from_secs(60)),
        ..ToadConfig::default()
    })
    .unwrap();
    let mut plain = Optimizer::new(ToadConfig::default()).unwrap();
    let a = relaxed
        .optimize(
            &mut FnScorer::new(goal_reward(30.0, 1.0)),
            &(),
            &Problem::new(&proposals, 0, 8.0),
        )
        .unwrap();
    let b = plain
        .optimize(
            &mut FnScorer::new(goal_reward(30.0, 1.0)),
            &(),
            &Problem::new(&proposals, 0, 8.0),
        )
        .unwrap();
    assert!(!a.deadline_hit());
    assert_eq!(a.stop, Stop::Completed);
    assert!(same_bits(a.trajectory.poses(), b.trajectory.poses()));
}

#[test]
fn pose_space_and_normal_init_ablations_run_and_differ_from_the_default() {
    let proposals = fan(8.0, 16, 1.0, 0.0, 10);
    let problem = Problem::new(&proposals, 0, 8.0);
    let run = |config: ToadConfig| {
        let mut toad = Optimizer::new(config).unwrap();
        toad.optimize(&mut FnScorer::new(goal_reward(34.0, 2.0)), &(), &problem)
            .unwrap()
    };
    let default = run(ToadConfig::default());
    let poses = run(ToadConfig {
        space: SearchSpace::POSES,
        ..ToadConfig::default()
    });
    let normal = run(ToadConfig {
        init: Init::Normal { std: 1.0 },
        ..ToadConfig::default()
    });
    for out in [&poses, &normal] {
        assert_eq!(out.iterations.len(), 5);
        assert!(out.choice == Choice::Base || out.mean_value > out.base_value);
        assert_ne!(out.mean_value.to_bits(), default.mean_value.to_bits());
    }
}

#[test]
fn a_single_proposal_planner_is_supported() {
    let proposals = fan(5.0, 1, 1.0, 0.0, 11);
    let mut toad = Optimizer::new(ToadConfig::default()).unwrap();
    let out = toad
        .optimize(
            &mut FnScorer::new(goal_reward(25.0, 1.5)),
            &(),
            &Problem::new(&proposals, 0, 5.0),
        )
        .unwrap();
    // std(U) = 0 over one proposal: σ0 is the floor ε, and the search still explores.
    assert!(out.iterations.iter().all(|s| s.elite_spread > 0.0));
}

#[test]
fn config_round_trips_through_json_and_rejects_unknown_fields() {
    let config = ToadConfig {
        iterations: 100,
        space: SearchSpace::POSES,
        init: Init::Normal { std: 1.0 },
        inverse: toad::Inverse::Smoothed { jerk_weight: 2.0 },
        deadline: Some(Duration::from_millis(3)),
        ..ToadConfig::default()
    };
    let json = serde_json::to_string(&config).unwrap();
    assert_eq!(serde_json::from_str::<ToadConfig>(&json).unwrap(), config);
    let partial: ToadConfig = serde_json::from_str(r#"{"iterations": 10}"#).unwrap();
    assert_eq!(
        partial,
        ToadConfig {
            iterations: 10,
            ..ToadConfig::default()
        }
    );
    assert!(serde_json::from_str::<ToadConfig>(r#"{"iteration": 10}"#).is_err());
}
