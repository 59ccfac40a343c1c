//! Observation layouts: a module declares the tokens it reads, and a caller that states its own
//! never runs a module made for other tokens.

mod common;

use common::{fixture, fp32_relative, golden, max_relative, observation, poses, values};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::{TorchScorer, TorchScorerError as E};

const LAYOUT: &str = "toad-sim/2";

#[test]
fn the_declared_layout_is_read_and_accepted() {
    let scorer = TorchScorer::options()
        .expect_observation_layout(LAYOUT)
        .load(fixture("layout.pt"))
        .expect("the module declares toad-sim/2");
    assert_eq!(scorer.observation_layout(), Some(LAYOUT));
    // Without the option the declaration is only reported.
    let mut scorer = TorchScorer::load(fixture("layout.pt")).unwrap();
    assert_eq!(scorer.observation_layout(), Some(LAYOUT));
    let g = golden("layout");
    let features = scorer.encode(&observation(&g, "observation.")).unwrap();
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let mut scores = vec![0.0; batch.len()];
    scorer.score(&features, batch, &mut scores).unwrap();
    // float32 against PyTorch's export on another CPU; the fixture's deepest path (make_fixtures
    // `LayoutHead`): the token embedding (16), its mean over 61 tokens, the trajectory layer
    // (24) and the read-out (8).
    let relative = fp32_relative(16 + 61 + 24 + 8);
    assert!(max_relative(&scores, &values(&g["scores"]), relative) <= 1.0);
    let small = TorchScorer::load(fixture("small.pt")).unwrap();
    assert_eq!(small.observation_layout(), None);
}

#[test]
fn another_layout_is_refused() {
    let e = TorchScorer::options()
        .expect_observation_layout("toad-sim/1")
        .load(fixture("layout.pt"))
        .unwrap_err();
    match &e {
        E::ObservationLayout { expected, found } => {
            assert_eq!(expected, "toad-sim/1");
            assert_eq!(found.as_deref(), Some(LAYOUT));
        }
        other => panic!("{other}"),
    }
    let text = e.to_string();
    assert!(
        text.contains("`toad-sim/2`") && text.contains("`toad-sim/1`"),
        "{text}"
    );
    assert!(text.contains("re-export"), "{text}");
}

#[test]
fn a_module_without_a_layout_is_refused_when_one_is_expected() {
    for name in ["small.pt", "ensemble.pt", "minimal.pt"] {
        let e = TorchScorer::options()
            .expect_observation_layout(LAYOUT)
            .load(fixture(name))
            .unwrap_err();
        assert!(
            matches!(&e, E::ObservationLayout { found: None, expected } if expected == LAYOUT),
            "{name}: {e}"
        );
        let text = e.to_string();
        assert!(text.contains("declares no observation layout"), "{text}");
        assert!(
            text.contains("def observation_layout(self) -> str"),
            "{text}"
        );
    }
}

#[test]
fn the_layout_is_checked_before_anything_runs() {
    // minimal.pt has no set_weights: asking for weights alone fails with MissingMethod; with
    // a layout expected, the layout refusal comes first.
    let e = TorchScorer::options()
        .aggregation_weights(&[1.0; 6])
        .load(fixture("minimal.pt"))
        .unwrap_err();
    assert!(
        matches!(
            e,
            E::MissingMethod {
                method: "set_weights",
                ..
            }
        ),
        "{e}"
    );
    let e = TorchScorer::options()
        .aggregation_weights(&[1.0; 6])
        .expect_observation_layout(LAYOUT)
        .load(fixture("minimal.pt"))
        .unwrap_err();
    assert!(matches!(e, E::ObservationLayout { .. }), "{e}");
}

#[test]
fn a_layout_that_is_not_a_string_or_an_empty_expectation_is_refused() {
    let e = TorchScorer::load(fixture("bad/layout_not_a_string.pt")).unwrap_err();
    assert!(
        matches!(
            e,
            E::OutputType {
                method: "observation_layout",
                ..
            }
        ),
        "{e}"
    );
    let e = TorchScorer::options()
        .expect_observation_layout("  ")
        .load(fixture("layout.pt"))
        .unwrap_err();
    assert!(matches!(e, E::Setting(_)), "{e}");
}
