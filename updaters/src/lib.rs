//! # direx-updaters
//!
//! Updaters compute θ_{i+1} from the history of trials. [`RewardWeighted`] is episodic
//! reward-weighted regression over the N_b best trials; the cost → weight transform they
//! share is [`weights::eliteness`].

#![warn(missing_docs)]

pub mod error;
pub mod rwr;
pub mod weights;

pub use error::UpdaterError;
pub use rwr::{RewardWeighted, RwrConfig};
