//! Stage `tracking`: the Fukuchi et al. (2017) data of the tracked subjects,
//! prepared for tracking (MODEL.md 8.4), and the subjects' anthropometrics.

use crate::ingest::fukuchi::{
    FigshareOptions, FootStrike, Participant, TrackingLocation, TrackingSource, load_half_cycle, locate_tracking,
    participant_table_candidates, read_participants,
};
use crate::ingest::tracking::{DEFAULT_NODES, MIN_NODES, check_conventions, prepare};
use crate::pipeline::{Artifact, RawInput, RunCtx, Stage, Study, Table};
use anyhow::{Result, anyhow};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[tracking]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackingSection {
    /// Data folder (relative to the study file; `MIDSOLE_DATA_DIR` overrides it).
    /// Its files enter the key by content, not by path.
    pub data_dir: String,
    /// Subjects to track (Fukuchi ids).
    pub subjects: Vec<u32>,
    /// Collocation intervals N (MODEL.md 8.2).
    pub nodes: usize,
}

impl Default for TrackingSection {
    fn default() -> Self {
        TrackingSection { data_dir: "../../shared/data".into(), subjects: vec![1, 2, 3], nodes: DEFAULT_NODES }
    }
}

/// The data folder of a study: `MIDSOLE_DATA_DIR`, else `[tracking] data_dir`.
impl TrackingSection {
    /// Ranges: `subjects` non-empty, without repeats, each ≥ 1; `nodes` ≥
    /// [`MIN_NODES`]; `data_dir` not empty.
    pub fn validate(&self) -> Result<(), super::Invalid> {
        if self.data_dir.trim().is_empty() {
            return Err(super::Invalid::new("data_dir", "must not be empty"));
        }
        if self.subjects.is_empty() {
            return Err(super::Invalid::new("subjects", "names no subject"));
        }
        if self.subjects.contains(&0) {
            return Err(super::Invalid::new("subjects", "subject numbers start at 1 (RBDS001)"));
        }
        for (i, s) in self.subjects.iter().enumerate() {
            if self.subjects[..i].contains(s) {
                return Err(super::Invalid::new("subjects", format!("subject {s} is listed twice")));
            }
        }
        if self.nodes < MIN_NODES {
            return Err(super::Invalid::new(
                "nodes",
                format!("{} is fewer than the {MIN_NODES} collocation nodes a stride needs", self.nodes),
            ));
        }
        Ok(())
    }
}

pub fn data_dir(study: &Study, sec: &TrackingSection) -> PathBuf {
    match std::env::var_os("MIDSOLE_DATA_DIR") {
        Some(p) => PathBuf::from(p),
        None => study.resolve(&sec.data_dir),
    }
}

/// One node of one tracked signal of one subject (the `tracking` table; angles
/// in rad with the MODEL.md 3.2 conventions, GRF in body weights).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignalRow {
    pub subject: i64,
    /// Collocation node i = 0..N−1.
    pub node: i64,
    /// Phase i/N of the half cycle.
    pub phase: f64,
    pub variable: String,
    pub mean: f64,
    /// Floored variance (MODEL.md 8.4 step 2).
    pub var: f64,
}

/// One tracked subject (the `subjects` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubjectRow {
    pub subject: i64,
    pub height_m: f64,
    pub mass_kg: f64,
    /// [`FootStrike::name`] at 3.5 m/s ("" = not recorded).
    pub foot_strike_right: String,
    pub foot_strike_left: String,
    /// Where the tracking data came from, relative to the data folder.
    pub source: String,
}

impl SubjectRow {
    /// Back to the participant (age and gender are not stored).
    pub fn participant(&self) -> Result<Participant> {
        let parse = |s: &str| FootStrike::parse(s).map_err(|e| anyhow!(e));
        Ok(Participant {
            subject: self.subject as u32,
            age: None,
            height_m: self.height_m,
            mass_kg: self.mass_kg,
            gender: None,
            foot_strike_right_35: parse(&self.foot_strike_right)?,
            foot_strike_left_35: parse(&self.foot_strike_left)?,
        })
    }
}

/// The source column: paths relative to the data folder, so that the table
/// does not depend on where the data live.
fn source_label(source: &TrackingSource, dir: &Path) -> String {
    let rel = |p: &Path| p.strip_prefix(dir).unwrap_or(p).display().to_string();
    match source {
        TrackingSource::TrackingCsv { path } => format!("tracking csv {}", rel(path)),
        TrackingSource::Figshare { processed, forces, n_steps } => {
            format!("figshare {} + {} ({n_steps} steps)", rel(processed), rel(forces))
        }
    }
}

/// Stage `tracking`.
pub struct Tracking;

impl Stage<super::StudyConfig> for Tracking {
    fn name(&self) -> &'static str {
        "tracking"
    }
    fn version(&self) -> &'static str {
        "2"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &[]
    }
    fn location_keys(&self) -> &'static [&'static str] {
        &["data_dir"]
    }
    fn raw_inputs(&self, study: &Study, config: &super::StudyConfig) -> Result<Vec<RawInput>> {
        let sec = &config.tracking;
        let dir = data_dir(study, sec);
        let table = participant_table_candidates(&dir).into_iter().find(|p| p.is_file()).ok_or_else(|| {
            study.key_error(
                "tracking.data_dir",
                format!(
                    "no participant table (fukuchi2017/RBDSinfo.txt or subjects.csv) under {}; the public dataset is \
                     Fukuchi et al. (2017), figshare doi:10.6084/m9.figshare.4543435",
                    dir.display()
                ),
            )
        })?;
        let rel = |p: &Path| p.strip_prefix(&dir).unwrap_or(p).display().to_string();
        let mut v = vec![RawInput { label: rel(&table), path: table.clone() }];
        for &s in &sec.subjects {
            match locate_tracking(&dir, s) {
                Ok(TrackingLocation::Csv(p)) => v.push(RawInput { label: rel(&p), path: p }),
                Ok(TrackingLocation::Figshare { processed, forces }) => {
                    v.push(RawInput { label: rel(&processed), path: processed });
                    v.push(RawInput { label: rel(&forces), path: forces });
                }
                Err(looked) => {
                    let looked: Vec<String> = looked.iter().map(|p| p.display().to_string()).collect();
                    return Err(study.key_error(
                        "tracking.subjects",
                        format!(
                            "no tracking data for subject {s} (looked for {}); the full dataset is Fukuchi et al. \
                             (2017), figshare doi:10.6084/m9.figshare.4543435",
                            looked.join(", ")
                        ),
                    ));
                }
            }
        }
        Ok(v)
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let sec = &config.tracking;
        let dir = data_dir(ctx.study, sec);
        let participants = read_participants(&dir)?;
        let mut signals: Vec<SignalRow> = Vec::new();
        let mut subjects: Vec<SubjectRow> = Vec::with_capacity(sec.subjects.len());
        for &s in &sec.subjects {
            let p = participants
                .iter()
                .find(|p| p.subject == s)
                .ok_or_else(|| anyhow!("subject {s} is not in the participant table of {}", dir.display()))?;
            let data = load_half_cycle(&dir, s, &FigshareOptions::default())?;
            check_conventions(&data)?;
            let table = prepare(&data, sec.nodes)?;
            signals.extend(table.rows.iter().map(|r| SignalRow {
                subject: s as i64,
                node: r.node as i64,
                phase: r.phase,
                variable: r.variable.clone(),
                mean: r.mean,
                var: r.var,
            }));
            subjects.push(SubjectRow {
                subject: s as i64,
                height_m: p.height_m,
                mass_kg: p.mass_kg,
                foot_strike_right: FootStrike::name(p.foot_strike_right_35).into(),
                foot_strike_left: FootStrike::name(p.foot_strike_left_35).into(),
                source: source_label(&data.source, &dir),
            });
        }
        let tt = Table::from_rows(&signals)?
            .with_meta("units", "angles rad (MODEL.md 3.2 conventions), GRF in body weights")
            .with_meta("nodes", sec.nodes.to_string())
            .with_meta(
                "preparation",
                "mirrored periodic interpolation, variance floor after resampling (MODEL.md 8.4)",
            );
        ctx.out.write_table("tracking", &tt)?;
        ctx.out.write_table("subjects", &Table::from_rows(&subjects)?)?;
        ctx.note("subjects", sec.subjects.len());
        Ok(())
    }
}

/// The rows of the tracking artifact's `tracking` table.
pub fn signal_rows(tracking: &Artifact) -> Result<Vec<SignalRow>> {
    tracking.table("tracking")?.rows()
}

/// Participants of the tracked subjects, from the tracking artifact.
pub fn participants(tracking: &Artifact) -> Result<Vec<Participant>> {
    tracking.table("subjects")?.rows::<SubjectRow>()?.iter().map(SubjectRow::participant).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::table::assert_round_trip;

    #[test]
    fn tracking_tables_round_trip_with_their_columns() {
        let signals = vec![
            SignalRow { subject: 1, node: 0, phase: 0.0, variable: "hip_r".into(), mean: 0.3, var: 1e-4 },
            SignalRow { subject: 1, node: 1, phase: 0.01, variable: "GRFy_r".into(), mean: 2.1, var: 0.01 },
        ];
        assert_round_trip(&signals);
        assert_eq!(
            Table::from_rows(&signals).unwrap().names(),
            ["subject", "node", "phase", "variable", "mean", "var"]
        );
        let subjects = vec![SubjectRow {
            subject: 2,
            height_m: 1.8,
            mass_kg: 70.0,
            foot_strike_right: FootStrike::name(Some(FootStrike::Rearfoot)).into(),
            foot_strike_left: FootStrike::name(None).into(),
            source: "tracking csv tracking/RBDS002runT35.csv".into(),
        }];
        assert_round_trip(&subjects);
        assert_eq!(
            Table::from_rows(&subjects).unwrap().names(),
            ["subject", "height_m", "mass_kg", "foot_strike_right", "foot_strike_left", "source"]
        );
        let p = subjects[0].participant().unwrap();
        assert_eq!((p.foot_strike_right_35, p.foot_strike_left_35), (Some(FootStrike::Rearfoot), None));
    }
}
