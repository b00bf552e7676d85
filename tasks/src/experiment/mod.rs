//! One path for every experiment: what a task supplies, Algorithm 1's assembly, the Monte
//! Carlo runner and its results record, observers, figures as data, and the registry.
//!
//! A task is data, not a copy of the runner, and one type. It implements [`Experiment`]:
//! its [`Setup`] (policy, θ₁ and simulated [`Task`]), the directed explorer it uses
//! (trajectory ILC, eq. 15, or speed-profile ILC, eqs. 16–18) built from a learner's
//! gains, its learner presets with their provenance and the names of its cost parts; by
//! default also a title, a reference optimum, a small [`Scene`] for its figures and the
//! signals its outcomes carry. [`TaskDef`] adds its name and serde configuration, and one
//! line in [`Registry::builtin`] makes it reachable as `direx run|eval|optimum|sweep <task>`
//! and in robot sessions. An [`Instance`] is a task built from one configuration, its setup
//! built once: what every function below takes.
//!
//! Everything else is written once, here: [`assemble`] builds every learner
//! (Algorithm 1 is `Scheduled(directed, Gaussian)` with PI², [`LearnerKind::IlcPi2`]),
//! [`run`] runs the (learner, series) jobs in parallel with reproducible streams and
//! returns one [`Results`] record, [`evaluate`] scores θ vectors, and [`TrialLog`] writes
//! one JSON line per trial.

mod learners;
mod log;
mod registry;
mod run;
mod scene;
mod shard;
mod sweep;

pub use learners::{LearnerKind, LearnerSettings, Overrides, assemble, trajectory_ilc};
pub use log::TrialLog;
pub use registry::{
    Description, Entry, KeyDescription, Registry, TaskDef, TaskEntry, describe, resolve_config,
};
pub use run::{
    MAX_ITERATIONS, MAX_JOBS, MAX_TRIALS, RESULTS_SCHEMA, Results, RunDescription, RunRecord,
    RunSpec, Variant, evaluate, run, run_description, score_line,
};
pub use scene::{Color, Label, Marker, MarkerShape, Panel, Polyline, Scene};
pub use shard::{MAX_SHARDS, PARTIAL_SCHEMA, Partial, Shard, ShardError, merge, run_shard};
pub use sweep::{
    GridError, GridKey, MAX_GRID_POINTS, SweepRow, SweepSpec, SweepTable, expand_grid, parse_grid,
};

use direx_core::validate::Valid;
use direx_core::{CostPart, Explorer, Params, Policy, Task};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// What every learner of a run shares, built once per configuration: the policy that
/// renders θ, θ₁ (the initial policy) and the simulated task.
#[derive(Clone)]
pub struct Setup {
    /// The policy that renders θ into a plan.
    pub policy: Arc<dyn Policy>,
    /// θ₁, the initial policy.
    pub theta_1: Params,
    /// The task that executes a plan and reports its [`Outcome`](direx_core::Outcome).
    pub task: Arc<dyn Task>,
}

/// What a task supplies to the experiment path: data, no runner. The task type itself
/// implements it (with [`TaskDef`] for its name and configuration); four methods are
/// required, the rest have defaults.
pub trait Experiment: Send + Sync + 'static {
    /// The policy, θ₁ and the simulated task, built once per configuration and shared by
    /// every learner of a run.
    fn setup(self: Arc<Self>) -> Setup;

    /// The directed explorer of Algorithm 1's first phase for a learner's gains
    /// (κ, η of eq. 15 or 17 in `settings`), or `None` when the task has none (then
    /// learners that need one are refused).
    fn directed(
        self: Arc<Self>,
        settings: &LearnerSettings,
    ) -> Option<direx_core::Result<Box<dyn Explorer>>>;

    /// The settings of `kind` on this task; the implementation says how they were chosen.
    fn preset(&self, kind: LearnerKind) -> LearnerSettings;

    /// The names of the cost parts the task reports, in the order `eval` prints them.
    fn cost_parts(&self) -> &'static [&'static str];

    /// What θ's entries are, block by block in order ([`ThetaBlock`]); `direx describe`
    /// prints it. Empty (the default) describes θ as one block of unnamed parameters.
    fn layout(&self) -> Vec<ThetaBlock> {
        Vec::new()
    }

    /// A human title for reports and figures when the settings distinguish runs (the
    /// registry name when `None`, the default).
    fn title(&self) -> Option<String> {
        None
    }

    /// The learners `direx run <task>` runs when none are named: Algorithm 1 (ILC+PI²)
    /// and PI² alone by default.
    fn default_learners(&self) -> Vec<LearnerKind> {
        vec![LearnerKind::IlcPi2, LearnerKind::Pi2]
    }

    /// Series and trials per series of the task's default run.
    fn default_run(&self) -> (usize, usize) {
        (15, 100)
    }

    /// The model-based reference optimum of the cost (the yardstick learners are measured
    /// against), or `None` when the task has none.
    fn optimum(&self) -> Option<direx_core::Result<Reference>> {
        None
    }

    /// The figure of the task itself (e.g. the arm's motion) for θ₁ and what each learner
    /// learned in series 0, or `None` for none.
    fn scene(&self, _learned: &[Learned]) -> direx_core::Result<Option<Scene>> {
        Ok(None)
    }

    /// The signals its outcomes carry, with their columns and meaning: what a robot
    /// session's `tell` takes (one row per plan sample or stamped). None by default.
    fn signals(&self) -> Vec<SignalNeed> {
        Vec::new()
    }

    /// Whether the user's robot, not a simulation, executes every trial: a told outcome
    /// then needs one cost (and one signal row) per plan sample, and no noiseless policy
    /// cost is computed. `false` by default.
    fn on_robot(&self) -> bool {
        false
    }

    /// The path the signed error of a robot trial is measured against, when the task's
    /// directed explorer tracks one (an external session learning the shape: θ₁'s plan);
    /// `None` (the default) when the error is the task's own (e.g. a via point).
    fn reference(&self) -> Option<direx_core::Plan> {
        None
    }

    /// What the switch from directed to random exploration waits for (Algorithm 1's rule,
    /// [`SwitchRule::FirstNonDecrease`](direx_explorers::SwitchRule::FirstNonDecrease), by
    /// default).
    fn switch_rule(&self) -> direx_explorers::SwitchRule {
        direx_explorers::SwitchRule::FirstNonDecrease
    }

    /// The random explorer of the directed learners' second phase, given the Gaussian the
    /// settings describe; a task may wrap it (an external session scales it to the error
    /// left). The Gaussian itself by default.
    fn random_explorer(
        &self,
        gaussian: direx_explorers::Gaussian,
        _settings: &LearnerSettings,
    ) -> Box<dyn Explorer> {
        Box::new(gaussian)
    }

    /// Scores one non-array `eval` input line (e.g. raw command samples), when the task
    /// accepts such input; `None` (the default) accepts θ arrays only.
    fn evaluate_input(&self, _input: &serde_json::Value) -> Option<Result<direx_core::Outcome>> {
        None
    }
}

/// One block of θ's entries, as [`Experiment::layout`] lists them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ThetaBlock {
    /// A short name, e.g. `joint 3` or `x`.
    pub name: String,
    /// How many consecutive entries of θ it holds.
    pub entries: usize,
    /// What they are, e.g. `DMP forcing-term weights of kernels 1–5`.
    pub meaning: String,
    /// Their unit, e.g. `rad/s²` (empty when dimensionless).
    pub unit: String,
}

impl ThetaBlock {
    /// A block of `entries` entries.
    pub fn new(
        name: impl Into<String>,
        entries: usize,
        meaning: impl Into<String>,
        unit: impl Into<String>,
    ) -> Self {
        Self {
            name: name.into(),
            entries,
            meaning: meaning.into(),
            unit: unit.into(),
        }
    }
}

impl Setup {
    /// The parts of a run: `policy` renders θ, starting from `theta_1`, on `task`.
    pub fn new(policy: Arc<dyn Policy>, theta_1: Params, task: Arc<dyn Task>) -> Self {
        Self {
            policy,
            theta_1,
            task,
        }
    }
}

/// A task built from one resolved configuration: its registry name, the configuration as
/// recorded in `results.json`, the [`Experiment`] and its [`Setup`] (built once). Every
/// generic function of the experiment path (running, evaluating, assembling learners,
/// robot sessions) takes one. The [`Experiment`]'s own methods are reachable through
/// `Deref`.
#[derive(Clone)]
pub struct Instance {
    name: &'static str,
    config: serde_json::Value,
    experiment: Arc<dyn Experiment>,
    setup: Setup,
}

impl Instance {
    /// Task `T` built from a checked configuration.
    pub fn build<T: TaskDef>(config: Valid<T::Config>) -> direx_core::Result<Self> {
        let json = serde_json::to_value(&*config).unwrap_or(serde_json::Value::Null);
        Ok(Self::new(T::NAME, json, Arc::new(T::from_config(config)?)))
    }

    /// An instance of an already built experiment, with the name and configuration it is
    /// recorded under.
    pub fn new(
        name: &'static str,
        config: serde_json::Value,
        experiment: Arc<dyn Experiment>,
    ) -> Self {
        let setup = experiment.clone().setup();
        Self {
            name,
            config,
            experiment,
            setup,
        }
    }

    /// The task's registry name, e.g. `viapoint`.
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// The task's title for reports and figures ([`Experiment::title`], else the name).
    pub fn title(&self) -> String {
        self.experiment
            .title()
            .unwrap_or_else(|| self.name.to_owned())
    }

    /// The resolved configuration, as recorded in `results.json` under `task_config`.
    pub fn config_json(&self) -> serde_json::Value {
        self.config.clone()
    }

    /// What every learner shares: policy, θ₁ and task.
    pub fn setup(&self) -> &Setup {
        &self.setup
    }

    /// The policy that renders θ.
    pub fn policy(&self) -> Arc<dyn Policy> {
        self.setup.policy.clone()
    }

    /// θ₁, the initial policy.
    pub fn theta_1(&self) -> &Params {
        &self.setup.theta_1
    }

    /// The simulated task.
    pub fn task(&self) -> Arc<dyn Task> {
        self.setup.task.clone()
    }

    /// The task's directed explorer for `settings` ([`Experiment::directed`]).
    pub fn directed(
        &self,
        settings: &LearnerSettings,
    ) -> Option<direx_core::Result<Box<dyn Explorer>>> {
        self.experiment.clone().directed(settings)
    }

    /// The experiment itself.
    pub fn experiment(&self) -> &Arc<dyn Experiment> {
        &self.experiment
    }
}

impl std::ops::Deref for Instance {
    type Target = dyn Experiment;

    fn deref(&self) -> &Self::Target {
        self.experiment.as_ref()
    }
}

impl std::fmt::Debug for Instance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Instance")
            .field("name", &self.name)
            .field("config", &self.config)
            .field("n_params", &self.setup.policy.n_params())
            .finish_non_exhaustive()
    }
}

/// A signal a task's outcomes carry (and a robot session's `tell` takes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignalNeed {
    /// Its name, as `--signal NAME=file.csv` takes it.
    pub name: String,
    /// Columns per row.
    pub columns: usize,
    /// What it measures.
    pub meaning: String,
}

impl SignalNeed {
    /// A declaration of signal `name` with `columns` columns.
    pub fn new(name: &str, columns: usize, meaning: &str) -> Self {
        Self {
            name: name.to_owned(),
            columns,
            meaning: meaning.to_owned(),
        }
    }
}

/// What a learner learned in one series, for a task's figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Learned {
    /// The learner's name.
    pub learner: String,
    /// θ after the last trial.
    pub theta: Params,
    /// θ of the best directed trial (what ILC alone reached), if any.
    pub directed: Option<Params>,
}

impl Learned {
    /// Series 0 of every learner of `results`.
    pub fn of(results: &Results) -> Vec<Learned> {
        results
            .runs
            .iter()
            .map(|r| Learned {
                learner: r.learner.clone(),
                theta: Params::from_column_slice(&r.final_theta[0]),
                directed: r.directed_theta[0]
                    .as_ref()
                    .map(|t| Params::from_column_slice(t)),
            })
            .collect()
    }
}

/// A reference optimum: its cost, named parts, θ and whatever else the task reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// Its total cost.
    pub total: f64,
    /// Its cost parts, named as in [`Experiment::cost_parts`].
    pub parts: Vec<CostPart>,
    /// The minimiser.
    pub theta: Params,
    /// Iterations the optimiser used.
    pub iterations: usize,
    /// Further figures, e.g. how far from rest the motion ends.
    pub extra: Vec<CostPart>,
}

impl Reference {
    /// Named figures as [`CostPart`]s, in the order given.
    pub fn named(named: &[(&str, f64)]) -> Vec<CostPart> {
        named
            .iter()
            .map(|(name, value)| CostPart {
                name: (*name).into(),
                value: *value,
            })
            .collect()
    }
}

/// Why an experiment could not be set up or run, as the CLI reports it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExperimentError {
    /// No task of that name is registered.
    #[error("unknown task `{name}` (registered: {known})")]
    UnknownTask {
        /// The name given.
        name: String,
        /// The registered names, comma-separated.
        known: String,
    },
    /// No learner of that name.
    #[error("unknown learner `{name}` (expected one of {known})")]
    UnknownLearner {
        /// The name given.
        name: String,
        /// The learners' names, comma-separated.
        known: String,
    },
    /// A configuration key the task does not have.
    #[error(
        "{task}: unknown setting `{key}` (valid keys: {valid}; `direx describe {task}` says what each sets)"
    )]
    UnknownKey {
        /// The task.
        task: &'static str,
        /// The key given.
        key: String,
        /// The valid keys, comma-separated.
        valid: String,
    },
    /// A configuration value that does not fit its key.
    #[error("{task}: bad value for `{key}`: {source} (valid keys: {valid})")]
    BadValue {
        /// The task.
        task: &'static str,
        /// The key.
        key: String,
        /// Why the value does not fit.
        #[source]
        source: serde_json::Error,
        /// The valid keys, comma-separated.
        valid: String,
    },
    /// A configuration that does not parse or breaks one of the task's rules.
    #[error("{task}: {source}")]
    BadConfig {
        /// The task.
        task: &'static str,
        /// What is wrong (the parser's or the task's own check's error).
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A configuration, or a `--config` file, that is not a JSON object.
    #[error("{task}: {what} must be a JSON object")]
    NotObject {
        /// The task.
        task: &'static str,
        /// What (the task's defaults, or the `--config` file).
        what: &'static str,
    },
    /// A `--set` that is not `key=value`.
    #[error("{task}: --set expects key=value, got `{given}` (valid keys: {valid})")]
    SetSyntax {
        /// The task.
        task: &'static str,
        /// What was given.
        given: String,
        /// The valid keys, comma-separated.
        valid: String,
    },
    /// An `eval` input line that is not what the task reads.
    #[error("{what}: {source}")]
    EvalInput {
        /// What the line should have been.
        what: &'static str,
        /// Why it is not.
        #[source]
        source: serde_json::Error,
    },
    /// An `eval` input object without the key the task reads.
    #[error("expected a θ array or an object with key `{0}`")]
    EvalKey(&'static str),
    /// An `eval` input object with a key the task does not read.
    #[error("unknown key `{key}` (the object takes only `{expected}`)")]
    EvalUnknownKey {
        /// The key given (cut to 80 characters).
        key: String,
        /// The key the task reads.
        expected: &'static str,
    },
    /// A learner that needs a directed explorer, on a task that has none.
    #[error("task `{task}` has no directed explorer, so learner `{learner}` cannot run on it")]
    NoDirected {
        /// The task.
        task: &'static str,
        /// The learner.
        learner: &'static str,
    },
    /// `optimum` on a task without a reference optimum.
    #[error("task `{0}` has no reference optimum")]
    NoOptimum(&'static str),
    /// The mean or standard deviation of the policy cost over series overflowed.
    #[error(
        "{learner}: the mean or std of the policy cost is not finite at trial {trial} (costs too large to average)"
    )]
    NotFinite {
        /// The learner.
        learner: String,
        /// The trial (1-based).
        trial: usize,
    },
    /// A shard that cannot be named, or parts that do not merge.
    #[error(transparent)]
    Shard(#[from] ShardError),
    /// A sweep's grid that cannot be read.
    #[error(transparent)]
    Grid(#[from] GridError),
    /// A run setting out of range.
    #[error(transparent)]
    Invalid(#[from] direx_core::Invalid),
    /// An error of the learner or its parts.
    #[error(transparent)]
    Core(#[from] direx_core::Error),
}

/// The result type of the experiment path.
pub type Result<T, E = ExperimentError> = std::result::Result<T, E>;
