//! metabolics (see docs/ARCHITECTURE.md).
