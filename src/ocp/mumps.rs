//! Sequential MUMPS 5.5 (Debian's libdmumps_seq, the factorisation IPOPT itself
//! uses) for the symmetric indefinite KKT systems of [`super::sensitivity`],
//! through the one-call C interface of `csrc/mumps_kkt.c` (built by `build.rs`).
//!
//! Why MUMPS and not only faer: faer's sparse LBLᵀ pivots within supernodes only,
//! so a KKT matrix with a zero multiplier block needs a shift and refinement,
//! which stalls at W = 1 (README, *Design sensitivities*), and its sparse LU is
//! about 100 s per item at N = 100. MUMPS's LDLᵀ delays pivots across fronts
//! (threshold pivoting with 1×1 and 2×2 pivots) and factors K exactly, as it does
//! IPOPT's primal-dual matrices of the same structure every iteration.
//!
//! MUMPS keeps global state (it crashed when two factorisations ran at once,
//! `solver::solve`): every call holds the IPOPT solve lock of the process.

use anyhow::{Result, bail, ensure};
use faer::Mat;
use faer::sparse::Triplet;

/// What `csrc/mumps_kkt.c` reports (its `midsole_mumps_info`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct RawInfo {
    infog1: i32,
    infog2: i32,
    negative_pivots: i32,
    delayed_pivots: i32,
    memory_retries: i32,
}

unsafe extern "C" {
    fn midsole_mumps_factor(
        n: i32,
        nnz: i64,
        irn: *mut i32,
        jcn: *mut i32,
        a: *mut f64,
        ordering: i32,
        pivot_threshold: f64,
        info: *mut RawInfo,
    ) -> *mut std::ffi::c_void;
    fn midsole_mumps_solve(factor: *mut std::ffi::c_void, nrhs: i32, rhs: *mut f64) -> i32;
    fn midsole_mumps_free(factor: *mut std::ffi::c_void);
}

/// MUMPS's automatic ordering choice (ICNTL(7) = 7), as in IPOPT: SCOTCH in the
/// Debian build, on one thread ([`super::solver::pin_ordering_threads`]). AMD
/// (ICNTL(7) = 0) was tried: its fill made an item take about 11 s instead of 0.4 s.
const ORDERING_AUTOMATIC: i32 = 7;

/// SCOTCH seeds its random generator once per process, so without a reset the
/// second and later orderings of a process depend on the ones before: the
/// sensitivity stage, which factors many K in one process, gave other bits for
/// the same item when other items had been factored before it (measured: 156 of
/// 160 derivatives differed in the last digits). Resetting the generator before
/// each analysis makes every ordering that of a fresh process. Looked up among the
/// loaded libraries (libscotch comes with libdmumps_seq); absent, nothing to reset.
/// IPOPT's solves call it too ([`super::solver::solve`]).
/// The reset also tells [`super::ordering`] that the next ordering may be reused.
pub(crate) fn reset_ordering_random_state() {
    if reset_scotch_random_state() {
        super::ordering::random_state_reset();
    }
}

/// `SCOTCH_randomReset()` if SCOTCH is loaded; whether it was.
pub(crate) fn reset_scotch_random_state() -> bool {
    let Some(p) = super::numenv::symbol(c"SCOTCH_randomReset") else { return false };
    // SAFETY: `void SCOTCH_randomReset(void)` (SCOTCH 7's library interface).
    let f: extern "C" fn() = unsafe { std::mem::transmute(p) };
    f();
    true
}

/// CNTL(1), the relative threshold for accepting a pivot: MUMPS's default for
/// symmetric indefinite matrices (IPOPT uses 1e-6 for speed and relies on its
/// own refinement; one factorisation per item can afford the stabler choice).
const PIVOT_THRESHOLD: f64 = 0.01;

/// The factorisation's facts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct MumpsInfo {
    /// Negative pivots of LDLᵀ (INFOG(12)): by Sylvester's law the number of
    /// negative eigenvalues of K. At a strict local minimum with independent
    /// constraint gradients it equals the number of constraint rows.
    pub negative_pivots: usize,
    /// Pivots delayed to a later front (INFOG(13)).
    pub delayed_pivots: usize,
}

/// An LDLᵀ factor of a symmetric K held by MUMPS. It owns K's entries (MUMPS
/// keeps pointers to them) and the process's MUMPS lock until dropped.
pub struct MumpsFactor {
    handle: *mut std::ffi::c_void,
    dim: usize,
    pub info: MumpsInfo,
    _entries: (Vec<i32>, Vec<i32>, Vec<f64>),
    _lock: std::sync::MutexGuard<'static, ()>,
}

impl MumpsFactor {
    /// Factor the symmetric `dim` × `dim` K given by `entries` (both triangles, as
    /// faer's triplets; duplicates summed). An error names MUMPS's INFOG(1) and
    /// INFOG(2) (for example −10: numerically singular).
    pub fn new(entries: &[Triplet<usize, usize, f64>], dim: usize) -> Result<MumpsFactor> {
        let n = i32::try_from(dim)?;
        // The lower triangle, 1-based.
        let (mut irn, mut jcn, mut a) = (Vec::new(), Vec::new(), Vec::new());
        for t in entries.iter().filter(|t| t.row >= t.col) {
            irn.push(i32::try_from(t.row + 1)?);
            jcn.push(i32::try_from(t.col + 1)?);
            a.push(t.val);
        }
        super::solver::pin_ordering_threads();
        let lock = super::solver::mumps_lock();
        reset_ordering_random_state();
        let mut info = RawInfo::default();
        // SAFETY: irn, jcn and a have nnz entries and move into the factor, which
        // frees MUMPS's instance before them; the lock keeps MUMPS single-threaded.
        let handle = unsafe {
            midsole_mumps_factor(
                n,
                irn.len() as i64,
                irn.as_mut_ptr(),
                jcn.as_mut_ptr(),
                a.as_mut_ptr(),
                ORDERING_AUTOMATIC,
                PIVOT_THRESHOLD,
                &mut info,
            )
        };
        if handle.is_null() {
            bail!("MUMPS could not factor K: INFOG(1) = {}, INFOG(2) = {}", info.infog1, info.infog2);
        }
        Ok(MumpsFactor {
            handle,
            dim,
            info: MumpsInfo {
                negative_pivots: usize::try_from(info.negative_pivots).unwrap_or(0),
                delayed_pivots: usize::try_from(info.delayed_pivots).unwrap_or(0),
            },
            _entries: (irn, jcn, a),
            _lock: lock,
        })
    }

    /// K⁻¹ B for every column of `rhs`.
    pub fn solve(&self, rhs: &Mat<f64>) -> Result<Mat<f64>> {
        ensure!(rhs.nrows() == self.dim, "right-hand sides have {} rows, K {}", rhs.nrows(), self.dim);
        let dim = self.dim;
        let mut x: Vec<f64> = (0..rhs.ncols()).flat_map(|k| (0..dim).map(move |i| rhs[(i, k)])).collect();
        // SAFETY: x holds dim × ncols values, column-major, as MUMPS expects.
        let code = unsafe { midsole_mumps_solve(self.handle, i32::try_from(rhs.ncols())?, x.as_mut_ptr()) };
        if code < 0 {
            bail!("MUMPS solve failed: INFOG(1) = {code}");
        }
        Ok(Mat::from_fn(dim, rhs.ncols(), |i, k| x[k * dim + i]))
    }
}

impl Drop for MumpsFactor {
    fn drop(&mut self) {
        // SAFETY: the handle came from midsole_mumps_factor and is freed once.
        unsafe { midsole_mumps_free(self.handle) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A saddle-point matrix [[H, Aᵀ], [A, 0]] with a zero multiplier block (what
    /// faer's LBLᵀ cannot pivot without a shift): solved exactly, with the inertia
    /// (2 positive, 1 negative eigenvalue).
    #[test]
    fn a_saddle_point_system_is_solved_with_its_inertia() {
        // H = [[2, 1], [1, 3]], A = [1, 1]
        let full =
            [(0, 0, 2.0), (0, 1, 1.0), (1, 0, 1.0), (1, 1, 3.0), (2, 0, 1.0), (0, 2, 1.0), (2, 1, 1.0), (1, 2, 1.0)];
        let entries: Vec<_> = full.iter().map(|&(r, c, v)| Triplet::new(r, c, v)).collect();
        let rhs = Mat::from_fn(3, 2, |i, k| [[1.0, 0.0], [2.0, 1.0], [3.0, -1.0]][i][k]);
        let factor = MumpsFactor::new(&entries, 3).unwrap();
        let x = factor.solve(&rhs).unwrap();
        let info = factor.info;
        let k = Mat::from_fn(3, 3, |r, c| full.iter().filter(|e| e.0 == r && e.1 == c).map(|e| e.2).sum::<f64>());
        let residual = &k * &x - &rhs;
        assert!(residual.norm_max() < 1e-12, "{residual:?}");
        assert_eq!(info.negative_pivots, 1);
    }

    #[test]
    fn a_singular_matrix_is_an_error_not_a_solution() {
        // Two identical constraint rows: K is exactly singular (a zero pivot in floating
        // point), which MUMPS reports as INFOG(1) = −10 (numerically singular) rather
        // than factoring with a tiny pivot and returning a meaningless solution.
        let full = [(0, 0, 1.0), (1, 0, 1.0), (0, 1, 1.0), (2, 0, 1.0), (0, 2, 1.0)];
        let entries: Vec<_> = full.iter().map(|&(r, c, v)| Triplet::new(r, c, v)).collect();
        let rhs = Mat::from_fn(3, 1, |i, _| i as f64 + 1.0);
        match MumpsFactor::new(&entries, 3).and_then(|f| f.solve(&rhs)) {
            Err(e) => assert!(e.to_string().contains("INFOG(1) = -10"), "{e:#}"),
            Ok(x) => panic!("a singular system was solved: {x:?}"),
        }
    }
}
