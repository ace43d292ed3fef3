//! Stage `solve`: one optimal control problem (P Eq. 6, MODEL.md 8) per
//! runner × material × W, each cached as its own item artifact.
//!
//! Initial guesses (MODEL.md 8.9 proposal, no external solution file): per
//! tracked subject, a standing solution of the subject's default model, then a
//! running guess from it and the tracking data, solved once at the first W
//! (the "generic" solution, item `guess/S00k`). Every chain (runner, material)
//! starts its first W from that generic solution — SOFT and CONTROL of a runner
//! start from the same point, so the material is the only difference — and
//! each further W is warm-started from the previous one (primal and dual
//! values, which are stored with every item so that a resumed chain continues
//! exactly as an uninterrupted one would).
//!
//! Item keys chain: the key of (runner, material, W_k) includes the key of
//! W_{k−1} (or of the generic guess), so all keys are known before solving, a
//! change early in a chain re-solves what follows, and adding a W at the end
//! solves only the new problem.
//!
//! Concurrency: chains run in worker processes (`midsole worker solve …`),
//! because MUMPS is not thread-safe (coin-or/Ipopt#733).

use super::runners::{RunnerRow, muscles_by_runner, runners};
pub mod item;

pub use item::outputs_table;

use super::solution::{Solution, SolveRecord, solution_table};
use crate::contact::Eq1Params;
use crate::ingest::fukuchi::TRACKING_VARIABLES;
use crate::model::{Model, ModelDefaults, MuscleParams};
use crate::ocp::collocation::{ProblemSpec, gait_bounds};
use crate::ocp::guess::{RunningGuessOptions, StandingHooks, StandingOptions, running_guess, solve_standing};
use crate::ocp::layout::Trajectory;
use crate::ocp::solver::{HessianMode, Multipliers, SolverOptions};
use crate::ocp::tracking::{TrackedSignal, TrackingData, gait_signal_kind};
use crate::ocp::{InitialGuess, RunningSolution, check_solution, polish_options, solve_running, warm_start_options};
use crate::pipeline::stage::{cached_item, item_key};
use crate::pipeline::workers::{Job, default_workers, run_jobs};
use crate::pipeline::{Artifact, Builder, RunCtx, Stage, Store, Table};
use anyhow::{Context, Result, anyhow, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Code version of the solve items (one solved problem): bump when a solution
/// for the same description would change. Bumping it re-solves everything.
pub const VERSION: &str = "6";
/// Version of the stage artifact (the solves and timings tables).
pub const STAGE_VERSION: &str = "6";

/// Iteration budget of the retry of a valid but flagged solution.
const FLAG_RETRY_MAX_ITER: i32 = 1000;

/// `[solve]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolveSection {
    #[serde(default = "default_materials")]
    pub materials: Vec<String>,
    /// Effort weights W, solved in this order (continuation).
    #[serde(default = "default_weights")]
    pub weights: Vec<f64>,
    /// Prescribed speed v [m/s].
    #[serde(default = "default_speed")]
    pub speed: f64,
    /// Regularisation weight w_reg (MODEL.md 8.3).
    #[serde(default = "default_wreg")]
    pub w_reg: f64,
    /// Contact parameters: "paper" (P Tab. 2) or "fitted" (the fit_contact stage).
    #[serde(default = "default_contact")]
    pub contact: String,
    /// IPOPT tolerance (MODEL.md 8.10: running example 5e-4).
    #[serde(default = "default_tol")]
    pub tol: f64,
    #[serde(default = "default_max_iter")]
    pub max_iter: i32,
    /// Duration T of the running guess [s].
    #[serde(default = "default_guess_t")]
    pub guess_duration: f64,
    /// Hessian of the warm-started continuation steps (W_k from the solution at
    /// W_{k−1} of the same runner): "exact" (3× fewer iterations, measured) or
    /// "limited-memory".
    #[serde(default = "default_hessian")]
    pub hessian: String,
    /// Iteration limit of the exact-Hessian warm starts. They converge in 30–150
    /// iterations when they work (measured); one that does not is stopped early and
    /// retried cold with L-BFGS instead of running to `max_iter`.
    #[serde(default = "default_warm_max_iter")]
    pub warm_max_iter: i32,
    /// Hessian of the first solve of a chain, which starts from the subject's generic
    /// solution (another runner: default muscle parameters, `guess_material`).
    /// Default "limited-memory": measured on S001-M02 SOFT W = 1, the exact Hessian from
    /// that start ran > 15 min (≈ 1 s per iteration once far from the start, without
    /// converging) while limited-memory converged in 439 iterations / 25 s; on chains
    /// where both converge the exact start saves only a few seconds.
    #[serde(default = "default_start_hessian")]
    pub start_hessian: String,
    /// Polish every solution with a short exact-Hessian solve at tol 1e-10 (MODEL.md 8.9–8.10).
    #[serde(default = "yes")]
    pub polish: bool,
    /// Material of the per-subject generic guess solution.
    #[serde(default = "default_guess_material")]
    pub guess_material: String,
    /// Worker processes (execution only, not part of any key; 0 = number of cores).
    #[serde(default)]
    pub workers: usize,
}

fn default_materials() -> Vec<String> {
    vec!["soft".into(), "control".into()]
}
fn default_weights() -> Vec<f64> {
    vec![1.0, 10.0, 100.0, 1000.0]
}
fn default_speed() -> f64 {
    3.5
}
fn default_wreg() -> f64 {
    1e-4
}
fn default_contact() -> String {
    "paper".into()
}
fn default_tol() -> f64 {
    5e-4
}
fn default_max_iter() -> i32 {
    5000
}
fn default_guess_t() -> f64 {
    0.33
}
fn default_warm_max_iter() -> i32 {
    300
}
fn default_hessian() -> String {
    "exact".into()
}
fn yes() -> bool {
    true
}
fn default_start_hessian() -> String {
    "limited-memory".into()
}
fn default_guess_material() -> String {
    "soft".into()
}

impl Default for SolveSection {
    fn default() -> Self {
        SolveSection {
            materials: default_materials(),
            weights: default_weights(),
            speed: default_speed(),
            w_reg: default_wreg(),
            contact: default_contact(),
            tol: default_tol(),
            max_iter: default_max_iter(),
            guess_duration: default_guess_t(),
            guess_material: default_guess_material(),
            hessian: default_hessian(),
            warm_max_iter: default_warm_max_iter(),
            start_hessian: default_start_hessian(),
            polish: true,
            workers: 0,
        }
    }
}

impl SolveSection {
    /// IPOPT options of the running solves.
    pub fn solver(&self) -> SolverOptions {
        SolverOptions { tol: self.tol, max_iter: self.max_iter, ..SolverOptions::default() }
    }
    /// Options of the warm-started continuation steps.
    pub fn warm_solver(&self) -> Result<SolverOptions> {
        self.warm_with(&self.hessian, "hessian")
    }
    /// Options of a chain's first solve (from the subject's generic solution).
    pub fn start_solver(&self) -> Result<SolverOptions> {
        self.warm_with(&self.start_hessian, "start_hessian")
    }
    fn warm_with(&self, name: &str, key: &str) -> Result<SolverOptions> {
        let hessian = match name {
            "exact" => HessianMode::Exact,
            "limited-memory" => HessianMode::LimitedMemory,
            o => bail!("[solve] {key} = `{o}` (expected \"exact\" or \"limited-memory\")"),
        };
        // An exact-Hessian warm start converges in tens of iterations when it works;
        // one that does not is cut short and retried cold with limited-memory.
        let max_iter =
            if hessian == HessianMode::Exact { self.warm_max_iter.min(self.max_iter) } else { self.max_iter };
        Ok(warm_start_options(&SolverOptions { hessian, max_iter, ..self.solver() }))
    }
    /// What of this section enters the generic guess's key (and, through it, every item's).
    fn guess_key_part(&self) -> serde_json::Value {
        serde_json::json!({
            "speed": self.speed, "w_reg": self.w_reg, "tol": self.tol, "max_iter": self.max_iter,
            "guess_duration": self.guess_duration, "guess_material": self.guess_material,
        })
    }
    /// What else enters the keys of chain items (`workers` never does).
    fn chain_key_part(&self) -> serde_json::Value {
        serde_json::json!({
            "hessian": self.hessian, "start_hessian": self.start_hessian,
            "warm_max_iter": self.warm_max_iter, "polish": self.polish,
        })
    }
}

/// The OCP's tracking data from prepared rows (variable, node, mean, variance),
/// signals in [`TRACKING_VARIABLES`] order, nodes ascending.
pub fn tracking_data<'a>(rows: impl Iterator<Item = (&'a str, usize, f64, f64)>) -> Result<TrackingData> {
    let mut vars: BTreeMap<&str, Vec<(usize, f64, f64)>> = BTreeMap::new();
    for (v, n, m, s2) in rows {
        vars.entry(v).or_default().push((n, m, s2));
    }
    let mut signals = Vec::new();
    for name in TRACKING_VARIABLES {
        let mut rows = vars.remove(name).ok_or_else(|| anyhow!("no tracked `{name}`"))?;
        rows.sort_by_key(|r| r.0);
        anyhow::ensure!(rows.iter().enumerate().all(|(i, r)| r.0 == i), "`{name}`: nodes are not 0..N-1");
        let kind = gait_signal_kind(name).ok_or_else(|| anyhow!("unknown tracked signal `{name}`"))?;
        signals.push(TrackedSignal {
            name: name.to_string(),
            kind,
            mean: rows.iter().map(|r| r.1).collect(),
            var: rows.iter().map(|r| r.2).collect(),
        });
    }
    Ok(TrackingData { signals })
}

/// Everything a worker needs, loaded from the input artifacts.
pub struct SolveInputs {
    pub cfg: SolveSection,
    pub runners: Vec<RunnerRow>,
    pub muscles: BTreeMap<String, Vec<MuscleParams>>,
    /// Per subject: tracking data in the OCP's form, and its content hash.
    pub tracking: BTreeMap<i64, (TrackingData, String)>,
    /// Per material: (RF, FF) Eq. 1 parameters.
    pub contact: BTreeMap<String, (Eq1Params, Eq1Params)>,
    pub n_intervals: usize,
    /// Input artifact keys (recorded in item manifests).
    pub input_keys: BTreeMap<String, String>,
}

fn model_file_hash() -> String {
    crate::pipeline::hash::sha256_hex(include_str!("../../data/model/gait2d_paper.toml").as_bytes())
}

impl SolveInputs {
    pub fn load(cfg: SolveSection, cohort: &Artifact, tracking: &Artifact, fit: Option<&Artifact>) -> Result<Self> {
        let runners = runners(cohort)?;
        let muscles = muscles_by_runner(cohort)?;
        let t = tracking.table("tracking")?;
        let (subj, var, node, mean, vv) =
            (t.i64("subject")?, t.str("variable")?, t.i64("node")?, t.f64("mean")?, t.f64("var")?);
        let mut by: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
        for i in 0..t.n_rows() {
            by.entry(subj[i]).or_default().push(i);
        }
        let mut tr = BTreeMap::new();
        let mut n_intervals = 0;
        for (s, rows) in by {
            let data = tracking_data(rows.iter().map(|&i| (var[i].as_str(), node[i] as usize, mean[i], vv[i])))
                .with_context(|| format!("tracking data of subject {s}"))?;
            n_intervals = data.signals[0].mean.len();
            let hash = crate::pipeline::hash::content_key(
                &data.signals.iter().map(|s| (&s.name, &s.mean, &s.var)).collect::<Vec<_>>(),
            )?;
            tr.insert(s, (data, hash));
        }
        let mut contact = BTreeMap::new();
        for m in &cfg.materials {
            let pair = match (cfg.contact.as_str(), m.as_str(), fit) {
                ("paper", "soft", _) => (Eq1Params::PAPER_SOFT_RF, Eq1Params::PAPER_SOFT_FF),
                ("paper", "control", _) => (Eq1Params::PAPER_CONTROL_RF, Eq1Params::PAPER_CONTROL_FF),
                ("paper", o, _) => bail!("material `{o}` has no P Tab. 2 parameters (use contact = \"fitted\")"),
                ("fitted", _, Some(f)) => super::contact::fitted_parameters(f, m)?,
                ("fitted", _, None) => bail!("contact = \"fitted\" needs the fit_contact stage"),
                (o, _, _) => bail!("[solve] contact = `{o}` (expected \"paper\" or \"fitted\")"),
            };
            contact.insert(m.clone(), pair);
        }
        let mut input_keys = BTreeMap::from([
            ("cohort".to_string(), cohort.manifest.key.clone()),
            ("tracking".to_string(), tracking.manifest.key.clone()),
        ]);
        if let Some(f) = fit {
            input_keys.insert("fit_contact".into(), f.manifest.key.clone());
        }
        Ok(SolveInputs { cfg, runners, muscles, tracking: tr, contact, n_intervals, input_keys })
    }

    fn runner(&self, id: &str) -> Result<&RunnerRow> {
        self.runners.iter().find(|r| r.runner == id).ok_or_else(|| anyhow!("runner `{id}` is not in the cohort"))
    }

    fn model(&self, r: &RunnerRow, material: &str) -> Result<Model> {
        let (rf, ff) = self.contact.get(material).ok_or_else(|| anyhow!("material `{material}` not configured"))?;
        let muscles = self.muscles.get(&r.runner).ok_or_else(|| anyhow!("no muscles for {}", r.runner))?.clone();
        Ok(Model::new(ModelDefaults::builtin().instantiate(r.height_m, r.mass_kg, muscles, *rf, *ff)))
    }

    fn runner_desc(&self, r: &RunnerRow, material: &str) -> serde_json::Value {
        serde_json::json!({
            "runner": r, "muscles": self.muscles.get(&r.runner), "material": material,
            "contact": self.contact.get(material), "tracking": self.tracking.get(&r.subject).map(|t| &t.1),
            "n_intervals": self.n_intervals, "model_file": model_file_hash(), "solve": self.cfg.guess_key_part(),
        })
    }

    /// The default runner (model index 0) of a subject.
    fn default_runner(&self, subject: i64) -> Result<&RunnerRow> {
        self.runners
            .iter()
            .find(|r| r.subject == subject && r.model_index == 0)
            .ok_or_else(|| anyhow!("subject {subject} has no default model in the cohort"))
    }

    /// Item id and description of a subject's generic guess.
    pub fn guess_item(&self, subject: i64) -> Result<(String, serde_json::Value)> {
        let r = self.default_runner(subject)?;
        let w0 = *self.cfg.weights.first().ok_or_else(|| anyhow!("[solve] weights is empty"))?;
        Ok((
            format!("guess/S{subject:03}"),
            serde_json::json!({"kind": "guess", "w": w0, "base": self.runner_desc(r, &self.cfg.guess_material)}),
        ))
    }

    /// The chains (runner, material) in deterministic order.
    pub fn chains(&self) -> Vec<(String, String)> {
        let mut v = Vec::new();
        for r in &self.runners {
            for m in &self.cfg.materials {
                v.push((r.runner.clone(), m.clone()));
            }
        }
        v
    }

    /// Item ids, descriptions and keys of one chain, in W order.
    pub fn chain_items(&self, runner: &str, material: &str) -> Result<Vec<(String, serde_json::Value, String)>> {
        let r = self.runner(runner)?;
        let (gid, gdesc) = self.guess_item(r.subject)?;
        let mut prev = item_key("solve", VERSION, &gid, &gdesc)?;
        let mut out = Vec::new();
        for &w in &self.cfg.weights {
            let id = format!("{runner}/{material}/W{w}");
            let desc = serde_json::json!({"kind": "solve", "w": w, "start": prev, "base": self.runner_desc(r, material),
                    "chain_solver": self.cfg.chain_key_part()});
            let key = item_key("solve", VERSION, &id, &desc)?;
            prev = key.clone();
            out.push((id, desc, key));
        }
        Ok(out)
    }
}

fn trajectory_table(tr: &Trajectory) -> Solution {
    Solution {
        duration: tr.duration,
        x: tr.x.iter().map(|x| std::array::from_fn(|k| x[k])).collect(),
        u: tr.u.iter().map(|u| std::array::from_fn(|k| u[k])).collect(),
    }
}

fn write_multipliers(b: &mut Builder, m: &Multipliers) -> Result<()> {
    b.write_table("multipliers_g", &Table::new().with("lambda", m.lambda.clone()))?;
    b.write_table("multipliers_x", &Table::new().with("z_l", m.z_l.clone()).with("z_u", m.z_u.clone()))
}

/// Read the warm start (trajectory and multipliers) stored in an item.
fn read_guess(a: &Artifact) -> Result<InitialGuess> {
    let sol = super::solution::read_solution(&a.table("solution")?)?;
    let trajectory = Trajectory {
        x: sol.x.iter().map(|x| x.to_vec()).collect(),
        u: sol.u.iter().map(|u| u.to_vec()).collect(),
        duration: sol.duration,
    };
    let g = a.table("multipliers_g")?;
    let x = a.table("multipliers_x")?;
    let multipliers =
        Multipliers { lambda: g.f64("lambda")?.to_vec(), z_l: x.f64("z_l")?.to_vec(), z_u: x.f64("z_u")?.to_vec() };
    Ok(InitialGuess { trajectory, multipliers: Some(multipliers) })
}

fn record_for(
    sol: &RunningSolution,
    runner: &RunnerRow,
    material: &str,
    w: f64,
    contact: (Eq1Params, Eq1Params),
    attempts: usize,
    started_from: &str,
) -> SolveRecord {
    let chk = check_solution(sol, &gait_bounds());
    let t = &sol.terms;
    SolveRecord {
        runner: runner.runner.clone(),
        subject: runner.subject,
        model_index: runner.model_index,
        material: material.to_string(),
        w,
        n_intervals: sol.spec.n_intervals,
        status: sol.report.status_str().to_string(),
        success: chk.passed(),
        iterations: sol.report.iterations,
        wall_s: sol.report.wall_time,
        cpu_s: sol.report.cpu_time,
        objective: t.total(),
        effort_term: t.weighted_effort(),
        effort: t.effort,
        tracking_term: t.tracking,
        reg_term: t.weighted_reg(),
        constraint_violation: sol.report.constraint_violation,
        periodicity_residual: sol.periodicity_residual,
        duration: sol.trajectory.duration,
        speed: sol.spec.speed,
        duty_factor: chk.duty_factor,
        flight_nodes: chk.flight_nodes,
        peak_grf_y_bw: chk.peak_grf_y,
        check_issues: chk.issues.clone(),
        check_flags: chk.flags.clone(),
        attempts,
        polish_iterations: 0,
        polish_status: String::new(),
        started_from: started_from.to_string(),
        height: runner.height_m,
        body_mass: runner.mass_kg,
        contact_rf: contact.0,
        contact_ff: contact.1,
    }
}

fn write_solution_item(
    b: &mut Builder,
    model: &Model,
    sol: &RunningSolution,
    rec: &SolveRecord,
) -> Result<BTreeMap<String, serde_json::Value>> {
    let s = trajectory_table(&sol.trajectory);
    b.write_table("solution", &solution_table(&s))?;
    b.write_table("outputs", &outputs_table(model, &s, sol.spec.speed))?;
    write_multipliers(b, &sol.report.multipliers)?;
    b.write_json("record", rec)?;
    Ok(BTreeMap::from([
        ("status".to_string(), serde_json::json!(rec.status)),
        ("success".to_string(), serde_json::json!(rec.success)),
        ("iterations".to_string(), serde_json::json!(rec.iterations)),
        ("objective".to_string(), serde_json::json!(rec.objective)),
    ]))
}

/// Whether the retry `b` replaces the first attempt `a`: a valid solution beats an
/// invalid one, an unflagged one a flagged one; otherwise the lower objective wins.
fn prefer_retry(a: &SolveRecord, b: &SolveRecord) -> bool {
    let rank = |r: &SolveRecord| (u8::from(r.success) << 1) | u8::from(r.check_flags.is_empty());
    match rank(b).cmp(&rank(a)) {
        std::cmp::Ordering::Greater => true,
        std::cmp::Ordering::Less => false,
        std::cmp::Ordering::Equal => b.objective < a.objective,
    }
}

/// Solve (or reuse) the generic guess of a subject. Returns the artifact.
pub fn ensure_guess(store: &Store, inp: &SolveInputs, subject: i64) -> Result<Artifact> {
    let (id, desc) = inp.guess_item(subject)?;
    let r = inp.default_runner(subject)?.clone();
    let material = inp.cfg.guess_material.clone();
    let (a, _) = cached_item(store, "solve", VERSION, &id, &desc, inp.input_keys.clone(), |b| {
        let model = inp.model(&r, &material)?;
        let low = |x: &[f64]| model.lowest_contact_height(x);
        let flat = |x: &[f64], u: &[f64]| model.is_flat_footed(x, u);
        let hooks = StandingHooks { lowest_contact: Some(&low), accept: Some(&flat) };
        let standing = solve_standing(&model, &StandingOptions::default(), &hooks)?;
        let tracking = &inp.tracking.get(&subject).ok_or_else(|| anyhow!("no tracking for subject {subject}"))?.0;
        let spec = ProblemSpec {
            n_intervals: inp.n_intervals,
            speed: inp.cfg.speed,
            effort_weight: inp.cfg.weights[0],
            w_reg: inp.cfg.w_reg,
        };
        let g = running_guess(
            &model,
            &standing.x,
            &standing.u,
            tracking,
            &spec,
            &RunningGuessOptions { duration: inp.cfg.guess_duration, ..RunningGuessOptions::default() },
        );
        let sol = solve_running(&model, tracking, &spec, &inp.cfg.solver(), &InitialGuess::cold(g))?;
        let contact = inp.contact[&material];
        let rec = record_for(&sol, &r, &material, spec.effort_weight, contact, 1, "standing + tracked angles");
        let mut notes = write_solution_item(b, &model, &sol, &rec)?;
        notes.insert("standing_status".into(), serde_json::json!(standing.report.status_str()));
        notes.insert("standing_flat_footed".into(), serde_json::json!(standing.accepted));
        notes.insert("standing_objective".into(), serde_json::json!(standing.report.objective));
        Ok(notes)
    })?;
    Ok(a)
}

/// Exact-Hessian polish of an accepted solution (MODEL.md 8.10). The polished
/// solution replaces the original only if it passes the same checks; the record
/// keeps the main solve's status and iterations and notes the polish.
fn polish(
    model: &Model,
    tracking: &TrackingData,
    spec: &ProblemSpec,
    base: &SolverOptions,
    sol: RunningSolution,
    rec: &mut SolveRecord,
) -> Result<RunningSolution> {
    let p = solve_running(model, tracking, spec, &polish_options(base), &sol.as_guess())?;
    let chk = check_solution(&p, &gait_bounds());
    rec.polish_iterations = p.report.iterations;
    rec.polish_status = p.report.status_str().to_string();
    if chk.passed() {
        let t = &p.terms;
        rec.objective = t.total();
        rec.effort_term = t.weighted_effort();
        rec.effort = t.effort;
        rec.tracking_term = t.tracking;
        rec.reg_term = t.weighted_reg();
        rec.constraint_violation = p.report.constraint_violation;
        rec.periodicity_residual = p.periodicity_residual;
        rec.duration = p.trajectory.duration;
        rec.duty_factor = chk.duty_factor;
        rec.flight_nodes = chk.flight_nodes;
        rec.peak_grf_y_bw = chk.peak_grf_y;
        rec.check_flags = chk.flags;
        rec.wall_s += p.report.wall_time;
        rec.cpu_s += p.report.cpu_time;
        Ok(p)
    } else {
        rec.check_issues.push(format!("polish rejected: {} {:?}", p.report.status_str(), chk.issues));
        Ok(sol)
    }
}

/// Solve (or reuse) every item of one chain, in W order. Returns the item artifacts.
///
/// `only = Some(k)` solves just item k (earlier items must exist). With
/// `spawn = Some(f)`, every missing item is instead solved by `f(k)` — the worker
/// re-invoking itself with `--item k` — so that each solve runs in a fresh process
/// whatever came before it: repeated solves within one process vary with its
/// allocation history (rounding in MUMPS and the BLAS; measured in `benches/solve.rs`),
/// while a fresh process, with SCOTCH on one thread
/// ([`crate::ocp::solver::pin_ordering_threads`]), gives the same bits every time.
/// A MUMPS crash then also costs one item only.
pub fn run_chain(
    store: &Store,
    inp: &SolveInputs,
    runner: &str,
    material: &str,
    only: Option<usize>,
    spawn: Option<&dyn Fn(usize) -> Result<()>>,
) -> Result<Vec<Artifact>> {
    let r = inp.runner(runner)?.clone();
    let guess_art = ensure_guess(store, inp, r.subject)?;
    let items = inp.chain_items(runner, material)?;
    let model = inp.model(&r, material)?;
    let tracking = &inp.tracking[&r.subject].0;
    let contact = inp.contact[material];
    let base = inp.cfg.solver();
    let warm = inp.cfg.warm_solver()?;
    let start_opts = inp.cfg.start_solver()?;
    let mut out: Vec<Artifact> = Vec::new();
    // Start of the next solve: (guess, is the subject's generic solution, description)
    // The generic solution's primal and dual values are a warm start for every runner
    // and material of the subject (same problem structure); SOFT and CONTROL of a runner
    // start from exactly the same point. A failed warm start is retried cold.
    let mut start: (InitialGuess, bool, String) =
        (read_guess(&guess_art)?, true, format!("generic guess {}", guess_art.manifest.key));
    for (k, (id, desc, key)) in items.iter().enumerate() {
        if only.is_some_and(|o| k > o) {
            break;
        }
        let w = inp.cfg.weights[k];
        let spec =
            ProblemSpec { n_intervals: inp.n_intervals, speed: inp.cfg.speed, effort_weight: w, w_reg: inp.cfg.w_reg };
        let cached = store.lookup("solve", true, key)?;
        let spawned = match (&cached, spawn) {
            (None, Some(f)) => {
                f(k).with_context(|| format!("solving {id} in a worker process"))?;
                Some(
                    store
                        .lookup("solve", true, key)?
                        .ok_or_else(|| anyhow!("{id} missing after its worker finished"))?,
                )
            }
            (None, None) if only.is_some_and(|o| k < o) => {
                bail!("{id} (item {k}) must be solved before item {}", only.unwrap_or(0))
            }
            _ => None,
        };
        let (a, _) = match cached.or(spawned) {
            Some(a) => (a, false),
            None => cached_item(store, "solve", VERSION, id, desc, inp.input_keys.clone(), |b| {
                let opts = if start.1 { start_opts.clone() } else { warm.clone() };
                let first = solve_running(&model, tracking, &spec, &opts, &start.0)?;
                let rec1 = record_for(&first, &r, material, w, contact, 1, &start.2);
                let (sol, mut rec) = if rec1.success && rec1.check_flags.is_empty() {
                    (first, rec1)
                } else {
                    // One retry from an alternative start (MODEL.md 8.9): a cold limited-memory
                    // solve from the same primal point, without multipliers. A flagged but
                    // valid first attempt is retried too and kept unless the retry is better.
                    let alt = InitialGuess::cold(start.0.trajectory.clone());
                    // A valid but flagged solution is already a local optimum; its retry only
                    // looks for a neighbouring one, so it gets a bounded budget.
                    let retry_opts = if rec1.success {
                        SolverOptions { max_iter: base.max_iter.min(FLAG_RETRY_MAX_ITER), ..base.clone() }
                    } else {
                        base.clone()
                    };
                    let second = solve_running(&model, tracking, &spec, &retry_opts, &alt)?;
                    let mut rec2 =
                        record_for(&second, &r, material, w, contact, 2, &format!("retry (cold) of {}", start.2));
                    let first_note = format!(
                        "first attempt: {} {:?}",
                        rec1.status,
                        rec1.check_issues.iter().chain(&rec1.check_flags).collect::<Vec<_>>()
                    );
                    // The record's times are those of the whole item (both attempts).
                    let (wall, cpu) = (rec1.wall_s + rec2.wall_s, rec1.cpu_s + rec2.cpu_s);
                    if prefer_retry(&rec1, &rec2) {
                        rec2.check_issues.insert(0, first_note);
                        (rec2.wall_s, rec2.cpu_s) = (wall, cpu);
                        (second, rec2)
                    } else {
                        let mut rec1 = rec1;
                        rec1.attempts = 2;
                        (rec1.wall_s, rec1.cpu_s) = (wall, cpu);
                        rec1.check_issues.push(format!(
                            "retry (cold) not better: {} {:?} J = {:.6}",
                            rec2.status,
                            rec2.check_issues.iter().chain(&rec2.check_flags).collect::<Vec<_>>(),
                            rec2.objective
                        ));
                        (first, rec1)
                    }
                };
                let sol = if inp.cfg.polish && rec.success {
                    polish(&model, tracking, &spec, &base, sol, &mut rec)?
                } else {
                    sol
                };
                if !rec.success {
                    eprintln!("warning: {id}: {} {:?} (recorded)", rec.status, rec.check_issues);
                }
                write_solution_item(b, &model, &sol, &rec)
            })?,
        };
        let rec: SolveRecord = a.json("record").with_context(|| format!("item {key}"))?;
        // Continue the chain from the last successful solution.
        if rec.success {
            start = (read_guess(&a)?, false, format!("{id} ({})", a.manifest.key));
        }
        out.push(a);
    }
    Ok(out)
}

/// One chain (runner × material) of the solve stage and what is missing of it.
#[derive(Debug, Clone, Serialize)]
pub struct ChainPlan {
    pub runner: String,
    pub material: String,
    /// Key of the chain's last item: it depends on every earlier item, so it
    /// identifies the whole chain.
    pub key: String,
    pub items: usize,
    pub pending: usize,
    /// Shard of this chain for `--shard I/N` (filled by [`plan_chains`] when N is given).
    pub shard: Option<usize>,
}

/// Deterministic shard of a chain: the first 64 bits of its key modulo `n`.
pub fn shard_of(key: &str, n: usize) -> usize {
    (u64::from_str_radix(&key[..16], 16).unwrap_or(0) % n.max(1) as u64) as usize
}

/// All chains with their keys and pending item counts.
pub fn plan_chains(store: &Store, inp: &SolveInputs, shards: Option<usize>) -> Result<Vec<ChainPlan>> {
    let mut v = Vec::new();
    for (r, m) in inp.chains() {
        let items = inp.chain_items(&r, &m)?;
        let mut pending = 0;
        for (_, _, key) in &items {
            if store.lookup("solve", true, key)?.is_none() {
                pending += 1;
            }
        }
        let key = items.last().map(|x| x.2.clone()).unwrap_or_default();
        let shard = shards.map(|n| shard_of(&key, n));
        v.push(ChainPlan { runner: r, material: m, key, items: items.len(), pending, shard });
    }
    Ok(v)
}

/// Solve every missing guess and chain item (only the chains of `shard = (i, n)`
/// when given), in worker processes. Returns the number of jobs run.
pub fn solve_pending(
    store: &Store,
    study_file: &std::path::Path,
    inp: &SolveInputs,
    shard: Option<(usize, usize)>,
) -> Result<usize> {
    let chains: Vec<ChainPlan> = plan_chains(store, inp, shard.map(|s| s.1))?
        .into_iter()
        .filter(|c| c.pending > 0 && shard.is_none_or(|(i, _)| c.shard == Some(i)))
        .collect();
    // Guesses needed by the pending chains (all keys are known before solving).
    let mut pending_guess = std::collections::BTreeSet::new();
    for c in &chains {
        let s = inp.runner(&c.runner)?.subject;
        let (id, desc) = inp.guess_item(s)?;
        if store.lookup("solve", true, &item_key("solve", VERSION, &id, &desc)?)?.is_none() {
            pending_guess.insert(s);
        }
    }
    // MIDSOLE_WORKERS (e.g. set from SLURM_CPUS_PER_TASK by the sbatch script) overrides the study.
    let workers = match std::env::var("MIDSOLE_WORKERS").ok().and_then(|v| v.parse::<usize>().ok()) {
        Some(w) if w > 0 => w,
        _ if inp.cfg.workers == 0 => default_workers(),
        _ => inp.cfg.workers,
    };
    let study = study_file.display().to_string();
    let store_s = store.root().display().to_string();
    let keys = inp.input_keys.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(",");
    let base_args = |what: &str, arg: String| {
        vec![
            "worker".into(),
            "solve".into(),
            "--study".into(),
            study.clone(),
            "--store".into(),
            store_s.clone(),
            "--inputs".into(),
            keys.clone(),
            format!("--{what}"),
            arg,
        ]
    };
    let total = pending_guess.len() + chains.len();
    let pb = crate::pipeline::progress(total as u64, "solve");
    let mut failures = Vec::new();
    // Guesses first (each chain of a subject starts from its guess), then the chains.
    let guess_jobs: Vec<Job> = pending_guess
        .iter()
        .map(|s| Job { label: format!("guess S{s:03}"), args: base_args("subject", s.to_string()) })
        .collect();
    let chain_jobs: Vec<Job> = chains
        .iter()
        .map(|c| Job {
            label: format!("{}/{}", c.runner, c.material),
            args: base_args("chain", format!("{}/{}", c.runner, c.material)),
        })
        .collect();
    for jobs in [guess_jobs, chain_jobs] {
        let res = run_jobs(&jobs, workers, |o| {
            pb.inc(1);
            if !o.ok {
                pb.println(format!("worker {} failed: {}", o.label, o.message));
            }
        })?;
        failures.extend(res.into_iter().filter(|o| !o.ok).map(|o| format!("{}: {}", o.label, o.message)));
    }
    pb.finish_and_clear();
    if !failures.is_empty() {
        bail!(
            "{} solve workers failed (finished problems are kept; rerun to resume):\n{}",
            failures.len(),
            failures.join("\n")
        );
    }
    Ok(total)
}

/// Stage `solve`.
pub struct Solve;

/// Load the solve inputs from the stage's input artifacts.
pub fn inputs_from(ctx: &RunCtx<'_>, cfg: &SolveSection) -> Result<SolveInputs> {
    let cfg = cfg.clone();
    let fit = if cfg.contact == "fitted" { Some(ctx.input("fit_contact")?) } else { None };
    SolveInputs::load(cfg, ctx.input("cohort")?, ctx.input("tracking")?, fit)
}

impl Stage<super::StudyConfig> for Solve {
    fn name(&self) -> &'static str {
        "solve"
    }
    fn version(&self) -> &'static str {
        STAGE_VERSION
    }
    fn inputs(&self) -> &'static [&'static str] {
        // fit_contact is read only with contact = "fitted"; item keys depend on the
        // parameter values actually used, so with "paper" a new fit re-solves nothing.
        &["fit_contact", "tracking", "cohort"]
    }
    fn location_keys(&self) -> &'static [&'static str] {
        &["workers"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let inp = inputs_from(ctx, &config.solve)?;
        let chains = inp.chains();
        let total = solve_pending(ctx.store, &ctx.study.file, &inp, None)?;
        // Assemble the solves table from the (now complete) items.
        let mut recs: Vec<(SolveRecord, String, String)> = Vec::new();
        for (r, m) in &chains {
            for (id, _, key) in inp.chain_items(r, m)? {
                let a =
                    ctx.store.lookup("solve", true, &key)?.ok_or_else(|| anyhow!("item {id} missing after solving"))?;
                let rec: SolveRecord = a.json("record")?;
                ctx.record_item(&id, &key);
                recs.push((rec, id, key));
            }
        }
        for s in inp.tracking.keys() {
            let (id, desc) = inp.guess_item(*s)?;
            ctx.record_item(&id, &item_key("solve", VERSION, &id, &desc)?);
        }
        ctx.items_ran += total;
        let f = |g: &dyn Fn(&SolveRecord) -> f64| recs.iter().map(|(r, _, _)| g(r)).collect::<Vec<f64>>();
        let t = Table::new()
            .with("runner", recs.iter().map(|x| x.0.runner.clone()).collect::<Vec<_>>())
            .with("subject", recs.iter().map(|x| x.0.subject).collect::<Vec<_>>())
            .with("model_index", recs.iter().map(|x| x.0.model_index).collect::<Vec<_>>())
            .with("material", recs.iter().map(|x| x.0.material.clone()).collect::<Vec<_>>())
            .with("w", f(&|r| r.w))
            .with("status", recs.iter().map(|x| x.0.status.clone()).collect::<Vec<_>>())
            .with("success", recs.iter().map(|x| x.0.success).collect::<Vec<_>>())
            .with("iterations", recs.iter().map(|x| x.0.iterations as i64).collect::<Vec<_>>())
            .with("objective", f(&|r| r.objective))
            .with("effort_term", f(&|r| r.effort_term))
            .with("tracking_term", f(&|r| r.tracking_term))
            .with("reg_term", f(&|r| r.reg_term))
            .with("constraint_violation", f(&|r| r.constraint_violation))
            .with("periodicity_residual", f(&|r| r.periodicity_residual))
            .with("duration_s", f(&|r| r.duration))
            .with("duty_factor", f(&|r| r.duty_factor))
            .with("peak_grf_y_bw", f(&|r| r.peak_grf_y_bw))
            .with("attempts", recs.iter().map(|x| x.0.attempts as i64).collect::<Vec<_>>())
            .with("polish_iterations", recs.iter().map(|x| x.0.polish_iterations as i64).collect::<Vec<_>>())
            .with("issues", recs.iter().map(|x| x.0.check_issues.join("; ")).collect::<Vec<_>>())
            .with("flags", recs.iter().map(|x| x.0.check_flags.join("; ")).collect::<Vec<_>>())
            .with("item", recs.iter().map(|x| x.1.clone()).collect::<Vec<_>>())
            .with("item_key", recs.iter().map(|x| x.2.clone()).collect::<Vec<_>>());
        ctx.out.write_table("solves", &t)?;
        // Timings vary from run to run; keeping them apart keeps solves.parquet reproducible.
        let timings = Table::new()
            .with("item_key", recs.iter().map(|x| x.2.clone()).collect::<Vec<_>>())
            .with("wall_s", f(&|r| r.wall_s))
            .with("cpu_s", f(&|r| r.cpu_s))
            .with_meta("note", "wall and CPU seconds of the accepted attempt, as measured when the item was solved");
        ctx.out.write_table("timings", &timings)?;
        ctx.note("problems", recs.len());
        ctx.note("failed", recs.iter().filter(|x| !x.0.success).count());
        ctx.note("solved_now", total);
        Ok(())
    }
}

/// Entry point of `midsole worker solve`: one subject's guess or one chain.
pub fn worker(
    study_file: &std::path::Path,
    store_dir: &std::path::Path,
    inputs: &str,
    subject: Option<i64>,
    chain: Option<&str>,
    item: Option<usize>,
) -> Result<()> {
    let (_, config) = super::load_study(study_file)?;
    let store = Store::open(store_dir)?;
    let mut keys = BTreeMap::new();
    for kv in inputs.split(',').filter(|s| !s.is_empty()) {
        let (k, v) = kv.split_once('=').ok_or_else(|| anyhow!("bad --inputs entry `{kv}`"))?;
        keys.insert(k.to_string(), v.to_string());
    }
    let get = |stage: &str| -> Result<Option<Artifact>> {
        match keys.get(stage) {
            Some(k) => {
                Ok(Some(store.lookup(stage, false, k)?.ok_or_else(|| anyhow!("input {stage}/{k} not in the store"))?))
            }
            None => Ok(None),
        }
    };
    let cfg = config.solve;
    let inp = SolveInputs::load(
        cfg,
        &get("cohort")?.ok_or_else(|| anyhow!("--inputs lacks cohort"))?,
        &get("tracking")?.ok_or_else(|| anyhow!("--inputs lacks tracking"))?,
        get("fit_contact")?.as_ref(),
    )?;
    match (subject, chain) {
        (Some(s), None) => ensure_guess(&store, &inp, s).map(|_| ()),
        (None, Some(c)) => {
            let (r, m) = c.split_once('/').ok_or_else(|| anyhow!("--chain must be RUNNER/MATERIAL"))?;
            if item.is_some() {
                return run_chain(&store, &inp, r, m, item, None).map(|_| ());
            }
            let exe = crate::pipeline::workers::worker_exe()?;
            let spawn = |k: usize| -> Result<()> {
                let out = std::process::Command::new(&exe)
                    .args(["worker", "solve", "--study"])
                    .arg(study_file)
                    .arg("--store")
                    .arg(store_dir)
                    .args(["--inputs", inputs, "--chain", c, "--item", &k.to_string()])
                    .stdin(std::process::Stdio::null())
                    .output()?;
                if !out.status.success() {
                    bail!(
                        "item worker {c} #{k}: {}",
                        String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or_default()
                    );
                }
                Ok(())
            };
            run_chain(&store, &inp, r, m, None, Some(&spawn)).map(|_| ())
        }
        _ => bail!("worker solve needs exactly one of --subject or --chain"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(success: bool, flagged: bool, objective: f64) -> SolveRecord {
        let p = serde_json::json!({"alpha1": 1.0, "alpha2": 0.0, "alpha3": 0.0, "beta": 0.1});
        let mut r: SolveRecord = serde_json::from_value(serde_json::json!({
            "runner": "S001-M00", "subject": 1, "model_index": 0, "material": "soft", "w": 1000.0,
            "n_intervals": 100, "status": "Solve_Succeeded", "success": success, "iterations": 10,
            "wall_s": 1.0, "cpu_s": 1.0, "objective": objective, "effort_term": 0.0, "effort": 0.0,
            "tracking_term": 0.0, "reg_term": 0.0, "constraint_violation": 0.0,
            "periodicity_residual": 0.0, "duration": 0.33, "speed": 3.5, "duty_factor": 0.3,
            "flight_nodes": 40, "peak_grf_y_bw": 2.5, "check_issues": [], "attempts": 1,
            "started_from": "", "height": 1.8, "body_mass": 60.0, "contact_rf": p, "contact_ff": p,
        }))
        .unwrap();
        if flagged {
            r.check_flags.push("peak vertical GRF 3.6 BW outside 2–3.5".into());
        }
        r
    }

    #[test]
    fn retry_is_preferred_by_validity_then_flags_then_objective() {
        // valid beats invalid whatever the objective
        assert!(prefer_retry(&rec(false, false, 1.0), &rec(true, true, 9.0)));
        assert!(!prefer_retry(&rec(true, true, 9.0), &rec(false, false, 1.0)));
        // unflagged beats flagged
        assert!(prefer_retry(&rec(true, true, 1.0), &rec(true, false, 2.0)));
        assert!(!prefer_retry(&rec(true, false, 2.0), &rec(true, true, 1.0)));
        // same class: the lower objective; a tie keeps the first attempt
        assert!(prefer_retry(&rec(true, true, 2.0), &rec(true, true, 1.0)));
        assert!(!prefer_retry(&rec(true, true, 1.0), &rec(true, true, 2.0)));
        assert!(!prefer_retry(&rec(true, true, 1.0), &rec(true, true, 1.0)));
        assert!(prefer_retry(&rec(false, false, 2.0), &rec(false, false, 1.0)));
    }

    #[test]
    fn chain_solver_options_enter_chain_keys_only_and_workers_no_key() {
        let base = SolveSection::default();
        let alt = |f: &dyn Fn(&mut SolveSection)| {
            let mut s = SolveSection::default();
            f(&mut s);
            (s.guess_key_part() != base.guess_key_part(), s.chain_key_part() != base.chain_key_part())
        };
        assert_eq!(alt(&|s| s.workers = 7), (false, false));
        assert_eq!(alt(&|s| s.start_hessian = "exact".into()), (false, true));
        assert_eq!(alt(&|s| s.hessian = "limited-memory".into()), (false, true));
        assert_eq!(alt(&|s| s.warm_max_iter = 100), (false, true));
        assert_eq!(alt(&|s| s.polish = false), (false, true));
        // what the generic guess solve uses changes its key (and so every chain's)
        assert_eq!(alt(&|s| s.tol = 1e-3), (true, false));
        assert_eq!(alt(&|s| s.guess_duration = 0.3), (true, false));
    }

    #[test]
    fn chain_start_is_a_limited_memory_warm_start_and_bad_names_are_reported_by_key() {
        let s = SolveSection::default();
        let start = s.start_solver().unwrap();
        assert_eq!(start.hessian, HessianMode::LimitedMemory);
        assert!(start.warm_start);
        assert_eq!(start.max_iter, s.max_iter);
        let warm = s.warm_solver().unwrap();
        assert_eq!(warm.hessian, HessianMode::Exact);
        assert!(warm.warm_start);
        assert_eq!(warm.max_iter, s.warm_max_iter);
        let bad = SolveSection { start_hessian: "bfgs".into(), ..SolveSection::default() };
        let e = bad.start_solver().unwrap_err().to_string();
        assert!(e.contains("start_hessian") && e.contains("bfgs"), "{e}");
    }
}
