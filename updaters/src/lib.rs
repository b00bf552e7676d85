//! # direx-updaters
//!
//! Updaters compute θ_{i+1} from the history of trials:
//!
//! | updater | trials per iteration | uses | form |
//! |---|---|---|---|
//! | [`Pi2`] | 1 | N_b best of the whole history | paper's Algorithm 1: per-step P, projection M, time averaging, ε = θ_k − θ_i |
//! | [`Pi2Batch`] | K | K fresh + n_reuse best earlier | Theodorou et al. 2010 |
//! | [`PiBb`] | K | the K fresh | weighted mean of whole-trial costs; Σ kept, decayed or adapted |
//! | [`Power`] | 1 | N_b best | importance-sampled EM step (episodic or per-step) |
//! | [`RewardWeighted`] | 1 | N_b best | weighted mean of the elites |
//! | [`CmaEs`] | λ | the λ fresh | Hansen's CMA-ES: weighted mean of the μ best, σ and C adapted, samples from σ B D |
//!
//! # Invariants (property-tested in `tests/invariants.rs`)
//! - All: adding a constant to every cost changes nothing; so does reordering the trials in
//!   the history (ties excepted); scaling every θ_k − θ_i by α scales θ_{i+1} − θ_i by α;
//!   θ_k = θ_i for all k leaves θ unchanged; equal costs, costs near 1e300, a single trial
//!   and N_b = 1 give finite results.
//! - With the spread/range transforms (the defaults): scaling every cost by a positive
//!   factor changes nothing (not with a fixed λ).
//! - PI-BB, RWR and episodic PoWER: θ_{i+1} is a convex combination of the θ_k used and
//!   moves onto θ_k when that trial's cost is far below the others.
//! - PI² with one kernel per DOF: M = 1 and the update is a convex combination; with equal
//!   costs it is the time-averaged projection of the mean exploration.

#![warn(missing_docs)]

pub mod cmaes;
pub mod error;
pub mod pi2;
pub mod pibb;
pub mod power;
pub mod rwr;
pub mod weights;

pub use cmaes::{CmaEs, CmaEsConfig, Strategy as CmaStrategy};
pub use error::UpdaterError;
pub use pi2::{Pi2, Pi2Batch, Pi2BatchConfig, Pi2Config, Temperature};
pub use pibb::{CovarianceUpdate, PiBb, PiBbConfig};
pub use power::{Power, PowerConfig, PowerForm, Returns};
pub use rwr::{RewardWeighted, RwrConfig};
