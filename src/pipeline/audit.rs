//! Lineage of an artifact back to raw files (`midsole audit`), and removal of
//! artifacts no study refers to (`midsole clean --unreferenced`).

use super::store::{Manifest, Store};
use anyhow::{Result, anyhow, bail};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// One artifact in a lineage, with the keys of what it was made from.
#[derive(Debug, Clone, Serialize)]
pub struct LineageNode {
    pub depth: usize,
    pub dir: String,
    pub manifest: Manifest,
}

/// Resolve a key (full or a unique prefix of at least 8 hex digits) or a path
/// inside an artifact directory to that artifact's directory.
pub fn resolve(store: &Store, key_or_path: &str) -> Result<PathBuf> {
    let p = Path::new(key_or_path);
    if p.exists() {
        let mut cur = if p.is_dir() { p.to_path_buf() } else { p.parent().unwrap_or(p).to_path_buf() };
        loop {
            if cur.join("manifest.json").is_file() {
                return Ok(cur);
            }
            if !cur.pop() {
                bail!("{key_or_path} is not inside an artifact (no manifest.json above it)");
            }
        }
    }
    if key_or_path.len() < 8 || !key_or_path.chars().all(|c| c.is_ascii_hexdigit()) {
        bail!("`{key_or_path}` is neither an existing path nor a content key (hex, at least 8 digits)");
    }
    let mut hits = Vec::new();
    for stage in store.stages() {
        for (item, keys) in [(false, store.keys(&stage)), (true, store.item_keys(&stage))] {
            for k in keys.into_iter().filter(|k| k.starts_with(key_or_path)) {
                hits.push(store.dir(&stage, item, &k));
            }
        }
    }
    match hits.len() {
        0 => bail!("no artifact with key {key_or_path} in {}", store.root().display()),
        1 => Ok(hits.pop().unwrap()),
        n => bail!("key prefix {key_or_path} is ambiguous ({n} artifacts)"),
    }
}

/// Depth-first lineage, each artifact listed once (verified on the way).
pub fn lineage(store: &Store, dir: &Path) -> Result<Vec<LineageNode>> {
    let mut out = Vec::new();
    let mut seen = BTreeSet::new();
    walk(store, dir, 0, &mut seen, &mut out)?;
    Ok(out)
}

fn walk(
    store: &Store,
    dir: &Path,
    depth: usize,
    seen: &mut BTreeSet<PathBuf>,
    out: &mut Vec<LineageNode>,
) -> Result<()> {
    if !seen.insert(dir.to_path_buf()) {
        return Ok(());
    }
    let manifest = store.verify(dir).map_err(|e| anyhow!("{}: {e:#}", dir.display()))?;
    out.push(LineageNode { depth, dir: dir.display().to_string(), manifest: manifest.clone() });
    for (stage, key) in &manifest.inputs {
        // An input is a stage's artifact or one of its items (a sensitivity item
        // reads one solve item).
        let d = [store.dir(stage, false, key), store.dir(stage, true, key)].into_iter().find(|d| d.exists());
        match d {
            Some(d) => walk(store, &d, depth + 1, seen, out)?,
            None => bail!("input {stage}/{key} of {} is missing from the store", dir.display()),
        }
    }
    for key in manifest.items.values() {
        let d = store.dir(&manifest.stage, true, key);
        if d.exists() {
            walk(store, &d, depth + 1, seen, out)?;
        }
    }
    Ok(())
}

/// Human-readable lineage.
pub fn render(nodes: &[LineageNode]) -> String {
    let mut s = String::new();
    for n in nodes {
        let ind = "  ".repeat(n.depth);
        let m = &n.manifest;
        let what = match &m.item {
            Some(i) => format!("{} item {i}", m.stage),
            None => m.stage.clone(),
        };
        s += &format!(
            "{ind}{what}  key {}  (version {}, built {}, {:.1} s",
            m.key, m.version, m.started_at, m.wall_seconds
        );
        if let Some(c) = &m.git_commit {
            s += &format!(", commit {}", &c[..c.len().min(12)]);
        }
        s += ")\n";
        s += &format!("{ind}  config: {}\n", serde_json::to_string(&m.config).unwrap_or_default());
        for r in &m.raw_files {
            s += &format!("{ind}  raw {}  sha256 {}  ({})\n", r.label, r.sha256, r.path);
        }
        for o in &m.outputs {
            let rows = o.rows.map(|r| format!(", {r} rows")).unwrap_or_default();
            s += &format!("{ind}  out {}  sha256 {}{rows}\n", o.file, o.sha256);
        }
        if !m.notes.is_empty() {
            s += &format!("{ind}  notes: {}\n", serde_json::to_string(&m.notes).unwrap_or_default());
        }
    }
    s
}

/// Remove every artifact whose key is not in `keep` (stage keys), keeping the
/// items those artifacts were assembled from. Returns the removed directories.
pub fn clean_unreferenced(
    store: &Store,
    keep: &BTreeMap<String, BTreeSet<String>>,
    dry_run: bool,
) -> Result<Vec<PathBuf>> {
    let mut keep_items: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (stage, keys) in keep {
        for k in keys {
            if let Ok(m) = store.verify(&store.dir(stage, false, k)) {
                keep_items.entry(stage.clone()).or_default().extend(m.items.values().cloned());
            }
        }
    }
    let mut removed = Vec::new();
    let empty = BTreeSet::new();
    for stage in store.stages() {
        let k = keep.get(&stage).unwrap_or(&empty);
        let ki = keep_items.get(&stage).unwrap_or(&empty);
        for key in store.keys(&stage).into_iter().filter(|x| !k.contains(x)) {
            removed.push(store.dir(&stage, false, &key));
        }
        for key in store.item_keys(&stage).into_iter().filter(|x| !ki.contains(x)) {
            removed.push(store.dir(&stage, true, &key));
        }
    }
    if !dry_run {
        for d in &removed {
            std::fs::remove_dir_all(d)?;
        }
        let _ = std::fs::remove_dir_all(store.root().join(".trash"));
    }
    Ok(removed)
}
