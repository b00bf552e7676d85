//! The record of every trial a learner has run.

use crate::trial::{Exploration, Trial};
use serde::{Deserialize, Serialize};

/// Every trial in the order it was run, with views by total cost C.
///
/// Algorithm 1 sorts *all* past trials by C and updates from the N_b best; [`History::best`]
/// is that view. Ties in C keep the order in which the trials were run, so the ranking is
/// deterministic.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct History {
    trials: Vec<Trial>,
    switch_iteration: Option<usize>,
}

impl History {
    /// An empty history.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends a trial. The first [`Exploration::Random`] trial that follows a
    /// [`Exploration::Directed`] one marks the switch iteration (Algorithm 1's `use_random`).
    pub fn push(&mut self, trial: Trial) {
        if self.switch_iteration.is_none()
            && trial.exploration == Exploration::Random
            && self
                .trials
                .iter()
                .any(|t| t.exploration == Exploration::Directed)
        {
            self.switch_iteration = Some(trial.iteration);
        }
        self.trials.push(trial);
    }

    /// Removes trials after the first `len`, undoing [`push`](Self::push) (used to roll back a
    /// failed update so that a failed `tell` changes nothing).
    pub(crate) fn truncate(&mut self, len: usize) {
        self.trials.truncate(len);
        if let Some(s) = self.switch_iteration
            && !self
                .trials
                .iter()
                .any(|t| t.iteration == s && t.exploration == Exploration::Random)
        {
            self.switch_iteration = None;
        }
    }

    /// All trials, in the order they were run.
    pub fn trials(&self) -> &[Trial] {
        &self.trials
    }

    /// Number of trials.
    pub fn len(&self) -> usize {
        self.trials.len()
    }

    /// `true` before the first trial.
    pub fn is_empty(&self) -> bool {
        self.trials.is_empty()
    }

    /// The most recent trial.
    pub fn last(&self) -> Option<&Trial> {
        self.trials.last()
    }

    /// All trials sorted by total cost C, best (lowest) first; ties keep run order.
    pub fn ranked(&self) -> Vec<&Trial> {
        let mut v: Vec<&Trial> = self.trials.iter().collect();
        v.sort_by(|a, b| a.total.total_cmp(&b.total));
        v
    }

    /// The `k` best trials by C (fewer if the history is shorter): θ_k^b of Algorithm 1.
    pub fn best(&self, k: usize) -> Vec<&Trial> {
        let mut v = self.ranked();
        v.truncate(k);
        v
    }

    /// The lowest total cost so far.
    pub fn best_total(&self) -> Option<f64> {
        self.trials.iter().map(|t| t.total).min_by(f64::total_cmp)
    }

    /// Total cost C of each trial, in run order.
    pub fn totals(&self) -> Vec<f64> {
        self.trials.iter().map(|t| t.total).collect()
    }

    /// The iteration of the first random trial after directed ones, if the switch happened.
    pub fn switch_iteration(&self) -> Option<usize> {
        self.switch_iteration
    }
}
