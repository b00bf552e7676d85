//! The cup task's numerics: phase functions tabulated over u = −ln x, the speed-profile DMP
//! integrated by explicit Euler, and the sloshing liquid discretised exactly.

use direx_policies::Kernels;
use nalgebra::{Matrix2, Matrix3, Vector2};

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

/// The first lateral slosh mode as an equivalent damped pendulum per horizontal axis,
/// φ̈ + 2ζωφ̇ + ω²φ = −a/L, discretised exactly for an acceleration held over each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Slosh {
    /// State transition over one step.
    phi: Matrix2<f64>,
    /// Response of the state to a unit held input over one step.
    gamma: Vector2<f64>,
    /// 1/L, the input gain (L = g/ω²).
    inv_l: f64,
}

impl Slosh {
    /// The mode with angular frequency `omega`, damping ratio `zeta`, pendulum length
    /// g/ω², for steps of `dt`.
    pub(crate) fn new(omega: f64, zeta: f64, g: f64, dt: f64) -> Self {
        // exp of [[A, B], [0, 0]] dt gives Φ = e^{A dt} and Γ = ∫₀^dt e^{As} ds B.
        let m = Matrix3::new(
            0.0,
            1.0,
            0.0,
            -omega * omega,
            -2.0 * zeta * omega,
            1.0,
            0.0,
            0.0,
            0.0,
        ) * dt;
        let e = m.exp();
        Self {
            phi: Matrix2::new(e[(0, 0)], e[(0, 1)], e[(1, 0)], e[(1, 1)]),
            gamma: Vector2::new(e[(0, 2)], e[(1, 2)]),
            inv_l: omega * omega / g,
        }
    }

    /// Advances the state [φ, φ̇] by one step under the held acceleration `a`.
    #[inline(always)]
    pub(crate) fn step(&self, state: &mut Vector2<f64>, a: f64) {
        *state = self.phi * *state + self.gamma * (-a * self.inv_l);
    }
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

    #[test]
    fn slosh_free_response_is_the_damped_oscillator() {
        let (omega, zeta, dt) = (22.7151, 0.02, 0.001);
        let s = Slosh::new(omega, zeta, 9.81, dt);
        let mut state = Vector2::new(0.1, 0.0);
        let wd = omega * (1.0 - zeta * zeta).sqrt();
        for k in 1..=500 {
            s.step(&mut state, 0.0);
            let t = k as f64 * dt;
            let exact = 0.1
                * (-zeta * omega * t).exp()
                * ((wd * t).cos() + zeta * omega / wd * (wd * t).sin());
            assert!((state[0] - exact).abs() < 1e-12, "t = {t}");
        }
    }
}
