//! A model-based reference optimum of the pendulum's cost: the yardstick learners are
//! measured against, not a learner.
//!
//! The cost C(θ) = Σₖ ‖eₖ(θ)‖ is a sum of Euclidean norms of the tracking errors, convex in
//! the errors but not smooth where one vanishes, and the errors are a nonlinear function
//! of θ through the plant. [`Pendulum::reference_optimum`] minimises it by sequential
//! convex programming with a trust region: at θ it linearises the bob's path along the
//! *plant's* own trajectory, p_p(θ + Δ) ≈ p_p(θ) + J Δ (the time-varying linearisation the
//! norm-optimal ILC uses, here with the simulated plant's parameters, so J is the exact
//! Jacobian up to the integration of the linearised dynamics over each sample interval),
//! and solves the convex subproblem
//!
//! ```text
//! min Σₖ ‖eₖ − Jₖ Δ‖   subject to ‖Δ‖ ≤ ρ
//! ```
//!
//! as a second-order cone program (clarabel, [`direx_policies::conic_program`]). A step is
//! taken when the simulated cost falls by at least a tenth of the predicted fall; ρ grows
//! after good predictions and shrinks after poor ones. It stops when the subproblem
//! predicts a fall below the tolerance (a stationary point of C up to J's accuracy) or ρ
//! collapses. It uses the simulated plant itself, which no learner on a real robot has, and
//! finds a local optimum from its start (θ₁ by default).

use super::{Pendulum, ltv};
use direx_core::Params;
use direx_policies::PolicyError;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// Settings of [`Pendulum::reference_optimum`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PendulumOptimumOptions {
    /// Upper bound on subproblems solved (steps accepted or not).
    pub max_iterations: usize,
    /// Stop when the subproblem predicts a fall of less than this fraction of the cost.
    pub tolerance: f64,
    /// The first trust radius on ‖Δθ‖.
    pub initial_radius: f64,
}

impl Default for PendulumOptimumOptions {
    /// 3000 subproblems, tolerance 1e-9, first radius 0.01.
    fn default() -> Self {
        Self {
            max_iterations: 3000,
            tolerance: 1e-9,
            initial_radius: 0.01,
        }
    }
}

/// What [`Pendulum::reference_optimum`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PendulumOptimum {
    /// The minimiser.
    pub theta: Params,
    /// Its cost Σₖ ‖eₖ‖ on the simulated plant.
    pub total: f64,
    /// The cost's `square` part (t < 2 s).
    pub square: f64,
    /// The cost's `hold` part (t ≥ 2 s).
    pub hold: f64,
    /// The largest ‖eₖ‖, m.
    pub max_error: f64,
    /// The subproblem's last predicted fall relative to the cost (below the tolerance when
    /// it converged).
    pub last_predicted_fall: f64,
    /// Subproblems solved.
    pub iterations: usize,
}

impl Pendulum {
    /// Minimises the pendulum's cost on the simulated plant from `start` (see the module
    /// documentation for the method and what it guarantees).
    pub fn reference_optimum(
        &self,
        start: &Params,
        options: &PendulumOptimumOptions,
    ) -> direx_core::Result<PendulumOptimum> {
        let c = self.config();
        let k = c.kernels;
        direx_core::validate::same_len("pendulum optimum: start θ", 2 * k, start.len())?;
        direx_core::validate::finite("pendulum optimum: start θ", start.as_slice())?;
        direx_core::validate::positive("initial_radius", options.initial_radius)?;
        direx_core::validate::non_negative("tolerance", options.tolerance)?;
        let h = c.sample_dt / c.steps_per_sample as f64;
        let mut theta = start.clone();
        let mut outcome = self.outcome(&self.policy().command(&theta))?;
        let mut cost = outcome.total();
        let mut radius = options.initial_radius;
        let mut predicted_fall = f64::INFINITY;
        let mut iterations = 0;
        while iterations < options.max_iterations {
            iterations += 1;
            let (jac, _) = ltv::simulator_jacobian(
                &self.dynamics,
                c.plant.l,
                &self.policy().command(&theta),
                self.policy().basis_matrix(),
                h,
                c.steps_per_sample,
            );
            let error = &outcome.signals[direx_core::signal::ILC_ERROR].values;
            let (step, model_cost) = subproblem(&jac, error, radius)?;
            predicted_fall = (cost - model_cost) / cost;
            if predicted_fall <= options.tolerance {
                break;
            }
            let candidate = &theta + &step;
            let tried = self.outcome(&self.policy().command(&candidate))?;
            let ratio = (cost - tried.total()) / (cost - model_cost);
            let length = step.norm();
            if ratio > 0.75 && length > 0.9 * radius {
                radius *= 2.0;
            } else if ratio < 0.25 {
                radius = 0.25 * length;
            }
            if ratio > 0.1 {
                theta = candidate;
                cost = tried.total();
                outcome = tried;
            }
            if radius < 1e-14 {
                break;
            }
        }
        let part = |name: &str| outcome.part(name).unwrap_or(f64::NAN);
        Ok(PendulumOptimum {
            total: cost,
            square: part("square"),
            hold: part("hold"),
            max_error: part("max_error"),
            theta,
            last_predicted_fall: predicted_fall,
            iterations,
        })
    }
}

/// The trust-region subproblem min Σₖ ‖eₖ − Jₖ Δ‖ s.t. ‖Δ‖ ≤ ρ as a second-order cone
/// program in x = (Δ, t): minimise Σ tₖ with ‖eₖ − Jₖ Δ‖ ≤ tₖ. `jac` is 2n × p (x-rows then
/// y-rows), `error` n × 2. Returns Δ and the subproblem's optimal value. An interior-point
/// solve that stalls short of its tolerance (clarabel's `AlmostSolved`, which badly scaled
/// radii provoke) is retried in a region half as large, up to 20 times; a radius of 0 is
/// the zero step.
pub(crate) fn subproblem(
    jac: &DMatrix<f64>,
    error: &DMatrix<f64>,
    radius: f64,
) -> direx_core::Result<(Params, f64)> {
    let now = error.row_iter().map(|r| r.norm()).sum();
    if radius <= 0.0 {
        return Ok((Params::zeros(jac.ncols()), now));
    }
    let mut radius = radius;
    let mut tries = 0;
    loop {
        match cone_program(jac, error, radius) {
            Err(PolicyError::ProgramFailed { .. }) if tries < 20 => {
                tries += 1;
                radius *= 0.5;
            }
            other => return Ok(other.map_err(crate::error::policy("the pendulum's cone program"))?),
        }
    }
}

/// [`subproblem`]'s program, solved once.
fn cone_program(
    jac: &DMatrix<f64>,
    error: &DMatrix<f64>,
    radius: f64,
) -> Result<(Params, f64), PolicyError> {
    let (n, p) = (error.nrows(), jac.ncols());
    let vars = p + n;
    let mut q = vec![0.0; vars];
    q[p..].fill(1.0);
    let unit = |i: usize, v: f64| {
        let mut a = vec![0.0; vars];
        a[i] = v;
        a
    };
    let mut cones = Vec::with_capacity(n + 1);
    for s in 0..n {
        // tₖ ≥ ‖(eₖ − Jₖ Δ)‖: the bound's row is b − aᵀx = tₖ, the others eₖ,axis − Jₖ,axis Δ.
        let mut rows = vec![(unit(p + s, -1.0), 0.0)];
        for axis in 0..2 {
            let mut a = vec![0.0; vars];
            for (j, v) in a.iter_mut().take(p).enumerate() {
                *v = jac[(axis * n + s, j)];
            }
            rows.push((a, error[(s, axis)]));
        }
        cones.push(rows);
    }
    let mut trust = vec![(vec![0.0; vars], radius)];
    trust.extend((0..p).map(|i| (unit(i, -1.0), 0.0)));
    cones.push(trust);
    let x = direx_policies::conic_program(&[], &q, &[], &[], &cones, 1e-8)?;
    let value = x[p..].iter().sum();
    Ok((Params::from_column_slice(&x[..p]), value))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pendulum::PendulumConfig;

    fn small() -> Pendulum {
        let config = PendulumConfig {
            samples: 120,
            kernels: 10,
            ..PendulumConfig::default()
        };
        Pendulum::new(config.check().unwrap()).unwrap()
    }

    #[test]
    fn the_optimum_is_scored_as_printed_and_far_below_theta_1() {
        let task = small();
        let options = PendulumOptimumOptions {
            max_iterations: 40,
            ..PendulumOptimumOptions::default()
        };
        let start = task.theta_1().clone();
        let o = task.reference_optimum(&start, &options).unwrap();
        let scored = task.outcome(&task.policy().command(&o.theta)).unwrap();
        assert_eq!(o.total, scored.total());
        assert_eq!(o.square + o.hold, o.total);
        assert_eq!(Some(o.max_error), scored.part("max_error"));
        let first = task
            .outcome(&task.policy().command(&start))
            .unwrap()
            .total();
        assert!(o.total < 0.5 * first, "{} from {first}", o.total);
        // More iterations never end higher: steps are taken only when the cost falls.
        let longer = task
            .reference_optimum(
                &start,
                &PendulumOptimumOptions {
                    max_iterations: 80,
                    ..options
                },
            )
            .unwrap();
        assert!(longer.total <= o.total, "{} vs {}", longer.total, o.total);
        assert!(o.iterations <= 40 && longer.iterations <= 80);
    }

    #[test]
    fn the_subproblem_is_the_least_sum_of_norms_within_the_region() {
        // J = I on 2 samples: min ‖e₁ − Δ₁‖ + ‖e₂ − Δ₂‖ over the samples' (x, y) steps;
        // with the region large the step cancels the error, small, it moves along each.
        let jac = DMatrix::<f64>::identity(4, 4);
        let error = DMatrix::from_row_slice(2, 2, &[0.3, -0.4, 0.0, 0.5]);
        let (delta, value) = subproblem(&jac, &error, 10.0).unwrap();
        // Rows 0–1 are the x-samples, 2–3 the y-samples.
        let want = [0.3, 0.0, -0.4, 0.5];
        for i in 0..4 {
            assert!((delta[i] - want[i]).abs() < 1e-6, "{delta}");
        }
        assert!(value.abs() < 1e-6, "{value}");
        let (small, value) = subproblem(&jac, &error, 0.1).unwrap();
        assert!((small.norm() - 0.1).abs() < 1e-7, "{small}");
        // Both samples' errors are 0.5 long; moving d₁ along the first and d₂ along the
        // second lowers the sum by d₁ + d₂ with d₁² + d₂² ≤ ρ²: at most ρ√2, split evenly.
        assert!((value - (1.0 - 0.1 * 2f64.sqrt())).abs() < 1e-6, "{value}");
        assert!((small[0] / 0.3 - small[3] / 0.5).abs() < 1e-5, "{small}");
        let (zero, value) = subproblem(&jac, &error, 0.0).unwrap();
        assert_eq!(zero, Params::zeros(4));
        assert!((value - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_starts_and_settings_are_refused_by_name() {
        let task = small();
        let options = PendulumOptimumOptions::default();
        let short = task
            .reference_optimum(&Params::zeros(3), &options)
            .unwrap_err();
        assert!(short.to_string().contains("start θ"), "{short}");
        let mut nan = task.theta_1().clone();
        nan[4] = f64::NAN;
        let err = task.reference_optimum(&nan, &options).unwrap_err();
        assert!(err.to_string().contains("start θ"), "{err}");
        let zero = PendulumOptimumOptions {
            initial_radius: 0.0,
            ..options
        };
        let err = task.reference_optimum(task.theta_1(), &zero).unwrap_err();
        assert!(err.to_string().contains("initial_radius"), "{err}");
    }
}
