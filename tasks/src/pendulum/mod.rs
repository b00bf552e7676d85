//! The pendulum task of the paper's §4.2: a pendulum hangs from the wrist of a compliant
//! robot, and the robot must find the command that makes the pendulum trace a square.
//!
//! # Definition (all defaults are [`PendulumConfig`] fields)
//! - Wrist: a Cartesian point mass in the horizontal plane under impedance control,
//!   m_r p̈ = K (p_r − p) − D ṗ + F_xy, m_r = 2 kg, K = 500 N/m, D = 2 · 0.7 · √(K m_r);
//!   F_xy is the rod's force on the wrist.
//! - Pendulum: a point mass m = 0.2 kg on a massless rod l = 0.4 m, spherical (two angles
//!   a, b), g = 9.81, no friction; the coupled Lagrange equations of q = (x, y, a, b) with
//!   the 4 × 4 mass matrix solved at every stage (see `sim`), classical RK4 at 1 kHz. The
//!   bob's horizontal projection is p_p.
//! - Reference p_d: the square (0,0) → (0.3,0) → (0.3,0.3) → (0,0.3) → (0,0) at 0.6 m/s
//!   (2 s), then still at (0,0) for 1 s. The system starts at rest, hanging, p = p_r(0).
//! - Command and error: p_r as 300 samples at t_k = 0.01 k, linearly interpolated at the RK4
//!   stage times and held after 2.99 s; p_p(k) read at t_k; e(k) = p_d(k) − p_p(k); the
//!   cost is C = Σ_k ‖e(k)‖, one cost step per sample. Parts reported: `square` (t < 2 s),
//!   `hold` (t ≥ 2 s) and `max_error` (the largest ‖e(k)‖).
//! - Policy: per axis p_r(t_k) = p_r(0) + Σ_i w_i (φ_i(t_k) − φ_i(0)), with φ_i normalised
//!   Gaussians in time (40 per axis, centres evenly spaced over the command's span, width
//!   one spacing as the standard deviation; normalised values below 1e-100 are taken as 0,
//!   which changes no command and keeps the arithmetic out of the slow subnormal range).
//!   Subtracting φ_i(0) keeps the start p_r(0) fixed exactly for every θ. θ = the 80
//!   weights, x-axis first. θ₁ is the least-squares fit of p_r = p_d ("initially the
//!   robot reference was the desired pendulum path").
//!
//! # ILC ([`PendulumIlcMap`])
//! The paper's rule, p_r(k, j+1) = κ p_r(k, j) + ν e(k + 1, j) with κ = 1, ν = 0.5, diverges
//! on this plant: the pendulum mode is barely damped and the update amplifies everything
//! above the mode's frequency. It stays reachable as [`PendulumIlcMap::Paper`], with the lead
//! (`ilc_lead` samples) and an optional zero-phase low-pass Q-filter on the correction
//! (`ilc_q_cutoff`), the corrected command fitted back to θ by least squares.
//! [`PendulumIlcMap::NormOptimal`] is a norm-optimal ILC on a *nominal* model: the LTI
//! linearisation of wrist + pendulum about the hanging rest, with the nominal parameters of
//! [`PendulumConfig::model`] (never the simulator itself, whose parameters may differ),
//! lifted over the 300 samples and composed with the kernel basis. Each step moves θ by the
//! least-squares change that the model predicts corrects η e, regularised by
//! `ilc_regularisation`. [`PendulumIlcMap::NormOptimalTv`] takes the same step with the
//! model's equations (nominal parameters) linearised along the model's own response to the
//! trial's command instead, which follows the swinging pendulum far better at the price of
//! a model rollout and a Jacobian per step. The default, [`PendulumIlcMap::TrustRegion`],
//! steps from the best directed trial to where the linearised model predicts the cost
//! Σ‖e‖ itself is lowest within a trust region that the trials' outcomes size (the `trust`
//! module), so its fixed point is a stationary point of the cost rather than of a weighted
//! least-squares surrogate; with `ilc_model_steps` it takes several such steps a trial on
//! the nominal model corrected by the measured error. [`Pendulum::reference_optimum`] is
//! the same kind of step, its region in the linearised path's norm (`scp_metric`), run on
//! the simulated plant itself to convergence: the yardstick. The README reports every
//! map, measured, and the robustness to a plant whose every parameter is off by ±20 % from
//! the model's.

mod experiment;
mod ltv;
mod model;
mod optimum;
pub mod sim;
mod trust;

pub use optimum::{PendulumOptimum, PendulumOptimumOptions};
pub use sim::{Physical, Response};

use crate::error::TaskError;
use direx_core::validate::{Check, Valid, at_least, non_negative, positive, require};
use direx_core::{
    IlcModel, LinearBasis, Outcome, Params, Plan, Policy, Signal, StreamRng, Task, Trial, signal,
};
use direx_policies::limits;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use sim::Dynamics;
use std::sync::Arc;

/// The commanded wrist path p_r of a trial, samples × 2.
pub const COMMAND: &str = "pendulum.command";
/// The measured bob path p_p of a trial, samples × 2.
pub const BOB: &str = "pendulum.bob";
/// The measured wrist path p of a trial, samples × 2.
pub const WRIST: &str = "pendulum.wrist";

/// How the pendulum's ILC turns the tracking error into the next θ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PendulumIlcMap {
    /// The paper's: p_r ← κ p_r + η e(k + lead) on the command samples (optionally
    /// low-pass filtered), then θ by the least-squares fit with the start kept.
    Paper,
    /// Norm-optimal on the nominal linear model: Δθ minimises ‖η e − G Φ Δθ‖² + λ‖Δθ‖²,
    /// G the lifted nominal plant (command samples → bob samples), Φ the kernel basis.
    NormOptimal,
    /// Norm-optimal on the nominal model linearised along the trial: the same step with the
    /// time-varying J = ∂p_p/∂θ of the model's equations (nominal parameters) along the
    /// model's response to the trial's command, or along the states estimated from the
    /// measured paths ([`PendulumConfig::ilc_tv_states`]).
    NormOptimalTv,
    /// The step that lowers the cost Σ‖e‖ itself as the nominal model predicts it, from the
    /// best directed trial, within a trust region the trials size (see the `trust`
    /// module): by default `ilc_model_steps` subproblems of sequential convex programming
    /// on the nominal model corrected by the trial's measured error and slope; with
    /// `ilc_model_steps = 0` one subproblem min Σₖ ‖eₖ − Jₖ Δθ‖ s.t. ‖Δθ‖ ≤ ρ with J the
    /// nominal model's time-varying linearisation along the trial. Its fixed point is a
    /// stationary point of the cost when the model is the plant. The default.
    #[default]
    TrustRegion,
}

/// Which states the time-varying ILC linearises the nominal model along.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TvStates {
    /// The nominal model's own response to the trial's command (its states are exact
    /// and consistent with the model, whatever the plant does).
    #[default]
    Model,
    /// The states estimated from the measured wrist and bob paths, with the model's rod
    /// length for the angles and central differences for the velocities.
    Measured,
}

/// How the trust-region map's model steps correct the nominal model's slope at the base
/// trial θ_b (the M of the `trust` module's ê(θ) = e_model(θ) + e_b − e_model(θ_b) +
/// M (θ − θ_b)). Read from `"estimated"`, `"exact"` or `"none"`; the earlier boolean
/// setting's `true` and `false` still read as `Exact` and `None`, what they meant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelSlope {
    /// M = J_est(model paths) − J_est(measured paths): the model's Jacobian along states
    /// estimated from its own simulated wrist and bob paths for θ_b's command, minus the
    /// same estimate from the measured paths. One estimator on both sides, so its error
    /// cancels: M is 0 on a plant equal to the model and otherwise what the measured
    /// states change in the linearisation.
    #[default]
    Estimated,
    /// M = J_model(θ_b) − J_est(measured paths), the model simulator's exact Jacobian
    /// minus the measured-states one: the corrected slope at θ_b is the measured-states
    /// Jacobian itself, estimator error included.
    Exact,
    /// M = 0: the error term only (a zeroth-order modifier; the slope is the model's).
    None,
}

impl<'de> Deserialize<'de> for ModelSlope {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Flag(bool),
            Name(String),
        }
        const NAMES: &[&str] = &["estimated", "exact", "none"];
        match Raw::deserialize(d)? {
            Raw::Flag(true) => Ok(Self::Exact),
            Raw::Flag(false) => Ok(Self::None),
            Raw::Name(name) => match name.as_str() {
                "estimated" => Ok(Self::Estimated),
                "exact" => Ok(Self::Exact),
                "none" => Ok(Self::None),
                other => Err(serde::de::Error::unknown_variant(other, NAMES)),
            },
        }
    }
}

/// The pendulum task's settings: every number that defines the benchmark.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PendulumConfig {
    /// The simulated plant.
    pub plant: Physical,
    /// The nominal model the model-based ILC uses (the plant's nominal values by default).
    pub model: Physical,
    /// The square's side, m.
    pub side: f64,
    /// The speed along the square, m/s.
    pub speed: f64,
    /// How long the pendulum must stay still at the end, s.
    pub hold: f64,
    /// Command samples.
    pub samples: usize,
    /// Time between command samples, s.
    pub sample_dt: f64,
    /// RK4 steps per command sample (10: 1 kHz).
    pub steps_per_sample: usize,
    /// Kernels per axis.
    pub kernels: usize,
    /// Kernel standard deviation in units of the centre spacing.
    pub kernel_width: f64,
    /// How ILC's correction becomes θ.
    pub ilc_map: PendulumIlcMap,
    /// The paper's map: the lead in samples of e(k + lead).
    pub ilc_lead: usize,
    /// The paper's map: cut-off of a zero-phase first-order low-pass on the correction, Hz
    /// (`null`: none).
    pub ilc_q_cutoff: Option<f64>,
    /// The norm-optimal maps: λ relative to the mean diagonal of the weighted normal matrix
    /// ((GΦ)ᵀW(GΦ), or JᵀWJ for the time-varying map); `null` is the map's own default, 1
    /// for `norm-optimal`, 0.5 for `norm-optimal-tv` along the model's states and 0.1 along
    /// the measured ones (each tuned for its map, see the README).
    pub ilc_regularisation: Option<f64>,
    /// The time-varying and trust-region maps: which states they linearise the model along
    /// (`null`: the map's own default, the model's states for `norm-optimal-tv` and the
    /// measured ones for `trust-region`, each the better on the ±20 % plants, see the
    /// README).
    pub ilc_tv_states: Option<TvStates>,
    /// The norm-optimal map: weight each sample's squared error by 1/(‖e(k)‖ + ε) with this
    /// ε in metres, so that the step lowers Σ‖e‖ (the cost) rather than Σ‖e‖² (iteratively
    /// reweighted least squares); `null` weighs every sample alike.
    pub ilc_l1_epsilon: Option<f64>,
    /// `direx optimum pendulum`: the most subproblems the reference optimum solves.
    pub optimum_iterations: usize,
    /// The trust-region map: the first radius on ‖Δθ‖, m (without model steps).
    pub ilc_trust_radius: f64,
    /// The trust-region map: hand over to random exploration after this many directed
    /// trials in a row that do not lower the best cost (each shrinks the region).
    pub ilc_patience: usize,
    /// The trust-region map: subproblems solved on the nominal model between two trials
    /// (sequential convex programming on the model corrected by the base trial's measured
    /// error and slope, within the trials' region; see the `trust` module, and
    /// docs/experiments/pendulum.md for what each setting measured); 0 takes one
    /// linearised step along the measured states instead (the map before model steps).
    pub ilc_model_steps: usize,
    /// The model steps' slope correction ([`ModelSlope`]).
    pub ilc_model_slope: ModelSlope,
    /// The model steps' first trials' region, m: every iterate within this ‖θ − θ_b‖ of
    /// the base trial. `null` (the default) leaves the steps unbounded, apart from their
    /// own trust region, until a directed trial fails to lower the best cost; the region
    /// then starts at a quarter of that trial's step and follows the trials as without
    /// model steps.
    pub ilc_model_radius: Option<f64>,
    /// The trust region's norm of the reference optimum and of the model steps:
    /// ‖Δ‖² = ‖JΔ‖² / s + μ‖Δ‖² with this μ (s the mean diagonal of JᵀJ); `null` bounds
    /// ‖Δθ‖.
    pub scp_metric: Option<f64>,
}

impl PendulumConfig {
    /// The states the time-varying and trust-region maps linearise along: `ilc_tv_states`,
    /// or the map's default.
    pub fn tv_states(&self) -> TvStates {
        self.ilc_tv_states.unwrap_or(match self.ilc_map {
            PendulumIlcMap::TrustRegion => TvStates::Measured,
            _ => TvStates::Model,
        })
    }

    /// The norm-optimal maps' relative λ: `ilc_regularisation`, or the map's default.
    pub fn regularisation(&self) -> f64 {
        self.ilc_regularisation
            .unwrap_or(match (self.ilc_map, self.tv_states()) {
                (PendulumIlcMap::NormOptimalTv, TvStates::Model) => 0.5,
                (PendulumIlcMap::NormOptimalTv, TvStates::Measured) => 0.1,
                _ => 1.0,
            })
    }
}

impl Default for PendulumConfig {
    fn default() -> Self {
        Self {
            plant: Physical::default(),
            model: Physical::default(),
            side: 0.3,
            speed: 0.6,
            hold: 1.0,
            samples: 300,
            sample_dt: 0.01,
            steps_per_sample: 10,
            kernels: 40,
            kernel_width: 1.0,
            ilc_map: PendulumIlcMap::TrustRegion,
            ilc_lead: 1,
            ilc_q_cutoff: None,
            ilc_regularisation: None,
            ilc_tv_states: None,
            ilc_l1_epsilon: Some(0.01),
            optimum_iterations: 3000,
            ilc_trust_radius: 0.1,
            ilc_patience: 3,
            ilc_model_steps: 20,
            ilc_model_slope: ModelSlope::Estimated,
            ilc_model_radius: None,
            scp_metric: Some(1e-3),
        }
    }
}

fn check_physical(p: &Physical) -> Result<(), direx_core::Invalid> {
    positive("m_r", p.m_r)?;
    non_negative("k", p.k)?;
    non_negative("zeta", p.zeta)?;
    positive("m", p.m)?;
    positive("l", p.l)?;
    non_negative("g", p.g)?;
    Ok(())
}

impl PendulumConfig {
    /// Validates every setting into the form [`Pendulum::new`] takes.
    pub fn check(self) -> Result<Valid<Self>, TaskError> {
        Check::check(self)
    }
}

impl Check for PendulumConfig {
    type Error = TaskError;

    fn validate(&self) -> Result<(), TaskError> {
        check_physical(&self.plant)?;
        check_physical(&self.model)?;
        positive("model k", self.model.k)?;
        positive("side", self.side)?;
        positive("speed", self.speed)?;
        non_negative("hold", self.hold)?;
        at_least("samples", self.samples, 2)?;
        // The ILC's lifted model G is samples × samples.
        limits::table(
            "samples × samples",
            "at most 5e7 values of the ILC's lifted model (limits::MAX_TABLE_VALUES)",
            self.samples,
            self.samples,
        )?;
        positive("sample_dt", self.sample_dt)?;
        at_least("steps_per_sample", self.steps_per_sample, 1)?;
        // One rollout integrates samples × steps_per_sample RK4 steps.
        limits::count(
            "samples × steps_per_sample",
            "at most 1e7 RK4 steps per rollout (limits::MAX_STEPS)",
            self.samples as f64 * self.steps_per_sample as f64,
            limits::MAX_STEPS,
        )?;
        at_least("kernels", self.kernels, 2)?;
        require(
            "kernels",
            "<= samples",
            self.kernels as f64,
            self.kernels <= self.samples,
        )?;
        positive("kernel_width", self.kernel_width)?;
        // The kernels' 1/(2σ²), σ = kernel_width × the centres' spacing, must be finite: a
        // tiny width or sample_dt would make every activation 0/0.
        let spacing = (self.samples - 1) as f64 * self.sample_dt / (self.kernels - 1) as f64;
        let sigma = self.kernel_width * spacing;
        require(
            "kernel_width × sample_dt",
            "large enough that the kernels' 1/(2 sigma^2) is finite, sigma = kernel_width × the centres' spacing",
            sigma,
            (0.5 / (sigma * sigma)).is_finite(),
        )?;
        if let Some(f) = self.ilc_q_cutoff {
            positive("ilc_q_cutoff", f)?;
        }
        if let Some(r) = self.ilc_regularisation {
            positive("ilc_regularisation", r)?;
        }
        if let Some(eps) = self.ilc_l1_epsilon {
            positive("ilc_l1_epsilon", eps)?;
        }
        positive("ilc_trust_radius", self.ilc_trust_radius)?;
        if let Some(r) = self.ilc_model_radius {
            positive("ilc_model_radius", r)?;
        }
        at_least("optimum_iterations", self.optimum_iterations, 1)?;
        at_least("ilc_patience", self.ilc_patience, 1)?;
        if let Some(mu) = self.scp_metric {
            positive("scp_metric", mu)?;
        }
        require(
            "ilc_lead",
            "< samples",
            self.ilc_lead as f64,
            self.ilc_lead < self.samples,
        )?;
        Ok(())
    }
}

/// The desired bob path p_d at time t: the square at `speed`, then still at the start.
pub fn reference(side: f64, speed: f64, t: f64) -> [f64; 2] {
    let s = (speed * t).clamp(0.0, 4.0 * side);
    let leg = (s / side).floor().min(3.0);
    let f = s - leg * side;
    match leg as usize {
        0 => [f, 0.0],
        1 => [side, f],
        2 => [side - f, side],
        _ => [0.0, side - f],
    }
}

/// Normalised activations below this are set to 0. They change no command by even an ulp,
/// but their products (the ILC's sensitivities and Gram entries, PI²'s projections) would
/// reach the subnormal range, where each arithmetic operation is about a hundred times
/// slower.
const NEGLIGIBLE: f64 = 1e-100;

/// The kernel basis of the command: normalised Gaussians in time, minus their value at 0.
#[derive(Debug, Clone)]
pub struct PendulumPolicy {
    times: Vec<f64>,
    centers: Vec<f64>,
    /// h = 1/(2σ²) of every kernel exp(−h (t − c)²).
    h: f64,
    /// Φ, samples × kernels: φ_i(t_k) − φ_i(0).
    basis: DMatrix<f64>,
    /// φ(t_k) at every sample, row-major samples × kernels: what PI² projects on along
    /// every trial (whose phase stamps are these times).
    activations: Vec<f64>,
    /// p_r(0).
    start: [f64; 2],
}

impl PendulumPolicy {
    fn new(times: Vec<f64>, kernels: usize, width: f64, start: [f64; 2]) -> Self {
        let span = times[times.len() - 1] - times[0];
        let spacing = span / (kernels - 1) as f64;
        let centers: Vec<f64> = (0..kernels)
            .map(|i| times[0] + i as f64 * spacing)
            .collect();
        let sigma = width * spacing;
        let mut policy = Self {
            times,
            centers,
            h: 0.5 / (sigma * sigma),
            basis: DMatrix::zeros(0, 0),
            activations: vec![],
            start,
        };
        let n = policy.times.len();
        let mut activations = vec![0.0; n * kernels];
        for (t, g) in policy
            .times
            .iter()
            .zip(activations.chunks_exact_mut(kernels))
        {
            policy.normalised(*t, g);
        }
        policy.basis = DMatrix::from_fn(n, kernels, |k, i| {
            activations[k * kernels + i] - activations[i]
        });
        policy.activations = activations;
        policy
    }

    fn normalised(&self, t: f64, out: &mut [f64]) {
        let mut sum = 0.0;
        for (o, c) in out.iter_mut().zip(&self.centers) {
            *o = (-self.h * (t - c) * (t - c)).exp();
            sum += *o;
        }
        let inv = if sum > 0.0 { 1.0 / sum } else { 0.0 };
        for o in out.iter_mut() {
            *o *= inv;
            if *o < NEGLIGIBLE {
                *o = 0.0;
            }
        }
    }

    /// Kernels per axis.
    pub fn kernels(&self) -> usize {
        self.centers.len()
    }

    /// Φ, samples × kernels.
    pub fn basis_matrix(&self) -> &DMatrix<f64> {
        &self.basis
    }

    /// The command samples p_r(t_k) for θ (x weights, then y weights).
    pub fn command(&self, theta: &Params) -> Vec<[f64; 2]> {
        let k = self.kernels();
        let wx = theta.rows(0, k);
        let wy = theta.rows(k, k);
        let px = &self.basis * wx;
        let py = &self.basis * wy;
        (0..self.times.len())
            .map(|s| [self.start[0] + px[s], self.start[1] + py[s]])
            .collect()
    }
}

impl LinearBasis for PendulumPolicy {
    fn blocks(&self) -> usize {
        2
    }

    fn per_block(&self) -> usize {
        self.kernels()
    }

    /// The normalised activations φ(t) at time t (the plan's phase stamps are times).
    fn activations_into(&self, phase: f64, out: &mut [f64]) {
        self.normalised(phase, out);
    }

    /// A grid equal to the command's sample times (every trial's phase stamps) is copied
    /// from the activations cached at construction, the same numbers; any other grid is
    /// evaluated.
    fn activations_grid_into(&self, grid: &[f64], out: &mut [f64]) {
        if grid == self.times.as_slice() && out.len() == self.activations.len() {
            out.copy_from_slice(&self.activations);
        } else {
            let k = self.kernels();
            for (t, o) in grid.iter().zip(out.chunks_exact_mut(k)) {
                self.normalised(*t, o);
            }
        }
    }
}

impl Policy for PendulumPolicy {
    fn n_params(&self) -> usize {
        2 * self.kernels()
    }

    /// The command samples as a 2-DOF plan stamped with their times (also as the phase).
    fn plan(&self, theta: &Params) -> direx_core::Result<Plan> {
        direx_core::validate::same_len("theta", self.n_params(), theta.len())?;
        direx_core::validate::finite("theta", theta.as_slice())?;
        let command = self.command(theta);
        let n = command.len();
        Ok(Plan {
            time: self.times.clone(),
            phase: self.times.clone(),
            position: DMatrix::from_fn(n, 2, |k, a| command[k][a]),
            velocity: DMatrix::zeros(n, 2),
            acceleration: DMatrix::zeros(n, 2),
        })
    }

    fn basis(&self) -> Option<&dyn LinearBasis> {
        Some(self)
    }
}

/// The pendulum task: simulation, cost, and the ILC model.
#[derive(Debug, Clone)]
pub struct Pendulum {
    config: PendulumConfig,
    dynamics: Dynamics,
    policy: Arc<PendulumPolicy>,
    desired: Vec<[f64; 2]>,
    theta_1: Params,
    /// Φ⁺: least squares from a command offset to θ (per axis).
    fit: DMatrix<f64>,
    /// A = G Φ: the nominal model's response of the bob samples to the kernel weights.
    lifted_basis: DMatrix<f64>,
    /// The nominal model's dynamics, for the time-varying linearisation.
    model_dynamics: Dynamics,
    /// The trust-region ILC's model steps, shared by its learners (a cache of a pure
    /// function: it changes no result).
    step_cache: Arc<trust::StepCache>,
}

impl Pendulum {
    /// Builds the task from checked settings: the reference, the policy and θ₁, and the ILC
    /// maps' matrices (the nominal model's lifted response).
    pub fn new(config: Valid<PendulumConfig>) -> direx_core::Result<Self> {
        let config = config.into_inner();
        let n = config.samples;
        let times: Vec<f64> = (0..n).map(|k| k as f64 * config.sample_dt).collect();
        let desired: Vec<[f64; 2]> = times
            .iter()
            .map(|&t| reference(config.side, config.speed, t))
            .collect();
        let policy = PendulumPolicy::new(times, config.kernels, config.kernel_width, desired[0]);
        let phi = policy.basis_matrix().clone();
        // An SVD of a matrix with NaN never converges.
        if let Some(v) = phi.iter().find(|v| !v.is_finite()) {
            return Err(TaskError::NotFinite {
                what: "the kernel basis (kernel_width, sample_dt)",
                value: *v,
            }
            .into());
        }
        let svd = phi.clone().svd(true, true);
        let tolerance = 1e-10 * svd.singular_values.max();
        let fit = svd
            .pseudo_inverse(tolerance)
            .map_err(|_| TaskError::Rule("the kernel basis has no pseudo-inverse"))?;
        let lifted = model::lifted(&config.model, n, config.sample_dt, config.steps_per_sample);
        let lifted_basis = &lifted * &phi;
        let mut task = Self {
            dynamics: Dynamics::new(&config.plant),
            model_dynamics: Dynamics::new(&config.model),
            config,
            policy: Arc::new(policy),
            desired,
            theta_1: Params::zeros(0),
            fit,
            lifted_basis,
            step_cache: Arc::default(),
        };
        let desired = DMatrix::from_fn(n, 2, |k, a| task.desired[k][a]);
        task.theta_1 = task.fit(&desired);
        Ok(task)
    }

    /// The ILC prediction shift the configured map is written for.
    pub fn required_shift_for_map(&self) -> usize {
        match self.config.ilc_map {
            PendulumIlcMap::Paper => self.config.ilc_lead,
            PendulumIlcMap::NormOptimal
            | PendulumIlcMap::NormOptimalTv
            | PendulumIlcMap::TrustRegion => 0,
        }
    }

    /// The settings.
    pub fn config(&self) -> &PendulumConfig {
        &self.config
    }

    /// The policy (θ = the kernel weights of both axes).
    pub fn policy(&self) -> &Arc<PendulumPolicy> {
        &self.policy
    }

    /// θ₁: the fit of p_r = p_d.
    pub fn theta_1(&self) -> &Params {
        &self.theta_1
    }

    /// The desired bob path p_d(t_k).
    pub fn desired(&self) -> &[[f64; 2]] {
        &self.desired
    }

    /// Simulates the plant for raw command samples (one per t_k).
    pub fn simulate(&self, command: &[[f64; 2]]) -> Response {
        sim::simulate(
            &self.dynamics,
            command,
            self.config.sample_dt / self.config.steps_per_sample as f64,
            self.config.steps_per_sample,
        )
    }

    /// The outcome of raw command samples: per-sample ‖e(k)‖, the parts, and the signals.
    pub fn outcome(&self, command: &[[f64; 2]]) -> direx_core::Result<Outcome> {
        direx_core::validate::same_len("p_r rows", self.config.samples, command.len())?;
        let flat: Vec<f64> = command.iter().flatten().copied().collect();
        direx_core::validate::finite("p_r", &flat)?;
        let r = self.simulate(command);
        if let Some(v) = r.bob.iter().flatten().find(|v| !v.is_finite()) {
            return Err(TaskError::NotFinite {
                what: "the simulated bob path (the command is too fast for the plant at this sample_dt and steps_per_sample)",
                value: *v,
            }
            .into());
        }
        let n = command.len();
        let mut error = DMatrix::zeros(n, 2);
        let mut costs = Vec::with_capacity(n);
        let (mut square, mut hold, mut worst) = (0.0, 0.0, 0.0f64);
        let square_end = 4.0 * self.config.side / self.config.speed;
        for k in 0..n {
            let e = [
                self.desired[k][0] - r.bob[k][0],
                self.desired[k][1] - r.bob[k][1],
            ];
            error[(k, 0)] = e[0];
            error[(k, 1)] = e[1];
            // ‖e‖ without hypot's overflow guard: an error near 1e154 m overflows to a
            // non-finite cost, which the outcome's check rejects.
            let c = (e[0] * e[0] + e[1] * e[1]).sqrt();
            costs.push(c);
            worst = worst.max(c);
            if (k as f64) * self.config.sample_dt < square_end - 1e-9 {
                square += c;
            } else {
                hold += c;
            }
        }
        let stamps: Vec<f64> = (0..n).map(|k| k as f64 * self.config.sample_dt).collect();
        let path = |p: &[[f64; 2]]| DMatrix::from_fn(n, 2, |k, a| p[k][a]);
        Ok(Outcome::new(costs, 0.0)
            .with_phase(stamps.clone())
            .with_part("square", square)
            .with_part("hold", hold)
            .with_part("max_error", worst)
            .with_signal(signal::ILC_ERROR, Signal::new(stamps.clone(), error))
            .with_signal(COMMAND, Signal::new(stamps.clone(), path(command)))
            .with_signal(BOB, Signal::new(stamps.clone(), path(&r.bob)))
            .with_signal(WRIST, Signal::new(stamps, path(&r.wrist))))
    }

    /// The least-squares θ whose command is nearest `command` (the start is kept).
    pub fn fit(&self, command: &DMatrix<f64>) -> Params {
        let k = self.config.kernels;
        let mut theta = Params::zeros(2 * k);
        for a in 0..2 {
            let offsets = nalgebra::DVector::from_fn(command.nrows(), |s, _| {
                command[(s, a)] - self.desired[0][a]
            });
            theta.rows_mut(a * k, k).copy_from(&(&self.fit * offsets));
        }
        theta
    }

    /// Zero-phase first-order low-pass (forward, then backward) of each column.
    fn zero_phase(&self, signal: &mut DMatrix<f64>, cutoff: f64) {
        let alpha = direx_explorers::low_pass_alpha(self.config.sample_dt, cutoff);
        direx_explorers::zero_phase_low_pass(signal, alpha);
    }
}

impl Pendulum {
    /// The norm-optimal steps' per-sample weights: 1/(‖e(k)‖ + ε), or 1 without ε.
    fn sample_weights(&self, e: &DMatrix<f64>) -> Vec<f64> {
        (0..e.nrows())
            .map(|s| match self.config.ilc_l1_epsilon {
                Some(eps) => 1.0 / (e[(s, 0)].hypot(e[(s, 1)]) + eps),
                None => 1.0,
            })
            .collect()
    }

    /// θ + Δθ with Δθ_axis = (AᵀWA + λI)⁻¹ AᵀW δ_axis: the weighted least-squares change
    /// of the kernel weights that the nominal model predicts moves the bob by δ, with W the
    /// per-sample weights 1/(‖e(k)‖ + ε) (or I) from the trial's error `e`.
    fn norm_optimal_step(
        &self,
        theta: &Params,
        delta: &DMatrix<f64>,
        e: &DMatrix<f64>,
    ) -> direx_core::Result<Params> {
        let a = &self.lifted_basis;
        let (n, k) = (a.nrows(), a.ncols());
        direx_core::validate::same_len("norm-optimal ILC: correction rows", n, delta.nrows())?;
        direx_core::validate::same_len("norm-optimal ILC: error rows", n, e.nrows())?;
        direx_core::validate::same_len("norm-optimal ILC: theta", 2 * k, theta.len())?;
        let w = self.sample_weights(e);
        let aw = DMatrix::from_fn(n, k, |r, c| a[(r, c)] * w[r]);
        let mut normal = a.transpose() * &aw;
        let lambda = self.config.regularisation() * normal.trace() / k as f64;
        for i in 0..k {
            normal[(i, i)] += lambda;
        }
        let chol = normal
            .cholesky()
            .ok_or(TaskError::Singular("norm-optimal ILC"))?;
        let mut next = theta.clone();
        for axis in 0..2 {
            let step = chol.solve(&(aw.transpose() * delta.column(axis)));
            let mut block = next.rows_mut(axis * k, k);
            block += step;
        }
        direx_core::validate::finite("norm-optimal θ", next.as_slice())?;
        Ok(next)
    }
}

impl Pendulum {
    /// The weighted least-squares step of [`PendulumIlcMap::NormOptimalTv`]:
    /// Δθ = (JᵀWJ + λI)⁻¹ JᵀW δ with J the model's time-varying response along the trial.
    fn norm_optimal_tv_step(
        &self,
        theta: &Params,
        delta: &DMatrix<f64>,
        e: &DMatrix<f64>,
        wrist: &DMatrix<f64>,
        bob: &DMatrix<f64>,
        command: &DMatrix<f64>,
    ) -> direx_core::Result<Params> {
        let k = self.config.kernels;
        let n = self.config.samples;
        Self::check_paths(&[("δ", delta), ("e", e)], n)?;
        let jac = self.tv_jacobian(wrist, bob, command, false)?;
        let w = self.sample_weights(e);
        // √W J, in place: JᵀWJ is its Gram matrix, and JᵀW δ = (√W J)ᵀ √W δ.
        let mut jac = jac;
        let root: Vec<f64> = (0..2 * n).map(|r| w[r % n].sqrt()).collect();
        for mut column in jac.column_iter_mut() {
            for (v, s) in column.iter_mut().zip(&root) {
                *v *= s;
            }
        }
        let mut normal = gram(&jac);
        let lambda = self.config.regularisation() * normal.trace() / (2 * k) as f64;
        for i in 0..2 * k {
            normal[(i, i)] += lambda;
        }
        let stacked = DVector::from_iterator(
            2 * n,
            delta
                .column(0)
                .iter()
                .chain(delta.column(1).iter())
                .copied(),
        );
        let step = normal
            .cholesky()
            .ok_or(TaskError::Singular("time-varying ILC"))?
            .solve(&jac.tr_mul(&DVector::from_fn(2 * n, |r, _| root[r] * stacked[r])));
        let next = theta + step;
        direx_core::validate::finite("norm-optimal θ", next.as_slice())?;
        Ok(next)
    }
}

impl Pendulum {
    /// Every path is samples × 2, or a [`TaskError::Shape`] naming the first that is not.
    fn check_paths(paths: &[(&'static str, &DMatrix<f64>)], n: usize) -> direx_core::Result<()> {
        for (name, m) in paths {
            if m.nrows() != n || m.ncols() != 2 {
                return Err(TaskError::Shape {
                    what: name,
                    rows: m.nrows(),
                    cols: m.ncols(),
                    expected_rows: n,
                    expected_cols: 2,
                }
                .into());
            }
        }
        Ok(())
    }

    /// The time-varying J = ∂p_p/∂θ (2n × 2K) of the nominal model along a trial: along
    /// the states estimated from the measured paths, or along the model's own response to
    /// the trial's command ([`PendulumConfig::ilc_tv_states`]). Along the model's response
    /// `exact` differentiates the model's simulator itself, RK4 stage by stage
    /// ([`ltv::simulator_jacobian`]); otherwise each sample interval's linearisation is
    /// held fixed ([`ltv::jacobian_along`]).
    fn tv_jacobian(
        &self,
        wrist: &DMatrix<f64>,
        bob: &DMatrix<f64>,
        command: &DMatrix<f64>,
        exact: bool,
    ) -> direx_core::Result<DMatrix<f64>> {
        let n = self.config.samples;
        Self::check_paths(&[("wrist", wrist), ("bob", bob), ("p_r", command)], n)?;
        let (model, l, dt) = (
            &self.model_dynamics,
            self.config.model.l,
            self.config.sample_dt,
        );
        let basis = self.policy.basis_matrix();
        let rows: Vec<[f64; 2]> = (0..n).map(|r| [command[(r, 0)], command[(r, 1)]]).collect();
        let h = dt / self.config.steps_per_sample as f64;
        Ok(match self.config.tv_states() {
            TvStates::Measured if exact => ltv::measured_stagewise_jacobian(
                model,
                l,
                &ltv::estimated_states(wrist, bob, l, dt),
                &rows,
                basis,
                h,
                self.config.steps_per_sample,
            ),
            TvStates::Measured => ltv::jacobian(model, l, wrist, bob, command, basis, dt),
            TvStates::Model if exact => {
                ltv::simulator_jacobian(model, l, &rows, basis, h, self.config.steps_per_sample).0
            }
            TvStates::Model => {
                let states = sim::simulate_states(model, &rows, h, self.config.steps_per_sample);
                ltv::jacobian_along(model, l, &states, command, basis, dt)
            }
        })
    }
}

/// The values of the trial's signal `name`, or the error naming the missing signal.
fn signal_values(trial: &Trial, name: &'static str) -> direx_core::Result<DMatrix<f64>> {
    trial
        .signal(name)
        .map(|s| s.values.clone())
        .ok_or(direx_core::Error::MissingSignal { name, id: trial.id })
}

/// AᵀA (the time-varying step's JᵀWJ for A = √W J): the lower triangle by faer's
/// triangular product on A's own storage (a dense product of this shape is several times
/// slower in nalgebra), mirrored.
fn gram(a: &DMatrix<f64>) -> DMatrix<f64> {
    use faer::linalg::matmul::triangular::{BlockStructure, matmul};
    let (rows, cols) = a.shape();
    let scaled = faer::MatRef::from_column_major_slice(a.as_slice(), rows, cols);
    let mut gram = faer::Mat::<f64>::zeros(cols, cols);
    matmul(
        gram.as_mut(),
        BlockStructure::TriangularLower,
        faer::Accum::Replace,
        scaled.transpose(),
        BlockStructure::Rectangular,
        scaled,
        BlockStructure::Rectangular,
        1.0,
        faer::Par::Seq,
    );
    DMatrix::from_fn(
        cols,
        cols,
        |i, j| {
            if i >= j { gram[(i, j)] } else { gram[(j, i)] }
        },
    )
}

impl Task for Pendulum {
    /// Executes the plan's command samples (the policy has already rendered θ into them).
    fn run(
        &self,
        plan: &Plan,
        _theta: &Params,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Outcome> {
        direx_core::validate::same_len("plan DOF", 2, plan.dof())?;
        let command: Vec<[f64; 2]> = (0..plan.len())
            .map(|k| [plan.position[(k, 0)], plan.position[(k, 1)]])
            .collect();
        self.outcome(&command)
    }
}

impl IlcModel for Pendulum {
    /// The command p_r for the paper's map; the bob's path p_p for the norm-optimal one
    /// (whose correction η e is a desired change of the output).
    fn control(&self, trial: &Trial) -> direx_core::Result<Signal> {
        let name = match self.config.ilc_map {
            PendulumIlcMap::Paper => COMMAND,
            PendulumIlcMap::NormOptimal
            | PendulumIlcMap::NormOptimalTv
            | PendulumIlcMap::TrustRegion => BOB,
        };
        trial
            .signal(name)
            .cloned()
            .ok_or(direx_core::Error::MissingSignal { name, id: trial.id })
    }

    fn to_params(&self, u: &Signal, trial: &Trial) -> direx_core::Result<Params> {
        let current = self.control(trial)?;
        if u.len() != current.len() || u.dim() != 2 {
            return Err(TaskError::Shape {
                what: "ILC signal",
                rows: u.len(),
                cols: u.dim(),
                expected_rows: current.len(),
                expected_cols: 2,
            }
            .into());
        }
        let mut delta = &u.values - &current.values;
        match self.config.ilc_map {
            PendulumIlcMap::Paper => {
                if let Some(cutoff) = self.config.ilc_q_cutoff {
                    self.zero_phase(&mut delta, cutoff);
                }
                let command = trial
                    .signal(COMMAND)
                    .ok_or(direx_core::Error::MissingSignal {
                        name: COMMAND,
                        id: trial.id,
                    })?;
                // The scaled command κ p_r is part of u; the start is kept by the fit.
                Ok(self.fit(&(&command.values + &delta)))
            }
            PendulumIlcMap::NormOptimal => {
                let error =
                    trial
                        .signal(signal::ILC_ERROR)
                        .ok_or(direx_core::Error::MissingSignal {
                            name: signal::ILC_ERROR,
                            id: trial.id,
                        })?;
                self.norm_optimal_step(&trial.theta, &delta, &error.values)
            }
            PendulumIlcMap::NormOptimalTv => {
                let (error, wrist, bob, command) = (
                    signal_values(trial, signal::ILC_ERROR)?,
                    signal_values(trial, WRIST)?,
                    signal_values(trial, BOB)?,
                    signal_values(trial, COMMAND)?,
                );
                self.norm_optimal_tv_step(&trial.theta, &delta, &error, &wrist, &bob, &command)
            }
            PendulumIlcMap::TrustRegion => self.trust_region_step(trial),
        }
    }

    fn required_shift(&self) -> Option<usize> {
        Some(self.required_shift_for_map())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task() -> Pendulum {
        Pendulum::new(PendulumConfig::default().check().unwrap()).unwrap()
    }

    fn cost(task: &Pendulum, command: &[[f64; 2]]) -> f64 {
        task.outcome(command).unwrap().total()
    }

    /// The independent implementation's figures: C at p_r = p_d, then two steps of the
    /// paper's rule p_r(k) += 0.5 e(k + 1) on the raw samples (start kept, the last error
    /// held past the end).
    #[test]
    fn cross_check_against_an_independent_implementation() {
        let t = task();
        let mut command = t.desired().to_vec();
        let mut costs = vec![cost(&t, &command)];
        for _ in 0..2 {
            let o = t.outcome(&command).unwrap();
            let e = &o.signals[signal::ILC_ERROR].values;
            let n = command.len();
            for (k, c) in command.iter_mut().enumerate().skip(1) {
                let next = (k + 1).min(n - 1);
                c[0] += 0.5 * e[(next, 0)];
                c[1] += 0.5 * e[(next, 1)];
            }
            costs.push(cost(&t, &command));
        }
        for (got, want) in costs.iter().zip([58.9466, 86.266, 98.121]) {
            assert!((got / want - 1.0).abs() < 5e-3, "{costs:?}");
        }
    }

    #[test]
    fn cached_activations_are_the_evaluated_ones() {
        let t = task();
        let policy = t.policy();
        let k = policy.kernels();
        let per_phase = |grid: &[f64]| -> Vec<f64> {
            grid.iter()
                .flat_map(|x| policy.activations(*x).as_slice().to_vec())
                .collect()
        };
        let times: Vec<f64> = (0..300).map(|s| s as f64 * 0.01).collect();
        let shifted: Vec<f64> = times.iter().map(|x| x + 0.004).collect();
        for grid in [times, shifted] {
            let mut out = vec![f64::NAN; grid.len() * k];
            policy.activations_grid_into(&grid, &mut out);
            assert_eq!(out, per_phase(&grid));
        }
    }

    #[test]
    fn every_theta_keeps_the_start_and_theta_1_fits_the_square() {
        let t = task();
        let theta = Params::from_fn(80, |i, _| (i as f64 * 0.37).sin() * 0.05);
        let c = t.policy().command(&theta);
        assert_eq!(c[0], t.desired()[0]);
        let fitted = t.policy().command(t.theta_1());
        let worst = fitted
            .iter()
            .zip(t.desired())
            .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
            .fold(0.0, f64::max);
        assert!(worst < 0.03, "{worst}");
    }
}

#[cfg(test)]
mod map_tests {
    use super::*;
    use direx_core::{Exploration, ProposalId};

    fn task_with(change: impl FnOnce(&mut PendulumConfig)) -> Pendulum {
        let mut c = PendulumConfig::default();
        change(&mut c);
        Pendulum::new(c.check().unwrap()).unwrap()
    }

    fn trial_of(task: &Pendulum, theta: &Params) -> Trial {
        let outcome = task.outcome(&task.policy().command(theta)).unwrap();
        Trial {
            id: ProposalId {
                series: 0,
                index: 0,
            },
            iteration: 1,
            theta: theta.clone(),
            base: theta.clone(),
            exploration: Exploration::Directed,
            total: outcome.total(),
            outcome,
        }
    }

    /// A θ away from θ₁, so that the error and the weights are not flat.
    fn moved(task: &Pendulum) -> Params {
        task.theta_1() + Params::from_fn(80, |i, _| 0.01 * (i as f64 * 0.7).sin())
    }

    #[test]
    fn the_reference_visits_the_squares_corners_at_its_speed() {
        let (side, speed) = (0.3, 0.6);
        let at = |t: f64| reference(side, speed, t);
        let close =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12;
        for (t, want) in [
            (0.0, [0.0, 0.0]),
            (0.25, [0.15, 0.0]),
            (0.5, [0.3, 0.0]),
            (0.75, [0.3, 0.15]),
            (1.0, [0.3, 0.3]),
            (1.25, [0.15, 0.3]),
            (1.5, [0.0, 0.3]),
            (1.75, [0.0, 0.15]),
            (2.0, [0.0, 0.0]),
            (2.5, [0.0, 0.0]),
            (-1.0, [0.0, 0.0]),
        ] {
            assert!(close(at(t), want), "t = {t}: {:?} vs {want:?}", at(t));
        }
    }

    #[test]
    fn the_kernels_are_normalised_gaussians_one_spacing_wide() {
        let t = task_with(|c| c.kernel_width = 0.7);
        let policy = t.policy();
        let (k, span) = (40, 2.99);
        let spacing = span / (k - 1) as f64;
        let sigma = 0.7 * spacing;
        for time in [0.0, 0.013, 1.0, 2.5, 2.99] {
            let raw: Vec<f64> = (0..k)
                .map(|i| (-(time - i as f64 * spacing).powi(2) / (2.0 * sigma * sigma)).exp())
                .collect();
            let sum: f64 = raw.iter().sum();
            let got = policy.activations(time);
            for i in 0..k {
                let want = raw[i] / sum;
                let want = if want < NEGLIGIBLE { 0.0 } else { want };
                assert!((got[i] - want).abs() <= 1e-14, "t = {time}, kernel {i}");
            }
        }
        // Φ is φ(t_k) − φ(0).
        let a0 = policy.activations(0.0);
        let a1 = policy.activations(1.0);
        for i in 0..k {
            assert_eq!(policy.basis_matrix()[(0, i)], 0.0);
            assert_eq!(policy.basis_matrix()[(100, i)], a1[i] - a0[i]);
        }
    }

    #[test]
    fn the_policy_offers_its_basis_two_blocks_of_its_kernels() {
        let t = task_with(|c| c.kernels = 17);
        let basis = t
            .policy()
            .basis()
            .expect("a linear basis for PI²'s projection");
        assert_eq!((basis.blocks(), basis.per_block()), (2, 17));
        assert_eq!(t.policy().n_params(), 34);
        // Far outside the command's span every Gaussian underflows: the normalised
        // activations are zeros, not 0/0.
        let mut far = vec![f64::NAN; 17];
        basis.activations_into(1e3, &mut far);
        assert!(far.iter().all(|&v| v == 0.0), "{far:?}");
    }

    #[test]
    fn the_kernels_are_refused_exactly_where_their_inverse_width_overflows() {
        // σ = kernel_width × (samples − 1) sample_dt / (kernels − 1), and 1/(2σ²) must be
        // finite: σ > √(0.5 / f64::MAX).
        for (samples, kernels, sample_dt) in [(300, 40, 0.01), (51, 7, 0.02)] {
            let spacing = (samples - 1) as f64 * sample_dt / (kernels - 1) as f64;
            let width = (0.5 / f64::MAX).sqrt() / spacing;
            let check = |factor: f64| {
                PendulumConfig {
                    samples,
                    kernels,
                    sample_dt,
                    kernel_width: width * factor,
                    ..PendulumConfig::default()
                }
                .check()
                .is_ok()
            };
            assert!(check(1.002), "{samples} samples, {kernels} kernels");
            assert!(!check(0.998), "{samples} samples, {kernels} kernels");
        }
    }

    #[test]
    fn the_model_slope_reads_its_names_and_the_earlier_booleans() {
        let read = |v: serde_json::Value| {
            serde_json::from_value::<PendulumConfig>(serde_json::json!({ "ilc_model_slope": v }))
                .map(|c| c.ilc_model_slope)
        };
        assert_eq!(read("estimated".into()).unwrap(), ModelSlope::Estimated);
        assert_eq!(read("exact".into()).unwrap(), ModelSlope::Exact);
        assert_eq!(read("none".into()).unwrap(), ModelSlope::None);
        assert_eq!(read(true.into()).unwrap(), ModelSlope::Exact);
        assert_eq!(read(false.into()).unwrap(), ModelSlope::None);
        let bad = read("steep".into()).unwrap_err().to_string();
        assert!(
            bad.contains("`steep`") && bad.contains("`estimated`, `exact`, `none`"),
            "{bad}"
        );
        assert!(read(1.into()).is_err());
        // It writes back as its name, which reads as itself.
        for slope in [ModelSlope::Estimated, ModelSlope::Exact, ModelSlope::None] {
            let v = serde_json::to_value(slope).unwrap();
            assert_eq!(read(v).unwrap(), slope);
        }
        assert_eq!(
            PendulumConfig::default().ilc_model_slope,
            ModelSlope::Estimated
        );
    }

    #[test]
    fn the_first_weights_move_x_and_the_last_move_y() {
        let t = task_with(|_| ());
        let phi = t.policy().basis_matrix();
        let start = t.desired()[0];
        for (i, axis) in [(3, 0), (40 + 7, 1)] {
            let mut theta = Params::zeros(80);
            theta[i] = 0.5;
            let c = t.policy().command(&theta);
            for (s, p) in c.iter().enumerate() {
                let moved = 0.5 * phi[(s, i % 40)];
                assert_eq!(p[axis], start[axis] + moved);
                assert_eq!(p[1 - axis], start[1 - axis]);
            }
        }
        // The fit of a command the basis can render renders it again (the normalised
        // kernels sum to 1, so Φ's columns sum to 0 and θ itself is not recovered).
        let theta = moved(&t);
        let command = t.policy().command(&theta);
        let m = DMatrix::from_fn(300, 2, |k, a| command[k][a]);
        let again = t.policy().command(&t.fit(&m));
        let worst = again
            .iter()
            .zip(&command)
            .map(|(a, b)| (a[0] - b[0]).abs().max((a[1] - b[1]).abs()))
            .fold(0.0, f64::max);
        assert!(worst < 1e-12, "{worst}");
    }

    #[test]
    fn a_plan_is_the_command_stamped_with_its_times_and_wrong_thetas_are_refused() {
        let t = task_with(|_| ());
        let theta = moved(&t);
        let plan = t.policy().plan(&theta).unwrap();
        let command = t.policy().command(&theta);
        assert_eq!(plan.len(), 300);
        assert_eq!(plan.time[123], 1.23);
        assert_eq!(plan.phase, plan.time);
        for k in [0, 77, 299] {
            assert_eq!(plan.position[(k, 0)], command[k][0]);
            assert_eq!(plan.position[(k, 1)], command[k][1]);
        }
        assert!(t.policy().plan(&Params::zeros(79)).is_err());
        let mut nan = theta.clone();
        nan[5] = f64::NAN;
        assert!(t.policy().plan(&nan).is_err());
        // The task runs only two-axis plans.
        let mut rng = direx_core::StreamId::ORIGIN.rng(direx_core::Purpose::Task);
        let run = t.run(&plan, &theta, &mut rng).unwrap();
        assert_eq!(run.total(), t.outcome(&command).unwrap().total());
        let mut three = plan.clone();
        three.position = DMatrix::zeros(300, 3);
        assert!(t.run(&three, &theta, &mut rng).is_err());
    }

    #[test]
    fn the_outcome_is_the_error_of_the_simulated_bob_sample_by_sample() {
        let t = task_with(|_| ());
        let command = t.policy().command(&moved(&t));
        let o = t.outcome(&command).unwrap();
        let r = t.simulate(&command);
        let e = &o.signals[signal::ILC_ERROR].values;
        for k in [0, 1, 150, 299] {
            for a in 0..2 {
                assert_eq!(e[(k, a)], t.desired()[k][a] - r.bob[k][a]);
                assert_eq!(o.signals[BOB].values[(k, a)], r.bob[k][a]);
                assert_eq!(o.signals[WRIST].values[(k, a)], r.wrist[k][a]);
                assert_eq!(o.signals[COMMAND].values[(k, a)], command[k][a]);
            }
            assert!((o.costs[k] - e[(k, 0)].hypot(e[(k, 1)])).abs() <= 1e-15);
            assert_eq!(o.phase[k], k as f64 * 0.01);
        }
        assert_eq!(o.terminal, 0.0);
        assert!(t.outcome(&command[1..]).is_err());
        let mut nan = command.clone();
        nan[10][1] = f64::NAN;
        assert!(t.outcome(&nan).is_err());
        // A command far too fast for the plant at this step blows the simulation up.
        let wild: Vec<[f64; 2]> = (0..300)
            .map(|k| [if k % 2 == 0 { 0.0 } else { 1e150 }, 0.0])
            .collect();
        assert!(t.outcome(&wild).is_err());
    }

    /// Δθ from (MᵀWM + λI) Δθ = MᵀW δ per block of the solution, λ = r · tr(MᵀWM)/size,
    /// solved by LU on matrices built here.
    fn weighted_step(m: &DMatrix<f64>, w: &[f64], delta: &DVector<f64>, r: f64) -> DVector<f64> {
        let wm = DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| w[i] * m[(i, j)]);
        let mut normal = m.transpose() * &wm;
        let lambda = r * normal.trace() / m.ncols() as f64;
        normal += DMatrix::identity(m.ncols(), m.ncols()) * lambda;
        normal.lu().solve(&(wm.transpose() * delta)).unwrap()
    }

    #[test]
    fn the_norm_optimal_step_solves_its_weighted_regularised_normal_equations() {
        for eps in [Some(0.01), None] {
            let t = task_with(|c| {
                c.ilc_map = PendulumIlcMap::NormOptimal;
                c.ilc_l1_epsilon = eps;
                c.ilc_regularisation = Some(0.3);
            });
            let theta = moved(&t);
            let trial = trial_of(&t, &theta);
            let e = trial.signal(signal::ILC_ERROR).unwrap().values.clone();
            let w: Vec<f64> = (0..300)
                .map(|k| match eps {
                    Some(eps) => 1.0 / (e[(k, 0)].hypot(e[(k, 1)]) + eps),
                    None => 1.0,
                })
                .collect();
            let bob = trial.signal(BOB).unwrap();
            let delta = &e * 0.7;
            let u = Signal::new(bob.stamps.clone(), &bob.values + &delta);
            let next = t.to_params(&u, &trial).unwrap();
            for axis in 0..2 {
                let want =
                    weighted_step(&t.lifted_basis, &w, &delta.column(axis).into_owned(), 0.3);
                let got = next.rows(axis * 40, 40) - theta.rows(axis * 40, 40);
                assert!(
                    (&got - &want).amax() <= 1e-9 * want.amax(),
                    "ε {eps:?}, axis {axis}"
                );
            }
        }
    }

    #[test]
    fn the_time_varying_step_solves_its_normal_equations_along_the_models_states() {
        let t = task_with(|c| {
            c.ilc_map = PendulumIlcMap::NormOptimalTv;
            c.ilc_regularisation = Some(0.2);
        });
        let theta = moved(&t);
        let trial = trial_of(&t, &theta);
        let e = trial.signal(signal::ILC_ERROR).unwrap().values.clone();
        let command = trial.signal(COMMAND).unwrap().values.clone();
        let rows: Vec<[f64; 2]> = (0..300)
            .map(|r| [command[(r, 0)], command[(r, 1)]])
            .collect();
        let states = sim::simulate_states(&t.model_dynamics, &rows, 1e-3, 10);
        let jac = ltv::jacobian_along(
            &t.model_dynamics,
            0.4,
            &states,
            &command,
            t.policy().basis_matrix(),
            0.01,
        );
        let w: Vec<f64> = (0..600)
            .map(|r| 1.0 / (e[(r % 300, 0)].hypot(e[(r % 300, 1)]) + 0.01))
            .collect();
        let delta = &e * 0.5;
        let stacked = DVector::from_fn(600, |r, _| delta[(r % 300, r / 300)]);
        let want = weighted_step(&jac, &w, &stacked, 0.2);
        let bob = trial.signal(BOB).unwrap();
        let u = Signal::new(bob.stamps.clone(), &bob.values + &delta);
        let got = t.to_params(&u, &trial).unwrap() - &theta;
        assert!(
            (&got - &want).amax() <= 1e-8 * want.amax(),
            "{} vs {}",
            (&got - &want).amax(),
            want.amax()
        );
        // A signal of the wrong shape is refused by name.
        let short = Signal::new(
            bob.stamps[1..].to_vec(),
            bob.values.rows(1, 299).into_owned(),
        );
        assert!(t.to_params(&short, &trial).is_err());
        let wrong = DMatrix::zeros(299, 2);
        let err = t
            .norm_optimal_tv_step(&theta, &delta, &e, &wrong, &bob.values, &command)
            .unwrap_err();
        assert!(err.to_string().contains("wrist"), "{err}");
    }

    #[test]
    fn the_papers_map_fits_the_filtered_command_correction() {
        for cutoff in [None, Some(5.0)] {
            let t = task_with(|c| {
                c.ilc_map = PendulumIlcMap::Paper;
                c.ilc_q_cutoff = cutoff;
            });
            assert_eq!(t.required_shift_for_map(), 1);
            let theta = moved(&t);
            let trial = trial_of(&t, &theta);
            let command = trial.signal(COMMAND).unwrap();
            assert_eq!(t.control(&trial).unwrap(), *command);
            let mut delta =
                DMatrix::from_fn(300, 2, |k, a| 0.01 * ((k * (a + 1)) as f64 * 0.2).sin());
            let u = Signal::new(command.stamps.clone(), &command.values + &delta);
            let got = t.to_params(&u, &trial).unwrap();
            if let Some(f) = cutoff {
                let alpha = direx_explorers::low_pass_alpha(0.01, f);
                direx_explorers::zero_phase_low_pass(&mut delta, alpha);
            }
            let want = t.fit(&(&command.values + &delta));
            assert!((&got - &want).amax() <= 1e-12, "cut-off {cutoff:?}");
        }
    }

    #[test]
    fn each_map_controls_its_own_signal_with_its_own_shift_and_regularisation() {
        for (map, states, signal, lambda) in [
            (PendulumIlcMap::NormOptimal, TvStates::Model, BOB, 1.0),
            (PendulumIlcMap::NormOptimal, TvStates::Measured, BOB, 1.0),
            (PendulumIlcMap::NormOptimalTv, TvStates::Model, BOB, 0.5),
            (PendulumIlcMap::NormOptimalTv, TvStates::Measured, BOB, 0.1),
            (PendulumIlcMap::TrustRegion, TvStates::Measured, BOB, 1.0),
            (PendulumIlcMap::Paper, TvStates::Model, COMMAND, 1.0),
        ] {
            let t = task_with(|c| {
                c.ilc_map = map;
                c.ilc_tv_states = Some(states);
            });
            assert_eq!(t.config().regularisation(), lambda, "{map:?} {states:?}");
            let trial = trial_of(&t, t.theta_1());
            assert_eq!(t.control(&trial).unwrap(), trial.outcome.signals[signal]);
            let shift = if map == PendulumIlcMap::Paper { 1 } else { 0 };
            assert_eq!(t.required_shift(), Some(shift));
            let mut bare = trial.clone();
            bare.outcome.signals.clear();
            assert!(t.control(&bare).is_err());
        }
        let t = task_with(|c| c.ilc_regularisation = Some(2.5));
        assert_eq!(t.config().regularisation(), 2.5);
    }

    #[test]
    fn the_gram_matrix_is_the_transpose_times_the_matrix() {
        let a = DMatrix::from_fn(37, 9, |i, j| ((i * 9 + j) as f64 * 0.31).sin());
        let want = a.transpose() * &a;
        let got = gram(&a);
        assert!((&got - &want).amax() <= 1e-12, "{}", (&got - &want).amax());
    }
}

#[cfg(test)]
mod ltv_tests {
    use super::*;

    /// With the model equal to the plant, the time-varying linearisation along a trial
    /// predicts how the bob moves when θ changes a little (states estimated from the
    /// measured paths, so only to a few per cent).
    #[test]
    fn the_time_varying_jacobian_predicts_the_plant() {
        let t = Pendulum::new(PendulumConfig::default().check().unwrap()).unwrap();
        let theta = t.theta_1().clone();
        let o = t.outcome(&t.policy.command(&theta)).unwrap();
        let values = |name: &str| o.signals[name].values.clone();
        let jac = ltv::jacobian(
            &t.model_dynamics,
            t.config.model.l,
            &values(WRIST),
            &values(BOB),
            &values(COMMAND),
            t.policy.basis_matrix(),
            t.config.sample_dt,
        );
        let step = Params::from_fn(80, |i, _| 1e-4 * ((i as f64) * 0.9).sin());
        let moved = t.simulate(&t.policy.command(&(&theta + &step)));
        let base = t.simulate(&t.policy.command(&theta));
        let predicted = &jac * &step;
        let actual = nalgebra::DVector::from_fn(600, |r, _| {
            let (k, a) = (r % 300, r / 300);
            moved.bob[k][a] - base.bob[k][a]
        });
        let error = (&predicted - &actual).norm() / actual.norm();
        assert!(error < 0.05, "relative error {error}");
        // Kernels far from a sample contribute exact zeros, never subnormal numbers.
        let subnormal = |m: &DMatrix<f64>| m.iter().filter(|v| v.is_subnormal()).count();
        assert_eq!(subnormal(t.policy.basis_matrix()), 0);
        assert_eq!(subnormal(&jac), 0);
        // The nominal LTI model, by contrast, is off by far more along this swinging trial.
        let lti = nalgebra::DVector::from_fn(600, |r, _| {
            let (k, a) = (r % 300, r / 300);
            (t.lifted_basis.row(k) * step.rows(a * 40, 40))[(0, 0)]
        });
        let lti_error = (&lti - &actual).norm() / actual.norm();
        assert!(
            lti_error > 5.0 * error,
            "LTI {lti_error} vs time-varying {error}"
        );
        // Linearised stage by stage from the measured states (the trust-region map's J), the
        // prediction is closer still.
        let stagewise = t
            .tv_jacobian(&values(WRIST), &values(BOB), &values(COMMAND), true)
            .unwrap();
        let stagewise_error = (&stagewise * &step - &actual).norm() / actual.norm();
        assert!(
            stagewise_error < 0.5 * error,
            "stagewise {stagewise_error} vs sampled {error}"
        );
    }
}
