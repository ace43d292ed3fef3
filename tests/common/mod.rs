//! Helpers shared by the optimal-control integration tests.
#![allow(dead_code)]

use midsole::model::{Model, ModelDefaults};
use midsole::ocp::tracking::{TrackedSignal, TrackingData, gait_signal_kind};
use std::path::PathBuf;

/// `$MIDSOLE_REFERENCE_DIR`, else `../shared/reference` beside the repository.
pub fn reference_dir() -> PathBuf {
    std::env::var_os("MIDSOLE_REFERENCE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/reference")))
}

/// RBDS001's default model (1.81 m, 62 kg) with the paper's parameters of `material`.
pub fn model_of(material: &str) -> Model {
    Model::new(ModelDefaults::builtin().default_model(1.81, 62.0, material).expect("default model"))
}

/// The reference tracking data of RBDS001 at N = 100 (a test input, never a guess).
pub fn tracking100() -> TrackingData {
    let p = reference_dir().join("tracking_RBDS001runT35_N100_mirror_floored.csv");
    TrackingData::from_csv(&p, gait_signal_kind).expect("tracking file")
}

/// Every `step`-th node of the N = 100 data (for small-N problems).
pub fn subsample(t: &TrackingData, step: usize) -> TrackingData {
    TrackingData {
        signals: t
            .signals
            .iter()
            .map(|s| TrackedSignal {
                name: s.name.clone(),
                kind: s.kind,
                mean: s.mean.iter().step_by(step).copied().collect(),
                var: s.var.iter().step_by(step).copied().collect(),
            })
            .collect(),
    }
}
