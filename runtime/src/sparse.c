/*
 * The solver's sparse linear algebra (--linsol klu): the Jacobian's pattern
 * from what the compiler found each derivative reads (nm_model.jac_rows),
 * a colouring of its columns such that no two columns of one colour share a
 * row, so that one right-hand side per colour gives every column by
 * differences (Curtis, Powell & Reid 1974), and KLU (SuiteSparse, through
 * SUNDIALS) to factor it. A pool of independent units has a few colours
 * however many units it has; dense differences need a right-hand side per
 * state, and dense LU n^3 / 3 operations.
 */
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "nm_internal.h"

struct nm_sparse {
    int n;
    long nnz;
    long *colptr;               /* CSC pattern (the diagonal included) */
    int *rowval;
    int n_color;
    int *color_start, *color_col; /* colour c's columns: color_col[color_start[c] ..] */
    double *inc;                /* the step of each column's difference */
    double *saved;              /* y before it */
};

void nm__sparse_free(nm_sparse *S)
{
    if (S == NULL)
        return;
    free(S->colptr);
    free(S->rowval);
    free(S->color_start);
    free(S->color_col);
    free(S->inc);
    free(S->saved);
    free(S);
}

int nm__sparse_n_color(const nm_sparse *S)
{
    return S != NULL ? S->n_color : 0;
}

long nm__sparse_nnz(const nm_sparse *S)
{
    return S != NULL ? S->nnz : 0;
}

typedef struct entry {
    int row, col;
} entry;

static int by_col(const void *a, const void *b)
{
    const entry *x = a, *y = b;
    if (x->col != y->col)
        return x->col < y->col ? -1 : 1;
    return (x->row > y->row) - (x->row < y->row);
}

/* Above this many pairs of columns met in a row, colouring costs more than
 * it saves (a derivative that reads a whole large array): one colour per
 * column instead. */
#define NM_COLOR_WORK 200000000.0

/* Greedy colouring of the columns in order: each takes the least colour
 * that no column sharing a row with it has. */
static int color_columns(nm_sparse *S, const long *rowptr, const int *rowcol)
{
    int n = S->n;
    int *color = malloc((size_t)n * sizeof *color);
    int *stamp = malloc((size_t)(n + 1) * sizeof *stamp);
    if (!color || !stamp) {
        free(color);
        free(stamp);
        return -1;
    }
    double work = 0.0;
    for (int i = 0; i < n; i++) {
        double d = (double)(rowptr[i + 1] - rowptr[i]);
        work += d * d;
    }
    S->n_color = 0;
    for (int j = 0; j < n; j++) {
        if (work > NM_COLOR_WORK) {
            color[j] = j;
        } else {
            for (long p = S->colptr[j]; p < S->colptr[j + 1]; p++) {
                int i = S->rowval[p];
                for (long q = rowptr[i]; q < rowptr[i + 1]; q++)
                    if (rowcol[q] < j)
                        stamp[color[rowcol[q]]] = j + 1;
            }
            int c = 0;
            while (c < S->n_color && stamp[c] == j + 1)
                c++;
            color[j] = c;
        }
        if (color[j] >= S->n_color) {
            S->n_color = color[j] + 1;
            stamp[color[j]] = 0;
        }
    }
    S->color_start = calloc((size_t)S->n_color + 1, sizeof *S->color_start);
    S->color_col = malloc((size_t)(n > 0 ? n : 1) * sizeof *S->color_col);
    if (!S->color_start || !S->color_col) {
        free(color);
        free(stamp);
        return -1;
    }
    for (int j = 0; j < n; j++)
        S->color_start[color[j] + 1]++;
    for (int c = 0; c < S->n_color; c++)
        S->color_start[c + 1] += S->color_start[c];
    int *fill = stamp; /* reused: the next free slot of each colour */
    memcpy(fill, S->color_start, (size_t)S->n_color * sizeof *fill);
    for (int j = 0; j < n; j++)
        S->color_col[fill[color[j]]++] = j;
    free(color);
    free(stamp);
    return 0;
}

int nm__sparse_wanted(const nm_sim *sim, int n)
{
    if (sim->generated->jac_rows == NULL || sim->linsol == NM_LINSOL_DENSE)
        return 0;
    return sim->linsol == NM_LINSOL_KLU || n >= NM_SPARSE_AUTO;
}

/* The pattern of the used pairs e (freed here), in CSC with its colouring. */
static nm_sparse *from_entries(int n, entry *e, size_t used, char *why, size_t len)
{
    qsort(e, used, sizeof *e, by_col);
    nm_sparse *S = calloc(1, sizeof *S);
    long *rowptr = calloc((size_t)n + 1, sizeof *rowptr);
    long *next = malloc((size_t)(n > 0 ? n : 1) * sizeof *next);
    int *rowcol = malloc((used > 0 ? used : 1) * sizeof *rowcol);
    if (S != NULL) {
        S->n = n;
        S->colptr = calloc((size_t)n + 1, sizeof *S->colptr);
        S->rowval = malloc((used > 0 ? used : 1) * sizeof *S->rowval);
        S->inc = malloc((size_t)(n > 0 ? n : 1) * sizeof *S->inc);
        S->saved = malloc((size_t)(n > 0 ? n : 1) * sizeof *S->saved);
    }
    int ok = S && rowptr && next && rowcol && S->colptr && S->rowval && S->inc && S->saved;
    if (ok) {
        long nnz = 0;
        for (size_t p = 0; p < used; p++) {
            if (nnz > 0 && p > 0 && e[p].row == e[p - 1].row && e[p].col == e[p - 1].col)
                continue; /* read twice */
            S->rowval[nnz++] = e[p].row;
            S->colptr[e[p].col + 1]++;
            rowptr[e[p].row + 1]++;
        }
        S->nnz = nnz;
        for (int j = 0; j < n; j++) {
            S->colptr[j + 1] += S->colptr[j];
            rowptr[j + 1] += rowptr[j];
        }
        /* The same pattern by rows, for the colouring. */
        memcpy(next, rowptr, (size_t)n * sizeof *next);
        for (int j = 0; j < n; j++)
            for (long p = S->colptr[j]; p < S->colptr[j + 1]; p++)
                rowcol[next[S->rowval[p]]++] = j;
        ok = color_columns(S, rowptr, rowcol) == 0;
    }
    free(e);
    free(rowptr);
    free(next);
    free(rowcol);
    if (!ok) {
        nm__sparse_free(S);
        nm__format(why, len, "out of memory");
        return NULL;
    }
    return S;
}

nm_sparse *nm__sparse_create(const nm_model *generated, int n, char *why, size_t len)
{
    if (generated->jac_rows == NULL) {
        nm__format(why, len, "the model was generated without the Jacobian's pattern");
        return NULL;
    }
    /* The pairs (row, column): each state row's elements, and the diagonal. */
    size_t cap = (size_t)n, used = 0;
    entry *e = malloc(cap * sizeof *e);
    if (e == NULL) {
        nm__format(why, len, "out of memory");
        return NULL;
    }
    for (int i = 0; i < n; i++)
        e[used++] = (entry){i, i};
    int row = 0; /* the state rows are the first signal rows */
    for (int r = 0; r < generated->n_signal_row && generated->signals[r].kind == NM_SIGNAL_STATE;
         r++, row++) {
        const nm_signal_info *s = &generated->signals[r];
        const nm_jac_row *J = &generated->jac_rows[row];
        int count = s->count > 0 ? s->count : 1;
        for (int k = 0; k < count; k++) {
            int i = s->first + k * s->stride;
            for (int j = 0; j < J->n; j++) {
                int c = J->states[j] + k * (J->stride ? J->stride[j] : 0);
                if (i < 0 || i >= n || c < 0 || c >= n) {
                    free(e);
                    nm__format(why, len, "the Jacobian's pattern names a state outside the model");
                    return NULL;
                }
                if (used == cap) {
                    cap *= 2;
                    entry *more = realloc(e, cap * sizeof *e);
                    if (more == NULL) {
                        free(e);
                        nm__format(why, len, "out of memory");
                        return NULL;
                    }
                    e = more;
                }
                e[used++] = (entry){i, c};
            }
        }
    }
    return from_entries(n, e, used, why, len);
}

nm_sparse *nm__sparse_create_entries(int n, int n_entry, const int *rows, const int *cols,
                                     char *why, size_t len)
{
    size_t used = 0;
    entry *e = malloc(((size_t)n + (size_t)n_entry + 1) * sizeof *e);
    if (e == NULL) {
        nm__format(why, len, "out of memory");
        return NULL;
    }
    for (int i = 0; i < n; i++)
        e[used++] = (entry){i, i};
    for (int k = 0; k < n_entry; k++) {
        if (rows[k] < 0 || rows[k] >= n || cols[k] < 0 || cols[k] >= n) {
            free(e);
            nm__format(why, len, "the Jacobian's pattern names a state outside the system");
            return NULL;
        }
        e[used++] = (entry){rows[k], cols[k]};
    }
    return from_entries(n, e, used, why, len);
}

void nm__sparse_pattern(const nm_sparse *S, sunindextype *colptr, sunindextype *rowval)
{
    for (int j = 0; j <= S->n; j++)
        colptr[j] = S->colptr[j];
    for (long p = 0; p < S->nnz; p++)
        rowval[p] = S->rowval[p];
}

void nm__sparse_gather(const nm_sparse *S, const double *dense, double *values)
{
    for (int j = 0; j < S->n; j++)
        for (long p = S->colptr[j]; p < S->colptr[j + 1]; p++)
            values[p] = dense[(size_t)j * (size_t)S->n + (size_t)S->rowval[p]];
}

double nm__sparse_min_inc(const nm_sparse *S, double h, const double *fy, const double *ewt)
{
    /* CVODE's: a multiple of the step size, the roundoff and ||f(y)||. */
    int n = S->n;
    double fnorm = 0.0;
    for (int i = 0; i < n; i++)
        fnorm += (fy[i] * ewt[i]) * (fy[i] * ewt[i]);
    fnorm = n > 0 ? sqrt(fnorm / n) : 0.0;
    return fnorm != 0.0 ? 1000.0 * fabs(h) * DBL_EPSILON * n * fnorm : 1.0;
}

int nm__sparse_jacobian(const nm_sparse *S, nm__rhs_fn f, void *data, double t, double min_inc,
                        double *y, const double *fy, const double *w, double *ftmp,
                        double *values)
{
    /* As CVODE's own dense differences, to the rounding: a step of
     * sqrt(eps) |y_j|, at least min_inc over the weight, and
     * (f(y + inc) - f(y)) * (1 / inc). A stiff, kinked model (the stance
     * model) is that sensitive: dividing by the step as represented instead
     * took it 52,154 steps for 8 s, not 7,731. */
    double srur = sqrt(DBL_EPSILON);
    for (int c = 0; c < S->n_color; c++) {
        for (int q = S->color_start[c]; q < S->color_start[c + 1]; q++) {
            int j = S->color_col[q];
            double yj = y[j], inc = fmax(srur * fabs(yj), min_inc / w[j]);
            S->saved[j] = yj;
            y[j] = yj + inc;
            S->inc[j] = inc;
        }
        int rc = f(t, y, ftmp, data);
        for (int q = S->color_start[c]; q < S->color_start[c + 1]; q++) {
            int j = S->color_col[q];
            y[j] = S->saved[j];
            double r = 1.0 / S->inc[j];
            for (long p = S->colptr[j]; p < S->colptr[j + 1]; p++)
                values[p] = r * (ftmp[S->rowval[p]] - fy[S->rowval[p]]);
        }
        if (rc != 0)
            return rc;
    }
    return 0;
}

long *nm__sparse_slots(const nm_sparse *S, int n_entry, const int *rows, const int *cols)
{
    long *slot = malloc((size_t)(n_entry > 0 ? n_entry : 1) * sizeof *slot);
    if (slot == NULL)
        return NULL;
    for (int k = 0; k < n_entry; k++) {
        slot[k] = -1;
        if (cols[k] >= 0 && cols[k] < S->n)
            for (long s = S->colptr[cols[k]]; s < S->colptr[cols[k] + 1]; s++)
                if (S->rowval[s] == rows[k])
                    slot[k] = s;
        if (slot[k] < 0) {
            free(slot);
            return NULL;
        }
    }
    return slot;
}
