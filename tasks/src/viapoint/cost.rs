//! The via-point cost, eqs. (19)–(20), and the task that runs a plan and measures what
//! ILC needs.

use super::{JOINT_PATH, ViaPoint, ViaPointError};
use direx_core::{Outcome, Params, Plan, Policy, Signal, StreamRng, Task, signal};
use nalgebra::{DMatrix, Vector2};
use serde::{Deserialize, Serialize};

/// The parts of a via-point cost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ViaPointCost {
    /// Total cost.
    pub total: f64,
    /// Σ_t Σ_i w_i K_a q̈_i² / Σ w.
    pub acceleration: f64,
    /// Σ_t Σ_i w_i K_u θ_iᵀθ_i / Σ w.
    pub parameter: f64,
    /// K_vp ‖x_vp − x(t_vp)‖².
    pub via_point: f64,
}

impl ViaPoint {
    /// The cost of θ and its parts (eqs. 19–20), after checking θ's length and values.
    pub fn cost(&self, theta: &Params) -> direx_core::Result<ViaPointCost> {
        let plan = self.policy.plan(theta)?;
        let (costs, parts) = self.costs(&plan, theta);
        let total: f64 = costs.iter().sum();
        Ok(ViaPointCost { total, ..parts })
    }

    /// Per-sample costs r(t) with the via-point term at its sample, and the parts.
    fn costs(&self, plan: &Plan, theta: &Params) -> (Vec<f64>, ViaPointCost) {
        let c = &self.config;
        let k = c.kernels;
        let wsum: f64 = self.joint_weights.iter().sum();
        let param: f64 = self
            .joint_weights
            .iter()
            .enumerate()
            .map(|(i, w)| w * c.k_u * theta.rows(i * k, k).norm_squared())
            .sum::<f64>()
            / wsum;
        let mut acc_total = 0.0;
        let mut costs: Vec<f64> = (0..plan.len())
            .map(|s| {
                let a: f64 = self
                    .joint_weights
                    .iter()
                    .enumerate()
                    .map(|(i, w)| w * c.k_a * plan.acceleration[(s, i)].powi(2))
                    .sum::<f64>()
                    / wsum;
                acc_total += a;
                a + param
            })
            .collect();
        let miss = Vector2::new(c.via[0], c.via[1])
            - self
                .arm
                .tip_of(plan.position.row(self.via_index).iter().copied());
        let via = c.k_vp * miss.norm_squared();
        costs[self.via_index] += via;
        let parts = ViaPointCost {
            total: 0.0,
            acceleration: acc_total,
            parameter: param * plan.len() as f64,
            via_point: via,
        };
        (costs, parts)
    }
}

impl Task for ViaPoint {
    fn run(
        &self,
        plan: &Plan,
        theta: &Params,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Outcome> {
        let c = &self.config;
        let expected = c.dof * c.kernels;
        if theta.len() != expected {
            return Err(ViaPointError::DimensionMismatch {
                what: "theta",
                expected,
                found: theta.len(),
            }
            .into());
        }
        if plan.dof() != c.dof {
            return Err(ViaPointError::DimensionMismatch {
                what: "plan DOF",
                expected: c.dof,
                found: plan.dof(),
            }
            .into());
        }
        let (costs, parts) = self.costs(plan, theta);
        let n = plan.len();
        let mut tip = DMatrix::zeros(n, 2);
        let mut error = DMatrix::zeros(n, 2);
        for s in 0..n {
            let x = self.arm.tip_of(plan.position.row(s).iter().copied());
            let w = (-(plan.time[s] - c.t_via).powi(2) / c.ilc_sigma).exp();
            tip[(s, 0)] = x[0];
            tip[(s, 1)] = x[1];
            error[(s, 0)] = (c.via[0] - x[0]) * w;
            error[(s, 1)] = (c.via[1] - x[1]) * w;
        }
        Ok(Outcome::new(costs, 0.0)
            .with_phase(plan.phase.clone())
            .with_part("acceleration", parts.acceleration)
            .with_part("parameter", parts.parameter)
            .with_part("via_point", parts.via_point)
            .with_signal(signal::ILC_ERROR, Signal::new(plan.time.clone(), error))
            .with_signal(signal::ILC_CONTROL, Signal::new(plan.time.clone(), tip))
            .with_signal(
                JOINT_PATH,
                Signal::new(plan.time.clone(), plan.position.clone()),
            ))
    }
}
