//! The Hessian shift kept from one primal-dual matrix to the next (issue 15, solve
//! version 12; README, *Session 27*).
//!
//! IPOPT corrects the inertia of its primal-dual matrix by adding δ_x I to the
//! Hessian block (Wächter and Biegler 2006, algorithm IC): it factors, and while the
//! factorization shows the wrong inertia it factors again with a larger δ_x. IPOPT
//! 3.11.9 tries every new matrix unshifted first (`PDPerturbationHandler::
//! ConsiderNewSystem` sets δ_x = 0), also when the matrix before needed a shift; only
//! after that refused factorization does it try max(δ_min, κ_w⁻ δ_last) (κ_w⁻ =
//! `perturb_dec_fact`, 1/3). In the default study's warm W steps a third of the
//! factorizations were refused that way (1.58 per iteration, solve version 11), and the
//! factorizations are two thirds of all solver time.
//!
//! With the shift kept, a matrix after a shifted one is first tried with that same
//! max(δ_min, κ_w⁻ δ_last), chosen by the handler's own `get_deltas_for_wrong_inertia`
//! exactly as after a refused unshifted trial; from there IPOPT goes on as always
//! (larger shifts while the inertia is wrong). Once κ_w⁻ δ_last falls below
//! [`FLOOR`] the next matrix starts unshifted again, as IPOPT's would, so the shift
//! dies away when the Hessian turns convex. The first trial can now carry a shift the
//! matrix did not need, so the iterates differ from IPOPT's own (another step, which the
//! line search and the convergence test judge as any other).
//!
//! The `midsole` binary (and the benchmarks and tests, `build.rs`) exports its own
//! definition of `ConsiderNewSystem`, a virtual member whose vtable entry binds by
//! symbol, so IPOPT's calls reach [`consider_new_system`] first. It calls IPOPT's own
//! (`dlsym(RTLD_NEXT)`) and, for a solve that asks for it
//! ([`super::solver::SolverOptions::keep_hessian_shift`]), adds the kept shift through
//! the handler's exported members; no field of the class is touched. Every other solve
//! gets IPOPT's behaviour unchanged. Session 20 measured the rule as an `LD_PRELOAD`
//! library (`tools/ipopt/keep_shift.cc`), which gives the same bits.

use std::cell::Cell;
use std::ffi::{CStr, c_void};
use std::sync::OnceLock;

/// Below this first trial the next matrix starts unshifted (session 20's setting;
/// floors 1e-3 and 1e-1 kept no more minima).
pub const FLOOR: f64 = 1e-8;

/// IPOPT's `perturb_dec_fact` κ_w⁻, which [`super::solver::SolverOptions`] leaves at its
/// default; `get_deltas_for_wrong_inertia` multiplies the last shift by it.
const DECREASE: f64 = 1.0 / 3.0;

// The mangled name is spelled here, in `consider_new_system`'s `export_name` (which takes
// a literal only) and in build.rs; `the_test_binary_serves_ipopts_calls` fails if the
// three ever differ.
const CONSIDER_NEW_SYSTEM: &CStr = c"_ZN5Ipopt21PDPerturbationHandler17ConsiderNewSystemERdS1_S1_S1_";
const CURRENT_PERTURBATION: &CStr = c"_ZN5Ipopt21PDPerturbationHandler19CurrentPerturbationERdS1_S1_S1_";
const DELTAS_FOR_WRONG_INERTIA: &CStr = c"_ZN5Ipopt21PDPerturbationHandler28get_deltas_for_wrong_inertiaERdS1_S1_S1_";

/// `bool PDPerturbationHandler::m(Number& dx, Number& ds, Number& dc, Number& dd)` in
/// the Itanium C++ ABI: `this` first, the references as pointers.
type Deltas = unsafe extern "C" fn(*mut c_void, *mut f64, *mut f64, *mut f64, *mut f64) -> bool;
/// `void PDPerturbationHandler::CurrentPerturbation(Number&, Number&, Number&, Number&)`.
type Current = unsafe extern "C" fn(*mut c_void, *mut f64, *mut f64, *mut f64, *mut f64);

/// IPOPT's own members, found once.
struct Members {
    consider_new_system: Deltas,
    current_perturbation: Current,
    deltas_for_wrong_inertia: Deltas,
}

fn members() -> &'static Members {
    static MEMBERS: OnceLock<Option<Members>> = OnceLock::new();
    let found = MEMBERS.get_or_init(|| {
        let consider = super::numenv::next_symbol(CONSIDER_NEW_SYSTEM)?;
        let current = super::numenv::symbol(CURRENT_PERTURBATION)?;
        let wrong = super::numenv::symbol(DELTAS_FOR_WRONG_INERTIA)?;
        // SAFETY: IPOPT 3.11's members with these mangled names have these signatures.
        unsafe {
            Some(Members {
                consider_new_system: std::mem::transmute::<*mut c_void, Deltas>(consider),
                current_perturbation: std::mem::transmute::<*mut c_void, Current>(current),
                deltas_for_wrong_inertia: std::mem::transmute::<*mut c_void, Deltas>(wrong),
            })
        }
    });
    match found {
        Some(m) => m,
        None => {
            eprintln!("error: IPOPT called ConsiderNewSystem but its PDPerturbationHandler members are not loaded");
            std::process::abort();
        }
    }
}

thread_local! {
    // IPOPT runs a solve on the thread that called it, so the rule and its count are
    // per thread: the tests call solves from several threads of one process (one at a
    // time, under the solve lock), each with its own options.
    static KEEP: Cell<bool> = const { Cell::new(false) };
    static KEPT: Cell<u64> = const { Cell::new(0) };
}

/// IPOPT's `PDPerturbationHandler::ConsiderNewSystem`, called once per new primal-dual
/// matrix for its first trial shifts: IPOPT's own, then the kept shift when this thread's
/// solve asks for it (module documentation).
///
/// # Safety
/// IPOPT's contract: `this` is a live `PDPerturbationHandler`, the others valid
/// `Number` references.
#[unsafe(export_name = "_ZN5Ipopt21PDPerturbationHandler17ConsiderNewSystemERdS1_S1_S1_")]
pub unsafe extern "C" fn consider_new_system(
    this: *mut c_void,
    dx: *mut f64,
    ds: *mut f64,
    dc: *mut f64,
    dd: *mut f64,
) -> bool {
    let m = members();
    if !KEEP.with(Cell::get) {
        // SAFETY: the caller's arguments, unchanged.
        return unsafe { (m.consider_new_system)(this, dx, ds, dc, dd) };
    }
    // The previous matrix's shift, before IPOPT's call moves it to delta_x_last_.
    let (mut px, mut ps, mut pc, mut pd) = (0.0, 0.0, 0.0, 0.0);
    // SAFETY: `this` is the caller's handler; the outputs are locals.
    unsafe { (m.current_perturbation)(this, &mut px, &mut ps, &mut pc, &mut pd) };
    // SAFETY: the caller's arguments, unchanged.
    let mut ok = unsafe { (m.consider_new_system)(this, dx, ds, dc, dd) };
    // SAFETY: `dx` is the caller's valid reference, just written by IPOPT.
    if ok && unsafe { *dx } == 0.0 && starts_shifted(px) {
        // IPOPT left delta_x_curr_ = 0 and delta_x_last_ = px: this picks
        // max(delta_min, px κ_w⁻), as after a refused unshifted trial.
        // SAFETY: as above.
        ok = unsafe { (m.deltas_for_wrong_inertia)(this, dx, ds, dc, dd) };
        KEPT.with(|k| k.set(k.get() + 1));
    }
    ok
}

/// Whether a matrix after one shifted by `previous` starts from the kept shift.
fn starts_shifted(previous: f64) -> bool {
    previous > 0.0 && previous * DECREASE >= FLOOR
}

/// Whether IPOPT's calls reach [`consider_new_system`] in this process (`build.rs`
/// exports it from the binary, the benchmarks and the tests).
pub fn bound() -> bool {
    let ours = consider_new_system as *mut c_void;
    super::numenv::symbol(CONSIDER_NEW_SYSTEM) == Some(ours)
}

/// The kept shift on this thread while it lives, and the count of matrices it started
/// shifted.
pub struct Keeping {
    before: bool,
    kept0: u64,
}

impl Keeping {
    /// Keep the shift (`on`) or not for this thread's solves until dropped.
    pub fn new(on: bool) -> Keeping {
        Keeping { before: KEEP.with(|k| k.replace(on)), kept0: KEPT.with(Cell::get) }
    }

    /// Matrices started from a kept shift since [`Keeping::new`].
    pub fn kept(&self) -> u64 {
        KEPT.with(Cell::get) - self.kept0
    }
}

impl Drop for Keeping {
    fn drop(&mut self) {
        KEEP.with(|k| k.set(self.before));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shift_is_kept_down_to_the_floor() {
        assert!(!starts_shifted(0.0));
        assert!(starts_shifted(1e-4));
        assert!(starts_shifted(3.0 * FLOOR));
        assert!(!starts_shifted(2.9 * FLOOR));
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn the_test_binary_serves_ipopts_calls() {
        // build.rs exports the definition from the tests too; without it every chain
        // solve of a test would fail (SolverError::HessianShiftUnbound).
        assert!(bound());
    }

    #[test]
    fn keeping_is_per_scope_and_thread() {
        {
            let _on = Keeping::new(true);
            assert!(KEEP.with(Cell::get));
            {
                let _off = Keeping::new(false);
                assert!(!KEEP.with(Cell::get));
            }
            assert!(KEEP.with(Cell::get));
            std::thread::spawn(|| assert!(!KEEP.with(Cell::get))).join().unwrap();
        }
        assert!(!KEEP.with(Cell::get));
    }
}
