//! Worker processes: run independent jobs as child processes of this binary.
//!
//! Used for work that must not share a process, above all IPOPT solves (MUMPS
//! is not thread-safe, coin-or/Ipopt#733). Each job is one invocation of the
//! current executable with its own arguments; results travel through the
//! artifact store, so a job is done when its artifacts exist. At most `workers`
//! children run at once; jobs start in the given (deterministic) order.

use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// One job: a label for messages and the arguments passed to the executable.
#[derive(Debug, Clone)]
pub struct Job {
    pub label: String,
    pub args: Vec<String>,
}

/// Outcome of one job.
#[derive(Debug, Clone)]
pub struct JobOutcome {
    pub label: String,
    pub ok: bool,
    /// Exit status and the tail of stderr when the job failed.
    pub message: String,
}

/// The executable that runs jobs: `MIDSOLE_BIN` if set (tests point it at the
/// built binary), else the current executable.
pub fn worker_exe() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("MIDSOLE_BIN") {
        return Ok(PathBuf::from(p));
    }
    std::env::current_exe().context("cannot locate the midsole executable for worker processes")
}

/// Run `jobs` with at most `workers` concurrent child processes; `on_done` is
/// called after each job (e.g. to advance a progress bar).
pub fn run_jobs(jobs: &[Job], workers: usize, on_done: impl Fn(&JobOutcome) + Sync) -> Result<Vec<JobOutcome>> {
    let exe = worker_exe()?;
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<JobOutcome>>> = Mutex::new(vec![None; jobs.len()]);
    std::thread::scope(|s| {
        for _ in 0..workers.max(1).min(jobs.len().max(1)) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= jobs.len() {
                        break;
                    }
                    let job = &jobs[i];
                    let out = Command::new(&exe).args(&job.args).stdin(Stdio::null()).stdout(Stdio::null()).output();
                    let outcome = match out {
                        Ok(o) if o.status.success() => {
                            JobOutcome { label: job.label.clone(), ok: true, message: String::new() }
                        }
                        Ok(o) => {
                            let err = String::from_utf8_lossy(&o.stderr);
                            let tail: Vec<&str> = err.lines().rev().take(5).collect();
                            let tail: Vec<&str> = tail.into_iter().rev().collect();
                            JobOutcome {
                                label: job.label.clone(),
                                ok: false,
                                message: format!("{}: {}", o.status, tail.join(" | ")),
                            }
                        }
                        Err(e) => {
                            JobOutcome { label: job.label.clone(), ok: false, message: format!("cannot start: {e}") }
                        }
                    };
                    on_done(&outcome);
                    results.lock().unwrap()[i] = Some(outcome);
                }
            });
        }
    });
    Ok(results.into_inner().unwrap().into_iter().map(|o| o.expect("every job ran")).collect())
}

/// Default number of worker processes: the available cores.
pub fn default_workers() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}
