//! The time-varying linearisation of the nominal model along a measured trial: what the
//! norm-optimal ILC's [`PendulumIlcMap::NormOptimalTv`](super::PendulumIlcMap) uses.
//!
//! From the trial's measured wrist p(t_k) and bob p_p(t_k) the pendulum's angles follow from
//! p_p − p = (l sin a, l cos a sin b) with the *model's* l, and the velocities from central
//! differences. The model's dynamics (nominal parameters, never the plant's) are linearised
//! at each sample by finite differences, δṡ = A_k δs + B_k δu, and integrated over each
//! sample interval (one RK4 step, the command change interpolated linearly) for every kernel
//! weight at once; the bob's output map C_k gives J = ∂p_p/∂θ, samples × 2 by θ.

use super::sim::{Dynamics, State};
use nalgebra::{DMatrix, SMatrix};

type Mat8 = SMatrix<f64, 8, 8>;
type Mat8x2 = SMatrix<f64, 8, 2>;

/// The states (x, y, a, b, ẋ, ẏ, ȧ, ḃ) at the samples, estimated from the measured wrist
/// and bob paths with rod length `l`.
fn states(wrist: &DMatrix<f64>, bob: &DMatrix<f64>, l: f64, dt: f64) -> Vec<State> {
    let n = wrist.nrows();
    let pos: Vec<[f64; 4]> = (0..n)
        .map(|k| {
            let sa = ((bob[(k, 0)] - wrist[(k, 0)]) / l).clamp(-0.999, 0.999);
            let ca = (1.0 - sa * sa).sqrt();
            let sb = ((bob[(k, 1)] - wrist[(k, 1)]) / (l * ca)).clamp(-0.999, 0.999);
            [wrist[(k, 0)], wrist[(k, 1)], sa.asin(), sb.asin()]
        })
        .collect();
    (0..n)
        .map(|k| {
            let (lo, hi) = (k.saturating_sub(1), (k + 1).min(n - 1));
            let span = (hi - lo) as f64 * dt;
            let mut s = [0.0; 8];
            for i in 0..4 {
                s[i] = pos[k][i];
                s[4 + i] = if span > 0.0 {
                    (pos[hi][i] - pos[lo][i]) / span
                } else {
                    0.0
                };
            }
            s
        })
        .collect()
}

/// A = ∂f/∂s and B = ∂f/∂u of the model's state derivative at (s, u), by central
/// differences.
fn linearise(model: &Dynamics, s: &State, u: [f64; 2]) -> (Mat8, Mat8x2) {
    let mut a = Mat8::zeros();
    let mut b = Mat8x2::zeros();
    for j in 0..8 {
        let h = 1e-6 * s[j].abs().max(1.0);
        let (mut p, mut m) = (*s, *s);
        p[j] += h;
        m[j] -= h;
        let (fp, fm) = (model.derivative(&p, u), model.derivative(&m, u));
        for i in 0..8 {
            a[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    for j in 0..2 {
        let h = 1e-6 * u[j].abs().max(1.0);
        let (mut p, mut m) = (u, u);
        p[j] += h;
        m[j] -= h;
        let (fp, fm) = (model.derivative(s, p), model.derivative(s, m));
        for i in 0..8 {
            b[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    (a, b)
}

/// J (2n × 2K: x-outputs then y-outputs, by x-weights then y-weights): the bob samples'
/// response to the kernel weights along the measured trial, by the model. The weights are
/// propagated eight at a time through fixed-size matrices.
pub(crate) fn jacobian(
    model: &Dynamics,
    l: f64,
    wrist: &DMatrix<f64>,
    bob: &DMatrix<f64>,
    command: &DMatrix<f64>,
    basis: &DMatrix<f64>,
    dt: f64,
) -> DMatrix<f64> {
    type Mat2x8 = SMatrix<f64, 2, 8>;
    let n = wrist.nrows();
    let k = basis.ncols();
    let p = 2 * k;
    let s = states(wrist, bob, l, dt);
    let lin: Vec<(Mat8, Mat8x2)> = (0..n.saturating_sub(1))
        .map(|step| linearise(model, &s[step], [command[(step, 0)], command[(step, 1)]]))
        .collect();
    let out: Vec<[f64; 4]> = s
        .iter()
        .map(|st| {
            let (sa, ca) = st[2].sin_cos();
            let (sb, cb) = st[3].sin_cos();
            [l * ca, -l * sa * sb, l * ca * cb, 0.0]
        })
        .collect();
    let mut jac = DMatrix::zeros(2 * n, p);
    // δu of the weights c0..c0+8 at sample `row`: weight c drives axis c / k with Φ[row, c % k].
    let du = |row: usize, c0: usize| {
        let mut d = Mat2x8::zeros();
        for j in 0..8 {
            let c = c0 + j;
            if c < p {
                d[(c / k, j)] = basis[(row, c % k)];
            }
        }
        d
    };
    for c0 in (0..p).step_by(8) {
        let mut ds = Mat8::zeros();
        let mut du_now = du(0, c0);
        for step in 0..n {
            let o = out[step];
            for j in 0..8.min(p - c0) {
                let c = c0 + j;
                jac[(step, c)] = ds[(0, j)] + o[0] * ds[(2, j)];
                jac[(n + step, c)] = ds[(1, j)] + o[1] * ds[(2, j)] + o[2] * ds[(3, j)];
            }
            if step + 1 == n {
                break;
            }
            let (a, b) = &lin[step];
            let du_next = du(step + 1, c0);
            let du_mid = (du_now + du_next) * 0.5;
            let f = |x: &Mat8, d: &Mat2x8| -> Mat8 { a * x + b * d };
            let k1 = f(&ds, &du_now);
            let k2 = f(&(ds + k1 * (0.5 * dt)), &du_mid);
            let k3 = f(&(ds + k2 * (0.5 * dt)), &du_mid);
            let k4 = f(&(ds + k3 * dt), &du_next);
            ds += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
            du_now = du_next;
        }
    }
    jac
}
