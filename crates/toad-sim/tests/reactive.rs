//! IDM-reactive agents on hand-built scenes: a straight two-lane road (ego lane y = 0, a
//! same-direction lane y = 3.5, both on the route) with a follower placed by hand.

use toad_kin::Trajectory;
use toad_sim::{
    Benchmark, Family, Metrics, Scene, SceneEval, SimError, Split,
    geometry::{OrientedBox, Polyline, Vec2, convex_intersect},
    scene::{
        AGENT_STEPS, Agent, AgentClass, AgentState, Area, AreaKind, IdmReaction, Lane, LaneKind,
        Map, Reaction, SceneId,
    },
    sim::{SIM_STATES, VehicleParams},
};

mod common;

use common::{ego, plan, rect};

const W: f64 = 3.5;

fn lane(id: u32, y: f64) -> Lane {
    let centerline = Polyline::new(vec![Vec2::new(-200.0, y), Vec2::new(300.0, y)]).unwrap();
    Lane {
        id,
        kind: LaneKind::Lane,
        polygon: centerline.buffer(W).unwrap(),
        centerline,
        width: W,
        on_route: true,
        speed_limit: 15.0,
    }
}

fn road() -> Map {
    Map {
        lanes: vec![lane(1, 0.0), lane(2, W)],
        areas: vec![Area {
            kind: AreaKind::Roadblock,
            polygon: rect(-200.0, -0.5 * W - 0.5, 300.0, 1.5 * W + 0.5),
        }],
    }
}

/// A vehicle at constant speed `v` along y = `y` from x = `x0`.
fn cruising(id: u32, x0: f64, y: f64, v: f64, reaction: Reaction) -> Agent {
    Agent {
        id,
        class: AgentClass::Vehicle,
        length: 4.5,
        width: 2.0,
        states: (0..AGENT_STEPS)
            .map(|k| AgentState {
                x: x0 + v * k as f64 * 0.1,
                y,
                heading: 0.0,
                speed: v,
            })
            .collect(),
        reaction,
        past: Vec::new(),
    }
}

fn raw_scene(agents: Vec<Agent>, v: f64) -> Scene {
    let route = Polyline::new(vec![Vec2::new(-200.0, 0.0), Vec2::new(300.0, 0.0)]).unwrap();
    let expert = plan(v, 0.0, |_| 0.0);
    let id = SceneId {
        split: Split::Navtest,
        index: 0,
        seed: 0,
    };
    Scene::new(
        id,
        Family::LeadBraking,
        ego(v, 0.0),
        road(),
        agents,
        route,
        expert,
        1.0,
    )
    .unwrap()
}

fn scene(agents: Vec<Agent>, v: f64) -> SceneEval {
    SceneEval::new(raw_scene(agents, v)).unwrap()
}

const V: f64 = 12.0;
/// Bumper-to-bumper gap of the follower behind the ego at t = 0 (m): IDM's comfortable gap at
/// 12 m/s, so a reactive follower replays its log while the ego cruises.
const GAP: f64 = 16.0;

fn follower(reaction: Reaction) -> Agent {
    let rear = -VehicleParams::PACIFICA.rear_length;
    cruising(7, rear - GAP - 2.25, 0.0, V, reaction)
}

fn reactive() -> Reaction {
    Reaction::Idm(IdmReaction::follower(W))
}

/// The ego's boxes over the 41 simulated states.
fn ego_boxes(scene: &SceneEval, t: &Trajectory) -> Vec<[Vec2; 4]> {
    let veh = VehicleParams::PACIFICA;
    let (_, sim) = scene.score_with_simulation(t.poses()).unwrap();
    sim.states
        .iter()
        .map(|s| {
            let c = Vec2::new(s.x, s.y) + Vec2::from_angle(s.heading) * veh.rear_axle_to_center();
            OrientedBox::new(c, s.heading, veh.length(), veh.width).corners()
        })
        .collect()
}

/// The steps (of 41) at which agent `a`'s scored future overlaps the ego.
fn collisions(scene: &SceneEval, t: &Trajectory, a: usize) -> Vec<usize> {
    let future = &scene.agent_futures(t.poses()).unwrap()[a];
    let agent = &scene.agents[a];
    ego_boxes(scene, t)
        .iter()
        .enumerate()
        .filter(|(k, ego)| {
            let s = future[*k];
            let b = OrientedBox::new(Vec2::new(s.x, s.y), s.heading, agent.length, agent.width);
            convex_intersect(&b.corners(), *ego)
        })
        .map(|(k, _)| k)
        .collect()
}

/// Gap (m) between the ego's rear bumper and the follower's front bumper at each of the 41 steps.
fn rear_gaps(scene: &SceneEval, t: &Trajectory, a: usize) -> Vec<f64> {
    let veh = VehicleParams::PACIFICA;
    let (_, sim) = scene.score_with_simulation(t.poses()).unwrap();
    let future = &scene.agent_futures(t.poses()).unwrap()[a];
    (0..SIM_STATES)
        .map(|k| sim.states[k].x - veh.rear_length - (future[k].x + 0.5 * scene.agents[a].length))
        .collect()
}

#[test]
fn a_reactive_follower_replays_its_log_while_the_ego_cruises() {
    let s = scene(vec![follower(reactive())], V);
    let futures = s.agent_futures(plan(V, 0.0, |_| 0.0).poses()).unwrap();
    assert_eq!(futures[0], s.agents[0].states, "bit for bit the replay");
}

#[test]
fn a_reactive_follower_brakes_when_the_ego_brakes_and_keeps_a_gap() {
    let s = scene(vec![follower(reactive())], V);
    let brake = plan(V, -5.0, |_| 0.0);
    let future = &s.agent_futures(brake.poses()).unwrap()[0];
    let replay = &s.agents[0].states;
    assert_eq!(future[0], replay[0], "t = 0 is the observed state");
    // It slows down: 4 s later it is far behind where the log has it, and slower.
    assert!(
        replay[40].x - future[40].x > 10.0,
        "{} vs {}",
        future[40].x,
        replay[40].x
    );
    assert!(future[40].speed < 3.0, "speed {}", future[40].speed);
    // Never ahead of its replay, never faster than it, never reversing.
    for k in 1..AGENT_STEPS {
        assert!(future[k].x <= replay[k].x + 1e-9 && future[k].speed <= replay[k].speed + 1e-9);
        assert!(future[k].x >= future[k - 1].x && future[k].speed >= 0.0);
        assert_eq!((future[k].y, future[k].heading), (0.0, 0.0), "on its path");
    }
    let gaps = rear_gaps(&s, &brake, 0);
    let min = gaps.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(min > 1.0, "keeps a gap: {min}");
    assert!(collisions(&s, &brake, 0).is_empty());
    // The replayed follower would have driven into the braking ego.
    let log = scene(vec![follower(Reaction::Replay)], V);
    assert!(!collisions(&log, &brake, 0).is_empty());
}

#[test]
fn being_rear_ended_is_not_the_egos_fault() {
    let brake = plan(V, -5.0, |_| 0.0);
    // A replayed follower, and a reactive one that brakes too weakly: both hit the ego from
    // behind; NAVSIM counts that as ACTIVE_REAR / STOPPED_EGO, not at fault.
    let weak = Reaction::Idm(IdmReaction {
        decel_max: 1.0,
        ..IdmReaction::follower(W)
    });
    for reaction in [Reaction::Replay, weak] {
        let s = scene(vec![follower(reaction)], V);
        assert!(
            !collisions(&s, &brake, 0).is_empty(),
            "{reaction:?} collides"
        );
        let m = s.score(&brake).unwrap();
        assert_eq!(
            (m.nc, m.ttc, m.ttc_v1),
            (1.0, 1.0, 1.0),
            "{reaction:?}: {m:?}"
        );
    }
    let s = scene(vec![follower(reactive())], V);
    let m = s.score(&brake).unwrap();
    assert_eq!((m.nc, m.ttc, m.ttc_v1), (1.0, 1.0, 1.0));
}

/// The ego changes into the left lane over 2.5 s while braking at 4 m/s², in front of a
/// follower 7 m behind in that lane at the ego's speed.
fn cut_in_and_brake(reaction: Reaction) -> (SceneEval, Trajectory) {
    let x0 = -VehicleParams::PACIFICA.rear_length - 7.0 - 2.25;
    let s = scene(vec![cruising(3, x0, W, 10.0, reaction)], 10.0);
    let t = plan(10.0, -4.0, |t| {
        let x = (t / 2.5).min(1.0);
        W * x * x * (3.0 - 2.0 * x)
    });
    (s, t)
}

#[test]
fn braking_while_cutting_in_front_of_a_follower_depends_on_whether_it_reacts() {
    // Replayed follower: it drives into the ego's side while the ego straddles both lanes, less
    // than 150° from its heading: ACTIVE_LATERAL in multiple lanes, the ego's fault (NC 0), and
    // TTC fails as well.
    let (s, t) = cut_in_and_brake(Reaction::Replay);
    assert!(!collisions(&s, &t, 0).is_empty());
    let m = s.score(&t).unwrap();
    assert_eq!((m.nc, m.ttc, m.ttc_v1), (0.0, 0.0, 0.0), "{m:?}");
    // Reactive follower: the ego's box enters its lane, it brakes and no collision happens.
    let (s, t) = cut_in_and_brake(reactive());
    assert!(collisions(&s, &t, 0).is_empty());
    let m = s.score(&t).unwrap();
    assert_eq!((m.nc, m.ttc, m.ttc_v1), (1.0, 1.0, 1.0), "{m:?}");
    let future = &s.agent_futures(t.poses()).unwrap()[0];
    assert!(future[30].speed < 8.0, "it braked: {}", future[30].speed);
}

#[test]
fn a_reactive_follower_that_cannot_stop_in_time_hits_the_ego_from_behind_without_fault() {
    // Faster than the ego, it brakes but still touches it once the ego is in its lane, square
    // behind: ACTIVE_REAR, not at fault.
    let x0 = -VehicleParams::PACIFICA.rear_length - 7.0 - 2.25;
    let s = scene(vec![cruising(3, x0, W, 12.0, reactive())], 10.0);
    let t = plan(10.0, -3.0, |t| {
        let x = (t / 2.0).min(1.0);
        W * x * x * (3.0 - 2.0 * x)
    });
    let hits = collisions(&s, &t, 0);
    assert!(!hits.is_empty() && hits[0] > 20, "{hits:?}");
    assert_eq!(s.score(&t).unwrap().nc, 1.0);
}

fn bits(m: &Metrics) -> Vec<u64> {
    let mut v: Vec<u64> = m.epdms_terms().iter().map(|x| x.to_bits()).collect();
    v.extend([m.ep_v1, m.ttc_v1, m.c, m.progress, m.pdms(), m.epdms()].map(f64::to_bits));
    v.push(u64::from(m.human_zero));
    v
}

#[test]
fn scoring_with_reactive_agents_is_deterministic() {
    let plans = [
        plan(V, -5.0, |_| 0.0),
        plan(10.0, -4.0, |t| W * (t / 2.5).min(1.0)),
        plan(V, 1.0, |_| 0.0),
    ];
    let build = || {
        scene(
            vec![
                follower(reactive()),
                cruising(3, -9.0, W, 10.0, reactive()),
                cruising(4, 30.0, 0.0, 8.0, Reaction::Replay),
            ],
            V,
        )
    };
    let a = build();
    let first: Vec<Vec<u64>> = plans.iter().map(|t| bits(&a.score(t).unwrap())).collect();
    // Again on the same scene (warm caches and buffers), on a fresh one, and on other threads.
    let again: Vec<Vec<u64>> = plans.iter().map(|t| bits(&a.score(t).unwrap())).collect();
    assert_eq!(first, again);
    let fresh = build();
    let mut reversed: Vec<Vec<u64>> = plans
        .iter()
        .rev()
        .map(|t| bits(&fresh.score(t).unwrap()))
        .collect();
    reversed.reverse();
    assert_eq!(first, reversed);
    let threads: Vec<Vec<Vec<u64>>> = std::thread::scope(|sc| {
        let hs: Vec<_> = (0..3)
            .map(|_| {
                sc.spawn(|| {
                    plans
                        .iter()
                        .map(|t| bits(&build().score(t).unwrap()))
                        .collect()
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(threads.iter().all(|t| *t == first));
    assert_eq!(
        a.agent_futures(plans[0].poses()).unwrap(),
        fresh.agent_futures(plans[0].poses()).unwrap()
    );
}

#[test]
fn scenes_with_reactive_agents_survive_bincode_and_json() {
    let s = scene(
        vec![
            follower(reactive()),
            cruising(
                3,
                -9.0,
                W,
                10.0,
                Reaction::Idm(IdmReaction {
                    headway: 1.7,
                    ..IdmReaction::follower(3.2)
                }),
            ),
            cruising(4, 30.0, 0.0, 8.0, Reaction::Replay),
        ],
        V,
    );
    let brake = plan(V, -5.0, |_| 0.0);
    let bytes = s.to_bytes().unwrap();
    assert_eq!(&bytes[..4], b"TSCN");
    let back = Scene::from_bytes(&bytes).unwrap();
    assert!(back == *s, "bincode is exact");
    assert_eq!(back.agents[1].reaction, s.agents[1].reaction);
    let back = SceneEval::new(back).unwrap();
    assert_eq!(
        bits(&back.score(&brake).unwrap()),
        bits(&s.score(&brake).unwrap())
    );
    let json = serde_json::to_string(s.scene()).unwrap();
    let back = SceneEval::new(serde_json::from_str(&json).unwrap()).unwrap();
    // JSON floats may come back an ulp off; the reactions come back as they were.
    let reactions = |s: &Scene| s.agents.iter().map(|a| a.reaction).collect::<Vec<_>>();
    assert_eq!(reactions(&back), reactions(&s));
    let (a, b) = (back.score(&brake).unwrap(), s.score(&brake).unwrap());
    assert!((a.epdms() - b.epdms()).abs() < 1e-9 && a.nc == b.nc);
    // JSON written before agents had a `reaction` reads as replayed agents.
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    for a in v["agents"].as_array_mut().unwrap() {
        a.as_object_mut().unwrap().remove("reaction");
    }
    let old: Scene = serde_json::from_value(v).unwrap();
    assert!(old.agents.iter().all(|a| a.reaction == Reaction::Replay));
    // Another format version, a cut header, truncation: typed errors.
    let mut future = bytes.clone();
    future[4] = 9;
    assert!(matches!(
        Scene::from_bytes(&future),
        Err(SimError::Decode(_))
    ));
    assert!(matches!(
        Scene::from_bytes(&bytes[..6]),
        Err(SimError::Decode(_))
    ));
    assert!(matches!(
        Scene::from_bytes(&bytes[..bytes.len() - 3]),
        Err(SimError::Decode(_))
    ));
}

#[test]
fn bad_idm_parameters_and_stale_caches_are_typed_errors() {
    for bad in [
        IdmReaction {
            lane_width: 0.0,
            ..IdmReaction::follower(W)
        },
        IdmReaction {
            decel_max: f64::NAN,
            ..IdmReaction::follower(W)
        },
        IdmReaction {
            headway: -1.0,
            ..IdmReaction::follower(W)
        },
    ] {
        // The IDM term itself does not panic on them.
        let _ = bad.interaction(5.0, 10.0, 0.0);
        let mut s = raw_scene(vec![follower(Reaction::Replay)], V);
        s.agents[0].reaction = Reaction::Idm(bad);
        assert!(matches!(s.validate(), Err(SimError::InvalidScene(_))));
        assert!(Scene::from_bytes(&s.to_bytes().unwrap()).is_err());
        assert!(matches!(SceneEval::new(s), Err(SimError::InvalidScene(_))));
    }
    // Making an agent reactive: a new evaluation of the edited scene re-simulates it.
    let mut edited = raw_scene(vec![follower(Reaction::Replay)], V);
    let t = plan(V, -5.0, |_| 0.0);
    let replayed = SceneEval::new(edited.clone()).unwrap();
    edited.agents[0].reaction = reactive();
    let s = SceneEval::new(edited).unwrap();
    assert_ne!(
        s.agent_futures(t.poses()).unwrap(),
        replayed.agent_futures(t.poses()).unwrap()
    );
    // Wrong trajectories stay errors on the reactive path too.
    assert!(matches!(
        s.agent_futures(&t.poses()[..3]),
        Err(SimError::TrajectoryLength { .. })
    ));
}

#[test]
fn generated_scenes_have_reactive_followers_that_react() {
    let b = Benchmark::new(Split::Navhard, 28, 77);
    let (mut reactive_agents, mut reacted) = (0, 0);
    for s in b.scenes() {
        let s = SceneEval::new(s.unwrap()).unwrap();
        let stop = plan(s.ego.speed, -6.0, |_| 0.0);
        let futures = s.agent_futures(stop.poses()).unwrap();
        for (a, f) in s.agents.iter().zip(&futures) {
            match a.reaction {
                Reaction::Replay => assert_eq!(*f, a.states),
                Reaction::Idm(_) => {
                    assert_eq!(a.class, AgentClass::Vehicle);
                    reactive_agents += 1;
                    reacted += usize::from(*f != a.states);
                }
            }
        }
    }
    assert!(reactive_agents >= 5, "{reactive_agents} reactive agents");
    assert!(
        reacted >= 3,
        "{reacted} of {reactive_agents} reacted to an emergency stop"
    );
}

#[test]
fn both_frames_of_a_scene_pair_agree_on_who_reacts() {
    let b = Benchmark::new(Split::Navhard, 14, 3);
    let mut shared_reactive = 0;
    for i in 0..14 {
        let (prev, cur) = b.scene_pair(i).unwrap();
        for a in &cur.agents {
            if let Some(p) = prev.agents.iter().find(|p| p.id == a.id) {
                assert_eq!(p.reaction, a.reaction, "scene {i} agent {}", a.id);
                shared_reactive += usize::from(a.reaction != Reaction::Replay);
            }
        }
    }
    assert!(shared_reactive > 0);
}

#[test]
fn highway_traffic_beside_and_behind_the_ego_reacts_to_it() {
    // Background vehicles the ego can get in front of (behind it in its lane or the next ones)
    // are reactive at highway speed too, and brake when the ego stops or changes lanes.
    let (mut scenes, mut reactive, mut reacted) = (0, 0, 0);
    for split in [Split::Navtest, Split::Navhard] {
        let b = Benchmark::new(split, 4 * Family::ALL.len(), 19);
        for s in b.scenes() {
            let s = SceneEval::new(s.unwrap()).unwrap();
            if !matches!(s.family, Family::Highway | Family::HighwayMerge) {
                continue;
            }
            scenes += 1;
            let lane_w = s.map.lanes[0].width;
            let plans = [
                plan(s.ego.speed, -6.0, |_| 0.0),
                plan(s.ego.speed, 0.0, move |t| lane_w * (t / 3.0).min(1.0)),
                plan(s.ego.speed, 0.0, move |t| -lane_w * (t / 3.0).min(1.0)),
            ];
            let mut any = vec![false; s.agents.len()];
            for p in &plans {
                let futures = s.agent_futures(p.poses()).unwrap();
                for (i, (a, f)) in s.agents.iter().zip(&futures).enumerate() {
                    if a.reaction == Reaction::Replay {
                        assert_eq!(*f, a.states);
                    } else {
                        any[i] |= *f != a.states;
                    }
                }
            }
            for (a, moved) in s.agents.iter().zip(any) {
                if let Reaction::Idm(p) = a.reaction {
                    assert_eq!(a.class, AgentClass::Vehicle);
                    assert!((p.lane_width - lane_w).abs() < 1e-9);
                    reactive += 1;
                    reacted += usize::from(moved);
                }
            }
        }
    }
    assert_eq!(scenes, 16);
    assert!(
        reactive >= 16,
        "{reactive} reactive agents in {scenes} highway scenes"
    );
    assert!(
        reacted * 3 >= reactive,
        "{reacted} of {reactive} reacted to a stop or a lane change"
    );
}
