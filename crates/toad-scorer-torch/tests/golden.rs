//! Each committed fixture, run through tch, reproduces the outputs PyTorch computed at export.

mod common;

use common::{
    Arch, fixture, golden, log_pdms_tolerance, observation, perturb_first_trajectory_layer,
    plain_tolerance, poses, sub_score_tolerance, values, worst,
};
use sha2::{Digest, Sha256};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::TorchScorer;

/// Aggregation weights the heads were exported with (make_fixtures.py: `HEADS`).
const WEIGHTS_V1: [f32; 6] = [1.0, 1.0, 0.0, 5.0, 5.0, 2.0];
const WEIGHTS_V2: [f32; 6] = [10.0, 13.0, 6.0, 14.0, 15.0, 2.0];

/// The fixtures' shapes (make_fixtures.py: `HEADS`, `Minimal`); `trajectories` is the golden
/// set size.
fn arch(name: &str) -> Arch {
    let head = |d_in, d, heads, blocks, scene_tokens, hidden| Arch {
        d_in,
        d,
        heads,
        scene_blocks: 0,
        blocks,
        scene_tokens,
        trajectories: 64,
        trajectory_in: 8 * 3,
        traj_hidden: hidden,
        score_hidden: hidden,
        mlp_ratio: 4,
    };
    match name {
        "small" => head(32, 32, 2, 2, 16, 64),
        "drivor" => head(384, 256, 1, 4, 64, 1024),
        // encode: mean of Linear(4 → 16) over 5 tokens; forward: Linear(24 → 16), tanh,
        // Linear(16 → 1).
        "minimal" => Arch {
            blocks: 0,
            traj_hidden: 0,
            score_hidden: 5,
            ..head(4, 16, 1, 0, 5, 0)
        },
        other => panic!("no architecture for {other}"),
    }
}

/// Per-trajectory tolerances of `scores` (the module's forward) for one frame: the aggregate's
/// when the head has sub-scores (computed here, for the scale only; their values are checked
/// against the golden where it has them), max(1, |y|)-relative otherwise.
fn score_tolerance(
    scorer: &mut TorchScorer,
    features: &toad_scorer_torch::TorchFeatures,
    batch: TrajectoryBatch<'_>,
    want: &[f32],
    weights: &[f32],
    relative: f64,
) -> Vec<f64> {
    match scorer.sub_score_names().map(<[String]>::to_vec) {
        Some(names) => {
            let mut sub = vec![0.0; batch.len() * names.len()];
            scorer.sub_scores(features, batch, &mut sub).unwrap();
            let sub: Vec<f32> = sub.iter().map(|&p| p as f32).collect();
            log_pdms_tolerance(&names, &sub, weights, relative)
        }
        None => plain_tolerance(want, relative),
    }
}

fn check(name: &str, expect_frames: bool, expect_sub_scores: bool) {
    let g = golden(name);
    let mut scorer = TorchScorer::load(fixture(&format!("{name}.pt"))).expect("loads");
    assert_eq!(scorer.supports_frames(), expect_frames);
    assert_eq!(scorer.sub_score_names().is_some(), expect_sub_scores);
    let steps = scorer.steps();
    let relative = arch(name).fp32_relative();
    let weights = if name == "drivor" {
        WEIGHTS_V2
    } else {
        WEIGHTS_V1
    };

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
        let b = values(b);
        let err = worst(&a, &b, &plain_tolerance(&b, relative));
        assert!(
            err <= 1.0,
            "{name}: features.{i} off by {err:.3} tolerances"
        );
    }

    // sub_scores
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, steps).unwrap();
    if let Some(names) = scorer.sub_score_names().map(<[String]>::to_vec) {
        let mut sub = vec![0.0; batch.len() * names.len()];
        scorer
            .sub_scores(&features, batch, &mut sub)
            .expect("sub-scores");
        let want = values(&g["sub_scores"]);
        let err = worst(&sub, &want, &sub_score_tolerance(&want, relative));
        assert!(err <= 1.0, "{name}: sub-scores off by {err:.3} tolerances");
    }

    // forward
    let mut scores = vec![0.0; batch.len()];
    scorer.score(&features, batch, &mut scores).expect("scores");
    let want = values(&g["scores"]);
    let tol = score_tolerance(&mut scorer, &features, batch, &want, &weights, relative);
    let err = worst(&scores, &want, &tol);
    eprintln!("{name}: forward off by {err:.2e} tolerances (relative {relative:.2e})");
    assert!(err <= 1.0, "{name}: scores off by {err:.3} tolerances");
    assert_eq!(scorer.last_non_finite(), 0);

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
    let m = batch.len() / frames.len();
    let tol: Vec<f64> = frames
        .iter()
        .enumerate()
        .flat_map(|(b, f)| {
            let part = batch.slice(b * m, m);
            score_tolerance(
                &mut scorer,
                f,
                part,
                &want[b * m..(b + 1) * m],
                &weights,
                relative,
            )
        })
        .collect();
    let mut scores = vec![0.0; batch.len()];
    for round in 0..2 {
        scorer
            .score_frames(&refs, batch, &mut scores)
            .expect("scores frames");
        let err = worst(&scores, &want, &tol);
        eprintln!("{name}: frames off by {err:.2e} tolerances (round {round})");
        assert!(
            err <= 1.0,
            "{name}: frame scores off by {err:.3} tolerances"
        );
    }
    for (b, f) in frames.iter().enumerate() {
        let mut one = vec![0.0; m];
        scorer.score(f, batch.slice(b * m, m), &mut one).unwrap();
        let rows = b * m..(b + 1) * m;
        let err = worst(&one, &want[rows.clone()], &tol[rows]);
        assert!(
            err <= 1.0,
            "{name}: frame {b} alone off by {err:.3} tolerances"
        );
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
    // Same machine, but one call of 2·64 rows against one of 64: the GEMMs have other shapes,
    // so other blockings and summation orders; the cross-CPU tolerance bounds that too.
    let b_first: Vec<f32> = b_first.iter().map(|&v| v as f32).collect();
    let relative = arch("small").fp32_relative();
    let tol = score_tolerance(
        &mut scorer,
        &b,
        batch.slice(0, m),
        &b_first,
        &WEIGHTS_V1,
        relative,
    );
    assert!(worst(&ba[..m], &b_first, &tol) <= 1.0);
    assert_ne!(&ab[..m], &ba[..m]);
}

#[test]
fn the_tolerances_still_catch_a_layer_off_by_a_tenth_of_a_percent() {
    for (name, weights) in [("small", WEIGHTS_V1), ("drivor", WEIGHTS_V2)] {
        let g = golden(name);
        let relative = arch(name).fp32_relative();
        let mut scorer = TorchScorer::load(fixture(&format!("{name}.pt"))).unwrap();
        let features = scorer.encode(&observation(&g, "observation.")).unwrap();
        let traj = poses(&g["trajectories"]);
        let batch = TrajectoryBatch::new(&traj, scorer.steps()).unwrap();
        let want = values(&g["scores"]);
        // The tolerance of the intact module (the scale comes from its own sub-scores).
        let tol = score_tolerance(&mut scorer, &features, batch, &want, &weights, relative);
        perturb_first_trajectory_layer(&scorer, 1.001);
        let mut scores = vec![0.0; batch.len()];
        scorer.score(&features, batch, &mut scores).unwrap();
        let err = worst(&scores, &want, &tol);
        eprintln!("{name}: a layer ×1.001 is off by {err:.1} tolerances");
        assert!(
            err > 2.0,
            "{name}: a 0.1 % weight change hides within the tolerance ({err})"
        );
    }
}
