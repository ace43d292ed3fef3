//! The stage runner and artifact store on a small DAG of test stages:
//! raw → a → b → c (c caches per item), a → d.

use anyhow::Result;
use midsole::pipeline::{RawInput, Registry, RunCtx, Stage, Study, Table};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StudyS {
    name: String,
    artifacts: String,
}
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ASec {
    input_file: String,
    scale: f64,
}
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct BSec {
    offset: f64,
}
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CSec {
    items: Vec<i64>,
    #[serde(default)]
    fail_at: Option<i64>,
}
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Cfg {
    study: StudyS,
    a: ASec,
    b: BSec,
    c: CSec,
}

static ITEM_BUILDS: AtomicUsize = AtomicUsize::new(0);

struct A;
impl Stage<Cfg> for A {
    fn name(&self) -> &'static str {
        "a"
    }
    fn version(&self) -> &'static str {
        "1"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &[]
    }
    fn location_keys(&self) -> &'static [&'static str] {
        &["input_file"]
    }
    fn raw_inputs(&self, study: &Study, cfg: &Cfg) -> Result<Vec<RawInput>> {
        let path = study.resolve(&cfg.a.input_file);
        if !path.is_file() {
            return Err(study.key_error("a.input_file", format!("file {} not found", path.display())));
        }
        Ok(vec![RawInput { label: "numbers.txt".into(), path }])
    }
    fn run(&self, ctx: &mut RunCtx<'_>, cfg: &Cfg) -> Result<()> {
        let scale = cfg.a.scale;
        let text = std::fs::read_to_string(ctx.raw_path("numbers.txt")?)?;
        let v: Vec<f64> = text.split_whitespace().map(|s| s.parse::<f64>().unwrap() * scale).collect();
        ctx.out.write_table("values", &Table::new().with("v", v))
    }
}

struct B;
impl Stage<Cfg> for B {
    fn name(&self) -> &'static str {
        "b"
    }
    fn version(&self) -> &'static str {
        "1"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["a"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, cfg: &Cfg) -> Result<()> {
        let off = cfg.b.offset;
        let v: Vec<f64> = ctx.input("a")?.table("values")?.f64("v")?.iter().map(|x| x + off).collect();
        ctx.out.write_table("values", &Table::new().with("v", v))
    }
}

struct C;
impl Stage<Cfg> for C {
    fn name(&self) -> &'static str {
        "c"
    }
    fn version(&self) -> &'static str {
        "1"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["b"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, cfg: &Cfg) -> Result<()> {
        let cfg = &cfg.c;
        let b = ctx.input("b")?.clone();
        let base: f64 = b.table("values")?.f64("v")?.iter().sum();
        let mut out = vec![];
        for &i in &cfg.items {
            if cfg.fail_at == Some(i) {
                anyhow::bail!("simulated crash at item {i}");
            }
            let desc = serde_json::json!({"i": i, "b": b.manifest.key});
            let inputs = BTreeMap::from([("b".to_string(), b.manifest.key.clone())]);
            let a = ctx.cached_item(&format!("item-{i}"), &desc, inputs, |w| {
                ITEM_BUILDS.fetch_add(1, Ordering::SeqCst);
                w.write_table("r", &Table::new().with("x", vec![base * i as f64]))?;
                Ok(BTreeMap::new())
            })?;
            out.push(a.table("r")?.f64("x")?[0]);
        }
        ctx.out.write_table("sum", &Table::new().with("x", out))
    }
}

struct D;
impl Stage<Cfg> for D {
    fn name(&self) -> &'static str {
        "d"
    }
    fn version(&self) -> &'static str {
        "1"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["a"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, _cfg: &Cfg) -> Result<()> {
        let n = ctx.input("a")?.table("values")?.n_rows() as i64;
        ctx.out.write_table("n", &Table::new().with("n", vec![n]))
    }
}

fn registry() -> Registry<Cfg> {
    Registry::new(vec![Box::new(A), Box::new(B), Box::new(C), Box::new(D)]).unwrap()
}

fn write_study(dir: &Path, scale: f64, offset: f64, items: &[i64], fail_at: Option<i64>) -> std::path::PathBuf {
    std::fs::write(dir.join("numbers.txt"), "1 2 3\n").unwrap();
    let fail = fail_at.map(|f| format!("fail_at = {f}\n")).unwrap_or_default();
    let text = format!(
        "[study]\nname = \"t\"\nartifacts = \"store\"\n\n[a]\ninput_file = \"numbers.txt\"\nscale = {scale:?}\n\n[b]\noffset = {offset:?}\n\n[c]\nitems = {items:?}\n{fail}"
    );
    let p = dir.join("study.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn load(p: &Path) -> Result<(Study, Cfg)> {
    Study::load::<Cfg>(p)
}

#[test]
fn rerun_does_nothing_and_a_change_reruns_exactly_its_dependents() {
    let dir = tempfile::tempdir().unwrap();
    let reg = registry();
    let s = load(&write_study(dir.path(), 2.0, 1.0, &[1, 2], None)).unwrap();
    let first = reg.run(&s.0, &s.1, None, false).unwrap();
    assert_eq!(first.ran, ["a", "b", "c", "d"]);
    assert_eq!(first.items_ran, 2);
    let second = reg.run(&s.0, &s.1, None, false).unwrap();
    assert_eq!(second.line(), "ran 0, reused 4");
    assert_eq!(second.items_ran + second.items_reused, 0);

    // Change b's parameter: b and c rerun, a and d are reused.
    let s2 = load(&write_study(dir.path(), 2.0, 5.0, &[1, 2], None)).unwrap();
    let third = reg.run(&s2.0, &s2.1, None, false).unwrap();
    assert_eq!(third.ran, ["b", "c"]);
    assert_eq!(third.reused, ["a", "d"]);
    let st = reg.status(&s.0, &s.1).unwrap();
    assert_eq!(st.iter().find(|x| x.stage == "b").unwrap().state, "fresh", "old key artifact still present");

    // Adding one item builds just that item.
    let s3 = load(&write_study(dir.path(), 2.0, 5.0, &[1, 2, 3], None)).unwrap();
    let fourth = reg.run(&s3.0, &s3.1, Some("c"), false).unwrap();
    assert_eq!(fourth.ran, ["c"]);
    assert_eq!((fourth.items_ran, fourth.items_reused), (1, 2));
    // `--stage d` needs only a.
    assert_eq!(reg.closure(Some("d")).unwrap(), ["a", "d"]);
    // Raw file content change reruns everything downstream of a.
    std::fs::write(dir.path().join("numbers.txt"), "1 2 4\n").unwrap();
    let s4 = load(&dir.path().join("study.toml")).unwrap();
    assert_eq!(reg.run(&s4.0, &s4.1, None, false).unwrap().ran, ["a", "b", "c", "d"]);
    // Force reruns only the target.
    assert_eq!(reg.run(&s4.0, &s4.1, Some("b"), true).unwrap().ran, ["b"]);
}

#[test]
fn location_keys_do_not_enter_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_study(dir.path(), 2.0, 1.0, &[1], None);
    let k1 = {
        let (s, c) = load(&p).unwrap();
        registry().plan(&s, &c).unwrap()[0].key.clone()
    };
    std::fs::create_dir(dir.path().join("elsewhere")).unwrap();
    std::fs::copy(dir.path().join("numbers.txt"), dir.path().join("elsewhere/n.txt")).unwrap();
    let text = std::fs::read_to_string(&p).unwrap().replace("\"numbers.txt\"", "\"elsewhere/n.txt\"");
    std::fs::write(&p, text).unwrap();
    let k2 = {
        let (s, c) = load(&p).unwrap();
        registry().plan(&s, &c).unwrap()[0].key.clone()
    };
    assert_eq!(k1, k2);
}

#[test]
fn corrupted_artifact_is_detected_and_rebuilt() {
    let dir = tempfile::tempdir().unwrap();
    let reg = registry();
    let s = load(&write_study(dir.path(), 1.0, 0.0, &[1], None)).unwrap();
    reg.run(&s.0, &s.1, None, false).unwrap();
    let key_b = reg.plan(&s.0, &s.1).unwrap()[1].key.clone();
    let f = dir.path().join("store/b").join(&key_b).join("values.parquet");
    let mut bytes = std::fs::read(&f).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0xff;
    std::fs::write(&f, &bytes).unwrap();
    let st = reg.status(&s.0, &s.1).unwrap();
    assert_ne!(st[1].state, "fresh");
    let again = reg.run(&s.0, &s.1, None, false).unwrap();
    assert_eq!(again.ran, ["b"], "only the corrupted stage is rebuilt (its dependents' keys are unchanged)");
    assert!(reg.status(&s.0, &s.1).unwrap().iter().all(|x| x.state == "fresh"));
}

#[test]
fn killed_run_resumes_from_the_last_finished_item() {
    let dir = tempfile::tempdir().unwrap();
    let reg = registry();
    let s = load(&write_study(dir.path(), 1.0, 0.0, &[1, 2, 3], Some(3))).unwrap();
    let before = ITEM_BUILDS.load(Ordering::SeqCst);
    assert!(reg.run(&s.0, &s.1, None, false).is_err());
    assert!(ITEM_BUILDS.load(Ordering::SeqCst) >= before + 2);
    let s = load(&write_study(dir.path(), 1.0, 0.0, &[1, 2, 3], None)).unwrap();
    let r = reg.run(&s.0, &s.1, Some("c"), false).unwrap();
    assert_eq!((r.items_ran, r.items_reused), (1, 2));
    // no temporary directories are left in the store
    for stage in ["a", "b", "c"] {
        for e in std::fs::read_dir(dir.path().join("store").join(stage)).unwrap() {
            assert!(!e.unwrap().file_name().to_string_lossy().starts_with(".tmp"));
        }
    }
}

#[test]
fn concurrent_runs_both_succeed_with_one_valid_artifact_per_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_study(dir.path(), 3.0, 1.0, &[1, 2, 3, 4], None);
    let handles: Vec<_> = (0..2)
        .map(|_| {
            let p = p.clone();
            std::thread::spawn(move || {
                {
                    let (s, c) = load(&p).unwrap();
                    registry().run(&s, &c, None, false)
                }
                .map(|r| r.line())
            })
        })
        .collect();
    for h in handles {
        h.join().unwrap().unwrap();
    }
    let s = load(&p).unwrap();
    for stage in ["a", "b", "c", "d"] {
        let n = std::fs::read_dir(dir.path().join("store").join(stage))
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name() != "items")
            .count();
        assert_eq!(n, 1, "stage {stage}");
    }
    assert!(registry().status(&s.0, &s.1).unwrap().iter().all(|x| x.state == "fresh"));
    assert_eq!(registry().run(&s.0, &s.1, None, false).unwrap().line(), "ran 0, reused 4");
}

#[test]
fn bad_study_files_name_file_line_or_key_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_study(dir.path(), 1.0, 0.0, &[1], None);
    let good = std::fs::read_to_string(&p).unwrap();
    let cases = [
        (good.replace("offset = 0.0", "offest = 0.0"), vec!["study.toml", "line 10", "offest"]),
        (good.replace("scale = 1.0", "scale = \"big\""), vec!["study.toml", "line 7", "scale"]),
    ];
    for (text, needles) in cases {
        std::fs::write(&p, text).unwrap();
        let e = format!("{:#}", load(&p).unwrap_err());
        for n in needles {
            assert!(e.contains(n), "`{n}` not in: {e}");
        }
    }
    // Missing input file: named with its key; nothing is written.
    std::fs::write(&p, good.replace("\"numbers.txt\"", "\"missing.txt\"")).unwrap();
    let s = load(&p).unwrap();
    let e = format!("{:#}", registry().run(&s.0, &s.1, None, false).unwrap_err());
    assert!(e.contains("a.input_file") && e.contains("missing.txt"), "{e}");
    assert!(!dir.path().join("store").exists(), "a failed plan must write nothing");
    // Unknown stage.
    std::fs::write(&p, &good).unwrap();
    let s = load(&p).unwrap();
    let e = format!("{:#}", registry().run(&s.0, &s.1, Some("fit"), false).unwrap_err());
    assert!(e.contains("unknown stage `fit`") && e.contains("a, b, c, d"), "{e}");
    assert!(!dir.path().join("store").exists());
}

#[test]
fn clean_removes_only_unreferenced_artifacts_and_audit_reaches_raw_files() {
    use midsole::pipeline::{Store, audit};
    let dir = tempfile::tempdir().unwrap();
    let reg = registry();
    let old = load(&write_study(dir.path(), 2.0, 1.0, &[1, 2], None)).unwrap();
    reg.run(&old.0, &old.1, None, false).unwrap();
    let new = load(&write_study(dir.path(), 2.0, 7.0, &[1, 2], None)).unwrap();
    reg.run(&new.0, &new.1, None, false).unwrap();
    let store = Store::open(dir.path().join("store")).unwrap();
    assert_eq!(store.keys("b").len(), 2);
    let mut keep: std::collections::BTreeMap<String, std::collections::BTreeSet<String>> = Default::default();
    for p in reg.plan(&new.0, &new.1).unwrap() {
        keep.entry(p.stage.to_string()).or_default().insert(p.key);
    }
    let removed = audit::clean_unreferenced(&store, &keep, false).unwrap();
    // the old b and c artifacts and the old c items go; everything current stays
    assert_eq!(removed.len(), 2 + 2, "{removed:?}");
    assert!(reg.status(&new.0, &new.1).unwrap().iter().all(|s| s.state == "fresh"));
    assert_eq!(reg.run(&new.0, &new.1, None, false).unwrap().line(), "ran 0, reused 4");
    // lineage of c: c, its items, b, a (with the raw file's hash)
    let c_key = reg.plan(&new.0, &new.1).unwrap()[2].key.clone();
    let nodes = audit::lineage(&store, &store.dir("c", false, &c_key)).unwrap();
    let stages: Vec<&str> = nodes.iter().map(|n| n.manifest.stage.as_str()).collect();
    assert!(stages.contains(&"a") && stages.contains(&"b"), "{stages:?}");
    let a = nodes.iter().find(|n| n.manifest.stage == "a").unwrap();
    assert_eq!(a.manifest.raw_files[0].label, "numbers.txt");
    assert_eq!(a.manifest.raw_files[0].sha256, midsole::pipeline::hash::sha256_hex(b"1 2 3\n"));
    assert!(audit::render(&nodes).contains("raw numbers.txt"));
    // a key prefix resolves; an unknown key is an error naming it
    assert_eq!(audit::resolve(&store, &c_key[..10]).unwrap(), store.dir("c", false, &c_key));
    assert!(audit::resolve(&store, "deadbeef00").unwrap_err().to_string().contains("deadbeef00"));
}
