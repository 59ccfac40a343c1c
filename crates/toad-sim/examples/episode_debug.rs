//! scratch
use std::time::Instant;
use toad_sim::{Episodes, MetricKind, PdmClosed, Planner, SceneEval, Split, Subset};
fn main() -> Result<(), toad_sim::SimError> {
    let i: usize = std::env::args().nth(1).map_or(8, |s| s.parse().unwrap());
    let eps = Episodes::subset(Split::Navtest, Subset::Val, 9, 20.0);
    let ep = eps.episode(i)?;
    let st = ep.start();
    println!("agents {} lanes {} area verts {:?}", ep.agents.len(), ep.map.lanes.len(), ep.map.areas.iter().map(|a| a.polygon.vertices().len()).collect::<Vec<_>>());
    let t = Instant::now();
    for _ in 0..10 { let _ = ep.frame(&st)?; }
    println!("frame {:.2} ms", t.elapsed().as_secs_f64() * 100.0);
    let scene = ep.frame(&st)?;
    println!("reactive {}", scene.agents.iter().filter(|a| matches!(a.reaction, toad_sim::scene::Reaction::Idm(_))).count());
    let t = Instant::now();
    for _ in 0..10 { let _ = SceneEval::new(scene.clone())?; }
    println!("sceneeval {:.2} ms", t.elapsed().as_secs_f64() * 100.0);
    let se = SceneEval::new(scene.clone())?;
    let t = Instant::now();
    let p = PdmClosed { metric: MetricKind::Pdms }.plan(&se)?;
    println!("plan first {:.2} ms", t.elapsed().as_secs_f64() * 1000.0);
    let t = Instant::now();
    for _ in 0..20 { let _ = se.score(p.base_trajectory())?; }
    println!("score {:.3} ms", t.elapsed().as_secs_f64() * 50.0);
    Ok(())
}
