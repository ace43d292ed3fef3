//! ocp (see docs/ARCHITECTURE.md).
