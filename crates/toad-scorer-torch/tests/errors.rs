//! Every way a module or a call can be wrong ends in a typed error (or a NaN score), never a
//! panic.

mod common;

use common::{fixture, golden, observation, poses};
use toad_kin::Pose;
use toad_reward::{RewardError, Scorer, TrajectoryBatch};
use toad_scorer_torch::tch::{Tensor, kind::FLOAT_CPU};
use toad_scorer_torch::{TorchScorer, TorchScorerError as E};

fn load_err(path: impl AsRef<std::path::Path>) -> E {
    TorchScorer::load(path).expect_err("must be refused")
}

fn bad(name: &str) -> std::path::PathBuf {
    fixture(&format!("bad/{name}.pt"))
}

fn line(n: usize, steps: usize) -> Vec<Pose> {
    (0..n)
        .flat_map(|i| (1..=steps).map(move |t| Pose::new(t as f64 * (1.0 + i as f64), 0.0, 0.0)))
        .collect()
}

fn small() -> (TorchScorer, toad_scorer_torch::TorchFeatures) {
    let g = golden("small");
    let mut s = TorchScorer::load(fixture("small.pt")).unwrap();
    let f = s
        .encode_observation(&observation(&g, "observation."))
        .unwrap();
    (s, f)
}

#[test]
fn missing_file() {
    let e = load_err(fixture("no_such_scorer.pt"));
    assert!(matches!(e, E::NotFound { .. }), "{e}");
    assert!(e.to_string().contains("does not exist"));
}

#[test]
fn unreadable_path() {
    let e = load_err(fixture("bad"));
    assert!(matches!(e, E::Io { .. }), "{e}");
}

#[test]
fn garbage_empty_and_truncated_files() {
    let dir = std::env::temp_dir().join(format!("toad-scorer-errors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = std::fs::read(fixture("small.pt")).unwrap();
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("empty", Vec::new()),
        ("text", b"this is not a TorchScript archive\n".to_vec()),
        ("half", good[..good.len() / 2].to_vec()),
        ("no-directory", good[..good.len() - 30].to_vec()),
    ];
    for (name, bytes) in cases {
        let path = dir.join(format!("{name}.pt"));
        std::fs::write(&path, bytes).unwrap();
        let e = load_err(&path);
        assert!(matches!(e, E::Corrupt { .. }), "{name}: {e}");
        assert!(
            !e.to_string().contains("Exception raised from"),
            "{name}: backtrace in {e}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn checksum_and_settings() {
    let e = TorchScorer::options()
        .expect_sha256("0".repeat(64))
        .load(fixture("small.pt"))
        .unwrap_err();
    assert!(matches!(e, E::Checksum { .. }), "{e}");
    let e = TorchScorer::options()
        .expect_sha256("abc")
        .load(fixture("small.pt"))
        .unwrap_err();
    assert!(matches!(e, E::Setting(_)), "{e}");
    let e = TorchScorer::options()
        .intra_op_threads(0)
        .load(fixture("small.pt"))
        .unwrap_err();
    assert!(matches!(e, E::Setting(_)), "{e}");
}

#[test]
fn missing_methods_are_named() {
    let e = load_err(bad("missing_encode"));
    assert!(
        matches!(
            e,
            E::MissingMethod {
                method: "encode",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("encode(*observation"), "{e}");
    // A billion poses used to make the dry run allocate 24 GB; a billion members are refused too.
    for (file, method) in [
        ("huge_num_poses", "num_poses"),
        ("huge_num_members", "num_members"),
    ] {
        let e = load_err(bad(file));
        assert!(
            matches!(e, E::OutputType { method: m, .. } if m == method),
            "{file}: {e}"
        );
        assert!(e.to_string().contains("1 ..= "), "{e}");
    }
    let e = load_err(bad("no_num_poses"));
    assert!(
        matches!(
            e,
            E::MissingMethod {
                method: "num_poses",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn wrong_output_type_shape_dtype() {
    let e = load_err(bad("not_a_tensor"));
    assert!(
        matches!(
            e,
            E::OutputType {
                method: "forward",
                ..
            }
        ),
        "{e}"
    );
    let e = load_err(bad("wrong_shape"));
    assert!(
        matches!(&e, E::OutputShape { method: "forward", got, .. } if got == &[2, 1]),
        "{e}"
    );
    let e = load_err(bad("wrong_dtype"));
    assert!(
        matches!(
            e,
            E::OutputDtype {
                method: "forward",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("Double"), "{e}");
    let e = load_err(bad("bad_frames"));
    assert!(
        matches!(
            e,
            E::OutputShape {
                method: "forward_frames",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn frames_must_agree_with_forward() {
    let e = load_err(bad("frames_disagree"));
    assert!(matches!(e, E::FramesDisagree { .. }), "{e}");
}

#[test]
fn sub_score_names_must_match_columns() {
    let e = load_err(bad("sub_score_names_mismatch"));
    assert!(
        matches!(
            e,
            E::SubScoreNames {
                names: 2,
                columns: 3
            }
        ),
        "{e}"
    );
}

#[test]
fn nan_features_are_refused() {
    let mut s = TorchScorer::load(fixture("small.pt")).unwrap();
    let scene = Tensor::zeros([16, 32], FLOAT_CPU);
    let _ = scene.get(3).get(5).fill_(f64::NAN);
    let e = s
        .encode_observation(&[scene, Tensor::zeros([11], FLOAT_CPU)])
        .unwrap_err();
    assert!(
        matches!(
            e,
            E::NonFiniteFeatures {
                count: 32,
                total: 512
            }
        ),
        "{e}"
    );
}

#[test]
fn a_bad_observation_is_a_module_error() {
    let mut s = TorchScorer::load(fixture("small.pt")).unwrap();
    // Wrong width, then a missing input.
    let e = s
        .encode_observation(&[
            Tensor::zeros([16, 7], FLOAT_CPU),
            Tensor::zeros([11], FLOAT_CPU),
        ])
        .unwrap_err();
    assert!(
        matches!(
            e,
            E::Module {
                method: "encode",
                ..
            }
        ),
        "{e}"
    );
    let e = s
        .encode_observation(&[Tensor::zeros([16, 32], FLOAT_CPU)])
        .unwrap_err();
    assert!(
        matches!(
            e,
            E::Module {
                method: "encode",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn a_module_that_raises_gives_its_message() {
    let mut s = TorchScorer::load(bad("throws")).unwrap();
    let f = s
        .encode_observation(&[Tensor::zeros([3], FLOAT_CPU)])
        .unwrap();
    let poses = line(9, 8);
    let mut scores = vec![0.0; 9];
    let e = s
        .score_batch(&f, TrajectoryBatch::new(&poses, 8).unwrap(), &mut scores)
        .unwrap_err();
    assert!(
        matches!(
            e,
            E::Module {
                method: "forward",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("at most 8 trajectories"), "{e}");
    // Through the Scorer trait it is a RewardError::Scorer carrying the typed error.
    let e = s
        .score(&f, TrajectoryBatch::new(&poses, 8).unwrap(), &mut scores)
        .unwrap_err();
    match &e {
        RewardError::Scorer {
            source: Some(src), ..
        } => assert!(src.downcast_ref::<E>().is_some()),
        other => panic!("unexpected {other}"),
    }
    // Smaller batches still work.
    let mut scores = vec![0.0; 8];
    s.score_batch(
        &f,
        TrajectoryBatch::new(&poses[..64], 8).unwrap(),
        &mut scores,
    )
    .unwrap();
}

#[test]
fn wrong_steps_and_buffer_lengths() {
    let (mut s, f) = small();
    let poses = line(4, 4);
    let mut scores = vec![0.0; 4];
    let e = s
        .score_batch(&f, TrajectoryBatch::new(&poses, 4).unwrap(), &mut scores)
        .unwrap_err();
    assert!(
        matches!(
            e,
            E::Steps {
                expected: 8,
                got: 4
            }
        ),
        "{e}"
    );
    let poses = line(4, 8);
    let mut scores = vec![0.0; 3];
    let e = s
        .score_batch(&f, TrajectoryBatch::new(&poses, 8).unwrap(), &mut scores)
        .unwrap_err();
    assert!(
        matches!(
            e,
            E::BufferLength {
                expected: 4,
                got: 3
            }
        ),
        "{e}"
    );
    let mut sub = vec![0.0; 5];
    let e = s
        .sub_scores(&f, TrajectoryBatch::new(&poses, 8).unwrap(), &mut sub)
        .unwrap_err();
    assert!(
        matches!(
            e,
            E::BufferLength {
                expected: 24,
                got: 5
            }
        ),
        "{e}"
    );
    // Through the trait, multi-frame shape errors keep toad-reward's variants.
    let mut scores = vec![0.0; 4];
    let e = s
        .score_frames(
            &[&f, &f, &f],
            TrajectoryBatch::new(&poses, 8).unwrap(),
            &mut scores,
        )
        .unwrap_err();
    assert!(matches!(e, RewardError::FrameSplit { .. }), "{e}");
    // An empty batch is fine.
    s.score_batch(&f, TrajectoryBatch::new(&[], 8).unwrap(), &mut [])
        .unwrap();
}

#[test]
fn frames_with_unstackable_features() {
    let mut s = TorchScorer::load(fixture("small.pt")).unwrap();
    let a = s
        .encode_observation(&[
            Tensor::zeros([16, 32], FLOAT_CPU),
            Tensor::zeros([11], FLOAT_CPU),
        ])
        .unwrap();
    let b = s
        .encode_observation(&[
            Tensor::zeros([10, 32], FLOAT_CPU),
            Tensor::zeros([11], FLOAT_CPU),
        ])
        .unwrap();
    let poses = line(4, 8);
    let mut scores = vec![0.0; 4];
    let e = s
        .score_frames_batch(
            &[&a, &b],
            TrajectoryBatch::new(&poses, 8).unwrap(),
            &mut scores,
        )
        .unwrap_err();
    assert!(matches!(e, E::FrameFeatures(_)), "{e}");
}

#[test]
fn no_sub_scores_on_minimal() {
    let mut s = TorchScorer::load(fixture("minimal.pt")).unwrap();
    let f = s
        .encode_observation(&[Tensor::zeros([5, 4], FLOAT_CPU)])
        .unwrap();
    let poses = line(2, 8);
    let e = s
        .sub_scores(&f, TrajectoryBatch::new(&poses, 8).unwrap(), &mut [0.0; 2])
        .unwrap_err();
    assert!(matches!(e, E::NoSubScores), "{e}");
}

#[test]
fn nan_scores_pass_through_and_are_counted() {
    let mut s = TorchScorer::load(bad("nan_scores")).unwrap();
    let f = s
        .encode_observation(&[Tensor::zeros([3], FLOAT_CPU)])
        .unwrap();
    // Trajectories 1 and 3 end behind the ego: the module gives them NaN.
    let mut poses = line(4, 8);
    for i in [1, 3] {
        for p in &mut poses[i * 8..(i + 1) * 8] {
            p.x = -p.x;
        }
    }
    let mut scores = vec![0.0; 4];
    s.score_batch(&f, TrajectoryBatch::new(&poses, 8).unwrap(), &mut scores)
        .unwrap();
    assert!(scores[0].is_finite() && scores[2].is_finite());
    assert!(scores[1].is_nan() && scores[3].is_nan());
    assert_eq!(s.last_non_finite(), 2);
    assert_eq!(s.stats().non_finite, 2);
    assert_eq!(s.stats().trajectories, 4);
}

#[test]
fn non_finite_poses_score_nan_without_spoiling_the_others() {
    let (mut s, f) = small();
    let g = golden("small");
    let mut poses = poses(&g["trajectories"]);
    let m = poses.len() / 8;
    let mut clean = vec![0.0; m];
    s.score_batch(&f, TrajectoryBatch::new(&poses, 8).unwrap(), &mut clean)
        .unwrap();
    poses[5 * 8 + 3].y = f64::NAN;
    poses[9 * 8].heading = f64::INFINITY;
    let mut scores = vec![0.0; m];
    s.score_batch(&f, TrajectoryBatch::new(&poses, 8).unwrap(), &mut scores)
        .unwrap();
    assert!(scores[5].is_nan() && scores[9].is_nan());
    assert!(
        scores
            .iter()
            .enumerate()
            .all(|(i, v)| i == 5 || i == 9 || v.is_finite())
    );
    assert_eq!(s.last_non_finite(), 2);
    assert_eq!(s.stats().non_finite_inputs, 2);
    s.reset_stats();
    assert_eq!(s.stats(), Default::default());
}

#[test]
fn module_time_counts_the_scoring_calls_and_nothing_else() {
    let (mut s, f) = small();
    assert_eq!(
        s.stats().module_time,
        std::time::Duration::ZERO,
        "the dry run at load is not counted"
    );
    let g = golden("small");
    let poses = poses(&g["trajectories"]);
    let m = poses.len() / 8;
    let mut scores = vec![0.0; m];
    let start = std::time::Instant::now();
    for _ in 0..3 {
        s.score_batch(&f, TrajectoryBatch::new(&poses, 8).unwrap(), &mut scores)
            .unwrap();
    }
    let wall = start.elapsed();
    let inside = s.stats().module_time;
    assert!(
        inside > std::time::Duration::ZERO && inside <= wall,
        "module time {inside:?} against {wall:?} around the calls"
    );
    // A refused call (wrong n_p) never reaches the module: no time added.
    let seven = &poses[..7 * (poses.len() / 7)];
    let mut seven_scores = vec![0.0; seven.len() / 7];
    assert!(
        s.score_batch(
            &f,
            TrajectoryBatch::new(seven, 7).unwrap(),
            &mut seven_scores
        )
        .is_err()
    );
    assert_eq!(s.stats().module_time, inside);
    s.reset_stats();
    assert_eq!(s.stats().module_time, std::time::Duration::ZERO);
}
