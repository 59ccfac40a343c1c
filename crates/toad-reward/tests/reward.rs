//! The regularisers, the objective and the scorer plumbing.
use proptest::prelude::*;
use toad_kin::{ComfortLimits, ComfortStep, Control, Pose};
use toad_reward::{
    ComfortTerms, Counting, FnScorer, Objective, RewardError, Scorer, TrajectoryBatch, ZeroScorer,
    anchor_cost, comfort_cost, ranks_above,
};

const L: ComfortLimits = ComfortLimits::NUPLAN;

fn inside() -> ComfortStep {
    ComfortStep {
        lon_accel: 1.0,
        lat_accel: -2.0,
        lon_jerk: 3.0,
        jerk: 5.0,
        yaw_rate: 0.5,
        yaw_accel: -1.0,
    }
}

#[test]
fn comfort_cost_is_zero_inside_and_the_squared_excess_outside() {
    assert_eq!(comfort_cost(&[inside(); 8], &L, ComfortTerms::ALL), 0.0);
    // Hand-derived: each quantity 1 unit (or 0.5) beyond its bound.
    let cases = [
        (
            ComfortStep {
                lon_accel: 3.40,
                ..inside()
            },
            1.0,
        ),
        (
            ComfortStep {
                lon_accel: -5.05,
                ..inside()
            },
            1.0,
        ),
        (
            ComfortStep {
                lat_accel: -5.39,
                ..inside()
            },
            0.25,
        ),
        (
            ComfortStep {
                lon_jerk: 6.13,
                ..inside()
            },
            4.0,
        ),
        (
            ComfortStep {
                jerk: 9.37,
                ..inside()
            },
            1.0,
        ),
        (
            ComfortStep {
                yaw_rate: -1.45,
                ..inside()
            },
            0.25,
        ),
        (
            ComfortStep {
                yaw_accel: 2.93,
                ..inside()
            },
            1.0,
        ),
    ];
    for (step, expected) in cases {
        let c = comfort_cost(&[inside(), step, inside()], &L, ComfortTerms::ALL);
        assert!((c - expected).abs() < 1e-12, "{step:?}: {c} vs {expected}");
    }
    // Terms add up, and a switched-off term does not count.
    let all_bad = ComfortStep {
        lon_accel: 3.40,
        lat_accel: 5.89,
        lon_jerk: 5.13,
        jerk: 9.37,
        yaw_rate: 1.95,
        yaw_accel: 2.93,
    };
    assert!((comfort_cost(&[all_bad], &L, ComfortTerms::ALL) - 6.0).abs() < 1e-12);
    let no_jerk = ComfortTerms {
        jerk: false,
        lon_jerk: false,
        ..ComfortTerms::ALL
    };
    assert!((comfort_cost(&[all_bad], &L, no_jerk) - 4.0).abs() < 1e-12);
}

proptest! {
    #[test]
    fn comfort_cost_is_quadratic_in_the_excess(excess in 0.0f64..10.0, scale in 1.0f64..4.0) {
        let at = |e: f64| comfort_cost(&[ComfortStep { lon_accel: L.max_lon_accel + e, ..inside() }], &L, ComfortTerms::ALL);
        let (c1, c2) = (at(excess), at(scale * excess));
        prop_assert!((c1 - excess * excess).abs() < 1e-9 * (1.0 + c1));
        prop_assert!((c2 - scale * scale * c1).abs() < 1e-9 * (1.0 + c2));
    }

    #[test]
    fn comfort_cost_is_monotone_in_every_quantity(base in -3.0f64..2.0, more in 0.0f64..5.0) {
        let below = comfort_cost(&[ComfortStep { lon_accel: -4.05 - base.abs(), ..inside() }], &L, ComfortTerms::ALL);
        let further = comfort_cost(&[ComfortStep { lon_accel: -4.05 - base.abs() - more, ..inside() }], &L, ComfortTerms::ALL);
        prop_assert!(further >= below);
    }
}

#[test]
fn anchor_cost_averages_over_the_two_n_p_entries() {
    let anchor = vec![Control::new(1.0, 0.1); 8];
    let mut u = anchor.clone();
    u[3].accel += 2.0;
    u[5].yaw_rate -= 0.4;
    // (4 + 0.16) / 16
    assert!((anchor_cost(&u, &anchor) - 4.16 / 16.0).abs() < 1e-12);
    assert_eq!(anchor_cost(&anchor, &anchor), 0.0);
}

#[test]
fn the_objective_combines_and_switches_its_terms() {
    let j = Objective::default();
    assert!((j.value(2.0, 0.4, 3.0) - (2.0 - 0.5 * 0.4 - 0.05 * 3.0)).abs() < 1e-12);
    assert!((j.selection_value(2.0, 3.0) - (2.0 - 0.15)).abs() < 1e-12);
    let no_scorer = Objective {
        use_scorer: false,
        ..j
    };
    assert!((no_scorer.value(f64::NAN, 0.4, 3.0) + 0.35).abs() < 1e-12);
    let no_anchor = Objective {
        use_anchor: false,
        ..j
    };
    assert!((no_anchor.value(2.0, 100.0, 0.0) - 2.0).abs() < 1e-12);
    let no_comfort = Objective {
        use_comfort: false,
        ..j
    };
    assert!((no_comfort.selection_value(2.0, 100.0) - 2.0).abs() < 1e-12);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(j.value(bad, 0.0, 0.0).is_nan());
        assert!(ranks_above(-1e300, j.value(bad, 0.0, 0.0)));
    }
    assert!(matches!(
        Objective {
            comfort_weight: f64::NAN,
            ..j
        }
        .validate(),
        Err(RewardError::BadWeight {
            name: "comfort_weight",
            ..
        })
    ));
}

#[test]
fn ranking_puts_non_finite_values_last() {
    assert!(ranks_above(1.0, 0.0));
    assert!(!ranks_above(0.0, 0.0));
    assert!(ranks_above(-5.0, f64::NAN));
    assert!(ranks_above(-5.0, f64::INFINITY));
    assert!(!ranks_above(f64::INFINITY, -5.0));
    assert!(!ranks_above(f64::NAN, f64::NAN));
}

#[test]
fn batches_check_their_shape() {
    let poses = vec![Pose::default(); 24];
    assert_eq!(TrajectoryBatch::new(&poses, 8).unwrap().len(), 3);
    assert!(matches!(
        TrajectoryBatch::new(&poses, 7),
        Err(RewardError::BatchShape {
            poses: 24,
            steps: 7
        })
    ));
    assert!(matches!(
        TrajectoryBatch::new(&poses, 0),
        Err(RewardError::BatchShape { .. })
    ));
    let mut scores = vec![0.0; 2];
    let batch = TrajectoryBatch::new(&poses, 8).unwrap();
    assert!(matches!(
        ZeroScorer.score(&(), batch, &mut scores),
        Err(RewardError::ScoresLength {
            expected: 3,
            got: 2
        })
    ));
}

#[test]
fn the_default_multi_frame_call_scores_frame_by_frame() {
    // Each trajectory's score is its first x; frames are told apart by their rows.
    let poses: Vec<Pose> = (0..12).map(|i| Pose::new(i as f64, 0.0, 0.0)).collect();
    let batch = TrajectoryBatch::new(&poses, 2).unwrap();
    let mut scorer = Counting::new(FnScorer::new(|t: &[Pose]| t[0].x));
    let mut scores = vec![0.0; 6];
    scorer
        .score_frames(&[&(), &(), &()], batch, &mut scores)
        .unwrap();
    assert_eq!(scores, vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
    assert_eq!((scorer.calls(), scorer.trajectories()), (1, 6));
    assert!(matches!(
        scorer.score_frames(&[&(), &(), &(), &()], batch, &mut scores),
        Err(RewardError::FrameSplit {
            frames: 4,
            trajectories: 6
        })
    ));
}

#[test]
fn batch_groups_cover_every_row_once_in_order() {
    let poses: Vec<Pose> = (0..7 * 2).map(|i| Pose::new(i as f64, 0.0, 0.0)).collect();
    let batch = TrajectoryBatch::new(&poses, 2).unwrap();
    let groups: Vec<_> = batch.groups(3).collect();
    let ranges: Vec<_> = groups.iter().map(|(r, _)| r.clone()).collect();
    assert_eq!(ranges, vec![0..3, 3..6, 6..7]);
    for (rows, part) in &groups {
        assert_eq!(part.len(), rows.len());
        assert_eq!(part.trajectory(0)[0].x, (rows.start * 2) as f64);
    }
    assert_eq!(batch.groups(7).count(), 1);
    assert_eq!(batch.groups(100).next().unwrap().0, 0..7);
    assert_eq!(batch.groups(0).count(), 0);
}

proptest::proptest! {
    /// The streaming C_comf equals the profile's C_comf bit for bit, for any controls (rolled
    /// out by BM, so the speeds are consistent), history and objective switches.
    #[test]
    fn streaming_comfort_cost_equals_the_profile_cost(
        controls in proptest::collection::vec((-8.0f64..5.0, -2.0f64..2.0), 8),
        v0 in 0.0f64..30.0,
        last in (-3.0f64..3.0, -0.5f64..0.5),
        terms_mask in 0u8..64,
    ) {
        use toad_kin::{ComfortStep, Control, Horizon, KinematicModel};
        let model = KinematicModel::new(Horizon::NAVSIM);
        let controls: Vec<Control> = controls.into_iter().map(|(a, w)| Control::new(a, w)).collect();
        let (_, speeds) = model.rollout(&controls, v0).unwrap().into_parts();
        let last = Control::new(last.0, last.1);
        let mut objective = toad_reward::Objective::default();
        let t = &mut objective.comfort_terms;
        for (bit, term) in [&mut t.lon_accel, &mut t.lat_accel, &mut t.lon_jerk, &mut t.jerk,
            &mut t.yaw_rate, &mut t.yaw_accel].into_iter().enumerate() {
            *term = terms_mask & (1 << bit) != 0;
        }
        let mut profile = vec![ComfortStep::default(); 8];
        model.comfort_profile_into(&controls, &speeds, v0, last, &mut profile);
        let expected = objective.comfort_cost(&profile);
        let streamed = objective.comfort_cost_of(&controls, &speeds, v0, last, Horizon::NAVSIM.dt());
        proptest::prop_assert_eq!(streamed.to_bits(), expected.to_bits());
    }
}
