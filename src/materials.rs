//! The material catalogue: every midsole a study can compare, one small TOML
//! file per material in one folder (the repository's `data/materials/`).
//!
//! An entry names the material (its file stem), describes it, and says where its
//! contact law comes from: explicit P Eq. 1 parameters per region (`[eq1.rf]`,
//! `[eq1.ff]`, P Tab. 2 units), Instron recordings (`[instron] dir`, a folder
//! with a `manifest.toml`, fitted by the `fit_contact` stage, MODEL.md 12), or
//! both (SOFT and CONTROL: P Tab. 2 values, with the synthetic recordings as
//! their measured source). Which of the two a study uses is `[solve] contact`.
//!
//! The description is for people only: it enters no key.

use crate::contact::Eq1Params;
use crate::ingest::recording::{Material, Region};
use anyhow::{Context, Result, anyhow, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Explicit Eq. 1 parameters of both regions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionParams {
    pub rf: Eq1Params,
    pub ff: Eq1Params,
}

impl RegionParams {
    pub fn get(&self, region: Region) -> Eq1Params {
        match region {
            Region::Rf => self.rf,
            Region::Ff => self.ff,
        }
    }
    /// (RF, FF), the order the model takes them in.
    pub fn pair(&self) -> (Eq1Params, Eq1Params) {
        (self.rf, self.ff)
    }
}

/// `[instron]` of an entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct InstronSource {
    /// Folder with `manifest.toml`, relative to the entry file.
    dir: String,
}

/// An entry file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct EntryFile {
    description: String,
    #[serde(default)]
    eq1: Option<RegionParams>,
    #[serde(default)]
    instron: Option<InstronSource>,
}

/// One material of the catalogue.
#[derive(Debug, Clone, PartialEq)]
pub struct MaterialEntry {
    pub name: Material,
    pub description: String,
    /// The entry file (for messages).
    pub file: PathBuf,
    pub eq1: Option<RegionParams>,
    /// Folder of the material's Instron recordings (with `manifest.toml`).
    pub instron_dir: Option<PathBuf>,
}

/// All entries of a catalogue folder, by name.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Catalogue {
    pub dir: PathBuf,
    pub entries: BTreeMap<Material, MaterialEntry>,
}

impl Catalogue {
    /// Read every `*.toml` of `dir` (the file stem is the material's name).
    pub fn load(dir: &Path) -> Result<Catalogue> {
        let rd = std::fs::read_dir(dir).with_context(|| format!("material catalogue {}", dir.display()))?;
        let mut files: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        let mut entries = BTreeMap::new();
        for file in files {
            let e = MaterialEntry::load(&file)?;
            entries.insert(e.name.clone(), e);
        }
        if entries.is_empty() {
            bail!("material catalogue {} has no entries (*.toml)", dir.display());
        }
        Ok(Catalogue { dir: dir.to_path_buf(), entries })
    }

    /// The entry of `m`; the error lists the catalogue's names.
    pub fn get(&self, m: &Material) -> Result<&MaterialEntry> {
        self.entries.get(m).ok_or_else(|| {
            anyhow!(
                "unknown material `{}`: the catalogue {} has {}",
                m.as_str(),
                self.dir.display(),
                self.names().join(", ")
            )
        })
    }

    pub fn names(&self) -> Vec<&str> {
        self.entries.keys().map(|m| m.as_str()).collect()
    }
}

impl MaterialEntry {
    /// Read and check one entry file.
    pub fn load(file: &Path) -> Result<MaterialEntry> {
        let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
        let name = Material::new(stem).map_err(|e| anyhow!("{}: {e}", file.display()))?;
        let text = std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
        let raw: EntryFile =
            toml::from_str(&text).map_err(|e| anyhow!("{}: {}", file.display(), e.to_string().trim()))?;
        if raw.eq1.is_none() && raw.instron.is_none() {
            bail!(
                "{}: material `{stem}` has neither [eq1.rf]/[eq1.ff] parameters nor [instron] recordings",
                file.display()
            );
        }
        let base = file.parent().unwrap_or(Path::new("."));
        let instron_dir = raw.instron.map(|i| base.join(i.dir));
        Ok(MaterialEntry { name, description: raw.description, file: file.to_path_buf(), eq1: raw.eq1, instron_dir })
    }

    /// Check the explicit parameters over 0–`range_mm`; the error names the file and region.
    pub fn check_explicit(&self, range_mm: f64) -> Result<()> {
        if let Some(p) = &self.eq1 {
            for region in Region::ALL {
                p.get(region).check_physical(range_mm).map_err(|e| {
                    anyhow!(
                        "{}: material `{}`, region {}: non-physical contact law: {e}",
                        self.file.display(),
                        self.name.as_str(),
                        region.as_str()
                    )
                })?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(format!("{name}.toml"));
        std::fs::write(&p, text).unwrap();
        p
    }

    const SOFT: &str = "description = \"x\"\n[eq1.rf]\nalpha1 = 27.48\nalpha2 = 2.80\nalpha3 = 0.14\nbeta = 0.03\n\
                        [eq1.ff]\nalpha1 = 111.50\nalpha2 = -6.63\nalpha3 = 1.67\nbeta = 0.15\n";

    #[test]
    fn the_repository_catalogue_has_p_tab2() {
        let c = Catalogue::load(Path::new("data/materials")).unwrap();
        for (name, rf, ff) in [
            ("soft", Eq1Params::PAPER_SOFT_RF, Eq1Params::PAPER_SOFT_FF),
            ("control", Eq1Params::PAPER_CONTROL_RF, Eq1Params::PAPER_CONTROL_FF),
        ] {
            let e = c.get(&Material::new(name).unwrap()).unwrap();
            assert_eq!(e.eq1.unwrap().pair(), (rf, ff), "{name}");
            assert!(e.instron_dir.as_ref().unwrap().join("manifest.toml").is_file());
            e.check_explicit(25.0).unwrap();
        }
    }

    #[test]
    fn entries_are_checked() {
        let d = tempfile::tempdir().unwrap();
        write(d.path(), "soft", SOFT);
        let c = Catalogue::load(d.path()).unwrap();
        let e = c.get(&Material::new("eva").unwrap()).unwrap_err().to_string();
        assert!(e.contains("unknown material `eva`") && e.contains("soft"), "{e}");
        let p = write(d.path(), "empty", "description = \"nothing\"\n");
        let e = MaterialEntry::load(&p).unwrap_err().to_string();
        assert!(e.contains("empty.toml") && e.contains("neither"), "{e}");
        let p = write(d.path(), "typo", "description = \"x\"\n[eq1.rf]\nalpha1 = 1.0\n");
        let e = MaterialEntry::load(&p).unwrap_err().to_string();
        assert!(e.contains("typo.toml") && e.contains("line"), "{e}");
        let p = write(d.path(), "Bad Name", SOFT);
        assert!(MaterialEntry::load(&p).unwrap_err().to_string().contains("not a material name"));
    }

    #[test]
    fn non_physical_laws_are_named() {
        let d = tempfile::tempdir().unwrap();
        let soft = MaterialEntry::load(&write(d.path(), "soft", SOFT)).unwrap();
        soft.check_explicit(25.0).unwrap();
        // softening with deformation: α1 + 2α2δ < 0 beyond δ = 5 mm
        let text = SOFT.replace("alpha2 = 2.80\nalpha3 = 0.14", "alpha2 = -2.748\nalpha3 = 0.0");
        let e = MaterialEntry::load(&write(d.path(), "sag", &text)).unwrap();
        let msg = e.check_explicit(25.0).unwrap_err().to_string();
        assert!(msg.contains("sag.toml") && msg.contains("region rf") && msg.contains("dF/dδ"), "{msg}");
        assert!(e.check_explicit(4.0).is_ok(), "within 0–4 mm the law is still stiffening");
        let text = SOFT.replace("beta = 0.15", "beta = -0.01");
        let msg = MaterialEntry::load(&write(d.path(), "neg", &text)).unwrap().check_explicit(25.0).unwrap_err();
        assert!(msg.to_string().contains("region ff") && msg.to_string().contains("β"), "{msg}");
    }
}
