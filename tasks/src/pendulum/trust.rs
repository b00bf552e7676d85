//! The pendulum's trust-region ILC ([`PendulumIlcMap::TrustRegion`](super::PendulumIlcMap)):
//! each trial's measured error drives the next command, as in every ILC, and the step is
//! the one that lowers the cost itself, Σₖ ‖eₖ‖, as the nominal model predicts it, within a
//! region the trials themselves size.
//!
//! From the best directed trial so far (θ_b, its measured error e), with J the nominal
//! model's sensitivities along θ_b's trial, RK4 stage by stage, each stage linearised at its
//! own state (every sample interval started from the state estimated from the measured
//! wrist and bob paths, the default; or the exact Jacobian of the model's simulator along
//! its own response to θ_b's command, with `ilc_tv_states = model`), the next trial is
//! θ_b + η Δ with
//!
//! ```text
//! Δ = argmin Σₖ ‖eₖ − Jₖ Δ‖   subject to ‖Δ‖ ≤ ρ
//! ```
//!
//! (the second-order cone program of the reference optimum, [`super::optimum`]). Its fixed
//! point is a θ where no step lowers the model's prediction of the measured cost: with a
//! model equal to the plant, a stationary point of the cost itself. The radius ρ starts at
//! `ilc_trust_radius` and follows each trial's outcome: doubled (up to 1) when the trial
//! delivered at least ¾ of the fall the model predicted for it at the region's edge, and
//! cut to a quarter of the step when the trial did not lower the best cost, which then
//! stays the base; a trial that improved by less than predicted leaves ρ as it was (on the
//! ±20 % plants, shrinking it then too stalled the learning, see the README). So on a plant
//! the model predicts badly the region shrinks until the steps are small enough to be right.
//! The radius is recomputed from the history's costs at every proposal (each step's
//! prediction is a function of its base trial and radius, kept in a memo), so a
//! learner rebuilt from a stored history proposes what the original would have.

use super::optimum::subproblem;
use super::{Pendulum, signal_values};
use direx_core::{
    Exploration, ExploreContext, Explored, Explorer, Params, ProposalId, StreamRng, Trial,
};
use std::collections::HashMap;
use std::sync::Arc;

/// The largest trust radius, ‖Δθ‖ in m: the region stops doubling there.
const MAX_RADIUS: f64 = 1.0;

/// A step of [`TrustIlc`] from a base trial at a radius.
#[derive(Debug, Clone)]
struct Step {
    delta: Params,
    /// The base's cost minus the subproblem's value: the fall the model predicts.
    predicted: f64,
}

/// The trust-region ILC explorer of the pendulum (see the module documentation).
pub(crate) struct TrustIlc {
    task: Arc<Pendulum>,
    eta: f64,
    memo: HashMap<(ProposalId, u64), Step>,
}

impl TrustIlc {
    /// The explorer for `task` with the learner's gain η on the step.
    pub(crate) fn new(task: Arc<Pendulum>, eta: f64) -> Self {
        Self {
            task,
            eta,
            memo: HashMap::new(),
        }
    }

    /// The step from `base` at `radius`, solved once.
    fn step(&mut self, base: &Trial, radius: f64) -> direx_core::Result<&Step> {
        let key = (base.id, radius.to_bits());
        if !self.memo.contains_key(&key) {
            let step = self.task.trust_step(base, radius)?;
            self.memo.insert(key, step);
        }
        Ok(&self.memo[&key])
    }
}

impl Pendulum {
    /// [`TrustIlc`]'s step from the trial `base` within `radius`: Δ and the predicted fall.
    fn trust_step(&self, base: &Trial, radius: f64) -> direx_core::Result<Step> {
        let error = signal_values(base, direx_core::signal::ILC_ERROR)?;
        let (wrist, bob, command) = (
            signal_values(base, super::WRIST)?,
            signal_values(base, super::BOB)?,
            signal_values(base, super::COMMAND)?,
        );
        Self::check_paths(&[("e", &error)], self.config.samples)?;
        let jac = self.tv_jacobian(&wrist, &bob, &command, true)?;
        let (delta, value) = subproblem(&jac, &error, radius)?;
        let now: f64 = error.row_iter().map(|r| r.norm()).sum();
        Ok(Step {
            delta,
            predicted: now - value,
        })
    }

    /// The trust-region map as a stateless ILC step (what [`IlcModel::to_params`](direx_core::IlcModel)
    /// gives outside the pendulum's own learners): one step from `trial` within
    /// `ilc_trust_radius`.
    pub(crate) fn trust_region_step(&self, trial: &Trial) -> direx_core::Result<Params> {
        let step = self.trust_step(trial, self.config.ilc_trust_radius)?;
        let next = &trial.theta + &step.delta;
        direx_core::validate::finite("trust-region θ", next.as_slice())?;
        Ok(next)
    }
}

impl Explorer for TrustIlc {
    fn propose(
        &mut self,
        ctx: &ExploreContext<'_>,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Explored> {
        let directed: Vec<&Trial> = ctx
            .history
            .trials()
            .iter()
            .filter(|t| {
                t.exploration == Exploration::Directed
                    && t.signal(direx_core::signal::ILC_ERROR).is_some()
            })
            .collect();
        let Some((&first, later)) = directed.split_first() else {
            return Ok(Explored {
                theta: ctx.theta.clone(),
                kind: Exploration::Directed,
            });
        };
        let eta = self.eta;
        let mut best = first;
        let mut radius = self.task.config().ilc_trust_radius;
        for &trial in later {
            let step = self.step(best, radius)?;
            let length = eta.abs() * step.delta.norm();
            let ratio = if step.predicted > 0.0 {
                (best.total - trial.total) / step.predicted
            } else {
                0.0
            };
            if ratio > 0.75 && length > 0.9 * radius {
                radius = (2.0 * radius).min(MAX_RADIUS);
            } else if trial.total >= best.total {
                radius = 0.25 * length;
            }
            if trial.total < best.total {
                best = trial;
            }
        }
        let step = self.step(best, radius)?;
        let theta = &best.theta + &step.delta * eta;
        direx_core::validate::finite("trust-region θ", theta.as_slice())?;
        Ok(Explored {
            theta,
            kind: Exploration::Directed,
        })
    }

    fn directs(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pendulum::PendulumConfig;
    use direx_core::{History, Policy, StreamId};

    fn small() -> Arc<Pendulum> {
        let config = PendulumConfig {
            samples: 120,
            kernels: 10,
            ilc_map: super::super::PendulumIlcMap::TrustRegion,
            ..PendulumConfig::default()
        };
        Arc::new(Pendulum::new(config.check().unwrap()).unwrap())
    }

    fn trial(task: &Pendulum, index: u64, theta: &Params) -> Trial {
        let outcome = task.outcome(&task.policy().command(theta)).unwrap();
        Trial {
            id: ProposalId { series: 0, index },
            iteration: index as usize + 1,
            theta: theta.clone(),
            base: theta.clone(),
            exploration: Exploration::Directed,
            total: outcome.total(),
            outcome,
        }
    }

    fn propose(explorer: &mut TrustIlc, task: &Pendulum, history: &History) -> Params {
        let theta = task.theta_1().clone();
        let ctx = ExploreContext {
            theta: &theta,
            history,
            policy: task.policy().as_ref() as &dyn Policy,
            iteration: history.len() + 1,
            slot: 0,
            sampling_factor: None,
        };
        let mut rng = StreamId::ORIGIN.rng(direx_core::Purpose::Explore);
        let e = explorer.propose(&ctx, &mut rng).unwrap();
        assert_eq!(e.kind, Exploration::Directed);
        e.theta
    }

    #[test]
    fn a_rejected_step_shrinks_the_region_around_the_best_trial() {
        let task = small();
        let radius = task.config().ilc_trust_radius;
        let mut explorer = TrustIlc::new(task.clone(), 1.0);
        let mut history = History::new();
        let theta_1 = task.theta_1().clone();
        assert_eq!(propose(&mut explorer, &task, &history), theta_1);
        history.push(trial(&task, 0, &theta_1));
        let first = propose(&mut explorer, &task, &history);
        let length = (&first - &theta_1).norm();
        assert!(length <= radius * (1.0 + 1e-6), "{length}");
        // A trial far off (worse than θ₁) is rejected: the next step is again from θ₁,
        // within a quarter of the first step's length.
        let bad = &theta_1 + Params::from_fn(20, |i, _| (i as f64).sin());
        history.push(trial(&task, 1, &bad));
        assert!(history.trials()[1].total > history.trials()[0].total);
        let second = propose(&mut explorer, &task, &history);
        let shrunk = (&second - &theta_1).norm();
        assert!(
            shrunk <= 0.25 * length * (1.0 + 1e-6),
            "{shrunk} vs {length}"
        );
        assert!(shrunk > 0.0);
        // A learner rebuilt from the stored history proposes the same θ.
        let mut rebuilt = TrustIlc::new(task.clone(), 1.0);
        assert_eq!(propose(&mut rebuilt, &task, &history), second);
        // An improving trial becomes the base.
        history.push(trial(&task, 2, &second));
        assert!(history.trials()[2].total < history.trials()[0].total);
        let third = propose(&mut explorer, &task, &history);
        assert!((&third - &second).norm() <= 0.25 * length * 2.0 * (1.0 + 1e-6));
        assert_ne!(third, second);
    }

    #[test]
    fn the_directed_trials_follow_the_cost_down_on_the_nominal_plant() {
        let task = small();
        let mut explorer = TrustIlc::new(task.clone(), 1.0);
        let mut history = History::new();
        for i in 0..12 {
            let theta = propose(&mut explorer, &task, &history);
            history.push(trial(&task, i, &theta));
        }
        let costs: Vec<f64> = history.trials().iter().map(|t| t.total).collect();
        let best = costs.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(best < 0.3 * costs[0], "{costs:?}");
    }
}
