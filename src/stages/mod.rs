//! The study schema (one typed section per stage) and the registry of the
//! study's stages in data-flow order. The science lives in the domain modules;
//! the files here only move data between artifacts and those modules.

pub mod cohort;
pub mod design;
pub mod fit_contact;
pub mod ingest_instron;
pub mod metabolics;
pub mod report;
pub mod sensitivity;
pub mod solve;
pub mod statistics;
pub mod tracking;

use crate::ingest::recording::Material;
use crate::materials::{Catalogue, MaterialEntry};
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
    /// Material catalogue folder ([`crate::materials`]), relative to the study file.
    #[serde(default = "default_catalogue")]
    pub catalogue: String,
}

impl StudySection {
    /// `name` and `artifacts` must not be empty (the name labels the report, the
    /// artifacts folder is where everything is written).
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.name.trim().is_empty() {
            return Err(Invalid::new("name", "must not be empty"));
        }
        if self.artifacts.trim().is_empty() {
            return Err(Invalid::new("artifacts", "must not be empty (a folder relative to the study file)"));
        }
        if self.catalogue.trim().is_empty() {
            return Err(Invalid::new("catalogue", "must not be empty (a folder relative to the study file)"));
        }
        Ok(())
    }
}

/// A study value outside its documented range or set: the key within its
/// section and what is wrong. [`load_study`] adds the file, line and section.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub key: &'static str,
    pub message: String,
}

impl Invalid {
    pub fn new(key: &'static str, message: impl Into<String>) -> Self {
        Invalid { key, message: message.into() }
    }
}

/// `v` must be finite and > 0.
pub(crate) fn positive(key: &'static str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(Invalid::new(key, format!("{v} must be a finite number > 0"))) }
}

/// `v` must be finite and ≥ 0.
pub(crate) fn non_negative(key: &'static str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(key, format!("{v} must be a finite number ≥ 0")))
    }
}

/// `v` must lie in the open interval (0, 1).
pub(crate) fn open_unit(key: &'static str, v: f64) -> Result<(), Invalid> {
    if v > 0.0 && v < 1.0 { Ok(()) } else { Err(Invalid::new(key, format!("{v} must lie strictly between 0 and 1"))) }
}

fn default_artifacts() -> String {
    "../artifacts".into()
}

fn default_catalogue() -> String {
    "../data/materials".into()
}

/// The whole study file. Every section rejects unknown keys, so typos are
/// reported with their line by the TOML parser.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    pub study: StudySection,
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
    pub sensitivity: sensitivity::SensitivitySection,
    #[serde(default)]
    pub design: design::DesignSection,
    #[serde(default)]
    pub statistics: statistics::StatisticsSection,
    #[serde(default)]
    pub report: report::ReportSection,
    /// The catalogue named by `[study] catalogue`, loaded by [`load_study`]. It is
    /// not part of the sections: what of it a stage uses enters that stage's key
    /// through its raw inputs (recordings) or its items (contact parameters), so
    /// that a description changes no key.
    #[serde(skip)]
    pub catalogue: Catalogue,
}

impl StudyConfig {
    /// Every material the study uses: the compared ones, the reference and the
    /// material of the generic guesses, in that order without repeats.
    pub fn used_materials(&self) -> Vec<Material> {
        let mut v: Vec<Material> = Vec::new();
        for m in self.solve.materials.iter().chain([&self.solve.reference, &self.solve.guess_material]) {
            if !v.contains(m) {
                v.push(m.clone());
            }
        }
        v
    }

    /// The catalogue entry of a material the study uses.
    pub fn material(&self, m: &Material) -> Result<&MaterialEntry> {
        self.catalogue.get(m)
    }
}

/// Load and validate a study file: the sections, then the catalogue and the
/// materials the study names (errors name the study file, the key and its line).
pub fn load_study(path: &Path) -> Result<(Study, StudyConfig)> {
    let (study, mut config) = Study::load::<StudyConfig>(path)?;
    let text = std::fs::read_to_string(path)?;
    // Every section's values against their documented ranges, before anything runs
    // or is written (README "Studies": the table of keys and ranges).
    let c = &config;
    let checks: [(&str, Result<(), Invalid>); 10] = [
        ("study", c.study.validate()),
        ("fit_contact", c.fit_contact.validate()),
        ("tracking", c.tracking.validate()),
        ("cohort", c.cohort.validate()),
        ("solve", c.solve.validate()),
        ("metabolics", c.metabolics.validate()),
        ("sensitivity", c.sensitivity.validate()),
        ("design", c.design.validate()),
        ("statistics", c.statistics.validate()),
        ("report", c.report.validate()),
    ];
    for (section, check) in checks {
        if let Err(e) = check {
            return Err(study.key_error_at(&text, section, e.key, e.message));
        }
    }
    let dir = study.resolve(&config.study.catalogue);
    config.catalogue =
        Catalogue::load(&dir).map_err(|e| study.key_error_at(&text, "study", "catalogue", format!("{e:#}")))?;
    let known = |m: &Material| config.catalogue.get(m).map(|_| ()).map_err(|e| e.to_string());
    for m in &config.solve.materials {
        known(m).map_err(|e| study.key_error_at(&text, "solve", "materials", e))?;
    }
    if config.solve.materials.is_empty() {
        return Err(study.key_error_at(&text, "solve", "materials", "names no material"));
    }
    known(&config.solve.guess_material).map_err(|e| study.key_error_at(&text, "solve", "guess_material", e))?;
    if !config.solve.materials.contains(&config.solve.reference) {
        return Err(study.key_error_at(
            &text,
            "solve",
            "reference",
            format!(
                "`{}` is not one of the compared materials ({})",
                config.solve.reference.as_str(),
                config.solve.materials.iter().map(|m| m.as_str()).collect::<Vec<_>>().join(", ")
            ),
        ));
    }
    if config.design.enabled && !config.solve.materials.contains(&config.design.reference) {
        return Err(study.key_error_at(
            &text,
            "design",
            "reference",
            format!("`{}` is not one of [solve] materials", config.design.reference.as_str()),
        ));
    }
    // The contact laws the solves will use must be physical before anything runs.
    let range = config.fit_contact.law_range_mm;
    for m in config.used_materials() {
        let e = config.catalogue.get(&m)?;
        match config.solve.contact {
            solve::ContactSource::Catalogue if e.eq1.is_some() => e.check_explicit(range)?,
            solve::ContactSource::Catalogue => {}
            solve::ContactSource::Fitted if e.instron_dir.is_none() => {
                return Err(study.key_error_at(
                    &text,
                    "solve",
                    "contact",
                    format!(
                        "\"fitted\" needs Instron recordings, and material `{}` ({}) has none",
                        m.as_str(),
                        e.file.display()
                    ),
                ));
            }
            solve::ContactSource::Fitted => {}
        }
    }
    Ok((study, config))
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
        Box::new(sensitivity::SensitivityStage),
        Box::new(design::DesignStage),
        Box::new(statistics::Statistics),
        Box::new(report::Report),
    ];
    Registry::new(stages).expect("stage registry is consistent")
}
