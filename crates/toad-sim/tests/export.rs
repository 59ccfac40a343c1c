//! The dataset exporter's row layout for the two scorer training sets (issue 5).

use toad_kin::{ComfortLimits, Horizon, KinematicModel, Pose, Trajectory};
use toad_sim::{
    Benchmark, ImitationFlaws, ImitationPlanner, MetricKind, OracleScorer, Planner, SceneEval,
    SimError, Split, Vocabulary,
    export::{DatasetConfig, MAX_ROWS_PER_SCENE, PerturbationBases, export_dataset},
    planners::SceneRanker,
};

/// Reads one tensor of a safetensors file as raw bytes plus its shape.
fn tensor(bytes: &[u8], name: &str) -> (Vec<u64>, Vec<u8>) {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let shape = header[name]["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let a = header[name]["data_offsets"][0].as_u64().unwrap() as usize;
    let b = header[name]["data_offsets"][1].as_u64().unwrap() as usize;
    (shape, bytes[8 + n + a..8 + n + b].to_vec())
}

fn i64s(b: &[u8]) -> Vec<i64> {
    b.chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("toad_sim_export_rows_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn the_generalising_set_holds_exactly_the_imitation_planners_proposals_then_perturbations() {
    let flaws = ImitationFlaws::default();
    let cfg = DatasetConfig {
        n_scenes: 3,
        seed: 41,
        from_vocabulary: 0,
        bases: PerturbationBases::Imitation {
            proposals: 5,
            flaws,
            seed: 9,
        },
        control_perturbations: 4,
        position_perturbations: 3,
        search_samples: 2,
        include_expert: false,
        ..DatasetConfig::default()
    };
    assert_eq!(cfg.per_scene(), 14);
    let path = temp("generalising.safetensors");
    let rows = export_dataset(&path, &cfg, &Vocabulary::cluster(8, 1, 1).unwrap()).unwrap();
    assert_eq!(rows, 42);
    let bytes = std::fs::read(&path).unwrap();
    let (shape, src) = tensor(&bytes, "source");
    assert_eq!(shape, vec![3, 14]);
    let expected: Vec<i64> = [vec![4; 5], vec![1; 4], vec![2; 3], vec![5; 2]].concat();
    for scene in i64s(&src).chunks(14) {
        assert_eq!(scene, expected.as_slice());
    }
    // The first rows are what the planner itself proposes for the scene (same seed).
    let (_, trajs) = tensor(&bytes, "trajectories");
    let trajs = f32s(&trajs);
    let bench = Benchmark::new(Split::Navtest, 3, 41);
    for i in 0..3 {
        let scene = SceneEval::new(bench.scene(i).unwrap()).unwrap();
        let mut planner = ImitationPlanner {
            proposals: 5,
            flaws,
            ranker: Box::new(SceneRanker(OracleScorer::exact(MetricKind::Pdms))),
            seed: 9,
        };
        let proposals = planner.plan(&scene).unwrap();
        for (j, t) in proposals.trajectories.iter().enumerate() {
            let row = &trajs[(i * 14 + j) * 24..(i * 14 + j + 1) * 24];
            for (k, p) in t.poses().iter().enumerate() {
                assert_eq!(row[3 * k], p.x as f32);
                assert_eq!(row[3 * k + 1], p.y as f32);
                assert_eq!(row[3 * k + 2], p.heading as f32);
            }
        }
        // Perturbations differ from every proposal.
        let perturbed = &trajs[(i * 14 + 5) * 24..(i * 14 + 6) * 24];
        assert!(proposals.trajectories.iter().all(|t: &Trajectory| {
            (t.poses()[7].x as f32 - perturbed[21]).abs()
                + (t.poses()[7].y as f32 - perturbed[22]).abs()
                > 0.0
        }));
        // The two search-like samples are distinct draws that BM can produce: BM⁻¹ recovers
        // controls inside the 1.5 × comfort box.
        let model = KinematicModel::new(Horizon::NAVSIM);
        let (lo, hi) = ComfortLimits::NUPLAN.control_box(1.5);
        let sample = |k: usize| -> Vec<Pose> {
            trajs[(i * 14 + k) * 24..(i * 14 + k + 1) * 24]
                .chunks(3)
                .map(|c| Pose::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2])))
                .collect()
        };
        assert_ne!(sample(12), sample(13));
        for k in [12, 13] {
            let u = model.invert(&sample(k), scene.ego.speed).unwrap();
            for c in &u {
                // f32 storage of the poses costs a little precision in the recovered controls.
                assert!(
                    c.accel >= lo.accel - 0.05 && c.accel <= hi.accel + 0.05,
                    "{c:?}"
                );
                assert!(c.yaw_rate.abs() <= hi.yaw_rate + 0.01, "{c:?}");
            }
        }
    }
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn the_fixed_vocabulary_set_holds_vocabulary_rows_only() {
    let vocab = Vocabulary::cluster(16, 1, 2).unwrap();
    let cfg = DatasetConfig {
        n_scenes: 2,
        from_vocabulary: 6,
        control_perturbations: 0,
        position_perturbations: 0,
        include_expert: false,
        ..DatasetConfig::default()
    };
    let path = temp("vocabulary.safetensors");
    assert_eq!(export_dataset(&path, &cfg, &vocab).unwrap(), 12);
    let bytes = std::fs::read(&path).unwrap();
    let (_, src) = tensor(&bytes, "source");
    assert!(i64s(&src).iter().all(|&s| s == 0));
    let (_, trajs) = tensor(&bytes, "trajectories");
    for row in f32s(&trajs).chunks(24) {
        let in_vocab = vocab.trajectories().iter().any(|t| {
            t.poses()
                .iter()
                .enumerate()
                .all(|(k, p)| row[3 * k] == p.x as f32 && row[3 * k + 1] == p.y as f32)
        });
        assert!(in_vocab, "every row is a vocabulary entry");
    }
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn empty_datasets_are_typed_errors() {
    let vocab = Vocabulary::cluster(8, 1, 2).unwrap();
    let none = DatasetConfig {
        from_vocabulary: 0,
        control_perturbations: 0,
        position_perturbations: 0,
        include_expert: false,
        ..DatasetConfig::default()
    };
    let path = temp("never.safetensors");
    assert!(matches!(
        export_dataset(&path, &none, &vocab),
        Err(SimError::InvalidArgument(_))
    ));
    let no_bases = DatasetConfig {
        from_vocabulary: 0,
        bases: PerturbationBases::Imitation {
            proposals: 0,
            flaws: ImitationFlaws::default(),
            seed: 1,
        },
        control_perturbations: 2,
        ..DatasetConfig::default()
    };
    assert!(matches!(
        export_dataset(&path, &no_bases, &vocab),
        Err(SimError::InvalidArgument(_))
    ));
    assert!(!path.exists(), "nothing is written on error");
}

/// A row count no one means (a subtraction that wrapped around upstream) is a typed error at
/// once, not an export that fills the memory; the largest allowed count is not refused for its
/// size.
#[test]
fn absurd_row_counts_are_typed_errors() {
    let vocab = Vocabulary::cluster(8, 1, 2).unwrap();
    let path = temp("absurd.safetensors");
    for wrapped in [usize::MAX, usize::MAX - 6, MAX_ROWS_PER_SCENE + 1] {
        let cfg = DatasetConfig {
            position_perturbations: wrapped,
            ..DatasetConfig::default()
        };
        let err = export_dataset(&path, &cfg, &vocab).unwrap_err();
        assert!(
            matches!(&err, SimError::InvalidArgument(m) if m.contains("at most 4096 rows")),
            "{err}"
        );
    }
    // Counts that each fit but sum beyond the bound.
    let cfg = DatasetConfig {
        control_perturbations: MAX_ROWS_PER_SCENE,
        position_perturbations: MAX_ROWS_PER_SCENE,
        ..DatasetConfig::default()
    };
    assert!(export_dataset(&path, &cfg, &vocab).is_err());
    assert!(!path.exists(), "nothing is written on error");
}

#[test]
fn closing_negatives_are_faster_than_a_proposal_and_leave_the_other_rows_alone() {
    let flaws = ImitationFlaws::default();
    let base = DatasetConfig {
        n_scenes: 3,
        seed: 41,
        from_vocabulary: 0,
        bases: PerturbationBases::Imitation {
            proposals: 1,
            flaws,
            seed: 9,
        },
        control_perturbations: 2,
        position_perturbations: 0,
        hard_negatives: 2,
        include_expert: false,
        ..DatasetConfig::default()
    };
    let with = DatasetConfig {
        closing_negatives: 3,
        ..base.clone()
    };
    assert_eq!(with.per_scene(), base.per_scene() + 3);
    let vocab = Vocabulary::cluster(8, 1, 1).unwrap();
    let (p0, p1) = (temp("without.safetensors"), temp("closing.safetensors"));
    export_dataset(&p0, &base, &vocab).unwrap();
    export_dataset(&p1, &with, &vocab).unwrap();
    let (b0, b1) = (std::fs::read(&p0).unwrap(), std::fs::read(&p1).unwrap());
    let (m0, m1) = (base.per_scene(), with.per_scene());
    let src = i64s(&tensor(&b1, "source").1);
    let t0 = f32s(&tensor(&b0, "trajectories").1);
    let t1 = f32s(&tensor(&b1, "trajectories").1);
    for s in 0..3 {
        assert_eq!(&src[s * m1..(s + 1) * m1], &[4, 1, 1, 6, 7, 12, 12, 12]);
        // Every earlier row is what the set without them holds (they draw last).
        assert_eq!(
            &t0[s * m0 * 24..(s + 1) * m0 * 24],
            &t1[s * m1 * 24..(s * m1 + m0) * 24]
        );
        // With one base, each goes farther in 4 s than the proposal it biases (+0.5 m/s² or
        // more from step 3 at the latest: at least ½·0.5·(2 s)² = 1 m).
        let proposal_x = t1[s * m1 * 24 + 21];
        for k in m0..m1 {
            let x = t1[(s * m1 + k) * 24 + 21];
            assert!(
                x > proposal_x + 0.9,
                "scene {s} row {k}: {x} vs {proposal_x}"
            );
        }
    }
    for p in [p0, p1] {
        std::fs::remove_file(p).unwrap();
    }
}

#[test]
fn perceived_targets_share_the_map_terms_and_differ_where_the_agents_move_otherwise() {
    // The perceived-world labels change only the agents: every column the agents cannot touch
    // (drivable area, direction, lane keeping, comfort) is the true one, row for row, while
    // collisions or time to collision differ somewhere (agents perceived with noise and moved
    // at constant velocity are not the true ones).
    let cfg = DatasetConfig {
        split: Split::Navhard,
        n_scenes: 12,
        seed: 77,
        from_vocabulary: 0,
        control_perturbations: 8,
        position_perturbations: 8,
        ..DatasetConfig::default()
    };
    let path = temp("perceived.safetensors");
    let rows = export_dataset(&path, &cfg, &Vocabulary::cluster(8, 1, 1).unwrap()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (shape, truth) = tensor(&bytes, "targets");
    let (perceived_shape, perceived) = tensor(&bytes, "perceived_targets");
    assert_eq!(shape, perceived_shape);
    let columns = toad_sim::export::TARGET_COLUMNS;
    let col = |name: &str| columns.iter().position(|c| *c == name).unwrap();
    let (truth, perceived) = (f32s(&truth), f32s(&perceived));
    assert_eq!(truth.len(), rows * columns.len());
    let mut agent_terms_differ = 0;
    for (t, p) in truth
        .chunks(columns.len())
        .zip(perceived.chunks(columns.len()))
    {
        for name in ["dac", "ddc", "lk", "c", "hc"] {
            assert_eq!(t[col(name)], p[col(name)], "{name}: {t:?} vs {p:?}");
        }
        if t[col("nc")] != p[col("nc")] || t[col("ttc")] != p[col("ttc")] {
            agent_terms_differ += 1;
        }
    }
    assert!(
        agent_terms_differ > 0,
        "the perceived world is the true one"
    );
    std::fs::remove_file(&path).unwrap();
}
