//! The Monte Carlo runner every task takes, its results record, and scoring θ vectors.

use super::learners::assemble;
use super::{ExperimentError, Instance, LearnerKind, LearnerSettings, Overrides, Result};
use direx_core::validate::{at_least, same_len};
use direx_core::{Observer, Outcome, Params, Purpose, StreamId, mean_std, run_jobs};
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
    /// A sweep's grid: every learner runs once per point, with the point's overrides on top
    /// of `overrides`; empty for a plain run (one point, no further overrides).
    #[serde(default)]
    pub grid: Vec<Overrides>,
}

impl RunSpec {
    /// The task's default run: its default learners, series and trials, seed 1, serial.
    pub fn defaults_for(experiment: &Instance) -> Self {
        let (series, iterations) = experiment.default_run();
        Self {
            learners: experiment.default_learners(),
            series,
            iterations,
            seed: 1,
            threads: 1,
            overrides: Overrides::default(),
            grid: Vec::new(),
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

impl RunRecord {
    /// The first trial (1-based) from which the mean policy cost stays at or below
    /// (1 + `fraction`) × `reference`, or `None` when it never gets there for good. "Stays"
    /// because a mean that dips below and comes back (a random phase's spread) has not
    /// arrived: trials to within 10 %, 5 %, 2 % and 1 % of a task's yardstick.
    pub fn trials_to_within(&self, reference: f64, fraction: f64) -> Option<usize> {
        let bound = (1.0 + fraction) * reference;
        let above = self.mean.iter().rposition(|&c| c.is_nan() || c > bound);
        match above {
            None if self.mean.is_empty() => None,
            None => Some(1),
            Some(last) if last + 1 == self.mean.len() => None,
            Some(last) => Some(last + 2),
        }
    }
}

/// One learner with one set of settings: a row of a run, or one point of a sweep's grid
/// for one learner.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Variant {
    /// The learner.
    pub learner: LearnerKind,
    /// Its settings: the task's preset with the run's overrides and the grid point.
    pub settings: LearnerSettings,
}

/// What a run computes, however its jobs are split: every shard of it carries this, and
/// parts merge only when theirs are equal. Job j is variant j / series, series j % series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunDescription {
    /// The task's registry name.
    pub task: String,
    /// The task's resolved configuration.
    pub task_config: serde_json::Value,
    /// Master seed.
    pub seed: u64,
    /// Series per variant.
    pub series: usize,
    /// Trials per series.
    pub iterations: usize,
    /// The variants, in order: each learner of the spec, and for each of them every point
    /// of its grid.
    pub variants: Vec<Variant>,
    /// What a sweep reports of it, when the run is a sweep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<super::SweepSpec>,
}

impl RunDescription {
    /// The description of `spec` on `experiment`, after checking the spec.
    pub fn of(experiment: &Instance, spec: &RunSpec) -> Result<Self> {
        at_least("series", spec.series, 1)?;
        at_least("iterations", spec.iterations, 1)?;
        direx_core::validate::require(
            "iterations",
            "at most 1e6 trials per series (run::MAX_ITERATIONS)",
            spec.iterations as f64,
            spec.iterations <= MAX_ITERATIONS,
        )?;
        at_least("threads", spec.threads, 1)?;
        at_least("learners", spec.learners.len(), 1)?;
        for &kind in &spec.learners {
            if kind.is_directed() && experiment.directed(&experiment.preset(kind)).is_none() {
                return Err(ExperimentError::NoDirected {
                    task: experiment.name(),
                    learner: kind.name(),
                });
            }
        }
        let points: Vec<Overrides> = if spec.grid.is_empty() {
            vec![Overrides::default()]
        } else {
            spec.grid.clone()
        };
        let variants: Vec<Variant> = spec
            .learners
            .iter()
            .flat_map(|&learner| {
                points.iter().map(move |point| Variant {
                    learner,
                    settings: experiment.preset(learner).with(&spec.overrides).with(point),
                })
            })
            .collect();
        let description = Self {
            task: experiment.name().into(),
            task_config: experiment.config_json(),
            seed: spec.seed,
            series: spec.series,
            iterations: spec.iterations,
            variants,
            sweep: None,
        };
        description.jobs()?;
        Ok(description)
    }

    /// The number of (variant, series) jobs.
    pub fn jobs(&self) -> Result<usize> {
        let jobs = self
            .series
            .checked_mul(self.variants.len())
            .filter(|&j| j <= MAX_JOBS)
            .ok_or(ExperimentError::Invalid(direx_core::Invalid::Setting {
                name: "series",
                requirement: "such that series × learners × grid points ≤ 1e7 (run::MAX_JOBS)",
                value: self.series as f64,
            }))?;
        if jobs
            .checked_mul(self.iterations)
            .is_none_or(|t| t > MAX_TRIALS)
        {
            return Err(ExperimentError::Invalid(direx_core::Invalid::Setting {
                name: "series × learners × grid points × iterations",
                requirement: "at most 1e9 trials (run::MAX_TRIALS); split the run with --shard",
                value: jobs as f64 * self.iterations as f64,
            }));
        }
        Ok(jobs)
    }

    /// A fingerprint of the description: FNV-1a (64 bit) of its JSON, in hex. Two parts
    /// belong to the same run exactly when their descriptions, and so their hashes, agree.
    pub fn hash(&self) -> String {
        super::shard::fnv1a(&serde_json::to_string(self).unwrap_or_default())
    }
}

/// The most (variant, series) jobs one run may have.
pub const MAX_JOBS: usize = 10_000_000;

/// The most trials one series may have (its history is kept in memory).
pub const MAX_ITERATIONS: usize = 1_000_000;

/// The most trials one run may have in all (jobs × iterations); split a larger run into
/// shards.
pub const MAX_TRIALS: usize = 1_000_000_000;

/// Runs every learner of `spec` on `experiment`: one job per (variant, series), all in one
/// parallel pass, each job's streams derived from its own series index, so the costs are
/// bit-identical on any number of threads. `observer` sees every trial.
pub fn run(experiment: &Instance, spec: &RunSpec, observer: &dyn Observer) -> Result<Results> {
    run_description(
        experiment,
        &RunDescription::of(experiment, spec)?,
        spec.threads,
        observer,
    )
}

/// [`run`] for a description made beforehand (e.g. a sweep's), on `threads` threads.
pub fn run_description(
    experiment: &Instance,
    description: &RunDescription,
    threads: usize,
    observer: &dyn Observer,
) -> Result<Results> {
    at_least("threads", threads, 1)?;
    let all: Vec<usize> = (0..description.jobs()?).collect();
    let threads = threads.min(all.len());
    let started = std::time::Instant::now();
    let series = execute(experiment, description, &all, threads, observer)?;
    let wall_s = started.elapsed().as_secs_f64();
    results(description, series, threads, wall_s)
}

/// Runs the jobs `jobs` of `description` on `experiment` and returns their series in the
/// order of `jobs`.
pub(crate) fn execute(
    experiment: &Instance,
    description: &RunDescription,
    jobs: &[usize],
    threads: usize,
    observer: &dyn Observer,
) -> Result<Vec<direx_core::SeriesResult>> {
    let per = description.series;
    let build = |job: usize| {
        let (v, s) = (job / per, (job % per) as u64);
        let variant = &description.variants[v];
        assemble(
            experiment,
            variant.learner,
            &variant.settings,
            description.seed,
            s,
        )
        .map_err(into_core)
    };
    Ok(run_jobs(
        jobs,
        description.iterations,
        threads,
        &build,
        observer,
    )?)
}

/// The results record of `description` from the series of all its jobs, in job order.
pub(crate) fn results(
    description: &RunDescription,
    series: Vec<direx_core::SeriesResult>,
    threads: usize,
    wall_s: f64,
) -> Result<Results> {
    let per = description.series;
    let runs: Vec<RunRecord> = description
        .variants
        .iter()
        .zip(series.chunks(per))
        .map(|(variant, series)| {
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
                learner: variant.learner.name().into(),
                settings: variant.settings,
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
        task: description.task.clone(),
        task_config: description.task_config.clone(),
        seed: description.seed,
        series: description.series,
        iterations: description.iterations,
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
pub fn evaluate(experiment: &Instance, theta: &Params) -> Result<Outcome> {
    let policy = experiment.policy();
    same_len("theta", policy.n_params(), theta.len())?;
    direx_core::validate::finite("theta", theta.as_slice())?;
    let plan = policy.plan(theta)?;
    let mut rng = StreamId::ORIGIN.rng(Purpose::Task);
    checked(experiment.task().run(&plan, theta, &mut rng)?)
}

/// `outcome` if it is well formed and finite ([`Outcome::check`]), else the error naming
/// what is wrong.
fn checked(outcome: Outcome) -> Result<Outcome> {
    outcome
        .check()
        .map_err(|problem| direx_core::Error::InvalidEvaluation {
            what: "the given policy".to_owned(),
            problem,
        })?;
    Ok(outcome)
}

/// One line of `direx eval <task>`: a JSON array θ scored by [`evaluate`], as the JSON
/// object `{"total": C, "<part>": value, …}` with the task's named cost parts; or what is
/// wrong with the line (not JSON numbers, wrong length, a failing rollout).
pub fn score_line(experiment: &Instance, line: &str) -> Result<serde_json::Value> {
    let value: serde_json::Value =
        serde_json::from_str(line).map_err(|source| ExperimentError::EvalInput {
            what: "not JSON",
            source,
        })?;
    let outcome = match experiment.evaluate_input(&value) {
        Some(scored) if !value.is_array() => checked(scored?)?,
        _ => {
            let values: Vec<f64> =
                serde_json::from_value(value).map_err(|source| ExperimentError::EvalInput {
                    what: "not a JSON array of numbers",
                    source,
                })?;
            same_len("theta", experiment.policy().n_params(), values.len())?;
            evaluate(experiment, &Params::from_vec(values))?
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

#[cfg(test)]
mod tests {
    use super::*;

    fn record(mean: Vec<f64>) -> RunRecord {
        RunRecord {
            learner: "test".into(),
            settings: LearnerSettings::default(),
            costs: Vec::new(),
            policy_costs: Vec::new(),
            policy_parts: BTreeMap::new(),
            std: vec![0.0; mean.len()],
            mean,
            switch_iteration: Vec::new(),
            final_theta: Vec::new(),
            directed_theta: Vec::new(),
        }
    }

    #[test]
    fn trials_to_within_count_from_where_the_mean_stays_below_the_bound() {
        let r = record(vec![10.0, 5.0, 1.45, 3.0, 1.5, 1.4]);
        // 10 %: bound 1.54; trial 3 dips below but trial 4 is above again.
        assert_eq!(r.trials_to_within(1.4, 0.1), Some(5));
        assert_eq!(r.trials_to_within(1.4, 0.01), Some(6));
        assert_eq!(r.trials_to_within(1.4, 0.0), Some(6));
        assert_eq!(r.trials_to_within(1.3, 0.05), None);
        assert_eq!(r.trials_to_within(0.1, 1000.0), Some(1));
        assert_eq!(record(Vec::new()).trials_to_within(1.0, 0.1), None);
        // A non-finite mean is never within.
        assert_eq!(record(vec![1.0, f64::NAN]).trials_to_within(1.0, 0.1), None);
    }
}
