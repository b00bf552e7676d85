//! Running a DMP or a pose DMP step by step in a control loop, with a goal that may change
//! during the motion and coupling terms that act on it as it runs.
//!
//! [`Runner`] integrates the same equations with the same explicit Euler steps as the
//! rollouts ([`crate::dmp`], [`crate::pose`]), so without couplings and with the goal
//! unchanged it reproduces a rollout bit for bit (tested). On top of them:
//!
//! - **Goal change.** The goal g the transformation system sees is filtered towards the
//!   target g* set by [`Runner::set_goal`]: τ ġ = α_g (g* − g) (and for the orientation
//!   goal, τ ġ_q = α_g ½ 2 log(g*_q ⊗ ḡ_q) ⊗ g_q), so a new target mid-motion changes the
//!   acceleration continuously and the velocity has no jump. α_g = α_z/2 by default
//!   ([`Runner::with_goal_gain`]).
//! - **Coupling terms** ([`Coupling`]): an extra acceleration C added to the position
//!   transformation system, τ ż = ν (α_z (β_z (g − y) − z) + f(x) + C), and a time scale
//!   s ∈ (0, 1] multiplying ν everywhere (phase, position and orientation), so a coupling
//!   can slow the whole movement. [`TemporalCoupling`] slows it while the tracking error is
//!   large (Ijspeert et al., Neural Computation 2013, s = 1/(1 + α_e ε²));
//!   [`ObstacleAvoidance`] steers around a point obstacle (Hoffmann et al., ICRA 2009).

use crate::dmp::{Dmp, EulerStep, Gains, forcing, phase_rate};
use crate::error::{PolicyError, Result, finite, positive, same};
use crate::pose::{PoseDmp, orientation_advance, orientation_rates, unit};
use crate::quat::{self, Quat};

/// What a coupling term sees at each step, before the step is taken.
#[derive(Debug, Clone, Copy)]
pub struct CouplingInput<'a> {
    /// Time since the start, s.
    pub t: f64,
    /// Phase x.
    pub x: f64,
    /// Positions y, one per DOF (x, y, z for a pose DMP).
    pub y: &'a [f64],
    /// Velocities ẏ = ν z/τ.
    pub yd: &'a [f64],
}

/// A term coupled into a running DMP: an acceleration added to the position
/// transformation system, and a factor on its speed. Both default to no effect.
pub trait Coupling {
    /// Adds the coupling acceleration C (in the forcing term's units, τ² m/s² for
    /// positions in m) to `out`, one entry per DOF.
    fn add_acceleration(&mut self, _input: &CouplingInput<'_>, _out: &mut [f64]) {}

    /// A factor s ∈ (0, 1] on ν: the phase, the positions and the orientation all run s
    /// times as fast (1 = unchanged).
    fn time_scale(&mut self, _input: &CouplingInput<'_>) -> f64 {
        1.0
    }
}

/// Temporal coupling (Ijspeert et al. 2013): while the robot lags its command by ε =
/// ‖y − ỹ‖ (ỹ the measured position), the whole movement runs at s = 1/(1 + α_e ε²), so
/// the phase all but stops while the error is large and resumes as the robot catches up.
#[derive(Debug, Clone, PartialEq)]
pub struct TemporalCoupling {
    /// α_e, 1/(units of y)².
    pub alpha_e: f64,
    /// The measured positions ỹ, updated by the control loop before each step.
    pub measured: Vec<f64>,
}

impl Coupling for TemporalCoupling {
    fn time_scale(&mut self, input: &CouplingInput<'_>) -> f64 {
        let e2: f64 = input
            .y
            .iter()
            .zip(&self.measured)
            .map(|(y, m)| (y - m) * (y - m))
            .sum();
        1.0 / (1.0 + self.alpha_e * e2)
    }
}

/// Obstacle avoidance for three positions (Hoffmann et al. 2009): C = γ R ẏ φ exp(−β φ),
/// with φ the angle between ẏ and the direction o − y to the obstacle o and R the rotation
/// by π/2 about (o − y) × ẏ. C is perpendicular to ẏ: it turns the motion away from the
/// obstacle without braking it, most strongly when heading straight at it.
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleAvoidance {
    /// The obstacle o.
    pub obstacle: [f64; 3],
    /// γ, the strength.
    pub gamma: f64,
    /// β, how fast the effect falls with the angle.
    pub beta: f64,
}

impl ObstacleAvoidance {
    /// C at position `y` moving at `yd` (zero when not moving, or when moving exactly at
    /// or away from the obstacle, where the turn's direction is undefined).
    pub fn acceleration(&self, y: &[f64; 3], yd: &[f64; 3]) -> [f64; 3] {
        let d = [
            self.obstacle[0] - y[0],
            self.obstacle[1] - y[1],
            self.obstacle[2] - y[2],
        ];
        let r = cross(&d, yd);
        let (nd, nv, nr) = (norm3(&d), norm3(yd), norm3(&r));
        if nd == 0.0 || nv == 0.0 || nr == 0.0 {
            return [0.0; 3];
        }
        let cos = (dot3(&d, yd) / (nd * nv)).clamp(-1.0, 1.0);
        let phi = cos.acos();
        // R ẏ: ẏ turned by π/2 about the unit axis r̂ ⟂ ẏ, i.e. r̂ × ẏ.
        let axis = [r[0] / nr, r[1] / nr, r[2] / nr];
        let turned = cross(&axis, yd);
        let k = self.gamma * phi * (-self.beta * phi).exp();
        [k * turned[0], k * turned[1], k * turned[2]]
    }
}

impl Coupling for ObstacleAvoidance {
    fn add_acceleration(&mut self, input: &CouplingInput<'_>, out: &mut [f64]) {
        if input.y.len() < 3 || out.len() < 3 {
            return;
        }
        let y = [input.y[0], input.y[1], input.y[2]];
        let yd = [input.yd[0], input.yd[1], input.yd[2]];
        let c = self.acceleration(&y, &yd);
        for j in 0..3 {
            out[j] += c[j];
        }
    }
}

fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm3(a: &[f64; 3]) -> f64 {
    dot3(a, a).sqrt()
}

/// The orientation part of a running pose DMP.
#[derive(Debug, Clone)]
struct Orientation {
    weights: Vec<f64>,
    q: Quat,
    eta: [f64; 3],
    goal: Quat,
    target: Quat,
}

/// A DMP or pose DMP integrated one step at a time (see the module docs).
#[derive(Debug, Clone)]
pub struct Runner {
    dmp: Dmp,
    weights: Vec<f64>,
    t: f64,
    x: f64,
    y: Vec<f64>,
    z: Vec<f64>,
    goal: Vec<f64>,
    target: Vec<f64>,
    alpha_g: f64,
    orientation: Option<Orientation>,
    psi: Vec<f64>,
    speed_psi: Vec<f64>,
    speed_dpsi: Vec<f64>,
    coupled: Vec<f64>,
    yd: Vec<f64>,
}

impl Runner {
    /// A runner for `dmp` at its start (x = 1, y = y₀, z = 0).
    pub fn new(dmp: &Dmp) -> Self {
        let d = dmp.dof();
        let m = dmp.speed().map_or(0, |s| s.kernels().len());
        Self {
            t: 0.0,
            x: 1.0,
            y: dmp.start().to_vec(),
            z: vec![0.0; d],
            goal: dmp.goal().to_vec(),
            target: dmp.goal().to_vec(),
            alpha_g: dmp.gains().alpha_z / 2.0,
            orientation: None,
            psi: vec![0.0; dmp.n_kernels()],
            speed_psi: vec![0.0; m],
            speed_dpsi: vec![0.0; m],
            coupled: vec![0.0; d],
            yd: vec![0.0; d],
            weights: dmp.theta().as_slice().to_vec(),
            dmp: dmp.clone(),
        }
    }

    /// A runner for a pose DMP at its start.
    pub fn pose(dmp: &PoseDmp) -> Self {
        let mut r = Self::new(dmp.position());
        let w = dmp.orientation_weights();
        r.orientation = Some(Orientation {
            weights: (0..3)
                .flat_map(|i| w.row(i).iter().copied().collect::<Vec<_>>())
                .collect(),
            q: dmp.orientation_start(),
            eta: [0.0; 3],
            goal: dmp.orientation_goal(),
            target: dmp.orientation_goal(),
        });
        r
    }

    /// Sets α_g (> 0) of the goal filter τ ġ = α_g (g* − g).
    pub fn with_goal_gain(mut self, alpha_g: f64) -> Result<Self> {
        self.alpha_g = positive("alpha_g", alpha_g)?;
        Ok(self)
    }

    /// Sets a new position goal target g*, which the goal the DMP sees approaches
    /// smoothly.
    pub fn set_goal(&mut self, goal: &[f64]) -> Result<()> {
        same("goal length", self.y.len(), goal.len())?;
        finite("goal", goal)?;
        self.target.copy_from_slice(goal);
        Ok(())
    }

    /// Sets a new orientation goal target (a pose runner only).
    pub fn set_orientation_goal(&mut self, goal: Quat) -> Result<()> {
        let q = unit("orientation goal", 0, &goal)?;
        match &mut self.orientation {
            Some(o) => {
                o.target = q;
                Ok(())
            }
            None => Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                name: "orientation goal",
                requirement: "set on a pose DMP's runner (Runner::pose)",
                value: f64::NAN,
            })),
        }
    }

    /// Advances by one explicit Euler step of `dt` with the coupling terms `couplings`
    /// (none: the rollout's own step).
    pub fn step(&mut self, dt: f64, couplings: &mut [&mut dyn Coupling]) {
        let inv_tau = 1.0 / self.dmp.tau();
        let Gains {
            alpha_z,
            beta_z,
            alpha_x,
        } = self.dmp.gains();
        let nu0 = match self.dmp.speed() {
            Some(s) => {
                s.nu_and_slope(self.x, &mut self.speed_psi, &mut self.speed_dpsi)
                    .0
            }
            None => 1.0,
        };
        for (v, z) in self.yd.iter_mut().zip(&self.z) {
            *v = nu0 * inv_tau * z;
        }
        let input = CouplingInput {
            t: self.t,
            x: self.x,
            y: &self.y,
            yd: &self.yd,
        };
        let mut scale = 1.0;
        self.coupled.iter_mut().for_each(|c| *c = 0.0);
        for c in couplings.iter_mut() {
            scale *= c.time_scale(&input);
            c.add_acceleration(&input, &mut self.coupled);
        }
        let nu = nu0 * scale;
        self.dmp.kernels().forcing_into(self.x, &mut self.psi);
        let euler = EulerStep::new(nu * inv_tau, dt, alpha_z, beta_z);
        let k = self.psi.len();
        for d in 0..self.y.len() {
            let mut f = [0.0];
            forcing(&self.weights[d * k..(d + 1) * k], &self.psi, &mut f);
            euler.apply(
                &mut self.y[d],
                &mut self.z[d],
                f[0] + self.coupled[d],
                self.goal[d],
            );
        }
        if let Some(o) = &mut self.orientation {
            let (eta_dot, omega) = orientation_rates(
                &o.weights,
                &self.psi,
                &o.goal,
                &o.q,
                &o.eta,
                nu * inv_tau,
                alpha_z,
                beta_z,
            );
            orientation_advance(&mut o.q, &mut o.eta, &omega, &eta_dot, dt);
            if o.goal != o.target {
                let r = quat::difference(&o.target, &o.goal);
                let a = dt * self.alpha_g * inv_tau;
                o.goal = quat::rotate(&[a * r[0], a * r[1], a * r[2]], &o.goal);
            }
        }
        for (g, target) in self.goal.iter_mut().zip(&self.target) {
            if g != target {
                *g += dt * self.alpha_g * inv_tau * (target - *g);
            }
        }
        self.x += phase_rate(nu, alpha_x, self.x, inv_tau) * dt;
        self.t += dt;
    }

    /// Time since the start, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The phase x.
    pub fn phase(&self) -> f64 {
        self.x
    }

    /// The positions y.
    pub fn position(&self) -> &[f64] {
        &self.y
    }

    /// The velocities ẏ = ν z/τ at the current phase (without the coupling's time scale).
    pub fn velocity(&self) -> Vec<f64> {
        let nu = self.dmp.speed().map_or(1.0, |s| s.nu(self.x));
        self.z.iter().map(|z| nu / self.dmp.tau() * z).collect()
    }

    /// The goal the transformation system sees now (filtered towards the target).
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }

    /// The orientation (a pose runner), unit by construction.
    pub fn orientation(&self) -> Option<Quat> {
        self.orientation.as_ref().map(|o| o.q)
    }

    /// The orientation goal the system sees now (a pose runner).
    pub fn orientation_goal(&self) -> Option<Quat> {
        self.orientation.as_ref().map(|o| o.goal)
    }

    /// The angular velocity ω = ν η/τ (a pose runner).
    pub fn angular_velocity(&self) -> Option<[f64; 3]> {
        let nu = self.dmp.speed().map_or(1.0, |s| s.nu(self.x));
        let c = nu / self.dmp.tau();
        self.orientation
            .as_ref()
            .map(|o| [c * o.eta[0], c * o.eta[1], c * o.eta[2]])
    }
}
