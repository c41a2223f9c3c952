/*
 * Analysis at an equilibrium: the steady state (KINSOL, with a settling run
 * as fallback), the linearisation by central differences, eigenvalues
 * (LAPACKE dgeev), the frequency response with delays exact as e^(-jwT)
 * (LAPACKE zgesv), and the low-frequency stiffness of van Soest-style
 * stance models (seed 001, Appendix).
 *
 * Delays at an equilibrium are transparent: x(t - T) = x. For the linear
 * model each delayed value d_i is an input of its own, so that
 *   x' = A0 x + B0 u + F d,   y = C0 x + D0 u + G d,
 *   d  = E(w) (S x + Su u + Sd d),   E = diag(e^(-jw T_i)),
 * which is exact in the frequency domain and, with E = I, gives the DC gain.
 * In Padé mode the augmented system (model and filter states) is assembled
 * from these pieces and the filters' own, known, matrices.
 */
#include <complex.h>
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <kinsol/kinsol.h>
#include <nvector/nvector_serial.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunlinsol/sunlinsol_klu.h>
#include <sunmatrix/sunmatrix_dense.h>
#include <sunmatrix/sunmatrix_sparse.h>

#include "nm_internal.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* Largest scaled residual |f_i| / scale_i (1/s) that counts as rest. */
#define NM_REST_TOL 1e-8
/* Settling run of the fallback, in s. */
#define NM_SETTLE_TIME 30.0

/* An evaluation context at t = 0 with the inputs held (and perturbable). */
typedef struct nm_point {
    nm_sim *sim;
    const nm_model *m;
    nm_eval ev;
    nm_delay_line *L;          /* exact delays, steady (transparent or frozen) */
    double *u;                 /* n_input held values (the override) */
    double *y;                 /* n_signal */
    double *f;                 /* n_state */
    const unsigned char *fixed; /* states held fixed in nm__rest (NULL: none) */
    unsigned char *pinned;     /* fixed, or frozen (x' = 0 whatever x): pinned to pin */
    double *pin;
    nm_sparse *sparse;         /* KINSOL's sparse Jacobian (kinsol_polish), else NULL */
    const double *uscale;      /* ... and the states' scales for its differences */
    nm_derived derived;        /* KINSOL's derived Jacobian (values NULL: differences) */
    double *sample_T;          /* 2 n_sampled: the periods, then the next values (point_rhs) */
} nm_point;

static void point_free(nm_point *pt)
{
    free(pt->pinned);
    free(pt->pin);
    nm__delays_free(pt->L);
    free(pt->u);
    free(pt->y);
    free(pt->f);
    free(pt->sample_T);
}

static double state_scale(const nm_model *m, int i)
{
    double s = m->state_scale != NULL && i < m->n_state ? m->state_scale[i] : 1.0;
    return s > 0.0 && isfinite(s) ? s : 1.0;
}

/* Delay i's typical magnitude (that of its quantity, as a Padé state's). */
static double delay_scale(const nm_model *m, int i)
{
    double s = m->delays[i].scale;
    return s > 0.0 && isfinite(s) ? s : 1.0;
}

/* The held inputs: hold (n_input values, NaN: as bound; NULL: all as bound),
 * the others at the experiment's values at t = 0 (point_hold_inputs); the
 * delays transparent (x(t - T) = x) until nm_linearise freezes them. */
static nm_status point_init(nm_point *pt, nm_sim *sim, const double *hold)
{
    const nm_model *m = sim->model;
    memset(pt, 0, sizeof *pt);
    pt->sim = sim;
    pt->m = m;
    nm_status st = nm__delays_create(sim, NM_DELAY_EXACT, 0, 0.0, &pt->L);
    if (st)
        return st;
    nm__delays_steady(pt->L, NULL);
    size_t ni = m->n_input > 0 ? (size_t)m->n_input : 1;
    size_t ns = m->n_signal > 0 ? (size_t)m->n_signal : 1;
    size_t nf = (size_t)m->n_state + 1;
    pt->u = malloc(ni * sizeof *pt->u);
    pt->y = malloc(ns * sizeof *pt->y);
    pt->f = malloc(nf * sizeof *pt->f);
    pt->sample_T = malloc(((size_t)m->n_sampled * 2 + 1) * sizeof *pt->sample_T);
    if (!pt->u || !pt->y || !pt->f || !pt->sample_T)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    pt->ev.p = sim->p;
    pt->ev.experiment = sim->experiment;
    pt->ev.t_seg = 0.0;
    pt->ev.delays = pt->L;
    for (int i = 0; i < m->n_input; i++)
        pt->u[i] = hold != NULL ? hold[i] : NAN;
    pt->ev.input_override = pt->u;
    return NM_OK;
}

/* u = the inputs' values at t = 0 (where not already held). */
static void point_hold_inputs(nm_point *pt, const double *x)
{
    const nm_model *m = pt->m;
    if (m->n_input == 0 || m->signals_at == NULL)
        return;
    m->signals_at(&pt->ev, 0.0, x, pt->y);
    for (int i = 0; i < m->n_input; i++)
        if (isnan(pt->u[i]))
            pt->u[i] = pt->y[m->n_state + i];
}

/* f = x' at (0, x). A sampled state's rate is (next - x) / T: zero where
 * it is its own next value, which is its rest (and the map's fixed point
 * stable when the map is). */
static void point_rhs(nm_point *pt, const double *x, double *f)
{
    const nm_model *m = pt->m;
    nm__system_rhs(m, pt->L, &pt->ev, 0.0, x, f);
    if (m->n_sampled == 0)
        return;
    double *T = pt->sample_T, *next = pt->sample_T + m->n_sampled;
    m->sample_periods(pt->ev.p, T);
    m->sample_next(&pt->ev, 0.0, x, next);
    for (int i = 0; i < m->n_sampled; i++) {
        int k = m->sampled_states[i];
        f[k] = (next[i] - x[k]) / T[i];
    }
}

static double residual_norm(nm_point *pt, const double *x, int *worst)
{
    point_rhs(pt, x, pt->f);
    double r = 0.0;
    *worst = -1;
    for (int i = 0; i < pt->m->n_state; i++) {
        if (pt->fixed != NULL && pt->fixed[i])
            continue;
        double v = fabs(pt->f[i]) / state_scale(pt->m, i);
        if (!(v <= r)) {
            r = v;
            *worst = i;
            if (isnan(v)) /* the worst there is: a later state's rate must not replace it */
                break;
        }
    }
    return r;
}

/* -------------------------------------------------------------- KINSOL */

static int residual_arrays(double t, double *x, double *f, void *data)
{
    (void)t;
    nm_point *pt = data;
    const nm_model *m = pt->m;
    point_rhs(pt, x, pt->f);
    for (int i = 0; i < m->n_state; i++) {
        /* a pinned state's equation is x_i = pin_i, which keeps J regular */
        f[i] = pt->pinned[i] ? (x[i] - pt->pin[i]) : pt->f[i];
        if (!isfinite(f[i]))
            return 1; /* recoverable: the line search backs off */
    }
    return 0;
}

static int kin_residual(N_Vector u, N_Vector fval, void *data)
{
    return residual_arrays(0.0, N_VGetArrayPointer(u), N_VGetArrayPointer(fval), data);
}

/* The residual's Jacobian by coloured differences (sparse.c), each column's
 * step sqrt(eps) max(|x_j|, its scale), as KINSOL's own differences. */
static int kin_sparse_jacobian(N_Vector u, N_Vector fu, SUNMatrix J, void *data, N_Vector tmp1,
                               N_Vector tmp2)
{
    (void)tmp2;
    nm_point *pt = data;
    nm__sparse_pattern(pt->sparse, SUNSparseMatrix_IndexPointers(J), SUNSparseMatrix_IndexValues(J));
    return nm__sparse_jacobian(pt->sparse, residual_arrays, pt, 0.0, sqrt(DBL_EPSILON),
                               N_VGetArrayPointer(u), N_VGetArrayPointer(fu), pt->uscale,
                               N_VGetArrayPointer(tmp1), SUNSparseMatrix_Data(J));
}

/* The residual's Jacobian from the model's derivatives: at rest each
 * delayed value follows the state (nm_delay_follows), so the entries are
 * the total derivative; a pinned state's row is its own unit row. */
static int kin_derived_jacobian(N_Vector u, N_Vector fu, SUNMatrix J, void *data, N_Vector tmp1,
                                N_Vector tmp2)
{
    (void)fu, (void)tmp1, (void)tmp2;
    nm_point *pt = data;
    double *x = N_VGetArrayPointer(u);
    nm__delays_bind(pt->L, x);
    return nm__derived_fill(&pt->derived, pt->m, &pt->ev, 0.0, x, pt->sparse, J, pt->pinned);
}

static void kin_quiet(int code, const char *module, const char *function, char *msg, void *data)
{
    (void)code, (void)module, (void)function, (void)msg, (void)data;
}

/* Whether KINSOL takes the model's derivatives (1; their storage set up),
 * differences (0: none were generated, or --jacobian differences), or -1
 * when out of memory or a model's entries are wrong. */
static int derived_jacobian(nm_point *pt)
{
    const nm_model *m = pt->m;
    if (m->jacobian == NULL || pt->sim->jacobian == NM_JACOBIAN_DIFFERENCES
        || m->n_sampled > 0) /* (a sampled state's rest equation is not its rate of 0) */
        return 0;
    return nm__derived_open(pt->sim, pt->sparse, 1, &pt->derived) == NM_OK ? 1 : -1;
}

/* Polish x to rest with KINSOL (Newton, line search; dense, or KLU as the
 * solver's runs take it: --linsol; the model's derivatives where it has
 * them, as the solver's runs); 0 on success. */
static int kinsol_polish(nm_point *pt, double *x)
{
    const nm_model *m = pt->m;
    sunindextype n = m->n_state;
    SUNContext ctx = NULL;
    if (SUNContext_Create(NULL, &ctx) != 0)
        return -1;
    char why[128];
    pt->sparse = nm__sparse_wanted(pt->sim, (int)n) ? nm__sparse_create(pt->sim->generated, (int)n,
                                                                        why, sizeof why) : NULL;
    N_Vector u = N_VMake_Serial(n, x, ctx), us = N_VNew_Serial(n, ctx), fs = N_VNew_Serial(n, ctx);
    SUNMatrix J = pt->sparse ? SUNSparseMatrix(n, n, nm__sparse_nnz(pt->sparse), CSC_MAT, ctx)
                             : SUNDenseMatrix(n, n, ctx);
    SUNLinearSolver LS = !u || !J ? NULL : pt->sparse ? SUNLinSol_KLU(u, J, ctx)
                                                      : SUNLinSol_Dense(u, J, ctx);
    if (pt->sparse && J)
        nm__sparse_pattern(pt->sparse, SUNSparseMatrix_IndexPointers(J),
                           SUNSparseMatrix_IndexValues(J));
    void *kin = KINCreate(ctx);
    int flag = -1;
    if (u && us && fs && J && LS && kin) {
        double *a = N_VGetArrayPointer(us), *b = N_VGetArrayPointer(fs);
        for (int i = 0; i < m->n_state; i++) {
            a[i] = 1.0 / state_scale(m, i);
            b[i] = 1.0 / state_scale(m, i);
        }
        pt->uscale = a;
        int derived = derived_jacobian(pt);
        if (derived >= 0 && KINInit(kin, kin_residual, u) == KIN_SUCCESS
            && KINSetUserData(kin, pt) == KIN_SUCCESS
            && KINSetErrHandlerFn(kin, kin_quiet, NULL) == KIN_SUCCESS
            && KINSetLinearSolver(kin, LS, J) == KIN_SUCCESS
            && (derived ? KINSetJacFn(kin, kin_derived_jacobian) == KIN_SUCCESS
                        : pt->sparse == NULL || KINSetJacFn(kin, kin_sparse_jacobian) == KIN_SUCCESS)
            && KINSetFuncNormTol(kin, 0.01 * NM_REST_TOL) == KIN_SUCCESS
            && KINSetScaledStepTol(kin, 1e-15) == KIN_SUCCESS
            && KINSetNumMaxIters(kin, 500) == KIN_SUCCESS)
            flag = KINSol(kin, u, KIN_LINESEARCH, us, fs);
    }
    KINFree(&kin);
    SUNLinSolFree(LS);
    SUNMatDestroy(J);
    N_VDestroy(fs);
    N_VDestroy(us);
    N_VDestroy(u);
    SUNContext_Free(&ctx);
    nm__sparse_free(pt->sparse);
    pt->sparse = NULL;
    pt->uscale = NULL;
    nm__derived_close(&pt->derived);
    return flag >= 0 ? 0 : -1;
}

/* Pin the fixed states and the frozen ones: those whose derivative is zero
 * and stays zero when any state moves (a clamped load), which would make
 * the Jacobian singular; they keep their values. */
static int pin_states(nm_point *pt, const double *x)
{
    const nm_model *m = pt->m;
    int n = m->n_state;
    pt->pinned = calloc((size_t)n + 1, 1);
    pt->pin = malloc(((size_t)n + 1) * sizeof *pt->pin);
    double *xp = malloc(((size_t)n + 1) * sizeof *xp), *f0 = malloc(((size_t)n + 1) * sizeof *f0);
    double *f1 = malloc(((size_t)n + 1) * sizeof *f1);
    if (!pt->pinned || !pt->pin || !xp || !f0 || !f1) {
        free(xp), free(f0), free(f1);
        return -1;
    }
    memcpy(pt->pin, x, (size_t)n * sizeof *x);
    memcpy(xp, x, (size_t)n * sizeof *x);
    point_rhs(pt, x, f1);
    memcpy(f0, f1, (size_t)n * sizeof *f0);
    for (int i = 0; i < n; i++)
        pt->pinned[i] = f0[i] == 0.0;
    for (int j = 0; j < n; j++) {
        xp[j] = x[j] + 1e-3 * state_scale(m, j) + 1e-3 * fabs(x[j]);
        point_rhs(pt, xp, f1);
        xp[j] = x[j];
        for (int i = 0; i < n; i++)
            if (f1[i] != f0[i])
                pt->pinned[i] = 0;
    }
    for (int i = 0; pt->fixed != NULL && i < n; i++)
        pt->pinned[i] |= pt->fixed[i];
    free(xp), free(f0), free(f1);
    return 0;
}

/* Rest from x (in/out): KINSOL, else a settling run polished by KINSOL;
 * info gets the residual and whether the settling run was needed. */
static nm_status rest(nm_point *pt, double *x, nm_rest *info)
{
    nm_sim *sim = pt->sim;
    const nm_model *m = pt->m;
    int worst;
    char settle_failed[NM_ERRLEN] = ""; /* why the settling run stopped, if it did */
    double *trial = malloc((size_t)m->n_state * sizeof *trial);
    if (trial == NULL || pin_states(pt, x) != 0) {
        free(trial);
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    }
    memcpy(trial, x, (size_t)m->n_state * sizeof *trial);
    /* The residual decides, not KINSOL's verdict: from a start already at
     * rest, its line search fails on the rounding noise of f(x). */
    kinsol_polish(pt, trial);
    const double *at_rest = residual_norm(pt, trial, &worst) <= NM_REST_TOL ? trial
                          : residual_norm(pt, x, &worst) <= NM_REST_TOL ? x : NULL;
    if (at_rest != NULL) {
        memmove(x, at_rest, (size_t)m->n_state * sizeof *x);
        info->residual = residual_norm(pt, x, &worst);
        free(trial);
        return NM_OK;
    }
    /* A settling run with the inputs held, then KINSOL from where it ends:
     * Newton from a cold start can stall on the kinks of Hill curves. */
    if (pt->fixed == NULL) {
        /* From x, the delays' declared histories kept (not --start
         * equilibrium, which is what is being found). */
        nm__run_opts settle = {.t_end = NM_SETTLE_TIME, .sample = NM_SETTLE_TIME,
                               .hold_inputs = pt->u, .start_state = x, .final_state = trial};
        nm_status st = nm__sim_run(sim, NULL, NULL, &settle);
        if (st != NM_OK)
            nm__format(settle_failed, sizeof settle_failed, "%s", sim->error);
        if (st == NM_OK) {
            for (int i = 0; i < m->n_state; i++) /* pinned states keep their values */
                if (pt->pinned[i])
                    trial[i] = pt->pin[i];
            kinsol_polish(pt, trial);
            if (residual_norm(pt, trial, &worst) <= NM_REST_TOL) {
                memcpy(x, trial, (size_t)m->n_state * sizeof *x);
                info->residual = residual_norm(pt, x, &worst);
                info->settled = 1;
                free(trial);
                return NM_OK;
            }
        }
    }
    info->residual = residual_norm(pt, trial, &worst);
    free(trial);
    if (worst < 0)
        return nm__fail(sim, NM_ERR_SOLVER, "no equilibrium found: the right-hand side is not "
                        "finite near the initial state");
    if (isnan(info->residual))
        return nm__fail(sim, NM_ERR_SOLVER, "no equilibrium found: the rate of %s (%s) is not "
                        "a number at the last state tried", m->signals[worst].name,
                        m->signals[worst].where);
    if (settle_failed[0] != '\0')
        return nm__fail(sim, NM_ERR_SOLVER, "no equilibrium found: KINSOL found none and the "
                        "settling run stopped (%s)", settle_failed);
    if (pt->fixed != NULL)
        return nm__fail(sim, NM_ERR_SOLVER, "no equilibrium found: after KINSOL the state %s "
                        "(%s) still changes by %.3g of its scale per second",
                        m->signals[worst].name, m->signals[worst].where, info->residual);
    return nm__fail(sim, NM_ERR_SOLVER, "no equilibrium found: after KINSOL and a %g s settling "
                    "run the state %s (%s) still changes by %.3g of its scale per second",
                    NM_SETTLE_TIME, m->signals[worst].name, m->signals[worst].where, info->residual);
}

/* The state that moved most from x0 to x, each move in the state's size
 * (the larger of |x0_i| and its scale): see nm_rest. */
static void rest_moves(const nm_model *m, const double *x0, const double *x, nm_rest *info)
{
    info->state = -1;
    info->moved = 0.0;
    for (int i = 0; i < m->n_state; i++) {
        double move = fabs(x[i] - x0[i]) / fmax(fabs(x0[i]), state_scale(m, i));
        if (move > info->moved) {
            info->moved = move;
            info->state = i;
            info->from = x0[i];
            info->to = x[i];
        }
    }
    info->far = info->moved > NM_REST_FAR;
}

/* nm_equilibrium_rest with the inputs held at hold (as point_init). */
static nm_status equilibrium_rest(nm_sim *sim, const double *hold, double *x, nm_rest *info)
{
    const nm_model *m = sim->model;
    memset(info, 0, sizeof *info);
    info->state = -1;
    double *x0 = malloc(((size_t)m->n_state + 1) * sizeof *x0);
    if (x0 == NULL)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    nm_point pt;
    nm_status st = point_init(&pt, sim, hold);
    if (st == NM_OK) {
        m->initial(&pt.ev, x);
        memcpy(x0, x, (size_t)m->n_state * sizeof *x0);
        point_hold_inputs(&pt, x);
        st = rest(&pt, x, info);
    }
    if (st == NM_OK)
        rest_moves(m, x0, x, info);
    point_free(&pt);
    free(x0);
    return st;
}

nm_status nm_equilibrium_rest(nm_sim *sim, double *x, nm_rest *info)
{
    if (sim == NULL || x == NULL || info == NULL)
        return NM_ERR_USAGE;
    return equilibrium_rest(sim, NULL, x, info);
}

void nm__rest_warn(FILE *f, const nm_model *m, const nm_rest *r, const char *what)
{
    if (!r->far && !r->settled)
        return;
    fprintf(f, "warning: %s at a rest %s%s", what, r->far ? "far from the initial state" : "",
            !r->settled ? "" : r->far ? ", found by a settling run"
            : "found by a settling run (KINSOL did not converge from the initial state)");
    if (r->state >= 0) { /* in the unit the state is declared in */
        double k;
        const char *unit = nm__signal_shown(&m->signals[r->state], &k);
        fprintf(f, ": %s moved from %.6g %s to %.6g %s (%.3g times its size)",
                m->signals[r->state].name, r->from / k, unit, r->to / k, unit, r->moved);
    }
    fputc('\n', f);
}

void nm__rest_json(FILE *f, const nm_model *m, const nm_rest *r)
{
    fprintf(f, "{\"settled\": %s, \"far_from_start\": %s, ", r->settled ? "true" : "false",
            r->far ? "true" : "false");
    if (r->state >= 0)
        fprintf(f, "\"state\": \"%s\", \"unit\": \"%s\", \"from\": %.17g, \"to\": %.17g, "
                "\"moved\": %.6g}", m->signals[r->state].name, m->signals[r->state].unit, r->from,
                r->to, r->moved);
    else
        fprintf(f, "\"state\": null, \"moved\": 0}");
}

nm_status nm_equilibrium(nm_sim *sim, double *x, double *residual)
{
    if (sim == NULL || x == NULL || residual == NULL) /* else info would stay unset */
        return NM_ERR_USAGE;
    nm_rest info;
    nm_status st = nm_equilibrium_rest(sim, x, &info);
    *residual = info.residual;
    return st;
}

/* ------------------------------------------------------- linearisation */

void nm_linear_free(nm_linear *lin)
{
    if (lin == NULL)
        return;
    free(lin->A);
    free(lin->B);
    free(lin->C);
    free(lin->D);
    free(lin->F);
    free(lin->G);
    free(lin->S);
    free(lin->Su);
    free(lin->Sd);
    free(lin->T);
    free(lin->x);
    free(lin->u);
    free(lin->y);
    free(lin->inputs);
    free(lin->outputs);
    free(lin);
}

static double step_for(double v, double scale)
{
    /* A small step, sqrt(eps) of the size: models have kinks exactly at their
     * equilibria (a Hill muscle's force-velocity branches meet at v = 0, with
     * equal slopes but different curvatures), where a central difference is
     * only first-order accurate; and the DC gain of a stiff tendon in series
     * with a soft muscle amplifies Jacobian errors fifty-fold. */
    return 1.5e-8 * fmax(fabs(v), scale);
}

/* Columns of d(f, y)/d(something) by central differences: set(+h), eval,
 * set(-h), eval. eval writes the n_f derivatives and the p outputs. */
typedef struct fd_target {
    nm_point *pt;
    double *x;                 /* n_x, perturbed in place */
    const int *outputs;
    int p;
    const unsigned char *need; /* the lets the outputs need (nm__signals_need) */
} fd_target;

static void eval_f_y(fd_target *t, double *f, double *y)
{
    nm_point *pt = t->pt;
    point_rhs(pt, t->x, f);
    if (t->p > 0) {
        nm__delays_bind(pt->L, t->x);
        nm__signals_at(pt->m, t->need, &pt->ev, 0.0, t->x, pt->y);
        for (int k = 0; k < t->p; k++)
            y[k] = pt->y[t->outputs[k]];
    }
}

/* Column j of [df; dy] for a perturbation of *v by +-h. */
static void fd_column(fd_target *t, double *v, double h, int nf, double *df, int ldf,
                      double *dy, int ldy, int col, double *work)
{
    double keep = *v;
    double *fp = work, *fm = work + nf, *yp = work + 2 * nf, *ym = yp + t->p;
    *v = keep + h;
    eval_f_y(t, fp, yp);
    *v = keep - h;
    eval_f_y(t, fm, ym);
    *v = keep;
    for (int i = 0; i < nf; i++)
        df[(size_t)i * (size_t)ldf + (size_t)col] = (fp[i] - fm[i]) / (2 * h);
    for (int k = 0; k < t->p; k++)
        dy[(size_t)k * (size_t)ldy + (size_t)col] = (yp[k] - ym[k]) / (2 * h);
}

/* The delayed quantities s_i at (x, u) with the inner delays frozen, for
 * the delays marked in which (NULL: all). */
static void eval_sources(nm_point *pt, const double *x, const unsigned char *which, double *s)
{
    for (int i = 0; i < pt->m->n_delay; i++)
        if (which == NULL || which[i])
            s[i] = pt->m->delay_source(&pt->ev, i, 0.0, x);
}

/* which[i] = whether delay i's quantity reads state j (inner 0) or delay j's
 * value (inner 1), as the compiler lists its reads (a superset: a delay's
 * states include its inner delays'); 0 if none does. S and Sd are zero
 * elsewhere, so only these are differenced. */
static int sources_reading(const nm_model *m, int inner, int j, unsigned char *which)
{
    int any = 0;
    for (int i = 0; i < m->n_delay; i++) {
        const nm_delay_info *d = &m->delays[i];
        const int *list = inner ? d->inner : d->states;
        int len = inner ? d->n_inner : d->n_states;
        which[i] = !inner && list == NULL; /* (NULL states: it may read any) */
        for (int k = 0; list != NULL && k < len && !which[i]; k++)
            which[i] = list[k] == j;
        any |= which[i];
    }
    return any;
}

/* out[j] += sum_k g[k] V[k][off + j] for j < len: how a row (of F or G, nd
 * entries g) responds to the columns off.. of V, the delayed values' map. */
static void add_through_delays(const double *g, int nd, const double *V, int cols, int off,
                               int len, double *out)
{
    for (int k = 0; k < nd; k++)
        for (int j = 0; g[k] != 0.0 && j < len; j++)
            out[j] += g[k] * V[(size_t)k * (size_t)cols + (size_t)(off + j)];
}

/* Padé mode: replace A, B, C, D by those of the augmented system, the
 * model's states and then the N filter states of each delay of T > 0 (a
 * delay of 0 has none: its value is its quantity, as in nm_delayed),
 * assembled from the delay-resolved pieces instead of differencing the
 * augmented system again (2 (n + nd N) more right-hand sides). The filters
 * are linear and known (nm__pade_filter), and at rest each passes its
 * quantity (v_i = s_i), so the pieces taken with the delayed values frozen
 * there hold at the augmented system's rest too. With w = (x, z, u):
 *   ds = S dx + Su du + Sd dv,  dv = Cf dz + Dd ds
 * (Cf: the filters' output rows c; Dd_i = d, or 1 for a delay of 0), so
 *   ds = [S, Sd Cf, Su] dw + Sd Dd ds, solved for Q = ds/dw by substitution,
 *   inner delays first (order: the delay line's nesting order; a let's delay is
 *   numbered after a delay that reads it), and dv = V dw, V = Dd Q + [0, Cf, 0];
 *   x' = [A, 0, B] dw + F V dw,  y = [C, 0, D] dw + G V dw,
 *   T_i z_i' = the filter's own rows, plus Q_i dw in its last row.
 * (Substitution rather than dgesv: OpenBLAS's LU of even a 9 x 9 system
 * starts its threads, which tripled the stance optimiser's time.) */
static nm_status pade_augment(nm_sim *sim, nm_linear *lin, const int *order)
{
    int n = lin->n_model, nd = lin->nd, m_in = lin->m, p = lin->p, N = sim->pade_order;
    double a[NM_PADE_MAX], c[NM_PADE_MAX], d;
    nm__pade_filter(N, a, c, &d);
    int *first = malloc((size_t)nd * sizeof *first); /* delay i's first filter state, -1: none */
    double *dd = malloc((size_t)nd * sizeof *dd);
    int nt = n;
    for (int i = 0; first != NULL && i < nd; i++) {
        first[i] = lin->T[i] > 0.0 ? nt : -1;
        nt += lin->T[i] > 0.0 ? N : 0;
    }
    int cols = nt + m_in;
    size_t qsize = (size_t)nd * (size_t)cols + 1;
    double *Q = calloc(qsize, sizeof *Q), *V = calloc(qsize, sizeof *V);
    double *A = calloc((size_t)nt * (size_t)nt + 1, sizeof *A);
    double *B = calloc((size_t)nt * (size_t)m_in + 1, sizeof *B);
    double *C = calloc((size_t)p * (size_t)nt + 1, sizeof *C);
    double *D = calloc((size_t)p * (size_t)m_in + 1, sizeof *D);
    nm_status st = NM_OK;
    if (!first || !dd || !Q || !V || !A || !B || !C || !D)
        st = nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    for (int i = 0; st == NM_OK && i < nd; i++)
        dd[i] = first[i] >= 0 ? d : 1.0;
    for (int i = 0; st == NM_OK && i < nd; i++) {
        double *q = Q + (size_t)i * (size_t)cols;
        const double *sd = lin->Sd + (size_t)i * (size_t)nd;
        memcpy(q, lin->S + (size_t)i * (size_t)n, (size_t)n * sizeof *q);
        for (int j = 0; j < nd; j++)
            for (int k = 0; first[j] >= 0 && k < N; k++)
                q[first[j] + k] = sd[j] * c[k];
        memcpy(q + nt, lin->Su + (size_t)i * (size_t)m_in, (size_t)m_in * sizeof *q);
    }
    for (int k = 0; st == NM_OK && k < nd; k++) { /* Q_i += sum_j Sd_ij Dd_j Q_j */
        int i = order[k];
        double *q = Q + (size_t)i * (size_t)cols;
        for (int j = 0; j < nd; j++) {
            double w = lin->Sd[(size_t)i * (size_t)nd + (size_t)j] * dd[j];
            const double *qj = Q + (size_t)j * (size_t)cols;
            for (int col = 0; w != 0.0 && col < cols; col++)
                q[col] += w * qj[col];
        }
    }
    for (int i = 0; st == NM_OK && i < nd; i++) {
        double *v = V + (size_t)i * (size_t)cols;
        const double *q = Q + (size_t)i * (size_t)cols;
        for (int j = 0; j < cols; j++)
            v[j] = dd[i] * q[j];
        for (int k = 0; first[i] >= 0 && k < N; k++)
            v[first[i] + k] += c[k];
    }
    for (int i = 0; st == NM_OK && i < n; i++) { /* the model's rows */
        double *Ai = A + (size_t)i * (size_t)nt, *Bi = B + (size_t)i * (size_t)m_in;
        const double *Fi = lin->F + (size_t)i * (size_t)nd;
        memcpy(Ai, lin->A + (size_t)i * (size_t)n, (size_t)n * sizeof *Ai);
        memcpy(Bi, lin->B + (size_t)i * (size_t)m_in, (size_t)m_in * sizeof *Bi);
        add_through_delays(Fi, nd, V, cols, 0, nt, Ai);
        add_through_delays(Fi, nd, V, cols, nt, m_in, Bi);
    }
    for (int i = 0; st == NM_OK && i < nd; i++) { /* the filters' rows */
        if (first[i] < 0)
            continue;
        double rate = 1.0 / lin->T[i];
        int last = first[i] + N - 1;
        for (int k = 0; k < N - 1; k++)
            A[(size_t)(first[i] + k) * (size_t)nt + (size_t)(first[i] + k + 1)] = rate;
        const double *q = Q + (size_t)i * (size_t)cols;
        double *Al = A + (size_t)last * (size_t)nt, *Bl = B + (size_t)last * (size_t)m_in;
        for (int j = 0; j < nt; j++)
            Al[j] = rate * q[j];
        for (int k = 0; k < N; k++)
            Al[first[i] + k] -= rate * a[k];
        for (int j = 0; j < m_in; j++)
            Bl[j] = rate * q[nt + j];
    }
    for (int k = 0; st == NM_OK && k < p; k++) { /* the outputs */
        double *Ck = C + (size_t)k * (size_t)nt, *Dk = D + (size_t)k * (size_t)m_in;
        const double *Gk = lin->G + (size_t)k * (size_t)nd;
        memcpy(Ck, lin->C + (size_t)k * (size_t)n, (size_t)n * sizeof *Ck);
        memcpy(Dk, lin->D + (size_t)k * (size_t)m_in, (size_t)m_in * sizeof *Dk);
        add_through_delays(Gk, nd, V, cols, 0, nt, Ck);
        add_through_delays(Gk, nd, V, cols, nt, m_in, Dk);
    }
    if (st == NM_OK) {
        free(lin->A);
        free(lin->B);
        free(lin->C);
        free(lin->D);
        lin->A = A, lin->B = B, lin->C = C, lin->D = D;
        A = B = C = D = NULL;
        lin->n = nt;
        lin->pade_order = N;
    }
    free(first);
    free(dd);
    free(Q);
    free(V);
    free(A);
    free(B);
    free(C);
    free(D);
    return st;
}

const char *nm__linear_state_name(const nm_model *m, int i, char *buf, size_t len)
{
    if (i < m->n_state)
        return m->signals[i].name;
    nm__format(buf, len, "pade.%d", i - m->n_state + 1);
    return buf;
}

/* Every entry of the linear model is finite, or a failure naming the first
 * that is not (a Padé filter of a delay near 0, a division by a param of
 * 0): dgeev had returned NaNs for such an A, which `eig` and `bode`
 * printed with exit status 0. */
static nm_status linear_finite(nm_sim *sim, const nm_linear *lin)
{
    const nm_model *m = sim->model;
    int n = lin->n, nm = lin->n_model, nd = lin->nd, mi = lin->m, p = lin->p;
    const struct {
        const char *name;
        const double *v;
        int rows, cols;
    } mat[] = {{"A", lin->A, n, n},   {"B", lin->B, n, mi},   {"C", lin->C, p, n},
               {"D", lin->D, p, mi},  {"F", lin->F, nm, nd},  {"G", lin->G, p, nd},
               {"S", lin->S, nd, nm}, {"Su", lin->Su, nd, mi}, {"Sd", lin->Sd, nd, nd}};
    for (size_t k = 0; k < sizeof mat / sizeof mat[0]; k++)
        for (int i = 0; i < mat[k].rows; i++)
            for (int j = 0; j < mat[k].cols; j++) {
                double v = mat[k].v[(size_t)i * (size_t)mat[k].cols + (size_t)j];
                if (isfinite(v))
                    continue;
                char rb[32], cb[32], what[160] = "";
                if (k == 0)
                    nm__format(what, sizeof what, " (d %s'/d %s)",
                               nm__linear_state_name(m, i, rb, sizeof rb),
                               nm__linear_state_name(m, j, cb, sizeof cb));
                return nm__fail(sim, NM_ERR_SOLVER, "the linear model at the equilibrium is not "
                                "finite: %s[%d][%d]%s is %s", mat[k].name, i, j, what,
                                isnan(v) ? "nan" : v > 0 ? "inf" : "-inf");
            }
    return NM_OK;
}

nm_status nm_linearise(nm_sim *sim, const int *inputs, int m_in, const int *outputs, int p,
                       nm_linear **out)
{
    if (sim == NULL || out == NULL || m_in < 0 || p < 0)
        return NM_ERR_USAGE;
    *out = NULL;
    const nm_model *m = sim->model;
    int n = m->n_state, nd = m->n_delay;
    for (int k = 0; k < m_in; k++)
        if (inputs[k] < 0 || inputs[k] >= m->n_input)
            return nm__fail(sim, NM_ERR_NAME, "input %d is not an input of the model", inputs[k]);
    for (int k = 0; k < p; k++)
        if (outputs[k] < 0 || outputs[k] >= m->n_signal)
            return nm__fail(sim, NM_ERR_NAME, "output %d is not a signal of the model", outputs[k]);
    nm_linear *lin = calloc(1, sizeof *lin);
    if (lin == NULL)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    lin->n_model = n;
    lin->m = m_in;
    lin->p = p;
    lin->nd = nd;
    lin->x = calloc((size_t)n + 1, sizeof *lin->x);
    lin->u = calloc((size_t)m->n_input + 1, sizeof *lin->u);
    lin->y = calloc((size_t)p + 1, sizeof *lin->y);
    lin->inputs = calloc((size_t)m_in + 1, sizeof *lin->inputs);
    lin->outputs = calloc((size_t)p + 1, sizeof *lin->outputs);
    if (!lin->x || !lin->u || !lin->y || !lin->inputs || !lin->outputs) {
        nm_linear_free(lin);
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    }
    if (m_in > 0) /* inputs and outputs may be NULL when empty */
        memcpy(lin->inputs, inputs, (size_t)m_in * sizeof *inputs);
    if (p > 0)
        memcpy(lin->outputs, outputs, (size_t)p * sizeof *outputs);
    char err[256];
    if ((lin->lapack = nm__lapack_open(err, sizeof err)) == NULL) {
        nm_linear_free(lin);
        return nm__fail(sim, NM_ERR_IO, "%s", err);
    }

    nm_status st = nm_equilibrium_rest(sim, lin->x, &lin->rest);
    nm_point pt;
    int have_pt = 0;
    unsigned char *need = NULL;
    if (st == NM_OK) {
        st = point_init(&pt, sim, NULL);
        have_pt = 1;
    }
    if (st == NM_OK && nm__signals_need(m, outputs, p, &need) < 0)
        st = nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    if (st == NM_OK) {
        point_hold_inputs(&pt, lin->x);
        memcpy(lin->u, pt.u, (size_t)m->n_input * sizeof *lin->u);
        nm__delays_bind(pt.L, lin->x);
        nm__signals_at(m, need, &pt.ev, 0.0, lin->x, pt.y);
        for (int k = 0; k < p; k++)
            lin->y[k] = pt.y[outputs[k]];
    }
    /* The delay-resolved model: delays frozen at their equilibrium values,
     * each delayed value an input of its own. Exact delays keep it so;
     * Padé mode assembles the augmented system from it (pade_augment). */
    int pade = nd > 0 && sim->delay_mode == NM_DELAY_PADE;
    double *frozen = NULL, *work = NULL, *s_p = NULL, *s_m = NULL;
    unsigned char *which = NULL;
    if (st == NM_OK) {
        size_t sz = (size_t)(nd > 0 ? nd : 1);
        frozen = calloc(sz, sizeof *frozen);
        s_p = calloc(sz, sizeof *s_p);
        s_m = calloc(sz, sizeof *s_m);
        which = calloc(sz, 1);
        work = calloc(2 * (size_t)(n + 1) + 2 * (size_t)(p + 1) + 8, sizeof *work);
        lin->A = calloc((size_t)n * (size_t)n + 1, sizeof *lin->A);
        lin->B = calloc((size_t)n * (size_t)m_in + 1, sizeof *lin->B);
        lin->C = calloc((size_t)p * (size_t)n + 1, sizeof *lin->C);
        lin->D = calloc((size_t)p * (size_t)m_in + 1, sizeof *lin->D);
        lin->F = calloc((size_t)n * sz, sizeof *lin->F);
        lin->G = calloc((size_t)(p + 1) * sz, sizeof *lin->G);
        lin->S = calloc(sz * (size_t)(n + 1), sizeof *lin->S);
        lin->Su = calloc(sz * (size_t)(m_in + 1), sizeof *lin->Su);
        lin->Sd = calloc(sz * sz, sizeof *lin->Sd);
        lin->T = calloc(sz, sizeof *lin->T);
        if (!frozen || !s_p || !s_m || !which || !work || !lin->A || !lin->B || !lin->C || !lin->D
            || !lin->F || !lin->G || !lin->S || !lin->Su || !lin->Sd || !lin->T)
            st = nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    }
    if (st == NM_OK) {
        if (nd > 0) {
            eval_sources(&pt, lin->x, NULL, frozen);
            memcpy(lin->T, nm__delays_times(pt.L), (size_t)nd * sizeof *lin->T);
            nm__delays_steady(pt.L, frozen);
        }
        fd_target t = {&pt, lin->x, outputs, p, need};
        lin->n = n;
        for (int j = 0; j < n; j++)
            fd_column(&t, &lin->x[j], step_for(lin->x[j], state_scale(m, j)), n, lin->A, n,
                      lin->C, n, j, work);
        for (int j = 0; j < m_in; j++) {
            double *v = &pt.u[inputs[j]];
            fd_column(&t, v, step_for(*v, 1e-3), n, lin->B, m_in, lin->D, m_in, j, work);
        }
        for (int j = 0; j < nd; j++) { /* F, G: the delayed values as inputs */
            double h = step_for(frozen[j], delay_scale(m, j));
            double *fp = work, *fm = work + n, *yp = work + 2 * n, *ym = yp + p;
            nm__delays_perturb(pt.L, j, h);
            eval_f_y(&t, fp, yp);
            nm__delays_perturb(pt.L, j, -h);
            eval_f_y(&t, fm, ym);
            nm__delays_perturb(pt.L, j, 0.0);
            for (int i = 0; i < n; i++)
                lin->F[(size_t)i * (size_t)nd + (size_t)j] = (fp[i] - fm[i]) / (2 * h);
            for (int k = 0; k < p; k++)
                lin->G[(size_t)k * (size_t)nd + (size_t)j] = (yp[k] - ym[k]) / (2 * h);
        }
        /* S, Su, Sd: how each delayed quantity depends on x, u and inner delays */
        for (int j = 0; j < n && nd > 0; j++) {
            if (!sources_reading(m, 0, j, which))
                continue;
            double keep = lin->x[j], h = step_for(keep, state_scale(m, j));
            lin->x[j] = keep + h;
            eval_sources(&pt, lin->x, which, s_p);
            lin->x[j] = keep - h;
            eval_sources(&pt, lin->x, which, s_m);
            lin->x[j] = keep;
            for (int i = 0; i < nd; i++)
                if (which[i])
                    lin->S[(size_t)i * (size_t)n + (size_t)j] = (s_p[i] - s_m[i]) / (2 * h);
        }
        for (int j = 0; j < m_in && nd > 0; j++) {
            double *v = &pt.u[inputs[j]], keep = *v, h = step_for(keep, 1e-3);
            *v = keep + h;
            eval_sources(&pt, lin->x, NULL, s_p);
            *v = keep - h;
            eval_sources(&pt, lin->x, NULL, s_m);
            *v = keep;
            for (int i = 0; i < nd; i++)
                lin->Su[(size_t)i * (size_t)m_in + (size_t)j] = (s_p[i] - s_m[i]) / (2 * h);
        }
        for (int j = 0; j < nd; j++) {
            if (!sources_reading(m, 1, j, which))
                continue;
            double h = step_for(frozen[j], delay_scale(m, j));
            nm__delays_perturb(pt.L, j, h);
            eval_sources(&pt, lin->x, which, s_p);
            nm__delays_perturb(pt.L, j, -h);
            eval_sources(&pt, lin->x, which, s_m);
            nm__delays_perturb(pt.L, j, 0.0);
            for (int i = 0; i < nd; i++)
                if (which[i])
                    lin->Sd[(size_t)i * (size_t)nd + (size_t)j] = (s_p[i] - s_m[i]) / (2 * h);
        }
    }
    if (st == NM_OK && pade)
        st = pade_augment(sim, lin, nm__delays_inner_first(pt.L));
    if (st == NM_OK)
        st = linear_finite(sim, lin);
    if (have_pt)
        point_free(&pt);
    free(need);
    free(frozen);
    free(s_p);
    free(s_m);
    free(which);
    free(work);
    if (st != NM_OK) {
        nm_linear_free(lin);
        return st;
    }
    *out = lin;
    return NM_OK;
}

/* ------------------------------------------------------------ eigenvalues */

nm_status nm_eigen(const nm_linear *lin, double *re, double *im, double *vr)
{
    int n = lin->n;
    if (n == 0)
        return NM_OK;
    double *a = malloc((size_t)n * (size_t)n * sizeof *a);
    if (a == NULL)
        return NM_ERR_MEMORY;
    memcpy(a, lin->A, (size_t)n * (size_t)n * sizeof *a);
    lapack_int info = nm__dgeev(lin->lapack, n, a, re, im, vr);
    free(a);
    return info == 0 ? NM_OK : NM_ERR_SOLVER;
}

/* ------------------------------------------------------ frequency response */

int nm_linear_frozen(const nm_linear *lin, int i)
{
    int n = lin->n, m = lin->m, nd = lin->pade_order == 0 ? lin->nd : 0;
    for (int j = 0; j < n; j++)
        if (lin->A[(size_t)i * (size_t)n + (size_t)j] != 0.0)
            return 0;
    for (int j = 0; j < m; j++)
        if (lin->B[(size_t)i * (size_t)m + (size_t)j] != 0.0)
            return 0;
    for (int k = 0; k < nd; k++)
        if (lin->F[(size_t)i * (size_t)nd + (size_t)k] != 0.0)
            return 0;
    return 1;
}

/* d = (I - E Sd)^-1 E [S Su] over the columns of [x u]: the delayed values'
 * linear response, as a (nd x (n + m)) complex matrix (NULL without delays). */
static nm_status delayed_map(const nm_linear *lin, double w, double complex *dmap)
{
    int nd = lin->nd, n = lin->n_model, m = lin->m, cols = n + m;
    double complex *M = malloc((size_t)nd * (size_t)nd * sizeof *M);
    lapack_int *ipiv = malloc((size_t)nd * sizeof *ipiv);
    if (M == NULL || ipiv == NULL) {
        free(M);
        free(ipiv);
        return NM_ERR_MEMORY;
    }
    for (int i = 0; i < nd; i++) {
        double complex e = cexp(-I * w * lin->T[i]);
        for (int j = 0; j < nd; j++)
            M[(size_t)i * (size_t)nd + (size_t)j] =
                (i == j ? 1.0 : 0.0) - e * lin->Sd[(size_t)i * (size_t)nd + (size_t)j];
        for (int j = 0; j < n; j++)
            dmap[(size_t)i * (size_t)cols + (size_t)j] = e * lin->S[(size_t)i * (size_t)n + (size_t)j];
        for (int j = 0; j < m; j++)
            dmap[(size_t)i * (size_t)cols + (size_t)(n + j)] = e * lin->Su[(size_t)i * (size_t)m + (size_t)j];
    }
    lapack_int info = nm__zgesv(lin->lapack, nd, cols, (lapack_complex_double *)M, ipiv,
                                (lapack_complex_double *)dmap);
    free(M);
    free(ipiv);
    return info == 0 ? NM_OK : NM_ERR_SOLVER;
}

nm_status nm_frequency_response(const nm_linear *lin, int in, int out, double f_hz,
                                double complex *h)
{
    int n = lin->n, m = lin->m, p = lin->p;
    if (in < 0 || in >= m || out < 0 || out >= p)
        return NM_ERR_USAGE;
    double w = 2.0 * M_PI * f_hz;
    int exact = lin->pade_order == 0 && lin->nd > 0;
    int nd = exact ? lin->nd : 0, cols = n + m;
    double complex *K = malloc((size_t)n * (size_t)n * sizeof *K);
    double complex *rhs = malloc((size_t)n * sizeof *rhs);
    double complex *dmap = nd > 0 ? malloc((size_t)nd * (size_t)cols * sizeof *dmap) : NULL;
    lapack_int *ipiv = malloc((size_t)n * sizeof *ipiv);
    nm_status st = (K && rhs && ipiv && (nd == 0 || dmap)) ? NM_OK : NM_ERR_MEMORY;
    if (st == NM_OK && nd > 0)
        st = delayed_map(lin, w, dmap);
    if (st == NM_OK) {
        /* (jw I - A - F dmap_x) x = (B + F dmap_u) u, u = e_in */
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) {
                double complex a = lin->A[(size_t)i * (size_t)n + (size_t)j];
                for (int k = 0; k < nd; k++)
                    a += lin->F[(size_t)i * (size_t)nd + (size_t)k] * dmap[(size_t)k * (size_t)cols + (size_t)j];
                K[(size_t)i * (size_t)n + (size_t)j] = (i == j ? I * w : 0.0) - a;
            }
            double complex b = lin->B[(size_t)i * (size_t)m + (size_t)in];
            for (int k = 0; k < nd; k++)
                b += lin->F[(size_t)i * (size_t)nd + (size_t)k] * dmap[(size_t)k * (size_t)cols + (size_t)(n + in)];
            rhs[i] = b;
        }
        /* A frozen state (x' = 0 whatever x and u: a clamped load) keeps its
         * value; at DC its row would leave K singular. */
        for (int i = 0; w == 0.0 && i < n; i++)
            if (nm_linear_frozen(lin, i)) {
                for (int j = 0; j < n; j++)
                    K[(size_t)i * (size_t)n + (size_t)j] = (i == j);
                rhs[i] = 0.0;
            }
        if (n > 0 && nm__zgesv(lin->lapack, n, 1, (lapack_complex_double *)K, ipiv,
                               (lapack_complex_double *)rhs) != 0)
            st = NM_ERR_SOLVER;
    }
    if (st == NM_OK) {
        double complex y = lin->D[(size_t)out * (size_t)m + (size_t)in];
        for (int k = 0; k < nd; k++)
            y += lin->G[(size_t)out * (size_t)nd + (size_t)k] * dmap[(size_t)k * (size_t)cols + (size_t)(n + in)];
        for (int j = 0; j < n; j++) {
            double complex c = lin->C[(size_t)out * (size_t)n + (size_t)j];
            for (int k = 0; k < nd; k++)
                c += lin->G[(size_t)out * (size_t)nd + (size_t)k] * dmap[(size_t)k * (size_t)cols + (size_t)j];
            y += c * rhs[j];
        }
        *h = y;
    }
    free(K);
    free(rhs);
    free(dmap);
    free(ipiv);
    return st;
}

/* ---------------------------------------------------------------- stiffness */

nm_status nm_linear_dc(const nm_linear *lin, double *A, double *C)
{
    int n = lin->n, p = lin->p, nd = lin->pade_order == 0 ? lin->nd : 0;
    memcpy(A, lin->A, (size_t)n * (size_t)n * sizeof *A);
    memcpy(C, lin->C, (size_t)p * (size_t)n * sizeof *C);
    if (nd == 0)
        return NM_OK;
    /* d = (I - Sd)^-1 S x at DC (e^0 = 1) */
    double *M = malloc((size_t)nd * (size_t)nd * sizeof *M);
    double *X = malloc((size_t)nd * (size_t)n * sizeof *X);
    lapack_int *ipiv = malloc((size_t)nd * sizeof *ipiv);
    nm_status st = (M && X && ipiv) ? NM_OK : NM_ERR_MEMORY;
    if (st == NM_OK) {
        for (int i = 0; i < nd; i++)
            for (int j = 0; j < nd; j++)
                M[(size_t)i * (size_t)nd + (size_t)j] = (i == j) - lin->Sd[(size_t)i * (size_t)nd + (size_t)j];
        memcpy(X, lin->S, (size_t)nd * (size_t)n * sizeof *X);
        if (nm__dgesv(lin->lapack, nd, n, M, ipiv, X) != 0)
            st = NM_ERR_SOLVER;
    }
    for (int i = 0; st == NM_OK && i < n; i++)
        for (int j = 0; j < n; j++)
            for (int k = 0; k < nd; k++)
                A[(size_t)i * (size_t)n + (size_t)j] += lin->F[(size_t)i * (size_t)nd + (size_t)k] * X[(size_t)k * (size_t)n + (size_t)j];
    for (int i = 0; st == NM_OK && i < p; i++)
        for (int j = 0; j < n; j++)
            for (int k = 0; k < nd; k++)
                C[(size_t)i * (size_t)n + (size_t)j] += lin->G[(size_t)i * (size_t)nd + (size_t)k] * X[(size_t)k * (size_t)n + (size_t)j];
    free(M);
    free(X);
    free(ipiv);
    return st;
}

/* nm_rest_with_fixed with the inputs held at hold (as point_init). */
static nm_status rest_with_fixed(nm_sim *sim, const double *hold, const unsigned char *fixed,
                                 double *x, double *residual)
{
    nm_point pt;
    nm_status st = point_init(&pt, sim, hold);
    nm_rest info = {0};
    if (st == NM_OK) {
        pt.fixed = fixed;
        point_hold_inputs(&pt, x);
        st = rest(&pt, x, &info);
    }
    *residual = info.residual;
    point_free(&pt);
    return st;
}

nm_status nm_rest_with_fixed(nm_sim *sim, const unsigned char *fixed, double *x, double *residual)
{
    return rest_with_fixed(sim, NULL, fixed, x, residual);
}

/* nm_rest_signals with the inputs held at hold (as point_init). */
static nm_status rest_signals(nm_sim *sim, const double *hold, const double *x, double *u,
                              double *y)
{
    const nm_model *m = sim->model;
    nm_point pt;
    nm_status st = point_init(&pt, sim, hold);
    if (st == NM_OK) {
        point_hold_inputs(&pt, x);
        nm__delays_bind(pt.L, x);
        m->signals_at(&pt.ev, 0.0, x, y);
        if (u != NULL)
            memcpy(u, pt.u, (size_t)m->n_input * sizeof *u);
    }
    point_free(&pt);
    return st;
}

nm_status nm_rest_signals(nm_sim *sim, const double *x, double *u, double *y)
{
    return rest_signals(sim, NULL, x, u, y);
}

/* The signals `outputs` at rest with the inputs held at u (n_input values,
 * NaN as bound) and, if fixed != NULL, the states marked there held at x. */
static nm_status rest_outputs(nm_sim *sim, const double *u, const unsigned char *fixed, double *x,
                              const int *outputs, int no, double *values)
{
    const nm_model *m = sim->model;
    double *y = malloc(((size_t)m->n_signal + 1) * sizeof *y);
    if (y == NULL)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    double residual;
    nm_rest info;
    nm_status st = fixed ? rest_with_fixed(sim, u, fixed, x, &residual)
                         : equilibrium_rest(sim, u, x, &info);
    if (st == NM_OK)
        st = rest_signals(sim, u, x, NULL, y);
    for (int k = 0; st == NM_OK && k < no; k++)
        values[k] = y[outputs[k]];
    free(y);
    return st;
}

nm_status nm_static_stiffness(nm_sim *sim, const nm_linear *lin, const int *positions, int np,
                              const unsigned char *clamp, double delta, const int *outputs, int no,
                              double *K)
{
    const nm_model *m = sim->model;
    int n = m->n_state;
    double *u = malloc(((size_t)m->n_input + 1) * sizeof *u);
    double *x = malloc(((size_t)n + 1) * sizeof *x);
    double *y0 = malloc(((size_t)no + 1) * sizeof *y0), *y1 = malloc(((size_t)no + 1) * sizeof *y1);
    nm_status st = (u && x && y0 && y1) ? NM_OK : nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    for (int j = 0; st == NM_OK && j < np; j++) {
        int is_input = positions[j] >= n;
        memcpy(u, lin->u, (size_t)m->n_input * sizeof *u);
        memcpy(x, lin->x, (size_t)n * sizeof *x);
        st = rest_outputs(sim, u, is_input ? NULL : clamp, x, outputs, no, y0);
        if (st != NM_OK)
            break;
        memcpy(x, lin->x, (size_t)n * sizeof *x);
        if (is_input)
            u[positions[j] - n] += delta;
        else
            x[positions[j]] += delta;
        st = rest_outputs(sim, u, is_input ? NULL : clamp, x, outputs, no, y1);
        for (int i = 0; st == NM_OK && i < no; i++)
            K[(size_t)i * (size_t)np + (size_t)j] = (y1[i] - y0[i]) / delta;
    }
    free(u);
    free(x);
    free(y0);
    free(y1);
    return st;
}

/* ------------------------------------------------------- a clamped point */

/* The system of a rest with a point held: the states and the three load
 * params are the unknowns; the equations are x' = 0 (a pinned state's
 * x = pin) and the point's position = target. */
typedef struct clamp_system {
    nm_point *pt;
    const int *pos, *load;
    const double *target;
    int held[3], n_held;       /* the directions the point can move in (a planar model's two) */
    unsigned char *need;       /* the lets pos needs (nm__signals_need) */
} clamp_system;

static int clamp_residual(N_Vector z, N_Vector r, void *data)
{
    clamp_system *c = data;
    nm_point *pt = c->pt;
    const nm_model *m = pt->m;
    double *zz = N_VGetArrayPointer(z), *rr = N_VGetArrayPointer(r);
    int n = m->n_state;
    for (int k = 0; k < c->n_held; k++)
        pt->sim->p[c->load[c->held[k]]] = zz[n + k];
    point_rhs(pt, zz, pt->f);
    nm__signals_at(m, c->need, &pt->ev, 0.0, zz, pt->y);
    for (int i = 0; i < n; i++)
        rr[i] = pt->pinned[i] ? zz[i] - pt->pin[i] : pt->f[i];
    for (int k = 0; k < c->n_held; k++)
        rr[n + k] = pt->y[c->pos[c->held[k]]] - c->target[c->held[k]];
    for (int i = 0; i < n + c->n_held; i++)
        if (!isfinite(rr[i]))
            return 1; /* recoverable: the line search backs off */
    return 0;
}

/* The directions the states move the point in (by differences of its
 * position over each state): a planar model's point cannot move out of its
 * plane, and holding it there would make the system singular. */
static nm_status clamp_directions(clamp_system *c, const double *x)
{
    nm_point *pt = c->pt;
    const nm_model *m = pt->m;
    double *xp = malloc(((size_t)m->n_state + 1) * sizeof *xp), p0[3], moves[3] = {0, 0, 0};
    if (xp == NULL)
        return nm__fail(pt->sim, NM_ERR_MEMORY, "out of memory");
    memcpy(xp, x, (size_t)m->n_state * sizeof *xp);
    nm__signals_at(m, c->need, &pt->ev, 0.0, xp, pt->y);
    for (int k = 0; k < 3; k++)
        p0[k] = pt->y[c->pos[k]];
    for (int j = 0; j < m->n_state; j++) {
        xp[j] = x[j] + 1e-3 * state_scale(m, j) + 1e-3 * fabs(x[j]);
        nm__signals_at(m, c->need, &pt->ev, 0.0, xp, pt->y);
        xp[j] = x[j];
        for (int k = 0; k < 3; k++)
            moves[k] = fmax(moves[k], fabs(pt->y[c->pos[k]] - p0[k]));
    }
    double most = fmax(moves[0], fmax(moves[1], moves[2]));
    for (int k = 0; k < 3; k++)
        if (moves[k] > 1e-9 * most && moves[k] > 0.0)
            c->held[c->n_held++] = k;
    free(xp);
    return NM_OK;
}

nm_status nm_clamped_rest(nm_sim *sim, const int pos[3], const int load[3], const double target[3],
                          double *x, double force[3], double *residual, unsigned char moves[3])
{
    if (sim == NULL || pos == NULL || load == NULL || target == NULL || x == NULL || force == NULL
        || residual == NULL)
        return NM_ERR_USAGE;
    const nm_model *m = sim->model;
    const sunindextype n = m->n_state;
    nm_point pt;
    nm_status st = point_init(&pt, sim, NULL);
    double kept[3];
    for (int k = 0; k < 3; k++)
        kept[k] = sim->p[load[k]];
    clamp_system c = {&pt, pos, load, target, {0, 0, 0}, 0, NULL};
    SUNContext ctx = NULL;
    if (st == NM_OK && (SUNContext_Create(NULL, &ctx) != 0 || pin_states(&pt, x) != 0
                        || nm__signals_need(m, pos, 3, &c.need) < 0))
        st = nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    if (st == NM_OK)
        st = clamp_directions(&c, x);
    for (int k = 0; moves != NULL && k < 3; k++)
        moves[k] = c.n_held > 0 && (c.held[0] == k || (c.n_held > 1 && c.held[1] == k)
                                    || (c.n_held > 2 && c.held[2] == k));
    const sunindextype nz = n + c.n_held;
    N_Vector z = NULL, us = NULL, fs = NULL, r = NULL;
    SUNMatrix J = NULL;
    SUNLinearSolver LS = NULL;
    void *kin = NULL;
    if (st == NM_OK) {
        point_hold_inputs(&pt, x);
        z = N_VNew_Serial(nz, ctx), us = N_VNew_Serial(nz, ctx), fs = N_VNew_Serial(nz, ctx);
        r = N_VNew_Serial(nz, ctx);
        J = SUNDenseMatrix(nz, nz, ctx);
        LS = z && J ? SUNLinSol_Dense(z, J, ctx) : NULL;
        kin = KINCreate(ctx);
        if (!z || !us || !fs || !r || !J || !LS || !kin)
            st = nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    }
    if (st == NM_OK) {
        double *zz = N_VGetArrayPointer(z), *a = N_VGetArrayPointer(us), *b = N_VGetArrayPointer(fs);
        memcpy(zz, x, (size_t)n * sizeof *zz);
        /* each equation in the size of its residual at the start, at least
         * its state's scale: a limb's accelerations (1e4 rad/s^2 when its
         * point is let go) and its fibres' rates differ by orders */
        for (int k = 0; k < c.n_held; k++)
            zz[n + k] = kept[c.held[k]];
        clamp_residual(z, fs, &c);
        for (int i = 0; i < n; i++) {
            a[i] = 1.0 / state_scale(m, i);
            b[i] = 1.0 / fmax(state_scale(m, i), fabs(b[i]));
        }
        for (int k = 0; k < c.n_held; k++) {
            zz[n + k] = kept[c.held[k]];
            a[n + k] = 1.0;   /* a load's scale: 1 N */
            b[n + k] = 1e3;   /* a position's: 1 mm */
        }
        /* differences for the whole system (a small dense one: states and three loads) */
        if (KINInit(kin, clamp_residual, z) == KIN_SUCCESS && KINSetUserData(kin, &c) == KIN_SUCCESS
            && KINSetErrHandlerFn(kin, kin_quiet, NULL) == KIN_SUCCESS
            && KINSetLinearSolver(kin, LS, J) == KIN_SUCCESS
            && KINSetFuncNormTol(kin, 0.01 * NM_REST_TOL) == KIN_SUCCESS
            && KINSetScaledStepTol(kin, 1e-15) == KIN_SUCCESS
            && KINSetNumMaxIters(kin, 500) == KIN_SUCCESS)
        {
            /* From a start on a kink (a slack tendon, a reflex at its
             * threshold) the first Newton direction may not descend: then
             * again from the start nudged off it by 1e-6 of each unknown's
             * scale, each time the other way. */
            int flag = KINSol(kin, z, KIN_LINESEARCH, us, fs);
            for (int retry = 1; flag < 0 && retry <= 4; retry++) {
                memcpy(zz, x, (size_t)n * sizeof *zz);
                for (int k = 0; k < c.n_held; k++)
                    zz[n + k] = kept[c.held[k]];
                for (sunindextype i = 0; i < nz; i++)
                    zz[i] += (retry % 2 ? 1e-6 : -1e-6) * retry / a[i];
                flag = KINSol(kin, z, KIN_LINESEARCH, us, fs);
            }
        }
        /* the residual decides (as rest()): each state's rate in its scale or
         * in its rate at the start, whichever is larger (a held limb's
         * accelerations fall from 1e4 rad/s^2 to 1e-4), the point in m */
        int bad = clamp_residual(z, r, &c);
        double *rr = N_VGetArrayPointer(r), worst = 0.0, miss = 0.0;
        for (int i = 0; i < n; i++)
            worst = fmax(worst, fabs(rr[i]) * b[i]);
        for (int k = 0; k < 3; k++) /* (the directions not held: where the point is) */
            miss = fmax(miss, fabs(pt.y[pos[k]] - target[k]));
        *residual = worst;
        if (bad || !(worst <= NM_REST_TOL) || !(miss <= 1e-9))
            st = nm__fail(sim, NM_ERR_SOLVER, "no rest with the point held at (%g, %g, %g) m: "
                          "the states still change by %.3g of their scale per second and the "
                          "point is %.3g m off", target[0], target[1], target[2], worst, miss);
        else {
            memcpy(x, zz, (size_t)n * sizeof *x);
            for (int k = 0; k < 3; k++)
                force[k] = kept[k];
            for (int k = 0; k < c.n_held; k++)
                force[c.held[k]] = zz[n + k];
        }
    }
    for (int k = 0; k < 3; k++)
        sim->p[load[k]] = kept[k];
    KINFree(&kin);
    SUNLinSolFree(LS);
    SUNMatDestroy(J);
    N_VDestroy(z);
    N_VDestroy(us);
    N_VDestroy(fs);
    N_VDestroy(r);
    if (ctx != NULL)
        SUNContext_Free(&ctx);
    free(c.need);
    point_free(&pt);
    return st;
}
