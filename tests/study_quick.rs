//! The CI-sized study (`pipeline/quick.toml`: subject RBDS001, 2 runners,
//! N = 50, W = 1 → 100, SOFT and CONTROL) end to end through the `midsole`
//! binary, in a fresh artifact store: every stage runs, the solves converge to
//! running gaits, a second run reuses everything, the report is complete and
//! opens in headless Chromium with every figure loaded (screenshot kept in
//! `$CARGO_TARGET_TMPDIR/quick-report/report.png`), and the solve stage reports
//! its progress.

mod common;

#[path = "support/browser.rs"]
mod browser;

use midsole::ingest::recording::Material;
use midsole::pipeline::{Store, Table};
use midsole::stages::sensitivity::ElasticityRow;
use midsole::stages::solve::SolveRecord;
use midsole::stages::solve::item::read_solution;
use std::path::{Path, PathBuf};

fn midsole(store: &Path, args: &[&str]) -> (bool, String, String) {
    common::midsole_in_store(store, args)
}

fn only_key(store: &Path, stage: &str) -> PathBuf {
    let dirs: Vec<PathBuf> = std::fs::read_dir(store.join(stage))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir() && !p.file_name().unwrap().to_string_lossy().starts_with('.') && !p.ends_with("items"))
        .collect();
    assert_eq!(dirs.len(), 1, "{stage}: {dirs:?}");
    dirs[0].clone()
}

#[test]
fn quick_study_end_to_end() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("artifacts");
    let (ok, out, err) = midsole(&store, &["run", "--study", "pipeline/quick.toml"]);
    assert!(ok, "first run failed:\n{out}\n{err}");
    assert!(out.contains("ran 10, reused 0"), "{out}");
    assert!(out.contains("report: ") && out.contains("W = 100: ΔE_met"), "{out}");
    // Progress (issue 16): stderr is not a terminal here, so plain lines, one per problem
    // (the generic guess and 2 runners × 2 materials × 2 W).
    assert!(err.contains("solve: 0 of 9 problems done, 0 failed"), "{err}");
    assert!(err.contains("solve: 9 of 9 problems done, 0 failed"), "{err}");
    assert_eq!(err.matches(" problems done, ").count(), 10, "{err}");

    // The profile (issue 15): every stored problem counted by kind, the split by
    // component, and the worker timeline of the run that solved them.
    let (ok, prof, err) = midsole(&store, &["profile", "--study", "pipeline/quick.toml", "--json"]);
    assert!(ok, "{err}");
    let prof: serde_json::Value = serde_json::from_str(&prof).unwrap();
    let kinds = &prof["profile"]["kinds"];
    let count = |k: &str| kinds[k]["problems"].as_u64().unwrap_or(0);
    assert_eq!((count("Generic"), count("ChainStart"), count("Warm")), (1, 4, 4), "{prof}");
    for k in ["Generic", "ChainStart", "Warm"] {
        let s = &kinds[k]["solve"];
        // IPOPT's own timing statistics were read for every solve: the linear-system
        // time is part of the wall time, the callbacks too.
        assert!(s["iterations"].as_u64().unwrap() > 0, "{k}: {s}");
        let (wall, lin, cb) =
            (s["wall_s"].as_f64().unwrap(), s["linear_system_s"].as_f64().unwrap(), s["callbacks_s"].as_f64().unwrap());
        assert!(lin > 0.0 && cb > 0.0 && lin + cb <= wall * 1.05, "{k}: {s}");
        // The cold retries are a part of the solves, one per item with two attempts.
        let r = &kinds[k]["retry"];
        let n = |v: &serde_json::Value, f: &str| v[f].as_u64().unwrap();
        assert!(n(r, "solves") <= n(s, "solves") && n(r, "iterations") <= n(s, "iterations"), "{k}: {r}");
    }
    let solves: Vec<midsole::stages::solve::record::SolveRow> =
        Table::read_parquet(&only_key(&store, "solve").join("solves.parquet")).unwrap().rows().unwrap();
    let retried = solves.iter().filter(|r| r.attempts > 1).count() as u64;
    let retry_solves: u64 = kinds.as_object().unwrap().values().map(|k| k["retry"]["solves"].as_u64().unwrap()).sum();
    assert_eq!(retry_solves, retried, "{prof}");
    assert!(kinds["Warm"]["polish"]["solves"].as_u64().unwrap() >= 4, "every valid item is polished: {prof}");
    // By W: the chains' problems again, at the study's weights in ascending order, 4
    // each, adding up to the chain starts and warm steps (solves and polish).
    let by_w = prof["profile"]["by_weight"].as_array().unwrap();
    let ws: Vec<(f64, u64)> =
        by_w.iter().map(|t| (t["w"].as_f64().unwrap(), t["problems"].as_u64().unwrap())).collect();
    assert_eq!(ws, [(1.0, 4), (100.0, 4)], "{prof}");
    let iters = |t: &serde_json::Value| {
        t["solve"]["iterations"].as_u64().unwrap() + t["polish"]["iterations"].as_u64().unwrap()
    };
    assert_eq!(by_w.iter().map(iters).sum::<u64>(), iters(&kinds["ChainStart"]) + iters(&kinds["Warm"]), "{prof}");
    let notes = &prof["solve_stage"];
    assert_eq!(notes["worker_jobs"], 5, "1 guess + 4 chains: {notes}");
    let (busy, idle, wall) = (
        notes["workers_busy_s"].as_f64().unwrap(),
        notes["workers_idle_s"].as_f64().unwrap(),
        notes["jobs_wall_s"].as_f64().unwrap(),
    );
    let w = notes["workers"].as_f64().unwrap();
    assert!((busy + idle - w * wall).abs() < 1e-6 * wall.max(1.0), "{notes}");
    let jobs: Vec<midsole::stages::solve::JobRow> =
        Table::read_parquet(&only_key(&store, "solve").join("jobs.parquet")).unwrap().rows().unwrap();
    assert_eq!(jobs.len(), 5);
    // Chains wait for their subject's guess: none starts before it ends.
    let g = jobs.iter().find(|j| j.label.starts_with("guess")).unwrap();
    for j in jobs.iter().filter(|j| !j.label.starts_with("guess")) {
        assert!(j.ok && j.start_s >= g.end_s, "chain {} started before the guess ended: {jobs:?}", j.label);
    }
    // A CONTROL chain starts from its runner's SOFT chain (the shared start): it runs
    // after that chain, never beside it on the other worker.
    for j in jobs.iter().filter(|j| j.label.ends_with("/control")) {
        let soft = jobs.iter().find(|s| s.label == j.label.replace("/control", "/soft")).unwrap();
        assert!(j.start_s >= soft.end_s, "{} started before {} ended: {jobs:?}", j.label, soft.label);
    }
    let (ok, text, _) = midsole(&store, &["profile", "--study", "pipeline/quick.toml"]);
    assert!(ok && text.contains("chain starts (first W)") && text.contains("Workers of the run"), "{text}");
    assert!(text.contains("chains' problems by W") && text.lines().any(|l| l.starts_with("W = 100 ")), "{text}");

    // Second run: nothing to do.
    let (ok, out, _) = midsole(&store, &["run", "--study", "pipeline/quick.toml"]);
    assert!(ok && out.contains("ran 0, reused 10"), "{out}");
    let (ok, out, _) = midsole(&store, &["status", "--study", "pipeline/quick.toml", "--json"]);
    assert!(ok);
    let st: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(st.as_array().unwrap().iter().all(|s| s["state"] == "fresh"), "{out}");

    // The solves (issue 6): W = 1 and W = 100 converge for both materials and run.
    let solve = only_key(&store, "solve");
    let solves = Table::read_parquet(&solve.join("solves.parquet")).unwrap();
    assert_eq!(solves.n_rows(), 2 * 2 * 2, "2 runners x 2 materials x 2 W");
    let s = Store::open(&store).unwrap();
    let tracking = Table::read_parquet(&only_key(&store, "tracking").join("tracking.parquet")).unwrap();
    let mut descs = std::collections::BTreeMap::new();
    for key in solves.str("item_key").unwrap() {
        let a = s.lookup("solve", true, key).unwrap().expect("item present and valid");
        let rec: SolveRecord = a.json("record").unwrap();
        assert_eq!(rec.status, "Solve_Succeeded", "{rec:?}");
        assert!(rec.success, "{rec:?}");
        assert!(rec.flight_nodes > 0 && rec.duty_factor < 0.5, "{rec:?}");
        assert!(rec.periodicity_residual < 1e-6, "{rec:?}");
        assert!((2.0..=3.5).contains(&rec.peak_grf_y_bw), "{rec:?}");
        assert!(rec.duration > 0.25 && rec.duration < 0.45, "{rec:?}");
        let sol = read_solution(&a.table("solution").unwrap()).unwrap();
        // mean speed = 3.5 m/s: pelvis_tx advances v·T over the half cycle
        let n = sol.n_intervals();
        assert!((sol.x[n][0] - sol.x[0][0] - 3.5 * sol.duration).abs() < 1e-6);
        if rec.w == 1.0 {
            // joint angles within about 2 SD of the tracked mean at most nodes
            let (var, node, mean, v) = (
                tracking.str("variable").unwrap(),
                tracking.i64("node").unwrap(),
                tracking.f64("mean").unwrap(),
                tracking.f64("var").unwrap(),
            );
            let names =
                ["hip_flexion_r", "knee_angle_r", "ankle_angle_r", "hip_flexion_l", "knee_angle_l", "ankle_angle_l"];
            let (mut inside, mut total) = (0, 0);
            for i in 0..tracking.n_rows() {
                if let Some(k) = names.iter().position(|x| *x == var[i]) {
                    total += 1;
                    if (sol.x[node[i] as usize][3 + k] - mean[i]).abs() <= 2.0 * v[i].sqrt() {
                        inside += 1;
                    }
                }
            }
            assert!(inside as f64 >= 0.8 * total as f64, "W=1 angles within 2 SD at {inside}/{total} nodes");
        }
        if rec.material == Material::control() {
            // Every W of CONTROL starts from the same runner's SOFT solution at that W, the
            // generic solution's material (solve versions 13 and 14), warm with the exact
            // Hessian.
            let from = format!("{}/soft/W{} (", rec.runner, rec.w);
            assert!(rec.started_from.starts_with(&from), "{rec:?}");
            // After the first W, moved by CONTROL's difference to SOFT one W before
            // (solve version 15, `continuation::material_step_start`).
            if rec.w > 1.0 {
                let moved = format!(" + {}/control/W1 (", rec.runner);
                let minus = format!(" − {}/soft/W1 (", rec.runner);
                assert!(rec.started_from.contains(&moved) && rec.started_from.contains(&minus), "{rec:?}");
            } else {
                assert!(!rec.started_from.contains(" + "), "{rec:?}");
            }
        }
        descs.insert(
            (rec.runner.clone(), rec.material.clone(), rec.w.to_bits()),
            (a.manifest.config.clone(), a.manifest.key.clone()),
        );
    }
    // SOFT and CONTROL differ only through the contact parameters (same runner, data),
    // and CONTROL starts each W from SOFT's solution there.
    for ((runner, material, w), (d, soft_key)) in &descs {
        if *material != Material::soft() {
            continue;
        }
        let (c, _) = &descs[&(runner.clone(), Material::control(), *w)];
        let strip = |v: &serde_json::Value| {
            let mut v = v.clone();
            let b = v["base"].as_object_mut().unwrap();
            b.remove("material");
            b.remove("contact");
            v.as_object_mut().unwrap().remove("start");
            v.as_object_mut().unwrap().remove("fallback");
            v
        };
        assert_eq!(strip(d), strip(c), "{runner}");
        assert_ne!(d["base"]["contact"], c["base"]["contact"]);
        assert_eq!(c["start"], soft_key.as_str(), "{runner}");
        assert_ne!(d["start"], c["start"], "{runner}: SOFT starts from the generic solution or its previous W");
    }

    // Metabolic cost at W = 100 in the range the paper calls realistic (3–4.5 J/kg/m).
    let met = Table::read_parquet(&only_key(&store, "metabolics").join("measures.parquet")).unwrap();
    for (w, e) in met.f64("w").unwrap().iter().zip(met.f64("e_met_j_per_kg_m").unwrap()) {
        if *w == 100.0 {
            assert!((3.0..=4.5).contains(e), "E_met = {e}");
        }
    }

    // fit_contact: Fig. 5 as SVG and as a PNG (720 × 480, IHDR width/height)
    let fit = only_key(&store, "fit_contact");
    let png = std::fs::read(fit.join("fig5.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 10_000, "{} bytes", png.len());
    assert_eq!(&png[16..24], &[0, 0, 2, 208, 0, 0, 1, 224]);
    assert!(std::fs::read_to_string(fit.join("fig5.svg")).unwrap().starts_with("<svg"));

    // Report: every figure file present and non-empty; the HTML names the keys.
    let report = only_key(&store, "report");
    let html = std::fs::read_to_string(report.join("report.html")).unwrap();
    // The sensitivity stage (issue 14): every item differentiated, K solved to its
    // residual bound, one elasticity row per material, W and parameter, and the
    // report's section.
    let sens = only_key(&store, "sensitivity");
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(sens.join("manifest.json")).unwrap()).unwrap();
    let notes = &manifest["notes"];
    assert_eq!(notes["items"], 8, "{notes}");
    assert_eq!(notes["failed_items"], serde_json::json!([]), "{notes}");
    assert!(notes["worst_kkt_residual"].as_f64().unwrap() <= 1e-6, "{notes}");
    // built in worker processes, none of which failed
    assert!(notes["worker_jobs"].as_u64().unwrap() >= 1, "{notes}");
    assert_eq!(notes["failed_worker_jobs"], serde_json::json!([]), "{notes}");
    let el: Vec<ElasticityRow> = Table::read_parquet(&sens.join("elasticities.parquet")).unwrap().rows().unwrap();
    assert_eq!(el.len(), 2 * 2 * 8, "2 materials x 2 W x 8 parameters");
    assert!(el.iter().all(|r| r.runners == 2 && r.mean.is_finite() && r.sd.is_finite()), "{el:?}");
    assert!(html.contains("Midsole sensitivities") && html.contains("rearfoot α1"), "sensitivity section");
    for f in [
        "fig5.svg",
        "fig5.png",
        "fig7_grf.svg",
        "fig7_angles.svg",
        "fig7_moments.svg",
        "fig7_excitations.svg",
        "fig8_e_met.svg",
        "fig8_subjects.svg",
        "stride_S001.svg",
    ] {
        let len = std::fs::metadata(report.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 1000, "{f}: {len} bytes");
        assert!(html.contains(f), "report.html does not show {f}");
    }
    assert!(html.contains(&solve.file_name().unwrap().to_string_lossy().to_string()), "solve key not in the report");
    assert!(std::fs::metadata(report.join("report.md")).unwrap().len() > 1000);
    let stride = std::fs::read_to_string(report.join("stride_S001.svg")).unwrap();
    assert!(stride.contains("<animate") && !stride.contains("<script"), "stride animation");
    assert!(stride.contains("CONTROL") && stride.contains("SOFT"), "both materials side by side");

    // The report in a real browser (issue 16): every image, figure and local link target
    // loads; a full-page screenshot at laptop width is kept beside a copy of the report.
    let view = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("quick-report");
    let _ = std::fs::remove_dir_all(&view);
    std::fs::create_dir_all(&view).unwrap();
    for e in std::fs::read_dir(&report).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, view.join(p.file_name().unwrap())).unwrap();
    }
    let page = browser::check_page(&view, "report.html");
    assert!(page.is_clean(), "report.html in Chromium: {page:?}");
    assert_eq!(page.images, html.matches("<img ").count(), "{page:?}");
    browser::screenshot(&view, "report.html", page.height, &view.join("report.png"));
    eprintln!("report screenshot ({} px tall): {}", page.height, view.join("report.png").display());

    // Audit: the report's lineage reaches the raw files with their hashes.
    let (ok, out, _) = midsole(&store, &["audit", "--store", store.to_str().unwrap(), report.to_str().unwrap()]);
    assert!(ok, "{out}");
    assert!(
        out.contains(
            "raw tracking/RBDS001runT35.csv  sha256 4ac942824cbc6ae07f8c0af13b26a48d9d659939500913a6304f641489498706"
        ),
        "{out}"
    );
    assert!(out.contains("raw instron/manifest.toml"), "{out}");

    // A killed run resumes from the last finished problem, with the same numbers: drop the
    // solve artifact and one W = 100 item (as if the run died while solving it); the rerun
    // re-solves only that item, byte-identical to the first time.
    let item_key = solves
        .str("item_key")
        .unwrap()
        .iter()
        .zip(solves.f64("w").unwrap())
        .find(|(_, w)| **w == 100.0)
        .map(|(k, _)| k.clone())
        .unwrap();
    let item_dir = store.join("solve/items").join(&item_key);
    let before: Vec<Vec<u8>> =
        ["solution.parquet", "outputs.parquet"].iter().map(|f| std::fs::read(item_dir.join(f)).unwrap()).collect();
    std::fs::remove_dir_all(&item_dir).unwrap();
    std::fs::remove_dir_all(&solve).unwrap();
    let (ok, out, _) = midsole(&store, &["status", "--study", "pipeline/quick.toml"]);
    let line = out.lines().find(|l| l.starts_with("solve ")).unwrap_or_default();
    assert!(ok && line.contains("8 of 9 problems done"), "{out}");
    let (ok, out, err) = midsole(&store, &["--quiet", "run", "--study", "pipeline/quick.toml", "--stage", "solve"]);
    assert!(ok && out.contains("ran 1, reused 4"), "{out}\n{err}");
    assert!(!err.contains("problems done"), "--quiet: {err}");
    let after: Vec<Vec<u8>> =
        ["solution.parquet", "outputs.parquet"].iter().map(|f| std::fs::read(item_dir.join(f)).unwrap()).collect();
    assert!(before == after, "the re-solved item differs from the first solve");

    // The sensitivity items that worker processes built are those the stage builds in
    // its own process: with workers that fail (`MIDSOLE_BIN=/bin/false`), a rebuild of
    // the stage builds every item itself, byte-identical.
    let derivatives = |store: &Path| -> std::collections::BTreeMap<String, Vec<u8>> {
        std::fs::read_dir(store.join("sensitivity/items"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .map(|p| {
                (
                    p.file_name().unwrap().to_string_lossy().into_owned(),
                    std::fs::read(p.join("derivatives.parquet")).unwrap(),
                )
            })
            .collect()
    };
    let by_workers = derivatives(&store);
    std::fs::remove_dir_all(store.join("sensitivity")).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_midsole"))
        .args(["--quiet", "run", "--study", "pipeline/quick.toml", "--stage", "sensitivity"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("MIDSOLE_ARTIFACTS", &store)
        .env("MIDSOLE_BIN", "/bin/false")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("items: solved 8, reused 0"), "{text}");
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(only_key(&store, "sensitivity").join("manifest.json")).unwrap()).unwrap();
    let notes = &manifest["notes"];
    let jobs = notes["worker_jobs"].as_u64().unwrap() as usize;
    assert!(jobs >= 1 && notes["failed_worker_jobs"].as_array().unwrap().len() == jobs, "{notes}");
    assert_eq!(notes["failed_items"], serde_json::json!([]), "{notes}");
    assert_eq!(by_workers.len(), 8);
    assert!(by_workers == derivatives(&store), "the stage's own items differ from the workers'");

    // Reproducible: a second store built from scratch has byte-identical cohort files.
    let store2 = tmp.path().join("again");
    let (ok, _, err) = midsole(&store2, &["run", "--study", "pipeline/quick.toml", "--stage", "cohort"]);
    assert!(ok, "{err}");
    for f in ["runners.parquet", "muscles.parquet", "segments.parquet"] {
        let a = std::fs::read(only_key(&store, "cohort").join(f)).unwrap();
        let b = std::fs::read(only_key(&store2, "cohort").join(f)).unwrap();
        assert_eq!(a, b, "{f} differs between two builds");
    }
}
