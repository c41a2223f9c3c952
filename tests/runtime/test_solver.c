/* nm_sim_run against problems with known answers, each with its tolerance. */
#include "test_models.h"
#include "test_util.h"

/* x' = -k x: every sample against exp(-k t); rtol 1e-8 keeps the global
 * relative error below 1e-6 over 2 s (k t <= 4). */
static void decay_matches_exponential(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_decay);
    assert_non_null(sim);
    assert_int_equal(nm_sim_set_tolerances(sim, 1e-8, 1e-12), NM_OK);
    assert_int_equal(nm_sim_set_t_end(sim, 2.0), NM_OK);
    assert_int_equal(nm_sim_set_sample(sim, 0.01), NM_OK);
    mem_sink out;
    nm_sink sink = mem_sink_of(&out);
    assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
    assert_string_equal(nm_sim_error(sim), "");
    assert_int_equal(out.began, 1);
    assert_int_equal(out.ended, 1);
    assert_int_equal(out.n, 1); /* no outputs declared: every state */
    assert_string_equal(out.names[0], "t");
    assert_string_equal(out.names[1], "x");
    assert_string_equal(out.units[0], "s");
    assert_int_equal(out.n_row, 201);
    for (int r = 0; r < out.n_row; r++) {
        double t = mem_at(&out, r, 0);
        assert_true(t == r * 0.01 || (r == 200 && t == 2.0)); /* computed, not accumulated */
        double want = exp(-2.0 * t);
        if (fabs(mem_at(&out, r, 1) - want) > 1e-6 * want)
            fail_msg("x(%g) = %.17g, want %.17g", t, mem_at(&out, r, 1), want);
    }
    assert_true(mem_at(&out, out.n_row - 1, 0) == 2.0);
    mem_free(&out);
    nm_sim_destroy(sim);
}

/* A param set through the API changes the dynamics; a rerun is independent. */
static void decay_param_and_rerun(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_decay);
    assert_int_equal(nm_sim_set(sim, "k", 0.5), NM_OK);
    assert_int_equal(nm_sim_set_tolerances(sim, 1e-8, 1e-12), NM_OK);
    for (int run = 0; run < 2; run++) {
        mem_sink out;
        nm_sink sink = mem_sink_of(&out);
        assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
        /* defaults without an experiment: t_end 1 s, sample t_end / 1000 */
        assert_int_equal(out.n_row, 1001);
        assert_near(mem_at(&out, 1000, 0), 1.0, 0.0);
        assert_near(mem_at(&out, 1000, 1), exp(-0.5), 1e-6 * exp(-0.5));
        mem_free(&out);
    }
    nm_sim_destroy(sim);
}

/* The grid ends at t_end also when t_end is not a multiple of sample, and a
 * t_end within 1e-9 * sample of a grid point is not duplicated. */
static void sample_grid_ends_at_t_end(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_decay);
    mem_sink out;
    nm_sink sink = mem_sink_of(&out);
    nm_sim_set_t_end(sim, 1.0);
    nm_sim_set_sample(sim, 0.3);
    assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
    assert_int_equal(out.n_row, 5);
    assert_true(mem_at(&out, 3, 0) == 3 * 0.3);
    assert_true(mem_at(&out, 4, 0) == 1.0);
    mem_free(&out);

    sink = mem_sink_of(&out);
    nm_sim_set_t_end(sim, 0.3);
    nm_sim_set_sample(sim, 0.1); /* 3 * 0.1 = 0.30000000000000004 */
    assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
    assert_int_equal(out.n_row, 4);
    assert_true(mem_at(&out, 3, 0) == 0.3);
    mem_free(&out);
    nm_sim_destroy(sim);
}

/* x' = step(0.5, 1): x = max(0, t - 0.5) exactly up to the solver's
 * tolerance, which needs the restart at the breakpoint; z' = pulse(0.2,
 * 0.1, 3): z = 3 * clamp(t - 0.2, 0, 0.1). */
static void step_breakpoints(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_step);
    nm_sim_set_t_end(sim, 1.0);
    nm_sim_set_sample(sim, 0.05);
    mem_sink out;
    nm_sink sink = mem_sink_of(&out);
    assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
    assert_int_equal(out.n, 4);
    assert_int_equal(out.n_row, 21);
    int saw_break = 0;
    for (int r = 0; r < out.n_row; r++) {
        double t = mem_at(&out, r, 0);
        double x = mem_at(&out, r, 1), z = mem_at(&out, r, 2);
        double u = mem_at(&out, r, 3), w = mem_at(&out, r, 4);
        assert_near(x, fmax(0.0, t - 0.5), 1e-8);
        assert_near(z, 3.0 * fmin(fmax(t - 0.2, 0.0), 0.1), 1e-8);
        /* right-continuous inputs: the sample at a jump shows the new value */
        assert_near(u, t >= 0.5 ? 1.0 : 0.0, 0.0);
        assert_near(w, t >= 0.2 && t < 0.29 ? 3.0 : 0.0, 0.0);
        if (t == 0.5) {
            saw_break = 1;
            assert_near(u, 1.0, 0.0);
            assert_near(x, 0.0, 1e-12);
        }
    }
    assert_true(saw_break);
    /* 0.2 and 0.30000000000000004 are grid points: pulse on at 0.2, off after 0.3 */
    assert_near(mem_at(&out, 4, 4), 3.0, 0.0);
    assert_near(mem_at(&out, 6, 4), 0.0, 0.0);
    mem_free(&out);
    nm_sim_destroy(sim);
}

/* A grid that never lands on the break still integrates across it. */
static void step_break_between_samples(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_step);
    nm_sim_set_t_end(sim, 1.0);
    nm_sim_set_sample(sim, 0.07);
    mem_sink out;
    nm_sink sink = mem_sink_of(&out);
    assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
    for (int r = 0; r < out.n_row; r++) {
        double t = mem_at(&out, r, 0);
        assert_near(mem_at(&out, r, 1), fmax(0.0, t - 0.5), 1e-8);
    }
    assert_near(mem_at(&out, out.n_row - 1, 0), 1.0, 0.0);
    mem_free(&out);
    nm_sim_destroy(sim);
}

/* x' = x^2 blows up at t = 1: NM_ERR_SOLVER, one line naming the time,
 * CVODE's reason and the dominating state with its declaration, the rows up
 * to the failure delivered and the sink closed. */
static void blowup_reports_failure(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_blowup);
    nm_sim_set_t_end(sim, 2.0);
    nm_sim_set_sample(sim, 0.01);
    mem_sink out;
    nm_sink sink = mem_sink_of(&out);
    assert_int_equal(nm_sim_run(sim, &sink), NM_ERR_SOLVER);
    const char *err = nm_sim_error(sim);
    print_message("blow-up: %s\n", err);
    assert_non_null(strstr(err, "solver failed at t = "));
    /* x first; the label depends on whether CVODE had a local error estimate */
    const char *x = strstr(err, ": x (blowup.nm:3) ");
    assert_non_null(x);
    assert_true(strstr(err, "states dominating the local error: x (blowup.nm:3) ") == x - 33
                || strstr(err, "states changing fastest: x (blowup.nm:3) ") == x - 23);
    assert_null(strstr(err, "y (blowup.nm:4) 0%"));
    assert_null(strchr(err, '\n'));
    assert_int_equal(out.ended, 1);
    assert_true(out.n_row >= 90);
    double t_last = mem_at(&out, out.n_row - 1, 0);
    assert_true(t_last >= 0.9 && t_last < 1.0);
    /* global error grows like 1/(1-t)^2 on a blow-up: a loose check */
    assert_near(mem_at(&out, 90, 1), 1.0 / (1.0 - 0.9), 1e-2);
    double t_fail = strtod(strstr(err, "t = ") + 4, NULL);
    assert_true(t_fail > t_last && t_fail < 1.0 + 1e-3);
    mem_free(&out);
    nm_sim_destroy(sim);
}

/* Tighter tolerances carry the blow-up closer to t = 1; the reported time is
 * cut, not rounded, so it never claims to have reached 1. */
static void blowup_time_is_truncated(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_blowup);
    nm_sim_set_t_end(sim, 2.0);
    nm_sim_set_sample(sim, 0.01);
    nm_sim_set_tolerances(sim, 1e-10, 1e-14);
    mem_sink out;
    nm_sink sink = mem_sink_of(&out);
    assert_int_equal(nm_sim_run(sim, &sink), NM_ERR_SOLVER);
    const char *err = nm_sim_error(sim);
    if (strncmp(err, "solver failed at t = 0.99", 25) != 0)
        fail_msg("%s", err);
    /* and the rows are accurate at this tolerance: x = 1/(1 - t) */
    for (int r = 0; r < out.n_row; r++) {
        double t = mem_at(&out, r, 0);
        assert_near(mem_at(&out, r, 1) * (1.0 - t), 1.0, 1e-5);
    }
    mem_free(&out);
    nm_sim_destroy(sim);
}

/* A model without states is only sampled. */
static void stateless_model(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_stateless);
    nm_sim_set_sample(sim, 0.1);
    mem_sink out;
    nm_sink sink = mem_sink_of(&out);
    assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
    assert_int_equal(out.n_row, 11);
    assert_near(mem_at(&out, 4, 1), 0.5, 1e-12);
    assert_near(mem_at(&out, 10, 1), 1.0, 0.0);
    mem_free(&out);
    nm_sim_destroy(sim);
}

/* The pendulum's push experiment (pulse 0.5..0.6 s) runs to the end. */
static void pendulum_experiment_runs(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_pendulum);
    mem_sink out;
    nm_sink sink = mem_sink_of(&out);
    assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
    assert_int_equal(out.n_row, 3001);
    assert_int_equal(out.n, 3);
    assert_string_equal(out.names[2], "push");
    assert_near(mem_at(&out, 500, 2), 40.0, 0.0);
    assert_near(mem_at(&out, 599, 2), 40.0, 0.0);
    assert_near(mem_at(&out, 600, 2), 0.0, 0.0);
    mem_free(&out);
    nm_sim_destroy(sim);
}

/* ------------------------------------------------ signals_some */

/* x' = -x, x(0) = 1, and the lets a = 2 x, b = a + 1, c = b^2 (the chain),
 * d = -x (alone), each counted when signals_some computes it. */
static long lets_computed[4];

static const nm_signal_info lets_signals[] = {
    {"x", "1", NM_SIGNAL_STATE, "lets.nm:2", 0, 0, 0, 0, 0, NULL, 0},
    {"a", "1", NM_SIGNAL_LET, "lets.nm:3", 0, 0, 1, 0, 0, NULL, 0},
    {"b", "1", NM_SIGNAL_LET, "lets.nm:4", 0, 0, 2, 0, 0, NULL, 0},
    {"c", "1", NM_SIGNAL_LET, "lets.nm:5", 0, 0, 3, 0, 0, NULL, 0},
    {"d", "1", NM_SIGNAL_LET, "lets.nm:6", 0, 0, 4, 0, 0, NULL, 0},
};
static const int lets_reads_at[] = {0, 0, 1, 2, 2};
static const int lets_reads[] = {0, 1};
static const int lets_signal_let[] = {-1, 0, 1, 2, 3};

static void lets_initial(const nm_eval *ev, double *x0)
{
    (void)ev;
    x0[0] = 1.0;
}

static int lets_rhs(const nm_eval *ev, double t, const double *x, double *dx)
{
    (void)ev;
    (void)t;
    dx[0] = -x[0];
    return 0;
}

static void lets_signals_at(const nm_eval *ev, double t, const double *x, double *y)
{
    (void)ev;
    (void)t;
    y[0] = x[0];
    y[1] = 2.0 * x[0];
    y[2] = y[1] + 1.0;
    y[3] = y[2] * y[2];
    y[4] = -x[0];
}

static void lets_signals_some(const nm_eval *ev, double t, const double *x, double *y,
                              const unsigned char *need)
{
    (void)ev;
    (void)t;
    double v[4] = {0};
    if (need[0])
        lets_computed[0]++, v[0] = 2.0 * x[0];
    if (need[1])
        lets_computed[1]++, v[1] = v[0] + 1.0;
    if (need[2])
        lets_computed[2]++, v[2] = v[1] * v[1];
    if (need[3])
        lets_computed[3]++, v[3] = -x[0];
    y[0] = x[0];
    for (int k = 0; k < 4; k++)
        if (need[k])
            y[k + 1] = v[k];
}

static const nm_model lets_model = {
    .abi = NM_ABI_VERSION, .name = "lets", .n_state = 1, .n_signal = 5, .signals = lets_signals,
    .initial = lets_initial, .rhs = lets_rhs, .signals_at = lets_signals_at,
    .n_signal_row = 5, .n_let = 4, .let_reads_at = lets_reads_at, .let_reads = lets_reads,
    .signal_let = lets_signal_let, .signals_some = lets_signals_some,
};

/* The rows of a run of lets_model recording names, and how many times each
 * let was computed. */
static void lets_run(const char *names, mem_sink *out)
{
    nm_sim *sim = nm_sim_create(&lets_model);
    assert_non_null(sim);
    assert_int_equal(nm_sim_set_t_end(sim, 1.0), NM_OK);
    assert_int_equal(nm_sim_set_sample(sim, 0.1), NM_OK);
    assert_int_equal(nm_sim_record(sim, names), NM_OK);
    memset(lets_computed, 0, sizeof lets_computed);
    nm_sink sink = mem_sink_of(out);
    assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
    assert_int_equal(out->n_row, 11);
    nm_sim_destroy(sim);
}

/* A sample computes the lets its recorded signals read, through other
 * lets, and no other; the values are those of a run recording all (which
 * needs every let: signals_at computes them, uncounted). */
static void samples_compute_only_the_lets_recorded(void **state)
{
    (void)state;
    mem_sink all, c, d, x;
    lets_run("x,a,b,c,d", &all);
    for (int k = 0; k < 4; k++)
        assert_int_equal(lets_computed[k], 0);
    lets_run("c", &c);
    assert_int_equal(lets_computed[0], 11);
    assert_int_equal(lets_computed[1], 11);
    assert_int_equal(lets_computed[2], 11);
    assert_int_equal(lets_computed[3], 0);
    lets_run("d", &d);
    for (int k = 0; k < 4; k++)
        assert_int_equal(lets_computed[k], k == 3 ? 11 : 0);
    lets_run("x", &x);
    for (int k = 0; k < 4; k++)
        assert_int_equal(lets_computed[k], 0);
    for (int r = 0; r < 11; r++) {
        assert_true(mem_at(&c, r, 0) == mem_at(&all, r, 0));
        assert_true(mem_at(&c, r, 1) == mem_at(&all, r, 4));
        assert_true(mem_at(&d, r, 1) == mem_at(&all, r, 5));
        assert_true(mem_at(&x, r, 1) == mem_at(&all, r, 1));
        assert_near(mem_at(&c, r, 1), pow(2.0 * exp(-mem_at(&c, r, 0)) + 1.0, 2), 1e-4);
    }
    mem_free(&all);
    mem_free(&c);
    mem_free(&d);
    mem_free(&x);
}

static void destroy_null(void **state)
{
    (void)state;
    nm_sim_destroy(NULL);
    assert_string_equal(nm_status_str(NM_ERR_SOLVER), "NM_ERR_SOLVER");
    assert_string_equal(nm_status_str(NM_OK), "NM_OK");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(decay_matches_exponential),
        cmocka_unit_test(decay_param_and_rerun),
        cmocka_unit_test(sample_grid_ends_at_t_end),
        cmocka_unit_test(step_breakpoints),
        cmocka_unit_test(step_break_between_samples),
        cmocka_unit_test(blowup_reports_failure),
        cmocka_unit_test(blowup_time_is_truncated),
        cmocka_unit_test(stateless_model),
        cmocka_unit_test(pendulum_experiment_runs),
        cmocka_unit_test(samples_compute_only_the_lets_recorded),
        cmocka_unit_test(destroy_null),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
