//! The roles a learner is assembled from: [`Policy`], [`Task`], [`Explorer`], [`Updater`].
//!
//! Each is a small object-safe trait, so a learner holds `dyn` parts and public signatures
//! carry no generic parameters. Parts that keep state across iterations expose it as JSON
//! through `save_state` / `restore_state`, so a whole learner can be saved and restored
//! (see [`Learner::snapshot`](crate::Learner::snapshot)).

use crate::history::History;
use crate::seed::StreamRng;
use crate::trial::{Exploration, Outcome, Plan, Signal, Trial, signal};
use crate::{Error, Params, Result};
use nalgebra::DMatrix;

/// Parameters θ ↔ what is executed.
pub trait Policy: Send + Sync {
    /// Length of θ.
    fn n_params(&self) -> usize;

    /// Renders θ as a plan (e.g. integrates a DMP, eqs. 2–6 or 9–11).
    fn plan(&self, theta: &Params) -> Result<Plan>;

    /// Renders θ into `out`, the same plan as [`plan`](Self::plan), reusing `out`'s storage
    /// where the policy can: a control loop or a learner's inner loop that keeps one plan
    /// allocates nothing per rollout (and does not fault fresh pages in). After an error,
    /// `out` holds no samples. The default calls [`plan`](Self::plan).
    fn plan_into(&self, theta: &Params, out: &mut Plan) -> Result<()> {
        match self.plan(theta) {
            Ok(plan) => {
                *out = plan;
                Ok(())
            }
            Err(e) => {
                *out = Plan::empty();
                Err(e)
            }
        }
    }

    /// The basis of a linear-in-parameters policy, which PI²-type updaters need for the
    /// projection M and the time averaging; `None` for other policies.
    fn basis(&self) -> Option<&dyn LinearBasis> {
        None
    }
}

/// The activations of a linear-in-parameters policy.
///
/// θ is `blocks()` blocks (one per DOF, DOF-major) of `per_block()` weights each, and all
/// blocks share one activation vector g(x) at phase x. For the paper's DMP (eq. 4)
/// g_i(x) = Ψ_i(x) x / Σ_j Ψ_j(x); for the speed profile (eq. 14) g_j(x) = Ψ_j(x) / Σ Ψ(x).
pub trait LinearBasis: Send + Sync {
    /// Number of blocks (degrees of freedom sharing the basis).
    fn blocks(&self) -> usize;

    /// Weights per block (kernels).
    fn per_block(&self) -> usize;

    /// Writes g(x) into `out` (length `per_block()`), without allocating.
    fn activations_into(&self, phase: f64, out: &mut [f64]);

    /// g(x_n) for every phase of `grid` into `out`, row-major `grid.len()` × `per_block()`:
    /// what a per-step update (PI²) needs for a whole trial. The default calls
    /// [`activations_into`](Self::activations_into) per phase; a policy that caches its
    /// activations along its own plans may copy them instead, with the same values.
    fn activations_grid_into(&self, grid: &[f64], out: &mut [f64]) {
        let k = self.per_block();
        for (x, o) in grid.iter().zip(out.chunks_exact_mut(k.max(1))) {
            self.activations_into(*x, o);
        }
    }

    /// g(x) as a new vector.
    fn activations(&self, phase: f64) -> Params {
        let mut g = Params::zeros(self.per_block());
        self.activations_into(phase, g.as_mut_slice());
        g
    }
}

/// Runs a plan and reports what happened: the simulated counterpart of a robot.
pub trait Task: Send + Sync {
    /// Executes `plan` (rendered from `theta`) and returns the per-step costs, terminal cost,
    /// phase stamps and measured signals. `rng` is this trial's own task stream, for tasks
    /// with noise; deterministic tasks ignore it.
    fn run(&self, plan: &Plan, theta: &Params, rng: &mut StreamRng) -> Result<Outcome>;
}

/// What ILC needs from a task that supports it: the signed error e, the signal u that ILC
/// corrects, and the map from a corrected u back to θ (eq. 15 and Section 3).
///
/// By default e and u are read from the trial's signals [`signal::ILC_ERROR`] and
/// [`signal::ILC_CONTROL`], which a simulated task fills in and a robot driver measures.
pub trait IlcModel: Send + Sync {
    /// The signed error e(k, j) of trial j.
    fn error(&self, trial: &Trial) -> Result<Signal> {
        named_signal(trial, signal::ILC_ERROR)
    }

    /// The signal u(k, j) of trial j that ILC corrects.
    fn control(&self, trial: &Trial) -> Result<Signal> {
        named_signal(trial, signal::ILC_CONTROL)
    }

    /// θ whose execution reproduces the corrected signal `u` (e.g. inverse kinematics, then
    /// the policy's least-squares fit, eq. 8), starting from `trial`.
    fn to_params(&self, u: &Signal, trial: &Trial) -> Result<Params>;

    /// The prediction shift (e(k + shift) in eq. 15) that `to_params` is written for, when
    /// it needs a particular one; `None` (the default) when any shift will do. A model that
    /// predicts the plant's response itself wants 0. The trajectory ILC explorer
    /// (`direx_explorers::Ilc`) rejects a configuration whose shift differs; the
    /// phase-domain speed ILC has no sample shift and does not ask.
    fn required_shift(&self) -> Option<usize> {
        None
    }

    /// The path r the error is measured against (e = r − y, y the measured output), when
    /// the error is a tracking error of the signal u itself, as on a robot following its
    /// plan; `None` (the default) otherwise. With it the trajectory ILC can estimate the
    /// plant's delay from how y followed u (an automatic lead).
    fn reference(&self) -> Option<Signal> {
        None
    }
}

fn named_signal(trial: &Trial, name: &'static str) -> Result<Signal> {
    trial
        .signal(name)
        .cloned()
        .ok_or(Error::MissingSignal { name, id: trial.id })
}

/// What an explorer sees when it proposes the next θ.
#[derive(Clone, Copy)]
pub struct ExploreContext<'a> {
    /// θ_i, the current policy.
    pub theta: &'a Params,
    /// Every trial so far.
    pub history: &'a History,
    /// The policy, e.g. for its basis.
    pub policy: &'a dyn Policy,
    /// The iteration i being proposed for (1-based).
    pub iteration: usize,
    /// The trial slot within the iteration (0-based).
    pub slot: usize,
    /// A factor A of the exploration covariance Σ = A Aᵀ adapted by the updater, when it
    /// adapts one (see [`Updater::sampling_factor`]); random explorers should then sample
    /// ε = A z with z ~ N(0, I).
    pub sampling_factor: Option<&'a DMatrix<f64>>,
}

/// An explorer's proposal: θ and how it was produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Explored {
    /// The parameters to execute.
    pub theta: Params,
    /// How they were produced.
    pub kind: Exploration,
}

/// Proposes the next θ to try (Algorithm 1, "calculate exploration step").
pub trait Explorer: Send {
    /// Proposes θ for the trial at `ctx.iteration`, `ctx.slot`, drawing any randomness from
    /// `rng`, the stream derived for exactly that position.
    fn propose(&mut self, ctx: &ExploreContext<'_>, rng: &mut StreamRng) -> Result<Explored>;

    /// Whether the next iteration's proposal is directed (ILC): one deterministic step from
    /// the last trial, so the learner runs that iteration with one trial whatever batch the
    /// updater asks for (more would repeat the same θ). `false` (the default) for random
    /// explorers; a schedule answers for the explorer currently in force.
    fn directs(&self) -> bool {
        false
    }

    /// Sees each trial once it is recorded (e.g. a schedule watching the cost).
    fn observe(&mut self, _trial: &Trial, _history: &History) -> Result<()> {
        Ok(())
    }

    /// State that must survive a save/restore, as JSON (`Null` for stateless explorers).
    fn save_state(&self) -> serde_json::Value {
        serde_json::Value::Null
    }

    /// Restores what [`save_state`](Self::save_state) returned.
    fn restore_state(&mut self, _state: &serde_json::Value) -> Result<()> {
        Ok(())
    }
}

/// What an updater sees when it computes θ_{i+1}.
#[derive(Clone, Copy)]
pub struct UpdateContext<'a> {
    /// θ_i, the current policy.
    pub theta: &'a Params,
    /// Every trial so far, including the ones of this iteration.
    pub history: &'a History,
    /// The policy, e.g. for its basis activations.
    pub policy: &'a dyn Policy,
    /// N_b, how many of the best trials the update may use (Algorithm 1).
    pub n_best: usize,
    /// The iteration i just completed (1-based).
    pub iteration: usize,
}

/// Computes θ_{i+1} from the history (Algorithm 1, "update policy").
pub trait Updater: Send {
    /// Trials per iteration: 1 for Algorithm 1, K for batch PI², λ for CMA-ES. An iteration
    /// whose proposal is directed ([`Explorer::directs`]) has one trial whatever this says.
    fn batch(&self) -> usize {
        1
    }

    /// θ_{i+1}.
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<Params>;

    /// Whether the update reads every trial's cost per step at its phase stamp (PI²'s
    /// cost-to-go, eq. (5); per-step PoWER). Then [`Learner::tell`](crate::Learner::tell)
    /// refuses an outcome without a stamp per cost step, which would otherwise fail every
    /// later update that ranks the trial. The default, `false`, suits updaters that use
    /// only the total cost.
    fn needs_phase(&self) -> bool {
        false
    }

    /// The exploration covariance Σ this updater adapts (e.g. PI-BB's covariance
    /// adaptation, CMA-ES's σ²C); `None` (the default) leaves the explorer's own Σ in force.
    fn covariance(&self) -> Option<DMatrix<f64>> {
        None
    }

    /// A factor A with Σ = A Aᵀ that random explorers sample with (ε = A z), read by the
    /// learner when it is built and after every update. The default is the lower Cholesky
    /// factor of [`covariance`](Self::covariance); an updater that keeps a factor of its own
    /// (CMA-ES's σ B D) returns it and spares the explorer a factorisation per proposal.
    /// A covariance that is not square and positive definite is an error.
    fn sampling_factor(&self) -> Result<Option<DMatrix<f64>>> {
        let Some(sigma) = self.covariance() else {
            return Ok(None);
        };
        let n = sigma.nrows();
        if sigma.ncols() != n {
            return Err(Error::DimensionMismatch {
                what: "updater covariance (columns)",
                expected: n,
                found: sigma.ncols(),
            });
        }
        nalgebra::Cholesky::new(sigma)
            .map(|c| Some(c.l()))
            .ok_or(Error::InvalidSetting {
                name: "updater covariance",
                requirement: "symmetric positive definite",
                value: f64::NAN,
            })
    }

    /// State that must survive a save/restore, as JSON (`Null` for stateless updaters).
    fn save_state(&self) -> serde_json::Value {
        serde_json::Value::Null
    }

    /// Restores what [`save_state`](Self::save_state) returned.
    fn restore_state(&mut self, _state: &serde_json::Value) -> Result<()> {
        Ok(())
    }
}
