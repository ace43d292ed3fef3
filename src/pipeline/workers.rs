//! Worker processes: run independent jobs as child processes of this binary.
//!
//! Used for work that must not share a process, above all IPOPT solves (MUMPS
//! is not thread-safe, coin-or/Ipopt#733). Each job is one invocation of the
//! current executable with its own arguments; results travel through the
//! artifact store, so a job is done when its artifacts exist. At most `workers`
//! children run at once; jobs start in the given (deterministic) order.
//!
//! Every child is started by [`worker_command`]: it dies with the process that
//! started it (parent-death signal), so a killed `midsole run` leaves no solver
//! running and no item is started after it, and its numerical libraries run on
//! one thread ([`SINGLE_THREAD_ENV`]).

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

/// Thread-count variables of the BLAS/LAPACK/OpenMP libraries a system may select
/// (OpenBLAS serial or pthread or OpenMP builds, MKL, BLIS, Apple's vecLib). Each
/// is set to 1 in every worker's environment, whatever the parent's environment
/// says: the libraries read them once when loaded, and a threaded BLAS gives other
/// bits than a serial one (and oversubscribes the cores next to other workers).
pub const SINGLE_THREAD_ENV: [&str; 6] = [
    "OPENBLAS_NUM_THREADS",
    "GOTO_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
];

/// Environment variable that sets the number of worker processes.
pub const WORKERS_ENV: &str = "MIDSOLE_WORKERS";

/// `MIDSOLE_WORKERS` if set: a whole number ≥ 1, else an error naming the variable.
pub fn workers_from_env() -> Result<Option<usize>> {
    let Some(v) = std::env::var_os(WORKERS_ENV) else { return Ok(None) };
    let text = v.to_string_lossy();
    match text.trim().parse::<usize>() {
        Ok(n) if n > 0 => Ok(Some(n)),
        _ => anyhow::bail!("{WORKERS_ENV}=`{text}` is not a number of worker processes (a whole number ≥ 1)"),
    }
}

/// A command for a worker process of `exe`: no standard input, the numerical
/// libraries on one thread, and killed (SIGKILL) when the thread that starts it
/// dies, so that no worker outlives a killed parent; one whose parent is already
/// gone when it starts does not run at all.
pub fn worker_command(exe: &std::path::Path) -> Command {
    let mut cmd = Command::new(exe);
    cmd.stdin(Stdio::null());
    for v in SINGLE_THREAD_ENV {
        cmd.env(v, "1");
    }
    // SAFETY: getpid has no preconditions.
    let parent = unsafe { libc::getpid() };
    use std::os::unix::process::CommandExt;
    // SAFETY: the closure runs between fork and exec and calls only the
    // async-signal-safe prctl and getppid; it allocates nothing.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong, 0, 0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The parent may have died before the signal was armed.
            if libc::getppid() != parent {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
    cmd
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
                    let out = worker_command(&exe).args(&job.args).stdout(Stdio::null()).output();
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

/// Whether the process that started this one is gone (this process was
/// re-parented): a worker checks it before starting each item.
pub fn parent_gone(parent: i32) -> bool {
    // SAFETY: getppid has no preconditions.
    unsafe { libc::getppid() != parent }
}

/// Default number of worker processes: the available cores.
pub fn default_workers() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}
