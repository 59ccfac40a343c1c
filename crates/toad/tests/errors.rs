//! Bad input gets a typed error, never a panic.
mod common;

use common::fan;
use toad::{Control, KinError, Optimizer, Problem, ToadConfig, ToadError, Trajectory, ZeroScorer};

fn optimize(problem: &Problem<'_>) -> Result<toad::Outcome, ToadError> {
    Optimizer::new(ToadConfig::default())
        .unwrap()
        .optimize(&mut ZeroScorer, &(), problem)
}

#[test]
fn bad_problems_are_typed_errors() {
    let good = fan(5.0, 4, 1.0, 0.0, 1);
    assert!(matches!(
        optimize(&Problem::new(&[], 0, 5.0)),
        Err(ToadError::NoProposals)
    ));
    assert!(matches!(
        optimize(&Problem::new(&good, 4, 5.0)),
        Err(ToadError::BaseIndexOutOfRange { index: 4, count: 4 })
    ));
    let mut short = good.clone();
    short[2] = Trajectory::new(short[2].poses()[..6].to_vec());
    assert!(matches!(
        optimize(&Problem::new(&short, 0, 5.0)),
        Err(ToadError::ProposalLength {
            index: 2,
            expected: 8,
            got: 6
        })
    ));
    let empty = vec![Trajectory::default()];
    assert!(matches!(
        optimize(&Problem::new(&empty, 0, 5.0)),
        Err(ToadError::EmptyProposal { index: 0 })
    ));
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        for coordinate in 0..3 {
            let mut p = good.clone();
            let pose = &mut p[1].poses_mut()[5];
            match coordinate {
                0 => pose.x = bad,
                1 => pose.y = bad,
                _ => pose.heading = bad,
            }
            assert!(matches!(
                optimize(&Problem::new(&p, 0, 5.0)),
                Err(ToadError::NonFinitePose {
                    proposal: 1,
                    pose: 5,
                    ..
                })
            ));
        }
        assert!(matches!(
            optimize(&Problem::new(&good, 0, bad)),
            Err(ToadError::Kin(KinError::NonFinite {
                what: "initial speed",
                ..
            }))
        ));
        assert!(matches!(
            optimize(&Problem::new(&good, 0, 5.0).with_last_control(Control::new(bad, 0.0))),
            Err(ToadError::Kin(KinError::NonFinite {
                what: "last executed control",
                ..
            }))
        ));
        assert!(matches!(
            optimize(&Problem::new(&good, 0, 5.0).with_dt(bad)),
            Err(ToadError::Kin(KinError::BadTimeStep { .. }))
        ));
    }
    assert!(matches!(
        optimize(&Problem::new(&good, 0, -0.5)),
        Err(ToadError::Kin(KinError::NegativeSpeed { .. }))
    ));
    for dt in [0.0, -0.5] {
        assert!(matches!(
            optimize(&Problem::new(&good, 0, 5.0).with_dt(dt)),
            Err(ToadError::Kin(KinError::BadTimeStep { .. }))
        ));
    }
}

#[test]
fn bad_configs_are_typed_errors_naming_the_field() {
    let cases: Vec<(ToadConfig, &str)> = vec![
        (
            ToadConfig {
                iterations: 0,
                ..ToadConfig::default()
            },
            "iterations",
        ),
        (
            ToadConfig {
                samples: 0,
                ..ToadConfig::default()
            },
            "samples",
        ),
        (
            ToadConfig {
                elites: 0,
                ..ToadConfig::default()
            },
            "elites",
        ),
        (
            ToadConfig {
                elites: 65,
                ..ToadConfig::default()
            },
            "E = 65",
        ),
        (
            ToadConfig {
                smoothing: 0.0,
                ..ToadConfig::default()
            },
            "smoothing",
        ),
        (
            ToadConfig {
                smoothing: 1.5,
                ..ToadConfig::default()
            },
            "smoothing",
        ),
        (
            ToadConfig {
                init_std_scale: -1.0,
                ..ToadConfig::default()
            },
            "init_std_scale",
        ),
        (
            ToadConfig {
                std_floor: Control::new(f64::NAN, 0.0),
                ..ToadConfig::default()
            },
            "std_floor.accel",
        ),
        (
            ToadConfig {
                clamp_margin: 0.0,
                ..ToadConfig::default()
            },
            "clamp_margin",
        ),
        (
            ToadConfig {
                init: toad::Init::Normal { std: 0.0 },
                ..ToadConfig::default()
            },
            "init.normal.std",
        ),
        (
            ToadConfig {
                inverse: toad::Inverse::Smoothed { jerk_weight: -1.0 },
                ..ToadConfig::default()
            },
            "inverse.smoothed.jerk_weight",
        ),
        (
            ToadConfig {
                objective: toad::Objective {
                    anchor_weight: -0.5,
                    ..Default::default()
                },
                ..ToadConfig::default()
            },
            "anchor_weight",
        ),
    ];
    for (config, field) in cases {
        let message = Optimizer::new(config).expect_err(field).to_string();
        assert!(message.contains(field), "{message:?} should name {field}");
    }
}

#[test]
fn a_bad_frame_fails_alone_in_a_batch() {
    let good = fan(5.0, 4, 1.0, 0.0, 2);
    let other = fan(9.0, 3, 1.0, 0.0, 3);
    let mut short = fan(5.0, 2, 1.0, 0.0, 4);
    short[0] = Trajectory::new(short[0].poses()[..5].to_vec());
    short[1] = Trajectory::new(short[1].poses()[..5].to_vec());
    let requests = [
        toad::FrameRequest {
            features: &(),
            problem: Problem::new(&good, 0, 5.0),
            seed: 1,
        },
        toad::FrameRequest {
            features: &(),
            problem: Problem::new(&good, 9, 5.0),
            seed: 2,
        },
        toad::FrameRequest {
            features: &(),
            problem: Problem::new(&short, 0, 5.0),
            seed: 3,
        },
        toad::FrameRequest {
            features: &(),
            problem: Problem::new(&other, 2, 9.0),
            seed: 4,
        },
    ];
    let results = Optimizer::new(ToadConfig::default())
        .unwrap()
        .optimize_frames(&mut ZeroScorer, &requests);
    assert!(results[0].is_ok());
    assert!(matches!(
        results[1],
        Err(ToadError::BaseIndexOutOfRange { .. })
    ));
    assert!(matches!(
        results[2],
        Err(ToadError::FrameHorizon {
            expected: 8,
            got: 5
        })
    ));
    assert!(results[3].is_ok());
}

#[test]
fn a_failing_scorer_is_reported_to_every_frame_of_the_call() {
    let a = fan(5.0, 4, 1.0, 0.0, 5);
    let b = fan(7.0, 4, 1.0, 0.0, 6);
    let requests = [
        toad::FrameRequest {
            features: &(),
            problem: Problem::new(&a, 1, 5.0),
            seed: 1,
        },
        toad::FrameRequest {
            features: &(),
            problem: Problem::new(&b, 2, 7.0),
            seed: 2,
        },
    ];
    let mut scorer = common::FailingScorer {
        calls: 0,
        fail_on: 1,
    };
    let results = Optimizer::new(ToadConfig::default())
        .unwrap()
        .optimize_frames(&mut scorer, &requests);
    for (result, (proposals, base)) in results.into_iter().zip([(&a, 1), (&b, 2)]) {
        let outcome = result.expect("a scorer failure is not an input error");
        assert_eq!(outcome.choice, toad::Choice::Base);
        assert!(common::same_bits(
            outcome.trajectory.poses(),
            proposals[base].poses()
        ));
        let message = outcome.scorer_error.expect("recorded").to_string();
        assert_eq!(message, "the scorer failed: backend exploded");
    }
}
