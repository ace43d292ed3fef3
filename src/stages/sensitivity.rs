//! Stage `sensitivity` (issue 14): per solve item, the derivatives of J, E_met,
//! E_mech, E_mus and the midsole energy loss with respect to the eight midsole
//! parameters of P Eq. 1, from the converged KKT system
//! (`ocp::sensitivity::parametric_sensitivity`), and the elasticities of E_met.
//! This file holds the glue from a solution to the measures it differentiates.

use super::StudyConfig;
use super::solve::inputs::SolveInputs;
use super::solve::item::read_solution;
use super::solve::record::{SolveRecord, SolveRow, read_multipliers};
use super::solve::worker::{WorkerBase, load_worker_inputs};
use crate::ingest::recording::Material;
use crate::metabolics::measures::{HalfCycle, MeasureOptions, SolveConditions, measure_solution};
use crate::model::Model;
use crate::model::ParametricDynamics;
use crate::model::parametric::CONTACT_PARAM_NAMES;
use crate::model::params::NMUS_LEG;
use crate::ocp::collocation::{Collocation, ProblemSpec, Symmetry, gait_bounds};
use crate::ocp::layout::{Layout, Trajectory};
use crate::ocp::sensitivity::parametric_sensitivity;
use crate::ocp::sensitivity::{KktFactorization, Sensitivity, path_derivative};
use crate::pipeline::stage::{cached_item, item_key};
use crate::pipeline::workers::{Job, run_jobs, worker_count};
use crate::pipeline::{Artifact, RunCtx, Stage, Table};
use crate::pipeline::{Health, Store};
use crate::stages::solve::item::{ItemOutputs, Solution};
use anyhow::{Context, Result, anyhow, bail};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

/// The measures whose derivatives the stage reports, in this order.
pub const DIFFERENTIATED: [&str; 4] = ["e_met", "e_mech", "e_mus", "energy_loss_j"];

/// Relative step of the path derivatives of the measures (`path_derivative`):
/// small enough for O(step²) to vanish against the 2 % check, large enough that
/// rounding (1e-16/step relative) does not matter.
pub const MEASURE_STEP: f64 = 1e-5;

/// The solution of a decision vector in stored form.
pub fn solution_of(layout: &Layout, z: &[f64]) -> Solution {
    Solution::from_trajectory(&Trajectory::unpack(layout, z))
}

/// What the measures of a runner's solution need besides the model and the solution.
#[derive(Debug, Clone, Copy)]
pub struct MeasureSetting {
    pub body_mass: f64,
    pub speed: f64,
    pub options: MeasureOptions,
}

/// The [`DIFFERENTIATED`] measures of `sol` for `model` (whose contact law gives the
/// damping of the energy loss), as the metabolics stage computes them.
pub fn differentiated_measures(model: &Model, sol: &Solution, s: &MeasureSetting) -> Result<Vec<f64>> {
    let outputs = ItemOutputs::compute(model, sol, s.speed);
    let c = &model.params().contact;
    let cond = SolveConditions { body_mass: s.body_mass, speed: s.speed, beta_heel: c.rf.beta, beta_ball: c.ff.beta };
    let cycle = HalfCycle { duration: sol.duration, x: &sol.x, u: &sol.u };
    // the model holds the right-leg muscles and their left copies
    let right_leg = &model.muscles()[..NMUS_LEG];
    let (m, _) = measure_solution(&cycle, &outputs.measure_series(), right_leg, &cond, &s.options)?;
    Ok(vec![m.e_met, m.e_mech, m.e_mus, m.energy_loss_j])
}

/// d/dp_k of the [`DIFFERENTIATED`] measures along the solution path, per
/// parameter k: `[k][measure]`, with relative step `step` ([`MEASURE_STEP`] by default).
pub fn measure_derivatives(
    model: &Model,
    layout: &Layout,
    z: &[f64],
    sens: &Sensitivity,
    s: &MeasureSetting,
    step: f64,
) -> Result<Vec<Vec<f64>>> {
    let p = model.param_values();
    let q =
        |zz: &[f64], pp: &[f64]| differentiated_measures(&model.with_contact_vector(pp), &solution_of(layout, zz), s);
    let bounds = (sens.bounds.0.as_slice(), sens.bounds.1.as_slice());
    (0..p.len()).map(|k| path_derivative(q, z, &p, &sens.dz_dp[k], k, step, bounds)).collect()
}

/// `[sensitivity]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensitivitySection {
    /// Compute the sensitivities. Off by default; `pipeline/quick.toml` switches it
    /// on (README, *Design sensitivities*).
    pub enabled: bool,
    /// Relative step of the path derivatives of the measures ([`MEASURE_STEP`]).
    pub measure_step: f64,
}

impl Default for SensitivitySection {
    fn default() -> Self {
        SensitivitySection { enabled: false, measure_step: MEASURE_STEP }
    }
}

impl SensitivitySection {
    /// Range: `measure_step` in (0, 1).
    pub fn validate(&self) -> Result<(), super::Invalid> {
        super::open_unit("measure_step", self.measure_step)
    }
}

/// One row of an item's `derivatives.parquet` and of the stage's `sensitivities`
/// table: the derivatives of one solve's results with respect to one midsole
/// parameter (units of the result per unit of the parameter, P Tab. 2 units).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DerivativeRow {
    pub runner: String,
    pub subject: i64,
    pub model_index: i64,
    pub material: Material,
    pub w: f64,
    /// [`CONTACT_PARAM_NAMES`] entry.
    pub parameter: String,
    pub value: f64,
    /// dJ*/dp (envelope theorem, ∂L/∂p).
    pub d_objective: f64,
    /// ∇J·dz*/dp + ∂J/∂p (the same along the path; a check).
    pub d_objective_path: f64,
    pub d_e_met: f64,
    pub d_e_mech: f64,
    pub d_e_mus: f64,
    pub d_energy_loss: f64,
    /// (p / E_met) dE_met/dp [% per %].
    pub elasticity_e_met: f64,
    pub item_key: String,
}

/// Per material, W and parameter: the cohort's E_met elasticities.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ElasticityRow {
    pub material: Material,
    pub w: f64,
    pub parameter: String,
    pub runners: i64,
    pub mean: f64,
    pub sd: f64,
    /// Share of runners whose E_met falls when the parameter is lowered (dE_met/dp > 0).
    pub share_lower_lowers_e_met: f64,
}

/// KKT facts of one item (record of `kkt.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KktRecord {
    pub kkt_size: usize,
    pub free: usize,
    pub fixed: usize,
    pub at_lower: usize,
    pub at_upper: usize,
    pub redundant_rows: usize,
    pub kkt_residual: f64,
    pub refinements: usize,
    pub factorization: KktFactorization,
    /// Negative eigenvalues of K from MUMPS's inertia (absent when another
    /// factorisation solved K, and in items before version 6).
    #[serde(default)]
    pub negative_pivots: Option<usize>,
    pub stationarity: f64,
    /// Wall time of the item [s], and of its parts: assembling K and the
    /// right-hand sides, factorising and solving K (absent before version 6).
    pub seconds: f64,
    #[serde(default)]
    pub assembly_seconds: f64,
    #[serde(default)]
    pub kkt_solve_seconds: f64,
}

/// The measure setting of a solve record: its body mass and speed, and the basal rate of
/// `[metabolics]`, as the metabolics stage computes E_met.
pub(crate) fn measure_setting(rec: &SolveRecord, basal_w_per_kg: f64) -> MeasureSetting {
    MeasureSetting { body_mass: rec.body_mass, speed: rec.speed, options: MeasureOptions { basal_w_per_kg } }
}

/// The sensitivities of one stored solve item (E_met with the basal rate `basal_w_per_kg`).
pub(crate) fn item_rows(
    inp: &SolveInputs,
    solve_item: &Artifact,
    basal_w_per_kg: f64,
    step: f64,
) -> Result<(Vec<DerivativeRow>, KktRecord)> {
    let t0 = std::time::Instant::now();
    let rec: SolveRecord = solve_item.json("record")?;
    let sol = read_solution(&solve_item.table("solution")?)?;
    let mult = read_multipliers(&solve_item.table("multipliers_g")?, &solve_item.table("multipliers_x")?)?;
    let runner = inp.runner(&rec.runner)?;
    let model = inp.model_with_contact(runner, (rec.contact_rf, rec.contact_ff))?;
    let tracking = &inp.tracking(rec.subject)?.data;
    let spec =
        ProblemSpec { n_intervals: rec.n_intervals, speed: rec.speed, effort_weight: rec.w, w_reg: inp.cfg.w_reg };
    let mut nlp = Collocation::new(&model, tracking, spec, gait_bounds(), Symmetry::gait())?;
    let layout = nlp.layout();
    let z = sol.to_trajectory().pack(&layout);
    let sens = parametric_sensitivity(&mut nlp, &z, &mult)?;
    let setting = measure_setting(&rec, basal_w_per_kg);
    let p = model.param_values();
    // The same path derivatives that tests/sensitivity.rs checks against re-solves.
    let derivatives = measure_derivatives(&model, &layout, &z, &sens, &setting, step)?;
    let e_met = differentiated_measures(&model, &sol, &setting)?[0];
    let mut rows = Vec::new();
    for ((k, name), d) in CONTACT_PARAM_NAMES.iter().enumerate().zip(&derivatives) {
        rows.push(DerivativeRow {
            runner: rec.runner.clone(),
            subject: rec.subject,
            model_index: rec.model_index,
            material: rec.material.clone(),
            w: rec.w,
            parameter: name.to_string(),
            value: p[k],
            d_objective: sens.dj_dp[k],
            d_objective_path: sens.dj_dp_path[k],
            d_e_met: d[0],
            d_e_mech: d[1],
            d_e_mus: d[2],
            d_energy_loss: d[3],
            elasticity_e_met: crate::stats::elasticity(p[k], e_met, d[0]),
            item_key: solve_item.manifest.key.clone(),
        });
    }
    let a = sens.active;
    let kkt = KktRecord {
        kkt_size: sens.kkt_size,
        free: a.free,
        fixed: a.fixed,
        at_lower: a.lower,
        at_upper: a.upper,
        redundant_rows: a.redundant_rows,
        kkt_residual: sens.kkt_residual,
        refinements: sens.refinements,
        factorization: sens.factorization,
        negative_pivots: sens.negative_pivots,
        stationarity: sens.stationarity,
        seconds: t0.elapsed().as_secs_f64(),
        assembly_seconds: sens.assembly_seconds,
        kkt_solve_seconds: sens.solve_seconds,
    };
    Ok((rows, kkt))
}

/// Mean, SD and the share with a positive derivative per material, W and parameter.
pub fn elasticity_summary(rows: &[DerivativeRow]) -> Vec<ElasticityRow> {
    let mut groups: BTreeMap<(Material, u64, usize), Vec<&DerivativeRow>> = BTreeMap::new();
    for r in rows {
        let k = CONTACT_PARAM_NAMES.iter().position(|n| *n == r.parameter).unwrap_or(usize::MAX);
        // W as its bit pattern: the rows carry the study's exact values, and W > 0 orders by bits.
        groups.entry((r.material.clone(), r.w.to_bits(), k)).or_default().push(r);
    }
    groups
        .into_values()
        .map(|g| {
            let e: Vec<f64> = g.iter().map(|r| r.elasticity_e_met).collect();
            let s = crate::stats::summary(&e);
            ElasticityRow {
                material: g[0].material.clone(),
                w: g[0].w,
                parameter: g[0].parameter.clone(),
                runners: g.len() as i64,
                mean: s.mean,
                sd: s.sd,
                share_lower_lowers_e_met: g.iter().filter(|r| r.d_e_met > 0.0).count() as f64 / g.len() as f64,
            }
        })
        .collect()
}

/// Key of the sensitivity item of solve item `item` (key `solve_key`).
fn sensitivity_key(item: &str, solve_key: &str, basal: f64, step: f64) -> Result<String> {
    item_key("sensitivity", ITEM_VERSION, item, &sensitivity_description(solve_key, basal, step))
}

fn sensitivity_description(solve_key: &str, basal: f64, step: f64) -> serde_json::Value {
    serde_json::json!({ "solve_item": solve_key, "basal_w_per_kg": basal, "measure_step": step })
}

/// The sensitivity item of solve item `item` (key `solve_key`), built unless the store
/// holds it: the same code in the stage's process and in its workers.
fn sensitivity_item(
    store: &Store,
    inp: &SolveInputs,
    item: &str,
    solve_key: &str,
    basal: f64,
    step: f64,
) -> Result<Artifact> {
    let solve_item = store
        .lookup("solve", true, solve_key)?
        .with_context(|| format!("solve item {item} is missing or failed hash verification"))?;
    let description = sensitivity_description(solve_key, basal, step);
    let inputs = BTreeMap::from([("solve".to_string(), solve_key.to_string())]);
    let (a, _) = cached_item(store, "sensitivity", ITEM_VERSION, item, &description, inputs, |b| {
        let (rows, kkt) = item_rows(inp, &solve_item, basal, step).with_context(|| format!("item {item}"))?;
        b.write_table("derivatives", &Table::from_rows(&rows)?)?;
        b.write_json("kkt", &kkt)?;
        Ok(BTreeMap::from([("seconds".to_string(), serde_json::json!(kkt.seconds))]))
    })?;
    Ok(a)
}

/// Arguments of `midsole worker sensitivity`: build the sensitivity items of these
/// solve items.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct SensitivityWorkerArgs {
    #[command(flatten)]
    pub base: WorkerBase,
    /// A solve item, `ID=KEY`; repeated.
    #[arg(long = "item", required = true)]
    pub items: Vec<String>,
    /// `[metabolics] basal_w_per_kg` of the stage's run (E_met includes it).
    #[arg(long)]
    pub basal_w_per_kg: f64,
    /// `[sensitivity] measure_step` of the stage's run.
    #[arg(long)]
    pub measure_step: f64,
}

impl SensitivityWorkerArgs {
    fn to_args(&self) -> Vec<String> {
        let mut v = self.base.to_args("sensitivity");
        for i in &self.items {
            v.extend(["--item".into(), i.clone()]);
        }
        // Rust's Display of f64 round-trips exactly.
        v.extend(["--basal-w-per-kg".into(), self.basal_w_per_kg.to_string()]);
        v.extend(["--measure-step".into(), self.measure_step.to_string()]);
        v
    }
}

/// The worker jobs that build the `missing` items: about four per worker, so that the
/// items' unequal times (0.09–0.3 s at N = 100) even out, few enough that starting a
/// process (loading the study's inputs) stays small against them. MUMPS is not
/// thread-safe, so in one process the items' factorizations ran one at a time (a lock)
/// and the stage used 1.3 of 2 cores; in worker processes they run side by side.
fn worker_jobs(base: &WorkerBase, missing: &[&SolveRow], basal: f64, step: f64, workers: usize) -> Vec<Job> {
    if missing.is_empty() {
        return Vec::new();
    }
    let per_job = missing.len().div_ceil(4 * workers.max(1));
    missing
        .chunks(per_job)
        .map(|chunk| {
            let args = SensitivityWorkerArgs {
                base: base.clone(),
                items: chunk.iter().map(|s| format!("{}={}", s.item, s.item_key)).collect(),
                basal_w_per_kg: basal,
                measure_step: step,
            };
            Job {
                label: format!("sensitivity of {} items from {}", chunk.len(), chunk[0].item),
                args: args.to_args(),
                after: Vec::new(),
            }
        })
        .collect()
}

/// Run the worker jobs; the failed ones' messages (their items are then built, or fail
/// with their own error, in the stage's process).
fn build_in_workers(jobs: &[Job], workers: usize) -> Result<Vec<String>> {
    if jobs.is_empty() {
        return Ok(Vec::new());
    }
    let outcomes = run_jobs(jobs, workers, |_| {})?;
    Ok(outcomes.iter().filter(|o| !o.ok).map(|o| format!("{}: {}", o.label, o.message)).collect())
}

/// Entry point of `midsole worker sensitivity`. Every item is tried; the error names
/// the ones that failed.
pub fn worker(args: &SensitivityWorkerArgs) -> Result<()> {
    let (_, store, inp) = load_worker_inputs(&args.base)?;
    let mut failed = Vec::new();
    for spec in &args.items {
        let (item, key) = spec.split_once('=').ok_or_else(|| anyhow!("bad --item `{spec}` (ID=KEY)"))?;
        if let Err(e) = sensitivity_item(&store, &inp, item, key, args.basal_w_per_kg, args.measure_step) {
            failed.push(format!("{item}: {e:#}"));
        }
    }
    if !failed.is_empty() {
        bail!("no sensitivities for {} items:\n{}", failed.len(), failed.join("\n"));
    }
    Ok(())
}

/// Stage `sensitivity`.
pub struct SensitivityStage;

/// An item of the stage: its id, artifact and whether this run built it.
type DoneItem = (String, Artifact, bool);

/// Item version: bump when the derivatives of an unchanged solve item change.
// 4: path derivatives projected onto the variable bounds (NaN E_met derivatives at N = 100).
// 5: BiCGSTAB preconditioned by the shifted LBLᵀ where refinement stalls (W = 1).
// 6: K solved by MUMPS's LDLᵀ first (its inertia in kkt.json).
// 7: MUMPS's workspace retry works (at N = 50 every K had fallen back to the shifted LBLᵀ).
const ITEM_VERSION: &str = "7";

impl Stage<StudyConfig> for SensitivityStage {
    fn name(&self) -> &'static str {
        "sensitivity"
    }
    fn version(&self) -> &'static str {
        "1"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["fit_contact", "tracking", "cohort", "solve"]
    }
    fn key_extra(&self, config: &StudyConfig) -> Result<serde_json::Value> {
        // E_met includes the basal rate of [metabolics]; the item version keeps a
        // stage artifact from listing items of an older derivative code.
        Ok(serde_json::json!({ "basal_w_per_kg": config.metabolics.basal_w_per_kg, "item_version": ITEM_VERSION }))
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &StudyConfig) -> Result<()> {
        let inp = super::solve::inputs_from(ctx, config)?;
        let solve = ctx.input("solve")?.clone();
        let solves: Vec<SolveRow> = solve.table("solves")?.rows()?;
        let basal = config.metabolics.basal_w_per_kg;
        let step = config.sensitivity.measure_step;
        let store = ctx.store;
        let wanted: Vec<&SolveRow> =
            if config.sensitivity.enabled { solves.iter().filter(|s| s.success).collect() } else { Vec::new() };
        // The items this run builds, wherever they are built: counted as ran.
        let mut missing: Vec<&SolveRow> = Vec::new();
        for s in &wanted {
            let key = sensitivity_key(&s.item, &s.item_key, basal, step)?;
            if !matches!(store.check("sensitivity", true, &key), Health::Valid(_)) {
                missing.push(*s);
            }
        }
        let workers = worker_count(inp.cfg.workers)?;
        let base = WorkerBase::new(&ctx.study.file, store, &inp.input_keys);
        let jobs = worker_jobs(&base, &missing, basal, step, workers);
        let failed_jobs = build_in_workers(&jobs, workers)?;
        let built: BTreeSet<&str> = missing.iter().map(|s| s.item.as_str()).collect();
        // An item without sensitivities (K singular at its solution) is reported in the
        // notes and left out; the others are kept. What a worker could not build (its
        // error, or a worker that did not run) is built here, so its error is the item's.
        let outcomes: Vec<(String, Result<DoneItem>)> = {
            use rayon::prelude::*;
            wanted
                .par_iter()
                .map(|s| {
                    let item = sensitivity_item(store, &inp, &s.item, &s.item_key, basal, step);
                    (s.item.clone(), item.map(|a| (s.item.clone(), a, built.contains(s.item.as_str()))))
                })
                .collect()
        };
        let mut done = Vec::new();
        let mut failed = Vec::new();
        for (id, o) in outcomes {
            match o {
                Ok(d) => done.push(d),
                Err(e) => failed.push(format!("{id}: {e:#}")),
            }
        }
        for f in &failed {
            eprintln!("sensitivity: no sensitivities for {f}");
        }
        ctx.note("enabled", config.sensitivity.enabled);
        ctx.note("worker_jobs", jobs.len());
        ctx.note("failed_worker_jobs", &failed_jobs);
        let mut rows: Vec<DerivativeRow> = Vec::new();
        let (mut seconds, mut worst_residual) = (0.0, 0.0f64);
        for (id, a, built) in &done {
            ctx.record_item(id, &a.manifest.key);
            if *built {
                ctx.items_ran += 1;
            } else {
                ctx.items_reused += 1;
            }
            rows.extend(a.table("derivatives")?.rows::<DerivativeRow>()?);
            let kkt: KktRecord = a.json("kkt")?;
            seconds += kkt.seconds;
            worst_residual = worst_residual.max(kkt.kkt_residual);
        }
        ctx.out.write_table("sensitivities", &Table::from_rows(&rows)?)?;
        ctx.out.write_table("elasticities", &Table::from_rows(&elasticity_summary(&rows))?)?;
        let solve_seconds: f64 = solve.table("timings")?.f64("wall_s")?.iter().sum();
        ctx.note("items", done.len());
        ctx.note("failed_items", &failed);
        ctx.note("skipped_failed_solves", solves.iter().filter(|s| !s.success).count());
        ctx.note("seconds", seconds);
        ctx.note("solve_seconds", solve_seconds);
        ctx.note("share_of_solve_time", if solve_seconds > 0.0 { seconds / solve_seconds } else { 0.0 });
        ctx.note("worst_kkt_residual", worst_residual);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::table::assert_round_trip;

    fn row(material: Material, parameter: &str, d_e_met: f64) -> DerivativeRow {
        DerivativeRow {
            runner: "S001_M000".into(),
            subject: 1,
            model_index: 0,
            material,
            w: 100.0,
            parameter: parameter.into(),
            value: 27.5,
            d_objective: 0.01,
            d_objective_path: 0.01,
            d_e_met,
            d_e_mech: 0.1,
            d_e_mus: 0.001,
            d_energy_loss: -0.02,
            elasticity_e_met: 27.5 / 3.6 * d_e_met,
            item_key: "abc".into(),
        }
    }

    #[test]
    fn tables_round_trip() {
        assert_round_trip(&[row(Material::soft(), "rf_alpha1", 1e-3)]);
        // two runners, so that the SD is a number (NaN would not equal itself)
        let two = [row(Material::soft(), "rf_alpha1", 1e-3), row(Material::soft(), "rf_alpha1", 2e-3)];
        assert_round_trip(&elasticity_summary(&two));
    }

    #[test]
    fn summary_groups_by_material_and_parameter() {
        let rows = [
            row(Material::soft(), "rf_alpha1", 1e-3),
            row(Material::soft(), "rf_alpha1", -1e-3),
            row(Material::soft(), "rf_alpha1", 3e-3),
            row(Material::control(), "rf_alpha1", -2e-3),
            row(Material::soft(), "ff_beta", 2e-3),
        ];
        let s = elasticity_summary(&rows);
        assert_eq!(s.len(), 3);
        let soft_a1 = s.iter().find(|r| r.material == Material::soft() && r.parameter == "rf_alpha1").unwrap();
        assert_eq!(soft_a1.runners, 3);
        assert!((soft_a1.share_lower_lowers_e_met - 2.0 / 3.0).abs() < 1e-12);
        let mean = (27.5 / 3.6) * (1e-3 - 1e-3 + 3e-3) / 3.0;
        assert!((soft_a1.mean - mean).abs() < 1e-12);
        let control = s.iter().find(|r| r.material == Material::control()).unwrap();
        assert_eq!(control.share_lower_lowers_e_met, 0.0);
    }
}
