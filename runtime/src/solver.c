/*
 * nm_sim_run: the time stepper (stepper.c: CVODE's BDF or ARKODE's
 * ESDIRK, Newton with dense LU or KLU; or ARKODE's explicit RK) over the
 * continuity segments between
 * stimulus breakpoints, sampling by the stepper's own interpolation, exact
 * delays' steps past the shortest delay under control (control_reach), and
 * a one-line diagnosis when the solver gives up. CVODE's names below stand
 * for ARKODE's equivalents too.
 */
#include <errno.h>
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunlinsol/sunlinsol_klu.h>
#include <sunmatrix/sunmatrix_dense.h>
#include <sunmatrix/sunmatrix_sparse.h>

#include "nm_internal.h"

/* CVODE's default of 500 steps per output interval is too few for a stiff
 * model sampled sparsely; a real stall is still caught (CV_TOO_MUCH_WORK). */
#define NM_MAX_STEPS 50000L
/* Error-test failures allowed in one step (CVODE: 7), each cutting h by up to 10. */
#define NM_MAX_ERR_FAILS 20
/* --method auto (choose_method). */
#define NM_AUTO_WINDOW 0.5
#define NM_AUTO_SPACING 0.01
#define NM_AUTO_MIN 20
/* ... and there the explicit method rather than ESDIRK when the model's
 * fastest rate at the start (the derived Jacobian's spectral radius, by
 * power iteration, in states scaled by their magnitudes) times the
 * breakpoints' mean spacing is within this (Dormand-Prince 5(4) is stable
 * to about 3.3 on the negative real axis), for up to NM_AUTO_ERK_MAX states. */
#define NM_AUTO_ERK_REACH 2.0
#define NM_AUTO_ERK_MAX 256
/* The extrapolated past's error allowed, in CVODE's weighted norm. */
#define NM_EXTRAPOLATION_TOL 0.5
/* Derivatives kept of a step for the delays: CVODE's BDF order 5, + 1. */
#define NM_DKY 6

/* Passed to sun_check for a constructor that returned NULL. */
#define NM_SUN_NULL INT_MIN

typedef struct nm_run {
    nm_sim *sim;
    const nm_model *model;
    const double *start_state; /* n_state to start from; NULL: the model's initial values */
    nm_eval ev;
    double t_fail_hint;        /* last time we asked CVODE for, if it cannot tell */
    nm_stim_check check;       /* the run's end, and why a stimulus's arguments are wrong */
    long rows;                 /* written so far */
    double t_row;              /* the last one's t */
    nm_delay_line *delays;     /* NULL when the model has no delays */
    int n_solve;               /* model states + Padé filter states */
    int record_steps;          /* exact delays: step one at a time, keep each polynomial */
    double t_step_prev;        /* end of the step before the last (oldest lookup time) */
    double t_min_delay;        /* the shortest positive delay (exact mode), else HUGE_VAL */
    double reach;              /* how far a step may extrapolate the past (control_reach) */
    double t_stop, t_after;    /* the stepper's stop time, and the one after it */
    /* break_after's last answers (stop_after asks ahead what next_break
     * asks next): after brk_t[k], brk_b[k], a kink if brk_kink[k]; live
     * changes clear them (brk_n = 0). */
    int brk_n, brk_next;
    double brk_t[2], brk_b[2];
    int brk_kink[2];
    nm_method method;          /* the stepper chosen for this run (choose_method) */
    /* SUNDIALS objects, created in this order and freed in reverse. */
    SUNContext ctx;
    N_Vector y, ele, ewt;
    N_Vector col_scale;        /* KLU with Padé filters: each state's typical magnitude */
    N_Vector *dky;              /* derivatives 0..5 at a step's end, for the delays */
    /* While dky_q >= 0: dky[0..dky_q] are the last step's derivatives at
     * its end dky_t, and a sample in (dky_from, dky_t] is their Taylor
     * polynomial (CVODE's own interpolant, without a CVodeGetDky call per
     * sample). */
    int dky_q;
    double dky_from, dky_t;
    N_Vector y_last, y_prev;   /* exact delays: the state at the last stored step's end, and
                                  at the one before's (have_prev: set) */
    int have_prev;
    SUNMatrix A;
    SUNLinearSolver LS;
    nm_sparse *sparse;         /* the Jacobian's pattern with KLU; NULL: dense */
    nm_derived derived;        /* the model's derived Jacobian (values NULL: differences) */
    nm_pade_jacobian *pade_jac; /* with Padé delays: the derived one composed with the filters */
    nm_stepper *stepper;       /* CVODE BDF or ARKODE ESDIRK (stepper.c) */
    nm_stats stats;            /* the stepper's counters are filled in at the end (count_work) */
    double t_start;            /* wall clock at the run's start */
    char cvode_msg[512];       /* CVODE's last error message, from its handler */
    /* The last derivative found not finite (bad_rate: its state, -1: none),
     * for the failure message: a solver says only that the right-hand side
     * failed. */
    int bad_rate;
    double bad_rate_value, bad_rate_t;
    /* Recording. */
    int n_record;
    int *record;
    unsigned char *need;       /* the lets the recorded signals need (NULL: all) */
    const char **names, **units;
    double *signals, *values;
    /* Live inputs (nm_sim_run_live; all NULL/0 without): the run's own
     * inputs, params and their given flags, which the controller changes
     * at a stop, and whether it has asked for one. */
    const nm_live *live;
    double *live_input, *live_p;
    unsigned char *live_given;
    int live_waiting;
    double *sample_T;          /* 3 n_sampled: the periods, the next values and the last
                                  sample index taken (apply_samples) */
} nm_run;

/* ------------------------------------------------------- checking SUNDIALS */

static const char *cv_flag_name(int flag)
{
    switch (flag) {
    case CV_TOO_MUCH_WORK: return "CV_TOO_MUCH_WORK";
    case CV_TOO_MUCH_ACC: return "CV_TOO_MUCH_ACC";
    case CV_ERR_FAILURE: return "CV_ERR_FAILURE";
    case CV_CONV_FAILURE: return "CV_CONV_FAILURE";
    case CV_LINIT_FAIL: return "CV_LINIT_FAIL";
    case CV_LSETUP_FAIL: return "CV_LSETUP_FAIL";
    case CV_LSOLVE_FAIL: return "CV_LSOLVE_FAIL";
    case CV_RHSFUNC_FAIL: return "CV_RHSFUNC_FAIL";
    case CV_FIRST_RHSFUNC_ERR: return "CV_FIRST_RHSFUNC_ERR";
    case CV_REPTD_RHSFUNC_ERR: return "CV_REPTD_RHSFUNC_ERR";
    case CV_UNREC_RHSFUNC_ERR: return "CV_UNREC_RHSFUNC_ERR";
    case CV_RTFUNC_FAIL: return "CV_RTFUNC_FAIL";
    case CV_NLS_INIT_FAIL: return "CV_NLS_INIT_FAIL";
    case CV_NLS_SETUP_FAIL: return "CV_NLS_SETUP_FAIL";
    case CV_CONSTR_FAIL: return "CV_CONSTR_FAIL";
    case CV_NLS_FAIL: return "CV_NLS_FAIL";
    case CV_MEM_FAIL: return "CV_MEM_FAIL";
    case CV_MEM_NULL: return "CV_MEM_NULL";
    case CV_ILL_INPUT: return "CV_ILL_INPUT";
    case CV_NO_MALLOC: return "CV_NO_MALLOC";
    case CV_BAD_K: return "CV_BAD_K";
    case CV_BAD_T: return "CV_BAD_T";
    case CV_BAD_DKY: return "CV_BAD_DKY";
    case CV_TOO_CLOSE: return "CV_TOO_CLOSE";
    case CV_VECTOROP_ERR: return "CV_VECTOROP_ERR";
    case CV_CONTEXT_ERR: return "CV_CONTEXT_ERR";
    default: return NULL;
    }
}

static void solver_failure(nm_run *r, const char *reason);

/*
 * The one place a SUNDIALS return value is looked at (cf. check_retval in the
 * SUNDIALS examples): >= 0 is success (CV_TSTOP_RETURN, warnings); otherwise
 * the status, and a message naming the function, the flag and CVODE's text.
 * CVodeSetLinearSolver returns CVLS_* codes and SUNContext_Create plain ints,
 * whose names the CV_* table would get wrong, so they show as numbers.
 */
static nm_status sun_check(nm_run *r, int retval, const char *function)
{
    if (retval >= 0)
        return NM_OK;
    if (retval == NM_SUN_NULL)
        return nm__fail(r->sim, NM_ERR_MEMORY, "%s failed: out of memory", function);
    int cv_codes = strncmp(function, "CVode", 5) == 0 && strcmp(function, "CVodeSetLinearSolver") != 0;
    int ark_codes = (strncmp(function, "ARKStep", 7) == 0
                     && strcmp(function, "ARKStepSetLinearSolver") != 0)
                    || strncmp(function, "ERKStep", 7) == 0;
    const char *flag = cv_codes ? cv_flag_name(retval) : ark_codes ? nm__ark_flag_name(retval) : NULL;
    char reason[700];
    if (flag != NULL)
        nm__format(reason, sizeof reason, "%s", flag);
    else
        nm__format(reason, sizeof reason, "return code %d", retval);
    if (r->cvode_msg[0] != '\0') {
        size_t used = strlen(reason);
        nm__format(reason + used, sizeof reason - used, ": %s", r->cvode_msg);
    }
    if (strcmp(function, "CVode") == 0 || strcmp(function, "ARKStepEvolve") == 0
        || strcmp(function, "ERKStepEvolve") == 0) {
        solver_failure(r, reason);
        return retval == CV_MEM_FAIL ? NM_ERR_MEMORY : NM_ERR_SOLVER;
    }
    return nm__fail(r->sim, retval == CV_MEM_FAIL ? NM_ERR_MEMORY : NM_ERR_SOLVER,
                    "%s failed: %s", function, reason);
}

/* sun_check of a stepper call, which is named (CVode... or ARKStep...) only
 * when it failed: these calls are on every step. */
static nm_status step_check(nm_run *r, int retval, const char *op)
{
    return retval >= 0 ? NM_OK : sun_check(r, retval, nm__stepper_call(r->stepper, op));
}

/* CVODE's messages go here instead of stderr; warnings (t + h == t) are dropped. */
static void on_cvode_error(int error_code, const char *module, const char *function,
                           char *msg, void *data)
{
    nm_run *r = data;
    (void)module;
    (void)function;
    if (error_code == CV_WARNING)
        return;
    nm__format(r->cvode_msg, sizeof r->cvode_msg, "%s", msg ? msg : "");
    size_t n = strlen(r->cvode_msg);
    /* our message goes on after it: no final full stop or blank */
    while (n > 0 && strchr(" \n.", r->cvode_msg[n - 1]) != NULL)
        r->cvode_msg[--n] = '\0';
}

/*
 * Weighted contributions c[i] and their shares of the sum of squares, scaled
 * by the largest finite term so nothing overflows; non-finite terms share
 * everything between them. Returns the sum (0: nothing to rank).
 */
static double rank_terms(double *c, int n, double *cmax_out, int *n_inf_out)
{
    double cmax = 0.0, total = 0.0;
    int n_inf = 0;
    for (int i = 0; i < n; i++) {
        if (isnan(c[i]))
            c[i] = HUGE_VAL;
        if (isinf(c[i]))
            n_inf++;
        else if (c[i] > cmax)
            cmax = c[i];
    }
    for (int i = 0; i < n; i++) {
        if (n_inf)
            total += isinf(c[i]) ? 1.0 : 0.0;
        else if (cmax > 0.0)
            total += (c[i] / cmax) * (c[i] / cmax);
    }
    *cmax_out = cmax;
    *n_inf_out = n_inf;
    return total;
}

/*
 * t cut (not rounded) to 6 significant digits, so that a failure just before
 * a singularity at t = 1 reads 0.999999, never 1.
 */
static double truncate6(double t)
{
    if (!(t > 0.0) || !isfinite(t))
        return t;
    double scale = pow(10.0, 5.0 - floor(log10(t)));
    double cut = floor(t * scale + 1e-6) / scale; /* 1e-6: 0.1 * 1e6 is 99999.99... */
    return cut;
}

/*
 * "solver failed at t = 0.99873 s: <reason>; states dominating the local
 * error: x (decay.nm:7) 97%, ...": states ranked by their weighted local
 * error |ele_i * w_i|, which is what CVODE's error test measures, with each
 * one's share of the sum of squares (top 3). After a convergence failure
 * CVODE has no local error estimate (all zero); then the states are ranked
 * by their weighted rate of change |y'_i * w_i| instead, and said so.
 */
static void solver_failure(nm_run *r, const char *reason)
{
    double t = r->t_fail_hint;
    if (r->stepper != NULL)
        nm__stepper_time(r->stepper, &t);
    /* An explicit method's steps on a stiff model are bound by stability:
     * it runs out of steps, or its error test keeps failing. */
    int stiff = r->method == NM_METHOD_ERK
                && (strstr(reason, "ARK_TOO_MUCH_WORK") || strstr(reason, "ARK_ERR_FAILURE"));
    nm__fail(r->sim, NM_ERR_SOLVER, "solver failed at t = %.6g s: %s%s", truncate6(t), reason,
             stiff ? " (explicit RK: if the model is stiff, --method bdf or dirk)" : "");

    int n = r->model->n_state;
    if (strstr(reason, "RHSFUNC") != NULL && r->bad_rate >= 0 && r->bad_rate < n) {
        const nm_signal_info *s = &r->model->signals[r->bad_rate];
        size_t used = strlen(r->sim->error);
        double v = r->bad_rate_value;
        nm__format(r->sim->error + used, sizeof r->sim->error - used,
                   "; the rate of %s%s%s%s was %s at t = %.9g s", s->name,
                   s->where ? " (" : "", s->where ? s->where : "", s->where ? ")" : "",
                   isnan(v) ? "nan" : v > 0 ? "inf" : "-inf", r->bad_rate_t);
        return;
    }
    if (r->stepper == NULL || n <= 0 || nm__stepper_err_weights(r->stepper, r->ewt) != 0)
        return;
    double *c = malloc((size_t)n * sizeof *c);
    if (c == NULL)
        return;
    const double *w = N_VGetArrayPointer(r->ewt), *v = N_VGetArrayPointer(r->ele);
    const char *label = "states dominating the local error";
    double cmax = 0.0, total = 0.0;
    int n_inf = 0;
    if (nm__stepper_local_errors(r->stepper, r->ele) == 0) {
        for (int i = 0; i < n; i++)
            c[i] = fabs(v[i] * w[i]);
        total = rank_terms(c, n, &cmax, &n_inf);
    }
    if (total == 0.0 && nm__stepper_dky(r->stepper, t, 1, r->ele) == 0) {
        label = "no local error estimate; states changing fastest";
        for (int i = 0; i < n; i++)
            c[i] = fabs(v[i] * w[i]);
        total = rank_terms(c, n, &cmax, &n_inf);
    }
    if (total > 0.0) {
        char *msg = r->sim->error;
        size_t len = sizeof r->sim->error;
        size_t used = strlen(msg);
        nm__format(msg + used, len - used, "; %s:", label);
        for (int k = 0; k < 3 && k < n; k++) {
            int best = -1;
            for (int i = 0; i < n; i++)
                if (c[i] >= 0.0 && (best < 0 || c[i] > c[best]))
                    best = i;
            double share = n_inf ? (isinf(c[best]) ? 1.0 : 0.0)
                                 : (c[best] / cmax) * (c[best] / cmax);
            share /= total;
            if (share < 0.005 && k > 0) /* does not dominate anything */
                break;
            const nm_signal_info *s = &r->model->signals[best];
            used = strlen(msg);
            if (s->where != NULL && s->where[0] != '\0')
                nm__format(msg + used, len - used, "%s %s (%s) %.0f%%", k ? "," : "", s->name,
                           s->where, 100.0 * share);
            else
                nm__format(msg + used, len - used, "%s %s %.0f%%", k ? "," : "", s->name,
                           100.0 * share);
            c[best] = -1.0; /* taken */
        }
    }
    free(c);
}

/* ------------------------------------------------------------------- run */

/* nm_main's signal handler has set the flag: stop, saying when and what has
 * been written (the sink is closed as after any failure). */
static nm_status stopped(nm_run *r)
{
    if (r->sim->stop == NULL || *r->sim->stop == 0)
        return NM_OK;
    int sig = (int)*r->sim->stop;
    double t = r->t_row;
    if (r->stepper != NULL)
        nm__stepper_time(r->stepper, &t);
    char last[64] = "";
    if (r->rows > 0)
        nm__format(last, sizeof last, ", the last at t = %.6g s", r->t_row);
    return nm__fail(r->sim, NM_ERR_SOLVER, "stopped by %s at t = %.6g s; %ld rows written%s",
                    sig == SIGINT ? "SIGINT" : sig == SIGTERM ? "SIGTERM" : "a signal", t,
                    r->rows, last);
}

/* CVODE's right-hand side: the model's, with a non-finite derivative turned
 * into a recoverable failure so CVODE retries with a smaller step, and a
 * signal into an unrecoverable one so that CVODE returns at once. */
static int rhs_arrays(double t, double *x, double *dx, void *data)
{
    nm_run *r = data;
    if (r->sim->stop != NULL && *r->sim->stop != 0)
        return -1;
    int rc = nm__system_rhs(r->model, r->delays, &r->ev, t, x, dx);
    if (rc != 0)
        return rc;
    for (int i = 0; i < r->n_solve; i++)
        if (!isfinite(dx[i])) {
            r->bad_rate = i;
            r->bad_rate_value = dx[i];
            r->bad_rate_t = t;
            return 1;
        }
    return 0;
}

static int rhs_wrapper(sunrealtype t, N_Vector y, N_Vector ydot, void *data)
{
    return rhs_arrays(t, N_VGetArrayPointer(y), N_VGetArrayPointer(ydot), data);
}

/* The sparse Jacobian (sparse.c) by coloured differences of rhs_arrays. */
static int sparse_jacobian(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void *data,
                           N_Vector tmp1, N_Vector tmp2, N_Vector tmp3)
{
    (void)tmp3;
    nm_run *r = data;
    double h = 0.0;
    if (nm__stepper_step_size(r->stepper, &h) != 0 || nm__stepper_err_weights(r->stepper, tmp1) != 0)
        return -1;
    r->stats.jac_rhs += nm__sparse_n_color(r->sparse);
    /* CVODE zeroes J before each call, its pattern with it (SUNMatZero_Sparse) */
    nm__sparse_pattern(r->sparse, SUNSparseMatrix_IndexPointers(J), SUNSparseMatrix_IndexValues(J));
    double *ewt = N_VGetArrayPointer(tmp1);
    double min_inc = nm__sparse_min_inc(r->sparse, h, N_VGetArrayPointer(fy), ewt);
    return nm__sparse_jacobian(r->sparse, rhs_arrays, r, t, min_inc, N_VGetArrayPointer(y),
                               N_VGetArrayPointer(fy), ewt, N_VGetArrayPointer(tmp2),
                               SUNSparseMatrix_Data(J));
}

/* The Jacobian from the model's derivatives (nm__derived_fill); a
 * non-finite entry fails the step recoverably, as a non-finite derivative
 * does. */
static int analytic_jacobian(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void *data,
                             N_Vector tmp1, N_Vector tmp2, N_Vector tmp3)
{
    (void)fy;
    (void)tmp1;
    (void)tmp2;
    (void)tmp3;
    nm_run *r = data;
    if (r->sim->stop != NULL && *r->sim->stop != 0)
        return -1;
    if (r->pade_jac != NULL && r->sparse != NULL) {
        /* CVODE zeroed J, its pattern with it (SUNMatZero_Sparse) */
        nm__sparse_pattern(r->sparse, SUNSparseMatrix_IndexPointers(J), SUNSparseMatrix_IndexValues(J));
        return nm__pade_jacobian_fill_sparse(r->pade_jac, r->model, r->delays, &r->ev, t,
                                             N_VGetArrayPointer(y), r->sparse,
                                             SUNSparseMatrix_Data(J));
    }
    if (r->pade_jac != NULL)
        return nm__pade_jacobian_fill(r->pade_jac, r->model, r->delays, &r->ev, t,
                                      N_VGetArrayPointer(y), SM_DATA_D(J));
    return nm__derived_fill(&r->derived, r->model, &r->ev, t, N_VGetArrayPointer(y), r->sparse, J,
                            NULL);
}

/* Whether this run can take the model's derived Jacobian: one was
 * generated (with Padé filter states: the one by the delayed values, which
 * the filters' part composes with), and differences were not asked for. */
static int analytic_wanted(const nm_run *r)
{
    const nm_model *m = r->model;
    if (r->sim->jacobian == NM_JACOBIAN_DIFFERENCES)
        return 0;
    return r->n_solve == m->n_state ? m->jacobian != NULL : m->jacobian_dv != NULL;
}

static nm_status use_analytic_jacobian(nm_run *r)
{
    nm_status st = r->n_solve == r->model->n_state
                       ? nm__derived_open(r->sim, r->sparse, 0, &r->derived)
                   : r->pade_jac == NULL ? nm__pade_jacobian_open(r->sim, r->delays, &r->pade_jac)
                                         : NM_OK;
    if (st)
        return st;
    r->stats.analytic = 1;
    return step_check(r, nm__stepper_jac_fn(r->stepper, analytic_jacobian), "SetJacFn");
}

/* A linear solver that times the one it wraps, for nm_stats.t_linear. */
typedef struct timed_solver {
    SUNLinearSolver inner;
    double *seconds;
    /* A sparse system's columns scaled by each state's typical magnitude
     * (NULL: as they are), x unscaled after. With Padé filters the matrix
     * as it is looked so ill-conditioned to SUNDIALS' KLU module (its
     * condition estimate past 1/eps^(2/3), states in SI spanning ~12
     * decades) that it factorised afresh at half its set-ups: the He pair
     * pade:3, 56 factorisations in 111 set-ups, 2 scaled (134.6M -> 122.0M
     * instructions for drive_step). Without filters it had no such trouble,
     * and scaling cost 2-4 % (the pair, a pool): they keep their columns. */
    N_Vector col_scale;
} timed_solver;

static SUNLinearSolver inner_of(SUNLinearSolver S)
{
    return ((timed_solver *)S->content)->inner;
}

static SUNLinearSolver_Type timed_type(SUNLinearSolver S)
{
    return SUNLinSolGetType(inner_of(S));
}

static SUNLinearSolver_ID timed_id(SUNLinearSolver S)
{
    return SUNLinSolGetID(inner_of(S));
}

static int timed_initialize(SUNLinearSolver S)
{
    return SUNLinSolInitialize(inner_of(S));
}

static int timed_setup(SUNLinearSolver S, SUNMatrix A)
{
    double t0 = nm__seconds();
    N_Vector cs = ((timed_solver *)S->content)->col_scale;
    if (cs != NULL) { /* (CVODE rebuilds A from its saved Jacobian at each set-up) */
        const double *d = N_VGetArrayPointer(cs);
        const sunindextype *ptr = SUNSparseMatrix_IndexPointers(A);
        double *v = SUNSparseMatrix_Data(A);
        for (sunindextype j = 0; j < SUNSparseMatrix_Columns(A); j++)
            for (sunindextype k = ptr[j]; k < ptr[j + 1]; k++)
                v[k] *= d[j];
    }
    int rc = SUNLinSolSetup(inner_of(S), A);
    *((timed_solver *)S->content)->seconds += nm__seconds() - t0;
    return rc;
}

static int timed_solve(SUNLinearSolver S, SUNMatrix A, N_Vector x, N_Vector b, sunrealtype tol)
{
    double t0 = nm__seconds();
    int rc = SUNLinSolSolve(inner_of(S), A, x, b, tol);
    N_Vector cs = ((timed_solver *)S->content)->col_scale;
    if (cs != NULL && rc == SUNLS_SUCCESS) /* A D y = b: x = D y */
        N_VProd(x, cs, x);
    *((timed_solver *)S->content)->seconds += nm__seconds() - t0;
    return rc;
}

static sunindextype timed_lastflag(SUNLinearSolver S)
{
    return SUNLinSolLastFlag(inner_of(S));
}

static int timed_free(SUNLinearSolver S)
{
    if (S == NULL)
        return 0;
    if (S->content != NULL) {
        SUNLinSolFree(inner_of(S));
        free(S->content);
    }
    SUNLinSolFreeEmpty(S);
    return 0;
}

static SUNLinearSolver timed(SUNLinearSolver inner, double *seconds, N_Vector col_scale,
                             SUNContext ctx)
{
    SUNLinearSolver S = inner != NULL ? SUNLinSolNewEmpty(ctx) : NULL;
    timed_solver *c = S != NULL ? malloc(sizeof *c) : NULL;
    if (c == NULL) {
        if (S != NULL)
            SUNLinSolFreeEmpty(S);
        if (inner != NULL)
            SUNLinSolFree(inner);
        return NULL;
    }
    c->inner = inner;
    c->seconds = seconds;
    c->col_scale = col_scale;
    S->content = c;
    S->ops->gettype = timed_type;
    S->ops->getid = timed_id;
    S->ops->initialize = timed_initialize;
    S->ops->setup = timed_setup;
    S->ops->solve = timed_solve;
    S->ops->lastflag = timed_lastflag;
    S->ops->free = timed_free;
    return S;
}

/* The stepper's counters (over every restart) into the run's stats; the
 * coloured Jacobians' right-hand sides are counted as they happen. */
static void count_work(nm_run *r)
{
    if (r->stepper == NULL)
        return;
    long jac_rhs = r->stats.jac_rhs;
    nm__stepper_counts(r->stepper, &r->stats);
    r->stats.jac_rhs += jac_rhs;
}

/* Sparse (KLU) or dense linear algebra for a system of n, as --linsol asks:
 * auto takes KLU from NM_SPARSE_AUTO states on, where the model's pattern is
 * known and the system is the model's own (Padé states have none yet). */
static nm_status linear_solver(nm_run *r, sunindextype n)
{
    nm_status st;
    nm_linsol want = r->sim->linsol;
    /* with Padé filters the pattern is the derived Jacobian's structure */
    int pade = r->n_solve != r->model->n_state;
    int known = pade ? r->model->jacobian_dv != NULL : r->sim->generated->jac_rows != NULL;
    if (want == NM_LINSOL_KLU && !known)
        return nm__fail(r->sim, NM_ERR_USAGE, "--linsol klu: %s",
                        pade ? "the Padé states' Jacobian pattern is not known (the model has no "
                               "derived Jacobian); use exact delays"
                             : "the model was generated without the Jacobian's pattern");
    if (known && nm__sparse_wanted(r->sim, (int)n)) {
        char why[128];
        if (pade && (st = nm__pade_jacobian_open(r->sim, r->delays, &r->pade_jac)))
            return st;
        r->sparse = pade ? nm__pade_jacobian_pattern(r->pade_jac, r->model, why, sizeof why)
                         : nm__sparse_create(r->sim->generated, (int)n, why, sizeof why);
        if (r->sparse == NULL)
            return nm__fail(r->sim, NM_ERR_MEMORY, "the sparse Jacobian: %s", why);
        r->A = SUNSparseMatrix(n, n, nm__sparse_nnz(r->sparse), CSC_MAT, r->ctx);
        if ((st = sun_check(r, r->A ? 0 : NM_SUN_NULL, "SUNSparseMatrix")))
            return st;
        nm__sparse_pattern(r->sparse, SUNSparseMatrix_IndexPointers(r->A),
                           SUNSparseMatrix_IndexValues(r->A));
        r->stats.sparse = 1;
        r->stats.colours = nm__sparse_n_color(r->sparse);
        if (pade && (st = sun_check(r, (r->col_scale = N_VClone(r->y)) ? 0 : NM_SUN_NULL,
                                    "N_VClone")))
            return st;
        r->LS = timed(SUNLinSol_KLU(r->y, r->A, r->ctx), &r->stats.t_linear, r->col_scale, r->ctx);
        return sun_check(r, r->LS ? 0 : NM_SUN_NULL, "SUNLinSol_KLU");
    }
    r->A = SUNDenseMatrix(n, n, r->ctx);
    if ((st = sun_check(r, r->A ? 0 : NM_SUN_NULL, "SUNDenseMatrix")))
        return st;
    r->LS = timed(SUNLinSol_Dense(r->y, r->A, r->ctx), &r->stats.t_linear, NULL, r->ctx);
    return sun_check(r, r->LS ? 0 : NM_SUN_NULL, "SUNLinSol_Dense");
}

/* The stepper stops at t (a breakpoint, the run's end, a live sample);
 * after: the stop after that one, if known (HUGE_VAL: not). */
static nm_status set_stop_time(nm_run *r, double t, double after)
{
    r->t_stop = t;
    r->t_after = after;
    return step_check(r, nm__stepper_stop_time(r->stepper, t, after), "SetStopTime");
}

/* The user's longest step, or the one the delays' extrapolation allows. */
static nm_status set_max_step(nm_run *r)
{
    double h = fmin(r->sim->max_step, r->t_min_delay + r->reach);
    return isfinite(h) ? step_check(r, nm__stepper_max_step(r->stepper, h), "SetMaxStep")
                       : NM_OK;
}

/* State i's typical magnitude (a model state's declared scale, a Padé
 * state's its quantity's), 1 where it has none usable: the solver scales
 * its tolerances, KLU's columns and the stiffness probe by it. */
static double state_magnitude(const nm_run *r, int i)
{
    const nm_model *m = r->model;
    double scale = 1.0;
    if (i < m->n_state && m->state_scale != NULL)
        scale = m->state_scale[i];
    else if (i >= m->n_state)
        scale = nm__delays_state_scale(r->delays, i - m->n_state);
    return scale > 0.0 && isfinite(scale) ? scale : 1.0;
}

static nm_status solver_create(nm_run *r, double rtol, double atol, double t_end)
{
    const nm_model *m = r->model;
    sunindextype n = r->n_solve;
    nm_status st;

    if ((st = sun_check(r, SUNContext_Create(NULL, &r->ctx), "SUNContext_Create")))
        return st;
    r->y = N_VNew_Serial(n, r->ctx);
    if ((st = sun_check(r, r->y ? 0 : NM_SUN_NULL, "N_VNew_Serial")))
        return st;
    /* Fused vector operations (a linear combination in one loop, not a
     * chain of axpys); the integrators' vectors are clones and inherit them.
     * 1-3 % fewer instructions (He single, stance, pendulum), the same
     * outputs to the bit. */
    if ((st = sun_check(r, N_VEnableFusedOps_Serial(r->y, SUNTRUE), "N_VEnableFusedOps_Serial")))
        return st;
    r->ele = N_VClone(r->y);
    if ((st = sun_check(r, r->ele ? 0 : NM_SUN_NULL, "N_VClone")))
        return st;
    r->ewt = N_VClone(r->y);
    if ((st = sun_check(r, r->ewt ? 0 : NM_SUN_NULL, "N_VClone")))
        return st;
    r->dky = N_VCloneVectorArray(NM_DKY, r->y);
    if ((st = sun_check(r, r->dky ? 0 : NM_SUN_NULL, "N_VCloneVectorArray")))
        return st;
    r->dky_q = -1;
    r->y_last = N_VClone(r->y);
    r->y_prev = N_VClone(r->y);
    if ((st = sun_check(r, r->y_last && r->y_prev ? 0 : NM_SUN_NULL, "N_VClone")))
        return st;
    /* an explicit method solves no linear systems */
    if (r->method != NM_METHOD_ERK && (st = linear_solver(r, n)))
        return st;
    double *x0 = N_VGetArrayPointer(r->y);
    if (r->start_state != NULL)
        memcpy(x0, r->start_state, (size_t)m->n_state * sizeof *x0);
    else
        m->initial(&r->ev, x0);
    for (int i = 0; i < m->n_state; i++)
        if (!isfinite(x0[i]))
            return nm__fail(r->sim, NM_ERR_SOLVER, "the initial value of %s%s%s%s is %g",
                            m->signals[i].name, m->signals[i].where ? " (" : "",
                            m->signals[i].where ? m->signals[i].where : "",
                            m->signals[i].where ? ")" : "", x0[i]);
    nm__delays_start(r->delays, &r->ev, x0, x0 + m->n_state);
    N_VScale(1.0, r->y, r->y_last);
    r->have_prev = 0;

    nm_method method = r->method;
    r->stats.method = method;
    r->stepper = nm__stepper_create(method, r->ctx, rhs_wrapper, 0.0, r->y);
    if ((st = sun_check(r, r->stepper ? 0 : NM_SUN_NULL,
                        method == NM_METHOD_ERK    ? "ERKStepCreate"
                        : method == NM_METHOD_DIRK ? "ARKStepCreate"
                                                   : "CVodeCreate")))
        return st;
    /* Absolute tolerances per state, scaled by each one's typical magnitude. */
    double *abs_tol = N_VGetArrayPointer(r->ewt);
    for (int i = 0; i < r->n_solve; i++) {
        double scale = state_magnitude(r, i);
        abs_tol[i] = atol * scale;
        if (r->col_scale != NULL)
            N_VGetArrayPointer(r->col_scale)[i] = scale;
    }
    /* A step that lands on a jump of a derivative (a threshold: if E >= 1
     * then 8 else 0) must shrink until the jump's error fits atol: ~1e-10 s
     * from a step of a few ms, more than CVODE's 7 error-test failures (a
     * factor 10 each) allow. */
    /* The shortest step is the shortest that still moves t anywhere in the
     * run (CVODE's own first step is at least 100x that). Without one a
     * model past its domain (a root of a negative number ahead) had its step
     * shrink below the denormals: CVODE then took (tn - tout) * h, rounded
     * to -0, as tout reached and returned rows past where it stood, or with
     * h = 0 (0/0 in its Jacobian test) retried one Newton setup for good. */
    if ((st = sun_check(r, nm__stepper_setup(r->stepper, r, rtol, r->ewt, r->LS, r->A,
                                             NM_MAX_STEPS, NM_MAX_ERR_FAILS, DBL_EPSILON * t_end,
                                             on_cvode_error),
                        method == NM_METHOD_BDF ? "CVODE set-up" : "ARKODE set-up")))
        return st;
    if (method != NM_METHOD_ERK && analytic_wanted(r)) { /* (ERK: no Jacobian, no sparse) */
        if ((st = use_analytic_jacobian(r)))
            return st;
    } else if (r->sparse != NULL &&
               (st = step_check(r, nm__stepper_jac_fn(r->stepper, sparse_jacobian), "SetJacFn"))) {
        return st;
    }
    /* Exact delays: CVODE's step grows at most 10x a step, so the first
     * step past the shortest delay reaches little beyond it unchecked;
     * control_reach takes it from there. */
    r->t_min_delay = nm__delays_shortest(r->delays);
    r->reach = HUGE_VAL;
    return set_max_step(r);
}

/*
 * Exact delays past the shortest one, T: a step longer than T reads its
 * own span's past from the step before, extrapolated. Once CVODE has the
 * step, the delayed states that step was given are compared with its own
 * polynomial; the next step may reach as far past its start as keeps that
 * difference (~ reach^(q+1)) at NM_EXTRAPOLATION_TOL of CVODE's tolerance,
 * growing at most 2x a step, so the past is as accurate as stored history.
 */
static nm_status control_reach(nm_run *r, int *redo)
{
    *redo = 0;
    double reach = 0.0;
    int q = 0;
    nm_status st;
    if (!nm__delays_extrapolated(r->delays)) /* the step was within the shortest delay */
        return NM_OK;
    if ((st = step_check(r, nm__stepper_err_weights(r->stepper, r->ele), "GetErrWeights")))
        return st;
    double e = nm__delays_extrapolation_error(r->delays, N_VGetArrayPointer(r->ele), &reach, &q);
    if (e < 0.0)
        return NM_OK;
    double fac = e > 0.0 ? 0.9 * pow(NM_EXTRAPOLATION_TOL / e, 1.0 / (q + 1)) : 2.0;
    fac = fmin(2.0, fmax(0.2, fac));
    if (e > NM_EXTRAPOLATION_TOL || reach * fac > r->reach)
        r->reach = reach * fac;
    /* Past twice the target the step is taken back: at once for the one-step
     * methods, which restart at full order, but only a hundred times past
     * it for BDF, which restarts at order 1 and climbs back in ~10 steps: at
     * 10x the He single muscle took 7 steps back at rtol 1e-6, for 1,248
     * steps against 1,184 without, and no model's error was smaller for it
     * (the He models, the pendulum and the stance model at rtol 1e-4 to 1e-8). */
    *redo = e > (r->method == NM_METHOD_BDF ? 100.0 : 2.0) * NM_EXTRAPOLATION_TOL;
    return set_max_step(r);
}

/* Start the stepper again at (t, r->y); the last step's derivatives (dky)
 * no longer describe what comes next. */
static nm_status restart_at(nm_run *r, double t)
{
    r->dky_q = -1;
    return step_check(r, nm__stepper_restart(r->stepper, t, r->y), "ReInit");
}

/* The last step read a past too far off (control_reach): forget it and
 * start again where the step before ended, with the shorter reach. */
static nm_status take_back(nm_run *r, double *tret)
{
    nm_status st;
    *tret = nm__delays_drop_last(r->delays);
    N_VScale(1.0, r->y_prev, r->y);
    N_VScale(1.0, r->y_prev, r->y_last);
    r->have_prev = 0;
    r->t_step_prev = *tret;
    r->stats.taken_back++;
    if ((st = restart_at(r, *tret)))
        return st;
    return set_stop_time(r, r->t_stop, r->t_after);
}

static void run_free(nm_run *r)
{
    count_work(r);
    r->stats.t_run = nm__seconds() - r->t_start;
    r->sim->stats = r->stats;
    nm__stepper_free(&r->stepper);
    if (r->LS != NULL)
        SUNLinSolFree(r->LS);
    if (r->A != NULL)
        SUNMatDestroy(r->A);
    nm__sparse_free(r->sparse);
    nm__derived_close(&r->derived);
    nm__pade_jacobian_free(r->pade_jac);
    if (r->dky != NULL)
        N_VDestroyVectorArray(r->dky, NM_DKY);
    if (r->col_scale != NULL)
        N_VDestroy(r->col_scale);
    if (r->y_last != NULL)
        N_VDestroy(r->y_last);
    if (r->y_prev != NULL)
        N_VDestroy(r->y_prev);
    if (r->ewt != NULL)
        N_VDestroy(r->ewt);
    if (r->ele != NULL)
        N_VDestroy(r->ele);
    if (r->y != NULL)
        N_VDestroy(r->y);
    if (r->ctx != NULL)
        SUNContext_Free(&r->ctx);
    free(r->sample_T);
    free(r->live_given);
    free(r->live_p);
    free(r->live_input);
    free(r->values);
    free(r->signals);
    free(r->units);
    free(r->names);
    free(r->need);
    free(r->record);
    nm__delays_free(r->delays);
}

static nm_status run_alloc(nm_run *r)
{
    const nm_model *m = r->model;
    r->n_record = nm__record_list(r->sim, &r->record);
    if (r->n_record < 0)
        return nm__fail(r->sim, NM_ERR_MEMORY, "out of memory");
    int rep = nm__repeated_signal(m, r->record, r->n_record);
    if (rep == -2)
        return nm__fail(r->sim, NM_ERR_MEMORY, "out of memory");
    if (rep >= 0) /* an experiment's record list; nm_sim_record refuses its own */
        return nm__fail(r->sim, NM_ERR_USAGE, "the recorded signals list '%s' twice",
                        m->signals[rep].name);
    if (nm__signals_need(m, r->record, r->n_record, &r->need) < 0)
        return nm__fail(r->sim, NM_ERR_MEMORY, "out of memory");
    size_t nr = (size_t)r->n_record;
    r->names = malloc((nr + 1) * sizeof *r->names);
    r->units = malloc((nr + 1) * sizeof *r->units);
    r->signals = malloc((m->n_signal > 0 ? (size_t)m->n_signal : 1) * sizeof *r->signals);
    r->values = malloc((nr > 0 ? nr : 1) * sizeof *r->values);
    r->sample_T = calloc((size_t)m->n_sampled * 3 + 1, sizeof *r->sample_T);
    if (!r->names || !r->units || !r->signals || !r->values || !r->sample_T)
        return nm__fail(r->sim, NM_ERR_MEMORY, "out of memory");
    r->names[0] = "t";
    r->units[0] = "s";
    for (size_t k = 0; k < nr; k++) {
        const nm_signal_info *s = &m->signals[r->record[k]];
        r->names[k + 1] = s->name;
        r->units[k + 1] = s->unit ? s->unit : "";
    }
    return NM_OK;
}

/* The next breakpoint after t, and whether it is only a kink. */
static double break_after(nm_run *r, double t, int *kink)
{
    for (int k = 0; k < r->brk_n; k++)
        if (r->brk_t[k] == t) {
            *kink = r->brk_kink[k];
            return r->brk_b[k];
        }
    double b = nm__delays_next_break(r->delays, r->model, &r->ev, t, kink);
    /* The explicit method's error test passes over a jump of the solution's
     * third or higher derivative in a step, but its quintic dense output,
     * and so the past, does not (measured on pendulum_reflex at rtol 1e-8:
     * 3.1e-6 against 7.0e-10 with these stops); BDF's and ESDIRK's shorter
     * steps there make do without. */
    if (r->method == NM_METHOD_ERK) {
        double c = nm__delays_next_shifted_corner(r->delays, r->model, &r->ev, t);
        if (c < b && b - c > 1e-12 * c) { /* (one at b itself: b's restart wins) */
            b = c;
            *kink = 1;
        }
    }
    if (r->check.error[0] == '\0') { /* (a failure is found again, and reported) */
        int k = r->brk_next;
        r->brk_t[k] = t;
        r->brk_b[k] = b;
        r->brk_kink[k] = *kink;
        r->brk_next = 1 - k;
        r->brk_n += r->brk_n < 2;
    }
    return b;
}

/* The next breakpoint after t, checked: a model must move forward, and its
 * stimuli's arguments be sound. */
static nm_status next_break(nm_run *r, double t, double *b, int *kink)
{
    *b = break_after(r, t, kink);
    if (r->check.error[0] != '\0')
        return nm__fail(r->sim, NM_ERR_USAGE, "%s", r->check.error);
    if (isnan(*b) || *b <= t)
        return nm__fail(r->sim, NM_ERR_SOLVER,
                        "model error: next_break(t = %.17g) returned %.17g, not a later time", t, *b);
    return NM_OK;
}

/* The stop after the stop b (t_end at most; HUGE_VAL: none), which the
 * one-step methods plan their steps to: the next breakpoint past b's
 * rounding (two sources of one corner may differ by an ulp, and b's twin
 * is visited as a breakpoint of its own, at no cost). Only a hint: its
 * failures are left for next_break to report when the run gets there. */
static double stop_after(nm_run *r, double b, double t_end)
{
    if (b >= t_end)
        return HUGE_VAL;
    int kink = 0;
    double a = b;
    for (int k = 0; k < 4 && !(a - b > 64.0 * DBL_EPSILON * fabs(b)); k++)
        a = break_after(r, a, &kink);
    if (r->check.error[0] != '\0' || !(a - b > 64.0 * DBL_EPSILON * fabs(b)))
        a = HUGE_VAL;
    r->check.error[0] = '\0';
    return fmin(a, t_end);
}

/* Keep the polynomial of the step CVODE just accepted (exact delays). */
static nm_status record_step(nm_run *r, double t)
{
    int q = 0;
    nm_status st;
    if ((st = step_check(r, nm__stepper_order(r->stepper, &q), "GetLastOrder")))
        return st;
    if (q > NM_DKY - 1) /* the delay line keeps at most 6 coefficients */
        q = NM_DKY - 1;
    double *c = nm__delays_new_step(r->delays, t, q, r->t_step_prev);
    if (c == NULL)
        return nm__fail(r->sim, NM_ERR_MEMORY, "out of memory for the delay history");
    int n_read = 0;
    const int *list = nm__delays_read_list(r->delays, &n_read);
    r->dky_q = -1;
    if (!nm__stepper_taylor(r->stepper, t, q, list, n_read, c)) {
        const double *d[NM_DKY];
        double fact[NM_DKY];
        if ((st = step_check(r, nm__stepper_dky_all(r->stepper, t, q, r->dky), "GetDky")))
            return st;
        for (int k = 0; k <= q; k++) {
            fact[k] = k > 0 ? fact[k - 1] * k : 1.0;
            d[k] = N_VGetArrayPointer(r->dky[k]);
        }
        /* the block in one pass, each state's q + 1 coefficients together
         * (a pass per derivative touched all of a large pool's block q + 1
         * times) */
        for (int j = 0; j < n_read; j++) {
            double *cj = c + (size_t)j * (size_t)(q + 1);
            for (int k = 0; k <= q; k++)
                cj[k] = d[k][list[j]] / fact[k];
        }
        r->dky_q = q;
        r->dky_from = r->t_step_prev;
        r->dky_t = t;
    }
    /* The state where the step before ended, for take_back. */
    N_Vector keep = r->y_prev;
    r->y_prev = r->y_last;
    r->y_last = keep;
    N_VScale(1.0, r->y, r->y_last);
    r->have_prev = 1;
    r->t_step_prev = t;
    return NM_OK;
}

/* y at t in the last recorded step: the Taylor polynomial of its
 * derivatives d_k at its end, sum d_k dt^k / k!, by Horner's rule with the
 * factorials folded into the steps, d_0 + dt (d_1 + dt/2 (d_2 + ...)).
 * CVodeGetDky sums the same polynomial in Nordsieck form: the two differ
 * by rounding (at most 1.8e-14 of a value over every model's outputs), and
 * the delays' past is not read from here. */
static void state_at(nm_run *r, double t)
{
    int q = r->dky_q;
    /* the serial vectors' data directly: two calls a vector a sample were a
     * third of a small model's cost here */
    double *y = NV_DATA_S(r->y), dt = t - r->dky_t, w[NM_DKY];
    const double *d[NM_DKY];
    for (int k = 0; k <= q; k++) {
        w[k] = dt / (k + 1);
        d[k] = NV_DATA_S(r->dky[k]);
    }
    for (int i = 0; i < r->n_solve; i++) {
        double v = d[q][i];
        for (int k = q - 1; k >= 0; k--)
            v = v * w[k] + d[k][i];
        y[i] = v;
    }
}

/* The solver failed: a signal or a delay lookup's own reason beats CVODE's. */
static nm_status solver_status(nm_run *r, nm_status st)
{
    nm_status stop = st != NM_OK ? stopped(r) : NM_OK;
    if (stop != NM_OK)
        return stop;
    const char *why = nm__delays_error(r->delays);
    if (st != NM_OK && why != NULL)
        return nm__fail(r->sim, st, "%s", why);
    return st;
}

/*
 * Integrate to tout. Without exact delays CV_NORMAL: CVODE steps past tout
 * and interpolates. With them one step at a time, each step's polynomial
 * kept for the delays, then the same interpolation at tout. The explicit
 * method always steps one at a time: its dense output is the stepper's
 * own, made from the steps it sees (stepper.c).
 */
static nm_status advance(nm_run *r, double tout)
{
    double tret;
    r->t_fail_hint = tout;
    if (!r->record_steps && r->method != NM_METHOD_ERK)
        return solver_status(r, step_check(r, nm__stepper_evolve(r->stepper, tout, r->y, &tret, 0),
                                           "Evolve"));
    nm_status st;
    if ((st = step_check(r, nm__stepper_time(r->stepper, &tret), "GetCurrentTime")))
        return st;
    for (long steps = 0; tret < tout; steps++) { /* a signal: the right-hand side fails the step */
        if (steps == NM_MAX_STEPS) { /* CV_NORMAL's limit, one step at a time */
            nm__format(r->cvode_msg, sizeof r->cvode_msg, "At t = %g, mxstep steps taken "
                       "before reaching tout", tret);
            return step_check(r, CV_TOO_MUCH_WORK, "Evolve");
        }
        if ((st = solver_status(r, step_check(r, nm__stepper_evolve(r->stepper, tout, r->y, &tret, 1),
                                              "Evolve"))))
            return st;
        int redo = 0;
        if (!r->record_steps)
            continue;
        if ((st = record_step(r, tret)) || (st = control_reach(r, &redo)))
            return st;
        if (redo && r->have_prev && (st = take_back(r, &tret)))
            return st;
    }
    if (r->dky_q >= 0 && tout > r->dky_from && tout <= r->dky_t) {
        state_at(r, tout);
        return NM_OK;
    }
    return step_check(r, nm__stepper_dky(r->stepper, tout, 0, r->y), "GetDky");
}

/* Why a sink's call failed: for an I/O error the system's reason (errno,
 * which the caller cleared before the call), else the status's name. */
static const char *sink_why(nm_status st, int err)
{
    return st == NM_ERR_IO && err != 0 ? strerror(err) : nm_status_str(st);
}

static nm_status emit_row(nm_run *r, const nm_sink *sink, double t_row, double t_eval)
{
    const nm_model *m = r->model;
    const double *x = r->y ? N_VGetArrayPointer(r->y) : NULL;
    nm__delays_bind(r->delays, x);
    if (m->signals_at != NULL) {
        nm__signals_at(m, r->need, &r->ev, t_eval, x, r->signals);
    } else {
        for (int i = 0; i < m->n_signal; i++)
            r->signals[i] = i < m->n_state ? x[i] : NAN;
    }
    for (int k = 0; k < r->n_record; k++)
        r->values[k] = r->signals[r->record[k]];
    if (sink == NULL || sink->row == NULL)
        return NM_OK;
    errno = 0;
    nm_status st = sink->row(sink->ctx, t_row, r->values);
    if (st != NM_OK)
        return nm__fail(r->sim, st, "could not write the row at t = %g s: %s", t_row,
                        sink_why(st, errno));
    r->rows++;
    r->t_row = t_row;
    return NM_OK;
}

/* The run's own copies of inputs and params for a live controller (its
 * inputs start as the sim's held ones, if any). */
static nm_status live_alloc(nm_run *r, const nm_live *live)
{
    const nm_model *m = r->model;
    size_t ni = m->n_input > 0 ? (size_t)m->n_input : 1, np = m->n_param > 0 ? (size_t)m->n_param : 1;
    r->live_input = malloc(ni * sizeof *r->live_input);
    r->live_p = malloc(np * sizeof *r->live_p);
    r->live_given = malloc(np);
    if (!r->live_input || !r->live_p || !r->live_given)
        return nm__fail(r->sim, NM_ERR_MEMORY, "out of memory");
    for (int i = 0; i < m->n_input; i++)
        r->live_input[i] = r->ev.input_override ? r->ev.input_override[i] : NAN;
    if (m->n_param > 0) {
        memcpy(r->live_p, r->sim->p, np * sizeof *r->live_p);
        memcpy(r->live_given, r->sim->given, np);
    }
    r->live = live;
    r->ev.input_override = r->live_input;
    r->ev.p = r->live_p;
    return NM_OK;
}

/* At a stop t (CVODE exactly there, y = x(t)): let the controller write its
 * changes; params derived from a changed one follow it. */
static nm_status live_apply(nm_run *r, double t)
{
    const nm_model *m = r->model;
    const double *x = r->y ? N_VGetArrayPointer(r->y) : NULL;
    r->live_waiting = 0;
    r->brk_n = 0; /* (the stimuli may change) */
    nm__delays_bind(r->delays, x);
    if (m->signals_at != NULL)
        m->signals_at(&r->ev, t, x, r->signals);
    nm_live_edit edit = {t, r->signals + m->n_state, r->live_input, r->live_p, r->live_given, 0};
    nm_status st = r->live->apply(r->live->ctx, &edit);
    if (st != NM_OK)
        return nm__fail(r->sim, st, "live inputs at t = %g s failed (%s)", t, nm_status_str(st));
    if (edit.changed && m->param_defaults != NULL)
        m->param_defaults(r->live_p, r->live_given);
    nm__delays_changed(r->delays);
    return NM_OK;
}

/* An estimate of the spectral radius of the model's derived Jacobian at
 * its initial state (the delayed values their history), in states scaled
 * by their typical magnitudes: the norm growth over the last of 40 power
 * iterations (at least the radius for a complex pair, where they do not
 * converge); HUGE_VAL if there is none to take (no derived Jacobian, too
 * many states, a failure). */
static double fastest_rate(nm_run *r)
{
    const nm_model *m = r->model;
    int n = m->n_state;
    if (n <= 0 || n > NM_AUTO_ERK_MAX || m->jacobian == NULL)
        return HUGE_VAL;
    double *J = malloc((size_t)n * (size_t)(n + 2) * sizeof *J);
    if (J == NULL || nm_sim_jacobian(r->sim, NULL, 1, J) != NM_OK) {
        free(J);
        r->sim->error[0] = '\0'; /* only a probe: the run goes on */
        return HUGE_VAL;
    }
    double *v = J + (size_t)n * (size_t)n, *w = v + n, rho = 0.0;
    for (int i = 0; i < n; i++) /* (w: the magnitudes, until the iterations) */
        w[i] = state_magnitude(r, i);
    for (int i = 0; i < n; i++) /* D^-1 J D, row-major */
        for (int j = 0; j < n; j++)
            J[(size_t)i * (size_t)n + (size_t)j] *= w[j] / w[i];
    for (int i = 0; i < n; i++)
        v[i] = 1.0 / sqrt((double)n);
    for (int k = 0; k < 40; k++) {
        double norm = 0.0;
        for (int i = 0; i < n; i++) {
            double sum = 0.0;
            for (int j = 0; j < n; j++)
                sum += J[(size_t)i * (size_t)n + (size_t)j] * v[j];
            w[i] = sum;
            norm += sum * sum;
        }
        norm = sqrt(norm);
        if (!(norm > 0.0) || !isfinite(norm)) {
            rho = isfinite(norm) ? rho : HUGE_VAL;
            break;
        }
        if (k >= 30 && norm > rho)
            rho = norm;
        for (int i = 0; i < n; i++)
            v[i] = w[i] / norm;
    }
    free(J);
    return rho;
}

/*
 * The stepper for a run of t_end: as asked, or (auto) a one-step method
 * when the restarts in its first NM_AUTO_WINDOW come NM_AUTO_SPACING apart
 * or closer on average (noise holds: BDF spends ~20 steps climbing back
 * from order 1 after each, ESDIRK ~3; on smooth runs BDF takes fewer
 * right-hand sides), and at least NM_AUTO_MIN of them. The one-step method
 * is the explicit one where the model is not stiff at that spacing (the He
 * pair's noise runs: 1.2-3.5x faster than ESDIRK, at half its error), else
 * ESDIRK; with Padé filters (their own fast rates) ESDIRK.
 */
static nm_method choose_method(nm_run *r, double t_end)
{
    if (r->sim->method != NM_METHOD_AUTO)
        return r->sim->method;
    double span = fmin(t_end, NM_AUTO_WINDOW), t = 0.0;
    int n = 0, kink = 0;
    while (n < NM_AUTO_MIN * 100) {
        double b = nm__delays_next_break(r->delays, r->model, &r->ev, t, &kink);
        if (!(b > t) || b > span)
            break;
        n += !kink;
        t = b;
    }
    if (n < NM_AUTO_MIN || n * NM_AUTO_SPACING < span)
        return NM_METHOD_BDF;
    if (r->n_solve == r->model->n_state && fastest_rate(r) * span / n <= NM_AUTO_ERK_REACH)
        return NM_METHOD_ERK;
    return NM_METHOD_DIRK;
}

/* At a breakpoint b: each sampled state whose sample time b is takes its
 * next value (all from the state before any of them changes), once: a
 * stimulus's corner or the explicit method's stop within rounding of the
 * same sample time is a breakpoint of its own (an EMG table's corners every
 * 10 ms on a 1 ms filter took its step twice there, 210 times in 9.9 s). */
static nm_status apply_samples(nm_run *r, double b)
{
    const nm_model *m = r->model;
    double *T = r->sample_T, *next = r->sample_T + m->n_sampled, *taken = next + m->n_sampled;
    double *y = N_VGetArrayPointer(r->y);
    m->sample_periods(r->ev.p, T); /* (live edits may change a period's params) */
    nm__delays_bind(r->delays, y);
    m->sample_next(&r->ev, b, y, next);
    for (int i = 0; i < m->n_sampled; i++) {
        double k = round(b / T[i]);
        if (k >= 1.0 && fabs(b / T[i] - k) <= 1e-9 && k > taken[i]) {
            y[m->sampled_states[i]] = next[i];
            taken[i] = k;
        }
    }
    return NM_OK;
}

/*
 * Samples at t = k * sample (computed, not accumulated) and last at t_end.
 * Each continuity segment [t_seg, b) is integrated with CVODE's stop time at
 * min(b, t_end), and the solver is restarted at b with ev.t_seg = b (at a
 * kink, where only a derivative of the right-hand side jumps, it only
 * stops, so that no step straddles it, and keeps its order): samples
 * before b come from the old segment, a sample at b (within 1e-9 * sample)
 * from the new one, evaluated at b itself, so right-continuous stimuli show
 * their new value there.
 */
static nm_status integrate(nm_run *r, const nm_sink *sink, double t_end, double sample)
{
    int has_solver = r->n_solve > 0;
    double t_cur = 0.0, b;
    int fresh = 1; /* no step taken since the last (re)start at t_cur */
    int kink = 0;  /* b is only a kink (a delayed derivative jump): stop, don't restart */
    nm_status st;

    r->method = choose_method(r, t_end);
    if (has_solver && (st = solver_create(r, r->sim->rtol, r->sim->atol, t_end)))
        return st;
    if ((st = next_break(r, 0.0, &b, &kink)))
        return st;
    if (has_solver
        && (st = set_stop_time(r, fmin(b, t_end), stop_after(r, b, t_end))))
        return st;

    for (long k = 0;; k++) {
        if ((st = stopped(r)))
            return st;
        double ts = (double)k * sample;
        int last = ts >= t_end - 1e-9 * sample;
        if (last)
            ts = t_end;
        double snap = fmax(1e-9 * sample, 16.0 * DBL_EPSILON * fabs(ts));

        while (b <= t_end && b <= ts + snap) {
            if (has_solver && !(fresh && b - t_cur <= snap)) {
                if ((st = advance(r, b)))
                    return st;
            }
            t_cur = b;
            r->ev.t_seg = b;
            if (r->model->n_sampled > 0 && (st = apply_samples(r, b)))
                return st;
            int live_now = r->live_waiting; /* live changes go in here, so restart */
            if (live_now && (st = live_apply(r, b)))
                return st;
            if (has_solver && (!kink || live_now)) {
                r->stats.restarts++;
                if ((st = restart_at(r, b)))
                    return st;
            }
            fresh = 1;
            if ((st = next_break(r, b, &b, &kink)))
                return st;
            if (has_solver
                && (st = set_stop_time(r, fmin(b, t_end), stop_after(r, b, t_end))))
                return st;
        }

        double t_eval = ts;
        if (fresh && fabs(ts - t_cur) <= snap) {
            t_eval = t_cur; /* at the segment's start: y is already there */
        } else if (has_solver) {
            if ((st = advance(r, ts)))
                return st;
            fresh = 0;
        }
        if ((st = emit_row(r, sink, ts, t_eval)))
            return st;
        if (last)
            return NM_OK;
        /* Live inputs: a controller with changes waiting makes the next
         * sample a breakpoint (unless one comes first), and the changes go in
         * at the restart above. CVODE may have stepped past that sample
         * already: then it interpolates there (CV_NORMAL), except with exact
         * delays, whose stored history must not reach beyond a restart: they
         * stop at the first sample CVODE has not passed. */
        if (r->live != NULL && !r->live_waiting && r->live->poll(r->live->ctx, ts)) {
            double tn = ts;
            if (has_solver
                && (st = step_check(r, nm__stepper_time(r->stepper, &tn), "GetCurrentTime")))
                return st;
            double k_stop = (double)(k + 1);
            if (r->record_steps && k_stop * sample < tn)
                k_stop = ceil(tn / sample - 1e-9);
            double t_stop = fmin(k_stop * sample, t_end);
            r->live_waiting = 1;
            if (t_stop < b) {
                b = t_stop;
                kink = 0;
                if (has_solver && b > tn
                    && (st = set_stop_time(r, b, fmin(r->t_stop, t_end))))
                    return st;
            }
        }
    }
}

/* nm__check_run for a run of t_end sampled every sample. */
static nm_status check_run(nm_sim *sim, double t_end, double sample)
{
    const nm_model *m = sim->model;
    nm_status st = nm__check_params(sim);
    if (st != NM_OK)
        return st;
    if (!(t_end > 0.0) || !isfinite(t_end))
        return nm__fail(sim, NM_ERR_USAGE, "the run's length is %g s; it must be a finite time > 0",
                        t_end);
    if (!(sample > 0.0) || !isfinite(sample))
        return nm__fail(sim, NM_ERR_USAGE, "the sample interval is %g s; it must be a finite "
                        "time > 0", sample);
    if (t_end / sample > NM_MAX_ROWS)
        return nm__fail(sim, NM_ERR_USAGE, "%g s sampled every %g s is %.3g rows, more than %.0e "
                        "(a longer sample interval or a shorter run)", t_end, sample,
                        t_end / sample, NM_MAX_ROWS);
    if (t_end / sim->max_step > NM_MAX_CAPPED_STEPS)
        return nm__fail(sim, NM_ERR_USAGE, "the longest step, %g s, makes %g s at least %.3g steps, "
                        "more than %.0e (a larger max step or a shorter run)", sim->max_step,
                        t_end, t_end / sim->max_step, NM_MAX_CAPPED_STEPS);
    char why[NM_ERRLEN];
    if (!nm__stimuli_ok(m, sim->p, sim->experiment, t_end, why, sizeof why))
        return nm__fail(sim, NM_ERR_USAGE, "%s", why);
    if (m->n_sampled > 0) {
        double *T = malloc((size_t)m->n_sampled * sizeof *T);
        if (T == NULL)
            return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
        m->sample_periods(sim->p, T);
        for (int i = 0; i < m->n_sampled; i++) {
            const nm_signal_info *q = &m->signals[m->sampled_states[i]];
            if (!(T[i] > 0.0) || !isfinite(T[i]))
                st = nm__fail(sim, NM_ERR_USAGE, "the sample period of %s (%s) is %g s; it must be "
                              "a finite time > 0", q->name, q->where, T[i]);
            else if (t_end / T[i] > NM_MAX_ROWS)
                st = nm__fail(sim, NM_ERR_USAGE, "%s (%s) sampled every %g s over %g s is %.3g "
                              "samples, more than %.0e", q->name, q->where, T[i], t_end,
                              t_end / T[i], NM_MAX_ROWS);
            if (st != NM_OK)
                break;
        }
        free(T);
    }
    return st;
}

nm_status nm__check_run(nm_sim *sim)
{
    return check_run(sim, nm__t_end(sim), nm__sample(sim));
}

int nm__stimuli_ok(const nm_model *m, const double *p, int experiment, double t_end, char *why,
                   size_t len)
{
    if (m->next_break == NULL)
        return 1;
    /* the first breakpoint evaluates every stimulus's times */
    nm_stim_check check = {.t_end = t_end};
    nm_eval ev = {.p = p, .experiment = experiment, .check = &check};
    m->next_break(&ev, 0.0, NULL);
    nm__format(why, len, "%s", check.error);
    return check.error[0] == '\0';
}

nm_status nm_sim_run(nm_sim *sim, const nm_sink *sink)
{
    return nm_sim_run_live(sim, sink, NULL);
}

nm__run_opts nm__run_defaults(nm_sim *sim)
{
    nm__run_opts o = {.t_end = NAN, .sample = NAN, .start_at_rest = sim->start_equilibrium,
                      .rest = &sim->start_rest};
    return o;
}

nm_status nm_sim_run_live(nm_sim *sim, const nm_sink *sink, const nm_live *live)
{
    if (sim == NULL) {
        if (sink != NULL && sink->end != NULL)
            sink->end(sink->ctx);
        return NM_ERR_USAGE;
    }
    nm__run_opts o = nm__run_defaults(sim);
    return nm__sim_run(sim, sink, live, &o);
}

nm_status nm__sim_run(nm_sim *sim, const nm_sink *sink, const nm_live *live,
                      const nm__run_opts *o)
{
    sim->error[0] = '\0';
    const nm_model *m = sim->model;
    nm_run r;
    memset(&r, 0, sizeof r);
    r.bad_rate = -1;
    r.sim = sim;
    r.model = m;
    r.t_start = nm__seconds();
    r.start_state = o->start_state;
    r.ev.p = sim->p;
    r.ev.experiment = sim->experiment;
    r.ev.t_seg = 0.0;
    r.ev.input_override = o->hold_inputs;
    r.ev.check = &r.check;
    double t_end = isnan(o->t_end) ? nm__t_end(sim) : o->t_end;
    double sample = isnan(o->sample) ? nm__sample(sim) : o->sample;
    r.check.t_end = t_end;

    nm_status st = NM_OK;
    if (m->n_state > 0 && (m->rhs == NULL || m->initial == NULL))
        st = nm__fail(sim, NM_ERR_USAGE, "model %s has no rhs or initial function",
                      m->name ? m->name : "?");
    if (st == NM_OK)
        st = check_run(sim, t_end, sample);
    if (st == NM_OK)
        st = nm__delays_create(sim, sim->delay_mode, sim->pade_order, t_end, &r.delays);
    r.ev.delays = r.delays;
    if (o->start_at_rest)
        nm__delays_without_history(r.delays);
    r.n_solve = m->n_state + nm__delays_n_aug(r.delays);
    r.record_steps = r.delays != NULL && sim->delay_mode == NM_DELAY_EXACT;
    if (st == NM_OK)
        st = run_alloc(&r);
    if (st == NM_OK && live != NULL)
        st = live_alloc(&r, live);
    if (st == NM_OK && sink != NULL && sink->begin != NULL) {
        errno = 0;
        st = sink->begin(sink->ctx, r.n_record, r.names, r.units);
        if (st != NM_OK)
            nm__fail(sim, st, "could not write the header: %s", sink_why(st, errno));
    }
    double *x_rest = NULL; /* --start equilibrium */
    if (o->rest != NULL)
        memset(o->rest, 0, sizeof *o->rest);
    if (st == NM_OK && o->start_at_rest && m->n_state > 0) {
        /* Its settling run, if it needs one, is a run of its own with its
         * own options: nothing of this one's is touched. */
        nm_rest at;
        memset(&at, 0, sizeof at);
        x_rest = malloc((size_t)m->n_state * sizeof *x_rest);
        st = x_rest == NULL ? nm__fail(sim, NM_ERR_MEMORY, "out of memory")
                            : nm_equilibrium_rest(sim, x_rest, &at);
        if (o->rest != NULL)
            *o->rest = at;
        r.start_state = x_rest;
    }
    if (st == NM_OK)
        st = integrate(&r, sink, t_end, sample);
    free(x_rest);
    if (o->final_state != NULL && r.y != NULL && m->n_state > 0)
        memcpy(o->final_state, N_VGetArrayPointer(r.y), (size_t)m->n_state * sizeof(double));
    /* Every row computed so far has gone to the sink; close it in any case. */
    if (sink != NULL && sink->end != NULL) {
        errno = 0;
        nm_status end = sink->end(sink->ctx);
        if (st == NM_OK && end != NM_OK)
            st = nm__fail(sim, end, "could not finish the output: %s", sink_why(end, errno));
    }
    run_free(&r);
    return st;
}
