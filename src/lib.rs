#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod io;
pub mod session;
pub mod standin;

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
        Experiment, Instance, LearnerKind, Registry, Results, RunSpec, Setup, TaskDef, assemble,
        run,
    };
    pub use direx_updaters::{RewardWeighted, RwrConfig};
}

/// The pages under `docs/`, compiled only for doctests so that every Rust snippet in them
/// runs as a test, as the README's do.
#[cfg(doctest)]
pub mod docs {
    #[doc = include_str!("../docs/library.md")]
    pub struct Library;
    #[doc = include_str!("../docs/sessions.md")]
    pub struct Sessions;
    #[doc = include_str!("../docs/cli.md")]
    pub struct Cli;
    #[doc = include_str!("../docs/reliability.md")]
    pub struct Reliability;
    #[doc = include_str!("../docs/testing.md")]
    pub struct Testing;
    #[doc = include_str!("../docs/benchmarks.md")]
    pub struct Benchmarks;
    #[doc = include_str!("../docs/equations.md")]
    pub struct Equations;
    #[doc = include_str!("../docs/results.md")]
    pub struct Results;
    #[doc = include_str!("../docs/experiments/viapoint.md")]
    pub struct ViaPoint;
    #[doc = include_str!("../docs/experiments/pendulum.md")]
    pub struct Pendulum;
    #[doc = include_str!("../docs/experiments/cup.md")]
    pub struct Cup;
}
