/*
 * LAPACKE, loaded when an analysis first needs it. Linking it into every
 * simulator costs ~3 ms at each start (the dynamic loader resolving
 * OpenBLAS's symbols), three times a short run; most runs never call it.
 * Once loaded it stays for the process: the optimiser linearises thousands
 * of times, and each reload would pay those 3 ms and OpenBLAS's thread start
 * again.
 */
#include <dlfcn.h>
#include <pthread.h>
#include <string.h>

#include "nm_internal.h"

struct nm_lapack {
    void *handle;
    lapack_int (*dgeev)(int, char, char, lapack_int, double *, lapack_int, double *, double *,
                        double *, lapack_int, double *, lapack_int);
    lapack_int (*dgesv)(int, lapack_int, lapack_int, double *, lapack_int, lapack_int *, double *,
                        lapack_int);
    lapack_int (*zgesv)(int, lapack_int, lapack_int, lapack_complex_double *, lapack_int,
                        lapack_int *, lapack_complex_double *, lapack_int);
};

static nm_lapack lapack;
static char load_error[256];
static pthread_once_t load_once = PTHREAD_ONCE_INIT;

static void load(void)
{
    static const char *const names[] = {"liblapacke.so.3", "liblapacke.so"};
    lapack.handle = nm__dlopen_first(names, sizeof names / sizeof names[0], "LAPACKE", "liblapacke",
                                     load_error, sizeof load_error);
    if (lapack.handle == NULL)
        return;
    /* POSIX: object and function pointers convert through dlsym */
    *(void **)&lapack.dgeev = dlsym(lapack.handle, "LAPACKE_dgeev");
    *(void **)&lapack.dgesv = dlsym(lapack.handle, "LAPACKE_dgesv");
    *(void **)&lapack.zgesv = dlsym(lapack.handle, "LAPACKE_zgesv");
    if (!lapack.dgeev || !lapack.dgesv || !lapack.zgesv)
        nm__format(load_error, sizeof load_error,
                   "cannot load LAPACKE (liblapacke.so.3): a function is missing");
}

const nm_lapack *nm__lapack_open(char *err, size_t len)
{
    return nm__loaded(&load_once, load, load_error, &lapack, err, len);
}

lapack_int nm__dgeev(const nm_lapack *L, lapack_int n, double *a, double *re, double *im, double *vr)
{
    /* Eigenvalues only (an MRE): no Schur vectors, no eigenvectors. The
     * stance model's MRE optimisation: 1,386 evaluations/s against 789, the
     * same optimum bit for bit. (Read as the column-major A^T, saving
     * LAPACKE's transpose, the eigenvalues round differently, and the short
     * searches of test_stance.py's Table 3 pattern take other paths.) */
    if (vr == NULL)
        return L->dgeev(LAPACK_ROW_MAJOR, 'N', 'N', n, a, n, re, im, NULL, 1, NULL, 1);
    return L->dgeev(LAPACK_ROW_MAJOR, 'N', 'V', n, a, n, re, im, NULL, n, vr, n);
}

lapack_int nm__dgesv(const nm_lapack *L, lapack_int n, lapack_int nrhs, double *a, lapack_int *ipiv,
                     double *b)
{
    return L->dgesv(LAPACK_ROW_MAJOR, n, nrhs, a, n, ipiv, b, nrhs);
}

lapack_int nm__zgesv(const nm_lapack *L, lapack_int n, lapack_int nrhs, lapack_complex_double *a,
                     lapack_int *ipiv, lapack_complex_double *b)
{
    return L->zgesv(LAPACK_ROW_MAJOR, n, nrhs, a, n, ipiv, b, nrhs);
}
