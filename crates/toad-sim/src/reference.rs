//! The privileged reference drivers: IDM rollouts on the true agent futures, the best one picked
//! by the true metric. Two sets of candidates share the code: PDM-Closed's 15 (the reference
//! whose progress normalises EP, and the `PdmClosed` planner's proposals) and the expert's (the
//! "human" row of a generated scene).

use toad_kin::Trajectory;

use crate::evaluation::{Evaluation, MetricKind, Needs, ScoringCache};
use crate::geometry::Vec2;
use crate::idm::{
    IdmParams, Obstacle, ProjectedObstacles, idm_rollout_projected, lane_change_path, offset_path,
};
use crate::scene::Scene;

/// PDM-Closed's speed fractions and lateral offsets.
const PDM_SPEED_FRACTIONS: [f64; 5] = [0.2, 0.4, 0.6, 0.8, 1.0];
const PDM_OFFSETS: [f64; 3] = [-1.0, 0.0, 1.0];

/// The expert's IDM variants: (fraction of the speed limit, deceleration limit, jerk limit); the
/// last one brakes harder, for a lead that stops.
const EXPERT_VARIANTS: [(f64, f64, f64); 5] = [
    (0.5, 3.5, 2.5),
    (0.7, 3.5, 2.5),
    (0.85, 3.5, 2.5),
    (1.0, 3.5, 2.5),
    (0.85, 6.0, 8.0),
];
/// What a lane change costs the expert in EPDMS, so that staying in lane wins ties.
const EXPERT_LANE_CHANGE_PENALTY: f64 = 0.02;

/// The true obstacles at step k (privileged).
pub(crate) fn true_obstacles(scene: &Scene, k: usize) -> Vec<Obstacle> {
    scene
        .agents
        .iter()
        .map(|a| {
            let s = a.states[k.min(a.states.len() - 1)];
            Obstacle {
                center: Vec2::new(s.x, s.y),
                heading: s.heading,
                speed: s.speed,
                half_length: 0.5 * a.length,
                half_width: 0.5 * a.width,
            }
        })
        .collect()
}

/// An IDM rollout of the ego along `path` on the true agent futures (`truth`: projected on
/// that path), reacting at once.
fn rollout_on_truth(
    scene: &Scene,
    path: &crate::geometry::Polyline,
    truth: &ProjectedObstacles,
    idm: &IdmParams,
) -> Trajectory {
    let pr = path.project(Vec2::new(0.0, 0.0));
    let (v, a) = (scene.ego.speed, scene.ego.accel);
    idm_rollout_projected(
        path,
        pr.s,
        v,
        a,
        pr.lateral,
        2.0,
        idm,
        &scene.vehicle,
        truth,
    )
}

/// The 15 PDM-Closed proposals: IDM at 5 target speeds (0.2 … 1.0 × the speed limit) × lateral
/// offsets {−1, 0, +1} m of the route centreline, on the true agent futures.
pub(crate) fn pdm_candidates(scene: &Scene) -> Vec<Trajectory> {
    let limit = scene.speed_limit();
    let mut out = Vec::with_capacity(PDM_OFFSETS.len() * PDM_SPEED_FRACTIONS.len());
    for d in PDM_OFFSETS {
        let path = offset_path(&scene.route, d);
        let truth = ProjectedObstacles::new(&path, |k| true_obstacles(scene, k));
        for f in PDM_SPEED_FRACTIONS {
            out.push(rollout_on_truth(
                scene,
                &path,
                &truth,
                &IdmParams::pdm(f * limit),
            ));
        }
    }
    out
}

/// The expert's candidates: the IDM variants on the route, then on lane changes to the left and
/// to the right (the first `EXPERT_VARIANTS.len()` stay in lane).
fn expert_candidates(scene: &Scene) -> Vec<Trajectory> {
    let limit = scene.speed_limit();
    let o = Vec2::new(0.0, 0.0);
    let w = scene.map.lanes.first().map_or(3.5, |l| l.width);
    let mut out = Vec::with_capacity(3 * EXPERT_VARIANTS.len());
    for shift in [0.0, w, -w] {
        let path = if shift == 0.0 {
            scene.route.clone()
        } else {
            let len = (3.0 * scene.ego.speed).max(20.0);
            lane_change_path(&scene.route, shift, scene.route.project(o).s + 3.0, len)
        };
        let truth = ProjectedObstacles::new(&path, |k| true_obstacles(scene, k));
        for (f, decel, jerk) in EXPERT_VARIANTS {
            let idm = IdmParams {
                accel_max: 1.2,
                decel_max: decel,
                max_jerk: jerk,
                ..IdmParams::pdm(f * limit)
            };
            out.push(rollout_on_truth(scene, &path, &truth, &idm));
        }
    }
    out
}

/// The candidate a reference driver picks and its evaluation (`None` when it could not be
/// simulated).
pub(crate) struct Pick {
    pub(crate) index: usize,
    pub(crate) evaluation: Option<Evaluation>,
}

/// The best of `candidates` by `metric` minus `penalty(i)`, with EP normalised among the
/// candidates themselves (as PDM-Closed selects); the first of equal scores wins, and the first
/// candidate when none can be evaluated.
fn pick_best(
    cache: &ScoringCache,
    scene: &Scene,
    candidates: &[Trajectory],
    metric: MetricKind,
    penalty: impl Fn(usize) -> f64,
) -> Pick {
    // Only what `metric` reads (the picked one is evaluated in full below).
    let needs = Needs::Aggregate(metric);
    let evals: Vec<Option<Evaluation>> = candidates
        .iter()
        .map(|t| cache.evaluate_for(scene, t.poses(), needs).ok())
        .collect();
    // PDMS's evaluation stops where the aggregate is +0.
    let stopped = |e: &Evaluation| metric == MetricKind::Pdms && e.pdms_is_zero();
    let multiplier = |e: &Evaluation| match metric {
        MetricKind::Pdms => e.multi_v1(),
        MetricKind::Epdms => e.multi_v2(),
    };
    let best_raw = evals
        .iter()
        .flatten()
        .filter(|e| !stopped(e))
        .map(|e| e.progress * multiplier(e))
        .fold(0.0, f64::max);
    let mut best = (f64::NEG_INFINITY, 0usize);
    for (i, e) in evals.iter().enumerate() {
        if let Some(e) = e {
            let aggregate = if stopped(e) {
                0.0
            } else {
                metric.of(&e.metrics(best_raw, 1.0, 1.0))
            };
            let s = aggregate - penalty(i);
            if s > best.0 + 1e-12 {
                best = (s, i);
            }
        }
    }
    Pick {
        index: best.1,
        evaluation: cache.evaluate(scene, candidates[best.1].poses()).ok(),
    }
}

/// The privileged reference planner's run (PDM-Closed analogue): EP's normaliser.
#[derive(Debug, Clone)]
pub(crate) struct Reference {
    pub(crate) trajectory: Trajectory,
    pub(crate) progress: f64,
    pub(crate) multi_v1: f64,
    pub(crate) multi_v2: f64,
}

impl Reference {
    /// PDM-Closed's own selection among its candidates: v1 PDMS with EP normalised among them.
    pub(crate) fn of(cache: &ScoringCache, scene: &Scene) -> Reference {
        let mut candidates = pdm_candidates(scene);
        let pick = pick_best(cache, scene, &candidates, MetricKind::Pdms, |_| 0.0);
        let trajectory = candidates.swap_remove(pick.index);
        match pick.evaluation {
            Some(e) => Reference {
                trajectory,
                progress: e.progress,
                multi_v1: e.multi_v1(),
                multi_v2: e.multi_v2(),
            },
            None => Reference {
                trajectory,
                progress: 0.0,
                multi_v1: 0.0,
                multi_v2: 0.0,
            },
        }
    }
}

/// The expert of a scene and whether it drives clean.
pub(crate) struct Expert {
    pub(crate) trajectory: Trajectory,
    /// No at-fault collision and never off the drivable area: what a logged human drive shows.
    pub(crate) clean: bool,
}

impl Expert {
    /// The "human" row of `scene` (a validated scene whose expert is not read): the best, by
    /// EPDMS with EP normalised among its own candidates, of IDM rollouts at several target
    /// speeds on the route and on lane changes to either side, on the true futures; staying in
    /// lane wins ties.
    pub(crate) fn of(scene: &Scene) -> Expert {
        Expert::with_cache(&ScoringCache::build(scene), scene)
    }

    /// [`Expert::of`] with `scene`'s scoring cache already built.
    pub(crate) fn with_cache(cache: &ScoringCache, scene: &Scene) -> Expert {
        let mut candidates = expert_candidates(scene);
        let pick = pick_best(cache, scene, &candidates, MetricKind::Epdms, |i| {
            if i < EXPERT_VARIANTS.len() {
                0.0
            } else {
                EXPERT_LANE_CHANGE_PENALTY
            }
        });
        Expert {
            trajectory: candidates.swap_remove(pick.index),
            clean: pick.evaluation.is_some_and(|e| e.nc == 1.0 && e.dac == 1.0),
        }
    }
}
