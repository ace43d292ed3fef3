//! Study design: which subjects a study uses and whether their tracking data exist
//! (MODEL.md 9, "Data availability").
//!
//! * [`StudyDesign::Default`]: the subjects that have shared-data tracking files
//!   (`tracking/subjects.csv`: S001-S003), 3 × 10 = 30 runners.
//! * [`StudyDesign::Paper`]: all 28 subjects of the participant table, 28 × 10 = 280
//!   runners [PAPER]; needs tracking data for all of them, i.e. the full figshare dataset.

use crate::ingest::fukuchi::{
    self, FIGSHARE_DOI, FukuchiError, Participant, TrackingLocation, locate_tracking, read_participants,
    read_tracking_subjects,
};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StudyDesign {
    Default,
    Paper,
}

#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    #[error(
        "no tracking data (3.5 m/s) for subject(s) {missing:?} in {data_dir}; subjects with tracking data: {available:?}. \
         Looked for: {}. Subjects other than those of tracking/subjects.csv need the full Fukuchi et al. (2017) dataset \
         from figshare ({FIGSHARE_DOI}): put RBDSxxxprocessed.txt and RBDSxxxrunT35forces.txt into {data_dir}/fukuchi2017/",
        .looked.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    MissingTracking { data_dir: String, missing: Vec<u32>, available: Vec<u32>, looked: Vec<PathBuf> },
    #[error("subject {subject} is neither in the participant table nor in tracking/subjects.csv of {data_dir}")]
    UnknownSubject { subject: u32, data_dir: String },
    #[error("empty subject list")]
    NoSubjects,
    #[error(transparent)]
    Data(#[from] FukuchiError),
}

/// Tracking availability of one subject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubjectTracking {
    pub subject: u32,
    /// Where its data are, if anywhere.
    pub location: Option<TrackingLocation>,
    /// Paths looked at when nothing was found.
    pub looked: Vec<PathBuf>,
}

/// For each subject, where its tracking data are (or where they were looked for).
pub fn tracking_availability(data_dir: &Path, subjects: &[u32]) -> Vec<SubjectTracking> {
    subjects
        .iter()
        .map(|&subject| match locate_tracking(data_dir, subject) {
            Ok(loc) => SubjectTracking { subject, location: Some(loc), looked: Vec::new() },
            Err(looked) => SubjectTracking { subject, location: None, looked },
        })
        .collect()
}

/// The tracking locations of all `subjects`, or an error naming every subject without
/// data, the paths looked at and where the full dataset is.
pub fn require_tracking(data_dir: &Path, subjects: &[u32]) -> Result<Vec<(u32, TrackingLocation)>, DesignError> {
    if subjects.is_empty() {
        return Err(DesignError::NoSubjects);
    }
    let avail = tracking_availability(data_dir, subjects);
    let (ok, missing): (Vec<_>, Vec<_>) = avail.into_iter().partition(|a| a.location.is_some());
    if !missing.is_empty() {
        return Err(DesignError::MissingTracking {
            data_dir: data_dir.display().to_string(),
            missing: missing.iter().map(|m| m.subject).collect(),
            available: ok.iter().map(|a| a.subject).collect(),
            looked: missing.into_iter().flat_map(|m| m.looked).collect(),
        });
    }
    Ok(ok.into_iter().filter_map(|a| a.location.map(|l| (a.subject, l))).collect())
}

/// The subject list of a design (see module doc); not yet checked for tracking data.
pub fn design_subjects(design: StudyDesign, data_dir: &Path) -> Result<Vec<u32>, DesignError> {
    let v: Vec<u32> = match design {
        StudyDesign::Default => {
            let p = data_dir.join("tracking").join("subjects.csv");
            if !p.is_file() {
                return Err(FukuchiError::Missing { what: "tracking subject table".into(), looked: vec![p] }.into());
            }
            read_tracking_subjects(&p)?.iter().map(|s| s.subject).collect()
        }
        StudyDesign::Paper => read_participants(data_dir)?.iter().map(|p| p.subject).filter(|&s| s <= 28).collect(),
    };
    if v.is_empty() { Err(DesignError::NoSubjects) } else { Ok(v) }
}

/// The participants (height, mass, foot strike) of `subjects`: from the participant
/// table when present, else from `tracking/subjects.csv`.
pub fn study_participants(data_dir: &Path, subjects: &[u32]) -> Result<Vec<Participant>, DesignError> {
    let table = match read_participants(data_dir) {
        Ok(t) => t,
        Err(FukuchiError::Missing { .. }) => Vec::new(),
        Err(e) => return Err(e.into()),
    };
    let tracking_csv = data_dir.join("tracking").join("subjects.csv");
    let tracked: Vec<Participant> = if tracking_csv.is_file() {
        fukuchi::read_tracking_subjects(&tracking_csv)?.iter().map(|t| t.participant()).collect()
    } else {
        Vec::new()
    };
    subjects
        .iter()
        .map(|&s| {
            table
                .iter()
                .chain(&tracked)
                .find(|p| p.subject == s)
                .cloned()
                .ok_or_else(|| DesignError::UnknownSubject { subject: s, data_dir: data_dir.display().to_string() })
        })
        .collect()
}

/// Subjects of a design with verified tracking data and their participants.
pub fn resolve_design(design: StudyDesign, data_dir: &Path) -> Result<Vec<Participant>, DesignError> {
    let subjects = design_subjects(design, data_dir)?;
    require_tracking(data_dir, &subjects)?;
    study_participants(data_dir, &subjects)
}
