//! Stages, their content keys and the runner that executes a study's DAG.
//!
//! Content key of a stage artifact = SHA-256 of the canonical JSON of
//! `{stage, version, config, inputs: {stage: key}, raw: [{label, sha256}]}`.
//! `config` is the stage's own section minus keys that only say *where* raw
//! files are (`Stage::location_keys`), because those files enter by content.
//! Per-item artifacts (`RunCtx::cached_item`) are keyed the same way from the
//! item's own description, so adding one runner only builds what is new.

use super::hash::{content_key, sha256_file};
use super::store::{Artifact, Builder, Health, ItemProblem, RawFile, Spec, Store};
use super::study::Study;
use anyhow::{Context, Result, anyhow, bail};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

/// A raw input file: a logical label and where it is read from.
#[derive(Debug, Clone)]
pub struct RawInput {
    pub label: String,
    pub path: PathBuf,
}

/// One step of the pipeline. Implementations are pure functions of their
/// config section, their input artifacts, their raw files and their code
/// version (bump `version` whenever the output for the same inputs changes).
///
/// `C` is the study's typed configuration: a stage reads its section from it
/// directly (never by name from JSON). The key hashes the same section as
/// serialized in `Study::sections`, which is the serialization of `C`.
pub trait Stage<C>: Send + Sync {
    fn name(&self) -> &'static str;
    fn version(&self) -> &'static str;
    /// Upstream stages whose artifacts this stage reads.
    fn inputs(&self) -> &'static [&'static str];
    /// Keys of the config section that only locate raw files; excluded from the key.
    fn location_keys(&self) -> &'static [&'static str] {
        &[]
    }
    /// What of the study's data outside the stage's section (e.g. catalogue
    /// values) changes the stage's output; it enters the key as `config.catalogue`.
    /// `Null` (the default) adds nothing.
    fn key_extra(&self, _config: &C) -> Result<serde_json::Value> {
        Ok(serde_json::Value::Null)
    }
    /// Raw files read by the stage, hashed by content. Errors name the study key.
    fn raw_inputs(&self, _study: &Study, _config: &C) -> Result<Vec<RawInput>> {
        Ok(vec![])
    }
    /// Checks that need more than the config and the raw files' presence, run
    /// for every stage that is about to be built, before any stage is built, so
    /// that a study refused for its inputs writes nothing.
    fn preflight(&self, _study: &Study, _config: &C) -> Result<()> {
        Ok(())
    }
    /// Build the artifact.
    fn run(&self, ctx: &mut RunCtx<'_>, config: &C) -> Result<()>;
}

/// Everything a stage's key is made of, computed without running anything.
#[derive(Debug, Clone)]
pub struct Planned {
    pub stage: &'static str,
    pub key: String,
    pub spec: Spec,
    raw_paths: Vec<PathBuf>,
}

/// The ordered list of stages of a study.
pub struct Registry<C> {
    stages: Vec<Box<dyn Stage<C>>>,
}

/// Outcome of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunSummary {
    pub ran: Vec<String>,
    pub reused: Vec<String>,
    pub items_ran: usize,
    pub items_reused: usize,
}

impl RunSummary {
    pub fn line(&self) -> String {
        let items = if self.items_ran + self.items_reused > 0 {
            format!("; items: solved {}, reused {}", self.items_ran, self.items_reused)
        } else {
            String::new()
        };
        format!("ran {}, reused {}{items}", self.ran.len(), self.reused.len())
    }
}

/// Per-stage state reported by `midsole status`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StageStatus {
    pub stage: String,
    pub key: String,
    /// `fresh` (artifact for the current key exists and verifies, and so do the
    /// items it was assembled from), `partial` (it verifies but some of its items
    /// are missing or damaged: a run re-solves them), `damaged` (it fails
    /// verification: a run rebuilds it), `stale` (only artifacts for other keys
    /// exist) or `missing`.
    pub state: String,
    pub rows: Option<u64>,
    pub seconds: Option<f64>,
    /// What is wrong, for `partial` and `damaged`; for a stage built in parts (the solve
    /// stage) also its progress, `k of n problems done`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

/// Context handed to `Stage::run`.
pub struct RunCtx<'a> {
    pub study: &'a Study,
    pub store: &'a Store,
    pub stage: &'static str,
    pub version: &'static str,
    inputs: BTreeMap<String, Artifact>,
    raw: Vec<(RawFile, PathBuf)>,
    pub out: Builder,
    items: BTreeMap<String, String>,
    notes: BTreeMap<String, serde_json::Value>,
    pub items_ran: usize,
    pub items_reused: usize,
}

impl<'a> RunCtx<'a> {
    /// The verified artifact of an upstream stage.
    pub fn input(&self, stage: &str) -> Result<&Artifact> {
        self.inputs.get(stage).ok_or_else(|| anyhow!("stage `{}` did not declare input `{stage}`", self.stage))
    }

    /// Path of a raw input by label.
    pub fn raw_path(&self, label: &str) -> Result<&std::path::Path> {
        self.raw
            .iter()
            .find(|(r, _)| r.label == label)
            .map(|(_, p)| p.as_path())
            .ok_or_else(|| anyhow!("stage `{}` has no raw input `{label}`", self.stage))
    }

    /// All raw inputs (label, path) in declaration order.
    pub fn raw_files(&self) -> impl Iterator<Item = (&str, &std::path::Path)> {
        self.raw.iter().map(|(r, p)| (r.label.as_str(), p.as_path()))
    }

    /// Record a fact in the manifest.
    pub fn note(&mut self, key: &str, value: impl Serialize) {
        self.notes.insert(key.to_string(), serde_json::to_value(value).unwrap_or(serde_json::Value::Null));
    }

    /// Record that this artifact was assembled from an item artifact.
    pub fn record_item(&mut self, id: &str, key: &str) {
        self.items.insert(id.to_string(), key.to_string());
    }

    /// Per-item caching: return the item artifact for `(id, description)`,
    /// building it with `build` only when no valid one exists.
    pub fn cached_item(
        &mut self,
        id: &str,
        description: &serde_json::Value,
        inputs: BTreeMap<String, String>,
        build: impl FnOnce(&mut Builder) -> Result<BTreeMap<String, serde_json::Value>>,
    ) -> Result<Artifact> {
        let (a, built) = cached_item(self.store, self.stage, self.version, id, description, inputs, build)?;
        if built {
            self.items_ran += 1
        } else {
            self.items_reused += 1
        }
        self.record_item(id, &a.manifest.key);
        Ok(a)
    }
}

/// Key of an item artifact.
pub fn item_key(stage: &str, version: &str, id: &str, description: &serde_json::Value) -> Result<String> {
    content_key(&serde_json::json!({"stage": stage, "version": version, "item": id, "config": description}))
}

/// Per-item caching usable outside a `RunCtx` (e.g. in worker processes).
/// Returns the artifact and whether it was built now.
pub fn cached_item(
    store: &Store,
    stage: &str,
    version: &str,
    id: &str,
    description: &serde_json::Value,
    inputs: BTreeMap<String, String>,
    build: impl FnOnce(&mut Builder) -> Result<BTreeMap<String, serde_json::Value>>,
) -> Result<(Artifact, bool)> {
    let key = item_key(stage, version, id, description)?;
    if let Some(a) = store.lookup(stage, true, &key)? {
        return Ok((a, false));
    }
    let mut b = store.begin(stage, true)?;
    let notes = match build(&mut b) {
        Ok(n) => n,
        Err(e) => {
            store.abort(b);
            return Err(e);
        }
    };
    let spec = Spec {
        stage: stage.to_string(),
        item: Some(id.to_string()),
        key,
        version: version.to_string(),
        config: description.clone(),
        inputs,
        raw_files: vec![],
    };
    Ok((store.commit(b, spec, BTreeMap::new(), notes)?, true))
}

fn strip_keys(config: &serde_json::Value, keys: &[&str]) -> serde_json::Value {
    match config {
        serde_json::Value::Object(m) => serde_json::Value::Object(
            m.iter().filter(|(k, _)| !keys.contains(&k.as_str())).map(|(k, v)| (k.clone(), v.clone())).collect(),
        ),
        v => v.clone(),
    }
}

impl<C> Registry<C> {
    pub fn new(stages: Vec<Box<dyn Stage<C>>>) -> Result<Registry<C>> {
        let mut seen = BTreeSet::new();
        for s in &stages {
            for i in s.inputs() {
                if !seen.contains(i) {
                    bail!("stage `{}` reads `{i}`, which is not registered before it", s.name());
                }
            }
            if !seen.insert(s.name()) {
                bail!("stage `{}` registered twice", s.name());
            }
        }
        Ok(Registry { stages })
    }

    pub fn names(&self) -> Vec<&'static str> {
        self.stages.iter().map(|s| s.name()).collect()
    }

    pub fn get(&self, name: &str) -> Result<&dyn Stage<C>> {
        self.stages
            .iter()
            .find(|s| s.name() == name)
            .map(|b| b.as_ref())
            .ok_or_else(|| anyhow!("unknown stage `{name}` (stages: {})", self.names().join(", ")))
    }

    /// The stage and all its ancestors, in registration (topological) order.
    pub fn closure(&self, target: Option<&str>) -> Result<Vec<&'static str>> {
        let Some(t) = target else { return Ok(self.names()) };
        let mut need: BTreeSet<&'static str> = BTreeSet::new();
        let mut stack = vec![self.get(t)?.name()];
        while let Some(n) = stack.pop() {
            if need.insert(n) {
                stack.extend(self.get(n)?.inputs().iter().copied());
            }
        }
        Ok(self.names().into_iter().filter(|n| need.contains(n)).collect())
    }

    /// Compute the keys of every stage (all raw files hashed, nothing run, nothing written).
    pub fn plan(&self, study: &Study, config: &C) -> Result<Vec<Planned>> {
        let mut keys: BTreeMap<&'static str, String> = BTreeMap::new();
        let mut out = Vec::new();
        for s in &self.stages {
            let mut section = strip_keys(study.section(s.name()), s.location_keys());
            let extra = s.key_extra(config)?;
            if !extra.is_null() {
                section = serde_json::json!({ "section": section, "catalogue": extra });
            }
            let mut raw_files = Vec::new();
            let mut raw_paths = Vec::new();
            for r in s.raw_inputs(study, config)? {
                let sha =
                    sha256_file(&r.path).with_context(|| format!("stage `{}`: raw input `{}`", s.name(), r.label))?;
                raw_files.push(RawFile { label: r.label, path: r.path.display().to_string(), sha256: sha });
                raw_paths.push(r.path);
            }
            let inputs: BTreeMap<String, String> =
                s.inputs().iter().map(|i| (i.to_string(), keys[i].clone())).collect();
            let raw_id: Vec<_> =
                raw_files.iter().map(|r| serde_json::json!({"label": r.label, "sha256": r.sha256})).collect();
            let key = content_key(&serde_json::json!({
                "stage": s.name(), "version": s.version(), "config": section, "inputs": inputs, "raw": raw_id,
            }))?;
            keys.insert(s.name(), key.clone());
            out.push(Planned {
                stage: s.name(),
                key: key.clone(),
                spec: Spec {
                    stage: s.name().to_string(),
                    item: None,
                    key,
                    version: s.version().to_string(),
                    config: section,
                    inputs,
                    raw_files,
                },
                raw_paths,
            });
        }
        Ok(out)
    }

    /// Run `target` (or every stage) and whatever it needs. `force` rebuilds the
    /// target stage (all stages when no target is given) even if cached.
    pub fn run(&self, study: &Study, config: &C, target: Option<&str>, force: bool) -> Result<RunSummary> {
        let plan = self.plan(study, config)?;
        let needed = self.closure(target)?;
        let store = Store::open(&study.store_dir)?;
        // Builds of killed runs (or of a full disk) are never finished by anyone.
        for d in store.remove_stale_temporaries() {
            eprintln!("removed stale temporary {}", d.display());
        }
        let mut built: BTreeMap<&'static str, Artifact> = BTreeMap::new();
        let mut summary = RunSummary::default();
        for p in plan.iter().filter(|p| needed.contains(&p.stage)) {
            let forced = force && target.is_none_or(|t| t == p.stage);
            if forced || store.lookup(p.stage, false, &p.key)?.is_none() {
                self.get(p.stage)?.preflight(study, config).with_context(|| format!("stage `{}`", p.stage))?;
            }
        }
        for p in plan.iter().filter(|p| needed.contains(&p.stage)) {
            let stage = self.get(p.stage)?;
            let mut forced = force && target.is_none_or(|t| t == p.stage);
            if !forced && let Some(a) = store.lookup(p.stage, false, &p.key)? {
                let bad = store.unusable_items(&a.manifest);
                if bad.is_empty() {
                    summary.reused.push(p.stage.to_string());
                    built.insert(p.stage, a);
                    continue;
                }
                // The stage's own files verify but items it was assembled from are gone
                // or altered: move the damaged ones aside and rebuild the stage, which
                // rebuilds exactly those items (their keys are unchanged).
                eprintln!(
                    "warning: stage {}: {} of its {} items are missing or damaged; rebuilding them",
                    p.stage,
                    bad.len(),
                    a.manifest.items.len()
                );
                for (id, why) in &bad {
                    eprintln!("  {id}: {why}");
                    if let Some(key) = a.manifest.items.get(id) {
                        store.lookup(p.stage, true, key)?; // moves a damaged item to the trash
                    }
                }
                forced = true;
            }
            eprintln!("running {} ({})", p.stage, &p.key[..12]);
            let inputs: BTreeMap<String, Artifact> =
                stage.inputs().iter().map(|i| (i.to_string(), built[i].clone())).collect();
            let mut ctx = RunCtx {
                study,
                store: &store,
                stage: p.stage,
                version: stage.version(),
                inputs,
                raw: p.spec.raw_files.iter().cloned().zip(p.raw_paths.iter().cloned()).collect(),
                out: store.begin(p.stage, false)?,
                items: BTreeMap::new(),
                notes: BTreeMap::new(),
                items_ran: 0,
                items_reused: 0,
            };
            if let Err(e) = stage.run(&mut ctx, config) {
                store.abort(ctx.out);
                return Err(e.context(format!("stage `{}` failed", p.stage)));
            }
            summary.items_ran += ctx.items_ran;
            summary.items_reused += ctx.items_reused;
            let RunCtx { out, items, notes, .. } = ctx;
            if forced {
                // A forced rebuild (or one for missing items) replaces the existing artifact of this key.
                let dir = store.dir(p.stage, false, &p.key);
                if dir.exists() {
                    let trash = store.root().join(".trash");
                    std::fs::create_dir_all(&trash)?;
                    let _ = std::fs::rename(&dir, trash.join(format!("{}-forced-{}", p.key, std::process::id())));
                }
            }
            let a = store.commit(out, p.spec.clone(), items, notes)?;
            summary.ran.push(p.stage.to_string());
            built.insert(p.stage, a);
        }
        Ok(summary)
    }

    /// Per-stage status of a study.
    pub fn status(&self, study: &Study, config: &C) -> Result<Vec<StageStatus>> {
        let plan = self.plan(study, config)?;
        // Read-only: a status command reports and changes nothing (no trash, no folders).
        let store = Store::at(&study.store_dir);
        let mut v = Vec::new();
        for p in plan {
            let (state, rows, seconds, detail) = match store.check(p.stage, false, &p.key) {
                Health::Valid(m) => {
                    let bad = store.unusable_items(&m);
                    let detail = (!bad.is_empty()).then(|| {
                        let damaged = bad.iter().filter(|(_, why)| matches!(why, ItemProblem::Damaged(..))).count();
                        format!(
                            "{} of {} items unusable ({} missing, {damaged} damaged): {}",
                            bad.len(),
                            m.items.len(),
                            bad.len() - damaged,
                            bad.iter().map(|(id, _)| id.as_str()).collect::<Vec<_>>().join(", ")
                        )
                    });
                    let state = if detail.is_some() { "partial" } else { "fresh" };
                    (state, Some(m.rows()), Some(m.wall_seconds), detail)
                }
                Health::Damaged(why) => ("damaged", None, None, Some(why)),
                Health::Missing if !store.keys(p.stage).is_empty() => ("stale", None, None, None),
                Health::Missing => ("missing", None, None, None),
            };
            v.push(StageStatus {
                stage: p.stage.to_string(),
                key: p.key,
                state: state.to_string(),
                rows,
                seconds,
                detail,
            });
        }
        Ok(v)
    }
}
