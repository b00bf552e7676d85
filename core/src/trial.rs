//! Plans, outcomes and trials: the data that flows through one iteration of Algorithm 1.

use crate::Params;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;

/// Identifies one proposal handed out by [`Learner::ask`](crate::Learner::ask).
///
/// `index` counts proposals of one learner from 0; `series` is the learner's Monte Carlo
/// series, so a proposal told to the wrong learner of a run is caught.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ProposalId {
    /// The Monte Carlo series of the learner that issued it.
    pub series: u64,
    /// Position among that learner's proposals, from 0.
    pub index: u64,
}

impl fmt::Display for ProposalId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "s{}#{}", self.series, self.index)
    }
}

/// How an explorer produced a trial's θ. The switch from [`Directed`](Exploration::Directed)
/// to [`Random`](Exploration::Random) is what [`History`](crate::History) records as the
/// switch iteration (Algorithm 1's `use_random`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Exploration {
    /// θ = θ_i, no exploration (e.g. an evaluation rollout).
    Exploit,
    /// Directed exploration from a signed error signal (ILC, eqs. 15 and 17).
    Directed,
    /// Random exploration, e.g. θ ~ N(θ_i, Σ).
    Random,
}

impl Exploration {
    /// Its lower-case name, as stores and reports spell it: `exploit`, `directed`, `random`.
    pub fn name(self) -> &'static str {
        match self {
            Exploration::Exploit => "exploit",
            Exploration::Directed => "directed",
            Exploration::Random => "random",
        }
    }
}

/// What a [`Policy`](crate::Policy) asks to execute: a trajectory sampled at `time`.
///
/// Rows of the matrices are samples, columns are degrees of freedom. `phase` holds the
/// canonical-system phase x(t_k) at each sample (eq. 6 or 11), which is what aligns trials
/// of different lengths in the phase domain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Sample times t_k in seconds, strictly increasing.
    pub time: Vec<f64>,
    /// Phase x(t_k) at each sample.
    pub phase: Vec<f64>,
    /// Positions y(t_k), samples × DOF.
    pub position: DMatrix<f64>,
    /// Velocities ẏ(t_k), samples × DOF.
    pub velocity: DMatrix<f64>,
    /// Accelerations ÿ(t_k), samples × DOF.
    pub acceleration: DMatrix<f64>,
}

impl Plan {
    /// A plan with no samples and no storage: what [`Policy::plan_into`](crate::Policy::plan_into)
    /// starts from and leaves after an error.
    pub fn empty() -> Self {
        Self {
            time: Vec::new(),
            phase: Vec::new(),
            position: DMatrix::zeros(0, 0),
            velocity: DMatrix::zeros(0, 0),
            acceleration: DMatrix::zeros(0, 0),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// `true` when the plan has no samples.
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// Number of degrees of freedom (columns).
    pub fn dof(&self) -> usize {
        self.position.ncols()
    }

    /// Time of the last sample (0 for an empty plan).
    pub fn duration(&self) -> f64 {
        self.time.last().copied().unwrap_or(0.0)
    }

    /// Index of the sample nearest to time `t` (the first of two equally near; 0 for an
    /// empty plan).
    pub fn nearest_sample(&self, t: f64) -> usize {
        self.time
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 - t).abs().total_cmp(&(b.1 - t).abs()))
            .map_or(0, |(k, _)| k)
    }
}

/// What is wrong with an [`Outcome`] handed to
/// [`Learner::tell`](crate::Learner::tell).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum OutcomeProblem {
    /// No per-step costs r(1..N): a trial has at least one step.
    NoSteps,
    /// A cost (or the phase stamps, or a signal) holds NaN or ±inf.
    NotFinite {
        /// Which field: `costs`, `terminal`, `phase`, `parts`, or a signal's name.
        field: String,
        /// Index of the first bad value.
        index: usize,
        /// The bad value itself.
        value: f64,
    },
    /// The phase stamps are neither empty nor one per cost step.
    PhaseLength {
        /// Number of per-step costs N.
        steps: usize,
        /// Number of phase stamps given.
        phase: usize,
    },
    /// Per-step costs without a phase stamp each, told to a learner whose update reads
    /// the cost of every step at its phase (PI², per-step PoWER).
    NeedsPhase {
        /// Number of per-step costs N.
        steps: usize,
    },
    /// A signal's stamps and value rows disagree, or it is empty.
    SignalShape {
        /// The signal's name.
        name: String,
        /// Number of stamps.
        stamps: usize,
        /// Number of value rows.
        rows: usize,
    },
}

impl fmt::Display for OutcomeProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            OutcomeProblem::NoSteps => f.write_str("no per-step costs (a trial needs N >= 1)"),
            OutcomeProblem::NotFinite {
                field,
                index,
                value,
            } => write!(
                f,
                "{field}[{index}] is not finite ({})",
                crate::validate::Num(*value)
            ),
            OutcomeProblem::PhaseLength { steps, phase } => write!(
                f,
                "{phase} phase stamps for {steps} cost steps (give none or one per step)"
            ),
            OutcomeProblem::NeedsPhase { steps } => write!(
                f,
                "{steps} cost(s) without a phase stamp each: this learner's update (PI², per-step PoWER) reads every step's cost at its phase; give one cost per plan sample, or phase stamps"
            ),
            OutcomeProblem::SignalShape { name, stamps, rows } => write!(
                f,
                "signal `{name}` has {stamps} stamps but {rows} rows (must be equal and non-zero)"
            ),
        }
    }
}

/// A measured or derived signal: one row of `values` per stamp (time or phase).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Signal {
    /// Time or phase of each sample.
    pub stamps: Vec<f64>,
    /// Values, samples × dimension.
    pub values: DMatrix<f64>,
}

impl Signal {
    /// A signal from its stamps and values (rows = samples). Shape is checked when the
    /// outcome carrying it is told to a learner.
    pub fn new(stamps: Vec<f64>, values: DMatrix<f64>) -> Self {
        Self { stamps, values }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.stamps.len()
    }

    /// `true` when the signal has no samples.
    pub fn is_empty(&self) -> bool {
        self.stamps.is_empty()
    }

    /// Dimension of one sample.
    pub fn dim(&self) -> usize {
        self.values.ncols()
    }

    fn check(&self, name: &str) -> Result<(), OutcomeProblem> {
        if self.stamps.is_empty() || self.stamps.len() != self.values.nrows() {
            return Err(OutcomeProblem::SignalShape {
                name: name.to_owned(),
                stamps: self.stamps.len(),
                rows: self.values.nrows(),
            });
        }
        non_finite(&format!("{name}.stamps"), &self.stamps)?;
        non_finite(name, self.values.as_slice())
    }
}

/// The first non-finite entry of `values`, as an [`OutcomeProblem`] naming `field`.
fn non_finite(field: &str, values: &[f64]) -> Result<(), OutcomeProblem> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(OutcomeProblem::NotFinite {
            field: field.to_owned(),
            index,
            value: values[index],
        }),
    }
}

/// Named signals a task measured during a trial.
pub type Signals = BTreeMap<String, Signal>;

/// Signal names with a meaning fixed by direx.
pub mod signal {
    /// The signed ILC error e(k) of eq. (15) (or e(x_n) of eq. 16 in the phase domain).
    pub const ILC_ERROR: &str = "ilc.error";
    /// The signal u(k) that ILC corrects (eq. 15), e.g. an end-effector path.
    pub const ILC_CONTROL: &str = "ilc.control";
    /// The task-constraint deviation b(x_n) of eq. (16), phase-stamped, for speed-profile
    /// ILC (e.g. the spill sensor's U(n) − U₀ of eq. 23).
    pub const ILC_DEVIATION: &str = "ilc.deviation";
}

/// One named part of a trial's total cost, for reports (e.g. `via_point`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CostPart {
    /// The part's name.
    pub name: String,
    /// Its value; the parts need not add up to the total.
    pub value: f64,
}

/// What executing a plan produced: the per-step costs r(1..N), the terminal cost r(N+1),
/// the phase at each cost step, and any measured signals.
///
/// This is what a user driving a real robot passes to [`Learner::tell`](crate::Learner::tell).
/// Trials may differ in N (a faster speed profile gives fewer samples).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Outcome {
    /// Intermediate costs r(n), n = 1..N.
    pub costs: Vec<f64>,
    /// Terminal cost r(N+1).
    pub terminal: f64,
    /// Phase x_n at each cost step, or empty when the policy has no phase.
    pub phase: Vec<f64>,
    /// Optional breakdown of the cost, for reports.
    pub parts: Vec<CostPart>,
    /// Measured signals, e.g. [`signal::ILC_ERROR`].
    pub signals: Signals,
}

impl Outcome {
    /// An outcome with per-step costs r(1..N) and terminal cost r(N+1).
    pub fn new(costs: Vec<f64>, terminal: f64) -> Self {
        Self {
            costs,
            terminal,
            ..Self::default()
        }
    }

    /// Sets the phase x_n of each cost step.
    #[must_use]
    pub fn with_phase(mut self, phase: Vec<f64>) -> Self {
        self.phase = phase;
        self
    }

    /// Adds a named measured signal.
    #[must_use]
    pub fn with_signal(mut self, name: impl Into<String>, signal: Signal) -> Self {
        self.signals.insert(name.into(), signal);
        self
    }

    /// Adds a named cost part for reports.
    #[must_use]
    pub fn with_part(mut self, name: impl Into<String>, value: f64) -> Self {
        self.parts.push(CostPart {
            name: name.into(),
            value,
        });
        self
    }

    /// The total cost C = Σ_{n=1}^{N} r(n) + r(N+1) (Algorithm 1).
    pub fn total(&self) -> f64 {
        self.costs.iter().sum::<f64>() + self.terminal
    }

    /// A named part's value, if the task reported it.
    pub fn part(&self, name: &str) -> Option<f64> {
        self.parts.iter().find(|p| p.name == name).map(|p| p.value)
    }

    /// Checks the outcome is well formed: N ≥ 1, everything finite, phase and signals
    /// consistent.
    pub fn check(&self) -> Result<(), OutcomeProblem> {
        if self.costs.is_empty() {
            return Err(OutcomeProblem::NoSteps);
        }
        non_finite("costs", &self.costs)?;
        non_finite("terminal", &[self.terminal])?;
        if !self.phase.is_empty() && self.phase.len() != self.costs.len() {
            return Err(OutcomeProblem::PhaseLength {
                steps: self.costs.len(),
                phase: self.phase.len(),
            });
        }
        non_finite("phase", &self.phase)?;
        let parts: Vec<f64> = self.parts.iter().map(|p| p.value).collect();
        non_finite("parts", &parts)?;
        for (name, s) in &self.signals {
            s.check(name)?;
        }
        if !self.total().is_finite() {
            return Err(OutcomeProblem::NotFinite {
                field: "total".to_owned(),
                index: 0,
                value: self.total(),
            });
        }
        Ok(())
    }
}

/// One executed trial as recorded in the [`History`](crate::History).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// The proposal it answered.
    pub id: ProposalId,
    /// The iteration i (1-based) it belongs to.
    pub iteration: usize,
    /// The executed parameters θ.
    pub theta: Params,
    /// θ_i, the policy the explorer explored around; ε = θ − θ_i.
    pub base: Params,
    /// How θ was produced.
    pub exploration: Exploration,
    /// What executing it produced.
    pub outcome: Outcome,
    /// The total cost C (Algorithm 1).
    pub total: f64,
}

impl Trial {
    /// Number of cost steps N.
    pub fn steps(&self) -> usize {
        self.outcome.costs.len()
    }

    /// A measured signal by name.
    pub fn signal(&self, name: &str) -> Option<&Signal> {
        self.outcome.signals.get(name)
    }
}
