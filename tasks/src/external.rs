//! The `external` task of a robot session: the user's own robot executes every trial, and
//! the policy is the user's DMP.
//!
//! The DMP is the paper's formulation (eqs. 2–6, with the speed profile ν(x) = 1 + vᵀΨ(x)
//! of eqs. 9–12 when learning the speed), rolled out by explicit Euler at `dt` and sampled
//! every `every` steps. Two things can be learned:
//!
//! - **the shape** (θ = the weights w, D·K of them, DOF-major: DOF 1's K weights, then
//!   DOF 2's, …): directed exploration is the trajectory ILC of eq. (15) on the executed
//!   positions, u(k, j+1) = κ (u(k, j) + η e(k + 1, j)), with e(k) the signed error the
//!   user measures on the robot (signal `ilc.error`, one row per plan sample, one column
//!   per DOF) and u the plan direx handed out; the corrected u maps back to θ by the
//!   least-squares fit of eq. (8);
//! - **the speed profile** (θ = v, M weights): the phase-domain speed ILC of eqs. (16)–(18)
//!   with b(x_n) the task-constraint deviation the user measures (signal `ilc.deviation`,
//!   one row per plan sample, one column), ν fitted back to v by eq. (12).
//!
//! It is registered like every task (`external`), with its configuration
//! ([`ExternalConfig`]) set by `session new --set key=value` or `--config`; `--dmp` and
//! `--demo` fill its `dmp` key. direx cannot simulate the robot, so its [`Task`] refuses to
//! run: `session run` is for simulated tasks only.

use crate::error::TaskError;
use crate::experiment::{
    Experiment, LearnerKind, LearnerSettings, Setup, SignalNeed, TaskDef, ThetaBlock,
    trajectory_ilc,
};
use direx_core::validate::{Check, Valid, at_least, positive, require, unit_interval};
use direx_core::{
    Explorer, IlcModel, Outcome, Params, Plan, Policy, Signal, StreamRng, Task, Trial,
};
use direx_explorers::{EndRule, Gaussian, IlcConfig, SpeedIlc, SpeedIlcConfig, SwitchRule};
use direx_policies::file::DmpFile;
use direx_policies::quat::{self, Quat};
use direx_policies::{
    Dmp, DmpPolicy, Kernels, PhaseModel, PoseDmp, PoseDmpFile, PosePolicy, Sampling, SpeedPolicy,
};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// What an external session learns and how its plans are rendered: the `external` task's
/// configuration, stored with the session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExternalConfig {
    /// The DMP (e.g. from `direx dmp fit`); its weights are θ₁ when learning the shape.
    /// Required: `session new --dmp FILE` or `--demo FILE` sets it.
    pub dmp: Option<DmpFile>,
    /// A pose DMP (`direx dmp fit` of a pose demonstration) in place of `dmp`: position
    /// and orientation learned together, θ = the position weights then the orientation
    /// weights; `ilc.error` then has six columns, the position error and the rotation
    /// vector 2 log(q_desired ⊗ q̄_measured). `--demo` and `--dmp` with a pose file set it.
    #[serde(default)]
    pub pose: Option<PoseDmpFile>,
    /// Euler step of the rollout, s.
    pub dt: f64,
    /// Every how many Euler steps a plan sample is recorded.
    pub every: usize,
    /// `Some(M)`: learn a speed profile of M kernels (θ = v, starting from ν ≡ 1) instead
    /// of the shape.
    pub speed: Option<usize>,
    /// ν_max of eq. (16) (speed learning).
    pub nu_max: f64,
    /// ξ_ν of eq. (16) (speed learning).
    pub xi_nu: f64,
    /// ξ_d of eq. (16) (speed learning).
    pub xi_d: f64,
    /// δt of eq. (18), s (speed learning).
    pub delta_t: f64,
    /// κ in (0, 1], ILC's forgetting factor (eq. 15 or 17); `--eta`-style flags override
    /// neither this nor `eta`.
    pub kappa: f64,
    /// η, ILC's learning gain (eq. 15 or 17); the `--eta` flag, when given, wins.
    pub eta: f64,
    /// The prediction lead of eq. (15)'s e(k + δ) (shape learning): `"auto"` (estimated
    /// from the trials told so far, re-estimated with every trial, at most a quarter of the
    /// plan), a number of plan samples (`3`), or seconds (`"0.04s"`). Sessions created
    /// before the setting existed read as 1 sample, eq. (15) as printed.
    #[serde(default = "lead_of_eq_15")]
    pub ilc_lead: Lead,
    /// Cutoff (Hz) of the zero-phase low-pass Q-filter on ILC's correction (shape
    /// learning); `null` for none.
    pub ilc_q_cutoff: Option<f64>,
    /// When directed exploration hands over to random: `first_non_decrease` (the paper's:
    /// the first directed trial that does not lower the best cost), `patience:K` (K such
    /// trials in a row), or `relative:R` (a trial that lowers the best by less than the
    /// fraction R).
    pub switch: String,
    /// The random phase's scale (shape learning, the PI²-family learners): σ is set at each
    /// random proposal so that the plan moves, in root mean square, by this fraction of
    /// the root-mean-square `ilc.error` of the best trial so far, the size of what is left
    /// to learn; `null` keeps the fixed σ of the preset or `--sigma`. Sessions created
    /// before the setting existed read as `null`.
    #[serde(default)]
    pub explore_ratio: Option<f64>,
    /// Where the random phase samples (the PI²-family learners): `best`, around the best
    /// trial so far, so that no random trial starts from a policy worse than the best the
    /// robot has executed (the updater's θ_i, a blend of the N_b best trials, is not
    /// executed and can be worse than the best of them); or `policy`, around θ_i, as
    /// Algorithm 1 does. Sessions created before the setting existed read as `policy`.
    #[serde(default = "around_policy")]
    pub explore_around: String,
}

/// Where sessions created before `explore_around` existed sample: around θ_i.
fn around_policy() -> String {
    "policy".into()
}

/// The prediction lead of an external session's trajectory ILC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Lead {
    /// A fixed lead in plan samples.
    Samples(usize),
    /// `"auto"`, or seconds as `"0.04s"`.
    Named(String),
}

/// The lead of eq. (15) as printed: one sample.
fn lead_of_eq_15() -> Lead {
    Lead::Samples(1)
}

/// A lead resolved against the plan's sample period.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ResolvedLead {
    Auto,
    Samples(usize),
}

/// The largest automatic lead as a fraction of the plan's samples.
const AUTO_LEAD_FRACTION: usize = 4;

impl Lead {
    fn resolve(&self, sample_period: f64) -> Result<ResolvedLead, TaskError> {
        let bad = || {
            TaskError::Rule(
                "ilc_lead must be \"auto\", a whole number of samples, or seconds such as \"0.04s\"",
            )
        };
        match self {
            Lead::Samples(k) => Ok(ResolvedLead::Samples(*k)),
            Lead::Named(s) if s == "auto" => Ok(ResolvedLead::Auto),
            Lead::Named(s) => {
                let seconds: f64 = s
                    .strip_suffix('s')
                    .ok_or_else(bad)?
                    .trim()
                    .parse()
                    .map_err(|_| bad())?;
                if !(seconds.is_finite() && seconds >= 0.0) {
                    return Err(bad());
                }
                let samples = (seconds / sample_period).round();
                if samples > 1e6 {
                    return Err(bad());
                }
                Ok(ResolvedLead::Samples(samples as usize))
            }
        }
    }
}

/// An external configuration's switch rule.
fn parse_switch(s: &str) -> Result<SwitchRule, TaskError> {
    let bad = || {
        TaskError::Rule(
            "switch must be first_non_decrease, patience:K (K ≥ 1) or relative:R (0 ≤ R < 1)",
        )
    };
    match s.split_once(':') {
        None if s == "first_non_decrease" => Ok(SwitchRule::FirstNonDecrease),
        Some(("patience", k)) => {
            let k: usize = k.trim().parse().map_err(|_| bad())?;
            if k == 0 {
                return Err(bad());
            }
            Ok(SwitchRule::Patience(k))
        }
        Some(("relative", r)) => {
            let r: f64 = r.trim().parse().map_err(|_| bad())?;
            if !(0.0..1.0).contains(&r) {
                return Err(bad());
            }
            Ok(SwitchRule::RelativeImprovement(r))
        }
        _ => Err(bad()),
    }
}

impl Default for ExternalConfig {
    /// No DMP yet; Euler at 1 ms, a sample every 10 ms; the speed-ILC settings ν_max = 3,
    /// ξ_ν = ξ_d = 1, δt = 0.05 s (the cup task's); the paper's κ = 1, η = 0.5; an
    /// automatic lead, no Q-filter, the paper's switch rule, and a random phase around the
    /// best trial that moves the plan by a quarter of its error.
    fn default() -> Self {
        Self {
            dmp: None,
            pose: None,
            dt: 0.001,
            every: 10,
            speed: None,
            nu_max: 3.0,
            xi_nu: 1.0,
            xi_d: 1.0,
            delta_t: 0.05,
            kappa: 1.0,
            eta: 0.5,
            ilc_lead: Lead::Named("auto".into()),
            ilc_q_cutoff: None,
            switch: "first_non_decrease".into(),
            explore_ratio: Some(0.25),
            explore_around: "best".into(),
        }
    }
}

impl ExternalConfig {
    /// A shape-learning configuration for `dmp` at the defaults.
    pub fn new(dmp: DmpFile) -> Self {
        Self {
            dmp: Some(dmp),
            ..Self::default()
        }
    }
}

/// An external configuration without a DMP.
const NO_POLICY: TaskError = TaskError::Rule(
    "an external session needs a policy: --dmp FILE or --demo FILE (the `dmp` or `pose` key)",
);

impl Check for ExternalConfig {
    type Error = TaskError;

    fn validate(&self) -> Result<(), TaskError> {
        match (&self.dmp, &self.pose) {
            (None, None) => return Err(NO_POLICY),
            (Some(_), Some(_)) => {
                return Err(TaskError::Rule(
                    "an external session takes one policy: `dmp` or `pose`, not both",
                ));
            }
            (None, Some(_)) if self.speed.is_some() => {
                return Err(TaskError::Rule(
                    "speed learning takes a DMP (`dmp`), not a pose DMP (`pose`)",
                ));
            }
            _ => {}
        }
        positive("dt", self.dt)?;
        at_least("every", self.every, 1)?;
        if let Some(m) = self.speed {
            at_least("speed", m, 1)?;
        }
        positive("nu_max", self.nu_max)?;
        positive("delta_t", self.delta_t)?;
        unit_interval("kappa", self.kappa)?;
        require(
            "eta",
            "finite and non-zero",
            self.eta,
            self.eta.is_finite() && self.eta != 0.0,
        )?;
        self.ilc_lead.resolve(self.dt * self.every as f64)?;
        if let Some(f) = self.ilc_q_cutoff {
            positive("ilc_q_cutoff", f)?;
        }
        parse_switch(&self.switch)?;
        if let Some(r) = self.explore_ratio {
            positive("explore_ratio", r)?;
        }
        if !matches!(self.explore_around.as_str(), "best" | "policy") {
            return Err(TaskError::Rule("explore_around must be best or policy"));
        }
        Ok(())
    }
}

/// The trajectory ILC's view of a shape policy: u is the plan of the trial's θ, the error
/// is the user's `ilc.error`, and a corrected u maps back to θ by eq. (8).
struct ShapeModel {
    policy: Arc<DmpPolicy>,
    reference: Signal,
}

impl IlcModel for ShapeModel {
    fn control(&self, trial: &Trial) -> direx_core::Result<Signal> {
        let plan = self.policy.plan(&trial.theta)?;
        Ok(Signal::new(plan.time, plan.position))
    }

    fn to_params(&self, u: &Signal, _trial: &Trial) -> direx_core::Result<Params> {
        let phase = PhaseModel::Euler {
            dt: self.policy.sampling().dt,
        };
        Ok(self.policy.dmp().refit(&u.stamps, &u.values, phase)?)
    }

    fn reference(&self) -> Option<Signal> {
        Some(self.reference.clone())
    }
}

/// The trajectory ILC's view of a pose policy. u has six columns: the commanded position
/// and the commanded orientation as the rotation vector from the reference orientation,
/// 2 log(q_u ⊗ q̄_r) (the chart at the reference path). In that chart the error's rotation
/// vector 2 log(q_r ⊗ q̄_measured) is exactly r − y, so eq. (15)'s step u + η e is a step
/// on the manifold, its command exp(u/2) ⊗ q_r a unit quaternion, and its fixed point the
/// measured orientation on the reference. The corrected poses map back to θ by the
/// pose DMP's least-squares refit.
struct PoseModel {
    policy: Arc<PosePolicy>,
    /// The reference orientations, one per plan sample.
    orientation: Vec<Quat>,
    /// The reference in the chart: positions, then zero rotation vectors.
    reference: Signal,
}

impl PoseModel {
    fn new(policy: Arc<PosePolicy>, theta_1: &Params) -> direx_core::Result<Self> {
        let plan = policy.plan(theta_1)?;
        let orientation = (0..plan.len()).map(|k| pose_row(&plan, k)).collect();
        let values = nalgebra::DMatrix::from_fn(plan.len(), 6, |k, c| {
            if c < 3 { plan.position[(k, c)] } else { 0.0 }
        });
        Ok(Self {
            policy,
            orientation,
            reference: Signal::new(plan.time, values),
        })
    }
}

/// The orientation of sample `k` of a pose plan.
fn pose_row(plan: &Plan, k: usize) -> Quat {
    let p = &plan.position;
    [p[(k, 3)], p[(k, 4)], p[(k, 5)], p[(k, 6)]]
}

impl IlcModel for PoseModel {
    fn control(&self, trial: &Trial) -> direx_core::Result<Signal> {
        let plan = self.policy.plan(&trial.theta)?;
        let values = nalgebra::DMatrix::from_fn(plan.len(), 6, |k, c| {
            if c < 3 {
                plan.position[(k, c)]
            } else {
                quat::difference(&pose_row(&plan, k), &self.orientation[k])[c - 3]
            }
        });
        Ok(Signal::new(plan.time, values))
    }

    fn to_params(&self, u: &Signal, _trial: &Trial) -> direx_core::Result<Params> {
        let n = u.values.nrows();
        direx_core::validate::same_len("ILC signal samples", self.orientation.len(), n)?;
        let position = u.values.columns(0, 3).into_owned();
        let q: Vec<Quat> = (0..n)
            .map(|k| {
                let r = [u.values[(k, 3)], u.values[(k, 4)], u.values[(k, 5)]];
                quat::rotate(&r, &self.orientation[k])
            })
            .collect();
        let phase = PhaseModel::Euler {
            dt: self.policy.sampling().dt,
        };
        Ok(self.policy.dmp().refit(&u.stamps, &position, &q, phase)?)
    }

    fn reference(&self) -> Option<Signal> {
        Some(self.reference.clone())
    }
}

/// An external session's random phase: the Gaussian's draw θ_i + ε, ε ~ N(0, σ² I),
/// turned into c + s ε.
///
/// - c is the best trial's θ (`explore_around = best`), else θ_i;
/// - s (with `explore_ratio`) makes the plan move by `ratio` × the root-mean-square
///   `ilc.error` of the best trial that carries it, in expectation:
///   s σ ‖J‖_F / √(samples · DOF) = ratio · rms(e), J the plan positions' Jacobian in θ
///   (the plan is linear in the weights); else s = 1.
///
/// When the updater adapts Σ itself (CMA-ES) the draw is unchanged.
struct RobotRandom {
    inner: Gaussian,
    sigma: f64,
    ratio: Option<f64>,
    around_best: bool,
    policy: Arc<dyn Policy>,
    theta_1: Params,
    plan_per_sigma: std::sync::OnceLock<direx_core::Result<f64>>,
}

impl RobotRandom {
    /// ‖J‖_F / √(samples · DOF): the plan's root-mean-square change per unit standard
    /// deviation of every weight, from one rollout per weight.
    fn plan_per_sigma(&self) -> direx_core::Result<f64> {
        let computed = self.plan_per_sigma.get_or_init(|| {
            let base = self.policy.plan(&self.theta_1)?.position;
            let mut sum = 0.0;
            for i in 0..self.theta_1.len() {
                let mut theta = self.theta_1.clone();
                theta[i] += 1.0;
                sum += (self.policy.plan(&theta)?.position - &base).norm_squared();
            }
            Ok((sum / base.len().max(1) as f64).sqrt())
        });
        match computed {
            Ok(v) => Ok(*v),
            Err(e) => Err(direx_core::Error::component(
                direx_core::Component::Explorer,
                std::io::Error::other(format!(
                    "the plan's Jacobian for the random phase's scale: {e}"
                )),
            )),
        }
    }
}

impl Explorer for RobotRandom {
    fn propose(
        &mut self,
        ctx: &direx_core::ExploreContext<'_>,
        rng: &mut StreamRng,
    ) -> direx_core::Result<direx_core::Explored> {
        let mut explored = self.inner.propose(ctx, rng)?;
        if ctx.sampling_factor.is_some() {
            return Ok(explored);
        }
        let mut step = &explored.theta - ctx.theta;
        if let Some(ratio) = self.ratio {
            let best_error = ctx.history.ranked().into_iter().find_map(|t| {
                let e = t.signal(direx_core::signal::ILC_ERROR)?;
                Some((e.values.norm_squared() / e.values.len().max(1) as f64).sqrt())
            });
            let per_sigma = self.plan_per_sigma()?;
            if let Some(rms) = best_error
                && per_sigma > 0.0
                && rms.is_finite()
            {
                step *= ratio * rms / (self.sigma * per_sigma);
            }
        }
        let centre = match ctx.history.best(1).first() {
            Some(best) if self.around_best => &best.theta,
            _ => ctx.theta,
        };
        explored.theta = centre + step;
        Ok(explored)
    }
}

/// The task of an external session: executed by the user, never by direx.
struct Robot;

impl Task for Robot {
    fn run(
        &self,
        _plan: &Plan,
        _theta: &Params,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Outcome> {
        Err(direx_core::Error::component(
            direx_core::Component::Task,
            std::io::Error::other(
                "an external session's trials run on the user's robot: tell their outcome (session run is for registered tasks)",
            ),
        ))
    }
}

/// The `external` task: the user's DMP, executed on the user's robot.
pub struct External {
    config: ExternalConfig,
    policy: Arc<dyn Policy>,
    shape: Option<Arc<DmpPolicy>>,
    pose: Option<Arc<PosePolicy>>,
    speed: Option<Arc<SpeedPolicy>>,
    theta_1: Params,
    /// The DMP, or a pose DMP's position part.
    dmp: Dmp,
}

impl TaskDef for External {
    const NAME: &'static str = "external";
    const SUMMARY: &'static str = "the user's own DMP on the user's robot (robot sessions only: session new --task external --dmp FILE)";
    const KEYS: &'static [(&'static str, &'static str)] = &[
        (
            "dmp",
            "the DMP (`direx dmp fit` JSON); --dmp FILE or --demo FILE sets it",
        ),
        (
            "pose",
            "a pose DMP in place of `dmp` (position and quaternion orientation); --dmp or --demo with a pose file sets it",
        ),
        ("dt", "Euler step of the rollout, s"),
        ("every", "record a plan sample every this many Euler steps"),
        (
            "speed",
            "null: learn the shape (θ = weights); M: learn a speed profile of M kernels (θ = v)",
        ),
        ("nu_max", "ν_max of eq. (16) (speed learning)"),
        ("xi_nu", "ξ_ν of eq. (16) (speed learning)"),
        ("xi_d", "ξ_d of eq. (16) (speed learning)"),
        ("delta_t", "δt of eq. (18), s (speed learning)"),
        (
            "kappa",
            "κ in (0, 1], ILC's forgetting factor (eq. 15 or 17)",
        ),
        (
            "eta",
            "η, ILC's learning gain (eq. 15 or 17); --eta overrides it",
        ),
        (
            "ilc_lead",
            "the lead δ of e(k + δ) in eq. (15): auto (estimated from the trials), samples (3), or seconds (\"0.04s\")",
        ),
        (
            "ilc_q_cutoff",
            "cutoff of the zero-phase low-pass Q-filter on ILC's correction, Hz (null: none)",
        ),
        (
            "switch",
            "when directed exploration hands over: first_non_decrease, patience:K, or relative:R",
        ),
        (
            "explore_ratio",
            "random phase: move the plan by this fraction of the best trial's RMS error (null: the fixed σ)",
        ),
        (
            "explore_around",
            "random phase: sample around the best trial (best) or the updater's θ_i (policy)",
        ),
    ];
    type Config = ExternalConfig;

    fn from_config(config: Valid<ExternalConfig>) -> direx_core::Result<Self> {
        let config = config.into_inner();
        let sampling = Sampling {
            every: config.every,
            ..Sampling::every_step(config.dt)
        };
        if let Some(file) = config.pose.clone() {
            let pose = PoseDmp::try_from(file)?;
            let policy = Arc::new(PosePolicy::new(pose.clone(), sampling)?);
            return Ok(Self {
                theta_1: pose.theta(),
                policy: policy.clone(),
                shape: None,
                pose: Some(policy),
                speed: None,
                config,
                dmp: pose.position().clone(),
            });
        }
        let file = config.dmp.clone().ok_or(NO_POLICY)?;
        let dmp = Dmp::try_from(file)?;
        match config.speed {
            None => {
                let policy = Arc::new(DmpPolicy::new(dmp.clone(), sampling)?);
                Ok(Self {
                    theta_1: dmp.theta(),
                    policy: policy.clone(),
                    shape: Some(policy),
                    pose: None,
                    speed: None,
                    config,
                    dmp,
                })
            }
            Some(m) => {
                let kernels = Kernels::spaced(m, dmp.gains().alpha_x)?;
                let policy = Arc::new(SpeedPolicy::new(
                    dmp.clone(),
                    kernels,
                    direx_policies::DEFAULT_NU_MIN,
                    sampling,
                )?);
                Ok(Self {
                    theta_1: Params::zeros(m),
                    policy: policy.clone(),
                    shape: None,
                    pose: None,
                    speed: Some(policy),
                    config,
                    dmp,
                })
            }
        }
    }
}

impl External {
    /// The configuration it was built from.
    pub fn config(&self) -> &ExternalConfig {
        &self.config
    }
}

/// The user's DMP on the experiment path, for robot sessions.
impl Experiment for External {
    fn setup(self: Arc<Self>) -> Setup {
        Setup {
            policy: self.policy.clone(),
            theta_1: self.theta_1.clone(),
            task: Arc::new(Robot),
        }
    }

    fn directed(
        self: Arc<Self>,
        settings: &LearnerSettings,
    ) -> Option<direx_core::Result<Box<dyn Explorer>>> {
        let model: Option<direx_core::Result<Arc<dyn IlcModel>>> = match (&self.shape, &self.pose) {
            (Some(policy), _) => Some(policy.plan(&self.theta_1).map(|plan| {
                Arc::new(ShapeModel {
                    policy: policy.clone(),
                    reference: Signal::new(plan.time, plan.position),
                }) as Arc<dyn IlcModel>
            })),
            (None, Some(policy)) => Some(
                PoseModel::new(policy.clone(), &self.theta_1)
                    .map(|m| Arc::new(m) as Arc<dyn IlcModel>),
            ),
            (None, None) => None,
        };
        if let Some(model) = model {
            let model = match model {
                Ok(m) => m,
                Err(e) => return Some(Err(e)),
            };
            let samples = model.reference().map_or(0, |r| r.len());
            let period = self.config.dt * self.config.every as f64;
            let lead = match self.config.ilc_lead.resolve(period) {
                Ok(lead) => lead,
                Err(e) => return Some(Err(e.into())),
            };
            let base = IlcConfig {
                end: EndRule::Hold,
                q_cutoff: self.config.ilc_q_cutoff,
                ..IlcConfig::new(settings.kappa, settings.eta)
            };
            let config = match lead {
                ResolvedLead::Samples(k) => IlcConfig { shift: k, ..base },
                ResolvedLead::Auto => IlcConfig {
                    auto_lead: Some(samples / AUTO_LEAD_FRACTION),
                    ..base
                },
            };
            return Some(trajectory_ilc(config, model));
        }
        let policy = self.speed.clone()?;
        let config = SpeedIlcConfig {
            kappa: settings.kappa,
            eta: settings.eta,
            xi_nu: self.config.xi_nu,
            xi_d: self.config.xi_d,
            nu_max: self.config.nu_max,
            delta_t: self.config.delta_t,
            alpha_x: self.dmp.gains().alpha_x,
            tau: self.dmp.tau(),
        };
        let model: Arc<dyn IlcModel> = policy;
        Some(
            config
                .check()
                .map_err(direx_core::Error::from)
                .map(|c| Box::new(SpeedIlc::new(c, model)) as Box<dyn Explorer>),
        )
    }

    fn default_learners(&self) -> Vec<LearnerKind> {
        vec![LearnerKind::IlcPi2]
    }

    /// The untuned defaults with the configuration's ILC gains (the paper's κ = 1, η = 0.5
    /// of eq. 15 unless set), N_b = 3 (on a robot trials are few, and an update over the
    /// three best keeps θ_i near them), and a σ on the scale of the user's θ: 1 % of θ₁'s
    /// root mean square for the shape (the weights' scale depends on the units and the
    /// DMP's gains; with `explore_ratio` the random phase rescales it to the error left),
    /// 0.05 for the speed weights v (ν perturbed by about 5 % around 1 + vᵀΨ). CMA-ES takes
    /// ten times that as σ₀. Override with `--sigma` and `--n-best`.
    fn preset(&self, kind: LearnerKind) -> LearnerSettings {
        let n = self.theta_1.len().max(1) as f64;
        let rms = (self.theta_1.norm_squared() / n).sqrt();
        let sigma = match self.config.speed {
            Some(_) => 0.05,
            None if rms > 0.0 => 0.01 * rms,
            None => 1.0,
        };
        LearnerSettings {
            n_best: 3,
            kappa: self.config.kappa,
            eta: self.config.eta,
            sigma: if kind.is_cma() { 10.0 * sigma } else { sigma },
            ..LearnerSettings::default()
        }
    }

    fn switch_rule(&self) -> SwitchRule {
        parse_switch(&self.config.switch).unwrap_or(SwitchRule::FirstNonDecrease)
    }

    /// With `explore_ratio` or `explore_around = best`, the Gaussian's draws rescaled to
    /// the best trial's error and centred on the best trial.
    fn random_explorer(&self, gaussian: Gaussian, settings: &LearnerSettings) -> Box<dyn Explorer> {
        let around_best = self.config.explore_around == "best";
        let shape: Option<Arc<dyn Policy>> = match (&self.shape, &self.pose) {
            (Some(p), _) => Some(p.clone()),
            (None, Some(p)) => Some(p.clone()),
            (None, None) => None,
        };
        match shape {
            Some(policy) if around_best || self.config.explore_ratio.is_some() => {
                Box::new(RobotRandom {
                    inner: gaussian,
                    sigma: settings.sigma,
                    ratio: self.config.explore_ratio,
                    around_best,
                    policy,
                    theta_1: self.theta_1.clone(),
                    plan_per_sigma: std::sync::OnceLock::new(),
                })
            }
            _ => Box::new(gaussian),
        }
    }

    fn cost_parts(&self) -> &'static [&'static str] {
        &[]
    }

    /// Shape: DOF-major forcing-term weights; speed: the speed profile's weights.
    fn layout(&self) -> Vec<ThetaBlock> {
        let k = self.dmp.kernels().len();
        if self.pose.is_some() {
            let position = ["x", "y", "z"].map(|a| {
                ThetaBlock::new(
                    a,
                    k,
                    format!("forcing-term weights w of position {a}, kernels 1–{k} (eq. 2)"),
                    "the DMP's position units",
                )
            });
            let orientation = ["x", "y", "z"].map(|a| {
                ThetaBlock::new(
                    format!("rotation {a}"),
                    k,
                    format!("orientation forcing-term weights about {a}, kernels 1–{k} (Ude et al. 2014, eq. 16)"),
                    "rad",
                )
            });
            return position.into_iter().chain(orientation).collect();
        }
        match self.config.speed {
            None => (1..=self.dmp.dof())
                .map(|d| {
                    ThetaBlock::new(
                        format!("dof {d}"),
                        k,
                        format!("forcing-term weights w of DOF {d}, kernels 1–{k} (eq. 2)"),
                        "the DMP's position units",
                    )
                })
                .collect(),
            Some(m) => vec![ThetaBlock::new(
                "v",
                m,
                format!("speed-profile weights of ν(x) = 1 + vᵀΨ(x), kernels 1–{m} (eq. 9)"),
                "",
            )],
        }
    }

    fn signals(&self) -> Vec<SignalNeed> {
        let dof = self.dmp.dof();
        if self.pose.is_some() {
            return vec![SignalNeed {
                name: direx_core::signal::ILC_ERROR.into(),
                columns: 6,
                meaning: "the signed error at each plan sample: desired − measured position (3 columns), then the rotation vector 2 log(q_desired ⊗ q̄_measured) (3 columns, rad)".into(),
            }];
        }
        match self.config.speed {
            None => vec![SignalNeed {
                name: direx_core::signal::ILC_ERROR.into(),
                columns: dof,
                meaning: "the signed error e(k) = desired − measured position at each plan sample (eq. 15)".into(),
            }],
            Some(_) => vec![SignalNeed {
                name: direx_core::signal::ILC_DEVIATION.into(),
                columns: 1,
                meaning: "the task-constraint deviation b(x_n) at each plan sample (eq. 16; > 0 = violated)".into(),
            }],
        }
    }

    fn on_robot(&self) -> bool {
        true
    }

    /// θ₁'s plan when learning the shape: the path the DMP was fitted to follow, which
    /// `ilc.error` measures the robot against. Speed learning measures a task deviation
    /// instead and has none.
    fn reference(&self) -> Option<Plan> {
        match (&self.shape, &self.pose) {
            (Some(p), _) => p.plan(&self.theta_1).ok(),
            (None, Some(p)) => p.plan(&self.theta_1).ok(),
            (None, None) => None,
        }
    }
}
