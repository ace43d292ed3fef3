//! MUMPS's fill-reducing ordering of a graph, computed once and then reused.
//!
//! Why (issue 15, README "Where the solver time goes", session 17): every IPOPT
//! solve starts with MUMPS's analysis of its primal-dual matrix, and 84 % of an
//! analysis is SCOTCH ordering the matrix's graph through `esmumps` (140–180 ms
//! at N = 100; `kkt_bench` on the dumped matrix: 137 of 164 ms). The graph depends
//! only on the problem's sparsity, not on the runner, material or W: traced over
//! a chain (generic solution, the chain items, their polishes), every exact-Hessian
//! matrix at N = 100 handed SCOTCH the same arrays (n = 11,732), and every L-BFGS
//! one with its extended rows another set (n = 11,744), and SCOTCH returned the
//! same ordering each time. A study computes each ordering about 500 times.
//!
//! This module's `esmumps` and `esmumpsv`, exported by the `midsole` binary
//! (`build.rs`), come first in the dynamic linker's search order, so MUMPS's
//! calls reach them. The first call for a graph goes on to SCOTCH; its result is
//! kept, in the process and as a file under the store (`<store>/.orderings/`, set
//! by [`keep_in`]), and later calls with the same arrays get it back.
//!
//! Bits: SCOTCH's ordering is a function of its input arrays and of its random
//! generator's state, which every solve resets first
//! ([`super::mumps::reset_ordering_random_state`]). So a result is reused only for
//! a call that comes straight after a reset, keyed by SHA-256 over everything the
//! call reads (the three integers, `pe`, `len`, `iw`, `nv`) and the SCOTCH that
//! computed it (its version, library file and thread setting). It holds `pe` and
//! `nv`, the only arrays SCOTCH writes (traced: `len`, `iw`, `elen` and `last` come
//! back unchanged; a call that changed them would not be kept). A reused result
//! leaves SCOTCH's random state where the reset put it, not where the real call
//! would have: if another ordering follows before the next reset, the remembered
//! call is first computed again on copies, so that it sees the state it would have
//! seen. In MUMPS 5.5's sequential analysis with its default KEEP(270) = 0, SCOTCH
//! is called through `esmumps` only, once per analysis (traced); its other path,
//! `SCOTCH_graphOrder` with MUMPS's own symbolic step, is not taken here.
//!
//! The files are a cache, not artifacts: no key depends on them. Each carries its
//! key and a SHA-256 of its content; a file that does not match (torn, truncated,
//! edited) is ignored, counted as rejected, and written again from SCOTCH's
//! result. `MIDSOLE_ORDERING_MEMO=off` sends every call to SCOTCH (for A/B runs).

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::ffi::c_int;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Environment variable that sends every ordering to SCOTCH (`off`).
pub const SWITCH_ENV: &str = "MIDSOLE_ORDERING_MEMO";

/// The folder of a store that holds the orderings ([`keep_in`]).
pub const STORE_FOLDER: &str = ".orderings";

/// `esmumps` and `esmumpsv` as SCOTCH exports them. Their integer arguments are
/// `SCOTCH_Num`, 32 or 64 bits wide depending on SCOTCH's build; on x86-64 and
/// AArch64 Linux either is passed in a full register, so the hooks take them as
/// `isize`, read them at the width the loaded SCOTCH reports
/// (`SCOTCH_numSizeof`) and pass the registers on unchanged.
type Esmumps = unsafe extern "C" fn(isize, isize, *mut u8, isize, *mut u8, *mut u8, *mut u8, *mut u8, *mut u8) -> c_int;

/// Which of SCOTCH's two entry points (`esmumpsv` also reads vertex weights in `nv`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Variant {
    Plain,
    Weighted,
}

impl Variant {
    fn symbol(self) -> &'static std::ffi::CStr {
        match self {
            Variant::Plain => c"esmumps",
            Variant::Weighted => c"esmumpsv",
        }
    }
}

/// The scalar arguments of one call, and the width of SCOTCH's integers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Scalars {
    variant: Variant,
    width: usize,
    n: usize,
    iwlen: usize,
    pfree: i64,
}

/// The arrays of one call as bytes (n entries each, `iw` iwlen entries).
struct Arrays<'a> {
    pe: &'a mut [u8],
    len: &'a mut [u8],
    iw: &'a mut [u8],
    nv: &'a mut [u8],
    elen: &'a mut [u8],
    last: &'a mut [u8],
}

/// Copies of what a call reads, kept to key it and, after a reused result, to
/// compute it again if SCOTCH's random state must be brought up to date.
#[derive(Clone)]
struct Inputs {
    scalars: Scalars,
    pe: Vec<u8>,
    len: Vec<u8>,
    iw: Vec<u8>,
    nv: Vec<u8>,
}

impl Inputs {
    fn of(s: Scalars, a: &Arrays) -> Inputs {
        Inputs { scalars: s, pe: a.pe.to_vec(), len: a.len.to_vec(), iw: a.iw.to_vec(), nv: a.nv.to_vec() }
    }

    /// The call's arrays over these copies, with `elen` and `last` (written by
    /// nobody, read by nobody) from the caller.
    fn arrays<'a>(&'a mut self, elen: &'a mut [u8], last: &'a mut [u8]) -> Arrays<'a> {
        Arrays { pe: &mut self.pe, len: &mut self.len, iw: &mut self.iw, nv: &mut self.nv, elen, last }
    }

    /// SHA-256 over the SCOTCH that computes (`tag`) and everything the call reads.
    fn key(&self, tag: &[u8]) -> [u8; 32] {
        let s = &self.scalars;
        let mut h = Sha256::new();
        h.update(b"midsole esmumps memo 1\0");
        h.update(tag);
        h.update([matches!(s.variant, Variant::Weighted) as u8, s.width as u8, cfg!(target_endian = "big") as u8]);
        for v in [s.n as i64, s.iwlen as i64, s.pfree] {
            h.update(v.to_le_bytes());
        }
        for a in [&self.pe, &self.len, &self.iw, &self.nv] {
            h.update((a.len() as u64).to_le_bytes());
            h.update(a);
        }
        h.finalize().into()
    }
}

/// A kept result: SCOTCH's return value and the two arrays it writes.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Entry {
    ret: c_int,
    pe: Vec<u8>,
    nv: Vec<u8>,
}

const FILE_MAGIC: &[u8; 16] = b"midsole-order 1\n";

impl Entry {
    /// The file: magic, key, width, n, return value, `pe`, `nv`, SHA-256 of all before.
    fn to_file(&self, key: &[u8; 32], width: usize) -> Vec<u8> {
        let mut b = Vec::with_capacity(16 + 32 + 24 + self.pe.len() + self.nv.len() + 32);
        b.extend_from_slice(FILE_MAGIC);
        b.extend_from_slice(key);
        b.extend_from_slice(&(width as u64).to_le_bytes());
        b.extend_from_slice(&((self.pe.len() / width) as u64).to_le_bytes());
        b.extend_from_slice(&i64::from(self.ret).to_le_bytes());
        b.extend_from_slice(&self.pe);
        b.extend_from_slice(&self.nv);
        let sum: [u8; 32] = Sha256::digest(&b).into();
        b.extend_from_slice(&sum);
        b
    }

    /// The entry in `bytes` if it is whole and holds `key` for n entries of `width`.
    fn from_file(bytes: &[u8], key: &[u8; 32], width: usize, n: usize) -> Option<Entry> {
        let head = 16 + 32 + 24;
        if bytes.len() != head + 2 * n * width + 32 {
            return None;
        }
        let (body, sum) = bytes.split_at(bytes.len() - 32);
        let expected: [u8; 32] = Sha256::digest(body).into();
        let word = |i: usize| u64::from_le_bytes(body[48 + 8 * i..56 + 8 * i].try_into().unwrap());
        if sum != expected || &body[..16] != FILE_MAGIC || &body[16..48] != key {
            return None;
        }
        if word(0) != width as u64 || word(1) != n as u64 {
            return None;
        }
        let ret = c_int::try_from(word(2) as i64).ok()?;
        let (pe, nv) = body[head..].split_at(n * width);
        Some(Entry { ret, pe: pe.to_vec(), nv: nv.to_vec() })
    }
}

/// How this process's orderings were served. Recorded in every solve item's
/// manifest (`orderings`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct OrderingStats {
    /// Orderings SCOTCH computed.
    pub computed: u64,
    /// Orderings reused from this process or from a file of the store.
    pub reused: u64,
    /// Files that did not match their key or checksum, ignored and written again.
    pub rejected: u64,
}

/// SCOTCH's random state as far as this module knows it.
enum RandomState {
    /// Not known to be fresh (the process's start, or after a computed ordering).
    Unknown,
    /// Just reset ([`random_state_reset`]).
    Fresh,
    /// Fresh, but only because this call's result was reused.
    Replayed(Box<Inputs>),
}

struct Memo {
    entries: HashMap<[u8; 32], Arc<Entry>>,
    dir: Option<PathBuf>,
    /// What identifies the SCOTCH that computes (see [`scotch_tag`]).
    tag: Vec<u8>,
    state: RandomState,
    stats: OrderingStats,
}

impl Memo {
    fn new(tag: Vec<u8>) -> Memo {
        Memo { entries: HashMap::new(), dir: None, tag, state: RandomState::Unknown, stats: OrderingStats::default() }
    }

    fn file(&self, key: &[u8; 32]) -> Option<PathBuf> {
        self.dir.as_ref().map(|d| d.join(format!("{}.esmumps", hex::encode(key))))
    }

    fn lookup(&mut self, key: &[u8; 32], s: Scalars) -> Option<Arc<Entry>> {
        if let Some(e) = self.entries.get(key) {
            return Some(e.clone());
        }
        let bytes = std::fs::read(self.file(key)?).ok()?;
        match Entry::from_file(&bytes, key, s.width, s.n) {
            Some(e) => {
                let e = Arc::new(e);
                self.entries.insert(*key, e.clone());
                Some(e)
            }
            None => {
                self.stats.rejected += 1;
                None
            }
        }
    }

    /// Keep `entry`; write its file (a temporary renamed into place, so a reader
    /// sees a whole file or none). A store that cannot be written only loses the reuse.
    fn insert(&mut self, key: [u8; 32], width: usize, entry: Entry) {
        if let Some(path) = self.file(&key) {
            // A name `clean --unreferenced` and the next run sweep if this process dies
            // before the rename.
            let tmp = path.with_file_name(crate::pipeline::store::temporary_name());
            let written = path.parent().is_some_and(|d| std::fs::create_dir_all(d).is_ok())
                && std::fs::write(&tmp, entry.to_file(&key, width)).is_ok()
                && std::fs::rename(&tmp, &path).is_ok();
            if !written {
                let _ = std::fs::remove_file(&tmp);
            }
        }
        self.entries.insert(key, Arc::new(entry));
    }

    /// Serve one call: reuse, or `compute` (SCOTCH) and keep. `reset` resets
    /// SCOTCH's random state (to bring it up to date after a reused result).
    fn serve(
        &mut self,
        s: Scalars,
        a: &mut Arrays,
        compute: &mut dyn FnMut(Scalars, &mut Arrays) -> c_int,
        reset: &dyn Fn(),
    ) -> c_int {
        match std::mem::replace(&mut self.state, RandomState::Unknown) {
            RandomState::Unknown => {
                self.stats.computed += 1;
                compute(s, a)
            }
            RandomState::Replayed(first) => {
                // SCOTCH's state must be what the reused call would have left.
                reset();
                let mut c = (*first).clone();
                let (mut elen, mut last) = (vec![0u8; c.pe.len()], vec![0u8; c.pe.len()]);
                compute(first.scalars, &mut c.arrays(&mut elen, &mut last));
                self.stats.computed += 2;
                compute(s, a)
            }
            RandomState::Fresh => {
                let inputs = Inputs::of(s, a);
                let key = inputs.key(&self.tag);
                if let Some(e) = self.lookup(&key, s) {
                    a.pe.copy_from_slice(&e.pe);
                    a.nv.copy_from_slice(&e.nv);
                    self.stats.reused += 1;
                    self.state = RandomState::Replayed(Box::new(inputs));
                    return e.ret;
                }
                let (elen, last) = (a.elen.to_vec(), a.last.to_vec());
                let ret = compute(s, a);
                self.stats.computed += 1;
                let untouched = *a.len == *inputs.len && *a.iw == *inputs.iw && *a.elen == *elen && *a.last == *last;
                if ret == 0 && untouched {
                    self.insert(key, s.width, Entry { ret, pe: a.pe.to_vec(), nv: a.nv.to_vec() });
                }
                ret
            }
        }
    }
}

static MEMO: Mutex<Option<Memo>> = Mutex::new(None);

fn with_memo<T>(f: impl FnOnce(&mut Memo) -> T) -> T {
    let mut g = MEMO.lock().unwrap_or_else(|e| e.into_inner());
    f(g.get_or_insert_with(|| Memo::new(scotch_tag())))
}

/// What identifies the SCOTCH in this process: its version, the file of its
/// `esmumps` and its thread setting.
fn scotch_tag() -> Vec<u8> {
    let mut tag = Vec::new();
    if let Some(p) = super::numenv::symbol(c"SCOTCH_version") {
        // SAFETY: `void SCOTCH_version(int *, int *, int *)` (SCOTCH 6 and 7).
        let f: extern "C" fn(*mut c_int, *mut c_int, *mut c_int) = unsafe { std::mem::transmute(p) };
        let (mut v, mut r, mut q) = (0, 0, 0);
        f(&mut v, &mut r, &mut q);
        tag.extend_from_slice(format!("scotch {v}.{r}.{q}\0").as_bytes());
    }
    if let Some(p) = next(Variant::Plain) {
        let mut info: libc::Dl_info = unsafe { std::mem::zeroed() };
        // SAFETY: dladdr only reads the loader's tables for a loaded address.
        if unsafe { libc::dladdr(p as *const libc::c_void, &mut info) } != 0 && !info.dli_fname.is_null() {
            // SAFETY: dli_fname is a NUL-terminated path owned by the loader.
            let file = unsafe { std::ffi::CStr::from_ptr(info.dli_fname) }.to_string_lossy().into_owned();
            let real = std::fs::canonicalize(&file).map(|p| p.display().to_string()).unwrap_or(file);
            tag.extend_from_slice(real.as_bytes());
            tag.push(0);
        }
    }
    let threads = std::env::var(super::solver::ORDERING_THREADS_ENV).unwrap_or_default();
    tag.extend_from_slice(format!("threads {threads}\0").as_bytes());
    tag
}

/// SCOTCH's definition of `variant` (after this binary's in the search order).
fn next(variant: Variant) -> Option<Esmumps> {
    // SAFETY: SCOTCH's esmumps and esmumpsv have the signature of `Esmumps`.
    super::numenv::next_symbol(variant.symbol())
        .map(|p| unsafe { std::mem::transmute::<*mut libc::c_void, Esmumps>(p) })
}

/// The width of SCOTCH's integers, if it is one this module reads (4 or 8 bytes).
fn scotch_width() -> Option<usize> {
    let p = super::numenv::symbol(c"SCOTCH_numSizeof")?;
    // SAFETY: `int SCOTCH_numSizeof(void)`.
    let f: extern "C" fn() -> c_int = unsafe { std::mem::transmute(p) };
    match f() {
        4 => Some(4),
        8 => Some(8),
        _ => None,
    }
}

/// Whether orderings may be reused in this process: not switched off, and SCOTCH on
/// one thread (on more its orderings depend on thread timing and are not a
/// function of the input; `solver::pin_ordering_threads`).
fn enabled() -> bool {
    std::env::var(SWITCH_ENV).map(|v| v != "off").unwrap_or(true)
        && std::env::var(super::solver::ORDERING_THREADS_ENV).as_deref() == Ok("1")
}

/// Keep this process's orderings as files in `store_root`'s [`STORE_FOLDER`] too,
/// and reuse those already there (the solve stage's worker processes call it).
pub fn keep_in(store_root: &std::path::Path) {
    with_memo(|m| m.dir = Some(store_root.join(STORE_FOLDER)));
}

/// How this process's orderings were served so far.
pub fn stats() -> OrderingStats {
    with_memo(|m| m.stats)
}

/// SCOTCH's random generator was just reset (called by
/// [`super::mumps::reset_ordering_random_state`]): the next ordering is that of a
/// fresh process and may be reused.
pub(crate) fn random_state_reset() {
    with_memo(|m| m.state = RandomState::Fresh);
}

/// The raw call: forward to SCOTCH, or serve it through the memo.
///
/// # Safety
/// The arguments are those MUMPS passes to SCOTCH's `esmumps` (the integers n,
/// iwlen, pfree; the arrays `pe`, `len`, `iw`, `nv`, `elen`, `last`): `iw` holds
/// iwlen integers, the others n.
unsafe fn hook(variant: Variant, [n, iwlen, pfree]: [isize; 3], [pe, len, iw, nv, elen, last]: [*mut u8; 6]) -> c_int {
    let Some(scotch) = next(variant) else {
        // Unreachable when MUMPS calls us (it links SCOTCH); say so rather than crash.
        eprintln!("midsole: {:?} called but SCOTCH's definition is not loaded", variant.symbol());
        return 1;
    };
    // SAFETY: the caller's arguments, passed on unchanged.
    let forward = || unsafe { scotch(n, iwlen, pe, pfree, len, iw, nv, elen, last) };
    let Some(width) = scotch_width().filter(|_| enabled()) else {
        with_memo(|m| m.stats.computed += 1);
        return forward();
    };
    let narrow = |v: isize| if width == 4 { i64::from(v as i32) } else { v as i64 };
    let (n_, iwlen_) = (narrow(n), narrow(iwlen));
    if n_ <= 0 || iwlen_ < 0 {
        with_memo(|m| m.stats.computed += 1);
        return forward();
    }
    let s = Scalars { variant, width, n: n_ as usize, iwlen: iwlen_ as usize, pfree: narrow(pfree) };
    // SAFETY: the caller's arrays, n (iwlen) integers of `width` bytes each.
    let mut a = unsafe {
        let view = |p: *mut u8, count: usize| std::slice::from_raw_parts_mut(p, count * width);
        Arrays {
            pe: view(pe, s.n),
            len: view(len, s.n),
            iw: view(iw, s.iwlen),
            nv: view(nv, s.n),
            elen: view(elen, s.n),
            last: view(last, s.n),
        }
    };
    let mut compute = |c: Scalars, x: &mut Arrays| {
        let raw = |v: i64| v as isize;
        // SAFETY: SCOTCH on arrays of the sizes it is told (the caller's or copies).
        unsafe {
            scotch(
                raw(c.n as i64),
                raw(c.iwlen as i64),
                x.pe.as_mut_ptr(),
                raw(c.pfree),
                x.len.as_mut_ptr(),
                x.iw.as_mut_ptr(),
                x.nv.as_mut_ptr(),
                x.elen.as_mut_ptr(),
                x.last.as_mut_ptr(),
            )
        }
    };
    let reset = || {
        super::mumps::reset_scotch_random_state();
    };
    with_memo(|m| m.serve(s, &mut a, &mut compute, &reset))
}

/// The exported definitions MUMPS's calls bind to, each passing its arguments to [`hook`].
macro_rules! scotch_entry_point {
    ($name:ident, $variant:expr, $what:literal) => {
        #[doc = concat!("MUMPS's call of SCOTCH's ", $what, ", served by [`hook`].")]
        ///
        /// # Safety
        /// As SCOTCH's own definition.
        #[unsafe(no_mangle)]
        #[allow(clippy::too_many_arguments)] // SCOTCH's signature
        pub unsafe extern "C" fn $name(
            n: isize,
            iwlen: isize,
            pe: *mut u8,
            pfree: isize,
            len: *mut u8,
            iw: *mut u8,
            nv: *mut u8,
            elen: *mut u8,
            last: *mut u8,
        ) -> c_int {
            // SAFETY: the caller's arguments.
            unsafe { hook($variant, [n, iwlen, pfree], [pe, len, iw, nv, elen, last]) }
        }
    };
}

scotch_entry_point!(esmumps, Variant::Plain, "ordering (`esmumps`)");
scotch_entry_point!(esmumpsv, Variant::Weighted, "weighted ordering (`esmumpsv`)");

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    const N: usize = 6;
    const IWLEN: usize = 10;

    /// A stand-in for SCOTCH: writes `pe` and `nv` from everything it reads and from
    /// its random state, which each call advances (as SCOTCH's generator).
    struct FakeScotch {
        state: Cell<u32>,
        calls: Cell<u32>,
        /// Also write into `elen`, which SCOTCH does not.
        writes_elen: bool,
    }

    impl FakeScotch {
        fn new() -> FakeScotch {
            FakeScotch { state: Cell::new(7), calls: Cell::new(0), writes_elen: false }
        }
        fn reset(&self) {
            self.state.set(7);
        }
        fn compute(&self, s: Scalars, a: &mut Arrays) -> c_int {
            self.calls.set(self.calls.get() + 1);
            let mut h = Sha256::new();
            h.update(self.state.get().to_le_bytes());
            h.update(s.pfree.to_le_bytes());
            for x in [&*a.pe, &*a.len, &*a.iw, &*a.nv] {
                h.update(x);
            }
            let d: [u8; 32] = h.finalize().into();
            for (i, b) in a.pe.iter_mut().chain(a.nv.iter_mut()).enumerate() {
                *b = d[i % 32] ^ (i as u8);
            }
            if self.writes_elen {
                a.elen[0] ^= 1;
            }
            self.state.set(self.state.get().wrapping_mul(31).wrapping_add(3));
            0
        }
    }

    #[derive(Clone, PartialEq, Debug)]
    struct Call {
        pe: Vec<u8>,
        len: Vec<u8>,
        iw: Vec<u8>,
        nv: Vec<u8>,
        elen: Vec<u8>,
        last: Vec<u8>,
    }

    fn call(seed: u8) -> Call {
        let fill = |k: usize, off: u8| (0..k * 4).map(|i| (i as u8).wrapping_mul(seed).wrapping_add(off)).collect();
        Call { pe: fill(N, 1), len: fill(N, 2), iw: fill(IWLEN, 3), nv: fill(N, 4), elen: fill(N, 5), last: fill(N, 6) }
    }

    const S: Scalars = Scalars { variant: Variant::Plain, width: 4, n: N, iwlen: IWLEN, pfree: 9 };

    fn serve(m: &mut Memo, f: &FakeScotch, c: &mut Call) -> c_int {
        let mut a = Arrays {
            pe: &mut c.pe,
            len: &mut c.len,
            iw: &mut c.iw,
            nv: &mut c.nv,
            elen: &mut c.elen,
            last: &mut c.last,
        };
        m.serve(S, &mut a, &mut |s, x| f.compute(s, x), &|| f.reset())
    }

    /// What SCOTCH itself gives for `calls` made in order after one reset.
    fn reference(calls: &[Call]) -> Vec<Call> {
        let f = FakeScotch::new();
        let mut m = Memo::new(vec![]);
        calls
            .iter()
            .map(|c| {
                let mut c = c.clone();
                serve(&mut m, &f, &mut c);
                c
            })
            .collect()
    }

    #[test]
    fn a_call_after_a_reset_is_computed_once_and_then_reused() {
        let f = FakeScotch::new();
        let mut m = Memo::new(b"tag".to_vec());
        let want = reference(&[call(3)]);
        for round in 0..3 {
            f.reset();
            m.state = RandomState::Fresh;
            let mut c = call(3);
            assert_eq!(serve(&mut m, &f, &mut c), 0);
            assert_eq!(c, want[0], "round {round}");
        }
        assert_eq!(f.calls.get(), 1);
        assert_eq!(m.stats, OrderingStats { computed: 1, reused: 2, rejected: 0 });
        // Other arrays are another graph.
        f.reset();
        m.state = RandomState::Fresh;
        serve(&mut m, &f, &mut call(4));
        assert_eq!(f.calls.get(), 2);
    }

    #[test]
    fn an_ordering_after_a_reused_one_sees_the_random_state_scotch_would_have() {
        let want = reference(&[call(3), call(5)]);
        let f = FakeScotch::new();
        let mut m = Memo::new(vec![]);
        m.state = RandomState::Fresh;
        serve(&mut m, &f, &mut call(3)); // computed and kept
        f.reset();
        m.state = RandomState::Fresh;
        let (mut first, mut second) = (call(3), call(5));
        serve(&mut m, &f, &mut first); // reused: SCOTCH's state not advanced
        serve(&mut m, &f, &mut second); // must be computed as after the first
        assert_eq!(vec![first, second], want);
        // Without the catch-up the second call would see the fresh state.
        assert_ne!(reference(&[call(5)])[0], want[1]);
    }

    #[test]
    fn only_a_call_straight_after_a_reset_is_reused() {
        let f = FakeScotch::new();
        let mut m = Memo::new(vec![]);
        for _ in 0..2 {
            serve(&mut m, &f, &mut call(3)); // state unknown: SCOTCH each time
        }
        assert_eq!((f.calls.get(), m.entries.len()), (2, 0));
    }

    #[test]
    fn a_call_that_writes_other_arrays_is_not_kept() {
        let f = FakeScotch { writes_elen: true, ..FakeScotch::new() };
        let mut m = Memo::new(vec![]);
        m.state = RandomState::Fresh;
        serve(&mut m, &f, &mut call(3));
        assert!(m.entries.is_empty());
    }

    #[test]
    fn files_are_reused_across_processes_and_a_damaged_one_is_written_again() {
        let dir = tempfile::tempdir().unwrap();
        let want = reference(&[call(3)]);
        let f = FakeScotch::new();
        let fresh_process = || {
            let mut m = Memo::new(b"tag".to_vec());
            m.dir = Some(dir.path().to_path_buf());
            m.state = RandomState::Fresh;
            m
        };
        serve(&mut fresh_process(), &f, &mut call(3));
        let files: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().path()).collect();
        assert_eq!(files.len(), 1, "one file, no temporaries: {files:?}");
        let file = &files[0];

        let mut m = fresh_process();
        let mut c = call(3);
        serve(&mut m, &f, &mut c);
        assert_eq!((c, f.calls.get(), m.stats.reused), (want[0].clone(), 1, 1));

        // One flipped bit, then a truncation: each is rejected, SCOTCH computes, and
        // the file is whole again.
        let good = std::fs::read(file).unwrap();
        let mut flipped = good.clone();
        flipped[100] ^= 4;
        for damaged in [flipped, good[..good.len() - 1].to_vec()] {
            std::fs::write(file, damaged).unwrap();
            let mut m = fresh_process();
            let mut c = call(3);
            f.reset();
            serve(&mut m, &f, &mut c);
            assert_eq!(c, want[0]);
            assert_eq!((m.stats.rejected, m.stats.computed), (1, 1));
            assert_eq!(std::fs::read(file).unwrap(), good);
        }
    }

    #[test]
    fn a_file_holds_its_key_and_sizes() {
        let e = Entry { ret: 0, pe: vec![1, 2, 3, 4, 5, 6, 7, 8], nv: vec![9; 8] };
        let key = [7u8; 32];
        let bytes = e.to_file(&key, 4);
        assert_eq!(Entry::from_file(&bytes, &key, 4, 2), Some(e));
        assert_eq!(Entry::from_file(&bytes, &[8u8; 32], 4, 2), None, "another key");
        assert_eq!(Entry::from_file(&bytes, &key, 8, 1), None, "another width");
        assert_eq!(Entry::from_file(&bytes, &key, 4, 3), None, "another n");
    }

    #[test]
    fn the_key_covers_every_input() {
        let Call { pe, len, iw, nv, .. } = call(3);
        let base = Inputs { scalars: S, pe, len, iw, nv };
        let k = base.key(b"t");
        assert_ne!(k, base.key(b"u"), "the SCOTCH");
        let mut other = Vec::new();
        for i in 0..4 {
            let mut x = base.clone();
            [&mut x.pe, &mut x.len, &mut x.iw, &mut x.nv][i][0] ^= 1;
            other.push(x);
        }
        for (s, x) in
            [Scalars { pfree: 10, ..S }, Scalars { variant: Variant::Weighted, ..S }, Scalars { width: 8, ..S }]
                .into_iter()
                .zip(std::iter::repeat(base.clone()))
        {
            other.push(Inputs { scalars: s, ..x });
        }
        for x in other {
            assert_ne!(x.key(b"t"), k);
        }
    }
}
