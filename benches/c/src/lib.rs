//! The plain C loop of a DMP rollout (`rollout.c`), for the `dmp` benchmark to time beside
//! direx's own: the same arithmetic, DOF-major and scalar, compiled by the system's C
//! compiler at `-O3` and at `-O3 -march=native`.

use std::os::raw::c_double;

unsafe extern "C" {
    fn rollout_c_o3(
        dof: usize,
        k: usize,
        steps: usize,
        w: *const c_double,
        start: *const c_double,
        goal: *const c_double,
        gs: *const c_double,
        inv_tau: c_double,
        dt: c_double,
        alpha_z: c_double,
        beta_z: c_double,
        pos: *mut c_double,
        vel: *mut c_double,
        acc: *mut c_double,
    );
    fn rollout_c_native(
        dof: usize,
        k: usize,
        steps: usize,
        w: *const c_double,
        start: *const c_double,
        goal: *const c_double,
        gs: *const c_double,
        inv_tau: c_double,
        dt: c_double,
        alpha_z: c_double,
        beta_z: c_double,
        pos: *mut c_double,
        vel: *mut c_double,
        acc: *mut c_double,
    );
}

/// Which build of the C loop to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Build {
    /// `-O3`: the target's baseline instruction set.
    O3,
    /// `-O3 -march=native`: every instruction set of the build machine (gcc may fuse
    /// multiplies and adds there, so its last bits can differ).
    Native,
}

/// The inputs of one rollout: D × K weights (row-major), start and goal per DOF, the
/// forcing regressors of every step (row-major steps × K) and the DMP's constants.
pub struct Rollout<'a> {
    /// Weights, D × K row-major.
    pub weights: &'a [f64],
    /// y₀ per DOF.
    pub start: &'a [f64],
    /// g per DOF.
    pub goal: &'a [f64],
    /// g_n = x_n Ψ̄(x_n), steps × K row-major.
    pub gs: &'a [f64],
    /// Kernels K.
    pub k: usize,
    /// 1/τ.
    pub inv_tau: f64,
    /// Euler step.
    pub dt: f64,
    /// α_z.
    pub alpha_z: f64,
    /// β_z.
    pub beta_z: f64,
}

/// Runs the C loop into `pos`, `vel` and `acc` (each steps × D, column-major).
///
/// # Panics
/// If the slices' lengths do not fit each other.
pub fn run(build: Build, r: &Rollout<'_>, pos: &mut [f64], vel: &mut [f64], acc: &mut [f64]) {
    let dof = r.start.len();
    let steps = r.gs.len() / r.k;
    assert!(r.goal.len() == dof && r.weights.len() == dof * r.k && r.gs.len() == steps * r.k);
    assert!(pos.len() == dof * steps && vel.len() == pos.len() && acc.len() == pos.len());
    let f = match build {
        Build::O3 => rollout_c_o3,
        Build::Native => rollout_c_native,
    };
    // SAFETY: every pointer covers the lengths checked above, which is all the loop reads
    // and writes.
    unsafe {
        f(
            dof,
            r.k,
            steps,
            r.weights.as_ptr(),
            r.start.as_ptr(),
            r.goal.as_ptr(),
            r.gs.as_ptr(),
            r.inv_tau,
            r.dt,
            r.alpha_z,
            r.beta_z,
            pos.as_mut_ptr(),
            vel.as_mut_ptr(),
            acc.as_mut_ptr(),
        )
    }
}
