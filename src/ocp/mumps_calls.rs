//! How often IPOPT's solves call MUMPS's numeric factorization and its solve
//! (issue 15: "the inertia-correction count per iteration").
//!
//! IPOPT factors the primal-dual matrix at least once per iteration and again,
//! with a Hessian shift, whenever the factorization shows the wrong inertia; each
//! accepted factorization then serves several one-right-hand-side solves (the
//! oracle's affine and centering steps, the step itself and its iterative
//! refinement, second-order corrections). In the default study (session 25): 1.42
//! factorizations and 5.06 solves per iteration, in its warm W steps 1.60 and 4.89.
//! The `midsole` binary exports its own `dmumps_c` (`build.rs`), which the dynamic
//! linker binds IPOPT's calls to before MUMPS's: it counts the call by its JOB and
//! passes it on unchanged to MUMPS's `dmumps_c`, so the numbers are those of a run
//! without it. `ocp::solver::solve` reads the counters around every IPOPT solve, the
//! item records sum them per phase, and `midsole profile` reports them.

use std::ffi::c_int;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

/// The leading members of MUMPS's `DMUMPS_STRUC_C` (`dmumps_c.h`): `sym`, `par` and
/// `job` come first in every MUMPS version, whatever follows.
#[repr(C)]
struct Head {
    sym: c_int,
    par: c_int,
    job: c_int,
}

type DmumpsC = unsafe extern "C" fn(*mut libc::c_void);

static NEXT: OnceLock<Option<DmumpsC>> = OnceLock::new();
static FACTORIZATIONS: AtomicU64 = AtomicU64::new(0);
static SOLVES: AtomicU64 = AtomicU64::new(0);

/// Calls of MUMPS's phases, counted since the process started or between two
/// [`counted`] readings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MumpsCalls {
    /// Numeric factorizations (JOB 2, or a JOB 4, 5 or 6 that includes one).
    pub factorizations: u64,
    /// Solves (JOB 3, or a JOB 5 or 6 that includes one), each with the right-hand
    /// sides of its call (IPOPT passes one).
    pub solves: u64,
}

impl MumpsCalls {
    /// The calls since `earlier`.
    pub fn since(self, earlier: MumpsCalls) -> MumpsCalls {
        MumpsCalls {
            factorizations: self.factorizations - earlier.factorizations,
            solves: self.solves - earlier.solves,
        }
    }
}

/// Which counters a call with this JOB advances (factorization, solve).
fn phases(job: c_int) -> (bool, bool) {
    match job {
        2 | 4 => (true, false),
        3 => (false, true),
        5 | 6 => (true, true),
        _ => (false, false),
    }
}

/// MUMPS's C entry point, as IPOPT (and `csrc/mumps_kkt.c`) call it.
///
/// # Safety
/// MUMPS's contract: `id` points to a valid `DMUMPS_STRUC_C`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dmumps_c(id: *mut libc::c_void) {
    let next = NEXT.get_or_init(|| {
        // SAFETY: a `dmumps_c` symbol has this signature.
        super::numenv::next_symbol(c"dmumps_c").map(|p| unsafe { std::mem::transmute::<*mut libc::c_void, DmumpsC>(p) })
    });
    let Some(next) = *next else {
        eprintln!("error: dmumps_c called but no MUMPS is loaded");
        std::process::abort();
    };
    // SAFETY: `job` is the third member of the structure the caller passes.
    let job = unsafe { (*id.cast::<Head>()).job };
    // SAFETY: the caller's argument, unchanged.
    unsafe { next(id) };
    let (factorization, solve) = phases(job);
    if factorization {
        FACTORIZATIONS.fetch_add(1, Ordering::Relaxed);
    }
    if solve {
        SOLVES.fetch_add(1, Ordering::Relaxed);
    }
}

/// The counters, when this process's MUMPS calls reach this crate's `dmumps_c`
/// (`build.rs` exports it from the `midsole` binary and the benchmarks).
pub fn counted() -> Option<MumpsCalls> {
    let ours = dmumps_c as *mut libc::c_void;
    (super::numenv::symbol(c"dmumps_c") == Some(ours)).then(|| MumpsCalls {
        factorizations: FACTORIZATIONS.load(Ordering::Relaxed),
        solves: SOLVES.load(Ordering::Relaxed),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_job_advances_the_phases_it_includes() {
        // JOB 1 analysis, 2 factorization, 3 solve, 4 = 1 + 2, 5 = 2 + 3, 6 = 1 + 2 + 3,
        // −1 and −2 initialise and end an instance.
        let got: Vec<(c_int, (bool, bool))> = [-2, -1, 1, 2, 3, 4, 5, 6].into_iter().map(|j| (j, phases(j))).collect();
        let f = (true, false);
        let s = (false, true);
        let both = (true, true);
        let none = (false, false);
        assert_eq!(got, [(-2, none), (-1, none), (1, none), (2, f), (3, s), (4, f), (5, both), (6, both)]);
        let later = MumpsCalls { factorizations: 7, solves: 30 };
        let earlier = MumpsCalls { factorizations: 2, solves: 10 };
        assert_eq!(later.since(earlier), MumpsCalls { factorizations: 5, solves: 20 });
    }

    #[test]
    fn a_factorization_and_a_solve_are_counted() {
        // The linker exports the crate's `dmumps_c` from this test binary too (MUMPS's
        // callers reference it), so the calls pass through it; if it ever did not,
        // there is nothing to check here (tests/hardening.rs checks the binary).
        let Some(before) = counted() else {
            eprintln!("skipped: this test binary's MUMPS calls bypass its dmumps_c");
            return;
        };
        let full = [(0, 0, 2.0), (1, 1, 3.0), (0, 1, 1.0), (1, 0, 1.0)];
        let entries: Vec<_> = full.iter().map(|&(r, c, v)| faer::sparse::Triplet::new(r, c, v)).collect();
        let factor = super::super::mumps::MumpsFactor::new(&entries, 2).unwrap();
        factor.solve(&faer::Mat::from_fn(2, 1, |i, _| i as f64)).unwrap();
        drop(factor);
        // Other tests may call MUMPS meanwhile: the counts only grow.
        let d = counted().unwrap().since(before);
        assert!(d.factorizations >= 1 && d.solves >= 1, "{d:?}");
    }
}
