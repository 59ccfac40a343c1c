//! `cargo xtask ablate`: runs the optimiser's variants (the paper's Tab. 3 rows and the
//! M/K/E/warm-start/space grid of Fig. 3) over a set of frames and prints one table.
//!
//! Until the synthetic benchmark (toad-sim) provides scenes, planners and the true metric, the
//! frames are a built-in demo: noisy planner proposals on a straight road with an analytic
//! reward. The table then measures the search, not driving quality.

use std::fmt::Write as _;
use std::time::Instant;

use anyhow::Result;
use toad::{
    Choice, Control, FnScorer, Horizon, Init, KinematicModel, Mode, Optimizer, Pose, Problem,
    SearchSpace, ToadConfig, Trajectory,
};

/// One row of the table: a name and the configuration it runs.
pub struct Variant {
    /// Row label.
    pub name: String,
    /// The optimiser's settings (`None`: the vanilla planner, τ_base as it is).
    pub config: Option<ToadConfig>,
}

/// The paper's component ablation (Tab. 3) plus the M, K, E, warm-start and space grid.
pub fn variants() -> Vec<Variant> {
    let base = ToadConfig::default();
    let with = |name: &str, config: ToadConfig| Variant {
        name: name.to_string(),
        config: Some(config),
    };
    let objective = base.objective;
    let mut rows = vec![
        Variant {
            name: "vanilla planner".into(),
            config: None,
        },
        with(
            "+ smoothing (BM)",
            ToadConfig {
                mode: Mode::Smoothing,
                ..base.clone()
            },
        ),
        with(
            "+ re-scoring",
            ToadConfig {
                mode: Mode::Rescoring,
                ..base.clone()
            },
        ),
        with("TOAD (paper defaults)", base.clone()),
        with(
            "normal init.",
            ToadConfig {
                init: Init::Normal { std: 1.0 },
                ..base.clone()
            },
        ),
        with(
            "traj. space",
            ToadConfig {
                space: SearchSpace::POSES,
                ..base.clone()
            },
        ),
        with(
            "w/o scorer reward",
            ToadConfig {
                objective: toad::Objective {
                    use_scorer: false,
                    ..objective
                },
                ..base.clone()
            },
        ),
        with(
            "w/o comfort reward",
            ToadConfig {
                objective: toad::Objective {
                    use_comfort: false,
                    ..objective
                },
                ..base.clone()
            },
        ),
        with(
            "w/o anchor reward",
            ToadConfig {
                objective: toad::Objective {
                    use_anchor: false,
                    ..objective
                },
                ..base.clone()
            },
        ),
    ];
    for m in [2, 8, 16, 32, 128] {
        rows.push(with(
            &format!("M = {m} (E = max(1, M/8))"),
            ToadConfig {
                samples: m,
                elites: (m / 8).max(1),
                ..base.clone()
            },
        ));
    }
    for k in [1, 2, 10, 20] {
        rows.push(with(
            &format!("K = {k}"),
            ToadConfig {
                iterations: k,
                ..base.clone()
            },
        ));
    }
    for e in [1, 4, 16, 32] {
        rows.push(with(
            &format!("E = {e}"),
            ToadConfig {
                elites: e,
                ..base.clone()
            },
        ));
    }
    rows
}

/// One demo frame: proposals, the planner's pick, the ego speed and the last control.
struct DemoFrame {
    proposals: Vec<Trajectory>,
    base_index: usize,
    speed: f64,
    last_control: Control,
    lateral_goal: f64,
}

/// Noisy, slightly wrong proposals around a lane change of `lateral_goal` metres.
fn demo_frames(count: usize, seed: u64) -> Vec<DemoFrame> {
    let model = KinematicModel::new(Horizon::NAVSIM);
    let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..count)
        .map(|_| {
            let speed = 3.0 + 12.0 * uniform();
            let lateral_goal = 3.5 * (uniform() - 0.5);
            let proposals = (0..16)
                .map(|_| {
                    let accel = 1.5 * (uniform() - 0.5);
                    let turn = 0.08 * (uniform() - 0.5);
                    let controls: Vec<Control> = (0..8)
                        .map(|k| Control::new(accel, if k < 4 { turn } else { -turn }))
                        .collect();
                    let mut poses = model
                        .rollout(&controls, speed)
                        .expect("demo controls are finite")
                        .into_parts()
                        .0;
                    for p in &mut poses {
                        p.x += 0.05 * (uniform() - 0.5);
                        p.y += 0.05 * (uniform() - 0.5);
                    }
                    Trajectory::new(poses)
                })
                .collect();
            DemoFrame {
                proposals,
                base_index: 0,
                speed,
                last_control: Control::new(0.0, 0.0),
                lateral_goal,
            }
        })
        .collect()
}

/// The demo's analytic reward: reach the goal lane, keep the heading straight at the end.
fn demo_reward(lateral_goal: f64) -> impl FnMut(&[Pose]) -> f64 {
    move |poses: &[Pose]| {
        let end = poses[poses.len() - 1];
        -(end.y - lateral_goal).powi(2) - 4.0 * end.heading.powi(2)
    }
}

/// Runs every variant over the demo frames and prints the table.
pub fn ablate(frames: usize, seed: u64) -> Result<()> {
    let frames = demo_frames(frames, seed);
    let mut out = String::new();
    writeln!(
        out,
        "TOAD ablation on the built-in demo ({} frames, analytic reward; toad-sim's benchmark replaces it)\n",
        frames.len()
    )?;
    writeln!(
        out,
        "| variant | mean reward S | mean C_comf | frames changed | µs / frame (optimizer only) |"
    )?;
    writeln!(out, "|---|---|---|---|---|")?;
    for variant in variants() {
        let (mut reward, mut comfort, mut won, mut micros) = (0.0, 0.0, 0usize, 0.0);
        let mut optimizer = variant.config.clone().map(Optimizer::new).transpose()?;
        for frame in &frames {
            let mut scorer = FnScorer::new(demo_reward(frame.lateral_goal));
            let problem = Problem::new(&frame.proposals, frame.base_index, frame.speed)
                .with_last_control(frame.last_control);
            let (trajectory, c_comf) = match optimizer.as_mut() {
                None => {
                    let model = KinematicModel::new(Horizon::NAVSIM);
                    let base = problem.base();
                    let u = model.invert(base.poses(), frame.speed)?;
                    let profile = model.comfort_profile(&u, frame.speed, frame.last_control)?;
                    (
                        base.clone(),
                        toad::Objective::default().comfort_cost(&profile),
                    )
                }
                Some(opt) => {
                    let start = Instant::now();
                    let outcome = opt.optimize(&mut scorer, &(), &problem)?;
                    micros += start.elapsed().as_secs_f64() * 1e6;
                    if !matches!(outcome.choice, Choice::Base) {
                        won += 1;
                    }
                    let model = KinematicModel::new(Horizon::NAVSIM);
                    let profile = model.comfort_profile(
                        &outcome.controls,
                        frame.speed,
                        frame.last_control,
                    )?;
                    (
                        outcome.trajectory,
                        toad::Objective::default().comfort_cost(&profile),
                    )
                }
            };
            reward += demo_reward(frame.lateral_goal)(trajectory.poses());
            comfort += c_comf;
        }
        let n = frames.len() as f64;
        writeln!(
            out,
            "| {} | {:.4} | {:.4} | {:.0} % | {:.1} |",
            variant.name,
            reward / n,
            comfort / n,
            100.0 * won as f64 / n,
            micros / n
        )?;
    }
    print!("{out}");
    Ok(())
}
