//! The via-point DMP as an affine map of θ, measured once from K + 1 rollouts.

use direx_core::Policy;
use direx_policies::DmpPolicy;
use nalgebra::{DMatrix, DVector};

/// The affine rollout model of the via-point DMP (see the module docs): the responses of
/// every joint's samples to unit weights, and the rollout at θ = 0.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Affine {
    /// Unit-weight position responses P, samples × K.
    pub(super) position: DMatrix<f64>,
    /// Unit-weight velocity responses, samples × K.
    pub(super) velocity: DMatrix<f64>,
    /// Unit-weight acceleration responses A, samples × K.
    pub(super) acceleration: DMatrix<f64>,
    /// The rollout at θ = 0 (positions, velocities, accelerations: samples × d).
    pub(super) zero: (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>),
}

impl Affine {
    /// Measures the model with K + 1 rollouts of `policy` (d joints, K kernels each).
    pub(super) fn of(policy: &DmpPolicy, d: usize, k: usize) -> direx_core::Result<Self> {
        let zero = policy.plan(&DVector::zeros(d * k))?;
        let n = zero.len();
        let mut position = DMatrix::zeros(n, k);
        let mut velocity = DMatrix::zeros(n, k);
        let mut acceleration = DMatrix::zeros(n, k);
        for j in 0..k {
            let mut theta = DVector::zeros(d * k);
            theta[j] = 1.0;
            let p = policy.plan(&theta)?;
            for s in 0..n {
                position[(s, j)] = p.position[(s, 0)] - zero.position[(s, 0)];
                velocity[(s, j)] = p.velocity[(s, 0)] - zero.velocity[(s, 0)];
                acceleration[(s, j)] = p.acceleration[(s, 0)] - zero.acceleration[(s, 0)];
            }
        }
        Ok(Self {
            position,
            velocity,
            acceleration,
            zero: (zero.position, zero.velocity, zero.acceleration),
        })
    }

    pub(super) fn samples(&self) -> usize {
        self.position.nrows()
    }

    /// Joint i's value of `response` θ_i + `base` at sample s.
    pub(super) fn at(
        response: &DMatrix<f64>,
        base: &DMatrix<f64>,
        theta: &[f64],
        s: usize,
        i: usize,
    ) -> f64 {
        let k = response.ncols();
        base[(s, i)]
            + (0..k)
                .map(|j| response[(s, j)] * theta[i * k + j])
                .sum::<f64>()
    }
}
