/* A one-call interface to sequential MUMPS (Debian's libdmumps_seq, the library
 * IPOPT factors its primal-dual systems with) for src/ocp/mumps.rs: factor a
 * symmetric indefinite matrix given by its lower triangle once, then solve with
 * it as often as needed (iterative refinement), then free it. In C because DMUMPS_STRUC_C is a large struct whose layout
 * the MUMPS header defines; Rust only sees this function.
 *
 * The caller serialises calls (MUMPS is not thread-safe). */
#include <dmumps_c.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define JOB_INIT -1
#define JOB_END -2
#define JOB_ANALYSE 1
#define JOB_FACTOR 2
#define JOB_SOLVE 3
#define USE_COMM_WORLD -987654
/* INFOG(1) when the workspace estimated by the analysis was too small. */
#define ERR_WORKSPACE_FACTOR -8
#define ERR_WORKSPACE_MEMORY -9
#define ERR_WORKSPACE_INT -14
#define ERR_WORKSPACE_REAL -15
#define MAX_MEMORY_RETRIES 4

/* MUMPS's 1-based ICNTL/CNTL/INFOG numbering. */
#define ICNTL(i) icntl[(i) - 1]
#define CNTL(i) cntl[(i) - 1]
#define INFOG(i) infog[(i) - 1]

/* Facts of a factorisation the Rust side records. */
typedef struct {
  int32_t infog1;        /* INFOG(1): 0 on success, < 0 an error, > 0 a warning */
  int32_t infog2;        /* INFOG(2): its detail */
  int32_t negative_pivots; /* INFOG(12): negative eigenvalues of the factored matrix */
  int32_t delayed_pivots;  /* INFOG(13) */
  int32_t memory_retries;  /* times the workspace was enlarged */
} midsole_mumps_info;

void midsole_mumps_free(void *factor);

/* Factor the n × n symmetric matrix with nnz lower-triangle entries (1-based row
 * irn, column jcn, value a; duplicates are summed). ordering is ICNTL(7) (0 AMD,
 * 7 automatic, ...), pivot_threshold CNTL(1). Returns the factor, to be solved
 * with by midsole_mumps_solve and freed by midsole_mumps_free, or NULL with the
 * error in info. irn, jcn and a must outlive the factor. */
void *midsole_mumps_factor(int32_t n, int64_t nnz, int32_t *irn, int32_t *jcn, double *a, int32_t ordering,
                           double pivot_threshold, midsole_mumps_info *info) {
  DMUMPS_STRUC_C *id = calloc(1, sizeof *id);
  memset(info, 0, sizeof *info);
  if (!id) {
    info->infog1 = ERR_WORKSPACE_MEMORY;
    return NULL;
  }
  id->comm_fortran = USE_COMM_WORLD;
  id->par = 1; /* the host works: there is only the host */
  id->sym = 2; /* general symmetric (indefinite): LDLT with 1x1 and 2x2 pivots */
  id->job = JOB_INIT;
  dmumps_c(id);
  if (id->INFOG(1) < 0) {
    info->infog1 = id->INFOG(1);
    info->infog2 = id->INFOG(2);
    free(id);
    return NULL;
  }
  /* No output at all: errors come back through INFOG. */
  id->ICNTL(1) = -1;
  id->ICNTL(2) = -1;
  id->ICNTL(3) = -1;
  id->ICNTL(4) = 0;
  id->ICNTL(7) = ordering;
  id->ICNTL(14) = 50; /* workspace margin over the analysis's estimate, percent */
  id->CNTL(1) = pivot_threshold;
  id->n = n;
  id->nnz = nnz;
  id->irn = irn;
  id->jcn = jcn;
  id->a = a;
  id->job = JOB_ANALYSE;
  dmumps_c(id);
  /* A failed analysis goes straight to the error report; a factorisation short of
   * workspace is retried with twice the margin, up to MAX_MEMORY_RETRIES times. */
  if (id->INFOG(1) >= 0) {
    for (int retry = 0;; retry++) {
      id->job = JOB_FACTOR;
      dmumps_c(id);
      int e = id->INFOG(1);
      int workspace = e == ERR_WORKSPACE_FACTOR || e == ERR_WORKSPACE_MEMORY || e == ERR_WORKSPACE_INT ||
                      e == ERR_WORKSPACE_REAL;
      if (!workspace || retry >= MAX_MEMORY_RETRIES) break;
      id->ICNTL(14) *= 2;
      info->memory_retries = retry + 1;
    }
  }
  info->infog1 = id->INFOG(1);
  info->infog2 = id->INFOG(2);
  info->negative_pivots = id->INFOG(12);
  info->delayed_pivots = id->INFOG(13);
  if (id->INFOG(1) < 0) {
    midsole_mumps_free(id);
    return NULL;
  }
  return id;
}

/* Solve with the factor for the nrhs columns of rhs (column-major, leading
 * dimension n), in place. Returns INFOG(1). */
int32_t midsole_mumps_solve(void *factor, int32_t nrhs, double *rhs) {
  DMUMPS_STRUC_C *id = factor;
  id->nrhs = nrhs;
  id->lrhs = id->n;
  id->rhs = rhs;
  id->job = JOB_SOLVE;
  dmumps_c(id);
  id->rhs = NULL;
  return id->INFOG(1);
}

void midsole_mumps_free(void *factor) {
  DMUMPS_STRUC_C *id = factor;
  if (!id) return;
  id->job = JOB_END;
  dmumps_c(id);
  free(id);
}
