//! CMA-ES after Hansen's tutorial (2016, "The CMA Evolution Strategy: A Tutorial",
//! arXiv:1604.00772), as an [`Updater`]: the black-box baseline a user compares with.
//!
//! One learner iteration is one generation. The updater asks for a batch of λ trials; the
//! learner's Gaussian explorer draws them as θ_k = m + A z_k with the factor A = σ B D the
//! updater hands out ([`Updater::sampling_factor`]), every z_k from the trial's own seeded
//! stream, so a run is bit-identical on any thread count. The updater then does the
//! tutorial's generation update (its Fig. 6 / Appendix A, active CMA off):
//!
//! - y_k = (θ_k − m)/σ, ranked by total cost C; y_w = Σ_{i≤μ} w_i y_{i:λ};
//!   m ← m + σ y_w (c_m = 1), a convex combination of the μ best samples;
//! - p_σ ← (1 − c_σ) p_σ + √(c_σ(2 − c_σ)μ_eff) C^{−1/2} y_w (cumulative step-size
//!   adaptation), σ ← σ exp((c_σ/d_σ)(‖p_σ‖/E‖N(0, I)‖ − 1));
//! - h_σ = 1 iff ‖p_σ‖/√(1 − (1 − c_σ)^{2(g+1)}) < (1.4 + 2/(n + 1)) E‖N(0, I)‖ (the
//!   stall rule), p_c ← (1 − c_c) p_c + h_σ √(c_c(2 − c_c)μ_eff) y_w;
//! - C ← (1 + c₁δ(h_σ) − c₁ − c_μ) C + c₁ p_c p_cᵀ + c_μ Σ w_i y_{i:λ} y_{i:λ}ᵀ (rank-one and
//!   rank-μ updates), δ(h_σ) = (1 − h_σ) c_c (2 − c_c);
//! - B and D (C = B D² Bᵀ) are recomputed lazily, every `eigen_gap` generations, which keeps a
//!   generation O(n²) on average; C^{−1/2} = B D⁻¹ Bᵀ and the sampling factor use the last
//!   decomposition in between, as the tutorial's code does.
//!
//! The default strategy parameters are the tutorial's (its Table 1): λ = 4 + ⌊3 ln n⌋,
//! μ = ⌊λ/2⌋, w_i ∝ ln((λ + 1)/2) − ln i, c_σ = (μ_eff + 2)/(n + μ_eff + 5),
//! d_σ = 1 + 2 max(0, √((μ_eff − 1)/(n + 1)) − 1) + c_σ, c_c = (4 + μ_eff/n)/(n + 4 + 2μ_eff/n),
//! c₁ = 2/((n + 1.3)² + μ_eff), c_μ = min(1 − c₁, 2(μ_eff − 2 + 1/μ_eff)/((n + 2)² + μ_eff)).
//! With `diagonal` set it is sep-CMA (Ros & Hansen 2008): C is kept diagonal, B = I, and c₁,
//! c_μ are multiplied by (n + 2)/3, for large n where the full C learns too slowly.
//!
//! An iteration whose trials are not λ random samples (an ILC phase before the switch, see
//! [`Explorer::directs`](direx_core::Explorer::directs)) is no generation: the updater then
//! returns the lowest-cost θ of the history and leaves its state as it is, so CMA-ES starts
//! from the best directed trial with σ₀ and C = I when random exploration takes over. N_b is
//! not used.

use crate::error::{Result, UpdaterError};
use direx_core::validate::{at_least, positive};
use direx_core::{Exploration, Params, Trial, UpdateContext, Updater};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Configuration of [`CmaEs`]; validated against the parameter count by
/// [`CmaEsConfig::check`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CmaEsConfig {
    /// σ₀ > 0, the initial step size (the standard deviation of every weight at first).
    pub sigma0: f64,
    /// λ ≥ 2, the trials per generation; `None` is the tutorial's 4 + ⌊3 ln n⌋.
    pub lambda: Option<usize>,
    /// sep-CMA: a diagonal C with the learning rates scaled by (n + 2)/3.
    pub diagonal: bool,
    /// Generations between eigendecompositions of C (≥ 1); `None` is the tutorial's lazy
    /// gap, an eigendecomposition once λ/(10 n (c₁ + c_μ)) evaluations have passed since the
    /// last, i.e. every ⌈1/(10 n (c₁ + c_μ))⌉ generations (at least 1).
    pub eigen_gap: Option<usize>,
}

impl CmaEsConfig {
    /// The tutorial's defaults with initial step size `sigma0`.
    pub fn new(sigma0: f64) -> Self {
        Self {
            sigma0,
            lambda: None,
            diagonal: false,
            eigen_gap: None,
        }
    }

    /// Validates the settings for `n` parameters and derives the strategy parameters.
    pub fn check(self, n: usize) -> Result<CmaEs> {
        at_least("n (parameters)", n, 1)?;
        positive("sigma0", self.sigma0)?;
        let strategy = Strategy::new(n, &self)?;
        Ok(CmaEs {
            config: self,
            state: State::initial(n, self.sigma0),
            strategy,
        })
    }
}

/// The strategy parameters derived from n and the configuration (the tutorial's Table 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Strategy {
    /// n, the parameter count.
    pub n: usize,
    /// λ, trials per generation.
    pub lambda: usize,
    /// μ = ⌊λ/2⌋, the samples recombined.
    pub mu: usize,
    /// w_1 ≥ … ≥ w_μ > 0, summing to 1.
    pub weights: Vec<f64>,
    /// μ_eff = 1/Σ w_i².
    pub mu_eff: f64,
    /// c_σ, the step-size path's learning rate.
    pub c_sigma: f64,
    /// d_σ, the step-size damping.
    pub d_sigma: f64,
    /// c_c, the rank-one path's learning rate.
    pub c_c: f64,
    /// c₁, the rank-one learning rate.
    pub c_1: f64,
    /// c_μ, the rank-μ learning rate.
    pub c_mu: f64,
    /// E‖N(0, I)‖ ≈ √n (1 − 1/(4n) + 1/(21n²)).
    pub chi_n: f64,
    /// Generations between eigendecompositions.
    pub eigen_gap: usize,
}

impl Strategy {
    fn new(n: usize, config: &CmaEsConfig) -> Result<Self> {
        let nf = n as f64;
        let lambda = config
            .lambda
            .unwrap_or(4 + (3.0 * nf.ln()).floor() as usize);
        at_least("lambda", lambda, 2)?;
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let mut c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        let mut c_mu =
            (2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff)).min(1.0 - c_1);
        if config.diagonal {
            let scale = (nf + 2.0) / 3.0;
            c_1 = (c_1 * scale).min(1.0);
            c_mu = (c_mu * scale).min(1.0 - c_1);
        }
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        let eigen_gap = match config.eigen_gap {
            Some(g) => at_least("eigen_gap", g, 1)?,
            None => (1.0 / (10.0 * nf * (c_1 + c_mu))).ceil().max(1.0) as usize,
        };
        Ok(Self {
            n,
            lambda,
            mu,
            weights,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
            eigen_gap,
        })
    }
}

/// What CMA-ES carries from generation to generation (saved and restored as JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct State {
    /// g, completed generations.
    generation: u64,
    /// σ.
    sigma: f64,
    /// p_σ.
    p_sigma: DVector<f64>,
    /// p_c.
    p_c: DVector<f64>,
    /// C.
    c: DMatrix<f64>,
    /// B, the eigenvectors of C at the last decomposition.
    b: DMatrix<f64>,
    /// D, the square roots of C's eigenvalues at the last decomposition.
    d: DVector<f64>,
    /// The generation of the last decomposition.
    decomposed_at: u64,
}

impl State {
    fn initial(n: usize, sigma0: f64) -> Self {
        Self {
            generation: 0,
            sigma: sigma0,
            p_sigma: DVector::zeros(n),
            p_c: DVector::zeros(n),
            c: DMatrix::identity(n, n),
            b: DMatrix::identity(n, n),
            d: DVector::from_element(n, 1.0),
            decomposed_at: 0,
        }
    }
}

/// CMA-ES as an updater (see the [module docs](self) for the update it implements).
#[derive(Debug, Clone, PartialEq)]
pub struct CmaEs {
    config: CmaEsConfig,
    strategy: Strategy,
    state: State,
}

impl CmaEs {
    /// The strategy parameters in use.
    pub fn strategy(&self) -> &Strategy {
        &self.strategy
    }

    /// The current step size σ.
    pub fn sigma(&self) -> f64 {
        self.state.sigma
    }

    /// The current covariance matrix C (without σ²).
    pub fn c(&self) -> &DMatrix<f64> {
        &self.state.c
    }

    /// Completed generations g.
    pub fn generation(&self) -> u64 {
        self.state.generation
    }

    /// One generation from mean `m` and the λ evaluated samples `thetas` with their total
    /// costs: updates the state and returns the new mean. The ranking uses `f64::total_cmp`,
    /// ties keeping the samples' order, so the same ranking always gives the same path.
    pub fn generation_update(
        &mut self,
        m: &Params,
        thetas: &[&Params],
        costs: &[f64],
    ) -> Result<Params> {
        let s = &self.strategy;
        let n = s.n;
        if thetas.len() != s.lambda || costs.len() != s.lambda {
            return Err(UpdaterError::Invalid(direx_core::Invalid::Length {
                what: "CMA-ES generation (samples)",
                expected: s.lambda,
                found: thetas.len().min(costs.len()),
            }));
        }
        if m.len() != n {
            return Err(UpdaterError::Invalid(direx_core::Invalid::Length {
                what: "CMA-ES mean",
                expected: n,
                found: m.len(),
            }));
        }
        for t in thetas {
            if t.len() != n {
                return Err(UpdaterError::Invalid(direx_core::Invalid::Length {
                    what: "CMA-ES sample",
                    expected: n,
                    found: t.len(),
                }));
            }
        }
        let mut order: Vec<usize> = (0..s.lambda).collect();
        order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]));
        let st = &mut self.state;
        let sigma = st.sigma;
        // y_{i:λ} = (θ_{i:λ} − m)/σ for the μ best, and y_w.
        let diffs: Vec<DVector<f64>> = order[..s.mu].iter().map(|&k| thetas[k] - m).collect();
        // m + σ y_w = m + Σ w_i (θ_{i:λ} − m): formed from the differences so that it is a
        // convex combination of the samples up to rounding.
        let mut mean = m.clone();
        for (d, w) in diffs.iter().zip(&s.weights) {
            mean.axpy(*w, d, 1.0);
        }
        let ys: Vec<DVector<f64>> = diffs.into_iter().map(|d| d / sigma).collect();
        let mut y_w = DVector::zeros(n);
        for (y, w) in ys.iter().zip(&s.weights) {
            y_w.axpy(*w, y, 1.0);
        }
        // C^{−1/2} y_w = B D⁻¹ Bᵀ y_w from the last decomposition.
        let c_inv_sqrt_y = if self.config.diagonal {
            y_w.component_div(&st.d)
        } else {
            let mut z = st.b.tr_mul(&y_w);
            z.component_div_assign(&st.d);
            &st.b * z
        };
        st.p_sigma *= 1.0 - s.c_sigma;
        st.p_sigma.axpy(
            (s.c_sigma * (2.0 - s.c_sigma) * s.mu_eff).sqrt(),
            &c_inv_sqrt_y,
            1.0,
        );
        st.generation += 1;
        let ps_norm = st.p_sigma.norm();
        let bias = (1.0 - (1.0 - s.c_sigma).powf(2.0 * st.generation as f64)).sqrt();
        let h_sigma = ps_norm / bias < (1.4 + 2.0 / (n as f64 + 1.0)) * s.chi_n;
        st.p_c *= 1.0 - s.c_c;
        if h_sigma {
            st.p_c
                .axpy((s.c_c * (2.0 - s.c_c) * s.mu_eff).sqrt(), &y_w, 1.0);
        }
        let delta = if h_sigma { 0.0 } else { s.c_c * (2.0 - s.c_c) };
        let keep = 1.0 + s.c_1 * delta - s.c_1 - s.c_mu;
        if self.config.diagonal {
            for i in 0..n {
                let rank_mu: f64 = ys
                    .iter()
                    .zip(&s.weights)
                    .map(|(y, w)| w * y[i] * y[i])
                    .sum();
                st.c[(i, i)] =
                    keep * st.c[(i, i)] + s.c_1 * st.p_c[i] * st.p_c[i] + s.c_mu * rank_mu;
            }
        } else {
            st.c *= keep;
            st.c.ger(s.c_1, &st.p_c, &st.p_c, 1.0);
            for (y, w) in ys.iter().zip(&s.weights) {
                st.c.ger(s.c_mu * w, y, y, 1.0);
            }
        }
        st.sigma = sigma * ((s.c_sigma / s.d_sigma) * (ps_norm / s.chi_n - 1.0)).exp();
        if !(st.sigma.is_finite() && st.sigma > 0.0) {
            return Err(UpdaterError::Invalid(direx_core::Invalid::NotFinite {
                what: "CMA-ES step size sigma",
                index: 0,
                value: st.sigma,
            }));
        }
        if st.generation - st.decomposed_at >= s.eigen_gap as u64 {
            decompose(st, self.config.diagonal)?;
        }
        Ok(mean)
    }

    /// The sampling factor A = σ B D: θ = m + A z samples N(m, σ² B D² Bᵀ), B and D from the
    /// last eigendecomposition.
    pub fn sampling_factor_matrix(&self) -> DMatrix<f64> {
        let st = &self.state;
        let mut a = if self.config.diagonal {
            DMatrix::from_diagonal(&st.d)
        } else {
            let mut a = st.b.clone();
            for (j, mut col) in a.column_iter_mut().enumerate() {
                col *= st.d[j];
            }
            a
        };
        a *= st.sigma;
        a
    }
}

/// B and D from C (symmetrised first); C must stay positive definite.
fn decompose(st: &mut State, diagonal: bool) -> Result<()> {
    st.decomposed_at = st.generation;
    if diagonal {
        for i in 0..st.d.len() {
            let v = st.c[(i, i)];
            if !(v.is_finite() && v > 0.0) {
                return Err(UpdaterError::Singular("CMA-ES covariance C"));
            }
            st.d[i] = v.sqrt();
        }
        return Ok(());
    }
    let n = st.c.nrows();
    for i in 0..n {
        for j in 0..i {
            let v = 0.5 * (st.c[(i, j)] + st.c[(j, i)]);
            st.c[(i, j)] = v;
            st.c[(j, i)] = v;
        }
    }
    if let Some(i) = st.c.iter().position(|v| !v.is_finite()) {
        return Err(UpdaterError::Invalid(direx_core::Invalid::NotFinite {
            what: "CMA-ES covariance C",
            index: i,
            value: st.c[i],
        }));
    }
    let eig = st.c.clone().symmetric_eigen();
    if eig.eigenvalues.iter().any(|&e| e.is_nan() || e <= 0.0) {
        return Err(UpdaterError::Singular("CMA-ES covariance C"));
    }
    st.d = eig.eigenvalues.map(f64::sqrt);
    st.b = eig.eigenvectors;
    Ok(())
}

/// The trials of iteration `iteration`, the last ones of `trials`.
fn iteration_trials(trials: &[Trial], iteration: usize) -> &[Trial] {
    let k = trials
        .iter()
        .rev()
        .take_while(|t| t.iteration == iteration)
        .count();
    &trials[trials.len() - k..]
}

impl Updater for CmaEs {
    fn batch(&self) -> usize {
        self.strategy.lambda
    }

    fn update(&mut self, ctx: &UpdateContext<'_>) -> direx_core::Result<Params> {
        let trials = ctx.history.trials();
        if trials.is_empty() {
            return Err(UpdaterError::NoTrials.into());
        }
        let fresh = iteration_trials(trials, ctx.iteration);
        let generation = fresh.len() == self.strategy.lambda
            && fresh.iter().all(|t| t.exploration == Exploration::Random);
        if !generation {
            // Not a generation (e.g. a directed ILC trial): follow the best trial so far.
            let best = trials
                .iter()
                .min_by(|a, b| a.total.total_cmp(&b.total))
                .expect("non-empty");
            return Ok(best.theta.clone());
        }
        let thetas: Vec<&Params> = fresh.iter().map(|t| &t.theta).collect();
        let costs: Vec<f64> = fresh.iter().map(|t| t.total).collect();
        let saved = self.state.clone();
        match self.generation_update(ctx.theta, &thetas, &costs) {
            Ok(mean) => Ok(mean),
            Err(e) => {
                self.state = saved;
                Err(e.into())
            }
        }
    }

    /// σ²C.
    fn covariance(&self) -> Option<DMatrix<f64>> {
        let s2 = self.state.sigma * self.state.sigma;
        Some(&self.state.c * s2)
    }

    /// σ B D from the last eigendecomposition.
    fn sampling_factor(&self) -> direx_core::Result<Option<DMatrix<f64>>> {
        Ok(Some(self.sampling_factor_matrix()))
    }

    fn save_state(&self) -> serde_json::Value {
        serde_json::to_value(&self.state).unwrap_or(serde_json::Value::Null)
    }

    fn restore_state(&mut self, state: &serde_json::Value) -> direx_core::Result<()> {
        if state.is_null() {
            self.state = State::initial(self.strategy.n, self.config.sigma0);
            return Ok(());
        }
        let restored: State = serde_json::from_value(state.clone())
            .map_err(|e| direx_core::Error::Snapshot(format!("CMA-ES state: {e}")))?;
        let n = self.strategy.n;
        if restored.p_sigma.len() != n || restored.c.nrows() != n || restored.c.ncols() != n {
            return Err(direx_core::Error::Snapshot(format!(
                "CMA-ES state is for {} parameters, this updater has {n}",
                restored.p_sigma.len()
            )));
        }
        self.state = restored;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strategy_matches_the_tutorial_for_n_10() {
        let s = CmaEsConfig::new(0.5).check(10).unwrap().strategy().clone();
        assert_eq!(s.lambda, 10);
        assert_eq!(s.mu, 5);
        // w_i ∝ ln(5.5) − ln i.
        let raw: Vec<f64> = (1..=5).map(|i| 5.5f64.ln() - (i as f64).ln()).collect();
        let sum: f64 = raw.iter().sum();
        for (w, r) in s.weights.iter().zip(&raw) {
            assert!((w - r / sum).abs() < 1e-15);
        }
        assert!((s.mu_eff - 3.1672).abs() < 1e-4, "{}", s.mu_eff);
        assert!((s.c_sigma - (s.mu_eff + 2.0) / (15.0 + s.mu_eff)).abs() < 1e-15);
        assert!((s.c_1 - 2.0 / (11.3f64.powi(2) + s.mu_eff)).abs() < 1e-15);
        assert!(s.c_1 + s.c_mu <= 1.0);
        assert!((s.chi_n - 10f64.sqrt() * (1.0 - 1.0 / 40.0 + 1.0 / 2100.0)).abs() < 1e-15);
        // λ = 4 + ⌊3 ln 50⌋ = 15 for n = 50.
        assert_eq!(
            CmaEsConfig::new(1.0).check(50).unwrap().strategy().lambda,
            15
        );
    }

    #[test]
    fn bad_settings_are_rejected() {
        assert!(CmaEsConfig::new(0.0).check(3).is_err());
        assert!(CmaEsConfig::new(f64::NAN).check(3).is_err());
        assert!(CmaEsConfig::new(1.0).check(0).is_err());
        let one = CmaEsConfig {
            lambda: Some(1),
            ..CmaEsConfig::new(1.0)
        };
        assert!(one.check(3).is_err());
        let gap = CmaEsConfig {
            eigen_gap: Some(0),
            ..CmaEsConfig::new(1.0)
        };
        assert!(gap.check(3).is_err());
    }
}
