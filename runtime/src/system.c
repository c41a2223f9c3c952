/*
 * The system the solver integrates, outside a run: its size, its initial
 * state and its right-hand side, so that another integrator (SciPy's, in
 * tools/bench/peers.py) or a user's own analysis can take the same
 * equations. The model's states come first and, with Padé delays, each
 * delay's filter states after them; exact delays need a run's history and
 * are refused.
 */
#include <stdlib.h>
#include <string.h>

#include "nm_internal.h"

/* An evaluation context for sim's system at time t: params, experiment,
 * the segment t starts (stimuli right-continuous there) and the delay
 * line, in Padé mode. */
static nm_status system_open(nm_sim *sim, double t, nm_eval *ev, nm_stim_check *check,
                             nm_delay_line **L)
{
    const nm_model *m = sim->model;
    *L = NULL;
    if (m->n_delay > 0 && sim->delay_mode == NM_DELAY_EXACT)
        return nm__fail(sim, NM_ERR_USAGE, "the system with exact delays needs a run's history: "
                        "set Padé delays (--delays pade:N) for its right-hand side");
    nm_status st = nm__check_params(sim);
    if (st == NM_OK)
        st = nm__delays_create(sim, sim->delay_mode, sim->pade_order, 0.0, L);
    memset(check, 0, sizeof *check);
    *ev = (nm_eval){.p = sim->p, .experiment = sim->experiment, .t_seg = t, .delays = *L,
                    .check = check};
    return st;
}

int nm_sim_system_size(nm_sim *sim)
{
    if (sim == NULL)
        return -1;
    nm_eval ev;
    nm_stim_check check;
    nm_delay_line *L;
    int n = system_open(sim, 0.0, &ev, &check, &L) == NM_OK
                ? sim->model->n_state + nm__delays_n_aug(L) : -1;
    nm__delays_free(L);
    return n;
}

nm_status nm_sim_system_initial(nm_sim *sim, double *y)
{
    if (sim == NULL || y == NULL)
        return NM_ERR_USAGE;
    sim->error[0] = '\0';
    nm_eval ev;
    nm_stim_check check;
    nm_delay_line *L;
    nm_status st = system_open(sim, 0.0, &ev, &check, &L);
    if (st == NM_OK) {
        sim->model->initial(&ev, y);
        nm__delays_start(L, &ev, y, y + sim->model->n_state);
    }
    nm__delays_free(L);
    return st;
}

nm_status nm_sim_system_rhs(nm_sim *sim, double t, const double *y, double *dy)
{
    if (sim == NULL || y == NULL || dy == NULL)
        return NM_ERR_USAGE;
    sim->error[0] = '\0';
    const nm_model *m = sim->model;
    nm_eval ev;
    nm_stim_check check;
    nm_delay_line *L;
    nm_status st = system_open(sim, t, &ev, &check, &L);
    if (st == NM_OK && nm__system_rhs(m, L, &ev, t, y, dy) != 0)
        st = nm__fail(sim, NM_ERR_SOLVER, "the right-hand side failed at t = %g s", t);
    nm__delays_free(L);
    return st;
}

nm_status nm_sim_system_scales(nm_sim *sim, double *scale)
{
    if (sim == NULL || scale == NULL)
        return NM_ERR_USAGE;
    sim->error[0] = '\0';
    const nm_model *m = sim->model;
    nm_eval ev;
    nm_stim_check check;
    nm_delay_line *L;
    nm_status st = system_open(sim, 0.0, &ev, &check, &L);
    for (int i = 0; st == NM_OK && i < m->n_state; i++)
        scale[i] = m->state_scale != NULL ? m->state_scale[i] : 1.0;
    for (int k = 0; st == NM_OK && k < nm__delays_n_aug(L); k++)
        scale[m->n_state + k] = nm__delays_state_scale(L, k);
    nm__delays_free(L);
    return st;
}

/* The derived Jacobian composed with the Padé filters into row-major J. */
static nm_status pade_jacobian(nm_sim *sim, nm_delay_line *L, const nm_eval *ev, double t,
                               const double *y, double *J)
{
    nm_pade_jacobian *P = NULL;
    nm_status st = nm__pade_jacobian_open(sim, L, &P);
    if (st != NM_OK)
        return st;
    size_t n = (size_t)nm__pade_jacobian_size(P);
    double *col_major = malloc(n * n * sizeof *col_major);
    if (col_major == NULL)
        st = nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    else if (nm__pade_jacobian_fill(P, sim->model, L, ev, t, y, col_major) < 0)
        st = nm__fail(sim, NM_ERR_SOLVER, "the derived Jacobian failed at t = %g s", t);
    for (size_t i = 0; st == NM_OK && i < n; i++)
        for (size_t j = 0; j < n; j++)
            J[i * n + j] = col_major[j * n + i];
    free(col_major);
    nm__pade_jacobian_free(P);
    return st;
}

nm_status nm_sim_system_jacobian(nm_sim *sim, double t, const double *y, double *J)
{
    if (sim == NULL || y == NULL || J == NULL)
        return NM_ERR_USAGE;
    sim->error[0] = '\0';
    const nm_model *m = sim->model;
    if (m->n_delay > 0 ? m->jacobian_dv == NULL : m->jacobian == NULL)
        return nm__fail(sim, NM_ERR_USAGE, NM_NO_DERIVED);
    nm_eval ev;
    nm_stim_check check;
    nm_delay_line *L;
    nm_status st = system_open(sim, t, &ev, &check, &L);
    if (st == NM_OK && m->n_delay > 0)
        st = pade_jacobian(sim, L, &ev, t, y, J);
    else if (st == NM_OK && (st = nm__jacobian_entries_check(sim)) == NM_OK
             && nm__derived_dense(m, &ev, t, y, J) != 0)
        st = nm__fail(sim, NM_ERR_SOLVER, "the derived Jacobian failed at t = %g s (or out of memory)", t);
    nm__delays_free(L);
    return st;
}
