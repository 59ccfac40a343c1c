//! The closed loop: episodes extend the benchmark's scenes, runs are deterministic, the world
//! answers the ego, episodes end where HUGSIM's do, and the scores follow HUGSIM's definitions.

use toad_kin::{Pose, Trajectory};
use toad_sim::closed_loop::hugsim::{drivable_fraction, score_frame};
use toad_sim::closed_loop::{
    Driver, EpisodeEnd, FrameInput, FrameRecord, FrameScore, PlannerDriver, REPLAN_STEPS,
    run_episode, run_episodes,
};
use toad_sim::generate::{EPISODE_T0, generate_episode};
use toad_sim::scene::{AGENT_STEPS, Reaction};
use toad_sim::{Benchmark, Episodes, Family, MetricKind, PdmClosed, SimError, Split, Subset};

/// Plans `f(k)` for k = 1..=8 (0.5 s apart) in the frame.
struct Scripted<F: FnMut(&FrameInput, usize) -> Pose>(F);

impl<F: FnMut(&FrameInput, usize) -> Pose> Driver for Scripted<F> {
    fn name(&self) -> String {
        "scripted".into()
    }
    fn drive(&mut self, input: &FrameInput) -> Result<Trajectory, SimError> {
        Ok(Trajectory::new(
            (1..=8).map(|k| (self.0)(input, k)).collect(),
        ))
    }
}

fn standing() -> Scripted<impl FnMut(&FrameInput, usize) -> Pose> {
    Scripted(|_, _| Pose::new(0.0, 0.0, 0.0))
}

#[test]
fn an_episode_starts_as_the_benchmark_scene_it_extends() {
    for split in [Split::Navtest, Split::Navhard] {
        let episodes = Episodes::subset(split, Subset::Val, 9, 15.0);
        let bench = Benchmark::subset(split, Subset::Val, 9);
        for i in 0..9 {
            let episode = episodes.episode(i).unwrap();
            let scene = bench.scene(i).unwrap();
            assert_eq!(episode.family, scene.family);
            assert_eq!(episode.steps, 150);
            let frame = episode.frame(&episode.start()).unwrap();
            assert_eq!(frame.agents.len(), scene.agents.len(), "{split:?} {i}");
            assert!((frame.ego.speed - scene.ego.speed).abs() < 1e-12);
            // Every agent's 5 s future at t = 0 is the scene's (reactive ones ride their script
            // while nothing makes them brake), and its past too.
            for (a, b) in frame.agents.iter().zip(&scene.agents) {
                assert_eq!(a.id, b.id);
                assert_eq!(a.states.len(), AGENT_STEPS);
                for (s, t) in a
                    .states
                    .iter()
                    .zip(&b.states)
                    .chain(a.past.iter().zip(&b.past))
                {
                    let d = (s.x - t.x).hypot(s.y - t.y);
                    assert!(d < 1e-6, "{split:?} {i} agent {}: {d} m apart", a.id);
                    assert!((s.speed - t.speed).abs() < 1e-9);
                }
            }
            // The roads reach past what the episode can drive at 35 m/s.
            let reach = episode.route.length() - episode.route.project(Default::default()).s;
            assert!(reach > 35.0 * 15.0, "{split:?} {i}: route {reach} m ahead");
            assert!(episode.route_goal > 0.0 && episode.route_goal <= reach);
        }
    }
}

#[test]
fn durations_outside_15_to_30_s_are_refused() {
    for seconds in [5.0, 14.9, 30.1, f64::NAN] {
        let err = generate_episode(Split::Navtest, 0, 1, Some(Family::FreeRoad), seconds);
        assert!(
            matches!(err, Err(SimError::InvalidArgument(_))),
            "{seconds}"
        );
    }
}

#[test]
fn a_run_is_deterministic_and_the_same_on_any_thread_count() {
    let set = Episodes::subset(Split::Navhard, Subset::Val, 4, 15.0);
    let episodes: Vec<_> = (0..4).map(|i| set.episode(i).unwrap()).collect();
    let pdm = || {
        PlannerDriver(PdmClosed {
            metric: MetricKind::Pdms,
        })
    };
    let bits = |run: &toad_sim::closed_loop::EpisodeRun| {
        run.ego
            .iter()
            .flat_map(|s| [s.x.to_bits(), s.y.to_bits(), s.speed.to_bits()])
            .chain(run.agents.iter().flatten().map(|s| s.x.to_bits()))
            .collect::<Vec<u64>>()
    };
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| run_episodes(&episodes, pdm).unwrap())
            .iter()
            .map(bits)
            .collect::<Vec<_>>()
    };
    let one = on(1);
    assert_eq!(one, on(2));
    assert_eq!(
        one[0],
        bits(&run_episode(&episodes[0], &mut pdm()).unwrap())
    );
    // Different episodes drive differently (the check above is not comparing constants).
    assert_ne!(one[0], one[1]);
}

#[test]
fn a_follower_brakes_behind_a_standing_ego_and_falls_behind_its_script() {
    // The first validation episode with a reactive vehicle behind the ego in its lane.
    let mut found = false;
    'search: for split in [Split::Navhard, Split::Navtest] {
        let episodes = Episodes::subset(split, Subset::Val, 36, 15.0);
        for i in 0..36 {
            let episode = episodes.episode(i).unwrap();
            let Some(k) = episode.agents.iter().position(|a| {
                let s = a.states[EPISODE_T0];
                matches!(a.reaction, Reaction::Idm(_))
                    && s.x < -3.0
                    && s.x > -40.0
                    && s.y.abs() < 1.0
                    && s.heading.cos() > 0.9
                    && s.speed > 3.0
            }) else {
                continue;
            };
            let run = run_episode(&episode, &mut standing()).unwrap();
            let last = run.ego.len() - 1;
            let ego = run.ego[last];
            let agent = &episode.agents[k];
            let actual = run.agents[k][EPISODE_T0 + last];
            let script = agent.states[EPISODE_T0 + last];
            // It stopped behind the ego's rear bumper instead of driving through it ...
            let rear = ego.x - episode.vehicle.rear_length;
            assert!(
                actual.x + 0.5 * agent.length < rear + 0.5,
                "{split:?} {i}: follower front {} vs ego rear {rear}",
                actual.x + 0.5 * agent.length
            );
            // ... where its script drove on.
            assert!(script.x > actual.x + 5.0, "{split:?} {i}");
            // Nothing hit the ego at fault: it stood still.
            assert!(
                !matches!(run.end, EpisodeEnd::Collision { .. }),
                "{:?}",
                run.end
            );
            found = true;
            break 'search;
        }
    }
    assert!(found, "no episode with a follower in the ego lane");
}

#[test]
fn driving_straight_into_a_parked_car_ends_the_episode_at_the_collision() {
    // Validation episode 3 is a parked car in the ego lane (agent 1, 20–40 m ahead).
    let episode = Episodes::subset(Split::Navtest, Subset::Val, 4, 15.0)
        .episode(3)
        .unwrap();
    assert_eq!(episode.family, Family::ParkedCar);
    let car = &episode.agents[0];
    let v = episode.ego_history.last().unwrap().speed;
    let mut driver = Scripted(move |input: &FrameInput, k| {
        let v = input.scene.ego.speed.max(v);
        Pose::new(v * 0.5 * k as f64, 0.0, 0.0)
    });
    let run = run_episode(&episode, &mut driver).unwrap();
    let EpisodeEnd::Collision { step, agent } = run.end else {
        panic!("expected a collision, got {:?}", run.end);
    };
    assert_eq!(agent, car.id);
    // The ego's front bumper reaches the car's rear then (within a step's travel).
    let ego = run.ego[step];
    let front = ego.x + episode.vehicle.front_length;
    let car_rear = car.states[EPISODE_T0].x - 0.5 * car.length;
    assert!(
        (front - car_rear).abs() < 0.1 * ego.speed + 0.3,
        "{front} vs {car_rear}"
    );
    assert_eq!(run.ego.len(), step + 1, "the run stops at the collision");
    // The frame with the collision plans straight through the car: NC 0.
    assert_eq!(run.metrics.frames.last().unwrap().nc, 0.0);
}

#[test]
fn steering_off_the_road_ends_the_episode_off_road() {
    let episode = Episodes::subset(Split::Navtest, Subset::Val, 1, 15.0)
        .episode(0)
        .unwrap();
    assert_eq!(episode.family, Family::FreeRoad);
    // A hard right turn of radius 12 m at the current speed: off the road in about a second.
    let mut driver = Scripted(|input: &FrameInput, k| {
        let v = input.scene.ego.speed.max(3.0);
        let a = -v * 0.5 * k as f64 / 12.0;
        Pose::new(12.0 * (-a).sin(), 12.0 * (a.cos() - 1.0), a)
    });
    let run = run_episode(&episode, &mut driver).unwrap();
    let EpisodeEnd::OffRoad { step } = run.end else {
        panic!("expected off road, got {:?}", run.end);
    };
    let last = run.ego[step];
    let share = drivable_fraction(
        &episode.map.areas,
        Pose::new(last.x, last.y, last.heading),
        &episode.vehicle,
    );
    assert!(share < 0.3, "{share}");
    assert!(run.metrics.dac() < 1.0);
}

#[test]
fn a_standing_ego_completes_nothing_and_a_good_driver_scores_well() {
    let episode = Episodes::subset(Split::Navtest, Subset::Val, 1, 15.0)
        .episode(0)
        .unwrap();
    let standing = run_episode(&episode, &mut standing()).unwrap();
    assert_eq!(standing.end, EpisodeEnd::Completed);
    assert_eq!(standing.frames.len(), episode.steps / REPLAN_STEPS);
    // It brakes to a stop from its start speed and stays there: the braking distance is all
    // the route it completes.
    let stopped = standing.ego.last().unwrap();
    assert!(stopped.speed.abs() < 0.1, "{}", stopped.speed);
    let braking = episode.route_progress(toad_sim::geometry::Vec2::new(stopped.x, stopped.y));
    assert!(braking < 25.0, "{braking}");
    let rc = standing.metrics.rc;
    assert!((rc - braking / episode.route_goal).abs() < 0.01, "{rc}");
    assert!(rc < 0.25 && standing.metrics.hd_score() <= rc);
    let mut pdm = PlannerDriver(PdmClosed {
        metric: MetricKind::Pdms,
    });
    let run = run_episode(&episode, &mut pdm).unwrap();
    assert_eq!(run.end, EpisodeEnd::Completed);
    assert!(
        run.metrics.rc > 0.8 && run.metrics.hd_score() > 0.8,
        "rc {} hd {} {:?}",
        run.metrics.rc,
        run.metrics.hd_score(),
        run.end
    );
    let m = &run.metrics;
    assert!((m.hd_score() - m.score() * m.rc).abs() < 1e-12);
    assert_eq!(run.frames[0].ec, None);
    assert!(run.frames[1..].iter().all(|f| f.ec.is_some()));
}

#[test]
fn the_frame_score_weighs_ttc_five_and_comfort_two() {
    let s = |nc, dac, ttc, com| FrameScore { nc, dac, ttc, com }.score();
    assert_eq!(s(1.0, 1.0, 1.0, 1.0), 1.0);
    assert!((s(1.0, 1.0, 0.0, 1.0) - 2.0 / 7.0).abs() < 1e-15);
    assert!((s(1.0, 0.5, 1.0, 0.0) - 0.5 * 5.0 / 7.0).abs() < 1e-15);
    assert_eq!(s(0.0, 1.0, 1.0, 1.0), 0.0);
}

#[test]
fn comfort_fails_on_a_jerk_and_drivable_area_on_the_kerb() {
    let episode = Episodes::subset(Split::Navtest, Subset::Val, 1, 15.0)
        .episode(0)
        .unwrap();
    let start = episode.start();
    let agents = start.agents.clone();
    let frame = |plan: Vec<Pose>| FrameRecord {
        step: 0,
        ego: Pose::new(0.0, 0.0, 0.0),
        plan,
        ec: None,
    };
    // 8 m/s steady: comfortable; a stop from 8 m/s within 0.5 s (−16 m/s²): not.
    let steady: Vec<Pose> = (1..=8)
        .map(|k| Pose::new(4.0 * k as f64, 0.0, 0.0))
        .collect();
    let mut agents_far = agents.clone();
    for a in &mut agents_far {
        for s in a.iter_mut() {
            s.y += 1e4; // no car anywhere near
        }
    }
    let good = score_frame(&episode, &frame(steady.clone()), &agents_far);
    assert_eq!((good.nc, good.ttc, good.com), (1.0, 1.0, 1.0), "{good:?}");
    let mut jerky = steady;
    for p in &mut jerky[1..] {
        p.x = 4.0;
    }
    assert_eq!(score_frame(&episode, &frame(jerky), &agents_far).com, 0.0);
    // At the lane centre the whole footprint is drivable; 100 m to the side none of it.
    let v = &episode.vehicle;
    assert_eq!(
        drivable_fraction(&episode.map.areas, Pose::new(0.0, 0.0, 0.0), v),
        1.0
    );
    assert_eq!(
        drivable_fraction(&episode.map.areas, Pose::new(0.0, 100.0, 0.0), v),
        0.0
    );
}
