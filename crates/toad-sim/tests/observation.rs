//! Observation layout version 2: row ranges and token types, lane segments, the drivable-area
//! boundary, route tokens, and the tracker's agent yaw rate and acceleration.

mod common;

use toad_sim::{
    AgentMotion, Benchmark, Family, Observation, Scene, SceneEval, Split, TOKEN_DIM, TOKENS,
    geometry::{Polyline, Vec2},
    observation::{
        AGENT_ROW, BOUNDARY_ROW, BOUNDARY_STEP, BOUNDARY_TOKENS, LANE_ROW, LANE_TOKENS, MAP_RANGE,
        MAX_AGENTS, OBSERVATION_LAYOUT_VERSION, PerceptionNoise, ROUTE_ROW, ROUTE_TOKENS,
        token_types,
    },
    scene::{
        AGENT_PAST_STEPS, AGENT_STEPS, Agent, AgentClass, AgentState, Area, AreaKind, Lane,
        LaneKind, Map, Reaction, SceneId,
    },
};

use common::{ego, plan, rect};

fn row(tokens: &[f32], i: usize) -> &[f32] {
    &tokens[i * TOKEN_DIM..(i + 1) * TOKEN_DIM]
}

/// `n` scenes of each family in each split.
fn scenes(n: usize, seed: u64) -> Vec<Scene> {
    let mut out = Vec::new();
    for split in [Split::Navtest, Split::Navhard] {
        let b = Benchmark::new(split, n * Family::ALL.len(), seed);
        out.extend(b.generate_all().unwrap());
    }
    out
}

fn drivable(s: &Scene, p: Vec2) -> bool {
    s.map.areas.iter().any(|a| a.polygon.contains(p))
}

/// The valid points of boundary token `i`.
fn boundary_points(tokens: &[f32], i: usize) -> Vec<Vec2> {
    let r = row(tokens, BOUNDARY_ROW + i);
    (0..r[15] as usize)
        .map(|k| Vec2::new(f64::from(r[1 + 2 * k]), f64::from(r[2 + 2 * k])))
        .collect()
}

#[test]
fn the_layout_has_the_contracted_rows_and_token_types() {
    assert_eq!(OBSERVATION_LAYOUT_VERSION, 2);
    assert_eq!(TOKEN_DIM, 16);
    assert_eq!(TOKENS, 199);
    assert_eq!(
        (MAX_AGENTS, LANE_TOKENS, BOUNDARY_TOKENS, ROUTE_TOKENS),
        (32, 96, 64, 6)
    );
    assert_eq!(
        (AGENT_ROW, LANE_ROW, BOUNDARY_ROW, ROUTE_ROW),
        (1, 33, 129, 193)
    );
    let types = token_types();
    let expected: Vec<u8> = [vec![0u8], vec![1; 32], vec![2; 96], vec![3; 64], vec![4; 6]].concat();
    assert_eq!(types.to_vec(), expected);

    // On generated scenes: present flags, the columns each type leaves unused, absent rows.
    for s in scenes(1, 11) {
        let o = Observation::perceive(&s, 3);
        let t = &o.tokens;
        assert_eq!(t.len(), TOKENS * TOKEN_DIM);
        assert!(t.iter().all(|v| v.is_finite()));
        assert_eq!(row(t, 0)[13..], [0.0; 3], "ego columns 13..16 are unused");
        let cmd = &row(t, 0)[4..8];
        assert_eq!(cmd.iter().sum::<f32>(), 1.0);
        assert_eq!(cmd[s.ego.command.index()], 1.0);
        let mut present = [0usize; 5];
        for i in 1..TOKENS {
            let r = row(t, i);
            if r[0] == 0.0 {
                assert!(r.iter().all(|v| *v == 0.0), "absent row {i} is all zero");
                continue;
            }
            assert_eq!(r[0], 1.0);
            present[types[i] as usize] += 1;
            match types[i] {
                1 => {
                    assert_eq!(r[9..13].iter().sum::<f32>(), 1.0, "one class");
                    assert_eq!(r[15], 0.0);
                    assert!((r[3].hypot(r[4]) - 1.0).abs() < 1e-5);
                }
                2 => {
                    assert!(r[1] == 0.0 || r[1] == 1.0);
                    assert!(r[3] > 0.0 && r[4] > 0.0, "width and limit");
                    assert!(r[15] >= -20.0 - 1e-3, "{}", r[15]);
                }
                3 => {
                    let n = r[15] as usize;
                    assert!((2..=7).contains(&n) && r[15] == n as f32);
                    for k in n..7 {
                        assert_eq!(r[1 + 2 * k..3 + 2 * k], r[2 * n - 1..2 * n + 1]);
                    }
                }
                _ => {}
            }
        }
        assert_eq!(present[1], o.agents.len().min(MAX_AGENTS));
        assert!(present[2] > 0 && present[3] > 0 && present[4] > 0);
        assert!(present[2] <= LANE_TOKENS && present[3] <= BOUNDARY_TOKENS);
        // Present rows of each type come first in their range (nearest first, then absent).
        for (lo, hi) in [
            (AGENT_ROW, LANE_ROW),
            (LANE_ROW, BOUNDARY_ROW),
            (BOUNDARY_ROW, ROUTE_ROW),
        ] {
            let flags: Vec<bool> = (lo..hi).map(|i| row(t, i)[0] == 1.0).collect();
            assert!(flags.windows(2).all(|w| w[0] || !w[1]), "{lo}..{hi}");
        }
    }
}

#[test]
fn boundary_tokens_have_the_drivable_area_on_their_left() {
    let (mut checked, mut scenes_seen) = (0, 0);
    for s in scenes(3, 5) {
        let o = Observation::perceive(&s, 1);
        scenes_seen += 1;
        let mut prev_d = 0.0;
        for i in 0..BOUNDARY_TOKENS {
            if row(&o.tokens, BOUNDARY_ROW + i)[0] == 0.0 {
                break;
            }
            let pts = boundary_points(&o.tokens, i);
            let d = pts
                .windows(2)
                .map(|w| {
                    toad_sim::geometry::point_segment_distance(Vec2::new(0.0, 0.0), w[0], w[1])
                })
                .fold(f64::INFINITY, f64::min);
            assert!(
                d <= MAP_RANGE + 1e-3 && d >= prev_d - 1e-3,
                "sorted by distance"
            );
            prev_d = d;
            for w in pts.windows(2) {
                let seg = w[1] - w[0];
                let len = seg.norm();
                assert!(len <= BOUNDARY_STEP + 1e-3, "{len} m between points");
                if len < 1e-3 {
                    continue;
                }
                let mid = (w[0] + w[1]) * 0.5;
                let left = seg.perp() * (0.5 / len);
                assert!(
                    drivable(&s, mid + left),
                    "{:?} {:?}: 0.5 m left of {w:?} is not drivable",
                    s.family,
                    s.id
                );
                assert!(
                    !drivable(&s, mid - left),
                    "{:?} {:?}: 0.5 m right of {w:?} is drivable",
                    s.family,
                    s.id
                );
                checked += 1;
            }
        }
    }
    assert_eq!(scenes_seen, 54);
    assert!(checked > 54 * 100, "{checked} segments checked");
}

#[test]
fn no_boundary_token_lies_on_an_edge_two_areas_share() {
    // A two-way road is two road blocks sharing the centre line; the outline must skip it.
    let mut shared_checked = 0;
    for s in scenes(2, 8)
        .into_iter()
        .filter(|s| s.family == Family::Oncoming)
    {
        assert_eq!(s.map.areas.len(), 2);
        let (a, b) = (
            s.map.areas[0].polygon.vertices(),
            s.map.areas[1].polygon.vertices(),
        );
        // The edges of one strip whose end points are both vertices of the other.
        let is_b = |p: Vec2| b.iter().any(|q| (p - *q).norm() < 1e-9);
        let shared: Vec<(Vec2, Vec2)> = (0..a.len())
            .map(|i| (a[i], a[(i + 1) % a.len()]))
            .filter(|(p, q)| is_b(*p) && is_b(*q))
            .collect();
        assert!(!shared.is_empty(), "the strips share their common edge");
        let o = Observation::perceive(&s, 2);
        for i in 0..BOUNDARY_TOKENS {
            if row(&o.tokens, BOUNDARY_ROW + i)[0] == 0.0 {
                break;
            }
            for w in boundary_points(&o.tokens, i).windows(2) {
                let mid = (w[0] + w[1]) * 0.5;
                let on_shared = shared
                    .iter()
                    .any(|(p, q)| toad_sim::geometry::point_segment_distance(mid, *p, *q) < 0.05);
                assert!(
                    !on_shared,
                    "{:?}: boundary segment {w:?} on the centre line",
                    s.id
                );
                shared_checked += 1;
            }
        }
    }
    assert!(shared_checked > 100);
    // And on a hand-built map: two strips and a square half covering their end.
    let map = Map {
        lanes: Vec::new(),
        areas: [
            rect(-50.0, -2.0, 50.0, 2.0),
            rect(-50.0, 2.0, 50.0, 6.0),
            rect(40.0, -10.0, 60.0, 4.0),
        ]
        .into_iter()
        .map(|polygon| Area {
            kind: AreaKind::Roadblock,
            polygon,
        })
        .collect(),
    };
    let runs = map.drivable_boundary(200.0);
    for r in &runs {
        for w in r.windows(2) {
            let mid = (w[0] + w[1]) * 0.5;
            assert!(
                !((mid.y - 2.0).abs() < 1e-6 && mid.x > -50.0 && mid.x < 50.0),
                "{w:?} on the shared line y = 2"
            );
            assert!(
                !((mid.x - 40.0).abs() < 1e-6 && mid.y > -2.0 && mid.y < 4.0),
                "{w:?} on the covered part of the square's west edge"
            );
        }
    }
}

/// Route arc length (relative to the ego) reached by the lane segments lying on the route.
fn route_reach(s: &Scene, o: &Observation) -> f64 {
    let s_ego = s.route.project(Vec2::new(0.0, 0.0)).s;
    let mut reach = f64::NEG_INFINITY;
    for i in 0..LANE_TOKENS {
        let r = row(&o.tokens, LANE_ROW + i);
        if r[0] == 0.0 {
            break;
        }
        let pts: Vec<Vec2> = (0..5)
            .map(|k| Vec2::new(f64::from(r[5 + 2 * k]), f64::from(r[6 + 2 * k])))
            .collect();
        if r[1] == 1.0 && pts.iter().all(|p| s.route.project(*p).distance < 0.3) {
            reach = reach.max(s.route.project(pts[4]).s - s_ego);
        }
    }
    reach
}

#[test]
fn lane_segments_on_the_ego_route_reach_145_m_ahead_on_highways() {
    let mut highways = 0;
    for s in scenes(3, 21) {
        let o = Observation::perceive(&s, 4);
        if matches!(s.family, Family::Highway | Family::HighwayMerge) {
            highways += 1;
            let reach = route_reach(&s, &o);
            assert!(reach >= 145.0, "{:?} {:?}: {reach} m", s.family, s.id);
        }
        // Each segment: 5 points 5 m apart along its lane (or fewer past the lane's end), and
        // column 15 the first point's arc length relative to the ego's projection.
        for i in 0..LANE_TOKENS {
            let r = row(&o.tokens, LANE_ROW + i);
            if r[0] == 0.0 {
                break;
            }
            let pts: Vec<Vec2> = (0..5)
                .map(|k| Vec2::new(f64::from(r[5 + 2 * k]), f64::from(r[6 + 2 * k])))
                .collect();
            let lane = s
                .map
                .lanes
                .iter()
                .find(|l| {
                    let c = &l.centerline;
                    let s0 = c.project(Vec2::new(0.0, 0.0)).s;
                    let (p, _) = c.sample(s0 + f64::from(r[15]));
                    (p - pts[0]).norm() < 1e-3 && pts.iter().all(|q| c.project(*q).distance < 1e-3)
                })
                .unwrap_or_else(|| panic!("{:?}: segment {i} lies on no lane", s.id));
            let c = &lane.centerline;
            for w in pts.windows(2) {
                let d = c.project(w[1]).s - c.project(w[0]).s;
                let at_end = c.project(w[1]).s > c.length() - 5.0;
                assert!(
                    (d - 5.0).abs() < 1e-3 || at_end,
                    "{d} m apart along the lane"
                );
            }
        }
    }
    assert_eq!(highways, 12);
}

#[test]
fn route_tokens_cover_minus_10_to_170_m_and_share_end_points() {
    for s in scenes(1, 17) {
        let o = Observation::perceive(&s, 0);
        let s_ego = s.route.project(Vec2::new(0.0, 0.0)).s;
        let len = s.route.length();
        for j in 0..ROUTE_TOKENS {
            let r = row(&o.tokens, ROUTE_ROW + j);
            let a = s_ego - 10.0 + 30.0 * j as f64;
            if a >= len || a + 30.0 <= 0.0 {
                assert_eq!(r[0], 0.0);
                continue;
            }
            assert_eq!(r[0], 1.0);
            for k in 0..7 {
                let (p, _) = s.route.sample((a + 5.0 * k as f64).clamp(0.0, len));
                let q = Vec2::new(f64::from(r[1 + 2 * k]), f64::from(r[2 + 2 * k]));
                assert!((p - q).norm() < 1e-3, "{:?} token {j} point {k}", s.id);
            }
            if j + 1 < ROUTE_TOKENS && row(&o.tokens, ROUTE_ROW + j + 1)[0] == 1.0 {
                assert_eq!(r[13..15], row(&o.tokens, ROUTE_ROW + j + 1)[1..3]);
            }
        }
        // The ego is on its route, 10 m after the first point.
        let first = row(&o.tokens, ROUTE_ROW);
        if s_ego >= 10.0 {
            let p = Vec2::new(f64::from(first[5]), f64::from(first[6]));
            assert!(p.norm() < 1e-3, "{:?}: point 2 of token 0 is the ego", s.id);
        }
    }
}

/// A scene on a straight road with one agent whose whole track (past and future) is given by
/// `track(t)` at t = −0.5 … 5 s, and no perception noise.
fn scene_with(track: impl Fn(f64) -> AgentState) -> Scene {
    let route = Polyline::new(vec![Vec2::new(-100.0, 0.0), Vec2::new(300.0, 0.0)]).unwrap();
    let lane = Lane {
        id: 1,
        kind: LaneKind::Lane,
        centerline: route.clone(),
        width: 3.5,
        on_route: true,
        speed_limit: 15.0,
        polygon: route.buffer(3.5).unwrap(),
    };
    let at = |k: i64| track(k as f64 * 0.1);
    let agent = Agent {
        id: 1,
        class: AgentClass::Vehicle,
        length: 4.5,
        width: 2.0,
        states: (0..AGENT_STEPS as i64).map(at).collect(),
        reaction: Reaction::Replay,
        past: (-(AGENT_PAST_STEPS as i64)..0).map(at).collect(),
    };
    Scene::new(
        SceneId {
            split: Split::Navtest,
            index: 0,
            seed: 1,
        },
        Family::FreeRoad,
        ego(10.0, 0.0),
        Map {
            lanes: vec![lane],
            areas: vec![Area {
                kind: AreaKind::Roadblock,
                polygon: rect(-100.0, -30.0, 300.0, 30.0),
            }],
        },
        vec![agent],
        route,
        plan(10.0, 0.0, |_| 0.0),
        0.0,
    )
    .unwrap()
}

#[test]
fn noise_free_perception_tracks_braking_and_turning() {
    // Braking at 5 m/s² throughout (from 20 m/s at t = −0.5 s), 30 m ahead.
    let braking = scene_with(|t| {
        let t0 = t + 0.5;
        let v = (20.0 - 5.0 * t0).max(0.0);
        AgentState {
            x: 30.0 + 20.0 * t0 - 2.5 * t0 * t0,
            y: 0.0,
            heading: 0.0,
            speed: v,
        }
    });
    let o = Observation::perceive_with(&braking, 7, &PerceptionNoise::NONE);
    assert_eq!(o.agents.len(), 1);
    let r = row(&o.tokens, AGENT_ROW);
    assert!(
        (o.agents[0].accel + 5.0).abs() < 1e-9,
        "{}",
        o.agents[0].accel
    );
    assert!((f64::from(r[14]) + 5.0).abs() < 1e-5);
    assert!(r[13].abs() < 1e-6, "no turning");
    assert_eq!(r[1], 30.0 + 20.0 * 0.5 - 2.5 * 0.25);
    // Turning at 0.3 rad/s on a circle of radius 25 m at 7.5 m/s, the heading crossing ±π at
    // t = −0.2 s.
    let w = 0.3;
    let turning = scene_with(|t| {
        let h = std::f64::consts::PI + 0.06 + w * t;
        AgentState {
            x: 20.0 + 25.0 * h.sin(),
            y: 10.0 - 25.0 * h.cos(),
            heading: toad_kin::wrap_angle(h),
            speed: 7.5,
        }
    });
    let o = Observation::perceive_with(&turning, 7, &PerceptionNoise::NONE);
    assert!(
        (o.agents[0].yaw_rate - w).abs() < 1e-9,
        "{}",
        o.agents[0].yaw_rate
    );
    assert!(o.agents[0].accel.abs() < 1e-9);
    assert!((f64::from(row(&o.tokens, AGENT_ROW)[13]) - w).abs() < 1e-5);
    // Without a past, both are 0.
    let mut unknown = turning.clone();
    unknown.agents[0].past.clear();
    let o = Observation::perceive_with(&unknown, 7, &PerceptionNoise::NONE);
    assert_eq!((o.agents[0].yaw_rate, o.agents[0].accel), (0.0, 0.0));
    // With noise the estimate scatters around the truth with the configured std (σ · scale).
    let mut noisy = braking.clone();
    noisy.perception_noise = 2.0;
    let accels: Vec<f64> = (0..400)
        .map(|seed| Observation::perceive(&noisy, seed).agents)
        .filter_map(|a| a.first().map(|a| a.accel))
        .collect();
    let mean = accels.iter().sum::<f64>() / accels.len() as f64;
    let sd = (accels.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / accels.len() as f64).sqrt();
    let expected = 2.0 * PerceptionNoise::default().accel;
    assert!((mean + 5.0).abs() < 0.1, "{mean}");
    assert!((sd / expected - 1.0).abs() < 0.15, "{sd} vs {expected}");
    // The future never enters: moving it changes nothing; the past does.
    let mut future = noisy.clone();
    for st in &mut future.agents[0].states[1..] {
        st.speed += 3.0;
    }
    assert_eq!(
        Observation::perceive(&future, 3).tokens,
        Observation::perceive(&noisy, 3).tokens
    );
    let mut past = noisy.clone();
    past.agents[0].past[0].speed += 1.0;
    assert_ne!(
        Observation::perceive(&past, 3).tokens,
        Observation::perceive(&noisy, 3).tokens
    );
}

#[test]
fn both_frames_of_generated_scene_pairs_carry_a_half_second_past() {
    for split in [Split::Navtest, Split::Navhard] {
        let b = Benchmark::new(split, Family::ALL.len(), 44);
        for i in 0..Family::ALL.len() {
            let (prev, cur) = b.scene_pair(i).unwrap();
            for s in [&prev, &cur] {
                for a in &s.agents {
                    assert_eq!(a.past.len(), AGENT_PAST_STEPS, "{:?}", s.id);
                    // The last past state is 0.1 s before the current one.
                    let (p, c) = (a.past[AGENT_PAST_STEPS - 1], a.states[0]);
                    let step = (c.x - p.x).hypot(c.y - p.y);
                    assert!(
                        (step - 0.05 * (p.speed + c.speed)).abs() < 0.05 + 0.02 * c.speed,
                        "{:?} agent {}: {step} m in 0.1 s at {} m/s",
                        s.id,
                        a.id,
                        c.speed
                    );
                }
            }
            // The current frame's past is the previous frame's first five states, moved by the
            // ego's motion: distances between agents agree.
            if cur.agents.len() >= 2 {
                let (a, b) = (&cur.agents[0], &cur.agents[1]);
                let (pa, pb) = (&prev.agents[0], &prev.agents[1]);
                for k in 0..AGENT_PAST_STEPS {
                    let d_cur = (a.past[k].x - b.past[k].x).hypot(a.past[k].y - b.past[k].y);
                    let d_prev =
                        (pa.states[k].x - pb.states[k].x).hypot(pa.states[k].y - pb.states[k].y);
                    assert!((d_cur - d_prev).abs() < 1e-9);
                }
            }
        }
    }
}

#[test]
fn the_predicted_scene_has_the_perceived_agents_moving_by_the_motion_model() {
    for scene in scenes(1, 17).into_iter().take(8) {
        let scene = SceneEval::new(scene).unwrap();
        let seen = scene.perceive(3);
        for motion in AgentMotion::ALL {
            let predicted = scene.predicted(&seen, motion).unwrap();
            assert_eq!(predicted.agents.len(), seen.agents.len());
            assert_eq!(predicted.map, scene.map);
            assert_eq!(predicted.ego, scene.ego);
            for (agent, seen) in predicted.agents.iter().zip(&seen.agents) {
                assert_eq!(agent.reaction, Reaction::Replay);
                assert_eq!((agent.length, agent.width), (seen.length, seen.width));
                let s0 = agent.states[0];
                assert_eq!((s0.x, s0.y), (seen.center.x, seen.center.y));
                let last = agent.states[AGENT_STEPS - 1];
                let t = (AGENT_STEPS - 1) as f64 * toad_sim::scene::SCENE_DT;
                match motion {
                    AgentMotion::ConstantVelocity => {
                        let d = seen.speed.max(0.0) * t;
                        let moved = ((last.x - s0.x).powi(2) + (last.y - s0.y).powi(2)).sqrt();
                        assert!((moved - d).abs() < 1e-9 * (1.0 + d), "{moved} vs {d}");
                        assert_eq!(last.heading, toad_kin::wrap_angle(seen.heading));
                    }
                    AgentMotion::ConstantTurnAccel => {
                        let turn = toad_kin::wrap_angle(last.heading - seen.heading);
                        let expected = toad_kin::wrap_angle(seen.yaw_rate * t);
                        assert!((turn - expected).abs() < 1e-9);
                        assert!(agent.states.iter().all(|s| s.speed >= 0.0));
                        // The speed follows the held acceleration until it would turn negative.
                        let v_end = (seen.speed.max(0.0) + seen.accel * t).max(0.0);
                        if seen.accel >= 0.0 {
                            assert!((last.speed - v_end).abs() < 1e-9);
                        }
                    }
                }
            }
        }
    }
}
