//! The frame-to-frame warm start: the previous frame's solution, shifted onto this frame, as μ0
//! and/or in σ0's spread, with the anchor still at u_base.
mod common;

use common::{fan, goal_reward, same_bits};
use toad::{
    Choice, Control, FnScorer, Horizon, Inverse, KinematicModel, Optimizer, Pose, Problem,
    SearchSpace, ToadConfig, ToadError, Trajectory, WarmStart,
};

fn config(warm_start: WarmStart) -> ToadConfig {
    ToadConfig {
        warm_start,
        inverse: Inverse::Exact,
        ..ToadConfig::default()
    }
}

/// A trajectory BM drives from `v0` with constant controls.
fn driven(v0: f64, accel: f64, yaw_rate: f64) -> Trajectory {
    let model = KinematicModel::new(Horizon::NAVSIM);
    let controls = vec![Control::new(accel, yaw_rate); 8];
    Trajectory::new(model.rollout(&controls, v0).unwrap().into_parts().0)
}

#[test]
fn without_a_previous_solution_or_switched_off_it_is_the_papers_search_bit_for_bit() {
    let proposals = fan(8.0, 16, 1.0, 0.0, 3);
    let previous = driven(8.0, 0.8, 0.05);
    let plain = Problem::new(&proposals, 0, 8.0);
    let run = |config: ToadConfig, problem: &Problem<'_>| {
        let mut toad = Optimizer::new(config).unwrap();
        toad.optimize(&mut FnScorer::new(goal_reward(36.0, 3.0)), &(), problem)
            .unwrap()
    };
    let paper = run(config(WarmStart::Off), &plain);
    for (mode, problem) in [
        (WarmStart::Off, plain.with_previous(&previous)),
        (WarmStart::Mean, plain),
        (WarmStart::Both, plain),
    ] {
        let out = run(config(mode), &problem);
        assert!(
            same_bits(out.trajectory.poses(), paper.trajectory.poses()),
            "{mode:?}"
        );
        assert_eq!(out.mean_value.to_bits(), paper.mean_value.to_bits());
    }
    assert_eq!(ToadConfig::default().warm_start, WarmStart::Off);
}

#[test]
fn a_warm_mean_starts_the_search_at_the_previous_solution() {
    let proposals = fan(8.0, 16, 1.0, 0.0, 4);
    let previous = driven(8.0, 0.8, 0.05);
    let problem = Problem::new(&proposals, 0, 8.0).with_previous(&previous);
    let initial = |mode: WarmStart| {
        let mut toad = Optimizer::new(config(mode)).unwrap();
        let (_, trace) = toad
            .optimize_traced(&mut FnScorer::new(goal_reward(36.0, 3.0)), &(), &problem)
            .unwrap();
        trace.initial_mean.expect("an initial mean")
    };
    let close = |a: &Trajectory, b: &Trajectory| {
        a.poses()
            .iter()
            .zip(b.poses())
            .all(|(p, q)| (p.x - q.x).abs().max((p.y - q.y).abs()) < 1e-6)
    };
    // Exact BM⁻¹ of a trajectory BM drove gives its controls back: μ0 rolls out to it.
    assert!(close(&initial(WarmStart::Mean), &previous));
    assert!(close(&initial(WarmStart::Both), &previous));
    assert!(close(&initial(WarmStart::Off), &proposals[0]));
    assert!(close(&initial(WarmStart::Proposal), &proposals[0]));
}

#[test]
fn in_the_spread_a_distant_previous_solution_widens_the_first_samples() {
    // Far enough that β·std exceeds the floor ε on both controls once it joins the spread.
    let proposals = fan(8.0, 16, 0.3, 0.0, 5);
    let previous = driven(8.0, 2.0, 0.6);
    let problem = Problem::new(&proposals, 0, 8.0).with_previous(&previous);
    let first_spread = |mode: WarmStart| {
        let mut toad = Optimizer::new(config(mode)).unwrap();
        let (_, trace) = toad
            .optimize_traced(&mut FnScorer::new(goal_reward(36.0, 3.0)), &(), &problem)
            .unwrap();
        let ends: Vec<f64> = trace.iterations[0]
            .samples
            .iter()
            .map(|t| t.poses()[7].x + t.poses()[7].y)
            .collect();
        let mean = ends.iter().sum::<f64>() / ends.len() as f64;
        (ends.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / ends.len() as f64).sqrt()
    };
    let (off, spread) = (
        first_spread(WarmStart::Off),
        first_spread(WarmStart::Proposal),
    );
    assert!(spread > 1.2 * off, "{spread} vs {off}");
}

#[test]
fn a_good_previous_solution_helps_and_the_result_is_still_never_worse() {
    // The goal lies where the previous frame's search had arrived, away from the proposals.
    let proposals = fan(8.0, 16, 0.3, 0.0, 6);
    let previous = driven(8.0, 1.2, 0.12);
    let end = previous.poses()[7];
    let problem = Problem::new(&proposals, 0, 8.0).with_previous(&previous);
    let run = |mode: WarmStart| {
        let mut toad = Optimizer::new(config(mode)).unwrap();
        toad.optimize(&mut FnScorer::new(goal_reward(end.x, end.y)), &(), &problem)
            .unwrap()
    };
    let off = run(WarmStart::Off);
    for mode in [WarmStart::Mean, WarmStart::Both, WarmStart::Proposal] {
        let warm = run(mode);
        assert!(
            warm.choice == Choice::Base || warm.mean_value > warm.base_value,
            "{mode:?}: never worse than τ_base"
        );
        if mode != WarmStart::Proposal {
            assert!(
                warm.mean_value > off.mean_value,
                "{mode:?}: {} vs {}",
                warm.mean_value,
                off.mean_value
            );
        }
    }
    // The pose space takes the previous solution's poses.
    let mut toad = Optimizer::new(ToadConfig {
        space: SearchSpace::POSES,
        ..config(WarmStart::Both)
    })
    .unwrap();
    let out = toad
        .optimize(&mut FnScorer::new(goal_reward(end.x, end.y)), &(), &problem)
        .unwrap();
    assert!(out.choice == Choice::Base || out.mean_value > out.base_value);
}

#[test]
fn shifting_moves_the_solution_into_the_next_frame() {
    // 10 m/s straight ahead: seen from its first pose one step later it is the same line.
    let line = Trajectory::new(
        (1..=8)
            .map(|k| Pose::new(5.0 * k as f64, 0.0, 0.0))
            .collect(),
    );
    let shifted = Problem::shift_previous(&line, line.poses()[0], 1).unwrap();
    assert!(same_bits(shifted.poses(), line.poses()));
    // A constant turn at constant speed looks the same from any of its poses (two steps on).
    let arc = driven(8.0, 0.0, 0.2);
    let shifted = Problem::shift_previous(&arc, arc.poses()[1], 2).unwrap();
    for (p, q) in shifted.poses().iter().zip(arc.poses()) {
        assert!(
            (p.x - q.x)
                .abs()
                .max((p.y - q.y).abs())
                .max((p.heading - q.heading).abs())
                < 1e-9,
            "{p:?} vs {q:?}"
        );
    }
    for steps in [0, 8, 9] {
        assert!(matches!(
            Problem::shift_previous(&line, line.poses()[0], steps),
            Err(ToadError::BadWarmStart { .. })
        ));
    }
    assert!(matches!(
        Problem::shift_previous(&line, Pose::new(f64::NAN, 0.0, 0.0), 1),
        Err(ToadError::BadWarmStart { .. })
    ));
}

#[test]
fn a_previous_solution_that_does_not_fit_the_frame_is_a_typed_error() {
    let proposals = fan(8.0, 4, 1.0, 0.0, 7);
    let short = Trajectory::new(proposals[0].poses()[..6].to_vec());
    let mut nan = proposals[1].clone().into_poses();
    nan[3].y = f64::NAN;
    let nan = Trajectory::new(nan);
    let mut toad = Optimizer::new(config(WarmStart::Both)).unwrap();
    for (previous, says) in [(&short, "6 poses"), (&nan, "pose 3")] {
        let problem = Problem::new(&proposals, 0, 8.0).with_previous(previous);
        match toad.optimize(&mut FnScorer::new(goal_reward(30.0, 0.0)), &(), &problem) {
            Err(e @ ToadError::BadWarmStart { .. }) => {
                assert!(e.to_string().contains(says), "{e}")
            }
            other => panic!("accepted: {:?}", other.map(|o| o.choice)),
        }
    }
}
