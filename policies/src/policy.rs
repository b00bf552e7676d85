//! DMPs as [`Policy`]s: θ = the shape weights, or θ = the speed-profile weights v.

use crate::basis::Kernels;
use crate::dmp::{Dmp, PhaseCache, Sampling};
use crate::error::PolicyError;
use crate::speed::SpeedProfile;
use direx_core::{IlcModel, LinearBasis, Params, Plan, Policy, Signal, Trial};
use nalgebra::DMatrix;

/// A DMP whose parameters θ are its shape weights w, stacked DOF-major (D·K entries);
/// τ, g, y₀ and the sampling are fixed.
///
/// The phase and the forcing regressors of every Euler step do not depend on θ and are
/// computed once, so a plan costs only the transformation systems.
#[derive(Debug, Clone)]
pub struct DmpPolicy {
    dmp: Dmp,
    sampling: Sampling,
    cache: PhaseCache,
}

impl DmpPolicy {
    /// A shape policy for `dmp` rendered at `sampling`. Its speed profile, if any, is dropped
    /// (use [`SpeedPolicy`] to learn ν).
    pub fn new(dmp: Dmp, sampling: Sampling) -> Result<Self, PolicyError> {
        let dmp = dmp.without_speed();
        let cache = PhaseCache::new(&dmp, &sampling)?;
        Ok(Self {
            dmp,
            sampling,
            cache,
        })
    }

    /// The template DMP (its weights are θ₁ if it was fitted).
    pub fn dmp(&self) -> &Dmp {
        &self.dmp
    }

    /// The sampling of plans.
    pub fn sampling(&self) -> &Sampling {
        &self.sampling
    }
}

impl Policy for DmpPolicy {
    fn n_params(&self) -> usize {
        self.dmp.dof() * self.dmp.n_kernels()
    }

    fn plan(&self, theta: &Params) -> direx_core::Result<Plan> {
        let mut plan = Plan::empty();
        self.plan_into(theta, &mut plan)?;
        Ok(plan)
    }

    /// The plan written into `out`'s storage (grown only when too small).
    fn plan_into(&self, theta: &Params, out: &mut Plan) -> direx_core::Result<()> {
        let checked = direx_core::validate::same_len("theta", self.n_params(), theta.len())
            .and_then(|()| direx_core::validate::finite("theta", theta.as_slice()));
        if let Err(e) = checked {
            *out = Plan::empty();
            return Err(e.into());
        }
        Ok(self.dmp.integrate_into(
            theta.as_slice(),
            &self.sampling,
            Some(&self.cache),
            crate::simd::Isa::best(),
            out,
        )?)
    }

    fn basis(&self) -> Option<&dyn LinearBasis> {
        Some(self)
    }
}

impl LinearBasis for DmpPolicy {
    fn blocks(&self) -> usize {
        self.dmp.dof()
    }

    fn per_block(&self) -> usize {
        self.dmp.n_kernels()
    }

    /// g(x) = x Ψ(x)/ΣΨ(x), the regressors of eq. (4).
    fn activations_into(&self, phase: f64, out: &mut [f64]) {
        self.dmp.kernels().forcing_into(phase, out);
    }

    /// Where a phase of `grid` is one this policy's plans pass through (every recorded
    /// sample is), the cached value is copied — the same numbers, without evaluating the
    /// kernels again; other phases are evaluated.
    fn activations_grid_into(&self, grid: &[f64], out: &mut [f64]) {
        let (xs, k) = (&self.cache.x, self.dmp.n_kernels());
        // The phase decreases strictly along the cached steps, and along a plan's samples:
        // one forward walk serves a whole grid in plan order.
        let mut n = 0;
        for (&x, o) in grid.iter().zip(out.chunks_exact_mut(k)) {
            if n < xs.len() && xs[n] < x {
                n = 0;
            }
            while n < xs.len() && xs[n] > x {
                n += 1;
            }
            if n < xs.len() && xs[n] == x {
                o.copy_from_slice(&self.cache.g[n * k..(n + 1) * k]);
            } else {
                self.dmp.kernels().forcing_into(x, o);
            }
        }
    }
}

/// A DMP whose parameters θ are the speed-profile weights v of eq. (12) (M entries); the
/// shape weights, τ, g and y₀ are fixed. Plans differ in length as ν changes the duration.
#[derive(Debug, Clone)]
pub struct SpeedPolicy {
    dmp: Dmp,
    kernels: Kernels,
    nu_min: f64,
    sampling: Sampling,
    /// Set by [`with_phase_end`](Self::with_phase_end): the tabulated, phase-ended rollout.
    tables: Option<std::sync::Arc<crate::tabulated::Tables>>,
}

impl SpeedPolicy {
    /// A speed policy over `kernels` for the shape of `dmp`; ν is floored at `nu_min`.
    pub fn new(
        dmp: Dmp,
        kernels: Kernels,
        nu_min: f64,
        sampling: Sampling,
    ) -> Result<Self, PolicyError> {
        // Validate ν_min and the sampling once, up front.
        SpeedProfile::neutral(kernels.clone()).with_nu_min(nu_min)?;
        sampling.steps(dmp.tau())?;
        Ok(Self {
            dmp: dmp.without_speed(),
            kernels,
            nu_min,
            sampling,
            tables: None,
        })
    }

    /// This policy with plans that end with the motion rather than at τ's step count:
    /// every Euler step of `sampling.dt` is recorded from the start until `end.settle`
    /// seconds after the phase first reaches `end.end_phase`, with ν(x) and the forcing
    /// term interpolated from tables over u = −ln x (cubic Hermite with exact slopes,
    /// within 1e-8 of the kernels; beyond the tables the kernels are evaluated exactly).
    /// The sampling must record every step.
    pub fn with_phase_end(mut self, end: crate::tabulated::PhaseEnd) -> Result<Self, PolicyError> {
        if self.sampling.every != 1 {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "every",
                requirement: "1 for a phase-ended speed policy (every step is recorded)",
                value: self.sampling.every as f64,
            }));
        }
        self.tables = Some(std::sync::Arc::new(crate::tabulated::Tables::new(
            &self.dmp,
            &self.kernels,
            end,
        )?));
        Ok(self)
    }

    /// The shape DMP (without a speed profile).
    pub fn dmp(&self) -> &Dmp {
        &self.dmp
    }

    /// The speed kernels Ψ_j of eq. (12).
    pub fn kernels(&self) -> &Kernels {
        &self.kernels
    }

    /// The floor of ν.
    pub fn nu_min(&self) -> f64 {
        self.nu_min
    }

    /// ν(x) = max(ν_min, 1 + vᵀΨ̄(x)) for θ = v, eq. (12), evaluated exactly.
    pub fn nu(&self, theta: &Params, x: f64) -> f64 {
        crate::tabulated::nu_at(&self.kernels, self.nu_min, theta, x)
    }

    /// The plan of θ as [`plan`](Policy::plan) renders it, with the policy's own error.
    pub fn rollout(&self, theta: &Params) -> Result<Plan, PolicyError> {
        match self.phase_ended(theta, false) {
            Some(plan) => plan,
            None => {
                direx_core::validate::same_len("theta", self.n_params(), theta.len())?;
                self.dmp_with(theta)?.rollout(&self.sampling)
            }
        }
    }

    /// A phase-ended policy's plan with every kernel evaluated at every step instead of
    /// the tables (the reference the tables are checked against); [`rollout`](Self::rollout)
    /// for a policy without a phase end.
    pub fn rollout_exact(&self, theta: &Params) -> Result<Plan, PolicyError> {
        self.phase_ended(theta, true)
            .unwrap_or_else(|| self.rollout(theta))
    }

    /// The phase-ended rollout (tabulated, or `exact`), or `None` without a phase end.
    fn phase_ended(&self, theta: &Params, exact: bool) -> Option<Result<Plan, PolicyError>> {
        let tables = self.tables.as_ref()?;
        Some(crate::tabulated::integrate(
            &self.dmp,
            &self.kernels,
            self.nu_min,
            self.sampling.dt,
            tables,
            theta,
            exact,
        ))
    }

    /// When a phase-ended plan's motion ended: the phase's first crossing of the end
    /// phase, interpolated between steps; `None` for a plan that never crosses it or a
    /// policy without a phase end.
    pub fn duration(&self, plan: &Plan) -> Option<f64> {
        let e = self.tables.as_ref()?.end.end_phase;
        let k = plan.phase.iter().position(|&x| x <= e)?;
        if k == 0 {
            return Some(0.0);
        }
        Some(crate::tabulated::crossing(
            plan.time[k - 1],
            plan.phase[k - 1],
            plan.time[k],
            plan.phase[k],
            e,
        ))
    }

    /// The DMP with the speed profile v = θ.
    pub fn dmp_with(&self, theta: &Params) -> Result<Dmp, PolicyError> {
        let profile = SpeedProfile::new(self.kernels.clone(), theta.as_slice().to_vec())?
            .with_nu_min(self.nu_min)?;
        Ok(self.dmp.clone().with_speed(profile))
    }
}

impl Policy for SpeedPolicy {
    fn n_params(&self) -> usize {
        self.kernels.len()
    }

    fn plan(&self, theta: &Params) -> direx_core::Result<Plan> {
        direx_core::validate::same_len("theta", self.n_params(), theta.len())?;
        Ok(self.rollout(theta)?)
    }

    fn basis(&self) -> Option<&dyn LinearBasis> {
        Some(self)
    }
}

impl LinearBasis for SpeedPolicy {
    fn blocks(&self) -> usize {
        1
    }

    fn per_block(&self) -> usize {
        self.kernels.len()
    }

    /// Ψ̄(x) = Ψ(x)/ΣΨ(x), eq. (14).
    fn activations_into(&self, phase: f64, out: &mut [f64]) {
        self.kernels.normalised_into(phase, out);
    }
}

/// Speed-profile ILC's view of the policy (Section 3.2): the controlled signal of a trial is
/// ν_j(x_n) at its phase stamps, and a corrected ν maps back to v by the least-squares fit
/// of eq. (12).
impl IlcModel for SpeedPolicy {
    fn control(&self, trial: &Trial) -> direx_core::Result<Signal> {
        let phase = &trial.outcome.phase;
        if phase.is_empty() {
            return Err(PolicyError::MissingPhase.into());
        }
        let profile = self.dmp_with(&trial.theta)?;
        let nu = profile.speed().expect("dmp_with sets a speed profile");
        let values = DMatrix::from_iterator(phase.len(), 1, phase.iter().map(|&x| nu.nu(x)));
        Ok(Signal::new(phase.clone(), values))
    }

    fn to_params(&self, u: &Signal, _trial: &Trial) -> direx_core::Result<Params> {
        if u.dim() != 1 {
            return Err(PolicyError::Invalid(direx_core::Invalid::Length {
                what: "speed signal columns",
                expected: 1,
                found: u.dim(),
            })
            .into());
        }
        let fitted = SpeedProfile::fit(self.kernels.clone(), &u.stamps, u.values.as_slice())?;
        Ok(Params::from_column_slice(fitted.weights()))
    }
}
