//! PI-BB (Stulp & Sigaud 2013): PI² reduced to black-box search over whole-trial costs.

use crate::error::{Result, UpdaterError};
use crate::weights::{eliteness, explorations};
use direx_core::validate::{at_least, positive, require};
use direx_core::{Params, UpdateContext, Updater};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// What PI-BB does with the exploration covariance Σ after each update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CovarianceUpdate {
    /// Leave Σ to the explorer.
    Keep,
    /// Σ ← γ² Σ per update, starting from σ₀² I; γ in (0, 1].
    Decay {
        /// Initial standard deviation σ₀ > 0.
        sigma0: f64,
        /// γ.
        gamma: f64,
    },
    /// Σ ← (1 − β) Σ + β Σ_k w_k (θ_k − θ_old)(θ_k − θ_old)ᵀ from σ₀² I, then every
    /// diagonal entry raised to at least `floor` and, if that is still not positive
    /// definite (fewer rollouts than parameters), `floor`·I added.
    Adapt {
        /// Initial standard deviation σ₀ > 0.
        sigma0: f64,
        /// β in (0, 1]: how much of the new estimate replaces the old Σ.
        blend: f64,
        /// Floor on the variances, > 0, so exploration cannot collapse.
        floor: f64,
    },
}

/// Configuration of [`PiBb`]; validated by [`PiBbConfig::check`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PiBbConfig {
    /// K, rollouts per update (≥ 1).
    pub rollouts: usize,
    /// Eliteness h > 0 (default 10).
    pub h: f64,
    /// The covariance rule.
    pub covariance: CovarianceUpdate,
}

impl Default for PiBbConfig {
    /// K = 10, h = 10, Σ left to the explorer.
    fn default() -> Self {
        Self {
            rollouts: 10,
            h: 10.0,
            covariance: CovarianceUpdate::Keep,
        }
    }
}

fn setting(name: &'static str, ok: bool, requirement: &'static str, value: f64) -> Result<()> {
    require(name, requirement, value, ok)?;
    Ok(())
}

fn positive_sigma0(sigma0: f64) -> Result<()> {
    positive("sigma0", sigma0)?;
    Ok(())
}

impl PiBbConfig {
    /// Validates the settings.
    pub fn check(self) -> Result<PiBb> {
        at_least("rollouts", self.rollouts, 1)?;
        positive("h", self.h)?;
        match self.covariance {
            CovarianceUpdate::Keep => {}
            CovarianceUpdate::Decay { sigma0, gamma } => {
                positive_sigma0(sigma0)?;
                setting("gamma", gamma > 0.0 && gamma <= 1.0, "in (0, 1]", gamma)?;
            }
            CovarianceUpdate::Adapt {
                sigma0,
                blend,
                floor,
            } => {
                positive_sigma0(sigma0)?;
                setting("blend", blend > 0.0 && blend <= 1.0, "in (0, 1]", blend)?;
                setting(
                    "floor",
                    floor.is_finite() && floor > 0.0,
                    "finite and > 0",
                    floor,
                )?;
            }
        }
        Ok(PiBb {
            config: self,
            sigma: None,
        })
    }
}

/// θ_{i+1} = Σ_k w_k θ_k over the K rollouts of the iteration, with
/// w_k = exp(−h (C_k − min C)/(max C − min C)) normalised; Σ kept, decayed or adapted.
#[derive(Debug, Clone, PartialEq)]
pub struct PiBb {
    config: PiBbConfig,
    sigma: Option<DMatrix<f64>>,
}

impl Updater for PiBb {
    fn batch(&self) -> usize {
        self.config.rollouts
    }

    fn update(&mut self, ctx: &UpdateContext<'_>) -> direx_core::Result<Params> {
        let trials = ctx.history.trials();
        let k = self.config.rollouts.min(trials.len());
        if k == 0 {
            return Err(UpdaterError::NoTrials.into());
        }
        let batch = &trials[trials.len() - k..];
        let costs: Vec<f64> = batch.iter().map(|t| t.total).collect();
        let w = eliteness(&costs, self.config.h);
        let n = ctx.theta.len();
        // θ_i + Σ w_k (θ_k − θ_i) = Σ w_k θ_k, exact when every θ_k = θ_i.
        let eps = explorations(ctx.theta, batch)?;
        let mut theta = ctx.theta.clone();
        for (e, wk) in eps.iter().zip(&w) {
            theta.axpy(*wk, e, 1.0);
        }
        let initial = |s0: f64| DMatrix::identity(n, n) * (s0 * s0);
        match self.config.covariance {
            CovarianceUpdate::Keep => {}
            CovarianceUpdate::Decay { sigma0, gamma } => {
                let old = self.sigma.take().unwrap_or_else(|| initial(sigma0));
                self.sigma = Some(old * (gamma * gamma));
            }
            CovarianceUpdate::Adapt {
                sigma0,
                blend,
                floor,
            } => {
                let old = self.sigma.take().unwrap_or_else(|| initial(sigma0));
                let mut est = DMatrix::zeros(n, n);
                for (d, wk) in eps.iter().zip(&w) {
                    est.ger(*wk, d, d, 1.0);
                }
                let mut sigma = old * (1.0 - blend) + est * blend;
                for i in 0..n {
                    sigma[(i, i)] = sigma[(i, i)].max(floor);
                }
                if nalgebra::Cholesky::new(sigma.clone()).is_none() {
                    sigma += DMatrix::identity(n, n) * floor;
                }
                self.sigma = Some(sigma);
            }
        }
        Ok(theta)
    }

    fn covariance(&self) -> Option<DMatrix<f64>> {
        self.sigma.clone()
    }

    fn save_state(&self) -> serde_json::Value {
        serde_json::to_value(&self.sigma).unwrap_or(serde_json::Value::Null)
    }

    fn restore_state(&mut self, state: &serde_json::Value) -> direx_core::Result<()> {
        self.sigma = serde_json::from_value(state.clone())
            .map_err(|e| direx_core::Error::Snapshot(format!("PI-BB covariance state: {e}")))?;
        Ok(())
    }
}
