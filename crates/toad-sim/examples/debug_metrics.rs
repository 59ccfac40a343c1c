//! Prints the sub-metrics of the expert and of PDM-Closed on a few scenes (a debugging aid).
use toad_sim::{Benchmark, MetricKind, PdmClosed, Planner, SceneEval, Split};

fn main() -> Result<(), toad_sim::SimError> {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(14);
    for split in [Split::Navtest, Split::Navhard] {
        for scene in Benchmark::new(split, n, 1).scenes() {
            let scene = SceneEval::new(scene?)?;
            let plan = PdmClosed {
                metric: MetricKind::Epdms,
            }
            .plan(&scene)?;
            for (name, t) in [("expert", &scene.expert), ("pdm", plan.base_trajectory())] {
                let m = scene.score(t)?;
                println!(
                    "{split:?} {:>14} {name:>6} v={:5.1} nc={} dac={} ddc={} ep={:.2} ep1={:.2} ttc={} ttc1={} lk={} c={} hc={} prog={:5.1} hz={:#b} pdms={:.2} epdms={:.2}",
                    scene.family.name(),
                    scene.ego.speed,
                    m.nc,
                    m.dac,
                    m.ddc,
                    m.ep,
                    m.ep_v1,
                    m.ttc,
                    m.ttc_v1,
                    m.lk,
                    m.c,
                    m.hc,
                    m.progress,
                    m.human_zero,
                    m.pdms(),
                    m.epdms()
                );
                if m.c == 0.0 {
                    println!("    comfort: {:?}", scene.comfort_checks(t.poses())?);
                }
            }
        }
    }
    Ok(())
}
