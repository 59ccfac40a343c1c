//! Writes one SVG per scenario family into `docs/benchmark/` (run from the workspace root):
//! `cargo run -p toad-sim --example render_families`.

use std::path::Path;

use toad_sim::{Benchmark, Family, Split, render_svg};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = Path::new("docs/benchmark");
    std::fs::create_dir_all(out)?;
    let bench = Benchmark::new(Split::Navtest, Family::ALL.len(), 2026);
    for scene in bench.scenes() {
        let scene = scene?;
        // Blue: the reference planner (PDM-Closed analogue); green: the expert.
        let svg = render_svg(&scene, &[scene.reference_trajectory().clone()]);
        let path = out.join(format!("{}.svg", scene.family.name()));
        std::fs::write(&path, svg)?;
        println!("{}", path.display());
    }
    Ok(())
}
