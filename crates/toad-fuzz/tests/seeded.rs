//! The fuzz harnesses, bounded and seeded, on stable: mutated encodings of generated scenes for
//! [`toad_fuzz::scene`], random bytes for [`toad_fuzz::optimize`]. A failure prints the seed and
//! case; `cargo xtask fuzz <target>` runs the coverage-guided version.
//!
//! `TOAD_FUZZ_SCALE=n` multiplies the number of cases (default 1: a few seconds).

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use toad_sim::{Benchmark, Split};

fn scale() -> usize {
    std::env::var("TOAD_FUZZ_SCALE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
}

/// Float values that break code which checks only finiteness, or nothing.
const NASTY: [f64; 9] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::MAX,
    -f64::MAX,
    1e16,
    1e300,
    f64::MIN_POSITIVE,
    -0.0,
];

fn mutate(bytes: &[u8], rng: &mut Pcg64Mcg) -> Vec<u8> {
    let mut out = bytes.to_vec();
    match rng.random_range(0..5) {
        // A few bit flips.
        0 => {
            for _ in 0..rng.random_range(1..4) {
                let i = rng.random_range(0..out.len());
                out[i] ^= 1 << rng.random_range(0..8);
            }
        }
        // A nasty float planted at any offset (bincode writes f64 as 8 little-endian bytes).
        1 => {
            let v = NASTY[rng.random_range(0..NASTY.len())].to_le_bytes();
            let i = rng.random_range(0..out.len().saturating_sub(8).max(1));
            let end = (i + 8).min(out.len());
            out[i..end].copy_from_slice(&v[..end - i]);
        }
        // Truncation.
        2 => out.truncate(rng.random_range(0..out.len())),
        // A run of 0xFF (huge lengths and counts).
        3 => {
            let i = rng.random_range(0..out.len());
            let end = (i + rng.random_range(1..16)).min(out.len());
            out[i..end].fill(0xFF);
        }
        // A duplicated slice.
        _ => {
            let i = rng.random_range(0..out.len());
            let end = (i + rng.random_range(1..64)).min(out.len());
            let chunk = out[i..end].to_vec();
            out.splice(i..i, chunk);
        }
    }
    out
}

#[test]
fn mutated_scene_files_get_a_result_or_a_typed_error() {
    let mut scenes = Vec::new();
    for split in [Split::Navtest, Split::Navhard] {
        for scene in Benchmark::new(split, 7, 2026).generate_all().unwrap() {
            scenes.push(scene.to_bytes().unwrap());
        }
    }
    let mut rng = Pcg64Mcg::seed_from_u64(12);
    let cases = 600 * scale();
    for case in 0..cases {
        let original = &scenes[case % scenes.len()];
        let bytes = mutate(original, &mut rng);
        let result = std::panic::catch_unwind(|| toad_fuzz::scene(&bytes));
        assert!(result.is_ok(), "case {case} (seed 12) panicked");
    }
    // The unmutated scenes pass the harness's own checks.
    for bytes in &scenes {
        toad_fuzz::scene(bytes);
    }
}

#[test]
fn random_problems_configs_and_scorers_keep_the_optimiser_s_laws() {
    let mut rng = Pcg64Mcg::seed_from_u64(34);
    let cases = 4000 * scale();
    for case in 0..cases {
        let len = rng.random_range(0..1024);
        let bytes: Vec<u8> = (0..len).map(|_| rng.random()).collect();
        let result = std::panic::catch_unwind(|| toad_fuzz::optimize(&bytes));
        assert!(
            result.is_ok(),
            "case {case} (seed 34, {len} bytes) panicked"
        );
    }
}
