//! The learner: Algorithm 1's bookkeeping behind an ask/tell interface.

use crate::error::Error;
use crate::history::History;
use crate::seed::{Purpose, StreamId};
use crate::traits::{ExploreContext, Explorer, Policy, Task, UpdateContext, Updater};
use crate::trial::{CostPart, Exploration, Outcome, Plan, ProposalId, Trial};
use crate::validate::{at_least, finite as check_finite, same_len as check_len};
use crate::{Params, Result};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Default N_b, the number of best trials an update draws on.
pub const DEFAULT_N_BEST: usize = 10;

/// θ_{i+1} while fewer than N_b trials exist: Algorithm 1's `if i < N_b` branch.
///
/// It matters when the random phase starts before N_b trials exist (ILC switched early):
/// the Gaussian explorer samples around θ_i, and with [`BeforeNBest::Theta1`] that is θ₁
/// again, so the first random trials cost what θ₁ cost however far the directed trials
/// had got. [`BeforeNBest::BestTrial`] samples around the best trial instead. In a
/// simulated run it also sets the policy the learning curve evaluates during those first
/// trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BeforeNBest {
    /// Once a directed trial has been recorded, θ_{i+1} = θ of the trial with the lowest
    /// total cost C so far (the earliest among equals); before that θ₁. The default. A
    /// learner that only explores at random therefore keeps Algorithm 1's θ₁ for its first
    /// N_b trials, an unbiased sample around the initial policy for its first update.
    #[default]
    #[serde(rename = "best")]
    BestTrial,
    /// The paper's Algorithm 1 literally: θ_{i+1} = θ₁.
    #[serde(rename = "theta1")]
    Theta1,
}

impl BeforeNBest {
    /// The name on the command line and in stored settings: `best` or `theta1`.
    pub fn name(self) -> &'static str {
        match self {
            BeforeNBest::BestTrial => "best",
            BeforeNBest::Theta1 => "theta1",
        }
    }
}

impl std::fmt::Display for BeforeNBest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for BeforeNBest {
    type Err = Error;

    /// `best` or `theta1`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "best" => Ok(BeforeNBest::BestTrial),
            "theta1" => Ok(BeforeNBest::Theta1),
            _ => Err(Error::Unknown {
                what: "before-N_b rule",
                name: s.to_owned(),
                known: "best, theta1",
            }),
        }
    }
}

/// θ_{i+1} while the explorer directs ([`Explorer::directs`], e.g. ILC before the switch),
/// once N_b trials exist (before that [`BeforeNBest`] decides).
///
/// The directed trials are where the cost falls fastest, and each ILC step is computed from
/// the last trial, not from θ_i. Algorithm 1 nevertheless sets θ_i by the updater from N_b
/// trials on, and an update that averages over the N_b best trials (PI²'s projection and
/// time averaging) smooths the sharp corrections ILC finds: the policy then lags its own
/// directed trials and, on a task with a hard limit (the cup's spill ring), can break it
/// while no directed trial does. [`WhileDirected::BestTrial`] keeps the policy at the best
/// trial while the explorer directs, so what is evaluated, and the centre of the first random
/// draws after the switch, is never worse than the best directed trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WhileDirected {
    /// θ_{i+1} = θ of the trial with the lowest total cost C so far (the earliest among
    /// equals) while the explorer directs; the updater takes over with the first iteration
    /// after the switch. The default.
    #[default]
    #[serde(rename = "best")]
    BestTrial,
    /// The paper's Algorithm 1 literally: the updater sets θ_{i+1} from N_b trials on,
    /// directed or not.
    #[serde(rename = "update")]
    Update,
}

impl WhileDirected {
    /// The name on the command line and in stored settings: `best` or `update`.
    pub fn name(self) -> &'static str {
        match self {
            WhileDirected::BestTrial => "best",
            WhileDirected::Update => "update",
        }
    }
}

impl std::fmt::Display for WhileDirected {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for WhileDirected {
    type Err = Error;

    /// `best` or `update`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "best" => Ok(WhileDirected::BestTrial),
            "update" => Ok(WhileDirected::Update),
            _ => Err(Error::Unknown {
                what: "while-directed rule",
                name: s.to_owned(),
                known: "best, update",
            }),
        }
    }
}

/// One trial to execute: what [`Learner::ask`] hands out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Proposal {
    /// Pass this back to [`Learner::tell`].
    pub id: ProposalId,
    /// The iteration i (1-based) it belongs to.
    pub iteration: usize,
    /// Its slot within the iteration (0-based; always 0 for one trial per iteration).
    pub slot: usize,
    /// The parameters θ to execute.
    pub theta: Params,
    /// How θ was produced.
    pub exploration: Exploration,
    /// θ rendered by the policy: the trajectory to execute.
    pub plan: Plan,
    /// How many proposals for the same iteration and slot were abandoned before this one
    /// ([`Learner::abandon`]); it selects the random stream, so a re-asked proposal is a
    /// fresh draw.
    #[serde(default)]
    pub attempt: u64,
}

/// What [`Learner::tell`] reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Told {
    /// The proposal whose outcome was recorded.
    pub id: ProposalId,
    /// Its total cost C.
    pub total: f64,
    /// `true` when this outcome completed the iteration, so θ_{i+1} is now current.
    pub iteration_done: bool,
}

/// One simulated trial as [`Learner::run_trial`] reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct Stepped {
    /// What `tell` reported.
    pub told: Told,
    /// The iteration i (1-based) the trial belonged to.
    pub iteration: usize,
    /// How its θ was produced.
    pub exploration: Exploration,
    /// The cost parts the task named.
    pub parts: Vec<CostPart>,
}

/// A proposal of the current iteration and, once told, its outcome: the part of a
/// [`Snapshot`] that has not yet entered the history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PendingSlot {
    /// The proposal as asked.
    pub proposal: Proposal,
    /// Its outcome, once told.
    pub outcome: Option<Outcome>,
}

/// A learner's whole state, serialisable: restore it with [`LearnerBuilder::restore`] into a
/// learner built from the same parts and it continues exactly where the original stood,
/// including proposals that were asked but not yet told.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// Master seed.
    pub seed: u64,
    /// Monte Carlo series.
    pub series: u64,
    /// N_b.
    pub n_best: usize,
    /// θ₁.
    pub theta_1: Params,
    /// θ_i.
    pub theta: Params,
    /// The current iteration (1-based).
    pub iteration: usize,
    /// The next proposal index.
    pub next_index: u64,
    /// Every recorded trial.
    pub history: History,
    /// Proposals of the current iteration with the outcomes told so far.
    pub pending: Vec<PendingSlot>,
    /// The attempt the next proposal draws from ([`Proposal::attempt`]).
    #[serde(default)]
    pub next_attempt: u64,
    /// The explorer's own state.
    pub explorer: serde_json::Value,
    /// The updater's own state.
    pub updater: serde_json::Value,
    /// The factor A of the adapted exploration covariance Σ = A Aᵀ, if the updater adapts
    /// one ([`Updater::sampling_factor`]).
    pub sampling_factor: Option<DMatrix<f64>>,
}

/// Policy search as in the paper's Algorithm 1, assembled from parts.
///
/// Per iteration i the learner asks its [`Explorer`] for `batch` proposals around θ_i (the
/// updater's batch, or one while the explorer directs, [`Explorer::directs`]), waits
/// until each has been told its [`Outcome`], records the trials in the [`History`], and then
/// sets θ_{i+1}: while fewer than N_b trials exist θ_{i+1} is the best trial's θ or θ₁
/// ([`BeforeNBest`]; Algorithm 1's `if i < N_b`), afterwards θ_{i+1} comes from the
/// [`Updater`].
///
/// Drive it trial by trial with [`ask`](Self::ask) / [`tell`](Self::tell) (a real robot), or
/// with [`step`](Self::step) when it was built with a simulated [`Task`]. Both give identical
/// histories for the same seed.
pub struct Learner {
    policy: Arc<dyn Policy>,
    explorer: Box<dyn Explorer>,
    updater: Box<dyn Updater>,
    task: Option<Arc<dyn Task>>,
    seed: u64,
    series: u64,
    n_best: usize,
    before_n_best: BeforeNBest,
    while_directed: WhileDirected,
    batch: usize,
    theta_1: Params,
    theta: Params,
    iteration: usize,
    next_index: u64,
    history: History,
    slots: Vec<PendingSlot>,
    next_attempt: u64,
    sampling_factor: Option<DMatrix<f64>>,
}

impl std::fmt::Debug for Learner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Learner")
            .field("seed", &self.seed)
            .field("series", &self.series)
            .field("n_best", &self.n_best)
            .field("batch", &self.batch)
            .field("iteration", &self.iteration)
            .field("trials", &self.history.len())
            .field("pending", &self.slots.len())
            .finish_non_exhaustive()
    }
}

impl Learner {
    /// Starts assembling a learner.
    pub fn builder() -> LearnerBuilder {
        LearnerBuilder::default()
    }

    fn stream(&self, slot: u64) -> StreamId {
        StreamId {
            seed: self.seed,
            series: self.series,
            iteration: self.iteration as u64,
            slot,
        }
    }

    /// Proposes the next trial of the current iteration: θ from the explorer and its plan.
    ///
    /// Errors with [`Error::BatchFull`] when every trial of the iteration is already out.
    pub fn ask(&mut self) -> Result<Proposal> {
        let (slot, attempt, explored, plan) = self.propose_next()?;
        let proposal = Proposal {
            id: ProposalId {
                series: self.series,
                index: self.next_index,
            },
            iteration: self.iteration,
            slot,
            theta: explored.theta,
            exploration: explored.kind,
            plan,
            attempt,
        };
        self.next_index += 1;
        self.next_attempt = 0;
        self.slots.push(PendingSlot {
            proposal: proposal.clone(),
            outcome: None,
        });
        Ok(proposal)
    }

    /// The next proposal's slot, attempt, θ and plan, as [`ask`](Self::ask) makes them,
    /// without recording it (the explorer's state advances as in `ask`).
    fn propose_next(&mut self) -> Result<(usize, u64, crate::traits::Explored, Plan)> {
        if self.slots.len() >= self.batch {
            return Err(Error::BatchFull {
                iteration: self.iteration,
                batch: self.batch,
            });
        }
        let slot = self.slots.len();
        let attempt = self.next_attempt;
        let mut rng = self
            .stream(slot as u64)
            .rng_attempt(Purpose::Explore, attempt);
        let ctx = ExploreContext {
            theta: &self.theta,
            history: &self.history,
            policy: self.policy.as_ref(),
            iteration: self.iteration,
            slot,
            sampling_factor: self.sampling_factor.as_ref(),
        };
        let explored = self.explorer.propose(&ctx, &mut rng)?;
        check_len(
            "proposed theta",
            self.policy.n_params(),
            explored.theta.len(),
        )?;
        check_finite("proposed theta", explored.theta.as_slice())?;
        let plan = self.policy.plan(&explored.theta)?;
        Ok((slot, attempt, explored, plan))
    }

    /// Whether the next [`ask`](Self::ask) would succeed, found by making its proposal and
    /// discarding it: nothing of the learner changes (the explorer's state is restored).
    /// A full batch awaiting outcomes counts as success. What a robot session checks a tell
    /// with before it records it, so that no tell leaves the learner unable to ask.
    pub fn check_next_ask(&mut self) -> Result<()> {
        if self.slots.len() >= self.batch {
            return Ok(());
        }
        let saved = self.explorer.save_state();
        let result = self.propose_next().map(|_| ());
        self.explorer.restore_state(&saved)?;
        result
    }

    /// Which slot of the current iteration `id` names, or why it names none.
    fn slot_of(&self, id: ProposalId) -> Result<usize> {
        if id.series != self.series {
            return Err(Error::ForeignProposal {
                id,
                expected: self.series,
            });
        }
        if id.index >= self.next_index {
            return Err(Error::UnknownProposal(id));
        }
        if let Some(k) = self.slots.iter().position(|s| s.proposal.id == id) {
            return Ok(k);
        }
        // Trials enter the history in increasing id order.
        let told = self
            .history
            .trials()
            .binary_search_by_key(&id.index, |t| t.id.index)
            .is_ok();
        Err(if told {
            Error::AlreadyTold(id)
        } else {
            Error::Abandoned(id)
        })
    }

    /// Records what executing proposal `id` produced. When it completes the iteration, the
    /// trials enter the history and θ_{i+1} is computed.
    ///
    /// An unknown, foreign or already-told id, or a malformed outcome, is a typed error and
    /// changes nothing; so is a failing update, which is rolled back.
    pub fn tell(&mut self, id: ProposalId, outcome: Outcome) -> Result<Told> {
        let k = self.slot_of(id)?;
        if self.slots[k].outcome.is_some() {
            return Err(Error::AlreadyTold(id));
        }
        outcome
            .check()
            .map_err(|problem| Error::InvalidOutcome { id, problem })?;
        if self.updater.needs_phase() && outcome.phase.len() != outcome.costs.len() {
            return Err(Error::InvalidOutcome {
                id,
                problem: crate::trial::OutcomeProblem::NeedsPhase {
                    steps: outcome.costs.len(),
                },
            });
        }
        let total = outcome.total();
        self.slots[k].outcome = Some(outcome);
        let complete =
            self.slots.len() == self.batch && self.slots.iter().all(|s| s.outcome.is_some());
        if complete && let Err(e) = self.complete_iteration() {
            self.slots[k].outcome = None;
            return Err(e);
        }
        Ok(Told {
            id,
            total,
            iteration_done: complete,
        })
    }

    /// Moves the told slots into the history (in slot order, whatever the order of the tells)
    /// and sets θ_{i+1}. On error everything is as before.
    fn complete_iteration(&mut self) -> Result<()> {
        let before = self.history.len();
        let saved_updater = self.updater.save_state();
        let saved_explorer = self.explorer.save_state();
        for slot in &self.slots {
            let outcome = slot.outcome.clone().expect("complete iteration");
            self.history.push(Trial {
                id: slot.proposal.id,
                iteration: slot.proposal.iteration,
                theta: slot.proposal.theta.clone(),
                base: self.theta.clone(),
                exploration: slot.proposal.exploration,
                total: outcome.total(),
                outcome,
            });
        }
        let result = self.next_theta().and_then(|theta| {
            for t in &self.history.trials()[before..] {
                self.explorer.observe(t, &self.history)?;
            }
            let factor = self.updater.sampling_factor()?;
            let batch = iteration_batch(self.explorer.as_ref(), self.updater.as_ref())?;
            Ok((theta, factor, batch))
        });
        match result {
            Ok((theta, factor, batch)) => {
                self.theta = theta;
                self.sampling_factor = factor;
                self.batch = batch;
                self.slots.clear();
                self.iteration += 1;
                Ok(())
            }
            Err(e) => {
                self.history.truncate(before);
                // Restoring what the parts themselves saved cannot fail for well-behaved
                // parts; if it does, the original error is still the one to report.
                let _ = self.updater.restore_state(&saved_updater);
                let _ = self.explorer.restore_state(&saved_explorer);
                Err(e)
            }
        }
    }

    /// θ_{i+1}: while fewer than N_b trials exist the best trial's θ or θ₁
    /// ([`BeforeNBest`]); afterwards, while the explorer directs, the best trial's θ or the
    /// updater's result ([`WhileDirected`]); else the updater's result.
    fn next_theta(&mut self) -> Result<Params> {
        if self.history.len() < self.n_best {
            let best = match self.before_n_best {
                BeforeNBest::Theta1 => None,
                BeforeNBest::BestTrial
                    if self
                        .history
                        .trials()
                        .iter()
                        .any(|t| t.exploration == Exploration::Directed) =>
                {
                    self.history.best(1).first().map(|t| t.theta.clone())
                }
                BeforeNBest::BestTrial => None,
            };
            return Ok(best.unwrap_or_else(|| self.theta_1.clone()));
        }
        // The explorer has not yet seen the trials just recorded: a directed trial that
        // triggers the switch still counts as directed here, so the random phase starts
        // around the best trial.
        if self.while_directed == WhileDirected::BestTrial
            && self.explorer.directs()
            && let Some(best) = self.history.best(1).first()
        {
            return Ok(best.theta.clone());
        }
        let ctx = UpdateContext {
            theta: &self.theta,
            history: &self.history,
            policy: self.policy.as_ref(),
            n_best: self.n_best,
            iteration: self.iteration,
        };
        let theta = self.updater.update(&ctx)?;
        check_len("updated theta", self.policy.n_params(), theta.len())?;
        check_finite("updated theta", theta.as_slice())?;
        Ok(theta)
    }

    /// Withdraws the most recently asked proposal if it has not been told (e.g. the robot
    /// trial was aborted). Asking again re-issues the same id with the same θ, since every
    /// random stream is a function of its position.
    pub fn cancel(&mut self, id: ProposalId) -> Result<()> {
        let k = self.slot_of(id)?;
        if self.slots[k].outcome.is_some() {
            return Err(Error::AlreadyTold(id));
        }
        if k + 1 != self.slots.len() || id.index + 1 != self.next_index {
            return Err(Error::NotCancellable(id));
        }
        self.slots.pop();
        self.next_index -= 1;
        Ok(())
    }

    /// Gives up the most recently asked, untold proposal for good (the robot trial failed
    /// or was unsafe): unlike [`cancel`](Self::cancel) its id is never reused and the next
    /// `ask` for the same slot draws from the next attempt's stream
    /// ([`StreamId::rng_attempt`](crate::StreamId::rng_attempt)), so a random explorer
    /// proposes a different θ (a directed explorer, being deterministic, the same θ again).
    pub fn abandon(&mut self, id: ProposalId) -> Result<()> {
        let k = self.slot_of(id)?;
        if self.slots[k].outcome.is_some() {
            return Err(Error::AlreadyTold(id));
        }
        if k + 1 != self.slots.len() {
            return Err(Error::NotCancellable(id));
        }
        let slot = self.slots.pop().expect("slot k exists");
        self.next_attempt = slot.proposal.attempt + 1;
        Ok(())
    }

    /// This trial's own task stream: what [`run_trial`](Self::run_trial) hands a simulated
    /// task for `proposal`, for drivers that run the task themselves between `ask` and
    /// `tell`.
    pub fn task_rng(&self, proposal: &Proposal) -> crate::StreamRng {
        StreamId {
            seed: self.seed,
            series: self.series,
            iteration: proposal.iteration as u64,
            slot: proposal.slot as u64,
        }
        .rng_attempt(Purpose::Task, proposal.attempt)
    }

    /// One simulated trial: [`ask`](Self::ask), run the task, [`tell`](Self::tell).
    pub fn step(&mut self) -> Result<Told> {
        self.run_trial().map(|s| s.told)
    }

    /// [`step`](Self::step), reporting also how θ was explored and the cost parts the task
    /// named: what a Monte Carlo observer logs per trial.
    pub fn run_trial(&mut self) -> Result<Stepped> {
        let task = self.task.clone().ok_or(Error::NoTask)?;
        let proposal = self.ask()?;
        let mut rng = self.task_rng(&proposal);
        match task.run(&proposal.plan, &proposal.theta, &mut rng) {
            Ok(outcome) => {
                let parts = outcome.parts.clone();
                match self.tell(proposal.id, outcome) {
                    Ok(told) => Ok(Stepped {
                        told,
                        iteration: proposal.iteration,
                        exploration: proposal.exploration,
                        parts,
                    }),
                    Err(e) => {
                        // A malformed simulated outcome must not leave a dangling proposal.
                        let _ = self.cancel(proposal.id);
                        Err(e)
                    }
                }
            }
            Err(e) => {
                self.cancel(proposal.id)?;
                Err(e)
            }
        }
    }

    /// Runs the simulated task on the current policy θ_i without exploration and without
    /// recording a trial: the noiseless evaluation rollout used for learning curves.
    pub fn evaluate(&self) -> Result<Outcome> {
        let task = self.task.as_ref().ok_or(Error::NoTask)?;
        let plan = self.policy.plan(&self.theta)?;
        let mut rng = self.stream(u64::MAX).rng(Purpose::Task);
        let outcome = task.run(&plan, &self.theta, &mut rng)?;
        outcome
            .check()
            .map_err(|problem| Error::InvalidEvaluation {
                what: format!("series {}'s current policy (no exploration)", self.series),
                problem,
            })?;
        Ok(outcome)
    }

    /// θ_i, the current policy.
    pub fn theta(&self) -> &Params {
        &self.theta
    }

    /// θ₁, the initial policy.
    pub fn theta_1(&self) -> &Params {
        &self.theta_1
    }

    /// Every recorded trial.
    pub fn history(&self) -> &History {
        &self.history
    }

    /// The current iteration i (1-based): the one the next `ask` proposes for.
    pub fn iteration(&self) -> usize {
        self.iteration
    }

    /// N_b.
    pub fn n_best(&self) -> usize {
        self.n_best
    }

    /// What θ_{i+1} is while fewer than N_b trials exist.
    pub fn before_n_best(&self) -> BeforeNBest {
        self.before_n_best
    }

    /// What θ_{i+1} is while the explorer directs.
    pub fn while_directed(&self) -> WhileDirected {
        self.while_directed
    }

    /// Trials in the current iteration: the updater's batch, or 1 while the explorer
    /// directs ([`Explorer::directs`]).
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The master seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The Monte Carlo series.
    pub fn series(&self) -> u64 {
        self.series
    }

    /// The policy.
    pub fn policy(&self) -> &dyn Policy {
        self.policy.as_ref()
    }

    /// Proposals asked in the current iteration whose outcome is not yet told.
    pub fn pending(&self) -> Vec<&Proposal> {
        self.slots
            .iter()
            .filter(|s| s.outcome.is_none())
            .map(|s| &s.proposal)
            .collect()
    }

    /// This learner's parts (policy, explorer, updater, task) continuing from `snapshot`
    /// instead: what [`LearnerBuilder::restore`] gives for a learner already assembled
    /// (e.g. a freshly built one, to resume a stored session).
    pub fn restored(self, snapshot: Snapshot) -> Result<Learner> {
        LearnerBuilder {
            policy: Some(self.policy),
            explorer: Some(self.explorer),
            updater: Some(self.updater),
            task: self.task,
            theta_1: None,
            seed: self.seed,
            series: self.series,
            n_best: self.n_best,
            before_n_best: self.before_n_best,
            while_directed: self.while_directed,
            snapshot: Some(snapshot),
        }
        .build()
    }

    /// The outcomes told for the current iteration that have not yet entered the history
    /// (a batch iteration waiting for its other trials).
    pub fn told_pending(&self) -> Vec<&Outcome> {
        self.slots
            .iter()
            .filter_map(|s| s.outcome.as_ref())
            .collect()
    }

    /// The learner's whole state (see [`Snapshot`]).
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            history: self.history.clone(),
            pending: self.slots.clone(),
            ..self.state()
        }
    }

    /// The learner's state without its trials: a [`Snapshot`] whose history and pending
    /// slots are empty, for a store that keeps the trials in rows of their own and puts
    /// them back before restoring. It costs the same however long the history is.
    pub fn state(&self) -> Snapshot {
        Snapshot {
            seed: self.seed,
            series: self.series,
            n_best: self.n_best,
            theta_1: self.theta_1.clone(),
            theta: self.theta.clone(),
            iteration: self.iteration,
            next_index: self.next_index,
            history: History::new(),
            pending: Vec::new(),
            next_attempt: self.next_attempt,
            explorer: self.explorer.save_state(),
            updater: self.updater.save_state(),
            sampling_factor: self.sampling_factor.clone(),
        }
    }
}

/// Assembles a [`Learner`]; [`build`](Self::build) validates the parts.
///
/// Required: a policy, an explorer, an updater and θ₁. Defaults: seed 0, series 0,
/// N_b = [`DEFAULT_N_BEST`], no simulated task.
pub struct LearnerBuilder {
    policy: Option<Arc<dyn Policy>>,
    explorer: Option<Box<dyn Explorer>>,
    updater: Option<Box<dyn Updater>>,
    task: Option<Arc<dyn Task>>,
    theta_1: Option<Params>,
    seed: u64,
    series: u64,
    n_best: usize,
    before_n_best: BeforeNBest,
    while_directed: WhileDirected,
    snapshot: Option<Snapshot>,
}

impl Default for LearnerBuilder {
    fn default() -> Self {
        Self {
            policy: None,
            explorer: None,
            updater: None,
            task: None,
            theta_1: None,
            seed: 0,
            series: 0,
            n_best: DEFAULT_N_BEST,
            before_n_best: BeforeNBest::default(),
            while_directed: WhileDirected::default(),
            snapshot: None,
        }
    }
}

impl LearnerBuilder {
    /// The policy that renders θ.
    #[must_use]
    pub fn policy(self, policy: impl Policy + 'static) -> Self {
        self.shared_policy(Arc::new(policy))
    }

    /// A policy shared with other learners (e.g. across Monte Carlo series).
    #[must_use]
    pub fn shared_policy(mut self, policy: Arc<dyn Policy>) -> Self {
        self.policy = Some(policy);
        self
    }

    /// The explorer that proposes θ.
    #[must_use]
    pub fn explorer(mut self, explorer: impl Explorer + 'static) -> Self {
        self.explorer = Some(Box::new(explorer));
        self
    }

    /// An already boxed explorer.
    #[must_use]
    pub fn boxed_explorer(mut self, explorer: Box<dyn Explorer>) -> Self {
        self.explorer = Some(explorer);
        self
    }

    /// The updater that computes θ_{i+1}.
    #[must_use]
    pub fn updater(mut self, updater: impl Updater + 'static) -> Self {
        self.updater = Some(Box::new(updater));
        self
    }

    /// An already boxed updater.
    #[must_use]
    pub fn boxed_updater(mut self, updater: Box<dyn Updater>) -> Self {
        self.updater = Some(updater);
        self
    }

    /// A simulated task, enabling [`Learner::step`] and [`Learner::evaluate`].
    #[must_use]
    pub fn task(self, task: impl Task + 'static) -> Self {
        self.shared_task(Arc::new(task))
    }

    /// A simulated task shared with other learners.
    #[must_use]
    pub fn shared_task(mut self, task: Arc<dyn Task>) -> Self {
        self.task = Some(task);
        self
    }

    /// θ₁, the initial policy (e.g. fitted to a demonstration).
    #[must_use]
    pub fn theta_1(mut self, theta: Params) -> Self {
        self.theta_1 = Some(theta);
        self
    }

    /// The master seed from which every random stream is derived.
    #[must_use]
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// The Monte Carlo series index (a second coordinate of every stream).
    #[must_use]
    pub fn series(mut self, series: u64) -> Self {
        self.series = series;
        self
    }

    /// N_b: how many best trials an update uses, and how many trials pass before the
    /// updater takes over ([`before_n_best`](Self::before_n_best)).
    #[must_use]
    pub fn n_best(mut self, n_best: usize) -> Self {
        self.n_best = n_best;
        self
    }

    /// What θ_{i+1} is while fewer than N_b trials exist (default
    /// [`BeforeNBest::BestTrial`]).
    #[must_use]
    pub fn before_n_best(mut self, rule: BeforeNBest) -> Self {
        self.before_n_best = rule;
        self
    }

    /// What θ_{i+1} is while the explorer directs, once N_b trials exist (default
    /// [`WhileDirected::BestTrial`]).
    #[must_use]
    pub fn while_directed(mut self, rule: WhileDirected) -> Self {
        self.while_directed = rule;
        self
    }

    /// Continue from a saved [`Snapshot`] instead of starting fresh; it overrides θ₁, seed,
    /// series and N_b. The parts must be configured as they were when it was taken.
    #[must_use]
    pub fn restore(mut self, snapshot: Snapshot) -> Self {
        self.snapshot = Some(snapshot);
        self
    }

    /// Validates the parts and builds the learner.
    pub fn build(self) -> Result<Learner> {
        let policy = self.policy.ok_or(Error::Missing("policy"))?;
        let mut explorer = self.explorer.ok_or(Error::Missing("explorer"))?;
        let mut updater = self.updater.ok_or(Error::Missing("updater"))?;
        let n = policy.n_params();
        at_least("updater batch", updater.batch(), 1)?;
        if let Some(snap) = self.snapshot {
            check_len("snapshot theta_1", n, snap.theta_1.len())?;
            check_len("snapshot theta", n, snap.theta.len())?;
            explorer.restore_state(&snap.explorer)?;
            updater.restore_state(&snap.updater)?;
            let batch = iteration_batch(explorer.as_ref(), updater.as_ref())?;
            let valid_slots = snap.pending.len() <= batch
                && snap.pending.iter().enumerate().all(|(k, s)| {
                    s.proposal.slot == k
                        && s.proposal.iteration == snap.iteration
                        && s.proposal.id.series == snap.series
                        && s.proposal.id.index < snap.next_index
                })
                && snap
                    .pending
                    .windows(2)
                    .all(|w| w[0].proposal.id.index < w[1].proposal.id.index);
            if !valid_slots {
                return Err(Error::Snapshot(format!(
                    "pending proposals do not match iteration {} with batch {batch}",
                    snap.iteration
                )));
            }
            return Ok(Learner {
                policy,
                explorer,
                updater,
                task: self.task,
                seed: snap.seed,
                series: snap.series,
                n_best: check_n_best(snap.n_best)?,
                before_n_best: self.before_n_best,
                while_directed: self.while_directed,
                batch,
                theta_1: snap.theta_1,
                theta: snap.theta,
                iteration: snap.iteration,
                next_index: snap.next_index,
                history: snap.history,
                slots: snap.pending,
                next_attempt: snap.next_attempt,
                sampling_factor: snap.sampling_factor,
            });
        }
        let theta_1 = self.theta_1.ok_or(Error::Missing("theta_1"))?;
        check_len("theta_1", n, theta_1.len())?;
        check_finite("theta_1", theta_1.as_slice())?;
        let n_best = check_n_best(self.n_best)?;
        let batch = iteration_batch(explorer.as_ref(), updater.as_ref())?;
        let sampling_factor = updater.sampling_factor()?;
        Ok(Learner {
            policy,
            explorer,
            updater,
            task: self.task,
            seed: self.seed,
            series: self.series,
            n_best,
            before_n_best: self.before_n_best,
            while_directed: self.while_directed,
            batch,
            theta: theta_1.clone(),
            theta_1,
            iteration: 1,
            next_index: 0,
            history: History::new(),
            slots: Vec::new(),
            next_attempt: 0,
            sampling_factor,
        })
    }
}

fn check_n_best(n_best: usize) -> Result<usize> {
    Ok(at_least("N_b", n_best, 1)?)
}

/// Trials in the iteration about to start: 1 while the explorer directs, else the
/// updater's batch (at least 1).
fn iteration_batch(explorer: &dyn Explorer, updater: &dyn Updater) -> Result<usize> {
    if explorer.directs() {
        return Ok(1);
    }
    Ok(at_least("updater batch", updater.batch(), 1)?)
}
