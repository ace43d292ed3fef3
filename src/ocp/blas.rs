//! MUMPS's matrix–vector products and triangular solves of a one-right-hand-side
//! solve, without OpenBLAS's packing, and with OpenBLAS's bits.
//!
//! Why (issue 15, README "Where the solver time goes", session 16): IPOPT solves
//! its primal-dual system with one right-hand side at a time, about six times per
//! iteration. Debian builds MUMPS without `MUMPS_USE_BLAS2`, so even then every
//! panel update of MUMPS's forward and backward substitution is a `dgemm` with
//! N = 1, about 1,150 calls per solve of the N = 100 matrix, and OpenBLAS copies
//! the panel into its packed format for every one of them (`dgemm_incopy`,
//! `dgemm_itcopy`: as much time as the multiplications); likewise every diagonal
//! block is a `dtrsm` with N = 1 (unit upper triangles of 15 rows on average, at
//! most 62), where OpenBLAS's packing and blocking cost more than the arithmetic.
//! This module's `dgemm_` and `dtrsm_`, exported by the `midsole` binary
//! (`build.rs`), come first in the dynamic linker's search order, so MUMPS calls
//! them: they compute the products and solves with N = 1 straight from MUMPS's
//! arrays and pass every other call on to OpenBLAS. Measured on the dumped N = 100
//! matrix (`kkt_bench` with a C prototype of these products preloaded): a solve
//! 1.64 → 1.22 ms.
//!
//! Bits: building MUMPS with `MUMPS_USE_BLAS2` (dgemv) would be faster still but
//! rounds differently, and every solution would change. Here each entry is summed
//! in the order of OpenBLAS 0.3.21's Haswell `dgemm` kernel, the kernels every
//! midsole process pins ([`super::numenv::BLAS_CORE`]), which is, as measured
//! against it (not documented): rows in blocks of four take four partial sums, term
//! l into sum l mod 4, over the first 8⌊K/8⌋ terms; the other terms go into the
//! first sum in order; the block's result is (s₀ + s₁) + (s₂ + s₃); the last
//! M mod 4 rows take one sum in order; every step is a fused multiply–add; then
//! C ← C + α·acc (C ← 0 + α·acc for β = 0). Only K ≤ 256 (OpenBLAS's `GEMM_Q`
//! for Haswell: beyond it OpenBLAS splits K), α = ±1, β ∈ {0, 1} and B not
//! transposed take this path.
//!
//! OpenBLAS's `dtrsm` on a unit upper triangle with one right-hand side (its
//! generic LT/LN kernels over the Haswell `dgemm` kernel, also as measured): the
//! rows are taken in blocks of four from the first row for Uᵀx = b (forward), and
//! for Ux = b (backward) from the last row, after a single last row (M odd) and
//! then a block of two (M mod 4 ≥ 2); a two- or one-row block goes last in the
//! forward order. Each block first subtracts the solved entries outside it as one
//! `dgemm` N = 1 product (α = −1, the summation above, with the four partial sums
//! for a block of four), then solves its own triangle row by row, xⱼ ← xⱼ − xᵢ·u
//! with a separate multiplication and subtraction. Only M ≤ 256 and α = 1 take
//! this path.
//!
//! The factorization's products (issue 15, session 24): the Schur-complement
//! updates of every front are `dgemm` calls C ← C − A·B with N ≥ 2 columns and K
//! up to the pivot block's width (16 and 64 terms are the most frequent), about
//! 15 % of a chain's `perf` samples in OpenBLAS's Haswell kernel. On a CPU with
//! AVX-512 this module computes them with eight entries per vector in tiles of 24
//! rows × 8 columns held in registers, without packing: in half OpenBLAS's time
//! at K = 32 to 64, 10–25 % less at K = 16 (`benches/blas.rs`), and with its
//! bits. The Haswell kernel's order, as measured against it: each entry of C takes one sum of its K
//! products in order, every step a fused multiply–add, then C ← C + α·acc; only
//! the last column when N is odd takes the one-column order above. Where the sum
//! starts differs, which shows only in the sign of a zero: an entry in a row of
//! the first 4⌊M/4⌋ and a column of the first 4⌊N/4⌋ starts from its first
//! product when K ≥ 8 (as from −0), every other entry from +0. Only A and B not
//! transposed, K ≤ 256, α = ±1 and β = 1 (MUMPS's calls) take this path.
//!
//! Before the first call, `check_gemm`, `check_panels` and `check_trsm` compare
//! each with the OpenBLAS loaded in the process on every kind of block and tail
//! (zeros of both signs included); if one bit differs (another OpenBLAS, other
//! kernels), every call of that kind goes to OpenBLAS. `MIDSOLE_ONE_RHS_GEMM=off`
//! sends every call to OpenBLAS too, and `MIDSOLE_PANEL_GEMM=off` only the
//! products with N ≥ 2 (for A/B runs).

use std::ffi::{c_char, c_int};
use std::sync::OnceLock;

/// Fortran `dgemm` as the BLAS exports it (gfortran's hidden string lengths after
/// the last argument are not read by OpenBLAS and not passed on).
type Dgemm = unsafe extern "C" fn(
    *const c_char,
    *const c_char,
    *const c_int,
    *const c_int,
    *const c_int,
    *const f64,
    *const f64,
    *const c_int,
    *const f64,
    *const c_int,
    *const f64,
    *mut f64,
    *const c_int,
);

/// Fortran `dtrsm` as the BLAS exports it.
type Dtrsm = unsafe extern "C" fn(
    *const c_char,
    *const c_char,
    *const c_char,
    *const c_char,
    *const c_int,
    *const c_int,
    *const f64,
    *const f64,
    *const c_int,
    *mut f64,
    *const c_int,
);

/// Environment variable that sends every `dgemm` and `dtrsm` call to OpenBLAS (`off`).
pub const SWITCH_ENV: &str = "MIDSOLE_ONE_RHS_GEMM";

/// Environment variable that sends the products with N ≥ 2 to OpenBLAS (`off`).
pub const PANEL_SWITCH_ENV: &str = "MIDSOLE_PANEL_GEMM";

/// OpenBLAS's `GEMM_Q` for its Haswell kernels: the longest K it sums in one
/// pass, and the largest triangle its `dtrsm` solves in one block.
const MAX_K: usize = 256;

/// How this process serves a BLAS routine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Route {
    /// Calls with one right-hand side here, the rest by OpenBLAS.
    OneColumnHere,
    /// Everything by OpenBLAS: switched off, no AVX2/FMA, or the check found a
    /// difference.
    AllToOpenBlas,
}

struct Routine<F> {
    next: F,
    route: Route,
}

/// How this process serves `dgemm`: the one-column calls by [`Routine::route`],
/// the products with N ≥ 2 here only when `panels_here`.
struct GemmRoutine {
    one_column: Routine<Dgemm>,
    /// AVX-512F present, not switched off, and `check_panels` passed.
    panels_here: bool,
}

static GEMM: OnceLock<Option<GemmRoutine>> = OnceLock::new();
static TRSM: OnceLock<Option<Routine<Dtrsm>>> = OnceLock::new();

fn next_dgemm() -> Option<Dgemm> {
    // SAFETY: a `dgemm_` symbol has the BLAS signature.
    super::numenv::next_symbol(c"dgemm_").map(|p| unsafe { std::mem::transmute::<*mut libc::c_void, Dgemm>(p) })
}

fn next_dtrsm() -> Option<Dtrsm> {
    // SAFETY: a `dtrsm_` symbol has the BLAS signature.
    super::numenv::next_symbol(c"dtrsm_").map(|p| unsafe { std::mem::transmute::<*mut libc::c_void, Dtrsm>(p) })
}

/// Whether this process may use its own routines at all (the switch, the CPU).
fn enabled() -> bool {
    std::env::var(SWITCH_ENV).map(|v| v != "off").unwrap_or(true)
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
}

/// Whether this process may compute the products with N ≥ 2 (the switches, the CPU).
fn panels_enabled() -> bool {
    enabled()
        && std::env::var(PANEL_SWITCH_ENV).map(|v| v != "off").unwrap_or(true)
        && std::arch::is_x86_feature_detected!("avx512f")
}

fn gemm() -> Option<&'static GemmRoutine> {
    GEMM.get_or_init(|| {
        let next = next_dgemm()?;
        let here = enabled() && check_gemm(next);
        let panels_here = panels_enabled() && check_panels(next);
        Some(GemmRoutine {
            one_column: Routine { next, route: if here { Route::OneColumnHere } else { Route::AllToOpenBlas } },
            panels_here,
        })
    })
    .as_ref()
}

fn trsm() -> Option<&'static Routine<Dtrsm>> {
    TRSM.get_or_init(|| {
        let next = next_dtrsm()?;
        let here = enabled() && check_trsm(next);
        Some(Routine { next, route: if here { Route::OneColumnHere } else { Route::AllToOpenBlas } })
    })
    .as_ref()
}

/// The routines whose one-right-hand-side calls this module serves in this
/// process, and `dgemm panels` when it serves the products with N ≥ 2: those the
/// binary exports (so that the dynamic linker binds MUMPS's calls to them,
/// `build.rs`) and whose check passed. Runs the checks on first use.
/// Recorded in every solve item's manifest ([`super::numenv::NumericalEnvironment`]).
pub fn served_here() -> Vec<&'static str> {
    let bound = |name: &std::ffi::CStr, ours: *mut libc::c_void| super::numenv::symbol(name) == Some(ours);
    let mut served = Vec::new();
    let ours = bound(c"dgemm_", dgemm_ as *mut libc::c_void);
    if ours && gemm().is_some_and(|g| g.one_column.route == Route::OneColumnHere) {
        served.push("dgemm");
    }
    if ours && gemm().is_some_and(|g| g.panels_here) {
        served.push("dgemm panels");
    }
    if bound(c"dtrsm_", dtrsm_ as *mut libc::c_void) && trsm().is_some_and(|t| t.route == Route::OneColumnHere) {
        served.push("dtrsm");
    }
    served
}

/// One product with N = 1: C(0..m) ← β·C + α·op(A)·b, op(A) m × k, A column-major
/// with leading dimension `lda` (`transposed`: A is k × m and op(A) = Aᵀ).
#[derive(Debug, Clone, Copy)]
struct OneColumn {
    transposed: bool,
    m: usize,
    k: usize,
    alpha: f64,
    beta_zero: bool,
    lda: usize,
}

/// C ← C + α·acc (or 0 + α·acc), as OpenBLAS's kernel writes its result.
#[inline(always)]
fn store(c: &mut f64, acc: f64, alpha: f64, beta_zero: bool) {
    let base = if beta_zero { 0.0 } else { *c };
    *c = base + alpha * acc;
}

/// `p`: the product; `a`, `b`, `c`: MUMPS's arrays (A with `lda`·(columns − 1) + rows
/// entries, b with k, c with m).
///
/// # Safety
/// The pointers must cover the entries the BLAS contract names; AVX2 and FMA present.
#[target_feature(enable = "avx2,fma")]
unsafe fn one_column(p: OneColumn, a: *const f64, b: *const f64, c: *mut f64) {
    use std::arch::x86_64::*;
    let OneColumn { transposed, m, k, alpha, beta_zero, lda } = p;
    let m4 = m & !3;
    let main = k & !7;
    // SAFETY (whole body): every offset below stays inside the arrays of the contract.
    unsafe {
        if !transposed {
            // Rows i..i+4 are one vector; four vectors of partial sums. Two blocks
            // at a time use whole cache lines of each column and share b's loads.
            let mut i = 0;
            while i + 8 <= m4 {
                let mut s = [[_mm256_setzero_pd(); 4]; 2];
                let mut col = a.add(i);
                let mut l = 0;
                while l < main {
                    for q in 0..4 {
                        let bq = _mm256_broadcast_sd(&*b.add(l + q));
                        let p = col.add(q * lda);
                        s[0][q] = _mm256_fmadd_pd(_mm256_loadu_pd(p), bq, s[0][q]);
                        s[1][q] = _mm256_fmadd_pd(_mm256_loadu_pd(p.add(4)), bq, s[1][q]);
                    }
                    col = col.add(4 * lda);
                    l += 4;
                }
                while l < k {
                    let bl = _mm256_broadcast_sd(&*b.add(l));
                    s[0][0] = _mm256_fmadd_pd(_mm256_loadu_pd(col), bl, s[0][0]);
                    s[1][0] = _mm256_fmadd_pd(_mm256_loadu_pd(col.add(4)), bl, s[1][0]);
                    col = col.add(lda);
                    l += 1;
                }
                for (h, sh) in s.iter().enumerate() {
                    let mut acc = [0.0; 4];
                    let sum = _mm256_add_pd(_mm256_add_pd(sh[0], sh[1]), _mm256_add_pd(sh[2], sh[3]));
                    _mm256_storeu_pd(acc.as_mut_ptr(), sum);
                    for (q, v) in acc.iter().enumerate() {
                        store(&mut *c.add(i + 4 * h + q), *v, alpha, beta_zero);
                    }
                }
                i += 8;
            }
            while i < m4 {
                let mut s = [_mm256_setzero_pd(); 4];
                let mut col = a.add(i);
                let mut l = 0;
                while l < main {
                    for (q, sq) in s.iter_mut().enumerate() {
                        let v = _mm256_loadu_pd(col.add(q * lda));
                        *sq = _mm256_fmadd_pd(v, _mm256_broadcast_sd(&*b.add(l + q)), *sq);
                    }
                    col = col.add(4 * lda);
                    l += 4;
                }
                while l < k {
                    s[0] = _mm256_fmadd_pd(_mm256_loadu_pd(col), _mm256_broadcast_sd(&*b.add(l)), s[0]);
                    col = col.add(lda);
                    l += 1;
                }
                let mut acc = [0.0; 4];
                _mm256_storeu_pd(acc.as_mut_ptr(), _mm256_add_pd(_mm256_add_pd(s[0], s[1]), _mm256_add_pd(s[2], s[3])));
                for (q, v) in acc.iter().enumerate() {
                    store(&mut *c.add(i + q), *v, alpha, beta_zero);
                }
                i += 4;
            }
            for i in m4..m {
                let mut acc = 0.0f64;
                for l in 0..k {
                    acc = (*a.add(i + l * lda)).mul_add(*b.add(l), acc);
                }
                store(&mut *c.add(i), acc, alpha, beta_zero);
            }
        } else {
            // Entry i is the dot product of A's column i with b: one vector of four
            // partial sums per entry (lane q holds the terms l ≡ q mod 4), four
            // entries at a time for independent chains.
            let mut i = 0;
            while i < m4 {
                let cols: [*const f64; 4] = std::array::from_fn(|q| a.add((i + q) * lda));
                let mut s = [_mm256_setzero_pd(); 4];
                let mut l = 0;
                while l < main {
                    let bv = _mm256_loadu_pd(b.add(l));
                    for (sq, col) in s.iter_mut().zip(cols) {
                        *sq = _mm256_fmadd_pd(_mm256_loadu_pd(col.add(l)), bv, *sq);
                    }
                    l += 4;
                }
                for (q, (sq, col)) in s.iter().zip(cols).enumerate() {
                    let mut t = [0.0; 4];
                    _mm256_storeu_pd(t.as_mut_ptr(), *sq);
                    for j in main..k {
                        t[0] = (*col.add(j)).mul_add(*b.add(j), t[0]);
                    }
                    store(&mut *c.add(i + q), (t[0] + t[1]) + (t[2] + t[3]), alpha, beta_zero);
                }
                i += 4;
            }
            for i in m4..m {
                let col = a.add(i * lda);
                let mut acc = 0.0f64;
                for l in 0..k {
                    acc = (*col.add(l)).mul_add(*b.add(l), acc);
                }
                store(&mut *c.add(i), acc, alpha, beta_zero);
            }
        }
    }
}

/// The scalar arguments of one `dgemm` call, read once from the caller's pointers;
/// [`GemmScalars::one_column`] and [`GemmScalars::panel`] decide who computes it.
#[derive(Debug, Clone, Copy)]
struct GemmScalars {
    /// `transa` and `transb` as the caller passed them (any case).
    transa: c_char,
    transb: c_char,
    m: c_int,
    n: c_int,
    k: c_int,
    alpha: f64,
    beta: f64,
    lda: c_int,
    ldb: c_int,
    ldc: c_int,
}

impl GemmScalars {
    /// A call without transposes, α = −1, β = 1 and the smallest leading
    /// dimensions, for the checks and tests to vary (`..GemmScalars::new(m, n, k)`).
    fn new(m: usize, n: usize, k: usize) -> Self {
        let nn = b'N' as c_char;
        let (m, n, k) = (m as c_int, n as c_int, k as c_int);
        GemmScalars { transa: nn, transb: nn, m, n, k, alpha: -1.0, beta: 1.0, lda: m, ldb: k, ldc: m }
    }

    fn upper(ch: c_char) -> u8 {
        (ch as u8).to_ascii_uppercase()
    }

    /// The product as [`OneColumn`] if this module takes it.
    fn one_column(&self) -> Option<OneColumn> {
        let transposed = match Self::upper(self.transa) {
            b'N' => false,
            b'T' | b'C' => true,
            _ => return None,
        };
        let ok = self.n == 1
            && Self::upper(self.transb) == b'N'
            && self.m > 0
            && (1..=MAX_K as c_int).contains(&self.k)
            && (self.alpha == 1.0 || self.alpha == -1.0)
            && (self.beta == 0.0 || self.beta == 1.0)
            && self.lda >= if transposed { self.k } else { self.m };
        ok.then_some(OneColumn {
            transposed,
            m: self.m as usize,
            k: self.k as usize,
            alpha: self.alpha,
            beta_zero: self.beta == 0.0,
            lda: self.lda as usize,
        })
    }

    /// The product as [`Panel`] if this module takes it.
    fn panel(&self) -> Option<Panel> {
        let ok = Self::upper(self.transa) == b'N'
            && Self::upper(self.transb) == b'N'
            && self.m > 0
            && self.n >= 2
            && (1..=MAX_K as c_int).contains(&self.k)
            && (self.alpha == 1.0 || self.alpha == -1.0)
            && self.beta == 1.0
            && self.lda >= self.m
            && self.ldb >= self.k
            && self.ldc >= self.m;
        ok.then_some(Panel {
            m: self.m as usize,
            n: self.n as usize,
            k: self.k as usize,
            subtract: self.alpha == -1.0,
            lda: self.lda as usize,
            ldb: self.ldb as usize,
            ldc: self.ldc as usize,
        })
    }
}

/// Test values spanning seven decades (no generator needed in the library).
fn value(i: usize) -> f64 {
    ((i as f64) * 0.7548776662).sin() * 10f64.powi((i % 7) as i32 - 3)
}

/// Compare [`one_column`] with `next` bit for bit on every kind of row block and K
/// tail, both layouts, α = ±1 and β ∈ {0, 1}.
fn check_gemm(next: Dgemm) -> bool {
    for (case, &(m, k)) in
        [(1, 1), (3, 7), (4, 8), (5, 9), (6, 15), (7, 16), (8, 17), (13, 33), (64, 100), (131, 255), (9, 256)]
            .iter()
            .enumerate()
    {
        for transposed in [false, true] {
            for (alpha, beta) in [(-1.0, 1.0), (1.0, 0.0)] {
                let (rows, cols) = if transposed { (k, m) } else { (m, k) };
                let lda = rows + case % 3;
                let a: Vec<f64> = (0..lda * cols).map(|i| value(i + 31 * case)).collect();
                let b: Vec<f64> = (0..k).map(|i| value(7 * i + 3)).collect();
                let c0: Vec<f64> = (0..m).map(|i| value(11 * i + 5)).collect();
                let (mut ours, mut theirs) = (c0.clone(), c0);
                let transa = if transposed { b'T' } else { b'N' } as c_char;
                let p = GemmScalars { transa, alpha, beta, lda: lda as c_int, ..GemmScalars::new(m, 1, k) }
                    .one_column()
                    .expect("a product this module takes");
                // SAFETY: the vectors hold every entry of the contract; AVX2/FMA were checked.
                unsafe { one_column(p, a.as_ptr(), b.as_ptr(), ours.as_mut_ptr()) };
                call(next, p, &a, &b, &mut theirs);
                if ours.iter().zip(&theirs).any(|(x, y)| x.to_bits() != y.to_bits()) {
                    return false;
                }
            }
        }
    }
    true
}

/// `next` (a BLAS `dgemm`) on one product with N = 1.
fn call(next: Dgemm, p: OneColumn, a: &[f64], b: &[f64], c: &mut [f64]) {
    let ta = if p.transposed { b'T' } else { b'N' } as c_char;
    let tb = b'N' as c_char;
    let (m, n, k, lda) = (p.m as c_int, 1 as c_int, p.k as c_int, p.lda as c_int);
    let ldb = p.k as c_int;
    let ldc = p.m as c_int;
    let beta = if p.beta_zero { 0.0 } else { 1.0 };
    // SAFETY: the slices hold every entry the BLAS contract names for these sizes.
    unsafe { next(&ta, &tb, &m, &n, &k, &p.alpha, a.as_ptr(), &lda, b.as_ptr(), &ldb, &beta, c.as_mut_ptr(), &ldc) };
}

/// The BLAS `dgemm`, as MUMPS (and anything else in the process) calls it.
///
/// # Safety
/// The BLAS contract: valid pointers to the scalars and to arrays of the sizes they name.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dgemm_(
    transa: *const c_char,
    transb: *const c_char,
    m: *const c_int,
    n: *const c_int,
    k: *const c_int,
    alpha: *const f64,
    a: *const f64,
    lda: *const c_int,
    b: *const f64,
    ldb: *const c_int,
    beta: *const f64,
    c: *mut f64,
    ldc: *const c_int,
) {
    let Some(st) = gemm() else {
        // No BLAS in the process at all: nothing sensible to do but fail loudly.
        eprintln!("error: dgemm_ called but no BLAS dgemm is loaded");
        std::process::abort();
    };
    // The two paths are decided apart (each by its own check), as `served_here`
    // reports them.
    if st.one_column.route == Route::OneColumnHere || st.panels_here {
        // SAFETY: the caller's scalars are valid (BLAS contract).
        let call = unsafe {
            GemmScalars {
                transa: *transa,
                transb: *transb,
                m: *m,
                n: *n,
                k: *k,
                alpha: *alpha,
                beta: *beta,
                lda: *lda,
                ldb: *ldb,
                ldc: *ldc,
            }
        };
        if st.one_column.route == Route::OneColumnHere
            && let Some(p) = call.one_column()
        {
            // SAFETY: the arrays follow the BLAS contract; the route implies AVX2/FMA.
            unsafe { one_column(p, a, b, c) };
            return;
        }
        if st.panels_here
            && let Some(p) = call.panel()
        {
            // SAFETY: the arrays follow the BLAS contract; `panels_here` implies AVX-512F.
            unsafe { panel(p, a, b, c) };
            return;
        }
    }
    // SAFETY: the caller's arguments, unchanged.
    unsafe { (st.one_column.next)(transa, transb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc) }
}

/// One product with N ≥ 2 columns: C ← C + α·A·B, A m × k, B k × n, C m × n,
/// column-major with leading dimensions `lda`, `ldb`, `ldc` (β = 1).
#[derive(Debug, Clone, Copy)]
struct Panel {
    m: usize,
    n: usize,
    k: usize,
    /// α = −1 (MUMPS's updates) rather than +1.
    subtract: bool,
    lda: usize,
    ldb: usize,
    ldc: usize,
}

/// Columns of a register tile.
const TILE_COLUMNS: usize = 8;

/// Where a tile's sums start: for each of its columns, the lanes (rows) that start
/// from their first product (−0, see the module comment), and the lanes it covers.
#[derive(Clone, Copy)]
struct TileStart {
    /// Leading columns of the tile whose entries may start from −0.
    first_product_columns: usize,
    /// Lanes of each vector of rows that start from −0 in those columns.
    first_product_rows: u8,
    /// Lanes of the (single) vector of rows that exist (full tiles: all).
    rows: u8,
}

/// C(i..i+8·V, j..j+NC) += α·A·B for one tile of V vectors of 8 rows (V = 3 full
/// vectors, or V = 1 with the lanes `start.rows`), the sums in registers.
///
/// # Safety
/// `a`, `b`, `c` point at the tile's first entry of A (row i), B (column j) and C;
/// the rows and columns exist as the product's contract says; AVX-512F present.
#[target_feature(enable = "avx512f,avx2,fma")]
#[inline]
unsafe fn tile<const V: usize, const NC: usize>(
    p: &Panel,
    a: *const f64,
    b: *const f64,
    c: *mut f64,
    start: TileStart,
) {
    use std::arch::x86_64::*;
    let negative_zero = _mm512_set1_pd(-0.0);
    // SAFETY (whole body): every offset stays inside the tile (contract); masked
    // loads and stores touch only the lanes in `start.rows`.
    unsafe {
        let mut acc = [[_mm512_setzero_pd(); NC]; V];
        for (j, column) in acc.iter_mut().flat_map(|v| v.iter_mut().enumerate()) {
            if j < start.first_product_columns {
                *column = _mm512_maskz_mov_pd(start.first_product_rows, negative_zero);
            }
        }
        for l in 0..p.k {
            let col = a.add(l * p.lda);
            let av: [__m512d; V] = std::array::from_fn(|v| {
                if V == 1 { _mm512_maskz_loadu_pd(start.rows, col) } else { _mm512_loadu_pd(col.add(8 * v)) }
            });
            for j in 0..NC {
                let bj = _mm512_set1_pd(*b.add(l + j * p.ldb));
                for v in 0..V {
                    acc[v][j] = _mm512_fmadd_pd(av[v], bj, acc[v][j]);
                }
            }
        }
        for j in 0..NC {
            let cj = c.add(j * p.ldc);
            for (v, row) in acc.iter().enumerate() {
                let at = cj.add(8 * v);
                let old = if V == 1 { _mm512_maskz_loadu_pd(start.rows, at) } else { _mm512_loadu_pd(at) };
                // α·acc is exact for α = ±1: C + α·acc as OpenBLAS writes it.
                let new = if p.subtract { _mm512_sub_pd(old, row[j]) } else { _mm512_add_pd(old, row[j]) };
                if V == 1 { _mm512_mask_storeu_pd(at, start.rows, new) } else { _mm512_storeu_pd(at, new) }
            }
        }
    }
}

/// Columns j0..j0+NC of the product, all rows: tiles of 24 rows, then of 8.
///
/// # Safety
/// As [`panel`]; the columns exist.
#[target_feature(enable = "avx512f,avx2,fma")]
#[inline]
unsafe fn columns<const NC: usize>(p: &Panel, j0: usize, a: *const f64, b: *const f64, c: *mut f64) {
    let m4 = p.m & !3;
    let n4 = p.n & !3;
    let first_product_columns = if p.k >= 8 { n4.saturating_sub(j0).min(NC) } else { 0 };
    // SAFETY: offsets of rows < m and columns < n (contract).
    unsafe {
        let (b, c) = (b.add(j0 * p.ldb), c.add(j0 * p.ldc));
        let mut i = 0;
        // A whole tile ends at a multiple of 24 ≤ m, so at or before 4⌊m/4⌋: every
        // row of it starts from −0 in the columns that do.
        let full = TileStart { first_product_columns, first_product_rows: 0xff, rows: 0xff };
        while i + 24 <= p.m {
            tile::<3, NC>(p, a.add(i), b, c.add(i), full);
            i += 24;
        }
        while i < p.m {
            let lanes = |n: usize| if n >= 8 { 0xff } else { (1u8 << n) - 1 };
            let start = TileStart {
                first_product_columns,
                first_product_rows: lanes(m4.saturating_sub(i)),
                rows: lanes(p.m - i),
            };
            tile::<1, NC>(p, a.add(i), b, c.add(i), start);
            i += 8;
        }
    }
}

/// `p`: the product; `a`, `b`, `c`: MUMPS's arrays. The columns in tiles of 8 (the
/// last tile 2, 4 or 6 wide), and the last column by [`one_column`] when N is odd.
///
/// # Safety
/// The pointers must cover the entries the BLAS contract names; AVX-512F present.
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn panel(p: Panel, a: *const f64, b: *const f64, c: *mut f64) {
    let even = p.n & !1;
    // SAFETY: columns below n (contract); the features are this function's.
    unsafe {
        let mut j = 0;
        while j < even {
            match (even - j).min(TILE_COLUMNS) {
                8 => columns::<8>(&p, j, a, b, c),
                6 => columns::<6>(&p, j, a, b, c),
                4 => columns::<4>(&p, j, a, b, c),
                _ => columns::<2>(&p, j, a, b, c),
            }
            j += TILE_COLUMNS;
        }
        if p.n % 2 == 1 {
            let last = OneColumn {
                transposed: false,
                m: p.m,
                k: p.k,
                alpha: if p.subtract { -1.0 } else { 1.0 },
                beta_zero: false,
                lda: p.lda,
            };
            one_column(last, a, b.add((p.n - 1) * p.ldb), c.add((p.n - 1) * p.ldc));
        }
    }
}

/// `next` (a BLAS `dgemm`) on one product with N ≥ 2.
fn call_panel(next: Dgemm, p: Panel, a: &[f64], b: &[f64], c: &mut [f64]) {
    let nn = b'N' as c_char;
    let (m, n, k) = (p.m as c_int, p.n as c_int, p.k as c_int);
    let (lda, ldb, ldc) = (p.lda as c_int, p.ldb as c_int, p.ldc as c_int);
    let alpha = if p.subtract { -1.0 } else { 1.0 };
    // SAFETY: the slices hold every entry the BLAS contract names for these sizes.
    unsafe { next(&nn, &nn, &m, &n, &k, &alpha, a.as_ptr(), &lda, b.as_ptr(), &ldb, &1.0, c.as_mut_ptr(), &ldc) };
}

/// Values for the checks with zeros of both signs among them, as a front's
/// structurally empty entries are: a product of zeros is where the sums' starting
/// points differ.
fn value_or_zero(i: usize) -> f64 {
    match i % 5 {
        0 => 0.0,
        1 => -0.0,
        _ => value(i),
    }
}

/// Compare [`panel`] with `next` bit for bit on every kind of tile, row tail
/// (M mod 24, mod 8 and mod 4), column tail (N mod 8, mod 4, odd N), K below and
/// from 8 and the longest K, α = ±1, with zeros of both signs in A, B and C.
fn check_panels(next: Dgemm) -> bool {
    let shapes = [
        (1, 2, 1),
        (3, 3, 7),
        (4, 4, 8),
        (5, 5, 9),
        (7, 6, 16),
        (8, 7, 3),
        (13, 9, 17),
        (23, 10, 8),
        (24, 11, 33),
        (25, 12, 7),
        (30, 13, 64),
        (47, 14, 12),
        (49, 15, 256),
        (70, 16, 31),
        (131, 17, 100),
        (97, 2, 8),
    ];
    for (case, &(m, n, k)) in shapes.iter().enumerate() {
        for subtract in [true, false] {
            let p = Panel { m, n, k, subtract, lda: m + case % 3, ldb: k + case % 2, ldc: m + case % 4 };
            // Every third row of A is −0 and every other column of B non-negative, so
            // that whole sums of −0 products meet −0 entries of C: where a sum starts
            // shows only there.
            let a: Vec<f64> = (0..p.lda * k)
                .map(|i| if (i % p.lda).is_multiple_of(3) { -0.0 } else { value_or_zero(i + 31 * case) })
                .collect();
            let b: Vec<f64> = (0..p.ldb * n)
                .map(|i| {
                    if (i / p.ldb).is_multiple_of(2) {
                        value_or_zero(7 * i + 3).abs()
                    } else {
                        value_or_zero(7 * i + 3)
                    }
                })
                .collect();
            let c0: Vec<f64> = (0..p.ldc * n).map(|i| value_or_zero(11 * i + 5)).collect();
            let (mut ours, mut theirs) = (c0.clone(), c0);
            // SAFETY: the vectors hold every entry of the contract; AVX-512F was checked.
            unsafe { panel(p, a.as_ptr(), b.as_ptr(), ours.as_mut_ptr()) };
            call_panel(next, p, &a, &b, &mut theirs);
            if ours.iter().zip(&theirs).any(|(x, y)| x.to_bits() != y.to_bits()) {
                return false;
            }
        }
    }
    true
}

/// One unit-upper-triangular solve with N = 1: x ← U⁻¹x (`transposed`: x ← U⁻ᵀx),
/// U m × m, column-major with leading dimension `lda`.
#[derive(Debug, Clone, Copy)]
struct Triangle {
    transposed: bool,
    m: usize,
    lda: usize,
}

/// Σₗ u(l)·x(l) over l < k, `u` with stride `su`, as the `dgemm` kernel sums one
/// row: four partial sums for a row of a block of four, one otherwise.
///
/// # Safety
/// `u` and `x` cover k entries; FMA present.
#[target_feature(enable = "fma")]
unsafe fn kernel_sum(u: *const f64, su: usize, x: *const f64, k: usize, block_of_four: bool) -> f64 {
    // SAFETY: offsets below k (the contract).
    unsafe {
        let term = |l: usize, s: f64| (*u.add(l * su)).mul_add(*x.add(l), s);
        if !block_of_four {
            let mut s = 0.0f64;
            for l in 0..k {
                s = term(l, s);
            }
            return s;
        }
        let main = k & !7;
        let (mut s0, mut s1, mut s2, mut s3) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut l = 0;
        while l < main {
            s0 = term(l, s0);
            s1 = term(l + 1, s1);
            s2 = term(l + 2, s2);
            s3 = term(l + 3, s3);
            l += 4;
        }
        while l < k {
            s0 = term(l, s0);
            l += 1;
        }
        (s0 + s1) + (s2 + s3)
    }
}

/// The row blocks (first row, rows) in OpenBLAS's order: see the module comment.
/// At most ⌈M/4⌉ + 2 blocks, without allocating (MUMPS calls this 1,150 times a solve).
fn triangle_blocks(m: usize, transposed: bool) -> impl Iterator<Item = (usize, usize)> {
    let m4 = m & !3;
    let fours = (0..m4 / 4).map(|b| (4 * b, 4));
    let (two, one) = if transposed {
        ((m - m4 >= 2).then_some((m4, 2)), (m % 2 == 1).then_some((m - 1, 1)))
    } else {
        ((m & 2 != 0).then(|| ((m & !1) - 2, 2)), (m & 1 != 0).then_some((m - 1, 1)))
    };
    let forward = transposed.then(|| fours.clone().chain(two).chain(one));
    let backward = (!transposed).then(|| one.into_iter().chain(two).chain(fours.rev()));
    forward.into_iter().flatten().chain(backward.into_iter().flatten())
}

/// `t`: the solve; `a`: U; `x`: the right-hand side, overwritten with the solution.
///
/// # Safety
/// `a` covers `lda`·(m − 1) + m entries, `x` m; FMA present.
#[target_feature(enable = "fma")]
unsafe fn triangle(t: Triangle, a: *const f64, x: *mut f64) {
    let Triangle { transposed, m, lda } = t;
    let u = |i: usize, j: usize| i + j * lda; // U(i, j)
    // SAFETY (whole body): indices below m in both dimensions.
    unsafe {
        for (i0, rows) in triangle_blocks(m, transposed) {
            let four = rows == 4;
            if transposed {
                // Solved rows 0..i0 above: row i of Uᵀ is column i of U.
                if i0 > 0 {
                    for i in i0..i0 + rows {
                        let acc = kernel_sum(a.add(u(0, i)), 1, x, i0, four);
                        *x.add(i) += -acc;
                    }
                }
                for r in 0..rows {
                    let xi = *x.add(i0 + r);
                    for q in r + 1..rows {
                        let k = i0 + q;
                        *x.add(k) -= xi * *a.add(u(i0 + r, k));
                    }
                }
            } else {
                // Solved rows below the block: row i of U, stride lda.
                let below = i0 + rows;
                if below < m {
                    for i in i0..below {
                        let acc = kernel_sum(a.add(u(i, below)), lda, x.add(below), m - below, four);
                        *x.add(i) += -acc;
                    }
                }
                for r in (0..rows).rev() {
                    let xi = *x.add(i0 + r);
                    for p in 0..r {
                        let k = i0 + p;
                        *x.add(k) -= xi * *a.add(u(k, i0 + r));
                    }
                }
            }
        }
    }
}

/// The solve as [`Triangle`] if this module takes it.
#[allow(clippy::too_many_arguments)] // the BLAS's own argument list
fn taken_triangle(
    side: c_char,
    uplo: c_char,
    transa: c_char,
    diag: c_char,
    m: c_int,
    n: c_int,
    alpha: f64,
    lda: c_int,
) -> Option<Triangle> {
    let upper = |ch: c_char| (ch as u8).to_ascii_uppercase();
    let transposed = match upper(transa) {
        b'N' => false,
        b'T' | b'C' => true,
        _ => return None,
    };
    let ok = upper(side) == b'L'
        && upper(uplo) == b'U'
        && upper(diag) == b'U'
        && n == 1
        && (1..=MAX_K as c_int).contains(&m)
        && alpha == 1.0
        && lda >= m;
    ok.then_some(Triangle { transposed, m: m as usize, lda: lda as usize })
}

/// `next` (a BLAS `dtrsm`) on one solve with N = 1.
fn call_trsm(next: Dtrsm, t: Triangle, a: &[f64], x: &mut [f64]) {
    let (side, uplo, diag) = (b'L' as c_char, b'U' as c_char, b'U' as c_char);
    let ta = if t.transposed { b'T' } else { b'N' } as c_char;
    let (m, n, lda, ldb) = (t.m as c_int, 1 as c_int, t.lda as c_int, t.m as c_int);
    // SAFETY: the slices hold every entry the BLAS contract names for these sizes.
    unsafe { next(&side, &uplo, &ta, &diag, &m, &n, &1.0, a.as_ptr(), &lda, x.as_mut_ptr(), &ldb) };
}

/// Compare [`triangle`] with `next` bit for bit on every block pattern (M mod 4,
/// with and without a K tail) and both directions.
fn check_trsm(next: Dtrsm) -> bool {
    for (case, m) in [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 15, 16, 17, 30, 33, 62, 131, 256].into_iter().enumerate() {
        for transposed in [false, true] {
            let t = Triangle { transposed, m, lda: m + case % 3 };
            let a: Vec<f64> = (0..t.lda * m).map(|i| value(i + 17 * case)).collect();
            let x0: Vec<f64> = (0..m).map(|i| value(13 * i + 1)).collect();
            let (mut ours, mut theirs) = (x0.clone(), x0);
            // SAFETY: the vectors hold every entry; FMA was checked.
            unsafe { triangle(t, a.as_ptr(), ours.as_mut_ptr()) };
            call_trsm(next, t, &a, &mut theirs);
            if ours.iter().zip(&theirs).any(|(x, y)| x.to_bits() != y.to_bits()) {
                return false;
            }
        }
    }
    true
}

/// The BLAS `dtrsm`, as MUMPS (and anything else in the process) calls it.
///
/// # Safety
/// The BLAS contract: valid pointers to the scalars and to arrays of the sizes they name.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dtrsm_(
    side: *const c_char,
    uplo: *const c_char,
    transa: *const c_char,
    diag: *const c_char,
    m: *const c_int,
    n: *const c_int,
    alpha: *const f64,
    a: *const f64,
    lda: *const c_int,
    b: *mut f64,
    ldb: *const c_int,
) {
    let Some(st) = trsm() else {
        eprintln!("error: dtrsm_ called but no BLAS dtrsm is loaded");
        std::process::abort();
    };
    if st.route == Route::OneColumnHere {
        // SAFETY: the caller's scalars are valid (BLAS contract).
        let t = unsafe { taken_triangle(*side, *uplo, *transa, *diag, *m, *n, *alpha, *lda) };
        if let Some(t) = t {
            // SAFETY: the arrays follow the BLAS contract; the route implies FMA.
            unsafe { triangle(t, a, b) };
            return;
        }
    }
    // SAFETY: the caller's arguments, unchanged.
    unsafe { (st.next)(side, uplo, transa, diag, m, n, alpha, a, lda, b, ldb) }
}

/// Which code a [`product`] or [`unit_triangle_solve`] runs (benchmarks).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Implementation {
    /// This module's.
    Here,
    /// The loaded OpenBLAS's.
    OpenBlas,
}

/// C ← β·C + α·op(A)·b with one column, as MUMPS asks for it (`benches/blas.rs`).
/// Panics if the slices are shorter than the sizes say, if this module would not
/// take the product, or (for [`Implementation::Here`]) without AVX2/FMA.
#[allow(clippy::too_many_arguments)] // the BLAS's own arguments
pub fn product(
    imp: Implementation,
    transposed: bool,
    m: usize,
    k: usize,
    lda: usize,
    alpha: f64,
    beta: f64,
    a: &[f64],
    b: &[f64],
    c: &mut [f64],
) {
    let transa = if transposed { b'T' } else { b'N' } as c_char;
    let p = GemmScalars { transa, alpha, beta, lda: lda as c_int, ..GemmScalars::new(m, 1, k) }
        .one_column()
        .expect("a one-column product");
    let cols = if transposed { m } else { k };
    assert!(a.len() >= lda * (cols - 1) + if transposed { k } else { m } && b.len() >= k && c.len() >= m);
    match imp {
        Implementation::Here => {
            assert!(std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"));
            // SAFETY: sizes checked above, features checked.
            unsafe { one_column(p, a.as_ptr(), b.as_ptr(), c.as_mut_ptr()) }
        }
        Implementation::OpenBlas => call(next_dgemm().expect("a BLAS dgemm"), p, a, b, c),
    }
}

/// C ← C + α·A·B with N ≥ 2 columns, A and B not transposed, as MUMPS's
/// factorization asks for it (`benches/blas.rs`). Panics if the slices are shorter
/// than the sizes say, if this module would not take the product, or (for
/// [`Implementation::Here`]) without AVX-512F.
pub fn panel_product(
    imp: Implementation,
    (m, n, k): (usize, usize, usize),
    alpha: f64,
    (a, lda): (&[f64], usize),
    (b, ldb): (&[f64], usize),
    (c, ldc): (&mut [f64], usize),
) {
    let leading = |x: usize| x as c_int;
    let p = GemmScalars { alpha, lda: leading(lda), ldb: leading(ldb), ldc: leading(ldc), ..GemmScalars::new(m, n, k) }
        .panel()
        .expect("a product with N ≥ 2 this module takes");
    assert!(a.len() >= lda * (k - 1) + m && b.len() >= ldb * (n - 1) + k && c.len() >= ldc * (n - 1) + m);
    match imp {
        Implementation::Here => {
            assert!(std::arch::is_x86_feature_detected!("avx512f"));
            // SAFETY: sizes checked above, the feature checked.
            unsafe { panel(p, a.as_ptr(), b.as_ptr(), c.as_mut_ptr()) }
        }
        Implementation::OpenBlas => call_panel(next_dgemm().expect("a BLAS dgemm"), p, a, b, c),
    }
}

/// x ← U⁻¹x (`transposed`: U⁻ᵀx) for a unit upper triangle, one column
/// (`benches/blas.rs`); panics as [`product`] does.
pub fn unit_triangle_solve(imp: Implementation, transposed: bool, m: usize, lda: usize, a: &[f64], x: &mut [f64]) {
    let ta = if transposed { b'T' } else { b'N' } as c_char;
    let (l, u) = (b'L' as c_char, b'U' as c_char);
    let t = taken_triangle(l, u, ta, u, m as c_int, 1, 1.0, lda as c_int).expect("a one-column unit triangle");
    assert!(a.len() >= lda * (m - 1) + m && x.len() >= m);
    match imp {
        Implementation::Here => {
            assert!(std::arch::is_x86_feature_detected!("fma"));
            // SAFETY: sizes checked above, FMA checked.
            unsafe { triangle(t, a.as_ptr(), x.as_mut_ptr()) }
        }
        Implementation::OpenBlas => call_trsm(next_dtrsm().expect("a BLAS dtrsm"), t, a, x),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// OpenBLAS's `dgemm` from the library itself (this test binary does not export ours).
    fn openblas() -> Dgemm {
        next_dgemm().expect("a BLAS is linked (through MUMPS)")
    }

    /// The lock of every MUMPS call, held while a test calls OpenBLAS itself. Debian's
    /// serial OpenBLAS packs into one buffer shared by all threads, so two threads of
    /// the test runner calling it at once corrupt each other's products (seen: these
    /// two comparisons, run side by side, found 1 and 271 of their rows differing in
    /// some runs). midsole calls it only through MUMPS, under this lock.
    fn openblas_to_this_thread() -> std::sync::MutexGuard<'static, ()> {
        crate::ocp::solver::mumps_lock()
    }

    /// OpenBLAS picks its kernels when it is loaded, before the test runs: unless
    /// this process has the pinned ones, run `test` in a child process that has them
    /// (and require it to pass). True when the child ran it.
    fn rerun_with_pinned_kernels(test: &str) -> bool {
        use crate::ocp::numenv::{BLAS_CORE, BLAS_CORE_ENV};
        if std::env::var(BLAS_CORE_ENV).as_deref() == Ok(BLAS_CORE) {
            return false;
        }
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            .args(["--exact", &format!("ocp::blas::tests::{test}"), "--nocapture"])
            .env(BLAS_CORE_ENV, BLAS_CORE)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{stdout}");
        // A misspelt name would run nothing and pass.
        assert!(stdout.contains("test result: ok. 1 passed"), "{test} did not run: {stdout}");
        true
    }

    #[test]
    fn one_column_products_have_openblass_bits() {
        if rerun_with_pinned_kernels("one_column_products_have_openblass_bits") {
            return;
        }
        let _alone = openblas_to_this_thread();
        let next = openblas();
        assert!(check_gemm(next), "the built-in check finds a difference");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
        let mut differing = Vec::new();
        for _ in 0..3000 {
            let transposed = rng.random_bool(0.5);
            let m = rng.random_range(1..600usize);
            let k = rng.random_range(1..=MAX_K);
            let (rows, cols) = if transposed { (k, m) } else { (m, k) };
            let lda = rows + rng.random_range(0..4usize);
            let mut v = |_| rng.random_range(-1.0..1.0f64) * 10f64.powi(rng.random_range(-3..4));
            let a: Vec<f64> = (0..lda * cols).map(&mut v).collect();
            let b: Vec<f64> = (0..k).map(&mut v).collect();
            let c0: Vec<f64> = (0..m).map(&mut v).collect();
            let alpha = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let beta = if rng.random_bool(0.5) { 1.0 } else { 0.0 };
            let transa = if transposed { b'T' } else { b'N' } as c_char;
            let p = GemmScalars { transa, alpha, beta, lda: lda as c_int, ..GemmScalars::new(m, 1, k) }
                .one_column()
                .unwrap();
            let (mut ours, mut theirs) = (c0.clone(), c0);
            // SAFETY: sizes as the contract; the machine has AVX2/FMA (checked by `check`'s caller here).
            unsafe { one_column(p, a.as_ptr(), b.as_ptr(), ours.as_mut_ptr()) };
            call(next, p, &a, &b, &mut theirs);
            if ours.iter().zip(&theirs).any(|(x, y)| x.to_bits() != y.to_bits()) {
                differing.push((transposed, m, k, lda, alpha, beta));
            }
        }
        assert!(
            differing.is_empty(),
            "{} of 3000 products differ, e.g. {:?}",
            differing.len(),
            &differing[..differing.len().min(5)]
        );
    }

    #[test]
    fn panel_products_have_openblass_bits() {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            eprintln!("no AVX-512F: the products with N ≥ 2 go to OpenBLAS here, nothing to compare");
            return;
        }
        if rerun_with_pinned_kernels("panel_products_have_openblass_bits") {
            return;
        }
        let _alone = openblas_to_this_thread();
        let next = openblas();
        assert!(check_panels(next), "the built-in check finds a difference");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(24);
        let mut differing = Vec::new();
        for _ in 0..2000 {
            let (m, n, k) = (rng.random_range(1..400usize), rng.random_range(2..300usize), rng.random_range(1..=MAX_K));
            let subtract = rng.random_bool(0.8);
            let p = Panel {
                m,
                n,
                k,
                subtract,
                lda: m + rng.random_range(0..4usize),
                ldb: k + rng.random_range(0..4usize),
                ldc: m + rng.random_range(0..4usize),
            };
            // A third of the entries are zeros of either sign, as in a front.
            let mut v = |_| match rng.random_range(0..6) {
                0 => 0.0,
                1 => -0.0,
                _ => rng.random_range(-1.0..1.0f64) * 10f64.powi(rng.random_range(-3..4)),
            };
            let a: Vec<f64> = (0..p.lda * k).map(&mut v).collect();
            let b: Vec<f64> = (0..p.ldb * n).map(&mut v).collect();
            let c0: Vec<f64> = (0..p.ldc * n).map(&mut v).collect();
            let (mut ours, mut theirs) = (c0.clone(), c0);
            // SAFETY: sizes as the contract; AVX-512F checked above.
            unsafe { panel(p, a.as_ptr(), b.as_ptr(), ours.as_mut_ptr()) };
            call_panel(next, p, &a, &b, &mut theirs);
            if ours.iter().zip(&theirs).any(|(x, y)| x.to_bits() != y.to_bits()) {
                differing.push((m, n, k, subtract));
            }
        }
        assert!(
            differing.is_empty(),
            "{} of 2000 products differ, e.g. {:?}",
            differing.len(),
            &differing[..differing.len().min(5)]
        );
    }

    #[test]
    fn unit_triangle_solves_have_openblass_bits() {
        if rerun_with_pinned_kernels("unit_triangle_solves_have_openblass_bits") {
            return;
        }
        let _alone = openblas_to_this_thread();
        let next = next_dtrsm().expect("a BLAS is linked (through MUMPS)");
        assert!(check_trsm(next), "the built-in check finds a difference");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let mut differing = Vec::new();
        for _ in 0..3000 {
            let t = Triangle { transposed: rng.random_bool(0.5), m: rng.random_range(1..=MAX_K), lda: 0 };
            let t = Triangle { lda: t.m + rng.random_range(0..4usize), ..t };
            let mut v = |_| rng.random_range(-1.0..1.0f64) * 10f64.powi(rng.random_range(-2..3));
            let a: Vec<f64> = (0..t.lda * t.m).map(&mut v).collect();
            let x0: Vec<f64> = (0..t.m).map(&mut v).collect();
            let (mut ours, mut theirs) = (x0.clone(), x0);
            // SAFETY: sizes as the contract; FMA present on this machine kind.
            unsafe { triangle(t, a.as_ptr(), ours.as_mut_ptr()) };
            call_trsm(next, t, &a, &mut theirs);
            if ours.iter().zip(&theirs).any(|(x, y)| x.to_bits() != y.to_bits()) {
                differing.push((t.transposed, t.m, t.lda));
            }
        }
        assert!(
            differing.is_empty(),
            "{} of 3000 solves differ, e.g. {:?}",
            differing.len(),
            &differing[..differing.len().min(5)]
        );
    }

    #[test]
    fn the_row_blocks_follow_openblass_order() {
        let blocks = |m, t| triangle_blocks(m, t).collect::<Vec<_>>();
        assert_eq!(blocks(7, true), vec![(0, 4), (4, 2), (6, 1)]);
        assert_eq!(blocks(7, false), vec![(6, 1), (4, 2), (0, 4)]);
        assert_eq!(blocks(9, false), vec![(8, 1), (4, 4), (0, 4)]);
        assert_eq!(blocks(10, false), vec![(8, 2), (4, 4), (0, 4)]);
        assert_eq!(blocks(3, true), vec![(0, 2), (2, 1)]);
        assert_eq!(blocks(1, false), vec![(0, 1)]);
        assert_eq!(blocks(8, true), vec![(0, 4), (4, 4)]);
    }

    #[test]
    fn only_one_column_products_within_one_pass_are_taken() {
        let n = b'N' as c_char;
        let t = b'T' as c_char;
        let one = GemmScalars::new(10, 1, 20);
        assert!(GemmScalars { k: 256, ..one }.one_column().is_some());
        assert!(GemmScalars { transa: t, alpha: 1.0, beta: 0.0, lda: 20, ..one }.one_column().is_some());
        assert!(GemmScalars { transa: b't' as c_char, lda: 20, ..one }.one_column().is_some(), "either case");
        assert!(GemmScalars { n: 2, ..one }.one_column().is_none(), "two columns");
        assert!(GemmScalars { k: 257, ..one }.one_column().is_none(), "K beyond one pass");
        assert!(GemmScalars { alpha: 0.5, ..one }.one_column().is_none(), "other alpha");
        assert!(GemmScalars { beta: 2.0, ..one }.one_column().is_none(), "other beta");
        assert!(GemmScalars { transb: t, ..one }.one_column().is_none(), "B transposed");
        assert!(GemmScalars { transa: t, lda: 19, ..one }.one_column().is_none(), "lda too small");
        assert!(GemmScalars { m: 0, ..one }.one_column().is_none(), "empty");
        let four = GemmScalars::new(10, 4, 20);
        assert!(GemmScalars { n: 2, k: 256, ldb: 256, ..four }.panel().is_some());
        assert!(GemmScalars { n: 9, alpha: 1.0, lda: 12, ldc: 11, ..four }.panel().is_some());
        assert!(GemmScalars { n: 1, ..four }.panel().is_none(), "one column: one_column's");
        assert!(GemmScalars { transa: t, lda: 20, ..four }.panel().is_none(), "A transposed");
        assert!(GemmScalars { transb: t, ldb: 4, ..four }.panel().is_none(), "B transposed");
        assert!(GemmScalars { k: 257, ldb: 257, ..four }.panel().is_none(), "K beyond one pass");
        assert!(GemmScalars { alpha: 0.5, ..four }.panel().is_none(), "other alpha");
        assert!(GemmScalars { beta: 0.0, ..four }.panel().is_none(), "beta 0");
        assert!(GemmScalars { lda: 9, ..four }.panel().is_none(), "lda too small");
        assert!(GemmScalars { ldb: 19, ..four }.panel().is_none(), "ldb too small");
        assert!(GemmScalars { ldc: 9, ..four }.panel().is_none(), "ldc too small");
        let (l, u, r) = (b'L' as c_char, b'U' as c_char, b'R' as c_char);
        assert!(taken_triangle(l, u, t, u, 62, 1, 1.0, 62).is_some());
        assert!(taken_triangle(l, u, n, u, 256, 1, 1.0, 300).is_some());
        assert!(taken_triangle(r, u, n, u, 6, 1, 1.0, 6).is_none(), "right side");
        assert!(taken_triangle(l, b'L' as c_char, n, u, 6, 1, 1.0, 6).is_none(), "lower");
        assert!(taken_triangle(l, u, n, n, 6, 1, 1.0, 6).is_none(), "non-unit diagonal");
        assert!(taken_triangle(l, u, n, u, 6, 2, 1.0, 6).is_none(), "two columns");
        assert!(taken_triangle(l, u, n, u, 257, 1, 1.0, 257).is_none(), "beyond one block");
        assert!(taken_triangle(l, u, n, u, 6, 1, 2.0, 6).is_none(), "alpha");
    }
}
