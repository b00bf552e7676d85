//! Dense least squares (faer) and the constrained fit as a QP (clarabel).

use crate::error::{PolicyError, Result, finite};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use faer::Mat;
use faer::linalg::solvers::SolveLstsq;
use serde::{Deserialize, Serialize};

/// Relative size below which a pivot of R counts as zero in the rank test.
const RANK_TOL: f64 = 1e-11;

/// Solves min ‖G w − f‖² for `rhs` right-hand sides at once by column-pivoted QR.
///
/// `g` is rows × cols and `f` rows × rhs, both row-major. The result holds one block of
/// `cols` weights per right-hand side (DOF-major, like θ).
pub(crate) fn least_squares(
    g: &[f64],
    rows: usize,
    cols: usize,
    f: &[f64],
    rhs: usize,
) -> Result<Vec<f64>> {
    if rows < cols {
        return Err(PolicyError::TooFewSamples {
            samples: rows,
            kernels: cols,
        });
    }
    let a = Mat::from_fn(rows, cols, |i, j| g[i * cols + j]);
    let b = Mat::from_fn(rows, rhs, |i, j| f[i * rhs + j]);
    let qr = a.col_piv_qr();
    let r = qr.R();
    let r0 = r[(0, 0)].abs();
    let rank = (0..cols)
        .take_while(|&k| r[(k, k)].abs() > RANK_TOL * r0 && r[(k, k)].is_finite())
        .count();
    if r0 == 0.0 || rank < cols {
        return Err(PolicyError::SingularFit {
            rank: if r0 == 0.0 { 0 } else { rank },
            kernels: cols,
        });
    }
    let x = qr.solve_lstsq(&b);
    let mut out = vec![0.0; cols * rhs];
    for d in 0..rhs {
        for j in 0..cols {
            out[d * cols + j] = x[(j, d)];
        }
    }
    finite("fitted weights", &out)?;
    Ok(out)
}

/// Linear constraints on each DOF's kernel weights w in the constrained fit of eq. (8).
///
/// The same constraints apply to every DOF. Bounds are element-wise; each equality is
/// aᵀw = b with one coefficient per kernel (e.g. [`Constraints::zero_forcing_at`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Constraints {
    /// Lower bound on every weight.
    pub lower: Option<f64>,
    /// Upper bound on every weight.
    pub upper: Option<f64>,
    /// Equalities aᵀw = b as (a, b).
    pub equalities: Vec<(Vec<f64>, f64)>,
}

impl Constraints {
    /// No constraints.
    pub fn none() -> Self {
        Self::default()
    }

    /// `true` when there is nothing to constrain.
    pub fn is_empty(&self) -> bool {
        self.lower.is_none() && self.upper.is_none() && self.equalities.is_empty()
    }

    /// Box bounds lower ≤ w_i ≤ upper.
    #[must_use]
    pub fn with_bounds(mut self, lower: f64, upper: f64) -> Self {
        self.lower = Some(lower);
        self.upper = Some(upper);
        self
    }

    /// Adds aᵀw = b.
    #[must_use]
    pub fn with_equality(mut self, a: Vec<f64>, b: f64) -> Self {
        self.equalities.push((a, b));
        self
    }

    /// Adds f(x) = 0 for the forcing term of eq. (4) at phase x (e.g. the end of the
    /// movement), i.e. Σ_i w_i x Ψ_i(x)/ΣΨ(x) = 0.
    #[must_use]
    pub fn zero_forcing_at(self, kernels: &crate::Kernels, x: f64) -> Self {
        let mut a = vec![0.0; kernels.len()];
        kernels.forcing_into(x, &mut a);
        self.with_equality(a, 0.0)
    }

    fn check(&self, n: usize) -> Result<()> {
        for (name, b) in [("lower", self.lower), ("upper", self.upper)] {
            if let Some(v) = b
                && v.is_nan()
            {
                return Err(PolicyError::InvalidConstraints(format!(
                    "{name} bound is NaN"
                )));
            }
        }
        if let (Some(l), Some(u)) = (self.lower, self.upper)
            && l > u
        {
            return Err(PolicyError::InvalidConstraints(format!(
                "lower bound {l} exceeds upper bound {u}"
            )));
        }
        for (k, (a, b)) in self.equalities.iter().enumerate() {
            if a.len() != n {
                return Err(PolicyError::InvalidConstraints(format!(
                    "equality {k} has {} coefficients for {n} kernels",
                    a.len()
                )));
            }
            if a.iter().chain([b]).any(|v| !v.is_finite()) {
                return Err(PolicyError::InvalidConstraints(format!(
                    "equality {k} has a non-finite coefficient"
                )));
            }
        }
        Ok(())
    }
}

/// Solves min ‖G w − f_d‖² subject to `constraints` for each DOF d with clarabel, posed as
/// the QP min ½ wᵀ(GᵀG)w − (Gᵀf_d)ᵀw (objective scaled by 1/max diag GᵀG).
///
/// Same layout as [`least_squares`]. A status other than `Solved` is an error naming it.
pub(crate) fn constrained_least_squares(
    g: &[f64],
    rows: usize,
    cols: usize,
    f: &[f64],
    rhs: usize,
    constraints: &Constraints,
) -> Result<Vec<f64>> {
    if rows < cols {
        return Err(PolicyError::TooFewSamples {
            samples: rows,
            kernels: cols,
        });
    }
    constraints.check(cols)?;
    // Normal matrix GᵀG, its upper triangle accumulated.
    let mut gtg = vec![0.0; cols * cols];
    for row in g.chunks_exact(cols) {
        for i in 0..cols {
            for j in i..cols {
                gtg[i * cols + j] += row[i] * row[j];
            }
        }
    }
    let scale = (0..cols).map(|i| gtg[i * cols + i]).fold(0.0, f64::max);
    if scale <= 0.0 || !scale.is_finite() {
        return Err(PolicyError::SingularFit {
            rank: 0,
            kernels: cols,
        });
    }
    // Only the upper triangle is read by the QP, which is all `gtg` holds.
    let p: Vec<f64> = gtg.iter().map(|v| v / scale).collect();
    let unit = |i: usize, s: f64| -> Vec<f64> {
        let mut r = vec![0.0; cols];
        r[i] = s;
        r
    };
    // w ≤ u and −w ≤ −l.
    let mut inequalities = Vec::new();
    if let Some(u) = constraints.upper {
        inequalities.extend((0..cols).map(|i| (unit(i, 1.0), u)));
    }
    if let Some(l) = constraints.lower {
        inequalities.extend((0..cols).map(|i| (unit(i, -1.0), -l)));
    }
    let mut out = vec![0.0; cols * rhs];
    for d in 0..rhs {
        let mut q = vec![0.0; cols];
        for (k, row) in g.chunks_exact(cols).enumerate() {
            let fk = f[k * rhs + d];
            for j in 0..cols {
                q[j] -= row[j] * fk / scale;
            }
        }
        let x =
            quadratic_program(&p, &q, &constraints.equalities, &inequalities).map_err(
                |e| match e {
                    PolicyError::ProgramFailed { status } => {
                        PolicyError::SolverFailed { dof: d, status }
                    }
                    other => other,
                },
            )?;
        out[d * cols..(d + 1) * cols].copy_from_slice(&x);
    }
    finite("fitted weights", &out)?;
    Ok(out)
}

/// Solves the convex quadratic program
///
/// ```text
/// min ½ xᵀP x + qᵀx   subject to   aᵀx = b for each equality (a, b),
///                                  aᵀx ≤ b for each inequality (a, b)
/// ```
///
/// with clarabel's interior-point method (tolerances 1e-12). `p` is the n × n matrix P,
/// row-major, symmetric positive semidefinite (only its upper triangle is read); n =
/// `q.len()`. Zero coefficients are left out of the sparse matrices, so a sparse problem
/// written densely costs only its scan. A problem without a solution (infeasible,
/// unbounded) or a solver failure is [`PolicyError::ProgramFailed`] naming clarabel's
/// status; a malformed input (a wrong length, a non-finite entry) is
/// [`PolicyError::InvalidConstraints`] naming it.
pub fn quadratic_program(
    p: &[f64],
    q: &[f64],
    equalities: &[(Vec<f64>, f64)],
    inequalities: &[(Vec<f64>, f64)],
) -> Result<Vec<f64>> {
    conic_program(p, q, equalities, inequalities, &[], 1e-12)
}

/// Solves the convex second-order cone program
///
/// ```text
/// min ½ xᵀP x + qᵀx   subject to   the equalities and inequalities of quadratic_program,
///                                  ‖(bᵢ − aᵢᵀx)ᵢ≥₁‖ ≤ b₀ − a₀ᵀx for each cone's rows (aᵢ, bᵢ)
/// ```
///
/// as [`quadratic_program`] does (which is this without cones, at `tolerance` 1e-12): each
/// cone is given by its rows, the first the bound and the others the vector it bounds (at
/// least two rows). `tolerance` is clarabel's absolute and relative duality gap and its
/// feasibility tolerance; cones are harder on the interior-point method than linear rows,
/// and about 1e-9 is what it reaches reliably on them.
/// `p` may be empty for a linear objective. Sum-of-norms objectives (min Σ tₖ with
/// ‖rₖ(x)‖ ≤ tₖ) and trust regions (‖x‖ ≤ ρ) are written this way.
pub fn conic_program(
    p: &[f64],
    q: &[f64],
    equalities: &[(Vec<f64>, f64)],
    inequalities: &[(Vec<f64>, f64)],
    cones: &[Vec<(Vec<f64>, f64)>],
    tolerance: f64,
) -> Result<Vec<f64>> {
    let n = q.len();
    if !p.is_empty() && p.len() != n * n {
        return Err(PolicyError::InvalidConstraints(format!(
            "the QP's matrix has {} entries for {n} variables",
            p.len()
        )));
    }
    if p.iter().chain(q).any(|v| !v.is_finite()) {
        return Err(PolicyError::InvalidConstraints(
            "the QP's objective has a non-finite coefficient".into(),
        ));
    }
    if let Some(k) = cones.iter().position(|c| c.len() < 2) {
        return Err(PolicyError::InvalidConstraints(format!(
            "cone {k} has {} rows (a bound and at least one more)",
            cones[k].len()
        )));
    }
    let conic_rows: Vec<(Vec<f64>, f64)> = cones.iter().flatten().cloned().collect();
    for (kind, rows) in [
        ("equality", equalities),
        ("inequality", inequalities),
        ("cone row", &conic_rows[..]),
    ] {
        for (k, (a, b)) in rows.iter().enumerate() {
            if a.len() != n {
                return Err(PolicyError::InvalidConstraints(format!(
                    "{kind} {k} has {} coefficients for {n} variables",
                    a.len()
                )));
            }
            if a.iter().chain([b]).any(|v| !v.is_finite()) {
                return Err(PolicyError::InvalidConstraints(format!(
                    "{kind} {k} has a non-finite coefficient"
                )));
            }
        }
    }
    // P's upper triangle, column by column (clarabel reads only the upper triangle).
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for j in 0..n {
        if !p.is_empty() {
            for i in 0..=j {
                if p[i * n + j] != 0.0 {
                    rowval.push(i);
                    nzval.push(p[i * n + j]);
                }
            }
        }
        colptr.push(rowval.len());
    }
    let p_mat = CscMatrix::new(n, n, colptr, rowval, nzval);
    check_csc(&p_mat)?;
    // Constraint rows: the equalities (zero cone), the inequalities (non-negative cone of
    // b − aᵀx), then each second-order cone's rows.
    let rows: Vec<&(Vec<f64>, f64)> = equalities
        .iter()
        .chain(inequalities)
        .chain(&conic_rows)
        .collect();
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for j in 0..n {
        for (i, (a, _)) in rows.iter().enumerate() {
            if a[j] != 0.0 {
                rowval.push(i);
                nzval.push(a[j]);
            }
        }
        colptr.push(rowval.len());
    }
    let a_mat = CscMatrix::new(rows.len(), n, colptr, rowval, nzval);
    check_csc(&a_mat)?;
    let b: Vec<f64> = rows.iter().map(|(_, b)| *b).collect();
    let mut kinds = Vec::new();
    if !equalities.is_empty() {
        kinds.push(SupportedConeT::ZeroConeT(equalities.len()));
    }
    if !inequalities.is_empty() {
        kinds.push(SupportedConeT::NonnegativeConeT(inequalities.len()));
    }
    kinds.extend(
        cones
            .iter()
            .map(|c| SupportedConeT::SecondOrderConeT(c.len())),
    );
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: tolerance,
        tol_gap_rel: tolerance,
        tol_feas: tolerance,
        max_iter: 400,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&p_mat, q, &a_mat, &b, &kinds, settings).map_err(|e| {
        PolicyError::ProgramFailed {
            status: format!("setup error: {e}"),
        }
    })?;
    solver.solve();
    let status = solver.solution.status;
    if status != SolverStatus::Solved {
        return Err(PolicyError::ProgramFailed {
            status: format!("{status:?}"),
        });
    }
    let x = solver.solution.x.clone();
    finite("QP solution", &x)?;
    Ok(x)
}

/// `CscMatrix::new` does not validate; a malformed matrix is a bug here, reported as such.
fn check_csc(m: &CscMatrix<f64>) -> Result<()> {
    m.check_format()
        .map_err(|e| PolicyError::InvalidConstraints(format!("internal CSC matrix: {e:?}")))
}

#[cfg(test)]
mod tests {
    use super::least_squares;
    use crate::error::PolicyError;

    /// G = diag(s, s δ) padded with zero rows: the column-pivoted QR's pivots are s and
    /// s δ, so the rank test compares δ with its relative tolerance whatever the scale s.
    fn scaled(s: f64, delta: f64) -> Vec<f64> {
        let mut g = vec![0.0; 4 * 2];
        g[0] = s;
        g[3] = s * delta;
        g
    }

    #[test]
    fn the_rank_test_is_relative_to_the_largest_pivot_and_reports_the_rank() {
        let f = [1.0, 1.0, 0.0, 0.0];
        for s in [1e-3, 1.0, 1e3] {
            let w = least_squares(&scaled(s, 1e-9), 4, 2, &f, 1).unwrap();
            assert!((w[0] * s - 1.0).abs() < 1e-9 && (w[1] * s * 1e-9 - 1.0).abs() < 1e-6);
            match least_squares(&scaled(s, 1e-12), 4, 2, &f, 1) {
                Err(PolicyError::SingularFit { rank, kernels }) => {
                    assert_eq!((rank, kernels), (1, 2), "scale {s}")
                }
                other => panic!("scale {s}: {other:?}"),
            }
        }
        match least_squares(&[0.0; 8], 4, 2, &f, 1) {
            Err(PolicyError::SingularFit { rank, .. }) => assert_eq!(rank, 0),
            other => panic!("{other:?}"),
        }
    }
}
