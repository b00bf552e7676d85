//! The via-point cost, eqs. (19)–(20), and the task that runs a plan and measures what
//! ILC needs.

use super::{JOINT_PATH, ViaPoint};
use crate::error::TaskError;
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
        direx_core::validate::same_len("theta", expected, theta.len()).map_err(TaskError::from)?;
        direx_core::validate::same_len("plan DOF", c.dof, plan.dof()).map_err(TaskError::from)?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::viapoint::ViaPointConfig;

    /// The tip of a planar arm with relative joint angles and links of `link` metres.
    fn tip(q: &[f64], link: f64) -> [f64; 2] {
        let mut phi = 0.0;
        let (mut x, mut y) = (0.0, 0.0);
        for qi in q {
            phi += qi;
            x += link * phi.cos();
            y += link * phi.sin();
        }
        [x, y]
    }

    // Indices i (joint), a (axis), s (sample) as in eqs. (19)–(21).
    #[allow(clippy::needless_range_loop)]
    #[test]
    fn per_sample_costs_are_eq_19_with_the_via_point_term_at_the_sample_of_t_vp() {
        let task = ViaPoint::new(ViaPointConfig::default().check().unwrap()).unwrap();
        let c = task.config().clone();
        // θ₁ nudged, so that no weight is special.
        let theta = task.theta_1().map(|v| v * 1.1 + 3.0);
        let plan = task.policy().plan(&theta).unwrap();
        let outcome = task
            .run(
                &plan,
                &theta,
                &mut direx_core::StreamId::ORIGIN.rng(direx_core::Purpose::Task),
            )
            .unwrap();
        // Samples at t = 0.01 … 0.50: t_vp = 0.3 s is the 30th, index 29.
        assert_eq!(plan.len(), 50);
        assert_eq!(task.via_index(), 29);
        assert!((plan.time[29] - 0.3).abs() < 1e-12, "{}", plan.time[29]);
        let (d, k) = (c.dof, c.kernels);
        let w: Vec<f64> = (1..=d).map(|i| (d + 1 - i) as f64).collect();
        let wsum: f64 = w.iter().sum();
        let param: f64 = (0..d)
            .map(|i| w[i] * c.k_u * (0..k).map(|j| theta[i * k + j].powi(2)).sum::<f64>())
            .sum::<f64>()
            / wsum;
        let q_via: Vec<f64> = plan.position.row(29).iter().copied().collect();
        let x = tip(&q_via, c.link);
        let via = c.k_vp * ((c.via[0] - x[0]).powi(2) + (c.via[1] - x[1]).powi(2));
        let mut acceleration = 0.0;
        for s in 0..50 {
            let a = (0..d)
                .map(|i| w[i] * c.k_a * plan.acceleration[(s, i)].powi(2))
                .sum::<f64>()
                / wsum;
            acceleration += a;
            let expect = a + param + if s == 29 { via } else { 0.0 };
            let found = outcome.costs[s];
            assert!(
                (found - expect).abs() <= 1e-12 * expect,
                "sample {s}: {found} vs {expect}"
            );
        }
        assert_eq!(outcome.terminal, 0.0);
        let part = |name: &str| outcome.part(name).unwrap();
        assert!((part("acceleration") - acceleration).abs() <= 1e-12 * acceleration);
        assert!((part("parameter") - 50.0 * param).abs() <= 1e-12 * 50.0 * param);
        assert!((part("via_point") - via).abs() <= 1e-12 * via);
        // ILC's error, eq. (21): the miss weighted by exp(−(t − t_vp)²/σ) at every sample.
        let e = outcome.signals.get(signal::ILC_ERROR).unwrap();
        for s in [0, 20, 29, 35, 49] {
            let q: Vec<f64> = plan.position.row(s).iter().copied().collect();
            let x = tip(&q, c.link);
            let g = (-(plan.time[s] - c.t_via).powi(2) / c.ilc_sigma).exp();
            for a in 0..2 {
                let expect = (c.via[a] - x[a]) * g;
                assert!((e.values[(s, a)] - expect).abs() <= 1e-12, "e({s}, {a})");
            }
        }
    }
}
