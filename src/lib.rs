//! direx facade
pub use direx_core as core;
