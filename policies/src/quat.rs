//! Unit quaternions for orientation, stored `[w, x, y, z]` (scalar first, Hamilton's
//! convention, q ⊗ p composes p first then q when rotating vectors in a fixed frame).
//!
//! q and −q are one orientation. [`difference`] returns the shorter of the two rotations
//! between orientations, so nothing downstream depends on which sign a sensor reports.

/// A quaternion `[w, x, y, z]`.
pub type Quat = [f64; 4];

/// The identity orientation.
pub const IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

/// The Hamilton product a ⊗ b.
#[inline]
pub fn mul(a: &Quat, b: &Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// The conjugate q̄ (the inverse of a unit quaternion).
#[inline]
pub fn conj(q: &Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

/// ‖q‖.
#[inline]
pub fn norm(q: &Quat) -> f64 {
    (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt()
}

/// The logarithm of a unit quaternion q = (cos θ, sin θ u): θ u, with θ ∈ [0, π] (half the
/// rotation angle). 2 log q is the rotation vector.
#[inline]
pub fn log(q: &Quat) -> [f64; 3] {
    let s = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if s == 0.0 {
        return [0.0; 3];
    }
    let theta = s.atan2(q[0]);
    let k = theta / s;
    [k * q[1], k * q[2], k * q[3]]
}

/// The exponential of a pure quaternion (0, v): (cos ‖v‖, sin ‖v‖ v/‖v‖), a unit quaternion
/// for every v (‖·‖ = 1 to rounding, by construction).
#[inline]
pub fn exp(v: &[f64; 3]) -> Quat {
    let theta = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    // sin θ / θ, by its series where dividing would lose digits.
    let sinc = if theta < 1e-4 {
        1.0 - theta * theta / 6.0
    } else {
        theta.sin() / theta
    };
    [theta.cos(), sinc * v[0], sinc * v[1], sinc * v[2]]
}

/// The rotation vector 2 log(a ⊗ b̄) that turns orientation b into a, taking the shorter
/// way (the product's sign chosen with w ≥ 0): the orientation DMP's goal term and the
/// orientation error an ILC corrects.
#[inline]
pub fn difference(a: &Quat, b: &Quat) -> [f64; 3] {
    let mut d = mul(a, &conj(b));
    if d[0] < 0.0 {
        d = [-d[0], -d[1], -d[2], -d[3]];
    }
    let l = log(&d);
    [2.0 * l[0], 2.0 * l[1], 2.0 * l[2]]
}

/// The orientation reached from q by rotating it by the rotation vector r in the fixed
/// frame: exp(r/2) ⊗ q.
#[inline]
pub fn rotate(r: &[f64; 3], q: &Quat) -> Quat {
    mul(&exp(&[0.5 * r[0], 0.5 * r[1], 0.5 * r[2]]), q)
}

/// Makes a sequence of orientations continuous in sign: the first gets its first nonzero
/// component (in the order w, x, y, z) positive and each next
/// one the sign nearer its predecessor (q and −q are one orientation, but differences
/// and derivatives need neighbours on the same side). Negation is exact, so a sequence
/// and any sign-flipped copy of it come out identical.
pub fn make_continuous(qs: &mut [Quat]) {
    let mut prev: Option<Quat> = None;
    for q in qs.iter_mut() {
        let flip = match prev {
            None => q.iter().find(|c| **c != 0.0).is_some_and(|c| *c < 0.0),
            Some(p) => p[0] * q[0] + p[1] * q[1] + p[2] * q[2] + p[3] * q[3] < 0.0,
        };
        if flip {
            *q = [-q[0], -q[1], -q[2], -q[3]];
        }
        prev = Some(*q);
    }
}
