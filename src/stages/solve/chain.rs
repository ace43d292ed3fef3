//! Solving items into the store: a subject's generic guess and one chain, each
//! item an artifact. The policy (what starts from what, retries, polish) is
//! [`crate::ocp::continuation`]'s; this file only finds, stores and reads items.

use super::VERSION;
use super::inputs::{ChainId, SolveInputs};
use super::item::outputs_table;
use super::key::SolveItem;
use super::record::{RecordContext, SolveRecord, multiplier_tables, read_multipliers};
use crate::contact::Eq1Params;
use crate::ingest::recording::Material;
use crate::model::Model;
use crate::ocp::InitialGuess;
use crate::ocp::collocation::{ProblemSpec, gait_bounds};
use crate::ocp::continuation::{
    ChainCache, ChainProblem, ChainStart, ContactContinuation, ItemOutcome, generic_solution, run_chain,
};
use crate::ocp::guess::RunningGuessOptions;
use crate::ocp::multistart::perturb;
use crate::ocp::numenv::NumericalEnvironment;
use crate::pipeline::stage::cached_item;
use crate::pipeline::{Artifact, Builder, Store};
use crate::stages::solve::item::{Solution, read_solution, solution_table};
use anyhow::{Context, Result, anyhow, bail};
use std::collections::BTreeMap;

/// Manifest note of a solve item holding its [`NumericalEnvironment`].
pub const ENVIRONMENT_NOTE: &str = "numerical_environment";

/// Manifest note of a solve item holding its process's [`crate::ocp::ordering::OrderingStats`].
pub const ORDERINGS_NOTE: &str = "orderings";

/// Read the warm start (trajectory and multipliers) stored in an item.
pub fn read_guess(a: &Artifact) -> Result<InitialGuess> {
    let trajectory = read_solution(&a.table("solution")?)?.to_trajectory();
    let multipliers = read_multipliers(&a.table("multipliers_g")?, &a.table("multipliers_x")?)?;
    Ok(InitialGuess { trajectory, multipliers: Some(multipliers) })
}

/// Write an item's tables and record; returns the manifest notes.
pub(crate) fn write_solution_item(
    b: &mut Builder,
    model: &Model,
    o: &ItemOutcome,
    rec: &SolveRecord,
) -> Result<BTreeMap<String, serde_json::Value>> {
    let sol = &o.solution;
    let s = Solution::from_trajectory(&sol.trajectory);
    b.write_table("solution", &solution_table(&s))?;
    b.write_table("outputs", &outputs_table(model, &s, sol.spec.speed))?;
    let (g, x) = multiplier_tables(&sol.report.multipliers)?;
    b.write_table("multipliers_g", &g)?;
    b.write_table("multipliers_x", &x)?;
    b.write_json("record", rec)?;
    Ok(BTreeMap::from([
        ("status".to_string(), serde_json::json!(rec.status)),
        ("success".to_string(), serde_json::json!(rec.success)),
        ("iterations".to_string(), serde_json::json!(rec.iterations)),
        ("objective".to_string(), serde_json::json!(rec.objective)),
        // How it was computed (not part of the key): the libraries of this process.
        (ENVIRONMENT_NOTE.to_string(), serde_json::json!(NumericalEnvironment::current())),
        // How this process's MUMPS orderings were served (computed or reused).
        (ORDERINGS_NOTE.to_string(), serde_json::json!(crate::ocp::ordering::stats())),
    ]))
}

impl SolveInputs {
    /// N, v and w_reg of every running problem; `effort_weight` is set to `w`.
    fn spec(&self, w: f64) -> ProblemSpec {
        ProblemSpec { n_intervals: self.n_intervals, speed: self.cfg.speed, effort_weight: w, w_reg: self.cfg.w_reg }
    }
}

/// Solve (or reuse) the generic guess of a subject. Returns the artifact.
pub fn ensure_guess(store: &Store, inp: &SolveInputs, subject: i64) -> Result<Artifact> {
    let item = inp.guess_item(subject)?;
    let r = inp.default_runner(subject)?.clone();
    let material = &inp.cfg.guess_material;
    let (a, _) = cached_item(store, "solve", VERSION, &item.id, &item.description, inp.input_keys.clone(), |b| {
        let model = inp.model(&r, material)?;
        let tracking = &inp.tracking(subject)?.data;
        let spec = inp.spec(inp.first_weight()?);
        let guess = RunningGuessOptions { duration: inp.cfg.guess_duration, ..RunningGuessOptions::default() };
        let g = generic_solution(&model, tracking, &spec, &inp.cfg.solver(), &guess)?;
        let ctx = RecordContext { runner: &r, material, w: spec.effort_weight, contact: inp.contact(material)? };
        let rec = SolveRecord::new(&g.outcome, &ctx);
        let mut notes = write_solution_item(b, &model, &g.outcome, &rec)?;
        notes.insert("standing_status".into(), serde_json::json!(g.standing.report.status_str()));
        notes.insert("standing_flat_footed".into(), serde_json::json!(g.standing.accepted));
        notes.insert("standing_objective".into(), serde_json::json!(g.standing.report.objective));
        Ok(notes)
    })?;
    Ok(a)
}

/// How a chain's items are found: solved here, or each in a fresh worker process.
pub enum ChainMode<'a> {
    /// Solve every missing item in this process.
    Here,
    /// Solve only item k here; earlier items must exist.
    Only(usize),
    /// Solve every missing item k by `f(k)` (another process), then read it.
    Spawn(&'a dyn Fn(usize) -> Result<()>),
}

/// The store as the chain's [`ChainCache`].
struct StoreChain<'a> {
    store: &'a Store,
    chain: &'a ChainId,
    inp: &'a SolveInputs,
    items: &'a [SolveItem],
    model: &'a Model,
    ctx: RecordContext<'a>,
    mode: &'a ChainMode<'a>,
    /// Solves item k of the same runner and start at another material (in another
    /// process): the reference's for the contact continuation, the shared start's.
    solve_sibling: &'a SolveSibling<'a>,
}

/// Solves item k of the chain's runner and start at another material, in a worker
/// process of its own.
pub type SolveSibling<'a> = dyn Fn(&Material, usize) -> Result<()> + 'a;

impl StoreChain<'_> {
    /// The valid solution of item `k` of `sibling` (the same runner and start at
    /// another material) as a warm start: solved here, with the sibling's items before
    /// it, each in a worker process of its own, if no other worker has stored them yet
    /// (same keys, same bits); `None` when it failed.
    fn sibling_start(&self, sibling: &ChainId, k: usize, what: &str) -> Result<Option<ChainStart>> {
        let items = self.inp.chain_items(sibling)?;
        let Some(it) = items.get(k) else { return Ok(None) };
        let a = match self.store.lookup("solve", true, &it.key)? {
            Some(a) => a,
            None => {
                for (j, before) in items.iter().enumerate().take(k + 1) {
                    if self.store.lookup("solve", true, &before.key)?.is_none() {
                        (self.solve_sibling)(&sibling.material, j)
                            .with_context(|| format!("solving the {what} item {}", before.id))?;
                    }
                }
                self.store.lookup("solve", true, &it.key)?.ok_or_else(|| anyhow!("{} missing after solving", it.id))?
            }
        };
        let rec: SolveRecord = a.json("record")?;
        if !rec.success {
            return Ok(None);
        }
        let description = format!("{} ({})", it.id, a.manifest.key);
        Ok(Some(ChainStart { guess: read_guess(&a)?, generic: false, description, retry_from: None }))
    }
}

impl ChainCache for StoreChain<'_> {
    type Item = Artifact;

    fn find(&self, k: usize) -> Result<Option<Artifact>> {
        let SolveItem { id, key, .. } = &self.items[k];
        if let Some(a) = self.store.lookup("solve", true, key)? {
            return Ok(Some(a));
        }
        match self.mode {
            ChainMode::Spawn(f) => {
                f(k).with_context(|| format!("solving {id} in a worker process"))?;
                let a = self.store.lookup("solve", true, key)?;
                Ok(Some(a.ok_or_else(|| anyhow!("{id} missing after its worker finished"))?))
            }
            ChainMode::Only(o) if k < *o => bail!("{id} (item {k}) must be solved before item {o}"),
            _ => Ok(None),
        }
    }

    fn solve_and_store(&self, k: usize, solve: &dyn Fn() -> Result<ItemOutcome>) -> Result<Artifact> {
        let item = &self.items[k];
        let w = self.inp.cfg.weights[k];
        let (a, _) =
            cached_item(self.store, "solve", VERSION, &item.id, &item.description, self.inp.input_keys.clone(), |b| {
                let o = solve()?;
                let rec = SolveRecord::new(&o, &RecordContext { w, ..self.ctx });
                if !rec.success {
                    eprintln!("warning: {}: {} {:?} (recorded)", item.id, rec.status, rec.check_issues);
                }
                write_solution_item(b, self.model, &o, &rec)
            })?;
        Ok(a)
    }

    fn next_start(&self, k: usize, a: &Artifact) -> Result<Option<ChainStart>> {
        let rec: SolveRecord = a.json("record").with_context(|| format!("item {}", self.items[k].key))?;
        // Continue the chain from the last successful solution.
        if !rec.success {
            return Ok(None);
        }
        let description = format!("{} ({})", self.items[k].id, a.manifest.key);
        Ok(Some(ChainStart { guess: read_guess(a)?, generic: false, description, retry_from: None }))
    }

    fn contact_start(&self, k: usize) -> Result<Option<ChainStart>> {
        let reference = &self.inp.cfg.reference;
        if self.ctx.material == reference {
            return Ok(None);
        }
        self.sibling_start(&self.chain.with_material(reference), k, "reference")
    }

    fn shared_start(&self, k: usize) -> Result<Option<ChainStart>> {
        match self.inp.shared_start(self.chain) {
            Some(from) => self.sibling_start(&from, k, "shared start"),
            None => Ok(None),
        }
    }
}

/// Solve (or reuse) the items of one chain, in W order (all of them, or up to
/// item k with [`ChainMode::Only`]). Returns the item artifacts.
///
/// [`ChainMode::Spawn`] is the worker re-invoking itself with `--item k`, so that
/// each solve runs in a fresh process whatever came before it: a fresh process, with
/// SCOTCH on one thread ([`crate::ocp::solver::pin_ordering_threads`]) and its random
/// state reset before every solve, gives the same bits every time, and a MUMPS crash
/// costs one item only.
pub fn solve_chain(
    store: &Store,
    inp: &SolveInputs,
    chain: &ChainId,
    mode: &ChainMode<'_>,
    solve_sibling: &SolveSibling<'_>,
) -> Result<Vec<Artifact>> {
    let material = &chain.material;
    let r = inp.runner(&chain.runner)?.clone();
    let guess_art = ensure_guess(store, inp, r.subject)?;
    let mut items = inp.chain_items(chain)?;
    if let ChainMode::Only(k) = mode {
        items.truncate(k + 1);
    }
    let model = inp.model(&r, material)?;
    let tracking = &inp.tracking(r.subject)?.data;
    // The generic solution's primal and dual values are a warm start for every runner
    // and material of the subject (same problem structure); SOFT and CONTROL of a runner
    // start from exactly the same point.
    let mut start = ChainStart {
        guess: read_guess(&guess_art)?,
        generic: true,
        description: format!("generic guess {}", guess_art.manifest.key),
        retry_from: None,
    };
    // Start s ≥ 2: the same generic solution, perturbed by the start's seeded rule
    // (the same point for every material of the runner); the chain policy is unchanged.
    if let Some(p) = inp.start_perturbation(&r, chain.start)? {
        start.guess.trajectory = perturb(&start.guess.trajectory, &p, &gait_bounds())?;
        start.description = format!("{} perturbed (start {}, seed {})", start.description, p.start, p.seed);
    }
    let problem = ChainProblem { dynamics: &model, tracking, spec: inp.spec(0.0) };
    let cache = StoreChain {
        store,
        chain,
        inp,
        items: &items,
        model: &model,
        ctx: RecordContext { runner: &r, material, w: 0.0, contact: inp.contact(material)? },
        mode,
        solve_sibling,
    };
    // Contact parameters between the reference's (λ = 0) and this material's (λ = 1).
    let (target, from) = (inp.contact(material)?, inp.contact(&inp.cfg.reference)?);
    let dynamics_at = |lam: f64| -> Result<Model> {
        let mix = |a: Eq1Params, b: Eq1Params| {
            let (a, b) = (a.as_array(), b.as_array());
            Eq1Params::from_array(std::array::from_fn(|i| a[i] + lam * (b[i] - a[i])))
        };
        inp.model_with_contact(&r, (mix(from.0, target.0), mix(from.1, target.1)))
    };
    let contact = ContactContinuation { dynamics_at: &dynamics_at, step: 0.25, min_step: 1.0 / 64.0 };
    run_chain(&problem, &inp.cfg.weights[..items.len()], &inp.cfg.continuation(), start, &cache, Some(&contact))
}

/// The problems a run of `chains` and `guesses` will solve that are not in the store
/// yet, as directories for [`crate::pipeline::progress`] to watch (guesses first).
pub fn pending_problems(
    store: &Store,
    inp: &SolveInputs,
    chains: &[super::ChainPlan],
    guesses: &std::collections::BTreeSet<i64>,
) -> Result<Vec<crate::pipeline::progress::Watched>> {
    let mut items = Vec::new();
    for &s in guesses {
        items.push(inp.guess_item(s)?);
    }
    for c in chains {
        items.extend(inp.chain_items(&c.chain())?);
    }
    Ok(items
        .into_iter()
        .map(|it| crate::pipeline::progress::Watched { dir: store.dir("solve", true, &it.key), label: it.id })
        .filter(|w| !w.dir.join("manifest.json").is_file())
        .collect())
}
