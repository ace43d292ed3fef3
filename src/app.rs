//! Command implementations behind the `midsole` binary (the binary only parses
//! arguments). Each returns what it printed so tests can call it.

use crate::pipeline::{Store, audit, store};
use crate::stages;
use anyhow::{Context, Result, bail};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// `midsole run`: run a stage and what it needs; returns the summary line.
pub fn run(study_file: &Path, stage: Option<&str>, force: bool) -> Result<String> {
    let (study, config) = stages::load_study(study_file)?;
    let reg = stages::registry();
    if let Some(s) = stage {
        reg.get(s)?;
    }
    let summary = reg.run(&study, &config, stage, force)?;
    let mut out = summary.line();
    // A run that includes the report ends with its path and the headline numbers.
    if reg.closure(stage)?.contains(&"report") {
        let plan = reg.plan(&study, &config)?;
        let key = &plan.iter().find(|p| p.stage == "report").expect("report is planned").key;
        let store = Store::open(&study.store_dir)?;
        if let Some(a) = store.lookup("report", false, key)? {
            out += &format!("\nreport: {}", a.path("report.html").display());
            if let Some(lines) = a.manifest.notes.get("headline").and_then(|v| v.as_array()) {
                for l in lines {
                    out += &format!("\n{}", l.as_str().unwrap_or_default());
                }
            }
        }
    }
    Ok(out)
}

/// `midsole run`, with `--shard I/N` (only with `--stage solve`) solving one shard's chains.
pub fn run_command(study_file: &Path, stage: Option<&str>, force: bool, shard: Option<&str>) -> Result<String> {
    match shard {
        None => run(study_file, stage, force),
        Some(_) if stage != Some("solve") => anyhow::bail!("--shard needs --stage solve"),
        Some(s) => run_shard(study_file, parse_shard(s)?),
    }
}

/// `midsole gen-instron`: write the synthetic Instron data set of the paper's
/// materials, or of the virtual material described in `virtual_file`.
pub fn gen_instron(out: &Path, seed: u64, virtual_file: Option<&Path>) -> Result<String> {
    use crate::contact::generator::{VirtualFile, generate_instron, generate_virtual};
    let s = match virtual_file {
        None => generate_instron(out, seed)?,
        Some(f) => generate_virtual(out, seed, &VirtualFile::load(f)?, f)?,
    };
    Ok(format!(
        "wrote {} files ({} Bluehill, {} WaveMatrix, {} bytes) to {} with seed {}",
        s.n_files,
        s.n_bluehill,
        s.n_wavematrix,
        s.bytes,
        s.out_dir.display(),
        s.seed
    ))
}

/// `midsole worker solve`: one unit of the solve stage in this process (prints nothing).
pub fn worker_solve(args: &crate::stages::solve::WorkerArgs) -> Result<String> {
    crate::stages::solve::worker(args).map(|_| String::new())
}

/// `midsole worker sensitivity`: sensitivity items of the given solve items.
pub fn worker_sensitivity(args: &crate::stages::sensitivity::SensitivityWorkerArgs) -> Result<String> {
    crate::stages::sensitivity::worker(args).map(|_| String::new())
}

/// `midsole worker design`: one iterate or verification chain of the design stage.
pub fn worker_design(args: &crate::stages::design::DesignWorkerArgs) -> Result<String> {
    crate::stages::design::worker(args).map(|_| String::new())
}

/// `midsole design export`: the optimum of the study's (built, current) design
/// stage as catalogue entry `name`, in `catalogue` or the study's catalogue folder.
pub fn design_export(
    study_file: &Path,
    name: &crate::ingest::recording::Material,
    catalogue: Option<&Path>,
) -> Result<String> {
    let (study, config) = stages::load_study(study_file)?;
    let plan = stages::registry().plan(&study, &config)?;
    let key = &plan.iter().find(|p| p.stage == "design").expect("design is planned").key;
    let store = Store::open(&study.store_dir)?;
    let a = store.lookup("design", false, key)?.with_context(|| {
        format!("the design stage of {} has not run (midsole run --study … --stage design)", study_file.display())
    })?;
    let dir = catalogue.map(Path::to_path_buf).unwrap_or_else(|| study.resolve(&config.study.catalogue));
    let file = stages::design::export(&a, &dir, name)?;
    Ok(format!("wrote {}", file.display()))
}

/// `midsole status`. A solve stage that is not fresh but whose inputs are built also
/// says how many of its problems are solved (`k of n problems done`).
pub fn status(study_file: &Path, json: bool) -> Result<String> {
    let (study, config) = stages::load_study(study_file)?;
    let mut st = stages::registry().status(&study, &config)?;
    for x in st.iter_mut().filter(|x| x.stage == "solve" && x.state != "fresh") {
        // Read-only: the inputs come from the store (or a scratch store when they are
        // not built yet), and items are only checked, never moved.
        if let Ok((store, inp)) = solve_inputs(&study, &config, UpstreamWrites::Nothing) {
            // problems as the solve stage's progress counts them: chain items and the
            // subjects' generic guesses
            let chains = crate::stages::solve::plan_chains(&store, &inp, None)?;
            let (mut total, mut pending): (usize, usize) =
                (chains.iter().map(|c| c.items).sum(), chains.iter().map(|c| c.pending).sum());
            for s in inp.tracking.keys() {
                total += 1;
                let key = inp.guess_item(*s)?.key;
                pending += usize::from(!matches!(store.check("solve", true, &key), crate::pipeline::Health::Valid(_)));
            }
            let done = format!("{} of {total} problems done", total - pending);
            x.detail = Some(match x.detail.take() {
                Some(d) => format!("{d}; {done}"),
                None => done,
            });
        }
    }
    if json {
        return Ok(serde_json::to_string_pretty(&st)?);
    }
    let mut s = format!("{:<16} {:<66} {:<8} {:>8} {:>9}\n", "stage", "key", "state", "rows", "seconds");
    for x in st {
        let rows = x.rows.map(|r| r.to_string()).unwrap_or_else(|| "-".into());
        let secs = x.seconds.map(|r| format!("{r:.2}")).unwrap_or_else(|| "-".into());
        let detail = x.detail.map(|d| format!("  {d}")).unwrap_or_default();
        s += &format!("{:<16} {:<66} {:<8} {:>8} {:>9}{detail}\n", x.stage, x.key, x.state, rows, secs);
    }
    Ok(s.trim_end().to_string())
}

/// `midsole profile`: where the solver time of a study's stored problems went
/// (issue 15), from the items' records, and how busy the workers of the run that
/// built the solve stage were.
pub fn profile(study_file: &Path, json: bool) -> Result<String> {
    use crate::ocp::profile::{ProblemKind, SolverProfile};
    use crate::stages::solve::SolveRecord;
    let (study, config) = stages::load_study(study_file)?;
    let (store, inp) = solve_inputs(&study, &config, UpstreamWrites::Nothing)?;
    let mut p = SolverProfile::default();
    let mut missing = 0usize;
    let mut add = |kind: ProblemKind, key: &str| -> Result<()> {
        match store.lookup("solve", true, key)? {
            Some(a) => {
                let rec = a.json::<SolveRecord>("record")?;
                match kind {
                    ProblemKind::Generic => p.add(kind, &rec.profile),
                    // a chain's problem also counts at its effort weight
                    ProblemKind::ChainStart | ProblemKind::Warm => p.add_chain_item(kind, rec.w, &rec.profile),
                }
            }
            None => missing += 1,
        }
        Ok(())
    };
    for s in inp.tracking.keys() {
        add(ProblemKind::Generic, &inp.guess_item(*s)?.key)?;
    }
    // Every start of every chain (multi-start studies solve each chain K times).
    for c in inp.chains() {
        for (k, it) in inp.chain_items(&c)?.iter().enumerate() {
            add(if k == 0 { ProblemKind::ChainStart } else { ProblemKind::Warm }, &it.key)?;
        }
    }
    let plan = stages::registry().plan(&study, &config)?;
    let solve_key = plan.iter().find(|x| x.stage == "solve").map(|x| x.key.clone()).unwrap_or_default();
    let notes = store.lookup("solve", false, &solve_key)?.map(|a| a.manifest.notes.clone()).unwrap_or_default();
    if json {
        return Ok(serde_json::to_string_pretty(&serde_json::json!({ "profile": p, "solve_stage": notes }))?);
    }
    let mut s = p.render();
    if missing > 0 {
        s += &format!("({missing} problems are not solved yet and not counted)\n");
    }
    let f = |k: &str| notes.get(k).and_then(|v| v.as_f64());
    match (f("workers"), f("jobs_wall_s"), f("workers_busy_s"), f("workers_idle_s")) {
        (Some(w), Some(wall), Some(busy), Some(idle)) => {
            let solver = p.total().wall_s;
            s += &format!(
                "Workers of the run that built the solve stage: {w} workers, {wall:.1} s from the first job's \
                 start to the last one's end, busy {busy:.1} s, idle {idle:.1} s ({:.1} % of {w} × {wall:.1} s); \
                 busy time outside the solves (process start, inputs, artifact writing, checks) {:.1} s \
                 (from all stored problems' solver time {solver:.1} s; exact when that run solved them all).",
                100.0 * idle / (w * wall).max(1e-9),
                (busy - solver).max(0.0),
            );
        }
        _ => {
            s += "The solve stage artifact of this study has no worker timeline (built before it was recorded, or not built)."
        }
    }
    Ok(s)
}

/// `midsole audit`.
pub fn audit(store_dir: &Path, key_or_path: &str, json: bool) -> Result<String> {
    let store = Store::open(store_dir)?;
    let dir = audit::resolve(&store, key_or_path)?;
    let nodes = audit::lineage(&store, &dir)?;
    if json { Ok(serde_json::to_string_pretty(&nodes)?) } else { Ok(audit::render(&nodes).trim_end().to_string()) }
}

/// `midsole clean --unreferenced`: keep what any study in `studies_dir` refers to.
pub fn clean_unreferenced(studies_dir: &Path, store_override: Option<&Path>, dry_run: bool) -> Result<String> {
    let mut keep: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut store_dir = store_override.map(Path::to_path_buf);
    let mut files: Vec<_> = std::fs::read_dir(studies_dir)
        .with_context(|| format!("cannot list {}", studies_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    let reg = stages::registry();
    let mut warnings = String::new();
    for f in &files {
        let (study, config) = stages::load_study(f)?;
        store_dir.get_or_insert_with(|| study.store_dir.clone());
        match reg.plan(&study, &config) {
            Ok(plan) => {
                for p in plan {
                    keep.entry(p.stage.to_string()).or_default().insert(p.key);
                }
            }
            // A study whose inputs are absent here (e.g. the paper design without the
            // full dataset) cannot have been built here; say so rather than fail.
            Err(e) => {
                warnings += &format!(
                    "warning: {} cannot be planned here ({e:#}); none of its artifacts are kept\n",
                    f.display()
                )
            }
        }
    }
    let store_dir = store_dir.ok_or_else(|| anyhow::anyhow!("no study files in {}", studies_dir.display()))?;
    let store = Store::open(&store_dir)?;
    // Temporary folders of killed runs: listed first, since the artifact walk skips hidden folders.
    let stale = store.stale_temporaries();
    let removed = audit::clean_unreferenced(&store, &keep, dry_run)?;
    let verb = if dry_run { "would remove" } else { "removed" };
    let mut out = warnings;
    for d in stale.iter().chain(&removed) {
        out += &format!("{verb} {}\n", d.display());
    }
    if !dry_run {
        for d in &stale {
            store::remove_temporary(d).with_context(|| format!("cannot remove {}", d.display()))?;
        }
    }
    Ok(format!(
        "{out}{verb} {} unreferenced artifacts and {} stale temporaries from {}",
        removed.len(),
        stale.len(),
        store_dir.display()
    ))
}

/// Runner description accepted by `midsole model eval --runner`.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RunnerFile {
    height_m: f64,
    mass_kg: f64,
    #[serde(default)]
    muscles: Option<Vec<crate::model::MuscleParams>>,
}

/// State file of `midsole model eval --state`.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct StateFile {
    x: Vec<f64>,
    xdot: Vec<f64>,
    u: Vec<f64>,
}

/// `midsole model eval`: residuals and every output at one state, as JSON.
pub fn model_eval(
    runner: Option<&Path>,
    material: &crate::ingest::recording::Material,
    catalogue: &Path,
    state: &Path,
) -> Result<String> {
    use crate::model::{Model, ModelDefaults, NU, NX};
    let defaults = ModelDefaults::builtin();
    let entry = crate::materials::Catalogue::load(catalogue)?.get(material)?.clone();
    let material = entry
        .eq1
        .map(|p| p.pair())
        .ok_or_else(|| anyhow::anyhow!("{}: no explicit [eq1] parameters to evaluate", entry.file.display()))?;
    let params = match runner {
        None => defaults.default_model(1.80, 75.0, material),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
            let r: RunnerFile =
                serde_json::from_str(&text).with_context(|| format!("{}: invalid runner file", p.display()))?;
            let mut m = defaults.default_model(r.height_m, r.mass_kg, material);
            if let Some(ms) = r.muscles {
                anyhow::ensure!(ms.len() == 8, "{}: `muscles` must list the 8 right-leg muscles", p.display());
                m.muscles = ms;
            }
            m
        }
    };
    let text = std::fs::read_to_string(state).with_context(|| format!("cannot read {}", state.display()))?;
    let s: StateFile =
        serde_json::from_str(&text).with_context(|| format!("{}: invalid state file", state.display()))?;
    for (name, v, n) in [("x", &s.x, NX), ("xdot", &s.xdot, NX), ("u", &s.u, NU)] {
        anyhow::ensure!(v.len() == n, "{}: `{name}` has {} numbers, expected {n}", state.display(), v.len());
        anyhow::ensure!(v.iter().all(|x| x.is_finite()), "{}: `{name}` contains a non-finite number", state.display());
    }
    let model = Model::new(params);
    Ok(serde_json::to_string_pretty(&model.eval_json(&s.x, &s.xdot, &s.u))?)
}

/// `midsole show FILE.parquet`: print a table as CSV (first `limit` rows), with its metadata.
pub fn show(path: &Path, limit: Option<usize>, columns: Option<&str>) -> Result<String> {
    use crate::pipeline::{Column, Table};
    let t = Table::read_parquet(path)?;
    let names: Vec<String> = match columns {
        Some(c) => c.split(',').map(|s| s.trim().to_string()).collect(),
        None => t.names().to_vec(),
    };
    let cols: Vec<&Column> = names.iter().map(|n| t.column(n)).collect::<Result<_>>()?;
    let mut s = String::new();
    for (k, v) in &t.meta {
        s += &format!("# {k}: {v}\n");
    }
    s += &names.join(",");
    s.push('\n');
    let n = limit.unwrap_or(usize::MAX).min(t.n_rows());
    for i in 0..n {
        let row: Vec<String> = cols
            .iter()
            .map(|c| match c {
                Column::F64(v) => format!("{}", v[i]),
                Column::I64(v) => v[i].to_string(),
                Column::Str(v) => {
                    if v[i].contains(',') || v[i].contains('"') {
                        format!("\"{}\"", v[i].replace('"', "\"\""))
                    } else {
                        v[i].clone()
                    }
                }
                Column::Bool(v) => v[i].to_string(),
            })
            .collect();
        s += &row.join(",");
        s.push('\n');
    }
    if n < t.n_rows() {
        s += &format!("# ... {} more rows\n", t.n_rows() - n);
    }
    Ok(s.trim_end().to_string())
}

/// Options of `midsole compare`.
#[derive(Debug, Clone)]
pub struct CompareOptions {
    pub material: crate::ingest::recording::Material,
    pub reference: crate::ingest::recording::Material,
    /// Objectives within this relative distance are the same minimum (≥ 0).
    pub rel_tol: f64,
    /// Pairs whose ΔE_met moved by more than this [pp] are listed (≥ 0).
    pub moved_pp: f64,
    pub json: bool,
}

/// The metabolics `measures.parquet` a run argument of `midsole compare` names:
/// the file itself, an artifact folder holding it, or a store with exactly one
/// metabolics artifact.
fn measures_file(run: &Path) -> Result<PathBuf> {
    if run.is_file() {
        return Ok(run.to_path_buf());
    }
    let direct = run.join("measures.parquet");
    if direct.is_file() {
        return Ok(direct);
    }
    let stage = run.join("metabolics");
    anyhow::ensure!(
        stage.is_dir(),
        "{}: neither a measures.parquet, a metabolics artifact folder nor a store with a metabolics stage",
        run.display()
    );
    let mut found: Vec<PathBuf> = std::fs::read_dir(&stage)
        .with_context(|| format!("cannot read {}", stage.display()))?
        .filter_map(|e| e.ok().map(|e| e.path().join("measures.parquet")))
        .filter(|p| p.is_file())
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => bail!("{}: the store has no metabolics artifact", run.display()),
        _ => bail!(
            "{}: the store has {} metabolics artifacts; name one of them:\n{}",
            run.display(),
            found.len(),
            found.iter().map(|p| format!("  {}", p.display())).collect::<Vec<_>>().join("\n")
        ),
    }
}

/// `midsole compare RUN RUN…` (README "Comparing runs"): each run's measures table
/// read, compared by `stats::compare`.
pub fn compare(runs: &[PathBuf], o: &CompareOptions) -> Result<String> {
    use crate::stages::metabolics::MeasuresRow;
    use crate::stats::compare::compare_runs;
    use crate::stats::multistart::StartObservation;
    use crate::stats::paired::Arm;
    anyhow::ensure!(runs.len() >= 2, "compare needs at least two runs");
    anyhow::ensure!(o.rel_tol.is_finite() && o.rel_tol >= 0.0, "--rel-tol: {} must be a finite number ≥ 0", o.rel_tol);
    anyhow::ensure!(
        o.moved_pp.is_finite() && o.moved_pp >= 0.0,
        "--moved-pp: {} must be a finite number ≥ 0",
        o.moved_pp
    );
    anyhow::ensure!(o.material != o.reference, "--material and --reference are both {}", o.material);
    let mut files = Vec::with_capacity(runs.len());
    let mut tables: Vec<Vec<MeasuresRow>> = Vec::with_capacity(runs.len());
    for run in runs {
        let f = measures_file(run)?;
        let rows: Vec<MeasuresRow> = crate::pipeline::Table::read_parquet(&f)?
            .rows()
            .with_context(|| format!("{}: not a metabolics measures table", f.display()))?;
        let mut seen = std::collections::BTreeSet::new();
        for r in &rows {
            anyhow::ensure!(
                seen.insert((r.runner.as_str(), r.material.clone(), r.w.to_bits())),
                "{}: {} {} at W = {} appears twice (a multi-start study's start_measures? compare its measures table)",
                f.display(),
                r.runner,
                r.material,
                r.w
            );
        }
        for m in [&o.material, &o.reference] {
            anyhow::ensure!(rows.iter().any(|r| &r.material == m), "{}: no solution of material {m}", f.display());
        }
        files.push(f);
        tables.push(rows);
    }
    let mut obs = Vec::new();
    for (k, rows) in tables.iter().enumerate() {
        for r in rows {
            let Some(arm) = Arm::of(&r.material, &o.material, &o.reference) else { continue };
            obs.push(StartObservation {
                runner: &r.runner,
                w: r.w,
                arm,
                start: k as u32 + 1,
                valid: r.success,
                objective: r.objective,
                e_met: r.e_met_j_per_kg_m,
            });
        }
    }
    let a = compare_runs(&obs, o.rel_tol, o.moved_pp);
    let labels: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    if o.json {
        return Ok(serde_json::to_string_pretty(&serde_json::json!({ "runs": labels, "agreement": a }))?);
    }
    Ok(a.render(&labels, &o.material.to_string(), &o.reference.to_string(), o.rel_tol, o.moved_pp)
        .trim_end()
        .to_string())
}

/// Whether building the solve stage's inputs may write to the study's store.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum UpstreamWrites {
    /// Build missing upstream stages into the store (`run --shard`).
    Store,
    /// Write nothing to the store (`plan`): upstream stages that are not there are
    /// built in a temporary store that is dropped afterwards.
    Nothing,
}

/// Build the solve stage's inputs (running the cheap upstream stages if needed).
fn solve_inputs(
    study: &crate::pipeline::Study,
    config: &stages::StudyConfig,
    writes: UpstreamWrites,
) -> Result<(Store, crate::stages::solve::SolveInputs)> {
    use crate::pipeline::Health;
    use crate::stages::solve::SolveInputs;
    let reg = stages::registry();
    let solve = reg.get("solve")?;
    let plan = reg.plan(study, config)?;
    let key = |stage: &str| plan.iter().find(|p| p.stage == stage).expect("planned").key.clone();
    let real = Store::at(&study.store_dir);
    let present = solve.inputs().iter().all(|s| matches!(real.check(s, false, &key(s)), Health::Valid(_)));
    let scratch = tempfile::tempdir()?;
    let source = match writes {
        UpstreamWrites::Nothing if present => real,
        UpstreamWrites::Nothing => {
            let scratch_study = crate::pipeline::Study { store_dir: scratch.path().to_path_buf(), ..study.clone() };
            for s in solve.inputs() {
                reg.run(&scratch_study, config, Some(s), false)?;
            }
            Store::at(scratch.path())
        }
        UpstreamWrites::Store => {
            for s in solve.inputs() {
                reg.run(study, config, Some(s), false)?;
            }
            Store::open(&study.store_dir)?
        }
    };
    let art = |stage: &str| -> Result<crate::pipeline::Artifact> {
        source.lookup(stage, false, &key(stage))?.ok_or_else(|| anyhow::anyhow!("{stage} artifact missing"))
    };
    let inp = SolveInputs::load(config, &art("cohort")?, &art("tracking")?, Some(&art("fit_contact")?))?;
    // Items are looked up in the study's store (read-only for `plan`).
    let store = if writes == UpstreamWrites::Store { source } else { Store::at(&study.store_dir) };
    Ok((store, inp))
}

/// Parse `I/N`.
pub fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let (i, n) = s.split_once('/').ok_or_else(|| anyhow::anyhow!("--shard must be I/N, got `{s}`"))?;
    let (i, n): (usize, usize) = (i.trim().parse()?, n.trim().parse()?);
    anyhow::ensure!(n > 0 && i < n, "--shard {i}/{n}: need 0 ≤ I < N");
    Ok((i, n))
}

/// `midsole plan`: the solve chains (runner × material) with their keys and what is pending.
pub fn plan(study_file: &Path, json: bool, shards: Option<usize>) -> Result<String> {
    let (study, config) = stages::load_study(study_file)?;
    let (store, inp) = solve_inputs(&study, &config, UpstreamWrites::Nothing)?;
    let chains = crate::stages::solve::plan_chains(&store, &inp, shards)?;
    if json {
        return Ok(serde_json::to_string_pretty(&chains)?);
    }
    let mut s = format!("{:<12} {:<9} {:>6} {:>8} {:>6}  key\n", "runner", "material", "items", "pending", "shard");
    for c in &chains {
        let shard = c.shard.map(|x| x.to_string()).unwrap_or_else(|| "-".into());
        // A start s ≥ 2 of a multi-start study as `soft/s2`.
        let material = if c.start == 1 {
            c.material.as_str().to_string()
        } else {
            format!("{}/s{}", c.material.as_str(), c.start)
        };
        s += &format!("{:<12} {:<9} {:>6} {:>8} {:>6}  {}\n", c.runner, material, c.items, c.pending, shard, c.key);
    }
    let pending: usize = chains.iter().map(|c| c.pending).sum();
    s += &format!(
        "{} chains, {} of {} problems pending",
        chains.len(),
        pending,
        chains.iter().map(|c| c.items).sum::<usize>()
    );
    Ok(s)
}

/// `midsole run --stage solve --shard I/N`: solve shard I's chains only (no stage artifact).
pub fn run_shard(study_file: &Path, shard: (usize, usize)) -> Result<String> {
    let (study, config) = stages::load_study(study_file)?;
    let (store, inp) = solve_inputs(&study, &config, UpstreamWrites::Store)?;
    let ran = crate::stages::solve::solve_pending(&store, &study.file, &inp, Some(shard))?.jobs.len();
    Ok(format!("shard {}/{}: ran {ran} solve jobs", shard.0, shard.1))
}

/// Options of `midsole slurm submit`.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    pub tasks: usize,
    pub partition: Option<String>,
    pub time: Option<String>,
    pub cpus_per_task: usize,
    /// Write the scripts but do not call sbatch.
    pub dry_run: bool,
}

/// `midsole slurm submit`: an sbatch array (one task per shard of the solve
/// stage) plus a dependent job (afterok) that runs the whole study, which then
/// finds every problem solved and runs the downstream stages.
pub fn slurm_submit(study_file: &Path, o: &SlurmOptions) -> Result<String> {
    let (study, config) = stages::load_study(study_file)?;
    // Validate everything (and build the cheap upstream stages) before submitting.
    stages::registry().plan(&study, &config)?;
    let exe = crate::pipeline::workers::worker_exe()?;
    let cwd = std::env::current_dir()?;
    let store = std::fs::canonicalize({
        std::fs::create_dir_all(&study.store_dir)?;
        &study.store_dir
    })?;
    let study_abs = std::fs::canonicalize(&study.file)?;
    let stamp = chrono::Utc::now().format("%Y%m%dT%H%M%S");
    let dir = store.join("slurm").join(format!("{}-{stamp}-{}", study.name, std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut opts = String::new();
    if let Some(p) = &o.partition {
        opts += &format!("#SBATCH --partition={p}\n");
    }
    if let Some(t) = &o.time {
        opts += &format!("#SBATCH --time={t}\n");
    }
    let common = format!(
        "cd {cwd}\nexport MIDSOLE_ARTIFACTS={store}\nexport MIDSOLE_BIN={exe}\n",
        cwd = shell_quote(&cwd.display().to_string()),
        store = shell_quote(&store.display().to_string()),
        exe = shell_quote(&exe.display().to_string()),
    );
    let array = format!(
        "#!/bin/bash\n#SBATCH --job-name=midsole-solve\n#SBATCH --cpus-per-task={cpus}\n#SBATCH --output={dir}/solve-%a.out\n{opts}set -euo pipefail\n{common}export MIDSOLE_WORKERS=\"${{SLURM_CPUS_PER_TASK:-{cpus}}}\"\n{exe} run --study {study} --stage solve --shard \"$SLURM_ARRAY_TASK_ID/{n}\"\n",
        cpus = o.cpus_per_task,
        dir = dir.display(),
        exe = shell_quote(&exe.display().to_string()),
        study = shell_quote(&study_abs.display().to_string()),
        n = o.tasks,
    );
    let downstream = format!(
        "#!/bin/bash\n#SBATCH --job-name=midsole-study\n#SBATCH --output={dir}/study.out\n{opts}set -euo pipefail\n{common}{exe} run --study {study}\n",
        dir = dir.display(),
        exe = shell_quote(&exe.display().to_string()),
        study = shell_quote(&study_abs.display().to_string()),
    );
    std::fs::write(dir.join("solve_array.sbatch"), array)?;
    std::fs::write(dir.join("study.sbatch"), downstream)?;
    if o.dry_run {
        return Ok(format!("wrote {} (not submitted)", dir.display()));
    }
    let sbatch = |args: &[String]| -> Result<String> {
        let out = std::process::Command::new("sbatch")
            .args(args)
            .output()
            .context("cannot run sbatch (is SLURM installed?)")?;
        anyhow::ensure!(out.status.success(), "sbatch failed: {}", String::from_utf8_lossy(&out.stderr).trim());
        Ok(String::from_utf8_lossy(&out.stdout).trim().split(';').next().unwrap_or_default().to_string())
    };
    let array_id = sbatch(&[
        "--parsable".into(),
        format!("--array=0-{}", o.tasks.saturating_sub(1)),
        dir.join("solve_array.sbatch").display().to_string(),
    ])?;
    let study_id = sbatch(&[
        "--parsable".into(),
        format!("--dependency=afterok:{array_id}"),
        dir.join("study.sbatch").display().to_string(),
    ])?;
    std::fs::write(
        dir.join("jobs.json"),
        serde_json::to_vec_pretty(&serde_json::json!({"array": array_id, "study": study_id}))?,
    )?;
    Ok(format!(
        "submitted solve array {array_id} ({} tasks) and study job {study_id} (afterok); scripts and logs in {}",
        o.tasks,
        dir.display()
    ))
}

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

/// Which solve item `midsole export` reads.
#[derive(Debug, Clone, PartialEq)]
pub enum ItemSelector {
    /// The item with this content key.
    Key(String),
    /// The item of a runner, material (its name, any case) and W in the study's solve stage.
    Problem { runner: String, material: String, w: f64 },
}

/// The item key a selector names, from the study's solve stage table.
fn select_item(store: &Store, solve_key: &str, study: &Path, sel: &ItemSelector) -> Result<String> {
    use crate::stages::solve::record::SolveRow;
    let (runner, material, w) = match sel {
        ItemSelector::Key(k) => return Ok(k.clone()),
        ItemSelector::Problem { runner, material, w } => (runner, material, *w),
    };
    let solve = store.lookup("solve", false, solve_key)?.with_context(|| {
        format!(
            "the solve stage of {} has not finished in {} (run `midsole run --study {} --stage solve`, or give --item KEY)",
            study.display(),
            store.root().display(),
            study.display()
        )
    })?;
    let rows: Vec<SolveRow> = solve.table("solves")?.rows()?;
    rows.iter()
        .find(|r| &r.runner == runner && r.material.to_string().eq_ignore_ascii_case(material) && r.w == w)
        .map(|r| r.item_key.clone())
        .with_context(|| {
            let have: BTreeSet<String> =
                rows.iter().map(|r| format!("{} {} W={}", r.runner, r.material, r.w)).collect();
            format!(
                "no solve item for runner {runner}, material {material}, W = {w} in {}; solved: {}",
                study.display(),
                have.into_iter().collect::<Vec<_>>().join(", ")
            )
        })
}

/// `midsole export opensim`: write the OpenSim files of one solve item into `out`
/// (see `export::opensim`).
pub fn export_opensim(study_file: &Path, sel: &ItemSelector, out: &Path) -> Result<String> {
    use crate::export::opensim::{ExportInfo, Stride, export_files, write_files};
    use crate::stages::solve::item::read_solution;
    let (study, config) = stages::load_study(study_file)?;
    let plan = stages::registry().plan(&study, &config)?;
    let key_of = |stage: &str| plan.iter().find(|p| p.stage == stage).map(|p| p.key.clone()).expect("stage is planned");
    let store = Store::open(&study.store_dir)?;
    let item_key = select_item(&store, &key_of("solve"), study_file, sel)?;
    let item = store.lookup("solve", true, &item_key)?.with_context(|| {
        format!("solve item {item_key} is not in {} (or failed hash verification)", store.root().display())
    })?;
    let rec: crate::stages::solve::SolveRecord = item.json("record")?;
    let sol = read_solution(&item.table("solution")?)?;
    let cohort = store
        .lookup("cohort", false, &key_of("cohort"))?
        .with_context(|| format!("the cohort stage of {} has not run here", study_file.display()))?;
    let muscles = stages::cohort::muscles_by_runner(&cohort)?
        .remove(&rec.runner)
        .with_context(|| format!("runner {} of item {item_key} is not in the study's cohort", rec.runner))?;
    // The same instantiation as the solve stage (stages::solve::inputs::SolveInputs::model),
    // with the contact parameters the item was solved with.
    let params = crate::model::ModelDefaults::builtin().instantiate(
        rec.height,
        rec.body_mass,
        muscles,
        rec.contact_rf,
        rec.contact_ff,
    );
    let stride = Stride::from_half_cycle(sol.duration, rec.speed, &sol.x, &sol.u)?;
    let info = ExportInfo {
        name: format!("{}_{}_W{}", rec.runner, rec.material, rec.w),
        description: vec![
            format!(
                "runner {} (subject {}, model {}), {:.3} m, {:.2} kg",
                rec.runner, rec.subject, rec.model_index, rec.height, rec.body_mass
            ),
            format!(
                "material {}, W = {}, N = {}, half cycle T = {:.4} s at {} m/s",
                rec.material, rec.w, rec.n_intervals, rec.duration, rec.speed
            ),
            format!(
                "solve item {item_key} ({}, {}passed the checks)",
                rec.status,
                if rec.success { "" } else { "NOT " }
            ),
            format!("study {}", study_file.display()),
        ],
    };
    let files = export_files(&params, &stride, &info)?;
    write_files(out, &files)?;
    Ok(format!(
        "wrote {} files for {} ({} nodes, a full stride) to {}: {}",
        files.len(),
        info.name,
        stride.n_nodes(),
        out.display(),
        files.iter().map(|f| f.name).collect::<Vec<_>>().join(", ")
    ))
}
