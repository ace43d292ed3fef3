//! Stage `design` (issue 14, steps 3–5): the energy-optimal midsole of a cohort.
//! The outer loop is [`crate::design::minimize`]; this file supplies its
//! objective (the cohort-mean E_met at `[design] weight`) from solve items in the
//! store, runs the solves in worker processes, and writes the history, the
//! optimum, its verification and the optimum as a catalogue entry.
//!
//! Items (all in the store under `design`): an *iterate* is one runner solved at
//! one design, warm-started from the runner's solution at the last accepted design
//! (the reference material's solve item at the start); its key is made of the
//! parameter values and that solution's key, so a killed run replays the same
//! sequence of designs from the store and resumes at the first missing solve. A
//! *gradient* item holds the IFT derivatives of an accepted iterate
//! (`stages::sensitivity`). The verification solves the optimum as a material
//! through the normal chain (`solve::solve_chain`), whose items are ordinary
//! solve items.

use super::StudyConfig;
use super::sensitivity::{DerivativeRow, differentiated_measures, measure_setting};
use super::solve::chain::{read_guess, write_solution_item};
use super::solve::inputs::{ChainId, SolveInputs};
use super::solve::item::read_solution;
use super::solve::record::{RecordContext, SolveRecord, SolveRow, item_failed};
use super::solve::worker::WorkerBase;
use super::solve::{ChainMode, solve_chain};
pub use crate::design::results::{DesignSummary, GradientRow, HistoryRow, OptimumRow, VerificationRow};
use crate::design::{
    DesignParameter, DesignProblem, DesignSpace, OptimizerOptions, OuterMethod, STATIC_LOAD_BW, Trial, minimize,
};
use crate::ingest::recording::Material;
use crate::materials::RegionParams;
use crate::model::parametric::{N_CONTACT_PARAMS, contact_pair, contact_vector};
use crate::ocp::collocation::ProblemSpec;
use crate::ocp::continuation::{ChainProblem, ChainStart, solve_item};
use crate::pipeline::progress::{self, Mode, Progress, Watched};
use crate::pipeline::stage::{cached_item, item_key};
use crate::pipeline::workers::{Job, run_jobs, worker_count};
use crate::pipeline::{Artifact, RunCtx, Stage, Store, Table};
use anyhow::{Context, Result, anyhow, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Item version: bump when an unchanged iterate or gradient item would change.
/// 2: gradients from the bound-projected path derivatives (`ocp::sensitivity::path_derivative`)
/// and the preconditioned KKT solve. 3: K solved by MUMPS's LDLᵀ first. 4: MUMPS's
/// workspace retry works (small problems had fallen back to the shifted LBLᵀ).
const ITEM_VERSION: &str = "4";

/// Relative step of the central differences that replace the IFT gradient of a
/// runner whose KKT matrix is singular at its solution (README, *Design
/// sensitivities*: at 1e-3 the re-solves stay in their basin).
pub const FD_STEP: f64 = 1e-3;

/// `[design]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DesignSection {
    /// Run the design optimisation (off by default: it re-solves the cohort many times).
    pub enabled: bool,
    /// Effort weight W of the design objective; one of `[solve] weights`.
    pub weight: f64,
    /// The parameters that move (the others keep the reference's values).
    pub parameters: Vec<DesignParameter>,
    /// Bounds as factors of the reference's values.
    pub lower: f64,
    pub upper: f64,
    /// Manufacturability: largest static deformation [mm] of either region under
    /// 2.5 body weights of the cohort's heaviest runner (`design::static_deformation`).
    pub max_static_deformation_mm: f64,
    pub max_iterations: usize,
    /// The outer loop's steps: `projected_bfgs` (default) or `projected_gradient`.
    pub method: OuterMethod,
    /// Start design and scale: one of `[solve] materials`.
    pub reference: Material,
    /// Name of the optimum as a material (its catalogue entry and verification chain).
    pub name: Material,
}

impl Default for DesignSection {
    fn default() -> Self {
        DesignSection {
            enabled: false,
            weight: 100.0,
            parameters: DesignParameter::ALL.to_vec(),
            lower: 0.5,
            upper: 2.0,
            max_static_deformation_mm: 20.0,
            max_iterations: 20,
            method: OuterMethod::default(),
            reference: Material::soft(),
            name: Material::new("design-optimum").expect("a material name"),
        }
    }
}

impl DesignSection {
    /// Ranges: W > 0; 0 < lower ≤ 1 ≤ upper; limit > 0; at least one parameter,
    /// none twice; at least one iteration.
    pub fn validate(&self) -> Result<(), super::Invalid> {
        use super::{Invalid, positive};
        positive("weight", self.weight)?;
        positive("lower", self.lower)?;
        positive("max_static_deformation_mm", self.max_static_deformation_mm)?;
        if !(self.lower <= 1.0) {
            return Err(Invalid::new("lower", format!("{} must be ≤ 1 (the reference is the start)", self.lower)));
        }
        if !(self.upper >= 1.0) || !self.upper.is_finite() {
            return Err(Invalid::new("upper", format!("{} must be finite and ≥ 1", self.upper)));
        }
        if self.parameters.is_empty() {
            return Err(Invalid::new("parameters", "names no parameter"));
        }
        let mut seen = self.parameters.clone();
        seen.sort();
        seen.dedup();
        if seen.len() != self.parameters.len() {
            return Err(Invalid::new("parameters", "names a parameter twice"));
        }
        if self.max_iterations == 0 {
            return Err(Invalid::new("max_iterations", "must be ≥ 1"));
        }
        Ok(())
    }
}

/// Arguments of `midsole worker design`: one runner solved at one design, either
/// as an iterate warm-started from `--from` or (`--verify`) as a material chain.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct DesignWorkerArgs {
    #[command(flatten)]
    pub base: WorkerBase,
    #[arg(long)]
    pub runner: String,
    /// The eight Eq. 1 values, comma-separated (shortest round-trip decimals).
    #[arg(long)]
    pub parameters: String,
    /// Key of the solution to start from (a solve or design item).
    #[arg(long)]
    pub from: Option<String>,
    /// Solve the design as a material through the normal chain instead.
    #[arg(long)]
    pub verify: bool,
}

impl DesignWorkerArgs {
    fn to_args(&self) -> Vec<String> {
        let mut v = self.base.to_args("design");
        v.extend(["--runner".into(), self.runner.clone(), "--parameters".into(), self.parameters.clone()]);
        if let Some(f) = &self.from {
            v.extend(["--from".into(), f.clone()]);
        }
        if self.verify {
            v.push("--verify".into());
        }
        v
    }
}

/// `--parameters` of a vector (Rust's `Display` of f64 round-trips exactly).
fn parameters_arg(p: &[f64]) -> String {
    p.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")
}

fn parse_parameters(s: &str) -> Result<[f64; N_CONTACT_PARAMS]> {
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse::<f64>()).collect::<Result<_, _>>()?;
    v.try_into().map_err(|v: Vec<f64>| anyhow!("--parameters has {} values, not {N_CONTACT_PARAMS}", v.len()))
}

/// Id and description (hence key) of the iterate of `runner` at `p` from `from_key`.
fn iterate_item(inp: &SolveInputs, w: f64, runner: &str, p: &[f64], from_key: &str) -> (String, serde_json::Value) {
    let description = serde_json::json!({
        "kind": "iterate",
        "from": from_key,
        "parameters": p,
        "w": w,
        "solver": inp.cfg.chain_solver_settings(),
    });
    (format!("{runner}/iterate"), description)
}

fn iterate_key(inp: &SolveInputs, w: f64, runner: &str, p: &[f64], from_key: &str) -> Result<String> {
    let (id, d) = iterate_item(inp, w, runner, p, from_key);
    item_key("design", ITEM_VERSION, &id, &d)
}

/// A solve or design item by key.
fn find_item(store: &Store, key: &str) -> Result<Artifact> {
    for stage in ["design", "solve"] {
        if let Some(a) = store.lookup(stage, true, key)? {
            return Ok(a);
        }
    }
    bail!("no solve or design item {key} in the store")
}

/// Solve (or reuse) the iterate of `runner` at `p`, warm-started from the item
/// `from_key` with the solve stage's warm-start policy (exact Hessian, one cold
/// retry, polish; `ocp::continuation::solve_item`). Recorded as material `name`.
pub fn solve_iterate(
    store: &Store,
    inp: &SolveInputs,
    section: &DesignSection,
    runner: &str,
    p: &[f64; N_CONTACT_PARAMS],
    from_key: &str,
) -> Result<Artifact> {
    let (id, description) = iterate_item(inp, section.weight, runner, p, from_key);
    let (a, _) = cached_item(store, "design", ITEM_VERSION, &id, &description, inp.input_keys.clone(), |b| {
        let from = find_item(store, from_key)?;
        let r = inp.runner(runner)?.clone();
        let contact = contact_pair(p);
        let model = inp.model_with_contact(&r, contact)?;
        let tracking = &inp.tracking(r.subject)?.data;
        let spec = ProblemSpec {
            n_intervals: inp.n_intervals,
            speed: inp.cfg.speed,
            effort_weight: 0.0,
            w_reg: inp.cfg.w_reg,
        };
        let problem = ChainProblem { dynamics: &model, tracking, spec };
        let start = ChainStart {
            guess: read_guess(&from)?,
            generic: false,
            description: from_key.to_string(),
            retry_from: None,
        };
        let o = solve_item(&problem, section.weight, &inp.cfg.continuation(), &start)?;
        let ctx = RecordContext { runner: &r, material: &section.name, w: section.weight, contact };
        write_solution_item(b, &model, &o, &SolveRecord::new(&o, &ctx))
    })?;
    Ok(a)
}

/// The optimum `p` solved as material `section.name` through the normal chain of
/// `runner` (generic solution, every W of `[solve] weights`, contact continuation
/// from the reference when the first solve fails); returns the item at W.
pub fn solve_verification(
    store: &Store,
    inp: &SolveInputs,
    section: &DesignSection,
    runner: &str,
    p: &[f64; N_CONTACT_PARAMS],
) -> Result<Artifact> {
    let inp_with = verification_inputs(inp, section, p);
    let chain = ChainId::first(runner, &section.name);
    let not_stored = |m: &Material, k: usize| -> Result<()> {
        bail!("item {k} of {runner}'s {} chain is not in the store", m.as_str())
    };
    let items = solve_chain(store, &inp_with, &chain, &ChainMode::Here, &not_stored)?;
    let k = weight_index(&inp_with, section.weight)?;
    items.into_iter().nth(k).ok_or_else(|| anyhow!("verification chain of {runner} has no item {k}"))
}

/// The inputs with the design as one more material.
fn verification_inputs(inp: &SolveInputs, section: &DesignSection, p: &[f64; N_CONTACT_PARAMS]) -> SolveInputs {
    let mut contact = inp.contact.clone();
    contact.insert(section.name.clone(), contact_pair(p));
    SolveInputs { contact, ..inp.clone() }
}

fn weight_index(inp: &SolveInputs, w: f64) -> Result<usize> {
    inp.cfg
        .weights
        .iter()
        .position(|v| *v == w)
        .ok_or_else(|| anyhow!("[design] weight = {w} is not one of [solve] weights {:?}", inp.cfg.weights))
}

/// Entry point of `midsole worker design`.
pub fn worker(args: &DesignWorkerArgs) -> Result<()> {
    let (config, store, inp) = super::solve::worker::load_worker_inputs(&args.base)?;
    let p = parse_parameters(&args.parameters)?;
    if args.verify {
        return solve_verification(&store, &inp, &config.design, &args.runner, &p).map(|_| ());
    }
    let from = args.from.as_deref().ok_or_else(|| anyhow!("worker design needs --from or --verify"))?;
    solve_iterate(&store, &inp, &config.design, &args.runner, &p, from).map(|_| ())
}

/// E_met of a solve or design item, as the metabolics stage computes it.
pub fn item_e_met(inp: &SolveInputs, basal_w_per_kg: f64, a: &Artifact) -> Result<f64> {
    let rec: SolveRecord = a.json("record")?;
    let model = inp.model_with_contact(inp.runner(&rec.runner)?, (rec.contact_rf, rec.contact_ff))?;
    let sol = read_solution(&a.table("solution")?)?;
    let s = measure_setting(&rec, basal_w_per_kg);
    Ok(differentiated_measures(&model, &sol, &s)?[0])
}

/// dE_met/dp (all eight parameters, per unit of p) of an item by the IFT
/// (`stages::sensitivity`), cached as a design item. A singular K is an error; it
/// is cached too (`failure.json`), so that a resumed run does not factorise it again.
fn ift_gradient(
    store: &Store,
    inp: &SolveInputs,
    basal: f64,
    step: f64,
    runner: &str,
    a: &Artifact,
) -> Result<[f64; N_CONTACT_PARAMS]> {
    let description = serde_json::json!({ "kind": "gradient", "item": a.manifest.key, "basal_w_per_kg": basal, "measure_step": step });
    let id = format!("{runner}/gradient");
    let inputs = BTreeMap::from([("item".to_string(), a.manifest.key.clone())]);
    let (g, _) = cached_item(store, "design", ITEM_VERSION, &id, &description, inputs, |b| {
        match super::sensitivity::item_rows(inp, a, basal, step) {
            Ok((rows, kkt)) => {
                b.write_table("derivatives", &Table::from_rows(&rows)?)?;
                b.write_json("kkt", &kkt)?;
            }
            Err(e) => b.write_json("failure", &format!("{e:#}"))?,
        }
        Ok(BTreeMap::new())
    })?;
    if g.manifest.outputs.iter().any(|o| o.file == "failure.json") {
        let message: String = g.json("failure")?;
        bail!("{message}");
    }
    let rows: Vec<DerivativeRow> = g.table("derivatives")?.rows()?;
    let d: Vec<f64> = rows.iter().map(|r| r.d_e_met).collect();
    d.try_into().map_err(|_| anyhow!("gradient item of {runner} has not {N_CONTACT_PARAMS} rows"))
}

/// The stage's [`DesignProblem`]: the cohort-mean E_met at W.
struct CohortObjective<'a> {
    store: &'a Store,
    study_file: &'a Path,
    inp: &'a SolveInputs,
    config: &'a StudyConfig,
    space: &'a DesignSpace,
    runners: Vec<String>,
    /// Per runner, the key of its solution at the last accepted design.
    accepted: Vec<String>,
    /// The items of the last evaluated design (x, per runner).
    last: Option<(Vec<f64>, Vec<Artifact>)>,
    workers: usize,
    /// Solves run in this process's workers (not found in the store); FD gradients.
    solves: usize,
    fd_gradients: usize,
    /// Per evaluation (in order): the solve items behind it and their solve time
    /// (from their records, so the same for a fresh and a resumed run); the
    /// difference solves of a gradient count with the evaluation of its design.
    evaluations: Vec<Evaluation>,
}

/// The solve items behind one evaluated design.
#[derive(Debug, Clone, Copy, Default)]
struct Evaluation {
    solves: usize,
    seconds: f64,
}

impl Evaluation {
    fn of(items: &[Artifact]) -> Result<Evaluation> {
        let mut e = Evaluation::default();
        for a in items {
            let rec: SolveRecord = a.json("record")?;
            e.solves += 1;
            e.seconds += rec.wall_s;
        }
        Ok(e)
    }
}

impl CohortObjective<'_> {
    fn worker_base(&self) -> WorkerBase {
        WorkerBase::new(self.study_file, self.store, &self.inp.input_keys)
    }

    /// The solve items of `wanted` (runner, design, start key), solving the missing
    /// ones in worker processes; `what` names them in the progress display.
    fn iterates(&mut self, what: &str, wanted: &[(String, [f64; N_CONTACT_PARAMS], String)]) -> Result<Vec<Artifact>> {
        let w = self.config.design.weight;
        let keys: Vec<String> =
            wanted.iter().map(|(r, p, f)| iterate_key(self.inp, w, r, p, f)).collect::<Result<_>>()?;
        let (mut jobs, mut watched) = (Vec::new(), Vec::new());
        for ((r, p, f), k) in wanted.iter().zip(&keys) {
            if self.store.lookup("design", true, k)?.is_none() {
                watched.push(Watched { label: format!("{r}/iterate"), dir: self.store.dir("design", true, k) });
                let args = DesignWorkerArgs {
                    base: self.worker_base(),
                    runner: r.clone(),
                    parameters: parameters_arg(p),
                    from: Some(f.clone()),
                    verify: false,
                };
                jobs.push(Job { label: format!("{r} design"), args: args.to_args(), after: Vec::new() });
            }
        }
        run_design_jobs(what, &jobs, watched, self.workers)?;
        self.solves += jobs.len();
        keys.iter()
            .map(|k| self.store.lookup("design", true, k)?.ok_or_else(|| anyhow!("design item {k} missing")))
            .collect()
    }

    fn mean_e_met(&self, items: &[Artifact]) -> Result<f64> {
        let mut sum = 0.0;
        for a in items {
            let rec: SolveRecord = a.json("record")?;
            if !rec.success {
                return Ok(f64::INFINITY);
            }
            sum += item_e_met(self.inp, self.config.metabolics.basal_w_per_kg, a)?;
        }
        Ok(sum / items.len() as f64)
    }
}

/// Run worker jobs, showing the progress of the `watched` items they write (as the
/// solve stage does: a bar on a terminal, lines in a log, nothing with `--quiet`);
/// an error names every failed job.
fn run_design_jobs(what: &str, jobs: &[Job], watched: Vec<Watched>, workers: usize) -> Result<()> {
    if jobs.is_empty() {
        return Ok(());
    }
    let progress = Progress::start(what, watched, item_failed, Mode::detect());
    let outcomes = run_jobs(jobs, workers, |o| {
        if !o.ok {
            progress.worker_failed(&o.label, &o.message);
        }
    });
    progress.finish();
    let outcomes = outcomes?;
    let failed: Vec<String> =
        outcomes.iter().filter(|o| !o.ok).map(|o| format!("{}: {}", o.label, o.message)).collect();
    if !failed.is_empty() {
        bail!("{} design workers failed (rerun to resume):\n{}", failed.len(), failed.join("\n"));
    }
    Ok(())
}

impl DesignProblem for CohortObjective<'_> {
    fn value(&mut self, x: &[f64]) -> Result<f64> {
        let p = self.space.parameters_of(x);
        let wanted: Vec<_> = self.runners.iter().zip(&self.accepted).map(|(r, f)| (r.clone(), p, f.clone())).collect();
        // The start design is the reference itself: its solutions are the solve items.
        let items = if x.iter().all(|v| *v == 1.0) && self.last.is_none() {
            self.accepted.iter().map(|k| find_item(self.store, k)).collect::<Result<Vec<_>>>()?
        } else {
            self.iterates(&format!("design evaluation {}", self.evaluations.len()), &wanted)?
        };
        let evaluation = Evaluation::of(&items)?;
        self.evaluations.push(evaluation);
        let f = self.mean_e_met(&items)?;
        if !progress::is_quiet() {
            eprintln!(
                "design: evaluation {}: mean E_met {f:.5} J/(kg m) over {} runners ({:.0} s of solve time)",
                self.evaluations.len() - 1,
                items.len(),
                evaluation.seconds
            );
        }
        self.last = Some((x.to_vec(), items));
        Ok(f)
    }

    fn accept(&mut self, x: &[f64]) -> Result<()> {
        let (lx, items) = self.last.as_ref().ok_or_else(|| anyhow!("accept before value"))?;
        anyhow::ensure!(lx == x, "accept of a design that was not evaluated last");
        self.accepted = items.iter().map(|a| a.manifest.key.clone()).collect();
        if !progress::is_quiet() {
            eprintln!("design: evaluation {} accepted", self.evaluations.len().saturating_sub(1));
        }
        Ok(())
    }

    fn gradient(&mut self, x: &[f64]) -> Result<Vec<f64>> {
        let (_, items) = self.last.clone().ok_or_else(|| anyhow!("gradient before value"))?;
        let basal = self.config.metabolics.basal_w_per_kg;
        let step = self.config.sensitivity.measure_step;
        let (store, inp) = (self.store, self.inp);
        let ift: Vec<Result<[f64; N_CONTACT_PARAMS]>> = {
            use rayon::prelude::*;
            self.runners.par_iter().zip(&items).map(|(r, a)| ift_gradient(store, inp, basal, step, r, a)).collect()
        };
        let n = self.runners.len() as f64;
        let mut g = vec![0.0; x.len()];
        let mut fd_runners = Vec::new();
        for (i, res) in ift.into_iter().enumerate() {
            match res {
                Ok(d) => {
                    // d/dx_k = p_ref,k d/dp_k (x = p / p_ref)
                    for (gk, par) in g.iter_mut().zip(&self.space.parameters) {
                        *gk += d[par.index()] * self.space.reference[par.index()] / n;
                    }
                }
                Err(e) => {
                    eprintln!("design: {}: no IFT gradient ({e:#}); central differences instead", self.runners[i]);
                    fd_runners.push(i);
                }
            }
        }
        if !fd_runners.is_empty() {
            self.fd_gradients += fd_runners.len();
            let mut wanted = Vec::new();
            for &i in &fd_runners {
                for k in 0..x.len() {
                    for s in [1.0, -1.0] {
                        let mut xs = x.to_vec();
                        xs[k] += s * FD_STEP * x[k];
                        let from = items[i].manifest.key.clone();
                        wanted.push((self.runners[i].clone(), self.space.parameters_of(&xs), from));
                    }
                }
            }
            let what = format!("design evaluation {} differences", self.evaluations.len().saturating_sub(1));
            let fd_items = self.iterates(&what, &wanted)?;
            let fd = Evaluation::of(&fd_items)?;
            if let Some(e) = self.evaluations.last_mut() {
                e.solves += fd.solves;
                e.seconds += fd.seconds;
            }
            let basal = self.config.metabolics.basal_w_per_kg;
            for (j, pair) in fd_items.chunks(2).enumerate() {
                let k = j % x.len();
                let (hi, lo) = (item_e_met(inp, basal, &pair[0])?, item_e_met(inp, basal, &pair[1])?);
                g[k] += (hi - lo) / (2.0 * FD_STEP * x[k]) / n;
            }
        }
        Ok(g)
    }
}

/// The design space of a study: reference values from the reference material,
/// bounds from the factors, the static load of the heaviest runner.
pub fn design_space(inp: &SolveInputs, section: &DesignSection) -> Result<DesignSpace> {
    let (rf, ff) = inp.contact(&section.reference)?;
    // The model's body weight (its segment masses times g), of the heaviest runner.
    let mut heaviest: f64 = 0.0;
    for r in &inp.runners {
        heaviest = heaviest.max(inp.model_with_contact(r, (rf, ff))?.body_weight());
    }
    let n = section.parameters.len();
    Ok(DesignSpace {
        parameters: section.parameters.clone(),
        reference: contact_vector(&rf, &ff),
        lower: vec![section.lower; n],
        upper: vec![section.upper; n],
        max_static_deformation_mm: section.max_static_deformation_mm,
        static_load_n: STATIC_LOAD_BW * heaviest,
    })
}

/// The catalogue entry of a design (`material.toml` of the stage's artifact).
pub fn catalogue_entry(p: &[f64; N_CONTACT_PARAMS], description: &str) -> Result<String> {
    let (rf, ff) = contact_pair(p);
    #[derive(Serialize)]
    struct Entry<'a> {
        description: &'a str,
        eq1: RegionParams,
    }
    let body = toml::to_string(&Entry { description, eq1: RegionParams { rf, ff } })?;
    Ok(format!("# Written by the design stage of midsole (issue 14): P Eq. 1 parameters of the optimum.\n{body}"))
}

/// Stage `design`.
pub struct DesignStage;

impl Stage<StudyConfig> for DesignStage {
    fn name(&self) -> &'static str {
        "design"
    }
    fn version(&self) -> &'static str {
        "2"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["fit_contact", "tracking", "cohort", "solve"]
    }
    fn key_extra(&self, config: &StudyConfig) -> Result<serde_json::Value> {
        // E_met includes the basal rate; the gradient uses the measure step; the item
        // version keeps the stage from reusing iterates of an older code.
        Ok(serde_json::json!({
            "basal_w_per_kg": config.metabolics.basal_w_per_kg,
            "measure_step": config.sensitivity.measure_step,
            "item_version": ITEM_VERSION,
        }))
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &StudyConfig) -> Result<()> {
        let section = &config.design;
        ctx.note("enabled", section.enabled);
        if !section.enabled {
            ctx.out.write_table("history", &Table::from_rows::<HistoryRow>(&[])?)?;
            ctx.out.write_table("gradients", &Table::from_rows::<GradientRow>(&[])?)?;
            ctx.out.write_table("optimum", &Table::from_rows::<OptimumRow>(&[])?)?;
            ctx.out.write_table("verification", &Table::from_rows::<VerificationRow>(&[])?)?;
            return Ok(());
        }
        let t0 = std::time::Instant::now();
        let inp = super::solve::inputs_from(ctx, config)?;
        weight_index(&inp, section.weight)?;
        let solves: Vec<SolveRow> = ctx.input("solve")?.table("solves")?.rows()?;
        let mut runners = Vec::new();
        let mut start_keys = Vec::new();
        for r in &inp.runners {
            let row = solves
                .iter()
                .find(|s| s.runner == r.runner && s.material == section.reference && s.w == section.weight)
                .with_context(|| {
                    format!("no solve of {} with {} at W = {}", r.runner, section.reference, section.weight)
                })?;
            if !row.success {
                bail!("the start solution {} failed; the design needs every runner's", row.item);
            }
            runners.push(r.runner.clone());
            start_keys.push(row.item_key.clone());
        }
        let space = design_space(&inp, section)?;
        let workers = worker_count(inp.cfg.workers)?;
        let mut problem = CohortObjective {
            store: ctx.store,
            study_file: &ctx.study.file,
            inp: &inp,
            config,
            space: &space,
            runners: runners.clone(),
            accepted: start_keys.clone(),
            last: None,
            workers,
            solves: 0,
            fd_gradients: 0,
            evaluations: Vec::new(),
        };
        let options = OptimizerOptions {
            method: section.method,
            max_iterations: section.max_iterations,
            ..OptimizerOptions::default()
        };
        let x0 = vec![1.0; space.parameters.len()];
        let opt = minimize(&mut problem, &space, &x0, &options)?;
        let (history, gradients) = history_rows(&space, &opt.history, &problem.evaluations);
        let p_opt = space.parameters_of(&opt.x);
        let final_items: Vec<String> = problem.accepted.clone();
        let (solved_now, fd_gradients) = (problem.solves, problem.fd_gradients);

        // Verification: the optimum as a material, one chain per runner in a worker.
        let mut jobs = Vec::new();
        for r in &runners {
            let args = DesignWorkerArgs {
                base: problem.worker_base(),
                runner: r.clone(),
                parameters: parameters_arg(&p_opt),
                from: None,
                verify: true,
            };
            jobs.push(Job { label: format!("{r} verification"), args: args.to_args(), after: Vec::new() });
        }
        let verify_inp = verification_inputs(&inp, section, &p_opt);
        let k = weight_index(&inp, section.weight)?;
        let pending = verify_pending(ctx.store, &verify_inp, &runners, &section.name, k)?;
        let jobs: Vec<Job> = jobs.into_iter().zip(&pending).filter(|(_, p)| **p).map(|(j, _)| j).collect();
        let mut watched = Vec::new();
        for (r, _) in runners.iter().zip(&pending).filter(|(_, p)| **p) {
            for it in verify_inp.chain_items(&ChainId::first(r, &section.name))? {
                if ctx.store.lookup("solve", true, &it.key)?.is_none() {
                    watched.push(Watched { dir: ctx.store.dir("solve", true, &it.key), label: it.id });
                }
            }
        }
        run_design_jobs("design verification", &jobs, watched, workers)?;
        let basal = config.metabolics.basal_w_per_kg;
        let mut verification = Vec::new();
        for ((r, key), start) in runners.iter().zip(&final_items).zip(&start_keys) {
            // The artifact lists its own items (the optimum's iterates); the verification's
            // are solve items, named in the verification table.
            if key != start {
                ctx.record_item(&format!("{r}/iterate"), key);
            }
            let predicted = item_e_met(&inp, basal, &find_item(ctx.store, key)?)?;
            let it = &verify_inp.chain_items(&ChainId::first(r, &section.name))?[k];
            let a = ctx.store.lookup("solve", true, &it.key)?.ok_or_else(|| anyhow!("{} missing", it.id))?;
            let rec: SolveRecord = a.json("record")?;
            let verified = item_e_met(&inp, basal, &a)?;
            verification.push(VerificationRow {
                runner: r.clone(),
                predicted_e_met: predicted,
                verified_e_met: verified,
                relative_gap: (verified - predicted) / predicted,
                success: rec.success,
                item_key: it.key.clone(),
            });
        }
        let mean = |f: fn(&VerificationRow) -> f64| verification.iter().map(f).sum::<f64>() / verification.len() as f64;
        let (pm, vm) = (mean(|v| v.predicted_e_met), mean(|v| v.verified_e_met));
        verification.push(VerificationRow {
            runner: "mean".into(),
            predicted_e_met: pm,
            verified_e_met: vm,
            relative_gap: (vm - pm) / pm,
            success: verification.iter().all(|v| v.success),
            item_key: String::new(),
        });

        let optimum: Vec<OptimumRow> = DesignParameter::ALL
            .iter()
            .map(|d| {
                let pos = space.parameters.iter().position(|q| q == d);
                let (reference, value) = (space.reference[d.index()], p_opt[d.index()]);
                OptimumRow {
                    parameter: d.name().to_string(),
                    designed: pos.is_some(),
                    reference,
                    optimum: value,
                    ratio: value / reference,
                    gradient: pos.map_or(f64::NAN, |i| opt.gradient[i] / reference),
                }
            })
            .collect();
        let summary = DesignSummary {
            method: section.method,
            stop: opt.stop,
            iterations: opt.iterations,
            start_e_met: opt.history[0].value,
            optimum_e_met: opt.value,
            verified_e_met: vm,
            solves: solved_now,
            fd_gradients,
            static_load_n: space.static_load_n,
            seconds: t0.elapsed().as_secs_f64(),
        };
        let description = format!(
            "Energy-optimal midsole of study `{}` at W = {} (design stage; from {}, {} iterations)",
            ctx.study.name, section.weight, section.reference, opt.iterations
        );
        ctx.out.write_bytes("material.toml", catalogue_entry(&p_opt, &description)?.as_bytes(), None)?;
        ctx.out.write_table("history", &Table::from_rows(&history)?)?;
        ctx.out.write_table("gradients", &Table::from_rows(&gradients)?)?;
        ctx.out.write_table("optimum", &Table::from_rows(&optimum)?)?;
        ctx.out.write_table("verification", &Table::from_rows(&verification)?)?;
        ctx.out.write_json("design", &summary)?;
        ctx.note("stop", opt.stop);
        ctx.note("iterations", opt.iterations);
        ctx.note("solves", solved_now);
        ctx.note("seconds", summary.seconds);
        ctx.items_ran += solved_now;
        Ok(())
    }
}

/// Whether each runner's verification item at W is still to be solved.
fn verify_pending(
    store: &Store,
    inp: &SolveInputs,
    runners: &[String],
    name: &Material,
    k: usize,
) -> Result<Vec<bool>> {
    runners
        .iter()
        .map(|r| {
            let it = &inp.chain_items(&ChainId::first(r, name))?[k];
            Ok(store.lookup("solve", true, &it.key)?.is_none())
        })
        .collect()
}

/// The history and gradients tables from the optimizer's trials and the solves of
/// each evaluation.
fn history_rows(
    space: &DesignSpace,
    trials: &[Trial],
    evaluations: &[Evaluation],
) -> (Vec<HistoryRow>, Vec<GradientRow>) {
    let mut solves = evaluations.iter();
    let (mut rows, mut gradients) = (Vec::new(), Vec::new());
    for (e, t) in trials.iter().enumerate() {
        // Trials rejected before evaluation (not admissible) solved nothing.
        let n = if t.value.is_nan() { Evaluation::default() } else { solves.next().copied().unwrap_or_default() };
        let p = space.parameters_of(&t.x);
        rows.push(HistoryRow {
            evaluation: e as i64,
            iteration: t.iteration as i64,
            rf_alpha1: p[0],
            rf_alpha2: p[1],
            rf_alpha3: p[2],
            rf_beta: p[3],
            ff_alpha1: p[4],
            ff_alpha2: p[5],
            ff_alpha3: p[6],
            ff_beta: p[7],
            mean_e_met: t.value,
            projected_gradient: t.projected_gradient,
            solves: n.solves as i64,
            seconds: n.seconds,
            accepted: t.accepted,
            static_deformation_mm: space.static_deformation_mm(&t.x),
        });
        for ((d, x), g) in space.parameters.iter().zip(&t.x).zip(&t.gradient) {
            gradients.push(GradientRow {
                evaluation: e as i64,
                iteration: t.iteration as i64,
                parameter: *d,
                x: *x,
                gradient: *g,
            });
        }
    }
    (rows, gradients)
}

/// `midsole design export`: the optimum of a study's design stage as catalogue
/// entry `name` in `catalogue` (the study's catalogue when `None`). Returns the file.
pub fn export(design_artifact: &Artifact, catalogue: &Path, name: &Material) -> Result<PathBuf> {
    let text = String::from_utf8(design_artifact.bytes("material.toml")?)?;
    let file = catalogue.join(format!("{}.toml", name.as_str()));
    if file.exists() {
        bail!("{} exists already; choose another --name", file.display());
    }
    std::fs::write(&file, text).with_context(|| format!("writing {}", file.display()))?;
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::table::assert_round_trip;

    #[test]
    fn tables_round_trip() {
        assert_round_trip(&[HistoryRow {
            evaluation: 3,
            iteration: 1,
            rf_alpha1: 27.0,
            rf_alpha2: 2.8,
            rf_alpha3: 0.14,
            rf_beta: 0.03,
            ff_alpha1: 111.5,
            ff_alpha2: -6.63,
            ff_alpha3: 1.67,
            ff_beta: 0.15,
            mean_e_met: 3.6,
            projected_gradient: 0.01,
            solves: 2,
            seconds: 1.5,
            accepted: true,
            static_deformation_mm: 12.0,
        }]);
        assert_round_trip(&[GradientRow {
            evaluation: 3,
            iteration: 1,
            parameter: DesignParameter::FfBeta,
            x: 1.1,
            gradient: -0.2,
        }]);
        assert_round_trip(&[OptimumRow {
            parameter: "rf_alpha1".into(),
            designed: true,
            reference: 27.48,
            optimum: 20.0,
            ratio: 0.73,
            gradient: 1e-3,
        }]);
    }

    #[test]
    fn parameters_round_trip_through_the_command_line() {
        let p = [27.48, 2.8, 0.14, 0.03, 111.5, -6.63, 1.67, 0.1 + 0.2];
        assert_eq!(parse_parameters(&parameters_arg(&p)).unwrap(), p);
        assert!(parse_parameters("1,2,3").is_err());
    }

    #[test]
    fn the_section_is_validated() {
        assert!(DesignSection::default().validate().is_ok());
        for bad in [
            DesignSection { lower: 1.5, ..DesignSection::default() },
            DesignSection { upper: 0.5, ..DesignSection::default() },
            DesignSection { parameters: vec![], ..DesignSection::default() },
            DesignSection {
                parameters: vec![DesignParameter::RfBeta, DesignParameter::RfBeta],
                ..DesignSection::default()
            },
            DesignSection { weight: 0.0, ..DesignSection::default() },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        let s: DesignSection = toml::from_str("enabled = true\nparameters = [\"rf_alpha1\", \"rf_beta\"]").unwrap();
        assert_eq!(s.parameters, vec![DesignParameter::RfAlpha1, DesignParameter::RfBeta]);
        assert!(toml::from_str::<DesignSection>("parameters = [\"alpha1\"]").is_err());
        assert_eq!(DesignSection::default().method, OuterMethod::ProjectedBfgs);
        let s: DesignSection = toml::from_str("method = \"projected_gradient\"").unwrap();
        assert_eq!(s.method, OuterMethod::ProjectedGradient);
        assert!(toml::from_str::<DesignSection>("method = \"bfgs\"").is_err());
    }

    #[test]
    fn the_catalogue_entry_reads_back_as_a_material() {
        let dir = std::env::temp_dir().join(format!("midsole-design-entry-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = [20.0, 2.8, 0.14, 0.05, 111.5, -6.63, 1.67, 0.15];
        let file = dir.join("opt.toml");
        std::fs::write(&file, catalogue_entry(&p, "a \"test\" design").unwrap()).unwrap();
        let e = crate::materials::MaterialEntry::load(&file).unwrap();
        assert_eq!(e.eq1.unwrap().pair(), contact_pair(&p));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
