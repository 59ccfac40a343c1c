//! Fuzz harnesses for toad-rs: one function per target, each taking arbitrary bytes and panicking
//! only when a law is broken.
//!
//! The same functions run under libFuzzer (the cargo-fuzz project in `fuzz/`, nightly:
//! `cargo xtask fuzz <target> --time 600`) and, bounded and seeded, on stable in this crate's tests
//! (part of `cargo xtask test`). A harness returning normally means the input got a result or a
//! typed error; a panic, a hang or an abort is a finding.
//!
//! - [`scene`]: `Scene::from_bytes`, then perception and scoring (`SceneEval`) of the expert and
//!   of trajectories drawn from the rest of the bytes.
//! - [`optimize`]: `Optimizer::optimize` and `optimize_frames` on problems, configurations and
//!   scorer behaviours drawn from the bytes, checking that outputs are finite and never worse
//!   than the base under the final check.
//!
//! The TorchScript loader's target lives in `fuzz/fuzz_targets/torchscript.rs` (only
//! toad-scorer-torch links libtorch; its seeded run is that crate's `tests/fuzz.rs`).

use std::time::Duration;

use arbitrary::{Result as DrawResult, Unstructured};
use toad::{
    BatchFnScorer, Choice, ComfortLimits, Control, FrameRequest, Init, Inverse, Optimizer, Pose,
    Problem, RewardError, Scorer, SearchSpace, ToadConfig, Trajectory, TrajectoryBatch,
};
use toad_sim::{Observation, Scene, SceneEval};

/// Decodes a scene; when it is valid, perceives it and scores its expert and up to four
/// trajectories read from the bytes after the scene (raw floats: NaN, ±∞ and huge values
/// included).
pub fn scene(data: &[u8]) {
    let Ok(scene) = Scene::from_bytes(data) else {
        return;
    };
    let observation = Observation::perceive(&scene, 7);
    assert!(
        observation.tokens.iter().all(|t| t.is_finite()),
        "perception of a valid scene gave a non-finite token"
    );
    let scene = SceneEval::new(scene).expect("a decoded scene is valid");
    let expert = scene
        .score(&scene.expert)
        .expect("a valid scene scores its own expert");
    assert!(expert.pdms().is_finite() && expert.epdms().is_finite());
    let mut u = Unstructured::new(&data[data.len().saturating_sub(4 * 8 * 24)..]);
    for _ in 0..4 {
        let Ok(poses) = (0..8)
            .map(|_| {
                Ok(Pose::new(
                    draw_f64(&mut u)?,
                    draw_f64(&mut u)?,
                    draw_f64(&mut u)?,
                ))
            })
            .collect::<DrawResult<Vec<Pose>>>()
        else {
            return;
        };
        if let Ok(metrics) = scene.score(&Trajectory::new(poses)) {
            let (pdms, epdms) = (metrics.pdms(), metrics.epdms());
            assert!(
                (0.0..=1.0).contains(&pdms) && (0.0..=1.0).contains(&epdms),
                "PDMS {pdms} or EPDMS {epdms} out of [0, 1]"
            );
        }
    }
}

/// Runs the optimiser on a problem, a configuration and a scorer behaviour drawn from `data`.
/// Checks: no panic; an `Ok` outcome has finite poses and controls; τ_mean is returned only when
/// it beat τ_base on the final check; a failed scorer returns τ_base unchanged.
pub fn optimize(data: &[u8]) {
    let mut u = Unstructured::new(data);
    let Ok(case) = Case::draw(&mut u) else {
        return;
    };
    if std::env::var_os("TOAD_FUZZ_DEBUG").is_some() {
        eprintln!("{case:#?}");
    }
    let mut scorer = fuzz_scorer(case.behaviour);
    let problem = case.problem();
    match case.method {
        Method::Smooth => {
            if let Ok(outcome) = toad::smooth(&case.config, &problem) {
                check_outcome(&outcome, &problem);
            }
            return;
        }
        Method::Rescore => {
            if let Ok(outcome) = toad::rescore(&mut scorer, &(), &problem) {
                check_outcome(&outcome, &problem);
            }
            return;
        }
        Method::Search => {}
    }
    let Ok(mut toad) = Optimizer::new(case.config.clone()) else {
        return;
    };
    if case.frames <= 1 {
        let result = toad.optimize(&mut scorer, &(), &problem);
        if let Ok(outcome) = result {
            check_outcome(&outcome, &problem);
        }
    } else {
        let requests: Vec<FrameRequest<'_, ()>> = (0..case.frames)
            .map(|b| FrameRequest {
                features: &(),
                problem: Problem {
                    base_index: problem.base_index.wrapping_add(b) % problem.proposals.len().max(1),
                    ..problem
                },
                seed: b as u64,
            })
            .collect();
        for (request, result) in requests
            .iter()
            .zip(toad.optimize_frames(&mut scorer, &requests))
        {
            if let Ok(outcome) = result {
                check_outcome(&outcome, &request.problem);
            }
        }
    }
}

fn check_outcome(outcome: &toad::Outcome, problem: &Problem<'_>) {
    assert!(
        outcome.trajectory.poses().iter().all(Pose::is_finite),
        "a non-finite pose was returned: {:?}",
        outcome.choice
    );
    assert!(
        outcome.controls.iter().all(Control::is_finite),
        "a non-finite control was returned"
    );
    let base = problem.base().poses();
    match outcome.choice {
        Choice::Mean => assert!(
            outcome.mean_value > outcome.base_value
                || (outcome.mean_value.is_finite() && !outcome.base_value.is_finite()),
            "τ_mean returned though it did not beat τ_base: {} vs {}",
            outcome.mean_value,
            outcome.base_value
        ),
        Choice::Base => assert!(
            outcome.trajectory.poses() == base,
            "Choice::Base returned other poses than τ_base"
        ),
        _ => {}
    }
    if outcome.scorer_error.is_some() {
        assert_eq!(
            outcome.choice,
            Choice::Base,
            "a failed scorer must leave τ_base"
        );
    }
}

/// A raw float: any bit pattern (NaN, ±∞, subnormals, ±f64::MAX).
fn draw_f64(u: &mut Unstructured<'_>) -> DrawResult<f64> {
    Ok(f64::from_bits(u.arbitrary::<u64>()?))
}

/// Mostly a plausible value in `lo..hi`, sometimes a raw float.
fn draw_value(u: &mut Unstructured<'_>, lo: f64, hi: f64) -> DrawResult<f64> {
    if u.ratio(1, 16)? {
        draw_f64(u)
    } else {
        let t = f64::from(u.arbitrary::<u16>()?) / f64::from(u16::MAX);
        Ok(lo + (hi - lo) * t)
    }
}

/// Mostly a size in `lo..=hi`, sometimes any `usize` (to probe the bounds).
fn draw_size(u: &mut Unstructured<'_>, lo: usize, hi: usize) -> DrawResult<usize> {
    if u.ratio(1, 32)? {
        u.arbitrary::<usize>()
    } else {
        u.int_in_range(lo..=hi)
    }
}

/// What the fuzzed scorer does on each call.
#[derive(Debug, Clone, Copy)]
enum Behaviour {
    /// A smooth reward of the end point.
    Smooth { x_goal: f64, y_goal: f64 },
    /// The smooth reward, with NaN, +∞ or −∞ for every `every`-th sample.
    Holes { every: usize, hole: f64 },
    /// Fails on the `call`-th call (0-based).
    FailOn { call: usize },
    /// Writes one constant everywhere (possibly non-finite).
    Constant { value: f64 },
}

/// The scorer a case draws: its behaviour belongs to the call (which call fails, where the holes
/// fall), so it rates whole batches.
fn fuzz_scorer(behaviour: Behaviour) -> impl Scorer<Observation = (), Features = ()> {
    let mut calls = 0;
    BatchFnScorer::new(move |batch: TrajectoryBatch<'_>, scores: &mut [f64]| {
        let call = calls;
        calls += 1;
        let smooth = |t: &[Pose], x: f64, y: f64| {
            let end = t[t.len() - 1];
            -((end.x - x).powi(2) + (end.y - y).powi(2)) / 10.0
        };
        match behaviour {
            Behaviour::Smooth { x_goal, y_goal } => {
                for (s, t) in scores.iter_mut().zip(batch.iter()) {
                    *s = smooth(t, x_goal, y_goal);
                }
            }
            Behaviour::Holes { every, hole } => {
                for (i, (s, t)) in scores.iter_mut().zip(batch.iter()).enumerate() {
                    *s = if i % every == 0 {
                        hole
                    } else {
                        smooth(t, 30.0, 1.0)
                    };
                }
            }
            Behaviour::FailOn { call: fail } => {
                if call == fail {
                    return Err(RewardError::scorer("the fuzzed scorer failed on purpose"));
                }
                for (s, t) in scores.iter_mut().zip(batch.iter()) {
                    *s = smooth(t, 20.0, -1.0);
                }
            }
            Behaviour::Constant { value } => scores.fill(value),
        }
        Ok(())
    })
}

/// One drawn case.
#[derive(Debug)]
struct Case {
    proposals: Vec<Trajectory>,
    base_index: usize,
    speed: f64,
    dt: f64,
    last_control: Control,
    config: ToadConfig,
    method: Method,
    behaviour: Behaviour,
    frames: usize,
}

/// What a case runs: the search, or one of Tab. 2's baselines.
#[derive(Debug, Clone, Copy)]
enum Method {
    Search,
    Smooth,
    Rescore,
}

impl Case {
    fn draw(u: &mut Unstructured<'_>) -> DrawResult<Self> {
        let count = u.int_in_range(0..=6)?;
        let steps = u.int_in_range(1..=10)?;
        let speed = draw_value(u, 0.0, 40.0)?;
        let dt = draw_value(u, 0.05, 1.0)?;
        // Proposals: rollouts of drawn controls (plausible), perturbed or replaced by raw values.
        let mut proposals = Vec::with_capacity(count);
        for _ in 0..count {
            let accel = draw_value(u, -4.0, 3.0)?;
            let yaw_rate = draw_value(u, -0.6, 0.6)?;
            let noise = draw_value(u, 0.0, 0.5)?;
            let mut v = if speed.is_finite() { speed } else { 0.0 };
            let (mut x, mut y, mut heading) = (0.0f64, 0.0f64, 0.0f64);
            let mut poses = Vec::with_capacity(steps);
            for k in 0..steps {
                v = (v + accel * dt).max(0.0);
                heading += yaw_rate * dt;
                x += v * dt * heading.cos();
                y += v * dt * heading.sin();
                let jitter = noise * ((k * 7919 % 13) as f64 / 13.0 - 0.5);
                poses.push(if u.ratio(1, 64)? {
                    Pose::new(draw_f64(u)?, draw_f64(u)?, draw_f64(u)?)
                } else {
                    Pose::new(x + jitter, y - jitter, heading)
                });
            }
            proposals.push(Trajectory::new(poses));
        }
        let base_index = draw_size(u, 0, count.saturating_sub(1))?;
        let last_control = Control::new(draw_value(u, -3.0, 3.0)?, draw_value(u, -0.5, 0.5)?);
        let samples = draw_size(u, 1, 48)?;
        let method;
        let mut config = ToadConfig {
            iterations: draw_size(u, 1, 12)?,
            samples,
            elites: draw_size(u, 1, samples.clamp(1, 48))?,
            init_std_scale: draw_value(u, 0.0, 2.0)?,
            std_floor: Control::new(draw_value(u, 0.0, 0.5)?, draw_value(u, 0.0, 0.1)?),
            smoothing: draw_value(u, 0.05, 1.0)?,
            clamp_margin: draw_value(u, 0.5, 3.0)?,
            init: if u.ratio(1, 5)? {
                Init::Normal {
                    std: draw_value(u, 0.1, 2.0)?,
                }
            } else {
                Init::TrustRegion
            },
            space: if u.ratio(1, 5)? {
                SearchSpace::Poses {
                    std_floor_xy: draw_value(u, 0.0, 0.5)?,
                    std_floor_heading: draw_value(u, 0.0, 0.05)?,
                }
            } else {
                SearchSpace::Controls
            },
            inverse: if u.arbitrary()? {
                Inverse::Exact
            } else {
                Inverse::Smoothed {
                    jerk_weight: draw_value(u, 0.0, 4.0)?,
                }
            },
            seed: {
                method = match u.int_in_range(0..=5)? {
                    0 => Method::Smooth,
                    1 => Method::Rescore,
                    _ => Method::Search,
                };
                u.arbitrary()?
            },
            deadline: None,
            ..ToadConfig::default()
        };
        // Large K or M only under a deadline, so that a case stays short (the work is legitimate,
        // K·M rollouts, but under the sanitizer it would trip libFuzzer's timeout).
        if config.iterations > 12 || config.samples > 48 || u.ratio(1, 8)? {
            config.deadline = Some(Duration::from_micros(u.int_in_range(0..=20_000)?));
        }
        config.objective.anchor_weight = draw_value(u, 0.0, 2.0)?;
        config.objective.comfort_weight = draw_value(u, 0.0, 0.5)?;
        config.objective.use_scorer = !u.ratio(1, 6)?;
        config.objective.use_anchor = !u.ratio(1, 6)?;
        config.objective.use_comfort = !u.ratio(1, 6)?;
        if u.ratio(1, 8)? {
            config.objective.limits = ComfortLimits {
                min_lon_accel: draw_value(u, -6.0, 1.0)?,
                max_lon_accel: draw_value(u, -1.0, 4.0)?,
                max_abs_yaw_rate: draw_value(u, -0.5, 1.5)?,
                ..ComfortLimits::NUPLAN
            };
        }
        let behaviour = match u.int_in_range(0..=4)? {
            0 | 1 => Behaviour::Smooth {
                x_goal: draw_value(u, 0.0, 60.0)?,
                y_goal: draw_value(u, -5.0, 5.0)?,
            },
            2 => Behaviour::Holes {
                every: u.int_in_range(1..=7)?,
                hole: *u.choose(&[f64::NAN, f64::INFINITY, f64::NEG_INFINITY])?,
            },
            3 => Behaviour::FailOn {
                call: u.int_in_range(0..=8)?,
            },
            _ => Behaviour::Constant {
                value: draw_f64(u)?,
            },
        };
        Ok(Self {
            proposals,
            base_index,
            speed,
            dt,
            last_control,
            config,
            method,
            behaviour,
            frames: u.int_in_range(1..=3)?,
        })
    }

    fn problem(&self) -> Problem<'_> {
        Problem::new(&self.proposals, self.base_index, self.speed)
            .with_dt(self.dt)
            .with_last_control(self.last_control)
    }
}
