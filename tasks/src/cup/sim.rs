//! The cup task's liquid: the sloshing mode discretised exactly.

use nalgebra::{Matrix2, Matrix3, Vector2};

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
    fn a_held_acceleration_tilts_the_liquid_against_it_by_a_over_g() {
        // At rest under a held a the mode settles where ω²φ = −a/L = −a ω²/g.
        let (omega, zeta, g, a) = (22.7151, 0.5, 9.81, 2.0);
        let s = Slosh::new(omega, zeta, g, 0.001);
        let mut state = Vector2::zeros();
        for _ in 0..5000 {
            s.step(&mut state, a);
        }
        assert!((state[0] + a / g).abs() < 1e-12, "{}", state[0]);
        assert!(state[1].abs() < 1e-12);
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
