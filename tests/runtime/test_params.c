/* Params, experiments and recording on the handle, with exact messages. */
#define _POSIX_C_SOURCE 200809L /* mkstemp, fdopen */
#include "test_models.h"
#include "test_util.h"

#include "../../runtime/src/nm_internal.h"

static void defaults_and_derived(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_pendulum);
    assert_non_null(sim);
    /* the first experiment is selected: its set tau = 40 ms applies */
    assert_near(nm_sim_param(sim, "tau"), 0.04, 0.0);
    assert_near(nm_sim_param(sim, "Kp"), 1200.0, 0.0);
    assert_near(nm_sim_param(sim, "Kp_total"), 1200.0 - 70.0 * 9.81 * 0.9, 1e-9);
    assert_true(isnan(nm_sim_param(sim, "nope")));
    /* a derived param follows the one it is derived from */
    assert_int_equal(nm_sim_set(sim, "Kp", 2000.0), NM_OK);
    assert_near(nm_sim_param(sim, "Kp_total"), 2000.0 - 70.0 * 9.81 * 0.9, 1e-9);
    /* unless it was given itself */
    assert_int_equal(nm_sim_set(sim, "Kp_total", 5.0), NM_OK);
    assert_int_equal(nm_sim_set(sim, "Kp", 1000.0), NM_OK);
    assert_near(nm_sim_param(sim, "Kp_total"), 5.0, 0.0);
    nm_sim_destroy(sim);
}

static void set_errors(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_pendulum);
    assert_int_equal(nm_sim_set(sim, "Kp", 5000.0), NM_ERR_BOUNDS);
    assert_string_equal(nm_sim_error(sim),
                        "value 5000 of Kp is outside its bounds [0, 3000] N*m/rad");
    assert_near(nm_sim_param(sim, "Kp"), 1200.0, 0.0); /* unchanged */
    assert_int_equal(nm_sim_set(sim, "Kp", -1.0), NM_ERR_BOUNDS);
    assert_int_equal(nm_sim_set(sim, "Kp", 3000.0), NM_OK); /* bounds are inclusive */

    assert_int_equal(nm_sim_set(sim, "Kq", 1.0), NM_ERR_NAME);
    assert_string_equal(nm_sim_error(sim), "unknown param 'Kq' (did you mean 'Kp'?)");
    assert_int_equal(nm_sim_set(sim, "kk", 1.0), NM_ERR_NAME); /* "m" is as near, with case */
    assert_string_equal(nm_sim_error(sim), "unknown param 'kk' (did you mean 'Kp'?)");
    assert_int_equal(nm_sim_set(sim, "stiffness", 1.0), NM_ERR_NAME);
    assert_string_equal(nm_sim_error(sim), "unknown param 'stiffness'");
    assert_int_equal(nm_sim_set(sim, "Kp", NAN), NM_ERR_USAGE);
    nm_sim_destroy(sim);
}

static void set_text(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_pendulum);
    assert_int_equal(nm_sim_set_text(sim, "tau=40ms"), NM_OK);
    assert_near(nm_sim_param(sim, "tau"), 0.04, 1e-15);
    assert_int_equal(nm_sim_set_text(sim, "tau=50 ms"), NM_OK);
    assert_near(nm_sim_param(sim, "tau"), 0.05, 1e-15);
    assert_int_equal(nm_sim_set_text(sim, " tau = 0.06 "), NM_OK);
    assert_near(nm_sim_param(sim, "tau"), 0.06, 0.0);
    assert_int_equal(nm_sim_set_text(sim, "Kp=1.5 kN*m/rad"), NM_OK);
    assert_near(nm_sim_param(sim, "Kp"), 1500.0, 1e-9);

    assert_int_equal(nm_sim_set_text(sim, "tau=40 m"), NM_ERR_UNIT);
    assert_string_equal(nm_sim_error(sim), "40 m is m (length), tau needs ms (time)"); /* declared */
    assert_int_equal(nm_sim_set_text(sim, "Kp=3 kg*m"), NM_ERR_UNIT);
    assert_string_equal(nm_sim_error(sim),
                        "3 kg*m is kg*m, Kp needs N*m/rad (torque or energy)");
    assert_int_equal(nm_sim_set_text(sim, "tau=40 rad"), NM_ERR_UNIT);
    assert_string_equal(nm_sim_error(sim), "40 rad is dimensionless, tau needs ms (time)");
    assert_int_equal(nm_sim_set_text(sim, "tau=40 xyz"), NM_ERR_UNIT);
    assert_string_equal(nm_sim_error(sim), "unknown unit 'xyz' in '40 xyz'");
    assert_int_equal(nm_sim_set_text(sim, "Kp=5 kN*m/rad"), NM_ERR_BOUNDS);
    assert_string_equal(nm_sim_error(sim),
                        "value 5000 of Kp is outside its bounds [0, 3000] N*m/rad");
    assert_int_equal(nm_sim_set_text(sim, "Kq=5"), NM_ERR_NAME);
    assert_string_equal(nm_sim_error(sim), "unknown param 'Kq' (did you mean 'Kp'?)");
    assert_int_equal(nm_sim_set_text(sim, "tau"), NM_ERR_USAGE);
    assert_string_equal(nm_sim_error(sim), "expected NAME=VALUE, got 'tau'");
    assert_int_equal(nm_sim_set_text(sim, "tau="), NM_ERR_USAGE);
    assert_string_equal(nm_sim_error(sim), "expected NAME=VALUE, got 'tau='");
    assert_int_equal(nm_sim_set_text(sim, "=3"), NM_ERR_USAGE);
    assert_near(nm_sim_param(sim, "tau"), 0.06, 0.0); /* every failure left it alone */
    nm_sim_destroy(sim);
}

/* An experiment's settings apply on selection; the user's values win
 * whether they were set before or after. */
static void experiments_and_user_values(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_pendulum);
    assert_int_equal(nm_sim_set(sim, "Kp", 900.0), NM_OK);
    assert_int_equal(nm_sim_select(sim, "slow"), NM_OK); /* sets tau 0.04, Kp 600 */
    assert_near(nm_sim_param(sim, "Kp"), 900.0, 0.0);
    assert_near(nm_sim_param(sim, "tau"), 0.04, 0.0);
    assert_int_equal(nm_sim_select(sim, "quiet"), NM_OK); /* tau back to its default */
    assert_near(nm_sim_param(sim, "tau"), 0.035, 0.0);
    assert_near(nm_sim_param(sim, "Kd"), 100.0, 0.0);
    assert_int_equal(nm_sim_set(sim, "Kd", 50.0), NM_OK);
    assert_int_equal(nm_sim_select(sim, "quiet"), NM_OK);
    assert_near(nm_sim_param(sim, "Kd"), 50.0, 0.0);

    assert_int_equal(nm_sim_select(sim, "quite"), NM_ERR_NAME);
    assert_string_equal(nm_sim_error(sim),
                        "unknown experiment or variant 'quite' (did you mean 'quiet'?)");
    nm_sim_destroy(sim);

    sim = nm_sim_create(&nm_test_decay);
    assert_int_equal(nm_sim_select(sim, "x"), NM_ERR_NAME);
    assert_string_equal(nm_sim_error(sim), "unknown experiment 'x': the model has none");
    nm_sim_destroy(sim);
}

static int run_rows(nm_sim *sim, mem_sink *out)
{
    nm_sink sink = mem_sink_of(out);
    assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
    return out->n_row;
}

/* What is recorded, and for how long. */
static void recording_and_duration(void **state)
{
    (void)state;
    mem_sink out;
    nm_sim *sim = nm_sim_create(&nm_test_pendulum);
    /* experiment 'quiet': 2 s every 10 ms, n_record 0: the declared outputs */
    assert_int_equal(nm_sim_select(sim, "quiet"), NM_OK);
    assert_int_equal(run_rows(sim, &out), 201);
    assert_int_equal(out.n, 2);
    assert_string_equal(out.names[1], "theta");
    assert_string_equal(out.names[2], "reflex");
    assert_string_equal(out.units[1], "rad");
    mem_free(&out);

    /* the user's t_end and sample win over the experiment's, in any order */
    assert_int_equal(nm_sim_set_t_end(sim, 0.5), NM_OK);
    assert_int_equal(nm_sim_select(sim, "push_recovery"), NM_OK);
    assert_int_equal(run_rows(sim, &out), 501);
    assert_int_equal(out.n, 3);
    mem_free(&out);

    assert_int_equal(nm_sim_record(sim, "omega, t,push"), NM_OK);
    assert_int_equal(nm_sim_select(sim, "quiet"), NM_OK); /* the user's list stays */
    assert_int_equal(run_rows(sim, &out), 51);
    assert_int_equal(out.n, 2);
    assert_string_equal(out.names[1], "omega");
    assert_string_equal(out.names[2], "push");
    assert_string_equal(out.units[1], "rad/s");
    mem_free(&out);

    assert_int_equal(nm_sim_record(sim, "omega,thet"), NM_ERR_NAME);
    assert_string_equal(nm_sim_error(sim), "unknown signal 'thet' (did you mean 'theta'?)");
    assert_int_equal(nm_sim_record(sim, "omega,,theta"), NM_ERR_USAGE);
    assert_string_equal(nm_sim_error(sim),
                        "expected signal names separated by commas, got 'omega,,theta'");
    assert_int_equal(nm_sim_record(sim, "omega,theta, omega"), NM_ERR_USAGE);
    assert_string_equal(nm_sim_error(sim), "'omega' is listed twice");
    assert_int_equal(nm_sim_set_t_end(sim, -1.0), NM_ERR_USAGE);
    assert_string_equal(nm_sim_error(sim), "t_end must be a positive time, got -1 s");
    assert_int_equal(nm_sim_set_sample(sim, 0.0), NM_ERR_USAGE);
    assert_string_equal(nm_sim_error(sim), "sample must be a positive time, got 0 s");
    assert_int_equal(nm_sim_set_tolerances(sim, 1e-6, 0.0), NM_ERR_USAGE);
    assert_string_equal(nm_sim_error(sim), "tolerances must be positive, got rtol = 1e-06, atol = 0");
    nm_sim_destroy(sim);
}

/* k in [0, 10] 1/s and k2 = 2 k in [0, 10]; experiment 'fast' sets k = 20. */
static const nm_param_info bounded_params[] = {
    {.name = "k", .unit = "1/s", .dim = {0, 0, -1, 0, 0, 0, 0}, .lo = 0.0, .hi = 10.0, .doc = "",
     .where = "b.nm:2"},
    {.name = "k2", .unit = "1/s", .dim = {0, 0, -1, 0, 0, 0, 0}, .lo = 0.0, .hi = 10.0, .doc = "",
     .where = "b.nm:3"},
};
static const nm_signal_info bounded_signals[] = {{"x", "1", NM_SIGNAL_STATE, "b.nm:4", 0, 0, 0, 0, 0, NULL, 0}};
static const nm_setting fast_set[] = {{0, 20.0}};
static const nm_experiment bounded_experiments[] = {
    {"ok", NULL, 1.0, 0.1, 0, NULL, 0, NULL},
    {"fast", NULL, 1.0, 0.1, 1, fast_set, 0, NULL},
};

static void bounded_defaults(double *p, const unsigned char *given)
{
    if (!given[0])
        p[0] = 2.0;
    if (!given[1])
        p[1] = 2.0 * p[0];
}

static void bounded_initial(const nm_eval *ev, double *x0)
{
    (void)ev;
    x0[0] = 1.0;
}

static int bounded_rhs(const nm_eval *ev, double t, const double *x, double *dx)
{
    (void)t;
    dx[0] = -ev->p[1] * x[0];
    return 0;
}

static const nm_model bounded_model = {
    .abi = NM_ABI_VERSION, .name = "b", .n_state = 1, .n_param = 2, .n_signal = 1,
    .n_experiment = 2, .params = bounded_params, .signals = bounded_signals,
    .experiments = bounded_experiments, .param_defaults = bounded_defaults,
    .initial = bounded_initial, .rhs = bounded_rhs,
};

/* Bounds mean one thing everywhere: a run refuses a value outside them,
 * whether an experiment set it or a default computed it, before any row. */
static void runs_check_bounds(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&bounded_model);
    mem_sink out;
    nm_sink sink = mem_sink_of(&out);
    assert_int_equal(nm_sim_select(sim, "fast"), NM_OK);
    assert_int_equal(nm_sim_run(sim, &sink), NM_ERR_BOUNDS);
    assert_string_equal(nm_sim_error(sim), "param k = 20 1/s (b.nm:2, set by experiment 'fast') "
                                           "is outside its bounds [0, 10] 1/s");
    assert_int_equal(out.began, 0);
    assert_int_equal(out.ended, 1);
    mem_free(&out);

    assert_int_equal(nm_sim_select(sim, "ok"), NM_OK);
    assert_int_equal(nm_sim_set(sim, "k", 8.0), NM_OK);
    nm_rows *rows = nm_rows_create();
    assert_int_equal(nm_sim_run_rows(sim, rows), NM_ERR_BOUNDS);
    assert_string_equal(nm_sim_error(sim), "param k2 = 16 1/s (b.nm:3, its default) is outside "
                                           "its bounds [0, 10] 1/s");
    assert_int_equal(nm_rows_count(rows), 0);
    assert_int_equal(nm_sim_set(sim, "k", 5.0), NM_OK); /* k2 = 10: on the bound */
    assert_int_equal(nm_sim_run_rows(sim, rows), NM_OK);
    assert_int_equal(nm_rows_count(rows), 11);
    nm_rows_destroy(rows);
    nm_sim_destroy(sim);
}

/* --params is all or nothing: a bad entry takes back the ones before it. */
static void load_params_all_or_nothing(void **state)
{
    (void)state;
    char path[] = "/tmp/nm_test_paramsXXXXXX";
    int fd = mkstemp(path);
    assert_true(fd >= 0);
    FILE *f = fdopen(fd, "w");
    fputs("{\"params\": {\"k\": 3, \"kk\": 1}}", f);
    fclose(f);
    nm_sim *sim = nm_sim_create(&bounded_model);
    assert_int_equal(nm_sim_load_params(sim, path), NM_ERR_NAME);
    char want[256];
    snprintf(want, sizeof want, "'%s': unknown param 'kk' (did you mean 'k'?)", path);
    assert_string_equal(nm_sim_error(sim), want);
    assert_near(nm_sim_param(sim, "k"), 2.0, 0.0);
    assert_near(nm_sim_param(sim, "k2"), 4.0, 0.0);
    f = fopen(path, "w");
    fputs("{\"params\": {\"k\": 3, \"k2\": 1e2}}", f);
    fclose(f);
    assert_int_equal(nm_sim_load_params(sim, path), NM_ERR_BOUNDS);
    snprintf(want, sizeof want, "'%s': value 100 of k2 is outside its bounds [0, 10] 1/s", path);
    assert_string_equal(nm_sim_error(sim), want);
    assert_near(nm_sim_param(sim, "k"), 2.0, 0.0);
    remove(path);
    nm_sim_destroy(sim);
}

/* An array of 3 instances u as the compiler writes it: one row for the
 * param u.k (p[0..2]), one for each of the states u.x and u.r (an
 * instance's lie together: x at 0, 2, 4, r at 1, 3, 5), and one delay row
 * standing for a delay of x per element. */
static const nm_param_info array_params[] = {
    {.name = "u.k", .unit = "1/s", .dim = {0, 0, -1, 0, 0, 0, 0}, .lo = 0.0, .hi = 10.0, .doc = "",
     .where = "a.nm:2", .count = 3, .split = 1, .first = 0, .stride = 1},
    {.name = "g", .unit = "1", .lo = -HUGE_VAL, .hi = HUGE_VAL, .doc = "", .where = "a.nm:9",
     .first = 3},
};
static const nm_signal_info array_signals[] = {
    {"u.x", "1", NM_SIGNAL_STATE, "a.nm:3", 3, 1, 0, 2, 0, NULL, 0},
    {"u.r", "1", NM_SIGNAL_STATE, "a.nm:4", 3, 1, 1, 2, 0, NULL, 0},
};
static const double array_scale[] = {1.0, 2.0};
static const int array_delay_states[] = {0};
static const int array_delay_stride[] = {2};
static const nm_delay_info array_delays[] = {
    {"delay(x, T)", "a.nm:5", 0, 0, NULL, 1.0, 0, 1, array_delay_states, 3, NULL, array_delay_stride,
     1, array_delay_states, array_delay_stride, 0, NULL},
};

static void array_defaults(double *p, const unsigned char *given)
{
    for (int i = 0; i < 3; i++)
        if (!given[i])
            p[i] = 1.0 + i;
    if (!given[3])
        p[3] = 1.0;
}

static void array_initial(const nm_eval *ev, double *x0)
{
    (void)ev;
    for (int i = 0; i < 6; i++)
        x0[i] = 1.0;
}

static int array_rhs(const nm_eval *ev, double t, const double *x, double *dx)
{
    for (int i = 0; i < 3; i++) {
        dx[2 * i] = -ev->p[i] * nm_delayed(ev, i, t, x);
        dx[2 * i + 1] = 0.0;
    }
    return 0;
}

static void array_signals_at(const nm_eval *ev, double t, const double *x, double *y)
{
    (void)ev;
    (void)t;
    for (int i = 0; i < 6; i++)
        y[i] = x[i];
}

static void array_times(const double *p, double *T)
{
    (void)p;
    for (int i = 0; i < 3; i++)
        T[i] = 0.01;
}

static double array_source(const nm_eval *ev, int which, double t, const double *x)
{
    (void)ev;
    (void)t;
    return x[2 * which];
}

static double array_history(const nm_eval *ev, int which, double t)
{
    (void)ev;
    (void)which;
    (void)t;
    return 0.0;
}

/* Each x reads its own x (through its delay); r reads nothing. */
static const int array_reads_x[] = {0};
static const int array_reads_x_stride[] = {2};
static const nm_jac_row array_jac[] = {{1, array_reads_x, array_reads_x_stride}, {0, NULL, NULL}};

static const nm_model array_model = {
    .abi = NM_ABI_VERSION, .name = "a", .n_state = 6, .n_param = 4, .n_signal = 6,
    .params = array_params, .signals = array_signals, .state_scale = array_scale,
    .param_defaults = array_defaults, .initial = array_initial, .rhs = array_rhs,
    .signals_at = array_signals_at, .n_delay = 3, .delays = array_delays,
    .delay_times = array_times, .delay_source = array_source, .delay_history = array_history,
    .n_param_row = 2, .n_signal_row = 2, .n_delay_row = 1, .jac_rows = array_jac,
};

/* The runtime's view of an array: one row per element, named pool[k].x,
 * at first + k * stride; an array's name sets and records every element. */
static void arrays_expand_to_elements(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&array_model);
    assert_non_null(sim);
    assert_near(nm_sim_param(sim, "u[2].k"), 3.0, 0.0);
    assert_true(isnan(nm_sim_param(sim, "u.k"))); /* the elements differ */
    assert_int_equal(nm_sim_set(sim, "u.k", 4.0), NM_OK);
    assert_near(nm_sim_param(sim, "u.k"), 4.0, 0.0);
    assert_int_equal(nm_sim_set(sim, "u[1].k", 5.0), NM_OK);
    assert_near(nm_sim_param(sim, "u[0].k"), 4.0, 0.0);
    assert_near(nm_sim_param(sim, "u[1].k"), 5.0, 0.0);
    assert_int_equal(nm_sim_set(sim, "u[3].k", 1.0), NM_ERR_NAME);
    assert_int_equal(nm_sim_set(sim, "u.k", 11.0), NM_ERR_BOUNDS);
    assert_int_equal(nm_sim_record(sim, "u.x, g_missing"), NM_ERR_NAME);
    assert_int_equal(nm_sim_record(sim, "u.r,u.x"), NM_OK);
    assert_int_equal(nm_sim_set_t_end(sim, 0.1), NM_OK);
    nm_rows *rows = nm_rows_create();
    assert_int_equal(nm_sim_run_rows(sim, rows), NM_OK);
    assert_int_equal(nm_rows_width(rows), 7);
    const char *want[] = {"t", "u[0].r", "u[1].r", "u[2].r", "u[0].x", "u[1].x", "u[2].x"};
    for (int k = 0; k < 7; k++)
        assert_string_equal(nm_rows_name(rows, k), want[k]);
    /* x' = -k x(t - 10 ms) from 1, history 0: x = 1 until 10 ms, then falls
     * faster for u[1] (k = 5) than for u[0] (k = 4). */
    const double *last = nm_rows_data(rows) + (nm_rows_count(rows) - 1) * 7;
    assert_near(last[1], 1.0, 0.0);
    assert_true(last[5] < last[4] && last[4] < 1.0 && last[5] > 0.0);
    nm_rows_destroy(rows);
    nm_sim_destroy(sim);
}

/* The sparse Jacobian's pattern (the diagonal, and what each row reads, per
 * element), its colouring (no two columns of one colour share a row: here
 * one colour for all), and a run with KLU as with dense LU. */
static void arrays_solve_sparse(void **state)
{
    (void)state;
    char why[128] = "";
    nm_sparse *S = nm__sparse_create(&array_model, 6, why, sizeof why);
    assert_non_null(S);
    assert_int_equal(nm__sparse_nnz(S), 6);
    assert_int_equal(nm__sparse_n_color(S), 1);
    nm__sparse_free(S);

    double last[2][7];
    for (int k = 0; k < 2; k++) {
        nm_sim *sim = nm_sim_create(&array_model);
        nm_sim_set_linsol(sim, k == 0 ? NM_LINSOL_DENSE : NM_LINSOL_KLU);
        assert_int_equal(nm_sim_set_t_end(sim, 0.5), NM_OK);
        nm_rows *rows = nm_rows_create();
        assert_int_equal(nm_sim_run_rows(sim, rows), NM_OK);
        memcpy(last[k], nm_rows_data(rows) + (nm_rows_count(rows) - 1) * 7, sizeof last[k]);
        nm_rows_destroy(rows);
        nm_sim_destroy(sim);
    }
    for (int j = 0; j < 7; j++)
        assert_near(last[1][j], last[0][j], 1e-6 * fabs(last[0][j]) + 1e-12);
    assert_true(last[0][1] > 0.5 && last[0][1] < 0.7); /* u[0].x: 1 at 10 ms, then about exp(-t) */

    static const int outside[] = {6};
    nm_jac_row bad_jac[] = {{1, outside, NULL}, {0, NULL, NULL}};
    nm_model bad = array_model;
    bad.jac_rows = bad_jac;
    assert_null(nm__sparse_create(&bad, 6, why, sizeof why));
    assert_string_equal(why, "the Jacobian's pattern names a state outside the model");
}

/* A table whose rows do not cover the model (two elements at one index), an
 * index that cannot go into a name, or a delay reading a state outside the
 * model is not run: nm_sim_create refuses it. */
static void arrays_with_overlapping_rows_are_refused(void **state)
{
    (void)state;
    nm_signal_info bad_signals[2];
    memcpy(bad_signals, array_signals, sizeof bad_signals);
    bad_signals[1].first = 2; /* u.r on u.x's element 1 */
    nm_model bad = array_model;
    bad.signals = bad_signals;
    assert_null(nm_sim_create(&bad));
    memcpy(bad_signals, array_signals, sizeof bad_signals);
    bad_signals[0].split = 40; /* past the end of "u.x": no place for the index */
    assert_null(nm_sim_create(&bad));
    static const int far_state[] = {6};
    nm_delay_info bad_delays[1];
    memcpy(bad_delays, array_delays, sizeof bad_delays);
    bad_delays[0].states = far_state; /* element 0 would read state 6 of 6 */
    nm_model bad_delay = array_model;
    bad_delay.delays = bad_delays;
    assert_null(nm_sim_create(&bad_delay));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(defaults_and_derived),
        cmocka_unit_test(set_errors),
        cmocka_unit_test(set_text),
        cmocka_unit_test(experiments_and_user_values),
        cmocka_unit_test(recording_and_duration),
        cmocka_unit_test(runs_check_bounds),
        cmocka_unit_test(load_params_all_or_nothing),
        cmocka_unit_test(arrays_expand_to_elements),
        cmocka_unit_test(arrays_with_overlapping_rows_are_refused),
        cmocka_unit_test(arrays_solve_sparse),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
