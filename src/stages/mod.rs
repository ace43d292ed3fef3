//! The study schema (one typed section per stage) and the registry of the
//! study's stages in data-flow order. The science lives in the domain modules;
//! the files here only move data between artifacts and those modules.

pub mod cohort;
pub mod fit_contact;
pub mod ingest_instron;
pub mod outcomes;
pub mod report;
pub mod solution;
pub mod solve;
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

/// `[metabolics]` (MODEL.md 10).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetabolicsSection {
    /// Basal rate b added to E_met [W/kg] (toolbox: 1; reported with and without).
    #[serde(default = "one")]
    pub basal_w_per_kg: f64,
    /// Node pairing for P_CE and Ė (MODEL.md 10.2, 10.8): "next" = x_{i+1} with
    /// (x_{i+1} − x_i)/h (our default, satisfies the collocated dynamics) or
    /// "toolbox" = x_i with (x_{i+1} − x_i)/h.
    #[serde(default = "default_pairing")]
    pub pairing: String,
    /// Vertical GRF threshold for stance [BW] (MODEL.md 10.7).
    #[serde(default = "default_stance")]
    pub stance_threshold_bw: f64,
}

fn one() -> f64 {
    1.0
}
fn default_pairing() -> String {
    "next".into()
}
fn default_stance() -> f64 {
    0.05
}

impl Default for MetabolicsSection {
    fn default() -> Self {
        MetabolicsSection { basal_w_per_kg: 1.0, pairing: default_pairing(), stance_threshold_bw: default_stance() }
    }
}

/// `[statistics]` (MODEL.md 10.4–10.5).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StatisticsSection {
    /// Significance level of the one-tailed tests.
    #[serde(default = "default_alpha")]
    pub alpha: f64,
}

fn default_alpha() -> f64 {
    0.05
}

impl Default for StatisticsSection {
    fn default() -> Self {
        StatisticsSection { alpha: default_alpha() }
    }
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
    pub metabolics: MetabolicsSection,
    #[serde(default)]
    pub statistics: StatisticsSection,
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
        Box::new(outcomes::Metabolics),
        Box::new(outcomes::Statistics),
        Box::new(report::Report),
    ];
    Registry::new(stages).expect("stage registry is consistent")
}
