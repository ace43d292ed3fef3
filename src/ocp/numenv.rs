//! The numerical environment of a solve: which BLAS/LAPACK, MUMPS and IPOPT
//! libraries this process has loaded, and their thread count.
//!
//! Solutions depend on it: Debian's threaded OpenBLAS (libopenblas0-pthread)
//! takes priority over the serial one once both are installed, and on more than
//! one thread its reductions round differently (issue 17: 238 of 240 solves of the
//! default study changed). Worker processes therefore run the BLAS on one thread
//! ([`crate::pipeline::workers::SINGLE_THREAD_ENV`] in their environment, and
//! [`limit_blas_threads`] for the library already loaded in this process), and
//! every solve item records [`NumericalEnvironment::current`] in its manifest.
//! The record is not part of any key: it says how an item was made, and the solve
//! stage warns when one table would mix items made in different environments.

use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::ffi::{CStr, c_char, c_int};

/// A shared library mapped into this process.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct LoadedLibrary {
    /// The file's real path (symbolic links such as Debian's alternatives resolved).
    pub path: String,
    /// Version read from the file name (`libipopt.so.1.9.9` → `1.9.9`,
    /// `libopenblasp-r0.3.21.so` → `r0.3.21`), when it carries one.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub version: Option<String>,
}

/// The numerical libraries of this process and how the BLAS is threaded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NumericalEnvironment {
    /// BLAS, LAPACK, MUMPS (and its orderings), IPOPT and threading runtimes, sorted by path.
    pub libraries: Vec<LoadedLibrary>,
    /// `openblas_get_config()` when OpenBLAS is loaded (version, core, build options).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub openblas: Option<String>,
    /// Threads the BLAS uses (`openblas_get_num_threads()`), when it says.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub blas_threads: Option<i32>,
    /// BLAS routines whose one-right-hand-side calls [`super::blas`] serves with
    /// OpenBLAS's bits, and `dgemm panels` when it serves the factorization's
    /// products with N ≥ 2 too (`"dgemm, dgemm panels, dtrsm"`); absent when
    /// OpenBLAS serves them all.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub one_rhs_blas: Option<String>,
}

/// File-name fragments of the libraries that change a solve's arithmetic.
const NUMERICAL: [&str; 10] =
    ["blas", "lapack", "mumps", "ipopt", "scotch", "metis", "mkl", "blis", "gomp", "gfortran"];

/// Version in a library file name: after `.so.`, else between the last `-` and `.so`.
fn version_of(file: &str) -> Option<String> {
    if let Some((_, v)) = file.split_once(".so.") {
        return Some(v.to_string());
    }
    let stem = file.strip_suffix(".so")?;
    let (_, v) = stem.rsplit_once('-')?;
    v.chars().any(|c| c.is_ascii_digit()).then(|| v.to_string())
}

/// The numerical libraries among the file paths of a `/proc/<pid>/maps` text.
pub fn numerical_libraries(maps: &str) -> Vec<LoadedLibrary> {
    let mut paths = BTreeSet::new();
    for line in maps.lines() {
        // address perms offset dev inode path (the path may be absent)
        let Some(path) = line.split_whitespace().nth(5) else { continue };
        let file = path.rsplit('/').next().unwrap_or(path);
        if path.starts_with('/') && file.contains(".so") && NUMERICAL.iter().any(|n| file.contains(n)) {
            paths.insert(path.to_string());
        }
    }
    paths
        .into_iter()
        .map(|path| {
            let file = path.rsplit('/').next().unwrap_or(&path).to_string();
            LoadedLibrary { version: version_of(&file), path }
        })
        .collect()
}

/// The address of a symbol loaded anywhere in this process, if any.
pub(crate) fn symbol(name: &CStr) -> Option<*mut libc::c_void> {
    // SAFETY: dlsym with RTLD_DEFAULT only searches the loaded objects.
    let p = unsafe { libc::dlsym(libc::RTLD_DEFAULT, name.as_ptr()) };
    (!p.is_null()).then_some(p)
}

/// The definition of `name` after the `midsole` binary's own in the dynamic linker's
/// search order: the library's, for the routines the binary serves in place of
/// MUMPS's BLAS and SCOTCH ([`super::blas`], [`super::ordering`]).
pub(crate) fn next_symbol(name: &CStr) -> Option<*mut libc::c_void> {
    // SAFETY: dlsym only searches the loaded objects; RTLD_NEXT skips the object
    // holding this code (all of midsole's), so this never finds our own definitions.
    let p = unsafe { libc::dlsym(libc::RTLD_NEXT, name.as_ptr()) };
    (!p.is_null()).then_some(p)
}

impl NumericalEnvironment {
    /// This process's environment (from `/proc/self/maps` and OpenBLAS's own report).
    pub fn current() -> NumericalEnvironment {
        let maps = std::fs::read_to_string("/proc/self/maps").unwrap_or_default();
        let openblas = openblas_config();
        let blas_threads = symbol(c"openblas_get_num_threads").map(|p| {
            // SAFETY: OpenBLAS's `int openblas_get_num_threads(void)`.
            let f: extern "C" fn() -> c_int = unsafe { std::mem::transmute(p) };
            f()
        });
        #[cfg(target_arch = "x86_64")]
        let served = super::blas::served_here();
        #[cfg(not(target_arch = "x86_64"))]
        let served: Vec<&str> = Vec::new();
        let one_rhs_blas = (!served.is_empty()).then(|| served.join(", "));
        NumericalEnvironment { libraries: numerical_libraries(&maps), openblas, blas_threads, one_rhs_blas }
    }

    /// One line naming the libraries (for warnings).
    pub fn summary(&self) -> String {
        let mut parts: Vec<String> = self.libraries.iter().map(|l| l.path.clone()).collect();
        if let Some(t) = self.blas_threads {
            parts.push(format!("{t} BLAS thread(s)"));
        }
        if let Some(r) = &self.one_rhs_blas {
            parts.push(format!("one-right-hand-side {r} by midsole"));
        }
        parts.join(", ")
    }
}

/// Run the BLAS already loaded in this process on one thread, whatever its
/// environment said when it was loaded (OpenBLAS, MKL, BLIS, OpenMP runtimes;
/// each only if present). Worker processes also get the thread variables in
/// their environment; this covers solves in a process started otherwise (tests,
/// library use). Cheap and idempotent.
pub fn limit_blas_threads() {
    for name in [c"openblas_set_num_threads", c"goto_set_num_threads", c"bli_thread_set_num_threads"] {
        if let Some(p) = symbol(name) {
            // SAFETY: these all take one int (`void f(int)`; BLIS's takes dim_t, i64 on
            // x86-64 Linux, for which passing 1 in the first register is the same call).
            let f: extern "C" fn(c_int) = unsafe { std::mem::transmute(p) };
            f(1);
        }
    }
    for name in [c"MKL_Set_Num_Threads", c"omp_set_num_threads"] {
        if let Some(p) = symbol(name) {
            // SAFETY: `void MKL_Set_Num_Threads(int)`, `void omp_set_num_threads(int)`.
            let f: extern "C" fn(c_int) = unsafe { std::mem::transmute(p) };
            f(1);
        }
    }
}

/// Variable that selects the kernels of a DYNAMIC_ARCH OpenBLAS (Debian's), read once
/// when the library is loaded.
pub const BLAS_CORE_ENV: &str = "OPENBLAS_CORETYPE";

/// The OpenBLAS kernels every process of a run uses: those for Haswell (AVX2 and FMA),
/// which every x86-64 machine of this project's kind runs.
///
/// Why: a DYNAMIC_ARCH OpenBLAS picks its kernels from the CPU it finds, and the
/// kernels block and vectorise MUMPS's dense updates differently, so the same binary
/// and inputs gave other bits on another CPU (measured in session 13: on an AMD EPYC
/// with AVX-512, OpenBLAS chose its Cooperlake kernels and the quick study's J moved
/// in the 14th digit; over the default study such differences carried single chains
/// into neighbouring minima and the W = 1 mean ΔE_met moved from −0.935 % to
/// −1.04 %). With one kernel for all, the bits depend on the inputs and the code only.
pub const BLAS_CORE: &str = "Haswell";

/// Bytes of freed memory at the top of the heap that glibc's malloc keeps before
/// returning any to the system: more than a solve process ever holds.
pub const MALLOC_TRIM_THRESHOLD: c_int = 1 << 30;

/// Keep freed memory in the process for the next allocation, instead of returning
/// it to the system (glibc's `mallopt`: no `mmap` for large blocks, a trim threshold
/// of [`MALLOC_TRIM_THRESHOLD`], and one arena, because the heaps of further arenas
/// are mappings of at most 64 MB that a large block does not fit, so it would be
/// mapped afresh on any thread but the first). Returns whether glibc took the settings.
///
/// MUMPS allocates its factorization workspace anew for every factorization (92 MB
/// for the N = 100 primal-dual matrix: IPOPT's `mumps_mem_percent` of 1000 makes it
/// 11 times MUMPS's estimate), above glibc's largest mmap threshold (32 MB), so each
/// one was a fresh mapping whose pages the kernel faulted in and zeroed again,
/// only to be unmapped when MUMPS freed it. Measured on one warm W = 100 step of
/// S001-M01 SOFT (README, session 14): 449,899 minor page faults and 1.51 s of system
/// time in 12.3 s become 12,256 and 0.14 s in 10.7 s, the item files byte-identical.
/// Where memory comes from does not change any arithmetic. Call first thing in
/// `main`, before any thread exists (mallopt is not meant to race allocations).
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only sets allocator parameters; called before any other thread.
        unsafe {
            libc::mallopt(libc::M_ARENA_MAX, 1) == 1
                && libc::mallopt(libc::M_MMAP_MAX, 0) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, MALLOC_TRIM_THRESHOLD) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

/// Whether this CPU runs the [`BLAS_CORE`] kernels.
pub fn cpu_runs_blas_core() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// OpenBLAS's `openblas_get_config()`, if OpenBLAS is loaded.
fn openblas_config() -> Option<String> {
    symbol(c"openblas_get_config").map(|p| {
        // SAFETY: OpenBLAS's `char* openblas_get_config(void)` returns a static string.
        let f: extern "C" fn() -> *const c_char = unsafe { std::mem::transmute(p) };
        let s = f();
        // SAFETY: a NUL-terminated static string (checked non-null).
        if s.is_null() { String::new() } else { unsafe { CStr::from_ptr(s) }.to_string_lossy().trim().to_string() }
    })
}

/// Variable naming the folder of the MUMPS libraries built for this CPU by
/// `scripts/build-mumps.sh` (default [`TUNED_MUMPS_DIR`]); `system` keeps the
/// installed ones.
pub const TUNED_MUMPS_ENV: &str = "MIDSOLE_MUMPS_LIB";

/// Where `scripts/build-mumps.sh` installs Debian's sequential MUMPS compiled for
/// x86-64-v3 (the same source, patches and configuration as the installed package;
/// -O3, AVX2, floating-point contraction off). Its factors are bit-identical to the
/// installed library's (tests/hardening.rs), and its factorizations about 9 % faster
/// (README, session 15: the N = 100 primal-dual matrix 23.1–23.5 → 21.1–21.5 ms).
pub const TUNED_MUMPS_DIR: &str = "/var/cache/midsole/mumps-x86-64-v3/lib";

/// The MUMPS library every solve process loads from the tuned folder.
const TUNED_MUMPS_LIB: &str = "libdmumps_seq-5.5.so";

/// Whether this CPU runs code compiled for x86-64-v3 (GCC's `-march=x86-64-v3`
/// may use every one of these), as the tuned MUMPS is.
pub fn cpu_runs_x86_64_v3() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        has!("avx2") && has!("fma") && has!("bmi1") && has!("bmi2") && has!("lzcnt") && has!("movbe") && has!("f16c")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The folder of the tuned MUMPS to load, if it is there and this CPU runs it
/// ([`TUNED_MUMPS_ENV`], [`TUNED_MUMPS_DIR`]).
pub fn tuned_mumps_dir() -> Option<std::path::PathBuf> {
    let dir = match std::env::var_os(TUNED_MUMPS_ENV) {
        Some(v) if v == "system" || v.is_empty() => return None,
        Some(v) => std::path::PathBuf::from(v),
        None => std::path::PathBuf::from(TUNED_MUMPS_DIR),
    };
    (cpu_runs_x86_64_v3() && dir.join(TUNED_MUMPS_LIB).is_file()).then_some(dir)
}

/// `LD_LIBRARY_PATH` with `dir` first, unless it is first already. Empty entries
/// are dropped: the loader reads one as the current directory.
fn library_path_with(dir: &std::path::Path, current: Option<&std::ffi::OsStr>) -> Option<std::ffi::OsString> {
    let mut parts: Vec<std::path::PathBuf> =
        current.map(|c| std::env::split_paths(c).filter(|p| !p.as_os_str().is_empty()).collect()).unwrap_or_default();
    if parts.first().map(|p| p.as_path()) == Some(dir) {
        return None;
    }
    parts.insert(0, dir.to_path_buf());
    std::env::join_paths(parts).ok()
}

/// Pin the numerical libraries of this process and every process it starts: the
/// [`BLAS_CORE`] kernels, unless [`BLAS_CORE_ENV`] is already set (the caller's
/// choice wins) or the CPU cannot run them, and the tuned MUMPS when
/// [`tuned_mumps_dir`] names one. Both are chosen when the libraries are loaded,
/// before `main`; if either differs, this re-executes the binary once with the
/// variables set (the same arguments, standard streams and process id). Every solve
/// item records the libraries and kernels in its manifest. Call first thing in
/// `main`, before any thread exists.
pub fn pin_numerical_libraries() {
    let mut reexec = false;
    if std::env::var_os(BLAS_CORE_ENV).is_none()
        && cpu_runs_blas_core()
        && let Some(config) = openblas_config()
    {
        // SAFETY: called in main before any other thread runs.
        unsafe { std::env::set_var(BLAS_CORE_ENV, BLAS_CORE) };
        reexec |= !config.split_whitespace().any(|w| w == BLAS_CORE);
    }
    if let Some(dir) = tuned_mumps_dir() {
        // Only when the path does not lead there yet: never a second re-execution.
        if let Some(path) = library_path_with(&dir, std::env::var_os("LD_LIBRARY_PATH").as_deref()) {
            // SAFETY: as above.
            unsafe { std::env::set_var("LD_LIBRARY_PATH", path) };
            let maps = std::fs::read_to_string("/proc/self/maps").unwrap_or_default();
            reexec |= !numerical_libraries(&maps).iter().any(|l| std::path::Path::new(&l.path).starts_with(&dir));
        }
    }
    if !reexec {
        return;
    }
    use std::os::unix::process::CommandExt;
    let mut args = std::env::args_os();
    let arg0 = args.next();
    // `exec` returns only on failure.
    let err = match std::env::current_exe() {
        Ok(exe) => {
            let mut cmd = std::process::Command::new(exe);
            if let Some(a) = arg0 {
                cmd.arg0(a);
            }
            cmd.args(args).exec()
        }
        Err(e) => e,
    };
    eprintln!("warning: could not re-execute with the pinned numerical libraries ({err})");
}

/// Put the single-thread variables into this process's environment so that
/// every process it starts inherits them. Call at the start of the binary,
/// before any thread exists (as for SCOTCH, [`super::solver::pin_ordering_threads`]).
pub fn pin_blas_threads_for_children() {
    for v in crate::pipeline::workers::SINGLE_THREAD_ENV {
        // SAFETY: called in main before any other thread runs.
        unsafe { std::env::set_var(v, "1") };
    }
    limit_blas_threads();
}

/// The numerical environment of every process that solves, in this order: the
/// libraries ([`pin_numerical_libraries`]: one set of BLAS kernels whatever the CPU,
/// and the MUMPS built for it if there is one; may re-execute the binary), freed
/// memory kept ([`keep_freed_memory`]: MUMPS's workspace, allocated anew for every
/// factorization, reused instead of faulted in again), SCOTCH on one thread
/// ([`super::solver::pin_ordering_threads`]) and the BLAS on one thread
/// ([`pin_blas_threads_for_children`]). The `midsole` binary and the solve
/// benchmarks call it first thing in `main`, before any thread exists, so that a
/// benchmark measures the solves the pipeline makes (README, session 23: without
/// it, `benches/solve.rs` had measured Debian's MUMPS, OpenBLAS's own one-column
/// products and unpinned kernels).
pub fn pin_solver_process() {
    pin_numerical_libraries();
    keep_freed_memory();
    super::solver::pin_ordering_threads();
    pin_blas_threads_for_children();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn libraries_and_versions_are_read_from_a_maps_listing() {
        let maps = "\
7f00-7f01 r-xp 00000000 08:01 1 /usr/lib/x86_64-linux-gnu/openblas-pthread/libopenblasp-r0.3.21.so
7f01-7f02 r--p 00001000 08:01 1 /usr/lib/x86_64-linux-gnu/openblas-pthread/libopenblasp-r0.3.21.so
7f02-7f03 r-xp 00000000 08:01 2 /usr/lib/libipopt.so.1.9.9
7f03-7f04 r-xp 00000000 08:01 3 /usr/lib/x86_64-linux-gnu/libdmumps_seq-5.5.so
7f04-7f05 r-xp 00000000 08:01 4 /usr/lib/x86_64-linux-gnu/libc.so.6
7f05-7f06 rw-p 00000000 00:00 0
7f06-7f07 r-xp 00000000 08:01 5 /usr/lib/x86_64-linux-gnu/liblapack.so.3
";
        let libs = numerical_libraries(maps);
        let got: Vec<(&str, Option<&str>)> = libs.iter().map(|l| (l.path.as_str(), l.version.as_deref())).collect();
        assert_eq!(
            got,
            [
                ("/usr/lib/libipopt.so.1.9.9", Some("1.9.9")),
                ("/usr/lib/x86_64-linux-gnu/libdmumps_seq-5.5.so", Some("5.5")),
                ("/usr/lib/x86_64-linux-gnu/liblapack.so.3", Some("3")),
                ("/usr/lib/x86_64-linux-gnu/openblas-pthread/libopenblasp-r0.3.21.so", Some("r0.3.21")),
            ]
        );
    }

    #[test]
    fn the_tuned_mumps_goes_first_on_the_library_path_once() {
        use std::ffi::OsStr;
        use std::path::Path;
        let d = Path::new("/opt/mumps/lib");
        assert_eq!(library_path_with(d, None).unwrap(), OsStr::new("/opt/mumps/lib"));
        assert_eq!(library_path_with(d, Some(OsStr::new("/x:/y"))).unwrap(), OsStr::new("/opt/mumps/lib:/x:/y"));
        // an empty variable or empty entries would add the current directory
        assert_eq!(library_path_with(d, Some(OsStr::new(""))).unwrap(), OsStr::new("/opt/mumps/lib"));
        assert_eq!(library_path_with(d, Some(OsStr::new("/x::/y"))).unwrap(), OsStr::new("/opt/mumps/lib:/x:/y"));
        // already first: nothing to change, so no second re-execution
        assert!(library_path_with(d, Some(OsStr::new("/opt/mumps/lib:/x"))).is_none());
        // elsewhere on the path it is moved in front (the loader takes the first match)
        assert_eq!(
            library_path_with(d, Some(OsStr::new("/x:/opt/mumps/lib"))).unwrap(),
            OsStr::new("/opt/mumps/lib:/x:/opt/mumps/lib")
        );
    }

    #[test]
    fn a_loaded_openblas_is_limited_to_one_thread() {
        // (The worker processes' records, with IPOPT and MUMPS, are checked in
        // tests/hardening.rs; this test binary may not load them at all.)
        limit_blas_threads();
        let env = NumericalEnvironment::current();
        if let Some(t) = env.blas_threads {
            assert_eq!(t, 1, "{env:?}");
        }
        assert!(env.libraries.iter().all(|l| NUMERICAL.iter().any(|n| l.path.contains(n))), "{env:?}");
    }
}
