/*
 * The Jacobian of a run with Padé delays, from the compiler's derivatives:
 * the model's d(x', s)/d(x, v) (nm_model.jacobian_dv: each delay's quantity
 * s_i and delayed value v_i as variables of their own) composed with the
 * filters, which are linear and known. Filter i (time T_i, order N) has
 * z_i[k]' = z_i[k+1] / T_i (k < N - 1), z_i[N-1]' = (s_i - a.z_i) / T_i and
 * puts out v_i = c.z_i + d s_i (a zero delay: v_i = s_i). A quantity may
 * read inner delays (the nesting has no cycles), so the total derivatives
 * of s_i and v_i by (x, z) follow with inner delays first. Without it each
 * Jacobian of the He pair's 106 states took 106 right-hand sides.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "nm_internal.h"

struct nm_pade_jacobian {
    int n, nd, order, width;   /* model states, delays, filter order, n + nd * order */
    const double *a, *c, *T;
    double d;
    double *values;            /* the model's n_jac_dv entries */
    double *ds, *dv;           /* nd rows of width: ds_i/d(x, z), dv_i/d(x, z) */
    double *row;               /* width: one row of x' */
    double *dense;             /* width^2, for a sparse J (allocated when first needed) */
    const int *inner_first;    /* nd: the delays, each after those nested in it */
    int *first;                /* nd + 1: delay i's entries are first[i] .. first[i + 1] - 1 */
};

nm_status nm__pade_jacobian_open(nm_sim *sim, const nm_delay_line *L, nm_pade_jacobian **out)
{
    const nm_model *m = sim->model;
    int n = m->n_state, nd = m->n_delay;
    *out = NULL;
    for (int k = 0; k < m->n_jac_dv; k++) {
        int row = m->jac_dv_row[k], col = m->jac_dv_col[k];
        if (row < 0 || row >= n + nd || col < 0 || col >= n + nd)
            return nm__fail(sim, NM_ERR_SOLVER, "model error: a derived Jacobian entry (%d, %d) "
                            "is outside the model's %d states and %d delays", row, col, n, nd);
        if (k > 0 && row < m->jac_dv_row[k - 1])
            return nm__fail(sim, NM_ERR_SOLVER, "model error: the derived Jacobian's entries "
                            "are not in row order");
    }
    nm_pade_jacobian *P = calloc(1, sizeof *P);
    if (P == NULL)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    P->n = n;
    P->nd = nd;
    P->order = nm__delays_pade_filter(L, &P->a, &P->c, &P->d);
    P->inner_first = nm__delays_inner_first(L);
    P->T = nm__delays_times(L);
    P->width = n + nd * P->order;
    size_t rows = (size_t)(nd > 0 ? nd : 1) * (size_t)P->width;
    P->values = malloc((size_t)(m->n_jac_dv > 0 ? m->n_jac_dv : 1) * sizeof *P->values);
    P->ds = malloc(rows * sizeof *P->ds);
    P->dv = malloc(rows * sizeof *P->dv);
    P->row = malloc((size_t)P->width * sizeof *P->row);
    P->first = malloc((size_t)(nd + 1) * sizeof *P->first);
    if (!P->values || !P->ds || !P->dv || !P->row || !P->first) {
        nm__pade_jacobian_free(P);
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    }
    for (int i = 0, e = 0; i <= nd; i++) {
        while (e < m->n_jac_dv && m->jac_dv_row[e] < n + i)
            e++;
        P->first[i] = e;
    }
    /* a quantity's entries by delayed values name only its inner delays */
    int bad = 0;
    for (int i = 0; i < nd && !bad; i++)
        for (int e = P->first[i]; e < P->first[i + 1] && !bad; e++) {
            int col = m->jac_dv_col[e] - n, inner = 0;
            for (int j = 0; col >= 0 && j < m->delays[i].n_inner; j++)
                inner |= m->delays[i].inner[j] == col;
            bad = col >= 0 && !inner;
        }
    if (bad) {
        nm__pade_jacobian_free(P);
        return nm__fail(sim, NM_ERR_SOLVER, "model error: the delays' nesting does not match "
                        "their derivatives");
    }
    *out = P;
    return NM_OK;
}

void nm__pade_jacobian_free(nm_pade_jacobian *P)
{
    if (P == NULL)
        return;
    free(P->values);
    free(P->ds);
    free(P->dv);
    free(P->row);
    free(P->dense);
    free(P->first);
    free(P);
}

/* row[j] += w * src[j] over the width. */
static void add_row(double *row, double w, const double *src, int width)
{
    for (int j = 0; j < width; j++)
        row[j] += w * src[j];
}

int nm__pade_jacobian_size(const nm_pade_jacobian *P)
{
    return P->width;
}

/* J (column-major) from the entries' values and the filters' a, c, d. */
static void compose(nm_pade_jacobian *P, const nm_model *m, const double *values, const double *a,
                    const double *c, double d, double *J)
{
    int n = P->n, nd = P->nd, N = P->order, w = P->width;
    memset(P->ds, 0, (size_t)nd * (size_t)w * sizeof *P->ds);
    /* ds_i = ds_i/dx + sum over inner k of ds_i/dv_k dv_k, inner delays
     * first, so that each dv_k is complete when s_i reads it */
    for (int o = 0; o < nd; o++) {
        int i = P->inner_first[o];
        double *ds = P->ds + (size_t)i * (size_t)w, *dv = P->dv + (size_t)i * (size_t)w;
        for (int k = P->first[i]; k < P->first[i + 1]; k++) {
            int col = m->jac_dv_col[k];
            if (col < n)
                ds[col] += values[k];
            else
                add_row(ds, values[k], P->dv + (size_t)(col - n) * (size_t)w, w);
        }
        if (P->T[i] > 0.0) {
            for (int j = 0; j < w; j++)
                dv[j] = d * ds[j];
            for (int q = 0; q < N; q++)
                dv[n + i * N + q] += c[q];
        } else {
            memcpy(dv, ds, (size_t)w * sizeof *dv);
        }
    }
    memset(J, 0, (size_t)w * (size_t)w * sizeof *J);
    double *row = P->row;
    int r = -1;
    for (int k = 0; k <= m->n_jac_dv; k++) {
        int next = k < m->n_jac_dv ? m->jac_dv_row[k] : n;
        if (next != r && r >= 0) /* row r of x' complete */
            for (int j = 0; j < w; j++)
                J[(size_t)j * (size_t)w + (size_t)r] = row[j];
        if (next >= n)
            break;
        if (next != r) {
            r = next;
            memset(row, 0, (size_t)w * sizeof *row);
        }
        int col = m->jac_dv_col[k];
        if (col < n)
            row[col] += values[k];
        else
            add_row(row, values[k], P->dv + (size_t)(col - n) * (size_t)w, w);
    }
    for (int i = 0; i < nd; i++) {
        if (!(P->T[i] > 0.0)) /* a zero delay's filter stands still */
            continue;
        double rate = 1.0 / P->T[i];
        int z = n + i * N;
        for (int q = 0; q < N - 1; q++)
            J[(size_t)(z + q + 1) * (size_t)w + (size_t)(z + q)] = rate;
        const double *ds = P->ds + (size_t)i * (size_t)w;
        for (int j = 0; j < w; j++)
            J[(size_t)j * (size_t)w + (size_t)(z + N - 1)] = rate * ds[j];
        for (int q = 0; q < N; q++)
            J[(size_t)(z + q) * (size_t)w + (size_t)(z + N - 1)] -= rate * a[q];
    }
}

int nm__pade_jacobian_fill(nm_pade_jacobian *P, const nm_model *m, nm_delay_line *L,
                           const nm_eval *ev, double t, const double *y, double *J)
{
    nm__delays_bind(L, y);
    if (m->jacobian_dv(ev, t, y, P->values) != 0)
        return -1;
    /* J whole either way (nm_sim_system_jacobian hands it out) */
    compose(P, m, P->values, P->a, P->c, P->d, J);
    for (int k = 0; k < m->n_jac_dv; k++)
        if (!isfinite(P->values[k]))
            return 1;
    return 0;
}

int nm__pade_jacobian_fill_sparse(nm_pade_jacobian *P, const nm_model *m, nm_delay_line *L,
                                  const nm_eval *ev, double t, const double *y,
                                  const nm_sparse *S, double *values)
{
    size_t w = (size_t)P->width;
    if (P->dense == NULL && (P->dense = malloc(w * w * sizeof *P->dense)) == NULL)
        return -1;
    int rc = nm__pade_jacobian_fill(P, m, L, ev, t, y, P->dense);
    if (rc == 0)
        nm__sparse_gather(S, P->dense, values);
    return rc;
}

nm_sparse *nm__pade_jacobian_pattern(nm_pade_jacobian *P, const nm_model *m, char *why, size_t len)
{
    size_t w = (size_t)P->width;
    double *J = malloc(w * w * sizeof *J);
    int *rows = malloc(w * w * sizeof *rows), *cols = malloc(w * w * sizeof *cols);
    double *ones = malloc((size_t)(m->n_jac_dv > 0 ? m->n_jac_dv : 1) * sizeof *ones);
    double a[NM_PADE_MAX], c[NM_PADE_MAX];
    nm_sparse *S = NULL;
    if (J != NULL && rows != NULL && cols != NULL && ones != NULL) {
        /* The structure: every entry 1, every coefficient its magnitude
         * (-|a|, as a enters negated), so that no sum cancels and every
         * entry the Jacobian can have is nonzero. */
        for (int k = 0; k < m->n_jac_dv; k++)
            ones[k] = 1.0;
        for (int q = 0; q < P->order; q++) {
            a[q] = -fabs(P->a[q]);
            c[q] = fabs(P->c[q]);
        }
        compose(P, m, ones, a, c, fabs(P->d), J);
        int used = 0;
        for (size_t j = 0; j < w; j++)
            for (size_t i = 0; i < w; i++)
                if (J[j * w + i] != 0.0) {
                    rows[used] = (int)i;
                    cols[used++] = (int)j;
                }
        S = nm__sparse_create_entries(P->width, used, rows, cols, why, len);
    } else {
        nm__format(why, len, "out of memory");
    }
    free(J);
    free(rows);
    free(cols);
    free(ones);
    return S;
}
