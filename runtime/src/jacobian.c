/*
 * nm_sim_jacobian: the right-hand side's Jacobian at t = 0 and a given
 * state, from the model's derivatives or by central differences, with each
 * delayed value its history (the model started at its initial state), as
 * the solver sees them. For checking the compiler's derivatives and for
 * users who want the matrix. And the derived Jacobian written into a
 * solver's matrix, which CVODE's runs and KINSOL's rests share.
 */
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <sunmatrix/sunmatrix_dense.h>
#include <sunmatrix/sunmatrix_sparse.h>

#include "nm_internal.h"

typedef struct point {
    const nm_model *m;
    nm_eval ev;
    nm_delay_line *L;
    double *x, *x0, *fp, *fm;
} point;

static void point_free(point *pt)
{
    nm__delays_free(pt->L);
    free(pt->x);
    free(pt->x0);
    free(pt->fp);
    free(pt->fm);
}

static nm_status point_init(point *pt, nm_sim *sim, const double *x)
{
    const nm_model *m = sim->model;
    size_t n = m->n_state > 0 ? (size_t)m->n_state : 1;
    memset(pt, 0, sizeof *pt);
    pt->m = m;
    pt->x = malloc(n * sizeof *pt->x);
    pt->x0 = malloc(n * sizeof *pt->x0);
    pt->fp = malloc(n * sizeof *pt->fp);
    pt->fm = malloc(n * sizeof *pt->fm);
    if (!pt->x || !pt->x0 || !pt->fp || !pt->fm)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    nm_status st = nm__delays_create(sim, NM_DELAY_EXACT, 0, 0.0, &pt->L);
    if (st)
        return st;
    pt->ev.p = sim->p;
    pt->ev.experiment = sim->experiment;
    pt->ev.t_seg = 0.0;
    pt->ev.delays = pt->L;
    m->initial(&pt->ev, pt->x0);
    nm__delays_start(pt->L, &pt->ev, pt->x0, NULL);
    memcpy(pt->x, x != NULL ? x : pt->x0, (size_t)m->n_state * sizeof *pt->x);
    return NM_OK;
}

/* Column j of J (row-major) by the central difference of step h. */
static void central_column(point *pt, int j, double h, double *J)
{
    const nm_model *m = pt->m;
    size_t n = (size_t)m->n_state;
    double xj = pt->x[j];
    pt->x[j] = xj + h;
    m->rhs(&pt->ev, 0.0, pt->x, pt->fp);
    pt->x[j] = xj - h;
    m->rhs(&pt->ev, 0.0, pt->x, pt->fm);
    pt->x[j] = xj;
    for (size_t i = 0; i < n; i++)
        J[i * n + (size_t)j] = (pt->fp[i] - pt->fm[i]) / (2.0 * h);
}

/* J by central differences, extrapolated (Richardson) from steps h and h/2,
 * h = cbrt(eps) max(|x_j|, scale_j / 1000): an error of order h^4 and a
 * small step (the models' kinks are close together), so that the derived
 * Jacobian can be checked to ~1e-8 where the model is smooth. */
static nm_status central(nm_sim *sim, point *pt, double *J)
{
    const nm_model *m = pt->m;
    size_t n = (size_t)m->n_state;
    double *half = malloc(n * n * sizeof *half);
    if (half == NULL)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    for (size_t j = 0; j < n; j++) {
        double scale = m->state_scale != NULL ? m->state_scale[j] : 1.0;
        double h = cbrt(DBL_EPSILON) * fmax(fabs(pt->x[j]), 1e-3 * (scale > 0.0 ? scale : 1.0));
        central_column(pt, (int)j, h, J);
        central_column(pt, (int)j, 0.5 * h, half);
    }
    for (size_t k = 0; k < n * n; k++)
        J[k] = (4.0 * half[k] - J[k]) / 3.0;
    free(half);
    return NM_OK;
}

nm_status nm__jacobian_entries_check(nm_sim *sim)
{
    const nm_model *m = sim->model;
    for (int k = 0; k < m->n_jac; k++)
        if (m->jac_entry_row[k] < 0 || m->jac_entry_row[k] >= m->n_state
            || m->jac_entry_col[k] < 0 || m->jac_entry_col[k] >= m->n_state)
            return nm__fail(sim, NM_ERR_SOLVER, "model error: a derived Jacobian entry "
                            "(%d, %d) is outside the model's %d states", m->jac_entry_row[k],
                            m->jac_entry_col[k], m->n_state);
    return NM_OK;
}

nm_status nm__derived_open(nm_sim *sim, const nm_sparse *S, int unit_rows, nm_derived *d)
{
    const nm_model *m = sim->model;
    memset(d, 0, sizeof *d);
    nm_status st = nm__jacobian_entries_check(sim);
    if (st)
        return st;
    d->values = malloc((size_t)(m->n_jac > 0 ? m->n_jac : 1) * sizeof *d->values);
    if (d->values == NULL)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    if (S == NULL)
        return NM_OK;
    d->slot = nm__sparse_slots(S, m->n_jac, m->jac_entry_row, m->jac_entry_col);
    if (d->slot == NULL)
        return nm__fail(sim, NM_ERR_SOLVER, "model error: a derived Jacobian entry is "
                        "outside the Jacobian's pattern (or out of memory)");
    if (!unit_rows)
        return NM_OK;
    int n = m->n_state;
    int *diag = malloc((size_t)(n > 0 ? n : 1) * sizeof *diag);
    for (int i = 0; diag != NULL && i < n; i++)
        diag[i] = i;
    d->diag = diag != NULL ? nm__sparse_slots(S, n, diag, diag) : NULL;
    free(diag);
    return d->diag != NULL ? NM_OK : nm__fail(sim, NM_ERR_MEMORY, "out of memory");
}

void nm__derived_close(nm_derived *d)
{
    free(d->values);
    free(d->slot);
    free(d->diag);
    memset(d, 0, sizeof *d);
}

int nm__derived_fill(const nm_derived *d, const nm_model *m, const nm_eval *ev, double t,
                     const double *x, const nm_sparse *S, SUNMatrix J,
                     const unsigned char *unit_rows)
{
    if (m->jacobian(ev, t, x, d->values) != 0)
        return -1;
    /* CVODE zeroes J before it asks (SUNMatZero_Sparse: the pattern with
     * it), KINSOL need not: zero it, and lay the pattern down again. */
    SUNMatZero(J);
    double *values = NULL;
    if (S != NULL) {
        nm__sparse_pattern(S, SUNSparseMatrix_IndexPointers(J), SUNSparseMatrix_IndexValues(J));
        values = SUNSparseMatrix_Data(J);
    }
    for (int k = 0; k < m->n_jac; k++) {
        int row = m->jac_entry_row[k], col = m->jac_entry_col[k];
        double v = unit_rows != NULL && unit_rows[row] ? (double)(row == col) : d->values[k];
        if (!isfinite(v))
            return 1;
        if (values != NULL)
            values[d->slot[k]] = v;
        else
            SM_ELEMENT_D(J, row, col) = v;
    }
    for (int i = 0; unit_rows != NULL && i < m->n_state; i++) /* where the model has no entry */
        if (unit_rows[i] && values != NULL)
            values[d->diag[i]] = 1.0;
        else if (unit_rows[i])
            SM_ELEMENT_D(J, i, i) = 1.0;
    return 0;
}

int nm__derived_dense(const nm_model *m, const nm_eval *ev, double t, const double *x, double *J)
{
    size_t n = (size_t)m->n_state;
    double *values = malloc((m->n_jac > 0 ? (size_t)m->n_jac : 1) * sizeof *values);
    if (values == NULL || m->jacobian(ev, t, x, values) != 0) {
        free(values);
        return -1;
    }
    memset(J, 0, n * n * sizeof *J);
    for (int k = 0; k < m->n_jac; k++)
        J[(size_t)m->jac_entry_row[k] * n + (size_t)m->jac_entry_col[k]] = values[k];
    free(values);
    return 0;
}

nm_status nm_sim_jacobian(nm_sim *sim, const double *x, int derived, double *J)
{
    if (sim == NULL || J == NULL)
        return NM_ERR_USAGE;
    sim->error[0] = '\0';
    const nm_model *m = sim->model;
    if (m->n_state == 0 || m->rhs == NULL)
        return nm__fail(sim, NM_ERR_USAGE, "the model has no states");
    if (derived && m->jacobian == NULL)
        return nm__fail(sim, NM_ERR_USAGE, NM_NO_DERIVED);
    nm_status st = derived ? nm__jacobian_entries_check(sim) : NM_OK;
    if (st)
        return st;
    point pt;
    st = point_init(&pt, sim, x);
    if (st == NM_OK && derived) {
        if (nm__derived_dense(m, &pt.ev, 0.0, pt.x, J) != 0)
            st = nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    } else if (st == NM_OK) {
        st = central(sim, &pt, J);
    }
    point_free(&pt);
    return st;
}

int nm_sim_initial(nm_sim *sim, double *x0)
{
    if (sim == NULL)
        return 0;
    const nm_model *m = sim->model;
    if (x0 == NULL || m->n_state == 0)
        return m->n_state;
    point pt;
    nm_status st = point_init(&pt, sim, NULL);
    if (st == NM_OK)
        memcpy(x0, pt.x0, (size_t)m->n_state * sizeof *x0);
    point_free(&pt);
    return st == NM_OK ? m->n_state : -1;
}
