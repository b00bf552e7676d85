//! PI² as in the paper's Table 1 (Algorithm 1), and the classic batch PI² of Theodorou,
//! Buchli & Schaal (2010) for comparison.
//!
//! # The update (shared by both)
//! Given rollouts k with parameters θ_k, per-step costs r_k(1..N), terminal cost r_k(N+1) and
//! the current policy θ_i:
//!
//! 1. S_k(n) = r_k(N+1) + Σ_{j≥n} r_k(j) (no control-cost term: the paper's change);
//! 2. P_k(n) = exp(−S_k(n)/λ)/Σ_m exp(−S_m(n)/λ), with λ fixed or, by default, set per
//!    step from the spread of S: P_k(n) ∝ exp(−h (S_k(n) − min S(n))/(max S(n) − min S(n))),
//!    h = 10 (Theodorou's reference code);
//! 3. δθ_n = Σ_k P_k(n) M(n) ε_k with ε_k = θ_k − θ_i (θ_i, not the θ the rollout explored
//!    around: the paper's change that lets old trials be reused) and, per DOF block,
//!    M(n) = g_n g_nᵀ/(g_nᵀ g_n), g_n the basis activations at step n;
//! 4. per basis function j: δθ_j = Σ_n (N+1−n) g_{n,j} δθ_{n,j} / Σ_n (N+1−n) g_{n,j};
//! 5. θ_{i+1} = θ_i + δθ.
//!
//! # Trials of different lengths
//! Steps are aligned **by phase**. The reference grid is the phase stamps x_n of the best
//! rollout used; for every rollout, S_k(n) is its cost-to-go from phase x_n on, i.e. its
//! terminal cost plus every r_k(j) recorded at a phase x_j ≤ x_n (the phase decreases over a
//! movement). g_n = g(x_n) is then common to all rollouts. When all rollouts share the same
//! phase stamps (shape learning) this is exactly the per-step formula above.

use crate::error::{Result, UpdaterError};
use crate::weights::{eliteness_into, normalise};
use direx_core::{LinearBasis, Params, Trial, UpdateContext, Updater};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// How the temperature λ of P_k(n) is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Temperature {
    /// A fixed λ > 0: P_k(n) ∝ exp(−S_k(n)/λ).
    Fixed(f64),
    /// λ from the spread of S at each step with eliteness h > 0 (default h = 10).
    Spread(f64),
}

impl Default for Temperature {
    fn default() -> Self {
        Temperature::Spread(10.0)
    }
}

impl Temperature {
    fn check(self) -> Result<Self> {
        let (name, v) = match self {
            Temperature::Fixed(l) => ("lambda", l),
            Temperature::Spread(h) => ("h", h),
        };
        if v.is_finite() && v > 0.0 {
            Ok(self)
        } else {
            Err(UpdaterError::InvalidSetting {
                name,
                requirement: "finite and > 0",
                value: v,
            })
        }
    }

    /// P_k over rollouts for one step's costs S_k.
    pub fn weights(self, s: &[f64]) -> Vec<f64> {
        let mut p = vec![0.0; s.len()];
        self.weights_into(s, &mut p);
        p
    }

    /// [`weights`](Self::weights) written into `out`, without allocating.
    pub fn weights_into(self, s: &[f64], out: &mut [f64]) {
        match self {
            Temperature::Spread(h) => eliteness_into(s, h, out),
            Temperature::Fixed(lambda) => {
                // exp(−(S − min S)/λ): the same P, without underflow for large S.
                let min = s.iter().copied().fold(f64::INFINITY, f64::min);
                for (o, v) in out.iter_mut().zip(s) {
                    *o = (-(v - min) / lambda).exp();
                }
                normalise(out);
            }
        }
    }
}

/// Configuration of [`Pi2`] (the paper's Algorithm 1); validated by [`Pi2Config::check`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pi2Config {
    /// How λ is chosen.
    pub temperature: Temperature,
}

impl Pi2Config {
    /// Validates λ or h.
    pub fn check(self) -> Result<Pi2> {
        Ok(Pi2 {
            config: Pi2Config {
                temperature: self.temperature.check()?,
            },
        })
    }
}

/// PI² of the paper's Algorithm 1: one trial per iteration, the update drawn from the N_b
/// best trials of the whole history (see the module docs for the formulas).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pi2 {
    config: Pi2Config,
}

impl Updater for Pi2 {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> direx_core::Result<Params> {
        let elite = ctx.history.best(ctx.n_best);
        Ok(pi2_update(ctx, &elite, self.config.temperature)?)
    }
}

/// Configuration of [`Pi2Batch`]; validated by [`Pi2BatchConfig::check`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pi2BatchConfig {
    /// K, new rollouts per update (≥ 1).
    pub rollouts: usize,
    /// How many of the best earlier rollouts are reused in each update.
    pub n_reuse: usize,
    /// How λ is chosen.
    pub temperature: Temperature,
}

impl Default for Pi2BatchConfig {
    /// K = 10, n_reuse = 5, h = 10.
    fn default() -> Self {
        Self {
            rollouts: 10,
            n_reuse: 5,
            temperature: Temperature::default(),
        }
    }
}

impl Pi2BatchConfig {
    /// Validates K ≥ 1 and λ or h.
    pub fn check(self) -> Result<Pi2Batch> {
        if self.rollouts == 0 {
            return Err(UpdaterError::InvalidSetting {
                name: "rollouts",
                requirement: ">= 1",
                value: 0.0,
            });
        }
        Ok(Pi2Batch {
            config: Pi2BatchConfig {
                temperature: self.temperature.check()?,
                ..self
            },
        })
    }
}

/// Classic batch PI²: K fresh rollouts around θ_i per update plus the n_reuse best rollouts
/// of earlier updates, re-weighted together (ε_k = θ_k − θ_i for all of them). Exploration
/// noise and its annealing are the explorer's (e.g. a decaying [Gaussian]).
///
/// [Gaussian]: https://docs.rs/direx-explorers
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pi2Batch {
    config: Pi2BatchConfig,
}

impl Updater for Pi2Batch {
    fn batch(&self) -> usize {
        self.config.rollouts
    }

    fn update(&mut self, ctx: &UpdateContext<'_>) -> direx_core::Result<Params> {
        let trials = ctx.history.trials();
        let k = self.config.rollouts.min(trials.len());
        let (earlier, fresh) = trials.split_at(trials.len() - k);
        let mut earlier: Vec<&Trial> = earlier.iter().collect();
        earlier.sort_by(|a, b| a.total.total_cmp(&b.total));
        earlier.truncate(self.config.n_reuse);
        let mut used: Vec<&Trial> = fresh.iter().collect();
        used.extend(earlier);
        used.sort_by(|a, b| a.total.total_cmp(&b.total));
        Ok(pi2_update(ctx, &used, self.config.temperature)?)
    }
}

/// The cost-to-go S_k(n) of `trial` at each phase of `grid` (see "Trials of different
/// lengths" in the module docs).
pub(crate) fn cost_to_go(trial: &Trial, grid: &[f64]) -> Result<Vec<f64>> {
    let o = &trial.outcome;
    if o.phase.len() != o.costs.len() {
        return Err(UpdaterError::MissingPhase {
            iteration: trial.iteration,
        });
    }
    let mut suffix = vec![o.terminal; o.costs.len() + 1];
    for j in (0..o.costs.len()).rev() {
        suffix[j] = suffix[j + 1] + o.costs[j];
    }
    if o.phase == grid {
        suffix.pop();
        return Ok(suffix);
    }
    // First index j with x_j ≤ x_n; the phase decreases along the trial.
    let mut j = 0;
    Ok(grid
        .iter()
        .map(|&x| {
            while j < o.phase.len() && o.phase[j] > x {
                j += 1;
            }
            suffix[j]
        })
        .collect())
}

/// The PI² update of the module docs over `trials` (best first).
pub(crate) fn pi2_update(
    ctx: &UpdateContext<'_>,
    trials: &[&Trial],
    temperature: Temperature,
) -> Result<Params> {
    let basis = ctx.policy.basis().ok_or(UpdaterError::NeedsBasis("PI²"))?;
    let Some(best) = trials.first() else {
        return Err(UpdaterError::NoTrials);
    };
    let grid = &best.outcome.phase;
    if grid.len() != best.outcome.costs.len() {
        return Err(UpdaterError::MissingPhase {
            iteration: best.iteration,
        });
    }
    let s: Vec<Vec<f64>> = trials
        .iter()
        .map(|t| cost_to_go(t, grid))
        .collect::<Result<_>>()?;
    let eps: Vec<Params> = trials.iter().map(|t| &t.theta - ctx.theta).collect();
    Ok(ctx.theta + projected_average(basis, grid, &s, &eps, temperature))
}

/// Steps 2–4 of the module docs: per-step weights, projection, time averaging.
///
/// The P-weighted mean explorations of all steps are one matrix product
/// Ē = P E (steps × trials times trials × parameters); the projection and the time average
/// then need one pass over the steps.
fn projected_average(
    basis: &dyn LinearBasis,
    grid: &[f64],
    s: &[Vec<f64>],
    eps: &[Params],
    temperature: Temperature,
) -> Params {
    let (blocks, k) = (basis.blocks(), basis.per_block());
    let n_steps = grid.len();
    let n_params = blocks * k;
    let mut p = DMatrix::zeros(n_steps, s.len());
    let mut column = vec![0.0; s.len()];
    let mut weights = vec![0.0; s.len()];
    for n in 0..n_steps {
        for (c, sk) in column.iter_mut().zip(s) {
            *c = sk[n];
        }
        temperature.weights_into(&column, &mut weights);
        for (t, w) in weights.iter().enumerate() {
            p[(n, t)] = *w;
        }
    }
    let mut e = DMatrix::zeros(eps.len(), n_params);
    for (t, et) in eps.iter().enumerate() {
        e.row_mut(t).copy_from_slice(et.as_slice());
    }
    let mean = p * e;
    let mut g = vec![0.0; k];
    let mut num = Params::zeros(n_params);
    let mut den = vec![0.0; k];
    for (n, &x) in grid.iter().enumerate() {
        basis.activations_into(x, &mut g);
        let gg: f64 = g.iter().map(|v| v * v).sum();
        let time_weight = (n_steps - n) as f64;
        for j in 0..k {
            den[j] += time_weight * g[j];
        }
        if gg <= 0.0 {
            continue;
        }
        let inv_gg = 1.0 / gg;
        for b in 0..blocks {
            let mut proj = 0.0;
            for j in 0..k {
                proj += g[j] * mean[(n, b * k + j)];
            }
            proj *= inv_gg;
            for j in 0..k {
                // (N+1−n) g_j · [M(n) ε̄(n)]_j with [M ε̄]_j = g_j (gᵀ ε̄)/(gᵀ g).
                num[b * k + j] += time_weight * g[j] * g[j] * proj;
            }
        }
    }
    for b in 0..blocks {
        for j in 0..k {
            num[b * k + j] = if den[j] > 0.0 {
                num[b * k + j] / den[j]
            } else {
                0.0
            };
        }
    }
    num
}
