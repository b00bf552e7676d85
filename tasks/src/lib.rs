//! # direx-tasks
//!
//! Home of the paper's task plugins (the 10-DOF planar via-point task, the pendulum on a
//! compliant robot, the cup of liquid). None has landed yet: this crate is an empty member
//! of the workspace so that the layout and dependency arrows are fixed from the start.
