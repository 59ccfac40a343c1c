//! The ablation's run on a few scenes: shards merged equal the whole run; the page from records.

use std::path::PathBuf;

use super::*;
use crate::plot::PlotFiles;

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
    let plan: Vec<&TableSpec> = plan.iter().collect();
    let run = |shard| run_plan(&root(), &plan, scenes, shard, Subset::Test);
    let whole = untimed(run(Shard::WHOLE).unwrap());
    // Shard 0 (scenes 0 and 2) on the default pool, shard 1 (scene 1) on one thread: neither
    // the other scenes nor the parallelism may change a scene's records.
    let first = run(Shard::new(0, 2).unwrap()).unwrap();
    let second = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| run(Shard::new(1, 2).unwrap()))
        .unwrap();
    assert!(first.iter().all(|r| r.scene_index != 1));
    assert!(second.iter().all(|r| r.scene_index == 1));
    let merged = untimed(merge(second.into_iter().chain(first).collect()).unwrap());

    assert_eq!(whole.len(), (6 + 2) * scenes);
    assert_eq!(merged, whole);
    let footer = "Machine: test.";
    let page = markdown(&whole, footer, &AblationFigures::default()).unwrap();
    assert_eq!(
        markdown(&merged, footer, &AblationFigures::default()).unwrap(),
        page
    );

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
        subset: "Test".into(),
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
    let page = markdown(&records, "end", &AblationFigures::default()).unwrap();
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
    assert!(markdown(&no_vanilla, "", &AblationFigures::default()).is_err());
    assert!(markdown(&[], "", &AblationFigures::default()).is_err());
}

/// A small M/K/E table by hand: vanilla, three M rows, two K rows and two E rows on 6 scenes.
fn sweep_records() -> Vec<SceneRecord> {
    let variants = [
        ("vanilla", 0.60, 0.0),
        ("M = 8, E = 1", 0.63, 3.0),
        ("M = 32, E = 4", 0.66, 10.0),
        ("M = 128, E = 16", 0.68, 40.0),
        ("K = 1", 0.62, 2.0),
        ("K = 5", 0.67, 12.0),
        ("E = 2", 0.64, 11.0),
        ("E = 8", 0.665, 12.5),
    ];
    let mut records = Vec::new();
    for (row_no, (variant, score, millis)) in variants.into_iter().enumerate() {
        for k in 0..6u64 {
            let wobble = 0.01 * (k % 3) as f64 - 0.01;
            records.push(SceneRecord {
                table_no: 7,
                table: SWEEP_TABLE.into(),
                variant: variant.into(),
                score: score + wobble,
                millis: millis * (1.0 + wobble),
                ..synthetic(0, k, 0.0)
            });
            records.last_mut().unwrap().row_no = row_no;
        }
    }
    records
}

/// The SVG's filled circles (plotters writes a filled circle as an outline and a fill).
fn filled_circles(svg: &str) -> usize {
    svg.lines()
        .filter(|l| l.starts_with("<circle") && !l.contains("fill=\"none\""))
        .count()
}

#[test]
fn the_sweep_figures_are_drawn_from_the_records_and_linked_only_when_written() {
    let dir = std::env::temp_dir().join(format!("toad-ablate-figures-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let records = sweep_records();
    let figures = ablation_figures(&records, &dir).unwrap();
    let sweeps = figures.sweeps.as_ref().expect("the sweeps figure");
    let cost = figures.cost.as_ref().expect("the cost figure");
    assert_eq!(sweeps.svg, dir.join("ablation_sweeps.svg"));
    assert_eq!(cost.svg, dir.join("ablation_cost.svg"));
    let svg = std::fs::read_to_string(&sweeps.svg).unwrap();
    // One circle per swept row (3 M, 2 K, 2 E), three panels, vanilla in each.
    assert_eq!(filled_circles(&svg), 7, "{svg}");
    for title in ["M (samples)", "K (iterations)", "E (elites)"] {
        assert_eq!(svg.matches(title).count(), 1, "{title}");
    }
    assert_eq!(svg.matches("vanilla 60.0").count(), 3);
    let svg = std::fs::read_to_string(&cost.svg).unwrap();
    // Every TOAD row as a point with its label; vanilla as the line.
    assert_eq!(filled_circles(&svg), 7, "{svg}");
    for variant in ["M = 128, E = 16", "K = 1", "E = 8"] {
        assert!(svg.contains(variant), "{variant}");
    }
    assert_eq!(svg.matches("vanilla 60.0").count(), 1);
    if let Some(png) = &sweeps.png {
        assert!(png.exists() && cost.png.as_ref().is_some_and(|p| p.exists()));
    }

    // The page links what was written, under the M, K and E table, relative to itself.
    let page = markdown(&records, "end", &figures).unwrap();
    assert!(page.contains("ablation_sweeps.svg)"), "{page}");
    assert!(page.contains("ablation_cost.svg)"), "{page}");
    assert!(!page.contains(&dir.display().to_string()), "{page}");
    let table = page.find(&format!("### {SWEEP_TABLE}")).unwrap();
    assert!(page.find("![metric against M, K and E]").unwrap() > table);
    // Without figures: no links.
    let bare = markdown(&records, "end", &AblationFigures::default()).unwrap();
    assert!(!bare.contains("ablation_sweeps") && !bare.contains("ablation_cost"));

    // Records without the table (or none): no figure, no error.
    let other: Vec<SceneRecord> = (0..4).map(|k| synthetic(0, k, 0.5)).collect();
    let empty = dir.join("empty");
    assert_eq!(
        ablation_figures(&other, &empty).unwrap(),
        AblationFigures::default()
    );
    assert_eq!(
        ablation_figures(&[], &empty).unwrap(),
        AblationFigures::default()
    );
    assert!(!empty.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_cem_evolution_figure_is_linked_under_the_table_it_was_drawn_from() {
    // Two gain tables on the imitation planner, one per split: the figure's scenes come from
    // the navhard-like one, so its link goes there and nowhere else.
    let mut records = Vec::new();
    for (table_no, split) in [(0, "Navhard"), (1, "Navtest")] {
        for k in 0..3 {
            for (row_no, variant) in [(0, "vanilla"), (1, TOAD_ROW)] {
                records.push(SceneRecord {
                    table_no,
                    table: GAIN.into(),
                    split: split.into(),
                    planner: "imitation".into(),
                    row_no,
                    variant: variant.into(),
                    ..synthetic(0, k, 0.5 + 0.1 * row_no as f64)
                });
            }
        }
    }
    let png = PathBuf::from("somewhere/cem_evolution.png");
    let figures = AblationFigures {
        evolution: Some(PlotFiles {
            svg: png.with_extension("svg"),
            png: Some(png),
            warning: None,
        }),
        ..AblationFigures::default()
    };
    let page = markdown(&records, "end", &figures).unwrap();
    let link =
        "![the CEM's evolution on three scenes](cem_evolution.png) ([SVG](cem_evolution.svg))";
    assert_eq!(page.matches(link).count(), 1, "{page}");
    let navhard = page.find("## EPDMS: Navhard-like split").unwrap();
    let navtest = page.find("## EPDMS: Navtest-like split").unwrap();
    let at = page.find(link).unwrap();
    assert!(navhard < at && at < navtest, "{page}");
    let bare = markdown(&records, "end", &AblationFigures::default()).unwrap();
    assert!(!bare.contains("cem_evolution"));
}

/// The vocabulary settings table: vanilla, the preset, then the preset with exactly one of K
/// or λa changed, each value once and never the preset's own, the paper's K = 100 among them,
/// all with the generalising reward; that selection swaps only the vocabulary planner's tables
/// on the validation scenes.
#[test]
fn the_vocabulary_settings_table_changes_one_setting_of_the_preset_per_row() {
    let preset = ToadConfig::fixed_vocabulary();
    let rows = vocabulary_settings_rows();
    assert_eq!(rows[0].name, "vanilla");
    let searched: Vec<(&str, &ToadConfig)> = rows[1..]
        .iter()
        .map(|v| match &v.method {
            Method::Search(config) => (v.name.as_str(), config),
            _ => panic!("{} does not search", v.name),
        })
        .collect();
    assert_eq!(searched[0].1, &preset);
    for (name, config) in &searched[1..] {
        let mut restored = (*config).clone();
        restored.iterations = preset.iterations;
        restored.objective.anchor_weight = preset.objective.anchor_weight;
        assert_eq!(restored, preset, "{name} changes more than K or λa");
        let changed = usize::from(config.iterations != preset.iterations)
            + usize::from(config.objective.anchor_weight != preset.objective.anchor_weight);
        assert_eq!(changed, 1, "{name}");
    }
    assert!(searched.iter().any(|(_, c)| c.iterations == 100));
    // K ∈ {5, 20, 100} and λa ∈ {2, 8} less the preset's own values.
    let ks = [5, 20, 100]
        .iter()
        .filter(|&&k| k != preset.iterations)
        .count();
    let anchors = [2.0, 8.0]
        .iter()
        .filter(|&&a| a != preset.objective.anchor_weight)
        .count();
    assert_eq!(rows.len(), 2 + ks + anchors);
    assert!(rows.iter().all(|v| v.reward == GENERALISING));

    let selection = Selection::VOCABULARY_SETTINGS;
    assert_eq!(selection.subset, Subset::Val);
    let plan = full_plan(&selection);
    for spec in plan.iter().filter(|t| selection.has(t.planner)) {
        assert_eq!(spec.planner, PlannerKind::Vocabulary);
        assert_eq!(spec.title, VOCABULARY_SETTINGS_TABLE);
    }
    let page = full_plan(&Selection::PAGE);
    assert!(page.iter().all(|t| t.title != VOCABULARY_SETTINGS_TABLE));
}
