//! The cup task's directed explorers beside the paper's speed ILC: one that scales the
//! whole profile by the measured peak wall elevation, and one that corrects the measured
//! elevation with a nominal model's sensitivity (the default).

use super::{Cup, CupTrustRule, LEVEL};
use direx_core::{
    Exploration, ExploreContext, Explored, Explorer, History, IlcModel, Params, Signal, StreamRng,
    Trial,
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
/// (m = `ilc_margin`, ρ = ‖g‖/τ so that the unconstrained step has the trust length τ)
/// with clarabel ([`direx_policies::quadratic_program`]). When no step meets
/// every window (a window already above the target that the speed weights can hardly
/// lower), the step that minimises the objective plus a large multiple of the windows'
/// violations, each measured as a distance in weight space, is taken instead: an exact ℓ₁
/// penalty, which is the QP's solution whenever the QP is feasible. The step is then limited
/// to length τ, scaled by the learner's η, and halved up to six times until the
/// nominal model predicts a shorter motion without a window above the target (or above the
/// trial's own worst, when that was higher already): v_{j+1} = v_j + η 2⁻ᵏ Δv. It is ILC in the paper's sense — each trial's measured error drives
/// the next — with the model supplying only the direction, as the nominal plant model does
/// for the pendulum.
///
/// Where the step starts and τ come from `ilc_trust_rule` ([`ModelIlc::base`]): by default
/// from the best directed trial, τ growing after trials that lower the best cost and
/// shrinking after those that do not (a trust region on the measured trials); with
/// [`CupTrustRule::Fixed`] from the last trial with τ = `ilc_trust`.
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

    /// The trial the next step starts from and its trust length, replayed from the
    /// directed trials of `history` (so a session rebuilt from its store proposes the same):
    /// with [`CupTrustRule::Adaptive`] the best directed trial, the trust length grown after
    /// each trial that lowered the best cost and shrunk after each that did not; with
    /// [`CupTrustRule::Fixed`] the last trial and `ilc_trust`. `None` before any trial.
    pub fn base<'h>(&self, history: &'h History) -> Option<(&'h Trial, f64)> {
        let c = self.cup.config();
        if c.ilc_trust_rule == CupTrustRule::Fixed {
            return history.last().map(|t| (t, c.ilc_trust));
        }
        let mut directed = history
            .trials()
            .iter()
            .filter(|t| t.exploration == Exploration::Directed);
        let mut best = directed.next()?;
        let mut trust = c.ilc_trust;
        for t in directed {
            if t.total < best.total {
                best = t;
                trust = (trust * c.ilc_trust_growth).min(c.ilc_trust_max);
            } else {
                trust /= c.ilc_trust_growth;
            }
        }
        Some((best, trust))
    }

    /// θ_{j+1} from trial `last` with trust length `trust`.
    pub fn step(&self, last: &direx_core::Trial, trust: f64) -> direx_core::Result<Params> {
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
        let h = 1e-3;
        let model = |t: &Params| -> direx_core::Result<(Vec<f64>, f64)> {
            let plan = policy.rollout(t)?;
            let duration = policy.duration(&plan).unwrap_or(f64::INFINITY);
            Ok((self.cup.model_window_levels(&plan), duration))
        };
        let Sensitivities {
            j,
            g,
            base,
            duration: t0,
        } = sensitivities(&self.cup, theta, h, measured.len(), model)?;
        let rows = j.nrows();
        // A long trust length makes the QP's quadratic term small against its constraints;
        // where the solver cannot reach its tolerances there, a shorter one is solved.
        let mut trust = trust;
        let mut delta = loop {
            let rho = g.norm().max(1e-9) / trust;
            match trust_qp(&j, &g, rho, &measured, c.ilc_margin) {
                Ok(d) => break DVector::from_vec(d),
                Err(_) if trust > c.ilc_trust => trust = (trust / 4.0).max(c.ilc_trust),
                Err(e) => return Err(e),
            }
        };
        let norm = delta.norm();
        if norm > trust {
            delta *= trust / norm;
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

/// Window levels and the duration at θ, and their forward-difference sensitivities.
pub(super) struct Sensitivities {
    /// ∂(window peak / ring)/∂θ, windows × θ's length.
    pub(super) j: DMatrix<f64>,
    /// The duration cost's gradient, duration_weight × ∂duration/∂θ.
    pub(super) g: DVector<f64>,
    /// The window peaks at θ, m.
    pub(super) base: Vec<f64>,
    /// The duration at θ, s.
    pub(super) duration: f64,
}

/// [`Sensitivities`] of `probe` (window peaks in m and the duration in s of a θ) by forward
/// differences of step `h`; J has as many rows as the fewest windows any probe had, and at
/// most `cap`.
pub(super) fn sensitivities(
    cup: &Cup,
    theta: &Params,
    h: f64,
    cap: usize,
    probe: impl Fn(&Params) -> direx_core::Result<(Vec<f64>, f64)>,
) -> direx_core::Result<Sensitivities> {
    let c = cup.config();
    let m = theta.len();
    let (base, duration) = probe(theta)?;
    let mut columns = Vec::with_capacity(m);
    let mut g = DVector::zeros(m);
    for i in 0..m {
        let mut t = theta.clone();
        t[i] += h;
        let (levels, d) = probe(&t)?;
        g[i] = c.duration_weight * (d - duration) / h;
        columns.push(levels);
    }
    let rows = columns
        .iter()
        .map(Vec::len)
        .chain([base.len(), cap])
        .min()
        .unwrap_or(0);
    let j = DMatrix::from_fn(rows, m, |n, i| (columns[i][n] - base[n]) / (h * c.ring));
    Ok(Sensitivities {
        j,
        g,
        base,
        duration,
    })
}

/// The step Δ of [`ModelIlc`]: min gᵀΔ + ½ρ‖Δ‖² subject to measured_n + J_n Δ ≤ margin,
/// with an elastic slack s_n ≥ 0 per window so that the problem always has a solution:
///
/// ```text
/// min  gᵀΔ + ½ρ‖Δ‖² + μ Σ s_n   subject to   (J_n Δ − (margin − measured_n)) / ‖J_n‖ ≤ s_n
/// ```
///
/// Rows are divided by ‖J_n‖, so s_n is a distance in weight space, and a binding window's
/// multiplier is of the size of ‖ρΔ + g‖: about ‖g‖ for a step within a few trust lengths
/// (‖g‖/ρ). The penalty is exact — Δ is the hard QP's solution — whenever every multiplier
/// is below μ = 10⁴‖g‖, i.e. unless the QP's solution lies thousands of trust lengths away
/// (the step is cut to one trust length afterwards in any case). The solver sees the
/// objective divided by ‖g‖, so its tolerances are relative to the gradient's size. Windows whose row is zero
/// (levels no speed weight moves) constrain nothing and are left out.
pub(super) fn trust_qp(
    j: &DMatrix<f64>,
    g: &DVector<f64>,
    rho: f64,
    measured: &[f64],
    margin: f64,
) -> direx_core::Result<Vec<f64>> {
    let m = g.len();
    let rows: Vec<(usize, f64)> = (0..j.nrows())
        .map(|n| (n, j.row(n).norm()))
        .filter(|&(_, norm)| norm > 0.0)
        .collect();
    let k = rows.len();
    let vars = m + k;
    // The objective divided by ‖g‖ (the minimiser is the same), so that the solver's
    // tolerances mean the same for a gradient of any size; μ is then 10⁴.
    let unit = g.norm().max(1e-9);
    let mut p = vec![0.0; vars * vars];
    for i in 0..m {
        p[i * vars + i] = rho / unit;
    }
    let mut q = vec![1e4; vars];
    for i in 0..m {
        q[i] = g[i] / unit;
    }
    let mut inequalities = Vec::with_capacity(2 * k);
    for (slot, &(n, norm)) in rows.iter().enumerate() {
        let mut a = vec![0.0; vars];
        for i in 0..m {
            a[i] = j[(n, i)] / norm;
        }
        a[m + slot] = -1.0;
        inequalities.push((a, (margin - measured[n]) / norm));
        let mut nonneg = vec![0.0; vars];
        nonneg[m + slot] = -1.0;
        inequalities.push((nonneg, 0.0));
    }
    let x = direx_policies::quadratic_program(&p, &q, &[], &inequalities)
        .map_err(|e| direx_core::Error::component(direx_core::Component::Explorer, e))?;
    Ok(x[..m].to_vec())
}

impl Explorer for ModelIlc {
    fn propose(
        &mut self,
        ctx: &ExploreContext<'_>,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Explored> {
        let theta = match self.base(ctx.history) {
            None => ctx.theta.clone(),
            Some((from, trust)) => self.step(from, trust)?,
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

/// The random phase's draws screened by the nominal model: a draw θ around the centre θ_c
/// (the policy) whose model-predicted peak elevation is above `screen` × the ring
/// height (or above the centre's own prediction, when that is higher already) is moved
/// halfway back to θ_c, up to six times, and θ_c + 2⁻⁶(θ − θ_c) is executed when none passes.
/// A draw the model predicts to spill is thus not executed as drawn; the noise is not
/// Gaussian any more, which PI² and the other reward-weighted updates do not need (they
/// weigh the executed θ − θ_c). Each proposal takes one draw from `rng`, so the streams are
/// those of the unscreened explorer.
pub struct Screened {
    inner: Box<dyn Explorer>,
    cup: Arc<Cup>,
    screen: f64,
}

impl Screened {
    /// `inner`'s draws, screened by `cup`'s nominal model at `screen` × the ring height.
    pub fn new(inner: Box<dyn Explorer>, cup: Arc<Cup>, screen: f64) -> Self {
        Self { inner, cup, screen }
    }

    /// The model's highest window peak of θ, as a fraction of the ring height.
    fn predicted_peak(&self, theta: &Params) -> direx_core::Result<f64> {
        let plan = self.cup.policy().rollout(theta)?;
        Ok(self
            .cup
            .model_window_levels(&plan)
            .into_iter()
            .fold(0.0, f64::max)
            / self.cup.config().ring)
    }
}

impl Explorer for Screened {
    fn propose(
        &mut self,
        ctx: &ExploreContext<'_>,
        rng: &mut StreamRng,
    ) -> direx_core::Result<Explored> {
        let drawn = self.inner.propose(ctx, rng)?;
        let centre = ctx.theta;
        let limit = self.screen.max(self.predicted_peak(centre)?);
        let mut theta = drawn.theta;
        for _ in 0..6 {
            if self.predicted_peak(&theta)? <= limit {
                break;
            }
            theta = centre + (&theta - centre) * 0.5;
        }
        Ok(Explored {
            theta,
            kind: drawn.kind,
        })
    }

    fn directs(&self) -> bool {
        self.inner.directs()
    }

    fn observe(&mut self, trial: &Trial, history: &History) -> direx_core::Result<()> {
        self.inner.observe(trial, history)
    }

    fn save_state(&self) -> serde_json::Value {
        self.inner.save_state()
    }

    fn restore_state(&mut self, state: &serde_json::Value) -> direx_core::Result<()> {
        self.inner.restore_state(state)
    }
}

#[cfg(test)]
mod tests {
    use super::trust_qp;
    use nalgebra::{DMatrix, DVector};

    /// The QP's solution by enumeration: for every set S of at most m binding windows, the
    /// stationary point of the objective on {J_S Δ = b_S} (a KKT system), kept when it
    /// meets every window and its multipliers are ≥ 0; the convex QP's solution is such a
    /// point (with S its binding windows), and the lowest objective among them.
    fn enumerated(j: &DMatrix<f64>, g: &DVector<f64>, rho: f64, b: &DVector<f64>) -> DVector<f64> {
        let (k, m) = j.shape();
        let objective = |d: &DVector<f64>| g.dot(d) + 0.5 * rho * d.norm_squared();
        let mut found: Option<DVector<f64>> = None;
        for mask in 0..1usize << k {
            let set: Vec<usize> = (0..k).filter(|n| mask >> n & 1 == 1).collect();
            let s = set.len();
            if s > m {
                continue;
            }
            let mut kkt = DMatrix::zeros(m + s, m + s);
            let mut rhs = DVector::zeros(m + s);
            for i in 0..m {
                kkt[(i, i)] = rho;
                rhs[i] = -g[i];
            }
            for (r, &n) in set.iter().enumerate() {
                for i in 0..m {
                    kkt[(m + r, i)] = j[(n, i)];
                    kkt[(i, m + r)] = j[(n, i)];
                }
                rhs[m + r] = b[n];
            }
            let Some(x) = kkt.clone().lu().solve(&rhs) else {
                continue;
            };
            let d = x.rows(0, m).into_owned();
            let feasible = (0..k).all(|n| (j.row(n) * &d)[0] <= b[n] + 1e-9);
            let dual = (0..s).all(|r| x[m + r] >= -1e-9);
            let solved = (&kkt * &x - &rhs).norm() <= 1e-9;
            if feasible
                && dual
                && solved
                && found.as_ref().is_none_or(|f| objective(&d) < objective(f))
            {
                found = Some(d);
            }
        }
        found.expect("a feasible QP has a KKT point")
    }

    /// Deterministic pseudo-random entries in [−1, 1].
    fn w(i: usize) -> f64 {
        (i as f64 * 12.9898).sin()
    }

    #[test]
    fn the_step_is_the_ring_constrained_qps_solution() {
        let (m, k) = (3, 5);
        let mut binding = 0;
        for case in 0..40 {
            let j = DMatrix::from_fn(k, m, |n, i| w(case * 97 + n * m + i + 1));
            let g = DVector::from_fn(m, |i, _| w(case * 31 + i + 500));
            let rho = 0.5 + 0.1 * case as f64;
            let measured: Vec<f64> = (0..k).map(|n| 0.5 + 0.45 * w(case * 7 + n + 900)).collect();
            let margin = 0.95;
            let b = DVector::from_fn(k, |n, _| margin - measured[n]);
            let expected = enumerated(&j, &g, rho, &b);
            // The solution does not change when g and ρ are scaled together: the penalty
            // must stay exact for a gradient of any size.
            for scale in [1e-6, 1.0, 1e6] {
                let got = trust_qp(&j, &(&g * scale), rho * scale, &measured, margin).unwrap();
                for i in 0..m {
                    assert!(
                        (got[i] - expected[i]).abs() <= 1e-6,
                        "case {case}, scale {scale}, weight {i}: {} vs {}",
                        got[i],
                        expected[i]
                    );
                }
            }
            let free = -&g / rho;
            if (0..k).any(|n| (j.row(n) * &free)[0] > b[n]) {
                binding += 1;
            }
        }
        assert!(binding >= 10, "the ring constrains {binding} of 40 cases");
    }

    #[test]
    fn contradicting_windows_and_windows_no_weight_moves_still_give_a_step() {
        // Two windows above the target with opposite rows: no step meets both. A third row
        // of zeros (a window the weights do not move) constrains nothing.
        let j = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, -1.0, 0.0, 0.0, 0.0]);
        let g = DVector::from_vec(vec![0.0, -1.0]);
        let measured = [1.2, 1.2, 5.0];
        let got = trust_qp(&j, &g, 1.0, &measured, 0.95).unwrap();
        // Along the contradicting axis any |Δ₀| ≤ 0.25 violates the two windows by the
        // same total; the objective then picks Δ₀ = 0, and Δ₁ = −g₁/ρ is free.
        assert!(got[0].abs() <= 1e-6, "{got:?}");
        assert!((got[1] - 1.0).abs() <= 1e-6, "{got:?}");
    }
}
