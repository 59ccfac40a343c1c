//! The ablation's run on a few scenes: shards merged equal the whole run; the page from records.

use std::path::PathBuf;

use super::*;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A reduced page: every kind of row (vanilla, smoothing, re-scoring, search with a learned
/// scorer, the pessimistic ensemble, the noisy oracle) on the imitation planner, and the
/// single-trajectory planner on the other split, so both splits, pools and metrics run.
fn small_plan() -> Vec<TableSpec> {
    let toad = ToadConfig::default();
    let rows = gain_rows(&toad, true)
        .into_iter()
        .filter(|v| {
            v.name == "vanilla"
                || v.name.starts_with("+ smoothing")
                || v.name == "+ re-scoring w/ generalising"
                || v.name.starts_with("**+ TOAD")
                || v.name.contains("κ·std")
                || v.name.contains("noisy oracle")
        })
        .collect::<Vec<_>>();
    assert_eq!(rows.len(), 6);
    vec![
        TableSpec {
            title: GAIN,
            split: Split::Navhard,
            planner: PlannerKind::Imitation,
            variants: rows,
        },
        TableSpec {
            title: GAIN,
            split: Split::Navtest,
            planner: PlannerKind::Single,
            variants: vec![vanilla(), row("+ TOAD", toad, GENERALISING)],
        },
    ]
}

/// The records without their wall times (the one figure a rerun moves for reasons other than
/// arithmetic: machine load, thread placement).
fn untimed(mut records: Vec<SceneRecord>) -> Vec<SceneRecord> {
    for r in &mut records {
        r.millis = 0.0;
    }
    records
}

#[test]
fn two_shards_merged_equal_the_whole_run() {
    let scenes = 3;
    let plan = small_plan();
    let whole = untimed(run_plan(&root(), &plan, scenes, Shard::WHOLE).unwrap());
    // Shard 0 (scenes 0 and 2) on the default pool, shard 1 (scene 1) on one thread: neither
    // the other scenes nor the parallelism may change a scene's records.
    let first = run_plan(&root(), &plan, scenes, Shard::new(0, 2).unwrap()).unwrap();
    let second = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| run_plan(&root(), &plan, scenes, Shard::new(1, 2).unwrap()))
        .unwrap();
    assert!(first.iter().all(|r| r.scene_index != 1));
    assert!(second.iter().all(|r| r.scene_index == 1));
    let merged = untimed(merge(second.into_iter().chain(first).collect()).unwrap());

    assert_eq!(whole.len(), (6 + 2) * scenes);
    assert_eq!(merged, whole);
    let footer = "Machine: test.";
    let page = markdown(&whole, footer).unwrap();
    assert_eq!(markdown(&merged, footer).unwrap(), page);

    // The records say what happened.
    let vanilla = &whole[0];
    assert_eq!(
        (vanilla.choice.as_str(), vanilla.changed, vanilla.mean_score),
        ("vanilla", false, None)
    );
    assert!(
        whole
            .iter()
            .all(|r| r.score.is_finite() && (0.0..=1.0).contains(&r.score))
    );
    assert!(
        whole
            .iter()
            .filter(|r| r.variant == "+ re-scoring w/ generalising")
            .all(|r| match r.choice.as_str() {
                "proposal" => r.proposal.is_some() && r.changed,
                "base" => r.proposal.is_none() && !r.changed,
                _ => false,
            })
    );
    assert!(
        whole
            .iter()
            .filter(|r| r.variant.starts_with("**+ TOAD"))
            .all(|r| ["base", "mean"].contains(&r.choice.as_str()) && r.base_score.is_some())
    );
    assert_eq!(
        whole
            .iter()
            .map(|r| r.family.as_str())
            .take(3)
            .collect::<Vec<_>>(),
        ["FreeRoad", "LeadBraking", "CutIn"]
    );
    assert!(page.contains("## EPDMS: Navhard-like split"), "{page}");
    assert!(page.contains("## PDMS: Navtest-like split"), "{page}");
    assert!(page.contains("3 scenes."), "{page}");
}

fn synthetic(row_no: usize, scene: u64, score: f64) -> SceneRecord {
    SceneRecord {
        table_no: 0,
        table: "T".into(),
        split: "Navhard".into(),
        metric: "EPDMS".into(),
        planner: "p".into(),
        row_no,
        variant: ["vanilla", "better", "same"][row_no].into(),
        scene_index: scene,
        scenes: 20,
        scene_seed: scene,
        family: "CutIn".into(),
        score,
        nc: 1.0,
        dac: 1.0,
        ttc: 1.0,
        ep: score,
        c: 1.0,
        mean_score: None,
        base_score: None,
        choice: "vanilla".into(),
        proposal: None,
        changed: false,
        millis: 0.0,
    }
}

#[test]
fn the_page_is_computed_from_the_records() {
    let mut records = Vec::new();
    for k in 0..20u64 {
        let base = 0.5 + 0.02 * (k % 7) as f64;
        records.push(synthetic(0, k, base));
        // Better on every scene by 0.05 ± 0.01; the same on average.
        let wobble = if k % 2 == 0 { 0.01 } else { -0.01 };
        records.push(synthetic(1, k, base + 0.05 + wobble));
        records.push(synthetic(
            2,
            k,
            base + if k % 2 == 0 { 0.03 } else { -0.03 },
        ));
    }
    // Any order: the page sorts by table, row and scene.
    records.reverse();
    let page = markdown(&records, "end").unwrap();
    let rows: Vec<&str> = page.lines().filter(|l| l.starts_with("| ")).collect();
    assert_eq!(rows.len(), 4, "{page}");
    assert!(rows.iter().all(|r| r.matches('|').count() == 14), "{page}");
    let better = rows[2];
    assert!(better.starts_with("| better |"), "{page}");
    assert!(
        better.contains("| +5.0 ± 0.2 ▲ | [+4.") && better.contains("] * |"),
        "{better}"
    );
    let same = rows[3];
    assert!(
        same.contains("| +0.0 ± 0.7 | [") && !same.contains('*'),
        "{same}"
    );
    assert!(rows[1].contains("| +0.0 ± 0.0 | [+0.0, +0.0] |"), "{page}");
    assert!(page.ends_with("end\n"));
    assert!(page.contains("Generated by `cargo xtask ablate --scenes 20`"));
    // No vanilla row: an error, not a panic.
    let no_vanilla: Vec<SceneRecord> = records.into_iter().filter(|r| r.row_no != 0).collect();
    assert!(markdown(&no_vanilla, "").is_err());
    assert!(markdown(&[], "").is_err());
}
