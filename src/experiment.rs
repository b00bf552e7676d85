//! The paper's experiments as runnable Monte Carlo jobs: learner presets and the via-point
//! run behind `direx run viapoint`.

use direx_core::{Error, Learner, Params, Result, mean_std, monte_carlo};
use direx_explorers::{GaussianConfig, IlcConfig, Scheduled, SwitchRule};
use direx_tasks::{IlcMap, ViaPoint, ViaPointConfig};
use direx_updaters::{
    CovarianceUpdate, Pi2BatchConfig, Pi2Config, PiBbConfig, PowerConfig, RwrConfig, Temperature,
};
use serde::{Deserialize, Serialize};
use std::str::FromStr;
use std::sync::Arc;

/// The learners `direx run` can assemble.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LearnerKind {
    /// The paper's Algorithm 1: ILC-directed exploration, then Gaussian, with PI².
    IlcPi2,
    /// PI² of Algorithm 1 with Gaussian exploration only.
    Pi2,
    /// Classic batch PI² (K = 10, reuse 5, decaying noise).
    Pi2Batch,
    /// PI-BB (K = 10) with decaying exploration noise.
    PiBb,
    /// PoWER (episodic, N_b best).
    Power,
    /// Reward-weighted regression (N_b best).
    Rwr,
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
        }
    }

    /// Every learner.
    pub const ALL: [LearnerKind; 6] = [
        LearnerKind::IlcPi2,
        LearnerKind::Pi2,
        LearnerKind::Pi2Batch,
        LearnerKind::PiBb,
        LearnerKind::Power,
        LearnerKind::Rwr,
    ];
}

impl FromStr for LearnerKind {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        LearnerKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = LearnerKind::ALL.iter().map(|k| k.name()).collect();
                format!(
                    "unknown learner `{s}` (expected one of {})",
                    names.join(", ")
                )
            })
    }
}

/// Settings of a learner preset: Algorithm 1's N_b and the random-exploration noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LearnerSettings {
    /// N_b.
    pub n_best: usize,
    /// Standard deviation of the Gaussian exploration on every weight.
    pub sigma: f64,
    /// Per-iteration decay γ of that standard deviation.
    pub decay: f64,
    /// Eliteness h of the cost → weight transforms.
    pub h: f64,
    /// ILC gains κ and η (eq. 15).
    pub kappa: f64,
    /// η.
    pub eta: f64,
}

impl LearnerSettings {
    /// The settings used for `kind` on the via-point task with parameter weight `k_u`.
    ///
    /// `map` is the task's [`IlcMap`]; only ILC+PI²'s settings depend on it.
    ///
    /// How they were chosen (15 series × 100 trials, `direx run viapoint` with `--sigma`,
    /// `--h`, `--n-best`, `--eta` sweeps): PI² alone was tuned for its own best mean policy
    /// cost at trial 100 over σ ∈ {2, 5, 10, 20, 40, 80}, N_b ∈ {3, 5, 8, 10},
    /// h ∈ {3, 10, 30} (seed 1). ILC+PI² with the norm-optimal map keeps the paper's gains
    /// κ = 1, η = 0.4 and was swept on seeds 1–3 (see the comment in the body). With the
    /// paper's refit map it was swept over σ ∈ {2, 5, 10, 20, 40}, N_b ∈ {3, 5, 10},
    /// h ∈ {10, 30} and decay ∈ {1, 0.99}, and with K_u > 0 uses η = 0.15, the gain whose
    /// first ILC step costs least (η ∈ {0.05 … 0.4}). The other learners use σ = 20,
    /// N_b = 10, h = 10 untuned.
    pub fn viapoint(kind: LearnerKind, k_u: f64, map: IlcMap) -> Self {
        let base = Self {
            n_best: 10,
            sigma: 20.0,
            decay: 1.0,
            h: 10.0,
            kappa: 1.0,
            eta: 0.4,
        };
        let parameter_cost = k_u > 0.0;
        let refit = map == IlcMap::Refit;
        match kind {
            // Norm-optimal ILC with the paper's gains: N_b = 3, σ = 2 were best or within
            // 0.5 % of best for both K_u on seeds 1–3 (η ∈ {0.2, 0.3, 0.4} with K_u = 0.5,
            // {0.4, 0.7, 1} with K_u = 0; σ ∈ {0.5, 2, 5, 10, 20}; N_b ∈ {3, 5}).
            LearnerKind::IlcPi2 if !refit => Self {
                n_best: 3,
                sigma: 2.0,
                ..base
            },
            // The paper's refit map. With K_u > 0 an ILC step trades a lower via-point term
            // for larger weights:
            // along the ILC direction the first trial's cost is a parabola in η with its
            // minimum near 0.15 (6.57e6 against θ₁'s 7.35e6; 9.07e6 at the paper's 0.4).
            LearnerKind::IlcPi2 if parameter_cost => Self {
                n_best: 3,
                sigma: 10.0,
                eta: 0.15,
                ..base
            },
            // Refit, K_u = 0: once ILC has brought the tip near the via-point, only small
            // random steps keep it there (final miss ~0.2 mm) while PI² lowers the
            // accelerations.
            LearnerKind::IlcPi2 => Self {
                n_best: 3,
                sigma: 2.0,
                ..base
            },
            LearnerKind::Pi2 if parameter_cost => Self { n_best: 5, ..base },
            LearnerKind::Pi2 => Self {
                n_best: 5,
                sigma: 40.0,
                h: 30.0,
                ..base
            },
            LearnerKind::Pi2Batch | LearnerKind::PiBb => Self {
                decay: 0.98,
                ..base
            },
            LearnerKind::Power | LearnerKind::Rwr => base,
        }
    }
}

/// Assembles `kind` for the via-point task.
pub fn viapoint_learner(
    kind: LearnerKind,
    settings: &LearnerSettings,
    task: &Arc<ViaPoint>,
    seed: u64,
    series: u64,
) -> Result<Learner> {
    let n = task.theta_1().len();
    let gaussian = GaussianConfig::isotropic(n, settings.sigma)
        .with_decay(settings.decay)
        .check()?;
    let builder = Learner::builder()
        .shared_policy(task.policy().clone())
        .shared_task(task.clone())
        .theta_1(task.theta_1().clone())
        .seed(seed)
        .series(series)
        .n_best(settings.n_best);
    let pi2 = || {
        Pi2Config {
            temperature: Temperature::Spread(settings.h),
        }
        .check()
    };
    match kind {
        LearnerKind::IlcPi2 => {
            let ilc = IlcConfig {
                shift: task.ilc_shift(),
                ..IlcConfig::new(settings.kappa, settings.eta)
            }
            .check(task.clone())?;
            builder
                .explorer(Scheduled::new(ilc, gaussian, SwitchRule::FirstNonDecrease)?)
                .updater(pi2()?)
                .build()
        }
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
            .updater(PowerConfig::default().check()?)
            .build(),
        LearnerKind::Rwr => builder
            .explorer(gaussian)
            .updater(RwrConfig { h: settings.h }.check()?)
            .build(),
    }
}

/// One learner's Monte Carlo run, as written to `results.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// `viapoint`.
    pub task: String,
    /// The learner's name.
    pub learner: String,
    /// Master seed.
    pub seed: u64,
    /// Trials per series.
    pub iterations: usize,
    /// Per series: the cost of the trial executed at each iteration.
    pub costs: Vec<Vec<f64>>,
    /// Per series: the cost of θ_{i+1} after each iteration, by a noiseless evaluation.
    pub policy_costs: Vec<Vec<f64>>,
    /// Mean of `policy_costs` per iteration.
    pub mean: Vec<f64>,
    /// Population standard deviation of `policy_costs` per iteration.
    pub std: Vec<f64>,
    /// Per series: the switch iteration, or null.
    pub switch_iteration: Vec<Option<usize>>,
    /// Per series: θ after the last iteration.
    pub final_theta: Vec<Vec<f64>>,
    /// The task configuration.
    pub task_config: ViaPointConfig,
    /// The learner's settings.
    pub settings: LearnerSettings,
}

/// Settings of `direx run viapoint`.
#[derive(Debug, Clone, PartialEq)]
pub struct ViaPointRun {
    /// Independent series.
    pub series: usize,
    /// Trials per series.
    pub iterations: usize,
    /// Master seed.
    pub seed: u64,
    /// K_u.
    pub k_u: f64,
    /// Worker threads (1 = serial).
    pub threads: usize,
    /// The learners, in order.
    pub learners: Vec<LearnerKind>,
    /// Overrides the Gaussian σ of every learner.
    pub sigma: Option<f64>,
    /// Overrides the eliteness h of every learner.
    pub h: Option<f64>,
    /// Overrides N_b of every learner.
    pub n_best: Option<usize>,
    /// Overrides the ILC learning gain η (eq. 15).
    pub eta: Option<f64>,
    /// Overrides the per-iteration decay γ of the Gaussian σ.
    pub decay: Option<f64>,
    /// Overrides σ of the ILC error weighting, eq. (21).
    pub ilc_sigma: Option<f64>,
    /// Overrides how ILC's corrected path becomes θ ([`IlcMap`]).
    pub ilc_map: Option<IlcMap>,
}

impl Default for ViaPointRun {
    /// The defaults of `direx run viapoint` (15 series × 100 trials, seed 1, K_u = 0.5,
    /// ILC+PI² and PI² alone, presets unchanged), serial.
    fn default() -> Self {
        Self {
            series: 15,
            iterations: 100,
            seed: 1,
            k_u: 0.5,
            threads: 1,
            learners: vec![LearnerKind::IlcPi2, LearnerKind::Pi2],
            sigma: None,
            h: None,
            n_best: None,
            eta: None,
            decay: None,
            ilc_sigma: None,
            ilc_map: None,
        }
    }
}

/// Runs every learner of `run` on the via-point task; `progress` is called after each series.
pub fn run_viapoint(run: &ViaPointRun, progress: &(dyn Fn() + Sync)) -> Result<Vec<RunRecord>> {
    if run.series == 0 || run.iterations == 0 {
        return Err(Error::InvalidSetting {
            what: "series and iterations",
            requirement: ">= 1",
            value: 0.0,
        });
    }
    let defaults = ViaPointConfig::default();
    let config = ViaPointConfig {
        k_u: run.k_u,
        sigma: run.ilc_sigma.unwrap_or(defaults.sigma),
        ilc_map: run.ilc_map.unwrap_or(defaults.ilc_map),
        ..defaults
    };
    let task = Arc::new(ViaPoint::new(config.clone())?);
    let settings: Vec<LearnerSettings> = run
        .learners
        .iter()
        .map(|&kind| {
            let mut s = LearnerSettings::viapoint(kind, run.k_u, config.ilc_map);
            s.sigma = run.sigma.unwrap_or(s.sigma);
            s.h = run.h.unwrap_or(s.h);
            s.n_best = run.n_best.unwrap_or(s.n_best);
            s.eta = run.eta.unwrap_or(s.eta);
            s.decay = run.decay.unwrap_or(s.decay);
            s
        })
        .collect();
    // One parallel job per (learner, series), so two threads stay busy to the end; each
    // learner's series keep their own index and hence their own random streams.
    let per = run.series;
    let build = |job: u64| {
        let (l, s) = (job as usize / per, job % per as u64);
        viapoint_learner(run.learners[l], &settings[l], &task, run.seed, s)
    };
    let all = monte_carlo(
        per * run.learners.len(),
        run.iterations,
        run.threads,
        &build,
        progress,
    )?;
    Ok(run
        .learners
        .iter()
        .zip(&settings)
        .zip(all.series.chunks(per))
        .map(|((&kind, settings), series)| {
            let curves: Vec<&[f64]> = series.iter().map(|s| s.policy_costs.as_slice()).collect();
            let (mean, std) = mean_std(&curves);
            RunRecord {
                task: "viapoint".into(),
                learner: kind.name().into(),
                seed: run.seed,
                iterations: run.iterations,
                costs: series.iter().map(|s| s.costs.clone()).collect(),
                policy_costs: series.iter().map(|s| s.policy_costs.clone()).collect(),
                mean,
                std,
                switch_iteration: series.iter().map(|s| s.switch_iteration).collect(),
                final_theta: series
                    .iter()
                    .map(|s| s.final_theta.as_slice().to_vec())
                    .collect(),
                task_config: config.clone(),
                settings: *settings,
            }
        })
        .collect())
}

/// θ as a vector, for callers holding a slice.
pub fn params(v: &[f64]) -> Params {
    Params::from_column_slice(v)
}
