//! # direx-tasks
//!
//! Task plugins reproducing the paper's experiments. [`viapoint`]: the 10-DOF planar
//! via-point task of §4.1 (Theodorou et al. 2010), with its ILC model; [`reference`](mod@reference): its
//! model-based reference optimum, the yardstick for learners. The pendulum on a
//! compliant robot (§4.2) and the cup of liquid (§4.3) come next.

#![warn(missing_docs)]

pub mod arm;
pub mod reference;
pub mod viapoint;

pub use arm::PlanarArm;
pub use reference::{Finish, Optimum, OptimumOptions};
pub use viapoint::{IlcMap, JOINT_PATH, TaskError, ViaPoint, ViaPointConfig, ViaPointCost};
