//! A speed-profile DMP rolled out fast: ν(x) and the forcing term f(x) tabulated over
//! u = −ln x for cubic Hermite interpolation, integrated by explicit Euler until the phase
//! crosses an end value, and recorded at every step (see [`SpeedPolicy::with_phase_end`](crate::SpeedPolicy::with_phase_end)).
//!
//! The formulation is the paper's eqs. (9)–(11) with ν(x) = max(ν_min, 1 + vᵀΨ̄(x)) of eq.
//! (12): per Euler step of length dt, in this order, τż = ν(α_z(β_z(g − y) − z) + f(x)),
//! y += (ν dt/τ) z with the old z, x −= (ν dt/τ) α_x x; the recorded velocity is
//! ẏ = νz/τ and the acceleration is the difference of consecutive velocities over dt.

use crate::dmp::Gains;
use crate::{Dmp, Kernels, PolicyError};
use direx_core::{Params, Plan};
use nalgebra::DMatrix;

/// Nodes per unit of u = −ln x in [`PhaseTable`].
const NODES_PER_U: f64 = 256.0;

/// Normalised kernel activations Ψ̄_i(x) and their derivatives dΨ̄_i/dx into `psi`, `dpsi`.
pub(crate) fn normalised_with_slope(kernels: &Kernels, x: f64, psi: &mut [f64], dpsi: &mut [f64]) {
    let (c, h) = (kernels.centers(), kernels.widths());
    let mut top = f64::NEG_INFINITY;
    for ((p, ci), hi) in psi.iter_mut().zip(c).zip(h) {
        *p = -hi * (x - ci) * (x - ci);
        top = top.max(*p);
    }
    let mut sum = 0.0;
    for p in psi.iter_mut() {
        *p = (*p - top).exp();
        sum += *p;
    }
    let mut mean = 0.0;
    for (((p, d), ci), hi) in psi.iter_mut().zip(dpsi.iter_mut()).zip(c).zip(h) {
        *p /= sum;
        *d = -2.0 * hi * (x - ci);
        mean += *p * *d;
    }
    for (p, d) in psi.iter().zip(dpsi.iter_mut()) {
        *d = p * (*d - mean);
    }
}

/// Functions of the phase x tabulated for cubic Hermite interpolation over u = −ln x, with
/// exact slopes: on [0, `u_max`] at 256 nodes per unit of u (the error is below 1e-8 for
/// normalised kernels, far below the Euler step's). Outside the table the caller
/// evaluates exactly.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PhaseTable {
    channels: usize,
    nodes: usize,
    /// Node-major: values of every channel at node 0, then node 1, …
    values: Vec<f64>,
    /// d/du of the same, node-major.
    slopes: Vec<f64>,
}

impl PhaseTable {
    /// Tabulates `channels` functions given by `f(x, values, d_values_dx)`.
    pub(crate) fn new(
        channels: usize,
        u_max: f64,
        mut f: impl FnMut(f64, &mut [f64], &mut [f64]),
    ) -> Self {
        let nodes = (u_max * NODES_PER_U).ceil() as usize + 1;
        let mut values = vec![0.0; nodes * channels];
        let mut slopes = vec![0.0; nodes * channels];
        for n in 0..nodes {
            let u = n as f64 / NODES_PER_U;
            let x = (-u).exp();
            let (v, s) = (
                &mut values[n * channels..(n + 1) * channels],
                &mut slopes[n * channels..(n + 1) * channels],
            );
            f(x, v, s);
            // d/du = (dx/du) d/dx = −x d/dx.
            s.iter_mut().for_each(|d| *d *= -x);
        }
        Self {
            channels,
            nodes,
            values,
            slopes,
        }
    }

    /// The node interval holding u and the position in it, or `None` outside the table.
    #[inline(always)]
    pub(crate) fn locate(&self, u: f64) -> Option<(usize, f64)> {
        let s = u * NODES_PER_U;
        if s.is_nan() || s < 0.0 {
            return None;
        }
        let n = s as usize;
        (n + 1 < self.nodes).then_some((n, s - n as f64))
    }

    /// Channel `c` at node `n`: (value, slope per node spacing).
    #[inline(always)]
    pub(crate) fn node(&self, n: usize, c: usize) -> (f64, f64) {
        let i = n * self.channels + c;
        (self.values[i], self.slopes[i] / NODES_PER_U)
    }

    /// Σ_c w_c · channel c at node `n`: (value, slope per node spacing).
    #[inline(always)]
    pub(crate) fn combined(&self, n: usize, w: &[f64]) -> (f64, f64) {
        let i = n * self.channels;
        let v = &self.values[i..i + self.channels];
        let s = &self.slopes[i..i + self.channels];
        let (mut a, mut b) = (0.0, 0.0);
        for ((wc, vc), sc) in w.iter().zip(v).zip(s) {
            a += wc * vc;
            b += wc * sc;
        }
        (a, b / NODES_PER_U)
    }
}

/// Cubic Hermite interpolation at t ∈ [0, 1] between (v0, s0) and (v1, s1), slopes per unit t.
#[inline(always)]
pub(crate) fn hermite(t: f64, (v0, s0): (f64, f64), (v1, s1): (f64, f64)) -> f64 {
    let t2 = t * t;
    let t3 = t2 * t;
    (2.0 * t3 - 3.0 * t2 + 1.0) * v0
        + (t3 - 2.0 * t2 + t) * s0
        + (-2.0 * t3 + 3.0 * t2) * v1
        + (t3 - t2) * s1
}

/// Where a phase-ended plan stops: when the phase first reaches `end_phase` (the crossing
/// time interpolated between steps), after which the plan goes on for `settle` seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseEnd {
    /// The phase x at which the motion counts as ended, in (0, 1).
    pub end_phase: f64,
    /// Seconds recorded after the end (e.g. for a liquid to settle).
    pub settle: f64,
}

/// The tables of a phase-ended speed policy.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Tables {
    /// The forcing term f_d(x) of each DOF.
    forcing: PhaseTable,
    /// Ψ̄_j(x) of the speed kernels.
    speed: PhaseTable,
    pub(crate) end: PhaseEnd,
}

impl Tables {
    /// The tables for `dmp`'s forcing term and the speed `kernels`, deep enough for the
    /// slowest end (ν_min) plus the settling time at a fast speed.
    pub(crate) fn new(dmp: &Dmp, kernels: &Kernels, end: PhaseEnd) -> Result<Self, PolicyError> {
        direx_core::validate::require(
            "end_phase",
            "in (1e-4, 1)",
            end.end_phase,
            end.end_phase > 1e-4 && end.end_phase < 1.0,
        )?;
        direx_core::validate::require(
            "settle",
            "in [0, 60]",
            end.settle,
            (0.0..=60.0).contains(&end.settle),
        )?;
        let gains = dmp.gains();
        let u_max = -end.end_phase.ln() + gains.alpha_x * 8.0 * end.settle / dmp.tau() + 1.0;
        let weights = dmp.weights();
        let dof = dmp.dof();
        let shape = dmp.kernels();
        let k = shape.len();
        let (mut p, mut d) = (vec![0.0; k], vec![0.0; k]);
        let forcing = PhaseTable::new(dof, u_max, |x, v, s| {
            normalised_with_slope(shape, x, &mut p, &mut d);
            for j in 0..dof {
                let (mut f, mut df) = (0.0, 0.0);
                for i in 0..k {
                    let w = weights[(j, i)];
                    f += w * p[i];
                    df += w * (p[i] + x * d[i]);
                }
                v[j] = x * f;
                s[j] = df;
            }
        });
        let speed = PhaseTable::new(kernels.len(), u_max, |x, v, s| {
            normalised_with_slope(kernels, x, v, s)
        });
        Ok(Self {
            forcing,
            speed,
            end,
        })
    }
}

/// The most Euler steps a phase-ended plan can take: the slowest motion (ν ≡ ν_min) and
/// its settling time, with a margin.
fn max_steps(dmp: &Dmp, nu_min: f64, dt: f64, end: PhaseEnd) -> usize {
    let to_end = -end.end_phase.ln() * dmp.tau() / (dmp.gains().alpha_x * nu_min);
    ((to_end + end.settle) / dt * 1.05) as usize + 16
}

/// When the phase crossed `end` between (t0, x0) and (t1, x1), interpolated linearly (which
/// keeps the duration, and so a duration cost, continuous in v).
pub(crate) fn crossing(t0: f64, x0: f64, t1: f64, x1: f64, end: f64) -> f64 {
    t0 + (t1 - t0) * (x0 - end) / (x0 - x1)
}

/// Integrates `dmp` with ν(x) from θ = v over the speed `kernels` (see the module docs):
/// every step from the start until `end.settle` after the phase crossed `end.end_phase`.
/// `exact` evaluates every kernel at every step instead of the tables (the reference the
/// tables are tested against).
#[allow(clippy::too_many_arguments)]
pub(crate) fn integrate(
    dmp: &Dmp,
    kernels: &Kernels,
    nu_min: f64,
    dt: f64,
    tables: &Tables,
    theta: &Params,
    exact: bool,
) -> Result<Plan, PolicyError> {
    let m = kernels.len();
    direx_core::validate::same_len("theta", m, theta.len())?;
    direx_core::validate::finite("theta", theta.as_slice())?;
    let end = tables.end;
    let v = theta.as_slice();
    let g: Gains = dmp.gains();
    let tau = dmp.tau();
    // ν ≤ max(ν_min, 1 + max v): the Euler steps must stay stable at the fastest phase.
    let top = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let nu_bound = (1.0 + top.max(0.0)).max(nu_min);
    crate::dmp::check_euler(nu_bound * dt / tau, g).map_err(|e| PolicyError::SpeedStep {
        top,
        source: Box::new(e),
    })?;
    let inv_tau = 1.0 / tau;
    let goal = dmp.goal();
    let dof = dmp.dof();
    let mut y: Vec<f64> = dmp.start().to_vec();
    let mut z = vec![0.0f64; dof];
    let mut f = vec![0.0f64; dof];
    let mut x = 1.0f64;
    let mut u = 0.0f64;
    let cap = max_steps(dmp, nu_min, dt, end);
    let mut time = Vec::with_capacity(4096);
    let mut phase = Vec::with_capacity(4096);
    let mut pos: Vec<f64> = Vec::with_capacity(4096 * dof);
    let mut vel: Vec<f64> = Vec::with_capacity(4096 * dof);
    let (mut p, mut d) = (vec![0.0; m], vec![0.0; m]);
    let mut pk = vec![0.0; dmp.n_kernels()];
    let mut dk = vec![0.0; dmp.n_kernels()];
    let w = dmp.weights();
    // The interval of the tables the phase is in, and ν's nodes there.
    let mut interval = usize::MAX;
    let mut nu_nodes = ((0.0, 0.0), (0.0, 0.0));
    let mut ended: Option<f64> = None;
    for k in 0..cap {
        let t = k as f64 * dt;
        if let Some(te) = ended
            && t > te + end.settle + 1e-9
        {
            break;
        }
        // u = −ln x, carried along with x (one log per step costs a third of the rollout)
        // and recomputed every 256 steps so that rounding cannot drift.
        if k % 256 == 0 {
            u = -x.ln();
        }
        let cell = if exact || x.is_nan() || x <= 0.0 {
            None
        } else {
            tables.forcing.locate(u)
        };
        let nu = match cell {
            Some((n, s)) => {
                if n != interval {
                    interval = n;
                    nu_nodes = (tables.speed.combined(n, v), tables.speed.combined(n + 1, v));
                }
                let raw = 1.0 + hermite(s, nu_nodes.0, nu_nodes.1);
                for (j, fd) in f.iter_mut().enumerate() {
                    *fd = hermite(s, tables.forcing.node(n, j), tables.forcing.node(n + 1, j));
                }
                raw.max(nu_min)
            }
            None => {
                // Beyond the table: evaluate the kernels exactly.
                normalised_with_slope(kernels, x, &mut p, &mut d);
                let raw = 1.0 + v.iter().zip(&p).map(|(a, b)| a * b).sum::<f64>();
                normalised_with_slope(dmp.kernels(), x, &mut pk, &mut dk);
                for (j, fd) in f.iter_mut().enumerate() {
                    *fd = x * (0..pk.len()).map(|i| w[(j, i)] * pk[i]).sum::<f64>();
                }
                raw.max(nu_min)
            }
        };
        let rate = nu * inv_tau;
        time.push(t);
        phase.push(x);
        pos.extend_from_slice(&y);
        vel.extend(z.iter().map(|zj| rate * zj));
        if ended.is_none() && x <= end.end_phase {
            let te = if k == 0 {
                0.0
            } else {
                crossing(time[k - 1], phase[k - 1], t, x, end.end_phase)
            };
            ended = Some(te);
            if t > te + end.settle + 1e-9 {
                break;
            }
        }
        let b = rate * dt;
        for j in 0..dof {
            let z_old = z[j];
            z[j] = z_old + b * (g.alpha_z * (g.beta_z * (goal[j] - y[j]) - z_old) + f[j]);
            y[j] += b * z_old;
        }
        let step = b * g.alpha_x;
        x -= step * x;
        // −ln(1 − y) by its series: y = α_x ν dt/τ is 0.0015 at ν = 1, and five terms leave
        // y⁶/6 < 1e-12 for ν ≤ 10; faster steps are re-synchronised as above.
        u += step * (1.0 + step * (0.5 + step * (1.0 / 3.0 + step * (0.25 + step * 0.2))));
    }
    if ended.is_none() {
        return Err(PolicyError::NoPhaseEnd { steps: cap, nu_min });
    }
    let rows = time.len();
    let position = DMatrix::from_fn(rows, dof, |r, j| pos[r * dof + j]);
    let velocity = DMatrix::from_fn(rows, dof, |r, j| vel[r * dof + j]);
    let acceleration = DMatrix::from_fn(rows, dof, |r, j| {
        if r + 1 < rows {
            (vel[(r + 1) * dof + j] - vel[r * dof + j]) / dt
        } else {
            0.0
        }
    });
    Ok(Plan {
        time,
        phase,
        position,
        velocity,
        acceleration,
    })
}

/// ν(x) for θ = v over `kernels`, with the floor `nu_min` (exact, not tabulated).
pub(crate) fn nu_at(kernels: &Kernels, nu_min: f64, theta: &Params, x: f64) -> f64 {
    let m = kernels.len();
    let (mut p, mut d) = (vec![0.0; m], vec![0.0; m]);
    normalised_with_slope(kernels, x, &mut p, &mut d);
    let raw = 1.0 + theta.iter().zip(&p).map(|(v, p)| v * p).sum::<f64>();
    raw.max(nu_min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hermite_reproduces_a_cubic() {
        let f = |t: f64| 2.0 * t * t * t - t * t + 0.5 * t - 3.0;
        let df = |t: f64| 6.0 * t * t - 2.0 * t + 0.5;
        for t in [0.0, 0.25, 0.6, 1.0] {
            let v = hermite(t, (f(0.0), df(0.0)), (f(1.0), df(1.0)));
            assert!((v - f(t)).abs() < 1e-14, "{t}: {v} vs {}", f(t));
        }
    }

    #[test]
    fn table_matches_the_kernels() {
        let kernels = Kernels::spaced(25, 0.01f64.ln().abs()).unwrap();
        let k = kernels.len();
        let (mut p, mut d) = (vec![0.0; k], vec![0.0; k]);
        let table = PhaseTable::new(k, 8.0, |x, v, s| normalised_with_slope(&kernels, x, v, s));
        let mut worst: f64 = 0.0;
        for i in 0..2000 {
            let x = (-(i as f64) * 0.0031).exp();
            let u = -x.ln();
            normalised_with_slope(&kernels, x, &mut p, &mut d);
            let (n, t) = table.locate(u).unwrap();
            for (c, pc) in p.iter().enumerate() {
                let v = hermite(t, table.node(n, c), table.node(n + 1, c));
                worst = worst.max((v - pc).abs());
            }
        }
        assert!(worst < 1e-8, "{worst}");
        assert!(table.locate(9.0).is_none() && table.locate(-0.1).is_none());
    }
}
