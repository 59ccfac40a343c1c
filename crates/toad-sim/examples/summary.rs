//! Prints mean PDMS / EPDMS per family and planner on a few scenes of each split.
//!
//! `cargo run -p toad-sim --release --example summary -- [scenes per split]`

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use toad_sim::{
    Benchmark, ImitationFlaws, ImitationPlanner, MetricKind, OracleScorer, PdmClosed, Planner,
    SingleTrajectoryPlanner, Split, Vocabulary, VocabularyPlanner,
};

fn main() -> Result<(), toad_sim::SimError> {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(70);
    let t = Instant::now();
    let vocab = Arc::new(Vocabulary::cluster(1024, 5, 7)?);
    eprintln!("vocabulary: {:.2} s", t.elapsed().as_secs_f64());
    for split in [Split::Navtest, Split::Navhard] {
        let t = Instant::now();
        let scenes = Benchmark::new(split, n, 1).generate_all()?;
        eprintln!(
            "{split:?}: generated {n} scenes in {:.2} s",
            t.elapsed().as_secs_f64()
        );
        let mut planners: Vec<Box<dyn Planner>> = vec![
            Box::new(PdmClosed {
                metric: MetricKind::Epdms,
            }),
            Box::new(VocabularyPlanner {
                vocabulary: vocab.clone(),
                ranker: Box::new(OracleScorer::noisy(MetricKind::Epdms, 0.1, 3)),
            }),
            Box::new(ImitationPlanner {
                proposals: 8,
                flaws: ImitationFlaws::default(),
                ranker: Box::new(OracleScorer::noisy(MetricKind::Epdms, 0.1, 3)),
                seed: 5,
            }),
            Box::new(SingleTrajectoryPlanner {
                flaws: ImitationFlaws::default(),
                seed: 5,
            }),
        ];
        // family -> row -> (pdms sum, epdms sum, count)
        let mut table: BTreeMap<(String, String), (f64, f64, usize)> = BTreeMap::new();
        for scene in &scenes {
            let fam = scene.family.name().to_string();
            let mut rows = vec![("expert".to_string(), scene.expert.clone())];
            for p in planners.iter_mut() {
                let plan = p.plan(scene)?;
                rows.push((p.name().to_string(), plan.base_trajectory().clone()));
            }
            for (name, traj) in rows {
                let m = scene.score(&traj)?;
                for key in [
                    (fam.clone(), name.clone()),
                    ("ALL".to_string(), name.clone()),
                ] {
                    let e = table.entry(key).or_insert((0.0, 0.0, 0));
                    e.0 += m.pdms();
                    e.1 += m.epdms();
                    e.2 += 1;
                }
            }
        }
        println!("== {split:?} ({n} scenes) ==");
        for ((fam, name), (p, e, c)) in &table {
            println!(
                "{fam:>15} {name:>12}  PDMS {:6.3}  EPDMS {:6.3}  (n={c})",
                p / *c as f64,
                e / *c as f64
            );
        }
    }
    Ok(())
}
