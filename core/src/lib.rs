//! # direx-core
//!
//! The core of direx: the data of one policy-search iteration ([`Plan`], [`Outcome`],
//! [`Trial`], [`History`]), the roles a learner is built from ([`Policy`], [`Task`],
//! [`Explorer`], [`Updater`], and [`IlcModel`] for tasks that support ILC), the
//! [`Learner`] that does the bookkeeping of Algorithm 1 of Nemec et al. ("Enhanced policy
//! adaptation through directed explorative learning") behind an ask/tell interface, and
//! the derivation of reproducible random streams ([`seed`]).
//!
//! This crate depends on no other direx crate; policies, explorers, updaters and tasks
//! plug in through the traits.
//!
//! ```
//! use direx_core::{Learner, Error};
//! // A learner needs a policy, an explorer, an updater and θ₁; see the `direx` crate's
//! // README for a complete example.
//! let err = Learner::builder().build().unwrap_err();
//! assert!(matches!(err, Error::Missing("policy")));
//! ```

#![warn(missing_docs)]

pub mod error;
pub mod history;
pub mod learner;
pub mod montecarlo;
pub mod seed;
pub mod traits;
pub mod trial;
pub mod validate;

pub use error::{Component, Error};
pub use history::History;
pub use learner::{
    BeforeNBest, DEFAULT_N_BEST, Learner, LearnerBuilder, PendingSlot, Proposal, Snapshot, Stepped,
    Told, WhileDirected,
};
pub use montecarlo::{
    MonteCarlo, Observer, SeriesResult, TrialEvent, mean_std, monte_carlo, run_jobs, run_series,
};
pub use seed::{Purpose, StreamId, StreamRng};
pub use traits::{
    ExploreContext, Explored, Explorer, IlcModel, LinearBasis, Policy, Task, UpdateContext, Updater,
};
pub use trial::{
    CostPart, Exploration, Outcome, OutcomeProblem, Plan, ProposalId, Signal, Signals, Trial,
    signal,
};
pub use validate::{Check, Invalid, Valid};

/// Policy parameters θ (Algorithm 1), e.g. DMP weights stacked DOF-major.
pub type Params = nalgebra::DVector<f64>;

/// The result type of `direx-core`.
pub type Result<T, E = Error> = std::result::Result<T, E>;
