//! Monte Carlo runs: many independent learning series in parallel, reduced in order.
//!
//! Each series builds its own learner from its index (its random streams derive from
//! (seed, series, iteration, slot)), so results do not depend on which thread ran which
//! series: a run is bit-identical to its serial counterpart on any number of threads.

use crate::learner::Learner;
use crate::trial::{CostPart, Exploration, Outcome};
use crate::{Params, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One learning series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeriesResult {
    /// The series index.
    pub series: u64,
    /// Total cost C of the trial executed at each iteration (trial).
    pub costs: Vec<f64>,
    /// Cost of the current policy θ_{i+1} after each trial, by a noiseless evaluation rollout
    /// that is not recorded as a trial (simulation only).
    pub policy_costs: Vec<f64>,
    /// The named parts of `policy_costs` (e.g. `via_point`), per trial.
    pub policy_parts: BTreeMap<String, Vec<f64>>,
    /// The iteration of the switch from directed to random exploration, if it happened.
    pub switch_iteration: Option<usize>,
    /// θ after the last trial.
    pub final_theta: Params,
    /// θ of the lowest-cost trial the directed explorer produced, if it produced any (what
    /// directed exploration alone reached).
    pub directed_theta: Option<Params>,
}

/// One recorded trial of a Monte Carlo job, as [`Observer::trial`] sees it.
#[derive(Debug, Clone, Copy)]
pub struct TrialEvent<'a> {
    /// The job's index in the run (see [`monte_carlo`]).
    pub job: usize,
    /// The learner's series.
    pub series: u64,
    /// The trial's position in its series, from 1.
    pub trial: usize,
    /// The iteration i it belonged to.
    pub iteration: usize,
    /// How its θ was produced.
    pub exploration: Exploration,
    /// Its total cost C.
    pub total: f64,
    /// The cost parts the task named for it.
    pub parts: &'a [CostPart],
    /// The noiseless evaluation of the policy after it.
    pub policy: &'a Outcome,
}

/// Watches a Monte Carlo run: a progress bar, a trial log. Observers are called from the
/// worker threads, so they must be `Sync`; they see every trial of a job in order, but
/// trials of different jobs interleave in no fixed order. Every hook returns a `Result`:
/// an observer that fails (a trial log that cannot write) stops the run with its error
/// instead of letting it go on unrecorded.
pub trait Observer: Sync {
    /// Before the first trial: the number of jobs and the trials of each.
    fn start(&self, _jobs: usize, _trials: usize) -> Result<()> {
        Ok(())
    }

    /// After every trial and its evaluation.
    fn trial(&self, _event: &TrialEvent<'_>) -> Result<()> {
        Ok(())
    }

    /// After the last trial of job `job`.
    fn job_done(&self, _job: usize) -> Result<()> {
        Ok(())
    }

    /// After the last job, when every job succeeded (e.g. to flush what is buffered).
    fn finish(&self) -> Result<()> {
        Ok(())
    }
}

/// The observer that watches nothing.
impl Observer for () {}

impl<T: Observer + ?Sized> Observer for &T {
    fn start(&self, jobs: usize, trials: usize) -> Result<()> {
        (**self).start(jobs, trials)
    }
    fn trial(&self, event: &TrialEvent<'_>) -> Result<()> {
        (**self).trial(event)
    }
    fn job_done(&self, job: usize) -> Result<()> {
        (**self).job_done(job)
    }
    fn finish(&self) -> Result<()> {
        (**self).finish()
    }
}

/// An observer that may be absent (e.g. a trial log only when asked for).
impl<T: Observer> Observer for Option<T> {
    fn start(&self, jobs: usize, trials: usize) -> Result<()> {
        self.as_ref().map_or(Ok(()), |o| o.start(jobs, trials))
    }
    fn trial(&self, event: &TrialEvent<'_>) -> Result<()> {
        self.as_ref().map_or(Ok(()), |o| o.trial(event))
    }
    fn job_done(&self, job: usize) -> Result<()> {
        self.as_ref().map_or(Ok(()), |o| o.job_done(job))
    }
    fn finish(&self) -> Result<()> {
        self.as_ref().map_or(Ok(()), |o| o.finish())
    }
}

/// Two observers, called in order; the first error stops the call.
impl<A: Observer, B: Observer> Observer for (A, B) {
    fn start(&self, jobs: usize, trials: usize) -> Result<()> {
        self.0.start(jobs, trials)?;
        self.1.start(jobs, trials)
    }
    fn trial(&self, event: &TrialEvent<'_>) -> Result<()> {
        self.0.trial(event)?;
        self.1.trial(event)
    }
    fn job_done(&self, job: usize) -> Result<()> {
        self.0.job_done(job)?;
        self.1.job_done(job)
    }
    fn finish(&self) -> Result<()> {
        self.0.finish()?;
        self.1.finish()
    }
}

/// Runs `learner` for `trials` simulated trials, evaluating the policy after each and
/// reporting each trial to `observer` as part of job `job`.
pub fn run_series(
    learner: &mut Learner,
    trials: usize,
    job: usize,
    observer: &dyn Observer,
) -> Result<SeriesResult> {
    let mut costs = Vec::with_capacity(trials);
    let mut policy_costs = Vec::with_capacity(trials);
    let mut policy_parts: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for k in 0..trials {
        let at = |stage: &'static str, series: u64| {
            move |e: crate::Error| crate::Error::InSeries {
                series,
                trial: k + 1,
                stage,
                source: Box::new(e),
            }
        };
        let series = learner.series();
        let stepped = learner
            .run_trial()
            .map_err(at("the trial's rollout", series))?;
        costs.push(stepped.told.total);
        let eval = learner
            .evaluate()
            .map_err(at("the policy's evaluation after it", series))?;
        policy_costs.push(eval.total());
        for p in &eval.parts {
            policy_parts
                .entry(p.name.clone())
                .or_default()
                .push(p.value);
        }
        observer.trial(&TrialEvent {
            job,
            series: learner.series(),
            trial: k + 1,
            iteration: stepped.iteration,
            exploration: stepped.exploration,
            total: stepped.told.total,
            parts: &stepped.parts,
            policy: &eval,
        })?;
    }
    Ok(SeriesResult {
        series: learner.series(),
        costs,
        policy_costs,
        policy_parts,
        switch_iteration: learner.history().switch_iteration(),
        final_theta: learner.theta().clone(),
        directed_theta: learner
            .history()
            .trials()
            .iter()
            .filter(|t| t.exploration == Exploration::Directed)
            .min_by(|a, b| a.total.total_cmp(&b.total))
            .map(|t| t.theta.clone()),
    })
}

/// Runs the jobs `jobs` (indices into a larger run, e.g. one shard of it) as
/// [`monte_carlo`] does, and returns their series in the order of `jobs`. A job's result
/// depends only on its index, so any split of a run's jobs gives the same series.
pub fn run_jobs(
    jobs: &[usize],
    trials: usize,
    threads: usize,
    build: &(dyn Fn(usize) -> Result<Learner> + Sync),
    observer: &dyn Observer,
) -> Result<Vec<SeriesResult>> {
    let one = |job: usize| -> Result<SeriesResult> {
        let mut learner = build(job)?;
        let r = run_series(&mut learner, trials, job, observer)?;
        observer.job_done(job)?;
        Ok(r)
    };
    observer.start(jobs.len(), trials)?;
    let threads = threads.min(jobs.len());
    if threads <= 1 {
        let series = jobs.iter().map(|&j| one(j)).collect::<Result<Vec<_>>>()?;
        observer.finish()?;
        return Ok(series);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|_| crate::Error::InvalidSetting {
            name: "threads",
            requirement: "a thread count the OS can start",
            value: threads as f64,
        })?;
    let series = pool.install(|| jobs.par_iter().map(|&j| one(j)).collect::<Result<Vec<_>>>())?;
    observer.finish()?;
    Ok(series)
}

/// All series of a run with the mean and standard deviation of the policy cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MonteCarlo {
    /// Every series, in index order.
    pub series: Vec<SeriesResult>,
    /// Mean policy cost over series after each trial.
    pub mean: Vec<f64>,
    /// Population standard deviation (divided by S) of the policy cost after each trial.
    pub std: Vec<f64>,
}

/// Mean and population standard deviation per index over equally long curves, summed in
/// series order.
pub fn mean_std(curves: &[&[f64]]) -> (Vec<f64>, Vec<f64>) {
    let Some(first) = curves.first() else {
        return (vec![], vec![]);
    };
    let n = curves.len() as f64;
    let len = first.len();
    let mean: Vec<f64> = (0..len)
        .map(|i| curves.iter().map(|c| c[i]).sum::<f64>() / n)
        .collect();
    let std = (0..len)
        .map(|i| (curves.iter().map(|c| (c[i] - mean[i]).powi(2)).sum::<f64>() / n).sqrt())
        .collect();
    (mean, std)
}

/// Runs `jobs` learners built by `build(job index)` for `trials` trials each on `threads`
/// threads (1 = serial; never more threads than jobs), reporting to `observer`. The job
/// index is what a caller maps to (learner, series); the results come back in job order
/// whatever thread ran which job.
pub fn monte_carlo(
    jobs: usize,
    trials: usize,
    threads: usize,
    build: &(dyn Fn(usize) -> Result<Learner> + Sync),
    observer: &dyn Observer,
) -> Result<MonteCarlo> {
    let all: Vec<usize> = (0..jobs).collect();
    let results = run_jobs(&all, trials, threads, build, observer)?;
    let curves: Vec<&[f64]> = results.iter().map(|r| r.policy_costs.as_slice()).collect();
    let (mean, std) = mean_std(&curves);
    Ok(MonteCarlo {
        series: results,
        mean,
        std,
    })
}
