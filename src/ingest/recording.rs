//! What an Instron recording is about: the midsole material, the loaded region,
//! the setup and repetition numbering of the protocol (P Sec. 2.1.1, Tab. 1) and a
//! borrowed view of one recorded repetition. These are data types shared by the
//! readers here and the contact fit above (`contact` builds on `ingest`, never
//! the other way round).

use serde::{Deserialize, Serialize};
use std::fmt;

/// A midsole material: the name of an entry of the material catalogue
/// ([`crate::materials`]), e.g. `soft` (BOOST) and `control` (EVA) of the paper
/// (MODEL.md 12.1). Names are lower-case ASCII letters, digits, `-` and `_`,
/// starting with a letter, so that they can be file names, item ids and table
/// values as they are; they are serialized as the bare string. Deserializing
/// does not check the name: every name a user writes (study file, manifest) is
/// looked up in the catalogue, whose names are checked when it is read.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Material(String);

/// Loaded region of the shoe: rearfoot (heel contact points) or forefoot (ball points).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Region {
    Rf,
    Ff,
}

impl Material {
    /// A material name, checked as described at [`Material`].
    pub fn new(name: &str) -> Result<Self, String> {
        let ok = name.len() <= 64
            && name.starts_with(|c: char| c.is_ascii_lowercase())
            && name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_');
        if ok {
            Ok(Material(name.to_string()))
        } else {
            Err(format!(
                "`{name}` is not a material name (lower-case letters, digits, `-`, `_`, starting with a letter)"
            ))
        }
    }
    /// SOFT (BOOST) of the paper.
    pub fn soft() -> Self {
        Material("soft".into())
    }
    /// CONTROL (EVA) of the paper.
    pub fn control() -> Self {
        Material("control".into())
    }
    /// The name, as used in file names, item ids, tables and the manifest.
    pub fn as_str(&self) -> &str {
        &self.0
    }
    /// Upper-case label used in tables and figures (the paper's SOFT, CONTROL).
    pub fn label(&self) -> String {
        self.0.to_uppercase()
    }
}

impl std::str::FromStr for Material {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Material::new(s)
    }
}

impl Region {
    pub const ALL: [Region; 2] = [Region::Rf, Region::Ff];
    pub fn as_str(self) -> &'static str {
        match self {
            Region::Rf => "rf",
            Region::Ff => "ff",
        }
    }
    pub fn label(self) -> &'static str {
        match self {
            Region::Rf => "RF",
            Region::Ff => "FF",
        }
    }
}

impl fmt::Display for Material {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.label())
    }
}

impl fmt::Display for Region {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.label())
    }
}

/// Number of load setups per region (P Tab. 1).
pub const N_SETUPS: u32 = 10;
/// Repetitions per setup (P Sec. 2.1.1).
pub const N_REPETITIONS: u32 = 20;

/// One recorded repetition, borrowed from wherever it was read.
#[derive(Debug, Clone, Copy)]
pub struct Repetition<'a> {
    pub material: &'a Material,
    pub region: Region,
    pub setup: u32,
    pub repetition: u32,
    /// Where it came from (file name), for error messages.
    pub source: &'a str,
    pub t_s: &'a [f64],
    /// Deformation, positive in compression [mm].
    pub d_mm: &'a [f64],
    /// Force, positive in compression [N].
    pub f_n: &'a [f64],
}
