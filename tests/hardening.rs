//! Faults a hostile but realistic user injects (issue 17), each through the
//! `midsole` binary on a tiny study (subject 1, the default runner, SOFT, N = 50,
//! W = 100): a damaged and a deleted solve item, a study whose solves all fail, a
//! killed run, leftover temporary folders, a bad `MIDSOLE_WORKERS`, a closed pipe,
//! and a threaded OpenBLAS in place of the serial one. The README's
//! "Reliability" section lists what the user sees for each.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A study file in `dir` with its store in `dir/artifacts` and `max_iter` for
/// every solve (5: the solves fail within a second; 40: a few seconds each).
fn tiny_study(dir: &Path, max_iter: i32) -> PathBuf {
    let data = repo().join("../shared/data");
    let text = format!(
        "[study]\nname = \"tiny\"\nartifacts = \"artifacts\"\ncatalogue = \"{catalogue}\"\n\
         [tracking]\ndata_dir = \"{data}\"\nsubjects = [1]\nnodes = 50\n\
         [cohort]\nseed = 2019\nrandomized_per_subject = 0\n\
         [solve]\nmaterials = [\"soft\"]\nreference = \"soft\"\nweights = [100.0]\nmax_iter = {max_iter}\nworkers = 1\n",
        catalogue = repo().join("data/materials").display(),
        data = data.display(),
    );
    let p = dir.join("tiny.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// The binary under test: this build's, or `MIDSOLE_TEST_EXE` (to show that an
/// older build fails these tests).
fn exe() -> PathBuf {
    std::env::var_os("MIDSOLE_TEST_EXE").map(PathBuf::from).unwrap_or_else(|| env!("CARGO_BIN_EXE_midsole").into())
}

fn command(dir: &Path, args: &[&str]) -> Command {
    let mut c = Command::new(exe());
    c.args(args)
        .current_dir(dir)
        .env("MIDSOLE_BIN", exe())
        .env_remove("MIDSOLE_ARTIFACTS")
        .env_remove("MIDSOLE_WORKERS");
    c
}

/// Run to completion, but never longer than `limit_s` (a hang fails the test
/// instead of the CI job; no assertion on how long it took).
fn run_bounded(mut c: Command, limit_s: u64) -> Output {
    let mut child = c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("start midsole");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(limit_s);
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!("midsole did not finish in {limit_s} s:\n{}", String::from_utf8_lossy(&out.stderr));
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

fn midsole(dir: &Path, args: &[&str]) -> (bool, String, String) {
    let out = run_bounded(command(dir, args), 300);
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Every file under `dir` with its bytes (a snapshot to compare before/after).
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut v = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.filter_map(|e| e.ok()) {
            let p = e.path();
            if p.is_dir() {
                v.push((p.clone(), Vec::new()));
                stack.push(p);
            } else {
                v.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    v.sort();
    v
}

fn paths(dir: &Path) -> Vec<PathBuf> {
    snapshot(dir).into_iter().map(|(p, _)| p).collect()
}

fn dirs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

/// The one stage artifact folder of `stage`.
fn only_key(store: &Path, stage: &str) -> PathBuf {
    let v: Vec<PathBuf> = dirs(&store.join(stage))
        .into_iter()
        .filter(|p| !p.ends_with("items") && !p.file_name().unwrap().to_string_lossy().starts_with('.'))
        .collect();
    assert_eq!(v.len(), 1, "{stage}: {v:?}");
    v[0].clone()
}

fn items(store: &Path) -> Vec<PathBuf> {
    dirs(&store.join("solve/items"))
        .into_iter()
        .filter(|p| !p.file_name().unwrap().to_string_lossy().starts_with('.'))
        .collect()
}

/// Assert that item `d` and the item of the same name in `other_store` hold
/// byte-identical results (solution, outputs, both multiplier tables).
fn assert_same_results(d: &Path, other_store: &Path) {
    let other = other_store.join("solve/items").join(d.file_name().unwrap());
    for f in ["solution.parquet", "outputs.parquet", "multipliers_g.parquet", "multipliers_x.parquet"] {
        assert!(std::fs::read(d.join(f)).unwrap() == std::fs::read(other.join(f)).unwrap(), "{f} differs");
    }
}

/// Run `study`'s solve stage into `store` with one more environment variable set.
fn solve_stage_in(study: &Path, store: &Path, (var, value): (&str, &str)) {
    let mut c = command(study.parent().unwrap(), &["run", "--study", study.to_str().unwrap(), "--stage", "solve"]);
    c.env("MIDSOLE_ARTIFACTS", store).env(var, value);
    let out = run_bounded(c, 600);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// The note `name` of an item's manifest.
fn manifest_note(item: &Path, name: &str) -> serde_json::Value {
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(item.join("manifest.json")).unwrap()).unwrap();
    m["notes"][name].clone()
}

/// The numerical environment an item's manifest records.
fn numerical_environment(item: &Path) -> serde_json::Value {
    manifest_note(item, midsole::stages::solve::chain::ENVIRONMENT_NOTE)
}

fn item_named(store: &Path, prefix: &str) -> PathBuf {
    items(store)
        .into_iter()
        .find(|d| {
            let m: serde_json::Value =
                serde_json::from_slice(&std::fs::read(d.join("manifest.json")).unwrap()).unwrap();
            m["item"].as_str().unwrap().starts_with(prefix)
        })
        .unwrap_or_else(|| panic!("no item {prefix}"))
}

/// A pid that no process has now: a child that has exited and been reaped.
fn dead_pid() -> u32 {
    let mut c = Command::new("true").spawn().unwrap();
    let pid = c.id();
    c.wait().unwrap();
    pid
}

fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap().trim().replace(['@', '/'], "_")
}

#[test]
fn damaged_or_deleted_items_are_reported_by_status_and_re_solved_by_the_next_run() {
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 5);
    let s = study.to_str().unwrap();
    let store = tmp.path().join("artifacts");
    let (ok, out, err) = midsole(tmp.path(), &["run", "--study", s]);
    assert!(ok, "{out}\n{err}");
    let chain_item = item_named(&store, "S001-M00");
    let guess_item = item_named(&store, "guess/");
    let originals: Vec<Vec<u8>> =
        [&chain_item, &guess_item].iter().map(|d| std::fs::read(d.join("solution.parquet")).unwrap()).collect();
    let measures = std::fs::read(only_key(&store, "metabolics").join("measures.parquet")).unwrap();

    // One byte flipped in the chain item, the guess item deleted.
    let f = chain_item.join("solution.parquet");
    let mut bytes = std::fs::read(&f).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0x01;
    std::fs::write(&f, &bytes).unwrap();
    std::fs::remove_dir_all(&guess_item).unwrap();

    // status says so, and changes nothing on disk.
    let before = snapshot(&store);
    let (ok, out, err) = midsole(tmp.path(), &["status", "--study", s, "--json"]);
    assert!(ok, "{err}");
    let st: serde_json::Value = serde_json::from_str(&out).unwrap();
    let solve = st.as_array().unwrap().iter().find(|x| x["stage"] == "solve").unwrap();
    assert_eq!(solve["state"], "partial", "{out}");
    let detail = solve["detail"].as_str().unwrap();
    assert!(detail.contains("1 missing, 1 damaged"), "{detail}");
    assert!(snapshot(&store) == before, "status changed the store");

    // The downstream stage, forced: the items are re-solved (the damaged one moved to the
    // trash), byte-identical to the first solve, and the measures are the same.
    let (ok, out, err) = midsole(tmp.path(), &["run", "--study", s, "--stage", "metabolics", "--force"]);
    assert!(ok, "{out}\n{err}");
    assert!(err.contains("items are missing or damaged"), "{err}");
    let again: Vec<Vec<u8>> = [&chain_item, &guess_item]
        .iter()
        .map(|d| std::fs::read(d.join("solution.parquet")).expect("item re-solved"))
        .collect();
    assert!(again == originals, "re-solved items differ from the first solve");
    let key = chain_item.file_name().unwrap().to_string_lossy().to_string();
    let trash = dirs(&store.join(".trash"));
    assert!(
        trash.iter().any(|d| d.file_name().unwrap().to_string_lossy().starts_with(&key)),
        "the damaged item is not in the trash: {trash:?}"
    );
    let measures2 = std::fs::read(only_key(&store, "metabolics").join("measures.parquet")).unwrap();
    assert!(measures == measures2, "metabolics computed other numbers");
    let (_, out, _) = midsole(tmp.path(), &["status", "--study", s, "--json"]);
    let st: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(st.as_array().unwrap().iter().all(|x| x["state"] == "fresh"), "{out}");
}

#[test]
fn a_study_without_a_successful_solve_gets_a_report_that_says_what_is_missing() {
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 5);
    let s = study.to_str().unwrap();
    let store = tmp.path().join("artifacts");
    // A temporary folder of a killed attempt (its pid is gone) and one of a live process.
    let stale = store.join(format!("report/.tmp-{}-1-1@{}", dead_pid(), host()));
    let live = store.join(format!("report/.tmp-{}-1-2@{}", std::process::id(), host()));
    let legacy = store.join(format!("solve/items/.tmp-{}-1-3", dead_pid()));
    for d in [&stale, &live, &legacy] {
        std::fs::create_dir_all(d).unwrap();
        std::fs::write(d.join("part.parquet"), b"PAR1").unwrap();
    }
    // clean --dry-run lists the stale ones, and only those.
    let (ok, out, err) =
        midsole(tmp.path(), &["clean", "--unreferenced", "--dry-run", "--studies", tmp.path().to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(out.contains(&stale.display().to_string()) && out.contains(&legacy.display().to_string()), "{out}");
    assert!(!out.contains(&live.display().to_string()), "{out}");
    assert!(stale.exists(), "dry run removed something");

    let (ok, out, err) = midsole(tmp.path(), &["run", "--study", s]);
    assert!(ok, "{out}\n{err}");
    assert!(!stale.exists() && !legacy.exists(), "stale temporary folders left");
    assert!(live.exists(), "a live process's temporary folder was removed");
    let md = std::fs::read_to_string(only_key(&store, "report").join("report.md")).unwrap();
    assert!(md.contains("## Missing results") && md.contains("No solve passed the checks (1 of 1 failed"), "{md}");
    // The failed item was retried cold, and its record and `midsole profile` show the
    // retry apart, as a part of the item's solves (issue 15's profile).
    let items: Vec<serde_json::Value> = std::fs::read_dir(store.join("solve/items"))
        .unwrap()
        .filter_map(|e| std::fs::read_to_string(e.unwrap().path().join("record.json")).ok())
        .map(|t| serde_json::from_str(&t).unwrap())
        .collect();
    let retried: Vec<_> = items.iter().filter(|r| r["attempts"] == 2).collect();
    assert!(!retried.is_empty(), "no retried item: {items:?}");
    for r in &retried {
        let (retry, solve) = (&r["profile"]["retry"], &r["profile"]["solve"]);
        assert_eq!(retry["solves"], 1, "{r}");
        assert!(retry["iterations"].as_u64().unwrap() <= solve["iterations"].as_u64().unwrap(), "{r}");
        assert!(retry["wall_s"].as_f64().unwrap() > 0.0, "{r}");
    }
    let (ok, prof, err) = midsole(tmp.path(), &["profile", "--study", s, "--json"]);
    assert!(ok, "{err}");
    let prof: serde_json::Value = serde_json::from_str(&prof).unwrap();
    let retry_solves: u64 =
        prof["profile"]["kinds"].as_object().unwrap().values().map(|k| k["retry"]["solves"].as_u64().unwrap()).sum();
    assert_eq!(retry_solves, retried.len() as u64, "{prof}");
    for f in ["fig7_grf.svg", "fig7_excitations.svg", "fig8_e_met.svg"] {
        let svg = std::fs::read_to_string(only_key(&store, "report").join(f)).unwrap();
        assert!(svg.starts_with("<svg") && !svg.contains("NaN"), "{f}");
    }
}

#[test]
fn plan_and_status_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 5);
    let s = study.to_str().unwrap();
    let store = tmp.path().join("artifacts");
    let (ok, out, err) = midsole(tmp.path(), &["plan", "--study", s]);
    assert!(ok, "{err}");
    assert!(out.contains("1 chains, 1 of 1 problems pending"), "{out}");
    assert!(!store.exists(), "plan wrote {:?}", paths(&store));
    let (ok, out, err) = midsole(tmp.path(), &["status", "--study", s]);
    assert!(ok, "{err}");
    assert!(out.contains("missing"), "{out}");
    assert!(!store.exists(), "status wrote {:?}", paths(&store));
}

#[test]
fn a_bad_worker_count_is_an_error_naming_the_variable_and_leaves_no_empty_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 5);
    let s = study.to_str().unwrap();
    for bad in ["abc", "-3", "0"] {
        let out = run_bounded(
            {
                let mut c = command(tmp.path(), &["run", "--study", s, "--stage", "solve"]);
                c.env("MIDSOLE_WORKERS", bad);
                c
            },
            300,
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "MIDSOLE_WORKERS={bad} accepted");
        assert!(err.contains(&format!("MIDSOLE_WORKERS=`{bad}`")), "{err}");
        assert!(
            !tmp.path().join("artifacts/solve").exists(),
            "the failed stage left {:?}",
            dirs(&tmp.path().join("artifacts/solve"))
        );
    }
}

#[test]
fn show_into_a_closed_pipe_does_not_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 5);
    let (ok, _, err) = midsole(tmp.path(), &["run", "--study", study.to_str().unwrap(), "--stage", "ingest_instron"]);
    assert!(ok, "{err}");
    let curves = only_key(&tmp.path().join("artifacts"), "ingest_instron").join("curves.parquet");
    // `midsole show big.parquet | head -1`: the reader goes away after one line.
    let mut child: Child = command(tmp.path(), &["show", curves.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(child.stdout.take().unwrap()), &mut line).unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!line.is_empty());
    assert!(out.status.success() && !err.contains("panicked"), "{:?}: {err}", out.status);
}

/// Processes whose parent is `pid`.
fn children_of(pid: u32) -> Vec<u32> {
    let mut v = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().filter_map(|e| e.ok()) {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else { continue };
        // pid (comm) state ppid …; comm may contain spaces, so split after the last ')'.
        let ppid = stat.rsplit_once(')').and_then(|(_, r)| r.split_whitespace().nth(1)?.parse::<u32>().ok());
        if ppid == Some(pid) {
            v.push(p);
        }
    }
    v
}

fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| !s.rsplit_once(')').is_some_and(|(_, r)| r.trim_start().starts_with('Z')))
        .unwrap_or(false)
}

#[test]
fn workers_die_with_a_killed_run_and_finish_no_item() {
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 40);
    let s = study.to_str().unwrap();
    let store = tmp.path().join("artifacts");
    let (ok, _, err) = midsole(tmp.path(), &["run", "--study", s, "--stage", "cohort"]);
    assert!(ok, "{err}");
    let mut run =
        command(tmp.path(), &["run", "--study", s]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    // Wait for the guess worker to start solving (it takes several seconds at max_iter 40).
    let mut workers = Vec::new();
    for _ in 0..600 {
        workers = children_of(run.id());
        if !workers.is_empty() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(!workers.is_empty(), "no worker process started");
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert!(items(&store).is_empty(), "the guess finished before the run was killed; the test cannot tell");
    run.kill().unwrap(); // SIGKILL: no handler of ours runs
    run.wait().unwrap();
    // The workers are re-parented and get their parent-death signal; wait until they are gone.
    for _ in 0..1200 {
        if !workers.iter().any(|&w| alive(w)) {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let left: Vec<u32> = workers.iter().copied().filter(|&w| alive(w)).collect();
    assert!(left.is_empty(), "workers {left:?} outlived the killed run");
    assert!(items(&store).is_empty(), "a worker finished an item after its run was killed");
    // The killed attempt's temporary folders are removed by the next start.
    let (ok, _, err) = midsole(tmp.path(), &["run", "--study", s, "--stage", "cohort"]);
    assert!(ok, "{err}");
    for stage in dirs(&store) {
        for d in dirs(&stage).into_iter().chain(dirs(&stage.join("items"))) {
            assert!(!d.file_name().unwrap().to_string_lossy().starts_with(".tmp-"), "left: {}", d.display());
        }
    }
}

/// Debian's threaded OpenBLAS, unpacked (not installed) by `scripts/setup.sh`.
fn threaded_blas_dir() -> PathBuf {
    let root = std::env::var_os("MIDSOLE_THREADED_BLAS_ROOT")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/var/cache/midsole/openblas-pthread"));
    let d = root.join("usr/lib/x86_64-linux-gnu/openblas-pthread");
    assert!(d.join("libblas.so.3").exists(), "{} missing: run `make setup` (scripts/setup.sh)", d.display());
    d
}

#[test]
fn a_threaded_openblas_gives_the_serial_bits_and_mixed_environments_are_reported() {
    let blas = threaded_blas_dir();
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 40);
    let s = study.to_str().unwrap();
    let serial = tmp.path().join("serial");
    let threaded = tmp.path().join("threaded");
    let solve_in = |store: &Path, threads: bool| {
        let mut c = command(tmp.path(), &["run", "--study", s, "--stage", "solve"]);
        c.env("MIDSOLE_ARTIFACTS", store);
        if threads {
            // The threaded library first on the search path, asked for 8 threads.
            c.env("LD_LIBRARY_PATH", &blas).env("OPENBLAS_NUM_THREADS", "8").env("OMP_NUM_THREADS", "8");
        }
        let out = run_bounded(c, 600);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    solve_in(&serial, false);
    solve_in(&threaded, true);
    let a = items(&serial);
    assert_eq!(a.len(), 2, "guess and one chain item");
    for d in &a {
        assert_same_results(d, &threaded);
        // Each manifest records the libraries the item was solved with, on one BLAS thread.
        let env = &numerical_environment(&threaded.join("solve/items").join(d.file_name().unwrap()));
        assert_eq!(env["blas_threads"], 1, "{env}");
        let libs = env["libraries"].as_array().unwrap();
        assert!(libs.iter().any(|l| l["path"].as_str().unwrap().contains("openblas-pthread")), "{env}");
        assert!(libs.iter().any(|l| l["path"].as_str().unwrap().contains("ipopt")), "{env}");
        assert!(libs.iter().any(|l| l["path"].as_str().unwrap().contains("mumps")), "{env}");
    }
    // An item of the threaded store in the serial one: same key, same bits, other libraries.
    let guess = item_named(&serial, "guess/");
    std::fs::remove_dir_all(&guess).unwrap();
    let from = threaded.join("solve/items").join(guess.file_name().unwrap());
    std::fs::create_dir(&guess).unwrap();
    for e in std::fs::read_dir(&from).unwrap().filter_map(|e| e.ok()) {
        std::fs::copy(e.path(), guess.join(e.file_name())).unwrap();
    }
    let mut c = command(tmp.path(), &["run", "--study", s, "--stage", "solve", "--force"]);
    c.env("MIDSOLE_ARTIFACTS", &serial);
    let out = run_bounded(c, 300);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("mixes items made in 2 numerical environments"), "{err}");
}

#[test]
fn a_worker_solve_prints_no_debug_lines() {
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 5);
    let s = study.to_str().unwrap();
    let (ok, _, err) = midsole(tmp.path(), &["run", "--study", s, "--stage", "cohort"]);
    assert!(ok, "{err}");
    let (_, out, _) = midsole(tmp.path(), &["status", "--study", s, "--json"]);
    let st: serde_json::Value = serde_json::from_str(&out).unwrap();
    let key = |stage: &str| st.as_array().unwrap().iter().find(|x| x["stage"] == stage).unwrap()["key"].clone();
    let inputs = format!("cohort={},tracking={}", key("cohort").as_str().unwrap(), key("tracking").as_str().unwrap());
    let store = tmp.path().join("artifacts");
    // The generic guess: a standing solve and a running solve, each ending in ipopt's Solution.
    let (ok, _, err) = midsole(
        tmp.path(),
        &["worker", "solve", "--study", s, "--store", store.to_str().unwrap(), "--inputs", &inputs, "--subject", "1"],
    );
    assert!(ok, "{err}");
    assert!(!err.contains("num_dual_vars") && !err.contains("mult_g"), "the ipopt crate's dbg! output:\n{err}");
}

#[test]
fn every_cpu_runs_the_same_blas_kernels_unless_the_caller_chooses_others() {
    use midsole::ocp::numenv::{BLAS_CORE, BLAS_CORE_ENV, cpu_runs_blas_core};
    if !cpu_runs_blas_core() {
        eprintln!("skipped: this CPU cannot run OpenBLAS's Haswell kernels, so nothing is pinned");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 40);
    let s = study.to_str().unwrap();
    let solve_in = |store: &Path, core: Option<&str>| {
        let mut c = command(tmp.path(), &["run", "--study", s, "--stage", "solve"]);
        c.env("MIDSOLE_ARTIFACTS", store);
        match core {
            Some(k) => c.env(BLAS_CORE_ENV, k),
            None => c.env_remove(BLAS_CORE_ENV),
        };
        let out = run_bounded(c, 600);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    };
    let kernels =
        |d: &Path| -> String { numerical_environment(d)["openblas"].as_str().unwrap_or_default().to_string() };
    // Left to itself OpenBLAS picks the kernels of the CPU it finds (Cooperlake on an
    // AVX-512 EPYC, Zen or Haswell elsewhere): the run must not leave it that choice.
    let (own, haswell, chosen) = (tmp.path().join("own"), tmp.path().join("haswell"), tmp.path().join("chosen"));
    solve_in(&own, None);
    solve_in(&haswell, Some(BLAS_CORE));
    solve_in(&chosen, Some("Sandybridge"));
    let a = items(&own);
    assert_eq!(a.len(), 2, "guess and one chain item");
    for d in &a {
        let k = kernels(d);
        if k.is_empty() {
            eprintln!("the BLAS is not OpenBLAS ({}): nothing to pin", d.display());
            return;
        }
        assert!(k.split_whitespace().any(|w| w == BLAS_CORE), "{k}");
        assert_same_results(d, &haswell);
        // The caller's own choice wins, and the manifest says which kernels made the item.
        let k = kernels(&chosen.join("solve/items").join(d.file_name().unwrap()));
        assert!(k.split_whitespace().any(|w| w == "Sandybridge"), "{k}");
    }
}

#[test]
fn the_mumps_built_for_this_cpu_gives_the_installed_ones_bits() {
    use midsole::ocp::numenv::{TUNED_MUMPS_DIR, TUNED_MUMPS_ENV, cpu_runs_x86_64_v3};
    if !cpu_runs_x86_64_v3() {
        eprintln!("skipped: this CPU is not x86-64-v3, so scripts/build-mumps.sh builds nothing");
        return;
    }
    let dir = std::env::var_os(TUNED_MUMPS_ENV).map(PathBuf::from).unwrap_or_else(|| PathBuf::from(TUNED_MUMPS_DIR));
    assert!(
        dir.join("libdmumps_seq-5.5.so").exists(),
        "{} missing: run `make setup` (scripts/build-mumps.sh)",
        dir.display()
    );
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 40);
    let s = study.to_str().unwrap();
    let solve_in = |store: &Path, mumps: &std::ffi::OsStr| {
        let mut c = command(tmp.path(), &["run", "--study", s, "--stage", "solve"]);
        c.env("MIDSOLE_ARTIFACTS", store).env(TUNED_MUMPS_ENV, mumps);
        let out = run_bounded(c, 600);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    };
    let (installed, tuned) = (tmp.path().join("installed"), tmp.path().join("tuned"));
    solve_in(&installed, "system".as_ref());
    solve_in(&tuned, dir.as_os_str());
    let mumps_of = |d: &Path| -> String {
        let libs = numerical_environment(d)["libraries"].as_array().unwrap().clone();
        let path = |l: &serde_json::Value| l["path"].as_str().unwrap().to_string();
        libs.iter().map(path).find(|p| p.contains("libdmumps_seq")).unwrap_or_default()
    };
    let a = items(&installed);
    assert_eq!(a.len(), 2, "guess and one chain item");
    for d in &a {
        assert_same_results(d, &tuned);
        let other = tuned.join("solve/items").join(d.file_name().unwrap());
        // Each manifest says which library made the item.
        assert!(!Path::new(&mumps_of(d)).starts_with(&dir), "{}", mumps_of(d));
        assert!(Path::new(&mumps_of(&other)).starts_with(&dir), "{}", mumps_of(&other));
    }
}

#[test]
fn midsoles_one_rhs_blas_gives_openblass_bits() {
    use midsole::ocp::blas::SWITCH_ENV;
    if !(std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")) {
        eprintln!("skipped: without AVX2 and FMA every BLAS call goes to OpenBLAS");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 40);
    let solve_in = |store: &Path, switch: &str| solve_stage_in(&study, store, (SWITCH_ENV, switch));
    let (openblas, ours) = (tmp.path().join("openblas"), tmp.path().join("ours"));
    solve_in(&openblas, "off");
    solve_in(&ours, "on");
    let served = |d: &Path| numerical_environment(d)["one_rhs_blas"].as_str().map(str::to_string);
    let a = items(&openblas);
    assert_eq!(a.len(), 2, "guess and one chain item");
    for d in &a {
        assert_same_results(d, &ours);
        let other = ours.join("solve/items").join(d.file_name().unwrap());
        // Each manifest says who served MUMPS's one-right-hand-side calls.
        assert_eq!(served(d), None);
        // With AVX-512F the factorization's products with N ≥ 2 are served too.
        let expected =
            if std::arch::is_x86_feature_detected!("avx512f") { "dgemm, dgemm panels, dtrsm" } else { "dgemm, dtrsm" };
        assert_eq!(served(&other).as_deref(), Some(expected));
    }
}

/// The binary counts MUMPS's factorizations and solves per solve (`ocp::mumps_calls`):
/// every IPOPT step factors the primal-dual matrix at least once and solves with it,
/// so a record with iterations and no calls means IPOPT's calls bypassed the binary's
/// `dmumps_c`.
#[test]
fn the_records_count_mumps_calls() {
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 40);
    let store = tmp.path().join("store");
    solve_stage_in(&study, &store, (midsole::ocp::blas::PANEL_SWITCH_ENV, "on"));
    let a = items(&store);
    assert_eq!(a.len(), 2, "guess and one chain item");
    let guess = item_named(&store, "guess/");
    for d in &a {
        let record: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("record.json")).unwrap()).unwrap();
        let p = &record["profile"]["solve"];
        let count = |k: &str| p[k].as_u64().unwrap_or_else(|| panic!("{}: no {k} in {p}", d.display()));
        let (it, f, s) = (count("iterations"), count("factorizations"), count("back_solves"));
        assert!(
            it > 1 && f + 1 >= it && s + 1 >= it,
            "{}: {it} iterations, {f} factorizations, {s} solves",
            d.display()
        );
        // A chain's solves take each direction from one solve of the factored system
        // (`fast_step_computation`): the quality-function oracle's two per iteration and
        // a few more after a rejected step, against about five per iteration with
        // IPOPT's residual check and refinement, which the generic solution keeps.
        assert_eq!(s < 3 * it, *d != guess, "{}: {s} solves for {it} iterations", d.display());
        // And they keep the Hessian shift from one matrix to the next
        // (`ocp::hessian_shift`), which the generic solution does not.
        let kept = count("kept_shifts");
        assert_eq!(kept > 0, *d != guess, "{}: {kept} matrices from a kept shift, {f} factorizations", d.display());
    }
}

#[test]
fn mumps_orderings_are_reused_with_scotchs_bits_and_a_damaged_file_is_written_again() {
    use midsole::ocp::ordering::{OrderingStats, STORE_FOLDER, SWITCH_ENV};
    let tmp = tempfile::tempdir().unwrap();
    let study = tiny_study(tmp.path(), 40);
    // MUMPS orders the primal-dual matrices of N = 50 with AMD, of N = 100 with SCOTCH.
    let text = std::fs::read_to_string(&study).unwrap();
    std::fs::write(&study, text.replace("nodes = 50", "nodes = 100")).unwrap();
    let solve_in = |store: &Path, switch: &str| solve_stage_in(&study, store, (SWITCH_ENV, switch));
    // (computed, reused, rejected) summed over a store's items.
    let orderings = |store: &Path| {
        items(store).iter().fold((0, 0, 0), |(c, r, x), d| {
            let note = manifest_note(d, midsole::stages::solve::chain::ORDERINGS_NOTE);
            let o: OrderingStats = serde_json::from_value(note).unwrap_or_else(|e| panic!("{}: {e}", d.display()));
            (c + o.computed, r + o.reused, x + o.rejected)
        })
    };
    let files = |store: &Path| {
        let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(store.join(STORE_FOLDER))
            .map(|rd| {
                rd.map(|e| e.unwrap().path())
                    .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap()))
                    .collect()
            })
            .unwrap_or_default();
        v.sort();
        v
    };
    let (scotch, memo, damaged) = (tmp.path().join("scotch"), tmp.path().join("memo"), tmp.path().join("damaged"));
    solve_in(&scotch, "off");
    solve_in(&memo, "on");
    let a = items(&scotch);
    assert_eq!(a.len(), 2, "guess and one chain item");
    for d in &a {
        assert_same_results(d, &memo);
    }
    let (computed, reused, rejected) = orderings(&memo);
    assert!(computed >= 1 && reused >= 1 && rejected == 0, "memo: {computed} computed, {reused} reused");
    assert_eq!(orderings(&scotch).1, 0, "switched off: nothing reused");
    assert!(files(&scotch).is_empty());
    let kept = files(&memo);
    assert!(!kept.is_empty() && kept.iter().all(|(name, _)| name.ends_with(".esmumps")), "{:?}", kept.len());

    // A store whose files are all damaged: each is rejected, SCOTCH orders again,
    // the results stay the same and the files are whole again.
    std::fs::create_dir_all(damaged.join(STORE_FOLDER)).unwrap();
    for (name, bytes) in &kept {
        let mut b = bytes.clone();
        let mid = b.len() / 2;
        b[mid] ^= 0x10;
        std::fs::write(damaged.join(STORE_FOLDER).join(name), b).unwrap();
    }
    solve_in(&damaged, "on");
    for d in &a {
        assert_same_results(d, &damaged);
    }
    assert!(orderings(&damaged).2 >= kept.len() as u64, "every damaged file rejected");
    assert_eq!(files(&damaged), kept);
}
