//! Ensemble modules: N members in one TorchScript module, scored in one call, against the
//! member scores PyTorch computed at export; `Ensemble<TorchScorer>`; typed errors of broken
//! ensembles.

mod common;

use std::collections::HashMap;

use common::{fixture, fp32_relative, golden, max_relative, observation, poses, values};
use toad_kin::Pose;
use toad_reward::{Ensemble, MemberScorer, RewardError, Scorer, TrajectoryBatch};
use toad_scorer_torch::tch::Tensor;
use toad_scorer_torch::{TorchFeatures, TorchScorer, TorchScorerError as E};

const N: usize = 3;

/// The goldens come from PyTorch at export, on another CPU: the float32 tolerance of the
/// fixture's deepest path (make_fixtures.py `EnsembleHead` with `ENSEMBLE`: the scene neck
/// d_in = 32, the trajectory embedding n_p·3 = 24, the attention scores d = 16, the
/// softmax-weighted sum over S = 16 scene tokens, the read-out d = 16), relative to
/// max(1, |x|) (see tests/common).
fn tol() -> f64 {
    fp32_relative(32 + 24 + 16 + 16 + 16)
}

/// The tolerance of mean − κ·std over members that each carry `tol()`: the mean moves by at
/// most the largest member error, and so does the population std (it is 1-Lipschitz in the
/// largest coordinate change).
fn ensemble_tol(kappa: f64) -> f64 {
    (1.0 + kappa) * tol()
}

fn load() -> TorchScorer {
    TorchScorer::load(fixture("ensemble.pt")).expect("loads")
}

/// The golden frames: their features and the batch of their trajectories.
fn frames(
    scorer: &mut TorchScorer,
    g: &HashMap<String, Tensor>,
) -> (Vec<TorchFeatures>, Vec<Pose>) {
    let features = (0..)
        .map_while(|b| {
            let obs = observation(g, &format!("frames.observation.{b}."));
            (!obs.is_empty()).then(|| scorer.encode(&obs).expect("encodes"))
        })
        .collect();
    (features, poses(&g["frames.trajectories"]))
}

/// mean − κ·std (population) of each column of a member-major `n × m` block, in f64.
fn pessimistic(members: &[f32], n: usize, kappa: f64) -> Vec<f32> {
    let m = members.len() / n;
    (0..m)
        .map(|j| {
            let x: Vec<f64> = (0..n).map(|i| f64::from(members[i * m + j])).collect();
            let mean = x.iter().sum::<f64>() / n as f64;
            let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
            (mean - kappa * var.sqrt()) as f32
        })
        .collect()
}

#[test]
fn member_scores_match_pytorch() {
    let g = golden("ensemble");
    let mut scorer = load();
    assert_eq!(scorer.num_members(), Some(N));
    assert_eq!(MemberScorer::members(&scorer), N);
    assert!(scorer.supports_member_frames() && scorer.supports_frames());
    assert_eq!(scorer.observation_layout(), None);

    let features = scorer.encode(&observation(&g, "observation.")).unwrap();
    for (i, (got, want)) in features
        .tensors()
        .iter()
        .zip(&observation(&g, "features."))
        .enumerate()
    {
        let got: Vec<f64> = values(got).into_iter().map(f64::from).collect();
        assert!(
            max_relative(&got, &values(want), tol()) <= 1.0,
            "features.{i}"
        );
    }
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let m = batch.len();
    let mut members = vec![0.0; N * m];
    scorer
        .score_members(&features, batch, &mut members)
        .unwrap();
    let want = values(&g["member_scores"]);
    let err = max_relative(&members, &want, tol());
    eprintln!("member_scores max error {err:e}");
    assert!(err <= 1.0, "member scores off by {err:.3} tolerances");
    // The members really differ (else the ensemble tests below would prove little).
    assert!(
        want[..m]
            .iter()
            .zip(&want[m..2 * m])
            .any(|(a, b)| (a - b).abs() > 0.1)
    );

    // forward is the module's own scalar: for this export, the member mean.
    let mut scores = vec![0.0; m];
    scorer.score(&features, batch, &mut scores).unwrap();
    assert!(max_relative(&scores, &values(&g["scores"]), tol()) <= 1.0);

    // Several frames: one member_scores_frames call, [B, N, M].
    let (frames, frame_traj) = frames(&mut scorer, &g);
    let refs: Vec<_> = frames.iter().collect();
    let batch = TrajectoryBatch::new(&frame_traj, 8).unwrap();
    let mut out = vec![0.0; N * batch.len()];
    for round in 0..2 {
        scorer.score_members_frames(&refs, batch, &mut out).unwrap();
        let err = max_relative(&out, &values(&g["frames.member_scores"]), tol());
        assert!(
            err <= 1.0,
            "round {round}: frame member scores differ by {err:e}"
        );
    }
    let mut scores = vec![0.0; batch.len()];
    scorer.score_frames(&refs, batch, &mut scores).unwrap();
    assert!(max_relative(&scores, &values(&g["frames.scores"]), tol()) <= 1.0);
}

#[test]
fn ensemble_of_the_module_is_mean_minus_kappa_std_of_the_golden_members() {
    let g = golden("ensemble");
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let golden_members = values(&g["member_scores"]);
    let (frame_traj, frame_members) = (
        poses(&g["frames.trajectories"]),
        values(&g["frames.member_scores"]),
    );
    for kappa in [0.0, 0.5, 2.0] {
        let mut reward = Ensemble::new(load(), kappa).unwrap();
        assert_eq!(reward.members(), N);
        let features = reward.encode(&observation(&g, "observation.")).unwrap();
        let mut scores = vec![0.0; batch.len()];
        reward.score(&features, batch, &mut scores).unwrap();
        let want = pessimistic(&golden_members, N, kappa);
        let err = max_relative(&scores, &want, ensemble_tol(kappa));
        assert!(err <= 1.0, "κ = {kappa}: off by {err:.3} tolerances");
        if kappa == 0.0 {
            // The ensemble mean is the module's own forward, PyTorch's member mean.
            assert!(max_relative(&scores, &values(&g["scores"]), tol()) <= 1.0);
        } else {
            let mean = pessimistic(&golden_members, N, 0.0);
            assert!(scores.iter().zip(&mean).all(|(s, m)| *s < f64::from(*m)));
        }

        // Several frames: each frame's block of B × N × M combined on its own.
        let (frames, _) = frames(reward.inner_mut(), &g);
        let refs: Vec<_> = frames.iter().collect();
        let fb = TrajectoryBatch::new(&frame_traj, 8).unwrap();
        let m = fb.len() / frames.len();
        let mut scores = vec![0.0; fb.len()];
        reward.score_frames(&refs, fb, &mut scores).unwrap();
        for b in 0..frames.len() {
            let want = pessimistic(&frame_members[b * N * m..(b + 1) * N * m], N, kappa);
            let err = max_relative(&scores[b * m..(b + 1) * m], &want, ensemble_tol(kappa));
            assert!(
                err <= 1.0,
                "κ = {kappa}, frame {b}: off by {err:.3} tolerances"
            );
        }
    }
}

#[test]
fn one_module_call_per_batch() {
    let g = golden("ensemble");
    let mut reward = Ensemble::new(load(), 1.0).unwrap();
    let features = reward.encode(&observation(&g, "observation.")).unwrap();
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let mut scores = vec![0.0; batch.len()];
    reward.inner_mut().reset_stats();
    reward.score(&features, batch, &mut scores).unwrap();
    let stats = reward.inner().stats();
    assert_eq!((stats.calls, stats.trajectories), (1, 64), "{stats:?}");

    let (frames, frame_traj) = frames(reward.inner_mut(), &g);
    let refs: Vec<_> = frames.iter().collect();
    let batch = TrajectoryBatch::new(&frame_traj, 8).unwrap();
    let mut scores = vec![0.0; batch.len()];
    reward.inner_mut().reset_stats();
    for _ in 0..2 {
        reward.score_frames(&refs, batch, &mut scores).unwrap();
    }
    let stats = reward.inner().stats();
    assert_eq!(
        (stats.calls, stats.trajectories),
        (2, 2 * 3 * 64),
        "{stats:?}"
    );
}

#[test]
fn member_frames_equal_frame_by_frame() {
    let g = golden("ensemble");
    let mut scorer = load();
    let (frames, frame_traj) = frames(&mut scorer, &g);
    let refs: Vec<_> = frames.iter().collect();
    let batch = TrajectoryBatch::new(&frame_traj, 8).unwrap();
    let m = batch.len() / frames.len();
    let mut together = vec![0.0; N * batch.len()];
    scorer
        .score_members_frames(&refs, batch, &mut together)
        .unwrap();
    for (b, f) in frames.iter().enumerate() {
        let mut alone = vec![0.0; N * m];
        scorer
            .score_members(f, batch.slice(b * m, m), &mut alone)
            .unwrap();
        let alone: Vec<f32> = alone.iter().map(|&v| v as f32).collect();
        let err = max_relative(&together[b * N * m..(b + 1) * N * m], &alone, tol());
        assert!(err <= 1.0, "frame {b} differs by {err:e}");
    }
    // Frames swapped: the blocks follow the features passed, not the cache of the last call.
    let swapped = [refs[1], refs[0]];
    let two = batch.slice(0, 2 * m);
    let mut out = vec![0.0; N * 2 * m];
    scorer
        .score_members_frames(&swapped, two, &mut out)
        .unwrap();
    let mut first = vec![0.0; N * m];
    scorer
        .score_members(refs[1], batch.slice(0, m), &mut first)
        .unwrap();
    let first: Vec<f32> = first.iter().map(|&v| v as f32).collect();
    assert!(max_relative(&out[..N * m], &first, tol()) <= 1.0);
}

#[test]
fn without_member_scores_frames_members_score_frame_by_frame() {
    // layout.pt: two members, member_scores but no member_scores_frames.
    let g = golden("layout");
    let mut scorer = TorchScorer::load(fixture("layout.pt")).unwrap();
    assert_eq!(scorer.num_members(), Some(2));
    assert!(!scorer.supports_member_frames());
    let (frames, frame_traj) = frames(&mut scorer, &g);
    let refs: Vec<_> = frames.iter().collect();
    let batch = TrajectoryBatch::new(&frame_traj, 8).unwrap();
    let mut out = vec![0.0; 2 * batch.len()];
    scorer.reset_stats();
    scorer.score_members_frames(&refs, batch, &mut out).unwrap();
    assert_eq!(scorer.stats().calls, frames.len() as u64);
    let err = max_relative(&out, &values(&g["frames.member_scores"]), tol());
    assert!(err <= 1.0, "differs by {err:e}");
    let mut reward = Ensemble::new(scorer, 1.0).unwrap();
    let mut scores = vec![0.0; batch.len()];
    reward.score_frames(&refs, batch, &mut scores).unwrap();
    let m = batch.len() / frames.len();
    let want = values(&g["frames.member_scores"]);
    for b in 0..frames.len() {
        let want = pessimistic(&want[b * 2 * m..(b + 1) * 2 * m], 2, 1.0);
        assert!(max_relative(&scores[b * m..(b + 1) * m], &want, tol()) <= 1.0);
    }
}

#[test]
fn a_non_finite_pose_makes_every_member_and_the_ensemble_nan() {
    let g = golden("ensemble");
    let mut reward = Ensemble::new(load(), 0.5).unwrap();
    let features = reward.encode(&observation(&g, "observation.")).unwrap();
    let mut traj = poses(&g["trajectories"])[..4 * 8].to_vec();
    traj[2 * 8 + 3].y = f64::NAN; // trajectory 2
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let mut members = vec![0.0; N * 4];
    let scorer = reward.inner_mut();
    scorer.reset_stats();
    scorer
        .score_members(&features, batch, &mut members)
        .unwrap();
    for i in 0..N {
        let row = &members[i * 4..(i + 1) * 4];
        assert!(row[2].is_nan() && row.iter().filter(|s| s.is_finite()).count() == 3);
    }
    assert_eq!(scorer.last_non_finite(), 1);
    assert_eq!(
        (scorer.stats().non_finite, scorer.stats().non_finite_inputs),
        (1, 1)
    );
    let mut scores = [0.0; 4];
    reward.score(&features, batch, &mut scores).unwrap();
    assert!(scores[2].is_nan());
    assert!(scores.iter().filter(|s| s.is_finite()).count() == 3);
}

fn bad(name: &str) -> E {
    TorchScorer::load(fixture(&format!("bad/{name}.pt"))).expect_err("must be refused")
}

#[test]
fn broken_ensembles_are_refused_at_load_naming_the_method() {
    let e = bad("members_wrong_shape");
    assert!(
        matches!(&e, E::OutputShape { method: "member_scores", got, .. } if *got == [2, 3]),
        "{e}"
    );
    assert!(e.to_string().contains("[N, M] = [3, 2]"), "{e}");
    let e = bad("members_wrong_count");
    assert!(
        matches!(
            e,
            E::MemberCount {
                method: "member_scores",
                declared: 2,
                got: 3
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("num_members() says 2"), "{e}");
    let e = bad("members_without_count");
    assert!(
        matches!(
            e,
            E::MissingMethod {
                method: "num_members",
                ..
            }
        ),
        "{e}"
    );
    let e = bad("count_without_members");
    assert!(
        matches!(
            e,
            E::MissingMethod {
                method: "member_scores",
                ..
            }
        ),
        "{e}"
    );
    let e = bad("members_wrong_dtype");
    assert!(
        matches!(
            e,
            E::OutputDtype {
                method: "member_scores",
                ..
            }
        ),
        "{e}"
    );
    let e = bad("member_frames_disagree");
    assert!(matches!(e, E::MemberFramesDisagree { .. }), "{e}");
    assert!(e.to_string().contains("member_scores_frames"), "{e}");
}

#[test]
fn a_module_without_members_is_no_ensemble() {
    let g = golden("small");
    let mut scorer = TorchScorer::load(fixture("small.pt")).unwrap();
    assert_eq!(scorer.num_members(), None);
    assert_eq!(MemberScorer::members(&scorer), 0);
    let features = scorer.encode(&observation(&g, "observation.")).unwrap();
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj[..16], 8).unwrap();
    let e = scorer
        .score_members_batch(&features, batch, &mut [0.0; 2])
        .unwrap_err();
    assert!(matches!(e, E::NoMembers), "{e}");
    let e = MemberScorer::score_members(&mut scorer, &features, batch, &mut [0.0; 2]).unwrap_err();
    match &e {
        RewardError::Scorer {
            source: Some(source),
            ..
        } => assert!(
            matches!(source.downcast_ref::<E>(), Some(E::NoMembers)),
            "{e}"
        ),
        other => panic!("{other}"),
    }
    let e = scorer
        .score_members_frames(&[&features], batch, &mut [0.0; 2])
        .unwrap_err();
    assert!(matches!(e, RewardError::Scorer { .. }), "{e}");
    let e = Ensemble::new(scorer, 0.0).unwrap_err();
    assert!(matches!(e, RewardError::NoMembers), "{e}");
}

#[test]
fn wrong_buffers_are_typed_errors() {
    let g = golden("ensemble");
    let mut scorer = load();
    let features = scorer.encode(&observation(&g, "observation.")).unwrap();
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj[..4 * 8], 8).unwrap();
    let e = scorer
        .score_members_batch(&features, batch, &mut [0.0; 4])
        .unwrap_err();
    assert!(
        matches!(
            e,
            E::BufferLength {
                expected: 12,
                got: 4
            }
        ),
        "{e}"
    );
    let e = scorer
        .score_members_frames(&[&features, &features], batch, &mut [0.0; 4])
        .unwrap_err();
    assert!(
        matches!(
            e,
            RewardError::ScoresLength {
                expected: 12,
                got: 4
            }
        ),
        "{e}"
    );
    let e = scorer
        .score_members_frames(&[&features, &features, &features], batch, &mut [0.0; 12])
        .unwrap_err();
    assert!(matches!(e, RewardError::FrameSplit { .. }), "{e}");
    let short = TrajectoryBatch::new(&traj[..4 * 8], 4).unwrap();
    let e = scorer
        .score_members_batch(&features, short, &mut [0.0; 24])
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
    // An empty batch is no call.
    scorer.reset_stats();
    let empty = TrajectoryBatch::new(&[], 8).unwrap();
    scorer
        .score_members_batch(&features, empty, &mut [])
        .unwrap();
    assert_eq!(scorer.stats().calls, 0);
}

#[test]
fn the_ensemble_is_send() {
    fn send<T: Send>() {}
    send::<Ensemble<TorchScorer>>();
}

#[test]
fn separate_modules_are_members_too() {
    // Two copies of one head: identical members, so the ensemble is that head for any κ,
    // bit for bit (the mean is taken about the first member).
    let g = golden("small");
    let load_small = || TorchScorer::load(fixture("small.pt")).unwrap();
    let members = toad_reward::Members::new(vec![load_small(), load_small()]).unwrap();
    let mut reward = Ensemble::new(members, 3.0).unwrap();
    let features = reward.encode(&observation(&g, "observation.")).unwrap();
    assert_eq!(features.len(), 2);
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let mut scores = vec![0.0; batch.len()];
    reward.score(&features, batch, &mut scores).unwrap();
    let mut single = load_small();
    let f = single.encode(&observation(&g, "observation.")).unwrap();
    let mut want = vec![0.0; batch.len()];
    single.score(&f, batch, &mut want).unwrap();
    assert_eq!(scores, want);
}

#[test]
fn the_optimiser_searches_with_an_ensemble_reward() {
    use toad::{Control, Horizon, KinematicModel, Optimizer, Problem, ToadConfig, Trajectory};
    let g = golden("ensemble");
    let mut reward = Ensemble::new(load(), 1.0).unwrap();
    let features = reward.encode(&observation(&g, "observation.")).unwrap();
    let model = KinematicModel::new(Horizon::NAVSIM);
    let proposals: Vec<Trajectory> = (0..8)
        .map(|i| {
            let controls = vec![Control::new(-1.0 + 0.3 * i as f64, 0.02 * (i as f64 - 4.0)); 8];
            Trajectory::new(model.rollout(&controls, 6.0).unwrap().into_parts().0)
        })
        .collect();
    let mut toad = Optimizer::new(ToadConfig::default()).unwrap();
    reward.inner_mut().reset_stats();
    let outcome = toad
        .optimize(&mut reward, &features, &Problem::new(&proposals, 0, 6.0))
        .unwrap();
    assert!(outcome.scorer_error.is_none(), "{:?}", outcome.scorer_error);
    assert!(outcome.mean_value.is_finite() && outcome.base_score.is_finite());
    // One member_scores call per CEM iteration, and one for τ_mean and τ_base.
    let stats = reward.inner().stats();
    assert_eq!(
        stats.calls as usize,
        outcome.iterations.len() + 1,
        "{stats:?}"
    );
    assert_eq!(stats.trajectories as usize, outcome.evaluations);
}
