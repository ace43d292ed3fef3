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
    #[error("{}: {found}", path.display())]
    Encoding { path: PathBuf, found: String },
    #[error("{}:{line}: the row has {found} cells, the header {expected}: the line is incomplete", path.display())]
    ShortRow { path: PathBuf, line: usize, found: usize, expected: usize },
    #[error("{}:{line}: the file ends inside this line ({detail}): the file was cut off", path.display())]
    CutLine { path: PathBuf, line: usize, detail: String },
    #[error(
        "{}:{line}: {column} {} {unit} is outside the physical range ±{limit} {unit} of the load cell or fixture",
        path.display(),
        readable(*value)
    )]
    OutOfRange { path: PathBuf, line: usize, column: Quantity, value: f64, limit: f64, unit: &'static str },
    #[error("{}:{line}: the {column} channel is constant ({value} in every sample): a dead or unconnected channel", path.display())]
    DeadChannel { path: PathBuf, line: usize, column: Quantity, value: f64 },
    #[error("{}:{line}: {msg}", path.display())]
    SampleRate { path: PathBuf, line: usize, msg: String },
}

/// A value for a message: plain unless huge or tiny (1e308 is not 309 digits).
fn readable(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e6 || v.abs() < 1e-3) { format!("{v:e}") } else { format!("{v}") }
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
            | InstronError::Manifest { path, .. }
            | InstronError::Encoding { path, .. }
            | InstronError::ShortRow { path, .. }
            | InstronError::CutLine { path, .. }
            | InstronError::OutOfRange { path, .. }
            | InstronError::DeadChannel { path, .. }
            | InstronError::SampleRate { path, .. } => path,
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
            | InstronError::Manifest { line, .. }
            | InstronError::ShortRow { line, .. }
            | InstronError::CutLine { line, .. }
            | InstronError::OutOfRange { line, .. }
            | InstronError::DeadChannel { line, .. }
            | InstronError::SampleRate { line, .. } => Some(*line),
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
/// Largest plausible |force| [N]: the 50 kN rating of the largest load cell of
/// the 8800/ElectroPuls frames (a running shoe test peaks at 1–3 kN, MODEL.md
/// 12.1); a larger reading is a glitch or a wrong unit.
pub const MAX_ABS_FORCE_N: f64 = 50_000.0;
/// Largest plausible |deformation or actuator position| [mm]: the ±50 mm stroke
/// of the actuator (a midsole is 10–40 mm thick and deforms by ≤ 15 mm).
pub const MAX_ABS_DEFORMATION_MM: f64 = 100.0;
/// Metadata names that declare the sample rate (lower case, Bluehill/WaveMatrix,
/// English and German exports).
const RATE_KEYS: [&str; 4] = ["sample rate", "sampling rate", "data rate", "abtastrate"];
/// Tolerated relative difference between the declared and the recorded mean
/// sample rate (timestamps are written with four decimals).
const RATE_TOLERANCE: f64 = 0.01;

/// Reads one Instron CSV export (see [`parse_instron_csv`] and [`decode_export`]).
pub fn read_instron_csv(path: &Path) -> Result<(InstronCurve, InstronFormat), InstronError> {
    let bytes = std::fs::read(path).map_err(|err| InstronError::Io { path: path.to_path_buf(), err })?;
    let text = decode_export(&bytes, path)?;
    parse_instron_csv(&text, path)
}

/// The text of an export: UTF-8 (with or without a byte-order mark) or UTF-16
/// LE/BE with a byte-order mark (Windows exports of Bluehill and WaveMatrix).
/// UTF-16 without a byte-order mark and binary files are refused with what was
/// found; other bytes that are not UTF-8 (an 8-bit "µ") become U+FFFD.
pub fn decode_export(bytes: &[u8], path: &Path) -> Result<String, InstronError> {
    let err = |found: String| InstronError::Encoding { path: path.to_path_buf(), found };
    let utf16 = |body: &[u8], big: bool, name: &str| -> Result<String, InstronError> {
        if !body.len().is_multiple_of(2) {
            return Err(err(format!("{name} (byte-order mark) with an odd number of bytes: the file is cut off")));
        }
        let units = body
            .chunks_exact(2)
            .map(|c| if big { u16::from_be_bytes([c[0], c[1]]) } else { u16::from_le_bytes([c[0], c[1]]) });
        char::decode_utf16(units)
            .enumerate()
            .map(|(i, r)| r.map_err(|_| err(format!("{name}: an unpaired surrogate at byte {}", 2 + 2 * i))))
            .collect()
    };
    match bytes {
        [0xFF, 0xFE, rest @ ..] => utf16(rest, false, "UTF-16 LE"),
        [0xFE, 0xFF, rest @ ..] => utf16(rest, true, "UTF-16 BE"),
        _ => {
            let head = &bytes[..bytes.len().min(512)];
            let zeros = head.iter().filter(|&&b| b == 0).count();
            if zeros > 0 {
                let odd_zeros = head.iter().skip(1).step_by(2).filter(|&&b| b == 0).count();
                let even_zeros = zeros - odd_zeros;
                return Err(err(if 4 * zeros >= head.len() && (odd_zeros == 0 || even_zeros == 0) {
                    "UTF-16 text without a byte-order mark (every other byte is 0); save it as UTF-8 or UTF-16 with BOM"
                        .to_string()
                } else {
                    format!("binary data ({zeros} zero bytes in the first {} bytes), not a CSV export", head.len())
                }));
            }
            let b = bytes.strip_prefix(&[0xEF, 0xBB, 0xBF][..]).unwrap_or(bytes);
            Ok(String::from_utf8_lossy(b).into_owned())
        }
    }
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
///
/// Separators: a header with a ';' outside quotes marks a semicolon export with
/// decimal commas (Bluehill on a German or French Windows); otherwise cells are
/// split at commas and numbers use points.
///
/// Plausibility (each failure names the line): every data row has the header's
/// cells; a last line without a line break that has fewer decimals than the line
/// before, or ends in a separator, was cut off; values are finite and within
/// ±[`MAX_ABS_FORCE_N`] and ±[`MAX_ABS_DEFORMATION_MM`]; time increases; the
/// deformation and load channels are not constant; and when a metadata line
/// declares the sample rate ("Sample rate: 1000 Hz"), the recorded mean rate is
/// within 1 % of it and no interval exceeds 1.5 declared sample periods.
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
        let sep = separator_of(line);
        let cells = split_csv(line, sep);
        let names: Vec<String> = cells.iter().map(|c| strip_unit(c).0.to_lowercase()).collect();
        let hits = [&TIME_KEYS[..], &DEFORMATION_KEYS[..], &LOAD_KEYS[..]]
            .iter()
            .filter(|keys| find_column(&names, keys).is_some())
            .count();
        if hits >= 2 && cells.iter().all(|c| parse_number(c, sep).is_none()) {
            header = Some((i, sep, cells, names));
            break;
        }
    }
    let (hline, sep, cells, names) =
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
        let c = split_csv(l, sep);
        let non_numeric = c.iter().any(|x| !x.trim().is_empty()) && c.iter().all(|x| parse_number(x, sep).is_none());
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
    let needed = cols.iter().max().copied().unwrap_or(0) + 1;
    // The last non-empty line, and whether the file ends without a line break there.
    let last_line = lines.iter().rposition(|l| !l.trim().is_empty());
    let unterminated = !text.ends_with('\n');
    let limits = [f64::INFINITY, MAX_ABS_DEFORMATION_MM, MAX_ABS_FORCE_N];
    let units = ["s", "mm", "N"];
    let mut curve = InstronCurve::default();
    let mut lines_of_samples = Vec::new();
    let mut previous_row: Option<Vec<String>> = None;
    for (i, line) in lines.iter().enumerate().skip(data_start) {
        if line.trim().is_empty() {
            continue;
        }
        let lno = i + 1;
        let row = split_csv(line, sep);
        let cut = unterminated && Some(i) == last_line;
        if row.len() < needed {
            if cut {
                let k = (0..3).find(|&k| cols[k] >= row.len()).unwrap_or(0);
                let detail = format!("{} of {needed} cells, no {} cell", row.len(), quantities[k]);
                return Err(InstronError::CutLine { path: p(), line: lno, detail });
            }
            return Err(InstronError::ShortRow { path: p(), line: lno, found: row.len(), expected: needed });
        }
        let mut vals = [0.0; 3];
        for k in 0..3 {
            let cell = row[cols[k]].trim();
            if cut {
                let digits = decimals(cell, sep);
                let previous = previous_row.as_ref().map(|r| decimals(r[cols[k]].trim(), sep)).unwrap_or(digits);
                let dangling = cell.ends_with(['.', ',', 'e', 'E', '-', '+']);
                if digits < previous || dangling {
                    let detail = format!(
                        "{} cell '{cell}' with {digits} decimals where the line before has {previous}",
                        quantities[k]
                    );
                    return Err(InstronError::CutLine { path: p(), line: lno, detail });
                }
            }
            let v = parse_number(cell, sep).ok_or_else(|| InstronError::NonNumeric {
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
            if !vals[k].is_finite() || vals[k].abs() > limits[k] {
                return Err(InstronError::OutOfRange {
                    path: p(),
                    line: lno,
                    column: quantities[k],
                    value: vals[k],
                    limit: limits[k],
                    unit: units[k],
                });
            }
        }
        if let Some(&prev) = curve.t_s.last()
            && vals[0] <= prev
        {
            return Err(InstronError::TimeBackwards { path: p(), line: lno, prev, t: vals[0] });
        }
        curve.t_s.push(vals[0]);
        curve.d_mm.push(vals[1]);
        curve.f_n.push(vals[2]);
        lines_of_samples.push(lno);
        previous_row = Some(row);
    }
    if curve.t_s.is_empty() {
        return Err(InstronError::NoData { path: p(), line: line_no });
    }
    for (k, x) in [(1, &curve.d_mm), (2, &curve.f_n)] {
        if x.len() > 1 && x.iter().all(|&v| v == x[0]) {
            return Err(InstronError::DeadChannel { path: p(), line: line_no, column: quantities[k], value: x[0] });
        }
    }
    if let Some((rate_line, rate_hz)) = declared_rate(&lines[..hline], sep) {
        check_rate(&curve.t_s, &lines_of_samples, rate_hz).map_err(|(line, msg)| InstronError::SampleRate {
            path: p(),
            line: line.unwrap_or(rate_line),
            msg: format!("{msg} (line {rate_line} declares {rate_hz} Hz)"),
        })?;
    }
    normalise_sign(&mut curve.d_mm);
    normalise_sign(&mut curve.f_n);
    Ok((curve, format))
}

/// The cell separator of a line: ';' when one occurs outside quotes (semicolon
/// exports with decimal commas), else ','.
fn separator_of(line: &str) -> char {
    let mut quoted = false;
    for c in line.chars() {
        match c {
            '"' => quoted = !quoted,
            ';' if !quoted => return ';',
            _ => {}
        }
    }
    ','
}

/// A number cell; with the ';' separator the decimal mark is a comma.
fn parse_number(cell: &str, sep: char) -> Option<f64> {
    let c = cell.trim();
    if sep == ';' { c.replace(',', ".").parse().ok() } else { c.parse().ok() }
}

/// Digits after the decimal mark of a number cell (0 without one), exponent excluded.
fn decimals(cell: &str, sep: char) -> usize {
    let mark = if sep == ';' { ',' } else { '.' };
    let mantissa = cell.split(['e', 'E']).next().unwrap_or("");
    mantissa.split_once(mark).map(|(_, f)| f.chars().filter(char::is_ascii_digit).count()).unwrap_or(0)
}

/// The sample rate a metadata line declares: (1-based line, Hz). The value is the
/// cell after the name (or the text after a ':' in the same cell), a number with
/// an optional unit Hz or kHz.
fn declared_rate(meta: &[&str], sep: char) -> Option<(usize, f64)> {
    for (i, line) in meta.iter().enumerate() {
        let cells = split_csv(line, sep);
        let Some(first) = cells.first() else { continue };
        let name = first.to_lowercase();
        if !RATE_KEYS.iter().any(|k| name.contains(k)) {
            continue;
        }
        let value = match cells.get(1) {
            Some(v) if !v.trim().is_empty() => v.trim().to_string(),
            _ => first.split_once(':').map(|(_, v)| v.trim().to_string()).unwrap_or_default(),
        };
        let lower = value.to_lowercase();
        let (number, factor) = match lower.strip_suffix("khz") {
            Some(n) => (n, 1e3),
            None => (lower.strip_suffix("hz").unwrap_or(&lower), 1.0),
        };
        let rate = parse_number(number, sep).map(|r| r * factor)?;
        return (rate.is_finite() && rate > 0.0).then_some((i + 1, rate));
    }
    None
}

/// Compares the recorded timestamps with a declared rate: the mean rate within
/// [`RATE_TOLERANCE`], no interval longer than 1.5 periods (a dropped sample).
/// Errors give the data line when one interval is at fault.
fn check_rate(t: &[f64], lines: &[usize], rate_hz: f64) -> Result<(), (Option<usize>, String)> {
    if t.len() < 2 {
        return Ok(());
    }
    let period = 1.0 / rate_hz;
    if let Some(i) = (1..t.len()).find(|&i| t[i] - t[i - 1] > 1.5 * period) {
        return Err((
            Some(lines[i]),
            format!(
                "{:.6} s since the previous sample, more than 1.5 sample periods: samples are missing",
                t[i] - t[i - 1]
            ),
        ));
    }
    let mean = (t.len() - 1) as f64 / (t[t.len() - 1] - t[0]);
    if (mean / rate_hz - 1.0).abs() > RATE_TOLERANCE {
        return Err((None, format!("the samples are recorded at {mean:.1} Hz on average")));
    }
    Ok(())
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
/// inside quotes is a literal quote. With `sep` = ';' it splits at semicolons
/// outside quotes only (commas are decimal marks there).
fn split_csv(line: &str, sep: char) -> Vec<String> {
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
            ';' if !quoted && sep == ';' => out.push(std::mem::take(&mut cur)),
            ',' if !quoted && depth == 0 && sep == ',' => out.push(std::mem::take(&mut cur)),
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
