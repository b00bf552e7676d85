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
    Experiment, LearnerKind, LearnerSettings, Setup, SignalNeed, TaskDef, trajectory_ilc,
};
use direx_core::validate::{Check, Valid, at_least, positive};
use direx_core::{
    Explorer, IlcModel, Outcome, Params, Plan, Policy, Signal, StreamRng, Task, Trial,
};
use direx_explorers::{IlcConfig, SpeedIlc, SpeedIlcConfig};
use direx_policies::file::DmpFile;
use direx_policies::{Dmp, DmpPolicy, Kernels, PhaseModel, Sampling, SpeedPolicy};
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
}

impl Default for ExternalConfig {
    /// No DMP yet; Euler at 1 ms, a sample every 10 ms; the speed-ILC settings ν_max = 3,
    /// ξ_ν = ξ_d = 1, δt = 0.05 s (the cup task's).
    fn default() -> Self {
        Self {
            dmp: None,
            dt: 0.001,
            every: 10,
            speed: None,
            nu_max: 3.0,
            xi_nu: 1.0,
            xi_d: 1.0,
            delta_t: 0.05,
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
    "an external session needs a policy: --dmp FILE or --demo FILE (the `dmp` key)",
);

impl Check for ExternalConfig {
    type Error = TaskError;

    fn validate(&self) -> Result<(), TaskError> {
        if self.dmp.is_none() {
            return Err(NO_POLICY);
        }
        positive("dt", self.dt)?;
        at_least("every", self.every, 1)?;
        if let Some(m) = self.speed {
            at_least("speed", m, 1)?;
        }
        positive("nu_max", self.nu_max)?;
        positive("delta_t", self.delta_t)?;
        Ok(())
    }
}

/// The trajectory ILC's view of a shape policy: u is the plan of the trial's θ, the error
/// is the user's `ilc.error`, and a corrected u maps back to θ by eq. (8).
struct ShapeModel {
    policy: Arc<DmpPolicy>,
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
    speed: Option<Arc<SpeedPolicy>>,
    theta_1: Params,
    dmp: Dmp,
}

impl TaskDef for External {
    const NAME: &'static str = "external";
    const SUMMARY: &'static str = "the user's own DMP on the user's robot (robot sessions only: session new --task external --dmp FILE)";
    type Config = ExternalConfig;

    fn from_config(config: Valid<ExternalConfig>) -> direx_core::Result<Self> {
        let config = config.into_inner();
        let file = config.dmp.clone().ok_or(NO_POLICY)?;
        let dmp = Dmp::try_from(file)?;
        let sampling = Sampling {
            every: config.every,
            ..Sampling::every_step(config.dt)
        };
        match config.speed {
            None => {
                let policy = Arc::new(DmpPolicy::new(dmp.clone(), sampling)?);
                Ok(Self {
                    theta_1: dmp.theta(),
                    policy: policy.clone(),
                    shape: Some(policy),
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
        if let Some(policy) = &self.shape {
            let model: Arc<dyn IlcModel> = Arc::new(ShapeModel {
                policy: policy.clone(),
            });
            return Some(trajectory_ilc(
                IlcConfig::new(settings.kappa, settings.eta),
                model,
            ));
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

    /// The untuned defaults with the paper's ILC gains κ = 1, η = 0.5 (eq. 15) and a σ on
    /// the scale of the user's θ: 1 % of θ₁'s root mean square for the shape (the weights'
    /// scale depends on the units and the DMP's gains), 0.05 for the speed weights v (ν
    /// perturbed by about 5 % around 1 + vᵀΨ). CMA-ES takes ten times that as σ₀. Override
    /// with `--sigma`.
    fn preset(&self, kind: LearnerKind) -> LearnerSettings {
        let n = self.theta_1.len().max(1) as f64;
        let rms = (self.theta_1.norm_squared() / n).sqrt();
        let sigma = match self.config.speed {
            Some(_) => 0.05,
            None if rms > 0.0 => 0.01 * rms,
            None => 1.0,
        };
        LearnerSettings {
            eta: 0.5,
            sigma: if kind.is_cma() { 10.0 * sigma } else { sigma },
            ..LearnerSettings::default()
        }
    }

    fn cost_parts(&self) -> &'static [&'static str] {
        &[]
    }

    fn signals(&self) -> Vec<SignalNeed> {
        let dof = self.dmp.dof();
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
        self.shape.as_ref()?.plan(&self.theta_1).ok()
    }
}
