//! The via-point task's settings and how its ILC correction becomes θ.

use crate::error::TaskError;
use direx_core::validate::{Check, Valid, at_least, finite, non_negative, positive, require};
use direx_policies::limits;
use serde::{Deserialize, Serialize};

/// The via-point task's settings: every number that defines the benchmark. Read from
/// JSON (`--config`, `--set key=value`); absent keys keep their defaults, unknown keys are
/// rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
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
    /// the paper's width 0.05 read as a standard deviation (see the module docs); 0.05 is
    /// the literal reading.
    pub ilc_sigma: f64,
    /// Damping λ of the pseudo-inverse IK (0.05: the arm starts straight, where the plain
    /// pseudo-inverse asks for joint steps of several radians; see `solve_ik`).
    pub ik_damping: f64,
    /// Damped pseudo-inverse steps per sample (1: one differential-IK step from the last
    /// joint path, as the paper describes).
    pub ik_iterations: usize,
    /// How ILC's corrected tip path becomes θ; see [`IlcMap`].
    pub ilc_map: IlcMap,
    /// The norm-optimal map's objective; see [`IlcObjective`].
    pub ilc_objective: IlcObjective,
    /// For the reference optimum only: the weight of the requirement to end at rest at the
    /// goal ([`Finish`](super::Finish)); `None` (the default) leaves the cost as the paper
    /// defines it.
    pub optimum_finish: Option<f64>,
}

/// How the via-point task's ILC model maps the corrected tip path u(·, j+1) of eq. (15)
/// back to θ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IlcMap {
    /// The paper's: damped pseudo-inverse IK of the whole corrected path from the last
    /// joint path, then the least-squares refit of eq. (8) with τ, g and y₀ kept. The refit
    /// must reproduce the whole corrected path, bump included, so ILC bends the path
    /// locally around t_vp and each step adds acceleration (measured in the README).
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
    /// prediction shift 0 ([`ViaPoint::ilc_shift`](super::ViaPoint::ilc_shift)): the model already predicts how θ
    /// moves the tip there.
    #[default]
    NormOptimal,
}

/// What the norm-optimal ILC step ([`IlcMap::NormOptimal`]) minimises subject to the
/// linearised tip at t_vp moving by the correction δ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IlcObjective {
    /// The part of eq. (19) that depends on the plan alone, at the next θ: the acceleration
    /// term Σ_i (w_i/Σw) K_a ‖A θ_i + q̈⁰_i‖² (q̈⁰ the rollout at θ = 0) and the parameter
    /// term, both known exactly to the learner. Only the via-point term needs the robot, and
    /// the step drives it by δ; so at the fixed point (δ = 0: the tip on the via-point)
    /// θ minimises the plan's cost among the θ that put the tip there, the optimum of the
    /// whole cost up to the via-point penalty's finite weight. The default.
    #[default]
    PlanCost,
    /// The acceleration the change alone would add, ΔθᵀRΔθ, plus the parameter term at the
    /// next θ (the step before [`IlcObjective::PlanCost`]): its fixed point is the path
    /// through the via-point nearest θ₁ in that metric, not the cheapest one.
    Change,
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
            ilc_sigma: 2.0 * 0.05 * 0.05,
            ik_damping: 0.05,
            ik_iterations: 1,
            ilc_map: IlcMap::NormOptimal,
            ilc_objective: IlcObjective::PlanCost,
            optimum_finish: None,
        }
    }
}

impl ViaPointConfig {
    /// Validates every setting (counts ≥ 1, lengths and times > 0, weights ≥ 0, the
    /// via-point finite and t_via within the motion, a positive definite norm-optimal
    /// metric) into the form [`ViaPoint::new`](super::ViaPoint::new) takes.
    pub fn check(self) -> Result<Valid<Self>, TaskError> {
        Check::check(self)
    }
}

impl Check for ViaPointConfig {
    type Error = TaskError;

    fn validate(&self) -> Result<(), TaskError> {
        at_least("dof", self.dof, 1)?;
        at_least("kernels", self.kernels, 1)?;
        at_least("every", self.every, 1)?;
        at_least("ik_iterations", self.ik_iterations, 1)?;
        positive("link", self.link)?;
        positive("tau", self.tau)?;
        positive("dt", self.dt)?;
        positive("ilc_sigma", self.ilc_sigma)?;
        non_negative("k_a", self.k_a)?;
        non_negative("k_u", self.k_u)?;
        non_negative("k_vp", self.k_vp)?;
        non_negative("ik_damping", self.ik_damping)?;
        finite("via", &self.via)?;
        require(
            "dof",
            "at most 1000 (limits::MAX_DOF)",
            self.dof as f64,
            self.dof <= limits::MAX_DOF,
        )?;
        require(
            "kernels",
            "at most 10000 (limits::MAX_KERNELS)",
            self.kernels as f64,
            self.kernels <= limits::MAX_KERNELS,
        )?;
        // The demonstration is tabulated every dt over τ before the DMP's own checks run.
        let steps = limits::count(
            "tau / dt",
            "1 to 1e7 Euler steps (limits::MAX_STEPS)",
            (self.tau / self.dt).round(),
            limits::MAX_STEPS,
        )?;
        limits::table(
            "(tau / dt + 1) × dof",
            "at most 5e7 values (limits::MAX_TABLE_VALUES)",
            steps + 1,
            self.dof,
        )?;
        require(
            "t_via",
            "within (0, tau]",
            self.t_via,
            self.t_via > 0.0 && self.t_via <= self.tau,
        )?;
        if let Some(w) = self.optimum_finish {
            positive("optimum_finish", w)?;
        }
        if self.ilc_map == IlcMap::NormOptimal && self.k_a == 0.0 && self.k_u == 0.0 {
            return Err(TaskError::Rule(
                "norm-optimal ILC needs a positive definite metric: k_a > 0 or k_u > 0",
            ));
        }
        Ok(())
    }
}
