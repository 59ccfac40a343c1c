//! How often the generator's first draw of a scene is accepted (its expert has NC = DAC = 1) and
//! how often no draw of the eight is, per family and split.
//!
//! `cargo run -p toad-sim --release --example acceptance -- [scenes per family and split]`

use toad_sim::{Benchmark, Family, SceneEval, Split, generate::scene_seed};

fn main() -> Result<(), toad_sim::SimError> {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(40);
    let families = Family::ALL.len();
    println!("| split | family | scenes | first draw accepted | never accepted | agents (mean) |");
    println!("|---|---|---|---|---|---|");
    for split in [Split::Navtest, Split::Navhard] {
        let bench = Benchmark::new(split, n * families, 1);
        let scenes = bench.generate_all()?;
        let (mut all_first, mut all_never) = (0, 0);
        for (k, family) in Family::ALL.iter().enumerate() {
            let (mut first, mut never, mut agents, mut count) = (0, 0, 0, 0);
            for (i, s) in scenes.iter().enumerate().skip(k).step_by(families) {
                count += 1;
                agents += s.agents.len();
                // The first draw uses the scene's own seed; a redraw records another one.
                if s.id.seed == scene_seed(bench.seed, i as u64) {
                    first += 1;
                }
                let m = SceneEval::new(s.clone())?.score(&s.expert)?;
                if m.nc < 1.0 || m.dac < 1.0 {
                    never += 1;
                }
            }
            all_first += first;
            all_never += never;
            println!(
                "| {split:?} | {} | {count} | {:.1} % | {:.1} % | {:.1} |",
                family.name(),
                100.0 * first as f64 / count as f64,
                100.0 * never as f64 / count as f64,
                agents as f64 / count as f64
            );
        }
        println!(
            "| {split:?} | ALL | {} | {:.1} % | {:.1} % | |",
            scenes.len(),
            100.0 * all_first as f64 / scenes.len() as f64,
            100.0 * all_never as f64 / scenes.len() as f64
        );
    }
    Ok(())
}
