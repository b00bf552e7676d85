//! The learners a run can assemble, their settings, and Algorithm 1's assembly.

use super::{ExperimentError, Instance, Result};
use direx_core::{BeforeNBest, Explorer, IlcModel, Learner, WhileDirected};
use direx_explorers::{GaussianConfig, Ilc, IlcConfig, Scheduled};
use direx_updaters::{
    CmaEs, CmaEsConfig, CovarianceUpdate, Pi2BatchConfig, Pi2Config, PiBbConfig, PowerConfig,
    PowerForm, Returns, RwrConfig, Temperature,
};
use serde::{Deserialize, Serialize};
use std::str::FromStr;
use std::sync::Arc;

/// The learners [`assemble`] can build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum LearnerKind {
    /// The paper's Algorithm 1: the task's directed explorer (ILC) while it lowers the
    /// cost, then Gaussian exploration, with PI².
    IlcPi2,
    /// PI² of Algorithm 1 with Gaussian exploration only.
    Pi2,
    /// Classic batch PI² (K = 10, reuse 5, decaying noise).
    Pi2Batch,
    /// PI-BB (K = 10) with decaying exploration noise.
    PiBb,
    /// PoWER in Kober & Peters' per-step form over the N_b best trials: the cost-to-go of
    /// each step turned into returns exp(−h (S − min S)/(max S − min S)), weighted by the
    /// per-step matrices W_n = g_n g_nᵀ/(g_nᵀ g_n). (The episodic form with these returns
    /// is exactly reward-weighted regression, [`LearnerKind::Rwr`].)
    Power,
    /// Reward-weighted regression (N_b best).
    Rwr,
    /// CMA-ES (Hansen's defaults) from θ₁ with σ₀ = σ and λ from the settings; N_b does
    /// not apply (every generation updates).
    CmaEs,
    /// The paper's schedule with CMA-ES after the switch: the task's directed explorer
    /// (one trial per iteration) while it lowers the cost, then CMA-ES from the best
    /// directed trial with σ₀ = σ and C = I.
    IlcCmaEs,
}

impl LearnerKind {
    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            LearnerKind::IlcPi2 => "ilc-pi2",
            LearnerKind::Pi2 => "pi2",
            LearnerKind::Pi2Batch => "pi2-batch",
            LearnerKind::PiBb => "pi-bb",
            LearnerKind::Power => "power",
            LearnerKind::Rwr => "rwr",
            LearnerKind::CmaEs => "cma-es",
            LearnerKind::IlcCmaEs => "ilc-cma-es",
        }
    }

    /// Whether the learner needs the task's directed explorer.
    pub fn is_directed(self) -> bool {
        matches!(self, LearnerKind::IlcPi2 | LearnerKind::IlcCmaEs)
    }

    /// Whether the learner's updater is CMA-ES, which ignores N_b.
    pub fn is_cma(self) -> bool {
        matches!(self, LearnerKind::CmaEs | LearnerKind::IlcCmaEs)
    }

    /// Every learner.
    pub const ALL: [LearnerKind; 8] = [
        LearnerKind::IlcPi2,
        LearnerKind::Pi2,
        LearnerKind::Pi2Batch,
        LearnerKind::PiBb,
        LearnerKind::Power,
        LearnerKind::Rwr,
        LearnerKind::CmaEs,
        LearnerKind::IlcCmaEs,
    ];
}

impl std::fmt::Display for LearnerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for LearnerKind {
    type Err = ExperimentError;

    fn from_str(s: &str) -> Result<Self> {
        LearnerKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = LearnerKind::ALL.iter().map(|k| k.name()).collect();
                ExperimentError::UnknownLearner {
                    name: s.to_owned(),
                    known: names.join(", "),
                }
            })
    }
}

/// A learner's settings: Algorithm 1's N_b, the random-exploration noise, the eliteness
/// of the cost → weight transforms, and the directed explorer's gains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LearnerSettings {
    /// N_b.
    pub n_best: usize,
    /// Standard deviation σ of the Gaussian exploration on every weight.
    pub sigma: f64,
    /// Per-iteration decay γ of that standard deviation (σ_i = γ^(i−1) σ).
    pub decay: f64,
    /// Eliteness h of the cost → weight transforms.
    pub h: f64,
    /// ILC forgetting factor κ (eq. 15 or 17).
    pub kappa: f64,
    /// ILC learning gain η (eq. 15 or 17).
    pub eta: f64,
    /// CMA-ES's λ (trials per generation); `None` is Hansen's 4 + ⌊3 ln n⌋. Only the CMA-ES
    /// learners read it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda: Option<usize>,
    /// θ_{i+1} while fewer than N_b trials exist: the best trial's θ (the default) or the
    /// paper's θ₁. Settings stored without it (robot sessions created before it existed)
    /// read as θ₁, the rule they were created with.
    #[serde(default = "paper_before_n_best")]
    pub before_n_best: BeforeNBest,
    /// θ_{i+1} while the explorer directs, from N_b trials on: the best trial's θ (the
    /// default) or the updater's, as Algorithm 1 has it. Settings stored without it read
    /// as the updater's, the rule they were created with.
    #[serde(default = "paper_while_directed")]
    pub while_directed: WhileDirected,
}

/// What settings stored without a `while_directed` key were created with.
fn paper_while_directed() -> WhileDirected {
    WhileDirected::Update
}

/// What settings stored without a `before_n_best` key were created with.
fn paper_before_n_best() -> BeforeNBest {
    BeforeNBest::Theta1
}

impl Default for LearnerSettings {
    /// N_b = 10, σ = 20, no decay, h = 10, the paper's via-point gains κ = 1, η = 0.4, and
    /// θ_{i+1} = the best trial while fewer than N_b exist: the untuned starting point
    /// every task's presets depart from.
    fn default() -> Self {
        Self {
            n_best: 10,
            sigma: 20.0,
            decay: 1.0,
            h: 10.0,
            kappa: 1.0,
            eta: 0.4,
            lambda: None,
            before_n_best: BeforeNBest::default(),
            while_directed: WhileDirected::default(),
        }
    }
}

/// Overrides of every learner's settings, as the CLI's typed flags give them.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Overrides {
    /// σ.
    pub sigma: Option<f64>,
    /// h.
    pub h: Option<f64>,
    /// N_b.
    pub n_best: Option<usize>,
    /// η.
    pub eta: Option<f64>,
    /// γ.
    pub decay: Option<f64>,
    /// CMA-ES's λ.
    pub lambda: Option<usize>,
    /// θ_{i+1} while fewer than N_b trials exist.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub before_n_best: Option<BeforeNBest>,
    /// θ_{i+1} while the explorer directs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub while_directed: Option<WhileDirected>,
}

impl LearnerSettings {
    /// These settings with `overrides` applied.
    #[must_use]
    pub fn with(self, overrides: &Overrides) -> Self {
        Self {
            sigma: overrides.sigma.unwrap_or(self.sigma),
            h: overrides.h.unwrap_or(self.h),
            n_best: overrides.n_best.unwrap_or(self.n_best),
            eta: overrides.eta.unwrap_or(self.eta),
            decay: overrides.decay.unwrap_or(self.decay),
            lambda: overrides.lambda.or(self.lambda),
            before_n_best: overrides.before_n_best.unwrap_or(self.before_n_best),
            while_directed: overrides.while_directed.unwrap_or(self.while_directed),
            ..self
        }
    }
}

/// The trajectory ILC of eq. (15) for `config` on a task's ILC model, boxed as a directed
/// explorer: what [`Experiment::directed`](super::Experiment::directed) returns for tasks that correct a trajectory.
pub fn trajectory_ilc(
    config: IlcConfig,
    model: Arc<dyn IlcModel>,
) -> direx_core::Result<Box<dyn Explorer>> {
    let ilc = Ilc::new(config.check()?, model)?;
    Ok(Box::new(ilc))
}

/// Builds learner `kind` with `settings` on `experiment` for series `series` of a run with
/// master seed `seed`. This is the one place where Algorithm 1 is assembled:
/// [`LearnerKind::IlcPi2`] is `Scheduled(directed, Gaussian)` with the task's switch rule
/// ([`Experiment::switch_rule`](super::Experiment::switch_rule); the paper's, the first
/// directed trial that does not lower the best cost, unless the task says otherwise) and PI², the
/// directed explorer being the task's own ([`Experiment::directed`](super::Experiment::directed));
/// [`LearnerKind::IlcCmaEs`] is the same schedule with CMA-ES.
pub fn assemble(
    experiment: &Instance,
    kind: LearnerKind,
    settings: &LearnerSettings,
    seed: u64,
    series: u64,
) -> Result<Learner> {
    let shared = experiment.setup();
    let n = shared.theta_1.len();
    let gaussian = GaussianConfig::isotropic(n, settings.sigma)
        .with_decay(settings.decay)
        .check()?;
    let builder = Learner::builder()
        .shared_policy(shared.policy.clone())
        .shared_task(shared.task.clone())
        .theta_1(shared.theta_1.clone())
        .seed(seed)
        .series(series)
        .n_best(settings.n_best)
        .before_n_best(settings.before_n_best)
        .while_directed(settings.while_directed);
    let pi2 = || {
        Pi2Config {
            temperature: Temperature::Spread(settings.h),
        }
        .check()
    };
    // Algorithm 1's exploration: the task's directed explorer, then Gaussian for good.
    let scheduled = |gaussian| -> Result<Scheduled> {
        let directed = experiment
            .directed(settings)
            .ok_or(ExperimentError::NoDirected {
                task: experiment.name(),
                learner: kind.name(),
            })??;
        Ok(Scheduled::boxed(
            directed,
            experiment.random_explorer(gaussian, settings),
            experiment.switch_rule(),
        )?)
    };
    let learner = match kind {
        LearnerKind::IlcPi2 => builder
            .explorer(scheduled(gaussian)?)
            .updater(pi2()?)
            .build(),
        LearnerKind::Pi2 => builder.explorer(gaussian).updater(pi2()?).build(),
        LearnerKind::Pi2Batch => builder
            .explorer(gaussian)
            .updater(
                Pi2BatchConfig {
                    temperature: Temperature::Spread(settings.h),
                    ..Default::default()
                }
                .check()?,
            )
            .build(),
        LearnerKind::PiBb => builder
            .explorer(gaussian)
            .updater(
                PiBbConfig {
                    h: settings.h,
                    covariance: CovarianceUpdate::Keep,
                    ..Default::default()
                }
                .check()?,
            )
            .build(),
        LearnerKind::Power => builder
            .explorer(gaussian)
            .updater(
                PowerConfig {
                    returns: Returns::Exponential(settings.h),
                    form: PowerForm::PerStep,
                }
                .check()?,
            )
            .build(),
        LearnerKind::Rwr => builder
            .explorer(gaussian)
            .updater(RwrConfig { h: settings.h }.check()?)
            .build(),
        LearnerKind::CmaEs => builder
            .n_best(1)
            .explorer(gaussian)
            .updater(cma(settings, n)?)
            .build(),
        LearnerKind::IlcCmaEs => builder
            .n_best(1)
            .explorer(scheduled(gaussian)?)
            .updater(cma(settings, n)?)
            .build(),
    };
    Ok(learner?)
}

/// CMA-ES with σ₀ = `settings.sigma` and `settings.lambda`, Hansen's defaults otherwise.
fn cma(settings: &LearnerSettings, n: usize) -> Result<CmaEs> {
    Ok(CmaEsConfig {
        lambda: settings.lambda,
        ..CmaEsConfig::new(settings.sigma)
    }
    .check(n)?)
}

impl From<direx_explorers::ExplorerError> for ExperimentError {
    fn from(e: direx_explorers::ExplorerError) -> Self {
        ExperimentError::Core(e.into())
    }
}

impl From<direx_updaters::UpdaterError> for ExperimentError {
    fn from(e: direx_updaters::UpdaterError) -> Self {
        ExperimentError::Core(e.into())
    }
}
