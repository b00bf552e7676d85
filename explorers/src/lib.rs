//! # direx-explorers
//!
//! Explorers propose the next θ to try. [`Gaussian`] is random exploration
//! θ ~ N(θ_i, Σ); the ILC explorers and the scheduled hybrid of the paper's Algorithm 1
//! build on the same [`Explorer`](direx_core::Explorer) trait.

#![warn(missing_docs)]

pub mod error;
pub mod gaussian;

pub use error::ExplorerError;
pub use gaussian::{Covariance, Gaussian, GaussianConfig};
