//! Laws over many random cases: never worse than the base (whatever the scorer does), B frames in
//! lockstep equal B single calls bit for bit, a traced call equals the plain one and its trace
//! is the search's own record, and bad input is a typed error.
mod common;

use common::{fan, same_bits};
use proptest::prelude::*;
use toad::{
    Choice, FrameRequest, Init, Inverse, Optimizer, Pose, Problem, RewardError, Scorer,
    SearchSpace, ToadConfig, Trajectory, TrajectoryBatch, WarmStart,
};

/// A deterministic but hostile scorer: a random smooth function of the poses, except that a
/// fraction of trajectories (chosen by hashing their bits) get NaN, +∞ or −∞.
#[derive(Clone, Debug)]
struct Hostile {
    weights: [f64; 3],
    bad_per_mille: u64,
}

impl Hostile {
    fn rate(&self, poses: &[Pose]) -> f64 {
        let mut h: u64 = 0xcbf29ce484222325;
        for p in poses {
            for v in [p.x, p.y, p.heading] {
                h = (h ^ v.to_bits()).wrapping_mul(0x100000001b3);
            }
        }
        match h % 1000 {
            r if r < self.bad_per_mille / 2 => f64::NAN,
            r if r < 3 * self.bad_per_mille / 4 => f64::INFINITY,
            r if r < self.bad_per_mille => f64::NEG_INFINITY,
            _ => {
                let end = poses[poses.len() - 1];
                let [wx, wy, wh] = self.weights;
                wx * end.x.min(60.0) - wy * (end.y - 1.0).powi(2) - wh * end.heading.powi(2)
            }
        }
    }
}

impl Scorer for Hostile {
    type Observation = ();
    type Features = ();
    fn encode(&mut self, _: &()) -> Result<(), RewardError> {
        Ok(())
    }
    fn score(
        &mut self,
        _: &(),
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        for (s, t) in scores.iter_mut().zip(batch.iter()) {
            *s = self.rate(t);
        }
        Ok(())
    }
}

fn config_strategy() -> impl Strategy<Value = ToadConfig> {
    (
        1usize..8,
        1usize..48,
        0u64..1000,
        0usize..3,
        0usize..2,
        0.1f64..=1.0,
        0.0f64..3.0,
        0usize..4,
    )
        .prop_flat_map(
            |(iterations, samples, seed, space, init, smoothing, jerk_weight, warm)| {
                (1..=samples).prop_map(move |elites| ToadConfig {
                    iterations,
                    samples,
                    elites,
                    seed,
                    smoothing,
                    space: if space == 2 {
                        SearchSpace::POSES
                    } else {
                        SearchSpace::Controls
                    },
                    init: if init == 1 {
                        Init::Normal { std: 1.0 }
                    } else {
                        Init::TrustRegion
                    },
                    inverse: if seed % 2 == 0 {
                        Inverse::Exact
                    } else {
                        Inverse::Smoothed { jerk_weight }
                    },
                    warm_start: [
                        WarmStart::Off,
                        WarmStart::Proposal,
                        WarmStart::Mean,
                        WarmStart::Both,
                    ][warm],
                    ..ToadConfig::default()
                })
            },
        )
}

fn hostile_strategy() -> impl Strategy<Value = Hostile> {
    (0.0f64..1.0, 0.0f64..2.0, 0.0f64..2.0, 0u64..400).prop_map(|(wx, wy, wh, bad)| Hostile {
        weights: [wx, wy, wh],
        bad_per_mille: bad,
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn never_worse_than_the_base(
        config in config_strategy(),
        mut scorer in hostile_strategy(),
        v0 in 0.0f64..25.0,
        count in 1usize..12,
        noise in prop_oneof![Just(0.0), 0.0f64..0.3],
        seed in 0u64..10_000,
        base_pick in 0usize..100,
    ) {
        let proposals = fan(v0, count, 1.5, noise, seed);
        let base = base_pick % count;
        // A previous frame's solution for the warm start (ignored when it is off).
        let previous = fan(v0, 1, 2.0, noise, seed ^ 0x5eed).remove(0);
        let mut toad = Optimizer::new(config).unwrap();
        let problem = Problem::new(&proposals, base, v0).with_previous(&previous);
        let out = toad.optimize(&mut scorer, &(), &problem).unwrap();
        let chosen = match out.choice {
            Choice::Mean => out.mean_value,
            Choice::Base => out.base_value,
            other => panic!("search returned {other:?}"),
        };
        // Non-finite values rank below every finite one, so only a finite base value binds.
        prop_assert!(!out.base_value.is_finite() || chosen >= out.base_value,
            "chose {:?} with {} below the base's {}", out.choice, chosen, out.base_value);
        if out.choice == Choice::Base {
            prop_assert!(same_bits(out.trajectory.poses(), proposals[base].poses()));
        } else {
            prop_assert!(out.mean_value.is_finite());
            prop_assert!(out.trajectory.poses().iter().all(Pose::is_finite));
        }
    }

    #[test]
    fn a_traced_search_equals_the_plain_one_and_records_each_iteration(
        config in config_strategy(),
        scorer in hostile_strategy(),
        v0 in 0.0f64..25.0,
        count in 1usize..8,
        seed in 0u64..10_000,
    ) {
        let proposals = fan(v0, count, 1.0, 0.05, seed);
        let problem = Problem::new(&proposals, 0, v0);
        let plain = Optimizer::new(config.clone()).unwrap()
            .optimize(&mut scorer.clone(), &(), &problem).unwrap();
        let (traced, trace) = Optimizer::new(config.clone()).unwrap()
            .optimize_traced(&mut scorer.clone(), &(), &problem).unwrap();
        prop_assert!(same_bits(plain.trajectory.poses(), traced.trajectory.poses()));
        prop_assert_eq!(plain.choice, traced.choice);
        prop_assert_eq!(plain.mean_value.to_bits(), traced.mean_value.to_bits());
        prop_assert_eq!(trace.iterations.len(), plain.iterations.len());
        prop_assert_eq!(trace.iterations.len(), config.iterations);
        prop_assert!(trace.initial_mean.is_some());
        for (it, stats) in trace.iterations.iter().zip(&plain.iterations) {
            prop_assert_eq!(it.samples.len(), config.samples);
            prop_assert_eq!(it.elites.len(), config.elites);
            // The scores are the scorer's for those very samples.
            for (t, &s) in it.samples.iter().zip(&it.scores) {
                prop_assert_eq!(scorer.rate(t.poses()).to_bits(), s.to_bits());
            }
            // The elites are the top E by J, the best first: the search's own best row.
            prop_assert_eq!(it.elites[0], stats.best_index);
            prop_assert_eq!(it.values[it.elites[0]].to_bits(), stats.best_value.to_bits());
            let weakest = it.values[it.elites[config.elites - 1]];
            let above = it.values.iter().filter(|&&v| v.is_finite() && weakest.is_finite() && v > weakest).count();
            prop_assert!(above < config.elites, "{above} samples beat the weakest elite");
        }
        // The last iteration's mean is the τ_mean the selection scored.
        if traced.choice == Choice::Mean {
            let last = &trace.iterations.last().unwrap().mean;
            prop_assert!(same_bits(last.poses(), traced.trajectory.poses()));
        }
    }

    #[test]
    fn lockstep_frames_equal_single_calls_bit_for_bit(
        config in config_strategy(),
        scorer in hostile_strategy(),
        frames in prop::collection::vec((0.0f64..20.0, 1usize..8, 0u64..10_000, 0u64..1_000, any::<bool>()), 1..6),
    ) {
        let proposals: Vec<Vec<Trajectory>> = frames
            .iter()
            .map(|&(v0, count, seed, _, broken)| {
                let mut p = fan(v0, count, 1.0, 0.02, seed);
                if broken {
                    p[0].poses_mut()[3].y = f64::NAN;
                }
                p
            })
            .collect();
        let requests: Vec<FrameRequest<'_, ()>> = frames
            .iter()
            .zip(&proposals)
            .map(|(&(v0, _, _, seed, _), p)| FrameRequest { features: &(), problem: Problem::new(p, 0, v0), seed })
            .collect();
        let mut batched = Optimizer::new(config.clone()).unwrap();
        let together = batched.optimize_frames(&mut scorer.clone(), &requests);
        prop_assert_eq!(together.len(), requests.len());
        for (request, result) in requests.iter().zip(together) {
            let mut single = Optimizer::new(ToadConfig { seed: request.seed, ..config.clone() }).unwrap();
            let alone = single.optimize(&mut scorer.clone(), &(), &request.problem);
            match (result, alone) {
                (Ok(a), Ok(b)) => {
                    prop_assert!(same_bits(a.trajectory.poses(), b.trajectory.poses()));
                    prop_assert_eq!(a.choice, b.choice);
                    prop_assert_eq!(a.mean_value.to_bits(), b.mean_value.to_bits());
                    prop_assert_eq!(a.iterations.len(), b.iterations.len());
                    for (x, y) in a.iterations.iter().zip(&b.iterations) {
                        prop_assert_eq!(x.best_value.to_bits(), y.best_value.to_bits());
                    }
                }
                (Err(a), Err(b)) => prop_assert_eq!(a.to_string(), b.to_string()),
                (a, b) => prop_assert!(false, "batched {:?} vs single {:?}", a.is_ok(), b.is_ok()),
            }
        }
    }
}
