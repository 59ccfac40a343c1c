//! Bad input gets a typed error, never a panic.
mod common;

use common::fan;
use toad::{
    Control, KinError, Optimizer, Problem, RewardError, ToadConfig, ToadError, Trajectory,
    ZeroScorer,
};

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
    let mut scorer = common::failing_scorer(1);
    let results = Optimizer::new(ToadConfig::default())
        .unwrap()
        .optimize_frames(&mut scorer, &requests);
    let mut errors = Vec::new();
    for (result, (proposals, base)) in results.into_iter().zip([(&a, 1), (&b, 2)]) {
        let outcome = result.expect("a scorer failure is not an input error");
        assert_eq!(outcome.choice, toad::Choice::Base);
        assert!(common::same_bits(
            outcome.trajectory.poses(),
            proposals[base].poses()
        ));
        // Every frame holds the scorer's typed error itself, not a message copied from it.
        let error = outcome.scorer_error.expect("recorded");
        assert!(
            matches!(&*error, RewardError::Scorer { message, .. } if message == "backend exploded"),
            "{error:?}"
        );
        errors.push(error);
    }
    assert!(std::sync::Arc::ptr_eq(&errors[0], &errors[1]));
}

#[test]
fn a_call_where_every_frame_has_bad_input_does_not_call_the_scorer() {
    let good = fan(5.0, 4, 1.0, 0.0, 5);
    let requests = [
        toad::FrameRequest {
            features: &(),
            problem: Problem::new(&good, 9, 5.0),
            seed: 1,
        },
        toad::FrameRequest {
            features: &(),
            problem: Problem::new(&good, 0, f64::NAN),
            seed: 2,
        },
    ];
    let mut scorer = toad::Counting::new(ZeroScorer);
    let results = Optimizer::new(ToadConfig::default())
        .unwrap()
        .optimize_frames(&mut scorer, &requests);
    assert!(results.iter().all(Result::is_err), "{results:?}");
    assert_eq!(scorer.calls(), 0);
}

/// The search and the two baselines, the first two with and without S in the objective.
#[derive(Debug, Clone)]
enum Method {
    Search(ToadConfig),
    Smooth(ToadConfig),
    Rescore,
}

impl Method {
    fn run<S: toad::Scorer<Features = ()>>(
        &self,
        scorer: &mut S,
        problem: &Problem<'_>,
    ) -> Result<toad::Outcome, ToadError> {
        match self {
            Method::Search(config) => {
                Optimizer::new(config.clone())?.optimize(scorer, &(), problem)
            }
            Method::Smooth(config) => toad::smooth(config, problem),
            Method::Rescore => toad::rescore(scorer, &(), problem),
        }
    }
}

/// Every method with every objective switch, for the hardening checks below.
fn every_method() -> Vec<Method> {
    let mut methods = Vec::new();
    for use_scorer in [true, false] {
        let mut config = ToadConfig::default();
        config.objective.use_scorer = use_scorer;
        methods.push(Method::Search(config.clone()));
        methods.push(Method::Smooth(config));
    }
    methods.push(Method::Rescore);
    methods
}

#[test]
fn comfort_limits_that_would_panic_a_clamp_are_refused_in_every_mode() {
    // Smoothing used to panic in f64::clamp; search reported a CEM bounds error.
    let proposals = fan(6.0, 3, 1.0, 0.0, 3);
    let problem = Problem::new(&proposals, 0, 6.0);
    for method in every_method() {
        for limits in [
            toad::ComfortLimits {
                max_abs_yaw_rate: -0.5,
                ..toad::ComfortLimits::NUPLAN
            },
            toad::ComfortLimits {
                min_lon_accel: 3.0,
                max_lon_accel: 1.0,
                ..toad::ComfortLimits::NUPLAN
            },
            toad::ComfortLimits {
                max_lon_accel: f64::NAN,
                ..toad::ComfortLimits::NUPLAN
            },
        ] {
            let err = match &method {
                Method::Search(config) => {
                    let mut bad = config.clone();
                    bad.objective.limits = limits;
                    Optimizer::new(bad).unwrap_err()
                }
                Method::Smooth(config) => {
                    let mut bad = config.clone();
                    bad.objective.limits = limits;
                    toad::smooth(&bad, &problem).unwrap_err()
                }
                Method::Rescore => continue, // has no comfort limits
            };
            assert!(
                matches!(err, ToadError::Kin(KinError::BadComfortLimit { .. })),
                "{method:?}: {err}"
            );
        }
    }
}

#[test]
fn sizes_beyond_the_bounds_are_refused_before_anything_is_allocated() {
    // K = 1e9 aborted in `reserve`, M = 1e9 aborted, usize::MAX overflowed `m * n`.
    for (iterations, samples) in [
        (1_000_000_000, 64),
        (usize::MAX, 64),
        (5, 1_000_000_000),
        (5, usize::MAX),
    ] {
        let err = Optimizer::new(ToadConfig {
            iterations,
            samples,
            elites: 1,
            deadline: Some(std::time::Duration::from_millis(50)),
            ..ToadConfig::default()
        })
        .unwrap_err();
        assert!(
            matches!(err, ToadError::BadConfig { name, .. } if name == "iterations" || name == "samples"),
            "K = {iterations}, M = {samples}: {err}"
        );
    }
    // The bounds themselves are accepted.
    assert!(
        Optimizer::new(ToadConfig {
            iterations: ToadConfig::MAX_ITERATIONS,
            ..ToadConfig::default()
        })
        .is_ok()
    );
}

#[test]
fn finite_input_outside_the_accepted_ranges_is_refused() {
    let good = fan(5.0, 4, 1.0, 0.0, 2);
    let out_of_range = |problem: Problem<'_>| {
        for method in every_method() {
            let result = method.run(&mut ZeroScorer, &problem);
            assert!(
                matches!(result, Err(ToadError::OutOfRange { .. })),
                "{result:?}"
            );
        }
    };
    // Alternating ±f64::MAX poses used to give NaN poses in smoothing mode.
    let huge: Vec<Trajectory> = (0..2)
        .map(|_| {
            Trajectory::new(
                (0..8)
                    .map(|k| {
                        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                        toad::Pose::new(sign * f64::MAX, -sign * f64::MAX, 0.0)
                    })
                    .collect(),
            )
        })
        .collect();
    out_of_range(Problem::new(&huge, 0, 5.0));
    // dt = f64::MAX gave inf poses; dt ≤ 1e-300 and v0 ≈ 1e308 gave non-finite controls.
    out_of_range(Problem::new(&good, 0, 5.0).with_dt(f64::MAX));
    out_of_range(Problem::new(&good, 0, 5.0).with_dt(1e-300));
    out_of_range(Problem::new(&good, 0, 1e308));
    out_of_range(Problem::new(&good, 0, 5.0).with_last_control(Control::new(1e300, 0.0)));
    let mut spinning = good.clone();
    spinning[1] = Trajectory::new(
        spinning[1]
            .poses()
            .iter()
            .map(|p| toad::Pose::new(p.x, p.y, 1e12))
            .collect(),
    );
    out_of_range(Problem::new(&spinning, 0, 5.0));
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]

    /// Within the accepted ranges every output is finite, in every mode, and a result that is
    /// not the base is not worse than it.
    #[test]
    fn outputs_are_finite_for_any_input_in_range(
        scale in -5.0f64..5.0,
        dt_exp in -3.0f64..1.0,
        speed in 0.0f64..=100.0,
        accel in -100.0f64..=100.0,
        yaw in -100.0f64..=100.0,
        method in 0usize..5,
        seed in 0u64..1000,
    ) {
        let dt = 10f64.powf(dt_exp);
        let proposals: Vec<Trajectory> = fan(speed.min(30.0), 3, 2.0, 1.0, seed)
            .into_iter()
            .map(|t| Trajectory::new(t.poses().iter().map(|p| {
                toad::Pose::new(
                    (p.x * 10f64.powf(scale)).clamp(-1e5, 1e5),
                    (p.y * 10f64.powf(scale)).clamp(-1e5, 1e5),
                    p.heading * 10f64.powf(scale.min(3.0)),
                )
            }).collect()))
            .collect();
        let problem = Problem::new(&proposals, 0, speed)
            .with_dt(dt)
            .with_last_control(Control::new(accel, yaw));
        let method = every_method().swap_remove(method);
        let mut scorer = toad::FnScorer::new(|t: &[toad::Pose]| -t[t.len() - 1].y.abs());
        let out = method.run(&mut scorer, &problem).unwrap();
        proptest::prop_assert!(out.trajectory.poses().iter().all(|p| p.is_finite()));
        proptest::prop_assert!(out.controls.iter().all(|u| u.is_finite()));
        if out.choice == toad::Choice::Mean {
            proptest::prop_assert!(out.mean_value > out.base_value);
        }
    }
}

#[test]
fn a_failing_scorer_returns_the_base_in_every_method_and_objective() {
    // use_scorer = false returned τ_mean even though the scorer had failed.
    let proposals = fan(6.0, 6, 1.0, 0.05, 3);
    let problem = Problem::new(&proposals, 2, 6.0);
    for method in every_method() {
        if matches!(method, Method::Smooth(_)) {
            continue; // smoothing does not call the scorer
        }
        for fail_on in [0, 5] {
            let mut scorer = common::failing_scorer(fail_on);
            let out = method.run(&mut scorer, &problem).unwrap();
            if out.scorer_error.is_none() {
                continue; // re-scoring makes one call only: fail_on = 5 is never reached
            }
            assert_eq!(out.choice, toad::Choice::Base, "{method:?}");
            assert_eq!(out.stop, toad::Stop::ScorerFailed, "{method:?}");
            assert!(common::same_bits(
                out.trajectory.poses(),
                proposals[2].poses()
            ));
        }
    }
}
