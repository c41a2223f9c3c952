/*
 * The time stepper (stepper.c) on its own: the one-step methods reach each
 * stop in steps of about one size, not the controller's steps and a
 * clipped tail, and the stretch after a stop starts from a step of that size;
 * the derivatives at a BDF step's end from CVODE's Nordsieck array are
 * CVodeGetDky's to the bit.
 */
#include "test_util.h"

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include "../../runtime/src/nm_internal.h"

static long n_rhs; /* calls of oscillator() */

/* x' = v, v' = -x: x = cos t from (1, 0). */
static int oscillator(sunrealtype t, N_Vector y, N_Vector ydot, void *data)
{
    (void)t;
    (void)data;
    n_rhs++;
    double *x = N_VGetArrayPointer(y), *dx = N_VGetArrayPointer(ydot);
    dx[0] = x[1];
    dx[1] = -x[0];
    return 0;
}

static void no_errors(int code, const char *module, const char *function, char *msg, void *data)
{
    (void)code, (void)module, (void)function, (void)msg, (void)data;
}

/* Stops every 0.3 s to 1.5 s, without restarts (as at a kink): no step is
 * under half the one before it, and none that ends at a stop under 3/4 of
 * it (ARKODE's own plan, the controller's steps and a clipped tail: 0.043 s
 * after 0.081 s with ERK, 0.027 s after 0.136 s with ESDIRK). */
static void reaches_stops_in_equal_steps(nm_method method)
{
    SUNContext ctx = NULL;
    assert_int_equal(SUNContext_Create(NULL, &ctx), 0);
    N_Vector y = N_VNew_Serial(2, ctx), atol = N_VClone(y);
    N_VGetArrayPointer(y)[0] = 1.0;
    N_VGetArrayPointer(y)[1] = 0.0;
    N_VConst(1e-9, atol);
    SUNMatrix A = method == NM_METHOD_DIRK ? SUNDenseMatrix(2, 2, ctx) : NULL;
    SUNLinearSolver LS = A != NULL ? SUNLinSol_Dense(y, A, ctx) : NULL;
    nm_stepper *s = nm__stepper_create(method, ctx, oscillator, 0.0, y);
    assert_non_null(s);
    assert_int_equal(nm__stepper_setup(s, NULL, 1e-6, atol, LS, A, 10000, 20, 0.0, no_errors), 0);

    const double every = 0.3, t_end = 1.5;
    double t = 0.0, stop = every, h_last = 0.0, sizes[256];
    int n = 0, stretches = 0;
    assert_int_equal(nm__stepper_stop_time(s, stop, 2.0 * every), 0);
    while (t < t_end) {
        double tret = t;
        int rc = nm__stepper_evolve(s, stop, y, &tret, 1);
        assert_true(rc >= 0);
        double h = tret - t;
        if (h_last > 0.0 && !(h >= 0.5 * h_last))
            fail_msg("a step of %.3g s after one of %.3g s at t = %.6f", h, h_last, tret);
        assert_true(n < 256);
        sizes[n++] = h;
        h_last = h;
        t = tret;
        if (fabs(t - stop) <= 1e-12) {
            if (n > 1 && !(sizes[n - 1] >= 0.75 * sizes[n - 2]))
                fail_msg("stretch to %.1f s (%d steps): the last two are %.17g and %.17g s",
                         stop, n, sizes[n - 2], sizes[n - 1]);
            stretches += n > 1; /* (a stretch of one step proves nothing) */
            n = 0;
            stop += every;
            assert_int_equal(nm__stepper_stop_time(s, stop, stop + every), 0);
        }
    }
    assert_true(stretches >= 4);
    assert_near(N_VGetArrayPointer(y)[0], cos(t_end), 1e-5);

    nm__stepper_free(&s);
    if (LS != NULL)
        SUNLinSolFree(LS);
    if (A != NULL)
        SUNMatDestroy(A);
    N_VDestroy(atol);
    N_VDestroy(y);
    SUNContext_Free(&ctx);
}

/* ERK's first step after a stop: its past (the quintic the delay line and
 * the samples read) from the step's own stages and 2 right-hand sides,
 * where it took 4 (rtol 1e-8, stops every 0.25 s without restarts). Each
 * first step's middle is as close to cos t as its ends are (measured 1.01x
 * the larger end's error; bound 2x). */
static void erk_first_step_takes_its_stages(void **state)
{
    (void)state;
    SUNContext ctx = NULL;
    assert_int_equal(SUNContext_Create(NULL, &ctx), 0);
    N_Vector y = N_VNew_Serial(2, ctx), atol = N_VClone(y), mid = N_VClone(y);
    N_VGetArrayPointer(y)[0] = 1.0;
    N_VGetArrayPointer(y)[1] = 0.0;
    N_VConst(1e-11, atol);
    nm_stepper *s = nm__stepper_create(NM_METHOD_ERK, ctx, oscillator, 0.0, y);
    assert_non_null(s);
    assert_int_equal(nm__stepper_setup(s, NULL, 1e-8, atol, NULL, NULL, 10000, 20, 0.0, no_errors), 0);
    n_rhs = 0;
    const double every = 0.25, t_end = 2.0;
    double t = 0.0, stop = every, worst = 0.0;
    int firsts = 1, first = 1;
    assert_int_equal(nm__stepper_stop_time(s, stop, 2.0 * every), 0);
    while (t < t_end) {
        double tret = t, e0 = fabs(N_VGetArrayPointer(y)[0] - cos(t));
        assert_true(nm__stepper_evolve(s, stop, y, &tret, 1) >= 0);
        if (first) {
            double e1 = fabs(N_VGetArrayPointer(y)[0] - cos(tret)), tm = 0.5 * (t + tret);
            assert_int_equal(nm__stepper_dky(s, tm, 0, mid), 0);
            worst = fmax(worst, fabs(N_VGetArrayPointer(mid)[0] - cos(tm)) / fmax(e0, e1));
        }
        first = 0;
        t = tret;
        if (fabs(t - stop) <= 1e-12) {
            stop += every;
            assert_int_equal(nm__stepper_stop_time(s, stop, stop + every), 0);
            firsts += t < t_end;
            first = 1;
        }
    }
    nm_stats st;
    memset(&st, 0, sizeof st);
    nm__stepper_counts(s, &st);
    /* 6 a step attempt, 2 for each first step, and ERKStep's own start (f
     * at t = 0 and its initial step's estimate: 3 measured); 4 for each
     * first step would be 16 more */
    assert_int_equal(st.rhs, n_rhs);
    assert_true(n_rhs >= 6 * (st.steps + st.err_fails) + 2 * firsts);
    assert_true(n_rhs <= 6 * (st.steps + st.err_fails) + 2 * firsts + 4);
    if (!(worst <= 2.0))
        fail_msg("a first step's middle is %.3g times its ends' error", worst);
    nm__stepper_free(&s);
    N_VDestroy(mid);
    N_VDestroy(atol);
    N_VDestroy(y);
    SUNContext_Free(&ctx);
}

/* x, v an oscillator; z' = -z; p' = 0 v and m' = -0 x, zeros of changing
 * sign, whose signs CVodeGetDky's sums decide. */
static int zeros(sunrealtype t, N_Vector y, N_Vector ydot, void *data)
{
    (void)t;
    (void)data;
    double *x = N_VGetArrayPointer(y), *dx = N_VGetArrayPointer(ydot);
    dx[0] = x[1];
    dx[1] = -x[0];
    dx[2] = -x[2];
    dx[3] = 0.0 * x[1];
    dx[4] = -0.0 * x[0];
    return 0;
}

/* nm__cvode_dky_at_end against CVodeGetDky, every derivative 0..q after
 * every step of a BDF run (a stop at 0.7 s among them, where CVODE sets its
 * step's end to tstop), compared as bytes, signed zeros included; inside a
 * step it declines, and its caller takes CVodeGetDky. */
static void bdf_derivatives_are_cvodes(void **state)
{
    (void)state;
    SUNContext ctx = NULL;
    assert_int_equal(SUNContext_Create(NULL, &ctx), 0);
    const int n = 5;
    N_Vector y = N_VNew_Serial(n, ctx), mine[6], theirs = N_VClone(y);
    double y0[] = {1.0, 0.0, 1.0, 0.0, -0.0};
    memcpy(N_VGetArrayPointer(y), y0, sizeof y0);
    for (int k = 0; k < 6; k++)
        mine[k] = N_VClone(y);
    void *mem = CVodeCreate(CV_BDF, ctx);
    SUNMatrix A = SUNDenseMatrix(n, n, ctx);
    SUNLinearSolver LS = SUNLinSol_Dense(y, A, ctx);
    assert_int_equal(CVodeInit(mem, zeros, 0.0, y), 0);
    assert_int_equal(CVodeSStolerances(mem, 1e-8, 1e-10), 0);
    assert_int_equal(CVodeSetLinearSolver(mem, LS, A), 0);
    assert_int_equal(CVodeSetStopTime(mem, 0.7), 0);
    int steps = 0, stops = 0, compared = 0, negative_zeros = 0, q_max = 0;
    double t = 0.0, t_last = 0.0;
    while (t < 2.0) {
        int rc = CVode(mem, 2.0, y, &t, CV_ONE_STEP);
        assert_true(rc >= 0);
        int q = 0;
        assert_int_equal(CVodeGetLastOrder(mem, &q), 0);
        q_max = q > q_max ? q : q_max;
        steps++;
        stops += rc == CV_TSTOP_RETURN;
        assert_false(nm__cvode_dky_at_end(mem, 0.5 * (t_last + t), q, mine));
        assert_true(nm__cvode_dky_at_end(mem, t, q, mine));
        t_last = t;
        for (int k = 0; k <= q; k++) {
            assert_int_equal(CVodeGetDky(mem, t, k, theirs), 0);
            const double *a = N_VGetArrayPointer(mine[k]), *b = N_VGetArrayPointer(theirs);
            for (int i = 0; i < n; i++, compared++) {
                if (memcmp(&a[i], &b[i], sizeof a[i]) != 0)
                    fail_msg("t = %.17g, derivative %d of state %d: %.17g, CVodeGetDky %.17g", t,
                             k, i, a[i], b[i]);
                negative_zeros += b[i] == 0.0 && signbit(b[i]);
            }
        }
    }
    /* measured: 76 steps, 1 stop, orders up to 5, 1,935 numbers of which 2
     * negative zeros */
    assert_true(stops == 1 && q_max == 5 && negative_zeros > 0 && compared > 1000);
    CVodeFree(&mem);
    SUNLinSolFree(LS);
    SUNMatDestroy(A);
    for (int k = 0; k < 6; k++)
        N_VDestroy(mine[k]);
    N_VDestroy(theirs);
    N_VDestroy(y);
    SUNContext_Free(&ctx);
}

static void erk_reaches_stops_in_equal_steps(void **state)
{
    (void)state;
    reaches_stops_in_equal_steps(NM_METHOD_ERK);
}

static void dirk_reaches_stops_in_equal_steps(void **state)
{
    (void)state;
    reaches_stops_in_equal_steps(NM_METHOD_DIRK);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(erk_reaches_stops_in_equal_steps),
        cmocka_unit_test(dirk_reaches_stops_in_equal_steps),
        cmocka_unit_test(erk_first_step_takes_its_stages),
        cmocka_unit_test(bdf_derivatives_are_cvodes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
