//! The CEM finds the optimum of smooth test problems from a warm start.

use toad_cem::{Cem, CemConfig, PerSample};

fn rosenbrock(x: &[f64]) -> f64 {
    x.windows(2)
        .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
        .sum()
}

fn max_abs_dev(x: &[f64], target: impl Fn(usize) -> f64) -> f64 {
    x.iter()
        .enumerate()
        .map(|(j, v)| (v - target(j)).abs())
        .fold(0.0, f64::max)
}

#[test]
fn shifted_quadratic_16d_reaches_its_optimum() {
    let d = 16;
    let centre: Vec<f64> = (0..d).map(|j| 0.3 * j as f64 - 2.0).collect();
    let scale: Vec<f64> = (0..d).map(|j| 1.0 + 0.25 * j as f64).collect();
    let start: Vec<f64> = centre
        .iter()
        .enumerate()
        .map(|(j, c)| c + if j % 2 == 0 { 0.8 } else { -0.6 })
        .collect();
    let config = CemConfig {
        population: 128,
        elites: 32,
        smoothing: 1.0,
    };
    for seed in [3, 4, 5] {
        let mut objective = PerSample::new(|x: &[f64]| {
            -x.iter()
                .zip(&centre)
                .zip(&scale)
                .map(|((v, c), s)| s * (v - c) * (v - c))
                .sum::<f64>()
        });
        let mut cem = Cem::new(config, &start, &vec![1.0; d], seed).unwrap();
        let stats = cem.run(&mut objective, 100).unwrap();
        assert_eq!(stats.len(), 100);
        let first = stats[0];
        let last = stats[99];
        assert!(
            first.best_value < -1.0,
            "the start is far: {}",
            first.best_value
        );
        assert!(
            last.best_value > -1e-10,
            "seed {seed}: best {}",
            last.best_value
        );
        let dev = max_abs_dev(cem.mean(), |j| centre[j]);
        assert!(dev < 1e-4, "seed {seed}: μ is {dev} from the optimum");
        assert!(last.elite_spread < 1e-4, "σ collapsed onto the optimum");
    }
}

#[test]
fn rosenbrock_16d_from_a_warm_start() {
    let d = 16;
    let start: Vec<f64> = (0..d).map(|j| 1.0 + 0.1 * ((j % 5) as f64 - 2.0)).collect();
    let f0 = rosenbrock(&start);
    assert!(f0 > 100.0);
    let config = CemConfig {
        population: 256,
        elites: 64,
        smoothing: 0.5,
    };
    for seed in [11, 12] {
        let mut objective = PerSample::new(|x: &[f64]| -rosenbrock(x));
        let mut cem = Cem::new(config, &start, &vec![0.1; d], seed)
            .unwrap()
            .with_floor(&vec![1e-4; d])
            .unwrap();
        cem.run(&mut objective, 1000).unwrap();
        let f = rosenbrock(cem.mean());
        assert!(f < 1e-3, "seed {seed}: f(μ) = {f} (from {f0})");
        let dev = max_abs_dev(cem.mean(), |_| 1.0);
        assert!(dev < 0.05, "seed {seed}: μ is {dev} from 1");
    }
}
