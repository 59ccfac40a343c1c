//! NAVSIM's comfort checks (C, HC) and the two-frame extended comfort (EC), on sequences of
//! states at 0.1 s.

use std::sync::OnceLock;

use crate::savgol::SavGol;

/// What the comfort checks read from one state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ComfortInput {
    /// Heading (rad; unwrapped internally).
    pub heading: f64,
    /// Rear-axle longitudinal acceleration (m/s²).
    pub accel_x: f64,
    /// Rear-axle lateral acceleration (m/s²; 0 for nuPlan's bicycle model).
    pub accel_y: f64,
    /// Yaw rate (rad/s).
    pub yaw_rate: f64,
    /// Yaw acceleration (rad/s²).
    pub yaw_accel: f64,
}

/// nuPlan's comfort bounds (strict inequalities).
const LON_ACCEL: (f64, f64) = (-4.05, 2.40);
const LAT_ACCEL: f64 = 4.89;
const JERK: f64 = 8.37;
const LON_JERK: f64 = 4.13;
const YAW_ACCEL: f64 = 1.93;
const YAW_RATE: f64 = 0.95;
/// EC thresholds (≤).
const EC_ACCEL: f64 = 0.7;
const EC_JERK: f64 = 0.5;
const EC_YAW_RATE: f64 = 0.1;
const EC_YAW_ACCEL: f64 = 0.1;
/// Steps by which consecutive frames (0.5 s apart) overlap shift.
pub const EC_OVERLAP_SHIFT: usize = 5;

struct Filters {
    accel: SavGol,
    jerk: SavGol,
    yaw_rate: SavGol,
    yaw_accel: SavGol,
    yaw_accel_ec: SavGol,
}

impl Filters {
    fn build(n: usize) -> Option<Filters> {
        let w = |k: usize| k.min(n);
        Some(Filters {
            accel: SavGol::new(w(8), 2, 0, 0.1).ok()?,
            jerk: SavGol::new(w(15), 2, 1, 0.1).ok()?,
            yaw_rate: SavGol::new(w(5), 2, 1, 0.1).ok()?,
            yaw_accel: SavGol::new(w(5), 3, 2, 0.1).ok()?,
            yaw_accel_ec: SavGol::new(w(5), 2, 2, 0.1).ok()?,
        })
    }
}

fn with_filters<R>(n: usize, f: impl FnOnce(&Filters) -> R) -> Option<R> {
    static F36: OnceLock<Option<Filters>> = OnceLock::new();
    static F41: OnceLock<Option<Filters>> = OnceLock::new();
    static F56: OnceLock<Option<Filters>> = OnceLock::new();
    let cached = match n {
        36 => Some(&F36),
        41 => Some(&F41),
        56 => Some(&F56),
        _ => None,
    };
    match cached {
        Some(cell) => cell.get_or_init(|| Filters::build(n)).as_ref().map(f),
        None => Filters::build(n).as_ref().map(f),
    }
}

fn round8(v: f64) -> f64 {
    (v * 1e8).round() / 1e8
}

fn unwrap_headings(s: &[ComfortInput]) -> Vec<f64> {
    let mut out = Vec::with_capacity(s.len());
    let mut prev = 0.0;
    for (i, x) in s.iter().enumerate() {
        let h = if i == 0 {
            x.heading
        } else {
            prev + toad_kin::wrap_angle(x.heading - prev)
        };
        out.push(h);
        prev = h;
    }
    out
}

/// Which of nuPlan's six comfort checks hold (each at every step).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ComfortChecks {
    /// −4.05 < centre a_x < 2.40 m/s².
    pub lon_accel: bool,
    /// |centre a_y| < 4.89 m/s².
    pub lat_accel: bool,
    /// |d/dt hypot(a_x, a_y)| < 8.37 m/s³ (rear axle).
    pub jerk: bool,
    /// |d/dt centre a_x| < 4.13 m/s³.
    pub lon_jerk: bool,
    /// |ψ̈| < 1.93 rad/s².
    pub yaw_accel: bool,
    /// |ψ̇| < 0.95 rad/s.
    pub yaw_rate: bool,
}

impl ComfortChecks {
    /// All six hold.
    pub fn all(&self) -> bool {
        self.lon_accel
            && self.lat_accel
            && self.jerk
            && self.lon_jerk
            && self.yaw_accel
            && self.yaw_rate
    }
}

const ALL_OK: ComfortChecks = ComfortChecks {
    lon_accel: true,
    lat_accel: true,
    jerk: true,
    lon_jerk: true,
    yaw_accel: true,
    yaw_rate: true,
};

/// nuPlan's `ego_is_comfortable(...).all()` on states at 0.1 s, the rear axle
/// `rear_to_center` metres behind the centre: all six checks at every step.
///
/// Sequences shorter than 4 states (too short for a degree-3 fit) count as comfortable.
pub fn is_comfortable(s: &[ComfortInput], rear_to_center: f64) -> bool {
    // `comfort_checks(..).all()`, one check at a time, stopping at the first that fails (a
    // search scores many uncomfortable trajectories). The cheap checks on the heading and the
    // acceleration go first; the jerks need two filters each.
    let n = s.len();
    if n < 4 {
        return true;
    }
    with_filters(n, |f| {
        let d = rear_to_center;
        let mut out = vec![0.0; n];
        let mut second = vec![0.0; n];
        // Whether `filter` on `input` (into `out`) keeps `bound` at every step. `None` would
        // mean the filter cannot run, which never happens from 4 states on (every window is at
        // most n long); it keeps the function total, answering as `comfort_checks` does.
        let holds = |filter: &SavGol,
                     input: &[f64],
                     out: &mut [f64],
                     bound: &dyn Fn(f64) -> bool|
         -> Option<bool> {
            filter.apply(input, out).ok()?;
            Some(out.iter().all(|&v| bound(round8(v))))
        };
        let heading = unwrap_headings(s);
        let ax: Vec<f64> = s
            .iter()
            .map(|x| x.accel_x - x.yaw_rate * x.yaw_rate * d)
            .collect();
        let ay: Vec<f64> = s.iter().map(|x| x.accel_y + x.yaw_accel * d).collect();
        let in_lon = |a: f64| a > LON_ACCEL.0 && a < LON_ACCEL.1;
        let comfortable = holds(&f.yaw_rate, &heading, &mut out, &|y| y.abs() < YAW_RATE)?
            && holds(&f.yaw_accel, &heading, &mut out, &|y| y.abs() < YAW_ACCEL)?
            && holds(&f.accel, &ay, &mut out, &|a| a.abs() < LAT_ACCEL)?
            && holds(&f.accel, &ax, &mut second, &in_lon)?
            && holds(&f.jerk, &second, &mut out, &|j| j.abs() < LON_JERK)?
            && {
                let mag: Vec<f64> = s.iter().map(|x| x.accel_x.hypot(x.accel_y)).collect();
                holds(&f.accel, &mag, &mut second, &|_| true)?
                    && holds(&f.jerk, &second, &mut out, &|j| j.abs() < JERK)?
            };
        Some(comfortable)
    })
    .flatten()
    .unwrap_or(true)
}

/// The six checks of [`is_comfortable`] separately.
pub fn comfort_checks(s: &[ComfortInput], rear_to_center: f64) -> ComfortChecks {
    let n = s.len();
    if n < 4 {
        return ALL_OK;
    }
    with_filters(n, |f| {
        let d = rear_to_center;
        // Centre-frame accelerations (rigid-body shift by d with ω and ω̇).
        let ax: Vec<f64> = s
            .iter()
            .map(|x| x.accel_x - x.yaw_rate * x.yaw_rate * d)
            .collect();
        let ay: Vec<f64> = s.iter().map(|x| x.accel_y + x.yaw_accel * d).collect();
        let mag: Vec<f64> = s.iter().map(|x| x.accel_x.hypot(x.accel_y)).collect();
        let heading = unwrap_headings(s);
        let mut ax_f = vec![0.0; n];
        let mut ay_f = vec![0.0; n];
        let mut mag_f = vec![0.0; n];
        let mut jerk = vec![0.0; n];
        let mut lon_jerk = vec![0.0; n];
        let mut yaw_rate = vec![0.0; n];
        let mut yaw_acc = vec![0.0; n];
        let ok = f.accel.apply(&ax, &mut ax_f).is_ok()
            && f.accel.apply(&ay, &mut ay_f).is_ok()
            && f.accel.apply(&mag, &mut mag_f).is_ok()
            && f.jerk.apply(&mag_f, &mut jerk).is_ok()
            && f.jerk.apply(&ax_f, &mut lon_jerk).is_ok()
            && f.yaw_rate.apply(&heading, &mut yaw_rate).is_ok()
            && f.yaw_accel.apply(&heading, &mut yaw_acc).is_ok();
        if !ok {
            return ALL_OK;
        }
        ComfortChecks {
            lon_accel: ax_f.iter().all(|&a| {
                let a = round8(a);
                a > LON_ACCEL.0 && a < LON_ACCEL.1
            }),
            lat_accel: ay_f.iter().all(|&a| round8(a).abs() < LAT_ACCEL),
            jerk: jerk.iter().all(|&j| round8(j).abs() < JERK),
            lon_jerk: lon_jerk.iter().all(|&j| round8(j).abs() < LON_JERK),
            yaw_accel: yaw_acc.iter().all(|&y| round8(y).abs() < YAW_ACCEL),
            yaw_rate: yaw_rate.iter().all(|&y| round8(y).abs() < YAW_RATE),
        }
    })
    .unwrap_or(ALL_OK)
}

fn ec_features(s: &[ComfortInput], f: &Filters) -> Option<[Vec<f64>; 4]> {
    let n = s.len();
    let mag: Vec<f64> = s.iter().map(|x| x.accel_x.hypot(x.accel_y)).collect();
    let heading = unwrap_headings(s);
    let mut acc = vec![0.0; n];
    let mut jerk = vec![0.0; n];
    let mut yr = vec![0.0; n];
    let mut ya = vec![0.0; n];
    f.accel.apply(&mag, &mut acc).ok()?;
    f.jerk.apply(&acc, &mut jerk).ok()?;
    f.yaw_rate.apply(&heading, &mut yr).ok()?;
    f.yaw_accel_ec.apply(&heading, &mut ya).ok()?;
    Some([acc, jerk, yr, ya])
}

/// NAVSIM's two-frame extended comfort: 1 when the previous frame's plan (`prev`, simulated
/// from 0.5 s earlier) and the current one (`cur`) agree on their 36 overlapping states
/// (`cur[..n−5]` against `prev[5..]`) within RMS thresholds on acceleration magnitude (0.7),
/// jerk (0.5), yaw rate (0.1) and yaw acceleration (0.1); else 0. The features are computed on
/// the overlapping slices. Sequences too short to overlap give 1.
pub fn extended_comfort(prev: &[ComfortInput], cur: &[ComfortInput]) -> f64 {
    let n = prev.len().min(cur.len());
    if n <= EC_OVERLAP_SHIFT + 4 {
        return 1.0;
    }
    let m = n - EC_OVERLAP_SHIFT;
    let a = &cur[..m];
    let b = &prev[EC_OVERLAP_SHIFT..EC_OVERLAP_SHIFT + m];
    let res = with_filters(m, |f| {
        let (fa, fb) = (ec_features(a, f)?, ec_features(b, f)?);
        let rms = |x: &[f64], y: &[f64]| {
            (x.iter().zip(y).map(|(p, q)| (p - q) * (p - q)).sum::<f64>() / x.len() as f64).sqrt()
        };
        let limits = [EC_ACCEL, EC_JERK, EC_YAW_RATE, EC_YAW_ACCEL];
        Some((0..4).all(|k| rms(&fa[k], &fb[k]) <= limits[k]))
    });
    match res.flatten() {
        Some(true) | None => 1.0,
        Some(false) => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cruise(n: usize, accel: f64, yaw_rate: f64) -> Vec<ComfortInput> {
        (0..n)
            .map(|i| ComfortInput {
                heading: yaw_rate * i as f64 * 0.1,
                accel_x: accel,
                accel_y: 0.0,
                yaw_rate,
                yaw_accel: 0.0,
            })
            .collect()
    }

    #[test]
    fn constant_motion_is_comfortable_and_hard_braking_is_not() {
        assert!(is_comfortable(&cruise(41, 0.0, 0.0), 1.461));
        assert!(is_comfortable(&cruise(41, -3.0, 0.1), 1.461));
        assert!(
            !is_comfortable(&cruise(41, -5.0, 0.0), 1.461),
            "−5 m/s² < −4.05"
        );
        assert!(
            !is_comfortable(&cruise(41, 2.5, 0.0), 1.461),
            "2.5 m/s² > 2.40"
        );
        assert!(
            !is_comfortable(&cruise(41, 0.0, 1.0), 1.461),
            "yaw rate 1.0 > 0.95"
        );
        // A sudden step from 0 to −4 m/s²: acceleration inside, jerk outside (4.13).
        let mut s = cruise(41, 0.0, 0.0);
        for x in &mut s[20..] {
            x.accel_x = -4.0;
        }
        assert!(!is_comfortable(&s, 1.461));
        // The same step spread over 2 s stays within the jerk bound.
        let mut s = cruise(41, 0.0, 0.0);
        for (i, x) in s.iter_mut().enumerate() {
            x.accel_x = -3.0 * ((i as f64 - 10.0) / 20.0).clamp(0.0, 1.0);
        }
        assert!(is_comfortable(&s, 1.461));
    }

    /// The short-circuiting check answers as the six checks together, on 20 000 random
    /// smooth sequences of 4–60 states around the bounds (sums of sinusoids in every input);
    /// and each of the six is at some point the only one that fails, so every check's bound
    /// and filter is exercised.
    #[test]
    fn is_comfortable_is_all_six_checks() {
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut uniform = |lo: f64, hi: f64| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            lo + (hi - lo) * (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut only_failure = [0usize; 6];
        for _ in 0..20_000 {
            let n = uniform(4.0, 61.0) as usize;
            // (amplitude, angular frequency, phase) of one input's swing.
            let mut wave = |amplitude: f64| {
                let (a, w, p) = (
                    uniform(0.0, amplitude),
                    uniform(0.0, 12.0),
                    uniform(0.0, 6.3),
                );
                move |t: f64| a * (w * t + p).sin()
            };
            let (ax, ay, yr) = (wave(4.0), wave(5.0), wave(0.8));
            let (a0, y0) = (uniform(-4.5, 2.8), uniform(-1.0, 1.0));
            let s: Vec<ComfortInput> = (0..n)
                .map(|i| {
                    let t = 0.1 * i as f64;
                    ComfortInput {
                        heading: y0 * t + yr(t) * 0.1,
                        accel_x: a0 + ax(t),
                        accel_y: ay(t),
                        yaw_rate: y0 + yr(t),
                        yaw_accel: 0.5 * yr(t),
                    }
                })
                .collect();
            let d = 1.461;
            let checks = comfort_checks(&s, d);
            assert_eq!(is_comfortable(&s, d), checks.all(), "{s:?}");
            let held = [
                checks.lon_accel,
                checks.lat_accel,
                checks.jerk,
                checks.lon_jerk,
                checks.yaw_accel,
                checks.yaw_rate,
            ];
            if held.iter().filter(|&&h| !h).count() == 1 {
                only_failure[held.iter().position(|&h| !h).unwrap()] += 1;
            }
        }
        assert!(only_failure.iter().all(|&k| k > 20), "{only_failure:?}");
    }

    #[test]
    fn extended_comfort_compares_the_overlap() {
        let a = cruise(41, -1.0, 0.05);
        assert_eq!(extended_comfort(&a, &a), 1.0);
        // A plan that brakes now where the previous one cruised.
        let b = cruise(41, -3.0, 0.05);
        assert_eq!(extended_comfort(&a, &b), 0.0);
        // Yaw rate differing by 0.2 rad/s fails the 0.1 rad/s threshold.
        let c = cruise(41, -1.0, 0.25);
        assert_eq!(extended_comfort(&a, &c), 0.0);
        assert_eq!(extended_comfort(&a[..5], &a[..5]), 1.0);
    }
}
