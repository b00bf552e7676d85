//! Fitting DMP weights by least squares, eq. (8), directly (faer) or as a QP (clarabel).

use crate::basis::Kernels;
use crate::dmp::{Dmp, Gains};
use crate::error::{PolicyError, Result, finite, same};
use crate::lsq::{Constraints, constrained_least_squares, least_squares};
use direx_core::Plan;
use nalgebra::{DMatrix, DVector};

/// A demonstration {y(k), ẏ(k), ÿ(k), t(k)} (eq. 1): rows are samples, columns DOFs.
#[derive(Debug, Clone, PartialEq)]
pub struct Demo {
    t: Vec<f64>,
    y: DMatrix<f64>,
    yd: DMatrix<f64>,
    ydd: DMatrix<f64>,
}

/// Checks sample times: finite, strictly increasing, at least two (one sample spans no
/// time: [`PolicyError::ZeroDuration`]).
pub fn check_time(t: &[f64]) -> Result<()> {
    finite("t", t)?;
    match t.len() {
        0 => {
            return Err(PolicyError::TooFewSamples {
                samples: 0,
                kernels: 2,
            });
        }
        1 => return Err(PolicyError::ZeroDuration),
        _ => {}
    }
    if let Some(i) = (1..t.len()).find(|&i| t[i] <= t[i - 1]) {
        return Err(PolicyError::NonIncreasingTime {
            index: i,
            previous: t[i - 1],
            value: t[i],
        });
    }
    Ok(())
}

fn finite_matrix(what: &'static str, m: &DMatrix<f64>) -> Result<()> {
    // Report a row-major index so it reads as (sample, DOF).
    match m.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(PolicyError::Invalid(direx_core::Invalid::NotFinite {
            what,
            index: (i % m.nrows()) * m.ncols() + i / m.nrows(),
            value: m[i],
        })),
    }
}

/// Derivative of each column of `y` with respect to (possibly non-uniform) `t`.
///
/// Second-order finite differences: the three-point formula for unequal spacing at interior
/// samples, and the one-sided three-point formulas at both ends (like NumPy's
/// `gradient(..., edge_order=2)`); with two samples, the plain difference.
pub fn derivative(t: &[f64], y: &DMatrix<f64>) -> DMatrix<f64> {
    let n = t.len();
    let mut d = DMatrix::zeros(n, y.ncols());
    if n < 2 {
        return d;
    }
    for c in 0..y.ncols() {
        if n == 2 {
            let s = (y[(1, c)] - y[(0, c)]) / (t[1] - t[0]);
            d[(0, c)] = s;
            d[(1, c)] = s;
            continue;
        }
        for i in 1..n - 1 {
            let (h0, h1) = (t[i] - t[i - 1], t[i + 1] - t[i]);
            d[(i, c)] = -h1 / (h0 * (h0 + h1)) * y[(i - 1, c)]
                + (h1 - h0) / (h0 * h1) * y[(i, c)]
                + h0 / (h1 * (h0 + h1)) * y[(i + 1, c)];
        }
        let (h0, h1) = (t[1] - t[0], t[2] - t[1]);
        d[(0, c)] = -(2.0 * h0 + h1) / (h0 * (h0 + h1)) * y[(0, c)]
            + (h0 + h1) / (h0 * h1) * y[(1, c)]
            - h0 / (h1 * (h0 + h1)) * y[(2, c)];
        let (h0, h1) = (t[n - 2] - t[n - 3], t[n - 1] - t[n - 2]);
        d[(n - 1, c)] = h1 / (h0 * (h0 + h1)) * y[(n - 3, c)]
            - (h0 + h1) / (h0 * h1) * y[(n - 2, c)]
            + (2.0 * h1 + h0) / (h1 * (h0 + h1)) * y[(n - 1, c)];
    }
    d
}

impl Demo {
    /// A demonstration with positions only; ẏ and ÿ come from [`derivative`] applied once
    /// and twice.
    pub fn from_positions(t: Vec<f64>, y: DMatrix<f64>) -> Result<Self> {
        check_time(&t)?;
        same("demo rows", t.len(), y.nrows())?;
        finite_matrix("demo.y", &y)?;
        let yd = derivative(&t, &y);
        let ydd = derivative(&t, &yd);
        Self::new(t, y, yd, ydd)
    }

    /// A demonstration with measured positions, velocities and accelerations.
    pub fn new(t: Vec<f64>, y: DMatrix<f64>, yd: DMatrix<f64>, ydd: DMatrix<f64>) -> Result<Self> {
        check_time(&t)?;
        if y.ncols() == 0 {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "dof",
                requirement: ">= 1",
                value: 0.0,
            }));
        }
        for (what, m) in [("demo.y", &y), ("demo.yd", &yd), ("demo.ydd", &ydd)] {
            same(what, t.len(), m.nrows())?;
            same("demo columns (DOF)", y.ncols(), m.ncols())?;
            finite_matrix(what, m)?;
        }
        Ok(Self { t, y, yd, ydd })
    }

    /// A demonstration from a rollout (its t, y, ẏ, ÿ).
    pub fn from_plan(plan: &Plan) -> Result<Self> {
        Self::new(
            plan.time.clone(),
            plan.position.clone(),
            plan.velocity.clone(),
            plan.acceleration.clone(),
        )
    }

    /// Sample times.
    pub fn time(&self) -> &[f64] {
        &self.t
    }

    /// Positions, samples × DOF.
    pub fn positions(&self) -> &DMatrix<f64> {
        &self.y
    }

    /// Velocities, samples × DOF: the ones given, or the finite differences
    /// [`Demo::from_positions`] computed.
    pub fn velocities(&self) -> &DMatrix<f64> {
        &self.yd
    }

    /// Accelerations, samples × DOF (given or differenced, as the velocities).
    pub fn accelerations(&self) -> &DMatrix<f64> {
        &self.ydd
    }

    /// Number of DOFs.
    pub fn dof(&self) -> usize {
        self.y.ncols()
    }
}

/// Which least-squares path a fit takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Solver {
    /// faer's column-pivoted QR without constraints, clarabel with them.
    #[default]
    Auto,
    /// Always the direct faer path (constraints must be empty).
    Direct,
    /// Always the clarabel QP.
    Qp,
}

/// Which phase x(t_k) the regression of eq. (8) uses.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum PhaseModel {
    /// x(t) = exp(−α_x t/τ), the exact solution of eq. (6), as the paper writes eq. (8).
    #[default]
    Analytic,
    /// The phase explicit Euler produces at step `dt`, x(t) = (1 − α_x dt/τ)^(t/dt), i.e.
    /// the phase the rollout will actually have, so fit and rollout agree sample by sample.
    Euler {
        /// The integration step the DMP will be rolled out with, s.
        dt: f64,
    },
}

impl PhaseModel {
    fn at(self, t: f64, tau: f64, alpha_x: f64) -> Result<f64> {
        match self {
            PhaseModel::Analytic => Ok((-alpha_x * t / tau).exp()),
            PhaseModel::Euler { dt } => {
                let factor = 1.0 - alpha_x * dt / tau;
                if !(dt.is_finite() && dt > 0.0 && factor > 0.0) {
                    return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                        name: "dt",
                        requirement: "finite, > 0 and < tau/alpha_x",
                        value: dt,
                    }));
                }
                Ok(factor.powf(t / dt))
            }
        }
    }
}

/// Settings of a fit: gains, kernels, optional constraints and the solver path.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// The DMP gains.
    pub gains: Gains,
    /// The kernels Ψ_i.
    pub kernels: Kernels,
    /// Constraints on each DOF's weights.
    pub constraints: Constraints,
    /// Solver path.
    pub solver: Solver,
    /// The phase model of the regression.
    pub phase: PhaseModel,
}

impl FitOptions {
    /// Default gains and `n` kernels placed by [`Kernels::spaced`].
    pub fn with_kernels(n: usize) -> Result<Self> {
        let gains = Gains::default();
        Ok(Self {
            kernels: Kernels::spaced(n, gains.alpha_x)?,
            gains,
            constraints: Constraints::none(),
            solver: Solver::Auto,
            phase: PhaseModel::Analytic,
        })
    }
}

/// Fits a DMP to `demo` by eq. (8): τ = t_T − t_1, g = y(T), y₀ = y(1), phase
/// x(t_k) = exp(−α_x (t_k − t_1)/τ) (or the Euler phase, see [`PhaseModel`]), and per DOF the
/// weights minimising
/// Σ_k (τ²ÿ_k + α_z τ ẏ_k − α_z β_z (g − y_k) − f(x_k))².
pub fn fit(demo: &Demo, options: &FitOptions) -> Result<Dmp> {
    let t0 = demo.t[0];
    let tau = demo.t[demo.t.len() - 1] - t0;
    if !tau.is_finite() {
        return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "demonstration duration",
            requirement: "finite",
            value: tau,
        }));
    }
    if tau <= 0.0 {
        return Err(PolicyError::ZeroDuration);
    }
    let last = demo.y.nrows() - 1;
    let start = DVector::from_iterator(demo.dof(), demo.y.row(0).iter().copied());
    let goal = DVector::from_iterator(demo.dof(), demo.y.row(last).iter().copied());
    let mut dmp = Dmp::zero(tau, options.gains, options.kernels.clone(), start, goal)?;
    let t: Vec<f64> = demo.t.iter().map(|t| t - t0).collect();
    let theta = weights_for(&dmp, &t, &demo.y, &demo.yd, &demo.ydd, options)?;
    dmp.set_theta(&theta)?;
    Ok(dmp)
}

/// Least-squares weights of eq. (8) for `dmp`'s τ, g, gains and kernels, for a trajectory
/// sampled at times `t` measured from the DMP's start.
pub(crate) fn weights_for(
    dmp: &Dmp,
    t: &[f64],
    y: &DMatrix<f64>,
    yd: &DMatrix<f64>,
    ydd: &DMatrix<f64>,
    options: &FitOptions,
) -> Result<Vec<f64>> {
    let (n, d, k) = (t.len(), dmp.dof(), dmp.n_kernels());
    same("trajectory columns (DOF)", d, y.ncols())?;
    check_fit_size(n, k, d)?;
    let Gains {
        alpha_z, beta_z, ..
    } = dmp.gains;
    let tau = dmp.tau;
    let mut f = vec![0.0; n * d];
    for i in 0..n {
        for j in 0..d {
            f[i * d + j] = tau * tau * ydd[(i, j)] + alpha_z * tau * yd[(i, j)]
                - alpha_z * beta_z * (dmp.goal[j] - y[(i, j)]);
        }
    }
    solve_forcing(dmp, t, &f, d, options)
}

/// A fit of `n` samples on `k` kernels per DOF for `d` DOFs: enough samples, and tables
/// within the limits, checked before they are allocated.
fn check_fit_size(n: usize, k: usize, d: usize) -> Result<()> {
    if n < k {
        return Err(PolicyError::TooFewSamples {
            samples: n,
            kernels: k,
        });
    }
    if !crate::limits::table_fits(n, k) || !crate::limits::table_fits(n, d) {
        return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "samples × kernels",
            requirement: "at most 5e7 (limits::MAX_TABLE_VALUES); fit fewer kernels or subsample the demonstration",
            value: n as f64 * k as f64,
        }));
    }
    Ok(())
}

/// The weights whose forcing term f(x(t_k)) (eq. 4) best fits the targets `f` (row-major
/// samples × `d`) in least squares, on `dmp`'s τ, α_x and kernels, by `options`' phase
/// model and solver path.
pub(crate) fn solve_forcing(
    dmp: &Dmp,
    t: &[f64],
    f: &[f64],
    d: usize,
    options: &FitOptions,
) -> Result<Vec<f64>> {
    let (n, k) = (t.len(), dmp.n_kernels());
    check_fit_size(n, k, d)?;
    let mut g = vec![0.0; n * k];
    for i in 0..n {
        let x = options.phase.at(t[i], dmp.tau, dmp.gains.alpha_x)?;
        dmp.kernels.forcing_into(x, &mut g[i * k..(i + 1) * k]);
    }
    finite("fit targets", f)?;
    let direct = match options.solver {
        Solver::Auto => options.constraints.is_empty(),
        Solver::Direct => {
            if !options.constraints.is_empty() {
                return Err(PolicyError::InvalidConstraints(
                    "the direct solver takes no constraints; use Solver::Qp or Auto".into(),
                ));
            }
            true
        }
        Solver::Qp => false,
    };
    if direct {
        least_squares(&g, n, k, f, d)
    } else {
        constrained_least_squares(&g, n, k, f, d, &options.constraints)
    }
}

impl Dmp {
    /// θ reproducing the positions `u` (samples × DOF) at times `t` from this DMP's start,
    /// with τ, g, y₀ and the kernels kept: the map from an ILC-corrected trajectory back to
    /// θ (Section 3). Derivatives of `u` come from [`derivative`]; `phase` is the phase model
    /// of the regression.
    pub fn refit(&self, t: &[f64], u: &DMatrix<f64>, phase: PhaseModel) -> Result<DVector<f64>> {
        check_time(t)?;
        same("trajectory rows", t.len(), u.nrows())?;
        finite_matrix("trajectory", u)?;
        let ud = derivative(t, u);
        let udd = derivative(t, &ud);
        let options = FitOptions {
            gains: self.gains,
            kernels: self.kernels.clone(),
            constraints: Constraints::none(),
            solver: Solver::Direct,
            phase,
        };
        let theta = weights_for(self, t, u, &ud, &udd, &options)?;
        Ok(DVector::from_vec(theta))
    }
}
