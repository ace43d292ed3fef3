//! Fukuchi et al. (2017) running dataset: participant table and half-cycle
//! tracking data (MODEL.md 8.4, 9; data README sections 1-3).
//!
//! Two layouts are read:
//!
//! * the project's shared data (`<data>/fukuchi2017/RBDSinfo.txt` or
//!   `subjects.csv`, `<data>/tracking/RBDS00xrunT35.csv`, `tracking/subjects.csv`;
//!   data README 1-2). These tracking files are already in the model conventions
//!   (MODEL.md 3.2: angles in rad, knee flexion negative, GRF in body weights);
//! * the ORIGINAL figshare deposit (doi:10.6084/m9.figshare.4543435; data README 3):
//!   `RBDSinfo.txt`, `RBDSxxxprocessed.txt` (101 rows x 145 columns, looked up by
//!   name) and `RBDSxxxrunT35forces.txt`. From it a half-cycle mean/variance set is
//!   *derived*; the derivation and what in it is inference is documented at
//!   [`half_cycle_from_figshare`].
//!
//! All readers are pure functions of their input files and return typed errors that
//! name the file, the line and the column or variable concerned.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// Where the public dataset can be obtained (data README 4).
pub const FIGSHARE_DOI: &str = "doi:10.6084/m9.figshare.4543435";

/// Samples per half cycle in the tracking files (data README 2.3).
pub const N_HALF_SAMPLES: usize = 50;

/// The ten tracked signals in file order (data README 2.2, MODEL.md 8.4 [PROPOSAL] n_s = 10).
pub const TRACKING_VARIABLES: [&str; 10] = [
    "hip_flexion_r",
    "knee_angle_r",
    "ankle_angle_r",
    "hip_flexion_l",
    "knee_angle_l",
    "ankle_angle_l",
    "GRF_x_r",
    "GRF_y_r",
    "GRF_x_l",
    "GRF_y_l",
];

/// Gravitational acceleration used to express GRF in body weights (MODEL.md 1).
pub const G: f64 = 9.81;

/// Errors of the Fukuchi readers. Every variant names the file concerned.
#[derive(Debug, thiserror::Error)]
pub enum FukuchiError {
    /// A required file is absent; lists every place looked at and where the data are.
    #[error(
        "{what} not found; looked for: {}. The full Fukuchi et al. (2017) running dataset is public on figshare ({FIGSHARE_DOI}); \
         put its files (RBDSinfo.txt, RBDSxxxprocessed.txt, RBDSxxxrunT35forces.txt) into <data>/fukuchi2017/",
        .looked.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    Missing { what: String, looked: Vec<PathBuf> },
    #[error("cannot read {}: {source}", .path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// Malformed content at a given (1-based) line.
    #[error("{}:{line}: {msg}", .path.display())]
    Parse { path: PathBuf, line: usize, msg: String },
    /// Content that is well-formed line by line but wrong as a whole.
    #[error("{}: {msg}", .path.display())]
    Invalid { path: PathBuf, msg: String },
}

type Result<T> = std::result::Result<T, FukuchiError>;

// ---- participants -------------------------------------------------------------

/// Foot-strike pattern (data README 1.3, columns RFSI35/LFSI35).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum FootStrike {
    Rearfoot,
    Midfoot,
    Forefoot,
}

impl FootStrike {
    /// Parse `Rearfoot`/`Midfoot`/`Forefoot` (any case). The tracking table's
    /// `rarefoot` is the source's misspelling of rearfoot (data README 2.5).
    /// Empty and `-` mean "not recorded" (`Ok(None)`).
    pub fn parse(s: &str) -> std::result::Result<Option<Self>, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "" | "-" | "nan" => Ok(None),
            "rearfoot" | "rarefoot" => Ok(Some(Self::Rearfoot)),
            "midfoot" => Ok(Some(Self::Midfoot)),
            "forefoot" => Ok(Some(Self::Forefoot)),
            other => Err(format!("unknown foot strike `{other}` (expected Rearfoot, Midfoot or Forefoot)")),
        }
    }
    /// The lower-case name that [`FootStrike::parse`] reads back; "" for not
    /// recorded (the form of the artifact tables' foot-strike columns).
    pub fn name(s: Option<Self>) -> &'static str {
        match s {
            None => "",
            Some(Self::Rearfoot) => "rearfoot",
            Some(Self::Midfoot) => "midfoot",
            Some(Self::Forefoot) => "forefoot",
        }
    }
}

impl fmt::Display for FootStrike {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Rearfoot => "rearfoot",
            Self::Midfoot => "midfoot",
            Self::Forefoot => "forefoot",
        })
    }
}

/// One participant of the Fukuchi dataset (data README 1.3/1.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Participant {
    /// Subject number (file prefix `RBDS%03d`).
    pub subject: u32,
    /// Years, when recorded.
    pub age: Option<f64>,
    /// Body height [m] (`Height`/100 in RBDSinfo).
    pub height_m: f64,
    /// Body mass [kg].
    pub mass_kg: f64,
    /// `M`/`F`, when recorded.
    pub gender: Option<String>,
    /// Right foot strike at 3.5 m/s (`RFSI35`).
    pub foot_strike_right_35: Option<FootStrike>,
    /// Left foot strike at 3.5 m/s (`LFSI35`).
    pub foot_strike_left_35: Option<FootStrike>,
}

/// File prefix of a subject, e.g. `RBDS001`.
pub fn subject_prefix(subject: u32) -> String {
    format!("RBDS{subject:03}")
}

/// A delimited text table with a header; rows keep their 1-based line numbers.
struct TextTable {
    path: PathBuf,
    header: Vec<String>,
    rows: Vec<(usize, Vec<String>)>,
}

impl TextTable {
    fn read(path: &Path, delim: char) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|source| FukuchiError::Io { path: path.to_path_buf(), source })?;
        Self::parse(path, &text, delim)
    }

    fn parse(path: &Path, text: &str, delim: char) -> Result<Self> {
        let mut lines = text.lines().enumerate();
        let header: Vec<String> = match lines.next() {
            Some((_, h)) => h.trim_end_matches('\r').split(delim).map(|s| s.trim().to_string()).collect(),
            None => {
                return Err(FukuchiError::Invalid {
                    path: path.to_path_buf(),
                    msg: "empty file (no header line)".into(),
                });
            }
        };
        let mut rows = Vec::new();
        for (i, line) in lines {
            let line = line.trim_end_matches('\r');
            if line.trim().is_empty() {
                continue;
            }
            let fields: Vec<String> = line.split(delim).map(|s| s.trim().to_string()).collect();
            if fields.len() != header.len() {
                return Err(FukuchiError::Parse {
                    path: path.to_path_buf(),
                    line: i + 1,
                    msg: format!("{} fields, header has {}", fields.len(), header.len()),
                });
            }
            rows.push((i + 1, fields));
        }
        Ok(Self { path: path.to_path_buf(), header, rows })
    }

    fn col(&self, name: &str) -> Result<usize> {
        self.header.iter().position(|h| h == name).ok_or_else(|| FukuchiError::Parse {
            path: self.path.clone(),
            line: 1,
            msg: format!("column `{name}` missing from the header"),
        })
    }

    fn err(&self, line: usize, msg: String) -> FukuchiError {
        FukuchiError::Parse { path: self.path.clone(), line, msg }
    }

    /// A finite number in column `c` of the row at `line`.
    fn num(&self, line: usize, fields: &[String], c: usize) -> Result<f64> {
        let s = &fields[c];
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.err(line, format!("column `{}`: `{s}` is not a finite number", self.header[c]))),
        }
    }

    /// Like [`Self::num`] but empty, `-` and NaN give `None`.
    fn opt_num(&self, line: usize, fields: &[String], c: usize) -> Result<Option<f64>> {
        let s = fields[c].as_str();
        if s.is_empty() || s == "-" || s.eq_ignore_ascii_case("nan") {
            return Ok(None);
        }
        self.num(line, fields, c).map(Some)
    }
}

/// cm → m as the decimal shift (187.2 → 1.872 exactly as parsed from "1.872"; plain
/// division by 100 gives 1.8719999999999999).
fn cm_to_m(cm: f64) -> f64 {
    format!("{cm}e-2").parse().unwrap_or(cm / 100.0)
}

/// Read the participant table `RBDSinfo.txt` (tab-separated, one row per data file,
/// data README 1.3): one [`Participant`] per subject, sorted by subject. Columns are
/// found by header name; height is converted from cm to m. The subject's values are
/// repeated on each of its rows and must agree across them.
pub fn read_rbds_info(path: &Path) -> Result<Vec<Participant>> {
    let t = TextTable::read(path, '\t')?;
    let c_subj = t.col("Subject")?;
    let c_age = t.col("Age")?;
    let c_h = t.col("Height")?;
    let c_m = t.col("Mass")?;
    let c_g = t.col("Gender")?;
    let c_r = t.col("RFSI35")?;
    let c_l = t.col("LFSI35")?;
    let mut out: BTreeMap<u32, (usize, Participant)> = BTreeMap::new();
    for (line, f) in &t.rows {
        let line = *line;
        let subject: u32 = f[c_subj]
            .parse()
            .map_err(|_| t.err(line, format!("column `Subject`: `{}` is not a subject number", f[c_subj])))?;
        let height_cm = t.num(line, f, c_h)?;
        let mass_kg = t.num(line, f, c_m)?;
        if !(50.0..=250.0).contains(&height_cm) || !(20.0..=250.0).contains(&mass_kg) {
            return Err(
                t.err(line, format!("implausible Height {height_cm} cm / Mass {mass_kg} kg (Height must be in cm)"))
            );
        }
        let fs = |c: usize| FootStrike::parse(&f[c]).map_err(|m| t.err(line, format!("column `{}`: {m}", t.header[c])));
        let p = Participant {
            subject,
            age: t.opt_num(line, f, c_age)?,
            height_m: cm_to_m(height_cm),
            mass_kg,
            gender: Some(f[c_g].clone()).filter(|g| !g.is_empty() && g != "-"),
            foot_strike_right_35: fs(c_r)?,
            foot_strike_left_35: fs(c_l)?,
        };
        match out.get(&subject) {
            None => {
                out.insert(subject, (line, p));
            }
            Some((first, q)) => {
                let same = (q.height_m - p.height_m).abs() < 1e-9
                    && (q.mass_kg - p.mass_kg).abs() < 1e-9
                    && q.foot_strike_right_35 == p.foot_strike_right_35
                    && q.foot_strike_left_35 == p.foot_strike_left_35;
                if !same {
                    return Err(
                        t.err(line, format!("subject {subject}: height/mass/foot strike differ from line {first}"))
                    );
                }
            }
        }
    }
    if out.is_empty() {
        return Err(FukuchiError::Invalid { path: path.to_path_buf(), msg: "no participant rows".into() });
    }
    Ok(out.into_values().map(|(_, p)| p).collect())
}

/// Read the derived participant table `fukuchi2017/subjects.csv` (data README 1.4).
pub fn read_subjects_csv(path: &Path) -> Result<Vec<Participant>> {
    let t = TextTable::read(path, ',')?;
    let c_subj = t.col("subject")?;
    let c_age = t.col("age")?;
    let c_h = t.col("height_m")?;
    let c_m = t.col("mass_kg")?;
    let c_g = t.col("gender")?;
    let c_r = t.col("foot_strike_right_35")?;
    let c_l = t.col("foot_strike_left_35")?;
    let mut out: Vec<Participant> = Vec::with_capacity(t.rows.len());
    for (line, f) in &t.rows {
        let line = *line;
        let subject: u32 = f[c_subj]
            .parse()
            .map_err(|_| t.err(line, format!("column `subject`: `{}` is not a subject number", f[c_subj])))?;
        if out.iter().any(|p| p.subject == subject) {
            return Err(t.err(line, format!("subject {subject} listed twice")));
        }
        let height_m = t.num(line, f, c_h)?;
        if !(0.5..=2.5).contains(&height_m) {
            return Err(t.err(line, format!("implausible height_m {height_m} (must be in metres)")));
        }
        let fs = |c: usize| FootStrike::parse(&f[c]).map_err(|m| t.err(line, format!("column `{}`: {m}", t.header[c])));
        out.push(Participant {
            subject,
            age: t.opt_num(line, f, c_age)?,
            height_m,
            mass_kg: t.num(line, f, c_m)?,
            gender: Some(f[c_g].clone()).filter(|g| !g.is_empty()),
            foot_strike_right_35: fs(c_r)?,
            foot_strike_left_35: fs(c_l)?,
        });
    }
    out.sort_by_key(|p| p.subject);
    Ok(out)
}

/// Paths at which the participant table is looked for, in order of preference.
pub fn participant_table_candidates(data_dir: &Path) -> Vec<PathBuf> {
    vec![
        data_dir.join("fukuchi2017").join("RBDSinfo.txt"),
        data_dir.join("fukuchi2017").join("subjects.csv"),
        data_dir.join("RBDSinfo.txt"),
    ]
}

/// The participants of the data folder: `fukuchi2017/RBDSinfo.txt`, else
/// `fukuchi2017/subjects.csv`, else a figshare-style `RBDSinfo.txt` directly in `data_dir`.
pub fn read_participants(data_dir: &Path) -> Result<Vec<Participant>> {
    let cands = participant_table_candidates(data_dir);
    for p in &cands {
        if p.is_file() {
            return if p.extension().is_some_and(|e| e == "csv") { read_subjects_csv(p) } else { read_rbds_info(p) };
        }
    }
    Err(FukuchiError::Missing { what: "Fukuchi participant table".into(), looked: cands })
}

// ---- tracking data (shared-data layout) ---------------------------------------

/// Kind of a tracked signal; fixes its unit (MODEL.md 1, 8.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SignalKind {
    /// Joint angle in rad (MODEL.md 3.2 conventions).
    Angle,
    /// Ground reaction force in body weights.
    Grf,
}

impl SignalKind {
    /// Kind of one of the [`TRACKING_VARIABLES`].
    pub fn of(variable: &str) -> Option<Self> {
        match variable {
            v if v.starts_with("GRF_") => Some(Self::Grf),
            "hip_flexion_r" | "knee_angle_r" | "ankle_angle_r" | "hip_flexion_l" | "knee_angle_l" | "ankle_angle_l" => {
                Some(Self::Angle)
            }
            _ => None,
        }
    }
    /// `type` column value of the tracking files.
    pub fn type_name(self) -> &'static str {
        match self {
            Self::Angle => "angle",
            Self::Grf => "GRF",
        }
    }
    /// Unit of the mean (`rad` or `BW`); the variance is in its square.
    pub fn unit(self) -> &'static str {
        match self {
            Self::Angle => "rad",
            Self::Grf => "BW",
        }
    }
}

/// One tracked signal over the half cycle: mean and variance at sample k, phase k/n.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Signal {
    pub name: String,
    pub kind: SignalKind,
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
}

/// Where a half-cycle data set came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum TrackingSource {
    /// A shared-data tracking CSV (toolbox preprocessing, data README 2).
    TrackingCsv { path: PathBuf },
    /// Derived from the original figshare files (see [`half_cycle_from_figshare`]).
    Figshare { processed: PathBuf, forces: PathBuf, n_steps: usize },
}

/// Half-gait-cycle tracking data of one subject at 3.5 m/s: the ten
/// [`TRACKING_VARIABLES`] in that order, each with [`N_HALF_SAMPLES`] samples,
/// right heel strike (sample 0) to left heel strike (excluded) (data README 2.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HalfCycleData {
    pub subject: u32,
    pub source: TrackingSource,
    pub signals: Vec<Signal>,
}

impl HalfCycleData {
    /// The signal with this name.
    pub fn signal(&self, name: &str) -> Option<&Signal> {
        self.signals.iter().find(|s| s.name == name)
    }
}

/// Path of the shared-data tracking file of a subject at 3.5 m/s.
pub fn tracking_csv_path(data_dir: &Path, subject: u32) -> PathBuf {
    data_dir.join("tracking").join(format!("{}runT35.csv", subject_prefix(subject)))
}

/// Read a shared-data tracking file `tracking/RBDS00xrunT35.csv` (long format, data
/// README 2.2). Validates: the ten variables, each with samples 0..49 exactly once,
/// `type`/`unit` matching the variable (`angle`/`rad`, `GRF`/`BW`), the phase column
/// equal to `sample*100/50`, finite means and non-negative finite variances.
pub fn read_tracking_csv(path: &Path, subject: u32) -> Result<HalfCycleData> {
    let t = TextTable::read(path, ',')?;
    let c_s = t.col("sample")?;
    let c_ph = t.col("phase_percent_half_cycle")?;
    let c_v = t.col("variable")?;
    let c_t = t.col("type")?;
    let c_u = t.col("unit")?;
    let c_mean = t.col("mean")?;
    let c_var = t.col("var")?;
    let nv = TRACKING_VARIABLES.len();
    let mut vals: Vec<Vec<Option<(f64, f64)>>> = vec![vec![None; N_HALF_SAMPLES]; nv];
    let mut last_line = vec![0usize; nv];
    for (line, f) in &t.rows {
        let line = *line;
        let name = f[c_v].as_str();
        let vi = TRACKING_VARIABLES.iter().position(|v| *v == name).ok_or_else(|| {
            t.err(line, format!("unknown variable `{name}` (expected one of {TRACKING_VARIABLES:?})"))
        })?;
        let kind = SignalKind::of(name).unwrap_or(SignalKind::Grf);
        if f[c_t] != kind.type_name() || f[c_u] != kind.unit() {
            return Err(t.err(
                line,
                format!(
                    "variable `{name}`: type/unit `{}`/`{}`, expected `{}`/`{}`",
                    f[c_t],
                    f[c_u],
                    kind.type_name(),
                    kind.unit()
                ),
            ));
        }
        let k: usize =
            f[c_s].parse().map_err(|_| t.err(line, format!("column `sample`: `{}` is not a sample index", f[c_s])))?;
        if k >= N_HALF_SAMPLES {
            return Err(t.err(line, format!("sample {k} out of range 0..{}", N_HALF_SAMPLES - 1)));
        }
        let ph = t.num(line, f, c_ph)?;
        if (ph - k as f64 * 100.0 / N_HALF_SAMPLES as f64).abs() > 1e-9 {
            return Err(t.err(line, format!("phase {ph} % does not match sample {k} (expected {} %)", k * 2)));
        }
        let mean = t.num(line, f, c_mean)?;
        let var = t.num(line, f, c_var)?;
        if var < 0.0 {
            return Err(t.err(line, format!("negative variance {var}")));
        }
        if vals[vi][k].replace((mean, var)).is_some() {
            return Err(t.err(line, format!("variable `{name}`, sample {k} appears twice")));
        }
        last_line[vi] = line;
    }
    let eof_line = t.rows.last().map_or(1, |r| r.0) + 1;
    let mut signals = Vec::with_capacity(nv);
    for (vi, name) in TRACKING_VARIABLES.iter().enumerate() {
        let n_found = vals[vi].iter().filter(|v| v.is_some()).count();
        if n_found == 0 {
            return Err(t.err(eof_line, format!("end of file: variable `{name}` missing")));
        }
        if n_found != N_HALF_SAMPLES {
            let missing: Vec<usize> = (0..N_HALF_SAMPLES).filter(|&k| vals[vi][k].is_none()).collect();
            return Err(t.err(
                last_line[vi],
                format!(
                    "variable `{name}` has {n_found} samples, expected {N_HALF_SAMPLES} (missing samples {missing:?})"
                ),
            ));
        }
        let (mean, var) = vals[vi].iter().flatten().copied().unzip();
        signals.push(Signal {
            name: name.to_string(),
            kind: SignalKind::of(name).unwrap_or(SignalKind::Grf),
            mean,
            var,
        });
    }
    Ok(HalfCycleData { subject, source: TrackingSource::TrackingCsv { path: path.to_path_buf() }, signals })
}

/// One row of the shared-data `tracking/subjects.csv` (data README 2.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackingSubject {
    pub subject: u32,
    pub height_m: f64,
    pub mass_kg: f64,
    /// Verbatim `running_style`, e.g. `Right: forefoot; Left: forefoot`.
    pub running_style: String,
    pub foot_strike_right: Option<FootStrike>,
    pub foot_strike_left: Option<FootStrike>,
    pub is_symmetric: bool,
    pub speed_m_s: f64,
    pub n_samples: usize,
    /// `name:index` pairs, 1-based indices as in the source.
    pub events: Vec<(String, usize)>,
}

impl TrackingSubject {
    /// As a [`Participant`] (age and gender are not in this table).
    pub fn participant(&self) -> Participant {
        Participant {
            subject: self.subject,
            age: None,
            height_m: self.height_m,
            mass_kg: self.mass_kg,
            gender: None,
            foot_strike_right_35: self.foot_strike_right,
            foot_strike_left_35: self.foot_strike_left,
        }
    }
}

/// Read `tracking/subjects.csv` (data README 2.5). Subject ids `S001` → 1.
pub fn read_tracking_subjects(path: &Path) -> Result<Vec<TrackingSubject>> {
    let t = TextTable::read(path, ',')?;
    let c = |n: &str| t.col(n);
    let (c_s, c_h, c_m, c_rs, c_sym, c_v, c_n, c_e) = (
        c("subject")?,
        c("height_m")?,
        c("mass_kg")?,
        c("running_style")?,
        c("is_symmetric")?,
        c("speed_m_s")?,
        c("n_samples")?,
        c("events")?,
    );
    let mut out = Vec::with_capacity(t.rows.len());
    for (line, f) in &t.rows {
        let line = *line;
        let subject = f[c_s]
            .trim_start_matches(['S', 's'])
            .parse::<u32>()
            .map_err(|_| t.err(line, format!("column `subject`: `{}` is not of the form S001", f[c_s])))?;
        // `Right: forefoot; Left: forefoot`
        let mut fs_r = None;
        let mut fs_l = None;
        for part in f[c_rs].split(';') {
            let (side, val) = part
                .split_once(':')
                .ok_or_else(|| t.err(line, format!("column `running_style`: cannot parse `{}`", f[c_rs])))?;
            let v = FootStrike::parse(val).map_err(|m| t.err(line, format!("column `running_style`: {m}")))?;
            match side.trim().to_ascii_lowercase().as_str() {
                "right" => fs_r = v,
                "left" => fs_l = v,
                s => return Err(t.err(line, format!("column `running_style`: unknown side `{s}`"))),
            }
        }
        let n_samples = t.num(line, f, c_n)? as usize;
        let mut events = Vec::new();
        for ev in f[c_e].split(';').filter(|s| !s.is_empty()) {
            let (n, i) =
                ev.split_once(':').ok_or_else(|| t.err(line, format!("column `events`: cannot parse `{ev}`")))?;
            let i: usize = i.parse().map_err(|_| t.err(line, format!("column `events`: bad index in `{ev}`")))?;
            events.push((n.to_string(), i));
        }
        out.push(TrackingSubject {
            subject,
            height_m: t.num(line, f, c_h)?,
            mass_kg: t.num(line, f, c_m)?,
            running_style: f[c_rs].clone(),
            foot_strike_right: fs_r,
            foot_strike_left: fs_l,
            is_symmetric: t.num(line, f, c_sym)? != 0.0,
            speed_m_s: t.num(line, f, c_v)?,
            n_samples,
            events,
        });
    }
    Ok(out)
}

// ---- original figshare layout ---------------------------------------------------

/// Options of the figshare derivation ([`half_cycle_from_figshare`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FigshareOptions {
    /// Speed code of the trial, `35` = 3.5 m/s (MODEL.md 9).
    pub speed_code: String,
    /// Force sampling rate [Hz] (data README 3.3: 300 Hz).
    pub force_rate_hz: f64,
    /// Vertical force above which the belt is loaded [BW].
    pub contact_threshold_bw: f64,
    /// Shortest accepted contact [s]; shorter excursions are noise.
    pub min_contact_s: f64,
    /// Steps whose duration differs from the median by more than this fraction are dropped
    /// (missed or spurious contact detections).
    pub step_duration_tolerance: f64,
    /// FALLBACK variance of every angle sample [rad²]: processed.txt has no variance and
    /// the marker files are not processed here. Default (2°)², the σ²_min of MODEL.md 8.4
    /// step 2, i.e. a uniform angle weighting of the order the toolbox's floor allows.
    pub angle_var_fallback: f64,
}

impl Default for FigshareOptions {
    fn default() -> Self {
        Self {
            speed_code: "35".into(),
            force_rate_hz: 300.0,
            contact_threshold_bw: 0.05,
            min_contact_s: 0.08,
            step_duration_tolerance: 0.25,
            angle_var_fallback: 2f64.to_radians().powi(2),
        }
    }
}

/// Gait-cycle curves of `RBDSxxxprocessed.txt`: 101 rows (0..100 % of each side's own
/// cycle), columns by name. NaN marks empty cells (GRF outside contact).
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessedCurves {
    pub path: PathBuf,
    pub columns: BTreeMap<String, Vec<f64>>,
}

impl ProcessedCurves {
    /// The named column or an error naming the file.
    pub fn column(&self, name: &str) -> Result<&[f64]> {
        self.columns.get(name).map(Vec::as_slice).ok_or_else(|| FukuchiError::Parse {
            path: self.path.clone(),
            line: 1,
            msg: format!("column `{name}` missing from the header"),
        })
    }
}

/// Read `RBDSxxxprocessed.txt` (data README 3.2): tab-separated, header with
/// `PercGcycle` and the curve names, 101 rows with `PercGcycle` = 0..100.
/// Empty/`NaN` cells become NaN (the GRF columns outside contact).
pub fn read_processed(path: &Path) -> Result<ProcessedCurves> {
    let t = TextTable::read(path, '\t')?;
    let c_pc = t.col("PercGcycle")?;
    if t.rows.len() != 101 {
        return Err(FukuchiError::Invalid {
            path: path.to_path_buf(),
            msg: format!("{} data rows, expected 101 (0..100 %)", t.rows.len()),
        });
    }
    let mut columns: BTreeMap<String, Vec<f64>> =
        t.header.iter().map(|h| (h.clone(), Vec::with_capacity(101))).collect();
    for (i, (line, f)) in t.rows.iter().enumerate() {
        let pc = t.num(*line, f, c_pc)?;
        if (pc - i as f64).abs() > 1e-6 {
            return Err(t.err(*line, format!("PercGcycle {pc}, expected {i}")));
        }
        for (c, h) in t.header.iter().enumerate() {
            let v = t.opt_num(*line, f, c)?.unwrap_or(f64::NAN);
            if let Some(col) = columns.get_mut(h) {
                col.push(v);
            }
        }
    }
    Ok(ProcessedCurves { path: path.to_path_buf(), columns })
}

/// Horizontal and vertical belt force of `RBDSxxxrunTyyforces.txt` [N], one entry per row.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceTrial {
    pub path: PathBuf,
    /// Antero-posterior force (lab X; its sign relative to running is not established).
    pub fx: Vec<f64>,
    /// Vertical force (lab Y).
    pub fy: Vec<f64>,
}

/// Read a forces file (data README 3.3): tab-separated, columns `Fx` and `Fy` by name.
/// The `Time` column is not used (it may hold sample numbers); rows are taken as equally
/// spaced at the configured rate.
pub fn read_forces(path: &Path) -> Result<ForceTrial> {
    let t = TextTable::read(path, '\t')?;
    let c_x = t.col("Fx")?;
    let c_y = t.col("Fy")?;
    let mut fx = Vec::with_capacity(t.rows.len());
    let mut fy = Vec::with_capacity(t.rows.len());
    for (line, f) in &t.rows {
        fx.push(t.num(*line, f, c_x)?);
        fy.push(t.num(*line, f, c_y)?);
    }
    Ok(ForceTrial { path: path.to_path_buf(), fx, fy })
}

/// Steps of a force trial: onsets (first row above threshold) of consecutive accepted
/// contacts; step j spans rows `onsets[j]..onsets[j+1]`.
fn detect_step_onsets(fy: &[f64], threshold_n: f64, min_rows: usize) -> Vec<usize> {
    let mut onsets = Vec::new();
    let mut k = 0;
    while k < fy.len() {
        if fy[k] > threshold_n && (k == 0 || fy[k - 1] <= threshold_n) {
            let start = k;
            while k < fy.len() && fy[k] > threshold_n {
                k += 1;
            }
            // A contact touching the start of the file has no known onset.
            if k - start >= min_rows && start > 0 {
                onsets.push(start);
            }
        } else {
            k += 1;
        }
    }
    onsets
}

/// Linear interpolation of `x` at fractional row `p` (clamped to the last row).
fn lerp_at(x: &[f64], p: f64) -> f64 {
    let k = p.floor() as usize;
    if k + 1 >= x.len() {
        return x[x.len() - 1];
    }
    let f = p - k as f64;
    x[k] * (1.0 - f) + x[k + 1] * f
}

/// Per-sample variance of the belt force over the half cycle, in BW², from the steps
/// of a force trial. Returns (var Fx, var Fy, number of steps used).
///
/// Each step (contact onset to the next onset) is one half gait cycle starting at a heel
/// strike; in running only the stance foot loads the belt, so the belt force over a
/// step is that foot's GRF. The step is resampled to [`N_HALF_SAMPLES`] points at phases
/// k/50 (linear in rows), divided by body weight, and the sample variance (n − 1) across
/// steps is taken per phase. Steps of both feet are pooled (*inference*: symmetry as in
/// MODEL.md 8.1; the lab's medio-lateral axis sign is not established, so left and right
/// contacts cannot be told apart from the force file alone).
pub fn grf_step_variance(
    forces: &ForceTrial,
    mass_kg: f64,
    opts: &FigshareOptions,
) -> Result<(Vec<f64>, Vec<f64>, usize)> {
    let bw = mass_kg * G;
    let min_rows = (opts.min_contact_s * opts.force_rate_hz).ceil().max(1.0) as usize;
    let onsets = detect_step_onsets(&forces.fy, opts.contact_threshold_bw * bw, min_rows);
    let mut durations: Vec<usize> = onsets.windows(2).map(|w| w[1] - w[0]).collect();
    let invalid = |msg: String| FukuchiError::Invalid { path: forces.path.clone(), msg };
    if durations.len() < 2 {
        return Err(invalid(format!(
            "found {} complete steps (contacts above {} BW), need at least 2",
            durations.len(),
            opts.contact_threshold_bw
        )));
    }
    durations.sort_unstable();
    let median = durations[durations.len() / 2] as f64;
    let n = N_HALF_SAMPLES;
    let (mut sx, mut sxx, mut sy, mut syy) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut used = 0usize;
    for w in onsets.windows(2) {
        let d = (w[1] - w[0]) as f64;
        if (d - median).abs() > opts.step_duration_tolerance * median {
            continue;
        }
        used += 1;
        for k in 0..n {
            let p = w[0] as f64 + d * k as f64 / n as f64;
            let x = lerp_at(&forces.fx, p) / bw;
            let y = lerp_at(&forces.fy, p) / bw;
            sx[k] += x;
            sxx[k] += x * x;
            sy[k] += y;
            syy[k] += y * y;
        }
    }
    if used < 2 {
        return Err(invalid(format!("only {used} steps of regular duration (median {median} rows), need at least 2")));
    }
    let m = used as f64;
    let var = |s: &[f64], ss: &[f64]| -> Vec<f64> {
        s.iter().zip(ss).map(|(&s, &ss)| ((ss - s * s / m) / (m - 1.0)).max(0.0)).collect()
    };
    Ok((var(&sx, &sxx), var(&sy, &syy), used))
}

/// Derive a half-cycle mean/variance tracking set from the ORIGINAL figshare files of one
/// subject (data README 3). What is evidence and what is inference:
///
/// * **Half cycle.** processed.txt gives each side over its own gait cycle (0..100 %,
///   starting at that foot's contact; README 3.2, inference). The tracking half cycle
///   runs from right heel strike to left heel strike and sample k is at k % of the right
///   cycle (README 2.3). Right signals: rows k = 0..49 of the `R…` columns. Left signals:
///   assuming the left heel strike at 50 % of the right cycle (symmetry, MODEL.md 8.1;
///   *inference* — the true event time is not in processed.txt), the left leg is at
///   (k + 50) % of its own cycle: rows 50..99 of the `L…` columns.
/// * **Angles** (`{R,L}{hip,knee,ankle}AngZ{speed}`, Z = sagittal: evidence): degrees →
///   rad; hip positive = flexion and ankle positive = dorsiflexion kept; knee flexion is
///   positive in processed.txt (README 3.2/2.4) and negated to the model's convention
///   (MODEL.md 3.2). No offsets between the Visual3D and model zero angles are applied
///   (*inference*: none documented).
/// * **GRF** (`{R,L}grfX{speed}`, `{R,L}grfY{speed}`): taken as N/kg (*not confirmed*,
///   README 3.2) and divided by g = 9.81 to give BW; X positive forward (inference from
///   the braking sign), Y vertical. Empty/NaN cells (no contact) become 0.
/// * **Variance, GRF**: processed.txt has no variance; the per-phase variance across the
///   steps of `RBDSxxxrunT{speed}forces.txt` ([`grf_step_variance`]) is used for the
///   right GRF. The left GRF is zero over this half cycle; as in the toolbox's files its
///   variance is the constant minimum of the corresponding right variance (README 2.3).
/// * **Variance, angles**: FALLBACK, not a measurement: the constant
///   [`FigshareOptions::angle_var_fallback`] (default (2°)²) for every sample.
pub fn half_cycle_from_figshare(
    processed_path: &Path,
    forces_path: &Path,
    participant: &Participant,
    opts: &FigshareOptions,
) -> Result<HalfCycleData> {
    let pc = read_processed(processed_path)?;
    let forces = read_forces(forces_path)?;
    let sp = &opts.speed_code;
    let h = N_HALF_SAMPLES;
    let rows = |side: char, offset: usize, col: &str| -> Result<Vec<f64>> {
        let name = format!("{side}{col}{sp}");
        Ok(pc.column(&name)?[offset..offset + h].to_vec())
    };
    let angle = |side: char, col: &str, sign: f64| -> Result<Vec<f64>> {
        let offset = if side == 'R' { 0 } else { h };
        let v = rows(side, offset, col)?;
        if let Some(k) = v.iter().position(|x| !x.is_finite()) {
            return Err(FukuchiError::Parse {
                path: pc.path.clone(),
                line: offset + k + 2,
                msg: format!("column `{side}{col}{sp}`: missing angle value"),
            });
        }
        Ok(v.into_iter().map(|d| sign * d.to_radians()).collect())
    };
    let grf = |side: char, col: &str| -> Result<Vec<f64>> {
        let offset = if side == 'R' { 0 } else { h };
        Ok(rows(side, offset, col)?.into_iter().map(|v| if v.is_finite() { v / G } else { 0.0 }).collect())
    };
    let (var_x, var_y, n_steps) = grf_step_variance(&forces, participant.mass_kg, opts)?;
    let min_of = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let av = vec![opts.angle_var_fallback; h];
    let mk = |name: &str, mean: Vec<f64>, var: Vec<f64>| Signal {
        name: name.into(),
        kind: SignalKind::of(name).unwrap_or(SignalKind::Grf),
        mean,
        var,
    };
    let signals = vec![
        mk("hip_flexion_r", angle('R', "hipAngZ", 1.0)?, av.clone()),
        mk("knee_angle_r", angle('R', "kneeAngZ", -1.0)?, av.clone()),
        mk("ankle_angle_r", angle('R', "ankleAngZ", 1.0)?, av.clone()),
        mk("hip_flexion_l", angle('L', "hipAngZ", 1.0)?, av.clone()),
        mk("knee_angle_l", angle('L', "kneeAngZ", -1.0)?, av.clone()),
        mk("ankle_angle_l", angle('L', "ankleAngZ", 1.0)?, av),
        mk("GRF_x_r", grf('R', "grfX")?, var_x.clone()),
        mk("GRF_y_r", grf('R', "grfY")?, var_y.clone()),
        mk("GRF_x_l", grf('L', "grfX")?, vec![min_of(&var_x); h]),
        mk("GRF_y_l", grf('L', "grfY")?, vec![min_of(&var_y); h]),
    ];
    Ok(HalfCycleData {
        subject: participant.subject,
        source: TrackingSource::Figshare {
            processed: processed_path.to_path_buf(),
            forces: forces_path.to_path_buf(),
            n_steps,
        },
        signals,
    })
}

/// Folders searched for the figshare files of a subject, in order.
pub fn figshare_dirs(data_dir: &Path) -> Vec<PathBuf> {
    vec![data_dir.join("fukuchi2017"), data_dir.join("fukuchi2017").join("figshare"), data_dir.join("figshare")]
}

/// Which tracking source exists for a subject (without reading it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum TrackingLocation {
    Csv(PathBuf),
    Figshare { processed: PathBuf, forces: PathBuf },
}

/// Locate the tracking data of a subject at 3.5 m/s: the shared-data CSV first, then a
/// complete pair of figshare files (processed + forces) in [`figshare_dirs`].
/// Err: every path looked at.
pub fn locate_tracking(data_dir: &Path, subject: u32) -> std::result::Result<TrackingLocation, Vec<PathBuf>> {
    let csv = tracking_csv_path(data_dir, subject);
    if csv.is_file() {
        return Ok(TrackingLocation::Csv(csv));
    }
    let mut looked = vec![csv];
    let pre = subject_prefix(subject);
    for d in figshare_dirs(data_dir) {
        let p = d.join(format!("{pre}processed.txt"));
        let f = d.join(format!("{pre}runT35forces.txt"));
        if p.is_file() && f.is_file() {
            return Ok(TrackingLocation::Figshare { processed: p, forces: f });
        }
        looked.push(p);
        looked.push(f);
    }
    Err(looked)
}

/// Load the half-cycle tracking data of a subject from the data folder, whichever layout
/// is present ([`locate_tracking`]). For the figshare layout the body mass comes from the
/// participant table ([`read_participants`]).
pub fn load_half_cycle(data_dir: &Path, subject: u32, opts: &FigshareOptions) -> Result<HalfCycleData> {
    match locate_tracking(data_dir, subject) {
        Ok(TrackingLocation::Csv(p)) => read_tracking_csv(&p, subject),
        Ok(TrackingLocation::Figshare { processed, forces }) => {
            let parts = read_participants(data_dir)?;
            let p = parts.iter().find(|p| p.subject == subject).ok_or_else(|| FukuchiError::Missing {
                what: format!("subject {subject} in the participant table"),
                looked: participant_table_candidates(data_dir),
            })?;
            half_cycle_from_figshare(&processed, &forces, p, opts)
        }
        Err(looked) => {
            Err(FukuchiError::Missing { what: format!("tracking data of subject {subject} at 3.5 m/s"), looked })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn foot_strike_spellings() {
        assert_eq!(FootStrike::parse("rarefoot"), Ok(Some(FootStrike::Rearfoot)));
        assert_eq!(FootStrike::parse(" Forefoot"), Ok(Some(FootStrike::Forefoot)));
        assert_eq!(FootStrike::parse("-"), Ok(None));
        assert!(FootStrike::parse("heel").is_err());
    }

    #[test]
    fn step_onsets_skip_noise_and_leading_contact() {
        // leading contact (no onset), a 1-row spike, then two real contacts
        let mut fy = vec![100.0; 5];
        fy.extend([0.0; 5]);
        fy.push(100.0);
        fy.extend([0.0; 5]);
        let a = fy.len();
        fy.extend([100.0; 6]);
        fy.extend([0.0; 4]);
        let b = fy.len();
        fy.extend([100.0; 6]);
        assert_eq!(detect_step_onsets(&fy, 50.0, 3), vec![a, b]);
    }
}
