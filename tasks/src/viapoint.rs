//! The multi-DOF via-point task of Theodorou et al. (2010) as used in the paper's §4.1.
//!
//! # Definition (all defaults are [`ViaPointConfig`] fields)
//! - Planar arm, d = 10 revolute joints, links 0.1 m, relative joint angles.
//! - Start q = 0 (straight along +x); goal q_1 = π/(2d), q_i = π/d for i ≥ 2 (a semicircle,
//!   tip ≈ (0, 0.639)).
//! - One DMP per joint, eqs. (2)–(6): α_z = 25, β_z = α_z/4, α_x = −ln 0.01, 5 kernels placed
//!   by [`Kernels::spaced`], τ = 0.5 s, y₀ = start, g = goal; explicit Euler at 1 ms, sampled
//!   every 10 ms at t = 0.01 … 0.50 (50 samples); q̈ is the DMP's own acceleration.
//!   θ = the 50 weights, joint-major.
//! - θ₁: the weights fitted by eq. (8) to the minimum-jerk joint trajectory from start to
//!   goal over τ, sampled every dt = 1 ms with analytic derivatives, regressing on the phase
//!   the Euler rollout has ([`PhaseModel::Euler`]) so that fit and rollout agree.
//! - Cost, eqs. (19)–(20): Σ over the 50 samples of
//!   r(t) = Σ_i (d+1−i)(K_a q̈_i(t)² + K_u θ_iᵀθ_i) / Σ_i (d+1−i), K_a = 0.1, K_u = 0.5, plus
//!   K_vp ‖(0.5, 0.5) − x(0.3 s)‖², K_vp = 1e8, at the sample at 0.3 s. Parts reported:
//!   `acceleration`, `parameter`, `via_point`.
//! - ILC, eq. (21): e(t) = (x_vp − x(t)) exp(−(t − 0.3)²/σ) on the end-effector path,
//!   corrected by eq. (15); [`ViaPointConfig::ilc_map`] says how the corrected path becomes
//!   θ. [`IlcMap::NormOptimal`] (the default) takes the smallest step in θ, measured by the
//!   acceleration it adds and the parameter cost it leaves, that moves the tip at t_vp by
//!   the correction. [`IlcMap::Refit`] is the paper's: the corrected path goes to joint
//!   space by damped Jacobian pseudo-inverse IK from the last joint path, then the weights
//!   are refitted with τ and g kept.
//!
//! # Why the default ILC map is not the paper's refit
//! The refit must reproduce the whole corrected path, so each ILC step bends the path
//! locally around t_vp; the fixed point passes the via-point but costs about 1.2e3 at
//! K_u = 0 (the best known cost is 505.9), and with K_u = 0.5 every step buys a lower
//! via-point term with larger weights, so ILC helps for one step only (3.8e6 at trial 50
//! against the best known 2.05e6). The norm-optimal map uses the same models (the arm's
//! Jacobian, the DMP) plus the weights of eq. (19) and reaches 598 (K_u = 0) and 2.07e6
//! (K_u = 0.5) by trial 50 with the paper's gains κ = 1, η = 0.4 (see the README).
//!
//! # The width of the ILC weighting (a deliberate reading of the paper)
//! The paper says "the width of the weighing function is defined by σ = 0.05". Read as the
//! denominator of eq. (21), that window is still 0.17 at t = 0 and 0.45 at t = 0.5 s: ILC
//! then pulls the start and the end of the path toward the via-point too, where y₀ and g are
//! fixed and the phase x (which multiplies the forcing term) is small, and four ILC steps
//! blow |θ| up from 769 to 8360 and the acceleration cost from 235 to 1.5e5 (measured,
//! K_u = 0). We read the width as the Gaussian's standard deviation, 0.05 s, i.e. the
//! denominator 2 · 0.05² = 0.005 (the default of [`ViaPointConfig::sigma`]): the pull is
//! confined to 0.2–0.4 s, ILC converges geometrically onto the via-point, and ILC+PI² ends
//! 6× lower at K_u = 0 (see the README). `--ilc-sigma 0.05` restores the literal reading.
//! The window matters to [`IlcMap::Refit`] only: the norm-optimal map reads the corrected
//! path at t_vp, where the window is 1.

use crate::arm::PlanarArm;
use crate::reference::Affine;
use direx_core::{IlcModel, Outcome, Params, Plan, Policy, Signal, StreamRng, Task, Trial, signal};
use direx_policies::{
    Demo, Dmp, DmpPolicy, FitOptions, Gains, Kernels, PhaseModel, Sampling, Solver, fit,
};
use nalgebra::{DMatrix, DVector, Vector2};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::sync::Arc;

/// The joint path of a trial, samples × d: the signal ILC's inverse kinematics starts from.
pub const JOINT_PATH: &str = "viapoint.q";

/// The via-point task's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViaPointConfig {
    /// d, the number of joints.
    pub dof: usize,
    /// Link length, m.
    pub link: f64,
    /// τ, s.
    pub tau: f64,
    /// Kernels per joint.
    pub kernels: usize,
    /// Euler step, s.
    pub dt: f64,
    /// Record every this many steps (10 → every 10 ms).
    pub every: usize,
    /// K_a.
    pub k_a: f64,
    /// K_u.
    pub k_u: f64,
    /// K_vp.
    pub k_vp: f64,
    /// The via-point x_vp.
    pub via: [f64; 2],
    /// When the tip should pass it, s.
    pub t_via: f64,
    /// σ of the ILC error weighting exp(−(t − t_via)²/σ), eq. (21): 0.005 = 2 · (0.05 s)²,
    /// the paper's width 0.05 read as a standard deviation (see the module docs).
    pub sigma: f64,
    /// Damping λ of the pseudo-inverse IK (0.05: the arm starts straight, where the plain
    /// pseudo-inverse asks for joint steps of several radians; see `solve_ik`).
    pub ik_damping: f64,
    /// Damped pseudo-inverse steps per sample (1: one differential-IK step from the last
    /// joint path, as the paper describes).
    pub ik_iterations: usize,
    /// How ILC's corrected tip path becomes θ; see [`IlcMap`].
    pub ilc_map: IlcMap,
}

/// How the via-point task's ILC model maps the corrected tip path u(·, j+1) of eq. (15)
/// back to θ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IlcMap {
    /// The paper's: damped pseudo-inverse IK of the whole corrected path from the last
    /// joint path, then the least-squares refit of eq. (8) with τ, g and y₀ kept. The refit
    /// must reproduce the whole corrected path, bump included, so ILC bends the path
    /// locally around t_vp and each step adds acceleration (the fixed point costs about
    /// 1.2e3 at K_u = 0, 2.4× the best known 505.9).
    Refit,
    /// Norm-optimal ILC (Amann, Owens & Rogers 1996) with θ as the input: the next θ
    /// minimises ΔθᵀRΔθ + (θ + Δθ)ᵀS(θ + Δθ) subject to the linearised tip at t_vp moving by
    /// the correction δ = u(t_vp) − x(t_vp) exactly (the via sample is the only error
    /// sample: it is the only one the cost charges). With z = S̃θ, S̃ = (R + S)⁻¹S,
    /// Δθ = −z + (R + S)⁻¹Gᵀ(G (R + S)⁻¹ Gᵀ)⁻¹ (δ + G z),   θ_{j+1} = θ_j + Δθ.
    ///
    /// - G = ∂x(t_vp)/∂θ: the arm's Jacobian at the trial's posture times the DMP's position
    ///   response to unit weights at t_vp (the DMP is affine in θ).
    /// - S = blockdiag_i (w_i/Σw) K_u N I, the input penalty: eq. (19)'s parameter term, a
    ///   function of θ alone, so the step also sheds weight that does nothing for the tip
    ///   at t_vp (a Q-filter in parameter space; z = 0 when K_u = 0).
    /// - R = blockdiag_i (w_i/Σw) K_a AᵀA, with A the DMP's acceleration response
    ///   (N samples × K) and w_i = d + 1 − i: ΔθᵀRΔθ is the acceleration cost the change
    ///   alone would add, so the correction is the smoothest one that does the job.
    ///
    /// It uses the models [`IlcMap::Refit`] uses (the arm's Jacobian, the DMP) plus the
    /// weights of eq. (19). The correction is taken at t_vp itself, so use it with the ILC
    /// prediction shift 0 ([`ViaPoint::ilc_shift`]): the model already predicts how θ
    /// moves the tip there.
    #[default]
    NormOptimal,
}

impl Default for ViaPointConfig {
    fn default() -> Self {
        Self {
            dof: 10,
            link: 0.1,
            tau: 0.5,
            kernels: 5,
            dt: 0.001,
            every: 10,
            k_a: 0.1,
            k_u: 0.5,
            k_vp: 1e8,
            via: [0.5, 0.5],
            t_via: 0.3,
            sigma: 2.0 * 0.05 * 0.05,
            ik_damping: 0.05,
            ik_iterations: 1,
            ilc_map: IlcMap::NormOptimal,
        }
    }
}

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

/// The via-point task: a [`Task`] for simulation and the [`IlcModel`] that maps a corrected
/// end-effector path back to θ.
#[derive(Debug, Clone)]
pub struct ViaPoint {
    config: ViaPointConfig,
    arm: PlanarArm,
    policy: Arc<DmpPolicy>,
    theta_1: Params,
    joint_weights: Vec<f64>,
    via_index: usize,
    affine: Affine,
    /// The constant parts of the norm-optimal ILC step; `None` with [`IlcMap::Refit`].
    ilc_parts: Option<NormOptimalParts>,
}

/// The constant parts of [`IlcMap::NormOptimal`]: with p the position response at t_vp
/// and M_i = R_i + S_i joint i's block, `direction[i]` = M_i⁻¹ p, `gain[i]` = pᵀ M_i⁻¹ p
/// and `forget[i]` = M_i⁻¹ S_i.
#[derive(Debug, Clone, PartialEq)]
struct NormOptimalParts {
    direction: Vec<DVector<f64>>,
    gain: Vec<f64>,
    response: DVector<f64>,
    forget: Vec<DMatrix<f64>>,
}

impl NormOptimalParts {
    fn new(
        config: &ViaPointConfig,
        affine: &Affine,
        joint_weights: &[f64],
        via_index: usize,
    ) -> Result<Self, TaskError> {
        let k = config.kernels;
        let n = affine.position.nrows() as f64;
        let a = &affine.acceleration;
        let p = affine.position.row(via_index).transpose();
        let wsum: f64 = joint_weights.iter().sum();
        let mut direction = Vec::with_capacity(joint_weights.len());
        let mut gain = Vec::with_capacity(joint_weights.len());
        let mut forget = Vec::with_capacity(joint_weights.len());
        for w in joint_weights {
            let mut m = a.transpose() * a * config.k_a;
            for j in 0..k {
                m[(j, j)] += config.k_u * n;
            }
            m *= w / wsum;
            let chol = m.cholesky().ok_or_else(|| {
                TaskError::InvalidSetting(
                    "norm-optimal ILC needs a positive definite metric: k_a > 0 or k_u > 0".into(),
                )
            })?;
            let d = chol.solve(&p);
            gain.push(p.dot(&d));
            direction.push(d);
            forget.push(chol.inverse() * (config.k_u * n * w / wsum));
        }
        Ok(Self {
            direction,
            gain,
            response: p,
            forget,
        })
    }
}

/// Errors of the via-point task's set-up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TaskError {
    /// A setting is out of range.
    #[error("via-point task: {0}")]
    InvalidSetting(String),
    /// θ or a signal has the wrong size.
    #[error("via-point task: {what} has length {found}, expected {expected}")]
    DimensionMismatch {
        /// What.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Found length.
        found: usize,
    },
}

impl From<TaskError> for direx_core::Error {
    fn from(e: TaskError) -> Self {
        direx_core::Error::component(direx_core::Component::Task, e)
    }
}

impl ViaPoint {
    /// Builds the task: the arm, the DMP policy and θ₁ fitted to the minimum-jerk motion.
    pub fn new(config: ViaPointConfig) -> direx_core::Result<Self> {
        if config.dof == 0 || config.kernels == 0 || config.every == 0 || config.ik_iterations == 0
        {
            return Err(TaskError::InvalidSetting(
                "dof, kernels, every and ik_iterations must be >= 1".into(),
            )
            .into());
        }
        for (name, v) in [
            ("link", config.link),
            ("tau", config.tau),
            ("dt", config.dt),
            ("sigma", config.sigma),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(TaskError::InvalidSetting(format!(
                    "{name} must be finite and > 0, got {v}"
                ))
                .into());
            }
        }
        for (name, v) in [
            ("k_a", config.k_a),
            ("k_u", config.k_u),
            ("k_vp", config.k_vp),
            ("ik_damping", config.ik_damping),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(TaskError::InvalidSetting(format!(
                    "{name} must be finite and >= 0, got {v}"
                ))
                .into());
            }
        }
        let d = config.dof;
        let arm = PlanarArm::uniform(d, config.link);
        let goal = Self::goal_of(d);
        let gains = Gains::default();
        let kernels = Kernels::spaced(config.kernels, gains.alpha_x)?;
        // Minimum-jerk from 0 to the goal with analytic derivatives, every 1 ms.
        let n = (config.tau / config.dt).round() as usize;
        let t: Vec<f64> = (0..=n).map(|k| k as f64 * config.tau / n as f64).collect();
        let tau = config.tau;
        let s = |k: usize| t[k] / tau;
        let y = DMatrix::from_fn(n + 1, d, |k, j| {
            goal[j] * (10.0 * s(k).powi(3) - 15.0 * s(k).powi(4) + 6.0 * s(k).powi(5))
        });
        let yd = DMatrix::from_fn(n + 1, d, |k, j| {
            goal[j] * (30.0 * s(k).powi(2) - 60.0 * s(k).powi(3) + 30.0 * s(k).powi(4)) / tau
        });
        let ydd = DMatrix::from_fn(n + 1, d, |k, j| {
            goal[j] * (60.0 * s(k) - 180.0 * s(k).powi(2) + 120.0 * s(k).powi(3)) / (tau * tau)
        });
        let demo = Demo::new(t, y, yd, ydd)?;
        let options = FitOptions {
            gains,
            kernels,
            constraints: Default::default(),
            solver: Solver::Direct,
            phase: PhaseModel::Euler { dt: config.dt },
        };
        let dmp = fit(&demo, &options)?;
        let theta_1 = dmp.theta();
        let sampling = Sampling {
            dt: config.dt,
            every: config.every,
            include_start: false,
            duration: None,
        };
        let policy = DmpPolicy::new(dmp, sampling)?;
        let plan = Policy::plan(&policy, &theta_1)?;
        let via_index = plan.nearest_sample(config.t_via);
        let joint_weights: Vec<f64> = (1..=d).map(|i| (d + 1 - i) as f64).collect();
        let affine = Affine::of(&policy, d, config.kernels)?;
        let ilc_parts = match config.ilc_map {
            IlcMap::NormOptimal => Some(NormOptimalParts::new(
                &config,
                &affine,
                &joint_weights,
                via_index,
            )?),
            IlcMap::Refit => None,
        };
        Ok(Self {
            config,
            arm,
            policy: Arc::new(policy),
            theta_1,
            joint_weights,
            via_index,
            affine,
            ilc_parts,
        })
    }

    /// The goal posture: q_1 = π/(2d), q_i = π/d.
    pub fn goal_of(d: usize) -> Vec<f64> {
        (0..d)
            .map(|i| {
                if i == 0 {
                    PI / (2.0 * d as f64)
                } else {
                    PI / d as f64
                }
            })
            .collect()
    }

    /// The settings.
    pub fn config(&self) -> &ViaPointConfig {
        &self.config
    }

    /// The arm.
    pub fn arm(&self) -> &PlanarArm {
        &self.arm
    }

    /// The DMP policy (θ = the d × K weights, joint-major), shared by every learner of a run.
    pub fn policy(&self) -> &Arc<DmpPolicy> {
        &self.policy
    }

    /// θ₁.
    pub fn theta_1(&self) -> &Params {
        &self.theta_1
    }

    /// The index of the sample nearest t_vp, where the via-point term is charged.
    pub fn via_index(&self) -> usize {
        self.via_index
    }

    /// The ILC prediction shift that fits [`ViaPointConfig::ilc_map`]: 1 (eq. 15's
    /// e(k + 1)) for [`IlcMap::Refit`], 0 for [`IlcMap::NormOptimal`], whose model
    /// predicts the tip at t_vp itself (and requires 0, see [`IlcModel::required_shift`]).
    pub fn ilc_shift(&self) -> usize {
        self.required_shift().unwrap_or(1)
    }

    /// The weights w_i = d + 1 − i of the joints in eq. (19).
    pub(crate) fn joint_weights(&self) -> &[f64] {
        &self.joint_weights
    }

    /// The affine model of the DMP rollout.
    pub(crate) fn affine(&self) -> &Affine {
        &self.affine
    }

    /// The template DMP.
    pub fn dmp(&self) -> &Dmp {
        self.policy.dmp()
    }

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
            return Err(TaskError::DimensionMismatch {
                what: "theta",
                expected,
                found: theta.len(),
            }
            .into());
        }
        if plan.dof() != c.dof {
            return Err(TaskError::DimensionMismatch {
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
            let w = (-(plan.time[s] - c.t_via).powi(2) / c.sigma).exp();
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

impl ViaPoint {
    /// θ_j + Δθ of [`IlcMap::NormOptimal`] for the corrected path `u` of a trial with
    /// joint path `q_path` and parameters `theta`.
    fn norm_optimal(
        &self,
        u: &Signal,
        q_path: &Signal,
        theta: &Params,
    ) -> direx_core::Result<Params> {
        let c = &self.config;
        let Some(parts) = &self.ilc_parts else {
            return Err(TaskError::InvalidSetting(
                "the norm-optimal ILC step needs ilc_map = norm-optimal".into(),
            )
            .into());
        };
        let v = self.via_index;
        if v >= u.len() {
            return Err(TaskError::DimensionMismatch {
                what: "ILC signal rows (they must reach t_vp)",
                expected: v + 1,
                found: u.len(),
            }
            .into());
        }
        if theta.len() != c.dof * c.kernels {
            return Err(TaskError::DimensionMismatch {
                what: "trial theta",
                expected: c.dof * c.kernels,
                found: theta.len(),
            }
            .into());
        }
        let q: Vec<f64> = q_path.values.row(v).iter().copied().collect();
        let x = self.arm.tip(&q);
        let delta = Vector2::new(u.values[(v, 0)] - x[0], u.values[(v, 1)] - x[1]);
        if !(delta.iter().all(|d| d.is_finite()) && theta.iter().all(|t| t.is_finite())) {
            return Err(TaskError::InvalidSetting(
                "norm-optimal ILC: the corrected path, joint path or theta is not finite at t_vp"
                    .into(),
            )
            .into());
        }
        let jac = self.arm.jacobian(&q);
        // G M⁻¹ Gᵀ = Σ_i g_i J_i J_iᵀ (2 × 2), J_i the Jacobian's column i.
        let mut s = nalgebra::Matrix2::zeros();
        for (i, g) in parts.gain.iter().enumerate() {
            let ji = Vector2::new(jac[(0, i)], jac[(1, i)]);
            s += ji * ji.transpose() * *g;
        }
        let k = c.kernels;
        // z = (R + S)⁻¹ S θ, and δ + G z.
        let z: Vec<DVector<f64>> = parts
            .forget
            .iter()
            .enumerate()
            .map(|(i, f)| f * theta.rows(i * k, k))
            .collect();
        let mut delta = delta;
        for (i, zi) in z.iter().enumerate() {
            let pz = parts.response.dot(zi);
            delta += Vector2::new(jac[(0, i)], jac[(1, i)]) * pz;
        }
        let lambda = s.cholesky().map(|ch| ch.solve(&delta)).ok_or_else(|| {
            TaskError::InvalidSetting(format!(
                "norm-optimal ILC: the tip cannot move at t_vp in posture {q:?}"
            ))
        })?;
        let mut next = theta.clone();
        for (i, d) in parts.direction.iter().enumerate() {
            let scale = jac[(0, i)] * lambda[0] + jac[(1, i)] * lambda[1];
            for j in 0..k {
                next[i * k + j] += d[j] * scale - z[i][j];
            }
        }
        Ok(next)
    }
}

impl IlcModel for ViaPoint {
    /// θ for the corrected tip path `u`, by [`ViaPointConfig::ilc_map`]: the norm-optimal
    /// step from the trial's θ, or damped pseudo-inverse IK of `u` from the trial's joint
    /// path, then the least-squares refit (eq. 8) with τ, g and y₀ kept (the start posture
    /// at t = 0 is prepended so the fit sees where the motion begins).
    fn to_params(&self, u: &Signal, trial: &Trial) -> direx_core::Result<Params> {
        let q_path = trial
            .signal(JOINT_PATH)
            .ok_or(direx_core::Error::MissingSignal {
                name: JOINT_PATH,
                id: trial.id,
            })?;
        let c = &self.config;
        if u.len() != q_path.len() || u.dim() != 2 || q_path.dim() != c.dof {
            return Err(TaskError::DimensionMismatch {
                what: "ILC signal rows",
                expected: q_path.len(),
                found: u.len(),
            }
            .into());
        }
        if c.ilc_map == IlcMap::NormOptimal {
            return self.norm_optimal(u, q_path, &trial.theta);
        }
        let n = u.len();
        let mut t = Vec::with_capacity(n + 1);
        t.push(0.0);
        t.extend_from_slice(&q_path.stamps);
        let mut y = DMatrix::zeros(n + 1, c.dof);
        y.row_mut(0).copy_from_slice(self.dmp().start());
        for s in 0..n {
            let mut q = DVector::from_iterator(c.dof, q_path.values.row(s).iter().copied());
            let target = Vector2::new(u.values[(s, 0)], u.values[(s, 1)]);
            self.arm
                .solve_ik(&mut q, target, c.ik_iterations, c.ik_damping);
            y.row_mut(s + 1).copy_from_slice(q.as_slice());
        }
        Ok(self.dmp().refit(&t, &y, PhaseModel::Euler { dt: c.dt })?)
    }

    /// 0 for [`IlcMap::NormOptimal`] (its correction is read at t_vp itself); any shift
    /// for [`IlcMap::Refit`].
    fn required_shift(&self) -> Option<usize> {
        (self.config.ilc_map == IlcMap::NormOptimal).then_some(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goal_is_a_semicircle() {
        let task = ViaPoint::new(ViaPointConfig::default()).unwrap();
        let tip = task.arm().tip(&ViaPoint::goal_of(10));
        assert!(
            tip[0].abs() < 1e-12 && (tip[1] - 0.6392).abs() < 1e-3,
            "{tip}"
        );
    }

    #[test]
    fn cost_of_theta_1_matches_the_independent_cross_check() {
        // Issue figures from an independent implementation: 7.3544e6 in all (acceleration
        // 234.8, parameter 1.3810e6, via-point 5.9732e6); with K_u = 0, 5.9734e6.
        let task = ViaPoint::new(ViaPointConfig::default()).unwrap();
        let c = task.cost(task.theta_1()).unwrap();
        let near = |a: f64, b: f64| (a - b).abs() <= 0.01 * b;
        assert!(near(c.total, 7.3544e6), "{c:?}");
        assert!(
            near(c.acceleration, 234.8)
                && near(c.parameter, 1.3810e6)
                && near(c.via_point, 5.9732e6),
            "{c:?}"
        );
        let free = ViaPoint::new(ViaPointConfig {
            k_u: 0.0,
            ..Default::default()
        })
        .unwrap();
        assert!(near(free.cost(free.theta_1()).unwrap().total, 5.9734e6));
    }

    /// The tip path and joint path of θ, as a trial records them.
    fn paths(task: &ViaPoint, theta: &Params) -> (Signal, Signal) {
        let plan = task.policy().plan(theta).unwrap();
        let tip = DMatrix::from_fn(plan.len(), 2, |s, a| {
            task.arm().tip_of(plan.position.row(s).iter().copied())[a]
        });
        (
            Signal::new(plan.time.clone(), tip),
            Signal::new(plan.time.clone(), plan.position.clone()),
        )
    }

    /// R + S's quadratic form plus the S-term's linear part: what the step minimises.
    fn objective(task: &ViaPoint, theta: &Params, step: &DVector<f64>) -> f64 {
        let c = task.config();
        let (k, n) = (c.kernels, task.affine().position.nrows() as f64);
        let a = &task.affine().acceleration;
        let wsum: f64 = task.joint_weights.iter().sum();
        task.joint_weights
            .iter()
            .enumerate()
            .map(|(i, w)| {
                let d = step.rows(i * k, k);
                let next = theta.rows(i * k, k) + d;
                w / wsum * (c.k_a * (a * d).norm_squared() + c.k_u * n * next.norm_squared())
            })
            .sum()
    }

    /// Checks the norm-optimal step from `theta` for the tip correction `delta` at t_vp: the
    /// linearised tip moves by exactly `delta`, and the step is the least-cost one that
    /// does (the objective's gradient has no component in the null space of G, the KKT
    /// condition, and moving within that null space costs more). Returns the step.
    fn check_norm_optimal(task: &ViaPoint, theta: &Params, delta: [f64; 2]) -> DVector<f64> {
        let k_u = task.config().k_u;
        let (tip, q_path) = paths(task, theta);
        let v = task.via_index();
        let mut u = tip.clone();
        u.values[(v, 0)] += delta[0];
        u.values[(v, 1)] += delta[1];
        let step = task.norm_optimal(&u, &q_path, theta).unwrap() - theta;
        let q: Vec<f64> = q_path.values.row(v).iter().copied().collect();
        let jac = task.arm().jacobian(&q);
        let p = task.affine().position.row(v).transpose();
        let g = DMatrix::from_fn(2, 50, |a, i| jac[(a, i / 5)] * p[i % 5]);
        let predicted = &g * &step;
        for (got, want) in predicted.iter().zip(delta) {
            assert!((got - want).abs() < 1e-9, "K_u = {k_u}: {predicted}");
        }
        let null = DMatrix::<f64>::identity(50, 50)
            - g.transpose() * (&g * g.transpose()).try_inverse().unwrap() * &g;
        let h = 1e-3;
        let gradient = DVector::from_fn(50, |i, _| {
            let mut e = DVector::zeros(50);
            e[i] = h;
            (objective(task, theta, &(&step + &e)) - objective(task, theta, &(&step - &e)))
                / (2.0 * h)
        });
        let tangential = (&null * &gradient).norm();
        assert!(
            tangential < 1e-6 * gradient.norm().max(1.0),
            "K_u = {k_u}: {tangential} of {}",
            gradient.norm()
        );
        let best = objective(task, theta, &step);
        for seed in 0..5 {
            let raw = DVector::from_fn(50, |i, _| ((i * 7 + seed * 13) as f64).sin());
            let other = &step + &null * raw * 1e-2;
            assert!(objective(task, theta, &other) > best, "K_u = {k_u}");
        }
        step
    }

    fn task_with(k_u: f64) -> ViaPoint {
        ViaPoint::new(ViaPointConfig {
            k_u,
            ..Default::default()
        })
        .unwrap()
    }

    #[test]
    fn norm_optimal_step_moves_the_tip_by_the_correction_at_least_cost() {
        for k_u in [0.0, 0.5] {
            let task = task_with(k_u);
            let theta = task.theta_1().clone();
            let delta = [2e-4, -1e-4];
            let step = check_norm_optimal(&task, &theta, delta);
            // Without the parameter term the step is small, and the real rollout's tip
            // moves by the correction too, to first order.
            if k_u == 0.0 {
                let v = task.via_index();
                let (tip, _) = paths(&task, &theta);
                let (moved, _) = paths(&task, &(&theta + step));
                for (a, want) in delta.iter().enumerate() {
                    let got = moved.values[(v, a)] - tip.values[(v, a)];
                    assert!((got - want).abs() < 1e-2 * 2e-4, "{got}");
                }
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        #[test]
        fn norm_optimal_step_is_optimal_anywhere(
            k_u in proptest::sample::select(vec![0.0, 0.1, 0.5]),
            dx in -0.05f64..0.05,
            dy in -0.05f64..0.05,
            offsets in proptest::collection::vec(-100.0f64..100.0, 50),
        ) {
            let task = task_with(k_u);
            let theta = task.theta_1() + DVector::from_vec(offsets);
            check_norm_optimal(&task, &theta, [dx, dy]);
        }
    }

    #[test]
    fn norm_optimal_rejects_short_or_non_finite_signals() {
        let task = ViaPoint::new(ViaPointConfig::default()).unwrap();
        let theta = task.theta_1().clone();
        let (tip, q_path) = paths(&task, &theta);
        let short = |s: &Signal| Signal::new(s.stamps[..10].to_vec(), s.values.rows(0, 10).into());
        let e = task
            .norm_optimal(&short(&tip), &short(&q_path), &theta)
            .unwrap_err();
        assert!(e.to_string().contains("must reach t_vp"), "{e}");
        let mut bad = tip.clone();
        bad.values[(task.via_index(), 1)] = f64::NAN;
        let e = task.norm_optimal(&bad, &q_path, &theta).unwrap_err();
        assert!(e.to_string().contains("not finite"), "{e}");
        let e = task
            .norm_optimal(&tip, &q_path, &DVector::zeros(3))
            .unwrap_err();
        assert!(e.to_string().contains("trial theta"), "{e}");
    }

    #[test]
    fn norm_optimal_ilc_needs_a_metric() {
        let e = ViaPoint::new(ViaPointConfig {
            k_a: 0.0,
            k_u: 0.0,
            ..Default::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("k_a > 0 or k_u > 0"), "{e}");
        // The paper's map needs none.
        assert!(
            ViaPoint::new(ViaPointConfig {
                k_a: 0.0,
                k_u: 0.0,
                ilc_map: IlcMap::Refit,
                ..Default::default()
            })
            .is_ok()
        );
    }
}
