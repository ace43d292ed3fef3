//! midsole — virtual running-shoe studies.
//!
//! A staged, content-addressed pipeline that reproduces Dorschky et al. (2019):
//! ingest → fit contact → tracking/cohort → solve → metabolics → statistics → report.
//! Modules follow the data flow; see `docs/ARCHITECTURE.md`.

pub mod app;
pub mod cohort;
pub mod contact;
pub mod ingest;
pub mod metabolics;
pub mod model;
pub mod ocp;
pub mod pipeline;
pub mod report;
pub mod stages;
pub mod stats;
