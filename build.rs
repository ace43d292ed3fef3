//! Compiles the C interface to sequential MUMPS (`csrc/mumps_kkt.c`, used by
//! `ocp::mumps` for the KKT solves of the sensitivities) and links Debian's
//! libdmumps_seq, the MUMPS that IPOPT uses (package libmumps-seq-dev,
//! `scripts/setup.sh`).

fn main() {
    println!("cargo:rerun-if-changed=csrc/mumps_kkt.c");
    cc::Build::new()
        .file("csrc/mumps_kkt.c")
        // the sequential MUMPS's stand-in mpi.h
        .include("/usr/include/mumps_seq")
        .warnings(true)
        .compile("mumps_kkt");
    println!("cargo:rustc-link-lib=dylib=dmumps_seq");
    // The crate defines `dmumps_c` itself (ocp::mumps_calls, which passes every call
    // on to MUMPS's): without this the linker would find no call left for the library
    // and drop it from executables that do not load IPOPT (the unit tests).
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        println!("cargo:rustc-link-arg=-Wl,--push-state,--no-as-needed,-ldmumps_seq,--pop-state");
    }
    // The binary's own `dgemm_` and `dtrsm_` (ocp::blas) go into its dynamic symbol
    // table, so that MUMPS's calls bind to them before OpenBLAS's.
    let arch = std::env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    let linux = std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux");
    let blas = ["dgemm_", "dtrsm_"].into_iter().filter(|_| arch == "x86_64");
    // Likewise its `esmumps` and `esmumpsv` (ocp::ordering), which take SCOTCH's
    // integers as full registers: Linux on x86-64 and AArch64 only.
    let scotch = ["esmumps", "esmumpsv"].into_iter().filter(|_| linux && matches!(arch.as_str(), "x86_64" | "aarch64"));
    // And its `dmumps_c` (ocp::mumps_calls), which counts MUMPS's phases per solve.
    let mumps = ["dmumps_c"].into_iter().filter(|_| linux);
    for symbol in blas.chain(scotch).chain(mumps) {
        println!("cargo:rustc-link-arg-bins=-Wl,--export-dynamic-symbol={symbol}");
        // The solve benchmarks too, so that they measure the pipeline's solves.
        println!("cargo:rustc-link-arg-benches=-Wl,--export-dynamic-symbol={symbol}");
    }
    // And its IPOPT `PDPerturbationHandler::ConsiderNewSystem` (ocp::hessian_shift), a
    // choice of the solves that ask for it, not of the numerical environment: the tests
    // solve with it too, for a solve that asks for it fails without it.
    if linux {
        let symbol = "_ZN5Ipopt21PDPerturbationHandler17ConsiderNewSystemERdS1_S1_S1_";
        for kind in ["bins", "benches", "tests"] {
            println!("cargo:rustc-link-arg-{kind}=-Wl,--export-dynamic-symbol={symbol}");
        }
    }
}
