//! PoWER (Kober & Peters 2011): EM-style policy improvement with importance sampling over the
//! best trials seen so far.

use crate::error::{Result, UpdaterError};
use crate::pi2::cost_to_go;
use crate::weights::{basis_fits, eliteness, explorations};
use direx_core::validate::positive;
use direx_core::{Params, Trial, UpdateContext, Updater};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// How costs become the non-negative returns Q that PoWER needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Returns {
    /// Q_k = (max C − C_k)/(max C − min C) over the trials used (1 for all when equal):
    /// best → 1, worst → 0.
    Range,
    /// Q_k = exp(−h (C_k − min C)/(max C − min C)), h > 0.
    Exponential(f64),
}

impl Returns {
    fn of(self, costs: &[f64]) -> Vec<f64> {
        match self {
            Returns::Exponential(h) => eliteness(costs, h),
            Returns::Range => {
                let min = costs.iter().copied().fold(f64::INFINITY, f64::min);
                let max = costs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let spread = max / 2.0 - min / 2.0;
                if spread > 0.0 && spread.is_finite() {
                    costs
                        .iter()
                        .map(|c| (max / 2.0 - c / 2.0) / spread)
                        .collect()
                } else {
                    vec![1.0; costs.len()]
                }
            }
        }
    }
}

/// Which form of the PoWER update.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PowerForm {
    /// θ_{i+1} = θ_i + Σ_k Q_k ε_k / Σ_k Q_k with Q_k from total costs: the form for one
    /// exploration per trial and isotropic Σ. Always a convex combination of the θ_k.
    Episodic,
    /// θ_{i+1} = θ_i + [Σ_k Σ_n W_n Q_k(n)]⁻¹ Σ_k Σ_n W_n Q_k(n) ε_k, W_n = g_n g_nᵀ/(g_nᵀ g_n)
    /// per DOF block (isotropic Σ, whose scale cancels), Q_k(n) from the cost-to-go at each
    /// step (aligned by phase as in PI²). Needs the policy's basis. The inverse is the
    /// minimum-norm (SVD) solve, so parameters that no step's basis excites stay put.
    PerStep,
}

/// Configuration of [`Power`]; validated by [`PowerConfig::check`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PowerConfig {
    /// The cost → return transform.
    pub returns: Returns,
    /// The update form.
    pub form: PowerForm,
}

impl Default for PowerConfig {
    /// Exponential returns with h = 10, episodic form. (Episodic PoWER with these returns
    /// coincides with [`RewardWeighted`](crate::RewardWeighted) over the same elites; the
    /// forms differ with [`Returns::Range`] or [`PowerForm::PerStep`].)
    fn default() -> Self {
        Self {
            returns: Returns::Exponential(10.0),
            form: PowerForm::Episodic,
        }
    }
}

impl PowerConfig {
    /// Validates h of exponential returns.
    pub fn check(self) -> Result<Power> {
        if let Returns::Exponential(h) = self.returns {
            positive("h", h)?;
        }
        Ok(Power { config: self })
    }
}

/// PoWER over the N_b best trials of the history (importance sampling by eliteness).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Power {
    config: PowerConfig,
}

impl Updater for Power {
    fn needs_phase(&self) -> bool {
        self.config.form == PowerForm::PerStep
    }

    fn update(&mut self, ctx: &UpdateContext<'_>) -> direx_core::Result<Params> {
        let elite = ctx.history.best(ctx.n_best);
        if elite.is_empty() {
            return Err(UpdaterError::NoTrials.into());
        }
        Ok(match self.config.form {
            PowerForm::Episodic => {
                let costs: Vec<f64> = elite.iter().map(|t| t.total).collect();
                let q = self.config.returns.of(&costs);
                let total: f64 = q.iter().sum();
                let eps = explorations(ctx.theta, elite.iter().copied())?;
                let mut step = Params::zeros(ctx.theta.len());
                for (e, qk) in eps.iter().zip(&q) {
                    step.axpy(qk / total, e, 1.0);
                }
                ctx.theta + step
            }
            PowerForm::PerStep => self.per_step(ctx, &elite)?,
        })
    }
}

impl Power {
    fn per_step(&self, ctx: &UpdateContext<'_>, elite: &[&Trial]) -> Result<Params> {
        let basis = ctx
            .policy
            .basis()
            .ok_or(UpdaterError::NeedsBasis("per-step PoWER"))?;
        let (blocks, k) = (basis.blocks(), basis.per_block());
        basis_fits(basis, ctx.theta.len())?;
        if blocks * k == 0 {
            // No parameters, nothing to move (and no system to solve).
            return Ok(ctx.theta.clone());
        }
        let grid = &elite[0].outcome.phase;
        if grid.len() != elite[0].outcome.costs.len() {
            return Err(UpdaterError::MissingPhase {
                iteration: elite[0].iteration,
            });
        }
        let s: Vec<Vec<f64>> = elite
            .iter()
            .map(|t| cost_to_go(t, grid))
            .collect::<Result<_>>()?;
        let eps = explorations(ctx.theta, elite.iter().copied())?;
        let mut a = DMatrix::zeros(k, k);
        let mut b = DMatrix::zeros(k, blocks);
        let mut g = vec![0.0; k];
        let mut column = vec![0.0; elite.len()];
        for (n, &x) in grid.iter().enumerate() {
            for (c, sk) in column.iter_mut().zip(&s) {
                *c = sk[n];
            }
            let q = self.config.returns.of(&column);
            basis.activations_into(x, &mut g);
            let gv = nalgebra::DVector::from_column_slice(&g);
            let gg = gv.norm_squared();
            if gg <= 0.0 {
                continue;
            }
            let qsum: f64 = q.iter().sum();
            a.ger(qsum / gg, &gv, &gv, 1.0);
            for blk in 0..blocks {
                // W_n Σ_k Q_k(n) ε_k = g (gᵀ Σ_k Q_k ε_k)/(gᵀg).
                let mut dot = 0.0;
                for (qk, e) in q.iter().zip(&eps) {
                    let block = &e.as_slice()[blk * k..(blk + 1) * k];
                    dot += qk * g.iter().zip(block).map(|(a, b)| a * b).sum::<f64>();
                }
                for j in 0..k {
                    b[(j, blk)] += g[j] * dot / gg;
                }
            }
        }
        // Minimum-norm solution: directions of θ that no step's basis excites (singular
        // values below 1e-12 of the largest) get no update.
        let svd = a.svd(true, true);
        let cutoff = 1e-12 * svd.singular_values.max();
        let step = svd
            .solve(&b, cutoff)
            .map_err(|_| UpdaterError::Singular("PoWER's Σ_n W_n Q(n)"))?;
        let mut theta = ctx.theta.clone();
        for blk in 0..blocks {
            for j in 0..k {
                theta[blk * k + j] += step[(j, blk)];
            }
        }
        if theta.iter().any(|v| !v.is_finite()) {
            return Err(UpdaterError::Singular("PoWER's Σ_n W_n Q(n)"));
        }
        Ok(theta)
    }
}
