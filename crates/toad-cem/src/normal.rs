//! The bulk standard-normal generator behind [`Cem::sample`](crate::Cem::sample).
//!
//! # What it is
//!
//! A 1024-layer ziggurat (Marsaglia & Tsang 2000, with Marsaglia's 1964 exact tail method)
//! driven by [`STREAMS`] interleaved wyrand streams, with a `Pcg64Mcg` (from `rand_pcg`) as the
//! seed source and as the supply of the extra uniforms of the rare slow path.
//!
//! Every value starts from one 64-bit word `b` of its stream:
//!
//! * `j = b & 0x7ff`: the layer `i = j >> 1` and the sign (`j & 1`, set = negative);
//! * `k = b >> 11`: a 53-bit integer, `u = k·2⁻⁵³ ∈ [0, 1)`.
//!
//! The candidate is `x = ±u·ZX[i]`. If `u < ZX[i + 1] / ZX[i]` it lies inside the layer's
//! rectangle, entirely under the density, and is returned (99.6 % of values). Otherwise the
//! slow path finishes the ziggurat exactly: for the base layer (`i = 0`) it draws from the tail
//! beyond `R`; for the others it accepts `x` when a uniform height in the layer falls under
//! `exp(-x²/2)`, and if not starts a new attempt from the fallback `Pcg64Mcg`. This is the exact
//! ziggurat rejection sampler, so every value is exactly N(0, 1)-distributed up to the
//! resolution of the uniforms (2⁻⁵³ in the body; the tail is unbounded).
//!
//! Within one [`NormalSource::fill`] call, value `n` (in buffer order) takes its word from stream
//! `n % STREAMS`, each stream advancing in order; the fallback is consumed in buffer order by the
//! values that need it.
//!
//! # Why
//!
//! The crate is built for baseline x86-64 (SSE2, no FMA) and may not use `unsafe`, so neither
//! wider SIMD nor runtime-dispatched intrinsics are available. Under that constraint a ziggurat
//! fast path is the cheapest exact normal: one random word, two table loads, an integer compare
//! and one multiply per value, about 15 instructions with the random word included, ≈ 0.6 ns
//! per value on the 2-core benchmark machines (the old `rand_distr::StandardNormal` +
//! `Pcg64Mcg` path, ≈ 3.8 ns, is benchmarked next to it in `benches/cem.rs`). A vectorised
//! Box–Muller or polar method needs a log, a square root and a sine/cosine (or a rejection and
//! a division) per pair; with only two f64 lanes that is ≈ 30 instructions per value, and a
//! vectorised ziggurat is dominated by the scalar gathers and the random state traffic. The
//! fast path compares the 53-bit integer `k` against a precomputed `⌈R_i·2⁵³⌉`, which keeps the
//! test on the integer units while the FP units multiply, and the tables fold the sign and the
//! 2⁻⁵³ scale into the multiplier (both exact), so `x` is rounded once, exactly as `±u·ZX[i]`.
//!
//! Every value that misses the fast path costs a mispredicted branch, a call, fallback draws
//! and usually an `exp` (tens of nanoseconds), so the layer count trades that against the
//! tables' cache footprint: 1024 layers (99.6 % fast, 32 KiB of tables) measured ≈ 8 % faster
//! per `Cem::sample` + `Cem::refit` than 512 (99.2 %, 16 KiB), and separate `scaled` / `limit`
//! arrays beat interleaved entries (one index scale fewer).
//!
//! wyrand (Wang Yi: a Weyl sequence mixed by one 64×64→128-bit multiply, folded by xor) passes
//! BigCrush and PractRand, costs five instructions per word, and its only loop-carried
//! dependency is the Weyl add, so its streams pipeline freely; two streams measured faster than
//! one or four. Its period, 2⁶⁴ per stream, is far beyond any CEM run.
//!
//! Every operation of the fast path is a correctly rounded IEEE operation or an integer one, so
//! a seed fixes every value bit for bit (the rare slow path uses `f64::exp` and `f64::ln`, which
//! are deterministic on a given platform).

use rand::{RngCore, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::ziggurat_tables::{R, ZF, ZX};

/// The number of interleaved wyrand streams.
pub(crate) const STREAMS: usize = 2;

/// The wyrand Weyl increment.
const WY_INCREMENT: u64 = 0xa076_1d64_78bd_642f;
/// The wyrand mixing constant.
const WY_MIX: u64 = 0xe703_7ed1_a0b4_28db;

/// 2⁻⁵³: the value of one step of `k`.
const TWO_POW_M53: f64 = 1.0 / (1u64 << 53) as f64;
/// 2⁵³.
const TWO_POW_53: f64 = (1u64 << 53) as f64;

/// The fast-path tables, indexed by `j = b & 0x7ff` (layer `j >> 1`, sign `j & 1`).
struct FastTables {
    /// `±ZX[i]·2⁻⁵³`: `k as f64 * scaled[j]` is `±u·ZX[i]`, rounded once.
    scaled: [f64; 2048],
    /// `⌈ZX[i + 1] / ZX[i] · 2⁵³⌉`: `k < limit[j]` exactly when `u < ZX[i + 1] / ZX[i]`.
    limit: [u64; 2048],
}

/// The fast-path tables, built at compile time from the shared edges.
static FAST: FastTables = fast_tables();

const fn fast_tables() -> FastTables {
    let mut scaled = [0.0; 2048];
    let mut limit = [0u64; 2048];
    let mut j = 0;
    while j < 2048 {
        let i = j >> 1;
        let width = ZX[i] * TWO_POW_M53;
        scaled[j] = if j & 1 == 1 { -width } else { width };
        // R_i·2⁵³ is exact (a power-of-two scaling); round it up to an integer.
        let bound = ZX[i + 1] / ZX[i] * TWO_POW_53;
        let floor = bound as u64;
        limit[j] = if (floor as f64) < bound {
            floor + 1
        } else {
            floor
        };
        j += 1;
    }
    FastTables { scaled, limit }
}

/// One wyrand step.
#[inline(always)]
fn wyrand(state: &mut u64) -> u64 {
    *state = state.wrapping_add(WY_INCREMENT);
    let product = u128::from(*state) * u128::from(*state ^ WY_MIX);
    ((product >> 64) as u64) ^ (product as u64)
}

/// A seeded source of standard normals, filled in bulk.
#[derive(Clone, Debug)]
pub(crate) struct NormalSource {
    streams: [u64; STREAMS],
    fallback: Pcg64Mcg,
}

impl NormalSource {
    /// Seeds the source: `Pcg64Mcg::seed_from_u64(seed)` gives the initial state of stream 0,
    /// then of stream 1, …, and then serves as the fallback.
    pub(crate) fn new(seed: u64) -> NormalSource {
        let mut fallback = Pcg64Mcg::seed_from_u64(seed);
        let streams = std::array::from_fn(|_| fallback.next_u64());
        NormalSource { streams, fallback }
    }

    /// Overwrites `out` with independent standard normals (see the module documentation for
    /// the order in which the streams are used). Does not allocate.
    pub(crate) fn fill(&mut self, out: &mut [f64]) {
        // Local copies keep the states in registers across the loop.
        let mut streams = self.streams;
        let fast = &FAST;
        let mut chunks = out.chunks_exact_mut(STREAMS);
        for chunk in &mut chunks {
            for (x, state) in chunk.iter_mut().zip(&mut streams) {
                *x = fast_or_slow(fast, wyrand(state), &mut self.fallback);
            }
        }
        for (x, state) in chunks.into_remainder().iter_mut().zip(&mut streams) {
            *x = fast_or_slow(fast, wyrand(state), &mut self.fallback);
        }
        self.streams = streams;
    }

    /// The values [`fill`](NormalSource::fill) would give `out`, stored column-major instead:
    /// value t of the row-major order (row t / d, dimension t mod d, d = `out.len() / rows`) goes
    /// to `out[(t mod d)·rows + t / d]`. Does not allocate.
    pub(crate) fn fill_columns(&mut self, out: &mut [f64], rows: usize) {
        let dim = out.len() / rows;
        let mut streams = self.streams;
        let fast = &FAST;
        if dim.is_multiple_of(STREAMS) {
            // Each row takes whole rounds of the streams, so stream s always feeds the dimensions
            // ≡ s (mod STREAMS): plain loops, the states in registers.
            for row in 0..rows {
                for first in (0..dim).step_by(STREAMS) {
                    for (s, state) in streams.iter_mut().enumerate() {
                        out[(first + s) * rows + row] =
                            fast_or_slow(fast, wyrand(state), &mut self.fallback);
                    }
                }
            }
        } else {
            // (row, dimension) of the next value in row-major order.
            let (mut row, mut column) = (0, 0);
            let mut next_index = || {
                let index = column * rows + row;
                column += 1;
                if column == dim {
                    column = 0;
                    row += 1;
                }
                index
            };
            for _ in 0..out.len() / STREAMS {
                for state in &mut streams {
                    out[next_index()] = fast_or_slow(fast, wyrand(state), &mut self.fallback);
                }
            }
            for state in streams.iter_mut().take(out.len() % STREAMS) {
                out[next_index()] = fast_or_slow(fast, wyrand(state), &mut self.fallback);
            }
        }
        self.streams = streams;
    }
}

/// The ziggurat value for one word: the fast path inline, the rest out of line.
#[inline(always)]
fn fast_or_slow(fast: &FastTables, bits: u64, fallback: &mut Pcg64Mcg) -> f64 {
    let j = (bits & 0x7ff) as usize;
    let k = bits >> 11;
    if k < fast.limit[j] {
        // k < 2⁵³, so the signed conversion is exact (and a single instruction).
        k as i64 as f64 * fast.scaled[j]
    } else {
        slow_path(bits, fallback)
    }
}

/// A uniform in [0, 1) with 53 bits from the fallback.
fn fallback_uniform(fallback: &mut Pcg64Mcg) -> f64 {
    (fallback.next_u64() >> 11) as f64 * TWO_POW_M53
}

/// The rest of the ziggurat for a word whose candidate left its layer's rectangle (and for
/// every further attempt, drawn from the fallback).
#[cold]
#[inline(never)]
fn slow_path(mut bits: u64, fallback: &mut Pcg64Mcg) -> f64 {
    loop {
        let j = (bits & 0x7ff) as usize;
        let i = j >> 1;
        let k = bits >> 11;
        let signed = |v: f64| if j & 1 == 1 { -v } else { v };
        if k < FAST.limit[j] {
            // Inside the rectangle (only reachable by a fallback attempt).
            return k as i64 as f64 * FAST.scaled[j];
        }
        let magnitude = k as i64 as f64 * TWO_POW_M53 * ZX[i];
        if i == 0 {
            // The tail beyond R (Marsaglia 1964): exact, unbounded.
            loop {
                let a = -(1.0 - fallback_uniform(fallback)).ln() / R;
                let b = -(1.0 - fallback_uniform(fallback)).ln();
                if 2.0 * b > a * a {
                    return signed(R + a);
                }
            }
        }
        // The wedge between the rectangle and the density.
        let height = ZF[i] + fallback_uniform(fallback) * (ZF[i + 1] - ZF[i]);
        if height < (-0.5 * magnitude * magnitude).exp() {
            return signed(magnitude);
        }
        bits = fallback.next_u64();
    }
}
