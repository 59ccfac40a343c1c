use std::time::Instant;
use toad_sim::closed_loop::{PlannerDriver, run_episode};
use toad_sim::{Episodes, MetricKind, PdmClosed, Split, Subset, ImitationPlanner, ImitationFlaws, OracleScorer};

fn main() -> Result<(), toad_sim::SimError> {
    let n: usize = std::env::args().nth(1).map_or(9, |s| s.parse().unwrap());
    for split in [Split::Navtest, Split::Navhard] {
        let eps = Episodes::subset(split, Subset::Val, n, 20.0);
        for i in 0..n {
            let t = Instant::now();
            let ep = eps.episode(i)?;
            let gt = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let run = run_episode(&ep, &mut PlannerDriver(PdmClosed { metric: MetricKind::Pdms }))?;
            let pdm = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let run2 = run_episode(&ep, &mut PlannerDriver(ImitationPlanner { proposals: 16, flaws: ImitationFlaws::default(), ranker: Box::new(OracleScorer::noisy(MetricKind::Pdms, 0.1, 7)), seed: 3 }))?;
            let im = t.elapsed().as_secs_f64();
            println!("{split:?} {i} {:?} gen {gt:.3}s | pdm {:.3}s frames {} end {:?} score {:.3} rc {:.3} hd {:.3} nc {:.2} dac {:.2} ttc {:.2} com {:.2} | imit {:.3}s frames {} end {:?} hd {:.3} rc {:.3}",
                ep.family, pdm, run.frames.len(), run.end, run.metrics.score(), run.metrics.rc, run.metrics.hd_score(), run.metrics.nc(), run.metrics.dac(), run.metrics.ttc(), run.metrics.com(),
                im, run2.frames.len(), run2.end, run2.metrics.hd_score(), run2.metrics.rc);
        }
    }
    Ok(())
}
