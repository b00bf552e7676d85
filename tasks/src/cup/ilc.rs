//! The cup task's directed explorers beside the paper's speed ILC: one that scales the
//! whole profile by the measured peak wall elevation, and one that corrects the measured
//! elevation with a nominal model's sensitivity (the default).

use super::{Cup, LEVEL};
use direx_core::{
    Exploration, ExploreContext, Explored, Explorer, IlcModel, Params, Signal, StreamRng,
};
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

/// Eq. (17) on ln ν with one error for the whole trial, the log-ratio of the target
/// elevation to the highest one measured:
///
/// ```text
/// e               = ln(m · ring / max_n η_n)
/// ln ν_{j+1}(x_n) = κ ln ν_j(x_n) + η e   (the step clipped to ±ln r, ν ≤ ν_cap)   (17)
/// ```
///
/// η_n is the peak wall elevation of each 10 ms window of trial j (signal [`LEVEL`]), m =
/// `ilc_margin`, r = `ilc_step_limit`, ν_cap = `ilc_nu_cap`. The liquid's tilt follows the
/// cup's acceleration nearly quasi-statically, and the acceleration grows as ν² when the
/// motion is sped up as a whole, so η = ½ lands the peak near the target in one step. It
/// finds the best uniformly faster motion in a few trials, but it cannot reshape the
/// profile: rules that correct each phase by its own window's elevation were tried and
/// diverge, because the elevation at a phase is set by the accelerations of the whole
/// preceding slosh period, not by that phase's speed.
#[derive(Debug, Clone)]
pub struct LevelIlc {
    cup: Arc<Cup>,
    kappa: f64,
    eta: f64,
}

impl LevelIlc {
    /// The explorer for the cup task with gains κ (on ln ν) and η.
    pub fn new(cup: Arc<Cup>, kappa: f64, eta: f64) -> Self {
        Self { cup, kappa, eta }
    }

    /// ν_{j+1} at the windows' phases of trial `last`.
    pub fn corrected(&self, last: &direx_core::Trial) -> direx_core::Result<Signal> {
        let c = self.cup.config();
        let level = last.signal(LEVEL).ok_or(direx_core::Error::MissingSignal {
            name: LEVEL,
            id: last.id,
        })?;
        let nu = self.cup.control(last)?;
        let target = c.ilc_margin * c.ring;
        let limit = c.ilc_step_limit.ln();
        let peak = level.values.iter().copied().fold(0.0, f64::max);
        let e = (target / peak.max(target * 1e-6)).ln();
        let step = (self.eta * e).clamp(-limit, limit);
        let next = nu
            .values
            .map(|nu_j| (self.kappa * nu_j.ln() + step).exp().min(c.ilc_nu_cap));
        Ok(Signal::new(nu.stamps.clone(), next))
    }
}

impl Explorer for LevelIlc {
    fn propose(
        &mut self,
        ctx: &ExploreContext<'_>,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Explored> {
        let theta: Params = match ctx.history.last() {
            None => ctx.theta.clone(),
            Some(last) => self.cup.to_params(&self.corrected(last)?, last)?,
        };
        Ok(Explored {
            theta,
            kind: Exploration::Directed,
        })
    }

    fn directs(&self) -> bool {
        true
    }
}

/// Model-based speed ILC: the measured elevation of trial j corrected by the nominal
/// model's sensitivity, the analogue for the speed profile of norm-optimal ILC.
///
/// From trial j with speed weights v_j and measured peak elevation η_n per cost window
/// (signal [`LEVEL`], as a fraction of the ring height), the nominal model (the policy,
/// exact, and the slosh mode with the `model` liquid's parameters) gives by finite
/// differences the Jacobian J = ∂η_n/∂v and the gradient g = ∂C_T/∂v of the terminal
/// (duration) cost. The step Δv solves
///
/// ```text
/// min  gᵀΔv + ½ ρ‖Δv‖²   subject to   η_n + J_n Δv ≤ m   for every window n
/// ```
///
/// (m = `ilc_margin`, ρ = ‖g‖/`ilc_trust` so that the unconstrained step has length
/// `ilc_trust`), by a quadratic penalty on the violated constraints with an active-set
/// iteration; the step is then limited to length `ilc_trust` and scaled by the learner's η:
/// v_{j+1} = v_j + η Δv. It is ILC in the paper's sense — each trial's measured error drives
/// the next — with the model supplying only the direction, as the nominal plant model does
/// for the pendulum.
#[derive(Debug, Clone)]
pub struct ModelIlc {
    cup: Arc<Cup>,
    eta: f64,
}

impl ModelIlc {
    /// The explorer for the cup task with step gain η.
    pub fn new(cup: Arc<Cup>, eta: f64) -> Self {
        Self { cup, eta }
    }

    /// θ_{j+1} from trial `last`.
    pub fn step(&self, last: &direx_core::Trial) -> direx_core::Result<Params> {
        let c = self.cup.config();
        let policy = self.cup.policy();
        let measured: Vec<f64> = last
            .signal(LEVEL)
            .ok_or(direx_core::Error::MissingSignal {
                name: LEVEL,
                id: last.id,
            })?
            .values
            .iter()
            .map(|l| l / c.ring)
            .collect();
        let theta = &last.theta;
        let m = theta.len();
        let h = 1e-3;
        let model = |t: &Params| -> direx_core::Result<(Vec<f64>, f64)> {
            let plan = policy.rollout(t)?;
            let duration = policy.duration(&plan).unwrap_or(f64::INFINITY);
            Ok((self.cup.model_window_levels(&plan), duration))
        };
        let (base, t0) = model(theta)?;
        let mut columns = Vec::with_capacity(m);
        let mut g = DVector::zeros(m);
        for i in 0..m {
            let mut t = theta.clone();
            t[i] += h;
            let (levels, duration) = model(&t)?;
            g[i] = c.duration_weight * (duration - t0) / h;
            columns.push(levels);
        }
        let rows = columns
            .iter()
            .map(Vec::len)
            .chain([base.len(), measured.len()])
            .min()
            .unwrap_or(0);
        let j = DMatrix::from_fn(rows, m, |n, i| (columns[i][n] - base[n]) / (h * c.ring));
        let rho = g.norm().max(1e-9) / c.ilc_trust;
        let mu = 1e6;
        // The windows whose linearised elevation exceeds the target after the step d.
        let violated = |d: &DVector<f64>| -> Vec<usize> {
            let predicted = &j * d;
            (0..rows)
                .filter(|&n| measured[n] + predicted[n] - c.ilc_margin > 0.0)
                .collect()
        };
        let mut delta = DVector::zeros(m);
        let mut active = violated(&delta);
        for _ in 0..50 {
            let mut hess = DMatrix::<f64>::identity(m, m) * rho;
            let mut rhs = -&g;
            for &n in &active {
                let jn = j.row(n).transpose();
                hess.ger(mu, &jn, &jn, 1.0);
                rhs.axpy(-mu * (measured[n] - c.ilc_margin), &jn, 1.0);
            }
            let Some(next) = hess.cholesky().map(|ch| ch.solve(&rhs)) else {
                break;
            };
            let now = violated(&next);
            delta = next;
            if now == active {
                break;
            }
            active = now;
        }
        let norm = delta.norm();
        if norm > c.ilc_trust {
            delta *= c.ilc_trust / norm;
        }
        delta *= self.eta;
        // Backtrack on the nonlinear model: the measured levels plus the model's change
        // must stay under the target, and the duration must fall.
        let worst = |levels: &[f64]| {
            (0..rows.min(levels.len()))
                .map(|n| measured[n] + (levels[n] - base[n]) / c.ring)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let now = worst(&base);
        for _ in 0..6 {
            let candidate = theta + &delta;
            let (levels, duration) = model(&candidate)?;
            let peak = worst(&levels);
            if duration < t0 && (peak <= c.ilc_margin.max(now)) {
                return Ok(candidate);
            }
            delta *= 0.5;
        }
        Ok(theta + delta)
    }
}

impl Explorer for ModelIlc {
    fn propose(
        &mut self,
        ctx: &ExploreContext<'_>,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Explored> {
        let theta = match ctx.history.last() {
            None => ctx.theta.clone(),
            Some(last) => self.step(last)?,
        };
        Ok(Explored {
            theta,
            kind: Exploration::Directed,
        })
    }

    fn directs(&self) -> bool {
        true
    }
}
