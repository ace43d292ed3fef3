//! `ocp::numenv::keep_freed_memory` (README, session 14): a large block freed and
//! allocated again is reused, not mapped and faulted in afresh, as MUMPS's
//! factorization workspace is for every factorization. A test binary of its own
//! without the test harness (`harness = false` in Cargo.toml): the check runs on the
//! main thread, as the solve of a worker process does, and the allocator setting
//! reaches no other test.

use midsole::ocp::numenv::keep_freed_memory;

/// Minor page faults of this process so far.
fn minor_faults() -> i64 {
    // SAFETY: getrusage fills the struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    assert_eq!(unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) }, 0);
    u.ru_minflt
}

/// The size of MUMPS's workspace at N = 100 (IPOPT's `mumps_mem_percent` 1000), as
/// `strace` showed it mapped for every factorization of a warm W = 100 step.
const BYTES: usize = 96_653_312;
/// Bytes per page, in which the kernel faults memory in.
const PAGE: usize = 4096;

/// Faults of allocating a block of MUMPS's size (92 MB), writing every page and freeing it.
fn faults_of_one_workspace() -> i64 {
    let before = minor_faults();
    let layout = std::alloc::Layout::from_size_align(BYTES, 8).expect("layout");
    // SAFETY: a non-zero size; every page is written through the pointer within the
    // block, and the block is freed with the layout it was allocated with.
    unsafe {
        let p = std::alloc::alloc(layout);
        assert!(!p.is_null(), "out of memory");
        for k in (0..BYTES).step_by(PAGE) {
            p.add(k).write_volatile(1);
        }
        std::alloc::dealloc(p, layout);
    }
    minor_faults() - before
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn main() {
    let pages = (BYTES / PAGE) as i64;
    // glibc's default: a fresh mapping each time, every page faulted in
    let fresh = faults_of_one_workspace();
    assert!(fresh > pages / 2, "expected the default allocator to fault the block in: {fresh} faults");
    assert!(keep_freed_memory(), "glibc refused the settings");
    let first = faults_of_one_workspace();
    let again = faults_of_one_workspace();
    eprintln!("minor faults per 92 MB workspace: default {fresh}, kept: first {first}, then {again}");
    assert!(again < pages / 100, "the second workspace faulted {again} pages (of {pages})");
    println!("test a_freed_workspace_is_reused_without_page_faults ... ok");
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn main() {}
