//! Planar serial arm with revolute joints and relative joint angles.

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

/// A planar arm of `links.len()` revolute joints; link i's absolute angle is
/// φ_i = q_1 + … + q_i, and the tip is Σ_i l_i (cos φ_i, sin φ_i).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarArm {
    links: Vec<f64>,
}

impl PlanarArm {
    /// `dof` links of length `length` each.
    pub fn uniform(dof: usize, length: f64) -> Self {
        Self {
            links: vec![length; dof],
        }
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.links.len()
    }

    /// Positions of the base, every joint and the tip: dof + 1 points.
    pub fn joints(&self, q: &[f64]) -> Vec<Vector2<f64>> {
        let mut p = Vector2::zeros();
        let mut phi = 0.0;
        let mut out = vec![p];
        for (l, qi) in self.links.iter().zip(q) {
            phi += qi;
            p += Vector2::new(l * phi.cos(), l * phi.sin());
            out.push(p);
        }
        out
    }

    /// Forward kinematics: the tip position.
    pub fn tip(&self, q: &[f64]) -> Vector2<f64> {
        self.tip_of(q.iter().copied())
    }

    /// Forward kinematics from any sequence of joint angles (e.g. a matrix row), without
    /// allocating.
    pub fn tip_of(&self, q: impl IntoIterator<Item = f64>) -> Vector2<f64> {
        let mut p = Vector2::zeros();
        let mut phi = 0.0;
        for (l, qi) in self.links.iter().zip(q) {
            phi += qi;
            p += Vector2::new(l * phi.cos(), l * phi.sin());
        }
        p
    }

    /// The 2 × dof Jacobian of the tip: ∂x/∂q_j = −Σ_{i≥j} l_i sin φ_i,
    /// ∂y/∂q_j = Σ_{i≥j} l_i cos φ_i.
    pub fn jacobian(&self, q: &[f64]) -> DMatrix<f64> {
        let n = self.dof();
        let mut phi = 0.0;
        let mut terms = Vec::with_capacity(n);
        for (l, qi) in self.links.iter().zip(q) {
            phi += qi;
            terms.push((l * phi.sin(), l * phi.cos()));
        }
        let mut j = DMatrix::zeros(2, n);
        let (mut sx, mut sy) = (0.0, 0.0);
        for c in (0..n).rev() {
            sx += terms[c].0;
            sy += terms[c].1;
            j[(0, c)] = -sx;
            j[(1, c)] = sy;
        }
        j
    }

    /// Moves `q` so the tip reaches `target`, by `iterations` damped pseudo-inverse steps
    /// Δq = Jᵀ(JJᵀ + λ²I)⁻¹ Δx (λ = `damping`; near-singular poses such as the straight arm
    /// stay well behaved).
    pub fn solve_ik(
        &self,
        q: &mut DVector<f64>,
        target: Vector2<f64>,
        iterations: usize,
        damping: f64,
    ) {
        for _ in 0..iterations {
            let dx = target - self.tip(q.as_slice());
            let j = self.jacobian(q.as_slice());
            let jjt: Matrix2<f64> = {
                let m = &j * j.transpose();
                Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)])
                    + Matrix2::identity() * (damping * damping)
            };
            let Some(inv) = jjt.try_inverse() else {
                return;
            };
            let w = inv * dx;
            *q += j.transpose() * DVector::from_column_slice(w.as_slice());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinematics_and_jacobian() {
        let arm = PlanarArm::uniform(10, 0.1);
        let straight = arm.tip(&[0.0; 10]);
        assert!((straight - Vector2::new(1.0, 0.0)).norm() < 1e-12);
        let q: Vec<f64> = (0..10).map(|i| 0.1 + 0.05 * i as f64).collect();
        let j = arm.jacobian(&q);
        for c in 0..10 {
            let mut qp = q.clone();
            qp[c] += 1e-7;
            let fd = (arm.tip(&qp) - arm.tip(&q)) / 1e-7;
            assert!((fd[0] - j[(0, c)]).abs() < 1e-6 && (fd[1] - j[(1, c)]).abs() < 1e-6);
        }
        let mut qv = DVector::from_vec(q);
        let target = Vector2::new(0.3, 0.6);
        arm.solve_ik(&mut qv, target, 20, 1e-4);
        assert!((arm.tip(qv.as_slice()) - target).norm() < 1e-9);
    }
}
