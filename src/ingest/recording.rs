//! What an Instron recording is about: the midsole material, the loaded region,
//! the setup and repetition numbering of the protocol (P Sec. 2.1.1, Tab. 1) and a
//! borrowed view of one recorded repetition. These are data types shared by the
//! readers here and the contact fit above (`contact` builds on `ingest`, never
//! the other way round).

use serde::{Deserialize, Serialize};
use std::fmt;

/// Midsole material (MODEL.md 12.1): SOFT = BOOST, CONTROL = EVA.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Material {
    Soft,
    Control,
}

/// Loaded region of the shoe: rearfoot (heel contact points) or forefoot (ball points).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Region {
    Rf,
    Ff,
}

impl Material {
    pub const ALL: [Material; 2] = [Material::Soft, Material::Control];
    /// Lower-case name as used in file names and the manifest.
    pub fn as_str(self) -> &'static str {
        match self {
            Material::Soft => "soft",
            Material::Control => "control",
        }
    }
    /// Upper-case label used in the paper's tables.
    pub fn label(self) -> &'static str {
        match self {
            Material::Soft => "SOFT",
            Material::Control => "CONTROL",
        }
    }
}

impl std::str::FromStr for Material {
    type Err = String;
    /// The lower-case name ([`Material::as_str`]).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Material::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| format!("unknown material `{s}` (expected soft or control)"))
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
        f.write_str(self.label())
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
    pub material: Material,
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
