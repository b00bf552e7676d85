//! Gaussian kernels Ψ_i(x) = exp(−h_i (x − c_i)²) (eq. 5) and their normalised activations.

use crate::error::{PolicyError, Result, finite, positive, same};
use serde::{Deserialize, Serialize};

/// A set of Gaussian kernels over the phase x, with centres c_i and widths h_i (eq. 5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Kernels {
    centers: Vec<f64>,
    widths: Vec<f64>,
}

/// At most [`MAX_KERNELS`](crate::limits::MAX_KERNELS) kernels, checked before allocating.
fn check_count(n: usize) -> Result<()> {
    if n > crate::limits::MAX_KERNELS {
        return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "kernel count",
            requirement: "at most 10000 (limits::MAX_KERNELS)",
            value: n as f64,
        }));
    }
    Ok(())
}

impl Kernels {
    /// Kernels with the given centres c_i and widths h_i (> 0, finite, same count ≥ 1).
    pub fn new(centers: Vec<f64>, widths: Vec<f64>) -> Result<Self> {
        check_count(centers.len())?;
        if centers.is_empty() {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "kernel count",
                requirement: ">= 1",
                value: 0.0,
            }));
        }
        same("kernel widths", centers.len(), widths.len())?;
        finite("centers", &centers)?;
        for &h in &widths {
            positive("widths", h)?;
        }
        Ok(Self { centers, widths })
    }

    /// The default placement: `n` centres c_i = exp(−α_x t_i/τ) for t_i evenly spaced on
    /// [0, τ] (so c_1 = 1 and c_n = exp(−α_x)), widths h_i = 1/(c_{i+1} − c_i)², the last
    /// width repeating the previous one. One kernel sits at c = exp(−α_x/2) with h = 1.
    pub fn spaced(n: usize, alpha_x: f64) -> Result<Self> {
        positive("alpha_x", alpha_x)?;
        check_count(n)?;
        if n == 0 {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "kernel count",
                requirement: ">= 1",
                value: 0.0,
            }));
        }
        if n == 1 {
            return Self::new(vec![(-alpha_x / 2.0).exp()], vec![1.0]);
        }
        let centers: Vec<f64> = (0..n)
            .map(|i| (-alpha_x * i as f64 / (n - 1) as f64).exp())
            .collect();
        let mut widths: Vec<f64> = centers
            .windows(2)
            .map(|c| 1.0 / (c[1] - c[0]).powi(2))
            .collect();
        widths.push(widths[n - 2]);
        Self::new(centers, widths)
    }

    /// Number of kernels.
    pub fn len(&self) -> usize {
        self.centers.len()
    }

    /// Always `false`: a kernel set has at least one kernel.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Centres c_i.
    pub fn centers(&self) -> &[f64] {
        &self.centers
    }

    /// Widths h_i.
    pub fn widths(&self) -> &[f64] {
        &self.widths
    }

    /// Writes the normalised activations Ψ_i(x)/Σ_j Ψ_j(x) (eq. 14) into `out`.
    ///
    /// Computed as exp(a_i − max a)/Σ exp(a_j − max a) with a_i = −h_i (x − c_i)², which is
    /// the same quantity but never 0/0, even far from every centre.
    pub fn normalised_into(&self, x: f64, out: &mut [f64]) {
        let mut max = f64::NEG_INFINITY;
        for ((o, c), h) in out.iter_mut().zip(&self.centers).zip(&self.widths) {
            let d = x - c;
            *o = -h * d * d;
            max = max.max(*o);
        }
        let mut sum = 0.0;
        for o in out.iter_mut() {
            *o = (*o - max).exp();
            sum += *o;
        }
        let inv = 1.0 / sum;
        for o in out.iter_mut() {
            *o *= inv;
        }
    }

    /// Normalised activations as a new vector.
    pub fn normalised(&self, x: f64) -> Vec<f64> {
        let mut out = vec![0.0; self.len()];
        self.normalised_into(x, &mut out);
        out
    }

    /// The forcing-term regressors g_i(x) = x Ψ_i(x)/Σ_j Ψ_j(x) of eq. (4) into `out`.
    pub fn forcing_into(&self, x: f64, out: &mut [f64]) {
        self.normalised_into(x, out);
        for o in out.iter_mut() {
            *o *= x;
        }
    }

    /// Derivative of ν-style weighted sums: writes dψ̄_i/dx into `out`, given ψ̄ = `psi`.
    pub(crate) fn normalised_derivative(&self, x: f64, psi: &[f64], out: &mut [f64]) {
        // dψ̄_i/dx = ψ̄_i (a_i' − Σ_k ψ̄_k a_k') with a_i' = −2 h_i (x − c_i).
        let mut mean = 0.0;
        for (((o, c), h), p) in out.iter_mut().zip(&self.centers).zip(&self.widths).zip(psi) {
            *o = -2.0 * h * (x - c);
            mean += p * *o;
        }
        for (o, p) in out.iter_mut().zip(psi) {
            *o = p * (*o - mean);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spaced_matches_the_documented_placement() {
        let ax = -(0.01f64.ln());
        let k = Kernels::spaced(5, ax).unwrap();
        assert_eq!(k.centers()[0], 1.0);
        assert!((k.centers()[4] - 0.01).abs() < 1e-15);
        assert!((k.centers()[2] - (-ax / 2.0).exp()).abs() < 1e-15);
        let h0 = 1.0 / (k.centers()[1] - 1.0).powi(2);
        assert_eq!(k.widths()[0], h0);
        assert_eq!(k.widths()[4], k.widths()[3]);
    }

    #[test]
    fn normalised_sums_to_one_and_matches_naive_formula() {
        let k = Kernels::spaced(7, 3.0).unwrap();
        for &x in &[1.0, 0.6, 0.2, 0.05, 1e-6, 2.0] {
            let p = k.normalised(x);
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-14);
            let raw: Vec<f64> = (0..7)
                .map(|i| (-k.widths()[i] * (x - k.centers()[i]).powi(2)).exp())
                .collect();
            let s: f64 = raw.iter().sum();
            if s > 1e-200 {
                for i in 0..7 {
                    assert!((p[i] - raw[i] / s).abs() < 1e-12, "x {x}");
                }
            }
        }
        // Far outside every kernel the naive formula is 0/0; ours stays finite.
        let far = Kernels::new(vec![0.0], vec![1e6]).unwrap().normalised(10.0);
        assert_eq!(far, vec![1.0]);
    }

    #[test]
    fn derivative_matches_finite_difference() {
        let k = Kernels::spaced(5, 2.0).unwrap();
        let x = 0.4;
        let p = k.normalised(x);
        let mut d = vec![0.0; 5];
        k.normalised_derivative(x, &p, &mut d);
        let e = 1e-6;
        let (a, b) = (k.normalised(x + e), k.normalised(x - e));
        for i in 0..5 {
            assert!((d[i] - (a[i] - b[i]) / (2.0 * e)).abs() < 1e-5);
        }
    }

    #[test]
    fn invalid_kernels_are_rejected() {
        assert!(matches!(
            Kernels::new(vec![], vec![]),
            Err(PolicyError::Invalid(direx_core::Invalid::Setting { .. }))
        ));
        assert!(matches!(
            Kernels::new(vec![0.5], vec![1.0, 2.0]),
            Err(PolicyError::Invalid(direx_core::Invalid::Length { .. }))
        ));
        assert!(matches!(
            Kernels::new(vec![0.5], vec![0.0]),
            Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "widths",
                ..
            }))
        ));
        assert!(matches!(
            Kernels::new(vec![f64::NAN], vec![1.0]),
            Err(PolicyError::Invalid(direx_core::Invalid::NotFinite {
                what: "centers",
                ..
            }))
        ));
        assert!(Kernels::spaced(0, 1.0).is_err());
    }
}
