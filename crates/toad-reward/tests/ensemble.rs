//! Ensembles: the laws of mean − κ·std, non-finite members, shapes and typed errors.
use proptest::prelude::*;
use toad_kin::Pose;
use toad_reward::{
    Counting, Ensemble, FnScorer, MemberScorer, Members, RewardError, Scorer, TrajectoryBatch,
};

/// A member that reads its score off the trajectory: member `k` scores a trajectory with
/// `t[k].x`. A batch of M trajectories of N poses thus spells out any N × M score matrix.
#[derive(Debug, Clone, Copy)]
struct Column(usize);

impl Scorer for Column {
    type Observation = ();
    type Features = ();
    fn encode(&mut self, _: &()) -> Result<(), RewardError> {
        Ok(())
    }
    fn score(
        &mut self,
        _: &(),
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        for (s, t) in scores.iter_mut().zip(batch.iter()) {
            *s = t[self.0].x;
        }
        Ok(())
    }
}

/// Trajectories whose pose k holds member k's score: `matrix` is member-major N × M.
fn poses_of(matrix: &[Vec<f64>]) -> Vec<Pose> {
    let m = matrix[0].len();
    (0..m)
        .flat_map(|j| matrix.iter().map(move |row| Pose::new(row[j], 0.0, 0.0)))
        .collect()
}

fn ensemble(order: &[usize], kappa: f64) -> Ensemble<Members<Column>> {
    let members = Members::new(order.iter().map(|&k| Column(k)).collect()).unwrap();
    Ensemble::new(members, kappa).unwrap()
}

fn score(e: &mut Ensemble<Members<Column>>, poses: &[Pose], steps: usize) -> Vec<f64> {
    let batch = TrajectoryBatch::new(poses, steps).unwrap();
    let features = e.encode(&()).unwrap();
    let mut out = vec![0.0; batch.len()];
    e.score(&features, batch, &mut out).unwrap();
    out
}

/// mean − κ·std computed plainly (Σx/N, population variance).
fn reference(column: &[f64], kappa: f64) -> f64 {
    let n = column.len() as f64;
    let mean = column.iter().sum::<f64>() / n;
    let var = column.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    mean - kappa * var.sqrt()
}

/// Member-major N × M matrices with N in 1..=5 and M in 1..=12, of moderate values.
fn matrices() -> impl Strategy<Value = Vec<Vec<f64>>> {
    (1usize..=5, 1usize..=12)
        .prop_flat_map(|(n, m)| prop::collection::vec(prop::collection::vec(-1e3f64..1e3, m), n))
}

// Rounding: the mean is a sum of N terms, so orders of summation differ by a few ulps of the
// largest magnitude involved; 1e-12 relative to that is far above it and far below any real
// difference the laws could hide.
fn close(a: f64, b: f64, scale: f64) -> bool {
    (a - b).abs() <= 1e-12 * scale.max(1.0)
}

fn scale_of(matrix: &[Vec<f64>]) -> f64 {
    matrix.iter().flatten().fold(0.0f64, |s, x| s.max(x.abs()))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn kappa_zero_is_the_mean_and_kappa_gives_mean_minus_kappa_std(
        matrix in matrices(), kappa in 0.0f64..5.0,
    ) {
        let n = matrix.len();
        let order: Vec<usize> = (0..n).collect();
        let poses = poses_of(&matrix);
        let scale = scale_of(&matrix) * (1.0 + kappa);
        let mean = score(&mut ensemble(&order, 0.0), &poses, n);
        let pessimistic = score(&mut ensemble(&order, kappa), &poses, n);
        for j in 0..matrix[0].len() {
            let column: Vec<f64> = matrix.iter().map(|row| row[j]).collect();
            prop_assert!(close(mean[j], reference(&column, 0.0), scale), "{} vs {}", mean[j], reference(&column, 0.0));
            prop_assert!(close(pessimistic[j], reference(&column, kappa), scale));
        }
    }

    #[test]
    fn identical_members_give_the_member_score_for_any_kappa(
        row in prop::collection::vec(-1e6f64..1e6, 1..12), n in 1usize..6, kappa in 0.0f64..100.0,
    ) {
        let matrix = vec![row.clone(); n];
        let got = score(&mut ensemble(&vec![0; n], kappa), &poses_of(&matrix), n);
        prop_assert_eq!(got, row); // exactly: the mean is taken about the first member
    }

    #[test]
    fn the_score_does_not_increase_with_kappa(
        matrix in matrices(), a in 0.0f64..10.0, b in 0.0f64..10.0,
    ) {
        let (lo, hi) = (a.min(b), a.max(b));
        let n = matrix.len();
        let order: Vec<usize> = (0..n).collect();
        let poses = poses_of(&matrix);
        let s_lo = score(&mut ensemble(&order, lo), &poses, n);
        let s_hi = score(&mut ensemble(&order, hi), &poses, n);
        for (l, h) in s_lo.iter().zip(&s_hi) {
            prop_assert!(h <= l, "κ = {hi} gives {h}, above κ = {lo}'s {l}");
        }
    }

    #[test]
    fn permuting_members_changes_nothing(
        matrix in matrices(), kappa in 0.0f64..5.0, seed in any::<u64>(),
    ) {
        let n = matrix.len();
        let order: Vec<usize> = (0..n).collect();
        // A seeded Fisher–Yates shuffle of the member order.
        let mut shuffled = order.clone();
        let mut state = seed | 1;
        for i in (1..n).rev() {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            shuffled.swap(i, (state % (i as u64 + 1)) as usize);
        }
        let poses = poses_of(&matrix);
        let scale = scale_of(&matrix) * (1.0 + kappa);
        let a = score(&mut ensemble(&order, kappa), &poses, n);
        let b = score(&mut ensemble(&shuffled, kappa), &poses, n);
        for (x, y) in a.iter().zip(&b) {
            prop_assert!(close(*x, *y, scale), "{x} vs {y} for order {shuffled:?}");
        }
    }

    #[test]
    fn an_ensemble_of_one_is_the_member(
        xs in prop::collection::vec(prop_oneof![-1e300f64..1e300, Just(f64::NAN)], 1..16),
        kappa in 0.0f64..1e6,
    ) {
        let poses: Vec<Pose> = xs.iter().map(|&x| Pose::new(x, 0.0, 0.0)).collect();
        let got = score(&mut ensemble(&[0], kappa), &poses, 1);
        for (g, x) in got.iter().zip(&xs) {
            prop_assert!(g == x || (g.is_nan() && x.is_nan()), "{g} vs {x}");
        }
    }

    #[test]
    fn frames_equal_frame_by_frame(
        matrix in matrices(), frames in 1usize..4, kappa in 0.0f64..3.0,
    ) {
        // The same trajectories in each frame, shifted per frame so frames differ.
        let n = matrix.len();
        let shifted: Vec<Vec<f64>> = matrix
            .iter()
            .map(|row| (0..frames).flat_map(|b| row.iter().map(move |x| x + 10.0 * b as f64)).collect())
            .collect();
        let poses = poses_of(&shifted);
        let batch = TrajectoryBatch::new(&poses, n).unwrap();
        let mut e = ensemble(&(0..n).collect::<Vec<_>>(), kappa);
        let features: Vec<_> = (0..frames).map(|_| e.encode(&()).unwrap()).collect();
        let refs: Vec<_> = features.iter().collect();
        let mut together = vec![0.0; batch.len()];
        e.score_frames(&refs, batch, &mut together).unwrap();
        let m = matrix[0].len();
        prop_assert_eq!(e.last_member_scores().len(), n * batch.len());
        for b in 0..frames {
            let mut alone = vec![0.0; m];
            e.score(&features[b], batch.slice(b * m, m), &mut alone).unwrap();
            prop_assert_eq!(&together[b * m..(b + 1) * m], &alone[..]);
        }
    }
}

#[test]
fn member_scores_come_member_major() {
    let matrix = vec![vec![1.0, 2.0, 3.0], vec![4.0, 5.0, 6.0]];
    let poses = poses_of(&matrix);
    let batch = TrajectoryBatch::new(&poses, 2).unwrap();
    let mut members = Members::new(vec![Column(0), Column(1)]).unwrap();
    assert_eq!(members.members(), 2);
    let f = members.encode(&()).unwrap();
    let mut out = [0.0; 6];
    members.score_members(&f, batch, &mut out).unwrap();
    assert_eq!(out, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    // As a plain scorer, Members is the mean.
    let mut mean = [0.0; 3];
    members.score(&f, batch, &mut mean).unwrap();
    assert_eq!(mean, [2.5, 3.5, 4.5]);
    // Frames: B × N × m, frame by frame.
    let mut frames_out = [0.0; 6];
    let two = TrajectoryBatch::new(&poses[..4], 2).unwrap(); // trajectories 0 and 1
    members
        .score_members_frames(&[&f, &f], two, &mut frames_out[..4])
        .unwrap();
    assert_eq!(&frames_out[..4], &[1.0, 4.0, 2.0, 5.0]);
}

#[test]
fn a_non_finite_member_makes_the_sample_nan() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let matrix = vec![
            vec![1.0, 2.0, bad],
            vec![3.0, bad, 4.0],
            vec![5.0, 6.0, 7.0],
        ];
        for kappa in [0.0, 1.0] {
            let got = score(&mut ensemble(&[0, 1, 2], kappa), &poses_of(&matrix), 3);
            assert!(got[0].is_finite(), "{bad}, κ = {kappa}: {got:?}");
            assert!(
                got[1].is_nan() && got[2].is_nan(),
                "{bad}, κ = {kappa}: {got:?}"
            );
        }
    }
    // Finite members whose spread overflows: NaN too, never ±∞.
    let matrix = vec![vec![-f64::MAX], vec![f64::MAX]];
    let got = score(&mut ensemble(&[0, 1], 1.0), &poses_of(&matrix), 2);
    assert!(got[0].is_nan(), "{got:?}");
}

#[test]
fn bad_kappa_and_no_members_are_typed_errors() {
    let members = || Members::new(vec![Column(0)]).unwrap();
    for kappa in [-0.1, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let e = Ensemble::new(members(), kappa).unwrap_err();
        assert!(matches!(e, RewardError::Kappa { .. }), "{kappa}: {e}");
        assert!(e.to_string().contains("kappa"), "{e}");
    }
    let mut ok = Ensemble::new(members(), 0.0).unwrap();
    assert!(matches!(ok.set_kappa(-1.0), Err(RewardError::Kappa { .. })));
    assert_eq!(ok.kappa(), 0.0);
    ok.set_kappa(2.0).unwrap();
    assert_eq!(ok.kappa(), 2.0);
    assert_eq!(ok.members(), 1);
    let e = Members::<Column>::new(Vec::new()).unwrap_err();
    assert!(matches!(e, RewardError::NoMembers), "{e}");

    /// A member scorer that reports no members.
    #[derive(Debug)]
    struct Empty;
    impl Scorer for Empty {
        type Observation = ();
        type Features = ();
        fn encode(&mut self, _: &()) -> Result<(), RewardError> {
            Ok(())
        }
        fn score(
            &mut self,
            _: &(),
            _: TrajectoryBatch<'_>,
            _: &mut [f64],
        ) -> Result<(), RewardError> {
            Ok(())
        }
    }
    impl MemberScorer for Empty {
        fn members(&self) -> usize {
            0
        }
        fn score_members(
            &mut self,
            _: &(),
            _: TrajectoryBatch<'_>,
            _: &mut [f64],
        ) -> Result<(), RewardError> {
            Ok(())
        }
    }
    let e = Ensemble::new(Empty, 1.0).unwrap_err();
    assert!(matches!(e, RewardError::NoMembers), "{e}");
}

#[test]
fn shape_errors_are_typed() {
    let poses = poses_of(&[vec![1.0, 2.0, 3.0], vec![4.0, 5.0, 6.0]]);
    let batch = TrajectoryBatch::new(&poses, 2).unwrap();
    let mut e = ensemble(&[0, 1], 1.0);
    let f = e.encode(&()).unwrap();
    let err = e.score(&f, batch, &mut [0.0; 2]).unwrap_err();
    assert!(
        matches!(
            err,
            RewardError::ScoresLength {
                expected: 3,
                got: 2
            }
        ),
        "{err}"
    );
    let err = e.score_frames(&[&f, &f], batch, &mut [0.0; 3]).unwrap_err();
    assert!(matches!(err, RewardError::FrameSplit { .. }), "{err}");
    let err = e
        .inner_mut()
        .score_members(&f, batch, &mut [0.0; 3])
        .unwrap_err();
    assert!(
        matches!(
            err,
            RewardError::ScoresLength {
                expected: 6,
                got: 3
            }
        ),
        "{err}"
    );
    // Features of another ensemble (one member's worth) are refused, not misread.
    let mut three = ensemble(&[0, 1, 0], 1.0);
    let err = three.score(&f, batch, &mut [0.0; 3]).unwrap_err();
    assert!(matches!(err, RewardError::Scorer { .. }), "{err}");
    // An empty batch is fine.
    let empty = TrajectoryBatch::new(&[], 2).unwrap();
    e.score(&f, empty, &mut []).unwrap();
    e.score_frames(&[&f], empty, &mut []).unwrap();
}

#[test]
fn each_member_encodes_once_per_frame_and_scores_once_per_call() {
    let members: Vec<_> = (0..3)
        .map(|k| Counting::new(FnScorer::new(move |t: &[Pose]| t[0].x * k as f64)))
        .collect();
    let mut e = Ensemble::new(Members::new(members).unwrap(), 0.5).unwrap();
    let f = e.encode(&()).unwrap();
    let poses = [Pose::new(1.0, 0.0, 0.0), Pose::new(2.0, 0.0, 0.0)];
    let batch = TrajectoryBatch::new(&poses, 1).unwrap();
    let mut out = [0.0; 2];
    e.score(&f, batch, &mut out).unwrap();
    e.score(&f, batch, &mut out).unwrap();
    for member in e.inner().as_slice() {
        assert_eq!(
            (member.encodes(), member.calls(), member.trajectories()),
            (1, 2, 4)
        );
    }
    // Members 0, 1, 2 score 0, x, 2x: mean x, std x·√(2/3).
    assert!((out[1] - (2.0 - 0.5 * 2.0 * (2.0f64 / 3.0).sqrt())).abs() < 1e-12);
}
