//! Stage `ingest_instron`: the Instron exports of the study's materials (each
//! catalogue entry with `[instron]` names a folder with a `manifest.toml`),
//! parsed, unit-converted and sign-normalised (P Sec. 2.1, MODEL.md 12), as one
//! long table of samples plus one row per file.

use crate::ingest::instron::{
    InstronError, ManifestEntry, Recording, check_coverage, parse_manifest, read_entries, recording_line,
};
use crate::ingest::recording::{Material, Region, Repetition};
use crate::pipeline::{Artifact, RawInput, RunCtx, Stage, Study, Table};
use anyhow::{Result, anyhow};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// One recordings folder and the manifest entries of the study's materials in it.
#[derive(Debug, Clone)]
pub struct Source {
    pub dir: PathBuf,
    pub manifest: PathBuf,
    pub entries: Vec<ManifestEntry>,
}

/// The recordings of the study's materials: every catalogue entry with
/// `[instron]`, its folder's manifest read once per folder. Every material a
/// manifest names must be in the catalogue, and every material the study takes
/// from a folder must have the whole protocol there (errors name the manifest
/// and, where it applies, its line).
pub fn sources(config: &super::StudyConfig) -> Result<Vec<Source>> {
    let mut out: Vec<(Source, Vec<Material>)> = Vec::new();
    for m in config.used_materials() {
        let Some(dir) = config.material(&m)?.instron_dir.clone() else { continue };
        match out.iter_mut().find(|(s, _)| s.dir == dir) {
            Some((_, ms)) => ms.push(m),
            None => {
                let manifest = dir.join("manifest.toml");
                out.push((Source { dir, manifest, entries: Vec::new() }, vec![m]));
            }
        }
    }
    let mut sources = Vec::new();
    for (mut src, materials) in out {
        let text = std::fs::read_to_string(&src.manifest).map_err(|e| {
            anyhow!(
                "cannot read {} (the Instron manifest of {}): {e}",
                src.manifest.display(),
                materials.iter().map(|m| m.as_str()).collect::<Vec<_>>().join(", ")
            )
        })?;
        let manifest = parse_manifest(&text, &src.manifest)?;
        for (k, e) in manifest.recordings.iter().enumerate() {
            if config.catalogue.get(&e.material).is_err() {
                return Err(InstronError::Manifest {
                    path: src.manifest.clone(),
                    line: recording_line(&text, k),
                    msg: format!(
                        "recording '{}': unknown material `{}` (the catalogue {} has {})",
                        e.file,
                        e.material.as_str(),
                        config.catalogue.dir.display(),
                        config.catalogue.names().join(", ")
                    ),
                }
                .into());
            }
        }
        for m in &materials {
            check_coverage(&manifest, &src.manifest, m)?;
        }
        src.entries = manifest.recordings.into_iter().filter(|e| materials.contains(&e.material)).collect();
        for e in &src.entries {
            let path = src.dir.join(&e.file);
            if !path.is_file() {
                return Err(anyhow!("{} lists {}, which does not exist", src.manifest.display(), path.display()));
            }
        }
        sources.push(src);
    }
    Ok(sources)
}

/// One sample of the `curves` table (units s, mm, N; compression positive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    pub material: Material,
    pub region: Region,
    pub setup: i64,
    pub rep: i64,
    pub t_s: f64,
    pub d_mm: f64,
    #[serde(rename = "F_N")]
    pub f_n: f64,
}

/// One file of the `recordings` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingRow {
    pub file: String,
    /// Export layout as detected (`Bluehill`, `WaveMatrix`).
    pub format: String,
    pub samples: i64,
}

/// The `curves` rows of the recordings, in manifest order.
pub fn curve_rows(recs: &[Recording]) -> Vec<CurveRow> {
    let mut rows = Vec::with_capacity(recs.iter().map(|r| r.curve.t_s.len()).sum());
    for r in recs {
        let e = &r.entry;
        let c = &r.curve;
        rows.extend((0..c.t_s.len()).map(|i| CurveRow {
            material: e.material.clone(),
            region: e.region,
            setup: e.setup as i64,
            rep: e.repetition as i64,
            t_s: c.t_s[i],
            d_mm: c.d_mm[i],
            f_n: c.f_n[i],
        }));
    }
    rows
}

/// One repetition read back from the `curves` table.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredCurve {
    pub material: Material,
    pub region: Region,
    pub setup: u32,
    pub repetition: u32,
    /// The recording's file (as the manifest names it) when the `recordings`
    /// table gives it, else the curves table and the repetition's identity: the
    /// fit's errors name it.
    pub file: String,
    pub t_s: Vec<f64>,
    pub d_mm: Vec<f64>,
    pub f_n: Vec<f64>,
}

impl StoredCurve {
    /// A borrowed view for the contact fit.
    pub fn repetition(&self) -> Repetition<'_> {
        Repetition {
            material: &self.material,
            region: self.region,
            setup: self.setup,
            repetition: self.repetition,
            source: &self.file,
            t_s: &self.t_s,
            d_mm: &self.d_mm,
            f_n: &self.f_n,
        }
    }
}

/// Split `curves` rows into recordings: a recording is a maximal run of rows
/// with the same (material, region, setup, rep), as the stage writes them.
pub fn curves_from_rows(rows: &[CurveRow]) -> Vec<StoredCurve> {
    let mut out: Vec<StoredCurve> = Vec::new();
    for r in rows {
        let same = out.last().is_some_and(|c| {
            c.repetition as i64 == r.rep
                && c.setup as i64 == r.setup
                && c.region == r.region
                && c.material == r.material
        });
        if !same {
            out.push(StoredCurve {
                material: r.material.clone(),
                region: r.region,
                setup: r.setup as u32,
                repetition: r.rep as u32,
                file: format!(
                    "ingest_instron/curves ({} {} setup {} repetition {})",
                    r.material, r.region, r.setup, r.rep
                ),
                t_s: Vec::new(),
                d_mm: Vec::new(),
                f_n: Vec::new(),
            });
        }
        let c = out.last_mut().expect("pushed above");
        c.t_s.push(r.t_s);
        c.d_mm.push(r.d_mm);
        c.f_n.push(r.f_n);
    }
    out
}

/// The recordings of an ingest_instron artifact.
/// Each carries its file from the `recordings` table, which the stage writes in
/// the same order, when that table matches recording by recording.
pub fn read_curves(ingest: &Artifact) -> Result<Vec<StoredCurve>> {
    let mut curves = curves_from_rows(&ingest.table("curves")?.rows::<CurveRow>()?);
    attach_files(&mut curves, ingest.table("recordings")?.rows()?);
    Ok(curves)
}

/// Gives each curve its file from the `recordings` rows when they agree one by
/// one (same count, same sample counts); otherwise the curves keep their
/// table-and-identity names.
pub fn attach_files(curves: &mut [StoredCurve], files: Vec<RecordingRow>) {
    let matches = files.len() == curves.len()
        && files.iter().zip(curves.iter()).all(|(f, c)| usize::try_from(f.samples).is_ok_and(|n| n == c.t_s.len()));
    if matches {
        for (c, f) in curves.iter_mut().zip(files) {
            c.file = f.file;
        }
    }
}

/// Stage `ingest_instron`.
pub struct IngestInstron;

impl Stage<super::StudyConfig> for IngestInstron {
    fn name(&self) -> &'static str {
        "ingest_instron"
    }
    fn version(&self) -> &'static str {
        "1"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &[]
    }
    fn raw_inputs(&self, _study: &Study, config: &super::StudyConfig) -> Result<Vec<RawInput>> {
        let mut v = Vec::new();
        for src in sources(config)? {
            // Labels identify a file by folder name and path in it, not by where the
            // checkout is, so the key is the same in every clone.
            let folder = src.dir.file_name().map(|f| f.to_string_lossy().to_string()).unwrap_or_default();
            v.push(RawInput { label: format!("{folder}/manifest.toml"), path: src.manifest.clone() });
            for e in &src.entries {
                v.push(RawInput { label: format!("{folder}/{}", e.file), path: src.dir.join(&e.file) });
            }
        }
        Ok(v)
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let mut recs = Vec::new();
        for src in sources(config)? {
            recs.extend(read_entries(&src.dir, src.entries)?);
        }
        let curves = Table::from_rows(&curve_rows(&recs))?.with_meta("units", "s, mm, N; compression positive");
        ctx.out.write_table("curves", &curves)?;
        let files: Vec<RecordingRow> = recs
            .iter()
            .map(|r| RecordingRow {
                file: r.entry.file.clone(),
                format: format!("{:?}", r.format),
                samples: r.curve.t_s.len() as i64,
            })
            .collect();
        ctx.out.write_table("recordings", &Table::from_rows(&files)?)?;
        ctx.note("recordings", recs.len());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::table::assert_round_trip;

    fn row(material: Material, region: Region, setup: i64, rep: i64, t: f64) -> CurveRow {
        CurveRow { material, region, setup, rep, t_s: t, d_mm: 0.5 * t, f_n: 100.0 * t }
    }

    #[test]
    fn curves_and_recordings_round_trip() {
        let rows = vec![
            row(Material::soft(), Region::Rf, 1, 1, 0.0),
            row(Material::soft(), Region::Rf, 1, 1, 0.01),
            row(Material::control(), Region::Ff, 10, 20, 0.1),
        ];
        assert_round_trip(&rows);
        let t = Table::from_rows(&rows).unwrap();
        assert_eq!(t.names(), ["material", "region", "setup", "rep", "t_s", "d_mm", "F_N"]);
        assert_eq!(t.str("material").unwrap(), ["soft", "soft", "control"]);
        let files = vec![RecordingRow { file: "a.csv".into(), format: "Bluehill".into(), samples: 2 }];
        assert_round_trip(&files);
        assert_eq!(Table::from_rows(&files).unwrap().names(), ["file", "format", "samples"]);
    }

    #[test]
    fn fit_errors_on_stored_curves_name_the_recording_file() {
        // a recording whose force never rises: the fit's error must say which file
        let rows: Vec<CurveRow> = (0..200)
            .map(|i| CurveRow { f_n: 0.0, ..row(Material::soft(), Region::Rf, 1, 1, f64::from(i) * 5e-4) })
            .collect();
        let mut curves = curves_from_rows(&rows);
        attach_files(
            &mut curves,
            vec![RecordingRow { file: "soft/rf1_rep01.csv".into(), format: "Bluehill".into(), samples: 200 }],
        );
        let reps: Vec<_> = curves.iter().map(|c| c.repetition()).collect();
        let soft = Material::soft();
        let e = crate::contact::fit::fit_contact(
            &reps,
            &crate::contact::fit::FitOptions::default(),
            std::slice::from_ref(&soft),
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("soft/rf1_rep01.csv"), "{e}");
        // a recordings table that does not match leaves the identity in the name
        let mut curves = curves_from_rows(&rows);
        attach_files(&mut curves, vec![]);
        assert_eq!(curves[0].file, format!("ingest_instron/curves ({soft} RF setup 1 repetition 1)"));
    }

    #[test]
    fn recordings_are_runs_of_equal_identity() {
        let rows = vec![
            row(Material::soft(), Region::Rf, 1, 1, 0.0),
            row(Material::soft(), Region::Rf, 1, 1, 0.01),
            row(Material::soft(), Region::Rf, 1, 2, 0.0),
            row(Material::soft(), Region::Ff, 1, 2, 0.0),
        ];
        let c = curves_from_rows(&rows);
        assert_eq!(c.len(), 3);
        assert_eq!(c[0].t_s, [0.0, 0.01]);
        assert_eq!((c[1].repetition, c[2].region), (2, Region::Ff));
        assert!(c[0].repetition().source.starts_with("ingest_instron/curves ("));
    }
}
