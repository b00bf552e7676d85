//! Random exploration θ ~ N(θ_i, Σ) (Algorithm 1, "use random exploration policy").

use crate::error::{ExplorerError, Result};
use direx_core::validate::unit_interval;
use direx_core::{Exploration, ExploreContext, Explored, Explorer, StreamRng};
use nalgebra::{DMatrix, DVector};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The exploration covariance Σ as configured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Covariance {
    /// Σ = σ² I for every parameter; the value is the standard deviation σ.
    Isotropic(f64),
    /// Σ = diag(σ₁², …, σ_n²); the values are standard deviations.
    Diagonal(Vec<f64>),
    /// A full symmetric positive definite Σ, row by row.
    Full(Vec<Vec<f64>>),
}

/// Configuration of [`Gaussian`]; validated by [`GaussianConfig::check`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaussianConfig {
    /// Σ at iteration 1.
    pub sigma: Covariance,
    /// γ: the standard deviations are multiplied by γ^(i−1) at iteration i, i.e.
    /// Σ_i = γ^{2(i−1)} Σ (the decay of Stulp & Sigaud). 1 means no decay; in (0, 1].
    pub decay: f64,
    /// Length of θ (needed to expand an isotropic Σ).
    pub n_params: usize,
}

impl GaussianConfig {
    /// Isotropic exploration with standard deviation `sigma` and no decay.
    pub fn isotropic(n_params: usize, sigma: f64) -> Self {
        Self {
            sigma: Covariance::Isotropic(sigma),
            decay: 1.0,
            n_params,
        }
    }

    /// Sets the decay factor γ.
    #[must_use]
    pub fn with_decay(mut self, decay: f64) -> Self {
        self.decay = decay;
        self
    }

    /// Validates the configuration: Σ symmetric positive definite of size `n_params`,
    /// γ in (0, 1].
    pub fn check(self) -> Result<Gaussian> {
        unit_interval("decay", self.decay)?;
        let n = self.n_params;
        let positive_std = |s: f64| {
            if s.is_finite() && s > 0.0 {
                Ok(s)
            } else {
                Err(ExplorerError::NotPositiveDefinite(format!(
                    "standard deviation {s} is not a positive finite number"
                )))
            }
        };
        let factor = match &self.sigma {
            Covariance::Isotropic(s) => {
                Factor::Diagonal(DVector::from_element(n, positive_std(*s)?))
            }
            Covariance::Diagonal(d) => {
                if d.len() != n {
                    return Err(ExplorerError::SigmaSize {
                        theta: n,
                        sigma: d.len(),
                    });
                }
                let d: Result<Vec<f64>> = d.iter().map(|s| positive_std(*s)).collect();
                Factor::Diagonal(DVector::from_vec(d?))
            }
            Covariance::Full(rows) => Factor::Lower(cholesky(rows, n)?),
        };
        Ok(Gaussian {
            config: self,
            factor,
        })
    }
}

/// The lower Cholesky factor L of a full Σ = L Lᵀ, after checking shape and symmetry.
fn cholesky(rows: &[Vec<f64>], n: usize) -> Result<DMatrix<f64>> {
    if rows.len() != n || rows.iter().any(|r| r.len() != n) {
        return Err(ExplorerError::NotPositiveDefinite(format!(
            "expected a {n}×{n} matrix"
        )));
    }
    let sigma = DMatrix::from_fn(n, n, |i, j| rows[i][j]);
    if let Some(i) = sigma.iter().position(|v| !v.is_finite()) {
        return Err(ExplorerError::NotPositiveDefinite(format!(
            "entry ({}, {}) is not finite",
            i % n,
            i / n
        )));
    }
    let scale = sigma.amax().max(f64::MIN_POSITIVE);
    for i in 0..n {
        for j in 0..i {
            if (sigma[(i, j)] - sigma[(j, i)]).abs() > 1e-12 * scale {
                return Err(ExplorerError::NotPositiveDefinite(format!(
                    "Σ[{i}][{j}] = {} differs from Σ[{j}][{i}] = {}",
                    sigma[(i, j)],
                    sigma[(j, i)]
                )));
            }
        }
    }
    nalgebra::Cholesky::new(sigma)
        .map(|c| c.l())
        .ok_or_else(|| ExplorerError::NotPositiveDefinite("Cholesky factorisation failed".into()))
}

#[derive(Debug, Clone, PartialEq)]
enum Factor {
    /// Standard deviations of a diagonal Σ.
    Diagonal(DVector<f64>),
    /// L with Σ = L Lᵀ.
    Lower(DMatrix<f64>),
}

/// θ = θ_i + γ^(i−1) L z with z ~ N(0, I) drawn from the proposal's own stream, Σ = L Lᵀ.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian {
    config: GaussianConfig,
    factor: Factor,
}

impl Gaussian {
    /// The validated configuration.
    pub fn config(&self) -> &GaussianConfig {
        &self.config
    }

    /// Draws ε ~ N(0, γ^{2(i−1)} Σ) for iteration `iteration` (1-based).
    pub fn sample(&self, iteration: usize, rng: &mut StreamRng) -> DVector<f64> {
        let n = self.config.n_params;
        let z = DVector::from_fn(n, |_, _| StandardNormal.sample(rng));
        let scale = self
            .config
            .decay
            .powi(iteration.saturating_sub(1).min(i32::MAX as usize) as i32);
        let eps = match &self.factor {
            Factor::Diagonal(d) => z.component_mul(d),
            Factor::Lower(l) => l * z,
        };
        eps * scale
    }
}

impl Explorer for Gaussian {
    fn propose(
        &mut self,
        ctx: &ExploreContext<'_>,
        rng: &mut StreamRng,
    ) -> direx_core::Result<Explored> {
        if ctx.theta.len() != self.config.n_params {
            return Err(ExplorerError::SigmaSize {
                theta: ctx.theta.len(),
                sigma: self.config.n_params,
            }
            .into());
        }
        let eps = match ctx.sampling_factor {
            None => self.sample(ctx.iteration, rng),
            Some(a) => {
                // The updater adapts Σ = A Aᵀ (PI-BB, CMA-ES): sample with it, no decay on top.
                if a.nrows() != self.config.n_params || a.ncols() != self.config.n_params {
                    return Err(ExplorerError::SigmaSize {
                        theta: ctx.theta.len(),
                        sigma: a.nrows(),
                    }
                    .into());
                }
                let z = DVector::from_fn(self.config.n_params, |_, _| StandardNormal.sample(rng));
                a * z
            }
        };
        Ok(Explored {
            theta: ctx.theta + eps,
            kind: Exploration::Random,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use direx_core::{Purpose, StreamId};

    fn rng(k: u64) -> StreamRng {
        StreamId {
            seed: 42,
            series: 0,
            iteration: k,
            slot: 0,
        }
        .rng(Purpose::Explore)
    }

    /// Sample mean and covariance of `m` draws.
    fn moments(g: &Gaussian, m: usize) -> (DVector<f64>, DMatrix<f64>) {
        let n = g.config.n_params;
        let draws: Vec<DVector<f64>> = (0..m).map(|k| g.sample(1, &mut rng(k as u64))).collect();
        let mean = draws.iter().fold(DVector::zeros(n), |a, d| a + d) / m as f64;
        let cov = draws.iter().fold(DMatrix::zeros(n, n), |a, d| {
            a + (d - &mean) * (d - &mean).transpose()
        }) / (m as f64 - 1.0);
        (mean, cov)
    }

    #[test]
    fn full_covariance_is_reproduced_and_a_transposed_factor_is_not() {
        let sigma = vec![
            vec![4.0, 1.2, 0.0],
            vec![1.2, 1.0, -0.3],
            vec![0.0, -0.3, 0.25],
        ];
        let g = GaussianConfig {
            sigma: Covariance::Full(sigma.clone()),
            decay: 1.0,
            n_params: 3,
        }
        .check()
        .unwrap();
        let (mean, cov) = moments(&g, 40_000);
        let target = DMatrix::from_fn(3, 3, |i, j| sigma[i][j]);
        // Standard error of a covariance entry ≈ sqrt((σ_ii σ_jj + σ_ij²)/m) ≤ 0.03 here.
        assert!(mean.amax() < 0.04, "mean {mean}");
        assert!((&cov - &target).amax() < 0.1, "cov {cov} vs {target}");
        // The same draws with Lᵀ in place of L give U Uᵀ ≠ Σ, far outside the tolerance.
        let Factor::Lower(l) = &g.factor else {
            panic!()
        };
        let wrong = Gaussian {
            factor: Factor::Lower(l.transpose()),
            ..g.clone()
        };
        let (_, wrong_cov) = moments(&wrong, 40_000);
        assert!(
            (&wrong_cov - &target).amax() > 0.5,
            "transposed factor passed: {wrong_cov}"
        );
    }

    #[test]
    fn diagonal_scale_and_decay() {
        let g = GaussianConfig {
            sigma: Covariance::Diagonal(vec![0.5, 2.0]),
            decay: 0.9,
            n_params: 2,
        }
        .check()
        .unwrap();
        let (_, cov) = moments(&g, 40_000);
        assert!(
            (cov[(0, 0)] - 0.25).abs() < 0.01 && (cov[(1, 1)] - 4.0).abs() < 0.15,
            "{cov}"
        );
        assert!(cov[(0, 1)].abs() < 0.05);
        // At iteration 3 the same z is scaled by γ² = 0.81.
        let a = g.sample(1, &mut rng(7));
        let b = g.sample(3, &mut rng(7));
        assert!((b - a * 0.81).amax() < 1e-15);
    }

    #[test]
    fn invalid_configurations_are_rejected() {
        let bad = |sigma, decay| {
            GaussianConfig {
                sigma,
                decay,
                n_params: 2,
            }
            .check()
        };
        assert!(matches!(
            bad(Covariance::Isotropic(0.0), 1.0),
            Err(ExplorerError::NotPositiveDefinite(_))
        ));
        assert!(matches!(
            bad(Covariance::Isotropic(1.0), 0.0),
            Err(ExplorerError::Invalid(direx_core::Invalid::Setting {
                name: "decay",
                ..
            }))
        ));
        assert!(matches!(
            bad(Covariance::Isotropic(1.0), f64::NAN),
            Err(ExplorerError::Invalid(direx_core::Invalid::Setting { .. }))
        ));
        assert!(matches!(
            bad(Covariance::Diagonal(vec![1.0]), 1.0),
            Err(ExplorerError::SigmaSize { theta: 2, sigma: 1 })
        ));
        let asym = Covariance::Full(vec![vec![1.0, 0.5], vec![0.4, 1.0]]);
        assert!(
            matches!(bad(asym, 1.0), Err(ExplorerError::NotPositiveDefinite(m)) if m.contains("differs"))
        );
        let indefinite = Covariance::Full(vec![vec![1.0, 2.0], vec![2.0, 1.0]]);
        assert!(matches!(
            bad(indefinite, 1.0),
            Err(ExplorerError::NotPositiveDefinite(_))
        ));
        let ragged = Covariance::Full(vec![vec![1.0, 0.0], vec![0.0]]);
        assert!(matches!(
            bad(ragged, 1.0),
            Err(ExplorerError::NotPositiveDefinite(_))
        ));
    }

    #[test]
    fn config_round_trips_through_json() {
        let c = GaussianConfig::isotropic(3, 0.1).with_decay(0.95);
        let back: GaussianConfig =
            serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(c, back);
    }
}
