//! Progress of long work (issue 16): problems done / total, failures so far,
//! elapsed time and an ETA — a live bar when stderr is a terminal, one plain
//! line per finished problem (per 5 % for large runs) when it is not (CI and
//! SLURM logs), nothing with `--quiet`.
//!
//! Work that runs in other processes is watched through the store: an item is
//! finished when its artifact directory holds its manifest (the manifest is
//! written last and the directory renamed into place, see `store.rs`), so the
//! watcher needs no channel to the workers and sees what another shard wrote too.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

static QUIET: AtomicBool = AtomicBool::new(false);

/// Turn all progress output off (`midsole --quiet`).
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::SeqCst);
}

/// Whether `--quiet` was given.
pub fn is_quiet() -> bool {
    QUIET.load(Ordering::SeqCst)
}

/// How progress is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// indicatif bar redrawn in place (stderr is a terminal).
    Bar,
    /// One plain line per step on stderr (a log file or pipe).
    Lines,
    /// Nothing.
    Quiet,
}

impl Mode {
    /// The mode for this process: `--quiet`, else by whether stderr is a terminal.
    pub fn detect() -> Mode {
        if is_quiet() {
            Mode::Quiet
        } else if std::io::stderr().is_terminal() {
            Mode::Bar
        } else {
            Mode::Lines
        }
    }
}

/// `h:mm:ss` (or `m:ss` under an hour).
pub fn clock(d: Duration) -> String {
    let s = d.as_secs();
    let (h, m, s) = (s / 3600, (s / 60) % 60, s % 60);
    if h > 0 { format!("{h}:{m:02}:{s:02}") } else { format!("{m}:{s:02}") }
}

/// Remaining time if the rest goes at the mean pace so far (None before the first item).
pub fn eta(done: usize, total: usize, elapsed: Duration) -> Option<Duration> {
    (done > 0).then(|| elapsed.mul_f64(total.saturating_sub(done) as f64 / done as f64))
}

/// The plain progress line, e.g. `solve: 3 of 8 problems done, 0 failed, elapsed 0:42, eta 1:10 (last: …)`.
pub fn status_line(what: &str, done: usize, total: usize, failed: usize, elapsed: Duration, last: &str) -> String {
    let eta = eta(done, total, elapsed).map(clock).unwrap_or_else(|| "?".into());
    let last = if last.is_empty() { String::new() } else { format!(" (last: {last})") };
    format!("{what}: {done} of {total} problems done, {failed} failed, elapsed {}, eta {eta}{last}", clock(elapsed))
}

/// Whether the plain mode prints a line when `done` of `total` are finished: every
/// item for up to 100 items, else when a new 5 % step is reached (and at the end).
pub fn prints_line(done: usize, total: usize) -> bool {
    if total <= 100 || done == total {
        return true;
    }
    done * 20 / total > (done - 1) * 20 / total
}

/// One watched unit of work: finished when `dir/manifest.json` exists.
#[derive(Debug, Clone)]
pub struct Watched {
    /// Shown in plain lines (e.g. the item id).
    pub label: String,
    pub dir: PathBuf,
}

/// Whether a finished unit counts as a failure (e.g. its record says it failed its checks).
pub type FailedCheck = fn(&std::path::Path) -> bool;

struct State {
    pending: Vec<Watched>,
    done: usize,
    failed: usize,
    bar: Option<indicatif::ProgressBar>,
}

/// A running progress display over a set of watched units.
pub struct Progress {
    what: String,
    total: usize,
    mode: Mode,
    start: Instant,
    failed_check: FailedCheck,
    state: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// How often the store is looked at.
const POLL: Duration = Duration::from_millis(500);

impl Progress {
    /// Start watching `items` (those not finished yet), showing progress in `mode`.
    pub fn start(what: &str, items: Vec<Watched>, failed_check: FailedCheck, mode: Mode) -> Progress {
        let total = items.len();
        let bar = (mode == Mode::Bar && total > 0).then(|| {
            let pb = indicatif::ProgressBar::new(total as u64);
            pb.set_style(
                indicatif::ProgressStyle::with_template(
                    "{prefix} [{bar:30}] {pos}/{len} problems, elapsed {elapsed_precise}, {msg}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            pb.set_prefix(what.to_string());
            pb.set_message(bar_message(0, total, 0, Duration::ZERO));
            pb.enable_steady_tick(Duration::from_secs(1));
            pb
        });
        let state = Arc::new(Mutex::new(State { pending: items, done: 0, failed: 0, bar }));
        let stop = Arc::new(AtomicBool::new(false));
        let mut p = Progress {
            what: what.to_string(),
            total,
            mode,
            start: Instant::now(),
            failed_check,
            state,
            stop,
            thread: None,
        };
        if total > 0 && mode != Mode::Quiet {
            if mode == Mode::Lines {
                eprintln!("{}", status_line(what, 0, total, 0, Duration::ZERO, ""));
            }
            let (state, stop, what, start) = (p.state.clone(), p.stop.clone(), p.what.clone(), p.start);
            p.thread = Some(std::thread::spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    poll(&state, &what, total, mode, start, failed_check);
                    std::thread::sleep(POLL);
                }
            }));
        }
        p
    }

    /// Report a unit of work (e.g. a worker process) that failed without leaving its items.
    pub fn worker_failed(&self, label: &str, message: &str) {
        let mut s = self.state.lock().unwrap();
        s.failed += 1;
        if self.mode == Mode::Quiet {
            return;
        }
        let line = format!("{}: {label} failed: {message}", self.what);
        match &s.bar {
            Some(b) => {
                b.set_message(bar_message(s.done, self.total, s.failed, self.start.elapsed()));
                b.println(line);
            }
            None => eprintln!("{line}"),
        }
    }

    /// Stop watching: a last look at the store, then a closing line (plain mode) or
    /// the bar cleared. Returns (done, failed).
    pub fn finish(mut self) -> (usize, usize) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        poll(&self.state, &self.what, self.total, self.mode, self.start, self.failed_check);
        let mut s = self.state.lock().unwrap();
        if let Some(b) = s.bar.take() {
            b.finish_and_clear();
        }
        (s.done, s.failed)
    }
}

/// Count the units that finished since the last look and show them.
fn poll(state: &Mutex<State>, what: &str, total: usize, mode: Mode, start: Instant, failed_check: FailedCheck) {
    let mut s = state.lock().unwrap();
    let (finished, pending): (Vec<Watched>, Vec<Watched>) =
        std::mem::take(&mut s.pending).into_iter().partition(|w| w.dir.join("manifest.json").is_file());
    s.pending = pending;
    for w in finished {
        s.done += 1;
        if failed_check(&w.dir) {
            s.failed += 1;
        }
        if mode == Mode::Lines && prints_line(s.done, total) {
            eprintln!("{}", status_line(what, s.done, total, s.failed, start.elapsed(), &w.label));
        }
    }
    // the bar's ETA is ours (mean pace per problem), refreshed at every look
    if let Some(b) = &s.bar {
        b.set_position(s.done as u64);
        b.set_message(bar_message(s.done, total, s.failed, start.elapsed()));
    }
}

/// The bar's text after the counts: failures and the ETA.
fn bar_message(done: usize, total: usize, failed: usize, elapsed: Duration) -> String {
    format!("{failed} failed, eta {}", eta(done, total, elapsed).map(clock).unwrap_or_else(|| "?".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_counts_failures_and_estimates_the_rest_at_the_mean_pace() {
        let l = status_line("solve", 2, 8, 1, Duration::from_secs(65), "S001-M00/soft/w1");
        assert_eq!(l, "solve: 2 of 8 problems done, 1 failed, elapsed 1:05, eta 3:15 (last: S001-M00/soft/w1)");
        assert_eq!(eta(0, 8, Duration::from_secs(5)), None);
        assert_eq!(clock(Duration::from_secs(3 * 3600 + 61)), "3:01:01");
    }

    #[test]
    fn plain_lines_every_item_for_small_runs_and_every_5_percent_for_large_ones() {
        assert!((1..=40).all(|d| prints_line(d, 40)));
        let printed: Vec<usize> = (1..=2240).filter(|&d| prints_line(d, 2240)).collect();
        assert_eq!(printed.len(), 20);
        assert_eq!(printed[0], 112);
        assert_eq!(*printed.last().unwrap(), 2240);
    }

    fn never_failed(_: &std::path::Path) -> bool {
        false
    }
    fn failed_if_marked(d: &std::path::Path) -> bool {
        d.join("failed").exists()
    }

    #[test]
    fn watches_directories_appear_and_counts_failures() {
        let tmp = tempfile::tempdir().unwrap();
        let items: Vec<Watched> =
            (0..3).map(|i| Watched { label: format!("i{i}"), dir: tmp.path().join(format!("i{i}")) }).collect();
        let p = Progress::start("test", items.clone(), failed_if_marked, Mode::Quiet);
        for (i, w) in items.iter().enumerate().take(2) {
            std::fs::create_dir_all(&w.dir).unwrap();
            if i == 1 {
                std::fs::write(w.dir.join("failed"), "").unwrap();
            }
            std::fs::write(w.dir.join("manifest.json"), "{}").unwrap();
        }
        // a directory still being built (no manifest yet) is not finished
        std::fs::create_dir_all(&items[2].dir).unwrap();
        assert_eq!(p.finish(), (2, 1));
        let q = Progress::start("test", vec![], never_failed, Mode::Lines);
        assert_eq!(q.finish(), (0, 0));
    }
}
