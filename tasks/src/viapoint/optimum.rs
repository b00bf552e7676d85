//! A model-based reference optimum of the via-point cost: the yardstick learners are
//! measured against, not a learner.
//!
//! The via-point DMP is affine in θ: every joint runs the same transformation system with
//! the same kernels and no (g − y₀) scaling, so joint i's samples are
//! q_i(t) = P(t) θ_i + q_i⁰(t) and q̈_i(t) = A(t) θ_i + q̈_i⁰(t), where P and A (samples × K)
//! are the responses to unit weights and q⁰, q̈⁰ the rollout at θ = 0 (Euler steps are
//! linear too, so this holds to rounding). The cost of eqs. (19)–(20) is then a sum of
//! squared residuals, linear ones for the accelerations and the parameters and the
//! forward-kinematics miss at t_vp, and Levenberg–Marquardt with the analytic Jacobian
//! minimises it in a few dozen iterations. It uses the model of the task (the arm's
//! kinematics, the cost's terms), which a learner on a real robot does not have.
//!
//! [`Finish`] adds the requirement the cost leaves out: that the motion ends at rest at
//! the goal. Without it, the K_u = 0 optimum stops short of the goal while still moving
//! (see the README), which no robot user would accept as a via-point motion.

use super::affine::Affine;
use super::{ViaPoint, ViaPointCost};
use crate::error::TaskError;
use direx_core::validate::{at_least, finite, non_negative, positive, same_len};
use direx_core::{Params, Policy};
use nalgebra::{DMatrix, DVector, Vector2};
use serde::{Deserialize, Serialize};

/// Penalty rows √w (q_i(T) − g_i) and √w τ q̇_i(T) at the last sample T: the motion must end
/// at rest at the goal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Finish {
    /// w > 0; 1e8 makes a 1 mrad miss cost 100, i.e. it is nearly a hard constraint.
    pub weight: f64,
}

/// Settings of [`ViaPoint::reference_optimum`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OptimumOptions {
    /// Upper bound on Levenberg–Marquardt iterations (accepted or not).
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the model cost by less than this fraction.
    pub tolerance: f64,
    /// Require the motion to end at rest at the goal.
    pub finish: Option<Finish>,
}

impl Default for OptimumOptions {
    /// 500 iterations, tolerance 1e-12, no finish requirement.
    fn default() -> Self {
        Self {
            max_iterations: 500,
            tolerance: 1e-12,
            finish: None,
        }
    }
}

/// What [`ViaPoint::reference_optimum`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Optimum {
    /// The minimiser.
    pub theta: Params,
    /// Its via-point cost, from a real rollout (the finish penalty is not part of it).
    pub cost: ViaPointCost,
    /// ‖q(T) − g‖ at the last sample, rad.
    pub end_miss: f64,
    /// ‖q̇(T)‖ at the last sample, rad/s.
    pub end_speed: f64,
    /// Levenberg–Marquardt iterations used.
    pub iterations: usize,
}

/// The residuals r (cost = ‖r‖²) and their Jacobian at θ.
fn residuals(
    task: &ViaPoint,
    finish: Option<Finish>,
    theta: &[f64],
) -> (DVector<f64>, DMatrix<f64>) {
    let c = task.config();
    let model = task.affine();
    let (d, k, n) = (c.dof, c.kernels, model.samples());
    let weights = task.joint_weights();
    let wsum: f64 = weights.iter().sum();
    let finish_rows = if finish.is_some() { 2 * d } else { 0 };
    let rows = n * d + d * k + 2 + finish_rows;
    let mut r = DVector::zeros(rows);
    let mut jac = DMatrix::zeros(rows, d * k);
    let (q0, qd0, qdd0) = &model.zero;
    for i in 0..d {
        let a = (weights[i] * c.k_a / wsum).sqrt();
        for s in 0..n {
            let row = s * d + i;
            r[row] = a * Affine::at(&model.acceleration, qdd0, theta, s, i);
            for j in 0..k {
                jac[(row, i * k + j)] = a * model.acceleration[(s, j)];
            }
        }
        let p = (weights[i] * c.k_u * n as f64 / wsum).sqrt();
        for j in 0..k {
            let row = n * d + i * k + j;
            r[row] = p * theta[i * k + j];
            jac[(row, i * k + j)] = p;
        }
    }
    let v = task.via_index();
    let q: Vec<f64> = (0..d)
        .map(|i| Affine::at(&model.position, q0, theta, v, i))
        .collect();
    let tip = task.arm().tip(&q);
    let fk = task.arm().jacobian(&q);
    let kv = c.k_vp.sqrt();
    let via = Vector2::new(c.via[0], c.via[1]);
    for axis in 0..2 {
        let row = n * d + d * k + axis;
        r[row] = kv * (via[axis] - tip[axis]);
        for i in 0..d {
            for j in 0..k {
                jac[(row, i * k + j)] = -kv * fk[(axis, i)] * model.position[(v, j)];
            }
        }
    }
    if let Some(Finish { weight }) = finish {
        let w = weight.sqrt();
        let last = n - 1;
        let goal = task.dmp().goal();
        for i in 0..d {
            let row = n * d + d * k + 2 + 2 * i;
            r[row] = w * (Affine::at(&model.position, q0, theta, last, i) - goal[i]);
            r[row + 1] = w * c.tau * Affine::at(&model.velocity, qd0, theta, last, i);
            for j in 0..k {
                jac[(row, i * k + j)] = w * model.position[(last, j)];
                jac[(row + 1, i * k + j)] = w * c.tau * model.velocity[(last, j)];
            }
        }
    }
    (r, jac)
}

impl ViaPoint {
    /// The best θ Levenberg–Marquardt finds from `start` on this task's cost (plus the
    /// finish penalty when asked), using the task's model; see the module docs.
    ///
    /// Errors when `start` has the wrong length or is not finite, or the settings are out
    /// of range.
    pub fn reference_optimum(
        &self,
        start: &Params,
        options: &OptimumOptions,
    ) -> direx_core::Result<Optimum> {
        let n_params = self.theta_1().len();
        let check = || -> Result<(), direx_core::Invalid> {
            same_len("start theta", n_params, start.len())?;
            finite("start theta", start.as_slice())?;
            at_least("max_iterations", options.max_iterations, 1)?;
            non_negative("tolerance", options.tolerance)?;
            if let Some(f) = options.finish {
                positive("finish weight", f.weight)?;
            }
            Ok(())
        };
        check().map_err(TaskError::from)?;
        let mut theta = start.clone();
        let (mut r, mut jac) = residuals(self, options.finish, theta.as_slice());
        let mut cost = r.norm_squared();
        let mut mu = 1e-3;
        let mut iterations = 0;
        while iterations < options.max_iterations {
            iterations += 1;
            let jtj = jac.transpose() * &jac;
            let gradient = jac.transpose() * &r;
            let mut damped = jtj.clone();
            for p in 0..n_params {
                damped[(p, p)] += mu * jtj[(p, p)].max(f64::MIN_POSITIVE);
            }
            let Some(step) = damped.cholesky().map(|ch| ch.solve(&(-&gradient))) else {
                mu *= 10.0;
                continue;
            };
            let candidate = &theta + &step;
            let (rc, jc) = residuals(self, options.finish, candidate.as_slice());
            let cc = rc.norm_squared();
            if cc.is_finite() && cc < cost {
                let gain = (cost - cc) / cost;
                theta = candidate;
                (r, jac, cost) = (rc, jc, cc);
                mu = (mu / 3.0).max(1e-15);
                if gain < options.tolerance {
                    break;
                }
            } else {
                mu *= 10.0;
                if mu > 1e12 {
                    break;
                }
            }
        }
        let cost = self.cost(&theta)?;
        let plan = self.policy().plan(&theta)?;
        let last = plan.len() - 1;
        let goal = self.dmp().goal();
        let end_miss = (0..goal.len())
            .map(|i| (plan.position[(last, i)] - goal[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        let end_speed = plan.velocity.row(last).norm();
        Ok(Optimum {
            theta,
            cost,
            end_miss,
            end_speed,
            iterations,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::viapoint::ViaPointConfig;

    fn task(k_u: f64) -> ViaPoint {
        ViaPoint::new(
            ViaPointConfig {
                k_u,
                ..Default::default()
            }
            .check()
            .unwrap(),
        )
        .unwrap()
    }

    #[test]
    fn the_affine_model_reproduces_the_rollout_cost() {
        // The model's ‖r‖² must be the task's cost for an arbitrary θ, or the optimum would
        // be the optimum of something else.
        let t = task(0.5);
        let theta: Params = DVector::from_fn(50, |i, _| 300.0 * ((i as f64 * 0.7).sin() + 0.2));
        let (r, _) = residuals(&t, None, theta.as_slice());
        let real = t.cost(&theta).unwrap().total;
        assert!(
            (r.norm_squared() - real).abs() <= 1e-9 * real,
            "model {} vs rollout {real}",
            r.norm_squared()
        );
    }

    #[test]
    fn the_jacobian_matches_finite_differences() {
        let t = task(0.5);
        let theta = t.theta_1().clone();
        let finish = Some(Finish { weight: 1.0 });
        let (r, jac) = residuals(&t, finish, theta.as_slice());
        for p in [0, 7, 23, 49] {
            let mut moved = theta.clone();
            moved[p] += 1e-4;
            let (r2, _) = residuals(&t, finish, moved.as_slice());
            let numeric = (r2 - &r) / 1e-4;
            let error = (numeric - jac.column(p)).amax();
            assert!(
                error < 1e-3 * jac.column(p).amax().max(1.0),
                "column {p}: {error}"
            );
        }
    }

    #[test]
    fn finds_the_best_known_costs() {
        // The best costs known from long independent optimisation: ≈ 2.0492e6 with
        // K_u = 0.5, ≈ 505.9 with K_u = 0.
        for (k_u, best) in [(0.5, 2.0492e6), (0.0, 505.9)] {
            let t = task(k_u);
            let o = t
                .reference_optimum(t.theta_1(), &OptimumOptions::default())
                .unwrap();
            assert!(
                (o.cost.total - best).abs() < 2e-3 * best,
                "K_u = {k_u}: {} after {} iterations",
                o.cost.total,
                o.iterations
            );
        }
    }

    #[test]
    fn finishing_at_rest_costs_more_without_parameter_cost() {
        let t = task(0.0);
        let free = t
            .reference_optimum(t.theta_1(), &OptimumOptions::default())
            .unwrap();
        let finish = OptimumOptions {
            finish: Some(Finish { weight: 1e8 }),
            ..Default::default()
        };
        let done = t.reference_optimum(t.theta_1(), &finish).unwrap();
        assert!(
            free.end_miss > 0.1,
            "free optimum ends {} rad off",
            free.end_miss
        );
        assert!(done.end_miss < 1e-3 && done.end_speed < 1e-2);
        assert!(done.cost.total > 1.5 * free.cost.total);
        assert!(done.cost.via_point < 1.0);
    }

    #[test]
    fn rejects_bad_starts_and_settings() {
        let t = task(0.5);
        let short = DVector::zeros(3);
        assert!(
            t.reference_optimum(&short, &OptimumOptions::default())
                .is_err()
        );
        let mut nan = t.theta_1().clone();
        nan[4] = f64::NAN;
        let e = t
            .reference_optimum(&nan, &OptimumOptions::default())
            .unwrap_err();
        assert!(
            e.to_string().contains("start theta[4] is not finite"),
            "{e}"
        );
        let bad = OptimumOptions {
            finish: Some(Finish { weight: -1.0 }),
            ..Default::default()
        };
        assert!(t.reference_optimum(t.theta_1(), &bad).is_err());
    }
}
