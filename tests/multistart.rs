//! Multi-start (issue 18) end to end through the `midsole` binary on the CI-sized
//! study `pipeline/multistart-quick.toml` (subject 1, 2 runners, N = 50, W = 100,
//! K = 3 starts), in a fresh store. One expensive run; everything else reuses its
//! items:
//!
//! * K = 1 written out has the same stage keys as the study without the line, and
//!   its solve items are start 1's of the multi-start study (same keys, same
//!   results: its tests table equals the start-1-only summary of the K = 3 run);
//! * raising K solves only the new starts (`items: solved 4, reused 13`);
//! * the best-J selection (the cohort tests use the lowest-J valid solution of
//!   every runner and material) and the per-runner spread over the starts;
//! * the report's "Local minima" section with its figure and table.

mod common;

use midsole::pipeline::Table;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The quick multi-start study with `starts` replaced by `starts_line` (or removed
/// when empty), written to `dir/name` with absolute data and catalogue paths.
fn variant(dir: &Path, name: &str, starts_line: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("pipeline/multistart-quick.toml")).unwrap();
    assert!(text.contains("\nstarts = 3\n"), "the quick study has K = 3");
    let data = repo().join("../shared/data");
    let text = text
        .replace("\nstarts = 3\n", &format!("\n{starts_line}\n"))
        .replace("data_dir = \"../../shared/data\"", &format!("data_dir = {:?}", data.display().to_string()))
        .replace(
            "artifacts = \"../artifacts\"",
            &format!(
                "artifacts = \"../artifacts\"\ncatalogue = {:?}",
                repo().join("data/materials").display().to_string()
            ),
        );
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn run(store: &Path, study: &Path) -> String {
    let (ok, out, err) = common::midsole_in_store(store, &["run", "--study", &study.display().to_string()]);
    assert!(ok, "run {}:\n{out}\n{err}", study.display());
    out
}

/// Stage → key of `study` (`midsole status --json`).
fn stage_keys(store: &Path, study: &Path) -> BTreeMap<String, String> {
    let (ok, out, err) =
        common::midsole_in_store(store, &["status", "--study", &study.display().to_string(), "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    v.as_array()
        .unwrap()
        .iter()
        .map(|s| (s["stage"].as_str().unwrap().to_string(), s["key"].as_str().unwrap().to_string()))
        .collect()
}

fn table(store: &Path, stage: &str, key: &str, name: &str) -> Table {
    Table::read_parquet(&store.join(stage).join(key).join(format!("{name}.parquet"))).unwrap()
}

#[test]
fn multistart_quick_study() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("artifacts");
    let k3 = variant(tmp.path(), "k3.toml", "starts = 3");
    let out = run(&store, &k3);
    // 2 runners × 2 materials × 3 starts at one W, and the subject's generic solution.
    assert!(out.contains("items: solved 13, reused 0"), "{out}");
    let keys3 = stage_keys(&store, &k3);

    // K = 1: the same keys as the study without the line, start 1's items of K = 3.
    let k1 = variant(tmp.path(), "k1.toml", "starts = 1");
    let none = variant(tmp.path(), "none.toml", "");
    let keys1 = stage_keys(&store, &k1);
    assert_eq!(keys1, stage_keys(&store, &none));
    assert_ne!(keys1["solve"], keys3["solve"]);
    assert_eq!(keys1["cohort"], keys3["cohort"]);
    let out = run(&store, &k1);
    assert!(out.contains("items: solved 0, reused 5"), "{out}");
    let solves = |k: &BTreeMap<String, String>| table(&store, "solve", &k["solve"], "solves");
    let (s1, s3) = (solves(&keys1), solves(&keys3));
    assert_eq!(s1.str("item_key").unwrap(), s3.str("item_key").unwrap(), "start 1 = the study without multi-start");
    assert_eq!(s1.str("item").unwrap(), s3.str("item").unwrap());

    // The starts table: every start of every chain, start 1 with the ids of K = 1.
    let starts = table(&store, "solve", &keys3["solve"], "starts");
    assert_eq!(starts.n_rows(), 12);
    let ids = starts.str("item").unwrap();
    assert!(ids.iter().filter(|i| i.ends_with("/s3")).count() == 4, "{ids:?}");
    let (start, success) = (starts.i64("start").unwrap(), starts.bool("success").unwrap());
    let valid = success.iter().filter(|x| **x).count();
    assert!(valid >= 8, "{valid} of 12 solves passed the checks");

    // Best J: the tests of K = 3 use, per runner and material, the lowest-J valid start.
    let all = table(&store, "metabolics", &keys3["metabolics"], "start_measures");
    assert_eq!(all.n_rows(), 12);
    let (runner, material, objective, e_met, ok, key) = (
        all.str("runner").unwrap(),
        all.str("material").unwrap(),
        all.f64("objective").unwrap(),
        all.f64("e_met_j_per_kg_m").unwrap(),
        all.bool("success").unwrap(),
        all.str("item_key").unwrap(),
    );
    let start_of: BTreeMap<&str, i64> =
        starts.str("item_key").unwrap().iter().map(String::as_str).zip(start.iter().copied()).collect();
    let mut best: BTreeMap<(&str, &str), (f64, f64, i64)> = BTreeMap::new();
    for i in (0..all.n_rows()).filter(|&i| ok[i]) {
        let e = best.entry((runner[i].as_str(), material[i].as_str())).or_insert((f64::INFINITY, 0.0, 0));
        if objective[i] < e.0 {
            *e = (objective[i], e_met[i], start_of[key[i].as_str()]);
        }
    }
    let spread = table(&store, "statistics", &keys3["statistics"], "start_spread");
    assert_eq!(spread.n_rows(), 2, "2 runners at one W");
    let deltas = table(&store, "statistics", &keys3["statistics"], "deltas");
    let (d_runner, d_met) = (deltas.str("runner").unwrap(), deltas.f64("delta_E_met_pct").unwrap());
    for (i, r) in spread.str("runner").unwrap().iter().enumerate() {
        let (Some(s), Some(c)) = (best.get(&(r.as_str(), "soft")), best.get(&(r.as_str(), "control"))) else {
            continue;
        };
        let want = (s.1 / c.1 - 1.0) * 100.0;
        assert!((spread.f64("delta_best_pct").unwrap()[i] - want).abs() < 1e-9, "{r}");
        assert_eq!(spread.i64("best_start_material").unwrap()[i], s.2, "{r}");
        let k = d_runner.iter().position(|x| x == r).expect("a best-J pair in the deltas");
        assert!((d_met[k] - want).abs() < 1e-9, "{r}: the cohort test uses the best-J pair");
        let (lo, hi) = (spread.f64("delta_min_pct").unwrap()[i], spread.f64("delta_max_pct").unwrap()[i]);
        assert!(lo <= hi && spread.i64("n_starts").unwrap()[i] >= 1, "{r}: {lo} … {hi}");
    }
    // K = 1's cohort result is the start-1-only result of the multi-start summary.
    let summary = table(&store, "statistics", &keys3["statistics"], "multistart");
    assert_eq!(summary.n_rows(), 1);
    let tests1 = table(&store, "statistics", &keys1["statistics"], "tests");
    let e = tests1.str("measure").unwrap().iter().position(|m| m == "E_met").unwrap();
    let (a, b) = (tests1.f64("mean_delta_pct").unwrap()[e], summary.f64("start1_mean_pct").unwrap()[0]);
    assert!(a == b || (a.is_nan() && b.is_nan()), "K = 1 {a} vs start 1 of K = 3 {b}");

    // The report: the section, its figure and table (and none of it without multi-start).
    let html = std::fs::read_to_string(store.join("report").join(&keys3["report"]).join("report.html")).unwrap();
    assert!(html.contains("<h2>Local minima</h2>") || html.contains(">Local minima<"), "no section");
    assert!(html.contains("local_minima_soft_W100.svg") && html.contains("robust sign"));
    assert!(html.contains("S001-M00") && html.contains("S001-M01") && html.contains("start_spread.parquet"));
    let svg = std::fs::read_to_string(store.join("report").join(&keys3["report"]).join("local_minima_soft_W100.svg"))
        .unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("S001-M01"));
    let html1 = std::fs::read_to_string(store.join("report").join(&keys1["report"]).join("report.html")).unwrap();
    assert!(!html1.contains("Local minima"));

    // Raising K from 3 to 4 solves only start 4 (one item per runner and material).
    let k4 = variant(tmp.path(), "k4.toml", "starts = 4");
    let out = run(&store, &k4);
    assert!(out.contains("items: solved 4, reused 13"), "{out}");
    let starts4 = table(&store, "solve", &stage_keys(&store, &k4)["solve"], "starts");
    let keys_of = |t: &Table| t.str("item_key").unwrap().to_vec();
    let (before, after) = (keys_of(&starts), keys_of(&starts4));
    assert!(before.iter().all(|k| after.contains(k)), "starts 1-3 keep their items");
}
