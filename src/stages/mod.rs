//! The study schema (one typed section per stage) and the registry of the
//! study's stages in data-flow order. The science lives in the domain modules;
//! the files here only move data between artifacts and those modules.

pub mod cohort;
pub mod fit_contact;
pub mod ingest_instron;
pub mod metabolics;
pub mod report;
pub mod solve;
pub mod statistics;
pub mod tracking;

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
    #[serde(default)]
    pub ingest_instron: ingest_instron::IngestInstronSection,
    #[serde(default)]
    pub fit_contact: fit_contact::FitContactSection,
    #[serde(default)]
    pub tracking: tracking::TrackingSection,
    #[serde(default)]
    pub cohort: cohort::CohortSection,
    #[serde(default)]
    pub solve: solve::SolveSection,
    #[serde(default)]
    pub metabolics: metabolics::MetabolicsSection,
    #[serde(default)]
    pub statistics: statistics::StatisticsSection,
    #[serde(default)]
    pub report: report::ReportSection,
}

/// Load and validate a study file.
pub fn load_study(path: &Path) -> Result<(Study, StudyConfig)> {
    Study::load::<StudyConfig>(path)
}

/// All stages of a study, in data-flow order.
pub fn registry() -> Registry<StudyConfig> {
    let stages: Vec<Box<dyn Stage<StudyConfig>>> = vec![
        Box::new(ingest_instron::IngestInstron),
        Box::new(fit_contact::FitContact),
        Box::new(tracking::Tracking),
        Box::new(cohort::Cohort),
        Box::new(solve::Solve),
        Box::new(metabolics::Metabolics),
        Box::new(statistics::Statistics),
        Box::new(report::Report),
    ];
    Registry::new(stages).expect("stage registry is consistent")
}
