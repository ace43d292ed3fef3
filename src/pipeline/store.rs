//! The content-addressed artifact store.
//!
//! Layout: `<root>/<stage>/<key>/` for stage artifacts and
//! `<root>/<stage>/items/<key>/` for per-item artifacts (e.g. one solved
//! optimal control problem). Each holds output files plus `manifest.json`.
//!
//! Safety: an artifact is built in a temporary directory next to its final
//! place, every file is fsynced, the manifest is written last, and the
//! directory is renamed into place (atomic on POSIX). Two processes building the
//! same key both succeed: the loser finds a valid artifact and discards its own.
//! On lookup every output file is re-hashed; a truncated or altered artifact is
//! moved to `<root>/.trash/` with a warning and rebuilt by the caller. Every read
//! of an output ([`Artifact::bytes`], `table`, `json`) hashes the bytes it returns
//! again, so a file changed after the lookup is never used. [`Store::check`] is
//! the read-only form of the lookup (for `status` and `plan`).
//!
//! Temporary build folders are named `.tmp-<pid>-<time>-<n>@<host>` and locked
//! (flock) by their builder while it lives, so that folders left by killed
//! processes can be told from those being built ([`Store::stale_temporaries`]).

use super::hash::{sha256_file, sha256_hex};
use super::table::Table;
use anyhow::{Context, Result, anyhow, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// One output file of an artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputFile {
    pub file: String,
    pub sha256: String,
    pub bytes: u64,
    /// Row count for tables, absent for other files.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub rows: Option<u64>,
}

/// A raw input file (outside the store), hashed by content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RawFile {
    /// Logical name (relative to the folder the stage reads from).
    pub label: String,
    /// Where it was read from at build time (informational, not part of the key).
    pub path: String,
    pub sha256: String,
}

/// `manifest.json`: how an artifact was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub stage: String,
    /// `None` for stage artifacts, the item id for per-item artifacts.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub item: Option<String>,
    pub key: String,
    pub version: String,
    /// Exactly what was hashed into `key` (besides the inputs below).
    pub config: serde_json::Value,
    /// Upstream stage artifacts: stage name → key.
    pub inputs: BTreeMap<String, String>,
    /// Per-item artifacts this artifact was assembled from: item id → key.
    #[serde(default)]
    pub items: BTreeMap<String, String>,
    pub raw_files: Vec<RawFile>,
    pub crate_version: String,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub git_commit: Option<String>,
    pub started_at: String,
    pub wall_seconds: f64,
    pub outputs: Vec<OutputFile>,
    /// Free-form facts the stage wants recorded (counts, statuses, …).
    #[serde(default)]
    pub notes: BTreeMap<String, serde_json::Value>,
}

impl Manifest {
    pub fn rows(&self) -> u64 {
        self.outputs.iter().filter_map(|o| o.rows).sum()
    }
}

/// A verified artifact on disk.
#[derive(Debug, Clone)]
pub struct Artifact {
    pub dir: PathBuf,
    pub manifest: Manifest,
}

impl Artifact {
    pub fn path(&self, file: &str) -> PathBuf {
        self.dir.join(file)
    }
    /// The bytes of output `file`, checked against the hash in the manifest (the
    /// lookup verified the artifact, but the file may have changed since).
    pub fn bytes(&self, file: &str) -> Result<Vec<u8>> {
        let o =
            self.manifest.outputs.iter().find(|o| o.file == file).ok_or_else(|| {
                anyhow!("artifact {}/{} has no output `{file}`", self.manifest.stage, self.manifest.key)
            })?;
        let p = self.dir.join(file);
        let bytes = std::fs::read(&p).with_context(|| format!("cannot read {}", p.display()))?;
        anyhow::ensure!(
            sha256_hex(&bytes) == o.sha256,
            "{} does not match its hash in the manifest (changed after it was verified)",
            p.display()
        );
        Ok(bytes)
    }
    /// Read the table `<name>.parquet` of this artifact (hash-checked).
    pub fn table(&self, name: &str) -> Result<Table> {
        let file = format!("{name}.parquet");
        let bytes = self.bytes(&file)?;
        Table::from_parquet_bytes(bytes, &self.dir.join(file).display().to_string())
    }
    /// Deserialize the JSON file `<name>.json` of this artifact (hash-checked).
    pub fn json<T: serde::de::DeserializeOwned>(&self, name: &str) -> Result<T> {
        let file = format!("{name}.json");
        let bytes = self.bytes(&file)?;
        serde_json::from_slice(&bytes).with_context(|| format!("{} is not valid", self.dir.join(file).display()))
    }
}

/// What a read-only check of an artifact found ([`Store::check`]).
#[derive(Debug, Clone)]
pub enum Health {
    /// Present, and every output matches its hash.
    Valid(Box<Manifest>),
    /// No folder for the key.
    Missing,
    /// Present but unusable, with the reason.
    Damaged(String),
}

/// Why an item listed by a stage artifact cannot be used.
#[derive(Debug, Clone, PartialEq)]
pub enum ItemProblem {
    /// The item's key has no folder.
    Missing(String),
    /// The item's key and why it fails verification.
    Damaged(String, String),
}

impl std::fmt::Display for ItemProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ItemProblem::Missing(key) => write!(f, "item {key} missing"),
            ItemProblem::Damaged(key, why) => write!(f, "item {key} damaged: {why}"),
        }
    }
}

/// Files being assembled for a new artifact (in a temporary directory).
pub struct Builder {
    tmp: PathBuf,
    /// The temporary folder opened and flock-ed while the build lives: tells
    /// [`Store::stale_temporaries`] that a live process owns it.
    _lock: Option<std::fs::File>,
    outputs: Vec<OutputFile>,
    started: Instant,
    started_at: String,
}

impl Builder {
    /// Write bytes as an output file (fsynced).
    pub fn write_bytes(&mut self, file: &str, bytes: &[u8], rows: Option<u64>) -> Result<()> {
        anyhow::ensure!(!file.contains('/') && file != "manifest.json", "invalid output file name `{file}`");
        anyhow::ensure!(!self.outputs.iter().any(|o| o.file == file), "output `{file}` written twice");
        write_synced(&self.tmp.join(file), bytes)?;
        self.outputs.push(OutputFile {
            file: file.to_string(),
            sha256: sha256_hex(bytes),
            bytes: bytes.len() as u64,
            rows,
        });
        Ok(())
    }

    /// Write a table as `<name>.parquet`.
    pub fn write_table(&mut self, name: &str, table: &Table) -> Result<()> {
        let bytes = table.to_parquet_bytes()?;
        self.write_bytes(&format!("{name}.parquet"), &bytes, Some(table.n_rows() as u64))
    }

    /// Write a serializable value as pretty `<name>.json`.
    pub fn write_json<T: Serialize>(&mut self, name: &str, value: &T) -> Result<()> {
        let mut bytes = serde_json::to_vec_pretty(value)?;
        bytes.push(b'\n');
        self.write_bytes(&format!("{name}.json"), &bytes, None)
    }

    pub fn tmp_dir(&self) -> &Path {
        &self.tmp
    }
}

/// Identity of an artifact to build: everything that goes into the manifest
/// except the outputs and timings.
#[derive(Debug, Clone)]
pub struct Spec {
    pub stage: String,
    pub item: Option<String>,
    pub key: String,
    pub version: String,
    pub config: serde_json::Value,
    pub inputs: BTreeMap<String, String>,
    pub raw_files: Vec<RawFile>,
}

/// The artifact store rooted at a directory.
pub struct Store {
    root: PathBuf,
    /// Directories verified by this process (hashing once per run is enough).
    verified: Mutex<BTreeMap<PathBuf, Manifest>>,
}

fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    f.write_all(bytes).with_context(|| format!("cannot write {}", path.display()))?;
    f.sync_all().with_context(|| format!("cannot sync {}", path.display()))?;
    Ok(())
}

fn sync_dir(dir: &Path) {
    // Persist the rename itself; failure to open a directory for sync is not fatal
    // on filesystems that do not support it.
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

fn unique_suffix() -> String {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
    format!("{}-{}-{}", std::process::id(), t, n)
}

/// Prefix of temporary build folders.
const TMP_PREFIX: &str = ".tmp-";

/// A name for a temporary folder or file under the store that
/// [`Store::stale_temporaries`] can tell from a live one once its writer is gone:
/// the writer's pid, a time and a counter, and this host.
pub fn temporary_name() -> String {
    format!("{TMP_PREFIX}{}@{}", unique_suffix(), host_name())
}

/// Remove a temporary left by a dead writer: a build folder or a cache's file.
pub fn remove_temporary(path: &Path) -> std::io::Result<()> {
    if path.is_dir() { std::fs::remove_dir_all(path) } else { std::fs::remove_file(path) }
}

/// This machine's host name (temporary folders of a shared store name their host).
fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname NUL-terminates within it.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return "localhost".into();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).replace(['@', '/'], "_")
}

/// Try to take the exclusive flock of `file` (blocking or not); true when held.
fn flock(file: &std::fs::File, wait: bool) -> bool {
    use std::os::fd::AsRawFd;
    let op = if wait { libc::LOCK_EX } else { libc::LOCK_EX | libc::LOCK_NB };
    // SAFETY: a valid open descriptor; flock has no memory effects.
    unsafe { libc::flock(file.as_raw_fd(), op) == 0 }
}

/// Whether a process with this pid runs on this machine (EPERM: exists, not ours).
/// A zombie (killed, not yet reaped by its new parent) does not count.
fn pid_alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    let exists = pid > 0
        && (unsafe { libc::kill(pid, 0) } == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM));
    let zombie = || {
        std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .ok()
            .and_then(|s| s.rsplit_once(')').map(|(_, rest)| rest.trim_start().starts_with('Z')))
            .unwrap_or(false)
    };
    exists && !zombie()
}

/// Whether a temporary folder named `name` was left by a process that is gone:
/// made on this host (or before folders named their host), its pid not running,
/// and nobody holding its lock.
fn temporary_is_stale(dir: &Path, name: &str) -> bool {
    let Some(rest) = name.strip_prefix(TMP_PREFIX) else { return false };
    let (ids, host) = match rest.split_once('@') {
        Some((ids, host)) => (ids, Some(host)),
        None => (rest, None),
    };
    if host.is_some_and(|h| h != host_name()) {
        return false; // another machine of a shared store: its processes cannot be seen from here
    }
    let pid: i32 = ids.split('-').next().and_then(|p| p.parse().ok()).unwrap_or(0);
    if pid_alive(pid) {
        return false;
    }
    match std::fs::File::open(dir) {
        Ok(f) => flock(&f, false),
        Err(_) => false,
    }
}

/// Sorted names of the sub-directories of `dir`, hidden ones (temporary builds,
/// trash) excluded; empty if `dir` does not exist.
fn list_dirs(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter(|e| e.path().is_dir())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| !n.starts_with('.'))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Current git commit of the working directory, if any (recorded, never hashed).
pub fn git_commit() -> Option<String> {
    static COMMIT: std::sync::OnceLock<Option<String>> = std::sync::OnceLock::new();
    COMMIT
        .get_or_init(|| {
            let out = std::process::Command::new("git").args(["rev-parse", "HEAD"]).output().ok()?;
            out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
        })
        .clone()
}

impl Store {
    pub fn open(root: impl Into<PathBuf>) -> Result<Store> {
        let root = root.into();
        std::fs::create_dir_all(&root).with_context(|| format!("cannot create artifact store {}", root.display()))?;
        Ok(Store { root, verified: Mutex::new(BTreeMap::new()) })
    }

    /// The store at `root` for reading only: nothing is created (commands that
    /// only report, such as `status` and `plan`, leave the disk as it was).
    pub fn at(root: impl Into<PathBuf>) -> Store {
        Store { root: root.into(), verified: Mutex::new(BTreeMap::new()) }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Directory of an artifact (whether or not it exists).
    pub fn dir(&self, stage: &str, item: bool, key: &str) -> PathBuf {
        if item { self.root.join(stage).join("items").join(key) } else { self.root.join(stage).join(key) }
    }

    /// Look an artifact up and verify every output hash. A corrupt artifact is
    /// moved to the trash with a warning and reported as absent.
    pub fn lookup(&self, stage: &str, item: bool, key: &str) -> Result<Option<Artifact>> {
        let dir = self.dir(stage, item, key);
        match self.check(stage, item, key) {
            Health::Valid(manifest) => Ok(Some(Artifact { dir, manifest: *manifest })),
            Health::Missing => Ok(None),
            Health::Damaged(why) => {
                self.discard_corrupt(&dir, &why)?;
                Ok(None)
            }
        }
    }

    /// [`Store::lookup`] without side effects: whether the artifact is there and
    /// verifies. A damaged one stays where it is.
    pub fn check(&self, stage: &str, item: bool, key: &str) -> Health {
        let dir = self.dir(stage, item, key);
        if !dir.exists() {
            return Health::Missing;
        }
        match self.verify(&dir) {
            Ok(m) if m.key == key && m.stage == stage => Health::Valid(Box::new(m)),
            Ok(_) => Health::Damaged("manifest names another stage or key".into()),
            Err(e) => Health::Damaged(format!("{e:#}")),
        }
    }

    /// The items a stage artifact was assembled from (its manifest's `items`)
    /// that are missing or damaged now, by item id. Read-only.
    pub fn unusable_items(&self, manifest: &Manifest) -> Vec<(String, ItemProblem)> {
        let mut bad = Vec::new();
        for (id, key) in &manifest.items {
            match self.check(&manifest.stage, true, key) {
                Health::Valid(_) => {}
                Health::Missing => bad.push((id.clone(), ItemProblem::Missing(key.clone()))),
                Health::Damaged(why) => bad.push((id.clone(), ItemProblem::Damaged(key.clone(), why))),
            }
        }
        bad
    }

    /// Temporary build folders (`<stage>/.tmp-*`, `<stage>/items/.tmp-*`) that no
    /// live process owns: left by killed runs or failed writes.
    pub fn stale_temporaries(&self) -> Vec<PathBuf> {
        let mut v = Vec::new();
        for stage in self.stages() {
            for parent in [self.root.join(&stage), self.root.join(&stage).join("items")] {
                let Ok(rd) = std::fs::read_dir(&parent) else { continue };
                for e in rd.filter_map(|e| e.ok()) {
                    let name = e.file_name().to_string_lossy().into_owned();
                    if e.path().is_dir() && temporary_is_stale(&e.path(), &name) {
                        v.push(e.path());
                    }
                }
            }
        }
        // The caches in hidden folders of the root (`ocp::ordering`'s `.orderings`) write
        // a file under a temporary name and rename it into place; a writer killed in
        // between leaves the temporary file.
        for cache in self.cache_folders() {
            let Ok(rd) = std::fs::read_dir(&cache) else { continue };
            for e in rd.filter_map(|e| e.ok()) {
                let name = e.file_name().to_string_lossy().into_owned();
                if e.path().is_file() && temporary_is_stale(&e.path(), &name) {
                    v.push(e.path());
                }
            }
        }
        v.sort();
        v
    }

    /// The hidden folders of the root that hold caches (not the trash, not a
    /// temporary build).
    fn cache_folders(&self) -> Vec<PathBuf> {
        let Ok(rd) = std::fs::read_dir(&self.root) else { return Vec::new() };
        let mut v: Vec<PathBuf> = rd
            .filter_map(|e| e.ok())
            .filter(|e| e.path().is_dir())
            .filter(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                n.starts_with('.') && n != ".trash" && !n.starts_with(TMP_PREFIX)
            })
            .map(|e| e.path())
            .collect();
        v.sort();
        v
    }

    /// Remove [`Store::stale_temporaries`]; returns what was removed.
    pub fn remove_stale_temporaries(&self) -> Vec<PathBuf> {
        let mut removed = self.stale_temporaries();
        removed.retain(|d| remove_temporary(d).is_ok());
        removed
    }

    /// Verify an artifact directory: parse its manifest and re-hash every output.
    pub fn verify(&self, dir: &Path) -> Result<Manifest> {
        if let Some(m) = self.verified.lock().unwrap().get(dir) {
            return Ok(m.clone());
        }
        let mpath = dir.join("manifest.json");
        let text = std::fs::read_to_string(&mpath).with_context(|| format!("missing {}", mpath.display()))?;
        let manifest: Manifest =
            serde_json::from_str(&text).with_context(|| format!("unreadable manifest {}", mpath.display()))?;
        for o in &manifest.outputs {
            let p = dir.join(&o.file);
            let h = sha256_file(&p).with_context(|| format!("output {} missing", o.file))?;
            if h != o.sha256 {
                bail!("output {} does not match its hash (altered or truncated)", o.file);
            }
        }
        self.verified.lock().unwrap().insert(dir.to_path_buf(), manifest.clone());
        Ok(manifest)
    }

    fn discard_corrupt(&self, dir: &Path, why: &str) -> Result<()> {
        eprintln!("warning: artifact {} is corrupt ({why}); it will be rebuilt", dir.display());
        self.verified.lock().unwrap().remove(dir);
        let trash = self.root.join(".trash");
        std::fs::create_dir_all(&trash)?;
        let name = format!("{}-{}", dir.file_name().unwrap_or_default().to_string_lossy(), unique_suffix());
        match std::fs::rename(dir, trash.join(name)) {
            Ok(()) => Ok(()),
            // Another process already moved (or replaced) it.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(e).with_context(|| format!("cannot move corrupt artifact {}", dir.display())),
        }
    }

    /// Start building an artifact in a fresh temporary directory.
    pub fn begin(&self, stage: &str, item: bool) -> Result<Builder> {
        let parent = if item { self.root.join(stage).join("items") } else { self.root.join(stage) };
        let tmp = parent.join(temporary_name());
        let mut attempt = 0;
        loop {
            std::fs::create_dir_all(&parent).with_context(|| format!("cannot create {}", parent.display()))?;
            match std::fs::create_dir(&tmp) {
                Ok(()) => break,
                // Another process's abort removed the (then empty) parent in between.
                Err(e) if e.kind() == std::io::ErrorKind::NotFound && attempt < 3 => attempt += 1,
                Err(e) => return Err(e).with_context(|| format!("cannot create {}", tmp.display())),
            }
        }
        // The lock lives as long as the builder; filesystems without flock still work.
        let lock = std::fs::File::open(&tmp).ok().filter(|f| flock(f, true));
        Ok(Builder {
            tmp,
            _lock: lock,
            outputs: vec![],
            started: Instant::now(),
            started_at: chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true),
        })
    }

    /// Finish an artifact: write its manifest and move it into place atomically.
    pub fn commit(
        &self,
        b: Builder,
        spec: Spec,
        items: BTreeMap<String, String>,
        notes: BTreeMap<String, serde_json::Value>,
    ) -> Result<Artifact> {
        let manifest = Manifest {
            stage: spec.stage.clone(),
            item: spec.item.clone(),
            key: spec.key.clone(),
            version: spec.version,
            config: spec.config,
            inputs: spec.inputs,
            items,
            raw_files: spec.raw_files,
            crate_version: env!("CARGO_PKG_VERSION").to_string(),
            git_commit: git_commit(),
            started_at: b.started_at.clone(),
            wall_seconds: b.started.elapsed().as_secs_f64(),
            outputs: b.outputs.clone(),
            notes,
        };
        let mut bytes = serde_json::to_vec_pretty(&manifest)?;
        bytes.push(b'\n');
        if let Err(e) = write_synced(&b.tmp.join("manifest.json"), &bytes) {
            // E.g. a full disk: leave no half-built folder behind.
            self.abort(b);
            return Err(e);
        }
        sync_dir(&b.tmp);
        let dest = self.dir(&spec.stage, spec.item.is_some(), &spec.key);
        for _attempt in 0..3 {
            match std::fs::rename(&b.tmp, &dest) {
                Ok(()) => {
                    sync_dir(dest.parent().unwrap());
                    self.verified.lock().unwrap().insert(dest.clone(), manifest.clone());
                    return Ok(Artifact { dir: dest, manifest });
                }
                Err(_) if dest.exists() => {
                    // Someone else produced this key concurrently: keep theirs if valid.
                    if let Some(a) = self.lookup(&spec.stage, spec.item.is_some(), &spec.key)? {
                        let _ = std::fs::remove_dir_all(&b.tmp);
                        return Ok(a);
                    }
                    // theirs was corrupt and has been moved away: retry the rename.
                }
                Err(e) => {
                    let _ = std::fs::remove_dir_all(&b.tmp);
                    return Err(e).with_context(|| format!("cannot move artifact into {}", dest.display()));
                }
            }
        }
        bail!("could not place artifact {}", dest.display())
    }

    /// Abandon a build (its temporary directory is removed, and the stage
    /// folders it created if nothing else is in them: a failed stage leaves no
    /// empty folder behind).
    pub fn abort(&self, b: Builder) {
        let _ = std::fs::remove_dir_all(&b.tmp);
        let mut dir = b.tmp.parent();
        while let Some(d) = dir {
            if d == self.root || std::fs::remove_dir(d).is_err() {
                break;
            }
            dir = d.parent();
        }
    }

    /// Keys present on disk for a stage (stage artifacts only).
    pub fn keys(&self, stage: &str) -> Vec<String> {
        list_dirs(&self.root.join(stage)).into_iter().filter(|n| n != "items").collect()
    }

    /// Item keys present on disk for a stage.
    pub fn item_keys(&self, stage: &str) -> Vec<String> {
        list_dirs(&self.root.join(stage).join("items"))
    }

    /// Stage names present in the store.
    pub fn stages(&self) -> Vec<String> {
        list_dirs(&self.root)
    }

    /// Find an artifact by key (stage or item) anywhere in the store.
    pub fn find_key(&self, key: &str) -> Result<Option<Artifact>> {
        for stage in self.stages() {
            for item in [false, true] {
                if self.dir(&stage, item, key).is_dir() {
                    return self.lookup(&stage, item, key);
                }
            }
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(key: &str) -> Spec {
        Spec {
            stage: "demo".into(),
            item: None,
            key: key.into(),
            version: "1".into(),
            config: serde_json::json!({"a": 1}),
            inputs: BTreeMap::new(),
            raw_files: vec![],
        }
    }

    #[test]
    fn commit_verify_and_detect_corruption() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let mut b = store.begin("demo", false).unwrap();
        b.write_table("t", &Table::new().with("x", vec![1.0, 2.0])).unwrap();
        let a = store.commit(b, spec("k1"), BTreeMap::new(), BTreeMap::new()).unwrap();
        assert_eq!(a.manifest.rows(), 2);
        assert_eq!(a.table("t").unwrap().f64("x").unwrap(), &[1.0, 2.0]);
        // A fresh store instance (new process) re-verifies from disk.
        let store2 = Store::open(dir.path()).unwrap();
        assert!(store2.lookup("demo", false, "k1").unwrap().is_some());
        // Truncate the table: detected, moved to trash.
        std::fs::write(a.path("t.parquet"), b"PAR1").unwrap();
        let store3 = Store::open(dir.path()).unwrap();
        assert!(store3.lookup("demo", false, "k1").unwrap().is_none());
        assert!(!a.dir.exists());
        assert_eq!(std::fs::read_dir(dir.path().join(".trash")).unwrap().count(), 1);
    }

    #[test]
    fn an_aborted_build_leaves_no_empty_stage_folder() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let b = store.begin("demo", true).unwrap();
        assert!(dir.path().join("demo/items").is_dir());
        store.abort(b);
        assert!(!dir.path().join("demo").exists(), "left {:?}", std::fs::read_dir(dir.path()).unwrap().count());
        assert!(dir.path().exists(), "the store root itself stays");
    }

    #[test]
    fn reads_after_the_lookup_are_hash_checked_and_check_changes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let mut b = store.begin("demo", false).unwrap();
        b.write_table("t", &Table::new().with("x", vec![1.0, 2.0])).unwrap();
        b.write_json("r", &serde_json::json!({"a": 1})).unwrap();
        let a = store.commit(b, spec("k1"), BTreeMap::new(), BTreeMap::new()).unwrap();
        // Altered after the lookup verified it: every read refuses it.
        std::fs::write(a.path("r.json"), b"{\"a\": 2}\n").unwrap();
        let e = a.json::<serde_json::Value>("r").unwrap_err().to_string();
        assert!(e.contains("does not match its hash"), "{e}");
        // The read-only check reports it and leaves it in place.
        let fresh = Store::at(dir.path());
        assert!(matches!(fresh.check("demo", false, "k1"), Health::Damaged(_)));
        assert!(a.dir.exists() && !dir.path().join(".trash").exists());
        assert!(matches!(fresh.check("demo", false, "nope"), Health::Missing));
    }

    #[test]
    fn temporaries_of_live_builders_are_not_stale_and_those_of_dead_ones_are() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let live = store.begin("demo", true).unwrap();
        let dead = dir.path().join("demo").join(format!("{TMP_PREFIX}999999999-1-1@{}", host_name()));
        let elsewhere = dir.path().join("demo").join(format!("{TMP_PREFIX}999999999-1-2@another-host"));
        std::fs::create_dir_all(&dead).unwrap();
        std::fs::create_dir_all(&elsewhere).unwrap();
        assert_eq!(store.stale_temporaries(), vec![dead.clone()]);
        assert_eq!(store.remove_stale_temporaries(), vec![dead.clone()]);
        assert!(live.tmp_dir().exists() && elsewhere.exists() && !dead.exists());
        store.abort(live);
    }

    #[test]
    fn temporary_files_of_dead_cache_writers_are_stale_and_the_caches_files_are_not() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let cache = dir.path().join(".orderings");
        std::fs::create_dir_all(&cache).unwrap();
        let kept = cache.join("00ff.esmumps");
        let dead = cache.join(format!("{TMP_PREFIX}999999999-1-1@{}", host_name()));
        let live = cache.join(temporary_name());
        let elsewhere = cache.join(format!("{TMP_PREFIX}999999999-1-2@another-host"));
        for f in [&kept, &dead, &live, &elsewhere] {
            std::fs::write(f, b"x").unwrap();
        }
        // A file in the trash is not a cache's.
        std::fs::create_dir_all(dir.path().join(".trash")).unwrap();
        std::fs::write(dir.path().join(".trash").join(format!("{TMP_PREFIX}999999999-1-3@{}", host_name())), b"x")
            .unwrap();
        assert_eq!(store.stale_temporaries(), vec![dead.clone()]);
        assert_eq!(store.remove_stale_temporaries(), vec![dead.clone()]);
        assert!(kept.exists() && live.exists() && elsewhere.exists() && !dead.exists());
    }

    #[test]
    fn concurrent_commits_of_one_key_leave_one_valid_artifact() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let mut b1 = store.begin("demo", false).unwrap();
        let mut b2 = store.begin("demo", false).unwrap();
        b1.write_bytes("f.txt", b"same", None).unwrap();
        b2.write_bytes("f.txt", b"same", None).unwrap();
        store.commit(b1, spec("k"), BTreeMap::new(), BTreeMap::new()).unwrap();
        let a = store.commit(b2, spec("k"), BTreeMap::new(), BTreeMap::new()).unwrap();
        assert_eq!(std::fs::read(a.path("f.txt")).unwrap(), b"same");
        // no temporary directories left behind
        let left: Vec<_> = std::fs::read_dir(dir.path().join("demo")).unwrap().collect();
        assert_eq!(left.len(), 1);
    }
}
