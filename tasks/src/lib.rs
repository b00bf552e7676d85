//! # direx-tasks
//!
//! The paper's experiments as task plugins, and the one path every experiment takes.
//!
//! - [`experiment`]: what a task supplies ([`Experiment`](experiment::Experiment): its
//!   policy and θ₁, its simulated [`Task`](direx_core::Task), its directed explorer, its
//!   learner presets, an optional reference optimum, the names of its cost parts and a scene
//!   for its figures), Algorithm 1's assembly ([`experiment::assemble`]), the Monte Carlo
//!   runner with its results record, observers, and the [`Registry`](experiment::Registry::builtin)
//!   that names the tasks.
//! - [`viapoint`]: the 10-DOF planar via-point task of §4.1 (Theodorou et al. 2010), with
//!   its ILC models and its model-based reference optimum.
//! - [`pendulum`]: the pendulum hanging from a compliant wrist of §4.2, which must trace a
//!   square, with the paper's ILC and a norm-optimal ILC on a nominal model.
//! - [`cup`]: carrying a glass of water along an S-bend as fast as possible without spilling
//!   (§4.3), which learns the DMP's speed profile, with the paper's speed ILC and a
//!   model-based one on a nominal liquid.
//! - [`external`]: the user's own DMP on the user's robot, the task of robot sessions.
//! - [`demo`]: the smallest learning run, a 2-DOF joint-space via-point; also the template
//!   for a task of one's own.
//!
//! Adding a task means one module here and one line in [`Registry::builtin`](experiment::Registry::builtin), which lives here, beside the tasks it names.

#![warn(missing_docs)]

pub mod arm;
pub mod cup;
pub mod demo;
pub mod error;
pub mod experiment;
pub mod external;
pub mod pendulum;
pub mod viapoint;

pub use arm::PlanarArm;
pub use error::TaskError;
pub use viapoint::{
    Finish, IlcMap, IlcObjective, JOINT_PATH, Optimum, OptimumOptions, ViaPoint, ViaPointConfig,
    ViaPointCost,
};

use experiment::Registry;

impl Registry {
    /// The paper's experiments, the demo and the robot session's own DMP: every task
    /// `direx` knows. Adding a task is one line here.
    pub fn builtin() -> Self {
        Registry::default()
            .with::<viapoint::ViaPoint>()
            .with::<pendulum::Pendulum>()
            .with::<cup::Cup>()
            .with::<demo::DemoTask>()
            .with::<external::External>()
    }
}
