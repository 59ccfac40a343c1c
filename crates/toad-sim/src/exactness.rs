//! The shortcuts that make scoring cheap give what the full computations give, bit for bit,
//! on the benchmark's own scenes: the reactive agents' baseline, the reference planners'
//! shared obstacle projections, the map index of the ego's footprint tests and the scoring of
//! one aggregate alone. Test-only; it sits above every module, as it generates scenes.

use toad_kin::{Pose, Trajectory};

use crate::SimError;
use crate::closed_loop::{Driver, FrameInput, run_episode};
use crate::evaluation::{Footprint, MetricKind, directions_of, ego_steps, map_index};
use crate::generate::{Benchmark, Episodes};
use crate::geometry::Vec2;
use crate::idm::{IdmParams, ProjectedObstacles, idm_rollout, idm_rollout_projected, offset_path};
use crate::planners::{ImitationFlaws, imitation_proposals};
use crate::reactive::{ReactiveBaseline, ReactivePath, resimulate};
use crate::reference::true_obstacles;
use crate::scene::{AgentState, Scene, TRAJ_DT};
use crate::scene_eval::SceneEval;
use crate::sim::{initial_state, simulate};
use crate::{Split, Subset};

/// 30 validation scenes of each split and the first frames of its 9 validation episodes (long
/// curved maps).
fn val_scenes_and_first_frames() -> Vec<Scene> {
    let mut scenes = Vec::new();
    for split in [Split::Navtest, Split::Navhard] {
        scenes.extend(
            Benchmark::subset(split, Subset::Val, 30)
                .generate_all()
                .unwrap(),
        );
        let episodes = Episodes::subset(split, Subset::Val, 9, 20.0);
        for i in 0..9 {
            let episode = episodes.episode(i).unwrap();
            scenes.push(episode.frame(&episode.start()).unwrap());
        }
    }
    scenes
}

/// The baseline shortcut is exact: for every reactive scene of both validation subsets and
/// trajectories that stand, crawl, follow the imitation planner or rush ahead, the states
/// equal the full search's bit for bit; and both kinds of step occur.
#[test]
fn the_baseline_changes_nothing() {
    let (mut kept, mut left) = (0usize, 0usize);
    for split in [Split::Navtest, Split::Navhard] {
        for scene in Benchmark::subset(split, Subset::Val, 45)
            .generate_all()
            .unwrap()
        {
            let scene = SceneEval::new(scene).unwrap();
            let paths = ReactivePath::all(&scene.agents);
            if paths.is_empty() {
                continue;
            }
            let baseline = ReactiveBaseline::new(&scene.agents, &paths);
            let e = &scene.ego;
            let start = initial_state(e.speed, e.accel, e.steering_angle, &scene.vehicle);
            let mut plans: Vec<Vec<Pose>> =
                imitation_proposals(&scene, 4, &ImitationFlaws::default(), 5)
                    .iter()
                    .map(|t| t.poses().to_vec())
                    .collect();
            let first = plans[0].clone();
            for scale in [0.0, 0.3, 1.6] {
                plans.push(
                    first
                        .iter()
                        .map(|p| Pose::new(p.x * scale, p.y * scale, p.heading))
                        .collect(),
                );
            }
            let (mut scratch, mut full, mut fast) = Default::default();
            for poses in &plans {
                let sim = simulate(&start, poses, TRAJ_DT, &scene.vehicle);
                let v = &scene.vehicle;
                resimulate(
                    v,
                    &scene.agents,
                    &paths,
                    &sim.states,
                    None,
                    &mut scratch,
                    &mut full,
                );
                let base = Some(&baseline);
                resimulate(
                    v,
                    &scene.agents,
                    &paths,
                    &sim.states,
                    base,
                    &mut scratch,
                    &mut fast,
                );
                for (r, (a, b)) in full.iter().zip(&fast).enumerate() {
                    let bits = |s: &[AgentState]| {
                        s.iter()
                            .flat_map(|s| [s.x, s.y, s.heading, s.speed].map(f64::to_bits))
                            .collect::<Vec<_>>()
                    };
                    assert_eq!(bits(a), bits(b), "{:?} agent {r}", scene.id);
                    if scratch.deviated(r) {
                        left += 1;
                    } else {
                        kept += 1;
                    }
                }
            }
        }
    }
    assert!(kept > 100 && left > 100, "kept {kept}, left {left}");
}

/// The projected rollout is the plain one bit for bit: every agent of every validation
/// scene of both splits as obstacles, on the route and on an offset path, at two speeds.
#[test]
fn rollouts_among_projected_obstacles_are_the_plain_rollouts() {
    let mut compared = 0;
    for split in [Split::Navtest, Split::Navhard] {
        for scene in Benchmark::subset(split, Subset::Val, 27)
            .generate_all()
            .unwrap()
        {
            let obstacles = |k: usize| true_obstacles(&scene, k);
            for d in [0.0, 1.0] {
                let path = offset_path(&scene.route, d);
                let projected = ProjectedObstacles::new(&path, obstacles);
                let pr = path.project(Vec2::new(0.0, 0.0));
                for f in [0.4, 1.0] {
                    let idm = IdmParams::pdm(f * scene.speed_limit());
                    let (v, a, veh) = (scene.ego.speed, scene.ego.accel, &scene.vehicle);
                    let plain =
                        idm_rollout(&path, pr.s, v, a, pr.lateral, 2.0, &idm, veh, 0, obstacles);
                    let fast = idm_rollout_projected(
                        &path, pr.s, v, a, pr.lateral, 2.0, &idm, veh, &projected,
                    );
                    let bits = |t: &Trajectory| {
                        t.poses()
                            .iter()
                            .flat_map(|p| [p.x, p.y, p.heading].map(f64::to_bits))
                            .collect::<Vec<_>>()
                    };
                    assert_eq!(bits(&plain), bits(&fast), "{:?}", scene.id);
                    compared += 1;
                }
            }
        }
    }
    assert_eq!(compared, 2 * 27 * 4);
}

/// The map index changes no footprint test: for validation scenes of both splits and the first
/// frames of closed-loop episodes (long curved maps), trajectories that follow the imitation
/// planner, stand, rush ahead (also beyond the index's square) or swerve off the road give the
/// same per-step lanes, drivable corners, oncoming and intersection flags with the index as
/// without it; and every kind of flag occurs both ways.
#[test]
fn the_map_index_changes_no_footprint_test() {
    let scenes = val_scenes_and_first_frames();
    let mut seen = [[0usize; 2]; 4];
    for scene in scenes {
        let scene = SceneEval::new(scene).unwrap();
        let index = map_index(&scene);
        let e = &scene.ego;
        let start = initial_state(e.speed, e.accel, e.steering_angle, &scene.vehicle);
        let first = imitation_proposals(&scene, 1, &ImitationFlaws::default(), 3)[0].clone();
        // Follow, stand, rush ahead, leave the index's square, swerve off to the left.
        type Variant<'a> = &'a dyn Fn(&Pose, usize) -> Pose;
        let variants: [Variant; 5] = [
            &|p, _| *p,
            &|p, _| Pose::new(p.x * 0.0, p.y * 0.0, p.heading),
            &|p, _| Pose::new(p.x * 1.7, p.y * 1.7, p.heading),
            &|p, _| Pose::new(p.x * 4.0, p.y * 4.0, p.heading),
            &|p, k| Pose::new(p.x, p.y + 0.6 * (k * k) as f64, p.heading + 0.1 * k as f64),
        ];
        for variant in variants {
            let poses: Vec<Pose> = first
                .poses()
                .iter()
                .enumerate()
                .map(|(k, p)| variant(p, k))
                .collect();
            let sim = simulate(&start, &poses, TRAJ_DT, &scene.vehicle);
            let directions = directions_of(&sim.states);
            let indexed = Footprint::new(&scene, Some(&index));
            let fast = ego_steps(&scene, &indexed, &sim.states, &directions);
            let plain = ego_steps(
                &scene,
                &Footprint::new(&scene, None),
                &sim.states,
                &directions,
            );
            assert_eq!(fast, plain, "{:?}", scene.id);
            for step in &plain {
                let flags = [
                    step.multiple_lanes.unwrap(),
                    step.non_drivable,
                    step.oncoming.unwrap(),
                    step.in_intersection,
                ];
                for (f, seen) in flags.iter().zip(&mut seen) {
                    seen[usize::from(*f)] += 1;
                }
            }
        }
    }
    assert!(seen.iter().all(|s| s[0] > 20 && s[1] > 20), "{seen:?}");
}

/// Scoring one aggregate alone ([`SceneEval::aggregate`]) is the full scoring's aggregate bit
/// for bit: for validation scenes of both splits and first closed-loop frames, the imitation
/// planner's proposals and trajectories that stand, rush ahead, swerve off the road or turn
/// across traffic, under PDMS and EPDMS; and both of PDMS's early stops (DAC = 0, NC = 0) and
/// full evaluations occur.
#[test]
fn an_aggregate_alone_is_the_full_scorings_aggregate() {
    let scenes = val_scenes_and_first_frames();
    // Full evaluations, stops at DAC = 0, stops at NC = 0 (under PDMS).
    let mut seen = [0usize; 3];
    for scene in scenes {
        let scene = SceneEval::new(scene).unwrap();
        let proposals = imitation_proposals(&scene, 8, &ImitationFlaws::default(), 11);
        let mut plans: Vec<Vec<Pose>> = proposals.iter().map(|t| t.poses().to_vec()).collect();
        let first = plans[0].clone();
        let shaped = |f: &dyn Fn(&Pose, usize) -> Pose| -> Vec<Pose> {
            first.iter().enumerate().map(|(k, p)| f(p, k)).collect()
        };
        plans.push(shaped(&|p, _| Pose::new(0.0 * p.x, 0.0 * p.y, p.heading)));
        plans.push(shaped(&|p, _| Pose::new(1.8 * p.x, 1.8 * p.y, p.heading)));
        plans.push(shaped(&|p, k| {
            Pose::new(p.x, p.y + 0.6 * (k * k) as f64, p.heading + 0.1 * k as f64)
        }));
        plans.push(shaped(&|p, k| {
            Pose::new(p.x, p.y - 0.5 * k as f64, p.heading - 0.08 * k as f64)
        }));
        for poses in &plans {
            let trajectory = Trajectory::new(poses.clone());
            let full = scene.score(&trajectory).unwrap();
            for kind in [MetricKind::Pdms, MetricKind::Epdms] {
                let alone = scene.aggregate(kind, poses).unwrap();
                assert_eq!(
                    alone.to_bits(),
                    kind.of(&full).to_bits(),
                    "{:?} {kind:?}: {alone} against {}",
                    scene.id,
                    kind.of(&full)
                );
            }
            let case = if full.dac == 0.0 {
                1
            } else if full.nc == 0.0 {
                2
            } else {
                0
            };
            seen[case] += 1;
        }
    }
    assert!(seen.iter().all(|&n| n > 10), "{seen:?}");
}

/// A closed-loop frame built with one scoring cache ([`crate::generate::Episode::frame_eval`],
/// what the runner drives on) scores as the same scene prepared afresh: every frame of the
/// validation episodes of both splits driven by their experts, the imitation planner's
/// proposals, every metric bit for bit.
#[test]
fn a_frame_built_with_one_cache_scores_as_one_built_afresh() {
    struct Comparing(usize);
    impl Driver for Comparing {
        fn name(&self) -> String {
            "expert, comparing".into()
        }
        fn drive(&mut self, input: &FrameInput) -> Result<Trajectory, SimError> {
            let once = input.scene;
            let afresh = SceneEval::new(once.scene().clone())?;
            for t in imitation_proposals(once, 3, &ImitationFlaws::default(), 9) {
                let (a, b) = (once.score(&t)?, afresh.score(&t)?);
                assert_eq!(format!("{a:?}"), format!("{b:?}"), "{:?}", once.id);
                self.0 += 1;
            }
            Ok(once.expert.clone())
        }
    }
    let mut driver = Comparing(0);
    for split in [Split::Navtest, Split::Navhard] {
        let episodes = Episodes::subset(split, Subset::Val, 9, 20.0);
        for i in 0..9 {
            run_episode(&episodes.episode(i).unwrap(), &mut driver).unwrap();
        }
    }
    assert!(driver.0 > 2 * 9 * 3 * 10, "{} comparisons", driver.0);
}
