//! Scene generation, serialisation, observation, planners, export and rendering.

use std::sync::Arc;

use toad_kin::{Pose, Trajectory};
use toad_sim::{
    Benchmark, Family, ImitationFlaws, ImitationPlanner, MetricKind, Observation, OracleScorer,
    PdmClosed, Planner, Scene, SceneEval, SimError, Split, Subset, TOKEN_DIM, TOKENS, Vocabulary,
    VocabularyPlanner,
    export::{DatasetConfig, export_dataset, render_svg},
    geometry::Vec2,
    observation::{MAX_AGENTS, OBSERVATION_LAYOUT_VERSION, token_types},
    planners::SingleTrajectoryPlanner,
    scene::SCENE_FORMAT_VERSION,
};

/// The evaluation of a scene that must be valid.
fn eval(scene: Scene) -> SceneEval {
    SceneEval::new(scene).unwrap()
}

#[test]
fn generation_is_deterministic_and_covers_every_family() {
    let b = Benchmark::new(Split::Navtest, Family::ALL.len(), 123);
    let a: Vec<Scene> = b.generate_all().unwrap();
    let again: Vec<Scene> = b.scenes().collect::<Result<_, _>>().unwrap();
    assert_eq!(a, again, "parallel and sequential generation agree");
    for (i, s) in a.iter().enumerate() {
        assert_eq!(s.family, Family::ALL[i]);
        assert_eq!(s.to_bytes().unwrap(), again[i].to_bytes().unwrap());
        s.validate().unwrap();
    }
    let other = Benchmark::new(Split::Navtest, Family::ALL.len(), 124)
        .scene(0)
        .unwrap();
    assert_ne!(other, a[0], "another seed gives another scene");
}

#[test]
fn subsets_have_distinct_fixed_seeds() {
    let mut seeds = Vec::new();
    for split in [Split::Navtest, Split::Navhard] {
        for sub in [Subset::Train, Subset::Val, Subset::Test] {
            seeds.push(Benchmark::subset(split, sub, 1).seed);
        }
    }
    let mut d = seeds.clone();
    d.sort_unstable();
    d.dedup();
    assert_eq!(d.len(), seeds.len());
    assert_eq!(
        Benchmark::subset(Split::Navhard, Subset::Test, 1).seed,
        0x4A2D_0003
    );
}

#[test]
fn bincode_round_trip_and_corrupt_input() {
    let s = Benchmark::new(Split::Navhard, 5, 9).scene(4).unwrap();
    let bytes = s.to_bytes().unwrap();
    let back = Scene::from_bytes(&bytes).unwrap();
    assert_eq!(back, s);
    // Scores agree after the round trip.
    assert_eq!(
        eval(back).score(&s.expert).unwrap(),
        eval(s.clone()).score(&s.expert).unwrap()
    );
    // Truncated, garbage, trailing bytes: typed errors, no panic.
    assert!(matches!(
        Scene::from_bytes(&bytes[..bytes.len() / 2]),
        Err(SimError::Decode(_))
    ));
    assert!(Scene::from_bytes(&[0xFF; 64]).is_err());
    assert!(Scene::from_bytes(&[]).is_err());
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(matches!(
        Scene::from_bytes(&longer),
        Err(SimError::Decode(_))
    ));
    // Flipping bytes anywhere never panics.
    for i in (0..bytes.len()).step_by(bytes.len() / 23 + 1) {
        let mut b = bytes.clone();
        b[i] ^= 0xA5;
        let _ = Scene::from_bytes(&b);
    }
}

#[test]
fn experts_are_clean_and_navhard_is_harder() {
    let mut mean = [0.0; 2];
    for (k, split) in [Split::Navtest, Split::Navhard].into_iter().enumerate() {
        let b = Benchmark::new(split, 14, 5);
        for s in b.scenes() {
            let s = eval(s.unwrap());
            let m = s.score(&s.expert).unwrap();
            assert_eq!(m.dac, 1.0, "{:?} {:?}", s.family, s.id);
            let single = SingleTrajectoryPlanner {
                flaws: ImitationFlaws::default(),
                seed: 1,
            }
            .plan(&s)
            .unwrap();
            mean[k] += s.score(single.base_trajectory()).unwrap().pdms() / 14.0;
        }
    }
    assert!(
        mean[1] < mean[0] + 0.05,
        "navtest {} navhard {}",
        mean[0],
        mean[1]
    );
}

#[test]
fn observation_tokens_have_the_documented_shape_and_no_future() {
    let s = Benchmark::new(Split::Navhard, 2, 3).scene(1).unwrap();
    let o = Observation::perceive(&s, 1);
    assert_eq!(o.tokens.len(), TOKENS * TOKEN_DIM);
    assert!(o.tokens.iter().all(|v| v.is_finite()));
    assert_eq!(o.tokens[0], s.ego.speed as f32);
    assert_eq!(Observation::perceive(&s, 1), o, "deterministic");
    // Changing only the agents' futures changes nothing.
    let mut future = s.clone();
    for a in &mut future.agents {
        for st in &mut a.states[1..] {
            st.x += 50.0;
        }
    }
    assert_eq!(Observation::perceive(&future, 1).tokens, o.tokens);
    // The evaluation of a scene and its cached outline give the same tokens.
    let evaluated = eval(s.clone());
    assert_eq!(evaluated.perceive(1), o);
    evaluated.score(&s.expert).unwrap();
    // Edited scenes are scored by a new evaluation; broken ones are rejected by it.
    let mut fewer = s.clone();
    fewer.agents.pop();
    eval(fewer).score(&s.expert).unwrap();
    let mut broken = s.clone();
    if let Some(a) = broken.agents.first_mut() {
        a.states.clear();
        assert!(matches!(
            SceneEval::new(broken),
            Err(SimError::InvalidScene(_))
        ));
    }
    // Present flags of agent tokens ≤ agents in the scene.
    let present = (0..MAX_AGENTS)
        .filter(|i| o.tokens[(1 + i) * TOKEN_DIM] == 1.0)
        .count();
    assert_eq!(present, o.agents.len().min(MAX_AGENTS));
    assert!(o.agents.len() <= s.agents.len());
}

#[test]
fn planners_propose_and_pick() {
    let s = eval(Benchmark::new(Split::Navtest, 2, 8).scene(1).unwrap());
    let vocab = Arc::new(Vocabulary::cluster(64, 2, 1).unwrap());
    assert_eq!(vocab.len(), 64);
    assert!(Vocabulary::cluster(0, 1, 1).is_err());
    let mut planners: Vec<Box<dyn Planner>> = vec![
        Box::new(PdmClosed {
            metric: MetricKind::Epdms,
        }),
        Box::new(VocabularyPlanner {
            vocabulary: vocab.clone(),
            ranker: Box::new(OracleScorer::exact(MetricKind::Epdms)),
        }),
        Box::new(ImitationPlanner {
            proposals: 6,
            flaws: ImitationFlaws::default(),
            ranker: Box::new(OracleScorer::noisy(MetricKind::Epdms, 0.2, 4)),
            seed: 2,
        }),
        Box::new(SingleTrajectoryPlanner {
            flaws: ImitationFlaws::default(),
            seed: 2,
        }),
    ];
    let sizes = [15, 64, 6, 1];
    for (p, n) in planners.iter_mut().zip(sizes) {
        let plan = p.plan(&s).unwrap();
        assert_eq!(plan.trajectories.len(), n, "{}", p.name());
        assert!(plan.base < n);
        assert!(
            plan.trajectories
                .iter()
                .all(|t| t.len() == 8 && t.first_non_finite().is_none())
        );
    }
    // The exact oracle picks the best vocabulary entry.
    let plan = planners[1].plan(&s).unwrap();
    let best = plan
        .trajectories
        .iter()
        .map(|t| s.score(t).unwrap().epdms())
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(s.score(plan.base_trajectory()).unwrap().epdms(), best);
}

#[test]
fn noisy_oracle_is_a_deterministic_function_of_the_trajectory() {
    let s = eval(Benchmark::new(Split::Navtest, 1, 2).scene(0).unwrap());
    let o = OracleScorer::noisy(MetricKind::Pdms, 0.1, 9);
    let a = o.score_one(&s, s.expert.poses());
    assert_eq!(a, o.score_one(&s, s.expert.poses()));
    let exact = OracleScorer::exact(MetricKind::Pdms).score_one(&s, s.expert.poses());
    assert_eq!(exact, s.score(&s.expert).unwrap().pdms());
    assert!((a - exact).abs() < 0.6);
    let nan = Trajectory::new(vec![Pose::new(f64::NAN, 0.0, 0.0); 8]);
    assert_eq!(o.score_one(&s, nan.poses()), 0.0);
}

#[test]
fn export_writes_a_readable_safetensors_file() {
    let dir = std::env::temp_dir().join(format!("toad_sim_export_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("d.safetensors");
    let cfg = DatasetConfig {
        split: Split::Navtest,
        n_scenes: 3,
        seed: 77,
        from_vocabulary: 4,
        control_perturbations: 3,
        position_perturbations: 2,
        perception_seed: 1,
        ..DatasetConfig::default()
    };
    let vocab = Vocabulary::cluster(32, 1, 3).unwrap();
    let rows = export_dataset(&path, &cfg, &vocab).unwrap();
    assert_eq!(rows, 3 * cfg.per_scene());
    let bytes = std::fs::read(&path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    assert_eq!(n % 8, 0);
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    assert_eq!(header["__metadata__"]["split"], "Navtest");
    assert_eq!(header["__metadata__"]["seed"], "77");
    // The layout travels with the data: version 2 and one type per token row, as strings
    // (safetensors metadata holds strings only).
    let meta = header["__metadata__"].as_object().unwrap();
    assert!(meta.values().all(|v| v.is_string()));
    assert_eq!(meta["layout_version"], "2");
    assert_eq!(
        meta["layout_version"].as_str().unwrap(),
        OBSERVATION_LAYOUT_VERSION.to_string()
    );
    let types: Vec<u8> = serde_json::from_str(meta["token_types"].as_str().unwrap()).unwrap();
    assert_eq!(types, token_types().to_vec());
    assert_eq!(types.len(), TOKENS);
    assert!(
        meta["generator"]
            .as_str()
            .unwrap()
            .contains(&format!("scene format {SCENE_FORMAT_VERSION}"))
    );
    let m = cfg.per_scene() as u64;
    assert_eq!(header["targets"]["shape"], serde_json::json!([3, m, 13]));
    assert_eq!(
        header["tokens"]["shape"],
        serde_json::json!([3, TOKENS, TOKEN_DIM])
    );
    assert_eq!(header["tokens"]["shape"], serde_json::json!([3, 199, 16]));
    let end = header["source"]["data_offsets"][1].as_u64().unwrap() as usize;
    assert_eq!(
        8 + n + end,
        bytes.len(),
        "the data ends where the header says"
    );
    // Targets are within [0, 1].
    let (a, b) = (
        header["targets"]["data_offsets"][0].as_u64().unwrap() as usize,
        header["targets"]["data_offsets"][1].as_u64().unwrap() as usize,
    );
    for c in bytes[8 + n + a..8 + n + b].chunks_exact(4) {
        let v = f32::from_le_bytes(c.try_into().unwrap());
        assert!((0.0..=1.0).contains(&v), "{v}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn render_produces_svg_for_each_family() {
    for s in Benchmark::new(Split::Navtest, Family::ALL.len(), 1).scenes() {
        let s = eval(s.unwrap());
        let svg = render_svg(&s, &[s.reference_trajectory().clone()]);
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains(s.family.name()));
    }
}

#[test]
fn previous_frames_see_the_same_world_and_give_extended_comfort() {
    // One scene per family.
    let n = Family::ALL.len();
    let b = Benchmark::new(Split::Navtest, n, 31);
    let mut ec_sum = 0.0;
    for i in 0..n {
        let (prev, cur) = b.scene_pair(i).unwrap();
        assert_eq!(
            cur,
            b.scene(i).unwrap(),
            "the current frame is the plain scene"
        );
        assert_eq!(prev.agents.len(), cur.agents.len());
        // The current ego pose, seen from the previous frame, is its history's last state.
        let h = cur.ego.history[cur.ego.history.len() - 6].pose;
        assert!(h.x.abs() + h.y.abs() > 0.0 || cur.ego.speed == 0.0);
        // Agent state 5 of the previous frame is agent state 0 of the current one, moved by the
        // ego's motion: distances between agents are preserved.
        if cur.agents.len() >= 2 {
            let d = |s: &Scene, k: usize| {
                let (a, c) = (s.agents[0].states[k], s.agents[1].states[k]);
                (a.x - c.x).hypot(a.y - c.y)
            };
            assert!((d(&prev, 5) - d(&cur, 0)).abs() < 1e-9);
        }
        let (_, sp) = eval(prev.clone())
            .score_with_simulation(prev.expert.poses())
            .unwrap();
        let (mut m, sc) = eval(cur.clone())
            .score_with_simulation(cur.expert.poses())
            .unwrap();
        ec_sum += toad_sim::metrics::two_frame_comfort(&sp, &sc, &mut m);
        assert!(m.ec.is_some());
    }
    // A majority (4 of the 7 urban families before the highway ones existed).
    assert!(
        ec_sum > 0.5 * n as f64,
        "consecutive expert plans are mostly consistent ({ec_sum}/{n})"
    );
}

#[test]
fn highway_families_appear_in_both_splits_at_highway_speed_with_valid_experts() {
    let mut ego_merges = 0;
    for split in [Split::Navtest, Split::Navhard] {
        let b = Benchmark::new(split, 6 * Family::ALL.len(), 12);
        let (mut highway, mut merge) = (0, 0);
        for s in b.generate_all().unwrap() {
            if !matches!(s.family, Family::Highway | Family::HighwayMerge) {
                assert!(s.speed_limit() <= 22.2 + 1e-9, "{:?}", s.family);
                continue;
            }
            let limit = s.speed_limit();
            assert!(
                [25.0, 29.0, 33.3].contains(&limit),
                "{:?} {:?}: limit {limit}",
                s.family,
                s.id
            );
            assert!(s.ego.speed >= 0.8 * limit - 1e-9 && s.ego.speed <= 1.05 * limit + 1e-9);
            assert!(s.map.lanes.iter().all(|l| l.speed_limit >= 25.0));
            let m = eval(s.clone()).score(&s.expert).unwrap();
            assert_eq!((m.nc, m.dac), (1.0, 1.0), "{:?} {:?}", s.family, s.id);
            assert!(
                m.progress > 60.0,
                "the expert keeps highway speed: {} m",
                m.progress
            );
            // Dense traffic, all of it moving the ego's way.
            assert!(s.agents.len() >= 4, "{} agents", s.agents.len());
            assert!(s.agents.iter().all(|a| {
                let st = a.states[0];
                let along = s.route.project(Vec2::new(st.x, st.y)).heading;
                (st.heading - along).cos() > 0.9 && st.speed > 0.0
            }));
            match s.family {
                Family::Highway => {
                    highway += 1;
                    assert!((3..=4).contains(&s.map.lanes.len()));
                    assert_eq!(s.map.areas.len(), 1);
                    assert_eq!(s.ego.command, toad_sim::scene::Command::Straight);
                }
                _ => {
                    merge += 1;
                    // Mainline lanes plus the acceleration lane, which ends ahead (its polygon
                    // narrows to a point, its centreline stops short of the mainline's).
                    assert!((3..=4).contains(&s.map.lanes.len()));
                    assert_eq!(s.map.areas.len(), 2);
                    let ramp = s.map.lanes.last().unwrap();
                    let main = &s.map.lanes[0];
                    let end = *ramp.centerline.points().last().unwrap();
                    assert!(end.x > 40.0 && end.x < main.centerline.points().last().unwrap().x);
                    if s.ego.command == toad_sim::scene::Command::Left {
                        ego_merges += 1;
                        // The ego starts in the ending lane and its route leaves it before the end.
                        assert!(ramp.polygon.contains(Vec2::new(0.0, 0.0)));
                        let route_end = s.route.project(end);
                        assert!(route_end.distance > 1.0, "the route has left the lane");
                    } else {
                        assert!(main.polygon.contains(Vec2::new(0.0, 0.0)));
                    }
                }
            }
        }
        assert_eq!((highway, merge), (6, 6), "{split:?}");
    }
    assert!(
        ego_merges >= 2,
        "{ego_merges} scenes with the ego in the ending lane"
    );
}

#[test]
fn the_vocabulary_covers_highway_speeds_with_yaw_rates_that_make_sense_there() {
    let vocab = Vocabulary::cluster(512, 3, 5).unwrap();
    let reach = |t: &Trajectory| {
        let p = t.poses()[7];
        p.x.hypot(p.y)
    };
    let fastest = vocab.trajectories().iter().map(reach).fold(0.0, f64::max);
    // 33.3 m/s for 4 s is 133 m; the samples start at up to 38 m/s.
    assert!(
        fastest > 133.0,
        "the fastest entry covers {fastest} m in 4 s"
    );
    const { assert!(toad_sim::planners::VOCABULARY_MAX_SPEED >= 35.0) };
    let mut fast = 0;
    for t in vocab.trajectories().iter().filter(|t| reach(t) > 100.0) {
        fast += 1;
        // Above 25 m/s the yaw rate stays ≤ 0.091 rad/s (3 m/s² at 33 m/s): at most 0.37 rad of
        // heading change in 4 s, and no entry ends more than a few lanes to the side.
        let p = t.poses()[7];
        assert!(p.heading.abs() <= 0.37, "{:?}", t.poses());
        assert!(p.y.abs() < 0.5 * p.x, "{:?}", t.poses());
    }
    assert!(fast >= 50, "{fast} entries faster than 25 m/s");
}

/// Runs `f` on a thread and fails the test if it has not returned after `seconds`.
fn within<T: Send + 'static>(seconds: u64, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(std::time::Duration::from_secs(seconds))
        .expect("the call did not return (a hang)")
}

#[test]
fn out_of_range_speeds_and_positions_are_refused_not_hung() {
    let scene = Benchmark::new(Split::Navhard, 1, 77).scene(0).unwrap();
    let trajectory = scene.expert.clone();
    // A finite but huge ego speed (a bit flip in a scene file gives one) used to hang `score`.
    for speed in [1e9, 1e16, f64::MAX] {
        let mut bad = scene.clone();
        bad.ego.speed = speed;
        let t = trajectory.clone();
        let result = within(30, move || SceneEval::new(bad).and_then(|e| e.score(&t)));
        assert!(
            matches!(result, Err(SimError::InvalidScene(_))),
            "speed {speed}: {result:?}"
        );
    }
    let mut bad = scene.clone();
    if let Some(agent) = bad.agents.first_mut() {
        agent.states[3].x = 1e12;
        assert!(matches!(bad.validate(), Err(SimError::InvalidScene(_))));
    }
    let mut bad = scene.clone();
    bad.map.lanes[0].speed_limit = 1e6;
    assert!(matches!(bad.validate(), Err(SimError::InvalidScene(_))));
    // A trajectory far outside the map is refused too.
    let far: Vec<Pose> = (1..=8)
        .map(|k| Pose::new(1e300 * k as f64 / 8.0, 0.0, 0.0))
        .collect();
    assert!(matches!(
        eval(scene.clone()).score(&Trajectory::new(far)),
        Err(SimError::TrajectoryOutOfRange { index: 0, .. })
    ));
    // A finite yaw rate beyond f32's range made the observation's ego token −∞ (found by the
    // scene fuzzer); rates, headings and the noise scale are bounded now.
    for set in [
        |s: &mut Scene| s.ego.yaw_rate = -2e57,
        |s: &mut Scene| s.ego.accel = 1e39,
        |s: &mut Scene| s.ego.steering_angle = 1e300,
        |s: &mut Scene| s.ego.history[3].yaw_rate = 1e200,
        |s: &mut Scene| s.perception_noise = 1e40,
        |s: &mut Scene| s.expert = Trajectory::new(vec![Pose::new(1.0, 0.0, 1e39); 8]),
    ] {
        let mut bad = scene.clone();
        set(&mut bad);
        assert!(matches!(bad.validate(), Err(SimError::InvalidScene(_))));
    }
    assert!(
        Observation::perceive(&scene, 3)
            .tokens
            .iter()
            .all(|t| t.is_finite())
    );
    // The accepted top speed still scores, on a route long enough for it.
    let mut fast = scene.clone();
    fast.ego.speed = toad_sim::geometry::MAX_SPEED;
    assert!(matches!(fast.validate(), Err(SimError::InvalidScene(m)) if m.contains("route")));
    let mut points = fast.route.points().to_vec();
    let (end, before) = (points[points.len() - 1], points[points.len() - 2]);
    let extend = fast.route_needed() - fast.route_ahead() + 1.0;
    points.push(end + (end - before) * (extend / (end - before).norm()));
    fast.route = toad_sim::geometry::Polyline::new(points).unwrap();
    assert!(eval(fast).score(&trajectory).is_ok());
}
