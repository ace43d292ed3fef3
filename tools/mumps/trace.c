/*
 * mumps_trace.so: an LD_PRELOAD tracer of every MUMPS call an IPOPT solve makes
 * (issue 15: where the primal-dual system's time goes, call by call).
 *
 * IPOPT calls dmumps_c() from libdmumps_seq; preloading this library puts our
 * dmumps_c() first in the symbol lookup, which times the real one (found with
 * dlsym(RTLD_NEXT)) and appends one line per call to $MUMPS_TRACE.<pid>:
 *
 *   job n nnz nrhs seconds ordering neg_pivots flops factor_entries delayed max_front
 *
 * job 1 = analysis, 2 = numeric factorization, 3 = solve (nrhs right-hand sides);
 * ordering is INFOG(7) (3 = SCOTCH), neg_pivots INFOG(12) (the inertia IPOPT
 * checks), flops RINFOG(3), factor_entries INFOG(29), delayed INFOG(13),
 * max_front INFOG(11). With $MUMPS_DUMP set, the K-th factorization's matrix
 * ($MUMPS_DUMP_AT, default 1) is written to $MUMPS_DUMP.<pid> for kkt_bench:
 * n (i32), nnz (i64), irn[nnz], jcn[nnz] (i32, 1-based), a[nnz] (f64).
 *
 * Build and use (README, "Where the solver time goes"):
 *   make -C tools/mumps
 *   MUMPS_TRACE=/tmp/t LD_PRELOAD=$PWD/tools/mumps/mumps_trace.so midsole run ...
 * The worker processes inherit both variables, so every solve is traced.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>
#include <dmumps_c.h>

typedef void (*dmumps_fn)(DMUMPS_STRUC_C *);

static double seconds(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* The per-process trace file, opened on the first call (after fork, so each
 * worker process has its own). */
static FILE *trace_file(void) {
    static FILE *f = NULL;
    static int tried = 0;
    if (!tried) {
        tried = 1;
        const char *base = getenv("MUMPS_TRACE");
        if (base) {
            char path[4096];
            snprintf(path, sizeof path, "%s.%d", base, (int)getpid());
            f = fopen(path, "w");
        }
    }
    return f;
}

static long long entries(const DMUMPS_STRUC_C *p) {
    return p->nnz ? (long long)p->nnz : (long long)p->nz;
}

static void dump_matrix(const DMUMPS_STRUC_C *p, const char *base) {
    char path[4096];
    snprintf(path, sizeof path, "%s.%d", base, (int)getpid());
    FILE *o = fopen(path, "wb");
    if (!o) return;
    long long nnz = entries(p);
    fwrite(&p->n, sizeof(int), 1, o);
    fwrite(&nnz, sizeof nnz, 1, o);
    fwrite(p->irn, sizeof(int), (size_t)nnz, o);
    fwrite(p->jcn, sizeof(int), (size_t)nnz, o);
    fwrite(p->a, sizeof(double), (size_t)nnz, o);
    fclose(o);
}

void dmumps_c(DMUMPS_STRUC_C *p) {
    static dmumps_fn real = NULL;
    static long factorizations = 0;
    if (!real) {
        real = (dmumps_fn)dlsym(RTLD_NEXT, "dmumps_c");
        if (!real) {
            fprintf(stderr, "mumps_trace: no dmumps_c after this library\n");
            abort();
        }
    }
    int job = p->job;
    if (job == 2) {
        factorizations++;
        const char *dump = getenv("MUMPS_DUMP");
        const char *at = getenv("MUMPS_DUMP_AT");
        if (dump && factorizations == (at ? atol(at) : 1)) dump_matrix(p, dump);
    }
    double t0 = seconds();
    real(p);
    double dt = seconds() - t0;
    FILE *f = trace_file();
    if (f && job > 0) {
        fprintf(f, "%d %d %lld %d %.6f %d %d %.4e %d %d %d\n", job, p->n, entries(p), job == 3 ? p->nrhs : 0, dt,
                p->infog[6], p->infog[11], p->rinfog[2], p->infog[28], p->infog[12], p->infog[10]);
        fflush(f);
    }
}
