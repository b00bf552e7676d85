//! Directed exploration by iterative learning control: the trajectory form of eq. (15) and
//! the phase-domain speed-profile form of eqs. (16)–(18).

use crate::error::{ExplorerError, Result};
use direx_core::validate::{Check, Valid, non_negative, positive, require, unit_interval};
use direx_core::{
    Exploration, ExploreContext, Explored, Explorer, IlcModel, Signal, StreamRng, Trial, signal,
};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// What the prediction e(k + shift) uses when k + shift is past the last sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndRule {
    /// No error beyond the end: u(k) ← κ u(k) there.
    Zero,
    /// The last measured error stands in for the missing ones.
    Hold,
}

/// Configuration of [`Ilc`]; validated by [`IlcConfig::check`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IlcConfig {
    /// κ in (0, 1]: the forgetting factor (Q-filter) of eq. (15); 1 = none.
    pub kappa: f64,
    /// η, finite and non-zero: the learning gain L of eq. (15). For a plant with first
    /// Markov parameter CB, P-type ILC converges when |κ (1 − η CB)| < 1.
    pub eta: f64,
    /// The prediction shift in samples (e(k + shift, j) corrects u(k)); 1 in eq. (15).
    pub shift: usize,
    /// What to do past the end of the signal.
    pub end: EndRule,
    /// `Some(max)`: estimate the shift from the trials so far instead, as the plant's delay
    /// in samples (0 ..= max) between u and the measured output y = r − e, which needs the
    /// model's reference ([`IlcModel::reference`]); `shift` stands until a trial with the
    /// error signal exists. See [`estimate_lead`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub auto_lead: Option<usize>,
    /// `Some(f_c)`: a zero-phase low-pass Q-filter of cutoff f_c (Hz) on the correction
    /// η e(k + shift): a first-order filter run forwards, then backwards, at the signal's
    /// mean sample period ([`zero_phase_low_pass`]). The correction's content above f_c, where a lagging plant's phase makes the
    /// update grow instead of shrink, is left out. `None`: no filter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_cutoff: Option<f64>,
}

impl IlcConfig {
    /// κ, η with shift 1, [`EndRule::Zero`], no automatic lead and no Q-filter.
    pub fn new(kappa: f64, eta: f64) -> Self {
        Self {
            kappa,
            eta,
            shift: 1,
            end: EndRule::Zero,
            auto_lead: None,
            q_cutoff: None,
        }
    }

    /// Validates the gains (κ in (0, 1], η finite and non-zero); attach the task's ILC
    /// model with [`Ilc::new`].
    pub fn check(self) -> Result<Valid<Self>> {
        Check::check(self)
    }
}

impl Check for IlcConfig {
    type Error = ExplorerError;
    fn validate(&self) -> Result<()> {
        check_gains(self.kappa, self.eta)?;
        if let Some(f) = self.q_cutoff {
            positive("q_cutoff", f)?;
        }
        Ok(())
    }
}

fn check_gains(kappa: f64, eta: f64) -> Result<()> {
    unit_interval("kappa", kappa)?;
    require(
        "eta",
        "finite and non-zero",
        eta,
        eta.is_finite() && eta != 0.0,
    )?;
    Ok(())
}

/// ILC in the trajectory form of eq. (15): from the previous trial j,
/// u(k, j+1) = κ (u(k, j) + η e(k + shift, j)) on the signal the task's [`IlcModel`] names
/// (any dimension per sample), mapped back to θ by the model (e.g. IK, then the DMP fit).
///
/// The first proposal, with no trial to learn from, is θ_i itself.
pub struct Ilc {
    config: IlcConfig,
    model: Arc<dyn IlcModel>,
}

impl std::fmt::Debug for Ilc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ilc")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl Ilc {
    /// The explorer for checked gains and the task's ILC model. The prediction shift must
    /// be the one the model requires, if it requires one ([`IlcModel::required_shift`]).
    pub fn new(config: Valid<IlcConfig>, model: Arc<dyn IlcModel>) -> Result<Self> {
        let config = config.into_inner();
        if let Some(required) = model.required_shift()
            && (required != config.shift || config.auto_lead.is_some())
        {
            return Err(ExplorerError::ShiftMismatch {
                required,
                configured: config.shift,
            });
        }
        if config.auto_lead.is_some() && model.reference().is_none() {
            return Err(ExplorerError::SignalMismatch(
                "an automatic lead needs the path the error is measured against, and this task's ILC model has none".into(),
            ));
        }
        Ok(Self { config, model })
    }

    /// The prediction shift for the next proposal: the configured one, or with an automatic
    /// lead the delay [`estimate_lead`] finds over the trials of `history` that carry the
    /// error signal (the configured shift while none does).
    pub fn lead(&self, history: &direx_core::History) -> direx_core::Result<usize> {
        let (Some(max), Some(reference)) = (self.config.auto_lead, self.model.reference()) else {
            return Ok(self.config.shift);
        };
        let mut pairs = Vec::new();
        for trial in history.trials() {
            match (self.model.control(trial), self.model.error(trial)) {
                (Ok(u), Ok(e)) => pairs.push((u, e)),
                (_, Err(direx_core::Error::MissingSignal { .. })) => {}
                (Err(err), _) | (_, Err(err)) => return Err(err),
            }
        }
        Ok(estimate_lead(&reference, &pairs, max).unwrap_or(self.config.shift))
    }

    /// The corrected signal u(·, j+1) for trial j (eq. 15), with the configured shift.
    pub fn corrected(&self, last: &Trial) -> direx_core::Result<Signal> {
        self.corrected_with(last, self.config.shift)
    }

    /// The corrected signal u(·, j+1) for trial j (eq. 15) with prediction shift `shift`,
    /// the correction low-passed by the Q-filter when one is configured.
    pub fn corrected_with(&self, last: &Trial, shift: usize) -> direx_core::Result<Signal> {
        let e = self.model.error(last)?;
        let u = self.model.control(last)?;
        if e.len() != u.len() || e.dim() != u.dim() {
            return Err(ExplorerError::SignalMismatch(format!(
                "error is {}×{} but control is {}×{}",
                e.len(),
                e.dim(),
                u.len(),
                u.dim()
            ))
            .into());
        }
        let IlcConfig {
            kappa, eta, end, ..
        } = self.config;
        let n = u.len();
        let mut correction = DMatrix::from_fn(n, u.dim(), |k, c| {
            let predicted = match (k + shift < n, end) {
                (true, _) => e.values[(k + shift, c)],
                (false, EndRule::Hold) => e.values[(n - 1, c)],
                (false, EndRule::Zero) => 0.0,
            };
            eta * predicted
        });
        if let Some(cutoff) = self.config.q_cutoff
            && n > 1
        {
            let period = (u.stamps[n - 1] - u.stamps[0]) / (n - 1) as f64;
            zero_phase_low_pass(&mut correction, low_pass_alpha(period, cutoff));
        }
        let values = (&u.values + correction) * kappa;
        Ok(Signal::new(u.stamps.clone(), values))
    }
}

/// The plant's delay in samples, 0 ..= `max`, from trials given as (u, e) with e = r − y:
/// the shift d that maximises Σ_trials Σ_columns Σ_k Δy(k + d) Δu(k), the cross-correlation
/// of the sample-to-sample changes of the measured output y and of the command u. The
/// changes leave out constant offsets (a sagging joint), and for a smooth command the
/// correlation peaks at the plant's delay (its time constant for a first-order lag).
/// `None` when no trial fits `reference`'s shape or u never changes.
pub fn estimate_lead(reference: &Signal, trials: &[(Signal, Signal)], max: usize) -> Option<usize> {
    let n = reference.len();
    let dim = reference.dim();
    let max = max.min(n.saturating_sub(2));
    let mut score = vec![0.0; max + 1];
    let mut any = false;
    for (u, e) in trials {
        if u.len() != n || e.len() != n || u.dim() != dim || e.dim() != dim {
            continue;
        }
        for c in 0..dim {
            let y = |k: usize| reference.values[(k, c)] - e.values[(k, c)];
            let du: Vec<f64> = (1..n)
                .map(|k| u.values[(k, c)] - u.values[(k - 1, c)])
                .collect();
            let dy: Vec<f64> = (1..n).map(|k| y(k) - y(k - 1)).collect();
            if du.iter().any(|v| *v != 0.0) {
                any = true;
            }
            for (d, s) in score.iter_mut().enumerate() {
                *s += (0..du.len() - d).map(|k| dy[k + d] * du[k]).sum::<f64>();
            }
        }
    }
    if !any {
        return None;
    }
    let (best, value) =
        score.iter().enumerate().fold(
            (0, f64::NEG_INFINITY),
            |acc, (d, &s)| if s > acc.1 { (d, s) } else { acc },
        );
    (value.is_finite() && value > 0.0).then_some(best)
}

/// The smoothing factor α = Δt / (RC + Δt), RC = 1 / (2π f_c), of a first-order
/// low-pass of cutoff `cutoff` Hz sampled every `dt` s.
pub fn low_pass_alpha(dt: f64, cutoff: f64) -> f64 {
    let rc = 1.0 / (2.0 * std::f64::consts::PI * cutoff);
    dt / (rc + dt)
}

/// Filters each column of `values` with the first-order low-pass
/// y(k) = y(k−1) + α (x(k) − y(k−1)), forwards and then backwards: no phase shift, the
/// magnitude response squared (a zero-phase Q-filter; α from [`low_pass_alpha`]).
pub fn zero_phase_low_pass(values: &mut DMatrix<f64>, alpha: f64) {
    let n = values.nrows();
    for c in 0..values.ncols() {
        for k in 1..n {
            values[(k, c)] = values[(k - 1, c)] + alpha * (values[(k, c)] - values[(k - 1, c)]);
        }
        for k in (0..n.saturating_sub(1)).rev() {
            values[(k, c)] = values[(k + 1, c)] + alpha * (values[(k, c)] - values[(k + 1, c)]);
        }
    }
}

impl Explorer for Ilc {
    fn propose(
        &mut self,
        ctx: &ExploreContext<'_>,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Explored> {
        let shift = self.lead(ctx.history)?;
        directed(ctx, self.model.as_ref(), |last| {
            self.corrected_with(last, shift)
        })
    }

    fn directs(&self) -> bool {
        true
    }
}

/// An ILC proposal: the model's θ for the signal `corrected` computes from the most recent
/// trial that carries the signals ILC reads, or θ_i when no trial does (none yet, or a
/// robot session's trials told without them: those count for the updater, not for ILC).
fn directed(
    ctx: &ExploreContext<'_>,
    model: &dyn IlcModel,
    corrected: impl Fn(&Trial) -> direx_core::Result<Signal>,
) -> direx_core::Result<Explored> {
    let mut theta = ctx.theta.clone();
    for trial in ctx.history.trials().iter().rev() {
        match corrected(trial) {
            Ok(u) => {
                theta = model.to_params(&u, trial)?;
                break;
            }
            Err(direx_core::Error::MissingSignal { .. }) => continue,
            Err(e) => return Err(e),
        }
    }
    Ok(Explored {
        theta,
        kind: Exploration::Directed,
    })
}

/// Configuration of [`SpeedIlc`]; validated by [`SpeedIlcConfig::check`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpeedIlcConfig {
    /// κ in (0, 1] of eq. (17).
    pub kappa: f64,
    /// η of eq. (17), finite and non-zero.
    pub eta: f64,
    /// ξ_ν ≥ 0 of eq. (16): pull towards ν_max.
    pub xi_nu: f64,
    /// ξ_d ≥ 0 of eq. (16): push away from constraint violations.
    pub xi_d: f64,
    /// ν_max > 0 of eq. (16).
    pub nu_max: f64,
    /// δt > 0: the prediction step in time of eq. (18), s.
    pub delta_t: f64,
    /// α_x of the DMP (eq. 11).
    pub alpha_x: f64,
    /// τ of the DMP (eq. 11).
    pub tau: f64,
}

impl SpeedIlcConfig {
    /// Validates the settings; attach the speed policy's ILC model with [`SpeedIlc::new`].
    pub fn check(self) -> Result<Valid<Self>> {
        Check::check(self)
    }
}

impl Check for SpeedIlcConfig {
    type Error = ExplorerError;
    fn validate(&self) -> Result<()> {
        check_gains(self.kappa, self.eta)?;
        non_negative("xi_nu", self.xi_nu)?;
        non_negative("xi_d", self.xi_d)?;
        positive("nu_max", self.nu_max)?;
        positive("delta_t", self.delta_t)?;
        positive("alpha_x", self.alpha_x)?;
        positive("tau", self.tau)?;
        Ok(())
    }
}

/// The phase step of eq. (18): δx_n = −(α_x ν_j(x)/τ) x δt, the phase change over a time
/// step δt at speed ν.
pub fn phase_shift(alpha_x: f64, nu: f64, tau: f64, x: f64, delta_t: f64) -> f64 {
    -(alpha_x * nu / tau) * x * delta_t
}

/// Linear interpolation of samples `ys` at decreasing phases `xs`, holding the end values
/// outside [x_last, x_first].
pub fn interpolate_phase(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let n = xs.len();
    if n == 0 {
        return 0.0;
    }
    if x >= xs[0] {
        return ys[0];
    }
    if x <= xs[n - 1] {
        return ys[n - 1];
    }
    // First index whose phase is ≤ x (phases decrease along the trial).
    let i = xs.partition_point(|&v| v > x);
    let (x0, x1) = (xs[i - 1], xs[i]);
    let w = if x0 == x1 { 0.0 } else { (x0 - x) / (x0 - x1) };
    ys[i - 1] + w * (ys[i] - ys[i - 1])
}

/// Speed-profile ILC in the phase domain (Section 3.2): from trial j, at its phases x_n,
///
/// ```text
/// e(x_n)         = ξ_ν (ν_max − ν_j(x_n)) − ξ_d b(x_n)            (16)
/// δx_n           = −(α_x ν_j(x_n)/τ) x_n δt                        (18)
/// ν_{j+1}(x_n)   = κ ν_j(x_n) + η e(x_n + δx_n)                     (17)
/// ```
///
/// with e read at the shifted phase by linear interpolation (trials at different speeds have
/// different sample counts, so samples cannot be paired by index), b from the trial's
/// [`signal::ILC_DEVIATION`], ν_j from the model, and v fitted to ν_{j+1} by the model.
pub struct SpeedIlc {
    config: SpeedIlcConfig,
    model: Arc<dyn IlcModel>,
}

impl std::fmt::Debug for SpeedIlc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SpeedIlc")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl SpeedIlc {
    /// The explorer for checked settings and the speed policy's ILC model, whose
    /// [`control`](IlcModel::control) gives ν_j(x_n) of a trial and whose
    /// [`to_params`](IlcModel::to_params) fits v to sampled ν (eq. 12).
    pub fn new(config: Valid<SpeedIlcConfig>, model: Arc<dyn IlcModel>) -> Self {
        Self {
            config: config.into_inner(),
            model,
        }
    }

    /// ν_{j+1} at the phases of trial j (eqs. 16–18), as a phase-stamped signal.
    pub fn corrected(&self, last: &Trial) -> direx_core::Result<Signal> {
        let nu = self.model.control(last)?;
        let b = last
            .signal(signal::ILC_DEVIATION)
            .ok_or(direx_core::Error::MissingSignal {
                name: signal::ILC_DEVIATION,
                id: last.id,
            })?;
        if nu.dim() != 1 || b.dim() != 1 {
            return Err(ExplorerError::SignalMismatch(format!(
                "ν and b must be scalar per sample, got {} and {} columns",
                nu.dim(),
                b.dim()
            ))
            .into());
        }
        let c = self.config;
        let xs = &nu.stamps;
        let nu_j: Vec<f64> = nu.values.column(0).iter().copied().collect();
        let b_at: Vec<f64> = xs
            .iter()
            .map(|&x| interpolate_phase(&b.stamps, b.values.as_slice(), x))
            .collect();
        let e: Vec<f64> = nu_j
            .iter()
            .zip(&b_at)
            .map(|(nu, b)| c.xi_nu * (c.nu_max - nu) - c.xi_d * b)
            .collect();
        let next = DMatrix::from_fn(xs.len(), 1, |n, _| {
            let dx = phase_shift(c.alpha_x, nu_j[n], c.tau, xs[n], c.delta_t);
            c.kappa * nu_j[n] + c.eta * interpolate_phase(xs, &e, xs[n] + dx)
        });
        Ok(Signal::new(xs.clone(), next))
    }
}

impl Explorer for SpeedIlc {
    fn propose(
        &mut self,
        ctx: &ExploreContext<'_>,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Explored> {
        directed(ctx, self.model.as_ref(), |last| self.corrected(last))
    }

    fn directs(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimated_lead_is_a_pure_delay_in_samples_whatever_the_offset() {
        let n = 200;
        let stamps: Vec<f64> = (0..n).map(|k| k as f64 * 0.01).collect();
        let smooth = |k: usize| {
            let x = k as f64 / (n - 1) as f64;
            10.0 * x.powi(3) - 15.0 * x.powi(4) + 6.0 * x.powi(5)
        };
        let reference = Signal::new(stamps.clone(), DMatrix::from_fn(n, 1, |k, _| smooth(k)));
        for delay in [0usize, 1, 4, 9] {
            // y(k) = u(k − delay) − 0.01 (a sag); e = r − y with u = r.
            let e = DMatrix::from_fn(n, 1, |k, _| {
                smooth(k) - (smooth(k.saturating_sub(delay)) - 0.01)
            });
            let pair = (reference.clone(), Signal::new(stamps.clone(), e));
            assert_eq!(estimate_lead(&reference, &[pair], 20), Some(delay));
        }
        let still = Signal::new(stamps.clone(), DMatrix::zeros(n, 1));
        let pair = (still.clone(), still.clone());
        assert_eq!(
            estimate_lead(&still, &[pair], 20),
            None,
            "no motion, no estimate"
        );
    }

    #[test]
    fn the_zero_phase_low_pass_keeps_a_constant_and_damps_an_alternation() {
        let mut m = DMatrix::from_fn(50, 2, |k, c| if c == 1 && k % 2 == 1 { -1.0 } else { 1.0 });
        zero_phase_low_pass(&mut m, low_pass_alpha(0.01, 2.0));
        assert!(m.column(0).iter().all(|v| (v - 1.0).abs() < 1e-12));
        assert!(m.column(1).rows(30, 10).amax() < 0.05, "{}", m.column(1));
    }

    #[test]
    fn phase_shift_is_eq_18() {
        let (ax, nu, tau, x, dt) = (4.6, 1.3, 2.0, 0.4, 0.05);
        assert_eq!(phase_shift(ax, nu, tau, x, dt), -(ax * nu / tau) * x * dt);
        // It is one explicit Euler step of τẋ = −ν α_x x (eq. 11).
        let euler = x + (-(nu * ax * x) / tau) * dt;
        assert!((x + phase_shift(ax, nu, tau, x, dt) - euler).abs() < 1e-15);
    }

    #[test]
    fn interpolation_over_decreasing_phase() {
        let xs = [1.0, 0.5, 0.25];
        let ys = [0.0, 10.0, 20.0];
        assert_eq!(interpolate_phase(&xs, &ys, 0.75), 5.0);
        assert_eq!(interpolate_phase(&xs, &ys, 0.5), 10.0);
        assert_eq!(interpolate_phase(&xs, &ys, 0.3), 18.0);
        assert_eq!(interpolate_phase(&xs, &ys, 2.0), 0.0);
        assert_eq!(interpolate_phase(&xs, &ys, 0.1), 20.0);
    }
}
