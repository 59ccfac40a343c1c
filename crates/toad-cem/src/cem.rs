use std::cmp::Ordering;

use crate::normal::NormalSource;
use crate::{BatchObjective, CemConfig, CemError, IterationStats, RunError};

/// How a [`Cem`] stores its population of M samples in R^d.
///
/// The layout changes where each value is stored, never which value it is: a seed gives the same
/// samples, the same μ and σ and the same statistics bit for bit in both layouts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Layout {
    /// `[M × d]`: row i (sample i) at `i·d..(i+1)·d`. The default.
    #[default]
    RowMajor,
    /// `[d × M]`: column j (dimension j of every sample) at `j·M..(j+1)·M`, for callers that
    /// evaluate the population with straight-line loops over samples.
    ColumnMajor,
}

/// Box bounds, validated finite with `lower <= upper` per dimension.
#[derive(Clone, Debug)]
struct Bounds {
    lower: Vec<f64>,
    upper: Vec<f64>,
}

/// A Cross-Entropy Method optimiser over R^d with a diagonal Gaussian N(μ, diag(σ²)).
///
/// One iteration is [`sample`](Cem::sample) (M draws, clamped to the optional bounds), an
/// evaluation of all M rows by the caller, and [`refit`](Cem::refit) to the E highest-valued rows
/// (maximisation). [`run`](Cem::run) and [`step`](Cem::step) drive that loop with a
/// [`BatchObjective`].
///
/// Every buffer is allocated by [`new`](Cem::new); `sample`, `refit`, `step` and
/// [`reset`](Cem::reset) do not allocate. A seed fixes every result bit for bit: it seeds a
/// `Pcg64Mcg` (`seed_from_u64`), which seeds the bulk standard-normal generator (a ziggurat over
/// interleaved wyrand streams, see `src/normal.rs`), and each [`sample`](Cem::sample) fills the
/// population with standard normals in row-major order (row 0's dimensions first), which then
/// become μ + σ·ξ.
#[derive(Clone, Debug)]
pub struct Cem {
    config: CemConfig,
    dim: usize,
    /// μ, the current mean.
    mean: Vec<f64>,
    /// σ, the current per-dimension standard deviation (always >= ε).
    std: Vec<f64>,
    /// ε, the per-dimension std floor.
    floor: Vec<f64>,
    bounds: Option<Bounds>,
    layout: Layout,
    /// The seeded standard-normal generator.
    normals: NormalSource,
    /// The population, [M × d] or [d × M] by `layout`.
    samples: Vec<f64>,
    /// The values of the last [`Cem::step`], one per row.
    values: Vec<f64>,
    /// Row indices; after a refit its first E entries are the elites, best first.
    order: Vec<usize>,
    /// Scratch for the ranking (M entries each): the candidate rows and their keys.
    rank_candidates: Vec<usize>,
    rank_keys: Vec<f64>,
    next_mean: Vec<f64>,
    next_std: Vec<f64>,
    /// The elites gathered row-major `[E × d]` for a refit in the column-major layout (empty in
    /// the row-major one).
    gathered: Vec<f64>,
    /// Whether `samples` has been drawn since the last refit (or new/reset).
    fresh: bool,
    /// How many entries of `order` are valid elite indices (0 or E).
    ranked: usize,
}

impl Cem {
    /// Creates a CEM over R^d, d = `mean.len()`, with μ0 = `mean` and σ0 = `std`.
    ///
    /// σ0 is raised to the floor ε where it is below it; ε defaults to zeros (see
    /// [`with_floor`](Cem::with_floor)). All buffers are allocated here.
    ///
    /// # Errors
    /// An invalid `config` (see [`CemConfig::validate`]), an empty `mean`, a `std` of another
    /// length, a non-finite mean entry, or a negative or non-finite std entry.
    pub fn new(config: CemConfig, mean: &[f64], std: &[f64], seed: u64) -> Result<Cem, CemError> {
        config.validate()?;
        let dim = mean.len();
        if dim == 0 {
            return Err(CemError::ZeroDimension);
        }
        check_start(dim, mean, std)?;
        let population = config.population;
        Ok(Cem {
            config,
            dim,
            mean: mean.to_vec(),
            std: std.to_vec(),
            floor: vec![0.0; dim],
            bounds: None,
            layout: Layout::RowMajor,
            normals: NormalSource::new(seed),
            samples: vec![0.0; population * dim],
            values: vec![f64::NAN; population],
            order: (0..population).collect(),
            rank_candidates: vec![0; population],
            rank_keys: vec![0.0; population],
            next_mean: vec![0.0; dim],
            next_std: vec![0.0; dim],
            gathered: Vec::new(),
            fresh: false,
            ranked: 0,
        })
    }

    /// Sets the per-dimension std floor ε (σ never drops below it) and raises σ to it.
    ///
    /// # Errors
    /// A `floor` whose length is not d, or with a negative or non-finite entry.
    pub fn with_floor(mut self, floor: &[f64]) -> Result<Cem, CemError> {
        self.set_floor(floor)?;
        Ok(self)
    }

    /// Sets box bounds: every sample is clamped into `[lower, upper]` per dimension.
    ///
    /// A mean outside the box is allowed; its samples are simply clamped.
    ///
    /// # Errors
    /// `lower` or `upper` of a length other than d, a non-finite bound, or `lower > upper`.
    pub fn with_bounds(mut self, lower: &[f64], upper: &[f64]) -> Result<Cem, CemError> {
        self.set_bounds(lower, upper)?;
        Ok(self)
    }

    /// Stores the population in `layout` from the next [`sample`](Cem::sample) on (the current
    /// samples are discarded: [`refit`](Cem::refit) needs a fresh `sample` first).
    pub fn with_layout(mut self, layout: Layout) -> Cem {
        if layout != self.layout {
            self.layout = layout;
            self.samples.fill(0.0);
            // E <= M always, also after `set_config`.
            self.gathered = match layout {
                Layout::RowMajor => Vec::new(),
                Layout::ColumnMajor => vec![0.0; self.samples.len()],
            };
            self.fresh = false;
            self.ranked = 0;
        }
        self
    }

    /// How the population is stored.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// In-place [`with_floor`](Cem::with_floor) for a reused CEM: replaces ε and raises σ to it.
    /// Does not allocate.
    ///
    /// # Errors
    /// As for `with_floor`; on error nothing changes.
    pub fn set_floor(&mut self, floor: &[f64]) -> Result<(), CemError> {
        check_len("floor", floor.len(), self.dim, "dimension")?;
        check_std("floor", floor)?;
        self.floor.copy_from_slice(floor);
        raise_to_floor(&mut self.std, &self.floor);
        Ok(())
    }

    /// In-place [`with_bounds`](Cem::with_bounds) for a reused CEM: replaces the box, which
    /// applies from the next [`sample`](Cem::sample) on. Allocates only the first time a CEM gets
    /// bounds.
    ///
    /// # Errors
    /// As for `with_bounds`; on error nothing changes.
    pub fn set_bounds(&mut self, lower: &[f64], upper: &[f64]) -> Result<(), CemError> {
        check_len("lower bound", lower.len(), self.dim, "dimension")?;
        check_len("upper bound", upper.len(), self.dim, "dimension")?;
        for (index, (&lo, &hi)) in lower.iter().zip(upper).enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(CemError::InvalidBounds {
                    index,
                    lower: lo,
                    upper: hi,
                });
            }
        }
        match &mut self.bounds {
            Some(bounds) => {
                bounds.lower.copy_from_slice(lower);
                bounds.upper.copy_from_slice(upper);
            }
            None => {
                self.bounds = Some(Bounds {
                    lower: lower.to_vec(),
                    upper: upper.to_vec(),
                });
            }
        }
        Ok(())
    }

    /// Removes the box bounds (samples are no longer clamped).
    pub fn clear_bounds(&mut self) {
        self.bounds = None;
    }

    /// Changes E and α of a reused CEM; M must stay the same (the buffers are sized by it).
    /// Does not allocate. Takes effect at the next [`refit`](Cem::refit).
    ///
    /// # Errors
    /// An invalid `config`, or [`CemError::PopulationChanged`]; on error nothing changes.
    pub fn set_config(&mut self, config: CemConfig) -> Result<(), CemError> {
        config.validate()?;
        if config.population != self.config.population {
            return Err(CemError::PopulationChanged {
                current: self.config.population,
                requested: config.population,
            });
        }
        self.config = config;
        self.ranked = 0;
        Ok(())
    }

    /// Re-initialises for a new problem of the same dimension and configuration: μ0 = `mean`,
    /// σ0 = max(`std`, ε), a fresh random stream from `seed`. The floor and bounds are kept and
    /// no memory is allocated. Afterwards the CEM behaves exactly like a new one built with the
    /// same arguments, floor and bounds.
    ///
    /// # Errors
    /// As for [`new`](Cem::new), plus a `mean` whose length is not d. On error nothing changes.
    pub fn reset(&mut self, mean: &[f64], std: &[f64], seed: u64) -> Result<(), CemError> {
        check_len("mean", mean.len(), self.dim, "dimension")?;
        check_start(self.dim, mean, std)?;
        self.mean.copy_from_slice(mean);
        self.std.copy_from_slice(std);
        raise_to_floor(&mut self.std, &self.floor);
        self.normals = NormalSource::new(seed);
        self.values.fill(f64::NAN);
        self.fresh = false;
        self.ranked = 0;
        Ok(())
    }

    /// d, the dimension of the search space.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The configuration (M, E, α).
    pub fn config(&self) -> &CemConfig {
        &self.config
    }

    /// μ, the current mean.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// σ, the current per-dimension standard deviation (never below the floor).
    pub fn std(&self) -> &[f64] {
        &self.std
    }

    /// ε, the per-dimension std floor (zeros unless set with [`with_floor`](Cem::with_floor)).
    pub fn floor(&self) -> &[f64] {
        &self.floor
    }

    /// The box bounds `(lower, upper)`, if any.
    pub fn bounds(&self) -> Option<(&[f64], &[f64])> {
        self.bounds
            .as_ref()
            .map(|b| (b.lower.as_slice(), b.upper.as_slice()))
    }

    /// Draws M samples x = μ + σ·ξ, ξ ~ N(0, I), clamps them to the bounds, stores them in the
    /// CEM's [`Layout`] (row-major `[M × d]` unless set otherwise) and returns them.
    ///
    /// The caller may modify the returned rows (e.g. repair them, or put a warm-start proposal
    /// in a row); [`refit`](Cem::refit) uses the rows as they are then. Does not allocate.
    pub fn sample(&mut self) -> &mut [f64] {
        // ξ for the whole population at once (drawn in row-major order in either layout), then
        // x = μ + σ·ξ in place.
        let (lower, upper) = match &self.bounds {
            None => (&[][..], &[][..]),
            Some(b) => (&b.lower[..], &b.upper[..]),
        };
        let bounded = self.bounds.is_some();
        match self.layout {
            Layout::RowMajor => {
                self.normals.fill(&mut self.samples);
                if bounded {
                    scale_columns::<true>(&mut self.samples, &self.mean, &self.std, lower, upper);
                } else {
                    scale_columns::<false>(&mut self.samples, &self.mean, &self.std, lower, upper);
                }
            }
            Layout::ColumnMajor => {
                let population = self.config.population;
                self.normals.fill_columns(&mut self.samples, population);
                if bounded {
                    scale_rows::<true>(&mut self.samples, &self.mean, &self.std, lower, upper);
                } else {
                    scale_rows::<false>(&mut self.samples, &self.mean, &self.std, lower, upper);
                }
            }
        }
        self.fresh = true;
        self.ranked = 0;
        &mut self.samples
    }

    /// The current population in the CEM's [`Layout`] (zeros before the first
    /// [`sample`](Cem::sample)).
    pub fn samples(&self) -> &[f64] {
        &self.samples
    }

    /// The current population, editable in place without drawing anew (e.g. to repair a row
    /// after [`CemError::NonFiniteSample`] and refit the same samples).
    pub fn samples_mut(&mut self) -> &mut [f64] {
        &mut self.samples
    }

    /// Row `index` of the current population, or `None` if `index >= M` or the layout is
    /// [`Layout::ColumnMajor`] (whose rows are not contiguous; see [`sample_value`](Cem::sample_value)).
    pub fn sample_row(&self, index: usize) -> Option<&[f64]> {
        (index < self.config.population && self.layout == Layout::RowMajor)
            .then(|| &self.samples[index * self.dim..(index + 1) * self.dim])
    }

    /// Entry `dim` of sample `row` in either layout, or `None` out of range.
    pub fn sample_value(&self, row: usize, dim: usize) -> Option<f64> {
        (row < self.config.population && dim < self.dim).then(|| self.samples[self.index(row, dim)])
    }

    /// Where entry `dim` of sample `row` is stored.
    #[inline]
    fn index(&self, row: usize, dim: usize) -> usize {
        match self.layout {
            Layout::RowMajor => row * self.dim + dim,
            Layout::ColumnMajor => dim * self.config.population + row,
        }
    }

    /// The row indices of the elites of the last [`refit`](Cem::refit), best first. Empty before
    /// the first refit and after [`sample`](Cem::sample) or [`reset`](Cem::reset).
    pub fn elite_indices(&self) -> &[usize] {
        &self.order[..self.ranked]
    }

    /// The values the objective gave the population in the last [`step`](Cem::step) or
    /// [`run`](Cem::run) iteration (NaN before any).
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// Refits the Gaussian to the E highest-valued rows of the current samples.
    ///
    /// `values` holds one value per sample row, higher is better. Any non-finite value (NaN,
    /// +∞, −∞) ranks below every finite one; ties are broken by the lower row index, so the
    /// ranking is a deterministic total order. With the elites' per-dimension mean m and
    /// population std s (ddof = 0):
    ///
    /// * μ ← α·m + (1−α)·μ
    /// * σ ← max(α·max(s, ε) + (1−α)·σ, ε), except that σ is kept unchanged when E = 1 (one
    ///   elite has no spread; the public reference does the same).
    ///
    /// With α = 1 the new μ is exactly m. Does not allocate.
    ///
    /// # Errors
    /// `values` of a length other than M; no [`sample`](Cem::sample) since the last refit,
    /// `new` or `reset` ([`CemError::NotSampled`]); an elite row with a non-finite entry; an
    /// update that overflows. On error μ and σ are unchanged.
    pub fn refit(&mut self, values: &[f64]) -> Result<IterationStats, CemError> {
        let population = self.config.population;
        let elites = self.config.elites;
        let alpha = self.config.smoothing;
        let dim = self.dim;
        check_len("values", values.len(), population, "sample row")?;
        if !self.fresh {
            return Err(CemError::NotSampled);
        }

        // The population's value statistics first: a serial chain of additions that the CPU can
        // overlap with the ranking below.
        let (mut sum, mut finite) = (0.0, 0usize);
        for &v in values.iter().filter(|v| v.is_finite()) {
            sum += v;
            finite += 1;
        }

        // Rank: the E best rows (value descending, then row ascending) go first, best first.
        rank_elites(
            values,
            elites,
            &mut self.order,
            &mut self.rank_keys,
            &mut self.rank_candidates,
        );
        let elite_rows = &self.order[..elites];

        // The elites as contiguous rows: in place for the row-major layout, gathered for the
        // column-major one, so that every sum below runs over d independent accumulators.
        let by_row = match self.layout {
            Layout::RowMajor => true,
            Layout::ColumnMajor => {
                for (gathered, &row) in self.gathered.chunks_exact_mut(dim).zip(elite_rows) {
                    for (j, x) in gathered.iter_mut().enumerate() {
                        *x = self.samples[j * population + row];
                    }
                }
                false
            }
        };
        let source = if by_row {
            &self.samples
        } else {
            &self.gathered
        };
        let elite = |e: usize| {
            let r = if by_row { elite_rows[e] } else { e };
            &source[r * dim..(r + 1) * dim]
        };

        for (e, &row) in elite_rows.iter().enumerate() {
            let x = elite(e);
            // A branch-free (vectorised) screen; the search for the offending entry only on
            // failure.
            if x.iter().fold(false, |bad, v| bad | !v.is_finite()) {
                let (index, &value) = x
                    .iter()
                    .enumerate()
                    .find(|(_, v)| !v.is_finite())
                    .expect("a non-finite entry");
                return Err(CemError::NonFiniteSample { row, index, value });
            }
        }

        // m: the elites' mean, summed in rank order.
        self.next_mean.fill(0.0);
        for e in 0..elites {
            for (acc, &v) in self.next_mean.iter_mut().zip(elite(e)) {
                *acc += v;
            }
        }
        let count = elites as f64;
        for acc in &mut self.next_mean {
            *acc /= count;
        }

        if elites == 1 {
            self.next_std.copy_from_slice(&self.std);
        } else {
            // s: the elites' population std (ddof = 0), two-pass around m.
            self.next_std.fill(0.0);
            for e in 0..elites {
                for ((acc, &v), &m) in self.next_std.iter_mut().zip(elite(e)).zip(&self.next_mean) {
                    let dv = v - m;
                    *acc += dv * dv;
                }
            }
            // The divisions and square roots in a loop of their own, which vectorises.
            for s in &mut self.next_std {
                *s = (*s / count).sqrt();
            }
            for ((s, &eps), &sigma) in self.next_std.iter_mut().zip(&self.floor).zip(&self.std) {
                let fitted = s.max(eps);
                *s = if alpha == 1.0 {
                    fitted
                } else {
                    (alpha * fitted + (1.0 - alpha) * sigma).max(eps)
                };
            }
        }
        if alpha != 1.0 {
            for (m, &mu) in self.next_mean.iter_mut().zip(&self.mean) {
                *m = alpha * *m + (1.0 - alpha) * mu;
            }
        }
        let overflow = self
            .next_mean
            .iter()
            .zip(&self.next_std)
            .position(|(m, s)| !(m.is_finite() && s.is_finite()));
        if let Some(index) = overflow {
            return Err(CemError::NonFiniteUpdate { index });
        }
        std::mem::swap(&mut self.mean, &mut self.next_mean);
        std::mem::swap(&mut self.std, &mut self.next_std);

        let (mut elite_sum, mut elite_finite) = (0.0, 0usize);
        for &v in elite_rows
            .iter()
            .map(|&r| &values[r])
            .filter(|v| v.is_finite())
        {
            elite_sum += v;
            elite_finite += 1;
        }
        let stats = IterationStats {
            best_value: values[elite_rows[0]],
            best_index: elite_rows[0],
            mean_value: mean_or_nan(sum, finite),
            elite_mean_value: mean_or_nan(elite_sum, elite_finite),
            worst_elite_value: values[elite_rows[elites - 1]],
            non_finite: population - finite,
            elite_spread: self.std.iter().sum::<f64>() / dim as f64,
        };
        self.fresh = false;
        self.ranked = elites;
        Ok(stats)
    }

    /// One iteration: [`sample`](Cem::sample), one `objective.evaluate` call on the whole
    /// population (its values buffer is pre-filled with NaN, so rows it leaves unwritten rank as
    /// worst), then [`refit`](Cem::refit). Does not allocate (beyond what the objective does).
    /// The objective gets the population in the CEM's [`Layout`] ([`BatchObjective`]s expect the
    /// default, row-major).
    ///
    /// # Errors
    /// [`RunError::Objective`] if the objective fails (μ and σ are then unchanged), or
    /// [`RunError::Cem`] if the refit does.
    pub fn step<O: BatchObjective + ?Sized>(
        &mut self,
        objective: &mut O,
    ) -> Result<IterationStats, RunError<O::Error>> {
        self.sample();
        self.values.fill(f64::NAN);
        objective
            .evaluate(&self.samples, self.dim, &mut self.values)
            .map_err(RunError::Objective)?;
        let values = std::mem::take(&mut self.values);
        let result = self.refit(&values);
        self.values = values;
        result.map_err(RunError::Cem)
    }

    /// Drives `iterations` rounds of [`step`](Cem::step) (sample → one `objective.evaluate` on
    /// the whole population → refit) and returns each round's statistics.
    ///
    /// # Errors
    /// The first failing round's error; the rounds before it have updated μ and σ.
    pub fn run<O: BatchObjective + ?Sized>(
        &mut self,
        objective: &mut O,
        iterations: usize,
    ) -> Result<Vec<IterationStats>, RunError<O::Error>> {
        let mut stats = Vec::with_capacity(iterations.min(1024));
        for _ in 0..iterations {
            stats.push(self.step(objective)?);
        }
        Ok(stats)
    }
}

/// x ← μ_j + σ_j·x for every entry of the row-major `samples` (d = `mean.len()` columns),
/// clamped to `[lower_j, upper_j]` when `BOUNDED`.
///
/// Column blocks of four go down the rows with their parameters held in registers, so each
/// entry costs one load, a multiply, an add, (a max and a min) and a store, with no
/// per-row aliasing checks; a row-by-row loop reloads the four parameter vectors for every
/// pair of entries. The clamp is written with comparisons rather than `f64::clamp`: x is never
/// NaN (μ, σ and ξ are finite) and lower <= upper, so it is the same value and compiles to
/// plain max/min.
fn scale_columns<const BOUNDED: bool>(
    samples: &mut [f64],
    mean: &[f64],
    std: &[f64],
    lower: &[f64],
    upper: &[f64],
) {
    const BLOCK: usize = 4;
    let dim = mean.len();
    let block = |params: &[f64], col: usize| -> [f64; BLOCK] {
        let mut out = [0.0; BLOCK];
        if !params.is_empty() {
            out.copy_from_slice(&params[col..col + BLOCK]);
        }
        out
    };
    let transform = |x: f64, mu: f64, sigma: f64, lo: f64, hi: f64| {
        let y = mu + sigma * x;
        if BOUNDED {
            let y = if y < lo { lo } else { y };
            if y > hi { hi } else { y }
        } else {
            y
        }
    };
    let mut col = 0;
    while col + BLOCK <= dim {
        let (mu, sigma) = (block(mean, col), block(std, col));
        let (lo, hi) = (block(lower, col), block(upper, col));
        for row in samples.chunks_exact_mut(dim) {
            let x: &mut [f64; BLOCK] = (&mut row[col..col + BLOCK])
                .try_into()
                .expect("a block of columns");
            for l in 0..BLOCK {
                x[l] = transform(x[l], mu[l], sigma[l], lo[l], hi[l]);
            }
        }
        col += BLOCK;
    }
    for col in col..dim {
        let (mu, sigma) = (mean[col], std[col]);
        let (lo, hi) = if BOUNDED {
            (lower[col], upper[col])
        } else {
            (0.0, 0.0)
        };
        for row in samples.chunks_exact_mut(dim) {
            row[col] = transform(row[col], mu, sigma, lo, hi);
        }
    }
}

/// x ← μ_j + σ_j·x for every entry of the column-major `samples` (column j holds dimension j
/// of every sample), clamped to `[lower_j, upper_j]` when `BOUNDED`: per column, straight-line
/// code over the samples with the parameters in registers, the same arithmetic as
/// [`scale_columns`].
fn scale_rows<const BOUNDED: bool>(
    samples: &mut [f64],
    mean: &[f64],
    std: &[f64],
    lower: &[f64],
    upper: &[f64],
) {
    let population = samples.len() / mean.len();
    for (j, column) in samples.chunks_exact_mut(population).enumerate() {
        let (mu, sigma) = (mean[j], std[j]);
        if BOUNDED {
            let (lo, hi) = (lower[j], upper[j]);
            for x in column {
                let y = mu + sigma * *x;
                let y = if y < lo { lo } else { y };
                *x = if y > hi { hi } else { y };
            }
        } else {
            for x in column {
                *x = mu + sigma * *x;
            }
        }
    }
}

/// The largest E for which [`rank_elites`] uses its insertion passes.
const INSERTION_MAX_ELITES: usize = 32;

/// The most candidates [`rank_elites`] ranks by counting (quadratic in their number); more, as
/// when many J tie, go to the selection path.
const MAX_CANDIDATES: usize = 256;

/// Writes the E best rows in [`rank_order`], best first, to `order[..elites]`.
///
/// Quickselect with a comparator that has to look up, classify and tie-break two values per
/// call is dominated by branch mispredictions at M = 64, so for the usual small E the ranking
/// is done in three short branch-free passes instead:
///
/// 1. a lower bound on the E-th best key: the rows fall into E groups (row mod E), whose maxima
///    are E distinct rows, so the smallest group maximum is at most the E-th best;
/// 2. the candidates, the rows whose key reaches that bound (every elite is one; typically
///    about 2E of them), collected in row order;
/// 3. the rank of each candidate, counted against the other candidates.
///
/// Keys are the values with non-finite ones as −∞ (below every finite value, tied with each
/// other; `>=` and `>` treat −0 and +0 as equal, as [`rank_order`] does). Large E (many
/// candidates, and O(candidates²) counting) takes the quickselect.
fn rank_elites(
    values: &[f64],
    elites: usize,
    order: &mut [usize],
    keys: &mut [f64],
    candidates: &mut [usize],
) {
    // O(M + E log E) whatever the values: for many elites, and when ties leave too many
    // candidates for the quadratic ranking below (all J equal or non-finite, say).
    let select = |order: &mut [usize]| {
        for (i, slot) in order.iter_mut().enumerate() {
            *slot = i;
        }
        let by_rank = |a: &usize, b: &usize| rank_order(values, *a, *b);
        if elites < order.len() {
            order.select_nth_unstable_by(elites - 1, by_rank);
        }
        order[..elites].sort_unstable_by(by_rank);
    };
    if elites > INSERTION_MAX_ELITES {
        select(order);
        return;
    }
    let key = |value: f64| {
        if value.is_finite() {
            value
        } else {
            f64::NEG_INFINITY
        }
    };

    // 1. The smallest of the group maxima.
    let mut maxima = [f64::NEG_INFINITY; INSERTION_MAX_ELITES];
    let maxima = &mut maxima[..elites];
    for chunk in values.chunks(elites) {
        for (max, &value) in maxima.iter_mut().zip(chunk) {
            let k = key(value);
            *max = if k > *max { k } else { *max };
        }
    }
    let bound = maxima.iter().fold(
        f64::INFINITY,
        |bound, &max| if max < bound { max } else { bound },
    );

    // 2. The candidates, in row order (`count <= row`, so the write is in bounds).
    let mut count = 0;
    for (row, &value) in values.iter().enumerate() {
        candidates[count] = row;
        count += usize::from(key(value) >= bound);
    }

    if count > MAX_CANDIDATES {
        select(order);
        return;
    }

    // 3. Each candidate's rank among the candidates: the number that beat it, i.e. earlier
    // ones with a key at least as high and later ones with a strictly higher key. These are
    // independent counts over a short array (no branches, no chains), and the ranks are
    // distinct, so the E smallest fill `order[..E]`.
    let keys = &mut keys[..count];
    for (k, &row) in keys.iter_mut().zip(candidates.iter()) {
        *k = key(values[row]);
    }
    // Ranks >= E land in the spare slot.
    let mut ranked = [0usize; INSERTION_MAX_ELITES + 1];
    for (c, &k) in keys.iter().enumerate() {
        let before = keys[..c].iter().filter(|&&other| other >= k).count();
        let after = keys[c + 1..].iter().filter(|&&other| other > k).count();
        ranked[(before + after).min(elites)] = candidates[c];
    }
    order[..elites].copy_from_slice(&ranked[..elites]);
}

/// The ranking order: finite values before non-finite ones, finite values descending, then row
/// index ascending.
fn rank_order(values: &[f64], a: usize, b: usize) -> Ordering {
    let (va, vb) = (values[a], values[b]);
    let by_value = match (va.is_finite(), vb.is_finite()) {
        (true, true) => vb.partial_cmp(&va).unwrap_or(Ordering::Equal),
        (true, false) => Ordering::Less,
        (false, true) => Ordering::Greater,
        (false, false) => Ordering::Equal,
    };
    by_value.then(a.cmp(&b))
}

fn mean_or_nan(sum: f64, count: usize) -> f64 {
    if count == 0 {
        f64::NAN
    } else {
        sum / count as f64
    }
}

fn raise_to_floor(std: &mut [f64], floor: &[f64]) {
    for (s, &eps) in std.iter_mut().zip(floor) {
        *s = s.max(eps);
    }
}

fn check_len(
    what: &'static str,
    got: usize,
    expected: usize,
    per: &'static str,
) -> Result<(), CemError> {
    if got == expected {
        Ok(())
    } else {
        Err(CemError::LengthMismatch {
            what,
            expected,
            got,
            per,
        })
    }
}

/// Validates μ0 (length checked by the caller) and σ0 against the dimension.
fn check_start(dim: usize, mean: &[f64], std: &[f64]) -> Result<(), CemError> {
    check_len("std", std.len(), dim, "dimension")?;
    if let Some((index, &value)) = mean.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(CemError::NonFiniteMean { index, value });
    }
    check_std("std", std)
}

fn check_std(what: &'static str, std: &[f64]) -> Result<(), CemError> {
    match std
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
    {
        Some((index, &value)) => Err(CemError::InvalidStd { what, index, value }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    use super::{INSERTION_MAX_ELITES, rank_elites, rank_order};

    /// The fast ranking passes agree with a full sort by `rank_order` (finite values
    /// descending, non-finite last, ties by row) on populations full of ties, signed zeros,
    /// infinities and NaNs, for every E on both sides of the insertion limit.
    #[test]
    fn rank_elites_matches_a_full_sort() {
        let mut rng = Pcg64Mcg::seed_from_u64(7);
        let specials = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for trial in 0..3000 {
            // Every 10th trial a large population, often all tied or all non-finite: more
            // candidates than the counting pass takes.
            let population = if trial % 10 == 0 {
                rng.random_range(300..2000)
            } else {
                rng.random_range(1..120)
            };
            let elites = rng.random_range(1..=population.min(INSERTION_MAX_ELITES + 8));
            let values: Vec<f64> = (0..population)
                .map(|_| match (trial % 30, rng.random_range(0..4)) {
                    (0, _) => 1.5,
                    (10, _) => f64::NAN,
                    (20, _) => f64::from(rng.random_range(-1i8..1)),
                    (_, 0) => specials[rng.random_range(0..specials.len())],
                    (_, 1) => f64::from(rng.random_range(-3i8..3)),
                    _ => rng.random::<f64>() * 10.0 - 5.0,
                })
                .collect();
            let mut expected: Vec<usize> = (0..population).collect();
            expected.sort_by(|a, b| rank_order(&values, *a, *b));
            let mut order = vec![usize::MAX; population];
            let (mut keys, mut candidates) = (vec![0.0; population], vec![0; population]);
            rank_elites(&values, elites, &mut order, &mut keys, &mut candidates);
            assert_eq!(
                order[..elites],
                expected[..elites],
                "trial {trial}: {values:?}, E = {elites}"
            );
        }
    }
}
