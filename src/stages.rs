//! The study schema (one typed section per stage) and the registry of the
//! study's stages in data-flow order. Stage implementations live in their
//! domain modules; this file only wires them up.

use crate::pipeline::{Registry, Stage, Study};
use anyhow::Result;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `[study]`: identity and artifact store.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySection {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Artifact store, relative to the study file (default: the repo's `artifacts/`).
    #[serde(default = "default_artifacts")]
    pub artifacts: String,
}

fn default_artifacts() -> String {
    "../artifacts".into()
}

/// The whole study file. Every section rejects unknown keys, so typos are
/// reported with their line by the TOML parser.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    pub study: StudySection,
}

/// Load and validate a study file.
pub fn load_study(path: &Path) -> Result<(Study, StudyConfig)> {
    Study::load::<StudyConfig>(path)
}

/// All stages of a study, in data-flow order.
pub fn registry() -> Registry {
    let stages: Vec<Box<dyn Stage>> = vec![];
    Registry::new(stages).expect("stage registry is consistent")
}
