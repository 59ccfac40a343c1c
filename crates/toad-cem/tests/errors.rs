//! Every invalid input is a typed error, never a panic.

use toad_cem::{Cem, CemConfig, CemError};

fn config(population: usize, elites: usize, smoothing: f64) -> CemConfig {
    CemConfig {
        population,
        elites,
        smoothing,
    }
}

fn ok_cem() -> Cem {
    Cem::new(config(4, 2, 1.0), &[0.0; 3], &[1.0; 3], 0).unwrap()
}

fn length(what: &'static str, expected: usize, got: usize, per: &'static str) -> CemError {
    CemError::LengthMismatch {
        what,
        expected,
        got,
        per,
    }
}

#[test]
fn invalid_configs() {
    let cases = [
        (config(0, 0, 1.0), CemError::ZeroPopulation),
        (config(0, 1, 1.0), CemError::ZeroPopulation),
        (config(4, 0, 1.0), CemError::ZeroElites),
        (
            config(4, 5, 1.0),
            CemError::TooManyElites {
                elites: 5,
                population: 4,
            },
        ),
        (
            config(4, 2, 0.0),
            CemError::InvalidSmoothing { smoothing: 0.0 },
        ),
        (
            config(4, 2, -0.5),
            CemError::InvalidSmoothing { smoothing: -0.5 },
        ),
        (
            config(4, 2, 1.5),
            CemError::InvalidSmoothing { smoothing: 1.5 },
        ),
        (
            config(4, 2, f64::INFINITY),
            CemError::InvalidSmoothing {
                smoothing: f64::INFINITY,
            },
        ),
    ];
    for (config, expected) in cases {
        assert_eq!(config.validate(), Err(expected.clone()), "{config:?}");
        assert_eq!(Cem::new(config, &[0.0], &[1.0], 0).unwrap_err(), expected);
    }
    let nan = config(4, 2, f64::NAN).validate().unwrap_err();
    assert!(matches!(nan, CemError::InvalidSmoothing { smoothing } if smoothing.is_nan()));
    for ok in [config(1, 1, 1.0), config(4, 4, 1e-9), config(64, 8, 0.5)] {
        assert_eq!(ok.validate(), Ok(()));
    }
}

#[test]
fn invalid_starts() {
    let c = config(4, 2, 1.0);
    assert_eq!(
        Cem::new(c, &[], &[], 0).unwrap_err(),
        CemError::ZeroDimension
    );
    assert_eq!(
        Cem::new(c, &[0.0; 3], &[1.0; 2], 0).unwrap_err(),
        length("std", 3, 2, "dimension")
    );
    assert_eq!(
        Cem::new(c, &[0.0, f64::INFINITY], &[1.0; 2], 0).unwrap_err(),
        CemError::NonFiniteMean {
            index: 1,
            value: f64::INFINITY
        }
    );
    assert!(matches!(
        Cem::new(c, &[f64::NAN], &[1.0], 0).unwrap_err(),
        CemError::NonFiniteMean { index: 0, .. }
    ));
    for (bad, index) in [(-0.1, 1), (f64::INFINITY, 2), (f64::NEG_INFINITY, 0)] {
        let mut std = [1.0; 3];
        std[index] = bad;
        assert_eq!(
            Cem::new(c, &[0.0; 3], &std, 0).unwrap_err(),
            CemError::InvalidStd {
                what: "std",
                index,
                value: bad
            }
        );
    }
    assert!(matches!(
        Cem::new(c, &[0.0], &[f64::NAN], 0).unwrap_err(),
        CemError::InvalidStd {
            what: "std",
            index: 0,
            ..
        }
    ));
    // A zero σ0 is fine (the floor, if any, lifts it).
    assert!(Cem::new(c, &[0.0], &[0.0], 0).is_ok());
}

#[test]
fn invalid_floors() {
    assert_eq!(
        ok_cem().with_floor(&[0.1; 4]).unwrap_err(),
        length("floor", 3, 4, "dimension")
    );
    assert_eq!(
        ok_cem().with_floor(&[0.1, -1e-9, 0.0]).unwrap_err(),
        CemError::InvalidStd {
            what: "floor",
            index: 1,
            value: -1e-9
        }
    );
    assert!(matches!(
        ok_cem().with_floor(&[0.0, 0.0, f64::NAN]).unwrap_err(),
        CemError::InvalidStd {
            what: "floor",
            index: 2,
            ..
        }
    ));
}

#[test]
fn invalid_bounds() {
    assert_eq!(
        ok_cem().with_bounds(&[0.0; 2], &[1.0; 3]).unwrap_err(),
        length("lower bound", 3, 2, "dimension")
    );
    assert_eq!(
        ok_cem().with_bounds(&[0.0; 3], &[1.0; 5]).unwrap_err(),
        length("upper bound", 3, 5, "dimension")
    );
    assert_eq!(
        ok_cem()
            .with_bounds(&[0.0, 2.0, 0.0], &[1.0, 1.0, 1.0])
            .unwrap_err(),
        CemError::InvalidBounds {
            index: 1,
            lower: 2.0,
            upper: 1.0
        }
    );
    assert_eq!(
        ok_cem()
            .with_bounds(&[0.0, 0.0, f64::NEG_INFINITY], &[1.0; 3])
            .unwrap_err(),
        CemError::InvalidBounds {
            index: 2,
            lower: f64::NEG_INFINITY,
            upper: 1.0
        }
    );
    assert!(matches!(
        ok_cem()
            .with_bounds(&[0.0; 3], &[f64::NAN, 1.0, 1.0])
            .unwrap_err(),
        CemError::InvalidBounds { index: 0, .. }
    ));
    // Degenerate boxes and a mean outside the box are allowed.
    let cem = Cem::new(config(4, 2, 1.0), &[9.0; 3], &[1.0; 3], 0).unwrap();
    assert!(cem.with_bounds(&[1.0; 3], &[1.0; 3]).is_ok());
}

#[test]
fn invalid_resets_change_nothing() {
    let mut cem = ok_cem().with_floor(&[0.5; 3]).unwrap();
    let before = (
        cem.mean().to_vec(),
        cem.std().to_vec(),
        cem.sample().to_vec(),
    );
    let errors = [
        cem.reset(&[0.0; 2], &[1.0; 3], 1).unwrap_err(),
        cem.reset(&[0.0; 3], &[1.0; 4], 1).unwrap_err(),
        cem.reset(&[0.0, 0.0, f64::NAN], &[1.0; 3], 1).unwrap_err(),
        cem.reset(&[0.0; 3], &[1.0, -1.0, 1.0], 1).unwrap_err(),
    ];
    assert_eq!(errors[0], length("mean", 3, 2, "dimension"));
    assert_eq!(errors[1], length("std", 3, 4, "dimension"));
    assert!(matches!(
        errors[2],
        CemError::NonFiniteMean { index: 2, .. }
    ));
    assert!(matches!(
        errors[3],
        CemError::InvalidStd {
            what: "std",
            index: 1,
            ..
        }
    ));
    assert_eq!(
        (
            cem.mean().to_vec(),
            cem.std().to_vec(),
            cem.samples().to_vec()
        ),
        before
    );
    // The samples are still fresh: the failed resets did not invalidate them.
    assert!(cem.refit(&[0.0; 4]).is_ok());
}

#[test]
fn refit_needs_fresh_samples_and_one_value_per_row() {
    let mut cem = ok_cem();
    assert_eq!(cem.refit(&[0.0; 4]).unwrap_err(), CemError::NotSampled);
    cem.sample();
    assert_eq!(
        cem.refit(&[0.0; 3]).unwrap_err(),
        length("values", 4, 3, "sample row")
    );
    assert!(cem.refit(&[0.0; 4]).is_ok());
    assert_eq!(cem.refit(&[0.0; 4]).unwrap_err(), CemError::NotSampled);
    cem.sample();
    cem.reset(&[0.0; 3], &[1.0; 3], 5).unwrap();
    assert_eq!(cem.refit(&[0.0; 4]).unwrap_err(), CemError::NotSampled);
}

#[test]
fn non_finite_elite_rows_are_refused_and_leave_the_gaussian_alone() {
    let mut cem = ok_cem();
    let (mean, std) = (cem.mean().to_vec(), cem.std().to_vec());
    let rows = cem.sample();
    rows[3 + 2] = f64::NAN; // row 1, dimension 2
    rows[9] = f64::INFINITY; // row 3, dimension 0: not an elite below
    let err = cem.refit(&[0.0, 5.0, 4.0, -1.0]).unwrap_err();
    assert!(matches!(
        err,
        CemError::NonFiniteSample {
            row: 1,
            index: 2,
            ..
        }
    ));
    assert_eq!((cem.mean(), cem.std()), (&mean[..], &std[..]));
    assert!(cem.elite_indices().is_empty());
    // Once the row is repaired in place, the same samples refit; the bad non-elite row does not
    // matter.
    cem.samples_mut()[5] = 0.25;
    assert!(cem.refit(&[0.0, 5.0, 4.0, -1.0]).is_ok());
    assert_eq!(cem.elite_indices(), &[1, 2]);
    assert_eq!(cem.mean()[2], (0.25 + cem.samples()[8]) / 2.0);
}

#[test]
fn overflowing_refits_are_refused() {
    let mut cem = Cem::new(config(3, 2, 1.0), &[0.0], &[1.0], 0).unwrap();
    cem.sample().copy_from_slice(&[1.5e308, 1.6e308, 0.0]);
    assert_eq!(
        cem.refit(&[1.0, 1.0, 0.0]).unwrap_err(),
        CemError::NonFiniteUpdate { index: 0 }
    );
    assert_eq!((cem.mean(), cem.std()), (&[0.0][..], &[1.0][..]));
}

#[test]
fn messages_say_what_to_fix() {
    let msg = length("values", 64, 63, "sample row").to_string();
    assert!(
        msg.contains("values") && msg.contains("64") && msg.contains("63"),
        "{msg}"
    );
    let msg = CemError::TooManyElites {
        elites: 9,
        population: 8,
    }
    .to_string();
    assert!(msg.contains("E = 9") && msg.contains("M = 8"), "{msg}");
    let msg = CemError::InvalidBounds {
        index: 3,
        lower: 2.0,
        upper: 1.0,
    }
    .to_string();
    assert!(
        msg.contains("dimension 3") && msg.contains("lower <= upper"),
        "{msg}"
    );
    assert!(CemError::NotSampled.to_string().contains("sample()"));
}

#[test]
fn in_place_setters_validate_and_change_nothing_on_error() {
    let mut cem = ok_cem().with_floor(&[0.5; 3]).unwrap();
    assert_eq!(
        cem.set_floor(&[0.1; 2]).unwrap_err(),
        length("floor", 3, 2, "dimension")
    );
    assert!(matches!(
        cem.set_floor(&[0.1, f64::INFINITY, 0.1]).unwrap_err(),
        CemError::InvalidStd {
            what: "floor",
            index: 1,
            ..
        }
    ));
    assert_eq!(cem.floor(), &[0.5; 3]);
    assert_eq!(
        cem.set_bounds(&[0.0; 3], &[1.0, -1.0, 1.0]).unwrap_err(),
        CemError::InvalidBounds {
            index: 1,
            lower: 0.0,
            upper: -1.0
        }
    );
    assert_eq!(cem.bounds(), None);
    assert_eq!(
        cem.set_config(config(5, 2, 1.0)).unwrap_err(),
        CemError::PopulationChanged {
            current: 4,
            requested: 5
        }
    );
    assert_eq!(
        cem.set_config(config(4, 5, 1.0)).unwrap_err(),
        CemError::TooManyElites {
            elites: 5,
            population: 4
        }
    );
    assert_eq!(
        cem.set_config(config(4, 2, 2.0)).unwrap_err(),
        CemError::InvalidSmoothing { smoothing: 2.0 }
    );
    assert_eq!(cem.config(), &config(4, 2, 1.0));
}
