//! The multi-DOF via-point task of Theodorou et al. (2010) as used in the paper's §4.1.
//!
//! # Definition (all defaults are [`ViaPointConfig`] fields)
//! - Planar arm, d = 10 revolute joints, links 0.1 m, relative joint angles.
//! - Start q = 0 (straight along +x); goal q_1 = π/(2d), q_i = π/d for i ≥ 2 (a semicircle,
//!   tip ≈ (0, 0.639)).
//! - One DMP per joint, eqs. (2)–(6): α_z = 25, β_z = α_z/4, α_x = −ln 0.01, 5 kernels placed
//!   by [`Kernels::spaced`], τ = 0.5 s, y₀ = start, g = goal, no (g − y₀) scaling; explicit
//!   Euler at 1 ms, sampled every 10 ms at t = 0.01 … 0.50 (50 samples); q̈ is the DMP's
//!   own acceleration. θ = the 50 weights, joint-major.
//! - θ₁: the weights fitted by eq. (8) to the minimum-jerk joint trajectory from start to
//!   goal over τ, sampled every dt = 1 ms with analytic derivatives, regressing on the phase
//!   the Euler rollout has ([`PhaseModel::Euler`]) so that fit and rollout agree.
//! - Cost, eqs. (19)–(20): Σ over the 50 samples of
//!   r(t) = Σ_i (d+1−i)(K_a q̈_i(t)² + K_u θ_iᵀθ_i) / Σ_i (d+1−i), K_a = 0.1, K_u = 0.5, plus
//!   K_vp ‖(0.5, 0.5) − x(0.3 s)‖², K_vp = 1e8, at the sample at 0.3 s. Parts reported:
//!   `acceleration`, `parameter`, `via_point`.
//! - ILC, eq. (21): e(t) = (x_vp − x(t)) exp(−(t − 0.3)²/σ) on the end-effector path,
//!   corrected by eq. (15); [`ViaPointConfig::ilc_map`] says how the corrected path becomes
//!   θ. [`IlcMap::NormOptimal`] (the default) takes the step in θ that minimises the plan's
//!   own cost terms (acceleration and parameters, known exactly) plus the via-point term
//!   with the measured correction through the linearised tip ([`IlcObjective::PlanCost`]),
//!   or, with [`IlcObjective::Change`], the smallest step measured by the acceleration it
//!   adds and the parameter cost it leaves that moves the tip at t_vp by the correction.
//!   [`IlcMap::Refit`] is the paper's: the corrected path goes to joint
//!   space by damped Jacobian pseudo-inverse IK from the last joint path, then the weights
//!   are refitted with τ and g kept.
//!
//! # Why the default ILC map is not the paper's refit
//! The refit must reproduce the whole corrected path, so each ILC step bends the path
//! locally around t_vp: the path passes the via-point at a high acceleration cost, and with
//! K_u > 0 every step buys a lower via-point term with larger weights. The norm-optimal map
//! uses the same models (the arm's Jacobian, the DMP) plus the weights of eq. (19), moves
//! only what the cost charges, and keeps the paper's gains κ = 1, η = 0.4. Both are
//! measured side by side in the README.
//!
//! # The width of the ILC weighting (a deliberate reading of the paper)
//! The paper says "the width of the weighing function is defined by σ = 0.05". Read as the
//! denominator of eq. (21), that window is still large at t = 0 and at t = 0.5 s: ILC then
//! pulls the start and the end of the path toward the via-point too, where y₀ and g are
//! fixed and the phase x (which multiplies the forcing term) is small, and the refit's
//! weights grow without bound. We read the width as the Gaussian's standard deviation,
//! 0.05 s, i.e. the denominator 2 · 0.05² = 0.005 (the default of
//! [`ViaPointConfig::ilc_sigma`]): the pull is confined to 0.2–0.4 s and ILC converges
//! onto the via-point. `--set ilc_sigma=0.05` restores the literal reading. The window
//! matters to [`IlcMap::Refit`] only: the norm-optimal map reads the corrected path at
//! t_vp, where the window is 1.
//!
//! # Layout
//! [`config`] (settings, ILC maps), `cost` (eqs. 19–20 and the [`Task`](direx_core::Task)),
//! `ilc` (the [`IlcModel`]), `affine` (the DMP as an affine map of θ),
//! [`optimum`] (the model-based reference optimum) and `experiment` (its
//! [`Experiment`](crate::experiment::Experiment): presets, figures).

mod affine;
pub mod config;
mod cost;
mod experiment;
mod ilc;
pub mod optimum;

pub use config::{IlcMap, IlcObjective, ViaPointConfig};
pub use cost::ViaPointCost;
pub use optimum::{Finish, Optimum, OptimumOptions};

use crate::arm::PlanarArm;
use affine::Affine;
use direx_core::validate::Valid;
use direx_core::{IlcModel, Params, Policy};
use direx_policies::{
    Demo, Dmp, DmpPolicy, FitOptions, Gains, Kernels, PhaseModel, Sampling, Solver, fit,
};
use ilc::NormOptimalParts;
use nalgebra::DMatrix;
use std::f64::consts::PI;
use std::sync::Arc;

/// The joint path of a trial, samples × d: the signal ILC's inverse kinematics starts from.
pub const JOINT_PATH: &str = "viapoint.q";

/// The via-point task: a [`Task`](direx_core::Task) for simulation and the [`IlcModel`] that maps a corrected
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

impl ViaPoint {
    /// Builds the task from checked settings ([`ViaPointConfig::check`]): the arm, the DMP
    /// policy and θ₁ fitted to the minimum-jerk motion.
    pub fn new(config: Valid<ViaPointConfig>) -> direx_core::Result<Self> {
        let config = config.into_inner();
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
    fn joint_weights(&self) -> &[f64] {
        &self.joint_weights
    }

    /// The affine model of the DMP rollout.
    fn affine(&self) -> &Affine {
        &self.affine
    }

    /// The template DMP.
    pub fn dmp(&self) -> &Dmp {
        self.policy.dmp()
    }
}
