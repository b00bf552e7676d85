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
use crate::weights::{basis_fits, eliteness_into, normalise, trial_fits};
use direx_core::validate::{at_least, positive};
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
        positive(name, v)?;
        Ok(self)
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
    fn needs_phase(&self) -> bool {
        true
    }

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
        at_least("rollouts", self.rollouts, 1)?;
        self.temperature.check()?;
        Ok(Pi2Batch { config: self })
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
    fn needs_phase(&self) -> bool {
        true
    }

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
/// lengths" in the module docs), written to `out[n * stride]`; `suffix` is scratch.
pub(crate) fn cost_to_go_into(
    trial: &Trial,
    grid: &[f64],
    suffix: &mut Vec<f64>,
    out: &mut [f64],
    stride: usize,
) -> Result<()> {
    let o = &trial.outcome;
    if o.phase.len() != o.costs.len() {
        return Err(UpdaterError::MissingPhase {
            iteration: trial.iteration,
        });
    }
    suffix.clear();
    suffix.resize(o.costs.len() + 1, o.terminal);
    // The running sum stays in a register (reading back suffix[j + 1] would put a
    // store-to-load round trip on the dependency chain).
    let mut acc = o.terminal;
    for (s, c) in suffix.iter_mut().zip(&o.costs).rev() {
        acc += c;
        *s = acc;
    }
    let dest = out.iter_mut().step_by(stride);
    if o.phase == grid {
        for (d, s) in dest.zip(suffix.iter()) {
            *d = *s;
        }
        return Ok(());
    }
    // First index j with x_j ≤ x_n; the phase decreases along the trial.
    let mut j = 0;
    for (d, &x) in dest.zip(grid) {
        while j < o.phase.len() && o.phase[j] > x {
            j += 1;
        }
        *d = suffix[j];
    }
    Ok(())
}

/// [`cost_to_go_into`] as a new vector, one entry per phase of `grid`.
pub(crate) fn cost_to_go(trial: &Trial, grid: &[f64]) -> Result<Vec<f64>> {
    let mut out = vec![0.0; grid.len()];
    cost_to_go_into(trial, grid, &mut Vec::new(), &mut out, 1)?;
    Ok(out)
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
    let (n_trials, n_steps, n_params) = (trials.len(), grid.len(), ctx.theta.len());
    basis_fits(basis, n_params)?;
    if n_params == 0 {
        // No parameters, nothing to move.
        return Ok(ctx.theta.clone());
    }
    let mut eps = vec![0.0; n_trials * n_params];
    for (e, trial) in eps.chunks_exact_mut(n_params).zip(trials) {
        trial_fits(trial, n_params)?;
        for ((e, a), b) in e
            .iter_mut()
            .zip(trial.theta.as_slice())
            .zip(ctx.theta.as_slice())
        {
            *e = a - b;
        }
    }
    if n_steps == 0 {
        // No cost steps, no per-step information: θ_i stays.
        return Ok(ctx.theta.clone());
    }
    // S step-major (N × T), so each step's costs are contiguous for the weights.
    let mut s = vec![0.0; n_steps * n_trials];
    let mut suffix = Vec::with_capacity(n_steps + 1);
    for (t, trial) in trials.iter().enumerate() {
        cost_to_go_into(trial, grid, &mut suffix, &mut s[t..], n_trials)?;
    }
    let delta = projected_average(basis, grid, &s, &eps, n_trials, temperature, Order::Cheaper);
    Ok(ctx.theta + delta)
}

/// Which of two algebraically equal evaluation orders [`projected_average`] uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Order {
    /// Ē = P E first (steps × trials times trials × parameters), then the projection.
    MeanFirst,
    /// The per-step rank-one projections folded into P first (see [`projected_average`]).
    ProjectionFirst,
    /// Whichever needs fewer multiplications for these sizes.
    Cheaper,
}

/// Which evaluation order of [`projected_average`] needs fewer multiplications for these
/// sizes (both compute the same sum; this only decides the speed).
fn cheaper_order(n_steps: usize, n_trials: usize, blocks: usize, k: usize) -> Order {
    let mean_first = n_steps * n_trials * blocks * k + 2 * n_steps * blocks * k;
    let projection_first = (n_steps + blocks) * n_trials * k * k + n_steps * k * k;
    if projection_first < mean_first {
        Order::ProjectionFirst
    } else {
        Order::MeanFirst
    }
}

/// Steps 2–4 of the module docs: per-step weights, projection, time averaging, for `s`
/// step-major (N × T, N ≥ 1) and `eps` trial-major (T × parameters).
///
/// With ĝ_n = g_n/(g_nᵀ g_n), w_n = N + 1 − n and blocks b, the update is
/// δθ_{b,j} = Σ_n w_n g_{n,j}² ĝ_nᵀ ε̄_b(n) / Σ_n w_n g_{n,j}, ε̄(n) = Σ_k P_k(n) ε_k.
/// [`Order::MeanFirst`] forms ε̄(n) for every step (N·T·B·K products);
/// [`Order::ProjectionFirst`] uses the same sum reordered,
/// δθ_{b,j} ∝ Σ_k Σ_j' ε_{k,b,j'} Q_k(j, j'), Q_k(j, j') = Σ_n P_k(n) w_n g_{n,j}² ĝ_{n,j'}
/// (N·T·K² + T·B·K² products), cheaper when the blocks have few kernels.
fn projected_average(
    basis: &dyn LinearBasis,
    grid: &[f64],
    s: &[f64],
    eps: &[f64],
    n_trials: usize,
    temperature: Temperature,
    order: Order,
) -> Params {
    let (blocks, k) = (basis.blocks(), basis.per_block());
    let n_steps = grid.len();
    let n_params = blocks * k;
    let mut num = Params::zeros(n_params);
    if k == 0 || n_steps == 0 || n_trials == 0 {
        return num;
    }
    let mut p = vec![0.0; n_steps * n_trials];
    for (pn, sn) in p.chunks_exact_mut(n_trials).zip(s.chunks_exact(n_trials)) {
        temperature.weights_into(sn, pn);
    }
    let order = match order {
        Order::Cheaper => cheaper_order(n_steps, n_trials, blocks, k),
        o => o,
    };
    let mut acts = vec![0.0; n_steps * k];
    basis.activations_grid_into(grid, &mut acts);
    // The time weights w_n = N + 1 − n (n from 1) and the denominators Σ_n w_n g_{n,j}.
    let time_weight = |n: usize| (n_steps - n) as f64;
    let mut den = vec![0.0; k];
    for (n, g) in acts.chunks_exact(k).enumerate() {
        for (d, gj) in den.iter_mut().zip(g) {
            *d += time_weight(n) * gj;
        }
    }
    if order == Order::ProjectionFirst {
        let kk = k * k;
        // C (K² × N): column n holds C_n(j, j') = w_n g_j² g_j' / (gᵀg) at j K + j'.
        let mut c = DMatrix::zeros(kk, n_steps);
        for (n, (g, cn)) in acts.chunks_exact(k).zip(c.column_iter_mut()).enumerate() {
            let gg: f64 = g.iter().map(|v| v * v).sum();
            if gg <= 0.0 {
                continue;
            }
            let scale = time_weight(n) / gg;
            let cn = cn.data.into_slice_mut();
            for (cj, gj) in cn.chunks_exact_mut(k).zip(g) {
                let a = scale * gj * gj;
                for (c, gl) in cj.iter_mut().zip(g) {
                    *c = a * gl;
                }
            }
        }
        // P (N × T) is stored step-major, which is Pᵀ column-major; Q = C P (K² × T), so
        // column t of Q is Q_t(j, j') at j K + j'.
        let p_t = nalgebra::DMatrixView::from_slice(&p, n_trials, n_steps);
        let q_mat = &c * p_t.transpose();
        for (qt, et) in q_mat
            .as_slice()
            .chunks_exact(kk)
            .zip(eps.chunks_exact(n_params))
        {
            for (nb, eb) in num
                .as_mut_slice()
                .chunks_exact_mut(k)
                .zip(et.chunks_exact(k))
            {
                for (nj, qj) in nb.iter_mut().zip(qt.chunks_exact(k)) {
                    let mut acc = 0.0;
                    for (q, e) in qj.iter().zip(eb) {
                        acc += q * e;
                    }
                    *nj += acc;
                }
            }
        }
    } else {
        let p = DMatrix::from_row_slice(n_steps, n_trials, &p);
        let e = DMatrix::from_row_slice(n_trials, n_params, eps);
        let mean = p * e;
        for (n, g) in acts.chunks_exact(k).enumerate() {
            let gg: f64 = g.iter().map(|v| v * v).sum();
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
                    num[b * k + j] += time_weight(n) * g[j] * g[j] * proj;
                }
            }
        }
    }
    for nb in num.as_mut_slice().chunks_exact_mut(k) {
        for (v, d) in nb.iter_mut().zip(&den) {
            *v = if *d > 0.0 { *v / d } else { 0.0 };
        }
    }
    num
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Blocks of `k` Gaussian bumps times x, like a DMP's regressors.
    struct Bumps {
        blocks: usize,
        k: usize,
    }

    impl LinearBasis for Bumps {
        fn blocks(&self) -> usize {
            self.blocks
        }
        fn per_block(&self) -> usize {
            self.k
        }
        fn activations_into(&self, x: f64, out: &mut [f64]) {
            for (j, o) in out.iter_mut().enumerate() {
                let c = j as f64 / self.k as f64;
                *o = x * (-20.0 * (x - c).powi(2)).exp();
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

        /// The two evaluation orders of the projection are the same sum.
        #[test]
        fn both_orders_agree(
            blocks in 1usize..5,
            k in 1usize..9,
            n_steps in 1usize..40,
            n_trials in 1usize..9,
            seed in proptest::collection::vec(-1.0..1.0f64, 64),
        ) {
            let basis = Bumps { blocks, k };
            let grid: Vec<f64> = (0..n_steps).map(|n| (-3.0 * n as f64 / n_steps as f64).exp()).collect();
            let value = |i: usize| seed[i % seed.len()] * (1.0 + (i / seed.len()) as f64);
            let s: Vec<f64> = (0..n_steps * n_trials).map(|i| value(i).abs() * 100.0).collect();
            let eps: Vec<f64> = (0..n_trials * blocks * k).map(|i| value(i + 7)).collect();
            for temperature in [Temperature::Spread(10.0), Temperature::Fixed(30.0)] {
                let a = projected_average(&basis, &grid, &s, &eps, n_trials, temperature, Order::MeanFirst);
                let b = projected_average(&basis, &grid, &s, &eps, n_trials, temperature, Order::ProjectionFirst);
                let scale = 1.0 + a.amax();
                prop_assert!((&a - &b).amax() <= 1e-12 * scale, "{a} vs {b}");
            }
        }
    }
}
