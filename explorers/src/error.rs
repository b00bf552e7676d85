//! Typed errors of `direx-explorers`.

/// Why an explorer configuration was rejected or a proposal failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ExplorerError {
    /// A scalar setting is out of range.
    #[error("{name} must be {requirement}, got {}", direx_core::validate::Num(*value))]
    InvalidSetting {
        /// The setting (paper symbol where there is one, e.g. `kappa`).
        name: &'static str,
        /// The rule it breaks.
        requirement: &'static str,
        /// The value given.
        value: f64,
    },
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
    /// A vector holds NaN or ±inf.
    #[error("{what}[{index}] is not finite ({})", direx_core::validate::Num(*value))]
    NotFinite {
        /// Which vector.
        what: &'static str,
        /// Index of the first bad entry.
        index: usize,
        /// The bad value.
        value: f64,
    },
    /// A vector has the wrong length.
    #[error("{what}: expected length {expected}, found {found}")]
    Length {
        /// What was measured.
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// θ_i has a different length than Σ.
    #[error("θ has length {theta} but Σ is {sigma}×{sigma}")]
    DimensionMismatch {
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

direx_core::impl_from_invalid!(ExplorerError, InvalidSetting, NotFinite, Length);

/// The result type of `direx-explorers`.
pub type Result<T, E = ExplorerError> = std::result::Result<T, E>;
