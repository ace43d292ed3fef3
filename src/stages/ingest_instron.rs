//! Stage `ingest_instron`: the Instron exports listed in the manifest, parsed,
//! unit-converted and sign-normalised (P Sec. 2.1, MODEL.md 12), as one long
//! table of samples plus one row per file.

use crate::ingest::instron::{Recording, parse_manifest, read_dataset};
use crate::ingest::recording::{Material, Region, Repetition};
use crate::pipeline::{Artifact, RawInput, RunCtx, Stage, Study, Table};
use anyhow::Result;
use serde::{Deserialize, Serialize};

/// `[ingest_instron]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IngestInstronSection {
    /// Folder with `manifest.toml` and the exports it lists (relative to the study file).
    pub dir: String,
}

impl Default for IngestInstronSection {
    fn default() -> Self {
        IngestInstronSection { dir: "../data/instron".into() }
    }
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
            material: e.material,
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
    pub t_s: Vec<f64>,
    pub d_mm: Vec<f64>,
    pub f_n: Vec<f64>,
}

impl StoredCurve {
    /// A borrowed view for the contact fit.
    pub fn repetition(&self) -> Repetition<'_> {
        Repetition {
            material: self.material,
            region: self.region,
            setup: self.setup,
            repetition: self.repetition,
            source: "ingest_instron/curves",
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
                material: r.material,
                region: r.region,
                setup: r.setup as u32,
                repetition: r.rep as u32,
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
pub fn read_curves(ingest: &Artifact) -> Result<Vec<StoredCurve>> {
    Ok(curves_from_rows(&ingest.table("curves")?.rows::<CurveRow>()?))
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
    fn location_keys(&self) -> &'static [&'static str] {
        &["dir"]
    }
    fn raw_inputs(&self, study: &Study, config: &super::StudyConfig) -> Result<Vec<RawInput>> {
        let dir = study.resolve(&config.ingest_instron.dir);
        let mpath = dir.join("manifest.toml");
        let text = std::fs::read_to_string(&mpath)
            .map_err(|e| study.key_error("ingest_instron.dir", format!("cannot read {}: {e}", mpath.display())))?;
        let manifest = parse_manifest(&text, &mpath)?;
        let mut v = vec![RawInput { label: "manifest.toml".into(), path: mpath.clone() }];
        for r in manifest.recordings {
            let path = dir.join(&r.file);
            if !path.is_file() {
                return Err(study.key_error(
                    "ingest_instron.dir",
                    format!("{} lists {}, which does not exist", mpath.display(), path.display()),
                ));
            }
            v.push(RawInput { label: r.file.clone(), path });
        }
        Ok(v)
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let recs = read_dataset(&ctx.study.resolve(&config.ingest_instron.dir))?;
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
            row(Material::Soft, Region::Rf, 1, 1, 0.0),
            row(Material::Soft, Region::Rf, 1, 1, 0.01),
            row(Material::Control, Region::Ff, 10, 20, 0.1),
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
    fn recordings_are_runs_of_equal_identity() {
        let rows = vec![
            row(Material::Soft, Region::Rf, 1, 1, 0.0),
            row(Material::Soft, Region::Rf, 1, 1, 0.01),
            row(Material::Soft, Region::Rf, 1, 2, 0.0),
            row(Material::Soft, Region::Ff, 1, 2, 0.0),
        ];
        let c = curves_from_rows(&rows);
        assert_eq!(c.len(), 3);
        assert_eq!(c[0].t_s, [0.0, 0.01]);
        assert_eq!((c[1].repetition, c[2].region), (2, Region::Ff));
        assert_eq!(c[0].repetition().source, "ingest_instron/curves");
    }
}
