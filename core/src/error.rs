//! The typed errors of `direx-core`.
//!
//! Every fallible public function returns [`Result`](crate::Result), whose error names the
//! offending value (which field, which index, which proposal). Plugin crates (policies,
//! explorers, updaters, tasks) keep their own error enums and convert into
//! [`Error::Component`] at the trait boundary, so the source error stays inspectable.

use crate::trial::{OutcomeProblem, ProposalId};
use std::fmt;

/// Which pluggable part of a learner an error came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Component {
    /// A [`Policy`](crate::Policy) (rendering θ, basis activations).
    Policy,
    /// A [`Task`](crate::Task) (running a plan).
    Task,
    /// An [`Explorer`](crate::Explorer) (proposing θ).
    Explorer,
    /// An [`Updater`](crate::Updater) (computing θ_{i+1}).
    Updater,
    /// An [`Observer`](crate::Observer) of a Monte Carlo run (e.g. a trial log).
    Observer,
}

impl fmt::Display for Component {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Component::Policy => "policy",
            Component::Task => "task",
            Component::Explorer => "explorer",
            Component::Updater => "updater",
            Component::Observer => "observer",
        })
    }
}

/// The error type of `direx-core`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A required builder part was not given.
    #[error("learner builder: no {0} given")]
    Missing(&'static str),
    /// A vector or matrix has the wrong size.
    #[error("{what}: expected length {expected}, found {found}")]
    DimensionMismatch {
        /// What was measured (e.g. `theta_1`, `proposed theta`).
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("{what}[{index}] is not finite ({})", crate::validate::Num(*value))]
    NotFinite {
        /// Which vector.
        what: &'static str,
        /// Index of the first bad entry.
        index: usize,
        /// The bad value.
        value: f64,
    },
    /// A scalar setting is out of its valid range.
    #[error("{name} must be {requirement}, got {}", crate::validate::Num(*value))]
    InvalidSetting {
        /// The setting's name (paper symbol where there is one, e.g. `N_b`).
        name: &'static str,
        /// The rule it breaks, e.g. `>= 1`.
        requirement: &'static str,
        /// The value given.
        value: f64,
    },
    /// `tell` named a proposal this learner never issued.
    #[error("unknown proposal {0}: this learner has not issued it")]
    UnknownProposal(ProposalId),
    /// `tell` named a proposal whose outcome was already recorded.
    #[error("proposal {0} was already told")]
    AlreadyTold(ProposalId),
    /// `tell` named a proposal issued by a learner of another series.
    #[error("proposal {id} belongs to series {}, this learner runs series {expected}", id.series)]
    ForeignProposal {
        /// The proposal named.
        id: ProposalId,
        /// This learner's series.
        expected: u64,
    },
    /// `ask` was called while every proposal of the current iteration awaits its outcome.
    #[error("all {batch} proposal(s) of iteration {iteration} await their outcome; tell first")]
    BatchFull {
        /// The current iteration (1-based).
        iteration: usize,
        /// Trials per iteration.
        batch: usize,
    },
    /// The outcome told for a proposal is malformed.
    #[error("outcome of proposal {id}: {problem}")]
    InvalidOutcome {
        /// The proposal concerned.
        id: ProposalId,
        /// What is wrong.
        problem: OutcomeProblem,
    },
    /// A rollout without exploration (a learning curve's evaluation of θ_i, or `eval`'s
    /// score of a given θ) gave a malformed outcome: the task's settings or θ make the
    /// simulation fail.
    #[error("the rollout of {what}: {problem}")]
    InvalidEvaluation {
        /// Which rollout, e.g. "series 3's current policy".
        what: String,
        /// What is wrong.
        problem: OutcomeProblem,
    },
    /// A trial lacks a signal that a part needs (e.g. the ILC error).
    #[error("trial {id} has no signal `{name}`")]
    MissingSignal {
        /// The signal's name.
        name: &'static str,
        /// The trial's proposal.
        id: ProposalId,
    },
    /// Only the most recently asked, untold proposal can be cancelled.
    #[error("proposal {0} cannot be cancelled: only the last asked, untold proposal can")]
    NotCancellable(ProposalId),
    /// The proposal was abandoned ([`Learner::abandon`](crate::Learner::abandon)); ask for
    /// a new one.
    #[error("proposal {0} was abandoned; ask for a new one")]
    Abandoned(ProposalId),
    /// `step` or `evaluate` needs a simulated task and the learner has none.
    #[error("no simulated task: build the learner with `.task(..)` or use ask/tell")]
    NoTask,
    /// A name (of a rule, a mode) that is not one of the known ones.
    #[error("unknown {what} `{name}`; known: {known}")]
    Unknown {
        /// What was being named.
        what: &'static str,
        /// The name given.
        name: String,
        /// The known names.
        known: &'static str,
    },
    /// A simulated series failed at one trial: the error of that trial's rollout, or of
    /// the policy's evaluation after it, with where in the run it happened.
    #[error("series {series}, trial {trial} ({stage}): {source}")]
    InSeries {
        /// The series.
        series: u64,
        /// The trial, from 1.
        trial: usize,
        /// "the trial's rollout" or "the policy's evaluation after it".
        stage: &'static str,
        /// What failed.
        source: Box<Error>,
    },
    /// A snapshot does not fit the learner it is restored into.
    #[error("snapshot does not fit this learner: {0}")]
    Snapshot(String),
    /// An error raised by a pluggable part; the source keeps the part's own typed error.
    #[error("{component}: {source}")]
    Component {
        /// Which part failed.
        component: Component,
        /// The part's own error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl Error {
    /// Wraps a plugin crate's error as coming from `component`.
    pub fn component(
        component: Component,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Error::Component {
            component,
            source: Box::new(source),
        }
    }
}

crate::impl_from_invalid!(Error, InvalidSetting, NotFinite, DimensionMismatch);
