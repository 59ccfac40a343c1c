//! The oracle of what perception gives: the true metric evaluated in the world a scorer can
//! know at t = 0, a reference point for how well any scorer that reads only the observation can
//! rank.
//!
//! A learned scorer sees the map, the route, the ego's state and the perceived agents (noisy
//! boxes, some missed, with a tracked velocity, yaw rate and acceleration); it never sees the
//! agents' futures. [`PredictedOracle`] gives it everything else for free: it rebuilds the scene
//! with the perceived agents in place of the true ones, each moving by a simple motion model
//! ([`Motion`]), and scores a trajectory with the exact metric on that predicted scene. Its
//! error against the true metric is then only the error of predicting the agents, so its ρ on
//! its own search's samples estimates what the observation allows a scorer to reach with that
//! motion model. It is an estimate, not a bound: a network can learn better priors (agents
//! follow their lanes, brake for what is ahead), and the map-level terms are exact here.

use toad::{RewardError, Scorer, TrajectoryBatch};
pub use toad_sim::AgentMotion as Motion;
use toad_sim::{MetricKind, OracleScorer, SceneEval};

/// The exact metric in the world perception predicts (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictedOracle {
    metric: MetricKind,
    motion: Motion,
    perception_seed: u64,
}

impl PredictedOracle {
    /// The oracle for `metric` whose agents are those perceived with `perception_seed` (the
    /// seed the learned scorers perceive with, so both see the same boxes).
    pub fn new(metric: MetricKind, motion: Motion, perception_seed: u64) -> Self {
        Self {
            metric,
            motion,
            perception_seed,
        }
    }

    /// The scene as perception predicts it ([`SceneEval::predicted`]): the true scene with its
    /// agents replaced by the perceived ones moving by the motion model.
    pub fn predicted_scene(&self, scene: &SceneEval) -> Result<SceneEval, RewardError> {
        scene
            .predicted(&scene.perceive(self.perception_seed), self.motion)
            .map_err(|e| {
                RewardError::scorer_source(format!("predicted scene of {:?}: {e}", scene.id), e)
            })
    }
}

impl Scorer for PredictedOracle {
    type Observation = SceneEval;
    /// The predicted scene.
    type Features = SceneEval;

    fn encode(&mut self, scene: &SceneEval) -> Result<SceneEval, RewardError> {
        self.predicted_scene(scene)
    }

    fn score(
        &mut self,
        predicted: &SceneEval,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        OracleScorer::exact(self.metric).score(predicted, batch, scores)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use toad_sim::scene::{AGENT_STEPS, AgentState, Reaction, SCENE_DT};
    use toad_sim::{Benchmark, Split, Subset};

    fn scenes(n: usize) -> Vec<SceneEval> {
        Benchmark::subset(Split::Navhard, Subset::Val, n)
            .generate_all()
            .unwrap()
            .into_iter()
            .map(|s| SceneEval::new(s).unwrap())
            .collect()
    }

    /// The scene with every agent replayed straight on at its t = 0 speed, perceived exactly.
    fn straight_and_exactly_perceived(scene: &SceneEval) -> toad_sim::Scene {
        let mut truth = scene.scene().clone();
        truth.perception_noise = 0.0;
        for a in &mut truth.agents {
            let s0 = a.states[0];
            let v = s0.speed.max(0.0);
            a.reaction = Reaction::Replay;
            a.past.clear();
            a.states = (0..AGENT_STEPS)
                .map(|k| {
                    let t = k as f64 * SCENE_DT;
                    AgentState {
                        x: s0.x + v * t * s0.heading.cos(),
                        y: s0.y + v * t * s0.heading.sin(),
                        heading: s0.heading,
                        speed: v,
                    }
                })
                .collect();
        }
        truth
    }

    /// Scores of `poses` by `scorer` on `scene`.
    fn scores<S: Scorer<Observation = SceneEval>>(
        scorer: &mut S,
        scene: &SceneEval,
        poses: &[toad::Pose],
    ) -> Vec<f64> {
        let batch = TrajectoryBatch::new(poses, 8).unwrap();
        let mut out = vec![0.0; batch.len()];
        let features = scorer.encode(scene).unwrap();
        scorer.score(&features, batch, &mut out).unwrap();
        out
    }

    #[test]
    fn with_exact_perception_of_replayed_straight_agents_the_oracle_is_the_truth_on_them() {
        // Scenes whose agents are all replayed at constant velocity, perceived without noise:
        // the predicted world is the true one, so the scores are the exact oracle's. Only
        // scenes where the agents change some proposal's score count, so the comparison sees
        // the predicted agents, not only the map.
        let mut compared = 0;
        for scene in scenes(12) {
            let truth = straight_and_exactly_perceived(&scene);
            let mut empty = truth.clone();
            empty.agents.clear();
            let (truth, empty) = (
                SceneEval::new(truth).unwrap(),
                SceneEval::new(empty).unwrap(),
            );
            let proposals = toad_sim::planners::imitation_proposals(
                &truth,
                16,
                &toad_sim::ImitationFlaws::default(),
                5,
            );
            let poses: Vec<toad::Pose> =
                proposals.iter().flat_map(|t| t.poses().to_vec()).collect();
            let mut oracle = OracleScorer::exact(MetricKind::Epdms);
            let exact = scores(&mut oracle, &truth, &poses);
            if exact == scores(&mut oracle, &empty, &poses) {
                continue;
            }
            let mut ours = PredictedOracle::new(MetricKind::Epdms, Motion::ConstantVelocity, 3);
            let predicted = scores(&mut ours, &truth, &poses);
            for (e, p) in exact.iter().zip(&predicted) {
                assert!((e - p).abs() < 1e-9, "{exact:?} vs {predicted:?}");
            }
            compared += 1;
        }
        assert!(
            compared >= 2,
            "only {compared} scenes where the agents matter"
        );
    }
}
