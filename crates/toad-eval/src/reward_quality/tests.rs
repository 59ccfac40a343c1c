//! Tests of the reward-quality run: the helpers, the measurement on a few scenes, and the
//! rendered section and plot.

use std::path::Path;

use toad_sim::Split;

use super::report::{gain_at, relative, rho_where_gain_falls_to};
use super::*;
use crate::ablate::metric_of;
use crate::synthetic::SyntheticReward;

fn small(scenes: usize, iid: &[f64], smooth: &[f64]) -> QualityConfig {
    QualityConfig {
        scenes,
        iid_sigmas: iid.to_vec(),
        smooth_sigmas: smooth.to_vec(),
        ..QualityConfig::default()
    }
}

#[test]
fn argmax_takes_the_first_maximum_and_never_nan() {
    assert_eq!(argmax(&[1.0, 3.0, 3.0, 2.0]), 1);
    assert_eq!(argmax(&[f64::NAN, 0.5, f64::NAN]), 1);
    assert_eq!(argmax(&[f64::NAN]), 0);
}

#[test]
fn mean_and_standard_error() {
    let (m, se) = mean_se(&[1.0, 2.0, 3.0, 4.0]);
    assert!((m - 2.5).abs() < 1e-12);
    // s.d. √(5/3), over √4.
    assert!((se - (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
    assert!(mean_se(&[]).0.is_nan());
    assert_eq!(mean_se(&[2.0]), (2.0, 0.0));
}

#[test]
fn interpolation_along_a_curve() {
    // σ, ρ, gain, s.e.
    let c = [
        [0.0, 1.0, 0.04, 0.0],
        [0.1, 0.6, 0.02, 0.0],
        [0.2, 0.2, -0.01, 0.0],
    ];
    assert!((gain_at(&c, 0.8).unwrap() - 0.03).abs() < 1e-12);
    assert!((gain_at(&c, 0.4).unwrap() - 0.005).abs() < 1e-12);
    assert_eq!(gain_at(&c, 0.1), None);
    assert!((rho_where_gain_falls_to(&c, 0.5).unwrap() - 0.6).abs() < 1e-12);
    // 0.02 → −0.01 crosses 0 two thirds of the way from ρ 0.6 to 0.2.
    let zero = rho_where_gain_falls_to(&c, 0.0).unwrap();
    assert!((zero - (0.6 - 0.4 * 2.0 / 3.0)).abs() < 1e-12, "{zero}");
    assert_eq!(rho_where_gain_falls_to(&c[..2], 0.0), None);
}

#[test]
fn a_source_that_does_not_load_is_left_out_and_reported() {
    let failing = RewardSource::new("broken", |_split| -> Result<SyntheticReward> {
        bail!("layout mismatch")
    });
    let rq = measure(&small(2, &[0.0], &[]), vec![failing]).unwrap();
    assert_eq!(rq.skipped.len(), 1);
    assert!(rq.skipped[0].1.contains("layout mismatch"));
    assert!(rq.points.iter().all(|p| p.name != "broken"));
    assert_eq!(rq.points.len(), 2, "one synthetic reward on two splits");
}

#[test]
fn bad_configurations_are_errors() {
    assert!(measure(&small(1, &[0.0], &[]), vec![]).is_err());
    assert!(measure(&small(3, &[-0.1], &[]), vec![]).is_err());
    assert!(measure(&small(3, &[], &[f64::NAN]), vec![]).is_err());
}

#[test]
fn sigma_zero_is_the_oracle_with_rho_one_and_the_oracles_own_gain() {
    let oracle = RewardSource::new("exact oracle", |split| {
        Ok(toad_sim::OracleScorer::exact(metric_of(split).0))
    });
    let rq = measure(&small(3, &[0.0], &[0.0]), vec![oracle]).unwrap();
    for split in [Split::Navtest, Split::Navhard] {
        let of = |name: &str| {
            rq.points
                .iter()
                .find(|p| p.split == split && p.name.starts_with(name))
                .unwrap()
                .clone()
        };
        let reference = of("exact oracle");
        for name in ["i.i.d. σ = 0", "smooth σ = 0"] {
            let p = of(name);
            for planner in PlannerKind::ALL {
                let (s, r) = (p.planner(planner), reference.planner(planner));
                assert!(
                    s.rho_scenes == 0 || (s.rho - 1.0).abs() < 1e-12,
                    "{name}: ρ {}",
                    s.rho
                );
                assert_eq!(s.error_sd, 0.0);
                assert_eq!(
                    (s.gain, s.base, s.rho),
                    (r.gain, r.base, r.rho),
                    "{name} {planner:?} on {split:?}"
                );
            }
        }
    }
}

#[test]
fn larger_sigma_gives_lower_rho_on_average() {
    let rq = measure(&small(3, &[0.0, 0.05, 0.4], &[0.0, 0.05, 0.4]), vec![]).unwrap();
    for kind in ErrorKind::ALL {
        let mut by_sigma = [0.05, 0.4].map(|sigma| {
            // Mean over splits and planners.
            let rhos: Vec<f64> = rq
                .points
                .iter()
                .filter(|p| p.class == RewardClass::Synthetic { kind, sigma })
                .flat_map(|p| p.planners.map(|s| s.rho))
                .collect();
            rhos.iter().sum::<f64>() / rhos.len() as f64
        });
        by_sigma.iter_mut().for_each(|r| assert!(r.is_finite()));
        assert!(
            1.0 > by_sigma[0] && by_sigma[0] > by_sigma[1],
            "{kind:?}: ρ at σ = 0.05, 0.4: {by_sigma:?}"
        );
        assert!(by_sigma[1] < 0.8, "{kind:?}: σ = 0.4 should hurt ρ");
    }
    let figure = rq.figure();
    assert_eq!(figure.panels.len(), 2);
    for panel in &figure.panels {
        // Two kinds × two splits, three σ each, no learned points.
        assert_eq!(panel.series.len(), 4);
        assert!(panel.series.iter().all(|s| s.points.len() == 3));
        assert!(panel.markers.is_empty());
        // The first point of every curve is σ = 0: ρ = 1.
        assert!(
            panel
                .series
                .iter()
                .all(|s| (s.points[0].0 - 1.0).abs() < 1e-9)
        );
    }
}

#[test]
fn the_section_and_the_plot_carry_every_series_and_point() {
    let labelled = RewardSource::new("noisy oracle", |split| {
        Ok(toad_sim::OracleScorer::noisy(metric_of(split).0, 0.1, 3))
    });
    let rq = measure(&small(2, &[0.0, 0.2], &[0.0, 0.1]), vec![labelled]).unwrap();
    let dir = std::env::temp_dir().join(format!("toad-rq-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let files = rq.write_plot(&dir.join("rq"), Path::new(FONT)).unwrap();
    let svg = std::fs::read_to_string(&files.svg).unwrap();
    for label in [
        "i.i.d. error, PDMS",
        "i.i.d. error, EPDMS",
        "smooth error, PDMS",
        "smooth error, EPDMS",
        "noisy oracle (PDMS)",
        "noisy oracle (EPDMS)",
        "single-trajectory planner",
    ] {
        assert!(svg.contains(label), "the SVG lacks {label}");
    }
    if Path::new(FONT).exists() {
        let png = std::fs::read(files.png.as_ref().expect("font present: PNG")).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    }
    let links = PlotLinks {
        svg: "rq.svg".into(),
        png: Some("rq.png".into()),
    };
    let md = rq.markdown("## RQ", "test", &links, "test CPU").unwrap();
    assert!(md.contains("![reward quality against TOAD's gain](rq.png)"));
    assert!(md.contains("Machine: test CPU."));
    // Header, separator and 5 rewards per split.
    for split in ["Navtest", "Navhard"] {
        assert!(md.contains(&format!("**{split}-like split")));
    }
    let rows = md.lines().filter(|l| l.starts_with("| ")).count();
    assert_eq!(rows, 2 * (1 + 5), "{md}");
    assert!(md.contains("| noisy oracle | learned |"));
    assert!(md.contains("- PDMS, noisy oracle: ρ"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn distinct_scores_count_bit_patterns() {
    assert_eq!(measure::distinct_share(&[]), 1.0);
    assert_eq!(measure::distinct_share(&[0.5, 0.5, 1.0, 0.5]), 0.5);
    assert_eq!(measure::distinct_share(&[0.0, -0.0]), 1.0);
    assert_eq!(measure::distinct_share(&[0.1, 0.2, 0.3]), 1.0);
}

#[test]
fn relative_links() {
    let root = Path::new("/r");
    assert_eq!(
        relative(&root.join("docs"), &root.join("docs/results/x.svg")),
        "results/x.svg"
    );
    assert_eq!(
        relative(&root.join("docs/results"), &root.join("docs/results/x.svg")),
        "x.svg"
    );
}

#[test]
fn a_difference_is_marked_only_beyond_one_standard_error() {
    assert_eq!(mark(0.3, 0.1), " ▲");
    assert_eq!(mark(-0.3, 0.1), " ▼");
    assert_eq!(mark(0.1, 0.1), "");
    assert_eq!(mark(-0.05, 0.1), "");
}

/// A point with the same summary for both planners.
fn point(name: &str, class: RewardClass, split: Split, rho: f64, gain: f64) -> Point {
    let summary = PlannerSummary {
        rho,
        rho_world: 0.5,
        world_truth: 0.6,
        rho_scenes: 10,
        error_sd: 0.1,
        base: 0.8,
        gain,
        gain_se: 0.01,
        changed: 0.5,
        distinct: 0.25,
        millis: 1.0,
    };
    Point {
        name: name.into(),
        class,
        split,
        planners: [summary; 2],
        seconds: 1.0,
    }
}

#[test]
fn the_perceived_world_is_read_against_the_learned_reward_with_the_largest_gain() {
    let smooth = |sigma| RewardClass::Synthetic {
        kind: ErrorKind::Smooth,
        sigma,
    };
    let mut points = Vec::new();
    for split in [Split::Navtest, Split::Navhard] {
        points.push(point("smooth σ = 0", smooth(0.0), split, 1.0, 0.05));
        points.push(point("smooth σ = 0.1", smooth(0.1), split, 0.7, 0.08));
        points.push(point("weak", RewardClass::Other, split, 0.3, 0.02));
        points.push(point("strong", RewardClass::Other, split, 0.4, 0.09));
    }
    // Navtest: the perceived world ranks better and gains less; navhard: it gains more too.
    points.push(point(
        "world",
        RewardClass::Predicted,
        Split::Navtest,
        0.7,
        0.01,
    ));
    points.push(point(
        "world",
        RewardClass::Predicted,
        Split::Navhard,
        0.7,
        0.10,
    ));
    let rq = RewardQuality {
        config: small(2, &[], &[0.0, 0.1]),
        points,
        skipped: Vec::new(),
        seconds: 1.0,
    };
    let links = PlotLinks {
        svg: "rq.svg".into(),
        png: None,
    };
    let md = rq.markdown("## RQ", "test", &links, "test CPU").unwrap();
    assert!(
        md.contains("| world | perceived world | – | 0.700 | 0.500 | 0.600 | 10.0 | 25 % |"),
        "{md}"
    );
    assert!(md.contains("The **perceived world** (the two ρ columns"));
    // Learned rewards are read against the perceived world: "strong" ranks at 0.4 with the
    // truth, 0.5 with the world, which ranks at 0.6.
    assert!(md.contains(
        "- PDMS, strong: on its own search's samples it ranks at ρ 0.400 with the truth and 0.500 \
         with the perceived world, which itself ranks them at 0.600: the observation determines \
         more of the ranking than the scorer reads from it."
    ));
    assert!(md.contains(
        "- PDMS: world ranks at ρ 0.700 and gains +1.00 ± 1.00 (25 % distinct scores); strong \
         (the learned reward with the largest gain) ranks at 0.400 and gains +9.00 ± 1.00: a \
         higher ρ on own-search samples did not give a higher gain."
    ));
    assert!(md.contains(
        "- EPDMS: world ranks at ρ 0.700 and gains +10.00 ± 1.00 (25 % distinct scores); strong"
    ));
    assert!(md.contains(": the higher ρ came with the higher gain."));
    assert!(md.contains(
        "- PDMS: the smooth error's best gain, +8.00 at σ = 0.1 (ρ 0.700), is above the exact \
         metric's +5.00. The exact metric gives only 25 % of its own search's samples distinct \
         scores"
    ));
    // Without a perceived-world point neither its paragraph nor its reading appears.
    let rq = RewardQuality {
        points: rq
            .points
            .into_iter()
            .filter(|p| p.class != RewardClass::Predicted)
            .collect(),
        ..rq
    };
    let md = rq.markdown("## RQ", "test", &links, "test CPU").unwrap();
    assert!(!md.contains("| perceived world |"));
    assert!(!md.contains("did not give"));
}

#[test]
fn the_perceived_world_ranks_exactly_like_itself_and_the_truth_like_the_exact_metric() {
    let rq = measure(
        &small(3, &[], &[0.0]),
        vec![RewardSource::predicted(
            crate::predicted::Motion::ConstantVelocity,
        )],
    )
    .unwrap();
    for p in &rq.points {
        for planner in PlannerKind::ALL {
            let s = p.planner(planner);
            match p.class {
                // Its scores are the perceived world's metric itself.
                RewardClass::Predicted => {
                    assert!((s.rho_world - 1.0).abs() < 1e-12, "{}: {s:?}", p.name)
                }
                // The exact metric's ρ with the world is the world's with the truth.
                _ => assert!(
                    (s.rho_world - s.world_truth).abs() < 1e-12,
                    "{}: {s:?}",
                    p.name
                ),
            }
            assert!(s.world_truth > 0.0 && s.world_truth < 1.0, "{s:?}");
        }
    }
}
