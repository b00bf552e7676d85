//! The pendulum's trust-region ILC ([`PendulumIlcMap::TrustRegion`](super::PendulumIlcMap)):
//! each trial's measured error drives the next command, as in every ILC, and the step is
//! the one that lowers the cost itself, Σₖ ‖eₖ‖, as the nominal model predicts it, within a
//! region the trials themselves size.
//!
//! From the best directed trial so far (θ_b, its measured error e_b), the next trial is
//! θ_b + η Δ. With model steps (`ilc_model_steps` > 0, the default) Δ comes from
//! sequential convex programming on the nominal model corrected by the measurement: the
//! program minimises Σₖ ‖ê_k(θ)‖ with
//!
//! ```text
//! ê(θ) = e_model(θ) + (e_b − e_model(θ_b)) + M (θ − θ_b)
//! ```
//!
//! (a first-order modifier: ê equals the measured error at θ_b, and M corrects its slope
//! there by what the measured states change in the model's linearisation, see
//! [`ModelSlope`](super::ModelSlope); `ilc_model_slope = none` drops the M term, a
//! zeroth-order modifier whose slope is the model's own) for `ilc_model_steps`
//! subproblems from θ_b (the reference optimum's method, module [`super::optimum`], with
//! the model's exact Jacobian along its own response), and Δ = θ_end − θ_b. The
//! corrected model reproduces the measured error at θ_b exactly, so on a plant equal to
//! the model the steps are nearly the reference optimum's own, many per trial; on a mismatched
//! plant each trial measures afresh what the model misses. The iterates are bounded by
//! the program's own trust region and, once a directed trial has failed to lower the best
//! cost (or from the start with `ilc_model_radius`), by ‖θ − θ_b‖ ≤ ρ, the trials'
//! region below, which then keeps the steps where the corrected model's predicted change
//! holds. (A bound from the start steers the steps on the nominal plant into a worse
//! local optimum; docs/experiments/pendulum.md has both.) The program's own region starts
//! each step at twice the radius the previous step's program ended with (threaded
//! through the history, so a learner rebuilt from it proposes the same).
//!
//! Without model steps (`ilc_model_steps = 0`, the map before model steps), with J the nominal model's
//! sensitivities along θ_b's trial, RK4 stage by stage, each stage linearised at its own
//! state (every sample interval started from the state estimated from the measured wrist
//! and bob paths, the default; or the exact Jacobian of the model's simulator along its own
//! response to θ_b's command, with `ilc_tv_states = model`),
//!
//! ```text
//! Δ = argmin Σₖ ‖e_b,k − Jₖ Δ‖   subject to ‖Δ‖ ≤ ρ
//! ```
//!
//! (one second-order cone program). Either way the fixed point is a θ where no step lowers
//! the model's prediction of the measured cost: with a model equal to the plant, a
//! stationary point of the cost itself. The radius ρ starts at `ilc_trust_radius` (with
//! model steps at `ilc_model_radius`, by default unbounded) and follows each trial's
//! outcome: doubled when the trial delivered at least ¾ of the fall
//! the model predicted for it at the region's edge, and cut to a quarter of the step when
//! the trial did not lower the best cost, which then stays the base; a trial that improved
//! by less than predicted leaves ρ as it was (on the ±20 % plants, shrinking it then too
//! stalled the learning, see the README). So on a plant the model predicts badly the region
//! shrinks until the steps are small enough to be right. The radius is recomputed from the
//! history's costs at every proposal (each step's prediction is a function of its base
//! trial and radii, kept in a memo, and model steps also in a cache the task's learners
//! share), so a learner rebuilt from a stored history proposes what the original would
//! have.

use super::PendulumOptimumOptions;
use super::optimum::{Region, Scp, subproblem, sum_of_norms};
use super::{ModelSlope, Pendulum, signal_values};
use direx_core::{
    Exploration, ExploreContext, Explored, Explorer, Params, ProposalId, StreamRng, Trial,
};
use nalgebra::DMatrix;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// The largest trust radius, ‖Δθ‖ in m: the region stops doubling there.
const MAX_RADIUS: f64 = 1.0;

/// The largest trust radius with model steps: the steps' own region bounds each of them,
/// and on a plant the model predicts well many of them add up to more than 1 a trial.
const MAX_MODEL_RADIUS: f64 = 1.0e3;

/// The model steps' first trust radius (in the metric's norm, see [`Scp`]).
const INNER_RADIUS: f64 = 0.01;

/// The smallest radius the model steps start at: below it the predicted falls are at the
/// cone program's tolerance and the ratios that size the region are noise.
const MIN_INNER: f64 = 1e-5;

/// Model steps solved on one task, shared by every learner and series that runs on it:
/// a model step is a function of the base's θ, its measured error, wrist and bob paths
/// and the two radii alone, so series whose directed trials coincide (every series on a
/// noiseless plant) solve each step once. Keyed by the bits of all of them; cleared when
/// it holds [`StepCache::CAPACITY`] steps.
#[derive(Debug, Default)]
pub(crate) struct StepCache {
    steps: Mutex<HashMap<Vec<u64>, Step>>,
}

impl StepCache {
    /// The most steps held (each key is θ and three paths, about 15 kB at the defaults).
    const CAPACITY: usize = 1024;

    fn key(base: &Trial, error: &DMatrix<f64>, radius: f64, inner: f64) -> Vec<u64> {
        let path = |name| {
            base.signal(name)
                .map(|s| s.values.as_slice())
                .unwrap_or(&[])
        };
        base.theta
            .iter()
            .chain(error.iter())
            .chain(path(super::WRIST))
            .chain(path(super::BOB))
            .chain([&radius, &inner])
            .map(|v| v.to_bits())
            .collect()
    }

    fn get(&self, key: &[u64]) -> Option<Step> {
        self.steps.lock().ok()?.get(key).cloned()
    }

    fn put(&self, key: Vec<u64>, step: &Step) {
        // A poisoned lock only loses the sharing.
        if let Ok(mut steps) = self.steps.lock() {
            if steps.len() >= Self::CAPACITY {
                steps.clear();
            }
            steps.insert(key, step.clone());
        }
    }
}

/// A step of [`TrustIlc`] from a base trial at a radius.
#[derive(Debug, Clone)]
struct Step {
    delta: Params,
    /// The base's cost minus the subproblem's value: the fall the model predicts.
    predicted: f64,
    /// Where the next step's model steps start their trust radius.
    inner_radius: f64,
}

/// The trust-region ILC explorer of the pendulum (see the module documentation).
pub(crate) struct TrustIlc {
    task: Arc<Pendulum>,
    eta: f64,
    memo: HashMap<(ProposalId, u64, u64), Step>,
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

    /// The step from `base` at `radius`, the model steps starting at `inner`, solved once.
    fn step(&mut self, base: &Trial, radius: f64, inner: f64) -> direx_core::Result<&Step> {
        let key = (base.id, radius.to_bits(), inner.to_bits());
        if !self.memo.contains_key(&key) {
            let step = self.task.trust_step(base, radius, inner)?;
            self.memo.insert(key, step);
        }
        Ok(&self.memo[&key])
    }
}

impl Pendulum {
    /// [`TrustIlc`]'s step from the trial `base` within `radius`: Δ and the predicted fall.
    fn trust_step(&self, base: &Trial, radius: f64, inner: f64) -> direx_core::Result<Step> {
        if self.config.ilc_model_steps > 0 {
            return self.model_step(base, radius, inner);
        }
        let error = signal_values(base, direx_core::signal::ILC_ERROR)?;
        let (wrist, bob, command) = (
            signal_values(base, super::WRIST)?,
            signal_values(base, super::BOB)?,
            signal_values(base, super::COMMAND)?,
        );
        Self::check_paths(&[("e", &error)], self.config.samples)?;
        let jac = self.tv_jacobian(&wrist, &bob, &command, true)?;
        let (delta, value) = subproblem(&jac, &error, &Region::ball(radius))?;
        let now = sum_of_norms(&error);
        Ok(Step {
            delta,
            predicted: now - value,
            inner_radius: inner,
        })
    }

    /// [`TrustIlc`]'s step with model steps: `ilc_model_steps` subproblems of sequential
    /// convex programming on the nominal model, its error corrected by the base trial's
    /// measured one (e_model(θ) + e_measured(θ_b) − e_model(θ_b)) and, with
    /// `ilc_model_slope`, its slope by [`Pendulum::slope_correction`]'s M (which is 0 when
    /// `ilc_tv_states = model`), every iterate within `radius` of θ_b (an infinite radius
    /// bounds nothing). The predicted fall is the corrected model's, at the end.
    fn model_step(&self, base: &Trial, radius: f64, inner: f64) -> direx_core::Result<Step> {
        let error = signal_values(base, direx_core::signal::ILC_ERROR)?;
        Self::check_paths(&[("e", &error)], self.config.samples)?;
        if radius <= 0.0 {
            return Ok(Step {
                delta: Params::zeros(base.theta.len()),
                predicted: 0.0,
                inner_radius: inner,
            });
        }
        let key = StepCache::key(base, &error, radius, inner);
        if let Some(step) = self.step_cache.get(&key) {
            return Ok(step);
        }
        let model = Scp::new(&self.model_dynamics, self.config.model.l);
        let tilt = match self.config.ilc_model_slope {
            ModelSlope::None => None,
            slope => Some(self.slope_correction(base, slope)?),
        };
        let at_base =
            self.modelled_error(&model, &base.theta)
                .ok_or(crate::error::TaskError::NotFinite {
                    what: "the nominal model's bob path at the base trial",
                    value: f64::NAN,
                })?;
        let bias = &error - at_base;
        let corrected = Scp {
            bias: Some(&bias),
            anchor: radius.is_finite().then_some((&base.theta, radius)),
            tilt: tilt.as_ref().map(|m| (m, &base.theta)),
            ..model
        };
        let options = PendulumOptimumOptions {
            max_iterations: self.config.ilc_model_steps,
            metric: self.config.scp_metric,
            initial_radius: inner,
            ..PendulumOptimumOptions::default()
        };
        let end = self.scp(&corrected, &base.theta, &options)?;
        let now = sum_of_norms(&error);
        let step = Step {
            delta: end.theta - &base.theta,
            predicted: now - end.cost,
            // The next trial's steps start at twice this end's radius (a region that shrank
            // on one trial's model steps gets a chance to grow back), at least MIN_INNER.
            inner_radius: (2.0 * end.radius).max(MIN_INNER),
        };
        self.step_cache.put(key, &step);
        Ok(step)
    }

    /// M = J_own − J_b: the model's Jacobian along the states estimated from its own
    /// simulated paths for the base's command minus the same estimate from the base's
    /// measured paths (the default map's J_b), both 2n × p. Both go through one estimator
    /// (states from sampled wrist and bob positions), so its error cancels: on a plant
    /// equal to the model M is 0 exactly, and otherwise M is what the measured states
    /// change in the linearisation. With [`ModelSlope::Exact`] J_own is instead the model
    /// simulator's exact Jacobian along its own response (the estimator's error then
    /// stays in M).
    fn slope_correction(
        &self,
        base: &Trial,
        slope: ModelSlope,
    ) -> direx_core::Result<DMatrix<f64>> {
        let (wrist, bob, command) = (
            signal_values(base, super::WRIST)?,
            signal_values(base, super::BOB)?,
            signal_values(base, super::COMMAND)?,
        );
        let measured = self.tv_jacobian(&wrist, &bob, &command, true)?;
        let c = &self.config;
        let rows = self.policy().command(&base.theta);
        let own = if slope == ModelSlope::Exact {
            super::ltv::simulator_jacobian(
                &self.model_dynamics,
                c.model.l,
                &rows,
                self.policy().basis_matrix(),
                c.sample_dt / c.steps_per_sample as f64,
                c.steps_per_sample,
            )
            .0
        } else {
            let r = super::sim::simulate(
                &self.model_dynamics,
                &rows,
                c.sample_dt / c.steps_per_sample as f64,
                c.steps_per_sample,
            );
            let path = |p: &[[f64; 2]]| DMatrix::from_fn(p.len(), 2, |k, a| p[k][a]);
            self.tv_jacobian(&path(&r.wrist), &path(&r.bob), &command, true)?
        };
        Ok(own - measured)
    }

    /// The trust-region map as a stateless ILC step (what [`IlcModel::to_params`](direx_core::IlcModel)
    /// gives outside the pendulum's own learners): one step from `trial` within
    /// `ilc_trust_radius`.
    pub(crate) fn trust_region_step(&self, trial: &Trial) -> direx_core::Result<Params> {
        let step = self.trust_step(trial, self.config.ilc_trust_radius, INNER_RADIUS)?;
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
        let config = self.task.config();
        let max_radius = if config.ilc_model_steps > 0 {
            MAX_MODEL_RADIUS
        } else {
            MAX_RADIUS
        };
        let mut best = first;
        // With model steps and no first region the steps are unbounded (∞ is no anchor)
        // until a trial fails; ∞ never doubles, and a failure sets a finite region.
        let mut radius = if config.ilc_model_steps > 0 {
            config.ilc_model_radius.unwrap_or(f64::INFINITY)
        } else {
            config.ilc_trust_radius
        };
        let mut inner = INNER_RADIUS;
        for &trial in later {
            let step = self.step(best, radius, inner)?;
            inner = step.inner_radius;
            let length = eta.abs() * step.delta.norm();
            let ratio = if step.predicted > 0.0 {
                (best.total - trial.total) / step.predicted
            } else {
                0.0
            };
            if ratio > 0.75 && length > 0.9 * radius {
                radius = (2.0 * radius).min(max_radius);
            } else if trial.total >= best.total {
                radius = 0.25 * length;
            }
            if trial.total < best.total {
                best = trial;
            }
        }
        let step = self.step(best, radius, inner)?;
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
            ilc_model_steps: 0,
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

    fn with_model_steps(plant: crate::pendulum::Physical) -> Arc<Pendulum> {
        with_model_steps_within(plant, None)
    }

    /// A small task whose model steps start within `first` of the base (`None`: unbounded
    /// until a trial fails, the default).
    fn with_model_steps_within(
        plant: crate::pendulum::Physical,
        first: Option<f64>,
    ) -> Arc<Pendulum> {
        let config = PendulumConfig {
            samples: 120,
            kernels: 10,
            plant,
            ilc_model_steps: 4,
            ilc_model_radius: first,
            ..PendulumConfig::default()
        };
        Arc::new(Pendulum::new(config.check().unwrap()).unwrap())
    }

    /// Runs `trials` directed trials of a fresh explorer on `task`.
    fn directed_run(task: &Arc<Pendulum>, trials: u64) -> History {
        let mut explorer = TrustIlc::new(task.clone(), 1.0);
        let mut history = History::new();
        for i in 0..trials {
            let theta = propose(&mut explorer, task, &history);
            history.push(trial(task, i, &theta));
        }
        history
    }

    #[test]
    fn model_steps_lower_the_cost_faster_than_one_step_a_trial_on_the_nominal_plant() {
        let best = |task: &Arc<Pendulum>| {
            let history = directed_run(task, 6);
            let costs = history.totals();
            costs.iter().copied().fold(f64::INFINITY, f64::min) / costs[0]
        };
        let stepped = best(&with_model_steps(crate::pendulum::Physical::default()));
        let single = best(&small());
        assert!(stepped < single, "{stepped} against {single}");
        assert!(stepped < 0.3, "{stepped}");
    }

    #[test]
    fn model_steps_stay_in_the_trials_region_and_replay_from_the_history() {
        // A plant 20 % off the model: the corrected model, not the plant, plans the steps.
        let plant = crate::pendulum::Physical::default().scaled([1.2, 0.8, 1.2, 0.8, 1.2]);
        let radius = 0.05;
        let task = with_model_steps_within(plant, Some(radius));
        let history = directed_run(&task, 4);
        let first = &history.trials()[1].theta - &history.trials()[0].theta;
        assert!(first.norm() <= radius * (1.0 + 1e-6), "{}", first.norm());
        assert!(first.norm() > 0.0);
        // Unbounded, the same first step goes further.
        let free = directed_run(&with_model_steps(plant), 2);
        let unbounded = &free.trials()[1].theta - &free.trials()[0].theta;
        assert!(unbounded.norm() > radius * 1.1, "{}", unbounded.norm());
        // A learner rebuilt from the stored history, on a task whose step cache is empty,
        // proposes the same θ as one that shared the cache.
        let fresh = with_model_steps_within(plant, Some(radius));
        let mut rebuilt = TrustIlc::new(fresh.clone(), 1.0);
        let mut warm = TrustIlc::new(task.clone(), 1.0);
        let a = propose(&mut rebuilt, &fresh, &history);
        let b = propose(&mut warm, &task, &history);
        assert_eq!(a, b);
    }

    #[test]
    fn unbounded_model_steps_are_bounded_after_a_failed_trial() {
        let task = with_model_steps(crate::pendulum::Physical::default());
        let mut explorer = TrustIlc::new(task.clone(), 1.0);
        let mut history = History::new();
        let theta_1 = task.theta_1().clone();
        history.push(trial(&task, 0, &theta_1));
        let length = (&propose(&mut explorer, &task, &history) - &theta_1).norm();
        assert!(length > 0.0);
        // A trial worse than θ₁ in its place: the next step is from θ₁, within a quarter
        // of the first one's length.
        let bad = &theta_1 + Params::from_fn(20, |i, _| (i as f64).sin());
        history.push(trial(&task, 1, &bad));
        assert!(history.trials()[1].total > history.trials()[0].total);
        let shrunk = (&propose(&mut explorer, &task, &history) - &theta_1).norm();
        assert!(
            shrunk <= 0.25 * length * (1.0 + 1e-6),
            "{shrunk} vs {length}"
        );
        assert!(shrunk > 0.0);
    }

    #[test]
    fn the_corrected_model_reproduces_the_measured_error_at_the_base() {
        let plant = crate::pendulum::Physical::default().scaled([0.8; 5]);
        let task = with_model_steps(plant);
        let theta = task.theta_1().clone();
        let measured = trial(&task, 0, &theta);
        let error = signal_values(&measured, direx_core::signal::ILC_ERROR).unwrap();
        let model = Scp::new(&task.model_dynamics, task.config().model.l);
        let at_base = task.modelled_error(&model, &theta).unwrap();
        assert!(
            (&error - &at_base).norm() > 1e-3,
            "the plant differs from the model"
        );
        let bias = &error - &at_base;
        let corrected = Scp {
            bias: Some(&bias),
            ..model
        };
        let again = task.modelled_error(&corrected, &theta).unwrap();
        assert!((again - &error).norm() <= 1e-12 * error.norm());
        // With the exact slope term the corrected error's derivative at θ_b is −J_b, the
        // Jacobian along the measured states (central differences, x-rows then y-rows).
        let m = task.slope_correction(&measured, ModelSlope::Exact).unwrap();
        let tilted = Scp {
            tilt: Some((&m, &theta)),
            ..corrected
        };
        let (wrist, bob, command) = (
            signal_values(&measured, crate::pendulum::WRIST).unwrap(),
            signal_values(&measured, crate::pendulum::BOB).unwrap(),
            signal_values(&measured, crate::pendulum::COMMAND).unwrap(),
        );
        let jb = task.tv_jacobian(&wrist, &bob, &command, true).unwrap();
        let d = Params::from_fn(theta.len(), |i, _| ((3 * i + 1) as f64).cos());
        let h = 1e-6;
        let plus = task.modelled_error(&tilted, &(&theta + &d * h)).unwrap();
        let minus = task.modelled_error(&tilted, &(&theta - &d * h)).unwrap();
        let slope = (plus - minus) / (2.0 * h);
        let want = -(&jb * &d);
        let n = slope.nrows();
        let got = nalgebra::DVector::from_fn(2 * n, |r, _| slope[(r % n, r / n)]);
        assert!(
            (&got - &want).norm() <= 1e-5 * want.norm(),
            "{} vs {}",
            (&got - &want).norm(),
            want.norm()
        );
        // Without it the slope is the model's own, which differs on this plant.
        let plain = task.modelled_error(&corrected, &(&theta + &d * h)).unwrap();
        let plain_minus = task.modelled_error(&corrected, &(&theta - &d * h)).unwrap();
        let own = (plain - plain_minus) / (2.0 * h);
        let own = nalgebra::DVector::from_fn(2 * n, |r, _| own[(r % n, r / n)]);
        assert!((&own - &want).norm() > 1e-2 * want.norm());
    }

    #[test]
    fn the_estimated_slope_term_is_zero_on_the_model_and_cancels_the_estimators_error() {
        let nominal = with_model_steps(crate::pendulum::Physical::default());
        let plant = crate::pendulum::Physical::default().scaled([1.2, 0.8, 1.2, 0.8, 1.2]);
        let off = with_model_steps(plant);
        let theta = nominal.theta_1().clone();
        let at = |task: &Arc<Pendulum>, slope| {
            task.slope_correction(&trial(task, 0, &theta), slope)
                .unwrap()
        };
        // On a plant equal to the model the measured paths are the model's: no correction,
        // where the exact term keeps the state estimator's error.
        assert_eq!(at(&nominal, ModelSlope::Estimated).amax(), 0.0);
        let estimator_error = at(&nominal, ModelSlope::Exact);
        assert!(estimator_error.amax() > 1e-6, "{}", estimator_error.amax());
        // On another plant the two terms differ by that same error (it depends on the
        // command and the model alone), and the estimated term is not zero.
        let (exact, estimated) = (at(&off, ModelSlope::Exact), at(&off, ModelSlope::Estimated));
        assert!(
            estimated.amax() > 1e-3 * exact.amax(),
            "{}",
            estimated.amax()
        );
        let gap = (exact - &estimated - &estimator_error).amax();
        assert!(gap <= 1e-12 * estimator_error.amax().max(1.0), "{gap}");
    }
}
