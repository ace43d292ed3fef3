//! Issue 15's chain and throughput figures, measured through the real solve stage
//! (worker processes, polish, retries, artifact writing), from an empty store each
//! repetition: subject 1 of the shared Fukuchi data, its default runner and one
//! randomized runner, SOFT and CONTROL, the default study's W = 1, 10, 100, 1000 at
//! N = 100 on the machine's cores. Prints per chain (runner × material) the median
//! wall time of its worker job, the generic solution's, and the problems per minute
//! of the whole stage. `MIDSOLE_BENCH_REPS` sets the repetitions (default 3).

use midsole::pipeline::table::Table;
use midsole::stages::solve::JobRow;
use midsole::stages::solve::record::SolveRow;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

const STUDY: &str = r#"
[study]
name = "bench-chain"
description = "issue 15 bench: subject 1, default + 1 randomized runner, SOFT and CONTROL, 4 W, N = 100"
artifacts = "store"
catalogue = "CATALOGUE"

[tracking]
data_dir = "DATA"
subjects = [1]
nodes = 100

[cohort]
seed = 2019
randomized_per_subject = 1

[solve]
materials = ["soft", "control"]
weights = [1.0, 10.0, 100.0, 1000.0]

[sensitivity]
enabled = false
"#;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// The typed rows of a stage table (the library's row struct is the schema).
fn rows<T: serde::Serialize + serde::de::DeserializeOwned>(table: &Path) -> Vec<T> {
    Table::read_parquet(table).and_then(|t| t.rows()).unwrap_or_else(|e| panic!("{}: {e:#}", table.display()))
}

fn find(dir: &Path, name: &str) -> Option<PathBuf> {
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        let p = e.path();
        if p.is_dir() {
            if let Some(f) = find(&p, name) {
                return Some(f);
            }
        } else if p.file_name().is_some_and(|n| n == name) {
            return Some(p);
        }
    }
    None
}

fn main() {
    // `cargo bench -- <filter>`: run only when the filter (if any) names this bench.
    let filter: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    if !filter.is_empty() && !filter.iter().any(|f| "chain".contains(f.as_str())) {
        return;
    }
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_midsole"));
    let data = std::env::var_os("MIDSOLE_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data")));
    let reps: usize = std::env::var("MIDSOLE_BENCH_REPS").ok().and_then(|s| s.parse().ok()).unwrap_or(3);
    let dir = std::env::temp_dir().join(format!("midsole-bench-chain-{}", std::process::id()));
    let mut chains: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    let (mut stage, mut throughput, mut counts) = (Vec::new(), Vec::new(), Vec::new());
    for rep in 0..reps {
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("bench folder");
        let study = dir.join("bench.toml");
        let catalogue = concat!(env!("CARGO_MANIFEST_DIR"), "/data/materials");
        let text = STUDY.replace("DATA", &data.to_string_lossy()).replace("CATALOGUE", catalogue);
        std::fs::write(&study, text).expect("study file");
        // Everything upstream of the solve stage first, so the timed run is the solves.
        let prep = Command::new(&bin).args(["--quiet", "run", "--stage", "cohort", "--study"]).arg(&study).status();
        assert!(prep.expect("midsole run").success(), "upstream stages failed");
        let t0 = Instant::now();
        let st = Command::new(&bin).args(["--quiet", "run", "--stage", "solve", "--study"]).arg(&study).status();
        let wall = t0.elapsed().as_secs_f64();
        assert!(st.expect("midsole run").success(), "solve stage failed");
        let store = dir.join("store");
        let jobs = find(&store.join("solve"), "jobs.parquet").expect("the solve stage's jobs table");
        for job in rows::<JobRow>(&jobs) {
            chains.entry(job.label).or_default().push(job.end_s - job.start_s);
        }
        let solves = find(&store.join("solve"), "solves.parquet").expect("the solve stage's solves table");
        let problems = rows::<SolveRow>(&solves).len() + 1; // + the generic solution
        stage.push(wall);
        counts.push(problems as f64);
        throughput.push(problems as f64 / (wall / 60.0));
        eprintln!("rep {}: solve stage {wall:.1} s, {problems} problems", rep + 1);
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!("chain (W = 1, 10, 100, 1000; N = 100)   median wall [s] over {reps} runs");
    for (label, t) in &chains {
        println!(
            "  {label:36} {:8.1}   (min {:.1}, max {:.1})",
            median(t.clone()),
            t.iter().cloned().fold(f64::INFINITY, f64::min),
            t.iter().cloned().fold(0.0, f64::max)
        );
    }
    println!(
        "solve stage ({} problems, {} workers): median {:.1} s, {:.2} problems per minute",
        median(counts),
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        median(stage),
        median(throughput)
    );
}
