//! The nominal model of the model-based ILC: wrist + pendulum linearised about the hanging
//! rest (per axis: x, a, ẋ, ȧ), lifted over the command samples.

use super::sim::Physical;
use nalgebra::DMatrix;

/// ẋ of the linear model per axis, state (x, a, ẋ, ȧ), command u.
fn derivative(p: &Physical, d: f64, s: [f64; 4], u: f64) -> [f64; 4] {
    let (mt, m, l) = (p.m_r + p.m, p.m, p.l);
    let f1 = p.k * (u - s[0]) - d * s[2];
    let f2 = -m * p.g * l * s[1];
    let det = mt * m * l * l - m * m * l * l;
    [
        s[2],
        s[3],
        (m * l * l * f1 - m * l * f2) / det,
        (-m * l * f1 + mt * f2) / det,
    ]
}

/// The output y(t_k) = x + l a of the linear model from rest for the command `u` at the
/// samples (linear interpolation, RK4 as the simulator).
fn response(p: &Physical, u: &[f64], h: f64, per: usize) -> Vec<f64> {
    let d = p.damping();
    let mut s = [0.0; 4];
    let mut y = Vec::with_capacity(u.len());
    for k in 0..u.len() {
        y.push(s[0] + p.l * s[1]);
        if k + 1 == u.len() {
            break;
        }
        for j in 0..per {
            let at = |w: f64| u[k] + w * (u[k + 1] - u[k]);
            let w = |f: f64| (j as f64 + f) / per as f64;
            let add = |s: [f64; 4], k: [f64; 4], f: f64| {
                [
                    s[0] + f * k[0],
                    s[1] + f * k[1],
                    s[2] + f * k[2],
                    s[3] + f * k[3],
                ]
            };
            let k1 = derivative(p, d, s, at(w(0.0)));
            let k2 = derivative(p, d, add(s, k1, 0.5 * h), at(w(0.5)));
            let k3 = derivative(p, d, add(s, k2, 0.5 * h), at(w(0.5)));
            let k4 = derivative(p, d, add(s, k3, h), at(w(1.0)));
            for i in 0..4 {
                s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
    }
    y
}

/// G, samples × samples: column j is the output's response to a unit change of command
/// sample j (j ≥ 1; column 0 is zero since the start is never changed). The model is time
/// invariant, so every interior column is one response shifted; the last sample's is its
/// own (the command is held after it).
pub(crate) fn lifted(p: &Physical, n: usize, sample_dt: f64, per: usize) -> DMatrix<f64> {
    let h = sample_dt / per as f64;
    let mut g = DMatrix::zeros(n, n);
    let mut hat = vec![0.0; n];
    hat[1] = 1.0;
    let interior = response(p, &hat, h, per);
    for j in 1..n - 1 {
        for k in j - 1..n {
            g[(k, j)] = interior[k + 1 - j];
        }
    }
    let mut last = vec![0.0; n];
    last[n - 1] = 1.0;
    let held = response(p, &last, h, per);
    for k in 0..n {
        g[(k, n - 1)] = held[k];
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pendulum::sim::{Dynamics, simulate};

    /// The linear model is the nonlinear plant's linearisation: a command bump of 0.1 mm at
    /// one sample moves the plant's bob by that much times the lifted model's column, to
    /// well within the bump's second-order effects (a wrong mass, length or gravity term in
    /// the model shifts its frequencies and fails this by orders of magnitude).
    #[test]
    fn the_lifted_model_is_the_plants_linearisation() {
        let p = Physical::default();
        let (n, dt, per) = (300, 0.01, 10);
        let g = lifted(&p, n, dt, per);
        let dynamics = Dynamics::new(&p);
        let eps = 1e-4;
        for j in [1, 40, 150, 290] {
            let mut command = vec![[0.0, 0.0]; n];
            command[j][0] = eps;
            let r = simulate(&dynamics, &command, dt / per as f64, per);
            let scale = (0..n).map(|k| g[(k, j)].abs()).fold(0.0, f64::max);
            assert!(scale > 1e-3, "column {j} is not empty");
            for k in 0..n {
                let plant = r.bob[k][0] / eps;
                assert!(
                    (plant - g[(k, j)]).abs() <= 1e-4 * scale,
                    "column {j}, sample {k}: plant {plant} vs model {}",
                    g[(k, j)]
                );
                assert!(r.bob[k][1].abs() < 1e-15, "the bump moves x only");
            }
        }
    }
}
