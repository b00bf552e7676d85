//! The sizes a DMP, a fit or a rollout may have. They are checked before anything is
//! allocated, so an input that asks for more gets an error naming the limit instead of an
//! allocation failure; raise one here (and rebuild) to go further.

/// Euler steps of one rollout (10⁷: 2.8 hours at 1 kHz).
pub const MAX_STEPS: usize = 10_000_000;

/// Kernels per DOF of a DMP or a speed profile.
pub const MAX_KERNELS: usize = 10_000;

/// Degrees of freedom of a DMP.
pub const MAX_DOF: usize = 1_000;

/// Values of one table a rollout or fit builds: steps × kernels of the forcing regressors,
/// samples × kernels of the regression matrix, recorded samples × DOF of a plan (5·10⁷
/// values, 400 MB of f64).
pub const MAX_TABLE_VALUES: usize = 50_000_000;

/// Bytes of a demonstration CSV or DMP JSON file that the readers accept (256 MiB).
pub const MAX_FILE_BYTES: u64 = 256 << 20;

/// Characters of an input echoed in an error message; longer inputs are cut with "…".
pub const MAX_ECHO_CHARS: usize = 80;

/// `text` for an error message: at most [`MAX_ECHO_CHARS`] characters, cut with "…".
pub fn echo(text: &str) -> String {
    let mut chars = text.chars();
    let head: String = chars.by_ref().take(MAX_ECHO_CHARS).collect();
    if chars.next().is_some() {
        format!("{head}…")
    } else {
        head
    }
}

/// Whether `a × b` stays within [`MAX_TABLE_VALUES`].
pub(crate) fn table_fits(a: usize, b: usize) -> bool {
    a.checked_mul(b).is_some_and(|n| n <= MAX_TABLE_VALUES)
}

/// `Ok(n)` for an amount of work that settings derive, `count` (e.g. τ/dt Euler steps, or
/// samples × RK4 steps per sample), when it is finite and within 1..=`max`; otherwise the
/// error names `name`, the derived size written in the settings' names (`tau / dt`), with
/// `requirement` stating the limit. Every task checks its derived sizes through this before
/// it allocates or integrates anything, so a huge or tiny time step gets an error naming
/// the settings instead of an allocation failure or an endless loop.
pub fn count(
    name: &'static str,
    requirement: &'static str,
    count: f64,
    max: usize,
) -> Result<usize, direx_core::Invalid> {
    if count.is_finite() && (1.0..=max as f64).contains(&count) {
        Ok(count as usize)
    } else {
        Err(direx_core::Invalid::Setting {
            name,
            requirement,
            value: count,
        })
    }
}

/// `Ok(a × b)` when a table of `a` rows and `b` columns fits [`MAX_TABLE_VALUES`];
/// otherwise the error of [`count`] for the derived size `name`.
pub fn table(
    name: &'static str,
    requirement: &'static str,
    a: usize,
    b: usize,
) -> Result<usize, direx_core::Invalid> {
    if table_fits(a, b) {
        Ok(a * b)
    } else {
        Err(direx_core::Invalid::Setting {
            name,
            requirement,
            value: a as f64 * b as f64,
        })
    }
}
