use std::convert::Infallible;
use std::marker::PhantomData;

/// An objective that values a whole population at once (higher is better).
///
/// `samples` is row-major `[M × dim]`; `values` has M entries and receives one value per row.
/// Entries left unwritten keep what [`Cem::run`](crate::Cem::run) put there (NaN), which ranks
/// as worst.
pub trait BatchObjective {
    /// The error the evaluation can fail with.
    type Error;

    /// Writes one value per sample row into `values`.
    fn evaluate(
        &mut self,
        samples: &[f64],
        dim: usize,
        values: &mut [f64],
    ) -> Result<(), Self::Error>;
}

impl<O: BatchObjective + ?Sized> BatchObjective for &mut O {
    type Error = O::Error;

    fn evaluate(
        &mut self,
        samples: &[f64],
        dim: usize,
        values: &mut [f64],
    ) -> Result<(), Self::Error> {
        (**self).evaluate(samples, dim, values)
    }
}

/// A [`BatchObjective`] made from a closure `FnMut(&[f64], usize, &mut [f64]) -> Result<(), E>`.
///
/// ```
/// use toad_cem::{BatchObjective, FnObjective};
///
/// let mut sum = FnObjective::new(|x: &[f64], d: usize, v: &mut [f64]| {
///     for (row, out) in x.chunks_exact(d).zip(v.iter_mut()) {
///         *out = row.iter().sum();
///     }
///     Ok::<(), String>(())
/// });
/// let mut values = [0.0; 2];
/// sum.evaluate(&[1.0, 2.0, 3.0, 4.0], 2, &mut values).unwrap();
/// assert_eq!(values, [3.0, 7.0]);
/// ```
pub struct FnObjective<F, E> {
    f: F,
    _error: PhantomData<fn() -> E>,
}

impl<F, E> FnObjective<F, E>
where
    F: FnMut(&[f64], usize, &mut [f64]) -> Result<(), E>,
{
    /// Wraps the closure.
    pub fn new(f: F) -> Self {
        Self {
            f,
            _error: PhantomData,
        }
    }

    /// Returns the closure.
    pub fn into_inner(self) -> F {
        self.f
    }
}

impl<F, E> BatchObjective for FnObjective<F, E>
where
    F: FnMut(&[f64], usize, &mut [f64]) -> Result<(), E>,
{
    type Error = E;

    fn evaluate(&mut self, samples: &[f64], dim: usize, values: &mut [f64]) -> Result<(), E> {
        (self.f)(samples, dim, values)
    }
}

impl<F, E> std::fmt::Debug for FnObjective<F, E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FnObjective").finish_non_exhaustive()
    }
}

/// A [`BatchObjective`] that values each row on its own with an infallible `FnMut(&[f64]) -> f64`.
///
/// ```
/// use toad_cem::{BatchObjective, PerSample};
///
/// let mut neg_norm2 = PerSample::new(|x: &[f64]| -x.iter().map(|v| v * v).sum::<f64>());
/// let mut values = [0.0; 2];
/// neg_norm2.evaluate(&[1.0, 2.0, 0.0, 3.0], 2, &mut values).unwrap();
/// assert_eq!(values, [-5.0, -9.0]);
/// ```
pub struct PerSample<F> {
    f: F,
}

impl<F: FnMut(&[f64]) -> f64> PerSample<F> {
    /// Wraps the per-row function.
    pub fn new(f: F) -> Self {
        Self { f }
    }
}

impl<F: FnMut(&[f64]) -> f64> BatchObjective for PerSample<F> {
    type Error = Infallible;

    fn evaluate(
        &mut self,
        samples: &[f64],
        dim: usize,
        values: &mut [f64],
    ) -> Result<(), Infallible> {
        if dim == 0 {
            // Zero-dimensional rows are all empty (the CEM itself never has d = 0).
            values.iter_mut().for_each(|out| *out = (self.f)(&[]));
            return Ok(());
        }
        for (row, out) in samples.chunks_exact(dim).zip(values.iter_mut()) {
            *out = (self.f)(row);
        }
        Ok(())
    }
}

impl<F> std::fmt::Debug for PerSample<F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PerSample").finish_non_exhaustive()
    }
}

/// Wraps a [`BatchObjective`] and counts its evaluations: batch calls and sample rows.
///
/// ```
/// use toad_cem::{BatchObjective, Cem, CemConfig, Counting, PerSample};
///
/// let config = CemConfig { population: 16, elites: 4, smoothing: 1.0 };
/// let mut cem = Cem::new(config, &[0.0; 3], &[1.0; 3], 7)?;
/// let mut objective = Counting::new(PerSample::new(|x: &[f64]| -x[0].abs()));
/// cem.run(&mut objective, 5).unwrap();
/// assert_eq!((objective.calls(), objective.samples()), (5, 5 * 16));
/// # Ok::<(), toad_cem::CemError>(())
/// ```
#[derive(Clone, Debug, Default)]
pub struct Counting<O> {
    inner: O,
    calls: usize,
    samples: usize,
}

impl<O> Counting<O> {
    /// Wraps `inner` with both counts at zero.
    pub fn new(inner: O) -> Self {
        Self {
            inner,
            calls: 0,
            samples: 0,
        }
    }

    /// The number of `evaluate` calls forwarded so far (failed ones included).
    pub fn calls(&self) -> usize {
        self.calls
    }

    /// The number of sample rows passed to `evaluate` so far (failed calls included).
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Sets both counts back to zero.
    pub fn reset_counts(&mut self) {
        self.calls = 0;
        self.samples = 0;
    }

    /// The wrapped objective.
    pub fn inner(&self) -> &O {
        &self.inner
    }

    /// The wrapped objective, mutably.
    pub fn inner_mut(&mut self) -> &mut O {
        &mut self.inner
    }

    /// Returns the wrapped objective.
    pub fn into_inner(self) -> O {
        self.inner
    }
}

impl<O: BatchObjective> BatchObjective for Counting<O> {
    type Error = O::Error;

    fn evaluate(
        &mut self,
        samples: &[f64],
        dim: usize,
        values: &mut [f64],
    ) -> Result<(), O::Error> {
        self.calls += 1;
        self.samples += values.len();
        self.inner.evaluate(samples, dim, values)
    }
}
