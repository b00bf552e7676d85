//! The plant: a compliant Cartesian wrist with a spherical pendulum hanging from it,
//! integrated by classical RK4.
//!
//! Generalised coordinates q = (x, y, a, b): the wrist p = (x, y) in the horizontal plane
//! and the pendulum's two angles, with the bob at
//! r = (x + l sin a, y + l cos a sin b, −l cos a cos b). Lagrange's equations of the whole
//! system (the rod's force on the wrist is internal) are, with e_a = ∂r/∂a, e_b = ∂r/∂b
//! and h = ṙ's velocity-product terms (r̈ = J q̈ + h):
//!
//! ```text
//! m_r p̈ + m r̈_xy = K (p_r − p) − D ṗ          (the wrist's impedance, eq. of x, y)
//! m r̈ · e_a = −m g e_a,z,   m r̈ · e_b = −m g e_b,z   (the angles; the rod does no work)
//! ```
//!
//! i.e. M(q) q̈ = f(q, q̇, p_r) with the 4 × 4 mass matrix
//! M = [[(m_r + m) I, B], [Bᵀ, C]], B = m [e_a,xy e_b,xy], C = m diag(l², l² cos² a),
//! solved at every stage by eliminating p̈ (a 2 × 2 Schur complement, written out in
//! `Dynamics::accel_with`; a test checks it against the 4 × 4 system solved as it stands).
//! Each RK4 step evaluates the angles' sines and cosines once; its later stages advance
//! them by the stage's small angle increment.

use serde::{Deserialize, Serialize};

/// The plant's physical parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Physical {
    /// Wrist mass m_r, kg.
    pub m_r: f64,
    /// Cartesian stiffness K, N/m.
    pub k: f64,
    /// Damping ratio ζ of the wrist: D = 2 ζ √(K m_r).
    pub zeta: f64,
    /// Bob mass m, kg.
    pub m: f64,
    /// Rod length l, m.
    pub l: f64,
    /// Gravity g, m/s².
    pub g: f64,
}

impl Default for Physical {
    /// m_r = 2 kg, K = 500 N/m, ζ = 0.7, m = 0.2 kg, l = 0.4 m, g = 9.81 m/s².
    fn default() -> Self {
        Self {
            m_r: 2.0,
            k: 500.0,
            zeta: 0.7,
            m: 0.2,
            l: 0.4,
            g: 9.81,
        }
    }
}

impl Physical {
    /// D = 2 ζ √(K m_r).
    pub fn damping(&self) -> f64 {
        2.0 * self.zeta * (self.k * self.m_r).sqrt()
    }

    /// Every parameter scaled: `scale` multiplies m_r, K, ζ, m and l (not g).
    pub fn scaled(&self, scale: [f64; 5]) -> Self {
        Self {
            m_r: self.m_r * scale[0],
            k: self.k * scale[1],
            zeta: self.zeta * scale[2],
            m: self.m * scale[3],
            l: self.l * scale[4],
            g: self.g,
        }
    }
}

/// sin and cos of `x`: their Taylor polynomials to degree 17 and 18 for |x| ≤ 0.8 (the
/// truncation is below 1e-18 there, far under an ulp of the result), the library's
/// `sin_cos` beyond. The pendulum's angles stay in that range in the trials of interest, and
/// the polynomials, evaluated by Estrin's scheme, are faster than the library call in the
/// inner loop.
#[inline]
fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() > 0.8 {
        return x.sin_cos();
    }
    const S: [f64; 9] = [
        1.0,
        -0.16666666666666666,
        0.008333333333333333,
        -0.0001984126984126984,
        2.7557319223985893e-06,
        -2.505210838544172e-08,
        1.6059043836821613e-10,
        -7.647163731819816e-13,
        2.8114572543455206e-15,
    ];
    const C: [f64; 10] = [
        1.0,
        -0.5,
        0.041666666666666664,
        -0.001388888888888889,
        2.48015873015873e-05,
        -2.755731922398589e-07,
        2.08767569878681e-09,
        -1.1470745597729725e-11,
        4.779477332387385e-14,
        -1.5619206968586225e-16,
    ];
    let z = x * x;
    let z2 = z * z;
    let z4 = z2 * z2;
    let z8 = z4 * z4;
    let s = ((S[0] + S[1] * z) + z2 * (S[2] + S[3] * z))
        + z4 * ((S[4] + S[5] * z) + z2 * (S[6] + S[7] * z))
        + z8 * S[8];
    let c = ((C[0] + C[1] * z) + z2 * (C[2] + C[3] * z))
        + z4 * ((C[4] + C[5] * z) + z2 * (C[6] + C[7] * z))
        + z8 * (C[8] + C[9] * z);
    (x * s, c)
}

/// The state (x, y, a, b, ẋ, ẏ, ȧ, ḃ).
pub type State = [f64; 8];

/// sin and cos of the two angles (a, b).
#[derive(Debug, Clone, Copy)]
struct Trig {
    /// (sin a, sin b).
    sin: [f64; 2],
    /// (cos a, cos b).
    cos: [f64; 2],
}

/// The largest angle increment [`Trig::advanced`] takes by its short series: there the
/// series' truncation is below 2e-18.
const SMALL_STEP: f64 = 0.01;

impl Trig {
    /// [`Trig::of`] out of line: the rare large increment of [`Trig::advanced`].
    #[cold]
    #[inline(never)]
    fn anew(angles: [f64; 2]) -> Self {
        Self::of(angles)
    }

    /// sin and cos of `angles`.
    #[inline]
    fn of(angles: [f64; 2]) -> Self {
        let (sa, ca) = sin_cos(angles[0]);
        let (sb, cb) = sin_cos(angles[1]);
        Self {
            sin: [sa, sb],
            cos: [ca, cb],
        }
    }

    /// sin and cos of the angles advanced by `delta` to `angles`: by the angle-addition
    /// formulas with sin δ and cos δ from their series to δ⁵ and δ⁶ when both |δ| ≤ 0.01 (an
    /// RK4 stage moves the angles by h times their rate), anew otherwise.
    #[inline(always)]
    fn advanced(&self, delta: [f64; 2], angles: [f64; 2]) -> Self {
        if delta[0].abs() > SMALL_STEP || delta[1].abs() > SMALL_STEP {
            return Self::anew(angles);
        }
        let lane = |i: usize| {
            let (d, z) = (delta[i], delta[i] * delta[i]);
            let sd = d * (1.0 - z * (1.0 / 6.0 - z * (1.0 / 120.0)));
            let cd = 1.0 - z * (0.5 - z * (1.0 / 24.0 - z * (1.0 / 720.0)));
            (
                self.sin[i] * cd + self.cos[i] * sd,
                self.cos[i] * cd - self.sin[i] * sd,
            )
        };
        let ((sa, ca), (sb, cb)) = (lane(0), lane(1));
        Self {
            sin: [sa, sb],
            cos: [ca, cb],
        }
    }
}

/// s + f k.
#[inline(always)]
pub(crate) fn stage_state(s: &State, k: &State, f: f64) -> State {
    let mut o = *s;
    for i in 0..8 {
        o[i] += f * k[i];
    }
    o
}

/// The constants of the dynamics, computed once.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dynamics {
    l: f64,
    /// 1/l.
    inv_l: f64,
    /// μ = m/(m_r + m).
    mu: f64,
    /// K/(m_r + m).
    k_t: f64,
    /// D/(m_r + m).
    d_t: f64,
    /// m l/(m_r + m).
    ml_t: f64,
    /// 2 m l/(m_r + m).
    ml_t2: f64,
    /// −g.
    neg_g: f64,
    /// −l.
    neg_l: f64,
    /// 2 l.
    l2: f64,
}

impl Dynamics {
    pub(crate) fn new(p: &Physical) -> Self {
        let inv_mt = 1.0 / (p.m_r + p.m);
        Self {
            l: p.l,
            inv_l: 1.0 / p.l,
            mu: p.m * inv_mt,
            k_t: p.k * inv_mt,
            d_t: p.damping() * inv_mt,
            ml_t: p.m * p.l * inv_mt,
            ml_t2: 2.0 * p.m * p.l * inv_mt,
            neg_g: -p.g,
            neg_l: -p.l,
            l2: 2.0 * p.l,
        }
    }

    /// q̈ for state `s` under the command `pr`, with the angles' sines and cosines given.
    ///
    /// With the scaled angular accelerations A = l ä and B = l cos a b̈, μ = m/(m_r + m)
    /// and u = sin a sin b, the wrist's two equations divided by m_r + m and the angles'
    /// divided by m l and m l cos a are
    ///
    /// ```text
    /// ẍ + μ cos a A = X,            X = (F_x + m l sin a ȧ²)/(m_r + m)
    /// ÿ + μ (cos b B − u A) = Y,    Y = (F_y + m l (cos a sin b (ȧ² + ḃ²) + 2 sin a cos b ȧḃ))/(m_r + m)
    /// cos a ẍ − u ÿ + A = P,        P = −g sin a cos b − l sin a cos a ḃ²
    /// cos b ÿ + B = Q,              Q = −g sin b + 2 l sin a ȧḃ
    /// ```
    ///
    /// with F = K (p_r − p) − D ṗ (the module's M(q) q̈ = f, with e_a·h = l² sin a cos a ḃ²
    /// and e_b·h = −2 l² sin a cos a ȧḃ worked out). Eliminating ẍ and ÿ leaves the 2 × 2
    /// system in (A, B) solved here by its determinant.
    #[inline(always)]
    fn accel_with(&self, s: &State, pr: [f64; 2], trig: Trig) -> [f64; 4] {
        let ([sa, sb], [ca, cb]) = (trig.sin, trig.cos);
        let mu = self.mu;
        // The angle-only factors first, off the velocities' critical path.
        // S = I − μ V Vᵀ = [[m11, m12], [m12, m22]] is the (A, B) system's matrix.
        let u = sa * sb;
        let (sacb, saca) = (sa * cb, sa * ca);
        let m11 = 1.0 - mu * (ca * ca + u * u);
        let m12 = mu * u * cb;
        let m22 = 1.0 - mu * cb * cb;
        // r = 1/(det cos a): one division gives both 1/det and b̈'s 1/(l cos a).
        let det = m11 * m22 - m12 * m12;
        let r = 1.0 / (det * ca);
        let inv_det = r * ca;
        let (c_x, c_sum, c_ab) = (self.ml_t * sa, self.ml_t * (ca * sb), self.ml_t2 * sacb);
        let (p0, c_p) = (self.neg_g * sacb, self.neg_l * saca);
        let (q0, c_q) = (self.neg_g * sb, self.l2 * sa);
        // The terms in the velocities and the wrist's force.
        let (va, vb) = (s[6], s[7]);
        let (va2, vb2, vab) = (va * va, vb * vb, va * vb);
        let fx = self.k_t * (pr[0] - s[0]) - self.d_t * s[4];
        let fy = self.k_t * (pr[1] - s[1]) - self.d_t * s[5];
        let x = fx + c_x * va2;
        let y = (fy + c_ab * vab) + c_sum * (va2 + vb2);
        let p = p0 + c_p * vb2;
        let q = q0 + c_q * vab;
        // [A, B] = S⁻¹ ([P, Q] − V [X, Y]), V = [[cos a, −u], [0, cos b]].
        let ra = (p - ca * x) + u * y;
        let rb = q - cb * y;
        let a_scaled = (m22 * ra - m12 * rb) * inv_det;
        let b_num = m11 * rb - m12 * ra;
        let b_scaled = b_num * inv_det;
        [
            x - (mu * ca) * a_scaled,
            y + ((mu * u) * a_scaled - (mu * cb) * b_scaled),
            a_scaled * self.inv_l,
            b_num * (self.inv_l * r),
        ]
    }

    /// D/K of the wrist's impedance: how ṗ enters the force relative to p_r − p (for the
    /// nominal model, whose K the settings require positive).
    pub(crate) fn damping_per_stiffness(&self) -> f64 {
        self.d_t / self.k_t
    }

    #[inline]
    pub(crate) fn derivative(&self, s: &State, pr: [f64; 2]) -> State {
        self.derivative_with(s, pr, Trig::of([s[2], s[3]]))
    }

    #[inline(always)]
    fn derivative_with(&self, s: &State, pr: [f64; 2], trig: Trig) -> State {
        let a = self.accel_with(s, pr, trig);
        [s[4], s[5], s[6], s[7], a[0], a[1], a[2], a[3]]
    }

    /// One classical RK4 step of length `h`, with the command at t, t + h/2 and t + h. The
    /// angles' sines and cosines are evaluated once, at the step's start; each later stage
    /// advances them by its own angle increment ([`Trig::advanced`]).
    #[inline]
    pub(crate) fn rk4(&self, s: &State, h: f64, pr: [[f64; 2]; 3]) -> State {
        let base = Trig::of([s[2], s[3]]);
        let k1 = self.derivative_with(s, pr[0], base);
        let s2 = stage_state(s, &k1, 0.5 * h);
        let t2 = base.advanced([0.5 * h * k1[2], 0.5 * h * k1[3]], [s2[2], s2[3]]);
        let k2 = self.derivative_with(&s2, pr[1], t2);
        let s3 = stage_state(s, &k2, 0.5 * h);
        let t3 = base.advanced([0.5 * h * k2[2], 0.5 * h * k2[3]], [s3[2], s3[3]]);
        let k3 = self.derivative_with(&s3, pr[1], t3);
        let s4 = stage_state(s, &k3, h);
        let t4 = base.advanced([h * k3[2], h * k3[3]], [s4[2], s4[3]]);
        let k4 = self.derivative_with(&s4, pr[2], t4);
        let mut o = *s;
        for i in 0..8 {
            o[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        o
    }

    /// The bob's horizontal position p_p = (x + l sin a, y + l cos a sin b): what the sensor
    /// reads (r's height never enters the task).
    pub(crate) fn bob(&self, s: &State) -> [f64; 2] {
        let (sa, ca) = sin_cos(s[2]);
        let (sb, _) = sin_cos(s[3]);
        [s[0] + self.l * sa, s[1] + self.l * ca * sb]
    }
}

/// A simulated trial: what the sensors read at the command samples t_k.
#[derive(Debug, Clone, PartialEq)]
pub struct Response {
    /// The bob's horizontal position p_p(t_k).
    pub bob: Vec<[f64; 2]>,
    /// The wrist's position p(t_k).
    pub wrist: Vec<[f64; 2]>,
}

/// Runs the plant from rest, hanging, at p = p_r(0), for `steps_per_sample` RK4 steps of
/// `h` per command sample: `command[k]` is p_r at t_k = k · h · steps_per_sample, linearly
/// interpolated in between and held after the last sample. Reads the bob and the wrist at
/// every t_k.
pub(crate) fn simulate(
    dynamics: &Dynamics,
    command: &[[f64; 2]],
    h: f64,
    steps_per_sample: usize,
) -> Response {
    let n = command.len();
    let mut bob = Vec::with_capacity(n);
    let mut wrist = Vec::with_capacity(n);
    integrate(dynamics, command, h, steps_per_sample, |s| {
        bob.push(dynamics.bob(s));
        wrist.push([s[0], s[1]]);
    });
    Response { bob, wrist }
}

/// The whole state at every t_k of [`simulate`]'s run: what the time-varying ILC
/// linearises the nominal model along.
pub(crate) fn simulate_states(
    dynamics: &Dynamics,
    command: &[[f64; 2]],
    h: f64,
    steps_per_sample: usize,
) -> Vec<State> {
    let mut states = Vec::with_capacity(command.len());
    integrate(dynamics, command, h, steps_per_sample, |s| states.push(*s));
    states
}

/// [`simulate`]'s integration, handing the state at every t_k to `record`.
fn integrate(
    dynamics: &Dynamics,
    command: &[[f64; 2]],
    h: f64,
    steps_per_sample: usize,
    mut record: impl FnMut(&State),
) {
    let n = command.len();
    let mut s: State = [0.0; 8];
    s[0] = command[0][0];
    s[1] = command[0][1];
    let per = steps_per_sample as f64;
    // The interpolation weights of each step's three stage times, the same for every sample.
    let weights: Vec<[f64; 3]> = (0..steps_per_sample)
        .map(|j| {
            let j = j as f64;
            [j / per, (j + 0.5) / per, (j + 1.0) / per]
        })
        .collect();
    let lerp =
        |a: [f64; 2], b: [f64; 2], w: f64| [a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1])];
    for k in 0..n {
        record(&s);
        if k + 1 == n {
            break;
        }
        let (a, b) = (command[k], command[k + 1]);
        for w in &weights {
            let pr = [lerp(a, b, w[0]), lerp(a, b, w[1]), lerp(a, b, w[2])];
            s = dynamics.rk4(&s, h, pr);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// q̈ from M(q) q̈ = f as the module states it: e_a, e_b and h by their definitions, the
    /// 4 × 4 system solved by LU.
    fn accel_by_the_mass_matrix(p: &Physical, s: &State, pr: [f64; 2]) -> [f64; 4] {
        let (l, m, mt) = (p.l, p.m, p.m_r + p.m);
        let (sa, ca) = s[2].sin_cos();
        let (sb, cb) = s[3].sin_cos();
        let (va, vb) = (s[6], s[7]);
        let ea = [l * ca, -l * sa * sb, l * sa * cb];
        let eb = [0.0, l * ca * cb, l * ca * sb];
        // h = ȧ² ∂²r/∂a² + 2ȧḃ ∂²r/∂a∂b + ḃ² ∂²r/∂b².
        let daa = [-l * sa, -l * ca * sb, l * ca * cb];
        let dab = [0.0, -l * sa * cb, -l * sa * sb];
        let dbb = [0.0, -l * ca * sb, l * ca * cb];
        let h: Vec<f64> = (0..3)
            .map(|i| va * va * daa[i] + 2.0 * va * vb * dab[i] + vb * vb * dbb[i])
            .collect();
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let mass = nalgebra::Matrix4::new(
            mt,
            0.0,
            m * ea[0],
            m * eb[0],
            0.0,
            mt,
            m * ea[1],
            m * eb[1],
            m * ea[0],
            m * ea[1],
            m * dot(&ea, &ea),
            m * dot(&ea, &eb),
            m * eb[0],
            m * eb[1],
            m * dot(&eb, &ea),
            m * dot(&eb, &eb),
        );
        let force = [
            p.k * (pr[0] - s[0]) - p.damping() * s[4],
            p.k * (pr[1] - s[1]) - p.damping() * s[5],
        ];
        let f = nalgebra::Vector4::new(
            force[0] - m * h[0],
            force[1] - m * h[1],
            -m * (p.g * ea[2] + dot(&ea, &h)),
            -m * (p.g * eb[2] + dot(&eb, &h)),
        );
        let q = mass.lu().solve(&f).unwrap();
        [q[0], q[1], q[2], q[3]]
    }

    #[test]
    fn a_step_is_classical_rk4_with_each_stages_sines_evaluated_anew() {
        let p = Physical::default();
        let d = Dynamics::new(&p);
        let h = 1e-3;
        for k in 0..50 {
            let w = |i: usize| ((k * 8 + i) as f64 * 0.913).sin();
            let s: State = [
                0.1 * w(0),
                0.1 * w(1),
                0.6 * w(2),
                0.6 * w(3),
                w(4),
                w(5),
                4.0 * w(6),
                4.0 * w(7),
            ];
            let pr = [[0.1 * w(8), 0.0], [0.1 * w(8), 0.01], [0.1 * w(8), 0.02]];
            let f = |s: &State, u: [f64; 2]| d.derivative(s, u);
            let k1 = f(&s, pr[0]);
            let k2 = f(&stage_state(&s, &k1, 0.5 * h), pr[1]);
            let k3 = f(&stage_state(&s, &k2, 0.5 * h), pr[1]);
            let k4 = f(&stage_state(&s, &k3, h), pr[2]);
            let got = d.rk4(&s, h, pr);
            for i in 0..8 {
                let want = s[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                let scale = want.abs().max(1.0);
                assert!(
                    (got[i] - want).abs() <= 1e-14 * scale,
                    "state {k}, entry {i}"
                );
            }
        }
    }

    #[test]
    fn scaling_multiplies_each_parameter_but_gravity() {
        let p = Physical {
            m_r: 2.0,
            k: 500.0,
            zeta: 0.7,
            m: 0.2,
            l: 0.4,
            g: 9.81,
        };
        let s = p.scaled([1.5, 0.5, 2.0, 3.0, 0.25]);
        assert_eq!(
            s,
            Physical {
                m_r: 3.0,
                k: 250.0,
                zeta: 1.4,
                m: 0.2 * 3.0,
                l: 0.1,
                g: 9.81,
            }
        );
        assert_eq!(s.damping(), 2.0 * 1.4 * (250.0f64 * 3.0).sqrt());
    }

    #[test]
    fn the_eliminated_equations_solve_the_mass_matrix_system() {
        let plants = [
            Physical::default(),
            Physical::default().scaled([1.2, 0.8, 1.2, 0.8, 1.2]),
            Physical {
                m: 1.5,
                ..Physical::default()
            },
        ];
        let mut worst = 0.0f64;
        for (n, p) in plants.iter().enumerate() {
            let d = Dynamics::new(p);
            for k in 0..200 {
                let w = |i: usize| ((k * 8 + i + 31 * n) as f64 * 0.737).sin();
                let s: State = [
                    0.3 * w(0),
                    0.3 * w(1),
                    1.2 * w(2),
                    1.2 * w(3),
                    w(4),
                    w(5),
                    4.0 * w(6),
                    4.0 * w(7),
                ];
                let pr = [0.2 * w(8), -0.1 * w(9)];
                let want = accel_by_the_mass_matrix(p, &s, pr);
                let got = &d.derivative(&s, pr)[4..];
                let scale = want.iter().fold(1.0f64, |a, v| a.max(v.abs()));
                for (g, w) in got.iter().zip(want) {
                    worst = worst.max((g - w).abs() / scale);
                }
            }
        }
        assert!(worst < 1e-12, "largest relative difference {worst}");
    }

    #[test]
    fn advanced_angles_have_the_sine_and_cosine_of_the_sum() {
        for k in -200..=200 {
            let angles = [k as f64 * 7e-3, -(k as f64) * 4e-3 + 0.3];
            let base = Trig::of(angles);
            for delta in [
                [1e-3, -2e-3],
                [0.01, -0.01],
                [-0.004, 0.0099],
                [0.02, 0.0],
                [0.5, -0.3],
                // One large increment is enough to evaluate both anew.
                [0.3, 0.0],
                [0.0, -0.3],
            ] {
                let moved = [angles[0] + delta[0], angles[1] + delta[1]];
                let t = base.advanced(delta, moved);
                for i in 0..2 {
                    let (s, c) = (angles[i] + delta[i]).sin_cos();
                    assert!(
                        (t.sin[i] - s).abs() < 4e-16 && (t.cos[i] - c).abs() < 4e-16,
                        "{angles:?} + {delta:?}: {:?} {:?}",
                        t.sin[i] - s,
                        t.cos[i] - c
                    );
                }
            }
        }
    }

    #[test]
    fn the_fast_sine_and_cosine_agree_with_the_library() {
        for k in -1000..=1000 {
            let x = k as f64 * 1e-3 * 1.2;
            let (s, c) = sin_cos(x);
            assert!(
                (s - x.sin()).abs() <= 2.5e-16 && (c - x.cos()).abs() <= 2.5e-16,
                "{x}: {} {}",
                s - x.sin(),
                c - x.cos()
            );
        }
    }

    #[test]
    fn small_oscillations_have_the_pendulum_period() {
        // A support too heavy to move: the bob swings with period 2π√(l/g).
        let p = Physical {
            m_r: 1e12,
            k: 0.0,
            zeta: 0.0,
            ..Physical::default()
        };
        let dyn_ = Dynamics::new(&p);
        let mut s: State = [0.0; 8];
        s[2] = 0.01;
        let h = 1e-3;
        let mut crossings = vec![];
        let mut prev = s[2];
        for k in 0..10_000 {
            s = dyn_.rk4(&s, h, [[0.0; 2]; 3]);
            if prev > 0.0 && s[2] <= 0.0 {
                // Linear interpolation of the downward zero crossing.
                crossings.push((k as f64 + prev / (prev - s[2])) * h);
            }
            prev = s[2];
        }
        let period = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
        let expect = 2.0 * std::f64::consts::PI * (p.l / p.g).sqrt();
        assert!((period / expect - 1.0).abs() < 5e-3, "{period} vs {expect}");
    }

    /// Total energy (kinetic + potential) and horizontal momentum of the system.
    fn invariants(p: &Physical, s: &State) -> (f64, [f64; 2]) {
        let (l, m, m_r) = (p.l, p.m, p.m_r);
        let (sa, ca) = s[2].sin_cos();
        let (sb, cb) = s[3].sin_cos();
        let (va, vb) = (s[6], s[7]);
        let rd = [
            s[4] + l * ca * va,
            s[5] - l * sa * sb * va + l * ca * cb * vb,
            l * sa * cb * va + l * ca * sb * vb,
        ];
        let kinetic = 0.5 * m_r * (s[4] * s[4] + s[5] * s[5])
            + 0.5 * m * (rd[0] * rd[0] + rd[1] * rd[1] + rd[2] * rd[2]);
        let potential = m * p.g * (-l * ca * cb);
        (
            kinetic + potential,
            [m_r * s[4] + m * rd[0], m_r * s[5] + m * rd[1]],
        )
    }

    #[test]
    fn without_impedance_energy_and_horizontal_momentum_are_conserved() {
        let p = Physical {
            k: 0.0,
            zeta: 0.0,
            ..Physical::default()
        };
        let d = Dynamics::new(&p);
        let mut s: State = [0.1, -0.2, 0.5, -0.3, 0.2, 0.1, 1.0, -0.5];
        let (e0, p0) = invariants(&p, &s);
        for _ in 0..10_000 {
            s = d.rk4(&s, 1e-3, [[0.0; 2]; 3]);
        }
        let (e1, p1) = invariants(&p, &s);
        assert!((e1 - e0).abs() < 1e-6, "energy {e0} -> {e1}");
        assert!(
            (p1[0] - p0[0]).abs() < 1e-6 && (p1[1] - p0[1]).abs() < 1e-6,
            "{p0:?} -> {p1:?}"
        );
    }

    #[test]
    fn a_stiff_heavy_wrist_lags_a_ramp_by_two_zeta_v_over_omega() {
        let p = Physical {
            m_r: 1e3,
            k: 1e6,
            zeta: 0.7,
            m: 1e-6,
            ..Physical::default()
        };
        let d = Dynamics::new(&p);
        let v = 0.5;
        let command: Vec<[f64; 2]> = (0..300).map(|k| [v * k as f64 * 0.01, 0.0]).collect();
        let r = simulate(&d, &command, 1e-3, 10);
        let omega = (p.k / p.m_r).sqrt();
        let lag = 2.0 * p.zeta * v / omega;
        let k = 250;
        let measured = command[k][0] - r.wrist[k][0];
        assert!((measured / lag - 1.0).abs() < 1e-3, "{measured} vs {lag}");
    }

    #[test]
    fn the_simulation_is_deterministic() {
        let d = Dynamics::new(&Physical::default());
        let command: Vec<[f64; 2]> = (0..300)
            .map(|k| [(k as f64 * 0.05).sin() * 0.1, 0.0])
            .collect();
        assert_eq!(
            simulate(&d, &command, 1e-3, 10),
            simulate(&d, &command, 1e-3, 10)
        );
    }
}
