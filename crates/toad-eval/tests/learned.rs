//! The scene adapters around the committed learned scorers.

use std::path::PathBuf;

use toad::{Optimizer, Pose, Problem, Scorer, ToadConfig, Trajectory, TrajectoryBatch};
use toad_eval::{Learned, LearnedRanker, Recording, TRAINED_SET_SIZE, WEIGHTS_V1};
use toad_sim::{Benchmark, Ranker, Split, Subset, Vocabulary, planners::SceneRanker};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn long_lists_are_scored_in_sets_of_the_training_size() {
    let scene = Benchmark::subset(Split::Navtest, Subset::Test, 1)
        .scene(0)
        .unwrap();
    let scene = toad_sim::SceneEval::new(scene).unwrap();
    let vocab = Vocabulary::cluster(150, 1, 5).unwrap();
    let poses: Vec<Pose> = vocab
        .trajectories()
        .iter()
        .flat_map(|t| t.poses().iter().copied())
        .collect();
    let mut scorer = Learned::Vocabulary.load(&root(), &WEIGHTS_V1, 3).unwrap();
    let features = scorer.encode(&scene).unwrap();
    let all = TrajectoryBatch::new(&poses, 8).unwrap();
    let mut whole = vec![0.0; 150];
    scorer.score(&features, all, &mut whole).unwrap();
    // The same as three calls of 64, 64 and 22, each through the module directly.
    let mut parts = vec![0.0; 150];
    for (start, n) in [(0, 64), (64, 64), (128, 22)] {
        scorer
            .torch()
            .score(&features, all.slice(start, n), &mut parts[start..start + n])
            .unwrap();
    }
    assert_eq!(whole, parts);
    assert_eq!(TRAINED_SET_SIZE, 64);
    // And not the same as one call of 150: the scorer attends among trajectories.
    let mut one_call = vec![0.0; 150];
    scorer.torch().score(&features, all, &mut one_call).unwrap();
    assert_ne!(whole, one_call);

    // Multi-frame calls chunk per frame too.
    let f2 = scorer.encode(&scene).unwrap();
    let two: Vec<Pose> = poses.iter().chain(&poses).copied().collect();
    let mut frames = vec![0.0; 300];
    scorer
        .score_frames(
            &[&features, &f2],
            TrajectoryBatch::new(&two, 8).unwrap(),
            &mut frames,
        )
        .unwrap();
    assert_eq!(&frames[..150], whole.as_slice());
    assert_eq!(&frames[150..], whole.as_slice());
}

#[test]
fn the_ranker_and_the_recording_see_what_the_scorer_sees() {
    let scene = Benchmark::subset(Split::Navhard, Subset::Test, 2)
        .scene(1)
        .unwrap();
    let scene = toad_sim::SceneEval::new(scene).unwrap();
    let scorer = Learned::Generalising.load(&root(), &WEIGHTS_V1, 9).unwrap();
    let mut ranker: LearnedRanker = SceneRanker(scorer);
    let proposals: Vec<Trajectory> = Vocabulary::cluster(20, 1, 2)
        .unwrap()
        .trajectories()
        .to_vec();
    let mut ranked = vec![0.0; proposals.len()];
    ranker.rank(&scene, &proposals, &mut ranked).unwrap();
    assert!(ranked.iter().all(|s| s.is_finite()));

    // A search records every trajectory it asks about, with the score it got.
    let mut recording = Recording::new(ranker.0);
    let features = recording.encode(&scene).unwrap();
    let problem = Problem::new(&proposals, 0, scene.ego.speed);
    let mut optimizer = Optimizer::new(ToadConfig::default()).unwrap();
    let outcome = optimizer
        .optimize(&mut recording, &features, &problem)
        .unwrap();
    assert_eq!(recording.poses.len(), 8 * recording.scores.len());
    assert_eq!(recording.scores.len(), outcome.evaluations);
    assert!(recording.scores.len() >= 5 * 64);
}

#[test]
fn a_wrong_digest_is_refused() {
    let dir = std::env::temp_dir().join(format!("toad_eval_digest_{}", std::process::id()));
    std::fs::create_dir_all(dir.join("fixtures/learned")).unwrap();
    std::fs::copy(
        root().join("fixtures/learned/vocabulary.pt"),
        dir.join("fixtures/learned/vocabulary.pt"),
    )
    .unwrap();
    std::fs::write(
        dir.join("fixtures/learned/manifest.json"),
        format!(r#"{{"files": {{"vocabulary.pt": "{}"}}}}"#, "0".repeat(64)),
    )
    .unwrap();
    let err = Learned::Vocabulary.load(&dir, &WEIGHTS_V1, 1).unwrap_err();
    assert!(format!("{err:#}").contains("sha256"), "{err:#}");
    std::fs::remove_dir_all(&dir).unwrap();
}
