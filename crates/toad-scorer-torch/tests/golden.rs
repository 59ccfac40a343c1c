//! Each committed fixture, run through tch, reproduces the outputs PyTorch computed at export.

mod common;

use common::{fixture, golden, max_err, observation, poses, values};
use sha2::{Digest, Sha256};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::TorchScorer;

const TOL: f64 = 1e-5;

fn check(name: &str, expect_frames: bool, expect_sub_scores: bool) {
    let g = golden(name);
    let mut scorer = TorchScorer::load(fixture(&format!("{name}.pt"))).expect("loads");
    assert_eq!(scorer.supports_frames(), expect_frames);
    assert_eq!(scorer.sub_score_names().is_some(), expect_sub_scores);
    let steps = scorer.steps();

    // encode
    let features = scorer
        .encode(&observation(&g, "observation."))
        .expect("encodes");
    let want = observation(&g, "features.");
    let got = features.tensors();
    assert_eq!(got.len(), want.len());
    for (i, (a, b)) in got.iter().zip(&want).enumerate() {
        assert_eq!(a.size(), b.size(), "{name}: features.{i} shape");
        let a: Vec<f64> = values(a).into_iter().map(f64::from).collect();
        let err = max_err(&a, &values(b));
        assert!(err <= TOL, "{name}: features.{i} differ by {err:e}");
    }

    // forward
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, steps).unwrap();
    let mut scores = vec![0.0; batch.len()];
    scorer.score(&features, batch, &mut scores).expect("scores");
    let err = max_err(&scores, &values(&g["scores"]));
    eprintln!("{name}: forward max error {err:e}");
    assert!(err <= TOL, "{name}: scores differ by {err:e}");
    assert_eq!(scorer.last_non_finite(), 0);

    // sub_scores
    if let Some(names) = scorer.sub_score_names().map(<[String]>::to_vec) {
        let mut sub = vec![0.0; batch.len() * names.len()];
        scorer
            .sub_scores(&features, batch, &mut sub)
            .expect("sub-scores");
        let err = max_err(&sub, &values(&g["sub_scores"]));
        assert!(err <= TOL, "{name}: sub-scores differ by {err:e}");
    }

    // several frames at once, and the same frames one by one
    let frame_traj = poses(&g["frames.trajectories"]);
    let frames: Vec<_> = (0..)
        .map_while(|b| {
            let obs = observation(&g, &format!("frames.observation.{b}."));
            (!obs.is_empty()).then(|| scorer.encode(&obs).expect("encodes"))
        })
        .collect();
    let refs: Vec<_> = frames.iter().collect();
    let batch = TrajectoryBatch::new(&frame_traj, steps).unwrap();
    let want = values(&g["frames.scores"]);
    let mut scores = vec![0.0; batch.len()];
    for round in 0..2 {
        scorer
            .score_frames(&refs, batch, &mut scores)
            .expect("scores frames");
        let err = max_err(&scores, &want);
        eprintln!("{name}: frames max error {err:e} (round {round})");
        assert!(err <= TOL, "{name}: frame scores differ by {err:e}");
    }
    let m = batch.len() / frames.len();
    for (b, f) in frames.iter().enumerate() {
        let mut one = vec![0.0; m];
        scorer.score(f, batch.slice(b * m, m), &mut one).unwrap();
        let err = max_err(&one, &want[b * m..(b + 1) * m]);
        assert!(err <= TOL, "{name}: frame {b} alone differs by {err:e}");
    }
}

#[test]
fn small_matches_pytorch() {
    check("small", true, true);
}

#[test]
fn minimal_matches_pytorch_and_falls_back_per_frame() {
    check("minimal", false, false);
}

#[test]
fn drivor_size_matches_pytorch() {
    check("drivor", true, true);
    let scorer = TorchScorer::load(fixture("drivor.pt")).unwrap();
    assert_eq!(
        scorer.sub_score_names().unwrap(),
        [
            "no_at_fault_collisions",
            "drivable_area_compliance",
            "time_to_collision_within_bound",
            "ego_progress",
            "driving_direction_compliance",
            "comfort"
        ]
    );
}

#[test]
fn manifest_hashes_match() {
    let text = std::fs::read_to_string(fixture("manifest.json")).unwrap();
    let manifest: serde_json::Value = serde_json::from_str(&text).unwrap();
    let files = manifest["files"].as_object().expect("a files map");
    assert!(files.len() >= 6);
    for (name, digest) in files {
        let bytes = std::fs::read(fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let actual: String = Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(
            actual,
            digest.as_str().unwrap(),
            "{name} changed since export"
        );
    }
    // The checksum option accepts the manifest's digest.
    let digest = files["small.pt"].as_str().unwrap();
    TorchScorer::options()
        .expect_sha256(digest)
        .load(fixture("small.pt"))
        .expect("the manifest digest is the file's");
}

#[test]
fn scorer_and_features_are_send() {
    fn send<T: Send>() {}
    send::<TorchScorer>();
    send::<toad_scorer_torch::TorchFeatures>();
}

#[test]
fn stacked_features_follow_the_frames_passed() {
    let g = golden("small");
    let mut scorer = TorchScorer::load(fixture("small.pt")).unwrap();
    let a = scorer
        .encode(&observation(&g, "frames.observation.0."))
        .unwrap();
    let b = scorer
        .encode(&observation(&g, "frames.observation.1."))
        .unwrap();
    let traj = poses(&g["frames.trajectories"]);
    let m = 64;
    let batch = TrajectoryBatch::new(&traj[..2 * m * 8], 8).unwrap();
    let mut ab = vec![0.0; 2 * m];
    let mut ba = vec![0.0; 2 * m];
    scorer.score_frames(&[&a, &b], batch, &mut ab).unwrap();
    scorer.score_frames(&[&b, &a], batch, &mut ba).unwrap();
    // Frame order swapped, trajectories not: row block 0 is now scored against b.
    let mut b_first = vec![0.0; m];
    scorer.score(&b, batch.slice(0, m), &mut b_first).unwrap();
    let b_first: Vec<f32> = b_first.iter().map(|&v| v as f32).collect();
    assert!(max_err(&ba[..m], &b_first) <= TOL);
    assert_ne!(&ab[..m], &ba[..m]);
}
