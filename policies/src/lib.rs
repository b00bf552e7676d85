//! # direx-policies
//!
//! Dynamic movement primitives exactly as in the paper (Nemec et al.), eqs. (2)–(6): one
//! shared phase x, per-DOF weights and goal, one τ, **no (g − y₀) scaling** of the forcing
//! term; the phase-dependent speed profile ν(x) = 1 + vᵀΨ̄(x) of eqs. (9)–(14); explicit
//! Euler integration; and least-squares fitting by eq. (8), directly (faer) or as a
//! constrained QP (clarabel). See [`dmp`] for the equations and defaults.
//!
//! ```
//! use direx_policies::{Demo, FitOptions, Sampling, fit};
//! use nalgebra::DMatrix;
//! // A 1-DOF demonstration: a smooth step from 0 to 1 over one second.
//! let t: Vec<f64> = (0..=100).map(|k| k as f64 / 100.0).collect();
//! let y = DMatrix::from_fn(101, 1, |k, _| { let s = t[k]; s * s * (3.0 - 2.0 * s) });
//! let demo = Demo::from_positions(t, y).unwrap();
//! let dmp = fit(&demo, &FitOptions::with_kernels(15).unwrap()).unwrap();
//! let plan = dmp.rollout(&Sampling::every_step(0.001)).unwrap();
//! let end = plan.position[(plan.len() - 1, 0)];
//! assert!((end - 1.0).abs() < 0.05, "ends near the goal: {end}");
//! ```

#![warn(missing_docs)]

pub mod basis;
pub mod dmp;
pub mod error;
pub mod file;
pub mod fit;
pub mod limits;
mod lsq;
pub mod online;
pub mod policy;
pub mod pose;
pub mod quat;
pub mod simd;
pub mod speed;
pub mod tabulated;

pub use basis::Kernels;
pub use dmp::{Dmp, DmpState, Gains, Sampling};
pub use error::PolicyError;
pub use file::{DmpFile, SpeedFile};
pub use fit::{Demo, FitOptions, PhaseModel, Solver, check_time, derivative, fit};
pub use lsq::{Constraints, conic_program, quadratic_program};
pub use online::{Coupling, CouplingInput, ObstacleAvoidance, Runner, TemporalCoupling};
pub use policy::{DmpPolicy, SpeedPolicy};
pub use pose::{PoseDemo, PoseDmp, PoseDmpFile, PosePolicy, fit_pose};
pub use quat::Quat;
pub use simd::Isa;
pub use speed::{DEFAULT_NU_MIN, SpeedProfile};
pub use tabulated::PhaseEnd;
