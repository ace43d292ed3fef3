//! Command implementations behind the `midsole` binary (the binary only parses
//! arguments). Each returns what it printed so tests can call it.

use crate::pipeline::{Store, audit};
use crate::stages;
use anyhow::{Context, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// `midsole run`: run a stage and what it needs; returns the summary line.
pub fn run(study_file: &Path, stage: Option<&str>, force: bool) -> Result<String> {
    let (study, _) = stages::load_study(study_file)?;
    let reg = stages::registry();
    if let Some(s) = stage {
        reg.get(s)?;
    }
    let summary = reg.run(&study, stage, force)?;
    let mut out = summary.line();
    // A run that includes the report ends with its path and the headline numbers.
    if reg.closure(stage)?.contains(&"report") {
        let plan = reg.plan(&study)?;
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

/// `midsole status`.
pub fn status(study_file: &Path, json: bool) -> Result<String> {
    let (study, _) = stages::load_study(study_file)?;
    let st = stages::registry().status(&study)?;
    if json {
        return Ok(serde_json::to_string_pretty(&st)?);
    }
    let mut s = format!("{:<16} {:<66} {:<8} {:>8} {:>9}\n", "stage", "key", "state", "rows", "seconds");
    for x in st {
        let rows = x.rows.map(|r| r.to_string()).unwrap_or_else(|| "-".into());
        let secs = x.seconds.map(|r| format!("{r:.2}")).unwrap_or_else(|| "-".into());
        s += &format!("{:<16} {:<66} {:<8} {:>8} {:>9}\n", x.stage, x.key, x.state, rows, secs);
    }
    Ok(s.trim_end().to_string())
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
    for f in &files {
        let (study, _) = stages::load_study(f)?;
        store_dir.get_or_insert_with(|| study.store_dir.clone());
        for p in reg.plan(&study)? {
            keep.entry(p.stage.to_string()).or_default().insert(p.key);
        }
    }
    let store_dir = store_dir.ok_or_else(|| anyhow::anyhow!("no study files in {}", studies_dir.display()))?;
    let store = Store::open(&store_dir)?;
    let removed = audit::clean_unreferenced(&store, &keep, dry_run)?;
    let verb = if dry_run { "would remove" } else { "removed" };
    Ok(format!("{verb} {} unreferenced artifacts from {}", removed.len(), store_dir.display()))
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
pub fn model_eval(runner: Option<&Path>, material: &str, state: &Path) -> Result<String> {
    use crate::model::{Model, ModelDefaults, NU, NX};
    let defaults = ModelDefaults::builtin();
    let params = match runner {
        None => defaults.default_model(1.80, 75.0, material)?,
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
            let r: RunnerFile =
                serde_json::from_str(&text).with_context(|| format!("{}: invalid runner file", p.display()))?;
            let mut m = defaults.default_model(r.height_m, r.mass_kg, material)?;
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
