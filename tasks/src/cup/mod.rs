//! The cup task of the paper's §4.3: carry a glass of water along a fixed path as fast as
//! possible without spilling, by learning the DMP's speed profile ν(x) (eqs. 9–14).
//!
//! # Definition (all defaults are [`CupConfig`] fields)
//! - Path p(s) = (0.6 s, 0.1(1 − cos πs), 0.1 sin πs) m, s ∈ [0, 1]: an S-bend in the
//!   horizontal plane (the first two coordinates) with a 0.1 m lift, length 0.677 m; |p'(s)|
//!   is constant, so s is exactly the normalised arc length. The demonstration runs it with
//!   minimum-jerk timing over T₀ = 3 s, sampled at 1 ms with analytic derivatives.
//! - Policy: the DMP of eqs. (9)–(11) with 3 DOF, 25 kernels each (α_z = 25, β_z = α_z/4,
//!   α_x = −ln 0.01, kernels placed by `Kernels::spaced` as in the via-point task, τ = T₀,
//!   y₀ and g the demonstration's ends, forcing f(x) = Σ wᵢΨᵢ(x) x/ΣΨᵢ(x) without (g − y₀)
//!   scaling), fitted once to the demonstration by least squares (eq. 8, Euler phase). θ is
//!   the speed profile's weights v (M = 10 kernels): ν(x) = max(ν_min, 1 + vᵀΨ̄(x)) with
//!   ν_min = 0.2 (eqs. 12–14). Explicit Euler at 1 ms in the order phase, position,
//!   velocity, each from the step's old values; the cup's velocity is ẏ = ν z/τ and its
//!   acceleration (ẏ_{k+1} − ẏ_k)/dt, held over the step.
//! - End of motion: the first step with x ≤ 0.01, the crossing time interpolated linearly
//!   (so the cost is continuous in v). The simulation and the sensor go on for 0.5 s after
//!   it, the DMP still integrating, because liquid set moving by the final deceleration can
//!   still spill.
//! - Slosh: the first lateral mode as an equivalent damped pendulum per horizontal axis,
//!   φ̈ + 2ζωφ̇ + ω²φ = −a/L with ω² = (gξ/R) tanh(ξh/R), ξ = 1.841184, L = g/ω², ζ = 0.02,
//!   radius R = 0.035 m, fill h = 0.09 m, discretised exactly for the held acceleration
//!   (matrix exponential), from rest. The wall elevation is η = kR|φ| with k = 2/(ξ² − 1),
//!   |φ| the resultant of both axes.
//! - Sensor and cost (eq. 22): a ring 12 mm above the resting level; U = 9 V while
//!   η ≥ 12 mm, else 0 V, read every 1 ms; one cost step per 10 ms window, r = γ = 10 when
//!   some reading of the window has U ≥ U₀ = 5 V (reading at 1 kHz means a faster profile
//!   cannot slip a spill between 100 Hz samples); terminal cost 50 × the duration in s.
//!   Each window is stamped with the phase at its first reading.
//!
//! # Speed ILC ([`CupIlc`])
//! The paper's rule (eqs. 16–18 with b = U − U₀ of eq. 23) speeds the motion up almost
//! uniformly until it spills; it stays reachable as [`CupIlc::Paper`]. [`LevelIlc`] scales
//! the whole profile by the measured peak elevation. The default, [`ModelIlc`], corrects the
//! measured elevation of every window with the sensitivity of a *nominal* model (the policy
//! and the slosh mode of [`CupConfig::model`], never the simulated [`CupConfig::plant`]) and
//! steps to the shortest motion the linearised ring constraint allows.
//!
//! The phase functions (the forcing term per DOF and the speed kernels) are tabulated over
//! u = −ln x for cubic Hermite interpolation with exact slopes, which keeps a rollout
//! within its time budget; a test checks that the cost, duration and peak elevation agree
//! with evaluating every kernel at every step to 1e-6.

mod experiment;
mod ilc;
mod optimum;
mod sim;

pub use ilc::{LevelIlc, ModelIlc, Screened};
pub use optimum::{CupOptimum, CupOptimumOptions};

use crate::error::{TaskError, policy};
use direx_core::validate::{Check, Valid, at_least, positive, require};
use direx_core::{IlcModel, Outcome, Params, Plan, Signal, StreamRng, Task, Trial, signal};
use direx_policies::{
    Demo, FitOptions, Gains, Kernels, PhaseEnd, PhaseModel, Sampling, Solver, SpeedPolicy, fit,
};
use nalgebra::{DMatrix, Vector2};
use serde::{Deserialize, Serialize};
use sim::Slosh;
use std::sync::Arc;

/// ξ, the first root of J₁′ (the first lateral mode of a cylindrical tank).
pub const XI: f64 = 1.841184;

/// The peak wall elevation η of each cost window, m (signal of a trial, stamped like the
/// cost steps; what [`LevelIlc`] reads).
pub const LEVEL: &str = "cup.level";

/// Which speed ILC directs the first phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CupIlc {
    /// The paper's eqs. (16)–(18) with b = U − U₀ per window (eq. 23; U the window's
    /// highest reading, so +4 V where it spilled and −5 V elsewhere), ν_max, ξ_ν, ξ_d, δt
    /// from the settings.
    Paper,
    /// [`LevelIlc`]: eq. (17) on ln ν with the measured peak wall elevation's log-ratio to
    /// `ilc_margin` × the ring height as the error.
    Level,
    /// [`ModelIlc`]: the measured elevation per window with the nominal model's sensitivity
    /// to v; each step lowers the duration as far as the linearised constraint allows.
    #[default]
    Model,
}

/// How [`ModelIlc`]'s step length follows the trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CupTrustRule {
    /// Each step starts from the best directed trial so far; its trust length starts at
    /// `ilc_trust`, grows by `ilc_trust_growth` (up to `ilc_trust_max`) after a trial that
    /// lowers the best cost and shrinks by it after one that does not, as a trust region
    /// does: long steps while the linearised model predicts well, short ones near the ring.
    #[default]
    Adaptive,
    /// Each step starts from the last trial with the trust length `ilc_trust` (the map
    /// before the adaptive rule).
    Fixed,
}

/// The cup task's settings: every number that defines the benchmark.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CupConfig {
    /// T₀, the demonstration's duration and the DMP's τ, s.
    pub demo_duration: f64,
    /// The Euler step and the sensor's reading interval, s.
    pub dt: f64,
    /// Kernels per DOF of the shape DMP.
    pub kernels: usize,
    /// M, kernels of the speed profile (the length of θ).
    pub speed_kernels: usize,
    /// ν_min, the floor of the speed profile.
    pub nu_min: f64,
    /// The phase at which the motion ends.
    pub end_phase: f64,
    /// How long the simulation and the sensor go on after the end, s.
    pub settle: f64,
    /// The simulated glass and liquid.
    pub plant: Liquid,
    /// The nominal glass and liquid the model-based ILC uses (the plant's nominal values
    /// by default).
    pub model: Liquid,
    /// g, m/s².
    pub gravity: f64,
    /// The ring's height above the resting level, m.
    pub ring: f64,
    /// The sensor's reading while the liquid touches the ring, V.
    pub sensor_high: f64,
    /// U₀ of eqs. (22)–(23), V.
    pub u0: f64,
    /// γ of eq. (22).
    pub gamma: f64,
    /// Readings per cost window.
    pub window: usize,
    /// The terminal cost per second of duration.
    pub duration_weight: f64,
    /// Which speed ILC directs the first phase.
    pub ilc: CupIlc,
    /// [`CupIlc::Model`] and [`CupIlc::Level`]: the target peak elevation as a fraction of
    /// the ring height.
    pub ilc_margin: f64,
    /// [`CupIlc::Level`]: the largest factor by which one step changes ν.
    pub ilc_step_limit: f64,
    /// [`CupIlc::Level`]: the highest ν a step may set.
    pub ilc_nu_cap: f64,
    /// [`CupIlc::Model`]: the longest step in v (the first step's, with the adaptive rule).
    pub ilc_trust: f64,
    /// [`CupIlc::Model`]: how the step length follows the trials.
    pub ilc_trust_rule: CupTrustRule,
    /// [`CupIlc::Model`] with [`CupTrustRule::Adaptive`]: the factor by which the trust
    /// length grows after a directed trial that lowers the best cost and shrinks after one
    /// that does not.
    pub ilc_trust_growth: f64,
    /// [`CupIlc::Model`] with [`CupTrustRule::Adaptive`]: the longest the trust length grows.
    pub ilc_trust_max: f64,
    /// [`CupIlc::Model`] with [`CupTrustRule::Adaptive`]: the schedule switches to random
    /// exploration after this many directed trials in a row that do not lower the best cost
    /// (with the fixed rule, after the first, the paper's rule).
    pub ilc_patience: usize,
    /// The directed learners' random phase: draws whose nominal-model peak elevation is
    /// above this fraction of the ring height are moved back towards the policy
    /// ([`Screened`]); `null` executes every draw as drawn.
    pub explore_screen: Option<f64>,
    /// ν_max of eq. (16) ([`CupIlc::Paper`]).
    pub nu_max: f64,
    /// ξ_ν of eq. (16) ([`CupIlc::Paper`]).
    pub xi_nu: f64,
    /// ξ_d of eq. (16) ([`CupIlc::Paper`]).
    pub xi_d: f64,
    /// δt of eq. (18), s ([`CupIlc::Paper`]).
    pub delta_t: f64,
}

impl Default for CupConfig {
    fn default() -> Self {
        Self {
            demo_duration: 3.0,
            dt: 0.001,
            kernels: 25,
            speed_kernels: 10,
            nu_min: 0.2,
            end_phase: 0.01,
            settle: 0.5,
            plant: Liquid::default(),
            model: Liquid::default(),
            gravity: 9.81,
            ring: 0.012,
            sensor_high: 9.0,
            u0: 5.0,
            gamma: 10.0,
            window: 10,
            duration_weight: 50.0,
            ilc: CupIlc::Model,
            ilc_margin: 0.95,
            ilc_step_limit: 1.5,
            ilc_nu_cap: 8.0,
            ilc_trust: 2.0,
            ilc_trust_rule: CupTrustRule::Adaptive,
            ilc_trust_growth: 2.0,
            ilc_trust_max: 16.0,
            ilc_patience: 3,
            explore_screen: Some(0.95),
            nu_max: 3.0,
            xi_nu: 1.0,
            xi_d: 1.0,
            delta_t: 0.05,
        }
    }
}

impl CupConfig {
    /// Validates the settings.
    pub fn check(self) -> Result<Valid<Self>, TaskError> {
        Check::check(self)
    }

    /// ω of the plant's slosh mode, rad/s.
    pub fn omega(&self) -> f64 {
        self.plant.omega(self.gravity)
    }
}

/// The glass and its liquid: what sets the first lateral slosh mode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Liquid {
    /// ζ, the mode's damping ratio.
    pub zeta: f64,
    /// R, the glass's inner radius, m.
    pub radius: f64,
    /// h, the fill height, m.
    pub fill: f64,
}

impl Default for Liquid {
    /// ζ = 0.02, R = 0.035 m, h = 0.09 m.
    fn default() -> Self {
        Self {
            zeta: 0.02,
            radius: 0.035,
            fill: 0.09,
        }
    }
}

impl Liquid {
    /// ω of the slosh mode, rad/s: ω² = (gξ/R) tanh(ξh/R).
    pub fn omega(&self, gravity: f64) -> f64 {
        (gravity * XI / self.radius * (XI * self.fill / self.radius).tanh()).sqrt()
    }

    /// k R with k = 2/(ξ² − 1): the wall elevation per radian of the equivalent pendulum, m.
    pub fn elevation_per_radian(&self) -> f64 {
        2.0 / (XI * XI - 1.0) * self.radius
    }

    fn check(&self, which: &'static str) -> Result<(), direx_core::Invalid> {
        require(
            which,
            "zeta in [0, 1)",
            self.zeta,
            (0.0..1.0).contains(&self.zeta),
        )?;
        require(
            which,
            "radius > 0",
            self.radius,
            self.radius > 0.0 && self.radius.is_finite(),
        )?;
        require(
            which,
            "fill > 0",
            self.fill,
            self.fill > 0.0 && self.fill.is_finite(),
        )?;
        Ok(())
    }
}

impl Check for CupConfig {
    type Error = TaskError;

    fn validate(&self) -> Result<(), TaskError> {
        positive("demo_duration", self.demo_duration)?;
        positive("dt", self.dt)?;
        require(
            "dt",
            "<= demo_duration / 10 and >= demo_duration / 1e6",
            self.dt,
            self.dt <= self.demo_duration / 10.0 && self.dt >= self.demo_duration / 1e6,
        )?;
        at_least("kernels", self.kernels, 2)?;
        require(
            "kernels",
            "<= 500",
            self.kernels as f64,
            self.kernels <= 500,
        )?;
        at_least("speed_kernels", self.speed_kernels, 1)?;
        require(
            "speed_kernels",
            "<= 200",
            self.speed_kernels as f64,
            self.speed_kernels <= 200,
        )?;
        positive("nu_min", self.nu_min)?;
        require("nu_min", ">= 0.01", self.nu_min, self.nu_min >= 0.01)?;
        require(
            "end_phase",
            "in (1e-4, 1)",
            self.end_phase,
            self.end_phase > 1e-4 && self.end_phase < 1.0,
        )?;
        require(
            "settle",
            "in [0, 60]",
            self.settle,
            (0.0..=60.0).contains(&self.settle),
        )?;
        self.plant.check("plant")?;
        self.model.check("model")?;
        positive("gravity", self.gravity)?;
        positive("ring", self.ring)?;
        positive("sensor_high", self.sensor_high)?;
        positive("u0", self.u0)?;
        require("u0", "< sensor_high", self.u0, self.u0 < self.sensor_high)?;
        positive("gamma", self.gamma)?;
        at_least("window", self.window, 1)?;
        positive("duration_weight", self.duration_weight)?;
        positive("ilc_margin", self.ilc_margin)?;
        require(
            "ilc_step_limit",
            "> 1 and finite",
            self.ilc_step_limit,
            self.ilc_step_limit > 1.0 && self.ilc_step_limit.is_finite(),
        )?;
        positive("ilc_nu_cap", self.ilc_nu_cap)?;
        positive("ilc_trust", self.ilc_trust)?;
        require(
            "ilc_trust_growth",
            "> 1 and finite",
            self.ilc_trust_growth,
            self.ilc_trust_growth > 1.0 && self.ilc_trust_growth.is_finite(),
        )?;
        require(
            "ilc_trust_max",
            ">= ilc_trust and finite",
            self.ilc_trust_max,
            self.ilc_trust_max >= self.ilc_trust && self.ilc_trust_max.is_finite(),
        )?;
        at_least("ilc_patience", self.ilc_patience, 1)?;
        if let Some(screen) = self.explore_screen {
            positive("explore_screen", screen)?;
        }
        positive("nu_max", self.nu_max)?;
        require(
            "nu_max",
            ">= nu_min (the speed profile's bounds)",
            self.nu_max,
            self.nu_max >= self.nu_min,
        )?;
        direx_core::validate::non_negative("xi_nu", self.xi_nu)?;
        direx_core::validate::non_negative("xi_d", self.xi_d)?;
        direx_core::validate::non_negative("delta_t", self.delta_t)?;
        for liquid in [self.plant, self.model] {
            let w = liquid.omega(self.gravity) * self.dt;
            require(
                "omega * dt",
                "< 1 (the slosh mode must be resolved)",
                w,
                w < 1.0,
            )?;
        }
        Ok(())
    }
}

/// The path p(s), its derivative dp/ds and second derivative d²p/ds².
pub fn path(s: f64) -> [[f64; 3]; 3] {
    use std::f64::consts::PI;
    let (sin, cos) = (PI * s).sin_cos();
    [
        [0.6 * s, 0.1 * (1.0 - cos), 0.1 * sin],
        [0.6, 0.1 * PI * sin, 0.1 * PI * cos],
        [0.0, 0.1 * PI * PI * cos, -0.1 * PI * PI * sin],
    ]
}

/// The demonstration: the path with minimum-jerk timing over `duration`, sampled every `dt`.
pub fn demonstration(duration: f64, dt: f64) -> Result<Demo, TaskError> {
    let n = (duration / dt).round() as usize;
    let t: Vec<f64> = (0..=n).map(|k| k as f64 * duration / n as f64).collect();
    let (mut y, mut yd, mut ydd) = (
        DMatrix::zeros(n + 1, 3),
        DMatrix::zeros(n + 1, 3),
        DMatrix::zeros(n + 1, 3),
    );
    for (k, tk) in t.iter().enumerate() {
        let r = tk / duration;
        let s = 10.0 * r.powi(3) - 15.0 * r.powi(4) + 6.0 * r.powi(5);
        let sd = (30.0 * r.powi(2) - 60.0 * r.powi(3) + 30.0 * r.powi(4)) / duration;
        let sdd = (60.0 * r - 180.0 * r.powi(2) + 120.0 * r.powi(3)) / (duration * duration);
        let [p, dp, ddp] = path(s);
        for j in 0..3 {
            y[(k, j)] = p[j];
            yd[(k, j)] = dp[j] * sd;
            ydd[(k, j)] = ddp[j] * sd * sd + dp[j] * sdd;
        }
    }
    Demo::new(t, y, yd, ydd).map_err(policy("the demonstration"))
}

/// The cup task's policy: `policies`' speed-profile DMP with θ = v over the speed kernels,
/// the shape fitted once to the demonstration, and plans that end with the motion (every
/// Euler step from the start until `settle` after the phase crosses `end_phase`,
/// [`SpeedPolicy::with_phase_end`]).
fn speed_policy(config: &CupConfig) -> Result<SpeedPolicy, TaskError> {
    let demo = demonstration(config.demo_duration, config.dt)?;
    let gains = Gains::default();
    let kernels = Kernels::spaced(config.kernels, gains.alpha_x).map_err(policy("kernels"))?;
    let options = FitOptions {
        gains,
        kernels,
        constraints: Default::default(),
        solver: Solver::Direct,
        phase: PhaseModel::Euler { dt: config.dt },
    };
    let dmp = fit(&demo, &options).map_err(policy("DMP fit"))?;
    let speed_kernels =
        Kernels::spaced(config.speed_kernels, gains.alpha_x).map_err(policy("speed_kernels"))?;
    let end = PhaseEnd {
        end_phase: config.end_phase,
        settle: config.settle,
    };
    SpeedPolicy::new(
        dmp,
        speed_kernels,
        config.nu_min,
        Sampling::every_step(config.dt),
    )
    .and_then(|p| p.with_phase_end(end))
    .map_err(policy("the speed policy"))
}

/// What one cup trial did, beyond its cost.
#[derive(Debug, Clone, PartialEq)]
pub struct CupRun {
    /// The outcome: one cost step per window, the terminal cost, signals and parts.
    pub outcome: Outcome,
    /// The crossing time, s.
    pub duration: f64,
    /// Windows in which the liquid reached the ring.
    pub spill_windows: usize,
    /// The highest wall elevation, m.
    pub peak_level: f64,
    /// The step at which it occurred.
    pub peak_step: usize,
}

/// The cup task: the policy, the slosh model and the sensor.
#[derive(Debug, Clone)]
pub struct Cup {
    config: CupConfig,
    policy: Arc<SpeedPolicy>,
    slosh: Slosh,
    model_slosh: Slosh,
    theta_1: Params,
}

impl Cup {
    /// The task for checked settings (fits the DMP to the demonstration).
    pub fn new(config: Valid<CupConfig>) -> Result<Self, TaskError> {
        let config = config.into_inner();
        let policy = Arc::new(speed_policy(&config)?);
        let slosh_of =
            |l: &Liquid| Slosh::new(l.omega(config.gravity), l.zeta, config.gravity, config.dt);
        let (slosh, model_slosh) = (slosh_of(&config.plant), slosh_of(&config.model));
        let theta_1 = Params::zeros(config.speed_kernels);
        Ok(Self {
            config,
            policy,
            slosh,
            model_slosh,
            theta_1,
        })
    }

    /// The settings.
    pub fn config(&self) -> &CupConfig {
        &self.config
    }

    /// The speed policy.
    pub fn policy(&self) -> &Arc<SpeedPolicy> {
        &self.policy
    }

    /// θ₁ = 0: the demonstrated speed, ν ≡ 1.
    pub fn theta_1(&self) -> &Params {
        &self.theta_1
    }

    /// The wall elevation η of the plant at every step of `plan`, m.
    pub fn levels(&self, plan: &Plan) -> Vec<f64> {
        levels(plan, &self.slosh, self.config.plant.elevation_per_radian())
    }

    /// The nominal model's peak wall elevation in each cost window of `plan`, m: what the
    /// model-based ILC predicts the plant would show.
    pub fn model_window_levels(&self, plan: &Plan) -> Vec<f64> {
        let model = levels(
            plan,
            &self.model_slosh,
            self.config.model.elevation_per_radian(),
        );
        window_peaks(&model, self.config.window)
    }

    /// Runs the slosh model and the sensor along `plan` and scores it (eq. 22).
    pub fn score(&self, plan: &Plan) -> Result<CupRun, TaskError> {
        let c = &self.config;
        let duration = self
            .policy
            .duration(plan)
            .ok_or(TaskError::Rule("the plan never reaches the end phase"))?;
        let levels = self.levels(plan);
        let peaks = window_peaks(&levels, c.window);
        let mut costs = Vec::with_capacity(peaks.len());
        let mut stamps = Vec::with_capacity(peaks.len());
        let mut deviation = Vec::with_capacity(peaks.len());
        let mut spills = 0;
        for (w, &peak) in peaks.iter().enumerate() {
            let spilled = peak >= c.ring;
            spills += usize::from(spilled);
            costs.push(if spilled { c.gamma } else { 0.0 });
            stamps.push(plan.phase[w * c.window]);
            // b = U − U₀ (eq. 23) with U the window's highest reading.
            deviation.push(if spilled { c.sensor_high } else { 0.0 } - c.u0);
        }
        let (peak_step, peak_level) =
            levels
                .iter()
                .copied()
                .enumerate()
                .fold(
                    (0, 0.0),
                    |best, (k, l)| if l > best.1 { (k, l) } else { best },
                );
        if !duration.is_finite() {
            return Err(TaskError::NotFinite {
                what: "the motion's duration",
                value: duration,
            });
        }
        if !peak_level.is_finite() {
            return Err(TaskError::NotFinite {
                what: "the liquid's peak level",
                value: peak_level,
            });
        }
        let column = |v: Vec<f64>| DMatrix::from_vec(v.len(), 1, v);
        let mut outcome = Outcome::new(costs, c.duration_weight * duration)
            .with_phase(stamps.clone())
            .with_signal(
                signal::ILC_DEVIATION,
                Signal::new(stamps.clone(), column(deviation)),
            )
            .with_signal(LEVEL, Signal::new(stamps, column(peaks)));
        outcome.parts = vec![
            direx_core::CostPart {
                name: "duration".into(),
                value: duration,
            },
            direx_core::CostPart {
                name: "spill_windows".into(),
                value: spills as f64,
            },
            direx_core::CostPart {
                name: "peak_level".into(),
                value: peak_level,
            },
        ];
        Ok(CupRun {
            outcome,
            duration,
            spill_windows: spills,
            peak_level,
            peak_step,
        })
    }

    /// Rolls out θ and scores it.
    pub fn evaluate(&self, theta: &Params) -> Result<CupRun, TaskError> {
        self.score(&self.policy.rollout(theta).map_err(policy("the rollout"))?)
    }
}

impl Task for Cup {
    fn run(
        &self,
        plan: &Plan,
        _theta: &Params,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Outcome> {
        Ok(self.score(plan)?.outcome)
    }
}

/// The highest of `levels` in each window of `window` readings (the last may be shorter).
fn window_peaks(levels: &[f64], window: usize) -> Vec<f64> {
    levels
        .chunks(window)
        .map(|w| w.iter().copied().fold(0.0, f64::max))
        .collect()
}

/// The wall elevation at every step of `plan` for the slosh mode `slosh`, from rest.
fn levels(plan: &Plan, slosh: &Slosh, elevation_per_radian: f64) -> Vec<f64> {
    let (mut sx, mut sy) = (Vector2::<f64>::zeros(), Vector2::<f64>::zeros());
    let mut out = Vec::with_capacity(plan.len());
    for r in 0..plan.len() {
        out.push(elevation_per_radian * (sx[0] * sx[0] + sy[0] * sy[0]).sqrt());
        let a = plan.acceleration.row(r);
        slosh.step(&mut sx, a[0]);
        slosh.step(&mut sy, a[1]);
    }
    out
}

/// Speed-profile ILC's view of the cup policy (Section 3.2): the controlled signal of a
/// trial is ν_j at its windows' phase stamps, and a corrected ν maps back to v by the
/// least-squares fit of eq. (12).
impl IlcModel for Cup {
    fn control(&self, trial: &Trial) -> direx_core::Result<Signal> {
        let phase = &trial.outcome.phase;
        let values = DMatrix::from_iterator(
            phase.len(),
            1,
            phase.iter().map(|&x| self.policy.nu(&trial.theta, x)),
        );
        Ok(Signal::new(phase.clone(), values))
    }

    fn to_params(&self, u: &Signal, _trial: &Trial) -> direx_core::Result<Params> {
        let fitted = direx_policies::SpeedProfile::fit(
            self.policy.kernels().clone(),
            &u.stamps,
            u.values.as_slice(),
        )?;
        Ok(Params::from_column_slice(fitted.weights()))
    }
}
