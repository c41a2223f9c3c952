/*
 * The time stepper of a run: CVODE's BDF or ARKODE's ESDIRK behind one set
 * of calls, so that solver.c drives either the same way.
 *
 * BDF (variable order 1-5) is cheap per step on smooth stretches, but a
 * restart at a breakpoint starts it again at order 1 with a tiny step: a
 * noise held 1 ms costs ~20 steps a hold. An ESDIRK method (one step, no
 * history) restarts at full order and keeps its step size through
 * ARKStepReset, at ~5 implicit stages a step. Each call returns the
 * SUNDIALS function's own flag; nm__stepper_call names that function.
 */
#include <arkode/arkode_arkstep.h>
#include <cvode/cvode.h>
#include <cvode/cvode_ls.h>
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

enum { C_STEPS, C_RHS, C_JAC, C_JAC_RHS, C_ERR, C_CONV, C_SETUPS, C_COUNT };

struct nm_stepper {
    nm_method method;
    void *mem;
    /* CVODE: counts before the last CVodeReInit (which zeroes its own). */
    long base[C_COUNT];
};

static int is_dirk(const nm_stepper *s)
{
    return s->method == NM_METHOD_DIRK;
}

const char *nm__stepper_call(const nm_stepper *s, const char *op)
{
    /* Literals, not a formatted buffer: runs go on in threads (optimise). */
    static const char *const names[][3] = {
        {"Evolve", "CVode", "ARKStepEvolve"},
        {"ReInit", "CVodeReInit", "ARKStepReset"},
        {"SetJacFn", "CVodeSetJacFn", "ARKStepSetJacFn"},
        {"SetStopTime", "CVodeSetStopTime", "ARKStepSetStopTime"},
        {"SetMaxStep", "CVodeSetMaxStep", "ARKStepSetMaxStep"},
        {"GetErrWeights", "CVodeGetErrWeights", "ARKStepGetErrWeights"},
        {"GetLastOrder", "CVodeGetLastOrder", "ARKStepGetLastOrder"},
        {"GetDky", "CVodeGetDky", "ARKStepGetDky"},
        {"GetCurrentTime", "CVodeGetCurrentTime", "ARKStepGetCurrentTime"},
    };
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
        if (strcmp(op, names[i][0]) == 0)
            return names[i][is_dirk(s) ? 2 : 1];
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

nm_stepper *nm__stepper_create(nm_method method, SUNContext ctx, nm_rhs_fn f, double t0, N_Vector y)
{
    nm_stepper *s = calloc(1, sizeof *s);
    if (s == NULL)
        return NULL;
    s->method = method;
    if (is_dirk(s)) {
        s->mem = ARKStepCreate(NULL, f, t0, y, ctx);
        if (s->mem != NULL
            && (ARKStepSetTableNum(s->mem, NM_DIRK_TABLE, ARKODE_ERK_NONE) != ARK_SUCCESS
                || ARKStepSetInterpolantDegree(s->mem, NM_DIRK_DEGREE) != ARK_SUCCESS
                || ARKStepSetPredictorMethod(s->mem, NM_DIRK_PREDICTOR) != ARK_SUCCESS))
            ARKStepFree(&s->mem);
    } else {
        s->mem = CVodeCreate(CV_BDF, ctx);
        if (s->mem != NULL && CVodeInit(s->mem, f, t0, y) != CV_SUCCESS)
            CVodeFree(&s->mem);
    }
    if (s->mem == NULL) {
        free(s);
        return NULL;
    }
    return s;
}

void nm__stepper_free(nm_stepper **s)
{
    if (s == NULL || *s == NULL)
        return;
    if (is_dirk(*s))
        ARKStepFree(&(*s)->mem);
    else
        CVodeFree(&(*s)->mem);
    free(*s);
    *s = NULL;
}

int nm__stepper_setup(nm_stepper *s, void *user_data, double rtol, N_Vector abstol,
                      SUNLinearSolver LS, SUNMatrix A, long max_steps, int max_err_fails,
                      nm_err_fn on_error)
{
    int rc;
    if (is_dirk(s)) {
        if ((rc = ARKStepSetErrHandlerFn(s->mem, on_error, user_data)) != ARK_SUCCESS
            || (rc = ARKStepSetUserData(s->mem, user_data)) != ARK_SUCCESS
            || (rc = ARKStepSVtolerances(s->mem, rtol, abstol)) != ARK_SUCCESS
            || (rc = ARKStepSetLinearSolver(s->mem, LS, A)) != ARK_SUCCESS
            || (rc = ARKStepSetMaxNumSteps(s->mem, max_steps)) != ARK_SUCCESS)
            return rc;
        return ARKStepSetMaxErrTestFails(s->mem, max_err_fails);
    }
    if ((rc = CVodeSetErrHandlerFn(s->mem, on_error, user_data)) != CV_SUCCESS
        || (rc = CVodeSetUserData(s->mem, user_data)) != CV_SUCCESS
        || (rc = CVodeSVtolerances(s->mem, rtol, abstol)) != CV_SUCCESS
        || (rc = CVodeSetLinearSolver(s->mem, LS, A)) != CV_SUCCESS
        || (rc = CVodeSetMaxNumSteps(s->mem, max_steps)) != CV_SUCCESS)
        return rc;
    return CVodeSetMaxErrTestFails(s->mem, max_err_fails);
}

int nm__stepper_jac_fn(nm_stepper *s, nm_jac_fn jac)
{
    return is_dirk(s) ? ARKStepSetJacFn(s->mem, jac) : CVodeSetJacFn(s->mem, jac);
}

int nm__stepper_max_step(nm_stepper *s, double h)
{
    return is_dirk(s) ? ARKStepSetMaxStep(s->mem, h) : CVodeSetMaxStep(s->mem, h);
}

int nm__stepper_stop_time(nm_stepper *s, double t)
{
    return is_dirk(s) ? ARKStepSetStopTime(s->mem, t) : CVodeSetStopTime(s->mem, t);
}

int nm__stepper_evolve(nm_stepper *s, double tout, N_Vector y, double *tret, int one_step)
{
    if (is_dirk(s))
        return ARKStepEvolve(s->mem, tout, y, tret, one_step ? ARK_ONE_STEP : ARK_NORMAL);
    return CVode(s->mem, tout, y, tret, one_step ? CV_ONE_STEP : CV_NORMAL);
}

int nm__stepper_dky(nm_stepper *s, double t, int k, N_Vector dky)
{
    return is_dirk(s) ? ARKStepGetDky(s->mem, t, k, dky) : CVodeGetDky(s->mem, t, k, dky);
}

int nm__stepper_time(nm_stepper *s, double *t)
{
    return is_dirk(s) ? ARKStepGetCurrentTime(s->mem, t) : CVodeGetCurrentTime(s->mem, t);
}

int nm__stepper_step_size(nm_stepper *s, double *h)
{
    return is_dirk(s) ? ARKStepGetCurrentStep(s->mem, h) : CVodeGetCurrentStep(s->mem, h);
}

int nm__stepper_order(nm_stepper *s, int *q)
{
    if (is_dirk(s)) {
        *q = NM_DIRK_DEGREE;
        return ARK_SUCCESS;
    }
    return CVodeGetLastOrder(s->mem, q);
}

int nm__stepper_err_weights(nm_stepper *s, N_Vector w)
{
    return is_dirk(s) ? ARKStepGetErrWeights(s->mem, w) : CVodeGetErrWeights(s->mem, w);
}

int nm__stepper_local_errors(nm_stepper *s, N_Vector e)
{
    return is_dirk(s) ? ARKStepGetEstLocalErrors(s->mem, e) : CVodeGetEstLocalErrors(s->mem, e);
}

/* The counters as they stand, each method's way. */
static void counts_now(nm_stepper *s, long c[C_COUNT])
{
    memset(c, 0, C_COUNT * sizeof *c);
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
