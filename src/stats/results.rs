//! Result records of the study's statistics: one type per table of the
//! `statistics` stage (`deltas`, `tests`, `muscle_table`, `groups`). Each struct is
//! the table's schema (fields in column order, serde names = Parquet column names)
//! and is read back by the report through the same type.

use crate::ingest::recording::Material;
use crate::pipeline::Table;
use anyhow::{Result, ensure};
use serde::{Deserialize, Serialize};

/// A measure compared SOFT vs CONTROL (P Eqs. 7–9; the energy loss and the knee
/// moment as in P Sec. 3). Serialized as its short name (the `measure` column of
/// `tests.parquet`, the `<name>` of the `delta_<name>_pct` columns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Measure {
    #[serde(rename = "E_mus")]
    EMus,
    #[serde(rename = "E_mech")]
    EMech,
    /// The paper's headline measure.
    #[serde(rename = "E_met")]
    EMet,
    #[serde(rename = "energy_loss")]
    EnergyLoss,
    #[serde(rename = "peak_knee_moment")]
    PeakKneeMoment,
}

impl Measure {
    /// All compared measures, in the order of the `deltas` columns and the `tests` rows.
    pub const ALL: [Measure; 5] =
        [Measure::EMus, Measure::EMech, Measure::EMet, Measure::EnergyLoss, Measure::PeakKneeMoment];

    /// The short name (as serialized).
    pub fn name(self) -> &'static str {
        match self {
            Measure::EMus => "E_mus",
            Measure::EMech => "E_mech",
            Measure::EMet => "E_met",
            Measure::EnergyLoss => "energy_loss",
            Measure::PeakKneeMoment => "peak_knee_moment",
        }
    }

    /// Position in [`Measure::ALL`] (index into [`DeltaRow::delta_pct`]).
    pub fn index(self) -> usize {
        self as usize
    }
}

impl std::fmt::Display for Measure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One paired runner at one W (a row of `deltas.parquet`): the relative change
/// of every compared measure. A column struct: the delta columns are named from
/// [`Measure::ALL`].
#[derive(Debug, Clone, PartialEq)]
pub struct DeltaRow {
    /// The compared material and the reference it is compared with.
    pub material: Material,
    pub reference: Material,
    pub runner: String,
    pub subject: i64,
    pub foot_strike_right: String,
    pub w: f64,
    /// ΔE [%] per entry of [`Measure::ALL`].
    pub delta_pct: [f64; Measure::ALL.len()],
}

/// Column name of a measure's relative change.
pub fn delta_column(measure: Measure) -> String {
    format!("delta_{}_pct", measure.name())
}

/// Write `deltas.parquet`.
pub fn deltas_table(rows: &[DeltaRow]) -> Table {
    let mut t = Table::new()
        .with("material", rows.iter().map(|r| r.material.as_str().to_string()).collect::<Vec<_>>())
        .with("reference", rows.iter().map(|r| r.reference.as_str().to_string()).collect::<Vec<_>>())
        .with("runner", rows.iter().map(|r| r.runner.clone()).collect::<Vec<_>>())
        .with("subject", rows.iter().map(|r| r.subject).collect::<Vec<_>>())
        .with("foot_strike_right", rows.iter().map(|r| r.foot_strike_right.clone()).collect::<Vec<_>>())
        .with("w", rows.iter().map(|r| r.w).collect::<Vec<_>>());
    for m in Measure::ALL {
        t.push(&delta_column(m), rows.iter().map(|r| r.delta_pct[m.index()]).collect::<Vec<_>>());
    }
    t
}

/// Read `deltas.parquet`.
pub fn read_deltas(t: &Table) -> Result<Vec<DeltaRow>> {
    let (runner, subject, strike, w) = (t.str("runner")?, t.i64("subject")?, t.str("foot_strike_right")?, t.f64("w")?);
    let parse = |v: &String| v.parse::<Material>().map_err(|e| anyhow::anyhow!("deltas: {e}"));
    let material: Vec<Material> = t.str("material")?.iter().map(parse).collect::<Result<_>>()?;
    let reference: Vec<Material> = t.str("reference")?.iter().map(parse).collect::<Result<_>>()?;
    let deltas: Vec<&[f64]> = Measure::ALL.iter().map(|&m| t.f64(&delta_column(m))).collect::<Result<_>>()?;
    ensure!(deltas.iter().all(|d| d.len() == t.n_rows()), "deltas columns differ in length");
    Ok((0..t.n_rows())
        .map(|i| DeltaRow {
            material: material[i].clone(),
            reference: reference[i].clone(),
            runner: runner[i].clone(),
            subject: subject[i],
            foot_strike_right: strike[i].clone(),
            w: w[i],
            delta_pct: std::array::from_fn(|k| deltas[k][i]),
        })
        .collect())
}

/// One measure at one W (a row of `tests.parquet`): the paired comparison of
/// MODEL.md 10.4–10.5.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestRow {
    pub material: Material,
    pub reference: Material,
    pub w: f64,
    pub measure: Measure,
    pub n_pairs: i64,
    /// (runner, W) combinations without a valid pair.
    pub n_excluded: i64,
    pub mean_delta_pct: f64,
    pub sd_delta_pct: f64,
    pub t: f64,
    pub df: f64,
    /// One-tailed p for H1: material < reference (the paper: SOFT < CONTROL).
    pub p_lower: f64,
    /// One-tailed p for H1: material > reference.
    pub p_higher: f64,
    /// Responders (ΔE < 0).
    pub n_lower: i64,
    pub mean_material: f64,
    pub mean_reference: f64,
    /// `p_lower < alpha`.
    pub significant: bool,
}

/// One muscle quantity at one W (a row of `muscle_table.parquet`, P Tab. 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MuscleTableRow {
    pub material: Material,
    pub reference: Material,
    pub w: f64,
    /// Muscle name without side suffix.
    pub muscle: String,
    /// Column of the metabolics `muscles` table compared.
    pub quantity: String,
    pub material_mean: f64,
    pub material_sd: f64,
    pub reference_mean: f64,
    pub reference_sd: f64,
    /// One-tailed p for material < reference, and for reference < material.
    pub p_material_lower: f64,
    pub p_reference_lower: f64,
}

/// ΔE_met of one group at one W (a row of `groups.parquet`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupRow {
    pub material: Material,
    pub w: f64,
    /// "subject" or "foot_strike".
    pub group_by: String,
    pub group: String,
    pub n: i64,
    #[serde(rename = "mean_delta_E_met_pct")]
    pub mean_delta_e_met_pct: f64,
    #[serde(rename = "sd_delta_E_met_pct")]
    pub sd_delta_e_met_pct: f64,
    /// Members with ΔE_met < 0.
    pub n_lower: i64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::table::assert_round_trip;

    #[test]
    fn deltas_round_trip() {
        let rows = vec![
            DeltaRow {
                material: Material::soft(),
                reference: Material::control(),
                runner: "r1".into(),
                subject: 1,
                foot_strike_right: "rearfoot".into(),
                w: 10.0,
                delta_pct: [-1.0, 0.5, -0.25, 3.0, 1e-3],
            },
            DeltaRow {
                material: Material::new("my-foam").unwrap(),
                reference: Material::control(),
                runner: "r2".into(),
                subject: 2,
                foot_strike_right: "".into(),
                w: 100.0,
                delta_pct: [1.0, 2.0, 3.0, 4.0, 5.0],
            },
        ];
        let t = deltas_table(&rows);
        assert_eq!(t.names()[6], "delta_E_mus_pct");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.parquet");
        std::fs::write(&p, t.to_parquet_bytes().unwrap()).unwrap();
        assert_eq!(read_deltas(&Table::read_parquet(&p).unwrap()).unwrap(), rows);
    }

    #[test]
    fn tests_round_trip() {
        assert_round_trip(&[TestRow {
            material: Material::soft(),
            reference: Material::control(),
            w: 100.0,
            measure: Measure::EMet,
            n_pairs: 4,
            n_excluded: 1,
            mean_delta_pct: -0.7,
            sd_delta_pct: 1.5,
            t: -2.0,
            df: 3.0,
            p_lower: 0.07,
            p_higher: 0.93,
            n_lower: 3,
            mean_material: 3.6,
            mean_reference: 3.65,
            significant: false,
        }]);
    }

    #[test]
    fn muscle_table_round_trip() {
        assert_round_trip(&[MuscleTableRow {
            material: Material::soft(),
            reference: Material::control(),
            w: 1.0,
            muscle: "Vasti".into(),
            quantity: "e_mech_w".into(),
            material_mean: 1.0,
            material_sd: 0.1,
            reference_mean: 1.1,
            reference_sd: 0.2,
            p_material_lower: 0.01,
            p_reference_lower: 0.99,
        }]);
    }

    #[test]
    fn groups_round_trip() {
        let rows = [GroupRow {
            material: Material::soft(),
            w: 10.0,
            group_by: "subject".into(),
            group: "S001".into(),
            n: 2,
            mean_delta_e_met_pct: -0.5,
            sd_delta_e_met_pct: 0.2,
            n_lower: 1,
        }];
        assert_round_trip(&rows);
        assert_eq!(Table::from_rows(&rows).unwrap().names()[5], "mean_delta_E_met_pct");
    }
}
