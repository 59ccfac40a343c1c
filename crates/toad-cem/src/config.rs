use serde::{Deserialize, Serialize};

use crate::CemError;

/// The CEM's hyper-parameters: population size M, elite count E and smoothing α.
///
/// Missing fields take their [`Default`] values when deserialised.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CemConfig {
    /// M, the number of samples drawn per iteration.
    pub population: usize,
    /// E, the number of highest-valued samples the Gaussian is refitted to (1 <= E <= M).
    pub elites: usize,
    /// α in (0, 1]: μ ← α·mean(elites) + (1−α)·μ and likewise for σ. 1.0 is the plain CEM
    /// update.
    pub smoothing: f64,
}

impl Default for CemConfig {
    /// The paper's setting: M = 64, E = M / 8 = 8, α = 1.
    fn default() -> Self {
        Self {
            population: 64,
            elites: 8,
            smoothing: 1.0,
        }
    }
}

impl CemConfig {
    /// Checks 1 <= E <= M and α in (0, 1].
    pub fn validate(&self) -> Result<(), CemError> {
        if self.population == 0 {
            return Err(CemError::ZeroPopulation);
        }
        if self.elites == 0 {
            return Err(CemError::ZeroElites);
        }
        if self.elites > self.population {
            return Err(CemError::TooManyElites {
                elites: self.elites,
                population: self.population,
            });
        }
        if !(self.smoothing > 0.0 && self.smoothing <= 1.0) {
            return Err(CemError::InvalidSmoothing {
                smoothing: self.smoothing,
            });
        }
        Ok(())
    }
}
