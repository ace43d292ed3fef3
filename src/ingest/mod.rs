//! ingest (see docs/ARCHITECTURE.md): readers of the study's input data.

pub mod fukuchi;
pub mod tracking;
