//! direx-explorers
