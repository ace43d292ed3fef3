//! The study file is validated as a whole before anything runs (issue 17 item 3):
//! every key outside its documented range (README "Studies") is refused with the
//! file, the line and the `section.key`, and nothing is written to the store.
//! Only `midsole plan` and `midsole run --stage tracking` are run: no solve.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A valid small study: `(section, key, value)` overrides replace or add keys.
fn study_text(overrides: &[(&str, &str, &str)]) -> String {
    let mut sections: Vec<(&str, Vec<(String, String)>)> = vec![
        (
            "study",
            vec![
                ("name".into(), "\"checked\"".into()),
                ("artifacts".into(), "\"artifacts\"".into()),
                ("catalogue".into(), format!("\"{}\"", repo().join("data/materials").display())),
            ],
        ),
        (
            "tracking",
            vec![
                ("data_dir".into(), format!("\"{}\"", repo().join("../shared/data").display())),
                ("subjects".into(), "[1]".into()),
                ("nodes".into(), "50".into()),
            ],
        ),
        ("fit_contact", vec![]),
        ("cohort", vec![("randomized_per_subject".into(), "0".into())]),
        ("solve", vec![("weights".into(), "[1.0, 100.0]".into()), ("speed".into(), "3.5".into())]),
        ("metabolics", vec![]),
        ("sensitivity", vec![]),
        ("design", vec![]),
        ("statistics", vec![]),
        ("report", vec![]),
    ];
    for (sec, key, value) in overrides {
        let s = &mut sections.iter_mut().find(|(n, _)| n == sec).expect("known section").1;
        match s.iter_mut().find(|(k, _)| k == key) {
            Some(kv) => kv.1 = value.to_string(),
            None => s.push((key.to_string(), value.to_string())),
        }
    }
    let mut t = String::from("# a study written by tests/study_validation.rs\n");
    for (name, kvs) in sections {
        t.push_str(&format!("\n[{name}]\n"));
        for (k, v) in kvs {
            t.push_str(&format!("{k} = {v}\n"));
        }
    }
    t
}

fn midsole(dir: &Path, args: &[&str]) -> (bool, String) {
    let exe = std::env::var_os("MIDSOLE_TEST_EXE").map(PathBuf::from).unwrap_or(env!("CARGO_BIN_EXE_midsole").into());
    let out = Command::new(exe)
        .args(args)
        .current_dir(dir)
        .env_remove("MIDSOLE_ARTIFACTS")
        .env_remove("MIDSOLE_DATA_DIR")
        .env("MIDSOLE_SKIP_SLURM", "1")
        .output()
        .expect("start midsole");
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Files under `dir` (none when it does not exist).
fn files_under(dir: &Path) -> usize {
    let Ok(rd) = std::fs::read_dir(dir) else { return 0 };
    rd.flatten().map(|e| if e.path().is_dir() { files_under(&e.path()) + 1 } else { 1 }).sum()
}

#[test]
fn the_valid_study_plans() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("ok.toml");
    std::fs::write(&f, study_text(&[])).unwrap();
    let (ok, err) = midsole(dir.path(), &["plan", "--study", f.to_str().unwrap()]);
    assert!(ok, "the unmodified study must be valid:\n{err}");
}

#[test]
fn every_out_of_range_key_is_refused_with_file_line_and_key_and_nothing_is_written() {
    let cases: &[(&str, &str, &str)] = &[
        ("solve", "speed", "0.0"),
        ("solve", "speed", "nan"),
        ("solve", "weights", "[-1.0]"),
        ("solve", "weights", "[]"),
        ("solve", "weights", "[1.0, inf]"),
        ("solve", "tol", "0.0"),
        ("solve", "max_iter", "0"),
        ("solve", "warm_max_iter", "-3"),
        ("solve", "start_lbfgs_max_iter", "0"),
        ("solve", "w_reg", "-1e-4"),
        ("solve", "guess_duration", "0.0"),
        ("solve", "starts", "0"),
        ("solve", "starts", "100"),
        ("solve", "materials", "[]"),
        ("solve", "materials", "[\"soft\", \"soft\"]"),
        ("solve", "materials", "[\"granite\"]"),
        ("tracking", "nodes", "0"),
        ("tracking", "nodes", "1"),
        ("tracking", "nodes", "9"),
        ("tracking", "subjects", "[]"),
        ("tracking", "subjects", "[1, 1]"),
        ("cohort", "relative_sd", "-0.1"),
        ("cohort", "relative_sd", "inf"),
        ("cohort", "randomized_per_subject", "100"),
        ("statistics", "alpha", "0.0"),
        ("statistics", "alpha", "1.5"),
        ("report", "main_w", "-1.0"),
        ("metabolics", "basal_w_per_kg", "-1.0"),
        ("sensitivity", "measure_step", "0.0"),
        ("sensitivity", "measure_step", "1.5"),
        ("design", "weight", "0.0"),
        ("design", "lower", "1.5"),
        ("design", "parameters", "[]"),
        ("design", "max_iterations", "0"),
        ("fit_contact", "onset_fraction", "1.5"),
        ("fit_contact", "sg_half_window_s", "0.0"),
        ("fit_contact", "min_r2", "2.0"),
        ("fit_contact", "law_range_mm", "-5.0"),
        ("study", "name", "\"\""),
    ];
    let mut failures = Vec::new();
    for &(section, key, value) in cases {
        // a folder per case: its store must stay empty
        let dir = tempfile::tempdir().unwrap();
        let text = study_text(&[(section, key, value)]);
        let f = dir.path().join("bad.toml");
        std::fs::write(&f, &text).unwrap();
        let line = text
            .lines()
            .position(|l| l.starts_with(&format!("{key} = {value}")))
            .map(|l| l + 1)
            .expect("the override is in the file");
        let (ok, err) = midsole(dir.path(), &["run", "--study", f.to_str().unwrap(), "--stage", "tracking"]);
        let names_all = err.contains(&f.display().to_string())
            && err.contains(&format!("line {line}"))
            && err.contains(&format!("`{section}.{key}`"));
        let written = files_under(&dir.path().join("artifacts"));
        if ok || !names_all || written > 0 {
            failures
                .push(format!("[{section}] {key} = {value}: exit ok = {ok}, {written} files written, message:\n{err}"));
        }
    }
    assert!(failures.is_empty(), "{} of {} cases wrong:\n{}", failures.len(), cases.len(), failures.join("\n"));
}

/// An unknown enum value (here `[solve] kkt_scaling`) is refused by the TOML parser,
/// not by `validate()`: the message names the file, the line and the allowed values,
/// and nothing is written.
#[test]
fn an_unknown_enum_value_is_refused_with_file_line_and_the_allowed_values() {
    let dir = tempfile::tempdir().unwrap();
    let text = study_text(&[("solve", "kkt_scaling", "\"off\"")]);
    let f = dir.path().join("bad.toml");
    std::fs::write(&f, &text).unwrap();
    let line = text.lines().position(|l| l.starts_with("kkt_scaling = \"off\"")).map(|l| l + 1).unwrap();
    let (ok, err) = midsole(dir.path(), &["run", "--study", f.to_str().unwrap(), "--stage", "tracking"]);
    assert!(!ok, "an unknown kkt_scaling was accepted");
    assert!(err.contains(&f.display().to_string()) && err.contains(&line.to_string()), "{err}");
    assert!(err.contains("automatic") && err.contains("none"), "the allowed values are not named:\n{err}");
    assert_eq!(files_under(&dir.path().join("artifacts")), 0);
}
