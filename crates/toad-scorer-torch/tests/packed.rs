//! The DrivoR-size heads whose oneDNN products read prepacked weights
//! (fixtures/scorers/make_packed.py): make_bf16.py's re-parameterised network, packing its
//! weights in its first `encode`. The float32 one reproduces PyTorch's export-time outputs
//! within float32's cross-CPU tolerance and scores like drivor.pt; the bf16 one computes what
//! drivor_bf16.pt computes (its golden) where oneDNN runs bf16, and is refused at load
//! elsewhere.

mod common;

use common::{
    BF16_STAGES, DRIVOR, assert_drivor_golden, assert_scores_like_drivor,
    bf16_inner_products_available, fixture, golden, observation, poses,
};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::{SelectOptions, TorchScorer, TorchScorerError, Variant, select_fastest};

fn load() -> TorchScorer {
    TorchScorer::load(fixture("drivor_packed.pt")).expect("loads")
}

#[test]
fn the_packed_head_reproduces_its_golden_outputs() {
    let g = golden("drivor_packed");
    let mut scorer = load();
    assert!(scorer.supports_frames());
    // The unpacked head's reduction count ([`DRIVOR`]) bounds this one's (fewer, shorter
    // products), so its float32 tolerance is a valid, slightly loose one here. Frames in one
    // call give the golden's per-frame scores too.
    assert_drivor_golden("packed", &mut scorer, &g, DRIVOR.fp32_relative());
}

#[test]
fn the_packed_head_scores_like_the_float32_head() {
    assert_scores_like_drivor("packed", "drivor_packed.pt", "drivor_packed");
}

/// Whether the module's first trajectory layer (`pos_w1`) holds a oneDNN-layout tensor.
fn first_layer_is_packed(module: &toad_scorer_torch::tch::CModule) -> bool {
    let params = module.named_parameters().expect("parameters");
    let (_, w) = params
        .iter()
        .find(|(name, _)| name == "pos_w1")
        .expect("a pos_w1 parameter");
    w.is_mkldnn()
}

#[test]
fn the_file_holds_plain_weights_and_the_load_packs_them() {
    // Packed layouts belong to one CPU's kernels, so the file must not hold them; the load's
    // dry run (its first encode) packs them.
    let raw = toad_scorer_torch::tch::CModule::load(fixture("drivor_packed.pt")).expect("loads");
    assert!(!first_layer_is_packed(&raw));
    assert!(first_layer_is_packed(load().module()));
}

#[test]
fn the_packed_head_scores_alike_however_often_it_has_encoded() {
    // Packing happens once: a scorer that has encoded one frame and one that has encoded many
    // score the golden inputs alike.
    let g = golden("drivor_packed");
    let obs = observation(&g, "observation.");
    let traj = poses(&g["trajectories"]);
    let mut first = load();
    let mut second = load();
    for _ in 0..3 {
        second.encode(&obs).unwrap();
    }
    let batch = TrajectoryBatch::new(&traj, first.steps()).unwrap();
    let (mut a, mut b) = (vec![0.0; batch.len()], vec![0.0; batch.len()]);
    let fa = first.encode(&obs).unwrap();
    first.score(&fa, batch, &mut a).unwrap();
    let fb = second.encode(&obs).unwrap();
    second.score(&fb, batch, &mut b).unwrap();
    assert_eq!(a, b);
}

#[test]
fn the_packed_bf16_head_computes_what_the_bf16_head_computes() {
    match TorchScorer::load(fixture("drivor_bf16_packed.pt")) {
        Ok(mut scorer) => {
            // drivor_bf16.golden.safetensors holds PyTorch's outputs of drivor_bf16.pt at its
            // export: the same function, the same bf16 roundings.
            let g = golden("drivor_bf16");
            assert_drivor_golden(
                "bf16 packed, against drivor_bf16's golden",
                &mut scorer,
                &g,
                DRIVOR.bf16_relative(BF16_STAGES),
            );
        }
        Err(e) if !bf16_inner_products_available() => {
            // Packing a bf16 weight (encode) or the product itself (forward) fails in the dry
            // run: a typed error, never a module that runs.
            assert!(
                matches!(&e, TorchScorerError::Module { method, .. }
                    if *method == "encode" || *method == "forward"),
                "without AVX-512 the packed bf16 head must be refused in its dry run: {e}"
            );
            eprintln!("bf16 packed: no bf16 inner products at this instruction set: {e}");
        }
        Err(e) => panic!("loads: {e}"),
    }
}

#[test]
fn select_fastest_measures_the_packed_export_like_any_other() {
    let g = golden("drivor_packed");
    let load_file = |file: &str| TorchScorer::load(fixture(file)).expect("loads");
    let variants = vec![
        Variant::new("float32", load_file("drivor.pt")),
        Variant::new("packed float32", load_file("drivor_packed.pt")),
    ];
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let selection = select_fastest(
        variants,
        &observation(&g, "observation."),
        batch,
        &SelectOptions::default().rounds(3),
    )
    .expect("selects");
    let packed = &selection.reports[1];
    assert_eq!(packed.name, "packed float32");
    assert!(packed.agreement >= 0.999, "{packed:?}");
    assert!(packed.accepted);
    assert!(selection.chosen < 2);
}
