//! Typed errors of `direx-explorers`.

/// Why an explorer configuration was rejected or a proposal failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ExplorerError {
    /// A setting or vector failed one of the shared checks (which setting or vector,
    /// which index, which length).
    #[error(transparent)]
    Invalid(#[from] direx_core::Invalid),
    /// The covariance Σ is not square, not symmetric or not positive definite.
    #[error("covariance Σ is not symmetric positive definite: {0}")]
    NotPositiveDefinite(String),
    /// The ILC error and control signals do not fit together.
    #[error("ILC signals do not match: {0}")]
    SignalMismatch(String),
    /// The ILC prediction shift is not the one the task's ILC model is written for.
    #[error("ILC shift is {configured} but the task's ILC model requires {required}")]
    ShiftMismatch {
        /// What the model requires.
        required: usize,
        /// What the configuration says.
        configured: usize,
    },
    /// θ_i has a different length than Σ is wide.
    #[error("θ has length {theta} but Σ is {sigma}×{sigma}")]
    SigmaSize {
        /// Length of θ_i.
        theta: usize,
        /// Size of Σ.
        sigma: usize,
    },
}

impl From<ExplorerError> for direx_core::Error {
    fn from(e: ExplorerError) -> Self {
        direx_core::Error::component(direx_core::Component::Explorer, e)
    }
}

/// The result type of `direx-explorers`.
pub type Result<T, E = ExplorerError> = std::result::Result<T, E>;
