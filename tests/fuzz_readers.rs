//! Property tests of the readers of user files (issue 17): the Instron CSV
//! reader, the tracking-file reader and the study-file loader get random bytes
//! and valid files mutated at random (bytes flipped, inserted, deleted, lines
//! duplicated, the file cut; for studies also values replaced by out-of-range
//! ones). Each input must either parse or give an error that names the file,
//! and the line wherever the error is about a line; nothing may panic, and a
//! watchdog fails the test if the readers stop making progress (inputs are at
//! most a few tens of kB, so a case takes milliseconds).
//!
//! Cases per reader: [`INSTRON_CASES`], [`TRACKING_CASES`], [`STUDY_CASES`].

use midsole::ingest::fukuchi::{FukuchiError, read_subjects_csv, read_tracking_csv};
use midsole::ingest::instron::{InstronError, decode_export, parse_instron_csv};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

const INSTRON_CASES: u32 = 3000;
const TRACKING_CASES: u32 = 400;
const STUDY_CASES: u32 = 600;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// One random edit of a byte string; positions are taken modulo the length.
#[derive(Debug, Clone)]
enum Edit {
    Flip(usize, u8),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
    Truncate(usize),
    DuplicateLine(usize),
    /// Replace the text after the `=` or `,` at this position with one of the
    /// given troublesome values.
    Value(usize, &'static str),
}

const VALUES: &[&str] = &[
    "0",
    "-1",
    "-0.0",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "1e-320",
    "[]",
    "[-1.0]",
    "[0.0, nan]",
    "\"\"",
    "\"x\"",
    "true",
    "99999999999999999999",
    "-2147483649",
    "1,5",
    "0;0;0",
    "\"\u{feff}\"",
    "\u{0}",
    "(kN)",
    "[1, 1]",
];

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(p, b)| Edit::Flip(p, b)),
        (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..16)).prop_map(|(p, b)| Edit::Insert(p, b)),
        (any::<usize>(), 1usize..64).prop_map(|(p, n)| Edit::Delete(p, n)),
        any::<usize>().prop_map(Edit::Truncate),
        any::<usize>().prop_map(Edit::DuplicateLine),
        (any::<usize>(), proptest::sample::select(VALUES)).prop_map(|(p, v)| Edit::Value(p, v)),
    ]
}

fn apply(mut b: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        let n = b.len().max(1);
        match e {
            Edit::Flip(p, x) if !b.is_empty() => b[p % n] ^= x | 1,
            Edit::Insert(p, x) => {
                let at = p % (b.len() + 1);
                b.splice(at..at, x.iter().copied());
            }
            Edit::Delete(p, k) if !b.is_empty() => {
                let at = p % n;
                b.drain(at..(at + k).min(b.len()));
            }
            Edit::Truncate(p) => b.truncate(p % (b.len() + 1)),
            Edit::DuplicateLine(p) if !b.is_empty() => {
                let at = p % n;
                let start = b[..at].iter().rposition(|&c| c == b'\n').map_or(0, |i| i + 1);
                let end = b[at..].iter().position(|&c| c == b'\n').map_or(b.len(), |i| at + i + 1);
                let line = b[start..end].to_vec();
                b.splice(end..end, line);
            }
            Edit::Value(p, v) if !b.is_empty() => {
                let at = p % n;
                if let Some(eq) = b[..at].iter().rposition(|&c| c == b'=' || c == b',') {
                    let end = b[at..].iter().position(|&c| c == b'\n').map_or(b.len(), |i| at + i);
                    b.splice(eq + 1..end, v.bytes());
                }
            }
            _ => {}
        }
    }
    b
}

/// Valid inputs mutated by 1–6 edits, or random bytes (a tenth of the cases).
fn input(seeds: Vec<Vec<u8>>, max_random: usize) -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        9 => (proptest::sample::select(seeds), proptest::collection::vec(edit(), 1..7))
            .prop_map(|(s, e)| apply(s, &e)),
        1 => proptest::collection::vec(any::<u8>(), 0..max_random),
    ]
}

/// Run `cases` inputs through `check` on a thread, failing if it stops making
/// progress (a hang) for `stall_s` seconds. Returns the number of cases run.
fn run_guarded(
    name: &'static str,
    cases: u32,
    strategy: impl Strategy<Value = Vec<u8>> + Send + 'static,
    check: impl Fn(&[u8]) -> Result<(), TestCaseError> + Send + 'static,
) -> usize {
    static PROGRESS: AtomicUsize = AtomicUsize::new(0);
    let done = std::sync::Arc::new(AtomicUsize::new(0));
    let d = done.clone();
    let worker = std::thread::spawn(move || {
        // A fixed seed: the same inputs on every run, so a failure reproduces.
        let rng = TestRng::from_seed(RngAlgorithm::ChaCha, &[17; 32]);
        let config = Config { cases, failure_persistence: None, ..Config::default() };
        let mut runner = TestRunner::new_with_rng(config, rng);
        let r = runner.run(&strategy, |bytes| {
            d.fetch_add(1, Ordering::Relaxed);
            PROGRESS.fetch_add(1, Ordering::Relaxed);
            check(&bytes)
        });
        if let Err(e) = r {
            panic!("{name}: {e}");
        }
    });
    let mut last = (done.load(Ordering::Relaxed), std::time::Instant::now());
    while !worker.is_finished() {
        std::thread::sleep(std::time::Duration::from_millis(50));
        let now = done.load(Ordering::Relaxed);
        if now != last.0 {
            last = (now, std::time::Instant::now());
        } else if last.1.elapsed() > std::time::Duration::from_secs(60) {
            panic!("{name}: no progress for 60 s after {now} inputs: a reader hangs");
        }
    }
    if let Err(p) = worker.join() {
        std::panic::resume_unwind(p);
    }
    done.load(Ordering::Relaxed)
}

const BLUEHILL: &str = "\"Test name\",\"SOFT RF-1\"\n\"Sample rate\",\"2000 Hz\"\n\n\"Time (s)\",\"Extension (mm)\",\"Load (N)\"\n\"0.0000\",\"0.000\",\"0.0\"\n\"0.0005\",\"0.100\",\"12.5\"\n\"0.0010\",\"0.400\",\"60.0\"\n\"0.0015\",\"0.200\",\"20.0\"\n";

#[test]
fn instron_reader_parses_or_names_file_and_line() {
    let mut seeds: Vec<Vec<u8>> = vec![BLUEHILL.as_bytes().to_vec()];
    seeds.push(BLUEHILL.replace(',', ";").replace("0.", "0,").replace("2.5", "2,5").into_bytes());
    let units: Vec<u16> = BLUEHILL.encode_utf16().collect();
    seeds.push([0xFF, 0xFE].into_iter().chain(units.iter().flat_map(|u| u.to_le_bytes())).collect());
    // two shipped files, one of each layout, cut to their first 60 lines
    let manifest = std::fs::read_to_string(repo().join("data/instron/manifest.toml")).unwrap();
    let files: Vec<&str> = manifest.lines().filter_map(|l| l.strip_prefix("file = \"")?.strip_suffix('"')).collect();
    for f in [files[0], files[files.len() - 1]] {
        let text = std::fs::read_to_string(repo().join("data/instron").join(f)).unwrap();
        seeds.push(text.lines().take(60).map(|l| format!("{l}\n")).collect::<String>().into_bytes());
    }
    let with_line = std::sync::Arc::new(AtomicUsize::new(0));
    let w = with_line.clone();
    let n = run_guarded("instron", INSTRON_CASES, input(seeds, 4096), move |bytes| {
        let path = Path::new("fuzz/rep01.csv");
        let r: Result<_, InstronError> = decode_export(bytes, path).and_then(|t| parse_instron_csv(&t, path));
        if let Err(e) = r {
            let msg = e.to_string();
            prop_assert!(msg.starts_with("fuzz/rep01.csv:"), "error does not name the file: {}", msg);
            prop_assert_eq!(e.path(), path);
            if let Some(l) = e.line() {
                w.fetch_add(1, Ordering::Relaxed);
                prop_assert!(msg.starts_with(&format!("fuzz/rep01.csv:{l}:")), "line not named: {}", msg);
            }
        }
        Ok(())
    });
    eprintln!("instron reader: {n} inputs, {} errors with a line", with_line.load(Ordering::Relaxed));
    assert_eq!(n, INSTRON_CASES as usize);
}

/// The message of a Fukuchi error names `path`, and its line when it is a parse error.
fn names_file_and_line(e: &FukuchiError, path: &Path) -> Result<(), TestCaseError> {
    let msg = e.to_string();
    prop_assert!(msg.contains(&path.display().to_string()), "error does not name the file: {}", msg);
    if let FukuchiError::Parse { line, .. } = e {
        prop_assert!(msg.contains(&format!("{}:{line}:", path.display())), "line not named: {}", msg);
    }
    Ok(())
}

#[test]
fn tracking_reader_parses_or_names_file_and_line() {
    let data = repo().join("../shared/data/tracking");
    let seeds = vec![std::fs::read(data.join("RBDS001runT35.csv")).unwrap()];
    let subjects = vec![std::fs::read(data.join("subjects.csv")).unwrap()];
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("RBDS001runT35.csv");
    let n = run_guarded("tracking", TRACKING_CASES, input(seeds, 4096), move |bytes| {
        std::fs::write(&p, bytes).unwrap();
        if let Err(e) = read_tracking_csv(&p, 1) {
            names_file_and_line(&e, &p)?;
        }
        Ok(())
    });
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("subjects.csv");
    let m = run_guarded("subjects", TRACKING_CASES / 4, input(subjects, 1024), move |bytes| {
        std::fs::write(&p, bytes).unwrap();
        if let Err(e) = read_subjects_csv(&p) {
            names_file_and_line(&e, &p)?;
        }
        Ok(())
    });
    eprintln!("tracking reader: {n} inputs; subjects table: {m} inputs");
    assert_eq!(n + m, (TRACKING_CASES + TRACKING_CASES / 4) as usize);
}

#[test]
fn study_loader_parses_or_names_file_and_line() {
    let quick = std::fs::read_to_string(repo().join("pipeline/quick.toml")).unwrap();
    // absolute catalogue and data folders, so the copies in the temporary folder resolve
    let fixed = format!(
        "{}\n",
        quick
            .replace("[study]", &format!("[study]\ncatalogue = \"{}\"", repo().join("data/materials").display()))
            .replace("../../shared/data", &repo().join("../shared/data").display().to_string())
    );
    let seeds = vec![fixed.clone().into_bytes()];
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("study.toml");
    std::fs::write(&p, &fixed).unwrap();
    midsole::stages::load_study(&p).expect("the seed study is valid");
    let with_line = std::sync::Arc::new(AtomicUsize::new(0));
    let w = with_line.clone();
    let n = run_guarded("study", STUDY_CASES, input(seeds, 2048), move |bytes| {
        std::fs::write(&p, bytes).unwrap();
        if let Err(e) = midsole::stages::load_study(&p) {
            let msg = format!("{e:#}");
            prop_assert!(msg.contains(&p.display().to_string()), "error does not name the file: {}", msg);
            if msg.contains("line ") {
                w.fetch_add(1, Ordering::Relaxed);
            }
        }
        Ok(())
    });
    eprintln!("study loader: {n} inputs, {} errors naming a line", with_line.load(Ordering::Relaxed));
    assert_eq!(n, STUDY_CASES as usize);
}
