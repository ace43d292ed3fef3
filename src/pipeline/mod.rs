//! Pipeline infrastructure, free of domain knowledge: study files, content keys,
//! the artifact store (atomic writes, hash-verified reads, manifests), the stage
//! runner with per-item caching, lineage audit and cleaning.

pub mod audit;
pub mod hash;
pub mod progress;
pub mod stage;
pub mod store;
pub mod study;
pub mod table;
pub mod workers;

pub use stage::{Planned, RawInput, Registry, RunCtx, RunSummary, Stage, StageStatus};
pub use store::{Artifact, Builder, Health, Manifest, Store};
pub use study::Study;
pub use table::{Column, Table};
