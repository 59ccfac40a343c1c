//! One closed-loop episode of 20 s on toad-sim with TOAD refining the imitation planner's pick
//! every 0.5 s (40 searches, paper defaults K = 5, M = 64, E = 8), the noisy oracle as ranker
//! and reward: the whole loop (the scene the ego is in, planning, the search, the tracker, the
//! reactive world, HUGSIM's scores) on one thread, one episode per family kind.
#![allow(missing_docs)] // criterion_group! generates undocumented functions
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use toad::{Control, Optimizer, Problem, ToadConfig, Trajectory};
use toad_reward::Scorer as _;
use toad_sim::closed_loop::{Driver, FrameInput, run_episode};
use toad_sim::planners::{SceneRanker, imitation_proposals};
use toad_sim::{
    Episodes, ImitationFlaws, MetricKind, OracleScorer, Ranker, SimError, Split, Subset,
};

/// The imitation planner (16 proposals, ranked by the noisy oracle) refined by TOAD.
struct ToadDriver {
    oracle: OracleScorer,
    toad: Optimizer,
}

impl Driver for ToadDriver {
    fn name(&self) -> String {
        "imitation + TOAD".into()
    }
    fn drive(&mut self, input: &FrameInput) -> Result<Trajectory, SimError> {
        let scene = input.scene;
        let proposals = imitation_proposals(scene, 16, &ImitationFlaws::default(), 0x1111);
        let mut scores = vec![0.0; proposals.len()];
        SceneRanker(&mut self.oracle).rank(scene, &proposals, &mut scores)?;
        let base = (0..scores.len())
            .max_by(|&a, &b| scores[a].total_cmp(&scores[b]))
            .unwrap_or(0);
        let problem = Problem::new(&proposals, base, scene.ego.speed.max(0.0))
            .with_last_control(Control::new(scene.ego.accel, scene.ego.yaw_rate));
        let features = self
            .oracle
            .encode(scene)
            .map_err(|e| SimError::InvalidArgument(e.to_string()))?;
        let outcome = self
            .toad
            .optimize(&mut self.oracle, &features, &problem)
            .map_err(|e| SimError::InvalidArgument(e.to_string()))?;
        Ok(outcome.trajectory)
    }
}

fn bench(c: &mut Criterion) {
    let episodes = Episodes::subset(Split::Navtest, Subset::Val, 9, 20.0);
    let mut group = c.benchmark_group("closed_loop_episode_20s");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(5));
    // Urban free road, an intersection, a multi-lane highway.
    for (index, name) in [(0, "free_road"), (4, "intersection"), (7, "highway")] {
        let episode = episodes.episode(index).unwrap();
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut driver = ToadDriver {
                    oracle: OracleScorer::noisy(MetricKind::Pdms, 0.05, 7),
                    toad: Optimizer::new(ToadConfig::default()).unwrap(),
                };
                run_episode(&episode, &mut driver).unwrap()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
