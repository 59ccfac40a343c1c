//! Step 3's per-sample work for a control-space population, in one pass: BM(u, v0) of every
//! sample (its poses written into the scorer batch), C_comf(u) and C_anchor(u).
//!
//! The CEM holds the population column-major (one contiguous slice of M values per control
//! dimension), so every step of every term is straight-line code over W samples at a time, with
//! each sample's rollout and comfort state held in registers across the n_p steps. Each lane does
//! exactly the scalar operations of `rollout_trusted`, `ComfortStep::between` summed by
//! `comfort_cost`, and `mean_squared_deviation`, in the same order, so the results equal the
//! sample-by-sample computation bit for bit, whatever W and whichever instruction set.
//!
//! The same generic pass is compiled twice more with wider vector units enabled (AVX2, AVX-512)
//! and picked at run time; none of them enables FMA contraction or reassociation (Rust never
//! does either on its own), so the dispatched paths are bit-identical to the portable one.

use toad_kin::{ComfortStep, Control, KinematicModel, Pose, RolloutLanes, Trajectory};
use toad_reward::Objective;

/// The inputs shared by every sample of one frame's population.
#[derive(Debug, Clone, Copy)]
pub struct Pass<'a> {
    /// BM on the frame's horizon.
    pub model: KinematicModel,
    /// v0.
    pub speed: f64,
    /// The control executed just before t = 0.
    pub last_control: Control,
    /// C_comf's limits and terms.
    pub objective: &'a Objective,
    /// u_base, flat `[a_1, ω_1, …]`.
    pub anchor: &'a [f64],
}

/// The instruction set the pass runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// Whatever the build targets (SSE2 on a default x86-64 build).
    Portable,
    /// AVX2, four f64 lanes per instruction.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// AVX-512F, eight f64 lanes per instruction.
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// The widest instruction set this CPU has (detected once by `std` and cached).
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }

    /// Its name, as the benches label it.
    #[cfg(feature = "bench-internals")]
    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => "avx512",
        }
    }

    /// Every instruction set this CPU can run (for the tests and benches comparing them).
    #[cfg(any(test, feature = "bench-internals"))]
    pub fn available() -> Vec<Isa> {
        let mut all = vec![Isa::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                all.push(Isa::Avx2);
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                all.push(Isa::Avx512);
            }
        }
        all
    }
}

/// Evaluates the column-major population `samples` (`[2·n_p × M]`, M = `anchor_costs.len()`):
/// writes each sample's poses row-major into `poses` (`[M × n_p]`), C_anchor into
/// `anchor_costs` and C_comf into `comfort_costs`.
pub fn evaluate(
    isa: Isa,
    pass: &Pass<'_>,
    samples: &[f64],
    poses: &mut [Pose],
    anchor_costs: &mut [f64],
    comfort_costs: &mut [f64],
) {
    match isa {
        Isa::Portable => evaluate_lanes::<8>(pass, samples, poses, anchor_costs, comfort_costs),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => wide::avx2(pass, samples, poses, anchor_costs, comfort_costs),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => wide::avx512(pass, samples, poses, anchor_costs, comfort_costs),
    }
}

/// Step 1's BM⁻¹ of every proposal (exact inverse), row-major into `controls` (n_p per proposal),
/// bit-identical to inverting them one by one.
pub(crate) fn invert(
    isa: Isa,
    model: &KinematicModel,
    proposals: &[Trajectory],
    speed: f64,
    controls: &mut [Control],
) {
    match isa {
        Isa::Portable => model.invert_lanes::<4>(proposals, speed, controls),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => wide::invert_avx2(model, proposals, speed, controls),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => wide::invert_avx512(model, proposals, speed, controls),
    }
}

/// The one place with `unsafe`: calling the pass compiled for a wider instruction set.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod wide {
    use super::{Pass, evaluate_lanes};
    use toad_kin::{Control, KinematicModel, Pose, Trajectory};

    pub(super) fn invert_avx2(
        model: &KinematicModel,
        proposals: &[Trajectory],
        speed: f64,
        controls: &mut [Control],
    ) {
        assert!(std::arch::is_x86_feature_detected!("avx2"));
        // SAFETY: the CPU has AVX2 (checked just above).
        unsafe { invert_avx2_pass(model, proposals, speed, controls) }
    }

    pub(super) fn invert_avx512(
        model: &KinematicModel,
        proposals: &[Trajectory],
        speed: f64,
        controls: &mut [Control],
    ) {
        assert!(std::arch::is_x86_feature_detected!("avx512f"));
        // SAFETY: the CPU has AVX-512F (checked just above).
        unsafe { invert_avx512_pass(model, proposals, speed, controls) }
    }

    #[target_feature(enable = "avx2")]
    fn invert_avx2_pass(
        model: &KinematicModel,
        proposals: &[Trajectory],
        speed: f64,
        controls: &mut [Control],
    ) {
        model.invert_lanes::<4>(proposals, speed, controls);
    }

    #[target_feature(enable = "avx512f")]
    fn invert_avx512_pass(
        model: &KinematicModel,
        proposals: &[Trajectory],
        speed: f64,
        controls: &mut [Control],
    ) {
        model.invert_lanes::<8>(proposals, speed, controls);
    }

    pub(super) fn avx2(
        pass: &Pass<'_>,
        samples: &[f64],
        poses: &mut [Pose],
        anchor_costs: &mut [f64],
        comfort_costs: &mut [f64],
    ) {
        assert!(std::arch::is_x86_feature_detected!("avx2"));
        // SAFETY: the CPU has AVX2 (checked just above), the only precondition of calling a
        // function compiled with it enabled.
        unsafe { avx2_pass(pass, samples, poses, anchor_costs, comfort_costs) }
    }

    pub(super) fn avx512(
        pass: &Pass<'_>,
        samples: &[f64],
        poses: &mut [Pose],
        anchor_costs: &mut [f64],
        comfort_costs: &mut [f64],
    ) {
        assert!(std::arch::is_x86_feature_detected!("avx512f"));
        // SAFETY: the CPU has AVX-512F (checked just above), the only precondition of calling
        // a function compiled with it enabled.
        unsafe { avx512_pass(pass, samples, poses, anchor_costs, comfort_costs) }
    }

    #[target_feature(enable = "avx2")]
    fn avx2_pass(
        pass: &Pass<'_>,
        samples: &[f64],
        poses: &mut [Pose],
        anchor_costs: &mut [f64],
        comfort_costs: &mut [f64],
    ) {
        evaluate_lanes::<8>(pass, samples, poses, anchor_costs, comfort_costs);
    }

    #[target_feature(enable = "avx512f")]
    fn avx512_pass(
        pass: &Pass<'_>,
        samples: &[f64],
        poses: &mut [Pose],
        anchor_costs: &mut [f64],
        comfort_costs: &mut [f64],
    ) {
        evaluate_lanes::<8>(pass, samples, poses, anchor_costs, comfort_costs);
    }
}

/// Lanes `first..first + count` of a column, zero-padded to W.
#[inline(always)]
fn lanes_of<const W: usize>(column: &[f64], first: usize, count: usize) -> [f64; W] {
    // The full group as a fixed-size copy (a variable-length one is a call to memcpy).
    if count == W {
        return column[first..first + W]
            .try_into()
            .expect("a full group of lanes");
    }
    let mut out = [0.0; W];
    out[..count].copy_from_slice(&column[first..first + count]);
    out
}

/// The pass, W samples at a time (a last, partial group computes on zero lanes and stores only
/// its own samples). W = 8 on every instruction set. toad's benches/population.rs times the
/// pass on each instruction set against the same work one sample at a time (the table is in
/// docs/performance.md, "Library choices").
#[inline(always)]
fn evaluate_lanes<const W: usize>(
    pass: &Pass<'_>,
    samples: &[f64],
    poses: &mut [Pose],
    anchor_costs: &mut [f64],
    comfort_costs: &mut [f64],
) {
    let m = anchor_costs.len();
    let n = pass.model.horizon().steps();
    debug_assert!(
        samples.len() == 2 * n * m
            && poses.len() == m * n
            && comfort_costs.len() == m
            && pass.anchor.len() == 2 * n
    );
    let inv_dt = 1.0 / pass.model.horizon().dt();
    let last = pass.last_control;
    let initial_lat = ComfortStep::initial_lat_accel(pass.speed, last);
    for first in (0..m).step_by(W) {
        let count = W.min(m - first);
        let mut rollout = RolloutLanes::<W>::new(&pass.model, pass.speed);
        let mut previous_accel = [last.accel; W];
        let mut previous_yaw_rate = [last.yaw_rate; W];
        let mut previous_lat = [initial_lat; W];
        let mut c_comf = [0.0; W];
        let mut c_anchor = [0.0; W];
        for k in 0..n {
            let accel = lanes_of::<W>(&samples[2 * k * m..(2 * k + 1) * m], first, count);
            let yaw_rate = lanes_of::<W>(&samples[(2 * k + 1) * m..(2 * k + 2) * m], first, count);
            rollout.step(&accel, &yaw_rate);
            let speed = rollout.speed();
            let (anchor_accel, anchor_yaw_rate) = (pass.anchor[2 * k], pass.anchor[2 * k + 1]);
            for l in 0..W {
                let previous = Control::new(previous_accel[l], previous_yaw_rate[l]);
                let u = Control::new(accel[l], yaw_rate[l]);
                let q = ComfortStep::between(previous, previous_lat[l], u, speed[l], inv_dt);
                c_comf[l] += pass.objective.comfort_step_cost(&q);
                previous_accel[l] = accel[l];
                previous_yaw_rate[l] = yaw_rate[l];
                previous_lat[l] = q.lat_accel;
                // C_anchor's sum in the flat vector's order: a_k, then ω_k.
                let (da, dw) = (accel[l] - anchor_accel, yaw_rate[l] - anchor_yaw_rate);
                c_anchor[l] += da * da;
                c_anchor[l] += dw * dw;
            }
            let (x, y, heading) = (rollout.x(), rollout.y(), rollout.heading());
            for l in 0..count {
                poses[(first + l) * n + k] = Pose::new(x[l], y[l], heading[l]);
            }
        }
        let d = (2 * n) as f64;
        for l in 0..count {
            comfort_costs[first + l] = c_comf[l];
            anchor_costs[first + l] = c_anchor[l] / d;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Isa, Pass, evaluate};
    use toad_kin::{ComfortStep, Control, Horizon, KinematicModel, Pose};
    use toad_reward::{ComfortTerms, Objective};

    /// The proposals' BM⁻¹ on every instruction set equals the inverse one by one, bit for bit.
    #[test]
    fn every_instruction_set_inverts_as_the_scalar_inverse() {
        let model = KinematicModel::new(Horizon::NAVSIM);
        let proposals: Vec<toad_kin::Trajectory> = (0..21)
            .map(|i| {
                let u: Vec<Control> = (0..8)
                    .map(|k| Control::new(0.3 * (i % 7) as f64 - 1.0, 0.02 * (k * i % 9) as f64))
                    .collect();
                let mut poses = model.rollout(&u, 6.0).unwrap().into_parts().0;
                poses[i % 8].y += 0.05 * i as f64;
                toad_kin::Trajectory::new(poses)
            })
            .collect();
        let mut expected = vec![Control::default(); 21 * 8];
        for (t, out) in proposals.iter().zip(expected.chunks_exact_mut(8)) {
            model.invert_trusted(t.poses(), 6.0, out);
        }
        let bits = |c: &[Control]| {
            c.iter()
                .flat_map(|u| [u.accel.to_bits(), u.yaw_rate.to_bits()])
                .collect::<Vec<_>>()
        };
        for isa in Isa::available() {
            let mut controls = vec![Control::default(); 21 * 8];
            super::invert(isa, &model, &proposals, 6.0, &mut controls);
            assert_eq!(bits(&controls), bits(&expected), "{isa:?}");
        }
    }

    /// Every instruction set gives what the sample-by-sample computation gives, bit for bit:
    /// random populations with large turns (the library sine path), braking through zero, and
    /// sizes that leave partial lane groups.
    #[test]
    fn every_instruction_set_equals_the_scalar_computation() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(99);
        let mut next = move || rng.random_range(-1.0..1.0);
        let objectives = [
            Objective::default(),
            Objective {
                comfort_terms: ComfortTerms {
                    jerk: false,
                    yaw_rate: false,
                    ..ComfortTerms::ALL
                },
                ..Objective::default()
            },
        ];
        for (steps, dt, m) in [
            (8, 0.5, 64),
            (8, 0.5, 13),
            (3, 0.1, 9),
            (12, 1.0, 17),
            (1, 0.5, 5),
        ] {
            for objective in &objectives {
                let model = KinematicModel::new(Horizon::new(steps, dt).unwrap());
                let d = 2 * steps;
                // Row-major samples for the reference, transposed for the pass.
                let rows: Vec<f64> = (0..m * d)
                    .map(|j| {
                        if j % 2 == 0 {
                            6.0 * next()
                        } else {
                            2.5 * next()
                        }
                    })
                    .collect();
                let mut columns = vec![0.0; m * d];
                for i in 0..m {
                    for j in 0..d {
                        columns[j * m + i] = rows[i * d + j];
                    }
                }
                let anchor: Vec<f64> = (0..d).map(|_| next()).collect();
                let (v0, last) = (3.0, Control::new(0.4, -0.1));
                let pass = Pass {
                    model,
                    speed: v0,
                    last_control: last,
                    objective,
                    anchor: &anchor,
                };
                let mut expected_poses = vec![Pose::default(); m * steps];
                let mut expected_anchor = vec![0.0; m];
                let mut expected_comfort = vec![0.0; m];
                for i in 0..m {
                    let x = &rows[i * d..(i + 1) * d];
                    let u: Vec<Control> = x
                        .chunks_exact(2)
                        .map(|c| Control::new(c[0], c[1]))
                        .collect();
                    let mut speeds = vec![0.0; steps];
                    let poses = &mut expected_poses[i * steps..(i + 1) * steps];
                    model.rollout_trusted(&u, v0, poses, &mut speeds);
                    let mut profile = vec![ComfortStep::default(); steps];
                    model.comfort_profile_into(&u, &speeds, v0, last, &mut profile);
                    expected_comfort[i] = objective.comfort_cost(&profile);
                    expected_anchor[i] = toad_reward::mean_squared_deviation(x, &anchor);
                }
                let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                let pose_bits = |p: &[Pose]| {
                    p.iter()
                        .flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.heading.to_bits()])
                        .collect::<Vec<_>>()
                };
                for isa in Isa::available() {
                    let mut poses = vec![Pose::default(); m * steps];
                    let mut anchor_costs = vec![0.0; m];
                    let mut comfort_costs = vec![0.0; m];
                    evaluate(
                        isa,
                        &pass,
                        &columns,
                        &mut poses,
                        &mut anchor_costs,
                        &mut comfort_costs,
                    );
                    let case = format!("{isa:?}, n_p = {steps}, M = {m}");
                    assert_eq!(pose_bits(&poses), pose_bits(&expected_poses), "{case}");
                    assert_eq!(bits(&anchor_costs), bits(&expected_anchor), "{case}");
                    assert_eq!(bits(&comfort_costs), bits(&expected_comfort), "{case}");
                }
            }
        }
    }
}
