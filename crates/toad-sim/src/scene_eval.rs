//! [`SceneEval`]: a validated scene with everything that is computed once per scene, which scores
//! trajectories (EP against the reference planner, NAVSIM v2's human penalty filter) and perceives
//! it.

use std::ops::Deref;
use std::sync::{Arc, OnceLock};

use toad_kin::{Pose, Trajectory};

use crate::SimError;
use crate::comfort_checks::{ComfortChecks, comfort_checks};
use crate::evaluation::{Evaluation, MetricKind, Metrics, Needs, ScoringCache, comfort_inputs};
use crate::geometry::Vec2;
use crate::observation::{AgentMotion, MAP_RANGE, Observation, PerceptionNoise};
use crate::reference::Reference;
use crate::scene::{AgentState, Scene};
use crate::sim::Simulation;

/// A scene under evaluation: the scene (read-only, so its caches cannot go stale) and its
/// per-scene caches (agent boxes, the reference planner's run, the expert's evaluation, the
/// drivable area's outline the observation reads), built on first use.
///
/// Cloning is cheap and shares the caches, so one `SceneEval` can serve a scorer's features and
/// every planner of a scene. It dereferences to its [`Scene`], so the scene's fields read as
/// `eval.agents`, `eval.expert`.
#[derive(Clone)]
pub struct SceneEval {
    inner: Arc<Inner>,
}

struct Inner {
    scene: Scene,
    scoring: ScoringCache,
    reference: OnceLock<Reference>,
    expert: OnceLock<Option<Evaluation>>,
    outline: OnceLock<Vec<Vec<Vec2>>>,
}

impl std::fmt::Debug for SceneEval {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneEval")
            .field("id", &self.inner.scene.id)
            .finish_non_exhaustive()
    }
}

impl Deref for SceneEval {
    type Target = Scene;

    fn deref(&self) -> &Scene {
        &self.inner.scene
    }
}

impl SceneEval {
    /// Validates `scene` ([`Scene::validate`]) and prepares its evaluation.
    pub fn new(scene: Scene) -> Result<SceneEval, SimError> {
        scene.validate()?;
        let scoring = ScoringCache::build(&scene);
        Ok(SceneEval::assemble(scene, scoring))
    }

    /// [`SceneEval::new`] with the scoring cache already built for `scene` (its agents, ego
    /// and map as they are now; the scene is validated again, as its expert may be new).
    pub(crate) fn with_cache(scene: Scene, scoring: ScoringCache) -> Result<SceneEval, SimError> {
        scene.validate()?;
        Ok(SceneEval::assemble(scene, scoring))
    }

    fn assemble(scene: Scene, scoring: ScoringCache) -> SceneEval {
        SceneEval {
            inner: Arc::new(Inner {
                scene,
                scoring,
                reference: OnceLock::new(),
                expert: OnceLock::new(),
                outline: OnceLock::new(),
            }),
        }
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.inner.scene
    }

    fn evaluate(&self, poses: &[Pose]) -> Result<Evaluation, SimError> {
        self.inner.scoring.evaluate(&self.inner.scene, poses)
    }

    /// The privileged reference (PDM-Closed analogue) whose progress normalises EP.
    fn reference(&self) -> &Reference {
        self.inner
            .reference
            .get_or_init(|| Reference::of(&self.inner.scoring, &self.inner.scene))
    }

    fn expert_eval(&self) -> Option<&Evaluation> {
        self.inner
            .expert
            .get_or_init(|| self.evaluate(self.inner.scene.expert.poses()).ok())
            .as_ref()
    }

    /// The reference planner's selected trajectory (PDM-Closed analogue): EP is relative to its
    /// progress.
    pub fn reference_trajectory(&self) -> &Trajectory {
        &self.reference().trajectory
    }

    /// Scores `trajectory` (8 poses at 0.5 s in the ego frame): simulation, every sub-metric, EP
    /// against the reference planner, and the expert's zero-mask for the human penalty filter.
    /// A trajectory of the wrong length, with NaN or beyond [`crate::geometry::MAX_COORD`] is
    /// an error.
    pub fn score(&self, trajectory: &Trajectory) -> Result<Metrics, SimError> {
        Ok(self.score_with_simulation(trajectory.poses())?.0)
    }

    /// As [`SceneEval::score`], also returning the simulation (for EC on the next frame, see
    /// [`crate::evaluation::two_frame_comfort`]).
    pub fn score_with_simulation(&self, poses: &[Pose]) -> Result<(Metrics, Simulation), SimError> {
        let e = self.evaluate(poses)?;
        let r = self.reference();
        let mut m = e.metrics(r.progress, r.multi_v1, r.multi_v2);
        m.human_zero = self.human_zero();
        Ok((m, e.sim))
    }

    /// `kind`'s aggregate of `poses`: `kind.of(&self.score(..)?)` bit for bit, computing only
    /// the sub-metrics the aggregate reads (what a scorer searching on the metric wants).
    pub fn aggregate(&self, kind: MetricKind, poses: &[Pose]) -> Result<f64, SimError> {
        let e =
            self.inner
                .scoring
                .evaluate_for(&self.inner.scene, poses, Needs::Aggregate(kind))?;
        if kind == MetricKind::Pdms && e.pdms_is_zero() {
            // The evaluation stopped there: NC·DAC·(a finite non-negative sum) is +0.
            return Ok(0.0);
        }
        let r = self.reference();
        let mut m = e.metrics(r.progress, r.multi_v1, r.multi_v2);
        if kind == MetricKind::Epdms {
            m.human_zero = self.human_zero();
        }
        Ok(kind.of(&m))
    }

    /// The human penalty filter's mask: the EPDMS terms the expert scores 0 on.
    fn human_zero(&self) -> u16 {
        let Some(h) = self.expert_eval() else {
            return 0;
        };
        let r = self.reference();
        let hm = h.metrics(r.progress, r.multi_v1, r.multi_v2);
        let mut mask = 0;
        for (i, v) in hm.epdms_terms().iter().enumerate() {
            if *v == 0.0 {
                mask |= 1 << i;
            }
        }
        mask
    }

    /// The comfort checks of `poses`' simulation (which of the six fail, for diagnostics).
    pub fn comfort_checks(&self, poses: &[Pose]) -> Result<ComfortChecks, SimError> {
        let e = self.evaluate(poses)?;
        Ok(comfort_checks(
            &comfort_inputs(&e.sim.states),
            self.inner.scene.vehicle.rear_axle_to_center(),
        ))
    }

    /// The agents' futures as `poses` is scored: the replayed [`crate::scene::Agent::states`]
    /// of non-reactive agents, the re-simulated ones of reactive agents (see
    /// [`crate::scene::Reaction::Idm`]), one vector of [`crate::scene::AGENT_STEPS`] states per
    /// agent, in the order of [`Scene::agents`].
    pub fn agent_futures(&self, poses: &[Pose]) -> Result<Vec<Vec<AgentState>>, SimError> {
        self.inner.scoring.agent_futures(&self.inner.scene, poses)
    }

    /// [`crate::scene::Map::drivable_boundary`] within the observation's range, computed once.
    pub fn drivable_boundary(&self) -> &[Vec<Vec2>] {
        self.inner
            .outline
            .get_or_init(|| self.inner.scene.map.drivable_boundary(MAP_RANGE))
    }

    /// [`Observation::perceive`] with the outline computed once per scene.
    pub fn perceive(&self, seed: u64) -> Observation {
        self.perceive_with(seed, &PerceptionNoise::default())
    }

    /// [`Observation::perceive_with`] with the outline computed once per scene.
    pub fn perceive_with(&self, seed: u64, noise: &PerceptionNoise) -> Observation {
        Observation::perceive_outlined(&self.inner.scene, self.drivable_boundary(), seed, noise)
    }

    /// The scene as perception predicts it at t = 0: this scene with its agents replaced by
    /// those `observation` perceived (noise and misses included), each moving by `motion`
    /// ([`crate::observation::PerceivedAgent::predicted`]). The exact metric on it differs from
    /// the truth only by the agents' prediction: a reference for what the observation
    /// determines, and the perceived-world labels of [`crate::export`].
    pub fn predicted(
        &self,
        observation: &Observation,
        motion: AgentMotion,
    ) -> Result<SceneEval, SimError> {
        let mut scene = self.inner.scene.clone();
        scene.agents = observation
            .agents
            .iter()
            .enumerate()
            .map(|(i, a)| a.predicted(i as u32, motion))
            .collect();
        SceneEval::new(scene)
    }
}
