//! `select_fastest`: the fastest export of a head among those that rank like the reference.

mod common;

use common::{fixture, golden, observation, perturb_first_trajectory_layer, poses};
use toad_reward::TrajectoryBatch;
use toad_scorer_torch::{
    SelectOptions, TorchScorer, TorchScorerError, Variant, VariantReport, select_fastest,
};

fn load(name: &str) -> TorchScorer {
    TorchScorer::load(fixture(name)).expect("loads")
}

/// The chosen variant is accepted and no accepted variant was faster.
fn check_choice(chosen: usize, reports: &[VariantReport]) {
    assert!(reports[chosen].accepted, "{reports:?}");
    for r in reports.iter().filter(|r| r.accepted) {
        assert!(reports[chosen].call <= r.call, "{reports:?}");
    }
    for r in reports {
        assert!(r.call.as_nanos() > 0);
    }
}

#[test]
fn a_variant_that_ranks_otherwise_is_never_chosen() {
    let g = golden("small");
    let obs = observation(&g, "observation.");
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let scrambled = load("small.pt");
    // Negating the first trajectory layer keeps the module valid but scrambles its order.
    perturb_first_trajectory_layer(&scrambled, -1.0);
    let variants = vec![
        Variant::new("reference", load("small.pt")),
        Variant::new("same file", load("small.pt")),
        Variant::new("scrambled", scrambled),
    ];
    let selection =
        select_fastest(variants, &obs, batch, &SelectOptions::default().rounds(5)).unwrap();
    let r = &selection.reports;
    assert_eq!(r.len(), 3);
    assert_eq!(
        r.iter().map(|r| r.name.as_str()).collect::<Vec<_>>(),
        ["reference", "same file", "scrambled"]
    );
    assert_eq!((r[0].agreement, r[0].accepted), (1.0, true));
    assert!(
        (r[1].agreement - 1.0).abs() < 1e-12 && r[1].accepted,
        "{r:?}"
    );
    assert!(r[2].agreement < 0.9 && !r[2].accepted, "{r:?}");
    assert!(selection.chosen < 2);
    check_choice(selection.chosen, r);
    // The scorer handed back is the chosen one, and works.
    let mut scorer = selection.scorer;
    let features = scorer.encode_observation(&obs).unwrap();
    let mut scores = vec![0.0; batch.len()];
    scorer.score_batch(&features, batch, &mut scores).unwrap();
    assert!(scores.iter().all(|s| s.is_finite()));
}

#[test]
fn the_bf16_export_states_its_agreement_with_float32() {
    // drivor_bf16.pt needs AVX-512 (tests/bf16.rs checks the refusal elsewhere).
    let Ok(bf16) = TorchScorer::load(fixture("drivor_bf16.pt")) else {
        eprintln!("select: no bf16 head on this instruction set");
        return;
    };
    let g = golden("drivor_bf16");
    let obs = observation(&g, "observation.");
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let variants = vec![
        Variant::new("float32", load("drivor.pt")),
        Variant::new("bf16 network", bf16),
    ];
    let selection =
        select_fastest(variants, &obs, batch, &SelectOptions::default().rounds(5)).unwrap();
    let bf16 = &selection.reports[1];
    eprintln!("select: {:?}", selection.reports);
    // ≥ 0.99, not < 1: bf16's roundings differ between CPU kinds, and on some the 64 golden
    // trajectories may keep float32's order exactly (tests/bf16.rs checks that the scores differ).
    assert!(
        bf16.agreement >= 0.99,
        "bf16 ranks the golden trajectories with Spearman {} against float32",
        bf16.agreement
    );
    assert!(bf16.accepted);
    check_choice(selection.chosen, &selection.reports);
}

#[test]
fn bad_requests_are_typed_errors() {
    let g = golden("small");
    let obs = observation(&g, "observation.");
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let setting = |r: Result<_, TorchScorerError>, says: &str| match r {
        Err(TorchScorerError::Setting(m)) => assert!(m.contains(says), "{m}"),
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("accepted"),
    };
    let one = || vec![Variant::new("reference", load("small.pt"))];
    setting(
        select_fastest(Vec::new(), &obs, batch, &SelectOptions::default()),
        "at least one variant",
    );
    setting(
        select_fastest(one(), &obs, batch.slice(0, 4), &SelectOptions::default()),
        "at least 8 trajectories",
    );
    setting(
        select_fastest(
            one(),
            &obs,
            batch,
            &SelectOptions::default().min_agreement(1.5),
        ),
        "Spearman",
    );
    setting(
        select_fastest(one(), &obs, batch, &SelectOptions::default().rounds(0)),
        "timed round",
    );
    setting(
        select_fastest(one(), &obs, batch, &SelectOptions::default().frames(0)),
        "one frame",
    );
    // B frames per timed call: the same choice rules, the call now scores B × M rows.
    let two = vec![
        Variant::new("reference", load("small.pt")),
        Variant::new("same file", load("small.pt")),
    ];
    let one_frame = select_fastest(one(), &obs, batch, &SelectOptions::default().rounds(3))
        .unwrap()
        .reports[0]
        .call;
    let s = select_fastest(
        two,
        &obs,
        batch,
        &SelectOptions::default().rounds(3).frames(16),
    )
    .unwrap();
    assert!(
        s.reports
            .iter()
            .all(|r| r.accepted && (r.agreement - 1.0).abs() < 1e-12)
    );
    check_choice(s.chosen, &s.reports);
    eprintln!(
        "select: 1 frame {one_frame:?}, 16 frames {:?}",
        s.reports[0].call
    );
    // A wrong observation is the module's own error, not a panic.
    assert!(matches!(
        select_fastest(one(), &obs[..1], batch, &SelectOptions::default()),
        Err(TorchScorerError::Module {
            method: "encode",
            ..
        })
    ));
    // One variant: it is the choice.
    let s = select_fastest(one(), &obs, batch, &SelectOptions::default().rounds(2)).unwrap();
    assert_eq!(s.chosen, 0);
}
