//! A deliberately plain, scalar re-implementation of the crate's standard-normal generator
//! (see `src/normal.rs`): the same seeding, the same streams, the same ziggurat, written the
//! textbook way (no precomputed fast-path tables, no integer tricks, one value at a time) so
//! that a test comparing it with `Cem::sample` bit for bit checks the optimised code.
//!
//! Only the layer edges (`src/ziggurat_tables.rs`, data) are shared; `tests/normal.rs` checks
//! those against their defining recurrence.

#![allow(dead_code)]

use rand::{RngCore, SeedableRng};
use rand_pcg::Pcg64Mcg;

#[path = "../../src/ziggurat_tables.rs"]
pub mod tables;

use tables::{R, ZF, ZX};

/// How many wyrand streams are interleaved.
pub const STREAMS: usize = 2;

/// The reference generator.
pub struct Reference {
    /// The wyrand states.
    streams: Vec<u64>,
    /// The seed source, then the supply of the slow path.
    fallback: Pcg64Mcg,
    /// How many values needed more than the rectangle test of their first attempt.
    pub slow_values: usize,
}

impl Reference {
    pub fn new(seed: u64) -> Reference {
        let mut fallback = Pcg64Mcg::seed_from_u64(seed);
        let streams = (0..STREAMS).map(|_| fallback.next_u64()).collect();
        Reference {
            streams,
            fallback,
            slow_values: 0,
        }
    }

    /// wyrand: a Weyl sequence, mixed by a 64×64→128-bit product folded with xor.
    fn word(&mut self, stream: usize) -> u64 {
        let s = self.streams[stream].wrapping_add(0xa076_1d64_78bd_642f);
        self.streams[stream] = s;
        let product = (s as u128) * ((s ^ 0xe703_7ed1_a0b4_28db) as u128);
        ((product >> 64) as u64) ^ (product as u64)
    }

    /// A uniform in [0, 1) from the top 53 bits of a fallback word.
    fn uniform(&mut self) -> f64 {
        (self.fallback.next_u64() >> 11) as f64 / 9_007_199_254_740_992.0
    }

    /// One standard normal by the ziggurat whose first attempt uses `word`.
    fn normal_from(&mut self, mut word: u64) -> f64 {
        for attempt in 0.. {
            let layer = ((word & 0x7ff) >> 1) as usize;
            let sign = if word & 1 == 1 { -1.0 } else { 1.0 };
            let u = (word >> 11) as f64 / 9_007_199_254_740_992.0;
            let x = u * ZX[layer];
            // Inside the layer's rectangle.
            if u < ZX[layer + 1] / ZX[layer] {
                return sign * x;
            }
            if attempt == 0 {
                self.slow_values += 1;
            }
            if layer == 0 {
                loop {
                    let a = -(1.0 - self.uniform()).ln() / R;
                    let b = -(1.0 - self.uniform()).ln();
                    if 2.0 * b > a * a {
                        return sign * (R + a);
                    }
                }
            }
            let y = ZF[layer] + self.uniform() * (ZF[layer + 1] - ZF[layer]);
            if y < (-x * x / 2.0).exp() {
                return sign * x;
            }
            word = self.fallback.next_u64();
        }
        unreachable!()
    }

    /// The values of one fill of `count` normals: value n from stream n % STREAMS.
    pub fn fill(&mut self, count: usize) -> Vec<f64> {
        (0..count)
            .map(|n| {
                let word = self.word(n % STREAMS);
                self.normal_from(word)
            })
            .collect()
    }
}
