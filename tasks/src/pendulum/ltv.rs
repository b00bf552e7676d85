//! The time-varying linearisation of the nominal model along a measured trial: what the
//! norm-optimal ILC's [`PendulumIlcMap::NormOptimalTv`](super::PendulumIlcMap) uses.
//!
//! From the trial's measured wrist p(t_k) and bob p_p(t_k) the pendulum's angles follow from
//! p_p − p = (l sin a, l cos a sin b) with the *model's* l, and the velocities from central
//! differences. The model's dynamics (nominal parameters, never the plant's) are linearised
//! at each sample, δṡ = A_k δs + B_k δu (central differences where the dependence is not
//! known in closed form, see `linearise`), and integrated over each
//! sample interval (one RK4 step, the command change interpolated linearly) for every kernel
//! weight at once; the bob's output map C_k gives J = ∂p_p/∂θ, samples × 2 by θ.

use super::sim::{Dynamics, State, stage_state};
use nalgebra::{DMatrix, SMatrix};

type Mat8 = SMatrix<f64, 8, 8>;
type Mat8x2 = SMatrix<f64, 8, 2>;
type Vec8 = SMatrix<f64, 8, 1>;

/// The states (x, y, a, b, ẋ, ẏ, ȧ, ḃ) at the samples, estimated from the measured wrist
/// and bob paths with rod length `l`.
pub(crate) fn estimated_states(
    wrist: &DMatrix<f64>,
    bob: &DMatrix<f64>,
    l: f64,
    dt: f64,
) -> Vec<State> {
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

/// A = ∂f/∂s and B = ∂f/∂u of the model's state derivative at (s, u). The positions'
/// rows are the identity on the velocities; the accelerations' partials in the angles, the
/// angular rates and u are central differences; and since the wrist's force is
/// K (u − p) − D ṗ, the partials in p and ṗ are −∂/∂u and −(D/K) ∂/∂u.
fn linearise(model: &Dynamics, s: &State, u: [f64; 2]) -> (Mat8, Mat8x2) {
    let mut a = Mat8::zeros();
    let mut b = Mat8x2::zeros();
    for i in 0..4 {
        a[(i, 4 + i)] = 1.0;
    }
    for j in [2, 3, 6, 7] {
        let h = 1e-6 * s[j].abs().max(1.0);
        let (mut p, mut m) = (*s, *s);
        p[j] += h;
        m[j] -= h;
        let (fp, fm) = (model.derivative(&p, u), model.derivative(&m, u));
        for i in 4..8 {
            a[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    let ratio = model.damping_per_stiffness();
    for j in 0..2 {
        let h = 1e-6 * u[j].abs().max(1.0);
        let (mut p, mut m) = (u, u);
        p[j] += h;
        m[j] -= h;
        let (fp, fm) = (model.derivative(s, p), model.derivative(s, m));
        for i in 4..8 {
            let d = (fp[i] - fm[i]) / (2.0 * h);
            b[(i, j)] = d;
            a[(i, j)] = -d;
            a[(i, 4 + j)] = -ratio * d;
        }
    }
    (a, b)
}

/// A X for the state matrix A = [[0, I], [A₂₁, A₂₂]] given by its lower rows `lower`: the
/// upper rows of the product are X's lower rows.
fn times_a<const C: usize>(
    lower: &SMatrix<f64, 4, 8>,
    x: &SMatrix<f64, 8, C>,
) -> SMatrix<f64, 8, C> {
    let bottom = lower * x;
    let mut out = SMatrix::<f64, 8, C>::zeros();
    out.fixed_rows_mut::<4>(0).copy_from(&x.fixed_rows::<4>(4));
    out.fixed_rows_mut::<4>(4).copy_from(&bottom);
    out
}

/// One classical RK4 step of the linearised dynamics δṡ = A δs + B δu over a sample
/// interval h, with δu interpolated linearly from δu(t) to δu(t + h), as a discrete map:
/// δs(t + h) = Φ δs(t) + Γ₀ δu(t) + Γ₁ δu(t + h). RK4 is linear in (δs, δu), so this is
/// exactly the step taken on each weight's sensitivity, computed once for all weights.
fn discrete(a: &Mat8, b: &Mat8x2, h: f64) -> (Mat8, Mat8x2, Mat8x2) {
    let lower: SMatrix<f64, 4, 8> = a.fixed_rows::<4>(4).into_owned();
    let i = Mat8::identity();
    let k1 = *a;
    let k2 = times_a(&lower, &(i + k1 * (0.5 * h)));
    let k3 = times_a(&lower, &(i + k2 * (0.5 * h)));
    let k4 = times_a(&lower, &(i + k3 * h));
    let phi = i + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    // δu(t) = I, δu(t + h) = 0: the midpoint input is I/2.
    let k1 = *b;
    let k2 = times_a(&lower, &(k1 * (0.5 * h))) + b * 0.5;
    let k3 = times_a(&lower, &(k2 * (0.5 * h))) + b * 0.5;
    let k4 = times_a(&lower, &(k3 * h));
    let g0 = (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    // δu(t) = 0, δu(t + h) = I.
    let k2 = b * 0.5;
    let k3 = times_a(&lower, &(k2 * (0.5 * h))) + b * 0.5;
    let k4 = times_a(&lower, &(k3 * h)) + b;
    let g1 = (k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    (phi, g0, g1)
}

/// J (2n × 2K: x-outputs then y-outputs, by x-weights then y-weights): the bob samples'
/// response to the kernel weights along the measured trial, by the model, at the states
/// estimated from the measured wrist and bob paths with the model's rod length `l`.
pub(crate) fn jacobian(
    model: &Dynamics,
    l: f64,
    wrist: &DMatrix<f64>,
    bob: &DMatrix<f64>,
    command: &DMatrix<f64>,
    basis: &DMatrix<f64>,
    dt: f64,
) -> DMatrix<f64> {
    jacobian_along(
        model,
        l,
        &estimated_states(wrist, bob, l, dt),
        command,
        basis,
        dt,
    )
}

/// J as [`jacobian`] gives it, along the states `s` at the samples (measured, or the
/// model's own response to the command). Each sample interval's RK4 step is first reduced
/// to its discrete map ([`discrete`]), which then carries the sensitivities of all weights
/// at once.
pub(crate) fn jacobian_along(
    model: &Dynamics,
    l: f64,
    s: &[State],
    command: &DMatrix<f64>,
    basis: &DMatrix<f64>,
    dt: f64,
) -> DMatrix<f64> {
    propagate(l, s, basis, |step| {
        let (a, b) = linearise(model, &s[step], [command[(step, 0)], command[(step, 1)]]);
        discrete(&a, &b, dt)
    })
}

/// The exact J of the simulator itself: the bob samples' derivative in the kernel weights
/// of [`sim::simulate`](super::sim)'s run of `dynamics` (`steps_per_sample` RK4 steps of
/// `h` per sample, the command interpolated linearly at the stage times), by forward
/// sensitivities through every RK4 stage, each linearised at its own state and input
/// ([`step_map`]). Exact up to the central differences of the linearisation (about 1e-9
/// relative), where [`jacobian_along`] holds each sample interval's linearisation fixed.
/// Also returns the states at the samples.
pub(crate) fn simulator_jacobian(
    dynamics: &Dynamics,
    l: f64,
    command: &[[f64; 2]],
    basis: &DMatrix<f64>,
    h: f64,
    steps_per_sample: usize,
) -> (DMatrix<f64>, Vec<State>) {
    stagewise_jacobian(dynamics, l, command, basis, h, steps_per_sample, None)
}

/// J by the model's RK4 stages as [`simulator_jacobian`] computes it, but with every sample
/// interval started from the state `measured` gives for it (estimated from the measured
/// wrist and bob paths by [`estimated_states`]): the linearisation follows the plant's
/// trajectory, stage by stage.
pub(crate) fn measured_stagewise_jacobian(
    dynamics: &Dynamics,
    l: f64,
    measured: &[State],
    command: &[[f64; 2]],
    basis: &DMatrix<f64>,
    h: f64,
    steps_per_sample: usize,
) -> DMatrix<f64> {
    stagewise_jacobian(
        dynamics,
        l,
        command,
        basis,
        h,
        steps_per_sample,
        Some(measured),
    )
    .0
}

/// [`simulator_jacobian`] and [`measured_stagewise_jacobian`]: along the simulator's own
/// states, or restarted at each sample from `along`.
fn stagewise_jacobian(
    dynamics: &Dynamics,
    l: f64,
    command: &[[f64; 2]],
    basis: &DMatrix<f64>,
    h: f64,
    steps_per_sample: usize,
    along: Option<&[State]>,
) -> (DMatrix<f64>, Vec<State>) {
    let n = command.len();
    let per = steps_per_sample as f64;
    let mut states = Vec::with_capacity(n);
    let mut maps = Vec::with_capacity(n.saturating_sub(1));
    let mut s: State = [0.0; 8];
    s[0] = command[0][0];
    s[1] = command[0][1];
    for k in 0..n {
        if let Some(along) = along {
            s = along[k];
        }
        states.push(s);
        if k + 1 == n {
            break;
        }
        // X = ∂s/∂(s_k, c_k, c_{k+1}) over the interval, 8 × 12.
        let mut x = SMatrix::<f64, 8, 12>::zeros();
        x.fixed_view_mut::<8, 8>(0, 0).fill_with_identity();
        let (a, b) = (command[k], command[k + 1]);
        for j in 0..steps_per_sample {
            let w = [
                j as f64 / per,
                (j as f64 + 0.5) / per,
                (j as f64 + 1.0) / per,
            ];
            x = step_map(dynamics, &s, h, [a, b], w, &x);
            let lerp = |w: f64| [a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1])];
            s = dynamics.rk4(&s, h, [lerp(w[0]), lerp(w[1]), lerp(w[2])]);
        }
        maps.push((
            x.fixed_view::<8, 8>(0, 0).into_owned(),
            x.fixed_view::<8, 2>(0, 8).into_owned(),
            x.fixed_view::<8, 2>(0, 10).into_owned(),
        ));
    }
    let jac = propagate(l, &states, basis, |step| maps[step]);
    (jac, states)
}

/// One RK4 step's forward sensitivity: X ← ∂(RK4 step)/∂s · X + ∂(RK4 step)/∂u · ∂u/∂(c_k,
/// c_{k+1}), with each stage linearised at its own state and input. The stage inputs are
/// the command interpolated between the sample commands `ends` at the fractions `w` (start,
/// middle, end of the step), so ∂u/∂c_k = (1 − w) I and ∂u/∂c_{k+1} = w I.
fn step_map(
    dynamics: &Dynamics,
    s: &State,
    h: f64,
    ends: [[f64; 2]; 2],
    w: [f64; 3],
    x: &SMatrix<f64, 8, 12>,
) -> SMatrix<f64, 8, 12> {
    type Mat8x12 = SMatrix<f64, 8, 12>;
    let [a, b] = ends;
    let lerp = |w: f64| [a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1])];
    let du = |w: f64| {
        let mut d = SMatrix::<f64, 2, 12>::zeros();
        for axis in 0..2 {
            d[(axis, 8 + axis)] = 1.0 - w;
            d[(axis, 10 + axis)] = w;
        }
        d
    };
    let stage = |state: &State, u: [f64; 2], dx: &Mat8x12, du: &SMatrix<f64, 2, 12>| {
        let (am, bm) = linearise(dynamics, state, u);
        (dynamics.derivative(state, u), am * dx + bm * du)
    };
    let (um, d0, dm, d1) = (lerp(w[1]), du(w[0]), du(w[1]), du(w[2]));
    let (k1, dk1) = stage(s, lerp(w[0]), x, &d0);
    let s2 = stage_state(s, &k1, 0.5 * h);
    let (k2, dk2) = stage(&s2, um, &(x + dk1 * (0.5 * h)), &dm);
    let s3 = stage_state(s, &k2, 0.5 * h);
    let (k3, dk3) = stage(&s3, um, &(x + dk2 * (0.5 * h)), &dm);
    let s4 = stage_state(s, &k3, h);
    let (_, dk4) = stage(&s4, lerp(w[2]), &(x + dk3 * h), &d1);
    x + (dk1 + dk2 * 2.0 + dk3 * 2.0 + dk4) * (h / 6.0)
}

/// The bob samples' sensitivities to the kernel weights, carried from sample to sample by
/// each interval's discrete map δs(k + 1) = Φ δs(k) + Γ₀ δc_k + Γ₁ δc_{k+1} (`maps(k)`),
/// read through the bob's output map at the states `s`.
fn propagate(
    l: f64,
    s: &[State],
    basis: &DMatrix<f64>,
    mut maps: impl FnMut(usize) -> (Mat8, Mat8x2, Mat8x2),
) -> DMatrix<f64> {
    let n = s.len();
    let k = basis.ncols();
    let p = 2 * k;
    let mut jac = DMatrix::zeros(2 * n, p);
    // δs of every weight; weight c drives axis c / k with Φ[row, c % k].
    let mut ds = vec![Vec8::zeros(); p];
    for step in 0..n {
        let (sa, ca) = s[step][2].sin_cos();
        let (sb, cb) = s[step][3].sin_cos();
        let o = [l * ca, -l * sa * sb, l * ca * cb];
        for (c, d) in ds.iter().enumerate() {
            jac[(step, c)] = d[0] + o[0] * d[2];
            jac[(n + step, c)] = d[1] + o[1] * d[2] + o[2] * d[3];
        }
        if step + 1 == n {
            break;
        }
        let (phi, g0, g1) = maps(step);
        for (c, d) in ds.iter_mut().enumerate() {
            let (axis, j) = (c / k, c % k);
            let (u0, u1) = (basis[(step, j)], basis[(step + 1, j)]);
            // A weight whose kernel has not started yet has no sensitivity to carry.
            if u0 == 0.0 && u1 == 0.0 && *d == Vec8::zeros() {
                continue;
            }
            *d = phi * *d + (g0.column(axis) * u0 + g1.column(axis) * u1);
        }
    }
    jac
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pendulum::sim::Physical;

    /// The sensitivities propagated weight by weight through the RK4 stages themselves.
    fn stagewise(
        model: &Dynamics,
        l: f64,
        wrist: &DMatrix<f64>,
        bob: &DMatrix<f64>,
        command: &DMatrix<f64>,
        basis: &DMatrix<f64>,
        dt: f64,
    ) -> DMatrix<f64> {
        type Vec2 = SMatrix<f64, 2, 1>;
        let (n, k) = (wrist.nrows(), basis.ncols());
        let s = estimated_states(wrist, bob, l, dt);
        let mut jac = DMatrix::zeros(2 * n, 2 * k);
        for c in 0..2 * k {
            let du = |row: usize| {
                let mut d = Vec2::zeros();
                d[c / k] = basis[(row, c % k)];
                d
            };
            let mut ds = Vec8::zeros();
            for step in 0..n {
                let (sa, ca) = s[step][2].sin_cos();
                let (sb, cb) = s[step][3].sin_cos();
                jac[(step, c)] = ds[0] + l * ca * ds[2];
                jac[(n + step, c)] = ds[1] - l * sa * sb * ds[2] + l * ca * cb * ds[3];
                if step + 1 == n {
                    break;
                }
                let (a, b) = linearise(model, &s[step], [command[(step, 0)], command[(step, 1)]]);
                let (u0, u1) = (du(step), du(step + 1));
                let um = (u0 + u1) * 0.5;
                let f = |x: &Vec8, u: &Vec2| a * x + b * u;
                let k1 = f(&ds, &u0);
                let k2 = f(&(ds + k1 * (0.5 * dt)), &um);
                let k3 = f(&(ds + k2 * (0.5 * dt)), &um);
                let k4 = f(&(ds + k3 * dt), &u1);
                ds += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
            }
        }
        jac
    }

    #[test]
    fn kernels_that_are_exactly_zero_before_and_after_still_carry_their_sensitivity() {
        // Compact bumps (exact zeros before and after, as the pendulum's negligible
        // activations are) and one-sample spikes, one at the start: skipping a weight's step is only right
        // before its kernel starts.
        let model = Dynamics::new(&Physical::default());
        let (n, dt) = (50, 0.01);
        let t = |r: usize| r as f64 * dt;
        let wrist = DMatrix::from_fn(n, 2, |r, c| 0.1 * (t(r) * (2.0 + c as f64)).sin());
        let bob = DMatrix::from_fn(n, 2, |r, c| wrist[(r, c)] + 0.05 * (3.0 * t(r)).sin());
        let command = DMatrix::from_fn(n, 2, |r, c| 1.1 * wrist[(r, c)]);
        let basis = DMatrix::from_fn(n, 5, |r, j| match j {
            3 => f64::from(u8::from(r == 20)),
            4 => f64::from(u8::from(r == 0)),
            _ => {
                let x = (r as f64 - 10.0 * (j + 1) as f64) / 4.0;
                (1.0 - x * x).max(0.0)
            }
        });
        assert!(basis[(0, 0)] == 0.0 && basis[(30, 0)] == 0.0 && basis[(10, 0)] > 0.0);
        let fast = jacobian(&model, 0.4, &wrist, &bob, &command, &basis, dt);
        let slow = stagewise(&model, 0.4, &wrist, &bob, &command, &basis, dt);
        let scale = slow.amax();
        assert!(scale > 1e-3);
        assert!((fast - &slow).amax() <= 1e-12 * scale);
    }

    #[test]
    fn the_simulator_jacobian_is_the_simulators_own_derivative() {
        // Central differences of the simulated bob path in each kernel weight, through a
        // swinging trial (a command far from rest), against the stagewise sensitivities.
        let model = Dynamics::new(&Physical::default());
        let (n, per, dt) = (80, 10, 0.01);
        let h = dt / per as f64;
        let t = |r: usize| r as f64 * dt;
        let basis = DMatrix::from_fn(n, 4, |r, j| {
            (-(t(r) - 0.2 * j as f64).powi(2) * 30.0).exp()
                - (-(0.2 * j as f64).powi(2) * 30.0).exp()
        });
        let base: Vec<[f64; 2]> = (0..n)
            .map(|r| [0.2 * (3.0 * t(r)).sin(), 0.1 * t(r) * t(r)])
            .collect();
        let command_of = |c: usize, d: f64| -> Vec<[f64; 2]> {
            let (axis, j) = (c / 4, c % 4);
            let mut cmd = base.clone();
            for (r, row) in cmd.iter_mut().enumerate() {
                row[axis] += d * basis[(r, j)];
            }
            cmd
        };
        let (jac, states) = simulator_jacobian(&model, 0.4, &base, &basis, h, per);
        assert_eq!(
            states,
            super::super::sim::simulate_states(&model, &base, h, per)
        );
        let swing = states.iter().map(|s| s[2].abs()).fold(0.0, f64::max);
        assert!(swing > 0.1, "the trial swings: {swing}");
        for c in 0..8 {
            let d = 1e-5;
            let plus = super::super::sim::simulate(&model, &command_of(c, d), h, per).bob;
            let minus = super::super::sim::simulate(&model, &command_of(c, -d), h, per).bob;
            for r in 0..n {
                for axis in 0..2 {
                    let fd = (plus[r][axis] - minus[r][axis]) / (2.0 * d);
                    let got = jac[(axis * n + r, c)];
                    assert!(
                        (got - fd).abs() <= 1e-6 * fd.abs().max(1e-3),
                        "weight {c}, sample {r}, axis {axis}: {got} vs {fd}"
                    );
                }
            }
        }
        // The sampled linearisation (each interval's A held fixed) is off by more.
        let cmd = DMatrix::from_fn(n, 2, |r, a| base[r][a]);
        let sampled = jacobian_along(&model, 0.4, &states, &cmd, &basis, dt);
        assert!((&sampled - &jac).amax() > 1e-4 * jac.amax());
    }

    #[test]
    fn the_states_are_the_measured_angles_with_central_difference_rates() {
        // Wrist and angles quadratic in time: central differences are exact inside, one-sided
        // ones at the ends.
        let (n, dt, l) = (12, 0.01, 0.4);
        let t = |k: usize| k as f64 * dt;
        let q = |k: usize| {
            let t = t(k);
            [
                0.1 + 0.3 * t * t,
                -0.2 * t + t * t,
                0.2 - 2.0 * t * t,
                0.1 + 0.5 * t + 3.0 * t * t,
            ]
        };
        let rate = |k: usize| {
            let t = t(k);
            [0.6 * t, -0.2 + 2.0 * t, -4.0 * t, 0.5 + 6.0 * t]
        };
        let wrist = DMatrix::from_fn(n, 2, |k, c| q(k)[c]);
        let bob = DMatrix::from_fn(n, 2, |k, c| {
            let [x, y, a, b] = q(k);
            if c == 0 {
                x + l * a.sin()
            } else {
                y + l * a.cos() * b.sin()
            }
        });
        let s = estimated_states(&wrist, &bob, l, dt);
        for (k, state) in s.iter().enumerate() {
            for i in 0..4 {
                assert!(
                    (state[i] - q(k)[i]).abs() < 1e-12,
                    "sample {k}, coordinate {i}"
                );
                let want = match k {
                    0 => (q(1)[i] - q(0)[i]) / dt,
                    k if k == n - 1 => (q(k)[i] - q(k - 1)[i]) / dt,
                    _ => rate(k)[i],
                };
                assert!((state[4 + i] - want).abs() < 1e-9, "sample {k}, rate {i}");
            }
        }
        // One sample has no rate to difference: at rest, not 0/0.
        let one = estimated_states(
            &wrist.rows(0, 1).into_owned(),
            &bob.rows(0, 1).into_owned(),
            l,
            dt,
        );
        assert_eq!(&one[0][4..], &[0.0; 4]);
    }

    #[test]
    fn the_structured_linearisation_matches_differences_in_every_direction() {
        let model = Dynamics::new(&Physical::default());
        for k in 0..20 {
            let w = |i: usize| ((k * 10 + i) as f64 * 0.61).sin();
            let s: State = [
                0.2 * w(0),
                0.2 * w(1),
                0.7 * w(2),
                0.7 * w(3),
                w(4),
                w(5),
                3.0 * w(6),
                3.0 * w(7),
            ];
            let u = [0.3 * w(8), 0.1 * w(9)];
            let (a, b) = linearise(&model, &s, u);
            let diff = |f: &dyn Fn(f64) -> State| {
                let h = 1e-6;
                let (p, m) = (f(h), f(-h));
                Vec8::from_fn(|i, _| (p[i] - m[i]) / (2.0 * h))
            };
            for j in 0..8 {
                let col = diff(&|h| {
                    let mut p = s;
                    p[j] += h;
                    model.derivative(&p, u)
                });
                let scale = col.amax().max(1.0);
                assert!((a.column(j) - col).amax() < 1e-6 * scale, "A column {j}");
            }
            for j in 0..2 {
                let col = diff(&|h| {
                    let mut p = u;
                    p[j] += h;
                    model.derivative(&s, p)
                });
                assert!(
                    (b.column(j) - col).amax() < 1e-6 * col.amax().max(1.0),
                    "B column {j}"
                );
            }
        }
    }

    #[test]
    fn the_discrete_maps_give_the_stagewise_sensitivities() {
        let model = Dynamics::new(&Physical::default());
        let n = 60;
        let dt = 0.01;
        let t = |r: usize| r as f64 * dt;
        let wrist = DMatrix::from_fn(n, 2, |r, c| 0.1 * (t(r) * (2.0 + c as f64)).sin());
        let bob = DMatrix::from_fn(n, 2, |r, c| wrist[(r, c)] + 0.05 * (3.0 * t(r)).sin());
        let command = DMatrix::from_fn(n, 2, |r, c| 1.1 * wrist[(r, c)]);
        let basis = DMatrix::from_fn(n, 5, |r, j| (-(t(r) - 0.1 * j as f64).powi(2) * 50.0).exp());
        let fast = jacobian(&model, 0.4, &wrist, &bob, &command, &basis, dt);
        let slow = stagewise(&model, 0.4, &wrist, &bob, &command, &basis, dt);
        let scale = slow.amax();
        assert!(scale > 1e-3);
        assert!((fast - &slow).amax() <= 1e-12 * scale, "{}", scale);
    }
}
