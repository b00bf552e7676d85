//! A model-based reference optimum of the pendulum's cost: the yardstick learners are
//! measured against, not a learner.
//!
//! The cost C(θ) = Σₖ ‖eₖ(θ)‖ is a sum of Euclidean norms of the tracking errors, convex in
//! the errors but not smooth where one vanishes, and the errors are a nonlinear function
//! of θ through the plant. [`Pendulum::reference_optimum`] minimises it by sequential
//! convex programming with a trust region: at θ it linearises the bob's path along the
//! *plant's* own trajectory, p_p(θ + Δ) ≈ p_p(θ) + J Δ (the simulator's exact Jacobian,
//! forward sensitivities through every RK4 stage), and solves the convex subproblem
//!
//! ```text
//! min Σₖ ‖eₖ − Jₖ Δ‖   subject to ‖Δ‖_M ≤ ρ,   ‖Δ‖_M² = ‖J Δ‖² / s + μ ‖Δ‖²
//! ```
//!
//! as a second-order cone program (clarabel, [`direx_policies::conic_program`]), s the mean
//! diagonal of JᵀJ and μ [`PendulumOptimumOptions::metric`] (`scp_metric`; without it the
//! region is ‖Δ‖ ≤ ρ). The region's norm bounds how far the step moves the linearised
//! path, what decides whether the linearisation holds: the overlapping kernel weights move
//! the path by amounts that differ by five orders of magnitude per unit of θ, so a ball in
//! θ is either too small along the directions that matter or too large along the others.
//! A step is taken when the simulated cost falls by at least a tenth of the predicted fall;
//! ρ grows after good predictions and shrinks after poor ones. It stops when the subproblem
//! predicts a fall below the tolerance (a stationary point of C up to J's accuracy) or ρ
//! collapses. It uses the simulated plant itself, which no learner on a real robot has, and
//! finds a local optimum from its start (θ₁ by default). The trust-region ILC runs the same
//! program ([`Pendulum::scp`]) on the nominal model between trials.

use super::sim::Dynamics;
use super::{Pendulum, gram, ltv};
use direx_core::Params;
use direx_policies::PolicyError;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// Settings of [`Pendulum::reference_optimum`] (and of the model steps of the trust-region
/// ILC, which run the same method on the nominal model).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PendulumOptimumOptions {
    /// Upper bound on subproblems solved (steps accepted or not).
    pub max_iterations: usize,
    /// Stop when the subproblem predicts a fall of less than this fraction of the cost.
    pub tolerance: f64,
    /// The first trust radius, in the region's norm (see `metric`).
    pub initial_radius: f64,
    /// The trust region's norm: with μ, ‖Δ‖² = ‖JΔ‖² / s + μ ‖Δ‖² (s the mean diagonal of
    /// JᵀJ), which bounds how far the step moves the linearised bob path, the thing whose
    /// size decides whether the linearisation still holds, rather than θ itself, whose
    /// kernel weights overlap and move the path by very different amounts per unit;
    /// `None` bounds ‖Δθ‖.
    pub metric: Option<f64>,
}

impl Default for PendulumOptimumOptions {
    /// 3000 subproblems, tolerance 1e-9, first radius 0.01, μ = 1e-3.
    fn default() -> Self {
        Self {
            max_iterations: 3000,
            tolerance: 1e-9,
            initial_radius: 0.01,
            metric: Some(1e-3),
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

/// What a sequential convex program minimises Σₖ ‖eₖ(θ)‖ of: the error of `dynamics`
/// (rod length `l`) simulated for θ's command, plus `bias` (the measured error minus the
/// model's at the trial the program starts from: a zeroth-order correction of the model
/// by the measurement), with every iterate within `anchor`'s radius of its centre.
pub(crate) struct Scp<'a> {
    pub(crate) dynamics: &'a Dynamics,
    pub(crate) l: f64,
    pub(crate) bias: Option<&'a DMatrix<f64>>,
    pub(crate) anchor: Option<(&'a Params, f64)>,
    /// (M, θ_b): adds M (θ − θ_b) to the error (x-rows then y-rows, as J), a first-order
    /// correction that gives the corrected error the slope −(J − M) at every θ.
    pub(crate) tilt: Option<(&'a DMatrix<f64>, &'a Params)>,
}

impl<'a> Scp<'a> {
    /// The uncorrected, unanchored problem on `dynamics` with rod length `l`.
    pub(crate) fn new(dynamics: &'a Dynamics, l: f64) -> Self {
        Self {
            dynamics,
            l,
            bias: None,
            anchor: None,
            tilt: None,
        }
    }
}

/// Where [`Pendulum::scp`] ended.
pub(crate) struct ScpEnd {
    pub(crate) theta: Params,
    /// Σₖ ‖eₖ‖ at `theta` (with the bias).
    pub(crate) cost: f64,
    pub(crate) last_predicted_fall: f64,
    pub(crate) iterations: usize,
    /// The trust radius it ended with.
    pub(crate) radius: f64,
}

/// Σₖ ‖eₖ‖ over the rows of an n × 2 error.
pub(crate) fn sum_of_norms(error: &DMatrix<f64>) -> f64 {
    error.row_iter().map(|r| r.norm()).sum()
}

impl Pendulum {
    /// Minimises the pendulum's cost on the simulated plant from `start` (see the module
    /// documentation for the method and what it guarantees).
    pub fn reference_optimum(
        &self,
        start: &Params,
        options: &PendulumOptimumOptions,
    ) -> direx_core::Result<PendulumOptimum> {
        let k = self.config().kernels;
        direx_core::validate::same_len("pendulum optimum: start θ", 2 * k, start.len())?;
        direx_core::validate::finite("pendulum optimum: start θ", start.as_slice())?;
        let problem = Scp::new(&self.dynamics, self.config().plant.l);
        let end = self.scp(&problem, start, options)?;
        let outcome = self.outcome(&self.policy().command(&end.theta))?;
        let part = |name: &str| outcome.part(name).unwrap_or(f64::NAN);
        Ok(PendulumOptimum {
            total: outcome.total(),
            square: part("square"),
            hold: part("hold"),
            max_error: part("max_error"),
            theta: end.theta,
            last_predicted_fall: end.last_predicted_fall,
            iterations: end.iterations,
        })
    }

    /// The error e = p_d − p_p (+ the bias) of `problem`'s dynamics for θ, or `None` when
    /// the simulated path is not finite.
    pub(crate) fn modelled_error(&self, problem: &Scp<'_>, theta: &Params) -> Option<DMatrix<f64>> {
        let c = self.config();
        let r = super::sim::simulate(
            problem.dynamics,
            &self.policy().command(theta),
            c.sample_dt / c.steps_per_sample as f64,
            c.steps_per_sample,
        );
        let mut error = DMatrix::from_fn(c.samples, 2, |k, a| self.desired()[k][a] - r.bob[k][a]);
        if let Some(bias) = problem.bias {
            error += bias;
        }
        if let Some((m, centre)) = problem.tilt {
            let d = m * (theta - centre);
            let n = c.samples;
            for k in 0..n {
                error[(k, 0)] += d[k];
                error[(k, 1)] += d[n + k];
            }
        }
        error.iter().all(|v| v.is_finite()).then_some(error)
    }

    /// Sequential convex programming on `problem` from `start`: at θ the bob's path is
    /// linearised along the simulated trajectory with the simulator's exact Jacobian J, the
    /// convex subproblem min Σₖ ‖eₖ − Jₖ Δ‖ within the trust region (and the anchor's
    /// ball) is solved, and the step is taken when the simulated cost falls by at least a
    /// tenth of the predicted fall. The radius doubles after a step that delivered ¾ of
    /// its prediction at the region's edge, and shrinks to a quarter of the step after one
    /// that delivered less than ¼ (a path that is not finite counts as that). It stops
    /// after `max_iterations` subproblems, when the predicted fall relative to the cost is
    /// at most `tolerance`, when the radius collapses, or when a later subproblem cannot be
    /// solved (the first one's failure is the error).
    pub(crate) fn scp(
        &self,
        problem: &Scp<'_>,
        start: &Params,
        options: &PendulumOptimumOptions,
    ) -> direx_core::Result<ScpEnd> {
        direx_core::validate::positive("initial_radius", options.initial_radius)?;
        direx_core::validate::non_negative("tolerance", options.tolerance)?;
        if let Some(mu) = options.metric {
            direx_core::validate::positive("metric", mu)?;
        }
        let c = self.config();
        let h = c.sample_dt / c.steps_per_sample as f64;
        let mut theta = start.clone();
        let mut error =
            self.modelled_error(problem, &theta)
                .ok_or(crate::error::TaskError::NotFinite {
                    what: "the simulated bob path at the optimisation's start",
                    value: f64::NAN,
                })?;
        let mut cost = sum_of_norms(&error);
        let mut radius = options.initial_radius;
        let mut predicted_fall = f64::INFINITY;
        let mut iterations = 0;
        while iterations < options.max_iterations {
            iterations += 1;
            let (mut jac, _) = ltv::simulator_jacobian(
                problem.dynamics,
                problem.l,
                &self.policy().command(&theta),
                self.policy().basis_matrix(),
                h,
                c.steps_per_sample,
            );
            if let Some((m, _)) = problem.tilt {
                jac -= m;
            }
            let metric = options
                .metric
                .map(|mu| metric_factor(&jac, mu))
                .transpose()?;
            let offset = problem.anchor.map(|(centre, r)| (&theta - centre, r));
            let region = Region {
                radius,
                metric: metric.as_ref(),
                anchor: offset.as_ref().map(|(d, r)| (d, *r)),
            };
            let (step, model_cost) = match subproblem(&jac, &error, &region) {
                Ok(solved) => solved,
                // A program that fails after steps were taken ends the run where it is
                // (what it found is kept); at the start it is the caller's error.
                Err(_) if iterations > 1 => break,
                Err(e) => return Err(e),
            };
            predicted_fall = (cost - model_cost) / cost;
            // Also the end when the cost is 0 (a NaN fall).
            if predicted_fall.is_nan() || predicted_fall <= options.tolerance {
                break;
            }
            let length = metric.as_ref().map_or(step.norm(), |m| (m * &step).norm());
            let candidate = &theta + &step;
            match self.modelled_error(problem, &candidate) {
                Some(tried) => {
                    let tried_cost = sum_of_norms(&tried);
                    let ratio = (cost - tried_cost) / (cost - model_cost);
                    if ratio > 0.75 && length > 0.9 * radius {
                        radius *= 2.0;
                    } else if ratio < 0.25 {
                        radius = 0.25 * length;
                    }
                    if ratio > 0.1 {
                        theta = candidate;
                        cost = tried_cost;
                        error = tried;
                    }
                }
                None => radius = 0.25 * length,
            }
            if radius < 1e-14 {
                break;
            }
        }
        Ok(ScpEnd {
            theta,
            cost,
            last_predicted_fall: predicted_fall,
            iterations,
            radius,
        })
    }
}

/// The region's norm as a matrix R, ‖Δ‖ = ‖R Δ‖: RᵀR = JᵀJ / s + μ I with s the mean
/// diagonal of JᵀJ (the transposed Cholesky factor).
fn metric_factor(jac: &DMatrix<f64>, mu: f64) -> direx_core::Result<DMatrix<f64>> {
    let mut m = gram(jac);
    let s = m.diagonal().mean();
    if !(s > 0.0 && s.is_finite()) {
        return Err(
            crate::error::TaskError::Singular("the trust region's metric (J is zero)").into(),
        );
    }
    m /= s;
    for i in 0..m.nrows() {
        m[(i, i)] += mu;
    }
    let l = nalgebra::Cholesky::new(m)
        .ok_or(crate::error::TaskError::Singular(
            "the trust region's metric",
        ))?
        .l();
    Ok(l.transpose())
}

/// A trust region: ‖Δ‖ ≤ `radius` in the norm ‖R Δ‖ (`metric` R, or the Euclidean norm),
/// and, with an anchor (d, r), ‖d + Δ‖ ≤ r (the iterate's offset d from a centre it must
/// stay near).
pub(crate) struct Region<'a> {
    pub(crate) radius: f64,
    pub(crate) metric: Option<&'a DMatrix<f64>>,
    pub(crate) anchor: Option<(&'a Params, f64)>,
}

impl Region<'_> {
    /// The Euclidean ball ‖Δ‖ ≤ `radius`.
    pub(crate) fn ball(radius: f64) -> Region<'static> {
        Region {
            radius,
            metric: None,
            anchor: None,
        }
    }
}

/// The trust-region subproblem min Σₖ ‖eₖ − Jₖ Δ‖ s.t. Δ in the region as a second-order
/// cone program in x = (Δ, t): minimise Σ tₖ with ‖eₖ − Jₖ Δ‖ ≤ tₖ. `jac` is 2n × p
/// (x-rows then y-rows), `error` n × 2. Returns Δ and the subproblem's optimal value. An
/// interior-point solve that stalls short of its tolerance (clarabel's `AlmostSolved`,
/// which badly scaled radii provoke) is retried with a trust radius half as large, up to
/// 20 times; a radius of 0 is the zero step.
pub(crate) fn subproblem(
    jac: &DMatrix<f64>,
    error: &DMatrix<f64>,
    region: &Region<'_>,
) -> direx_core::Result<(Params, f64)> {
    let now = sum_of_norms(error);
    if region.radius <= 0.0 {
        return Ok((Params::zeros(jac.ncols()), now));
    }
    let mut radius = region.radius;
    let mut tries = 0;
    loop {
        let attempt = Region { radius, ..*region };
        match cone_program(jac, error, &attempt) {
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
    region: &Region<'_>,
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
    // ‖R Δ‖ ≤ ρ: each row of R Δ is b − aᵀx with a = −R's row.
    let mut trust = vec![(vec![0.0; vars], region.radius)];
    match region.metric {
        Some(r) => trust.extend((0..p).map(|i| {
            let mut a = vec![0.0; vars];
            for (j, v) in a.iter_mut().take(p).enumerate() {
                *v = -r[(i, j)];
            }
            (a, 0.0)
        })),
        None => trust.extend((0..p).map(|i| (unit(i, -1.0), 0.0))),
    }
    cones.push(trust);
    if let Some((offset, r)) = region.anchor {
        let mut ball = vec![(vec![0.0; vars], r)];
        ball.extend((0..p).map(|i| (unit(i, -1.0), offset[i])));
        cones.push(ball);
    }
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
        let (delta, value) = subproblem(&jac, &error, &Region::ball(10.0)).unwrap();
        // Rows 0–1 are the x-samples, 2–3 the y-samples.
        let want = [0.3, 0.0, -0.4, 0.5];
        for i in 0..4 {
            assert!((delta[i] - want[i]).abs() < 1e-6, "{delta}");
        }
        assert!(value.abs() < 1e-6, "{value}");
        let (small, value) = subproblem(&jac, &error, &Region::ball(0.1)).unwrap();
        assert!((small.norm() - 0.1).abs() < 1e-7, "{small}");
        // Both samples' errors are 0.5 long; moving d₁ along the first and d₂ along the
        // second lowers the sum by d₁ + d₂ with d₁² + d₂² ≤ ρ²: at most ρ√2, split evenly.
        assert!((value - (1.0 - 0.1 * 2f64.sqrt())).abs() < 1e-6, "{value}");
        assert!((small[0] / 0.3 - small[3] / 0.5).abs() < 1e-5, "{small}");
        let (zero, value) = subproblem(&jac, &error, &Region::ball(0.0)).unwrap();
        assert_eq!(zero, Params::zeros(4));
        assert!((value - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_region_bounds_the_step_in_its_norm_and_the_anchor_its_offset() {
        // Two samples, J = diag(1, 10, 1, 10): the metric weighs the second sample's
        // parameters 10 × more, so the step moves them less than a ball would.
        let jac = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 10.0, 1.0, 10.0]));
        let error = DMatrix::from_row_slice(2, 2, &[0.3, -0.4, 0.5, 0.2]);
        let r = metric_factor(&jac, 1e-3).unwrap();
        let gram = r.transpose() * &r;
        let s = (1.0 + 100.0) / 2.0;
        for i in 0..4 {
            let want = jac[(i, i)] * jac[(i, i)] / s + 1e-3;
            assert!((gram[(i, i)] - want).abs() < 1e-12, "{gram}");
        }
        let region = Region {
            radius: 0.05,
            metric: Some(&r),
            anchor: None,
        };
        let (step, value) = subproblem(&jac, &error, &region).unwrap();
        assert!((&r * &step).norm() <= 0.05 * (1.0 + 1e-6), "{step}");
        assert!(value < sum_of_norms(&error));
        // An anchor 0.02 from a centre the iterate is already 0.015 from (along the first
        // parameter) leaves at most 0.035 along it and bounds the whole offset.
        let offset = Params::from_column_slice(&[0.015, 0.0, 0.0, 0.0]);
        let anchored = Region {
            radius: 10.0,
            metric: None,
            anchor: Some((&offset, 0.02)),
        };
        let (step, _) = subproblem(&jac, &error, &anchored).unwrap();
        assert!((&offset + &step).norm() <= 0.02 * (1.0 + 1e-6), "{step}");
        assert!(step.norm() > 0.0);
    }

    #[test]
    fn the_theta_ball_is_still_reachable_and_scored_as_printed() {
        let task = small();
        let options = PendulumOptimumOptions {
            max_iterations: 20,
            metric: None,
            ..PendulumOptimumOptions::default()
        };
        let o = task.reference_optimum(task.theta_1(), &options).unwrap();
        let scored = task.outcome(&task.policy().command(&o.theta)).unwrap();
        assert_eq!(o.total, scored.total());
        let metric = task
            .reference_optimum(
                task.theta_1(),
                &PendulumOptimumOptions {
                    metric: Some(1e-3),
                    ..options
                },
            )
            .unwrap();
        assert_ne!(o.theta, metric.theta, "the region's norm changes the path");
        let bad = PendulumOptimumOptions {
            metric: Some(0.0),
            ..options
        };
        let err = task.reference_optimum(task.theta_1(), &bad).unwrap_err();
        assert!(err.to_string().contains("metric"), "{err}");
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
