//! Pipeline infrastructure, free of domain knowledge: study files, content keys,
//! the artifact store (atomic writes, hash-verified reads, manifests), the stage
//! runner with per-item caching, lineage audit and cleaning.

pub mod audit;
pub mod hash;
pub mod stage;
pub mod store;
pub mod study;
pub mod table;
pub mod workers;

pub use stage::{Planned, RawInput, Registry, RunCtx, RunSummary, Stage, StageStatus};
pub use store::{Artifact, Builder, Health, Manifest, Store};
pub use study::Study;
pub use table::{Column, Table};

/// A progress bar that draws only when stderr is a terminal (indicatif hides
/// itself otherwise), used by every stage that takes more than a second.
pub fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(len);
    pb.set_style(
        indicatif::ProgressStyle::with_template("{msg:>14} [{bar:30}] {pos}/{len} {elapsed_precise} eta {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}
