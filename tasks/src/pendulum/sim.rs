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
//! solved at every stage by eliminating p̈ (a 2 × 2 Schur complement).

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

/// The constants of the dynamics, computed once.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dynamics {
    m: f64,
    l: f64,
    g: f64,
    k: f64,
    d: f64,
    /// 1/(m_r + m).
    inv_mt: f64,
    /// m l².
    ml2: f64,
}

impl Dynamics {
    pub(crate) fn new(p: &Physical) -> Self {
        Self {
            m: p.m,
            l: p.l,
            g: p.g,
            k: p.k,
            d: p.damping(),
            inv_mt: 1.0 / (p.m_r + p.m),
            ml2: p.m * p.l * p.l,
        }
    }

    /// q̈ for state `s` under the command `pr`.
    #[inline]
    pub(crate) fn accel(&self, s: &State, pr: [f64; 2]) -> [f64; 4] {
        let (l, m) = (self.l, self.m);
        let (sa, ca) = sin_cos(s[2]);
        let (sb, cb) = sin_cos(s[3]);
        let (va, vb) = (s[6], s[7]);
        let ea = [l * ca, -l * sa * sb, l * sa * cb];
        let eb = [0.0, l * ca * cb, l * ca * sb];
        // h = ȧ² ∂e_a/∂a + 2 ȧ ḃ ∂e_a/∂b + ḃ² ∂e_b/∂b
        let (sum, ab) = (va * va + vb * vb, 2.0 * va * vb);
        let (lsa, lca) = (l * sa, l * ca);
        let h = [
            -lsa * va * va,
            -(lca * sb * sum + lsa * cb * ab),
            lca * cb * sum - lsa * sb * ab,
        ];
        let fx = self.k * (pr[0] - s[0]) - self.d * s[4];
        let fy = self.k * (pr[1] - s[1]) - self.d * s[5];
        // B = m [[ea_x, eb_x], [ea_y, eb_y]] with eb_x = 0.
        let (b11, b21, b22) = (m * ea[0], m * ea[1], m * eb[1]);
        let r1 = [fx - m * h[0], fy - m * h[1]];
        let eah = ea[0] * h[0] + ea[1] * h[1] + ea[2] * h[2];
        let ebh = eb[1] * h[1] + eb[2] * h[2];
        let r2 = [-m * (self.g * ea[2] + eah), -m * (self.g * eb[2] + ebh)];
        // S = C − Bᵀ B / mt, rhs = r2 − Bᵀ r1 / mt
        let inv = self.inv_mt;
        let s11 = self.ml2 - (b11 * b11 + b21 * b21) * inv;
        let s12 = -(b21 * b22) * inv;
        let s22 = self.ml2 * ca * ca - (b22 * b22) * inv;
        let q1 = r2[0] - (b11 * r1[0] + b21 * r1[1]) * inv;
        let q2 = r2[1] - (b22 * r1[1]) * inv;
        let inv_det = 1.0 / (s11 * s22 - s12 * s12);
        let aa_dd = (s22 * q1 - s12 * q2) * inv_det;
        let bb_dd = (s11 * q2 - s12 * q1) * inv_det;
        let xdd = (r1[0] - b11 * aa_dd) * inv;
        let ydd = (r1[1] - b21 * aa_dd - b22 * bb_dd) * inv;
        [xdd, ydd, aa_dd, bb_dd]
    }

    #[inline]
    pub(crate) fn derivative(&self, s: &State, pr: [f64; 2]) -> State {
        let a = self.accel(s, pr);
        [s[4], s[5], s[6], s[7], a[0], a[1], a[2], a[3]]
    }

    /// One classical RK4 step of length `h`, with the command at t, t + h/2 and t + h.
    #[inline]
    pub(crate) fn rk4(&self, s: &State, h: f64, pr: [[f64; 2]; 3]) -> State {
        let add = |s: &State, k: &State, f: f64| -> State {
            let mut o = *s;
            for i in 0..8 {
                o[i] += f * k[i];
            }
            o
        };
        let k1 = self.derivative(s, pr[0]);
        let k2 = self.derivative(&add(s, &k1, 0.5 * h), pr[1]);
        let k3 = self.derivative(&add(s, &k2, 0.5 * h), pr[1]);
        let k4 = self.derivative(&add(s, &k3, h), pr[2]);
        let mut o = *s;
        for i in 0..8 {
            o[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        o
    }

    /// The bob's position r.
    pub(crate) fn bob(&self, s: &State) -> [f64; 3] {
        let (sa, ca) = s[2].sin_cos();
        let (sb, cb) = s[3].sin_cos();
        [
            s[0] + self.l * sa,
            s[1] + self.l * ca * sb,
            -self.l * ca * cb,
        ]
    }

    /// Total energy (kinetic + potential) and horizontal momentum of the system.
    #[cfg(test)]
    pub(crate) fn invariants(&self, s: &State) -> (f64, [f64; 2]) {
        let (l, m) = (self.l, self.m);
        let (sa, ca) = s[2].sin_cos();
        let (sb, cb) = s[3].sin_cos();
        let (va, vb) = (s[6], s[7]);
        let rd = [
            s[4] + l * ca * va,
            s[5] - l * sa * sb * va + l * ca * cb * vb,
            l * sa * cb * va + l * ca * sb * vb,
        ];
        let m_r = 1.0 / self.inv_mt - m;
        let kinetic = 0.5 * m_r * (s[4] * s[4] + s[5] * s[5])
            + 0.5 * m * (rd[0] * rd[0] + rd[1] * rd[1] + rd[2] * rd[2]);
        let potential = m * self.g * (-l * ca * cb);
        (
            kinetic + potential,
            [m_r * s[4] + m * rd[0], m_r * s[5] + m * rd[1]],
        )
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
        let r = dynamics.bob(s);
        bob.push([r[0], r[1]]);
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
    let lerp =
        |a: [f64; 2], b: [f64; 2], w: f64| [a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1])];
    for k in 0..n {
        record(&s);
        if k + 1 == n {
            break;
        }
        let (a, b) = (command[k], command[k + 1]);
        for j in 0..steps_per_sample {
            let w0 = j as f64 / per;
            let pr = [
                lerp(a, b, w0),
                lerp(a, b, (j as f64 + 0.5) / per),
                lerp(a, b, (j as f64 + 1.0) / per),
            ];
            s = dynamics.rk4(&s, h, pr);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn without_impedance_energy_and_horizontal_momentum_are_conserved() {
        let p = Physical {
            k: 0.0,
            zeta: 0.0,
            ..Physical::default()
        };
        let d = Dynamics::new(&p);
        let mut s: State = [0.1, -0.2, 0.5, -0.3, 0.2, 0.1, 1.0, -0.5];
        let (e0, p0) = d.invariants(&s);
        for _ in 0..10_000 {
            s = d.rk4(&s, 1e-3, [[0.0; 2]; 3]);
        }
        let (e1, p1) = d.invariants(&s);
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
