//! A model-based reference optimum of the cup's cost: the yardstick learners are measured
//! against, not a learner.
//!
//! Without a spill the cost is 50 × the duration, so the best motion is the shortest one
//! whose liquid stays below the ring in every reading. [`Cup::reference_optimum`] finds it
//! by sequential quadratic programming on the simulated plant itself: at v it measures the
//! plant's peak elevation per cost window and, by forward differences of the plant's
//! rollouts, their Jacobian J and the duration cost's gradient g, and takes the step of the
//! model ILC's ring-constrained QP ([`ModelIlc`](super::ModelIlc)'s
//!
//! ```text
//! min gᵀΔv + ½ρ‖Δv‖²   subject to   η_n + J_n Δv ≤ m · ring for every window n
//! ```
//!
//! with ρ = ‖g‖/r for a trust length r), here with the plant's own levels and m = 0.999.
//! A step is taken when the simulated motion is shorter and spills in no window; r then
//! grows by half, and halves otherwise. It stops when r falls below 1e-6 or after the
//! iteration limit. It uses the simulated liquid itself, which no learner on a real robot
//! has, and finds a local optimum from its start (θ₁, the demonstrated speed, by default).

use super::{Cup, window_peaks};
use crate::error::{TaskError, policy};
use direx_core::Params;
use nalgebra::DVector;
use serde::{Deserialize, Serialize};

/// Settings of [`Cup::reference_optimum`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CupOptimumOptions {
    /// Upper bound on QP steps (taken or not).
    pub max_iterations: usize,
    /// m: the linearised constraint's target as a fraction of the ring height.
    pub margin: f64,
    /// The first trust length r on ‖Δv‖.
    pub initial_trust: f64,
}

impl Default for CupOptimumOptions {
    /// 300 steps, m = 0.999, r = 0.5.
    fn default() -> Self {
        Self {
            max_iterations: 300,
            margin: 0.999,
            initial_trust: 0.5,
        }
    }
}

/// What [`Cup::reference_optimum`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CupOptimum {
    /// The minimiser (speed weights v).
    pub theta: Params,
    /// Its cost on the simulated plant (no window spills, so 50 × the duration).
    pub total: f64,
    /// The motion's duration, s.
    pub duration: f64,
    /// The highest wall elevation, m (below the ring).
    pub peak_level: f64,
    /// QP steps solved.
    pub iterations: usize,
}

impl Cup {
    /// The shortest spill-free motion from `start` on the simulated plant (see the module
    /// documentation). `start` must not spill.
    pub fn reference_optimum(
        &self,
        start: &Params,
        options: &CupOptimumOptions,
    ) -> direx_core::Result<CupOptimum> {
        let c = self.config();
        direx_core::validate::same_len("cup optimum: start θ", c.speed_kernels, start.len())?;
        direx_core::validate::finite("cup optimum: start θ", start.as_slice())?;
        direx_core::validate::positive("initial_trust", options.initial_trust)?;
        direx_core::validate::positive("margin", options.margin)?;
        let first = self.evaluate(start)?;
        if first.spill_windows > 0 {
            return Err(TaskError::Rule("cup optimum: the start spills").into());
        }
        let probe = |t: &Params| -> direx_core::Result<(Vec<f64>, f64)> {
            let plan = self.policy().rollout(t).map_err(policy("the rollout"))?;
            let duration = self
                .policy()
                .duration(&plan)
                .ok_or(TaskError::Rule("the plan never reaches the end phase"))?;
            Ok((window_peaks(&self.levels(&plan), c.window), duration))
        };
        let mut theta = start.clone();
        let mut best = first;
        let mut trust = options.initial_trust;
        let mut iterations = 0;
        let h = 1e-4;
        while iterations < options.max_iterations && trust > 1e-6 {
            iterations += 1;
            let super::ilc::Sensitivities { j, g, base, .. } =
                super::ilc::sensitivities(self, &theta, h, usize::MAX, probe)?;
            let measured: Vec<f64> = base.iter().map(|l| l / c.ring).collect();
            let rho = g.norm().max(1e-9) / trust;
            let mut delta = DVector::from_vec(super::ilc::trust_qp(
                &j,
                &g,
                rho,
                &measured,
                options.margin,
            )?);
            if delta.norm() > trust {
                delta *= trust / delta.norm();
            }
            let candidate = &theta + &delta;
            let tried = self.evaluate(&candidate)?;
            if tried.spill_windows == 0 && tried.duration < best.duration {
                theta = candidate;
                best = tried;
                trust *= 1.5;
            } else {
                trust *= 0.5;
            }
        }
        Ok(CupOptimum {
            total: best.outcome.total(),
            duration: best.duration,
            peak_level: best.peak_level,
            theta,
            iterations,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cup::CupConfig;

    fn cup() -> Cup {
        Cup::new(CupConfig::default().check().unwrap()).unwrap()
    }

    #[test]
    fn the_optimum_is_spill_free_scored_as_printed_and_below_the_learners() {
        let cup = cup();
        let o = cup
            .reference_optimum(cup.theta_1(), &CupOptimumOptions::default())
            .unwrap();
        let scored = cup.evaluate(&o.theta).unwrap();
        assert_eq!(scored.outcome.total(), o.total);
        assert_eq!(scored.spill_windows, 0);
        assert!(o.peak_level < cup.config().ring, "{}", o.peak_level);
        assert_eq!(o.total, cup.config().duration_weight * o.duration);
        // θ₁ (the demonstrated 3 s) costs 149.9; ILC+PI² is at 49.3 after 100 trials.
        assert!(o.total < 47.0, "{}", o.total);
        assert!(o.iterations <= CupOptimumOptions::default().max_iterations);
    }

    #[test]
    fn a_spilling_start_and_bad_settings_are_refused_by_name() {
        let cup = cup();
        let options = CupOptimumOptions::default();
        let fast = Params::from_element(cup.config().speed_kernels, 20.0);
        assert!(cup.evaluate(&fast).unwrap().spill_windows > 0);
        let err = cup.reference_optimum(&fast, &options).unwrap_err();
        assert!(err.to_string().contains("the start spills"), "{err}");
        let err = cup
            .reference_optimum(&Params::zeros(2), &options)
            .unwrap_err();
        assert!(err.to_string().contains("start θ"), "{err}");
        let zero = CupOptimumOptions {
            initial_trust: 0.0,
            ..options
        };
        let err = cup.reference_optimum(cup.theta_1(), &zero).unwrap_err();
        assert!(err.to_string().contains("initial_trust"), "{err}");
    }
}
