//! direx-tasks
