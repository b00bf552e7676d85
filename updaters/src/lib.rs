//! direx-updaters
