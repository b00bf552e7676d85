//! Typed errors of `direx-updaters`.

/// Why an updater configuration was rejected or an update failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UpdaterError {
    /// A setting or vector failed one of the shared checks (which setting or vector,
    /// which index, which length).
    #[error(transparent)]
    Invalid(#[from] direx_core::Invalid),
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
}

impl From<UpdaterError> for direx_core::Error {
    fn from(e: UpdaterError) -> Self {
        direx_core::Error::component(direx_core::Component::Updater, e)
    }
}

/// The result type of `direx-updaters`.
pub type Result<T, E = UpdaterError> = std::result::Result<T, E>;
