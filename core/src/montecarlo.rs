//! Monte Carlo runs: many independent learning series in parallel, reduced in order.
//!
//! Each series builds its own learner from its index (its random streams derive from
//! (seed, series, iteration, slot)), so results do not depend on which thread ran which
//! series: a run is bit-identical to its serial counterpart on any number of threads.

use crate::learner::Learner;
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
}

/// Runs `learner` for `trials` simulated trials, evaluating the policy after each.
pub fn run_series(learner: &mut Learner, trials: usize) -> Result<SeriesResult> {
    let mut costs = Vec::with_capacity(trials);
    let mut policy_costs = Vec::with_capacity(trials);
    let mut policy_parts: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for _ in 0..trials {
        costs.push(learner.step()?.total);
        let eval = learner.evaluate()?;
        policy_costs.push(eval.total());
        for p in &eval.parts {
            policy_parts
                .entry(p.name.clone())
                .or_default()
                .push(p.value);
        }
    }
    Ok(SeriesResult {
        series: learner.series(),
        costs,
        policy_costs,
        policy_parts,
        switch_iteration: learner.history().switch_iteration(),
        final_theta: learner.theta().clone(),
    })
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

/// Runs `series` learners built by `build(series index)` for `trials` trials each on
/// `threads` threads (1 = serial), calling `progress` after each finished series.
pub fn monte_carlo(
    series: usize,
    trials: usize,
    threads: usize,
    build: &(dyn Fn(u64) -> Result<Learner> + Sync),
    progress: &(dyn Fn() + Sync),
) -> Result<MonteCarlo> {
    let one = |s: usize| -> Result<SeriesResult> {
        let mut learner = build(s as u64)?;
        let r = run_series(&mut learner, trials);
        progress();
        r
    };
    let results: Vec<SeriesResult> = if threads <= 1 {
        (0..series).map(one).collect::<Result<_>>()?
    } else {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|_| crate::Error::InvalidSetting {
                what: "threads",
                requirement: "a thread count the OS can start",
                value: threads as f64,
            })?;
        pool.install(|| (0..series).into_par_iter().map(one).collect::<Result<_>>())?
    };
    let curves: Vec<&[f64]> = results.iter().map(|r| r.policy_costs.as_slice()).collect();
    let (mean, std) = mean_std(&curves);
    Ok(MonteCarlo {
        series: results,
        mean,
        std,
    })
}
