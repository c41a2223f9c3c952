/*
 * LAPACKE, loaded when an analysis first needs it. Linking it into every
 * simulator costs ~3 ms at each start (the dynamic loader resolving
 * OpenBLAS's symbols), three times a short run; most runs never call it.
 * The handle belongs to the nm_linear that opened it.
 */
#include <dlfcn.h>
#include <stdlib.h>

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

nm_lapack *nm__lapack_open(char *err, size_t len)
{
    static const char *const names[] = {"liblapacke.so.3", "liblapacke.so"};
    nm_lapack *L = calloc(1, sizeof *L);
    if (L == NULL) {
        nm__format(err, len, "out of memory");
        return NULL;
    }
    for (size_t i = 0; i < sizeof names / sizeof names[0] && L->handle == NULL; i++)
        L->handle = dlopen(names[i], RTLD_NOW | RTLD_LOCAL);
    if (L->handle != NULL) {
        /* POSIX: object and function pointers convert through dlsym */
        *(void **)&L->dgeev = dlsym(L->handle, "LAPACKE_dgeev");
        *(void **)&L->dgesv = dlsym(L->handle, "LAPACKE_dgesv");
        *(void **)&L->zgesv = dlsym(L->handle, "LAPACKE_zgesv");
    }
    if (L->handle == NULL || !L->dgeev || !L->dgesv || !L->zgesv) {
        nm__format(err, len, "cannot load LAPACKE (liblapacke.so.3): %s; install Debian's liblapacke",
                   L->handle ? "a function is missing" : dlerror());
        nm__lapack_close(L);
        return NULL;
    }
    return L;
}

void nm__lapack_close(nm_lapack *L)
{
    if (L == NULL)
        return;
    if (L->handle != NULL)
        dlclose(L->handle);
    free(L);
}

lapack_int nm__dgeev(const nm_lapack *L, lapack_int n, double *a, double *re, double *im, double *vr)
{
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
