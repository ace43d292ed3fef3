//! cohort (see docs/ARCHITECTURE.md).
