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
        direx_core::validate::same_len("theta", self.n_params(), theta.len())?;
        direx_core::validate::finite("theta", theta.as_slice())?;
        Ok(self
            .dmp
            .integrate(theta.as_slice(), &self.sampling, Some(&self.cache))?)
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
        })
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
        Ok(self.dmp_with(theta)?.rollout(&self.sampling)?)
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
            return Err(PolicyError::DimensionMismatch {
                what: "speed signal columns",
                expected: 1,
                found: u.dim(),
            }
            .into());
        }
        let fitted = SpeedProfile::fit(self.kernels.clone(), &u.stamps, u.values.as_slice())?;
        Ok(Params::from_column_slice(fitted.weights()))
    }
}
