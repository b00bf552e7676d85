//! The phase-dependent speed profile ν(x) = 1 + vᵀΨ̄(x) (eqs. 12–14).

use crate::basis::Kernels;
use crate::error::{PolicyError, Result, finite, positive, same};
use crate::lsq::least_squares;
use serde::{Deserialize, Serialize};

/// Default floor ν_min of the speed profile (see [`SpeedProfile`]).
pub const DEFAULT_NU_MIN: f64 = 0.05;

/// ν(x) = max(ν_min, 1 + Σ_j v_j Ψ_j(x) / Σ_j Ψ_j(x)) (eq. 12 with a floor).
///
/// ν multiplies all three DMP equations (9)–(11), so it is shared by every DOF. v = 0 gives
/// ν ≡ 1, the demonstrated speed. **Positivity rule:** ν must stay positive or the phase
/// stops or runs backwards, so ν is floored at `nu_min` (default [`DEFAULT_NU_MIN`]);
/// where the floor is active dν/dx = 0. The floor keeps every ILC or random update
/// executable instead of rejecting it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedProfile {
    kernels: Kernels,
    weights: Vec<f64>,
    nu_min: f64,
}

impl SpeedProfile {
    /// A profile over `kernels` with weights v (one per kernel).
    pub fn new(kernels: Kernels, weights: Vec<f64>) -> Result<Self> {
        same("speed weights", kernels.len(), weights.len())?;
        finite("speed weights", &weights)?;
        Ok(Self {
            kernels,
            weights,
            nu_min: DEFAULT_NU_MIN,
        })
    }

    /// v = 0: ν ≡ 1.
    pub fn neutral(kernels: Kernels) -> Self {
        let weights = vec![0.0; kernels.len()];
        Self {
            kernels,
            weights,
            nu_min: DEFAULT_NU_MIN,
        }
    }

    /// Sets the floor ν_min (finite, > 0).
    pub fn with_nu_min(mut self, nu_min: f64) -> Result<Self> {
        self.nu_min = positive("nu_min", nu_min)?;
        Ok(self)
    }

    /// Least-squares fit of v to samples ν_n at phases x_n (eq. 12 solved for v): the inverse
    /// map that speed-profile ILC (eq. 17) needs.
    pub fn fit(kernels: Kernels, phase: &[f64], nu: &[f64]) -> Result<Self> {
        same("speed samples", phase.len(), nu.len())?;
        finite("phase", phase)?;
        finite("nu", nu)?;
        let m = kernels.len();
        let mut g = vec![0.0; phase.len() * m];
        for (row, &x) in g.chunks_exact_mut(m).zip(phase) {
            kernels.normalised_into(x, row);
        }
        let target: Vec<f64> = nu.iter().map(|v| v - 1.0).collect();
        let v = least_squares(&g, phase.len(), m, &target, 1)?;
        Self::new(kernels, v)
    }

    /// The kernels Ψ_j.
    pub fn kernels(&self) -> &Kernels {
        &self.kernels
    }

    /// The weights v.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The floor ν_min.
    pub fn nu_min(&self) -> f64 {
        self.nu_min
    }

    /// ν(x).
    pub fn nu(&self, x: f64) -> f64 {
        let mut psi = vec![0.0; self.kernels.len()];
        let mut dpsi = vec![0.0; self.kernels.len()];
        self.nu_and_slope(x, &mut psi, &mut dpsi).0
    }

    /// (ν(x), dν/dx) using caller-provided scratch of kernel length (allocation-free).
    pub fn nu_and_slope(&self, x: f64, psi: &mut [f64], dpsi: &mut [f64]) -> (f64, f64) {
        self.kernels.normalised_into(x, psi);
        let nu: f64 = 1.0 + dot(&self.weights, psi);
        if nu < self.nu_min {
            return (self.nu_min, 0.0);
        }
        self.kernels.normalised_derivative(x, psi, dpsi);
        (nu, dot(&self.weights, dpsi))
    }

    /// An upper bound of ν over all phases: the normalised kernels weigh the v_j convexly,
    /// so ν ≤ max(ν_min, 1 + max_j v_j).
    pub fn nu_bound(&self) -> f64 {
        let top = self
            .weights
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        (1.0 + top.max(0.0)).max(self.nu_min)
    }

    pub(crate) fn check_kernels(&self) -> Result<()> {
        if self.weights.len() == self.kernels.len() {
            Ok(())
        } else {
            Err(PolicyError::Invalid(direx_core::Invalid::Length {
                what: "speed weights",
                expected: self.kernels.len(),
                found: self.weights.len(),
            }))
        }
    }
}

/// Σ a_i b_i.
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
