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
}
