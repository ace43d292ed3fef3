//! MUMPS's one-right-hand-side BLAS calls (`ocp::blas`): this module's products
//! and unit-triangle solves against OpenBLAS's, on shapes of the N = 100 solve
//! (panel products of 32–256 rows and 16–160 terms; triangles of 15–62 rows),
//! and the factorization's products with N ≥ 2 columns.
//! Runs with the kernels every midsole process pins (it re-executes itself with
//! them, as the binary does).

use criterion::{Criterion, criterion_group};
use midsole::ocp::blas::{Implementation, panel_product, product, unit_triangle_solve};
use std::hint::black_box;

fn values(n: usize, seed: usize) -> Vec<f64> {
    (0..n).map(|i| (((i + seed) as f64) * 0.618).sin()).collect()
}

fn bench(c: &mut Criterion) {
    for (transposed, m, k) in [(false, 128, 64), (true, 128, 64), (false, 32, 128), (true, 256, 128)] {
        let lda = if transposed { k } else { m } + 3;
        let a = values(lda * if transposed { m } else { k }, 1);
        let b = values(k, 2);
        let mut out = values(m, 3);
        for (name, imp) in [("here", Implementation::Here), ("openblas", Implementation::OpenBlas)] {
            let t = if transposed { "T" } else { "N" };
            c.bench_function(&format!("dgemm {t} m {m} k {k} n 1, {name}"), |bch| {
                bch.iter(|| product(imp, transposed, m, k, lda, -1.0, 1.0, black_box(&a), &b, &mut out))
            });
        }
    }
    // The factorization's Schur-complement updates (the most frequent K: 16 and 64).
    if std::arch::is_x86_feature_detected!("avx512f") {
        for (m, n, k) in [(128, 128, 16), (128, 128, 64), (40, 96, 16), (100, 21, 32)] {
            let (lda, ldb, ldc) = (m + 40, k + 40, m + 40);
            let a = values(lda * k, 6);
            let b = values(ldb * n, 7);
            let mut out = values(ldc * n, 8);
            for (name, imp) in [("here", Implementation::Here), ("openblas", Implementation::OpenBlas)] {
                c.bench_function(&format!("dgemm N m {m} k {k} n {n}, {name}"), |bch| {
                    bch.iter(|| panel_product(imp, (m, n, k), -1.0, (black_box(&a), lda), (&b, ldb), (&mut out, ldc)))
                });
            }
        }
    }
    for (transposed, m) in [(true, 15), (false, 15), (true, 62), (false, 62)] {
        let lda = m + 3;
        let a: Vec<f64> = values(lda * m, 4).iter().map(|v| 0.1 * v).collect();
        let x0 = values(m, 5);
        for (name, imp) in [("here", Implementation::Here), ("openblas", Implementation::OpenBlas)] {
            let t = if transposed { "T" } else { "N" };
            c.bench_function(&format!("dtrsm L U {t} U m {m} n 1, {name}"), |bch| {
                bch.iter(|| {
                    let mut x = x0.clone();
                    unit_triangle_solve(imp, transposed, m, lda, black_box(&a), &mut x);
                    x
                })
            });
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}
fn main() {
    // OpenBLAS picks its kernels when it is loaded: the same ones as a solve.
    midsole::ocp::numenv::pin_numerical_libraries();
    benches();
    Criterion::default().configure_from_args().final_summary();
}
