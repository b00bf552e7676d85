//! Episodic reward-weighted regression (Peters & Schaal 2007; Kober & Peters 2011, eRWR).

use crate::error::{Result, UpdaterError};
use crate::weights::{eliteness, explorations};
use direx_core::validate::positive;
use direx_core::{Params, UpdateContext, Updater};
use serde::{Deserialize, Serialize};

/// Configuration of [`RewardWeighted`]; validated by [`RwrConfig::check`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RwrConfig {
    /// Eliteness h > 0 of the cost → weight transform (see [`eliteness`]); 10 by default.
    pub h: f64,
}

impl Default for RwrConfig {
    fn default() -> Self {
        Self { h: 10.0 }
    }
}

impl RwrConfig {
    /// Validates: h finite and > 0.
    pub fn check(self) -> Result<RewardWeighted> {
        positive("h", self.h)?;
        Ok(RewardWeighted { config: self })
    }
}

/// θ_{i+1} = Σ_k w_k θ_k over the N_b best trials of the whole history, with
/// w_k = exp(−h (C_k − min C)/(max C − min C)) normalised (the weighted maximum-likelihood
/// update of a Gaussian search distribution's mean).
///
/// The transform of costs into non-negative "rewards" is the range-normalised exponential,
/// so the update ignores cost offsets and scale; the new mean is a convex combination of
/// the elite θ_k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardWeighted {
    config: RwrConfig,
}

impl RewardWeighted {
    /// The validated configuration.
    pub fn config(&self) -> RwrConfig {
        self.config
    }
}

impl Updater for RewardWeighted {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> direx_core::Result<Params> {
        let elite = ctx.history.best(ctx.n_best);
        if elite.is_empty() {
            return Err(UpdaterError::NoTrials.into());
        }
        let costs: Vec<f64> = elite.iter().map(|t| t.total).collect();
        let w = eliteness(&costs, self.config.h);
        // θ_i + Σ w_k (θ_k − θ_i) equals Σ w_k θ_k (Σ w = 1) and is exactly θ_i when every
        // θ_k = θ_i.
        let eps = explorations(ctx.theta, elite.iter().copied())?;
        let mut theta = ctx.theta.clone();
        for (e, wk) in eps.iter().zip(&w) {
            theta.axpy(*wk, e, 1.0);
        }
        Ok(theta)
    }
}
