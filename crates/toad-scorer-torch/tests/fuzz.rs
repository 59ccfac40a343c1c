//! The loader, fed mutated, truncated and random copies of fixtures, either loads a module that
//! passes the dry run or returns a typed error: it never panics or aborts.
//!
//! `TOAD_FUZZ_SCALE=n` multiplies the number of cases (default 1: about 700 files).

mod common;

use common::fixture;
use toad_scorer_torch::{TorchScorer, TorchScorerError as E};

/// A small deterministic generator (xorshift64*), so failures replay.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

#[derive(Default, Debug)]
struct Tally {
    loaded: usize,
    corrupt: usize,
    other: usize,
}

fn try_load(bytes: &[u8], what: &str, tally: &mut Tally) {
    match TorchScorer::options().load_bytes(bytes, what) {
        Ok(mut s) => {
            // A module that loads must also run (the dry run did; run once more by hand).
            let zeros = vec![toad_kin::Pose::default(); 2 * s.steps()];
            let batch = toad_reward::TrajectoryBatch::new(&zeros, s.steps()).unwrap();
            let _ = s.score_batch_example(batch);
            tally.loaded += 1;
        }
        Err(E::Corrupt { .. }) => tally.corrupt += 1,
        Err(e) => {
            // Any other typed error is fine too; it must render without panicking.
            let _ = e.to_string();
            tally.other += 1;
        }
    }
}

trait Example {
    fn score_batch_example(&mut self, batch: toad_reward::TrajectoryBatch<'_>) -> Option<()>;
}

impl Example for TorchScorer {
    fn score_batch_example(&mut self, batch: toad_reward::TrajectoryBatch<'_>) -> Option<()> {
        let obs = match self
            .module()
            .method_is::<toad_scorer_torch::tch::IValue>("example_observation", &[])
        {
            Ok(toad_scorer_torch::tch::IValue::TensorList(ts)) => ts,
            _ => return None,
        };
        let f = self.encode_observation(&obs).ok()?;
        let mut scores = vec![0.0; batch.len()];
        self.score_batch(&f, batch, &mut scores).ok()
    }
}

fn scale() -> usize {
    std::env::var("TOAD_FUZZ_SCALE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1)
}

fn fuzz(
    name: &str,
    seed: u64,
    flips: usize,
    truncations: usize,
    overwrites: usize,
    tail: usize,
) -> Tally {
    let (flips, truncations, overwrites) =
        (flips * scale(), truncations * scale(), overwrites * scale());
    let good = std::fs::read(fixture(name)).unwrap();
    let mut rng = Rng(seed);
    let mut tally = Tally::default();

    // Truncation at evenly spread offsets plus the last `tail` bytes one by one (the zip
    // directory).
    let n = good.len();
    let mut cuts: Vec<usize> = (0..truncations).map(|i| i * n / truncations).collect();
    cuts.extend(n.saturating_sub(tail)..n);
    for cut in cuts {
        try_load(&good[..cut], &format!("{name} cut at {cut}"), &mut tally);
    }
    // Single bit flips anywhere.
    for _ in 0..flips {
        let mut bytes = good.clone();
        let at = rng.below(n);
        bytes[at] ^= 1 << rng.below(8);
        try_load(&bytes, &format!("{name} flip at {at}"), &mut tally);
    }
    // Runs of garbage written over the file.
    for _ in 0..overwrites {
        let mut bytes = good.clone();
        let at = rng.below(n);
        let len = 1 + rng.below(64).min(n - at - 1);
        for b in &mut bytes[at..at + len] {
            *b = rng.next() as u8;
        }
        try_load(&bytes, &format!("{name} garbage at {at}"), &mut tally);
    }
    eprintln!("{name}: {tally:?}");
    tally
}

#[test]
fn fuzz_minimal() {
    let t = fuzz("minimal.pt", 0x9E37_79B9_7F4A_7C15, 200, 60, 80, 150);
    assert!(t.corrupt > 0);
}

#[test]
fn fuzz_small() {
    let t = fuzz("small.pt", 0xD1B5_4A32_D192_ED03, 40, 16, 20, 40);
    assert!(t.corrupt > 0);
}

#[test]
fn random_bytes() {
    let mut rng = Rng(7);
    let mut tally = Tally::default();
    for len in [0, 1, 4, 22, 64, 100, 1000, 10_000] {
        for _ in 0..5 {
            let bytes: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
            try_load(&bytes, "random", &mut tally);
            // Random bytes behind a zip local-file signature.
            let mut zipish = b"PK\x03\x04".to_vec();
            zipish.extend(&bytes);
            try_load(&zipish, "zip-ish", &mut tally);
        }
    }
    assert_eq!(tally.loaded, 0);
}
