//! The quick study on a real single-node SLURM (scripts/slurm-local.sh): the
//! solve stage as a 2-task job array plus a dependent (afterok) study job,
//! compared with a local run — same artifact keys, same Parquet file hashes.
//!
//! Needs root (it installs and starts munge and SLURM); set MIDSOLE_SKIP_SLURM=1
//! to skip it on a machine where that is impossible.

use midsole::pipeline::hash::sha256_file;
use midsole::stages::solve::MEASURED_TABLES;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn midsole(store: &Path, args: &[&str], env: &[(&str, &str)]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_midsole"))
        .args(args)
        .current_dir(repo())
        .env("MIDSOLE_ARTIFACTS", store)
        .envs(env.iter().copied())
        .output()
        .expect("run midsole");
    let (so, se) =
        (String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned());
    assert!(out.status.success(), "midsole {args:?} failed:\n{so}\n{se}");
    so
}

/// The tables of measured wall/CPU seconds, the ones that differ run to run.
fn measured(file: &str) -> bool {
    MEASURED_TABLES.iter().any(|t| file == format!("{t}.parquet"))
}

/// Every Parquet file of a store (relative path → SHA-256), temporary and trash folders excluded.
fn parquet_hashes(root: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            if p.is_dir() {
                if !name.starts_with('.') && name != "slurm" {
                    stack.push(p);
                }
            } else if name.ends_with(".parquet") && !measured(&name) {
                out.insert(p.strip_prefix(root).unwrap().display().to_string(), sha256_file(&p).unwrap());
            }
        }
    }
    out
}

struct Slurm {
    dir: PathBuf,
}

impl Drop for Slurm {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(repo().join("scripts/slurm-local.sh"))
            .arg("stop")
            .env("MIDSOLE_SLURM_DIR", &self.dir)
            .status();
    }
}

#[test]
fn quick_study_on_slurm_matches_a_local_run() {
    if std::env::var_os("MIDSOLE_SKIP_SLURM").is_some() {
        eprintln!("skipped: MIDSOLE_SKIP_SLURM is set");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let slurm_dir = tmp.path().join("slurm");
    let st = Command::new("bash")
        .arg(repo().join("scripts/slurm-local.sh"))
        .arg("start")
        .env("MIDSOLE_SLURM_DIR", &slurm_dir)
        .status()
        .expect("run slurm-local.sh");
    assert!(st.success(), "could not start the local SLURM (needs root; MIDSOLE_SKIP_SLURM=1 skips this test)");
    let _guard = Slurm { dir: slurm_dir.clone() };
    let conf = slurm_dir.join("slurm.conf");
    let conf_s = conf.to_str().unwrap();

    // Reference: a local run.
    let local = tmp.path().join("local");
    midsole(&local, &["run", "--study", "pipeline/quick.toml"], &[]);

    // The same study as a SLURM array of 2 shards + the dependent study job.
    let shared = tmp.path().join("shared-store");
    let out = midsole(
        &shared,
        &["slurm", "submit", "--study", "pipeline/quick.toml", "--tasks", "2"],
        &[("SLURM_CONF", conf_s)],
    );
    assert!(out.contains("submitted solve array"), "{out}");
    let jobs_dir = std::fs::read_dir(shared.join("slurm")).unwrap().next().unwrap().unwrap().path();
    let jobs: serde_json::Value = serde_json::from_slice(&std::fs::read(jobs_dir.join("jobs.json")).unwrap()).unwrap();
    let study_job = jobs["study"].as_str().unwrap().to_string();
    let t0 = Instant::now();
    loop {
        let q = Command::new("squeue")
            .args(["-h", "-j", &study_job, "-o", "%T"])
            .env("SLURM_CONF", conf_s)
            .output()
            .unwrap();
        let state = String::from_utf8_lossy(&q.stdout).trim().to_string();
        if state.is_empty() {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(1800), "SLURM jobs did not finish in 30 min (state {state})");
        std::thread::sleep(Duration::from_secs(3));
    }
    let log = std::fs::read_to_string(jobs_dir.join("study.out")).unwrap_or_default();
    assert!(log.contains("ran "), "study job log:\n{log}");
    // The array tasks solved everything: the study job found all problems solved.
    for a in 0..2 {
        let l = std::fs::read_to_string(jobs_dir.join(format!("solve-{a}.out"))).unwrap_or_default();
        assert!(l.contains(&format!("shard {a}/2: ran")), "task {a} log:\n{l}");
    }

    // Same keys, same Parquet bytes.
    let keys = |store: &Path| {
        let s = midsole(store, &["status", "--study", "pipeline/quick.toml", "--json"], &[]);
        let v: serde_json::Value = serde_json::from_str(&s).unwrap();
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| (x["stage"].to_string(), x["key"].to_string(), x["state"].to_string()))
            .collect::<Vec<_>>()
    };
    let (ka, kb) = (keys(&local), keys(&shared));
    assert_eq!(ka, kb);
    assert!(ka.iter().all(|x| x.2 == "\"fresh\""), "{ka:?}");
    let (ha, hb) = (parquet_hashes(&local), parquet_hashes(&shared));
    assert!(ha.len() > 30, "{} parquet files", ha.len());
    assert_eq!(ha, hb);
}
