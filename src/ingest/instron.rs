//! Instron CSV exports (MODEL.md 12.1): Bluehill-style and WaveMatrix-style
//! files, the manifest that assigns each file to material, region, setup and
//! repetition, and writers for both formats (used by the measurement generator).
//!
//! Reading never writes anything. Every error on user input names the file and,
//! where there is one, the 1-based line.

use crate::ingest::recording::{Material, N_SETUPS, Region, Repetition};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One recorded repetition in SI-like units: time [s], deformation [mm] and
/// force [N], both positive in compression.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct InstronCurve {
    pub t_s: Vec<f64>,
    pub d_mm: Vec<f64>,
    pub f_n: Vec<f64>,
}

/// The two export layouts understood.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InstronFormat {
    /// Bluehill: metadata lines, then a (quoted) header such as
    /// `"Time (s)","Extension (mm)","Load (N)"`, optionally with the units in a
    /// row of their own under the names.
    Bluehill,
    /// WaveMatrix: channel-style headers such as `Total Time (s)`,
    /// `Position(8800 (0,1):Position) (mm)`, `Load(8800 (0,1):Load) (kN)`.
    WaveMatrix,
}

/// The physical quantity a column holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Time,
    Deformation,
    Load,
}

impl std::fmt::Display for Quantity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Quantity::Time => "time",
            Quantity::Deformation => "deformation",
            Quantity::Load => "load",
        })
    }
}

/// Errors of the Instron reader and the manifest.
#[derive(Debug, thiserror::Error)]
pub enum InstronError {
    #[error("{}: cannot read: {err}", path.display())]
    Io { path: PathBuf, err: std::io::Error },
    #[error("{}: the file is empty", path.display())]
    Empty { path: PathBuf },
    #[error("{}: no header line with time, deformation and load columns in the first {lines} lines", path.display())]
    NoHeader { path: PathBuf, lines: usize },
    #[error("{}:{line}: no {column} column in the header (looked for {keywords})", path.display())]
    MissingColumn { path: PathBuf, line: usize, column: Quantity, keywords: String },
    #[error("{}:{line}: unknown unit '{unit}' for the {column} column '{header}'", path.display())]
    UnknownUnit { path: PathBuf, line: usize, column: Quantity, header: String, unit: String },
    #[error("{}:{line}: {column} cell '{cell}' is not a number", path.display())]
    NonNumeric { path: PathBuf, line: usize, column: Quantity, cell: String },
    #[error("{}:{line}: {column} cell '{cell}' is not finite", path.display())]
    NotFinite { path: PathBuf, line: usize, column: Quantity, cell: String },
    #[error("{}:{line}: time goes backwards or stands still ({t} s after {prev} s)", path.display())]
    TimeBackwards { path: PathBuf, line: usize, prev: f64, t: f64 },
    #[error("{}:{line}: header but no data rows", path.display())]
    NoData { path: PathBuf, line: usize },
    #[error("{}:{line}: {msg}", path.display())]
    Manifest { path: PathBuf, line: usize, msg: String },
}

impl InstronError {
    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            InstronError::Io { path, .. }
            | InstronError::Empty { path }
            | InstronError::NoHeader { path, .. }
            | InstronError::MissingColumn { path, .. }
            | InstronError::UnknownUnit { path, .. }
            | InstronError::NonNumeric { path, .. }
            | InstronError::NotFinite { path, .. }
            | InstronError::TimeBackwards { path, .. }
            | InstronError::NoData { path, .. }
            | InstronError::Manifest { path, .. } => path,
        }
    }

    /// The 1-based line the error is about, if any.
    pub fn line(&self) -> Option<usize> {
        match self {
            InstronError::MissingColumn { line, .. }
            | InstronError::UnknownUnit { line, .. }
            | InstronError::NonNumeric { line, .. }
            | InstronError::NotFinite { line, .. }
            | InstronError::TimeBackwards { line, .. }
            | InstronError::NoData { line, .. }
            | InstronError::Manifest { line, .. } => Some(*line),
            _ => None,
        }
    }
}

/// Column-name keywords per quantity, most specific first.
const TIME_KEYS: [&str; 2] = ["total time", "time"];
const DEFORMATION_KEYS: [&str; 5] = ["deformation", "compressive extension", "extension", "displacement", "position"];
const LOAD_KEYS: [&str; 3] = ["compressive load", "load", "force"];
/// How many leading lines may hold metadata before the header must appear.
const MAX_HEADER_LINE: usize = 200;

/// Reads one Instron CSV export (see [`parse_instron_csv`]).
pub fn read_instron_csv(path: &Path) -> Result<(InstronCurve, InstronFormat), InstronError> {
    let bytes = std::fs::read(path).map_err(|err| InstronError::Io { path: path.to_path_buf(), err })?;
    let text = String::from_utf8_lossy(&bytes);
    parse_instron_csv(&text, path)
}

/// Parses the text of an Instron export; `path` is used in errors only.
///
/// The header is the first line with cells naming a time, a deformation and a
/// load quantity (keywords, case-insensitive: time — "total time", "time";
/// deformation — "deformation", "compressive extension", "extension",
/// "displacement", "position"; load — "compressive load", "load", "force"; the
/// most specific match wins, then the leftmost column). Units come from the
/// trailing parenthesis of the header cell (`Load(8800 (0,1):Load) (kN)` → kN)
/// or, if the header has none, from a units row right below it. Accepted units:
/// time s, ms, min; length mm, m, cm, µm, in; force N, kN, lbf.
///
/// Sign: compression is taken to be the direction of the largest excursion of a
/// column from its first sample; a column whose largest excursion is negative
/// (WaveMatrix actuator position, a load cell reading compression as negative) is
/// negated, so that deformation and force are positive in compression. Offsets
/// (absolute actuator position, load-cell zero) are kept; taring is the fit's job.
pub fn parse_instron_csv(text: &str, path: &Path) -> Result<(InstronCurve, InstronFormat), InstronError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let p = || path.to_path_buf();
    let lines: Vec<&str> = text.lines().collect();
    if lines.iter().all(|l| l.trim().is_empty()) {
        return Err(InstronError::Empty { path: p() });
    }
    // header: first line naming at least two of the three quantities
    let mut header = None;
    for (i, line) in lines.iter().enumerate().take(MAX_HEADER_LINE) {
        let cells = split_csv(line);
        let names: Vec<String> = cells.iter().map(|c| strip_unit(c).0.to_lowercase()).collect();
        let hits = [&TIME_KEYS[..], &DEFORMATION_KEYS[..], &LOAD_KEYS[..]]
            .iter()
            .filter(|keys| find_column(&names, keys).is_some())
            .count();
        if hits >= 2 && cells.iter().all(|c| c.trim().parse::<f64>().is_err()) {
            header = Some((i, cells, names));
            break;
        }
    }
    let (hline, cells, names) =
        header.ok_or(InstronError::NoHeader { path: p(), lines: lines.len().min(MAX_HEADER_LINE) })?;
    let line_no = hline + 1;
    let mut cols = [0usize; 3];
    for (k, (q, keys)) in [
        (Quantity::Time, &TIME_KEYS[..]),
        (Quantity::Deformation, &DEFORMATION_KEYS[..]),
        (Quantity::Load, &LOAD_KEYS[..]),
    ]
    .into_iter()
    .enumerate()
    {
        cols[k] = find_column(&names, keys).ok_or_else(|| InstronError::MissingColumn {
            path: p(),
            line: line_no,
            column: q,
            keywords: keys.join(", "),
        })?;
    }
    let format = if names.iter().any(|n| n.contains("total time") || n.contains(':')) {
        InstronFormat::WaveMatrix
    } else {
        InstronFormat::Bluehill
    };
    // units: in the header cell, else in a units row below it
    let mut data_start = hline + 1;
    let units_row: Option<Vec<String>> = lines.get(hline + 1).and_then(|l| {
        let c = split_csv(l);
        let non_numeric = c.iter().any(|x| !x.trim().is_empty()) && c.iter().all(|x| x.trim().parse::<f64>().is_err());
        non_numeric.then_some(c)
    });
    if units_row.is_some() {
        data_start += 1;
    }
    let quantities = [Quantity::Time, Quantity::Deformation, Quantity::Load];
    let mut factors = [1.0; 3];
    for k in 0..3 {
        let (_, unit_in_header) = strip_unit(&cells[cols[k]]);
        let (unit, uline) = match unit_in_header {
            Some(u) => (u, line_no),
            None => match &units_row {
                Some(row) => {
                    let raw = row.get(cols[k]).map(|s| s.trim()).unwrap_or("");
                    let u = raw.trim_start_matches('(').trim_end_matches(')').trim().to_string();
                    (u, line_no + 1)
                }
                None => (String::new(), line_no),
            },
        };
        factors[k] = unit_factor(quantities[k], &unit).ok_or_else(|| InstronError::UnknownUnit {
            path: p(),
            line: uline,
            column: quantities[k],
            header: cells[cols[k]].trim().to_string(),
            unit: unit.clone(),
        })?;
    }
    let mut curve = InstronCurve::default();
    for (i, line) in lines.iter().enumerate().skip(data_start) {
        if line.trim().is_empty() {
            continue;
        }
        let lno = i + 1;
        let row = split_csv(line);
        let mut vals = [0.0; 3];
        for k in 0..3 {
            let cell = row.get(cols[k]).map(|s| s.trim()).unwrap_or("");
            let v: f64 = cell.parse().map_err(|_| InstronError::NonNumeric {
                path: p(),
                line: lno,
                column: quantities[k],
                cell: cell.to_string(),
            })?;
            if !v.is_finite() {
                return Err(InstronError::NotFinite {
                    path: p(),
                    line: lno,
                    column: quantities[k],
                    cell: cell.to_string(),
                });
            }
            vals[k] = v * factors[k];
        }
        if let Some(&prev) = curve.t_s.last()
            && vals[0] <= prev
        {
            return Err(InstronError::TimeBackwards { path: p(), line: lno, prev, t: vals[0] });
        }
        curve.t_s.push(vals[0]);
        curve.d_mm.push(vals[1]);
        curve.f_n.push(vals[2]);
    }
    if curve.t_s.is_empty() {
        return Err(InstronError::NoData { path: p(), line: line_no });
    }
    normalise_sign(&mut curve.d_mm);
    normalise_sign(&mut curve.f_n);
    Ok((curve, format))
}

/// Negates `x` when its largest excursion from the first sample is negative.
fn normalise_sign(x: &mut [f64]) {
    let Some(&x0) = x.first() else { return };
    let ext = x.iter().map(|v| v - x0).fold(0.0_f64, |a, d| if d.abs() > a.abs() { d } else { a });
    if ext < 0.0 {
        x.iter_mut().for_each(|v| *v = -*v);
    }
}

/// Index of the leftmost column whose lower-case name contains the most specific keyword.
fn find_column(names: &[String], keys: &[&str]) -> Option<usize> {
    keys.iter().find_map(|k| names.iter().position(|n| n.contains(k)))
}

/// Splits a header cell into the name and the unit of its trailing parenthesis,
/// matching nested parentheses: `Load(8800 (0,1):Load) (kN)` → ("Load(8800 (0,1):Load)", Some("kN")).
/// A trailing group that contains ':' is a channel name, not a unit.
fn strip_unit(cell: &str) -> (&str, Option<String>) {
    let s = cell.trim();
    if !s.ends_with(')') {
        return (s, None);
    }
    let mut depth = 0i32;
    for (i, ch) in s.char_indices().rev() {
        match ch {
            ')' => depth += 1,
            '(' => {
                depth -= 1;
                if depth == 0 {
                    let inner = s[i + 1..s.len() - 1].trim();
                    if inner.contains(':') {
                        return (s, None);
                    }
                    return (s[..i].trim_end(), Some(inner.to_string()));
                }
            }
            _ => {}
        }
    }
    (s, None)
}

/// Conversion factor of `unit` to s, mm or N; `None` for an unknown unit.
fn unit_factor(q: Quantity, unit: &str) -> Option<f64> {
    let u = unit.trim();
    match q {
        Quantity::Time => match u {
            "s" | "sec" | "S" => Some(1.0),
            "ms" => Some(1e-3),
            "min" => Some(60.0),
            _ => None,
        },
        Quantity::Deformation => match u {
            "mm" => Some(1.0),
            "m" => Some(1e3),
            "cm" => Some(10.0),
            "µm" | "μm" | "um" => Some(1e-3),
            "in" => Some(25.4),
            _ => None,
        },
        Quantity::Load => match u {
            "N" => Some(1.0),
            "kN" | "KN" => Some(1e3),
            "lbf" => Some(4.448_221_615_260_5),
            _ => None,
        },
    }
}

/// Splits one CSV line at commas outside double quotes and outside parentheses
/// (an unquoted WaveMatrix channel name such as `Load(8800 (0,1):Load) (kN)`
/// holds a comma; numbers never hold parentheses); quotes are removed and `""`
/// inside quotes is a literal quote.
fn split_csv(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut depth = 0usize;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted && chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            '"' => quoted = !quoted,
            '(' if !quoted => {
                depth += 1;
                cur.push(c);
            }
            ')' if !quoted => {
                depth = depth.saturating_sub(1);
                cur.push(c);
            }
            ',' if !quoted && depth == 0 => out.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    out.push(cur);
    out
}

// ---- writers ------------------------------------------------------------------------

/// Writes `curve` as a Bluehill-style export with the metadata lines `meta`.
/// Compression is written positive ("Compressive Extension", "Compressive Load").
/// `units_row` puts the units in a row of their own instead of the header cells.
pub fn write_bluehill(meta: &[(&str, String)], curve: &InstronCurve, units_row: bool) -> String {
    let mut s = String::with_capacity(24 * curve.t_s.len() + 256);
    for (k, v) in meta {
        let _ = writeln!(s, "\"{k}\",\"{v}\"");
    }
    s.push('\n');
    if units_row {
        s.push_str("\"Time\",\"Compressive Extension\",\"Compressive Load\"\n\"(s)\",\"(mm)\",\"(N)\"\n");
    } else {
        s.push_str("\"Time (s)\",\"Compressive Extension (mm)\",\"Compressive Load (N)\"\n");
    }
    for i in 0..curve.t_s.len() {
        let _ = writeln!(s, "{:.4},{:.3},{:.1}", curve.t_s[i], curve.d_mm[i], curve.f_n[i]);
    }
    s
}

/// Writes `curve` as a WaveMatrix-style export: `Total Time (s)`, actuator
/// position in mm and load in kN, both negative in compression; `position0_mm`
/// is the absolute actuator position at zero deformation, `cycle` the value of
/// the "Elapsed Cycles" column.
pub fn write_wavematrix(meta: &[(&str, String)], curve: &InstronCurve, position0_mm: f64, cycle: u32) -> String {
    let mut s = String::with_capacity(30 * curve.t_s.len() + 256);
    for (k, v) in meta {
        let _ = writeln!(s, "{k}:,{v}");
    }
    s.push('\n');
    s.push_str(
        "\"Total Time (s)\",\"Elapsed Cycles\",\"Position(8800 (0,1):Position) (mm)\",\"Load(8800 (0,1):Load) (kN)\"\n",
    );
    for i in 0..curve.t_s.len() {
        let _ = writeln!(
            s,
            "{:.4},{},{:.3},{:.4}",
            curve.t_s[i],
            cycle,
            position0_mm - curve.d_mm[i],
            -1e-3 * curve.f_n[i]
        );
    }
    s
}

// ---- manifest -------------------------------------------------------------------------

/// `manifest.toml` of an Instron data folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Free text: where the files come from.
    #[serde(default)]
    pub description: String,
    #[serde(rename = "recording", default)]
    pub recordings: Vec<ManifestEntry>,
}

/// One file of the manifest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestEntry {
    /// Path relative to the manifest's folder.
    pub file: String,
    pub material: Material,
    pub region: Region,
    /// Setup id of P Tab. 1, 1..=10.
    pub setup: u32,
    /// Repetition number, from 1.
    pub repetition: u32,
}

/// One file read through the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recording {
    pub entry: ManifestEntry,
    pub format: InstronFormat,
    pub curve: InstronCurve,
}

impl Recording {
    /// A borrowed view for the contact fit.
    pub fn repetition(&self) -> Repetition<'_> {
        Repetition {
            material: &self.entry.material,
            region: self.entry.region,
            setup: self.entry.setup,
            repetition: self.entry.repetition,
            source: &self.entry.file,
            t_s: &self.curve.t_s,
            d_mm: &self.curve.d_mm,
            f_n: &self.curve.f_n,
        }
    }
}

/// Parses and validates a manifest: setups in 1..=10, repetitions ≥ 1, no file
/// or (material, region, setup, repetition) listed twice. Errors name the
/// manifest and the line of the offending entry.
pub fn parse_manifest(text: &str, path: &Path) -> Result<Manifest, InstronError> {
    let line_of = |offset: usize| text[..offset.min(text.len())].matches('\n').count() + 1;
    let m: Manifest = toml::from_str(text).map_err(|e| InstronError::Manifest {
        path: path.to_path_buf(),
        line: e.span().map(|s| line_of(s.start)).unwrap_or(1),
        msg: e.message().to_string(),
    })?;
    // line of the k-th [[recording]] table, for validation errors
    let starts: Vec<usize> = (0..m.recordings.len()).map(|k| recording_line(text, k)).collect();
    let mut files = BTreeSet::new();
    let mut keys = BTreeSet::new();
    for (k, e) in m.recordings.iter().enumerate() {
        let line = starts.get(k).copied().unwrap_or(1);
        let err = |msg: String| InstronError::Manifest { path: path.to_path_buf(), line, msg };
        // Whether the catalogue has the material is the stage's check; the name itself is checked here.
        if let Err(why) = Material::new(e.material.as_str()) {
            return Err(err(format!("recording '{}': {why}", e.file)));
        }
        if !(1..=N_SETUPS).contains(&e.setup) {
            return Err(err(format!("recording '{}': setup {} outside 1..={N_SETUPS}", e.file, e.setup)));
        }
        if e.repetition == 0 {
            return Err(err(format!("recording '{}': repetition must be at least 1", e.file)));
        }
        if !files.insert(e.file.clone()) {
            return Err(err(format!("file '{}' listed twice", e.file)));
        }
        if !keys.insert((e.material.clone(), e.region, e.setup, e.repetition)) {
            return Err(err(format!(
                "recording '{}': {}-{}-{} repetition {} listed twice",
                e.file, e.material, e.region, e.setup, e.repetition
            )));
        }
    }
    Ok(m)
}

/// Reads `dir/manifest.toml` and every file it lists, in manifest order.
pub fn read_dataset(dir: &Path) -> Result<Vec<Recording>, InstronError> {
    let mpath = dir.join("manifest.toml");
    let text = std::fs::read_to_string(&mpath).map_err(|err| InstronError::Io { path: mpath.clone(), err })?;
    read_entries(dir, parse_manifest(&text, &mpath)?.recordings)
}

/// Reads the files of `entries` (paths relative to `dir`), in order.
pub fn read_entries(dir: &Path, entries: Vec<ManifestEntry>) -> Result<Vec<Recording>, InstronError> {
    entries
        .into_iter()
        .map(|entry| {
            let (curve, format) = read_instron_csv(&dir.join(&entry.file))?;
            Ok(Recording { entry, format, curve })
        })
        .collect()
}

/// The line of the `k`-th `[[recording]]` table header of a manifest's text
/// (1-based; a comment that mentions `[[recording]]` is not a header).
pub fn recording_line(text: &str, k: usize) -> usize {
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with("[[recording]]"))
        .nth(k)
        .map(|(i, _)| i + 1)
        .unwrap_or(1)
}

/// Check that a manifest covers the whole protocol for `material`: both regions,
/// every setup of P Tab. 1 with at least one repetition. The error names the
/// manifest, the material and what is missing.
pub fn check_coverage(manifest: &Manifest, path: &Path, material: &Material) -> Result<(), InstronError> {
    let mut missing = Vec::new();
    for region in Region::ALL {
        let have: BTreeSet<u32> = manifest
            .recordings
            .iter()
            .filter(|e| &e.material == material && e.region == region)
            .map(|e| e.setup)
            .collect();
        if have.is_empty() {
            missing.push(format!("region {} (no recordings)", region.as_str()));
            continue;
        }
        let lacking: Vec<String> = (1..=N_SETUPS).filter(|s| !have.contains(s)).map(|s| s.to_string()).collect();
        if !lacking.is_empty() {
            missing.push(format!("region {} setups {}", region.as_str(), lacking.join(", ")));
        }
    }
    if missing.is_empty() {
        return Ok(());
    }
    Err(InstronError::Manifest {
        path: path.to_path_buf(),
        line: 1,
        msg: format!(
            "material `{}`: the protocol (P Tab. 1: regions rf and ff, setups 1-{N_SETUPS}) is incomplete: missing {}",
            material.as_str(),
            missing.join("; ")
        ),
    })
}
