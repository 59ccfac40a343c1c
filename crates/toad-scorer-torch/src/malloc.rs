//! glibc's two malloc thresholds, set from inside the process (`mallopt`), so that a scorer's
//! freed intermediates stay mapped for its next call instead of going back to the operating
//! system and faulting in again page by page (docs/scorer-contract.md, "Memory between calls").

use crate::TorchScorerError;

/// glibc's largest mmap threshold on 64-bit Linux (`DEFAULT_MMAP_THRESHOLD_MAX`, 4 MiB × the
/// size of a `long`): `mallopt` refuses a larger one.
pub const MAX_MMAP_THRESHOLD: usize = 32 * 1024 * 1024;

/// `mallopt` takes an `int`, so the trim threshold can be at most `i32::MAX` bytes (2 GiB).
pub const MAX_TRIM_THRESHOLD: usize = i32::MAX as usize;

/// The two thresholds of glibc's `malloc` that decide when freed memory is handed back to the
/// operating system, for [`MallocSettings::apply`].
///
/// - `trim_threshold`: the free top of the heap is returned once it exceeds this many bytes
///   (`M_TRIM_THRESHOLD`, the environment's `MALLOC_TRIM_THRESHOLD_`).
/// - `mmap_threshold`: blocks of at least this many bytes get a mapping of their own, unmapped
///   when freed (`M_MMAP_THRESHOLD`, `MALLOC_MMAP_THRESHOLD_`).
///
/// By default glibc raises both as large blocks are freed. Setting **either** one, here or in
/// the environment, switches that rise off for both, which is why this type always sets the two
/// together: the trim threshold alone leaves the mmap threshold at 128 KiB for good, and every
/// larger tensor is then mapped afresh on each allocation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MallocSettings {
    /// Bytes of free heap top kept before glibc trims it (at most [`MAX_TRIM_THRESHOLD`]).
    pub trim_threshold: usize,
    /// Allocations of at least this many bytes are mapped on their own (at most
    /// [`MAX_MMAP_THRESHOLD`]).
    pub mmap_threshold: usize,
}

impl MallocSettings {
    /// Keep what a scorer call frees for the next call: trim only past 2 GiB of free heap, map
    /// on their own only blocks of 32 MiB or more. The process then holds on to its largest
    /// call's intermediates (tens of MB for a DrivoR-size head at 16 × 64 trajectories) instead
    /// of faulting them in again on every call. The in-process equivalent of
    /// `MALLOC_TRIM_THRESHOLD_=4000000000 MALLOC_MMAP_THRESHOLD_=33554432` (the trim threshold
    /// capped at what `mallopt`'s `int` holds).
    pub const KEEP_FREED: Self = Self {
        trim_threshold: MAX_TRIM_THRESHOLD,
        mmap_threshold: MAX_MMAP_THRESHOLD,
    };

    /// Sets both thresholds for the whole process, from now on: later allocations and frees
    /// follow them, in every thread and arena. Call it once at start-up, before the first
    /// scorer call; calling it again replaces the settings.
    ///
    /// ```
    /// use toad_scorer_torch::{MAX_MMAP_THRESHOLD, MallocSettings, TorchScorerError};
    ///
    /// // At start-up, before the first scorer call (Linux with glibc).
    /// MallocSettings::KEEP_FREED.apply()?;
    ///
    /// // Out of glibc's range: refused, with the limit in the message, and nothing changed.
    /// let too_wide = MallocSettings { mmap_threshold: 2 * MAX_MMAP_THRESHOLD, ..MallocSettings::KEEP_FREED };
    /// assert!(matches!(too_wide.apply(), Err(TorchScorerError::Malloc(_))));
    /// # Ok::<(), TorchScorerError>(())
    /// ```
    ///
    /// # Errors
    ///
    /// [`TorchScorerError::Malloc`] when a threshold is out of glibc's range, when `mallopt`
    /// refuses a value, or when this process does not run on glibc (musl, macOS, Windows:
    /// their allocators have no such thresholds). Nothing is changed when a value is out of
    /// range.
    pub fn apply(self) -> Result<(), TorchScorerError> {
        if self.trim_threshold > MAX_TRIM_THRESHOLD {
            return Err(TorchScorerError::Malloc(format!(
                "a trim threshold of {} bytes is more than mallopt's int holds ({MAX_TRIM_THRESHOLD}); \
                 use MallocSettings::KEEP_FREED or a smaller value",
                self.trim_threshold
            )));
        }
        if self.mmap_threshold > MAX_MMAP_THRESHOLD {
            return Err(TorchScorerError::Malloc(format!(
                "an mmap threshold of {} bytes is above glibc's largest, {MAX_MMAP_THRESHOLD} \
                 (32 MiB on 64-bit Linux); use MallocSettings::KEEP_FREED or a smaller value",
                self.mmap_threshold
            )));
        }
        set_thresholds(self.trim_threshold, self.mmap_threshold)
    }
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn set_thresholds(trim: usize, mmap: usize) -> Result<(), TorchScorerError> {
    // Both values fit an int (checked above). mallopt returns 1 on success, 0 on refusal.
    let settings = [
        (libc::M_MMAP_THRESHOLD, "M_MMAP_THRESHOLD", mmap),
        (libc::M_TRIM_THRESHOLD, "M_TRIM_THRESHOLD", trim),
    ];
    for (param, name, value) in settings {
        let value = libc::c_int::try_from(value).map_err(|_| {
            TorchScorerError::Malloc(format!("{name} {value} does not fit mallopt's int"))
        })?;
        // SAFETY: mallopt takes two plain ints, touches only glibc's own malloc parameters
        // under its own lock (it is MT-safe), and leaves every live allocation valid.
        #[allow(unsafe_code)]
        let accepted = unsafe { libc::mallopt(param, value) };
        if accepted != 1 {
            return Err(TorchScorerError::Malloc(format!(
                "glibc's mallopt refused {name} = {value}"
            )));
        }
    }
    Ok(())
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn set_thresholds(_trim: usize, _mmap: usize) -> Result<(), TorchScorerError> {
    Err(TorchScorerError::Malloc(
        "this process does not use glibc's malloc, which is the only allocator with these \
         thresholds; nothing to set"
            .into(),
    ))
}
