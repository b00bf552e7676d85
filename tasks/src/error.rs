//! The one error type of the task plugins.

use direx_policies::PolicyError;

/// Why a task (via-point, pendulum, cup, demo, external) could not be set up or run: one
/// type for every task of this crate, nesting the shared checks and the policy's errors.
/// At the learner's boundary it becomes a [`direx_core::Error`] from the task component.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TaskError {
    /// A setting or vector failed one of the shared checks (which setting, which index).
    #[error(transparent)]
    Invalid(#[from] direx_core::Invalid),
    /// A policy part the task builds or runs failed: a fit, its kernels, a rollout.
    #[error("{what}: {source}")]
    Policy {
        /// What the task was doing.
        what: &'static str,
        /// The policy's error.
        #[source]
        source: PolicyError,
    },
    /// A signal or matrix of the wrong shape.
    #[error("{what} is {rows}×{cols}, expected {expected_rows}×{expected_cols}")]
    Shape {
        /// Which.
        what: &'static str,
        /// Its rows.
        rows: usize,
        /// Its columns.
        cols: usize,
        /// The rows required.
        expected_rows: usize,
        /// The columns required.
        expected_cols: usize,
    },
    /// The linear system of an ILC step has no unique solution.
    #[error("{0}: the weighted normal matrix is singular")]
    Singular(&'static str),
    /// The via-point's tip cannot move at t_vp in this posture (the arm is singular).
    #[error("norm-optimal ILC: the tip cannot move at t_vp in posture {posture:?}")]
    Stuck {
        /// The joint angles at t_vp.
        posture: Vec<f64>,
    },
    /// A rollout or a step whose result is not finite.
    #[error("{what} is not finite ({})", direx_core::validate::Num(*value))]
    NotFinite {
        /// What.
        what: &'static str,
        /// The first non-finite value.
        value: f64,
    },
    /// A rule of the task that the settings or the data break, stated in full.
    #[error("{0}")]
    Rule(&'static str),
}

impl From<TaskError> for direx_core::Error {
    fn from(e: TaskError) -> Self {
        direx_core::Error::component(direx_core::Component::Task, e)
    }
}

/// `f`'s policy error as the task's, saying what the task was doing.
pub(crate) fn policy(what: &'static str) -> impl FnOnce(PolicyError) -> TaskError {
    move |source| TaskError::Policy { what, source }
}
