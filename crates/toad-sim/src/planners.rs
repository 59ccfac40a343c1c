//! Base planners behind one trait, the rankers they pick with, and the oracle scorer.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use toad_kin::{Control, Horizon, KinematicModel, Pose, Trajectory};
use toad_reward::{RewardError, Scorer, TrajectoryBatch};

use crate::SimError;
use crate::evaluation::MetricKind;
use crate::geometry::Vec2;
use crate::idm::{lane_change_path, offset_path};
use crate::observation::PerceivedAgent;
use crate::reference::pdm_candidates;
use crate::scene::{AgentClass, Scene, TRAJ_POSES};
use crate::scene_eval::SceneEval;

// The motion primitive the planners are built from.
pub use crate::idm::{IdmParams, Obstacle, idm_rollout};

/// A planner's output: proposals T and the index of the one it would drive, τ_base.
#[derive(Debug, Clone, PartialEq)]
pub struct Proposals {
    /// The proposals (8 poses at 0.5 s each).
    pub trajectories: Vec<Trajectory>,
    /// Index of the selected proposal.
    pub base: usize,
}

impl Proposals {
    /// The selected trajectory.
    pub fn base_trajectory(&self) -> &Trajectory {
        &self.trajectories[self.base]
    }
}

/// A base planner.
pub trait Planner {
    /// A short name for tables.
    fn name(&self) -> &str;
    /// Proposals and the selected index for `scene`. Planners that model perception see only
    /// [`SceneEval::perceive`] of the scene (plus its map and route); privileged ones see all.
    fn plan(&mut self, scene: &SceneEval) -> Result<Proposals, SimError>;
}

/// Rates proposals for a scene (higher is better): the scorer a planner picks with.
pub trait Ranker {
    /// Writes one score per trajectory of `proposals` into `scores`.
    fn rank(
        &mut self,
        scene: &SceneEval,
        proposals: &[Trajectory],
        scores: &mut [f64],
    ) -> Result<(), SimError>;
}

fn flatten(proposals: &[Trajectory]) -> Result<Vec<Pose>, SimError> {
    let mut poses = Vec::with_capacity(proposals.len() * TRAJ_POSES);
    for t in proposals {
        if t.len() != TRAJ_POSES {
            return Err(SimError::TrajectoryLength {
                expected: TRAJ_POSES,
                got: t.len(),
            });
        }
        poses.extend_from_slice(t.poses());
    }
    Ok(poses)
}

fn reward_err(e: RewardError) -> SimError {
    SimError::InvalidArgument(format!("scorer failed: {e}"))
}

/// Adapts any [`Scorer`] whose observation is a [`SceneEval`] (such as [`OracleScorer`]).
#[derive(Debug, Clone)]
pub struct SceneRanker<S>(pub S);

impl<S: Scorer<Observation = SceneEval>> Ranker for SceneRanker<S> {
    fn rank(
        &mut self,
        scene: &SceneEval,
        proposals: &[Trajectory],
        scores: &mut [f64],
    ) -> Result<(), SimError> {
        let poses = flatten(proposals)?;
        let f = self.0.encode(scene).map_err(reward_err)?;
        let batch = TrajectoryBatch::new(&poses, TRAJ_POSES).map_err(reward_err)?;
        self.0.score(&f, batch, scores).map_err(reward_err)
    }
}

/// Adapts a [`Scorer`] that reads observation tokens (`[f32]`, the layout of
/// [`crate::Observation`]); the tokens are perceived with `seed`.
#[derive(Debug, Clone)]
pub struct TokenRanker<S> {
    /// The scorer.
    pub scorer: S,
    /// Perception seed.
    pub seed: u64,
}

impl<S: Scorer<Observation = [f32]>> Ranker for TokenRanker<S> {
    fn rank(
        &mut self,
        scene: &SceneEval,
        proposals: &[Trajectory],
        scores: &mut [f64],
    ) -> Result<(), SimError> {
        let poses = flatten(proposals)?;
        let obs = scene.perceive(self.seed);
        let f = self.scorer.encode(&obs.tokens).map_err(reward_err)?;
        let batch = TrajectoryBatch::new(&poses, TRAJ_POSES).map_err(reward_err)?;
        self.scorer.score(&f, batch, scores).map_err(reward_err)
    }
}

/// The privileged oracle: the true PDMS or EPDMS of each trajectory, optionally with seeded noise
/// so it can stand in for an imperfect learned scorer.
///
/// The noise is a deterministic function of (seed, scene seed, trajectory bits): the same
/// trajectory always gets the same score, as from a fixed network. Score = true + σ·z with
/// z ~ N(0, 1). A trajectory that cannot be scored (NaN, wrong length) gets 0, the score of a
/// plan that leaves the road.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OracleScorer {
    /// Which aggregate.
    pub metric: MetricKind,
    /// Noise std (0 for the exact oracle).
    pub noise_std: f64,
    /// Noise seed.
    pub seed: u64,
}

impl OracleScorer {
    /// The exact oracle for `metric`.
    pub fn exact(metric: MetricKind) -> Self {
        Self {
            metric,
            noise_std: 0.0,
            seed: 0,
        }
    }

    /// A noisy oracle.
    pub fn noisy(metric: MetricKind, noise_std: f64, seed: u64) -> Self {
        Self {
            metric,
            noise_std,
            seed,
        }
    }

    fn noise(&self, scene_seed: u64, poses: &[Pose]) -> f64 {
        if self.noise_std == 0.0 {
            return 0.0;
        }
        let mut h = self.seed ^ 0x9E37_79B9_7F4A_7C15 ^ scene_seed.rotate_left(29);
        for p in poses {
            for v in [p.x, p.y, p.heading] {
                h = splitmix(h ^ v.to_bits());
            }
        }
        let mut rng = Pcg64Mcg::seed_from_u64(h);
        self.noise_std * Normal::new(0.0, 1.0).expect("unit normal").sample(&mut rng)
    }

    /// The (noisy) score of one trajectory.
    pub fn score_one(&self, scene: &SceneEval, poses: &[Pose]) -> f64 {
        let truth = match scene.aggregate(self.metric, poses) {
            Ok(v) => v,
            Err(_) => return 0.0,
        };
        truth + self.noise(scene.id.seed, poses)
    }
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Scorer for OracleScorer {
    type Observation = SceneEval;
    /// The scene itself (a cheap clone that shares its caches).
    type Features = SceneEval;

    fn encode(&mut self, observation: &SceneEval) -> Result<SceneEval, RewardError> {
        Ok(observation.clone())
    }

    fn score(
        &mut self,
        features: &SceneEval,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        batch.check_scores(scores)?;
        for (s, t) in scores.iter_mut().zip(batch.iter()) {
            *s = self.score_one(features, t);
        }
        Ok(())
    }
}

impl Ranker for OracleScorer {
    fn rank(
        &mut self,
        scene: &SceneEval,
        proposals: &[Trajectory],
        scores: &mut [f64],
    ) -> Result<(), SimError> {
        if scores.len() != proposals.len() {
            return Err(SimError::InvalidArgument(
                "one score slot per proposal".into(),
            ));
        }
        for (s, t) in scores.iter_mut().zip(proposals) {
            *s = self.score_one(scene, t.poses());
        }
        Ok(())
    }
}

fn argmax(scores: &[f64]) -> usize {
    let mut best = 0;
    for (i, s) in scores.iter().enumerate() {
        // NaN never wins.
        if s.total_cmp(&scores[best]).is_gt() && !s.is_nan() || scores[best].is_nan() {
            best = i;
        }
    }
    best
}

fn rank_and_pick(
    ranker: &mut dyn Ranker,
    scene: &SceneEval,
    trajectories: Vec<Trajectory>,
) -> Result<Proposals, SimError> {
    let mut scores = vec![0.0; trajectories.len()];
    ranker.rank(scene, &trajectories, &mut scores)?;
    Ok(Proposals {
        base: argmax(&scores),
        trajectories,
    })
}

/// Constant-velocity forecasts of perceived agents at step k.
fn forecast(agents: &[PerceivedAgent], k: usize) -> Vec<Obstacle> {
    let t = k as f64 * 0.1;
    agents
        .iter()
        .map(|a| {
            let d = if a.class == AgentClass::Static {
                0.0
            } else {
                a.speed * t
            };
            Obstacle {
                center: a.center + Vec2::from_angle(a.heading) * d,
                heading: a.heading,
                speed: a.speed,
                half_length: 0.5 * a.length,
                half_width: 0.5 * a.width,
            }
        })
        .collect()
}

/// The privileged PDM-Closed analogue: 15 IDM proposals on the true state, the best picked by
/// the true metric (the upper-bound row of a table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdmClosed {
    /// The metric it picks by.
    pub metric: MetricKind,
}

impl Planner for PdmClosed {
    fn name(&self) -> &str {
        "pdm_closed"
    }
    fn plan(&mut self, scene: &SceneEval) -> Result<Proposals, SimError> {
        let mut oracle = OracleScorer::exact(self.metric);
        rank_and_pick(&mut oracle, scene, pdm_candidates(scene))
    }
}

/// The fastest start speed among [`Vocabulary::cluster`]'s samples (m/s): the highway families'
/// 33.3 m/s limit with some margin.
pub const VOCABULARY_MAX_SPEED: f64 = 38.0;

/// A fixed trajectory vocabulary (Hydra-MDP / GTRS style). Serde-serialisable, so a large one
/// can be clustered once and stored.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Vocabulary {
    trajectories: Vec<Trajectory>,
}

impl Vocabulary {
    /// `size` trajectories clustered (k-means, `iterations` Lloyd steps, in pose space) from
    /// `4 × size` expert-like samples: speeds 0–38 m/s (urban to highway,
    /// [`VOCABULARY_MAX_SPEED`]), accelerations of everyday driving, yaw rates whose lateral
    /// acceleration stays below about 2 m/s² in town and 3 m/s² at highway speed, lane changes of
    /// 1.2–4.8 m at any speed; rolled out with the kinematic model at 0.5 s. Deterministic in
    /// `seed`.
    pub fn cluster(size: usize, iterations: usize, seed: u64) -> Result<Vocabulary, SimError> {
        if size == 0 {
            return Err(SimError::InvalidArgument("an empty vocabulary".into()));
        }
        let model = KinematicModel::new(Horizon::NAVSIM);
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let n = 4 * size;
        let mut samples: Vec<[f64; 24]> = Vec::with_capacity(n);
        while samples.len() < n {
            let v0: f64 = rng.random_range(0.0..VOCABULARY_MAX_SPEED);
            let kind = rng.random_range(0..4);
            let a0: f64 = rng.random_range(-3.0..1.5);
            // Yaw rates shrink with speed: ±0.35 rad/s below 3 m/s, a lateral acceleration v·ω
            // of at most 2.1·v/(v + 3) m/s² up to 20 m/s, then ±0.091 rad/s: 3 m/s² at
            // 33 m/s, the 400 m radius of the tightest highway curve.
            let w0: f64 = match kind {
                0 => 0.0,
                1 => rng.random_range(-0.05..0.05),
                _ => rng.random_range(-0.35..0.35) * (6.0 / (v0.min(20.0) + 3.0)).min(1.0),
            };
            // A lane change (yaw ω for 2 s, then −ω) moves 4·ω·v sideways: 1.2–4.8 m at 10 m/s,
            // and the same displacement at any higher speed.
            let lc_scale = 10.0 / v0.max(10.0);
            let controls: Vec<Control> = (0..8)
                .map(|k| {
                    let w = if kind == 3 {
                        // Lane change: yaw one way, then back.
                        let lc = rng.random_range(0.03..0.12)
                            * lc_scale
                            * if w0 >= 0.0 { 1.0 } else { -1.0 };
                        if k < 4 { lc } else { -lc }
                    } else {
                        w0
                    };
                    Control::new(if k < 4 { a0 } else { a0 * 0.5 }, w)
                })
                .collect();
            let r = model
                .rollout(&controls, v0)
                .map_err(|e| SimError::InvalidArgument(e.to_string()))?;
            let mut row = [0.0; 24];
            for (i, p) in r.poses().iter().enumerate() {
                row[3 * i] = p.x;
                row[3 * i + 1] = p.y;
                row[3 * i + 2] = p.heading * 5.0; // heading weighted like 5 m
            }
            samples.push(row);
        }
        // k-means++-lite: evenly strided initial centres, then Lloyd.
        let mut centres: Vec<[f64; 24]> = (0..size).map(|i| samples[i * 4]).collect();
        let mut assign = vec![0usize; n];
        for _ in 0..iterations {
            // Each sample's nearest centre on its own (in parallel: the same assignment on any
            // thread count); the sums below stay sequential, so the centres are the same to the
            // bit.
            assign.par_iter_mut().zip(&samples).for_each(|(slot, s)| {
                let mut best = (f64::INFINITY, 0);
                for (j, c) in centres.iter().enumerate() {
                    let d: f64 = s.iter().zip(c).map(|(a, b)| (a - b) * (a - b)).sum();
                    if d < best.0 {
                        best = (d, j);
                    }
                }
                *slot = best.1;
            });
            let mut sums = vec![[0.0; 24]; size];
            let mut counts = vec![0usize; size];
            for (i, s) in samples.iter().enumerate() {
                counts[assign[i]] += 1;
                for k in 0..24 {
                    sums[assign[i]][k] += s[k];
                }
            }
            for j in 0..size {
                if counts[j] > 0 {
                    for k in 0..24 {
                        centres[j][k] = sums[j][k] / counts[j] as f64;
                    }
                }
            }
        }
        let trajectories = centres
            .iter()
            .map(|c| {
                Trajectory::new(
                    (0..8)
                        .map(|i| Pose::new(c[3 * i], c[3 * i + 1], c[3 * i + 2] / 5.0))
                        .collect(),
                )
            })
            .collect();
        Ok(Vocabulary { trajectories })
    }

    /// The project's standard vocabulary: 4 096 trajectories, 6 Lloyd iterations, seed
    /// 0x70AD (about 3 s in a release build on 2 cores; store it if used often).
    pub fn standard() -> Result<Vocabulary, SimError> {
        Self::cluster(4096, 6, 0x70AD)
    }

    /// The trajectories.
    pub fn trajectories(&self) -> &[Trajectory] {
        &self.trajectories
    }

    /// Number of trajectories.
    pub fn len(&self) -> usize {
        self.trajectories.len()
    }

    /// True when empty (never, by construction).
    pub fn is_empty(&self) -> bool {
        self.trajectories.is_empty()
    }
}

/// The fixed-vocabulary planner: proposes every vocabulary trajectory, picks with its ranker.
/// It fails where the vocabulary is coarse (no entry matches the current speed and the road) and
/// where its scorer is wrong.
pub struct VocabularyPlanner {
    /// The vocabulary.
    pub vocabulary: Arc<Vocabulary>,
    /// The scorer it ranks with.
    pub ranker: Box<dyn Ranker + Send>,
}

impl Planner for VocabularyPlanner {
    fn name(&self) -> &str {
        "vocabulary"
    }
    fn plan(&mut self, scene: &SceneEval) -> Result<Proposals, SimError> {
        rank_and_pick(
            self.ranker.as_mut(),
            scene,
            self.vocabulary.trajectories.clone(),
        )
    }
}

/// How a noisy imitation policy errs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImitationFlaws {
    /// Std of the relative target-speed error (e.g. 0.15: ±15 % of the speed limit).
    pub speed_bias_std: f64,
    /// Reaction delay: steps (0.1 s) before it responds to obstacles.
    pub reaction_steps: usize,
    /// Std of a lateral offset error of the whole plan (m).
    pub lateral_std: f64,
    /// Probability of attempting a lane change when the lane ahead is blocked (else it stops).
    pub lane_change_prob: f64,
    /// Lane-change duration range (s): short values give abrupt, uncomfortable changes.
    pub lane_change_s: (f64, f64),
}

impl Default for ImitationFlaws {
    fn default() -> Self {
        Self {
            speed_bias_std: 0.15,
            reaction_steps: 5,
            lateral_std: 0.3,
            lane_change_prob: 0.6,
            lane_change_s: (1.0, 4.0),
        }
    }
}

/// How far ahead [`blocked_ahead`] looks: 40 m, or 3 s at the ego's speed when that is farther
/// (at 30 m/s a stopped car 40 m ahead is already too close to change lanes for comfortably).
fn blocked_look_ahead(speed: f64) -> f64 {
    (3.0 * speed).max(40.0)
}

/// Whether a perceived static or stopped obstacle is ahead on the route within
/// [`blocked_look_ahead`].
fn blocked_ahead(scene: &Scene, agents: &[PerceivedAgent]) -> bool {
    let o = scene.route.project(Vec2::new(0.0, 0.0)).s;
    let reach = blocked_look_ahead(scene.ego.speed);
    agents.iter().any(|a| {
        let p = scene.route.project(a.center);
        a.speed < 0.5 && p.s > o && p.s - o < reach && p.lateral.abs() < 1.5
    })
}

/// One noisy imitation proposal.
fn imitation_proposal(
    scene: &Scene,
    agents: &[PerceivedAgent],
    flaws: &ImitationFlaws,
    rng: &mut Pcg64Mcg,
) -> Trajectory {
    let n = Normal::new(0.0, 1.0).expect("unit normal");
    let limit = scene.speed_limit();
    let target = (limit * (1.0 + flaws.speed_bias_std * n.sample(rng))).max(0.5);
    let lat_err = flaws.lateral_std * n.sample(rng);
    let mut path = offset_path(&scene.route, lat_err);
    let s_ego = scene.route.project(Vec2::new(0.0, 0.0)).s;
    if blocked_ahead(scene, agents) && rng.random::<f64>() < flaws.lane_change_prob {
        let side = if rng.random::<bool>() { 3.5 } else { -3.5 };
        let (lo, hi) = flaws.lane_change_s;
        let dur = rng.random_range(lo..hi.max(lo + 1e-6));
        let len = dur * scene.ego.speed.max(3.0);
        path = lane_change_path(&path, side, s_ego + rng.random_range(0.0..10.0), len);
    }
    let pr = path.project(Vec2::new(0.0, 0.0));
    idm_rollout(
        &path,
        pr.s,
        scene.ego.speed,
        scene.ego.accel,
        pr.lateral,
        1.0,
        &IdmParams::pdm(target),
        &scene.vehicle,
        flaws.reaction_steps,
        |k| forecast(agents, k),
    )
}

/// The proposals [`ImitationPlanner`] draws for `scene` with `seed`, before ranking (the
/// dataset exporter uses them so a scorer trains on exactly what the planner proposes).
pub fn imitation_proposals(
    scene: &SceneEval,
    count: usize,
    flaws: &ImitationFlaws,
    seed: u64,
) -> Vec<Trajectory> {
    let obs = scene.perceive(seed);
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ scene.id.seed.wrapping_mul(0x2545_F491_4F6C_DD1D));
    (0..count)
        .map(|_| imitation_proposal(scene, &obs.agents, flaws, &mut rng))
        .collect()
}

/// An on-the-fly imitation planner (iPad / DrivoR style): a handful of proposals from a noisy
/// imitation policy that sees only perception (noisy positions, misses, constant-velocity
/// forecasts), picked by its own scorer.
pub struct ImitationPlanner {
    /// Number of proposals.
    pub proposals: usize,
    /// How the policy errs.
    pub flaws: ImitationFlaws,
    /// The scorer it ranks with.
    pub ranker: Box<dyn Ranker + Send>,
    /// Seed of perception and policy noise.
    pub seed: u64,
}

impl Planner for ImitationPlanner {
    fn name(&self) -> &str {
        "imitation"
    }
    fn plan(&mut self, scene: &SceneEval) -> Result<Proposals, SimError> {
        if self.proposals == 0 {
            return Err(SimError::InvalidArgument("zero proposals".into()));
        }
        let ts = imitation_proposals(scene, self.proposals, &self.flaws, self.seed);
        rank_and_pick(self.ranker.as_mut(), scene, ts)
    }
}

/// A single-trajectory planner: one imitation proposal, no scorer (base index 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SingleTrajectoryPlanner {
    /// How the policy errs.
    pub flaws: ImitationFlaws,
    /// Seed of perception and policy noise.
    pub seed: u64,
}

impl Planner for SingleTrajectoryPlanner {
    fn name(&self) -> &str {
        "single"
    }
    fn plan(&mut self, scene: &SceneEval) -> Result<Proposals, SimError> {
        let obs = scene.perceive(self.seed);
        let mut rng = Pcg64Mcg::seed_from_u64(self.seed ^ scene.id.seed.wrapping_mul(0x9E37_79B9));
        Ok(Proposals {
            trajectories: vec![imitation_proposal(
                scene,
                &obs.agents,
                &self.flaws,
                &mut rng,
            )],
            base: 0,
        })
    }
}
