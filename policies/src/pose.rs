//! Cartesian pose DMPs: the position DMP of [`crate::dmp`] on x, y, z and an orientation
//! DMP on unit quaternions after Ude, Nemec, Petrič and Morimoto, "Orientation in Cartesian
//! space dynamic movement primitives" (ICRA 2014), both on one phase x (and one speed
//! profile ν(x), if any).
//!
//! # Orientation formulation
//! With q the orientation, η the scaled angular velocity and ω = ν η/τ the angular
//! velocity in the fixed frame:
//!
//! ```text
//! τ η̇ = ν(x) (α_z (β_z 2 log(g ⊗ q̄) − η) + f(x))     (Ude et al. eq. 16, with ν)
//! τ q̇ = ν(x) ½ η ⊗ q                                 (eq. 17, with ν)
//! f(x) = Σ_i w_i Ψ_i(x) / Σ_i Ψ_i(x) · x             (three components; paper eq. 4)
//! ```
//!
//! The gains, τ, kernels and phase (eqs. 6 and 11 of the paper) are the position DMP's.
//! Like the position DMP, the forcing term is **not scaled** by 2 log(g ⊗ q̄₀) (Ude's D_o);
//! weights are in units of τ²·angular acceleration. 2 log(g ⊗ q̄) takes the shorter way
//! ([`quat::difference`]), so q and −q give the same motion.
//!
//! # Integration
//! Explicit Euler with the quaternion exponential, on the position DMP's steps: every
//! derivative at the state of step n, then
//! q_{n+1} = exp(dt ω_n / 2) ⊗ q_n and η_{n+1} = η_n + dt η̇_n. The exponential is a unit
//! quaternion by construction, so ‖q‖ = 1 holds to rounding without renormalising.
//!
//! # Plans
//! A pose plan has 7 columns: x, y, z, q_w, q_x, q_y, q_z. Velocity and acceleration
//! columns are the time derivatives of those columns (q̇ = ½ ω ⊗ q and
//! q̈ = ½ (ω̇ ⊗ q + ω ⊗ q̇)), so a pose plan is an ordinary [`Plan`]; [`angular`] reads ω
//! and ω̇ back from it.

use crate::dmp::{Dmp, PhaseCache, Sampling};
use crate::error::{PolicyError, Result, finite, same};
use crate::fit::{Demo, FitOptions, derivative, fit, solve_forcing};
use crate::quat::{self, Quat};
use crate::simd::Isa;
use crate::speed::SpeedProfile;
use direx_core::{LinearBasis, Params, Plan, Policy};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// How far from 1 the norm of a given orientation may be (e.g. one printed to six
/// digits); within it the quaternion is normalised, beyond it it is an error.
pub const UNIT_TOLERANCE: f64 = 1e-3;

/// Columns of a pose plan: position then orientation.
pub const POSE_COLUMNS: [&str; 7] = ["x", "y", "z", "qw", "qx", "qy", "qz"];

/// `q` normalised, or an error naming it when it is not finite or not near unit norm.
pub fn unit(what: &'static str, index: usize, q: &Quat) -> Result<Quat> {
    let n = quat::norm(q);
    if !n.is_finite() || (n - 1.0).abs() > UNIT_TOLERANCE {
        return Err(PolicyError::NotUnitQuaternion {
            what,
            index,
            norm: n,
        });
    }
    Ok([q[0] / n, q[1] / n, q[2] / n, q[3] / n])
}

/// A pose demonstration: positions with their derivatives (a 3-DOF [`Demo`]) and
/// orientations with angular velocity ω and acceleration ω̇ (fixed frame, rad/s, rad/s²).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseDemo {
    position: Demo,
    orientation: Vec<Quat>,
    omega: DMatrix<f64>,
    omega_dot: DMatrix<f64>,
}

impl PoseDemo {
    /// A demonstration from positions (samples × 3) and orientations only. The
    /// orientations are normalised and made continuous in sign
    /// ([`quat::make_continuous`]); ω is the [`derivative`] of the accumulated rotation
    /// vector Σ 2 log(q_{k+1} ⊗ q̄_k) and ω̇ the derivative of ω, so a demonstration and
    /// any copy of it with flipped signs give the same DMP.
    pub fn from_poses(t: Vec<f64>, position: DMatrix<f64>, orientation: &[Quat]) -> Result<Self> {
        let position = three("demo position columns", position)?;
        let position = Demo::from_positions(t, position)?;
        let q = continuous(orientation, position.time().len())?;
        let omega = angular_velocity(position.time(), &q);
        let omega_dot = derivative(position.time(), &omega);
        Self::assemble(position, q, omega, omega_dot)
    }

    /// A demonstration with measured derivatives: `position` (3 DOF), orientations, ω and
    /// ω̇ (samples × 3 each).
    pub fn new(
        position: Demo,
        orientation: &[Quat],
        omega: DMatrix<f64>,
        omega_dot: DMatrix<f64>,
    ) -> Result<Self> {
        same("demo position columns", 3, position.dof())?;
        let q = continuous(orientation, position.time().len())?;
        Self::assemble(position, q, omega, omega_dot)
    }

    /// The demonstration from orientations already unit and continuous in sign, after
    /// checking ω and ω̇ against it.
    fn assemble(
        position: Demo,
        q: Vec<Quat>,
        omega: DMatrix<f64>,
        omega_dot: DMatrix<f64>,
    ) -> Result<Self> {
        let n = position.time().len();
        for (what, m) in [("demo.omega", &omega), ("demo.omega_dot", &omega_dot)] {
            same(what, n, m.nrows())?;
            same("angular velocity columns", 3, m.ncols())?;
            finite(what, m.as_slice())?;
        }
        Ok(Self {
            position,
            orientation: q,
            omega,
            omega_dot,
        })
    }

    /// A demonstration from a pose plan (its positions, orientations and derivatives).
    pub fn from_plan(plan: &Plan) -> Result<Self> {
        same("pose plan columns", 7, plan.dof())?;
        let cols = |m: &DMatrix<f64>| m.columns(0, 3).into_owned();
        let position = Demo::new(
            plan.time.clone(),
            cols(&plan.position),
            cols(&plan.velocity),
            cols(&plan.acceleration),
        )?;
        let (q, omega, omega_dot) = angular(plan)?;
        Self::new(position, &q, omega, omega_dot)
    }

    /// Sample times.
    pub fn time(&self) -> &[f64] {
        self.position.time()
    }

    /// The position part (3 DOF).
    pub fn position(&self) -> &Demo {
        &self.position
    }

    /// The orientations, unit and continuous in sign.
    pub fn orientation(&self) -> &[Quat] {
        &self.orientation
    }

    /// ω, samples × 3.
    pub fn omega(&self) -> &DMatrix<f64> {
        &self.omega
    }

    /// ω̇, samples × 3.
    pub fn omega_dot(&self) -> &DMatrix<f64> {
        &self.omega_dot
    }
}

fn three(what: &'static str, m: DMatrix<f64>) -> Result<DMatrix<f64>> {
    same(what, 3, m.ncols())?;
    Ok(m)
}

/// Unit, sign-continuous copies of `qs`, which must have `n` entries.
fn continuous(qs: &[Quat], n: usize) -> Result<Vec<Quat>> {
    same("demo orientations", n, qs.len())?;
    let mut q = qs
        .iter()
        .enumerate()
        .map(|(i, q)| unit("demo orientation", i, q))
        .collect::<Result<Vec<_>>>()?;
    quat::make_continuous(&mut q);
    Ok(q)
}

/// ω at every sample: the derivative of the accumulated rotation vector.
fn angular_velocity(t: &[f64], q: &[Quat]) -> DMatrix<f64> {
    let mut rho = DMatrix::zeros(q.len(), 3);
    for k in 1..q.len() {
        let step = quat::difference(&q[k], &q[k - 1]);
        for j in 0..3 {
            rho[(k, j)] = rho[(k - 1, j)] + step[j];
        }
    }
    derivative(t, &rho)
}

/// The orientations, ω and ω̇ of a pose plan (7 columns), from its quaternion columns and
/// their derivatives: ω = 2 q̇ ⊗ q̄ and ω̇ = (2 q̈ − ω ⊗ q̇) ⊗ q̄ (the vector parts).
pub fn angular(plan: &Plan) -> Result<(Vec<Quat>, DMatrix<f64>, DMatrix<f64>)> {
    same("pose plan columns", 7, plan.dof())?;
    let n = plan.len();
    let row = |m: &DMatrix<f64>, k: usize| [m[(k, 3)], m[(k, 4)], m[(k, 5)], m[(k, 6)]];
    let mut q = Vec::with_capacity(n);
    let (mut omega, mut omega_dot) = (DMatrix::zeros(n, 3), DMatrix::zeros(n, 3));
    for k in 0..n {
        let qk = unit("plan orientation", k, &row(&plan.position, k))?;
        let qd = row(&plan.velocity, k);
        let qdd = row(&plan.acceleration, k);
        let qc = quat::conj(&qk);
        // q̇ = ½ ω ⊗ q  ⇒  ω = 2 q̇ ⊗ q̄;  q̈ = ½ (ω̇ ⊗ q + ω ⊗ q̇)  ⇒  ω̇ = (2 q̈ − ω ⊗ q̇) ⊗ q̄.
        let w = quat::mul(&qd, &qc);
        let w = [0.0, 2.0 * w[1], 2.0 * w[2], 2.0 * w[3]];
        let wq = quat::mul(&w, &qd);
        let a = [
            2.0 * qdd[0] - wq[0],
            2.0 * qdd[1] - wq[1],
            2.0 * qdd[2] - wq[2],
            2.0 * qdd[3] - wq[3],
        ];
        let wd = quat::mul(&a, &qc);
        for j in 0..3 {
            omega[(k, j)] = w[j + 1];
            omega_dot[(k, j)] = wd[j + 1];
        }
        q.push(qk);
    }
    Ok((q, omega, omega_dot))
}

/// A pose DMP: a 3-DOF position [`Dmp`] and an orientation DMP on the same τ, gains,
/// kernels, phase and speed profile (see the module docs for the equations).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "PoseDmpFile", try_from = "PoseDmpFile")]
pub struct PoseDmp {
    position: Dmp,
    q_start: Quat,
    q_goal: Quat,
    /// Row-major 3 × K.
    q_weights: Vec<f64>,
}

impl PoseDmp {
    /// A pose DMP from a 3-DOF position DMP (whose τ, gains, kernels and speed profile the
    /// orientation shares) and the orientation's start q₀, goal g and weights (3 × K).
    pub fn new(
        position: Dmp,
        q_start: Quat,
        q_goal: Quat,
        q_weights: DMatrix<f64>,
    ) -> Result<Self> {
        same("position DOF of a pose DMP", 3, position.dof())?;
        same("orientation weight rows", 3, q_weights.nrows())?;
        same(
            "orientation weight columns (kernels)",
            position.n_kernels(),
            q_weights.ncols(),
        )?;
        let w: Vec<f64> = (0..3)
            .flat_map(|r| q_weights.row(r).iter().copied().collect::<Vec<_>>())
            .collect();
        finite("orientation weights", &w)?;
        Ok(Self {
            q_start: unit("orientation start", 0, &q_start)?,
            q_goal: unit("orientation goal", 0, &q_goal)?,
            position,
            q_weights: w,
        })
    }

    /// The position part.
    pub fn position(&self) -> &Dmp {
        &self.position
    }

    /// q₀.
    pub fn orientation_start(&self) -> Quat {
        self.q_start
    }

    /// The orientation goal g.
    pub fn orientation_goal(&self) -> Quat {
        self.q_goal
    }

    /// The orientation weights, 3 × K.
    pub fn orientation_weights(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(3, self.position.n_kernels(), &self.q_weights)
    }

    /// Kernels per component K.
    pub fn n_kernels(&self) -> usize {
        self.position.n_kernels()
    }

    /// θ: the position weights (3 × K, DOF-major) then the orientation weights (3 × K).
    pub fn theta(&self) -> DVector<f64> {
        let mut t = self.position.theta().as_slice().to_vec();
        t.extend_from_slice(&self.q_weights);
        DVector::from_vec(t)
    }

    /// Sets both weight blocks from θ (6·K entries, laid out as [`theta`](Self::theta)).
    pub fn set_theta(&mut self, theta: &[f64]) -> Result<()> {
        let k3 = 3 * self.n_kernels();
        same("theta length", 2 * k3, theta.len())?;
        finite("theta", theta)?;
        self.position.set_theta(&theta[..k3])?;
        self.q_weights.copy_from_slice(&theta[k3..]);
        Ok(())
    }

    /// Sets the position goal and the orientation goal (a new target for the same shape).
    pub fn set_goal(&mut self, position: [f64; 3], orientation: Quat) -> Result<()> {
        finite("goal", &position)?;
        let q = unit("orientation goal", 0, &orientation)?;
        self.position.goal.copy_from_slice(&position);
        self.q_goal = q;
        Ok(())
    }

    /// Adds (or replaces) the speed profile ν(x) shared by position and orientation.
    #[must_use = "returns the changed DMP"]
    pub fn with_speed(mut self, speed: SpeedProfile) -> Self {
        self.position = self.position.with_speed(speed);
        self
    }

    /// Integrates the pose DMP (see the module docs) and returns the 7-column plan.
    pub fn rollout(&self, sampling: &Sampling) -> Result<Plan> {
        self.integrate(self.theta().as_slice(), sampling, None)
    }

    fn integrate(
        &self,
        theta: &[f64],
        sampling: &Sampling,
        cache: Option<&PhaseCache>,
    ) -> Result<Plan> {
        let k3 = 3 * self.n_kernels();
        let (n_steps, max_steps, x_end) = self.position.schedule(sampling, 7)?;
        let own;
        let pass = match cache {
            Some(c) => c,
            None => {
                own = self
                    .position
                    .phase_pass(sampling.dt, n_steps, max_steps, x_end)?;
                &own
            }
        };
        let lin = self
            .position
            .integrate(&theta[..k3], sampling, Some(pass), Isa::best())?;
        let rot = self.orientation_rollout(&theta[k3..], sampling, pass)?;
        let join = |a: &DMatrix<f64>, b: &DMatrix<f64>| {
            DMatrix::from_fn(
                a.nrows(),
                7,
                |r, c| if c < 3 { a[(r, c)] } else { b[(r, c - 3)] },
            )
        };
        let plan = Plan {
            position: join(&lin.position, &rot[0]),
            velocity: join(&lin.velocity, &rot[1]),
            acceleration: join(&lin.acceleration, &rot[2]),
            time: lin.time,
            phase: lin.phase,
        };
        crate::dmp::check_plan(&plan, Isa::best())?;
        Ok(plan)
    }

    /// The orientation system along `pass`: q, q̇ and q̈ (rows × 4 each) at the samples
    /// the position rollout records.
    fn orientation_rollout(
        &self,
        weights: &[f64],
        sampling: &Sampling,
        pass: &PhaseCache,
    ) -> Result<[DMatrix<f64>; 3]> {
        let k = self.n_kernels();
        let gains = self.position.gains();
        let (alpha_z, beta_z) = (gains.alpha_z, gains.beta_z);
        let inv_tau = 1.0 / self.position.tau();
        let dt = sampling.dt;
        let steps = pass.x.len();
        let every = sampling.every;
        let first_due = if sampling.include_start { 0 } else { every };
        let rows = (steps - 1) / every + usize::from(sampling.include_start);
        let mut out = [
            DMatrix::zeros(rows, 4),
            DMatrix::zeros(rows, 4),
            DMatrix::zeros(rows, 4),
        ];
        let (mut q, mut eta) = (self.q_start, [0.0f64; 3]);
        let (mut due, mut row) = (first_due, 0usize);
        for n in 0..steps {
            let (nu, nu_dot) = if pass.nu.is_empty() {
                (1.0, 0.0)
            } else {
                (pass.nu[n], pass.nu_dot[n])
            };
            let c = nu * inv_tau;
            let g_n = &pass.g[n * k..(n + 1) * k];
            let (eta_dot, omega) =
                orientation_rates(weights, g_n, &self.q_goal, &q, &eta, c, alpha_z, beta_z);
            if n == due && row < rows {
                due += every;
                let w = [0.0, omega[0], omega[1], omega[2]];
                let wq = quat::mul(&w, &q);
                let qd = [0.5 * wq[0], 0.5 * wq[1], 0.5 * wq[2], 0.5 * wq[3]];
                let wd = [
                    0.0,
                    (nu * eta_dot[0] + nu_dot * eta[0]) * inv_tau,
                    (nu * eta_dot[1] + nu_dot * eta[1]) * inv_tau,
                    (nu * eta_dot[2] + nu_dot * eta[2]) * inv_tau,
                ];
                let a = quat::mul(&wd, &q);
                let b = quat::mul(&w, &qd);
                for i in 0..4 {
                    out[0][(row, i)] = q[i];
                    out[1][(row, i)] = qd[i];
                    out[2][(row, i)] = 0.5 * (a[i] + b[i]);
                }
                row += 1;
            }
            if n + 1 == steps {
                break;
            }
            orientation_advance(&mut q, &mut eta, &omega, &eta_dot, dt);
        }
        Ok(out)
    }
}

/// The orientation system's rates at one step (Ude et al. eqs. 16–17 with ν): η̇ =
/// c (α_z (β_z 2 log(g ⊗ q̄) − η) + f) and ω = c η, c = ν/τ, f = Σ_i w_i g_i per
/// component (`weights` 3 × K row-major, summed from +0.0 in kernel order). Shared by the
/// rollout and [`crate::online::Runner`], so they agree bit for bit.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) fn orientation_rates(
    weights: &[f64],
    g_n: &[f64],
    goal: &Quat,
    q: &Quat,
    eta: &[f64; 3],
    c: f64,
    alpha_z: f64,
    beta_z: f64,
) -> ([f64; 3], [f64; 3]) {
    let k = g_n.len();
    let e = quat::difference(goal, q);
    let (mut eta_dot, mut omega) = ([0.0; 3], [0.0; 3]);
    for j in 0..3 {
        let mut f = 0.0;
        for (w, g) in weights[j * k..(j + 1) * k].iter().zip(g_n) {
            f += w * g;
        }
        eta_dot[j] = c * (alpha_z * (beta_z * e[j] - eta[j]) + f);
        omega[j] = c * eta[j];
    }
    (eta_dot, omega)
}

/// One explicit Euler step of the orientation system: q ← exp(dt ω/2) ⊗ q, η ← η + dt η̇.
#[inline]
pub(crate) fn orientation_advance(
    q: &mut Quat,
    eta: &mut [f64; 3],
    omega: &[f64; 3],
    eta_dot: &[f64; 3],
    dt: f64,
) {
    *q = quat::rotate(&[dt * omega[0], dt * omega[1], dt * omega[2]], q);
    for j in 0..3 {
        eta[j] += dt * eta_dot[j];
    }
}

impl PoseDmp {
    /// θ reproducing the poses (`position` samples × 3, orientations `q`) at times `t`
    /// from this DMP's start, with τ, goals, starts and kernels kept: the map from an
    /// ILC-corrected pose trajectory back to θ. Derivatives come from [`derivative`] (ω
    /// from the accumulated rotation vector, as in [`PoseDemo::from_poses`]).
    pub fn refit(
        &self,
        t: &[f64],
        position: &DMatrix<f64>,
        q: &[Quat],
        phase: crate::PhaseModel,
    ) -> Result<DVector<f64>> {
        let mut theta = self.position.refit(t, position, phase)?.as_slice().to_vec();
        let q = continuous(q, t.len())?;
        let omega = angular_velocity(t, &q);
        let omega_dot = derivative(t, &omega);
        let options = FitOptions {
            gains: self.position.gains(),
            kernels: self.position.kernels().clone(),
            constraints: crate::Constraints::none(),
            solver: crate::Solver::Direct,
            phase,
        };
        let f = orientation_targets(&self.position, self.q_goal, &q, &omega, &omega_dot);
        theta.extend(solve_forcing(&self.position, t, &f, 3, &options)?);
        Ok(DVector::from_vec(theta))
    }
}

/// The orientation part's regression targets f_k = τ² ω̇_k + α_z τ ω_k − α_z β_z 2 log(g ⊗ q̄_k)
/// (row-major samples × 3), on `position`'s τ and gains.
fn orientation_targets(
    position: &Dmp,
    goal: Quat,
    q: &[Quat],
    omega: &DMatrix<f64>,
    omega_dot: &DMatrix<f64>,
) -> Vec<f64> {
    let tau = position.tau();
    let gains = position.gains();
    let mut f = vec![0.0; q.len() * 3];
    for (i, qi) in q.iter().enumerate() {
        let e = quat::difference(&goal, qi);
        for j in 0..3 {
            f[i * 3 + j] = tau * tau * omega_dot[(i, j)] + gains.alpha_z * tau * omega[(i, j)]
                - gains.alpha_z * gains.beta_z * e[j];
        }
    }
    f
}

/// Fits a pose DMP to `demo`: the position part by [`fit`] (eq. 8), the orientation part
/// by the same least squares on the targets
/// f_k = τ² ω̇_k + α_z τ ω_k − α_z β_z 2 log(g ⊗ q̄_k), with g the last orientation and
/// q₀ the first, on the same kernels and phase model.
pub fn fit_pose(demo: &PoseDemo, options: &FitOptions) -> Result<PoseDmp> {
    let position = fit(demo.position(), options)?;
    let t0 = demo.time()[0];
    let t: Vec<f64> = demo.time().iter().map(|t| t - t0).collect();
    let q = demo.orientation();
    let (q0, g) = (q[0], q[q.len() - 1]);
    let f = orientation_targets(&position, g, q, demo.omega(), demo.omega_dot());
    let w = solve_forcing(&position, &t, &f, 3, options)?;
    let weights = DMatrix::from_row_slice(3, position.n_kernels(), &w);
    PoseDmp::new(position, q0, g, weights)
}

/// A pose DMP as a [`Policy`]: θ = the position weights then the orientation weights (6
/// blocks of K, see [`PoseDmp::theta`]); τ, goals, starts and the sampling are fixed, and
/// the phase pass is computed once.
#[derive(Debug, Clone)]
pub struct PosePolicy {
    dmp: PoseDmp,
    sampling: Sampling,
    cache: PhaseCache,
}

impl PosePolicy {
    /// A policy rendering `dmp` at `sampling` (its speed profile, if any, is kept fixed).
    pub fn new(dmp: PoseDmp, sampling: Sampling) -> Result<Self> {
        let cache = PhaseCache::new(&dmp.position, &sampling)?;
        Ok(Self {
            dmp,
            sampling,
            cache,
        })
    }

    /// The template DMP (its weights are θ₁ if it was fitted).
    pub fn dmp(&self) -> &PoseDmp {
        &self.dmp
    }

    /// The sampling of plans.
    pub fn sampling(&self) -> &Sampling {
        &self.sampling
    }
}

impl Policy for PosePolicy {
    fn n_params(&self) -> usize {
        6 * self.dmp.n_kernels()
    }

    fn plan(&self, theta: &Params) -> direx_core::Result<Plan> {
        direx_core::validate::same_len("theta", self.n_params(), theta.len())?;
        direx_core::validate::finite("theta", theta.as_slice())?;
        Ok(self
            .dmp
            .integrate(theta.as_slice(), &self.sampling, Some(&self.cache))?)
    }

    fn basis(&self) -> Option<&dyn LinearBasis> {
        Some(self)
    }
}

impl LinearBasis for PosePolicy {
    /// Six: x, y, z, then the three orientation components.
    fn blocks(&self) -> usize {
        6
    }

    fn per_block(&self) -> usize {
        self.dmp.n_kernels()
    }

    /// g(x) = x Ψ(x)/ΣΨ(x), the regressors of eq. (4), shared by all six blocks.
    fn activations_into(&self, phase: f64, out: &mut [f64]) {
        self.dmp.position.kernels().forcing_into(phase, out);
    }
}

/// The orientation part of a pose DMP's JSON form.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrientationFile {
    /// w, three rows of K weights.
    pub weights: Vec<Vec<f64>>,
    /// g as `[w, x, y, z]`.
    pub goal: Quat,
    /// q₀ as `[w, x, y, z]`.
    pub start: Quat,
}

/// A pose DMP's JSON form: τ, gains and kernels as in [`crate::DmpFile`], then `position`
/// (three DOFs) and `orientation`, and optionally `speed`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseDmpFile {
    /// τ.
    pub tau: f64,
    /// α_z.
    pub alpha_z: f64,
    /// β_z.
    pub beta_z: f64,
    /// α_x.
    pub alpha_x: f64,
    /// Kernel centres c_i.
    pub centers: Vec<f64>,
    /// Kernel widths h_i.
    pub widths: Vec<f64>,
    /// The position part.
    pub position: PositionFile,
    /// The orientation part.
    pub orientation: OrientationFile,
    /// The speed profile ν(x), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed: Option<crate::SpeedFile>,
}

/// The position part of a pose DMP's JSON form.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PositionFile {
    /// w, three rows of K weights.
    pub weights: Vec<Vec<f64>>,
    /// g = (x, y, z).
    pub goal: Vec<f64>,
    /// y₀.
    pub start: Vec<f64>,
}

impl From<PoseDmp> for PoseDmpFile {
    fn from(d: PoseDmp) -> Self {
        let k = d.n_kernels();
        let p = crate::DmpFile::from(d.position);
        Self {
            tau: p.tau,
            alpha_z: p.alpha_z,
            beta_z: p.beta_z,
            alpha_x: p.alpha_x,
            centers: p.centers,
            widths: p.widths,
            position: PositionFile {
                weights: p.weights,
                goal: p.goal,
                start: p.start,
            },
            orientation: OrientationFile {
                weights: d.q_weights.chunks(k.max(1)).map(<[f64]>::to_vec).collect(),
                goal: d.q_goal,
                start: d.q_start,
            },
            speed: p.speed,
        }
    }
}

impl TryFrom<PoseDmpFile> for PoseDmp {
    type Error = PolicyError;

    fn try_from(f: PoseDmpFile) -> Result<Self> {
        let position = Dmp::try_from(crate::DmpFile {
            tau: f.tau,
            alpha_z: f.alpha_z,
            beta_z: f.beta_z,
            alpha_x: f.alpha_x,
            centers: f.centers,
            widths: f.widths,
            weights: f.position.weights,
            goal: f.position.goal,
            start: f.position.start,
            speed: f.speed,
        })?;
        let k = position.n_kernels();
        if f.orientation.weights.len() != 3 {
            return Err(PolicyError::Malformed(format!(
                "orientation weights have {} rows, expected 3",
                f.orientation.weights.len()
            )));
        }
        if let Some(r) = f.orientation.weights.iter().position(|r| r.len() != k) {
            return Err(PolicyError::Malformed(format!(
                "orientation weights row {r} has {} entries, expected {k} (one per kernel)",
                f.orientation.weights[r].len()
            )));
        }
        let w = DMatrix::from_fn(3, k, |r, c| f.orientation.weights[r][c]);
        PoseDmp::new(position, f.orientation.start, f.orientation.goal, w)
    }
}

impl PoseDmp {
    /// Parses a pose DMP's JSON form ([`PoseDmpFile`]).
    pub fn from_json(text: &str) -> Result<Self> {
        crate::file::parse_json(text)
    }

    /// The JSON form ([`PoseDmpFile`]).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a pose DMP always serialises")
    }
}
