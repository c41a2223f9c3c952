/*
 * The time stepper of a run: CVODE's BDF, ARKODE's ESDIRK or ARKODE's
 * explicit Runge-Kutta behind one set of calls, so that solver.c drives
 * each the same way.
 *
 * BDF (variable order 1-5) is cheap per step on smooth stretches, but a
 * restart at a breakpoint starts it again at order 1 with a tiny step: a
 * noise held 1 ms costs ~20 steps a hold. An ESDIRK method (one step, no
 * history) restarts at full order and keeps its step size through
 * ARKStepReset, at ~5 implicit stages a step. The explicit method, for
 * non-stiff models, where Newton iterations and linear solves are pure
 * overhead, restarts the same way at 6 right-hand sides a step and no
 * Jacobian; on a stiff model its step is bound by stability (slow, or
 * ARK_TOO_MUCH_WORK). It is ERKStep rather than ARKStep with only an
 * explicit part: the same tables without ARKStep's implicit and
 * mass-matrix bookkeeping at every stage. Each call
 * returns the SUNDIALS function's own flag; nm__stepper_call names that
 * function.
 */
#include <arkode/arkode_arkstep.h>
#include <arkode/arkode_erkstep.h>
#include <cvode/cvode.h>
#include <cvode/cvode_ls.h>
#include <float.h>
#include <math.h>
#include <nvector/nvector_serial.h>
#include <stdlib.h>
#include <string.h>

#include "nm_internal.h"

/* ESDIRK: order 4, L-stable, stiffly accurate (Kennedy & Carpenter 2003). */
#define NM_DIRK_TABLE ARKODE_ARK436L2SA_DIRK_6_3_4
/* Cubic Hermite dense output: y and y' at both ends of each step, as the
 * delay line's step polynomials need. y' at the end is evaluated, not
 * deduced from the last stage (ARKStepSetDeduceImplicitRhs): deduced, it
 * carries the Newton iteration's error, which cost the He pair's
 * perturbation run 6e-4 against 1.4e-5. */
#define NM_DIRK_DEGREE 3
/* Each stage's Newton iteration starts from the dense output extrapolated
 * ("maximum order"): 12 % fewer right-hand sides than from the previous
 * stage on that run, at the same error. */
#define NM_DIRK_PREDICTOR 1

/* Explicit: Dormand-Prince 5(4), 7 stages of which the last is the next
 * step's first (6 right-hand sides a step). Measured on the delay
 * benchmarks (tools/bench/delays.py) against Verner 6(5) and Fehlberg
 * 8(7): see docs/benchmarks.md, "Time steppers". */
#define NM_ERK_TABLE ARKODE_DORMAND_PRINCE_7_4_5
/*
 * ERK's dense output is its own (erk_keep), degree 5 like the method's
 * order: ARKODE's cubic Hermite made the past (the delays' history) and the
 * samples a lower order than the steps, whose error test does not see it
 * (x' = -x(t - 1), polynomial pieces, took 1 s steps and an error of 2.6e-3
 * at rtol 1e-8); ARKODE's degrees 4 and 5 cost right-hand sides at every
 * evaluation. Within a run of steps: the Hermite polynomial through y and
 * y' at the ends of the last two steps, no right-hand sides. The first step
 * after a restart or stop has no step before it: y and y' at its ends and
 * y' at 1/3 and 2/3 of it (2 right-hand sides, at y from the step's own
 * stages; erk_first). y and y' at a step's ends come from ARKODE's cubic
 * Hermite there, which holds them exactly.
 */
#define NM_ERK_POINTS 3
#define NM_ERK_COEFS 6
/* Dormand-Prince's stages after the first (whose right-hand side is the
 * last step's last), at c = 1/5, 3/10, 4/5, 8/9, 1, 1. */
#define NM_ERK_STAGES 6
/* ARKODE's own: cubic, as its default (degree 4 for this table) would
 * evaluate a right-hand side inside the step at every GetDky. */
#define NM_ERK_DEGREE 3
/* A stage whose right-hand side is not finite fails ERKStep's step for
 * good (ARK_UNREC_RHSFUNC_ERR), where CVODE and ARKStep retry it shorter:
 * nm retries from the last step's end, each time with the longest step a
 * quarter of the one that failed (the run's own longest step is put back
 * after), as many times as CVODE would (its MXNCF). */
#define NM_ERK_RETRIES 10
#define NM_ERK_RETRY_SHRINK 0.25

/* The one-step methods' step-size controllers: ARKODE's defaults, then
 * planned to the next stop (one_step_adapt). ESDIRK: ARKStep's PID
 * controller (arkAdaptPID) with arkSetDefaults' constants; ERK: ERKStep's
 * PI controller (arkAdaptPI) with ERKStepSetDefaults' own. The safety
 * factor is ARKODE's too: it applies it to what the controller returns. */
#define NM_DIRK_PID_K1 0.58
#define NM_DIRK_PID_K2 0.21
#define NM_DIRK_PID_K3 0.1
#define NM_DIRK_SAFETY 0.96
#define NM_DIRK_BIAS 1.5
#define NM_ERK_PI_K1 0.8
#define NM_ERK_PI_K2 0.31
#define NM_ERK_SAFETY 0.99
#define NM_ERK_BIAS 1.2
#define NM_ADAPT_TINY 1.0e-10
/* ARKODE's "fixed step bounds" (its defaults, for both methods): a passed
 * step whose successor would be 1-1.5x as long is kept as it is (for an
 * implicit method's Newton matrix). one_step_adapt applies them where it
 * does not plan, nor did for the last step: applied to a planned step they
 * held it short (the He pair's drive_noise: 58,332 steps instead of
 * 43,423), and ARKODE's own would undo a plan. ARKODE's are set to keep
 * only a step within rounding of the last. */
#define NM_KEEP_LOW 1.0
#define NM_KEEP_HIGH 1.5
/* A stop closer than this many of the controller's steps is reached in
 * equal steps. */
#define NM_PLAN_STEPS 4.0

enum { C_STEPS, C_RHS, C_JAC, C_JAC_RHS, C_ERR, C_CONV, C_SETUPS, C_COUNT };

struct nm_stepper {
    nm_method method;
    void *mem;
    /* CVODE: counts before the last CVodeReInit (which zeroes its own). */
    long base[C_COUNT];
    /* ERK: y and y' at the last n_pts step ends (oldest first) since the
     * last restart or stop, where a derivative may jump (broken: the next
     * step starts them again); the last step's polynomial of degree
     * poly_degree in s = (t - t_poly) / h_poly, NM_ERK_COEFS coefficients a
     * state (n_pts < 2: none, ARKODE's own); the right-hand side for the
     * first step's inner points (y_in, f_in), and how often it was called. */
    int n_pts, broken, poly_degree;
    double t_pts[NM_ERK_POINTS], t_poly, h_poly;
    N_Vector y_pts[NM_ERK_POINTS], f_pts[NM_ERK_POINTS], y_in, f_in[2];
    /* ERK: the state where the last step ended (or the run restarted), to
     * retry a step from (NM_ERK_RETRIES) */
    N_Vector y_acc;
    double t_acc;
    double h_max; /* the longest step asked for (0: none, ARKODE's way) */
    /* The one-step methods: the stop time, and the stop after it (HUGE_VAL:
     * none known), which their steps are planned to. */
    double t_stop, t_after;
    int planned; /* the last step the controller gave was planned */
    double *poly;
    double *work; /* ERK: erk_hermite's divided differences and Newton form */
    nm_rhs_fn f;
    void *user_data;
    long inner_rhs;
    /* ERK, the first step after a stop: the right-hand sides of its stages
     * as ERKStep evaluates them (erk_rhs), the last NM_ERK_STAGES calls in
     * a ring (n_stage calls so far, next: the slot for the next call). */
    int capture, n_stage, next_stage;
    double t_stage[NM_ERK_STAGES];
    N_Vector k_stage[NM_ERK_STAGES];
    /* ARKODE's errors go through ark_error to the run's handler; told: one
     * came during the last evolve call */
    nm_err_fn on_error;
    void *err_data;
    int told;
};

static int is_dirk(const nm_stepper *s)
{
    return s->method == NM_METHOD_DIRK;
}

static int is_erk(const nm_stepper *s)
{
    return s->method == NM_METHOD_ERK;
}

const char *nm__stepper_call(const nm_stepper *s, const char *op)
{
    /* Literals, not a formatted buffer: runs go on in threads (optimise). */
    static const char *const names[][4] = {
        {"Evolve", "CVode", "ARKStepEvolve", "ERKStepEvolve"},
        {"ReInit", "CVodeReInit", "ARKStepReset", "ERKStepReset"},
        {"SetJacFn", "CVodeSetJacFn", "ARKStepSetJacFn", "ERKStep (no Jacobian)"},
        {"SetStopTime", "CVodeSetStopTime", "ARKStepSetStopTime", "ERKStepSetStopTime"},
        {"SetMaxStep", "CVodeSetMaxStep", "ARKStepSetMaxStep", "ERKStepSetMaxStep"},
        {"GetErrWeights", "CVodeGetErrWeights", "ARKStepGetErrWeights", "ERKStepGetErrWeights"},
        {"GetLastOrder", "CVodeGetLastOrder", "ARKStepGetLastOrder", "ERKStepGetLastOrder"},
        {"GetDky", "CVodeGetDky", "ARKStepGetDky", "ERKStepGetDky"},
        {"GetCurrentTime", "CVodeGetCurrentTime", "ARKStepGetCurrentTime",
         "ERKStepGetCurrentTime"},
    };
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
        if (strcmp(op, names[i][0]) == 0)
            return names[i][is_erk(s) ? 3 : is_dirk(s) ? 2 : 1];
    return op;
}

const char *nm__ark_flag_name(int flag)
{
    switch (flag) {
    case ARK_TOO_MUCH_WORK: return "ARK_TOO_MUCH_WORK";
    case ARK_TOO_MUCH_ACC: return "ARK_TOO_MUCH_ACC";
    case ARK_ERR_FAILURE: return "ARK_ERR_FAILURE";
    case ARK_CONV_FAILURE: return "ARK_CONV_FAILURE";
    case ARK_LINIT_FAIL: return "ARK_LINIT_FAIL";
    case ARK_LSETUP_FAIL: return "ARK_LSETUP_FAIL";
    case ARK_LSOLVE_FAIL: return "ARK_LSOLVE_FAIL";
    case ARK_RHSFUNC_FAIL: return "ARK_RHSFUNC_FAIL";
    case ARK_FIRST_RHSFUNC_ERR: return "ARK_FIRST_RHSFUNC_ERR";
    case ARK_REPTD_RHSFUNC_ERR: return "ARK_REPTD_RHSFUNC_ERR";
    case ARK_UNREC_RHSFUNC_ERR: return "ARK_UNREC_RHSFUNC_ERR";
    case ARK_MEM_FAIL: return "ARK_MEM_FAIL";
    case ARK_MEM_NULL: return "ARK_MEM_NULL";
    case ARK_ILL_INPUT: return "ARK_ILL_INPUT";
    case ARK_BAD_K: return "ARK_BAD_K";
    case ARK_BAD_T: return "ARK_BAD_T";
    case ARK_BAD_DKY: return "ARK_BAD_DKY";
    case ARK_TOO_CLOSE: return "ARK_TOO_CLOSE";
    case ARK_NLS_OP_ERR: return "ARK_NLS_OP_ERR";
    default: return NULL;
    }
}

/*
 * The one-step methods' next step: ARKODE's own controller (the same
 * formula and constants as its default), planned to the next stop. ARKODE
 * takes the controller's steps towards a stop and clips the last one: on
 * the He pair's noise (a stop every 0.5 ms) a 0.49 ms step and a 0.015 ms
 * tail, whose tiny error then held the next steps short. Planned, a stop
 * within NM_PLAN_STEPS steps is reached in equal steps, none longer than
 * the controller's; a step that ends at a stop plans the stretch to the
 * stop after it. Further from a stop the steps are ARKODE's own, its fixed
 * step bounds (NM_KEEP_LOW, NM_KEEP_HIGH) included.
 */
static int one_step_adapt(N_Vector y, double t, double h1, double h2, double h3, double e1,
                          double e2, double e3, int q, int p, double *hnew, void *data)
{
    (void)y, (void)h2, (void)h3, (void)q;
    nm_stepper *s = data;
    double h, safety, bias;
    if (is_erk(s)) {
        double k1 = -NM_ERK_PI_K1 / p, k2 = NM_ERK_PI_K2 / p;
        h = h1 * pow(fmax(e1, NM_ADAPT_TINY), k1) * pow(fmax(e2, NM_ADAPT_TINY), k2);
        safety = NM_ERK_SAFETY;
        bias = NM_ERK_BIAS;
    } else {
        double k1 = -NM_DIRK_PID_K1 / p, k2 = NM_DIRK_PID_K2 / p, k3 = -NM_DIRK_PID_K3 / p;
        h = h1 * pow(fmax(e1, NM_ADAPT_TINY), k1) * pow(fmax(e2, NM_ADAPT_TINY), k2)
            * pow(fmax(e3, NM_ADAPT_TINY), k3);
        safety = NM_DIRK_SAFETY;
        bias = NM_DIRK_BIAS;
    }
    double stop = s->t_stop;
    if (fabs(stop - t) <= 100.0 * DBL_EPSILON * (fabs(t) + fabs(h1)))
        stop = s->t_after; /* (t: the end of the step, or its start if it failed) */
    double left = stop - t, taken = h * safety;
    int plan = left > 0.0 && left <= NM_PLAN_STEPS * taken;
    if (plan) {
        h = left / ceil(left / taken) / safety;
    } else if (!s->planned && e1 <= bias && h * safety > h1 * NM_KEEP_LOW
               && h * safety < h1 * NM_KEEP_HIGH * 1.000001) {
        /* (e1 is the biased error: the step passed if e1 <= bias; 1.000001
         * is ARKODE's ONEPSM) */
        h = h1 / safety;
    }
    s->planned = plan;
    *hnew = h;
    return 0;
}

/* ERKStep's right-hand side: the run's, and for the first step after a
 * stop each call's f kept (erk_first takes the step's stages from it). */
static int erk_rhs(sunrealtype t, N_Vector y, N_Vector ydot, void *data)
{
    nm_stepper *s = data;
    int rc = s->f(t, y, ydot, s->user_data);
    if (s->capture && rc == 0) {
        N_VScale(1.0, ydot, s->k_stage[s->next_stage]);
        s->t_stage[s->next_stage] = t;
        s->next_stage = (s->next_stage + 1) % NM_ERK_STAGES;
        s->n_stage++;
    }
    return rc;
}

nm_stepper *nm__stepper_create(nm_method method, SUNContext ctx, nm_rhs_fn f, double t0, N_Vector y)
{
    nm_stepper *s = calloc(1, sizeof *s);
    if (s == NULL)
        return NULL;
    s->method = method;
    s->t_stop = s->t_after = HUGE_VAL;
    if (is_erk(s)) {
        size_t n = (size_t)N_VGetLength(y);
        s->mem = ERKStepCreate(erk_rhs, t0, y, ctx);
        s->poly = malloc((n > 0 ? n : 1) * NM_ERK_COEFS * sizeof *s->poly);
        s->work = malloc((n > 0 ? n : 1) * 4 * NM_ERK_POINTS * sizeof *s->work);
        s->y_in = N_VClone(y);
        s->f_in[0] = N_VClone(y);
        s->f_in[1] = N_VClone(y);
        s->y_acc = N_VClone(y);
        int ok = s->poly != NULL && s->work != NULL && s->y_in != NULL && s->f_in[0] != NULL
                 && s->f_in[1] != NULL && s->y_acc != NULL;
        for (int k = 0; k < NM_ERK_STAGES; k++)
            ok = ok && (s->k_stage[k] = N_VClone(y)) != NULL;
        if (ok) {
            N_VScale(1.0, y, s->y_acc);
            s->t_acc = t0;
        }
        for (int k = 0; k < NM_ERK_POINTS; k++) {
            s->y_pts[k] = N_VClone(y);
            s->f_pts[k] = N_VClone(y);
            ok = ok && s->y_pts[k] != NULL && s->f_pts[k] != NULL;
        }
        s->f = f;
        s->broken = 1;
        if (s->mem != NULL
            && (!ok || ERKStepSetTableNum(s->mem, NM_ERK_TABLE) != ARK_SUCCESS
                || ERKStepSetInterpolantDegree(s->mem, NM_ERK_DEGREE) != ARK_SUCCESS
                || ERKStepSetAdaptivityFn(s->mem, one_step_adapt, s) != ARK_SUCCESS
                || ERKStepSetFixedStepBounds(s->mem, 1.0, 1.0) != ARK_SUCCESS))
            ERKStepFree(&s->mem);
    } else if (is_dirk(s)) {
        s->mem = ARKStepCreate(NULL, f, t0, y, ctx);
        if (s->mem != NULL
            && (ARKStepSetTableNum(s->mem, NM_DIRK_TABLE, ARKODE_ERK_NONE) != ARK_SUCCESS
                || ARKStepSetInterpolantDegree(s->mem, NM_DIRK_DEGREE) != ARK_SUCCESS
                || ARKStepSetPredictorMethod(s->mem, NM_DIRK_PREDICTOR) != ARK_SUCCESS
                || ARKStepSetAdaptivityFn(s->mem, one_step_adapt, s) != ARK_SUCCESS
                || ARKStepSetFixedStepBounds(s->mem, 1.0, 1.0) != ARK_SUCCESS))
            ARKStepFree(&s->mem);
    } else {
        s->mem = CVodeCreate(CV_BDF, ctx);
        if (s->mem != NULL && CVodeInit(s->mem, f, t0, y) != CV_SUCCESS)
            CVodeFree(&s->mem);
    }
    if (s->mem == NULL) {
        nm__stepper_free(&s);
        return NULL;
    }
    return s;
}

void nm__stepper_free(nm_stepper **s)
{
    if (s == NULL || *s == NULL)
        return;
    if (is_erk(*s))
        ERKStepFree(&(*s)->mem);
    else if (is_dirk(*s))
        ARKStepFree(&(*s)->mem);
    else
        CVodeFree(&(*s)->mem);
    N_Vector v[2 * NM_ERK_POINTS + 4 + NM_ERK_STAGES] = {(*s)->y_in, (*s)->f_in[0],
                                                          (*s)->f_in[1], (*s)->y_acc};
    for (int k = 0; k < NM_ERK_POINTS; k++) {
        v[4 + 2 * k] = (*s)->y_pts[k];
        v[5 + 2 * k] = (*s)->f_pts[k];
    }
    for (int k = 0; k < NM_ERK_STAGES; k++)
        v[4 + 2 * NM_ERK_POINTS + k] = (*s)->k_stage[k];
    for (size_t k = 0; k < sizeof v / sizeof v[0]; k++)
        if (v[k] != NULL)
            N_VDestroy(v[k]);
    free((*s)->poly);
    free((*s)->work);
    free(*s);
    *s = NULL;
}

/* ARKODE's error handler: the run's, noting that it was called. */
static void ark_error(int code, const char *module, const char *function, char *msg, void *data)
{
    nm_stepper *s = data;
    if (code != ARK_WARNING)
        s->told = 1;
    s->on_error(code, module, function, msg, s->err_data);
}

/* ARKODE 6.4 returns ARK_ERR_FAILURE at |h| = hmin without a message (its
 * arkEvolve's step-attempt loop returns before arkHandleFailure): give the
 * run the message arkHandleFailure would have. */
static void ark_untold(nm_stepper *s, int rc)
{
    if (rc != ARK_ERR_FAILURE || s->told)
        return;
    double t = NAN, h = NAN;
    nm__stepper_time(s, &t);
    nm__stepper_step_size(s, &h);
    char msg[160];
    nm__format(msg, sizeof msg, "At t = %g and h = %g, the error test failed repeatedly or with "
               "|h| = hmin", t, h);
    s->on_error(rc, "ARKODE", "ARKODE", msg, s->err_data);
}

int nm__stepper_setup(nm_stepper *s, void *user_data, double rtol, N_Vector abstol,
                      SUNLinearSolver LS, SUNMatrix A, long max_steps, int max_err_fails,
                      double min_step, nm_err_fn on_error)
{
    int rc;
    s->on_error = on_error;
    s->err_data = user_data;
    if (is_erk(s)) {
        s->user_data = user_data;
        if ((rc = ERKStepSetErrHandlerFn(s->mem, ark_error, s)) != ARK_SUCCESS
            || (rc = ERKStepSetUserData(s->mem, s)) != ARK_SUCCESS /* (erk_rhs) */
            || (rc = ERKStepSVtolerances(s->mem, rtol, abstol)) != ARK_SUCCESS
            || (rc = ERKStepSetMaxNumSteps(s->mem, max_steps)) != ARK_SUCCESS
            || (rc = ERKStepSetMinStep(s->mem, min_step)) != ARK_SUCCESS)
            return rc;
        return ERKStepSetMaxErrTestFails(s->mem, max_err_fails);
    }
    if (is_dirk(s)) {
        if ((rc = ARKStepSetErrHandlerFn(s->mem, ark_error, s)) != ARK_SUCCESS
            || (rc = ARKStepSetUserData(s->mem, user_data)) != ARK_SUCCESS
            || (rc = ARKStepSVtolerances(s->mem, rtol, abstol)) != ARK_SUCCESS
            || (rc = ARKStepSetLinearSolver(s->mem, LS, A)) != ARK_SUCCESS
            || (rc = ARKStepSetMaxNumSteps(s->mem, max_steps)) != ARK_SUCCESS
            || (rc = ARKStepSetMinStep(s->mem, min_step)) != ARK_SUCCESS)
            return rc;
        return ARKStepSetMaxErrTestFails(s->mem, max_err_fails);
    }
    if ((rc = CVodeSetErrHandlerFn(s->mem, on_error, user_data)) != CV_SUCCESS
        || (rc = CVodeSetUserData(s->mem, user_data)) != CV_SUCCESS
        || (rc = CVodeSVtolerances(s->mem, rtol, abstol)) != CV_SUCCESS
        || (rc = CVodeSetLinearSolver(s->mem, LS, A)) != CV_SUCCESS
        || (rc = CVodeSetMaxNumSteps(s->mem, max_steps)) != CV_SUCCESS
        || (rc = CVodeSetMinStep(s->mem, min_step)) != CV_SUCCESS)
        return rc;
    return CVodeSetMaxErrTestFails(s->mem, max_err_fails);
}

int nm__stepper_jac_fn(nm_stepper *s, nm_jac_fn jac)
{
    if (is_erk(s)) /* an explicit method takes none */
        return ARK_ILL_INPUT;
    return is_dirk(s) ? ARKStepSetJacFn(s->mem, jac) : CVodeSetJacFn(s->mem, jac);
}

int nm__stepper_max_step(nm_stepper *s, double h)
{
    if (is_erk(s)) {
        s->h_max = h;
        return ERKStepSetMaxStep(s->mem, h);
    }
    return is_dirk(s) ? ARKStepSetMaxStep(s->mem, h) : CVodeSetMaxStep(s->mem, h);
}

int nm__stepper_stop_time(nm_stepper *s, double t, double after)
{
    s->t_stop = t;
    s->t_after = after;
    if (is_erk(s))
        return ERKStepSetStopTime(s->mem, t);
    return is_dirk(s) ? ARKStepSetStopTime(s->mem, t) : CVodeSetStopTime(s->mem, t);
}

/*
 * The last step's polynomial, in s, from the Hermite polynomial through
 * the first n points' y and y' (the last step's two ends, or also the one
 * before): for each state, divided differences on the doubled nodes, then
 * the Newton form in powers of (x - t_poly) by Horner's rule, scaled by
 * h^j. Each operation runs over all states at once (the nodes are the
 * same for all), in the same order for each state as one state at a time.
 */
static void erk_hermite(nm_stepper *s, int n)
{
    size_t len = (size_t)N_VGetLength(s->y_pts[0]);
    int m = 2 * n;
    double z[2 * NM_ERK_POINTS];
    double *c = s->work, *a = s->work + (size_t)m * len; /* row j: state i at j * len + i */
    for (int j = 0; j < m; j++) {
        z[j] = s->t_pts[j / 2];
        memcpy(c + (size_t)j * len, N_VGetArrayPointer(s->y_pts[j / 2]), len * sizeof *c);
    }
    for (int k = 1; k < m; k++)
        for (int j = m - 1; j >= k; j--) {
            double *cj = c + (size_t)j * len;
            const double *prev = cj - len;
            if (k == 1 && j % 2 == 1) {
                memcpy(cj, N_VGetArrayPointer(s->f_pts[j / 2]), len * sizeof *cj);
                continue;
            }
            double dz = z[j] - z[j - k];
            for (size_t i = 0; i < len; i++)
                cj[i] = (cj[i] - prev[i]) / dz;
        }
    memset(a, 0, (size_t)m * len * sizeof *a);
    memcpy(a, c + (size_t)(m - 1) * len, len * sizeof *a);
    for (int r = m - 2; r >= 0; r--) {
        double d = s->t_poly - z[r];
        for (int j = m - 1 - r; j >= 1; j--) {
            double *aj = a + (size_t)j * len;
            const double *lower = aj - len;
            for (size_t i = 0; i < len; i++)
                aj[i] = lower[i] + d * aj[i];
        }
        const double *cr = c + (size_t)r * len;
        for (size_t i = 0; i < len; i++)
            a[i] = d * a[i] + cr[i];
    }
    double hk = 1.0;
    for (int j = 0; j < NM_ERK_COEFS; j++, hk *= s->h_poly) {
        const double *aj = j < m ? a + (size_t)j * len : NULL;
        for (size_t i = 0; i < len; i++)
            s->poly[i * NM_ERK_COEFS + (size_t)j] = aj != NULL ? aj[i] * hk : 0.0;
    }
    s->poly_degree = m - 1;
}

/* The factors of the k-th derivative in t of the last step's polynomial:
 * fall[j] = j! / (j - k)! / h^k, j >= k. */
static void erk_fall(const nm_stepper *s, int k, double fall[NM_ERK_COEFS])
{
    double scale = 1.0;
    for (int i = 0; i < k; i++)
        scale /= s->h_poly;
    for (int j = k; j < NM_ERK_COEFS; j++) {
        fall[j] = scale;
        for (int i = 0; i < k; i++)
            fall[j] *= j - i;
    }
}

/* One state's k-th derivative from its coefficients c at x in s (Horner's
 * rule on the derivative's coefficients, with erk_fall's factors). */
static inline double erk_derivative(const double *c, int k, const double *fall, double x)
{
    double v = 0.0;
    for (int j = NM_ERK_COEFS - 1; j >= k; j--)
        v = v * x + fall[j] * c[j];
    return v;
}

/* The last step's polynomial's k-th derivative in t, at t (it runs at every
 * sample). */
static void erk_eval(const nm_stepper *s, double t, int k, N_Vector out)
{
    sunindextype len = N_VGetLength(out);
    double *o = N_VGetArrayPointer(out);
    double x = (t - s->t_poly) / s->h_poly, fall[NM_ERK_COEFS];
    erk_fall(s, k, fall);
    for (sunindextype i = 0; i < len; i++)
        o[i] = erk_derivative(s->poly + (size_t)i * NM_ERK_COEFS, k, fall, x);
}

/* Dormand-Prince's continuous extension of order 4 from its seven stages
 * (Shampine 1986; Hairer, Norsett and Wanner, Solving ODEs I, II.6; the
 * coefficients as SciPy's RK45 gives them): y(t0 + s h) = y0 + h sum_i
 * k_i sum_j P[i][j] s^(j + 1); and the stages' nodes after the first. */
static const double erk_dense[NM_ERK_STAGES + 1][4] = {
    {1, -8048581381.0 / 2820520608, 8663915743.0 / 2820520608, -12715105075.0 / 11282082432},
    {0, 0, 0, 0},
    {0, 131558114200.0 / 32700410799, -68118460800.0 / 10900136933, 87487479700.0 / 32700410799},
    {0, -1754552775.0 / 470086768, 14199869525.0 / 1410260304, -10690763975.0 / 1880347072},
    {0, 127303824393.0 / 49829197408, -318862633887.0 / 49829197408,
     701980252875.0 / 199316789632},
    {0, -282668133.0 / 205662961, 2019193451.0 / 616988883, -1453857185.0 / 822651844},
    {0, 40617522.0 / 29380423, -110615467.0 / 29380423, 69997945.0 / 29380423},
};
static const double erk_nodes[NM_ERK_STAGES] = {1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1.0, 1.0};

/* The stages' right-hand sides of the step from t0 over h, oldest first
 * (k[0] the step's second stage), if erk_rhs kept all of them: its last
 * NM_ERK_STAGES calls, at the stages' times (a failed attempt's come
 * before them). */
static int erk_stages(const nm_stepper *s, double t0, double h, N_Vector k[NM_ERK_STAGES])
{
    if (s->n_stage < NM_ERK_STAGES)
        return 0;
    double tol = 64.0 * DBL_EPSILON * (fabs(t0) + fabs(h));
    for (int i = 0; i < NM_ERK_STAGES; i++) {
        int slot = (s->next_stage + i) % NM_ERK_STAGES;
        if (!(fabs(s->t_stage[slot] - (t0 + erk_nodes[i] * h)) <= tol))
            return 0;
        k[i] = s->k_stage[slot];
    }
    return 1;
}

/*
 * The first step's quintic: y and y' at both ends and y' at s = 1/3 and
 * 2/3. There y is Dormand-Prince's own continuous extension (error O(h^5))
 * from the step's stages, so that y' is evaluated once (the quintic's
 * error O(h^6)); without the stages, at the cubic's y, then once more at
 * the quintic's (the second round takes its error from O(h^5) to O(h^6)).
 * W maps (y0, h y0', y1, h y1', h y'(1/3), h y'(2/3)) to the coefficients
 * in s. A right-hand side that fails keeps the polynomial of the round
 * before.
 */
static void erk_first(nm_stepper *s)
{
    static const double W[NM_ERK_COEFS][NM_ERK_COEFS] = {
        {1, 0, 0, 0, 0, 0},
        {0, 1, 0, 0, 0, 0},
        {-30, -13.0 / 2, 30, -13.0 / 4, -27.0 / 4, -27.0 / 2},
        {110, 67.0 / 4, -110, 49.0 / 4, 135.0 / 4, 189.0 / 4},
        {-135, -18, 135, -63.0 / 4, -189.0 / 4, -54},
        {54, 27.0 / 4, -54, 27.0 / 4, 81.0 / 4, 81.0 / 4},
    };
    erk_hermite(s, 2);
    sunindextype len = N_VGetLength(s->y_in);
    double h = s->h_poly;
    N_Vector k[NM_ERK_STAGES + 1];
    int staged = erk_stages(s, s->t_poly, h, k + 1);
    k[0] = s->f_pts[0];
    for (int round = staged; round < 2; round++) {
        for (int q = 0; q < 2; q++) {
            double t = s->t_poly + h * (q + 1) / 3.0;
            if (staged) { /* (round 1 only) */
                double x = (q + 1) / 3.0, w[NM_ERK_STAGES + 1];
                for (int i = 0; i <= NM_ERK_STAGES; i++) {
                    const double *P = erk_dense[i];
                    w[i] = h * x * (P[0] + x * (P[1] + x * (P[2] + x * P[3])));
                }
                double *yi = N_VGetArrayPointer(s->y_in);
                const double *y0 = N_VGetArrayPointer(s->y_pts[0]);
                for (sunindextype j = 0; j < len; j++) {
                    double v = y0[j];
                    for (int i = 0; i <= NM_ERK_STAGES; i++)
                        v += w[i] * NV_Ith_S(k[i], j);
                    yi[j] = v;
                }
            } else {
                erk_eval(s, t, 0, s->y_in);
            }
            s->inner_rhs++;
            if (s->f(t, s->y_in, s->f_in[q], s->user_data) != 0)
                return;
        }
        for (sunindextype i = 0; i < len; i++) {
            double d[NM_ERK_COEFS] = {NV_Ith_S(s->y_pts[0], i), h * NV_Ith_S(s->f_pts[0], i),
                                      NV_Ith_S(s->y_pts[1], i), h * NV_Ith_S(s->f_pts[1], i),
                                      h * NV_Ith_S(s->f_in[0], i), h * NV_Ith_S(s->f_in[1], i)};
            double *c = s->poly + (size_t)i * NM_ERK_COEFS;
            for (int j = 0; j < NM_ERK_COEFS; j++) {
                c[j] = 0.0;
                for (int l = 0; l < NM_ERK_COEFS; l++)
                    c[j] += W[j][l] * d[l];
            }
        }
        s->poly_degree = 5;
    }
}

/* ERK, after a step to t: y and y' there (and at its start, when the
 * points start again there), and the step's polynomial. */
static int erk_keep(nm_stepper *s, double t)
{
    int rc;
    if (s->broken) {
        double h = 0.0;
        if ((rc = ERKStepGetLastStep(s->mem, &h)) != ARK_SUCCESS
            || (rc = ERKStepGetDky(s->mem, t - h, 0, s->y_pts[0])) != ARK_SUCCESS
            || (rc = ERKStepGetDky(s->mem, t - h, 1, s->f_pts[0])) != ARK_SUCCESS)
            return rc;
        s->t_pts[0] = t - h;
        s->n_pts = 1;
        s->broken = 0;
    }
    if (s->n_pts == NM_ERK_POINTS) { /* the oldest goes: its vectors take the new point */
        N_Vector y0 = s->y_pts[0], f0 = s->f_pts[0];
        for (int k = 1; k < NM_ERK_POINTS; k++) {
            s->t_pts[k - 1] = s->t_pts[k];
            s->y_pts[k - 1] = s->y_pts[k];
            s->f_pts[k - 1] = s->f_pts[k];
        }
        s->y_pts[NM_ERK_POINTS - 1] = y0;
        s->f_pts[NM_ERK_POINTS - 1] = f0;
        s->n_pts--;
    }
    int n = s->n_pts;
    if ((rc = ERKStepGetDky(s->mem, t, 0, s->y_pts[n])) != ARK_SUCCESS
        || (rc = ERKStepGetDky(s->mem, t, 1, s->f_pts[n])) != ARK_SUCCESS)
        return rc;
    s->t_pts[n] = t;
    N_VScale(1.0, s->y_pts[n], s->y_acc);
    s->t_acc = t;
    s->n_pts = ++n;
    s->t_poly = s->t_pts[n - 2];
    s->h_poly = t - s->t_poly;
    if (n == NM_ERK_POINTS)
        erk_hermite(s, NM_ERK_POINTS);
    else
        erk_first(s);
    return ARK_SUCCESS;
}

int nm__stepper_evolve(nm_stepper *s, double tout, N_Vector y, double *tret, int one_step)
{
    s->told = 0;
    if (is_erk(s)) {
        s->capture = s->broken;
        s->n_stage = s->next_stage = 0;
        int rc = ERKStepEvolve(s->mem, tout, y, tret, one_step ? ARK_ONE_STEP : ARK_NORMAL);
        int retried = 0;
        for (; one_step && rc == ARK_UNREC_RHSFUNC_ERR && retried < NM_ERK_RETRIES; retried++) {
            double h = 0.0;
            if (ERKStepGetCurrentStep(s->mem, &h) != ARK_SUCCESS
                || nm__stepper_restart(s, s->t_acc, s->y_acc) != ARK_SUCCESS
                || ERKStepSetMaxStep(s->mem, NM_ERK_RETRY_SHRINK * h) != ARK_SUCCESS)
                break;
            s->told = 0;
            rc = ERKStepEvolve(s->mem, tout, y, tret, ARK_ONE_STEP);
        }
        if (retried > 0 && ERKStepSetMaxStep(s->mem, s->h_max) != ARK_SUCCESS && rc >= 0)
            rc = ARK_ILL_INPUT;
        ark_untold(s, rc);
        if (rc < 0 || !one_step)
            return rc;
        int kept = erk_keep(s, *tret);
        /* At a stop (a breakpoint, a kink) a derivative may jump: the next
         * step's polynomial must not reach back across it. */
        if (rc == ARK_TSTOP_RETURN)
            s->broken = 1;
        return kept != ARK_SUCCESS ? kept : rc;
    }
    if (is_dirk(s)) {
        int rc = ARKStepEvolve(s->mem, tout, y, tret, one_step ? ARK_ONE_STEP : ARK_NORMAL);
        ark_untold(s, rc);
        return rc;
    }
    return CVode(s->mem, tout, y, tret, one_step ? CV_ONE_STEP : CV_NORMAL);
}

int nm__stepper_dky(nm_stepper *s, double t, int k, N_Vector dky)
{
    if (is_erk(s) && s->n_pts >= 2 && k >= 0) {
        erk_eval(s, t, k, dky);
        return ARK_SUCCESS;
    }
    if (is_erk(s)) /* no step since the (re)start */
        return ERKStepGetDky(s->mem, t, k, dky);
    return is_dirk(s) ? ARKStepGetDky(s->mem, t, k, dky) : CVodeGetDky(s->mem, t, k, dky);
}

int nm__stepper_dky_all(nm_stepper *s, double t, int q, N_Vector *dky)
{
    if (!is_erk(s) && !is_dirk(s) && nm__cvode_dky_at_end(s->mem, t, q, dky))
        return CV_SUCCESS;
    for (int k = 0; k <= q; k++) {
        int rc = nm__stepper_dky(s, t, k, dky[k]);
        if (rc < 0)
            return rc;
    }
    return CV_SUCCESS;
}

int nm__stepper_taylor(const nm_stepper *s, double t, int q, const int *list, int n, double *out)
{
    if (!is_erk(s) || s->n_pts < 2 || q < 0 || q >= NM_ERK_COEFS)
        return 0;
    /* erk_eval's k-th derivatives, term by term as it computes them, over
     * k!: the same numbers, without a vector per derivative */
    double x = (t - s->t_poly) / s->h_poly, fall[NM_ERK_COEFS][NM_ERK_COEFS], fact[NM_ERK_COEFS];
    for (int k = 0; k <= q; k++) {
        erk_fall(s, k, fall[k]);
        fact[k] = k > 0 ? fact[k - 1] * k : 1.0;
    }
    for (int j = 0; j < n; j++) {
        const double *c = s->poly + (size_t)list[j] * NM_ERK_COEFS;
        double *o = out + (size_t)j * (size_t)(q + 1);
        for (int k = 0; k <= q; k++)
            o[k] = erk_derivative(c, k, fall[k], x) / fact[k];
    }
    return 1;
}

int nm__stepper_time(nm_stepper *s, double *t)
{
    if (is_erk(s))
        return ERKStepGetCurrentTime(s->mem, t);
    return is_dirk(s) ? ARKStepGetCurrentTime(s->mem, t) : CVodeGetCurrentTime(s->mem, t);
}

int nm__stepper_step_size(nm_stepper *s, double *h)
{
    if (is_erk(s))
        return ERKStepGetCurrentStep(s->mem, h);
    return is_dirk(s) ? ARKStepGetCurrentStep(s->mem, h) : CVodeGetCurrentStep(s->mem, h);
}

int nm__stepper_order(nm_stepper *s, int *q)
{
    if (is_erk(s)) {
        *q = s->n_pts >= 2 ? s->poly_degree : NM_ERK_DEGREE;
        return ARK_SUCCESS;
    }
    if (is_dirk(s)) {
        *q = NM_DIRK_DEGREE;
        return ARK_SUCCESS;
    }
    return CVodeGetLastOrder(s->mem, q);
}

int nm__stepper_err_weights(nm_stepper *s, N_Vector w)
{
    if (is_erk(s))
        return ERKStepGetErrWeights(s->mem, w);
    return is_dirk(s) ? ARKStepGetErrWeights(s->mem, w) : CVodeGetErrWeights(s->mem, w);
}

int nm__stepper_local_errors(nm_stepper *s, N_Vector e)
{
    if (is_erk(s))
        return ERKStepGetEstLocalErrors(s->mem, e);
    return is_dirk(s) ? ARKStepGetEstLocalErrors(s->mem, e) : CVodeGetEstLocalErrors(s->mem, e);
}

/* The counters as they stand, each method's way. */
static void counts_now(nm_stepper *s, long c[C_COUNT])
{
    memset(c, 0, C_COUNT * sizeof *c);
    if (is_erk(s)) { /* no Jacobians, iterations or linear solves */
        ERKStepGetNumSteps(s->mem, &c[C_STEPS]);
        ERKStepGetNumRhsEvals(s->mem, &c[C_RHS]);
        c[C_RHS] += s->inner_rhs;
        ERKStepGetNumErrTestFails(s->mem, &c[C_ERR]);
        return;
    }
    if (is_dirk(s)) {
        long fe = 0;
        ARKStepGetNumSteps(s->mem, &c[C_STEPS]);
        ARKStepGetNumRhsEvals(s->mem, &fe, &c[C_RHS]);
        ARKStepGetNumJacEvals(s->mem, &c[C_JAC]);
        ARKStepGetNumLinRhsEvals(s->mem, &c[C_JAC_RHS]);
        ARKStepGetNumErrTestFails(s->mem, &c[C_ERR]);
        ARKStepGetNumNonlinSolvConvFails(s->mem, &c[C_CONV]);
        ARKStepGetNumLinSolvSetups(s->mem, &c[C_SETUPS]);
        return;
    }
    CVodeGetNumSteps(s->mem, &c[C_STEPS]);
    CVodeGetNumRhsEvals(s->mem, &c[C_RHS]);
    CVodeGetNumJacEvals(s->mem, &c[C_JAC]);
    CVodeGetNumLinRhsEvals(s->mem, &c[C_JAC_RHS]);
    CVodeGetNumErrTestFails(s->mem, &c[C_ERR]);
    CVodeGetNumNonlinSolvConvFails(s->mem, &c[C_CONV]);
    CVodeGetNumLinSolvSetups(s->mem, &c[C_SETUPS]);
}

int nm__stepper_restart(nm_stepper *s, double t, N_Vector y)
{
    if (is_erk(s)) { /* keeps its step size and counters; the dense output starts again */
        s->n_pts = 0;
        s->broken = 1;
        N_VScale(1.0, y, s->y_acc);
        s->t_acc = t;
        return ERKStepReset(s->mem, t, y);
    }
    if (is_dirk(s)) /* keeps its step size and counters */
        return ARKStepReset(s->mem, t, y);
    long c[C_COUNT];
    counts_now(s, c);
    for (int k = 0; k < C_COUNT; k++)
        s->base[k] += c[k];
    return CVodeReInit(s->mem, t, y);
}

void nm__stepper_counts(nm_stepper *s, nm_stats *st)
{
    long c[C_COUNT];
    counts_now(s, c);
    for (int k = 0; k < C_COUNT; k++)
        c[k] += s->base[k];
    st->steps = c[C_STEPS];
    st->rhs = c[C_RHS];
    st->jac = c[C_JAC];
    st->jac_rhs = c[C_JAC_RHS];
    st->err_fails = c[C_ERR];
    st->conv_fails = c[C_CONV];
    st->setups = c[C_SETUPS];
}
