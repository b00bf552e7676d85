//! # direx-explorers
//!
//! Explorers propose the next θ to try:
//! - [`Gaussian`]: random exploration θ ~ N(θ_i, Σ), full or diagonal Σ, optional decay;
//! - [`Ilc`]: directed exploration by ILC on a trajectory, eq. (15);
//! - [`SpeedIlc`]: directed exploration of the speed profile in the phase domain,
//!   eqs. (16)–(18);
//! - [`Scheduled`]: Algorithm 1's hybrid — ILC while it lowers the cost, then random.

#![warn(missing_docs)]

pub mod error;
pub mod gaussian;
pub mod ilc;
pub mod scheduled;

pub use error::ExplorerError;
pub use gaussian::{Covariance, Gaussian, GaussianConfig};
pub use ilc::{
    EndRule, Ilc, IlcConfig, SpeedIlc, SpeedIlcConfig, estimate_lead, interpolate_phase,
    low_pass_alpha, phase_shift, zero_phase_low_pass,
};
pub use scheduled::{Scheduled, SwitchRule};
