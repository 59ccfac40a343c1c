//! The column-major layout stores the same population as the row-major one and refits to the
//! same Gaussian, bit for bit.

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use toad_cem::{Cem, CemConfig, CemError, Layout};

fn bits(x: &[f64]) -> Vec<u64> {
    x.iter().map(|v| v.to_bits()).collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn layouts_agree_bit_for_bit(
        dim in 1usize..20,
        population in 1usize..70,
        elites_frac in 0.0..1.0f64,
        smoothing in prop_oneof![Just(1.0), 0.05..1.0f64],
        bounded in any::<bool>(),
        seed in any::<u64>(),
        value_seed in any::<u64>(),
    ) {
        let elites = 1 + ((population - 1) as f64 * elites_frac) as usize;
        let config = CemConfig { population, elites, smoothing };
        let mean: Vec<f64> = (0..dim).map(|j| 0.3 * j as f64 - 1.0).collect();
        let std: Vec<f64> = (0..dim).map(|j| 0.2 + 0.1 * j as f64).collect();
        let make = |layout| {
            let mut cem = Cem::new(config, &mean, &std, seed)
                .unwrap()
                .with_floor(&vec![0.01; dim])
                .unwrap()
                .with_layout(layout);
            if bounded {
                cem.set_bounds(&vec![-1.5; dim], &vec![1.2; dim]).unwrap();
            }
            cem
        };
        let (mut rows, mut columns) = (make(Layout::RowMajor), make(Layout::ColumnMajor));
        prop_assert_eq!(columns.layout(), Layout::ColumnMajor);
        let mut ties = Pcg64Mcg::seed_from_u64(value_seed);
        for _ in 0..4 {
            rows.sample();
            columns.sample();
            for r in 0..population {
                for j in 0..dim {
                    let a = rows.sample_value(r, j).unwrap();
                    prop_assert_eq!(a.to_bits(), columns.samples()[j * population + r].to_bits());
                    prop_assert_eq!(a.to_bits(), columns.sample_value(r, j).unwrap().to_bits());
                }
            }
            prop_assert!(columns.sample_row(0).is_none());
            // Values with ties, so the tie-break matters too.
            let values: Vec<f64> = (0..population)
                .map(|_| {
                    f64::from(ties.random_range(0u8..16)) - 7.0
                })
                .collect();
            let a = rows.refit(&values).unwrap();
            let b = columns.refit(&values).unwrap();
            prop_assert_eq!(format!("{a:?}"), format!("{b:?}"));
            prop_assert_eq!(rows.elite_indices(), columns.elite_indices());
            prop_assert_eq!(bits(rows.mean()), bits(columns.mean()));
            prop_assert_eq!(bits(rows.std()), bits(columns.std()));
        }
    }
}

#[test]
fn a_non_finite_elite_is_reported_as_in_the_row_major_layout() {
    let config = CemConfig {
        population: 6,
        elites: 3,
        smoothing: 1.0,
    };
    let make = |layout| {
        let mut cem = Cem::new(config, &[0.0; 4], &[1.0; 4], 3)
            .unwrap()
            .with_layout(layout);
        cem.sample();
        cem
    };
    let (mut rows, mut columns) = (make(Layout::RowMajor), make(Layout::ColumnMajor));
    // Row 4 is the best elite, row 1 the second; both get a bad entry.
    rows.samples_mut()[4 * 4 + 2] = f64::NAN;
    rows.samples_mut()[4 + 1] = f64::INFINITY;
    columns.samples_mut()[2 * 6 + 4] = f64::NAN;
    columns.samples_mut()[6 + 1] = f64::INFINITY;
    let values = [0.0, 5.0, 1.0, 2.0, 9.0, 3.0];
    let a = rows.refit(&values).unwrap_err();
    let b = columns.refit(&values).unwrap_err();
    assert!(
        matches!(
            a,
            CemError::NonFiniteSample {
                row: 4,
                index: 2,
                ..
            }
        ),
        "{a:?}"
    );
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
}
