//! The Monte Carlo runner every task takes, its results record, and scoring θ vectors.

use super::learners::{Shared, assemble_shared};
use super::{Experiment, ExperimentError, LearnerKind, LearnerSettings, Overrides, Result};
use direx_core::validate::{at_least, same_len};
use direx_core::{Observer, Outcome, Params, Purpose, StreamId, mean_std, monte_carlo};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The version of the [`Results`] record; it changes whenever a field changes meaning.
pub const RESULTS_SCHEMA: u32 = 1;

/// What to run: which learners, how many series of how many trials, from which seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSpec {
    /// The learners, in order.
    pub learners: Vec<LearnerKind>,
    /// Independent series per learner.
    pub series: usize,
    /// Trials per series.
    pub iterations: usize,
    /// Master seed: every random stream derives from (seed, series, iteration, slot).
    pub seed: u64,
    /// Worker threads (1 = serial); never more than there are jobs.
    pub threads: usize,
    /// Overrides of every learner's preset.
    pub overrides: Overrides,
}

impl RunSpec {
    /// The task's default run: its default learners, series and trials, seed 1, serial.
    pub fn defaults_for(experiment: &dyn Experiment) -> Self {
        let (series, iterations) = experiment.default_run();
        Self {
            learners: experiment.default_learners(),
            series,
            iterations,
            seed: 1,
            threads: 1,
            overrides: Overrides::default(),
        }
    }
}

/// One learner's Monte Carlo run inside [`Results`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The learner's name.
    pub learner: String,
    /// Its settings (the task's preset with the run's overrides).
    pub settings: LearnerSettings,
    /// Per series: the total cost C of the trial executed at each iteration.
    pub costs: Vec<Vec<f64>>,
    /// Per series: the cost of θ_{i+1} after each trial, by a noiseless evaluation.
    pub policy_costs: Vec<Vec<f64>>,
    /// Per named cost part: per series, that part of `policy_costs` after each trial.
    pub policy_parts: BTreeMap<String, Vec<Vec<f64>>>,
    /// Mean of `policy_costs` over series, per trial.
    pub mean: Vec<f64>,
    /// Population standard deviation of `policy_costs` over series, per trial.
    pub std: Vec<f64>,
    /// Per series: the iteration of the switch from directed to random exploration, or
    /// null.
    pub switch_iteration: Vec<Option<usize>>,
    /// Per series: θ after the last trial.
    pub final_theta: Vec<Vec<f64>>,
    /// Per series: θ of the lowest-cost directed trial, or null for none.
    pub directed_theta: Vec<Option<Vec<f64>>>,
}

/// Everything a run produced, as `results.json` holds it (see `docs/results.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Results {
    /// [`RESULTS_SCHEMA`].
    pub schema: u32,
    /// The task's registry name.
    pub task: String,
    /// The task's resolved configuration.
    pub task_config: serde_json::Value,
    /// Master seed.
    pub seed: u64,
    /// Series per learner.
    pub series: usize,
    /// Trials per series.
    pub iterations: usize,
    /// One record per learner, in the order asked.
    pub runs: Vec<RunRecord>,
    /// Worker threads used.
    pub threads: usize,
    /// Wall-clock seconds of the Monte Carlo part.
    pub wall_s: f64,
}

/// Runs every learner of `spec` on `experiment`: one job per (learner, series), all in one
/// parallel pass, each job's streams derived from its own series index, so the costs are
/// bit-identical on any number of threads. `observer` sees every trial.
pub fn run(
    experiment: &dyn Experiment,
    spec: &RunSpec,
    observer: &dyn Observer,
) -> Result<Results> {
    at_least("series", spec.series, 1)?;
    at_least("iterations", spec.iterations, 1)?;
    at_least("threads", spec.threads, 1)?;
    at_least("learners", spec.learners.len(), 1)?;
    let per = spec.series;
    let jobs = per
        .checked_mul(spec.learners.len())
        .ok_or(ExperimentError::Invalid(direx_core::Invalid::Setting {
            name: "series",
            requirement: "small enough that series × learners fits in memory",
            value: per as f64,
        }))?;
    for &kind in &spec.learners {
        if kind.is_directed() && experiment.directed(&experiment.preset(kind)).is_none() {
            return Err(ExperimentError::NoDirected {
                task: experiment.name(),
                learner: kind.name(),
            });
        }
    }
    let settings: Vec<LearnerSettings> = spec
        .learners
        .iter()
        .map(|&kind| experiment.preset(kind).with(&spec.overrides))
        .collect();
    let shared = Shared::of(experiment);
    let build = |job: usize| {
        let (l, s) = (job / per, (job % per) as u64);
        assemble_shared(
            &shared,
            experiment,
            spec.learners[l],
            &settings[l],
            spec.seed,
            s,
        )
        .map_err(into_core)
    };
    let threads = spec.threads.min(jobs);
    let started = std::time::Instant::now();
    let all = monte_carlo(jobs, spec.iterations, threads, &build, observer)?;
    let wall_s = started.elapsed().as_secs_f64();
    let runs: Vec<RunRecord> = spec
        .learners
        .iter()
        .zip(&settings)
        .zip(all.series.chunks(per))
        .map(|((&kind, settings), series)| {
            let curves: Vec<&[f64]> = series.iter().map(|s| s.policy_costs.as_slice()).collect();
            let (mean, std) = mean_std(&curves);
            let mut policy_parts: BTreeMap<String, Vec<Vec<f64>>> = BTreeMap::new();
            for s in series {
                for (name, values) in &s.policy_parts {
                    policy_parts
                        .entry(name.clone())
                        .or_default()
                        .push(values.clone());
                }
            }
            RunRecord {
                learner: kind.name().into(),
                settings: *settings,
                costs: series.iter().map(|s| s.costs.clone()).collect(),
                policy_costs: series.iter().map(|s| s.policy_costs.clone()).collect(),
                policy_parts,
                mean,
                std,
                switch_iteration: series.iter().map(|s| s.switch_iteration).collect(),
                final_theta: series
                    .iter()
                    .map(|s| s.final_theta.as_slice().to_vec())
                    .collect(),
                directed_theta: series
                    .iter()
                    .map(|s| s.directed_theta.as_ref().map(|t| t.as_slice().to_vec()))
                    .collect(),
            }
        })
        .collect();
    for r in &runs {
        if let Some(k) =
            (0..r.mean.len()).find(|&k| !(r.mean[k].is_finite() && r.std[k].is_finite()))
        {
            return Err(ExperimentError::NotFinite {
                learner: r.learner.clone(),
                trial: k + 1,
            });
        }
    }
    Ok(Results {
        schema: RESULTS_SCHEMA,
        task: experiment.name().into(),
        task_config: experiment.config_json(),
        seed: spec.seed,
        series: spec.series,
        iterations: spec.iterations,
        runs,
        threads,
        wall_s,
    })
}

/// Learner set-up errors inside a Monte Carlo job travel as core errors.
fn into_core(e: ExperimentError) -> direx_core::Error {
    match e {
        ExperimentError::Core(e) => e,
        ExperimentError::Invalid(e) => e.into(),
        other => direx_core::Error::component(direx_core::Component::Task, other),
    }
}

/// The outcome of executing θ on `experiment`'s task once, with no learner: what
/// `direx eval <task>` prints (the total and the named parts). θ's length and values are
/// checked first; a non-finite outcome is an error.
pub fn evaluate(experiment: &dyn Experiment, theta: &Params) -> Result<Outcome> {
    let policy = experiment.policy();
    same_len("theta", policy.n_params(), theta.len())?;
    direx_core::validate::finite("theta", theta.as_slice())?;
    let plan = policy.plan(theta)?;
    let mut rng = StreamId {
        seed: 0,
        series: 0,
        iteration: 0,
        slot: 0,
    }
    .rng(Purpose::Task);
    let outcome = experiment.task().run(&plan, theta, &mut rng)?;
    outcome
        .check()
        .map_err(|problem| direx_core::Error::InvalidOutcome {
            id: direx_core::ProposalId {
                series: 0,
                index: 0,
            },
            problem,
        })?;
    Ok(outcome)
}

/// One line of `direx eval <task>`: a JSON array θ scored by [`evaluate`], as the JSON
/// object `{"total": C, "<part>": value, …}` with the task's named cost parts; or what is
/// wrong with the line (not JSON numbers, wrong length, a failing rollout).
pub fn score_line(
    experiment: &dyn Experiment,
    line: &str,
) -> std::result::Result<serde_json::Value, String> {
    let value: serde_json::Value =
        serde_json::from_str(line).map_err(|e| format!("not JSON: {e}"))?;
    let outcome = match experiment.evaluate_input(&value) {
        Some(scored) if !value.is_array() => scored?,
        _ => {
            let values: Vec<f64> = serde_json::from_value(value)
                .map_err(|e| format!("not a JSON array of numbers: {e}"))?;
            let n = experiment.policy().n_params();
            if values.len() != n {
                return Err(format!("theta has {} entries, expected {n}", values.len()));
            }
            evaluate(experiment, &Params::from_vec(values)).map_err(|e| e.to_string())?
        }
    };
    let mut reply = serde_json::Map::new();
    reply.insert("total".into(), serde_json::json!(outcome.total()));
    for name in experiment.cost_parts() {
        if let Some(v) = outcome.part(name) {
            reply.insert((*name).into(), serde_json::json!(v));
        }
    }
    Ok(serde_json::Value::Object(reply))
}
