//! Typed errors of `direx-updaters`.

/// Why an updater configuration was rejected or an update failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UpdaterError {
    /// A scalar setting is out of range.
    #[error("{name} must be {requirement}, got {}", direx_core::validate::Num(*value))]
    InvalidSetting {
        /// The setting (paper symbol where there is one, e.g. `h`, `lambda`).
        name: &'static str,
        /// The rule it breaks.
        requirement: &'static str,
        /// The value given.
        value: f64,
    },
    /// The update was asked for with no trials to draw on.
    #[error("no trials to update from")]
    NoTrials,
    /// The updater needs the basis activations of a linear-in-parameters policy.
    #[error("{0} needs a policy that exposes its basis activations")]
    NeedsBasis(&'static str),
    /// A matrix the update must invert is singular.
    #[error("{0} is singular")]
    Singular(&'static str),
    /// A trial has no phase stamp per cost step, which per-step updates need.
    #[error("trial of iteration {iteration} has no phase stamp per cost step")]
    MissingPhase {
        /// The trial's iteration.
        iteration: usize,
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
    /// Parameter vectors (θ_i, a trial's θ_k, the policy's basis) disagree in length.
    #[error("{what} has {found} parameters, expected {expected}")]
    DimensionMismatch {
        /// What has the wrong length.
        what: &'static str,
        /// The length of θ_i.
        expected: usize,
        /// The length found.
        found: usize,
    },
}

impl From<UpdaterError> for direx_core::Error {
    fn from(e: UpdaterError) -> Self {
        direx_core::Error::component(direx_core::Component::Updater, e)
    }
}

direx_core::impl_from_invalid!(UpdaterError, InvalidSetting, NotFinite, DimensionMismatch);

/// The result type of `direx-updaters`.
pub type Result<T, E = UpdaterError> = std::result::Result<T, E>;
