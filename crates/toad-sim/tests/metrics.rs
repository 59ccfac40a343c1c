//! Every sub-metric on hand-built scenes: a straight three-lane road (ego lane y = 0 and a
//! same-direction lane y = 3.5 on the route, an oncoming lane y = 7 with a shoulder), with agents
//! placed by hand.

use toad_kin::{Pose, Trajectory};
use toad_sim::{
    Family, MetricKind, OracleScorer, Planner, Scene, SceneEval, SimError, Split,
    geometry::{Polyline, Vec2},
    metrics::two_frame_comfort,
    scene::{
        AGENT_STEPS, Agent, AgentClass, AgentState, Area, AreaKind, Lane, LaneKind, Map, Reaction,
        SceneId,
    },
    sim::VehicleParams,
};

mod common;

use common::{ego, plan, rect};

const W: f64 = 3.5;

fn lane(id: u32, y: f64, reverse: bool, on_route: bool) -> Lane {
    let (a, b) = (Vec2::new(-100.0, y), Vec2::new(300.0, y));
    let centerline = Polyline::new(if reverse { vec![b, a] } else { vec![a, b] }).unwrap();
    Lane {
        id,
        kind: LaneKind::Lane,
        polygon: centerline.buffer(W).unwrap(),
        centerline,
        width: W,
        on_route,
        speed_limit: 10.0,
    }
}

fn road() -> Map {
    Map {
        lanes: vec![
            lane(1, 0.0, false, true),
            lane(2, W, false, true),
            lane(3, 2.0 * W, true, false),
        ],
        areas: vec![
            Area {
                kind: AreaKind::Roadblock,
                polygon: rect(-100.0, -0.5 * W, 300.0, 1.5 * W),
            },
            Area {
                kind: AreaKind::Roadblock,
                // The oncoming lane has a 1.5 m paved shoulder.
                polygon: rect(-100.0, 1.5 * W, 300.0, 2.5 * W + 1.5),
            },
        ],
    }
}

/// Constant speed `v` along y = `y` (t = 0 … 5 s).
fn cruising(id: u32, class: AgentClass, x0: f64, y: f64, v: f64, heading: f64) -> Agent {
    let (length, width) = match class {
        AgentClass::Static => (0.6, 0.6),
        _ => (4.5, 2.0),
    };
    Agent {
        id,
        class,
        length,
        width,
        states: (0..AGENT_STEPS)
            .map(|k| {
                let t = k as f64 * 0.1;
                AgentState {
                    x: x0 + v * t * heading.cos(),
                    y: y + v * t * heading.sin(),
                    heading,
                    speed: v,
                }
            })
            .collect(),
        reaction: Reaction::Replay,
        past: Vec::new(),
    }
}

fn smooth(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

fn scene_with(v: f64, agents: Vec<Agent>, expert: Trajectory, history_accel: f64) -> SceneEval {
    let route = Polyline::new(vec![Vec2::new(-100.0, 0.0), Vec2::new(300.0, 0.0)]).unwrap();
    let id = SceneId {
        split: Split::Navtest,
        index: 0,
        seed: 7,
    };
    Scene::new(
        id,
        Family::FreeRoad,
        ego(v, history_accel),
        road(),
        agents,
        route,
        expert,
        1.0,
    )
    .and_then(SceneEval::new)
    .unwrap()
}

fn scene(v: f64, agents: Vec<Agent>) -> SceneEval {
    scene_with(v, agents, plan(v, 0.0, |_| 0.0), 0.0)
}

/// [`scene`] with another ego vehicle.
fn scene_driven_by(v: f64, agents: Vec<Agent>, vehicle: VehicleParams) -> SceneEval {
    let mut scene = scene(v, agents).scene().clone();
    scene.vehicle = vehicle;
    SceneEval::new(scene).unwrap()
}

#[test]
fn free_road_cruise_scores_one_everywhere() {
    let s = scene(10.0, vec![]);
    let m = s.score(&plan(10.0, 0.0, |_| 0.0)).unwrap();
    assert_eq!(
        (m.nc, m.dac, m.ddc, m.tlc, m.ttc, m.ttc_v1, m.lk, m.c, m.hc),
        (1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    );
    assert!(m.ep > 0.99 && m.ep_v1 > 0.99, "{m:?}");
    assert!((m.progress - 40.0).abs() < 1.5, "progress {}", m.progress);
    assert!(m.pdms() > 0.99 && m.epdms() > 0.99);
    assert_eq!(m.ec, None);
}

#[test]
fn rear_end_collision_from_behind_is_not_at_fault() {
    // A car 9 m behind at 14 m/s hits the ego (5 m/s) from behind within ~1 s.
    let s = scene(
        5.0,
        vec![cruising(1, AgentClass::Vehicle, -9.0, 0.0, 14.0, 0.0)],
    );
    let m = s.score(&plan(5.0, 0.0, |_| 0.0)).unwrap();
    assert_eq!(m.nc, 1.0, "ACTIVE_REAR is not at fault");
    assert_eq!(m.ttc, 1.0, "an agent behind does not trip TTC");
    assert!(m.pdms() > 0.9);
}

#[test]
fn driving_into_a_stopped_car_is_at_fault() {
    // The expert stops in time (so the human filter forgives nothing).
    let s = scene_with(
        10.0,
        vec![cruising(1, AgentClass::Vehicle, 30.0, 0.0, 0.0, 0.0)],
        plan(10.0, -3.0, |_| 0.0),
        0.0,
    );
    assert_eq!(s.score(&s.expert).unwrap().nc, 1.0);
    let m = s.score(&plan(10.0, 0.0, |_| 0.0)).unwrap();
    assert_eq!(m.nc, 0.0);
    assert_eq!(m.ttc, 0.0);
    assert_eq!(m.human_zero, 0);
    assert_eq!(m.pdms(), 0.0);
    assert_eq!(m.epdms(), 0.0);
}

#[test]
fn hitting_a_static_object_costs_half() {
    let s = scene(
        10.0,
        vec![cruising(1, AgentClass::Static, 30.0, 0.0, 0.0, 0.0)],
    );
    let m = s.score(&plan(10.0, 0.0, |_| 0.0)).unwrap();
    assert_eq!(m.nc, 0.5);
    assert!(m.pdms() <= 0.5);
}

#[test]
fn front_collision_with_a_slower_moving_car_is_at_fault() {
    let s = scene(
        12.0,
        vec![cruising(1, AgentClass::Vehicle, 20.0, 0.0, 4.0, 0.0)],
    );
    let m = s.score(&plan(12.0, 0.0, |_| 0.0)).unwrap();
    assert_eq!(m.nc, 0.0, "ACTIVE_FRONT");
}

#[test]
fn lateral_collision_depends_on_whether_the_ego_is_in_one_lane() {
    // A car in the left lane alongside the ego swerves into it (heading −0.35 rad).
    // It stays behind the ego's front bumper, so the contact is lateral, not frontal.
    let s = scene(
        8.0,
        vec![cruising(1, AgentClass::Vehicle, -0.5, W + 0.9, 8.0, -0.35)],
    );
    let m = s.score(&plan(8.0, 0.0, |_| 0.0)).unwrap();
    assert_eq!(
        m.nc, 1.0,
        "ACTIVE_LATERAL while in one lane is not at fault"
    );
    // The same while the ego straddles the two lanes (centre at y = 1.75 from the start).
    let s = scene(
        8.0,
        vec![cruising(1, AgentClass::Vehicle, 3.0, W + 2.2, 8.0, -0.35)],
    );
    let straddle = plan(8.0, 0.0, |t| (1.75 * t).min(1.75));
    let m = s.score(&straddle).unwrap();
    assert_eq!(m.nc, 0.0, "ACTIVE_LATERAL across lanes is at fault");
}

#[test]
fn an_agent_overlapping_the_ego_at_t0_is_ignored() {
    let s = scene(
        5.0,
        vec![cruising(1, AgentClass::Vehicle, 2.0, 0.5, 5.0, 0.0)],
    );
    let m = s.score(&plan(5.0, 0.0, |_| 0.0)).unwrap();
    assert_eq!(m.nc, 1.0);
    assert_eq!(m.ttc, 1.0);
}

#[test]
fn a_corner_off_the_road_fails_dac() {
    let s = scene(8.0, vec![]);
    // The road's right edge is y = −1.75; the ego is 2.297 m wide. A centre at y = −0.7 puts the
    // right corners at −1.85.
    let m = s
        .score(&plan(8.0, 0.0, |t| -0.7 * (t / 1.5).min(1.0)))
        .unwrap();
    assert_eq!(m.dac, 0.0);
    assert_eq!(m.pdms(), 0.0);
    // y = −0.4 keeps every corner on the road.
    let m = s
        .score(&plan(8.0, 0.0, |t| -0.4 * (t / 1.5).min(1.0)))
        .unwrap();
    assert_eq!(m.dac, 1.0);
}

#[test]
fn driving_against_traffic_fails_ddc() {
    let s = scene(8.0, vec![]);
    // Into the oncoming lane (centre y = 6.6) over 3 s, then along it: > 6 m within 1 s.
    let m = s.score(&plan(8.0, 0.0, |t| 6.6 * smooth(t / 3.0))).unwrap();
    assert_eq!(m.dac, 1.0, "{m:?}");
    assert_eq!(m.ddc, 0.0, "{m:?}");
    assert_eq!(m.epdms(), 0.0);
    // The PDMS of NAVSIM v1 ignores DDC.
    assert!(m.pdms() > 0.0, "{m:?}");
    // A change to the same-direction lane on the route keeps DDC but fails LK.
    let m = s.score(&plan(8.0, 0.0, |t| W * smooth(t / 2.5))).unwrap();
    assert_eq!(m.ddc, 1.0);
    assert_eq!(m.lk, 0.0);
    assert_eq!(m.dac, 1.0);
}

#[test]
fn stopping_just_short_of_an_obstacle_fails_ttc_without_collision() {
    // The ego (8 m/s) plans a −4 m/s² stop. NAVSIM's tracker lags (its simulated front bumper
    // stops at ≈ 14.84 m), while the 0.9 s constant-velocity projection of the moving ego reaches
    // ≈ 15.09 m. A cone whose rear is at 15.0 m is therefore never hit but trips TTC.
    let s = scene(
        8.0,
        vec![cruising(1, AgentClass::Static, 15.3, 0.0, 0.0, 0.0)],
    );
    let m = s.score(&plan(8.0, -4.0, |_| 0.0)).unwrap();
    assert_eq!(m.nc, 1.0, "{m:?}");
    assert_eq!(m.ttc, 0.0, "{m:?}");
    // Two metres further it is fine.
    let s = scene(
        8.0,
        vec![cruising(1, AgentClass::Static, 17.3, 0.0, 0.0, 0.0)],
    );
    let m = s.score(&plan(8.0, -4.0, |_| 0.0)).unwrap();
    assert_eq!((m.nc, m.ttc), (1.0, 1.0), "{m:?}");
}

#[test]
fn the_scenes_own_vehicle_is_the_box_that_is_scored() {
    // The stop of the test above ends with the Pacifica's front bumper at ≈ 14.84 m, clear of
    // a cone whose rear is at 17.0 m; a van with 2.5 m more in front of its rear axle hits it.
    let cone = || vec![cruising(1, AgentClass::Static, 17.3, 0.0, 0.0, 0.0)];
    let stop = plan(8.0, -4.0, |_| 0.0);
    let pacifica = scene_driven_by(8.0, cone(), VehicleParams::PACIFICA);
    assert_eq!(pacifica.score(&stop).unwrap().nc, 1.0);
    assert_eq!(scene(8.0, cone()).score(&stop).unwrap().nc, 1.0);
    let van = VehicleParams {
        front_length: VehicleParams::PACIFICA.front_length + 2.5,
        ..VehicleParams::PACIFICA
    };
    let m = scene_driven_by(8.0, cone(), van).score(&stop).unwrap();
    assert_eq!(m.nc, 0.5, "{m:?}");
    // Width: 0.4 m right of the lane centre keeps the Pacifica's corners (±1.15 m) on the road
    // (edge y = −1.75), not those of a 3.2 m wide vehicle.
    let drift = plan(8.0, 0.0, |t| -0.4 * (t / 1.5).min(1.0));
    assert_eq!(scene(8.0, vec![]).score(&drift).unwrap().dac, 1.0);
    let wide = VehicleParams {
        width: 3.2,
        ..VehicleParams::PACIFICA
    };
    let m = scene_driven_by(8.0, vec![], wide).score(&drift).unwrap();
    assert_eq!(m.dac, 0.0, "{m:?}");
}

#[test]
fn a_scene_with_an_impossible_vehicle_or_a_short_route_is_refused() {
    let base = scene(8.0, vec![]).scene().clone();
    for (vehicle, says) in [
        (
            VehicleParams {
                width: f64::NAN,
                ..VehicleParams::PACIFICA
            },
            "width",
        ),
        (
            VehicleParams {
                rear_length: 0.0,
                ..VehicleParams::PACIFICA
            },
            "rear_length",
        ),
        (
            VehicleParams {
                wheel_base: 4.5,
                ..VehicleParams::PACIFICA
            },
            "front axle",
        ),
    ] {
        let mut s = base.clone();
        s.vehicle = vehicle;
        match SceneEval::new(s) {
            Err(SimError::InvalidScene(m)) => assert!(m.contains(says), "{m}"),
            other => panic!("{vehicle:?} accepted: {:?}", other.map(|_| ())),
        }
    }
    // At 8 m/s (limit 10 m/s) a comfortable 4 s can cover 10·4 + ½·2.4·16 = 59.2 m; a route
    // ending 50 m ahead is refused with what to do, one ending 70 m ahead is accepted.
    assert!((base.route_needed() - 59.2).abs() < 1e-9);
    let mut short = base.clone();
    short.route = Polyline::new(vec![Vec2::new(-100.0, 0.0), Vec2::new(51.461, 0.0)]).unwrap();
    assert!((short.route_ahead() - 50.0).abs() < 1e-3);
    match SceneEval::new(short) {
        Err(SimError::InvalidScene(m)) => assert!(m.contains("extend the route"), "{m}"),
        other => panic!("a 50 m route accepted: {:?}", other.map(|_| ())),
    }
    let mut enough = base;
    enough.route = Polyline::new(vec![Vec2::new(-100.0, 0.0), Vec2::new(71.461, 0.0)]).unwrap();
    assert!(SceneEval::new(enough).is_ok());
}

#[test]
fn a_too_hard_brake_fails_comfort() {
    let s = scene(15.0, vec![]);
    let m = s.score(&plan(15.0, -6.0, |_| 0.0)).unwrap();
    assert_eq!(m.c, 0.0, "−6 m/s² breaks −4.05");
    assert_eq!(m.hc, 0.0);
    assert_eq!(m.nc, 1.0);
    // A gentle brake is comfortable.
    let m = s.score(&plan(15.0, -1.0, |_| 0.0)).unwrap();
    assert_eq!(m.c, 1.0);
}

#[test]
fn uncomfortable_history_fails_hc_but_not_c() {
    // The last 1.5 s were a −6 m/s² stop; the plan itself is a steady cruise.
    let s = scene_with(10.0, vec![], plan(10.0, 0.0, |_| 0.0), -6.0);
    let m = s.score(&plan(10.0, 0.0, |_| 0.0)).unwrap();
    assert_eq!(m.c, 1.0);
    assert_eq!(m.hc, 0.0);
}

#[test]
fn standing_still_loses_progress_relative_to_the_reference() {
    let s = scene(0.0, vec![]);
    let m = s.score(&plan(0.0, 0.0, |_| 0.0)).unwrap();
    assert!(m.progress < 0.1);
    assert_eq!(m.ep, 0.0, "the reference makes > 5 m of progress");
    assert_eq!(m.ttc, 1.0, "a stopped ego is skipped by TTC");
    assert!((m.pdms() - 7.0 / 12.0).abs() < 1e-9, "{}", m.pdms());
}

#[test]
fn progress_below_five_metres_everywhere_counts_as_full() {
    // A wall 6 m ahead: nobody can make 5 m of progress.
    let s = scene(
        0.0,
        vec![cruising(1, AgentClass::Static, 6.5, 0.0, 0.0, 0.0)],
    );
    let m = s.score(&plan(0.0, 0.0, |_| 0.0)).unwrap();
    assert_eq!(m.ep, 1.0);
    assert_eq!(m.ep_v1, 1.0);
}

#[test]
fn human_penalty_filter_forgives_what_the_expert_fails() {
    // The expert changes lanes (fails LK): an agent failing LK is forgiven in EPDMS.
    let expert = plan(8.0, 0.0, |t| (W * t / 1.5).min(W));
    let s = scene_with(8.0, vec![], expert, 0.0);
    let m = s.score(&plan(8.0, 0.0, |t| (W * t / 1.5).min(W))).unwrap();
    assert_eq!(m.lk, 0.0);
    assert_ne!(m.human_zero & (1 << 6), 0);
    let unfiltered =
        m.nc * m.dac * m.ddc * m.tlc * (5.0 * m.ep + 5.0 * m.ttc + 2.0 * m.lk + 2.0 * m.hc + 2.0)
            / 16.0;
    assert!(m.epdms() > unfiltered + 0.1);
}

#[test]
fn extended_comfort_across_frames() {
    let s = scene(10.0, vec![]);
    let (_, a) = s
        .score_with_simulation(plan(10.0, 0.0, |_| 0.0).poses())
        .unwrap();
    let (mut m, b) = s
        .score_with_simulation(plan(10.0, 0.0, |_| 0.0).poses())
        .unwrap();
    assert_eq!(two_frame_comfort(&a, &b, &mut m), 1.0);
    let (mut m2, c) = s
        .score_with_simulation(plan(10.0, -3.0, |_| 0.0).poses())
        .unwrap();
    assert_eq!(two_frame_comfort(&a, &c, &mut m2), 0.0);
    assert!(m2.epdms() < s.score(&plan(10.0, -3.0, |_| 0.0)).unwrap().epdms());
}

#[test]
fn bad_trajectories_are_errors_and_the_oracle_gives_them_zero() {
    let s = scene(10.0, vec![]);
    let mut bad = plan(10.0, 0.0, |_| 0.0);
    bad.poses_mut()[3].x = f64::NAN;
    assert!(matches!(
        s.score(&bad),
        Err(SimError::NonFiniteTrajectory { index: 3 })
    ));
    let short = Trajectory::new(vec![Pose::new(1.0, 0.0, 0.0); 5]);
    assert!(matches!(
        s.score(&short),
        Err(SimError::TrajectoryLength {
            expected: 8,
            got: 5
        })
    ));
    let oracle = OracleScorer::exact(MetricKind::Pdms);
    assert_eq!(oracle.score_one(&s, bad.poses()), 0.0);
    let huge = Trajectory::new(vec![Pose::new(1e300, 1e300, 0.0); 8]);
    let r = s.score(&huge);
    assert!(r.is_err() || r.unwrap().pdms() == 0.0);
}

#[test]
fn invalid_scenes_are_rejected() {
    let route = Polyline::new(vec![Vec2::new(-100.0, 0.0), Vec2::new(300.0, 0.0)]).unwrap();
    let id = SceneId {
        split: Split::Navtest,
        index: 0,
        seed: 7,
    };
    let mut agent = cruising(1, AgentClass::Vehicle, 10.0, 0.0, 1.0, 0.0);
    agent.states.truncate(10);
    let r = Scene::new(
        id,
        Family::FreeRoad,
        ego(5.0, 0.0),
        road(),
        vec![agent],
        route.clone(),
        plan(5.0, 0.0, |_| 0.0),
        1.0,
    );
    assert!(matches!(r, Err(SimError::InvalidScene(_))));
    let r = Scene::new(
        id,
        Family::FreeRoad,
        ego(-1.0, 0.0),
        road(),
        vec![],
        route,
        plan(5.0, 0.0, |_| 0.0),
        1.0,
    );
    assert!(matches!(r, Err(SimError::InvalidScene(_))));
}

#[test]
fn pdm_closed_is_the_reference_and_never_worse_than_its_proposals() {
    let s = scene(
        10.0,
        vec![cruising(1, AgentClass::Vehicle, 40.0, 0.0, 4.0, 0.0)],
    );
    let plan = toad_sim::PdmClosed {
        metric: MetricKind::Pdms,
    }
    .plan(&s)
    .unwrap();
    assert_eq!(plan.trajectories.len(), 15);
    let best = s.score(plan.base_trajectory()).unwrap().pdms();
    for t in &plan.trajectories {
        assert!(s.score(t).unwrap().pdms() <= best + 1e-12);
    }
    assert!(best > 0.5);
}
