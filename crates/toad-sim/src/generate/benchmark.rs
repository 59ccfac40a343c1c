//! [`Benchmark`]: a reproducible sequence of scenes of one split.

use rayon::prelude::*;

use super::{generate_scene, generate_scene_pair, scene_seed};
use crate::SimError;
use crate::scene::{Family, Scene, Split, Subset};

/// A reproducible sequence of scenes of one split.
///
/// Scene i has family `Family::ALL[i % 9]` (so every family is equally represented) and is
/// generated from `scene_seed(seed, i)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Benchmark {
    /// The split.
    pub split: Split,
    /// Number of scenes.
    pub n_scenes: usize,
    /// Base seed.
    pub seed: u64,
}

impl Benchmark {
    /// `n_scenes` scenes of `split` from `seed`.
    pub fn new(split: Split, n_scenes: usize, seed: u64) -> Self {
        Self {
            split,
            n_scenes,
            seed,
        }
    }

    /// The fixed train / val / test subset of `split` (its seed is [`Subset::base_seed`]).
    pub fn subset(split: Split, subset: Subset, n_scenes: usize) -> Self {
        Self::new(split, n_scenes, subset.base_seed(split))
    }

    /// Scene `index` (any index works; the sequence is infinite, `n_scenes` bounds iteration).
    pub fn scene(&self, index: usize) -> Result<Scene, SimError> {
        let family = Family::ALL[index % Family::ALL.len()];
        generate_scene(
            self.split,
            index as u64,
            scene_seed(self.seed, index as u64),
            Some(family),
        )
    }

    /// Scene `index` and its previous frame (0.5 s earlier, in its own ego frame), as
    /// `(previous, current)`, for EC (see [`generate_scene_pair`] and [`two_frame_comfort`](crate::metrics::two_frame_comfort)).
    pub fn scene_pair(&self, index: usize) -> Result<(Scene, Scene), SimError> {
        let family = Family::ALL[index % Family::ALL.len()];
        generate_scene_pair(
            self.split,
            index as u64,
            scene_seed(self.seed, index as u64),
            Some(family),
        )
    }

    /// The scenes, one after another.
    pub fn scenes(&self) -> impl Iterator<Item = Result<Scene, SimError>> + '_ {
        (0..self.n_scenes).map(|i| self.scene(i))
    }

    /// All scenes, generated in parallel (rayon), in order.
    pub fn generate_all(&self) -> Result<Vec<Scene>, SimError> {
        (0..self.n_scenes)
            .into_par_iter()
            .map(|i| self.scene(i))
            .collect()
    }
}
