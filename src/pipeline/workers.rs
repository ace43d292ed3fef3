//! Worker processes: run independent jobs as child processes of this binary.
//!
//! Used for work that must not share a process, above all IPOPT solves (MUMPS
//! is not thread-safe, coin-or/Ipopt#733). Each job is one invocation of the
//! current executable with its own arguments; results travel through the
//! artifact store, so a job is done when its artifacts exist. At most `workers`
//! children run at once; a free worker takes the first job, in the given
//! (deterministic) order, whose prerequisites have finished, so no worker waits
//! while a job it could run remains. Which worker ran which job and when is
//! recorded ([`JobOutcome`]) for the profile of a run.
//!
//! Every child is started by [`worker_command`]: it dies with the process that
//! started it (parent-death signal), so a killed `midsole run` leaves no solver
//! running and no item is started after it, and its numerical libraries run on
//! one thread ([`SINGLE_THREAD_ENV`]).

use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::{Condvar, Mutex};
use std::time::Instant;

/// One job: a label for messages, the arguments passed to the executable and the
/// jobs (indices into the same list) that must have finished before it starts.
#[derive(Debug, Clone)]
pub struct Job {
    pub label: String,
    pub args: Vec<String>,
    /// Prerequisites: it starts once they have finished, successfully or not (a
    /// job whose prerequisite failed reports its own error).
    pub after: Vec<usize>,
}

/// Outcome of one job.
#[derive(Debug, Clone)]
pub struct JobOutcome {
    pub label: String,
    pub ok: bool,
    /// Exit status and the tail of stderr when the job failed.
    pub message: String,
    /// Worker slot (0 … workers−1) that ran it.
    pub worker: usize,
    /// Start and end, seconds after [`run_jobs`] began.
    pub start_s: f64,
    pub end_s: f64,
}

/// What the scheduler knows: which jobs have started and which have finished.
struct Queue {
    started: Vec<bool>,
    finished: Vec<bool>,
}

impl Queue {
    /// The first job in list order that has not started and whose prerequisites
    /// have finished; `None` when every job has started. Waits otherwise.
    fn take(&mut self, jobs: &[Job]) -> Option<Result<usize, ()>> {
        if self.started.iter().all(|&s| s) {
            return None;
        }
        let ready = (0..jobs.len()).find(|&i| !self.started[i] && jobs[i].after.iter().all(|&d| self.finished[d]));
        match ready {
            Some(i) => {
                self.started[i] = true;
                Some(Ok(i))
            }
            None => Some(Err(())),
        }
    }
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

/// Run `jobs` with at most `workers` concurrent child processes, each job once
/// its prerequisites ([`Job::after`]) have finished; `on_done` is called after
/// each job (e.g. to advance a progress bar). Outcomes are in job order.
///
/// # Errors
/// If a prerequisite index is out of range or not earlier in the list (which
/// also rules out cycles).
pub fn run_jobs(jobs: &[Job], workers: usize, on_done: impl Fn(&JobOutcome) + Sync) -> Result<Vec<JobOutcome>> {
    run_jobs_with(&worker_exe()?, jobs, workers, on_done)
}

/// [`run_jobs`] with an explicit executable.
pub fn run_jobs_with(
    exe: &std::path::Path,
    jobs: &[Job],
    workers: usize,
    on_done: impl Fn(&JobOutcome) + Sync,
) -> Result<Vec<JobOutcome>> {
    for (i, j) in jobs.iter().enumerate() {
        if let Some(&d) = j.after.iter().find(|&&d| d >= i) {
            anyhow::bail!("job {} ({}) waits for job {d}, which is not an earlier job", i, j.label);
        }
    }
    let t0 = Instant::now();
    let queue = Mutex::new(Queue { started: vec![false; jobs.len()], finished: vec![false; jobs.len()] });
    let changed = Condvar::new();
    let results: Mutex<Vec<Option<JobOutcome>>> = Mutex::new(vec![None; jobs.len()]);
    std::thread::scope(|s| {
        for worker in 0..workers.max(1).min(jobs.len().max(1)) {
            let (queue, changed, results, exe) = (&queue, &changed, &results, &exe);
            let on_done = &on_done;
            s.spawn(move || {
                loop {
                    let i = {
                        let mut q = queue.lock().unwrap();
                        loop {
                            match q.take(jobs) {
                                None => return,
                                Some(Ok(i)) => break i,
                                Some(Err(())) => q = changed.wait(q).unwrap(),
                            }
                        }
                    };
                    let job = &jobs[i];
                    let start_s = t0.elapsed().as_secs_f64();
                    let out = worker_command(exe).args(&job.args).stdout(Stdio::null()).output();
                    let (ok, message) = match out {
                        Ok(o) if o.status.success() => (true, String::new()),
                        Ok(o) => {
                            let err = String::from_utf8_lossy(&o.stderr);
                            let tail: Vec<&str> = err.lines().rev().take(5).collect();
                            let tail: Vec<&str> = tail.into_iter().rev().collect();
                            (false, format!("{}: {}", o.status, tail.join(" | ")))
                        }
                        Err(e) => (false, format!("cannot start: {e}")),
                    };
                    let end_s = t0.elapsed().as_secs_f64();
                    let outcome = JobOutcome { label: job.label.clone(), ok, message, worker, start_s, end_s };
                    on_done(&outcome);
                    results.lock().unwrap()[i] = Some(outcome);
                    queue.lock().unwrap().finished[i] = true;
                    changed.notify_all();
                }
            });
        }
    });
    Ok(results.into_inner().unwrap().into_iter().map(|o| o.expect("every job ran")).collect())
}

/// Busy and idle worker time of one [`run_jobs`] call: the wall time from its
/// start to the last job's end times the workers, less the time they ran jobs.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Utilisation {
    pub workers: usize,
    pub wall_s: f64,
    pub busy_s: f64,
    pub idle_s: f64,
}

impl Utilisation {
    pub fn of(outcomes: &[JobOutcome], workers: usize) -> Self {
        let wall_s = outcomes.iter().map(|o| o.end_s).fold(0.0, f64::max);
        let busy_s: f64 = outcomes.iter().map(|o| o.end_s - o.start_s).sum();
        let workers = workers.max(1).min(outcomes.len().max(1));
        Utilisation { workers, wall_s, busy_s, idle_s: (wall_s * workers as f64 - busy_s).max(0.0) }
    }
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

/// The number of worker processes of a run: `MIDSOLE_WORKERS` (e.g. set from
/// SLURM_CPUS_PER_TASK by the sbatch script) over the study's `configured` value,
/// 0 meaning one per core.
pub fn worker_count(configured: usize) -> Result<usize> {
    Ok(match workers_from_env()? {
        Some(w) => w,
        None if configured == 0 => default_workers(),
        None => configured,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A job of `sh -c script`.
    fn sh(label: &str, script: &str, after: Vec<usize>) -> Job {
        Job { label: label.into(), args: vec!["-c".into(), script.into()], after }
    }

    #[test]
    fn a_free_worker_takes_the_first_ready_job_and_prerequisites_finish_first() {
        // Job 0 is long; job 1 waits for it; job 2 is ready at once. With two workers,
        // the second worker must run job 2 while job 1 waits, and job 1 must start
        // only after job 0 ended.
        let jobs =
            vec![sh("long", "sleep 0.6", vec![]), sh("dependent", "true", vec![0]), sh("free", "sleep 0.1", vec![])];
        let out = run_jobs_with(std::path::Path::new("/bin/sh"), &jobs, 2, |_| {}).unwrap();
        assert!(out.iter().all(|o| o.ok), "{out:?}");
        assert!(out[1].start_s >= out[0].end_s, "{out:?}");
        assert!(out[2].end_s <= out[0].end_s, "the free job ran beside the long one: {out:?}");
        assert_ne!(out[0].worker, out[2].worker);
        let u = Utilisation::of(&out, 2);
        assert_eq!(u.workers, 2);
        assert!((u.busy_s + u.idle_s - 2.0 * u.wall_s).abs() < 1e-9, "{u:?}");
    }

    #[test]
    fn a_failed_prerequisite_still_releases_its_dependents_and_bad_orders_are_rejected() {
        let jobs = vec![sh("fails", "exit 3", vec![]), sh("dependent", "true", vec![0])];
        let out = run_jobs_with(std::path::Path::new("/bin/sh"), &jobs, 1, |_| {}).unwrap();
        assert!(!out[0].ok && out[0].message.contains('3'), "{out:?}");
        assert!(out[1].ok);
        let cyclic = vec![sh("a", "true", vec![1]), sh("b", "true", vec![0])];
        let e = run_jobs_with(std::path::Path::new("/bin/sh"), &cyclic, 2, |_| {}).unwrap_err();
        assert!(e.to_string().contains("not an earlier job"), "{e}");
    }
}
