//! `midsole compare` through the binary on hand-made measures tables: the per-W
//! effects of each run and of the best-known minima, the moved pairs, and the
//! errors for arguments that are not a run.

use midsole::ingest::recording::Material;
use midsole::pipeline::Table;
use midsole::stages::metabolics::MeasuresRow;
use std::path::{Path, PathBuf};
use std::process::Command;

fn row(runner: &str, material: &str, w: f64, objective: f64, e_met: f64) -> MeasuresRow {
    MeasuresRow {
        runner: runner.into(),
        subject: 1,
        model_index: 0,
        material: material.parse::<Material>().unwrap(),
        w,
        success: true,
        status: "Solve_Succeeded".into(),
        objective,
        duration_s: 0.33,
        e_mus: 0.1,
        e_mech_w: 400.0,
        e_mech_w_per_kg: 6.0,
        e_met_j_per_kg_m: e_met,
        e_met_no_basal_j_per_kg_m: e_met - 0.3,
        energy_loss_j: 2.0,
        energy_loss_trapezoid_j: 1.8,
        duty_factor: 0.3,
        stride_length_m: 2.2,
        peak_grf_y_bw: 2.5,
        peak_knee_extension_moment_nm: 80.0,
        min_fy_n: 0.05,
        item_key: format!("{runner}-{material}-{w}"),
    }
}

fn write(path: &Path, rows: &[MeasuresRow]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, Table::from_rows(rows).unwrap().to_parquet_bytes().unwrap()).unwrap();
}

fn midsole(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_midsole")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

/// Run 1 and run 2 of two runners at two W; in run 2 runner B's CONTROL at W = 10
/// reached a lower minimum and another E_met.
fn runs(dir: &Path) -> (PathBuf, PathBuf) {
    let mut r1 = Vec::new();
    for w in [1.0, 10.0] {
        r1.push(row("A", "soft", w, 1.0, 3.96));
        r1.push(row("A", "control", w, 1.1, 4.0));
        r1.push(row("B", "soft", w, 2.0, 3.9));
        r1.push(row("B", "control", w, 2.2, 4.1));
    }
    let mut r2 = r1.clone();
    r2[7] = row("B", "control", 10.0, 2.1, 3.95);
    // Run 1 as a store with one metabolics artifact, run 2 as a bare file.
    let (a, b) = (dir.join("store1"), dir.join("run2/measures.parquet"));
    write(&a.join("metabolics/0123abcd/measures.parquet"), &r1);
    write(&b, &r2);
    (a, b)
}

#[test]
fn compare_reports_each_run_and_the_best_known_minima() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = runs(dir.path());
    let (ok, out, err) = midsole(&["compare", a.to_str().unwrap(), b.to_str().unwrap(), "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["runs"][0].as_str().unwrap().ends_with("metabolics/0123abcd/measures.parquet"));
    let per_w = v["agreement"]["per_w"].as_array().unwrap();
    assert_eq!(per_w.len(), 2);
    let d = |s: f64, c: f64| (s / c - 1.0) * 100.0;
    let (da, db1, db2) = (d(3.96, 4.0), d(3.9, 4.1), d(3.9, 3.95));
    let mean = |x: &serde_json::Value| x["mean"].as_f64().unwrap();
    // W = 1: both runs the same.
    assert!((mean(&per_w[0]["runs"][1]) - 0.5 * (da + db1)).abs() < 1e-12);
    // W = 10: run 2 lower in J, so the best-known minima are run 2's.
    let w10 = &per_w[1];
    assert!((mean(&w10["runs"][0]) - 0.5 * (da + db1)).abs() < 1e-12);
    assert!((mean(&w10["runs"][1]) - 0.5 * (da + db2)).abs() < 1e-12);
    assert!((mean(&w10["best"]) - 0.5 * (da + db2)).abs() < 1e-12);
    assert_eq!(w10["at_best"], serde_json::json!([3, 4]));
    let moved = v["agreement"]["moved"].as_array().unwrap();
    assert_eq!(moved.len(), 1);
    assert_eq!(moved[0]["runner"], "B");
    assert!(moved[0]["reference_j_change_pct"].as_f64().unwrap() < 0.0);

    // The text names both runs and lists the moved pair.
    let (ok, text, err) = midsole(&["compare", a.to_str().unwrap(), b.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(text.contains("run 2: ") && text.contains("| B, W = 10 |"), "{text}");
    // Swapped material and reference: the other sign.
    let (ok, out, _) = midsole(&[
        "compare",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--json",
        "--material",
        "control",
        "--reference",
        "soft",
    ]);
    assert!(ok);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["agreement"]["per_w"][0]["runs"][0]["mean"].as_f64().unwrap() > 0.0);
}

#[test]
fn compare_names_what_is_not_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = runs(dir.path());
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    // A store with two metabolics artifacts: both listed.
    let store = dir.path().join("two");
    write(&store.join("metabolics/aaaa/measures.parquet"), &[row("A", "soft", 1.0, 1.0, 3.9)]);
    write(&store.join("metabolics/bbbb/measures.parquet"), &[row("A", "soft", 1.0, 1.0, 3.9)]);
    let (ok, _, err) = midsole(&["compare", a, store.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("2 metabolics artifacts") && err.contains("aaaa") && err.contains("bbbb"), "{err}");
    // A folder that is no run.
    let (ok, _, err) = midsole(&["compare", a, dir.path().to_str().unwrap()]);
    assert!(!ok && err.contains("neither a measures.parquet"), "{err}");
    // A Parquet table of another stage.
    let other = dir.path().join("other.parquet");
    std::fs::write(&other, Table::new().with("x", vec![1.0]).to_parquet_bytes().unwrap()).unwrap();
    let (ok, _, err) = midsole(&["compare", a, other.to_str().unwrap()]);
    assert!(!ok && err.contains("other.parquet: not a metabolics measures table"), "{err}");
    // A material that no run solved.
    let (ok, _, err) = midsole(&["compare", a, b, "--material", "boost"]);
    assert!(!ok && err.contains("no solution of material BOOST"), "{err}");
    // One run only.
    let (ok, _, _) = midsole(&["compare", a]);
    assert!(!ok);
}
