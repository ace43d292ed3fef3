//! midsole — virtual running-shoe studies.
//!
//! A staged, content-addressed pipeline that reproduces Dorschky et al. (2019):
//! ingest → fit contact → tracking/cohort → solve → metabolics → statistics → report.
//! Modules follow the data flow; see `docs/architecture.md`.

// Numerical code: `!(a > b)` deliberately treats NaN as failing the test, and
// index loops mirror the equations' subscripts.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod app;
pub mod cohort;
pub mod contact;
pub mod design;
pub mod export;
pub mod ingest;
pub mod materials;
pub mod metabolics;
pub mod model;
pub mod ocp;
pub mod pipeline;
pub mod report;
pub mod stages;
pub mod stats;
