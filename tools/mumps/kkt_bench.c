/*
 * kkt_bench: factor and solve one primal-dual matrix dumped by mumps_trace.so
 * with MUMPS options of choice, as IPOPT 3.11 calls MUMPS (symmetric indefinite,
 * ICNTL(13) = 1, ICNTL(14) = 1000), to compare orderings, scalings, pivot
 * tolerances and blocked right-hand sides outside a solve (issue 15).
 *
 *   kkt_bench MATRIX [ordering icntl12 icntl6 icntl8 pivtol nrhs]
 *
 * Defaults are IPOPT's: ordering 7 (automatic; SCOTCH here), ICNTL(12) 0,
 * ICNTL(6) 7, ICNTL(8) 77, pivtol 1e-6, and 12 right-hand sides for the blocked
 * solve (the 2m back-solves of L-BFGS with history m = 6). Prints the analysis
 * time, the median of 7 factorizations, the median of 21 single-RHS solves and of
 * 7 blocked solves, and MUMPS's statistics. SCOTCH runs on one thread
 * (SCOTCH_PTHREAD_NUMBER=1 unless set), as in every midsole solve.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <dmumps_c.h>

static double seconds(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int by_value(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double median(double *v, int n) {
    qsort(v, (size_t)n, sizeof *v, by_value);
    return v[n / 2];
}

static void fail(const char *what, const DMUMPS_STRUC_C *m) {
    fprintf(stderr, "kkt_bench: %s failed: INFOG(1) = %d, INFOG(2) = %d\n", what, m->infog[0], m->infog[1]);
    exit(1);
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: kkt_bench MATRIX [ordering icntl12 icntl6 icntl8 pivtol nrhs]\n");
        return 2;
    }
    setenv("SCOTCH_PTHREAD_NUMBER", "1", 0);
    FILE *f = fopen(argv[1], "rb");
    if (!f) {
        perror(argv[1]);
        return 1;
    }
    int n;
    long long nnz;
    if (fread(&n, sizeof n, 1, f) != 1 || fread(&nnz, sizeof nnz, 1, f) != 1 || n <= 0 || nnz <= 0) {
        fprintf(stderr, "kkt_bench: %s: not a mumps_trace dump\n", argv[1]);
        return 1;
    }
    int *irn = malloc(sizeof(int) * (size_t)nnz), *jcn = malloc(sizeof(int) * (size_t)nnz);
    double *a = malloc(sizeof(double) * (size_t)nnz);
    if (fread(irn, sizeof(int), (size_t)nnz, f) != (size_t)nnz || fread(jcn, sizeof(int), (size_t)nnz, f) != (size_t)nnz ||
        fread(a, sizeof(double), (size_t)nnz, f) != (size_t)nnz) {
        fprintf(stderr, "kkt_bench: %s: truncated (n = %d, nnz = %lld)\n", argv[1], n, nnz);
        return 1;
    }
    fclose(f);
    int ordering = argc > 2 ? atoi(argv[2]) : 7, icntl12 = argc > 3 ? atoi(argv[3]) : 0;
    int icntl6 = argc > 4 ? atoi(argv[4]) : 7, icntl8 = argc > 5 ? atoi(argv[5]) : 77;
    double pivtol = argc > 6 ? atof(argv[6]) : 1e-6;
    int nrhs = argc > 7 ? atoi(argv[7]) : 12;

    DMUMPS_STRUC_C m;
    memset(&m, 0, sizeof m);
    m.sym = 2; /* symmetric indefinite */
    m.par = 1;
    m.comm_fortran = -987654; /* MPI_COMM_WORLD of the sequential library */
    m.job = -1;
    dmumps_c(&m);
    m.icntl[0] = m.icntl[1] = m.icntl[2] = -1; /* no output */
    m.icntl[3] = 0;
    m.icntl[5] = icntl6;
    m.icntl[6] = ordering;
    m.icntl[7] = icntl8;
    m.icntl[11] = icntl12;
    m.icntl[12] = 1;    /* as IPOPT */
    m.icntl[13] = 1000; /* as IPOPT: workspace relaxation in percent */
    m.cntl[0] = pivtol;
    m.n = n;
    m.nnz = nnz;
    m.irn = irn;
    m.jcn = jcn;
    m.a = a;

    double t0 = seconds();
    m.job = 1;
    dmumps_c(&m);
    double analysis = seconds() - t0;
    if (m.infog[0] < 0) fail("analysis", &m);
    double tf[7], ts[21], tb[7];
    for (int r = 0; r < 7; r++) {
        t0 = seconds();
        m.job = 2;
        dmumps_c(&m);
        tf[r] = seconds() - t0;
        if (m.infog[0] < 0) fail("factorization", &m);
    }
    double *rhs = malloc(sizeof(double) * (size_t)n * (size_t)nrhs);
    m.lrhs = n;
    m.rhs = rhs;
    for (int r = 0; r < 21; r++) {
        for (int i = 0; i < n; i++) rhs[i] = 1.0 + (double)(i % 7);
        m.nrhs = 1;
        t0 = seconds();
        m.job = 3;
        dmumps_c(&m);
        ts[r] = seconds() - t0;
        if (m.infog[0] < 0) fail("solve", &m);
    }
    for (int r = 0; r < 7; r++) {
        for (size_t i = 0; i < (size_t)n * (size_t)nrhs; i++) rhs[i] = 1.0 + (double)(i % 11);
        m.nrhs = nrhs;
        t0 = seconds();
        m.job = 3;
        dmumps_c(&m);
        tb[r] = seconds() - t0;
        if (m.infog[0] < 0) fail("blocked solve", &m);
    }
    double fac = median(tf, 7), one = median(ts, 21), block = median(tb, 7);
    printf("ordering %d (used %d) icntl12 %d icntl6 %d icntl8 %d pivtol %g: analysis %.1f ms, factorization %.1f ms, "
           "solve %.2f ms, %d rhs %.2f ms (%.2f per rhs); flops %.3e, factor entries %d, delayed %d, negative %d, "
           "max front %d\n",
           ordering, m.infog[6], icntl12, icntl6, icntl8, pivtol, 1e3 * analysis, 1e3 * fac, 1e3 * one, nrhs,
           1e3 * block, 1e3 * block / nrhs, m.rinfog[2], m.infog[28], m.infog[12], m.infog[11], m.infog[10]);
    m.job = -2;
    dmumps_c(&m);
    free(rhs);
    free(irn);
    free(jcn);
    free(a);
    return 0;
}
