//! Stage `metabolics`: per solve E_mus, E_mech, E_met, per-muscle values, midsole
//! energy loss and gait descriptors (P Sec. 2.2.4, MODEL.md 10), plus the curves
//! behind P Fig. 7. The measures are `crate::metabolics::measures`; this file reads
//! the verified solve items, calls them and writes the tables.

use super::StudyConfig;
use super::solve::SolveRecord;
use super::solve::item::{ItemOutputs, Solution, read_solution};
use super::solve::record::StartRow;
use crate::ingest::recording::Material;
use crate::metabolics::MuscleMeasures;
use crate::metabolics::curves::{CURVES, CurveRow, CurveSource, curve_source, gait_cycle_curve};
use crate::metabolics::measures::{
    HalfCycle, MeasureOptions, STANCE_THRESHOLD_BW, SolveConditions, SolveMeasures, measure_solution,
};
use crate::model::MuscleParams;
use crate::pipeline::{Artifact, RunCtx, Stage, Store, Table};
use anyhow::{Context, Result, ensure};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `[metabolics]` (MODEL.md 10). The node pairing is fixed to x_{i+1} with
/// (x_{i+1} − x_i)/h (MODEL.md 10.2 proposal; recorded in the table metadata):
/// the toolbox pairing would need the CE forces at forward differences, which the
/// solve items do not store.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetabolicsSection {
    /// Basal rate b added to E_met [W/kg] (toolbox: 1; reported with and without).
    pub basal_w_per_kg: f64,
}

impl Default for MetabolicsSection {
    fn default() -> Self {
        MetabolicsSection { basal_w_per_kg: 1.0 }
    }
}

impl MetabolicsSection {
    /// Range: `basal_w_per_kg` finite and ≥ 0.
    pub fn validate(&self) -> Result<(), super::Invalid> {
        super::non_negative("basal_w_per_kg", self.basal_w_per_kg)
    }

    fn options(&self) -> MeasureOptions {
        MeasureOptions { basal_w_per_kg: self.basal_w_per_kg }
    }
}

/// One solve (a row of `measures.parquet`): its identity from the record and its
/// measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasuresRow {
    pub runner: String,
    pub subject: i64,
    pub model_index: i64,
    pub material: Material,
    pub w: f64,
    pub success: bool,
    pub status: String,
    pub objective: f64,
    pub duration_s: f64,
    pub e_mus: f64,
    pub e_mech_w: f64,
    pub e_mech_w_per_kg: f64,
    pub e_met_j_per_kg_m: f64,
    pub e_met_no_basal_j_per_kg_m: f64,
    pub energy_loss_j: f64,
    pub energy_loss_trapezoid_j: f64,
    pub duty_factor: f64,
    pub stride_length_m: f64,
    pub peak_grf_y_bw: f64,
    pub peak_knee_extension_moment_nm: f64,
    pub min_fy_n: f64,
    pub item_key: String,
}

impl MeasuresRow {
    fn new(rec: &SolveRecord, key: &str, m: &SolveMeasures) -> Self {
        MeasuresRow {
            runner: rec.runner.clone(),
            subject: rec.subject,
            model_index: rec.model_index,
            material: rec.material.clone(),
            w: rec.w,
            success: rec.success,
            status: rec.status.clone(),
            objective: rec.objective,
            duration_s: rec.duration,
            e_mus: m.e_mus,
            e_mech_w: m.e_mech,
            e_mech_w_per_kg: m.e_mech_per_kg,
            e_met_j_per_kg_m: m.e_met,
            e_met_no_basal_j_per_kg_m: m.e_met_no_basal,
            energy_loss_j: m.energy_loss_j,
            energy_loss_trapezoid_j: m.energy_loss_trapezoid_j,
            duty_factor: m.duty_factor,
            stride_length_m: m.stride_length,
            peak_grf_y_bw: m.peak_grf_y_bw,
            peak_knee_extension_moment_nm: m.peak_knee_extension_moment,
            min_fy_n: m.min_fy,
            item_key: key.to_string(),
        }
    }
}

/// One muscle of one solve (a row of `muscles.parquet`; left and right averaged).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MuscleRow {
    pub runner: String,
    pub material: Material,
    pub w: f64,
    pub muscle: String,
    pub mean_activation: f64,
    pub e_mech_w: f64,
    pub e_met_j_per_kg_m: f64,
}

impl MuscleRow {
    fn new(rec: &SolveRecord, p: &MuscleMeasures) -> Self {
        MuscleRow {
            runner: rec.runner.clone(),
            material: rec.material.clone(),
            w: rec.w,
            muscle: p.muscle.clone(),
            mean_activation: p.mean_activation,
            e_mech_w: p.e_mech,
            e_met_j_per_kg_m: p.e_met,
        }
    }
}

/// A solve item read through the hash-verifying store lookup.
struct Item {
    key: String,
    record: SolveRecord,
    solution: Table,
    outputs: Table,
}

/// The verified solve item `key`; a missing or corrupt item is an error naming it.
fn load_item(store: &Store, key: &str) -> Result<Item> {
    let a = store
        .lookup("solve", true, key)?
        .with_context(|| format!("solve item {key} is missing or failed hash verification"))?;
    Ok(Item {
        key: key.to_string(),
        record: a.json("record")?,
        solution: a.table("solution")?,
        outputs: a.table("outputs")?,
    })
}

/// The items listed in the solve stage's `solves.parquet`, in its order.
fn solve_items(store: &Store, solve: &Artifact) -> Result<Vec<Item>> {
    let t = solve.table("solves")?;
    load_items(store, t.str("item_key")?, t.str("runner")?)
}

/// The items of `keys` (of the solve stage's rows for `runners`), in order.
fn load_items(store: &Store, keys: &[String], runners: &[String]) -> Result<Vec<Item>> {
    let load = |(key, runner): (&String, &String)| -> Result<Item> {
        let it = load_item(store, key).with_context(|| format!("solve item {key}"))?;
        ensure!(&it.record.runner == runner, "solves table and item {key} disagree");
        Ok(it)
    };
    use rayon::prelude::*;
    keys.par_iter().zip(runners.par_iter()).map(load).collect()
}

/// The Fig. 7 curves of one solution (MODEL.md 3.7 mirror for the second half).
fn curves_of(sol: &Solution, item: &Item, body_weight: f64) -> Result<Vec<(&'static str, Vec<f64>)>> {
    let n = sol.n_intervals();
    CURVES
        .iter()
        .map(|&(var, _)| {
            let (src, scale) = curve_source(var, body_weight);
            let t = match src {
                CurveSource::Outputs => &item.outputs,
                CurveSource::Solution => &item.solution,
            };
            Ok((var, gait_cycle_curve(t.f64(&format!("{var}_r"))?, t.f64(&format!("{var}_l"))?, n, scale)))
        })
        .collect()
}

/// Measures, per-muscle values and curves of one item.
struct ItemResult {
    measures: SolveMeasures,
    muscles: Vec<MuscleMeasures>,
    curves: Vec<(&'static str, Vec<f64>)>,
}

fn measure_item(item: &Item, muscles: &[MuscleParams], opt: &MeasureOptions) -> Result<ItemResult> {
    let sol = read_solution(&item.solution)?;
    let outputs = ItemOutputs::from_table(&item.outputs)?;
    let rec = &item.record;
    let cond = SolveConditions {
        body_mass: rec.body_mass,
        speed: rec.speed,
        beta_heel: rec.contact_rf.beta,
        beta_ball: rec.contact_ff.beta,
    };
    let cycle = HalfCycle { duration: sol.duration, x: &sol.x, u: &sol.u };
    let (measures, per_muscle) = measure_solution(&cycle, &outputs.measure_series(), muscles, &cond, opt)?;
    let curves = curves_of(&sol, item, rec.body_mass * 9.81)?;
    Ok(ItemResult { measures, muscles: per_muscle, curves })
}

/// Stage `metabolics`.
pub struct Metabolics;

impl Stage<StudyConfig> for Metabolics {
    fn name(&self) -> &'static str {
        "metabolics"
    }
    fn version(&self) -> &'static str {
        "1"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["cohort", "solve"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &StudyConfig) -> Result<()> {
        let cfg = &config.metabolics;
        let opt = cfg.options();
        let cohort = ctx.input("cohort")?.clone();
        let solve = ctx.input("solve")?.clone();
        let muscles_by_runner: BTreeMap<String, Vec<MuscleParams>> = super::cohort::muscles_by_runner(&cohort)?;
        let items = solve_items(ctx.store, &solve)?;
        let measure_all = |items: &[Item]| -> Result<Vec<ItemResult>> {
            use rayon::prelude::*;
            items
                .par_iter()
                .map(|it| {
                    let muscles = muscles_by_runner
                        .get(&it.record.runner)
                        .with_context(|| format!("runner {} not in cohort", it.record.runner))?;
                    measure_item(it, muscles, &opt).with_context(|| format!("solve item {}", it.key))
                })
                .collect()
        };
        let results = measure_all(&items)?;
        let measures: Vec<MeasuresRow> =
            items.iter().zip(&results).map(|(it, r)| MeasuresRow::new(&it.record, &it.key, &r.measures)).collect();
        // Multi-start (issue 18): the measures of every start's items beside today's
        // tables, which keep start 1 (the study without multi-start).
        if config.solve.starts > 1 {
            let starts: Vec<StartRow> = solve.table("starts")?.rows()?;
            let (keys, runners): (Vec<String>, Vec<String>) =
                starts.iter().filter(|r| r.start > 1).map(|r| (r.item_key.clone(), r.runner.clone())).unzip();
            let more = load_items(ctx.store, &keys, &runners)?;
            let more_results = measure_all(&more)?;
            let mut all = measures.clone();
            all.extend(
                more.iter().zip(&more_results).map(|(it, r)| MeasuresRow::new(&it.record, &it.key, &r.measures)),
            );
            ctx.out.write_table("start_measures", &Table::from_rows(&all)?)?;
            ctx.out.write_table("starts", &Table::from_rows(&starts)?)?;
        }
        let t = Table::from_rows(&measures)?
            .with_meta("basal_w_per_kg", format!("{:?}", cfg.basal_w_per_kg))
            .with_meta("pairing", "x_{i+1} with (x_{i+1}-x_i)/h")
            .with_meta("stance_threshold_bw", format!("{STANCE_THRESHOLD_BW:?}"));
        ctx.out.write_table("measures", &t)?;
        let muscles: Vec<MuscleRow> = items
            .iter()
            .zip(&results)
            .flat_map(|(it, r)| r.muscles.iter().map(|p| MuscleRow::new(&it.record, p)))
            .collect();
        ctx.out.write_table("muscles", &Table::from_rows(&muscles)?)?;
        // Curves of the valid solutions only (long format, Fig. 7).
        let mut curves = Vec::new();
        for (it, r) in items.iter().zip(&results).filter(|(it, _)| it.record.success) {
            for (var, v) in &r.curves {
                curves.extend(v.iter().enumerate().map(|(i, y)| CurveRow {
                    runner: it.record.runner.clone(),
                    material: it.record.material.clone(),
                    w: it.record.w,
                    variable: var.to_string(),
                    sample: i as i64,
                    value: *y,
                }));
            }
        }
        let t = Table::from_rows(&curves)?
            .with_meta("sample", "0..2N-1 over the right leg's gait cycle (right half, then mirrored left half)");
        ctx.out.write_table("curves", &t)?;
        ctx.note("solves", items.len());
        ctx.note("failed_solves", items.iter().filter(|it| !it.record.success).count());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::table::assert_round_trip;

    #[test]
    fn measures_round_trip() {
        let row = MeasuresRow {
            runner: "S001_M000".into(),
            subject: 1,
            model_index: 0,
            material: Material::soft(),
            w: 100.0,
            success: true,
            status: "Solve_Succeeded".into(),
            objective: 7.0,
            duration_s: 0.35,
            e_mus: 0.01,
            e_mech_w: 300.0,
            e_mech_w_per_kg: 4.2,
            e_met_j_per_kg_m: 3.6,
            e_met_no_basal_j_per_kg_m: 3.3,
            energy_loss_j: 2.0,
            energy_loss_trapezoid_j: 2.1,
            duty_factor: 0.35,
            stride_length_m: 2.4,
            peak_grf_y_bw: 2.6,
            peak_knee_extension_moment_nm: 180.0,
            min_fy_n: -1.0,
            item_key: "abc".into(),
        };
        assert_round_trip(std::slice::from_ref(&row));
        let names = Table::from_rows(&[row]).unwrap().names().to_vec();
        assert_eq!(names[12], "e_met_j_per_kg_m");
        assert_eq!(names.len(), 22);
    }

    #[test]
    fn muscles_round_trip() {
        assert_round_trip(&[MuscleRow {
            runner: "r".into(),
            material: Material::control(),
            w: 1.0,
            muscle: "Vasti".into(),
            mean_activation: 0.2,
            e_mech_w: 30.0,
            e_met_j_per_kg_m: 0.3,
        }]);
    }

    /// A missing or corrupt item is an error that names it (no silent skip).
    #[test]
    fn missing_or_corrupt_item_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let e = load_item(&store, "0123abcd").err().expect("missing item");
        assert!(format!("{e:#}").contains("0123abcd"), "{e:#}");
        let item = store.dir("solve", true, "4567cdef");
        std::fs::create_dir_all(&item).unwrap();
        std::fs::write(item.join("manifest.json"), "{}").unwrap();
        let e = load_item(&store, "4567cdef").err().expect("corrupt item");
        assert!(format!("{e:#}").contains("4567cdef"), "{e:#}");
    }

    #[test]
    fn section_defaults_once() {
        let s: MetabolicsSection = toml::from_str("").unwrap();
        assert_eq!(s.basal_w_per_kg, 1.0);
        assert!(toml::from_str::<MetabolicsSection>("pairing = \"next\"").is_err());
        // One stance threshold for the solve checks and the measures (MODEL.md 10.7).
        assert!(toml::from_str::<MetabolicsSection>("stance_threshold_bw = 0.1").is_err());
    }
}
