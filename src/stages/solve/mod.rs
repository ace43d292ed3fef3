//! Stage `solve`: one optimal control problem (P Eq. 6, MODEL.md 8) per
//! runner × material × W, each cached as its own item artifact.
//!
//! Initial guesses (MODEL.md 8.9 proposal, no external solution file): per
//! tracked subject, a standing solution of the subject's default model, then a
//! running guess from it and the tracking data, solved once at the first W
//! (the "generic" solution, item `guess/S00k`). The chain (runner, material) of the
//! generic solution's material (`guess_material`, SOFT) starts its first W from that
//! generic solution, and each further W is warm-started from the previous one (primal
//! and dual values, which are stored with every item so that a resumed chain continues
//! exactly as an uninterrupted one would). Every other material's chain of the runner
//! starts each W from that chain's solution at the same W (the shared start, solve
//! versions 13 and 14; after the first W moved by its own difference to it at the
//! previous W, version 15), its own previous W only as the fallback: SOFT and CONTROL of
//! a runner are solved along one path, so the material is the only difference.
//!
//! Item keys chain: the key of (runner, material, W_k) includes the key of
//! W_{k−1} (or of the generic guess), and with a shared start that of the shared
//! chain's W_k, so all keys are known before solving, a change early in a chain
//! re-solves what follows, and adding a W at the end solves only the new problems.
//!
//! Concurrency: chains run in worker processes (`midsole worker solve …`),
//! because MUMPS is not thread-safe (coin-or/Ipopt#733).
//!
//! Layout: [`key`] the item descriptions (one struct, the item key),
//! [`inputs`] the loaded inputs and the items of each chain, [`chain`] the
//! items solved into the store with [`crate::ocp::continuation`]'s policy,
//! [`record`] the records and tables, [`item`] an item's tables, [`worker`]
//! the worker command line. This file: the `[solve]` section and the stage.

pub mod chain;
pub mod inputs;
pub mod item;
pub mod key;
pub mod record;
pub mod worker;

pub use chain::{ChainMode, ensure_guess, solve_chain};
pub use inputs::{ChainId, SolveInputs, tracking_data};
pub use item::outputs_table;
pub use record::SolveRecord;
pub use worker::{WorkerArgs, worker};

use crate::ingest::recording::Material;
use crate::ocp::continuation::{ContinuationOptions, chain_solver};
use crate::ocp::numenv::NumericalEnvironment;
use crate::ocp::solver::{HessianMode, KktScaling, SolverOptions};
use crate::pipeline::progress::{Mode, Progress};
use crate::pipeline::workers::{Job, Utilisation, run_jobs, worker_count};
use crate::pipeline::{Health, RunCtx, Stage, Store, Table};
use anyhow::{Result, anyhow, bail};
use record::{SolveRow, StartRow, TimingRow, timings_table};
use serde::{Deserialize, Serialize};

/// Code version of the solve items (one solved problem): bump when a solution
/// for the same description would change. Bumping it re-solves everything.
// 7: SCOTCH's random state reset before every IPOPT solve (each solve orders its
// KKT matrix as a fresh process would); the warm starts' bound pushes reach IPOPT
// (`warm_start_*`); `kkt_scaling` in the keys. 8: the L-BFGS solves' primal-dual
// system extended by the low-rank vectors (`ocp::solver::LowRankSystem::Extended`).
// 9: a chain start hands over from L-BFGS to exact-Hessian iterations after
// `start_lbfgs_max_iter` (100) iterations (`ContinuationOptions::start_handover`).
// 10: every process runs OpenBLAS's Haswell kernels whatever the CPU
// (`ocp::numenv::pin_numerical_libraries`): items solved before on a CPU for which OpenBLAS
// chose other kernels had other bits. 11: every solve of a chain (start, W steps,
// polishes, retries) takes its steps without IPOPT's residual check and iterative
// refinement (`SolverOptions::fast_step_computation`); the generic solutions keep them.
// 12: the chains' solves keep the Hessian shift from one primal-dual matrix to the next
// (`SolverOptions::keep_hessian_shift`, `ocp::hessian_shift`). 13: a chain of a material
// other than the generic solution's starts from the same runner's first solution at that
// material (`SolveInputs::shared_start`, `ChainCache::shared_start`), not from the
// generic solution. 14: every item of such a chain starts from the same runner's solution
// at that material and the same W (`ChainCache::shared_start(k)`), the chain's previous
// item its fallback. 15: such an item after the first W starts from that solution moved by
// the material's difference at the previous W (`continuation::material_step_start`), its
// cold retry from the solution itself (`ChainStart::retry_from`).
pub const VERSION: &str = "15";
/// Version of the stage artifact (the solves, timings and jobs tables). The stage's
/// key does not contain the items' keys, so it moves with [`VERSION`]: a new item
/// version under the old stage key would leave an existing store's tables, and
/// every stage after them, as they were.
pub const STAGE_VERSION: &str = "15";

/// Where the Eq. 1 contact parameters of a material come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContactSource {
    /// The catalogue entry's explicit `[eq1]` parameters (P Tab. 2 for SOFT and
    /// CONTROL); the fit of its recordings for an entry that has only those.
    /// `"paper"` is accepted for study files written before the catalogue.
    #[serde(alias = "paper")]
    Catalogue,
    /// The fit_contact stage's fit of every material's recordings.
    Fitted,
}

/// `[solve]`. Every field is in the solve item keys ([`key`]) except `workers`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolveSection {
    /// Compared materials (catalogue names), each solved for every runner and W.
    pub materials: Vec<Material>,
    /// The material every other one is compared with (one of `materials`).
    pub reference: Material,
    /// Effort weights W, solved in this order (continuation).
    pub weights: Vec<f64>,
    /// Prescribed speed v [m/s].
    pub speed: f64,
    /// Regularisation weight w_reg (MODEL.md 8.3).
    pub w_reg: f64,
    /// Contact parameters: "catalogue" (explicit entry parameters, else the fit) or
    /// "fitted" (the fit_contact stage for every material).
    pub contact: ContactSource,
    /// IPOPT tolerance (MODEL.md 8.10: running example 5e-4).
    pub tol: f64,
    pub max_iter: i32,
    /// Duration T of the running guess [s].
    pub guess_duration: f64,
    /// Hessian of the warm-started continuation steps (W_k from the solution at
    /// W_{k−1} of the same runner): "exact" (3× fewer iterations, measured) or
    /// "limited-memory".
    pub hessian: HessianMode,
    /// Iteration limit of the exact-Hessian warm starts. They converge in 30–150
    /// iterations when they work (measured); one that does not is stopped early and
    /// retried cold with L-BFGS instead of running to `max_iter`.
    pub warm_max_iter: i32,
    /// Hessian of the first solve of a chain, which starts from the subject's generic
    /// solution (another runner: default muscle parameters, `guess_material`).
    /// Default "limited-memory": measured on S001-M02 SOFT W = 1, the exact Hessian from
    /// that start ran > 15 min (≈ 1 s per iteration once far from the start, without
    /// converging) while limited-memory converged in 439 iterations / 25 s; on chains
    /// where both converge the exact start saves only a few seconds.
    pub start_hessian: HessianMode,
    /// L-BFGS iterations of a chain's first solve (from the generic solution) before
    /// it hands over to exact-Hessian iterations, warm from where it got, to the
    /// polish tolerance ([`crate::ocp::continuation::ContinuationOptions::start_handover`]).
    /// A value ≥ `max_iter` keeps L-BFGS to convergence (solve versions ≤ 8). Issue 15:
    /// with 100 the default study's chain starts took ×0.70 the time, 58 of 60 at
    /// version 8's J (README, Solve version 9).
    pub start_lbfgs_max_iter: i32,
    /// Polish every solution with a short exact-Hessian solve at tol 1e-10 (MODEL.md 8.9–8.10).
    pub polish: bool,
    /// Material of the per-subject generic guess solution.
    pub guess_material: Material,
    /// MUMPS's scaling of IPOPT's primal-dual matrix in every running solve (the
    /// generic solution, chain starts, warm steps, retries, polish): "automatic"
    /// (MUMPS's choice, IPOPT's default, the default) or "none" (issue 15: fewer
    /// iterations on single warm solves, but in the default study 5 % more solver
    /// time, the L-BFGS chain starts 18 % dearer per iteration; README, Where the
    /// solver time goes).
    pub kkt_scaling: KktScaling,
    /// Worker processes (execution only, not part of any key; 0 = number of cores).
    pub workers: usize,
    /// Starting points K per (runner, material) chain (issue 18, [`crate::ocp::multistart`]):
    /// start 1 is the generic solution, starts 2…K its seeded perturbations. Serialized
    /// only when K > 1, so a study with K = 1 keeps its stage key.
    #[serde(skip_serializing_if = "single_start")]
    pub starts: u32,
}

/// `starts = 1` (today's single start) is left out of the section's JSON.
fn single_start(k: &u32) -> bool {
    *k == 1
}

/// Most starts a study may ask for (ids carry the start as `/sK`).
pub const MAX_STARTS: u32 = 99;

impl Default for SolveSection {
    fn default() -> Self {
        SolveSection {
            materials: vec![Material::soft(), Material::control()],
            reference: Material::control(),
            weights: vec![1.0, 10.0, 100.0, 1000.0],
            speed: 3.5,
            w_reg: 1e-4,
            contact: ContactSource::Catalogue,
            tol: 5e-4,
            max_iter: 5000,
            guess_duration: 0.33,
            hessian: HessianMode::Exact,
            warm_max_iter: 300,
            start_hessian: HessianMode::LimitedMemory,
            start_lbfgs_max_iter: 100,
            polish: true,
            guess_material: Material::soft(),
            kkt_scaling: KktScaling::Automatic,
            workers: 0,
            starts: 1,
        }
    }
}

impl SolveSection {
    /// Ranges: `materials` non-empty without repeats (that they are in the
    /// catalogue and `reference` is one of them is checked by
    /// [`super::load_study`], which has the catalogue); `weights` non-empty, each
    /// finite and > 0; `speed`, `tol`, `guess_duration` finite and > 0; `w_reg`
    /// finite and ≥ 0; `max_iter`, `warm_max_iter`, `start_lbfgs_max_iter` ≥ 1;
    /// `starts` 1 … [`MAX_STARTS`].
    pub fn validate(&self) -> Result<(), super::Invalid> {
        use super::{Invalid, non_negative, positive};
        if self.materials.is_empty() {
            return Err(Invalid::new("materials", "names no material"));
        }
        for (i, m) in self.materials.iter().enumerate() {
            if self.materials[..i].contains(m) {
                return Err(Invalid::new("materials", format!("`{m}` is listed twice")));
            }
        }
        if self.weights.is_empty() {
            return Err(Invalid::new("weights", "names no effort weight W"));
        }
        for (i, &w) in self.weights.iter().enumerate() {
            if !(w.is_finite() && w > 0.0) {
                return Err(Invalid::new("weights", format!("weights[{i}] = {w} must be a finite number > 0")));
            }
            if self.weights[..i].contains(&w) {
                return Err(Invalid::new("weights", format!("W = {w} is listed twice")));
            }
        }
        positive("speed", self.speed)?;
        non_negative("w_reg", self.w_reg)?;
        positive("tol", self.tol)?;
        positive("guess_duration", self.guess_duration)?;
        if self.max_iter < 1 {
            return Err(Invalid::new("max_iter", format!("{} must be at least 1", self.max_iter)));
        }
        if self.warm_max_iter < 1 {
            return Err(Invalid::new("warm_max_iter", format!("{} must be at least 1", self.warm_max_iter)));
        }
        if self.start_lbfgs_max_iter < 1 {
            return Err(Invalid::new(
                "start_lbfgs_max_iter",
                format!("{} must be at least 1", self.start_lbfgs_max_iter),
            ));
        }
        if !(1..=MAX_STARTS).contains(&self.starts) {
            return Err(Invalid::new("starts", format!("{} must be between 1 and {MAX_STARTS}", self.starts)));
        }
        Ok(())
    }

    /// IPOPT options of a subject's generic solution, the cold L-BFGS solve from the
    /// standing-based guess; the chains' solves take theirs from these
    /// ([`crate::ocp::continuation::chain_solver`]).
    pub fn solver(&self) -> SolverOptions {
        SolverOptions {
            tol: self.tol,
            max_iter: self.max_iter,
            kkt_scaling: self.kkt_scaling,
            ..SolverOptions::default()
        }
    }
    /// The continuation's solver settings (MODEL.md 8.9–8.10).
    pub fn continuation(&self) -> ContinuationOptions {
        ContinuationOptions {
            base: chain_solver(&self.solver()),
            hessian: self.hessian,
            start_hessian: self.start_hessian,
            warm_max_iter: self.warm_max_iter,
            polish: self.polish,
            start_handover: (self.start_lbfgs_max_iter < self.max_iter).then_some(self.start_lbfgs_max_iter),
        }
    }
    /// Options of the warm-started continuation steps.
    pub fn warm_solver(&self) -> SolverOptions {
        self.continuation().warm()
    }
    /// Options of a chain's first solve (from the subject's generic solution).
    pub fn start_solver(&self) -> SolverOptions {
        self.continuation().start()
    }
}

/// One chain (runner × material) of the solve stage and what is missing of it.
#[derive(Debug, Clone, Serialize)]
pub struct ChainPlan {
    pub runner: String,
    pub material: Material,
    /// Starting point (1 = the generic solution, [`SolveSection::starts`]).
    pub start: u32,
    /// Key of the chain's last item: it depends on every earlier item, so it
    /// identifies the whole chain.
    pub key: String,
    pub items: usize,
    pub pending: usize,
    /// Shard of this chain for `--shard I/N` (filled by [`plan_chains`] when N is given).
    pub shard: Option<usize>,
}

impl ChainPlan {
    pub fn chain(&self) -> ChainId {
        ChainId { runner: self.runner.clone(), material: self.material.clone(), start: self.start }
    }
}

/// Deterministic shard of a chain: the first 64 bits of its key (of its shared start's
/// chain, when it has one: [`plan_chains`]) modulo `n`.
pub fn shard_of(key: &str, n: usize) -> usize {
    (u64::from_str_radix(&key[..16], 16).unwrap_or(0) % n.max(1) as u64) as usize
}

/// All chains with their keys and pending item counts.
pub fn plan_chains(store: &Store, inp: &SolveInputs, shards: Option<usize>) -> Result<Vec<ChainPlan>> {
    let mut v = Vec::new();
    for c in inp.chains() {
        let items = inp.chain_items(&c)?;
        // Read-only (`plan` uses this): a damaged item counts as pending and is moved
        // aside by the chain that re-solves it.
        let pending =
            items.iter().filter(|it| !matches!(store.check("solve", true, &it.key), Health::Valid(_))).count();
        let key = items.last().map(|x| x.key.clone()).unwrap_or_default();
        // A chain that starts from another chain's solutions (the shared start) is in that
        // chain's shard, so that no shard solves another's items for its own chains.
        let shard_key = match inp.shared_start(&c) {
            Some(from) => inp.chain_items(&from)?.last().map(|x| x.key.clone()).unwrap_or_default(),
            None => key.clone(),
        };
        let shard = shards.map(|n| shard_of(&shard_key, n));
        let ChainId { runner, material, start } = c;
        v.push(ChainPlan { runner, material, start, key, items: items.len(), pending, shard });
    }
    Ok(v)
}

/// What one [`solve_pending`] call ran: every worker job with its worker and
/// times, and how busy the workers were.
#[derive(Debug, Clone, Default)]
pub struct SolveRun {
    pub jobs: Vec<JobRow>,
    pub utilisation: Utilisation,
}

/// The solve stage's tables of measured times (`timings.parquet`, `jobs.parquet`):
/// the only ones that differ between two runs of the same inputs, so reproducibility
/// checks compare every other table byte for byte.
pub const MEASURED_TABLES: [&str; 2] = ["timings", "jobs"];

/// One row of the solve stage's `jobs.parquet`: a worker job of the run that built
/// the artifact (empty when every item was reused). Times vary from run to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobRow {
    pub label: String,
    pub worker: i64,
    pub start_s: f64,
    pub end_s: f64,
    pub ok: bool,
}

/// Solve every missing guess and chain item (only the chains of `shard = (i, n)`
/// when given), in worker processes. Returns the jobs run.
pub fn solve_pending(
    store: &Store,
    study_file: &std::path::Path,
    inp: &SolveInputs,
    shard: Option<(usize, usize)>,
) -> Result<SolveRun> {
    let chains: Vec<ChainPlan> = plan_chains(store, inp, shard.map(|s| s.1))?
        .into_iter()
        .filter(|c| c.pending > 0 && shard.is_none_or(|(i, _)| c.shard == Some(i)))
        .collect();
    // Guesses needed by the pending chains (all keys are known before solving).
    let mut pending_guess = std::collections::BTreeSet::new();
    for c in &chains {
        let s = inp.runner(&c.runner)?.subject;
        if store.lookup("solve", true, &inp.guess_item(s)?.key)?.is_none() {
            pending_guess.insert(s);
        }
    }
    let workers = worker_count(inp.cfg.workers)?;
    let base = WorkerArgs {
        base: worker::WorkerBase::new(study_file, store, &inp.input_keys),
        subject: None,
        chain: None,
        item: None,
    };
    let watched = chain::pending_problems(store, inp, &chains, &pending_guess)?;
    let progress = Progress::start("solve", watched, record::item_failed, Mode::detect());
    // One job list: the guesses first (every chain of a subject starts from its
    // guess), then the chains longest first (most pending items), each waiting only
    // for its own subject's guess (and a shared start's chain, below), so a worker
    // starts a chain of a subject whose guess is done while another subject's guess is
    // still running.
    let mut jobs: Vec<Job> = Vec::new();
    let mut guess_job = std::collections::BTreeMap::new();
    for &s in &pending_guess {
        guess_job.insert(s, jobs.len());
        jobs.push(Job {
            label: format!("guess S{s:03}"),
            args: WorkerArgs { subject: Some(s), ..base.clone() }.to_args(),
            after: Vec::new(),
        });
    }
    // A chain whose items start from another chain's solutions (the shared start, solve
    // versions 13 and 14) comes after every chain without one and waits for that chain
    // if it is in the list (every chain here has items still to solve); were it run
    // elsewhere (another shard), the chain's worker solves those items itself (same
    // keys, same bits).
    let mut order: Vec<&ChainPlan> = chains.iter().collect();
    order.sort_by_key(|c| (inp.shared_start(&c.chain()).is_some(), std::cmp::Reverse(c.pending)));
    let mut chain_job = std::collections::BTreeMap::new();
    for c in order {
        let id = c.chain();
        let chain = worker::chain_arg(&id);
        let subject = inp.runner(&c.runner)?.subject;
        let mut after = guess_job.get(&subject).map(|&j| vec![j]).unwrap_or_default();
        if let Some(from) = inp.shared_start(&id)
            && let Some(&j) = chain_job.get(&worker::chain_arg(&from))
        {
            after.push(j);
        }
        chain_job.insert(chain.clone(), jobs.len());
        jobs.push(Job {
            label: chain.clone(),
            args: WorkerArgs { chain: Some(chain), ..base.clone() }.to_args(),
            after,
        });
    }
    let outcomes = run_jobs(&jobs, workers, |o| {
        if !o.ok {
            progress.worker_failed(&format!("worker {}", o.label), &o.message);
        }
    })?;
    let failures: Vec<String> =
        outcomes.iter().filter(|o| !o.ok).map(|o| format!("{}: {}", o.label, o.message)).collect();
    progress.finish();
    let run = SolveRun {
        utilisation: Utilisation::of(&outcomes, workers),
        jobs: outcomes
            .iter()
            .map(|o| JobRow {
                label: o.label.clone(),
                worker: o.worker as i64,
                start_s: o.start_s,
                end_s: o.end_s,
                ok: o.ok,
            })
            .collect(),
    };
    if !failures.is_empty() {
        bail!(
            "{} solve workers failed (finished problems are kept; rerun to resume):\n{}",
            failures.len(),
            failures.join("\n")
        );
    }
    Ok(run)
}

/// Stage `solve`.
pub struct Solve;

/// Load the solve inputs from the stage's input artifacts.
pub fn inputs_from(ctx: &RunCtx<'_>, config: &super::StudyConfig) -> Result<SolveInputs> {
    SolveInputs::load(config, ctx.input("cohort")?, ctx.input("tracking")?, Some(ctx.input("fit_contact")?))
}

impl Stage<super::StudyConfig> for Solve {
    fn name(&self) -> &'static str {
        "solve"
    }
    fn version(&self) -> &'static str {
        STAGE_VERSION
    }
    fn inputs(&self) -> &'static [&'static str] {
        // Item keys depend on the contact parameter values actually used, so a new
        // fit re-solves only the materials that take their parameters from it.
        &["fit_contact", "tracking", "cohort"]
    }
    fn location_keys(&self) -> &'static [&'static str] {
        &["workers"]
    }
    fn key_extra(&self, config: &super::StudyConfig) -> Result<serde_json::Value> {
        // The contact law of every material used, as the items take it (explicit
        // catalogue parameters, or the fit, which enters through fit_contact's key);
        // the descriptions are not part of it.
        let mut v = Vec::new();
        for m in config.used_materials() {
            let e = config.material(&m)?;
            let law = match inputs::law_origin(config.solve.contact, e) {
                inputs::LawOrigin::Explicit(p) => serde_json::to_value(p)?,
                inputs::LawOrigin::Fitted => serde_json::json!("fit_contact"),
            };
            v.push(serde_json::json!({ "material": m, "eq1": law }));
        }
        Ok(serde_json::Value::Array(v))
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let inp = inputs_from(ctx, config)?;
        // Items to solve now (chain items and generic guesses), counted before solving.
        let mut pending: usize = plan_chains(ctx.store, &inp, None)?.iter().map(|c| c.pending).sum();
        for s in inp.tracking.keys() {
            pending += usize::from(ctx.store.lookup("solve", true, &inp.guess_item(*s)?.key)?.is_none());
        }
        let run = solve_pending(ctx.store, &ctx.study.file, &inp, None)?;
        // Assemble the solves table from the (now complete) items.
        let (mut rows, mut timings) = (Vec::new(), Vec::new());
        let mut environments = Environments::default();
        // `solves` and `timings` hold start 1 (the study as without multi-start);
        // `starts` (only with K > 1) every start's items.
        let mut starts = Vec::new();
        for c in inp.chains() {
            for it in inp.chain_items(&c)? {
                let a = ctx
                    .store
                    .lookup("solve", true, &it.key)?
                    .ok_or_else(|| anyhow!("item {} missing after solving", it.id))?;
                environments.add(&it.id, &a);
                let rec: SolveRecord = a.json("record")?;
                ctx.record_item(&it.id, &it.key);
                if inp.cfg.starts > 1 {
                    starts.push(StartRow::new(&rec, c.start, &it.id, &it.key));
                }
                if c.start == 1 {
                    timings.push(TimingRow::new(&it.key, &rec));
                    rows.push(SolveRow::new(&rec, &it.id, &it.key));
                }
            }
        }
        for s in inp.tracking.keys() {
            let g = inp.guess_item(*s)?;
            // The chains start from the guesses: their environment matters as much.
            if let Some(a) = ctx.store.lookup("solve", true, &g.key)? {
                environments.add(&g.id, &a);
            }
            ctx.record_item(&g.id, &g.key);
        }
        let n_items = rows.len().max(starts.len()) + inp.tracking.len();
        ctx.items_ran += pending;
        ctx.items_reused += n_items.saturating_sub(pending);
        ctx.out.write_table("solves", &Table::from_rows(&rows)?)?;
        ctx.out.write_table("timings", &timings_table(&timings)?)?;
        if inp.cfg.starts > 1 {
            ctx.out.write_table("starts", &Table::from_rows(&starts)?)?;
            ctx.note("starts", inp.cfg.starts);
        }
        ctx.note("problems", rows.len());
        ctx.note("failed", rows.iter().filter(|x| !x.success).count());
        ctx.note("solved_now", pending);
        ctx.note("worker_jobs", run.jobs.len());
        // The profile of this run's workers (issue 15): wall time of the job phase,
        // time spent in jobs, and idle worker time while jobs remained or ran.
        ctx.note("workers", run.utilisation.workers);
        ctx.note("jobs_wall_s", run.utilisation.wall_s);
        ctx.note("workers_busy_s", run.utilisation.busy_s);
        ctx.note("workers_idle_s", run.utilisation.idle_s);
        ctx.out.write_table(
            "jobs",
            &Table::from_rows(&run.jobs)?.with_meta("note", "worker jobs of the run that built this artifact"),
        )?;
        if let Some(w) = environments.warning() {
            eprintln!("{w}");
            ctx.note("mixed_numerical_environments", w);
        }
        Ok(())
    }
}

/// The numerical environments the items of one table were made in.
#[derive(Default)]
struct Environments {
    /// Environment → ids of the items made in it.
    seen: Vec<(NumericalEnvironment, Vec<String>)>,
    /// Items made before environments were recorded.
    unrecorded: usize,
}

impl Environments {
    fn add(&mut self, id: &str, a: &crate::pipeline::Artifact) {
        let env = a.manifest.notes.get(chain::ENVIRONMENT_NOTE).cloned().map(serde_json::from_value);
        match env {
            Some(Ok(env)) => match self.seen.iter_mut().find(|(e, _)| *e == env) {
                Some((_, ids)) => ids.push(id.to_string()),
                None => self.seen.push((env, vec![id.to_string()])),
            },
            _ => self.unrecorded += 1,
        }
    }

    /// A warning when the items come from more than one recorded environment.
    fn warning(&self) -> Option<String> {
        if self.seen.len() < 2 {
            return None;
        }
        let mut w = format!(
            "warning: the solves table mixes items made in {} numerical environments (results may differ in the \
             last digits or, for threaded BLAS, more; rebuild in one environment to compare):",
            self.seen.len()
        );
        for (env, ids) in &self.seen {
            w += &format!("\n  {} items ({}…): {}", ids.len(), ids[0], env.summary());
        }
        if self.unrecorded > 0 {
            w += &format!("\n  {} items made before environments were recorded", self.unrecorded);
        }
        Some(w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_runners_materials_are_in_one_shard() {
        // Every chain of a material other than the generic solution's starts each W from
        // that material's chain of the runner, so the two must share a shard: a shard
        // would otherwise solve the other's items for its own chains.
        let inp = inputs::tests::synthetic_inputs(SolveSection::default());
        let tmp = tempfile::tempdir().unwrap();
        let store = Store::open(tmp.path()).unwrap();
        for n in [2, 3, 7] {
            let plan = plan_chains(&store, &inp, Some(n)).unwrap();
            assert_eq!(plan.len(), 4, "2 runners x 2 materials");
            for c in &plan {
                let soft = plan.iter().find(|s| s.runner == c.runner && s.material == Material::soft()).unwrap();
                assert_eq!(c.shard, soft.shard, "{} {:?} of {n}", c.runner, c.material);
                assert!(c.shard.unwrap() < n);
            }
        }
        // Without shards, none.
        assert!(plan_chains(&store, &inp, None).unwrap().iter().all(|c| c.shard.is_none()));
    }

    #[test]
    fn the_stage_version_is_never_behind_the_item_version() {
        let n = |v: &str| v.parse::<u32>().unwrap();
        assert!(n(STAGE_VERSION) >= n(VERSION), "stage {STAGE_VERSION}, items {VERSION}");
    }

    #[test]
    fn chains_take_unrefined_steps_and_keep_the_shift_and_the_generic_solution_does_neither() {
        let s = SolveSection::default();
        assert!(!s.solver().fast_step_computation);
        assert!(!s.solver().keep_hessian_shift);
        let c = s.continuation();
        for o in [c.start(), c.warm(), c.finish(), c.retry(true), c.retry(false), crate::ocp::polish_options(&c.base)] {
            assert!(o.fast_step_computation, "{o:?}");
            assert!(o.keep_hessian_shift, "{o:?}");
        }
    }

    #[test]
    fn section_serializes_with_the_same_strings_as_before() {
        // The stage key hashes this JSON: the enums must keep the old strings.
        let j = serde_json::to_value(SolveSection::default()).unwrap();
        let expected = serde_json::json!({
            "materials": ["soft", "control"], "reference": "control", "weights": [1.0, 10.0, 100.0, 1000.0],
            "speed": 3.5, "w_reg": 1e-4, "contact": "catalogue", "tol": 5e-4, "max_iter": 5000, "guess_duration": 0.33,
            "hessian": "exact", "warm_max_iter": 300, "start_hessian": "limited-memory", "start_lbfgs_max_iter": 100,
            "polish": true,
            "guess_material": "soft", "kkt_scaling": "automatic", "workers": 0,
        });
        assert_eq!(j, expected);
        // `starts` enters the JSON (and so the stage key) only when it is not 1.
        let one: SolveSection = toml::from_str("starts = 1").unwrap();
        assert_eq!(serde_json::to_value(one).unwrap(), expected);
        let three: SolveSection = toml::from_str("starts = 3").unwrap();
        let mut with = expected.clone();
        with["starts"] = serde_json::json!(3);
        assert_eq!(serde_json::to_value(&three).unwrap(), with);
        assert!(three.validate().is_ok());
        for bad in [0, MAX_STARTS + 1] {
            assert_eq!(SolveSection { starts: bad, ..SolveSection::default() }.validate().unwrap_err().key, "starts");
        }
    }

    #[test]
    fn missing_keys_take_the_defaults_and_bad_names_are_rejected_at_load() {
        let s: SolveSection = toml::from_str("weights = [1.0]\nhessian = \"limited-memory\"").unwrap();
        assert_eq!(toml::from_str::<SolveSection>("contact = \"paper\"").unwrap().contact, ContactSource::Catalogue);
        assert_eq!(s.weights, vec![1.0]);
        assert_eq!(s.hessian, HessianMode::LimitedMemory);
        assert_eq!(s.start_hessian, SolveSection::default().start_hessian);
        for bad in ["start_hessian = \"bfgs\"", "contact = \"measured\"", "materials = \"soft\"", "reference = 1"] {
            let e = toml::from_str::<SolveSection>(bad).unwrap_err().to_string();
            assert!(e.contains("line 1"), "{bad}: {e}");
        }
    }
}
