//! The discrete multi-DOF DMP of the paper, eqs. (2)–(6), with the optional speed profile of
//! eqs. (9)–(11).
//!
//! # Formulation (exactly the paper's)
//! For each DOF d, with one phase x shared by all DOFs:
//!
//! ```text
//! τ ż = ν(x) (α_z (β_z (g − y) − z) + f(x))        (2), (9)
//! τ ẏ = ν(x) z                                      (3), (10)
//! τ ẋ = −ν(x) α_x x                                 (6), (11)
//! f(x) = Σ_i w_i Ψ_i(x) / Σ_i Ψ_i(x) · x           (4)
//! Ψ_i(x) = exp(−h_i (x − c_i)²)                     (5)
//! ```
//!
//! ν ≡ 1 without a speed profile. There is **no (g − y₀) scaling** of the forcing term, so
//! weights are in units of τ²·acceleration, and late kernels (small x) need large weights.
//! Defaults ([`Gains::default`]): α_z = 25, β_z = α_z/4 (critically damped), α_x = −ln 0.01
//! (x(τ) = 0.01 at ν ≡ 1); kernels placed by [`Kernels::spaced`](crate::Kernels::spaced).
//!
//! # Integration
//! Explicit (forward) Euler on (z, y, x) with step dt: every derivative is evaluated at the
//! state of step n, then all three are advanced together. A sample at step n reports
//! t_n = n dt, x_n, y_n, ẏ_n = ν z_n/τ and the DMP's own acceleration
//! ÿ_n = (ν ż_n + ν̇ z_n)/τ, with ν̇ = (dν/dx) ẋ.
//! Without a speed profile the run lasts `duration` (τ by default) = round(duration/dt)
//! steps. With one, the duration is an output: the run stops at the first step whose phase
//! has reached the phase the plain DMP has at the end, so the same path is traversed.

use crate::basis::Kernels;
use crate::error::{PolicyError, Result, finite, positive, same};
use crate::simd::Isa;
use crate::speed::SpeedProfile;
use direx_core::Plan;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::mem::MaybeUninit;

/// The gains of the transformation and canonical systems.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// α_z.
    pub alpha_z: f64,
    /// β_z; α_z = 4 β_z is critically damped.
    pub beta_z: f64,
    /// α_x of the canonical system (eq. 6).
    pub alpha_x: f64,
}

impl Default for Gains {
    /// α_z = 25, β_z = α_z/4, α_x = −ln 0.01.
    fn default() -> Self {
        Self {
            alpha_z: 25.0,
            beta_z: 25.0 / 4.0,
            alpha_x: -(0.01f64.ln()),
        }
    }
}

impl Gains {
    fn check(&self) -> Result<()> {
        positive("alpha_z", self.alpha_z)?;
        positive("beta_z", self.beta_z)?;
        positive("alpha_x", self.alpha_x)?;
        Ok(())
    }
}

/// How a rollout is integrated and sampled.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sampling {
    /// Euler step dt in seconds.
    pub dt: f64,
    /// Record every `every`-th step (1 = every step).
    pub every: usize,
    /// Whether to record the initial state at t = 0.
    pub include_start: bool,
    /// Length of the run at ν ≡ 1 in seconds; `None` = τ.
    pub duration: Option<f64>,
}

impl Sampling {
    /// Every step recorded from t = 0 to τ.
    pub fn every_step(dt: f64) -> Self {
        Self {
            dt,
            every: 1,
            include_start: true,
            duration: None,
        }
    }

    /// Number of Euler steps for a DMP of duration τ, after validating the settings.
    pub(crate) fn steps(&self, tau: f64) -> Result<usize> {
        positive("dt", self.dt)?;
        if self.every == 0 {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "every",
                requirement: ">= 1",
                value: 0.0,
            }));
        }
        let t = positive("duration", self.duration.unwrap_or(tau))?;
        let n = (t / self.dt).round();
        if !(1.0..=crate::limits::MAX_STEPS as f64).contains(&n) {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "dt",
                requirement: "such that duration / dt is 1 to 1e7 Euler steps (limits::MAX_STEPS)",
                value: self.dt,
            }));
        }
        Ok(n as usize)
    }
}

/// A discrete DMP with D DOFs and K kernels per DOF (see the module docs for the equations).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "crate::file::DmpFile", try_from = "crate::file::DmpFile")]
pub struct Dmp {
    pub(crate) tau: f64,
    pub(crate) gains: Gains,
    pub(crate) kernels: Kernels,
    /// Row-major D × K: DOF-major like θ.
    pub(crate) weights: Vec<f64>,
    pub(crate) start: Vec<f64>,
    pub(crate) goal: Vec<f64>,
    pub(crate) speed: Option<SpeedProfile>,
}

/// The integration state of a DMP, for stepping it one dt at a time (e.g. in a 1 kHz loop).
#[derive(Debug, Clone, PartialEq)]
pub struct DmpState {
    /// Time since the start, s.
    pub t: f64,
    /// Phase x.
    pub x: f64,
    /// Positions y, one per DOF.
    pub y: Vec<f64>,
    /// Scaled velocities z = τ ẏ / ν, one per DOF.
    pub z: Vec<f64>,
    psi: Vec<f64>,
    dpsi: Vec<f64>,
    speed_psi: Vec<f64>,
}

impl Dmp {
    /// A DMP from its parts; `weights` is D × K (one row per DOF).
    pub fn new(
        tau: f64,
        gains: Gains,
        kernels: Kernels,
        weights: DMatrix<f64>,
        start: DVector<f64>,
        goal: DVector<f64>,
    ) -> Result<Self> {
        positive("tau", tau)?;
        gains.check()?;
        let d = start.len();
        if d == 0 {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "dof",
                requirement: ">= 1",
                value: 0.0,
            }));
        }
        if d > crate::limits::MAX_DOF {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "dof",
                requirement: "at most 1000 (limits::MAX_DOF)",
                value: d as f64,
            }));
        }
        same("goal length", d, goal.len())?;
        same("weight rows (DOF)", d, weights.nrows())?;
        same("weight columns (kernels)", kernels.len(), weights.ncols())?;
        finite("start", start.as_slice())?;
        finite("goal", goal.as_slice())?;
        let w: Vec<f64> = (0..d)
            .flat_map(|r| weights.row(r).iter().copied().collect::<Vec<_>>())
            .collect();
        finite("weights", &w)?;
        Ok(Self {
            tau,
            gains,
            kernels,
            weights: w,
            start: start.as_slice().to_vec(),
            goal: goal.as_slice().to_vec(),
            speed: None,
        })
    }

    /// A DMP with zero weights: the critically damped response from `start` to `goal`.
    pub fn zero(
        tau: f64,
        gains: Gains,
        kernels: Kernels,
        start: DVector<f64>,
        goal: DVector<f64>,
    ) -> Result<Self> {
        let w = DMatrix::zeros(start.len(), kernels.len());
        Self::new(tau, gains, kernels, w, start, goal)
    }

    /// Adds (or replaces) the speed profile ν(x) (eqs. 9–14).
    #[must_use = "returns the changed DMP"]
    pub fn with_speed(mut self, speed: SpeedProfile) -> Self {
        self.speed = Some(speed);
        self
    }

    /// Removes the speed profile.
    #[must_use = "returns the changed DMP"]
    pub fn without_speed(mut self) -> Self {
        self.speed = None;
        self
    }

    /// Sets τ (> 0): uniform time scaling; the path is unchanged.
    pub fn set_tau(&mut self, tau: f64) -> Result<()> {
        self.tau = positive("tau", tau)?;
        Ok(())
    }

    /// Sets the weights from θ, stacked DOF-major (D·K entries).
    pub fn set_theta(&mut self, theta: &[f64]) -> Result<()> {
        same("theta length", self.weights.len(), theta.len())?;
        finite("theta", theta)?;
        self.weights.copy_from_slice(theta);
        Ok(())
    }

    /// Number of DOFs D.
    pub fn dof(&self) -> usize {
        self.start.len()
    }

    /// Kernels per DOF K.
    pub fn n_kernels(&self) -> usize {
        self.kernels.len()
    }

    /// τ.
    pub fn tau(&self) -> f64 {
        self.tau
    }

    /// The gains.
    pub fn gains(&self) -> Gains {
        self.gains
    }

    /// The kernels Ψ_i of the forcing term.
    pub fn kernels(&self) -> &Kernels {
        &self.kernels
    }

    /// The weights, D × K.
    pub fn weights(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.dof(), self.n_kernels(), &self.weights)
    }

    /// θ: the weights stacked DOF-major.
    pub fn theta(&self) -> DVector<f64> {
        DVector::from_column_slice(&self.weights)
    }

    /// The start y₀.
    pub fn start(&self) -> &[f64] {
        &self.start
    }

    /// The goal g.
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }

    /// The speed profile, if any.
    pub fn speed(&self) -> Option<&SpeedProfile> {
        self.speed.as_ref()
    }

    /// The state at t = 0: x = 1, y = y₀, z = 0.
    pub fn initial_state(&self) -> DmpState {
        let k = self.n_kernels();
        let m = self.speed.as_ref().map_or(0, |s| s.kernels().len());
        DmpState {
            t: 0.0,
            x: 1.0,
            y: self.start.clone(),
            z: vec![0.0; self.dof()],
            psi: vec![0.0; k],
            dpsi: vec![0.0; m],
            speed_psi: vec![0.0; m],
        }
    }

    /// Advances `state` by one explicit Euler step of length `dt`, without allocating.
    ///
    /// The state must come from [`initial_state`](Self::initial_state) of this DMP. The
    /// arithmetic is the same as in [`rollout`](Self::rollout), so stepping reproduces a
    /// rollout bit for bit.
    pub fn step(&self, state: &mut DmpState, dt: f64) {
        let DmpState {
            t,
            x,
            y,
            z,
            psi,
            dpsi,
            speed_psi,
        } = state;
        let inv_tau = 1.0 / self.tau;
        let (nu, _) = match &self.speed {
            Some(s) => s.nu_and_slope(*x, speed_psi, dpsi),
            None => (1.0, 0.0),
        };
        self.kernels.forcing_into(*x, psi);
        let Gains {
            alpha_z,
            beta_z,
            alpha_x,
        } = self.gains;
        let euler = EulerStep::new(nu * inv_tau, dt, alpha_z, beta_z);
        for (d, w) in self.weights.chunks_exact(psi.len()).enumerate() {
            let mut f = [0.0];
            forcing(w, psi, &mut f);
            euler.apply(&mut y[d], &mut z[d], f[0], self.goal[d]);
        }
        *x += phase_rate(nu, alpha_x, *x, inv_tau) * dt;
        *t += dt;
    }

    /// Integrates the DMP (see the module docs) and returns the sampled trajectory.
    pub fn rollout(&self, sampling: &Sampling) -> Result<Plan> {
        self.integrate(&self.weights, sampling, None, Isa::best())
    }

    /// [`rollout`](Self::rollout) on a chosen instruction set (the same bits on every one;
    /// see [`crate::simd`]), or an error if this CPU or build cannot run it.
    pub fn rollout_on(&self, sampling: &Sampling, isa: Isa) -> Result<Plan> {
        if !isa.is_available() {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "isa",
                requirement: "an instruction set this CPU and build can run (Isa::available)",
                value: f64::NAN,
            }));
        }
        self.integrate(&self.weights, sampling, None, isa)
    }

    /// The integrator behind [`rollout`](Self::rollout) and the cached policy path: weights
    /// given separately so a policy renders θ without copying the DMP.
    pub(crate) fn integrate(
        &self,
        weights: &[f64],
        sampling: &Sampling,
        cache: Option<&PhaseCache>,
        isa: Isa,
    ) -> Result<Plan> {
        let mut plan = Plan::empty();
        self.integrate_into(weights, sampling, cache, isa, &mut plan)?;
        Ok(plan)
    }

    /// [`integrate`](Self::integrate) into `plan`, whose storage is reused where it is large
    /// enough (a loop of rollouts allocates nothing once it has run); on an error `plan` is
    /// left empty, so that no earlier plan is mistaken for this one.
    pub(crate) fn integrate_into(
        &self,
        weights: &[f64],
        sampling: &Sampling,
        cache: Option<&PhaseCache>,
        isa: Isa,
        plan: &mut Plan,
    ) -> Result<()> {
        let result = self.integrate_reusing(weights, sampling, cache, isa, plan);
        if result.is_err() {
            *plan = Plan::empty();
        }
        result
    }

    fn integrate_reusing(
        &self,
        weights: &[f64],
        sampling: &Sampling,
        cache: Option<&PhaseCache>,
        isa: Isa,
        plan: &mut Plan,
    ) -> Result<()> {
        let (n_steps, max_steps, x_end) = self.schedule(sampling, self.dof())?;
        let dof = self.dof();
        let k = self.n_kernels();
        let Gains {
            alpha_z, beta_z, ..
        } = self.gains;
        let inv_tau = 1.0 / self.tau;
        let dt = sampling.dt;
        // Pass 1: phase x_n, speed ν_n, ν̇_n and forcing regressors g_n of every step. None
        // depends on y or z, so they are computed ahead of the transformation systems.
        let own;
        let (xs, gs, nus, nu_dots): (&[f64], &[f64], &[f64], &[f64]) = match cache {
            Some(c) => (&c.x, &c.g, &c.nu, &c.nu_dot),
            None => {
                own = self.phase_pass(dt, n_steps, max_steps, x_end)?;
                (&own.x, &own.g, &own.nu, &own.nu_dot)
            }
        };
        let steps = xs.len();
        // Pass 2: the transformation systems (see [`Transform`]), recorded at the due steps.
        let every = sampling.every;
        let rows = (steps - 1) / every + usize::from(sampling.include_start);
        if rows == 0 {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "every",
                requirement: "at most the number of steps",
                value: every as f64,
            }));
        }
        let mut out = Recorder::reusing(dof, rows, plan);
        let first_due = if sampling.include_start { 0 } else { every };
        let job = Transform {
            weights,
            start: &self.start,
            goal: &self.goal,
            gs: &gs[..steps * k],
            nus,
            nu_dots,
            k,
            every,
            first_due,
            inv_tau,
            dt,
            alpha_z,
            beta_z,
        };
        // The narrowest lane width that holds every DOF in one chunk (an even count, for
        // two-wide vector units), or chunks of 8 for more than 12 DOFs; the plain DMP
        // (ν ≡ 1) gets its own instance with the speed terms folded away.
        macro_rules! lanes {
            ($run:ident, $plain:literal) => {
                match dof {
                    1..=2 => job.$run::<2, $plain>(&mut out),
                    3..=4 => job.$run::<4, $plain>(&mut out),
                    5..=6 => job.$run::<6, $plain>(&mut out),
                    7..=8 => job.$run::<8, $plain>(&mut out),
                    9..=10 => job.$run::<10, $plain>(&mut out),
                    11..=12 => job.$run::<12, $plain>(&mut out),
                    _ => job.$run::<8, $plain>(&mut out),
                }
            };
        }
        let plain_dmp = nus.is_empty();
        match isa {
            #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
            // SAFETY: `isa` is available (the callers check `Isa::is_available`).
            Isa::Avx512 if dof > AVX2_UP_TO_DOFS || !Isa::Avx2.is_available() => unsafe {
                match (plain_dmp, dof <= 8) {
                    (true, true) => avx512::run::<1, true>(&job, &mut out),
                    (true, false) => avx512::run::<2, true>(&job, &mut out),
                    (false, true) => avx512::run::<1, false>(&job, &mut out),
                    (false, false) => avx512::run::<2, false>(&job, &mut out),
                }
            },
            // The AVX2 kernel where one chunk of its registers holds every DOF; elsewhere
            // the lane loop's AVX2 build, which stores each value as it is computed and is
            // faster for a few DOFs and for many (measured in docs/benchmarks.md).
            #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
            // SAFETY: as above; on AVX-512, AVX2 was checked just above.
            Isa::Avx2 | Isa::Avx512 if avx2::DOFS.contains(&dof) => unsafe {
                if plain_dmp {
                    avx2::run::<true>(&job, &mut out)
                } else {
                    avx2::run::<false>(&job, &mut out)
                }
            },
            #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
            // SAFETY: as above.
            Isa::Avx2 | Isa::Avx512 => unsafe {
                if plain_dmp {
                    lanes!(run_avx2, true)
                } else {
                    lanes!(run_avx2, false)
                }
            },
            _ if plain_dmp => lanes!(run, true),
            _ => lanes!(run, false),
        }
        // Whole columns at once (a loop of pushes costs more than a small DMP's arithmetic).
        // Through i64 (one conversion instruction; usize has none before AVX-512), the same
        // values as from usize: every step index is far below 2⁵³.
        out.time
            .extend((0..rows).map(|r| (first_due + r * every) as i64 as f64 * dt));
        if every == 1 {
            out.phase
                .extend_from_slice(&xs[first_due..first_due + rows]);
        } else {
            out.phase
                .extend(xs[first_due..].iter().step_by(every).take(rows));
        }
        *plan = out.finish();
        // ÿ = (ν ż + ν̇ z)/τ with ż = (ν/τ)(α_z(β_z(g − y) − z) + f) is finite only where y,
        // z and f are (all factors are positive and finite, and a NaN or an infinity in any
        // term survives every operation on the way), so a finite ÿ column proves the
        // position column finite too; ẏ = (ν/τ) z can overflow a finite z only where
        // ν/τ > 1. The full search below names the first bad sample of whichever column.
        let c_max = inv_tau * nus.iter().fold(1.0f64, |m, &nu| m.max(nu));
        let proven = crate::simd::all_finite(isa, plan.acceleration.as_slice())
            && (c_max <= 1.0 || crate::simd::all_finite(isa, plan.velocity.as_slice()));
        if proven {
            Ok(())
        } else {
            check_plan(plan, isa)
        }
    }
    /// Checks a run's settings and sizes before anything is allocated and returns its
    /// length: Euler steps at ν ≡ 1, the most steps a speed profile may take, and the
    /// phase at which a speed-profile run stops (NaN without one). `dof` is the number of
    /// columns each recorded table will have.
    pub(crate) fn schedule(&self, sampling: &Sampling, dof: usize) -> Result<(usize, usize, f64)> {
        let n_steps = sampling.steps(self.tau)?;
        if let Some(s) = &self.speed {
            s.check_kernels()?;
        }
        let k = self.n_kernels();
        let alpha_x = self.gains.alpha_x;
        let inv_tau = 1.0 / self.tau;
        let dt = sampling.dt;
        // The longest run: ν never falls below ν_min, so at most n_steps/ν_min steps.
        let max_steps = match &self.speed {
            Some(s) => {
                let m = (n_steps as f64 / s.nu_min()).ceil() + 16.0;
                if m > crate::limits::MAX_STEPS as f64 {
                    return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                        name: "nu_min",
                        requirement: "large enough that duration / (nu_min dt) is at most 1e7 Euler steps (limits::MAX_STEPS)",
                        value: s.nu_min(),
                    }));
                }
                m as usize
            }
            None => n_steps,
        };
        if !crate::limits::table_fits(max_steps + 1, k) {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "dt",
                requirement: "such that steps × kernels is at most 5e7 (limits::MAX_TABLE_VALUES)",
                value: dt,
            }));
        }
        let rows_max = max_steps / sampling.every + 1;
        if !crate::limits::table_fits(rows_max, dof) {
            return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "dt",
                requirement: "such that recorded samples × DOF is at most 5e7 (limits::MAX_TABLE_VALUES); record fewer steps with a larger `every`",
                value: dt,
            }));
        }
        let nu_max = self.speed.as_ref().map_or(1.0, SpeedProfile::nu_bound);
        check_euler(nu_max * dt * inv_tau, self.gains)?;
        // The plain DMP's phase at the end of its run: a speed-profile run stops there.
        let x_end = if self.speed.is_some() {
            let mut x = 1.0f64;
            for _ in 0..n_steps {
                x += phase_rate(1.0, alpha_x, x, inv_tau) * dt;
            }
            x
        } else {
            f64::NAN
        };
        Ok((n_steps, max_steps, x_end))
    }

    /// The θ-independent pass of a rollout: phase x_n, speed ν_n, ν̇_n and forcing
    /// regressors g_n of every Euler step (ν and ν̇ empty without a speed profile), for a run
    /// of `n_steps` at ν ≡ 1, at most `max_steps`, that stops (with a speed profile) at the
    /// first phase at or below `x_end`.
    pub(crate) fn phase_pass(
        &self,
        dt: f64,
        n_steps: usize,
        max_steps: usize,
        x_end: f64,
    ) -> Result<PhaseCache> {
        let k = self.n_kernels();
        let alpha_x = self.gains.alpha_x;
        let inv_tau = 1.0 / self.tau;
        let (mut own_x, mut own_g, mut nus, mut nu_dots) = (vec![], vec![], vec![], vec![]);
        // Reserved up front (growing by doubling copies them ~log₂(steps) times): the
        // plain run's exact length; a speed-profile run's length at ν ≡ 1, as a start.
        let cap = n_steps + 1;
        own_x.reserve_exact(cap);
        own_g.reserve_exact(cap * k);
        if self.speed.is_some() {
            nus.reserve_exact(cap);
            nu_dots.reserve_exact(cap);
        }
        let m = self.speed.as_ref().map_or(0, |s| s.kernels().len());
        let (mut spsi, mut sdpsi) = (vec![0.0; m], vec![0.0; m]);
        let mut g = vec![0.0; k];
        let mut x = 1.0f64;
        let mut n = 0usize;
        loop {
            if x <= 0.0 {
                return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                    name: "dt",
                    requirement: "small enough that nu * alpha_x * dt / tau < 1",
                    value: dt,
                }));
            }
            let (nu, nu_dot) = match &self.speed {
                Some(s) => {
                    let (nu, slope) = s.nu_and_slope(x, &mut spsi, &mut sdpsi);
                    (nu, slope * phase_rate(nu, alpha_x, x, inv_tau))
                }
                None => (1.0, 0.0),
            };
            own_x.push(x);
            if self.speed.is_some() {
                nus.push(nu);
                nu_dots.push(nu_dot);
            }
            self.kernels.forcing_into(x, &mut g);
            own_g.extend_from_slice(&g);
            let last = match &self.speed {
                None => n == n_steps,
                Some(_) => x <= x_end || n == max_steps,
            };
            if last {
                break;
            }
            x += phase_rate(nu, alpha_x, x, inv_tau) * dt;
            n += 1;
        }
        Ok(PhaseCache {
            x: own_x,
            g: own_g,
            nu: nus,
            nu_dot: nu_dots,
        })
    }
}

/// The transformation systems of one rollout, eqs. (9)–(10), given the phase-dependent
/// parts: the forcing regressors g_n = x_n Ψ̄(x_n) (row-major steps × K) and, with a speed
/// profile, ν_n and ν̇_n (empty for the plain DMP, ν ≡ 1).
///
/// The DOFs run in lanes of `L` (padded with zero weights, start and goal), one chunk of
/// lanes at a time through all steps, so each operation is a short fixed-width loop the
/// compiler turns into vector instructions and the chunk's state stays in registers. The
/// forcing f_d = Σ_i w_{d,i} g_i (eq. 4) is summed from +0.0 in kernel order, as in
/// [`forcing`], and every step is an [`EulerStep`], so [`Dmp::step`] agrees bit for bit.
struct Transform<'a> {
    weights: &'a [f64],
    start: &'a [f64],
    goal: &'a [f64],
    gs: &'a [f64],
    nus: &'a [f64],
    nu_dots: &'a [f64],
    k: usize,
    every: usize,
    first_due: usize,
    inv_tau: f64,
    dt: f64,
    alpha_z: f64,
    beta_z: f64,
}

impl Transform<'_> {
    /// DOFs `first .. first + lanes` padded to `width` lanes, for the vector kernels: start,
    /// goal, and the weights kernel-major (w_t[i · width + l] = w_{first + l, i}). The padded
    /// lanes have zero start, goal and weights, so they stay zero.
    #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
    fn padded_chunk(
        &self,
        first: usize,
        lanes: usize,
        width: usize,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let padded = |src: &[f64]| {
            let mut v = vec![0.0; width];
            v[..lanes].copy_from_slice(&src[first..first + lanes]);
            v
        };
        let mut w_t = vec![0.0; self.k * width];
        for l in 0..lanes {
            for i in 0..self.k {
                w_t[i * width + l] = self.weights[(first + l) * self.k + i];
            }
        }
        (padded(self.start), padded(self.goal), w_t)
    }

    /// [`run`](Self::run) compiled for AVX2, which the caller has checked is available.
    #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
    #[target_feature(enable = "avx2")]
    fn run_avx2<const L: usize, const PLAIN: bool>(&self, out: &mut Recorder) {
        self.run::<L, PLAIN>(out)
    }

    #[inline(always)]
    fn run<const L: usize, const PLAIN: bool>(&self, out: &mut Recorder) {
        let Self {
            weights,
            start,
            goal,
            gs,
            nus,
            nu_dots,
            k,
            every,
            first_due,
            inv_tau,
            dt,
            alpha_z,
            beta_z,
        } = *self;
        let dof = start.len();
        let steps = gs.len() / k;
        // At ν ≡ 1 the step coefficients are the same every step (c = 1 · 1/τ exactly).
        let plain = EulerStep::new(inv_tau, dt, alpha_z, beta_z);
        for first in (0..dof).step_by(L) {
            let lanes = L.min(dof - first);
            let (mut y, mut z, mut g) = ([0.0; L], [0.0; L], [0.0; L]);
            // Chunk-local weights, kernel-major: w_t[i][l] = w_{first + l, i}.
            let mut w_t = vec![[0.0; L]; k];
            for l in 0..lanes {
                y[l] = start[first + l];
                g[l] = goal[first + l];
                for (i, w) in w_t.iter_mut().enumerate() {
                    w[l] = weights[(first + l) * k + i];
                }
            }
            // The next step to record and its row (a counter: an integer division per step
            // costs more than the arithmetic of a small DMP).
            let (mut due, mut row) = (first_due, 0usize);
            for (n, g_n) in gs.chunks_exact(k).enumerate() {
                let (nu, nu_dot) = if PLAIN {
                    (1.0, 0.0)
                } else {
                    (nus[n], nu_dots[n])
                };
                let c = nu * inv_tau;
                let mut f = [0.0; L];
                for (w, g_i) in w_t.iter().zip(g_n) {
                    for (f, w) in f.iter_mut().zip(w) {
                        *f += w * g_i;
                    }
                }
                if n == due {
                    due += every;
                    // ẏ = ν z/τ, ż = ν(α_z(β_z(g − y) − z) + f)/τ and ÿ = (ν ż + ν̇ z)/τ,
                    // only where recorded.
                    let (mut yd, mut ydd) = ([0.0; L], [0.0; L]);
                    for l in 0..L {
                        let zd = c * (alpha_z * (beta_z * (g[l] - y[l]) - z[l]) + f[l]);
                        yd[l] = c * z[l];
                        ydd[l] = if PLAIN {
                            zd * inv_tau
                        } else {
                            (nu * zd + nu_dot * z[l]) * inv_tau
                        };
                    }
                    out.record_lanes(first, lanes, row, &y, &yd, &ydd);
                    row += 1;
                }
                if n + 1 == steps {
                    break;
                }
                let euler = if PLAIN {
                    plain
                } else {
                    EulerStep::new(c, dt, alpha_z, beta_z)
                };
                for l in 0..L {
                    euler.apply(&mut y[l], &mut z[l], f[l], g[l]);
                }
            }
            out.chunk_done(lanes, row);
        }
    }
}

/// f_d = Σ_i w_{d,i} g_i (eq. 4) for every DOF, with `weights` D × K row-major, summed from
/// +0.0 in kernel order — the order of the rollout's lane loop ([`Transform`]), so [`Dmp::step`] and
/// [`Dmp::rollout`] agree bit for bit (tested).
#[inline(always)]
pub(crate) fn forcing(weights: &[f64], g: &[f64], out: &mut [f64]) {
    for (o, w) in out.iter_mut().zip(weights.chunks_exact(g.len())) {
        let mut f = 0.0;
        for (wi, gi) in w.iter().zip(g) {
            f += wi * gi;
        }
        *o = f;
    }
}

/// Up to this many DOFs an AVX-512 rollout runs on AVX2 (where the CPU has it) instead of
/// the AVX-512 kernel: faster there (measured in docs/benchmarks.md), the same bits.
#[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
const AVX2_UP_TO_DOFS: usize = 4;

/// One explicit Euler step of eqs. (9)–(10) at speed c = ν/τ, written so that the chain
/// from one step to the next is short:
/// z_{n+1} = (1 − b α_z) z_n − b α_z β_z y_n + (b α_z β_z g + b f_n), y_{n+1} = y_n + b z_n,
/// with b = c dt — algebraically z_n + dt ż_n and y_n + dt ẏ_n. Every path (rollout, cached
/// policy, speed profile, [`Dmp::step`]) uses it, so they agree bit for bit.
#[derive(Debug, Clone, Copy)]
pub(crate) struct EulerStep {
    pub(crate) a: f64,
    pub(crate) b: f64,
    pub(crate) k_y: f64,
}

impl EulerStep {
    #[inline(always)]
    pub(crate) fn new(c: f64, dt: f64, alpha_z: f64, beta_z: f64) -> Self {
        let b = c * dt;
        Self {
            a: 1.0 - b * alpha_z,
            b,
            k_y: b * alpha_z * beta_z,
        }
    }

    #[inline(always)]
    pub(crate) fn apply(&self, y: &mut f64, z: &mut f64, f: f64, g: f64) {
        let drive = self.k_y * g + self.b * f;
        let z_old = *z;
        *z = self.a * z_old - self.k_y * *y + drive;
        *y += self.b * z_old;
    }
}

/// Whether explicit Euler at b = ν dt/τ (its largest value in the run) is stable: the phase
/// step b α_x < 1, and the transformation system's step matrix
/// [[1, b], [−b α_z β_z, 1 − b α_z]] has spectral radius < 1 with b α_z ≤ 1, so that one step
/// resolves the system's time constant (1/α_z in units of τ/ν). Beyond that the rollout
/// overshoots or diverges (a 1 s DMP at dt = 0.2 s ends at 3.3 for a goal of 1).
pub fn check_euler(b: f64, gains: Gains) -> Result<()> {
    let Gains {
        alpha_z,
        beta_z,
        alpha_x,
    } = gains;
    let phase_step = b * alpha_x;
    if phase_step.is_nan() || phase_step >= 1.0 {
        return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "nu * dt / tau",
            requirement: "small enough that nu * alpha_x * dt / tau < 1 (the phase's Euler step; a smaller dt)",
            value: b,
        }));
    }
    // Eigenvalues of the 2 × 2 step matrix: λ² − (2 − bα_z)λ + (1 − bα_z + b²α_zβ_z) = 0.
    let trace = 2.0 - b * alpha_z;
    let det = 1.0 - b * alpha_z + b * b * alpha_z * beta_z;
    let disc = trace * trace - 4.0 * det;
    let radius = if disc >= 0.0 {
        let r = disc.sqrt();
        ((trace + r) / 2.0).abs().max(((trace - r) / 2.0).abs())
    } else {
        det.max(0.0).sqrt()
    };
    let resolved = b * alpha_z <= 1.0 && radius < 1.0;
    if !resolved {
        return Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "nu * dt / tau",
            requirement: "small enough that nu * alpha_z * dt / tau <= 1 and the transformation system's Euler step is stable (a smaller dt, a larger tau, or smaller alpha_z, beta_z)",
            value: b,
        }));
    }
    Ok(())
}

/// ẋ = −ν α_x x/τ (eq. 11), written once so that every integration path agrees bit for bit.
#[inline(always)]
pub(crate) fn phase_rate(nu: f64, alpha_x: f64, x: f64, inv_tau: f64) -> f64 {
    -(nu * alpha_x * x) * inv_tau
}

/// Collects exactly `rows` samples straight into column-major storage (rows × DOF, as
/// nalgebra keeps it), so no transposition is needed at the end.
struct Recorder {
    dof: usize,
    rows: usize,
    time: Vec<f64>,
    phase: Vec<f64>,
    // Written once each before they are read (not zeroed first: that alone costs a tenth
    // of a small rollout); `complete` counts the DOFs whose every sample was written.
    pos: Vec<MaybeUninit<f64>>,
    vel: Vec<MaybeUninit<f64>>,
    acc: Vec<MaybeUninit<f64>>,
    complete: usize,
}

/// The values of `v`, every one of which has been written.
///
/// # Safety
/// Every element of `v` must have been written.
unsafe fn written(v: Vec<MaybeUninit<f64>>) -> Vec<f64> {
    let mut v = std::mem::ManuallyDrop::new(v);
    // SAFETY: `MaybeUninit<f64>` has the layout of `f64`; every element is initialised (the
    // caller's contract); the allocation is handed over whole.
    unsafe { Vec::from_raw_parts(v.as_mut_ptr().cast::<f64>(), v.len(), v.capacity()) }
}

/// `m`'s storage as `n` values not yet written (its old values are overwritten before they
/// are read), grown only when it holds fewer than `n`.
fn reclaim(m: &mut DMatrix<f64>, n: usize) -> Vec<MaybeUninit<f64>> {
    let v: Vec<f64> = std::mem::replace(m, DMatrix::zeros(0, 0)).data.into();
    let mut v = std::mem::ManuallyDrop::new(v);
    // SAFETY: `MaybeUninit<f64>` has the layout of `f64`; the allocation is handed over
    // whole with its length and capacity.
    let mut u = unsafe {
        Vec::from_raw_parts(
            v.as_mut_ptr().cast::<MaybeUninit<f64>>(),
            v.len(),
            v.capacity(),
        )
    };
    u.clear();
    u.reserve_exact(n);
    // SAFETY: the capacity is at least `n` and `MaybeUninit` needs no initialisation.
    unsafe { u.set_len(n) };
    u
}

impl Recorder {
    /// A recorder of `rows` samples of `dof` DOFs into the storage of `plan` (taken from
    /// it; what it held is overwritten).
    fn reusing(dof: usize, rows: usize, plan: &mut Plan) -> Self {
        let (mut time, mut phase) = (
            std::mem::take(&mut plan.time),
            std::mem::take(&mut plan.phase),
        );
        time.clear();
        phase.clear();
        Self {
            dof,
            rows,
            time,
            phase,
            pos: reclaim(&mut plan.position, rows * dof),
            vel: reclaim(&mut plan.velocity, rows * dof),
            acc: reclaim(&mut plan.acceleration, rows * dof),
            complete: 0,
        }
    }

    /// Notes that a chunk of `lanes` DOFs recorded `recorded` samples each (all of them
    /// when it equals `rows`).
    #[inline(always)]
    fn chunk_done(&mut self, lanes: usize, recorded: usize) {
        if recorded == self.rows {
            self.complete += lanes;
        }
    }

    /// Records DOFs `first .. first + lanes` of sample `r` from the lanes of a chunk.
    #[inline(always)]
    fn record_lanes<const L: usize>(
        &mut self,
        first: usize,
        lanes: usize,
        r: usize,
        y: &[f64; L],
        yd: &[f64; L],
        ydd: &[f64; L],
    ) {
        let rows = self.rows;
        let block = first * rows..(first + lanes) * rows;
        let (pos, vel, acc) = (
            &mut self.pos[block.clone()],
            &mut self.vel[block.clone()],
            &mut self.acc[block],
        );
        if lanes == L {
            // A full chunk: a constant trip count, unrolled with the lanes in registers.
            for l in 0..L {
                pos[l * rows + r] = MaybeUninit::new(y[l]);
                vel[l * rows + r] = MaybeUninit::new(yd[l]);
                acc[l * rows + r] = MaybeUninit::new(ydd[l]);
            }
        } else {
            for l in 0..lanes {
                pos[l * rows + r] = MaybeUninit::new(y[l]);
                vel[l * rows + r] = MaybeUninit::new(yd[l]);
                acc[l * rows + r] = MaybeUninit::new(ydd[l]);
            }
        }
    }

    fn finish(self) -> Plan {
        debug_assert_eq!(self.time.len(), self.rows);
        // Each chunk records every due step of its DOFs, and the chunks cover every DOF
        // once; a miscount here is a bug in this module, not bad input.
        assert_eq!(self.complete, self.dof, "a rollout left samples unrecorded");
        // SAFETY: every DOF's `rows` samples were written (just checked).
        let (pos, vel, acc) = unsafe { (written(self.pos), written(self.vel), written(self.acc)) };
        Plan {
            position: DMatrix::from_vec(self.rows, self.dof, pos),
            velocity: DMatrix::from_vec(self.rows, self.dof, vel),
            acceleration: DMatrix::from_vec(self.rows, self.dof, acc),
            time: self.time,
            phase: self.phase,
        }
    }
}

/// A rollout with a NaN or infinite sample is an error naming the first one (e.g. a DMP
/// with huge weights or goals overflows).
pub(crate) fn check_plan(plan: &Plan, isa: Isa) -> Result<()> {
    for (what, m) in [
        ("position", &plan.position),
        ("velocity", &plan.velocity),
        ("acceleration", &plan.acceleration),
    ] {
        // A contiguous pass first (the common case: all finite); only a plan that fails it
        // is searched row-major, so that the earliest sample is named.
        if crate::simd::all_finite(isa, m.as_slice()) {
            continue;
        }
        for r in 0..m.nrows() {
            if let Some(d) = (0..m.ncols()).find(|&d| !m[(r, d)].is_finite()) {
                return Err(PolicyError::NonFiniteRollout {
                    what,
                    sample: r,
                    time: plan.time[r],
                    dof: d,
                });
            }
        }
    }
    Ok(())
}

/// θ-independent parts of a rollout at fixed timing: the phase x_n at every Euler step,
/// the forcing regressors x_n Ψ̄(x_n), row-major steps × K, and with a speed profile ν_n
/// and ν̇_n (empty for the plain DMP, ν ≡ 1).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PhaseCache {
    pub(crate) x: Vec<f64>,
    pub(crate) g: Vec<f64>,
    pub(crate) nu: Vec<f64>,
    pub(crate) nu_dot: Vec<f64>,
}

impl PhaseCache {
    /// The cache for `dmp` (its τ, α_x, kernels and speed profile) at `sampling`: the phase
    /// pass of [`Dmp::integrate`] itself, with its checks, so cached and uncached rollouts
    /// agree bit for bit.
    pub(crate) fn new(dmp: &Dmp, sampling: &Sampling) -> Result<Self> {
        let (n_steps, max_steps, x_end) = dmp.schedule(sampling, dmp.dof())?;
        dmp.phase_pass(sampling.dt, n_steps, max_steps, x_end)
    }
}

#[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
mod avx2;

/// The transformation systems on AVX-512, written with its intrinsics: the state of up to
/// 8·V DOFs in V registers per quantity, and the recorded samples written as whole runs of
/// each DOF's column through 8 × 8 transposes of a tile of 8 steps. Every arithmetic
/// operation is the one [`Transform::run`] performs, in the same order and without fused
/// multiply-adds, so the results are the same bits (tested).
#[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
mod avx512 {
    use super::{EulerStep, Recorder, Transform};
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;

    /// Steps of recorded samples held before they are written out.
    const TILE: usize = 8;

    /// Columns 8j .. 8j + 8 of the 8 tile rows, transposed: result[l][t] = tile[t][8j + l]
    /// (24 shuffles).
    macro_rules! transpose {
        ($tile:expr, $j:expr) => {{
            let (tile, j): (&[[f64; 16]; TILE], usize) = ($tile, $j);
            // SAFETY: each load reads 8 values of a row of 16.
            let r: [__m512d; 8] = std::array::from_fn(|t| unsafe {
                _mm512_loadu_pd(tile[t][8 * j..8 * j + 8].as_ptr())
            });
            // Rows paired: even lanes of (r0, r1) interleaved, odd lanes, and so on.
            let p = [
                _mm512_unpacklo_pd(r[0], r[1]),
                _mm512_unpackhi_pd(r[0], r[1]),
                _mm512_unpacklo_pd(r[2], r[3]),
                _mm512_unpackhi_pd(r[2], r[3]),
                _mm512_unpacklo_pd(r[4], r[5]),
                _mm512_unpackhi_pd(r[4], r[5]),
                _mm512_unpacklo_pd(r[6], r[7]),
                _mm512_unpackhi_pd(r[6], r[7]),
            ];
            // Quads of rows: u[m] holds lanes (m, m + 4) of rows 0–3, v[m] of rows 4–7.
            let lo = _mm512_set_epi64(13, 12, 5, 4, 9, 8, 1, 0);
            let hi = _mm512_set_epi64(15, 14, 7, 6, 11, 10, 3, 2);
            let u = [
                _mm512_permutex2var_pd(p[0], lo, p[2]),
                _mm512_permutex2var_pd(p[1], lo, p[3]),
                _mm512_permutex2var_pd(p[0], hi, p[2]),
                _mm512_permutex2var_pd(p[1], hi, p[3]),
            ];
            let v = [
                _mm512_permutex2var_pd(p[4], lo, p[6]),
                _mm512_permutex2var_pd(p[5], lo, p[7]),
                _mm512_permutex2var_pd(p[4], hi, p[6]),
                _mm512_permutex2var_pd(p[5], hi, p[7]),
            ];
            let first = _mm512_set_epi64(11, 10, 9, 8, 3, 2, 1, 0);
            let second = _mm512_set_epi64(15, 14, 13, 12, 7, 6, 5, 4);
            [
                _mm512_permutex2var_pd(u[0], first, v[0]),
                _mm512_permutex2var_pd(u[1], first, v[1]),
                _mm512_permutex2var_pd(u[2], first, v[2]),
                _mm512_permutex2var_pd(u[3], first, v[3]),
                _mm512_permutex2var_pd(u[0], second, v[0]),
                _mm512_permutex2var_pd(u[1], second, v[1]),
                _mm512_permutex2var_pd(u[2], second, v[2]),
                _mm512_permutex2var_pd(u[3], second, v[3]),
            ]
        }};
    }

    /// Writes the first `filled` rows of the tile (y, ẏ, ÿ) to DOFs `first .. first +
    /// lanes`, samples `row ..`: each full block of 8 lanes of a full tile by an 8 × 8
    /// transpose, the rest value by value. A macro, so that it is part of the loop's own
    /// function: a call would send the loop's registers through memory every step.
    macro_rules! flush {
        ($tile:expr, $filled:expr, $first:expr, $lanes:expr, $row:expr, $out:expr) => {{
            let (tile, filled, first, lanes, row) = (&$tile, $filled, $first, $lanes, $row);
            let out: &mut Recorder = $out;
            let rows = out.rows;
            for (q, buf) in [&mut out.pos, &mut out.vel, &mut out.acc]
                .into_iter()
                .enumerate()
            {
                let t = &tile[q];
                for j in 0..V {
                    let (lo, hi) = (8 * j, (8 * j + 8).min(lanes));
                    if filled == TILE && hi == lo + 8 {
                        let cols = transpose!(t, j);
                        for (l, col) in cols.iter().enumerate() {
                            let start = (first + lo + l) * rows + row;
                            let dst = &mut buf[start..start + TILE];
                            // SAFETY: `dst` holds exactly 8 values.
                            unsafe { _mm512_storeu_pd(dst.as_mut_ptr().cast::<f64>(), *col) };
                        }
                    } else {
                        for l in lo..hi {
                            let start = (first + l) * rows + row;
                            for (dst, src) in buf[start..start + filled].iter_mut().zip(t) {
                                *dst = MaybeUninit::new(src[l]);
                            }
                        }
                    }
                }
            }
        }};
    }

    /// Runs `job` into `out`, chunks of 8·`V` DOFs at a time.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn run<const V: usize, const PLAIN: bool>(
        job: &Transform<'_>,
        out: &mut Recorder,
    ) {
        let dof = job.start.len();
        let width = 8 * V;
        for first in (0..dof).step_by(width) {
            let lanes = width.min(dof - first);
            // SAFETY: the caller guarantees AVX-512F.
            unsafe { chunk::<V, PLAIN>(job, first, lanes, out) };
        }
    }

    #[target_feature(enable = "avx512f")]
    unsafe fn chunk<const V: usize, const PLAIN: bool>(
        job: &Transform<'_>,
        first: usize,
        lanes: usize,
        out: &mut Recorder,
    ) {
        let Transform {
            gs,
            nus,
            nu_dots,
            k,
            every,
            first_due,
            inv_tau,
            dt,
            alpha_z,
            beta_z,
            ..
        } = *job;
        let steps = gs.len() / k;
        let (y0, g0, w_t) = job.padded_chunk(first, lanes, 8 * V);
        // SAFETY (every block below): loads and stores stay within the vectors and arrays
        // they name (all 8·V wide per row, checked by slicing); the CPU has AVX-512F (this
        // function's contract). The state lives in named registers (lane blocks 0 and 1;
        // block 1 unused when V = 1), so nothing round-trips through memory per step.
        let load = |v: &[f64], j: usize| unsafe { _mm512_loadu_pd(v[8 * j..8 * j + 8].as_ptr()) };
        let two = V == 2;
        let zero = _mm512_setzero_pd();
        let (mut y0, mut y1) = (load(&y0, 0), if two { load(&y0, 1) } else { zero });
        let (g0, g1) = (load(&g0, 0), if two { load(&g0, 1) } else { zero });
        let (mut z0, mut z1) = (zero, zero);
        let (az, bz) = (_mm512_set1_pd(alpha_z), _mm512_set1_pd(beta_z));
        let inv = _mm512_set1_pd(inv_tau);
        let plain = EulerStep::new(inv_tau, dt, alpha_z, beta_z);
        let plain_ky = _mm512_set1_pd(plain.k_y);
        let (plain_kyg0, plain_kyg1) = (_mm512_mul_pd(plain_ky, g0), _mm512_mul_pd(plain_ky, g1));
        let mut tile = [[[0.0f64; 16]; TILE]; 3];
        let (mut filled, mut row) = (0usize, 0usize);
        let mut due = first_due;
        let w_rows = &w_t[..k * 8 * V];
        for n in 0..steps {
            let (nu, nu_dot) = if PLAIN {
                (1.0, 0.0)
            } else {
                (nus[n], nu_dots[n])
            };
            let c = nu * inv_tau;
            let g_n = &gs[n * k..(n + 1) * k];
            let (mut f0, mut f1) = (zero, zero);
            for (w, gi) in w_rows.chunks_exact(8 * V).zip(g_n) {
                let gi = _mm512_set1_pd(*gi);
                f0 = _mm512_add_pd(f0, _mm512_mul_pd(load(w, 0), gi));
                if two {
                    f1 = _mm512_add_pd(f1, _mm512_mul_pd(load(w, 1), gi));
                }
            }
            if n == due {
                due += every;
                let (cv, nuv, nudv) = (
                    _mm512_set1_pd(c),
                    _mm512_set1_pd(nu),
                    _mm512_set1_pd(nu_dot),
                );
                // zd = c (α_z (β_z (g − y) − z) + f); ẏ = c z; ÿ = (ν zd + ν̇ z)/τ.
                let rates = |y: __m512d, z: __m512d, g: __m512d, f: __m512d| {
                    let e = _mm512_sub_pd(_mm512_mul_pd(bz, _mm512_sub_pd(g, y)), z);
                    let zd = _mm512_mul_pd(cv, _mm512_add_pd(_mm512_mul_pd(az, e), f));
                    let yd = _mm512_mul_pd(cv, z);
                    // At ν ≡ 1, ÿ = ż/τ (as in the portable path).
                    let ydd = if PLAIN {
                        _mm512_mul_pd(zd, inv)
                    } else {
                        _mm512_mul_pd(
                            _mm512_add_pd(_mm512_mul_pd(nuv, zd), _mm512_mul_pd(nudv, z)),
                            inv,
                        )
                    };
                    (yd, ydd)
                };
                let (yd0, ydd0) = rates(y0, z0, g0, f0);
                // SAFETY: see above.
                unsafe {
                    _mm512_storeu_pd(tile[0][filled][..8].as_mut_ptr(), y0);
                    _mm512_storeu_pd(tile[1][filled][..8].as_mut_ptr(), yd0);
                    _mm512_storeu_pd(tile[2][filled][..8].as_mut_ptr(), ydd0);
                }
                if two {
                    let (yd1, ydd1) = rates(y1, z1, g1, f1);
                    // SAFETY: see above.
                    unsafe {
                        _mm512_storeu_pd(tile[0][filled][8..].as_mut_ptr(), y1);
                        _mm512_storeu_pd(tile[1][filled][8..].as_mut_ptr(), yd1);
                        _mm512_storeu_pd(tile[2][filled][8..].as_mut_ptr(), ydd1);
                    }
                }
                filled += 1;
                if filled == TILE {
                    flush!(tile, filled, first, lanes, row, &mut *out);
                    row += TILE;
                    filled = 0;
                }
            }
            if n + 1 == steps {
                break;
            }
            let euler = if PLAIN {
                plain
            } else {
                EulerStep::new(c, dt, alpha_z, beta_z)
            };
            let (a, b, k_y) = (
                _mm512_set1_pd(euler.a),
                _mm512_set1_pd(euler.b),
                _mm512_set1_pd(euler.k_y),
            );
            // drive = k_y g + b f; z' = a z − k_y y + drive; y' = y + b z. At ν ≡ 1, k_y g
            // is the same product every step, formed once.
            let step = |y: &mut __m512d, z: &mut __m512d, kyg: __m512d, f: __m512d| {
                let drive = _mm512_add_pd(kyg, _mm512_mul_pd(b, f));
                let z_old = *z;
                *z = _mm512_add_pd(
                    _mm512_sub_pd(_mm512_mul_pd(a, z_old), _mm512_mul_pd(k_y, *y)),
                    drive,
                );
                *y = _mm512_add_pd(*y, _mm512_mul_pd(b, z_old));
            };
            let (kyg0, kyg1) = if PLAIN {
                (plain_kyg0, plain_kyg1)
            } else {
                (_mm512_mul_pd(k_y, g0), _mm512_mul_pd(k_y, g1))
            };
            step(&mut y0, &mut z0, kyg0, f0);
            if two {
                step(&mut y1, &mut z1, kyg1, f1);
            }
        }
        if filled > 0 {
            flush!(tile, filled, first, lanes, row, &mut *out);
        }
        out.chunk_done(lanes, row + filled);
    }
}
