//! direx-policies
