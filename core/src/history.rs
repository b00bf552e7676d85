//! The record of every trial a learner has run.

use crate::trial::{Exploration, Trial};
use serde::{Deserialize, Serialize};

/// Every trial in the order it was run, with views by total cost C.
///
/// Algorithm 1 sorts *all* past trials by C and updates from the N_b best; [`History::best`]
/// is that view. Ties in C keep the order in which the trials were run, so the ranking is
/// deterministic.
///
/// The ranking is kept up to date as trials arrive (a binary-search insertion per trial), so
/// an update over the N_b best does not re-sort the whole history every iteration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "HistoryFile", into = "HistoryFile")]
pub struct History {
    trials: Vec<Trial>,
    switch_iteration: Option<usize>,
    /// Indices into `trials` sorted by total cost, ties in run order (derived, not saved).
    order: Vec<usize>,
}

/// The saved form of a [`History`]: the ranking is rebuilt on load.
#[derive(Serialize, Deserialize)]
struct HistoryFile {
    trials: Vec<Trial>,
    switch_iteration: Option<usize>,
}

impl From<HistoryFile> for History {
    fn from(f: HistoryFile) -> Self {
        let mut h = History {
            trials: f.trials,
            switch_iteration: f.switch_iteration,
            order: vec![],
        };
        h.rebuild_order();
        h
    }
}

impl From<History> for HistoryFile {
    fn from(h: History) -> Self {
        HistoryFile {
            trials: h.trials,
            switch_iteration: h.switch_iteration,
        }
    }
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
        // After every trial that is not worse, so ties keep run order.
        let at = self
            .order
            .partition_point(|&j| self.trials[j].total.total_cmp(&trial.total).is_le());
        self.order.insert(at, self.trials.len());
        self.trials.push(trial);
    }

    fn rebuild_order(&mut self) {
        self.order = (0..self.trials.len()).collect();
        // A stable sort: ties keep run order.
        let trials = &self.trials;
        self.order
            .sort_by(|&a, &b| trials[a].total.total_cmp(&trials[b].total));
    }

    /// Removes trials after the first `len`, undoing [`push`](Self::push) (used to roll back a
    /// failed update so that a failed `tell` changes nothing).
    pub(crate) fn truncate(&mut self, len: usize) {
        self.trials.truncate(len);
        self.order.retain(|&j| j < len);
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
        self.order.iter().map(|&j| &self.trials[j]).collect()
    }

    /// The `k` best trials by C (fewer if the history is shorter): θ_k^b of Algorithm 1.
    pub fn best(&self, k: usize) -> Vec<&Trial> {
        self.order
            .iter()
            .take(k)
            .map(|&j| &self.trials[j])
            .collect()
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Params;
    use crate::trial::{Outcome, ProposalId};

    fn trial(i: usize, total: f64) -> Trial {
        Trial {
            id: ProposalId {
                series: 0,
                index: i as u64,
            },
            iteration: i + 1,
            theta: Params::from_element(1, i as f64),
            base: Params::zeros(1),
            exploration: Exploration::Random,
            outcome: Outcome::new(vec![total], 0.0),
            total,
        }
    }

    /// The incrementally kept ranking equals a stable sort of the whole history, with ties
    /// in run order, after pushes, a rollback and a save/load round trip.
    #[test]
    fn ranking_matches_a_stable_sort() {
        let totals = [5.0, 3.0, 5.0, 1.0, 3.0, 9.0, 1.0, 0.5, 3.0, 7.0, 5.0, 0.5];
        let mut h = History::new();
        let sorted = |h: &History| {
            let mut v: Vec<usize> = (0..h.len()).collect();
            v.sort_by(|&a, &b| h.trials()[a].total.total_cmp(&h.trials()[b].total));
            v
        };
        let ids = |v: Vec<&Trial>| v.iter().map(|t| t.iteration - 1).collect::<Vec<_>>();
        for (i, &c) in totals.iter().enumerate() {
            h.push(trial(i, c));
            assert_eq!(ids(h.ranked()), sorted(&h), "after {} trials", i + 1);
        }
        assert_eq!(ids(h.best(3)), vec![7, 11, 3]);
        h.truncate(8);
        assert_eq!(ids(h.ranked()), sorted(&h));
        let json = serde_json::to_string(&h).unwrap();
        assert!(!json.contains("order"), "the ranking is derived, not saved");
        let back: History = serde_json::from_str(&json).unwrap();
        assert_eq!(back, h);
    }
}
