#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod io;
#[cfg(feature = "cli")]
pub mod plot;
pub mod session;

pub use direx_core as core;
pub use direx_explorers as explorers;
pub use direx_policies as policies;
pub use direx_tasks as tasks;
pub use direx_updaters as updaters;

/// The names most programs need: `use direx::prelude::*;`.
pub mod prelude {
    pub use direx_core::{
        Check, Error, Exploration, Explorer, History, Learner, Observer, Outcome, Params, Plan,
        Policy, Proposal, Task, Trial, Updater,
    };
    pub use direx_explorers::{Gaussian, GaussianConfig};
    pub use direx_policies::{Demo, Dmp, DmpPolicy, FitOptions, Sampling, SpeedPolicy, fit};
    pub use direx_tasks::experiment::{
        Experiment, LearnerKind, Registry, Results, RunSpec, assemble, run,
    };
    pub use direx_updaters::{RewardWeighted, RwrConfig};
}
