//! Writes one SVG per scenario family into `docs/benchmark/` (run from the workspace root):
//! `cargo run -p toad-sim --example render_families`. Optional arguments: another output folder,
//! a seed and a split (`navhard`), for looking at more scenes (each family's scene is the first
//! of that family in the sequence).

use std::path::PathBuf;

use toad_sim::{Benchmark, Family, SceneEval, Split, export::render_svg};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().unwrap_or_else(|| "docs/benchmark".into()));
    let seed: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(2026);
    let split = match args.next().as_deref() {
        Some("navhard") => Split::Navhard,
        _ => Split::Navtest,
    };
    std::fs::create_dir_all(&out)?;
    let bench = Benchmark::new(split, Family::ALL.len(), seed);
    for scene in bench.scenes() {
        let scene = SceneEval::new(scene?)?;
        // Blue: the reference planner (PDM-Closed analogue); green: the expert.
        let svg = render_svg(&scene, &[scene.reference_trajectory().clone()]);
        let path = out.join(format!("{}.svg", scene.family.name()));
        std::fs::write(&path, svg)?;
        println!("{}", path.display());
    }
    Ok(())
}
