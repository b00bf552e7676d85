//! Typed errors of `direx-policies`.

/// Why a DMP could not be built, fitted, loaded or integrated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PolicyError {
    /// A setting or vector failed one of the shared checks (which setting or vector,
    /// which index, which length).
    #[error(transparent)]
    Invalid(#[from] direx_core::Invalid),
    /// Sample times are not strictly increasing.
    #[error("time is not strictly increasing at sample {index}: {} then {}", direx_core::validate::Num(*previous), direx_core::validate::Num(*value))]
    NonIncreasingTime {
        /// Index of the offending sample.
        index: usize,
        /// The time before it.
        previous: f64,
        /// Its time.
        value: f64,
    },
    /// A rollout produced a NaN or infinite sample.
    #[error("rollout {what} at sample {sample} (t = {} s), DOF {dof}, is not finite", direx_core::validate::Num(*time))]
    NonFiniteRollout {
        /// Position, velocity or acceleration.
        what: &'static str,
        /// The first bad sample (row of the plan).
        sample: usize,
        /// Its time.
        time: f64,
        /// Its DOF.
        dof: usize,
    },
    /// An orientation is not a unit quaternion (its norm is off 1 by more than the
    /// tolerance [`crate::pose::UNIT_TOLERANCE`], or it is not finite).
    #[error("{what}[{index}] is not a unit quaternion (norm {})", direx_core::validate::Num(*norm))]
    NotUnitQuaternion {
        /// Which orientation or sequence.
        what: &'static str,
        /// Its index (sample).
        index: usize,
        /// Its norm.
        norm: f64,
    },
    /// The demonstration spans no time (τ = t_T − t_1 = 0).
    #[error("the demonstration has zero duration")]
    ZeroDuration,
    /// Fewer samples than kernels: the least-squares problem (eq. 8) is underdetermined.
    #[error("{samples} samples cannot determine {kernels} kernel weights")]
    TooFewSamples {
        /// Samples given.
        samples: usize,
        /// Kernels to fit.
        kernels: usize,
    },
    /// The regression matrix is rank deficient (kernels no sample activates).
    #[error("singular fit: regression matrix has numerical rank {rank} < {kernels} kernels")]
    SingularFit {
        /// Numerical rank found by column-pivoted QR.
        rank: usize,
        /// Kernels to fit.
        kernels: usize,
    },
    /// The constrained fit has no solution, or its QP solver failed.
    #[error("constrained fit of DOF {dof} failed: clarabel status {status}")]
    SolverFailed {
        /// Degree of freedom being fitted.
        dof: usize,
        /// Clarabel's status, e.g. `PrimalInfeasible`.
        status: String,
    },
    /// A convex program ([`quadratic_program`](crate::quadratic_program),
    /// [`conic_program`](crate::conic_program)) has no solution (infeasible, unbounded) or
    /// its solver failed.
    #[error("the convex program has no solution: clarabel status {status}")]
    ProgramFailed {
        /// Clarabel's status, e.g. `PrimalInfeasible`.
        status: String,
    },
    /// A constraint set contradicts itself before solving (e.g. lower > upper bound).
    #[error("invalid constraints: {0}")]
    InvalidConstraints(String),
    /// A trial carries no phase stamps, which the phase-domain maps need.
    #[error("the trial has no phase stamps")]
    MissingPhase,
    /// A DMP file could not be parsed.
    #[error("malformed DMP JSON: {0}")]
    Malformed(String),
    /// Speed weights so large that the Euler step is unstable at the fastest phase.
    #[error("speed weights up to {}: {source}", direx_core::validate::Num(*top))]
    SpeedStep {
        /// The largest speed weight.
        top: f64,
        /// Why the step is unstable.
        #[source]
        source: Box<PolicyError>,
    },
    /// A phase-ended rollout whose phase never reached its end within the step limit.
    #[error("the motion did not end within {steps} steps (ν stays near ν_min = {})", direx_core::validate::Num(*nu_min))]
    NoPhaseEnd {
        /// The steps taken.
        steps: usize,
        /// The speed floor.
        nu_min: f64,
    },
}

impl From<PolicyError> for direx_core::Error {
    fn from(e: PolicyError) -> Self {
        direx_core::Error::component(direx_core::Component::Policy, e)
    }
}

/// The result type of `direx-policies`.
pub type Result<T, E = PolicyError> = std::result::Result<T, E>;

pub(crate) use direx_core::validate::{finite, positive, same_len as same};
