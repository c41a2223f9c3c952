/*
 * The delay line (delay.c) on its own: the history window stays bounded by
 * the longest delay, interpolation reproduces the stored step polynomials
 * exactly, history before t = 0 and zero delays, and Padé filters at rest.
 */
#include "test_util.h"

#include "../../runtime/src/nm_internal.h"

/* One state, one delay of it with T = p[0]. */
static const nm_param_info line_params[] = {
    {"T", "s", {0, 0, 1, 0, 0, 0, 0}, 0.0, HUGE_VAL, "", "line.nm:2", 0, 0, 0, 0, 0, NULL, 0},
};
static const nm_signal_info line_signals[] = {{"x", "1", NM_SIGNAL_STATE, "line.nm:3", 0, 0, 0, 0, 0, NULL, 0}};
static const nm_delay_info line_delays[] = {
    {"delay(x, T)", "line.nm:4", 0, 0, NULL, 1.0, 0, 0, NULL, 0, NULL, NULL, 0, NULL, NULL, 0, NULL}};

static void line_defaults(double *p, const unsigned char *given)
{
    if (!given[0])
        p[0] = 0.1;
}

static void line_times(const double *p, double *T)
{
    T[0] = p[0];
}

static double line_source(const nm_eval *ev, int i, double t, const double *x)
{
    (void)ev;
    (void)i;
    (void)t;
    return x[0];
}

static const nm_model line_model = {
    .abi = NM_ABI_VERSION,
    .name = "line", .n_state = 1, .n_param = 1, .n_signal = 1,
    .params = line_params, .signals = line_signals, .param_defaults = line_defaults,
    .n_delay = 1, .delays = line_delays, .delay_times = line_times,
    .delay_source = line_source,
};

/* x(t) = t^3 - 2 t, whose cubic step polynomials are exact. */
static double cubic(double t, int k)
{
    switch (k) {
    case 0: return t * t * t - 2.0 * t;
    case 1: return 3.0 * t * t - 2.0;
    case 2: return 6.0 * t / 2.0;
    default: return 6.0 / 6.0;
    }
}

static nm_delay_line *make_line(nm_sim *sim, nm_delay_mode mode, int order)
{
    nm_delay_line *L = NULL;
    assert_int_equal(nm__delays_create(sim, mode, order, 100.0, &L), NM_OK);
    assert_non_null(L);
    return L;
}

static void window_is_bounded_by_the_longest_delay(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&line_model);
    nm_delay_line *L = make_line(sim, NM_DELAY_EXACT, 0);
    double x0 = 0.0;
    nm_eval ev = {.p = sim->p, .experiment = -1, .delays = L};
    nm__delays_start(L, &ev, &x0, NULL);
    int most = 0;
    double h = 1e-3, prev = 0.0;
    for (int k = 1; k <= 100000; k++) { /* 100 s of 1 ms steps, T = 0.1 s */
        double t = k * h;
        double *c = nm__delays_new_step(L, t, 0, prev);
        assert_non_null(c);
        c[0] = t;
        prev = t;
        if (nm__delays_count(L) > most)
            most = nm__delays_count(L);
    }
    /* 100 steps span the window; a few more are the step in progress. */
    assert_true(most <= 103);
    assert_true(most >= 100);
    nm__delays_free(L);
    nm_sim_destroy(sim);
}

/* Steps of every order 1..5 and of sizes from 1 us to 20 ms (the ring
 * wraps, its arena is repacked larger), one taken back now and then: every
 * lookup inside the window is the line x(t) = 2t - 1 that each step's
 * polynomial holds. */
static void steps_of_any_order_wrap_and_are_taken_back(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&line_model);
    nm_delay_line *L = make_line(sim, NM_DELAY_EXACT, 0);
    double x0 = -1.0, now = 0.0, t = 0.0, prev = 0.0;
    nm_eval ev = {.p = sim->p, .experiment = -1, .delays = L};
    nm__delays_start(L, &ev, &x0, NULL);
    int n_read = 0;
    assert_non_null(nm__delays_read_list(L, &n_read));
    assert_int_equal(n_read, 1);
    int looked = 0;
    for (int k = 1; k <= 3000; k++) {
        double h = (k / 100) % 2 ? 1e-6 * (1 + k % 7) : 0.02; /* bursts of tiny steps */
        int q = 1 + k % 5;
        double *c = nm__delays_new_step(L, t + h, q, prev);
        assert_non_null(c);
        c[0] = 2.0 * (t + h) - 1.0;
        for (int j = 1; j <= q; j++)
            c[j] = j == 1 ? 2.0 : 0.0;
        if (k % 97 == 0) { /* taken back: the step before is the last again */
            assert_near(nm__delays_drop_last(L), t, 0.0);
            continue;
        }
        prev = t;
        t += h;
        for (double back = 0.0; t > 0.2 && back < 0.1; back += 0.0137, looked++) {
            double s = t - back; /* T = 0.1 s: look up at t = s + 0.1 */
            assert_near(nm_delayed(&ev, 0, s + 0.1, &now), 2.0 * s - 1.0, 1e-12);
        }
    }
    assert_true(looked > 10000);
    nm__delays_free(L);
    nm_sim_destroy(sim);
}

/* The derived Jacobian goes through a delay exactly when its value is its
 * quantity now: a delay of 0, or at rest with the delayed values following
 * the state; a positive delay in a run, or frozen at rest, is history. */
static void a_delay_follows_its_quantity_only_when_its_value_is_it(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&line_model);
    nm_delay_line *L = make_line(sim, NM_DELAY_EXACT, 0); /* T = 0.1 s */
    nm_eval ev = {.p = sim->p, .experiment = -1, .delays = L};
    double frozen = 3.0;
    assert_int_equal(nm_delay_follows(&ev, 0), 0);
    nm__delays_steady(L, &frozen);
    assert_int_equal(nm_delay_follows(&ev, 0), 0);
    nm__delays_free(L);
    L = make_line(sim, NM_DELAY_EXACT, 0);
    ev.delays = L;
    nm__delays_steady(L, NULL);
    assert_int_equal(nm_delay_follows(&ev, 0), 1);
    nm__delays_free(L);
    assert_int_equal(nm_sim_set(sim, "T", 0.0), NM_OK);
    L = make_line(sim, NM_DELAY_EXACT, 0);
    ev.delays = L;
    assert_int_equal(nm_delay_follows(&ev, 0), 1);
    nm__delays_free(L);
    nm_sim_destroy(sim);
}

static void lookup_reproduces_step_polynomials(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&line_model);
    nm_delay_line *L = make_line(sim, NM_DELAY_EXACT, 0);
    double x0 = cubic(0.0, 0), prev = 0.0;
    nm_eval ev = {.p = sim->p, .experiment = -1, .delays = L};
    nm__delays_start(L, &ev, &x0, NULL);
    for (int k = 1; k <= 40; k++) {
        double t = 0.0137 * k;
        double *c = nm__delays_new_step(L, t, 3, prev);
        for (int j = 0; j <= 3; j++)
            c[j] = cubic(t, j);
        prev = t;
    }
    double now = cubic(0.5, 0);
    for (double t = 0.1; t <= 0.54; t += 0.0371)
        assert_near(nm_delayed(&ev, 0, t, &now), cubic(t - 0.1, 0), 1e-14);
    /* before t = T: the value at t = 0 */
    assert_near(nm_delayed(&ev, 0, 0.05, &now), x0, 0.0);
    nm__delays_free(L);
    nm_sim_destroy(sim);
}

static void zero_delay_is_the_current_value(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&line_model);
    assert_int_equal(nm_sim_set(sim, "T", 0.0), NM_OK);
    nm_delay_line *L = make_line(sim, NM_DELAY_EXACT, 0);
    double x0 = 1.0, now = 42.0;
    nm_eval ev = {.p = sim->p, .experiment = -1, .delays = L};
    nm__delays_start(L, &ev, &x0, NULL);
    assert_near(nm_delayed(&ev, 0, 3.0, &now), 42.0, 0.0);
    assert_true(isinf(nm__delays_shortest(L))); /* no positive delay */
    nm__delays_free(L);
    nm_sim_destroy(sim);
}

static void pade_filter_starts_at_rest(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&line_model);
    for (int order = 1; order <= 8; order++) {
        nm_delay_line *L = make_line(sim, NM_DELAY_PADE, order);
        assert_int_equal(nm__delays_n_aug(L), order);
        double y[9] = {0.7}; /* x, then the filter states */
        nm_eval ev = {.p = sim->p, .experiment = -1, .delays = L};
        nm__delays_start(L, &ev, y, y + 1);
        double dz[8];
        nm__delays_bind(L, y);
        nm__delays_pade_rhs(L, &ev, 0.0, y, dz);
        for (int k = 0; k < order; k++)
            assert_near(dz[k], 0.0, 1e-15);
        nm__delays_bind(L, y);
        assert_near(nm_delayed(&ev, 0, 0.0, y), 0.7, 1e-15); /* DC gain exactly 1 */
        nm__delays_free(L);
    }
    nm_sim_destroy(sim);
}

/* Three delays of one quantity, x[1] (reading x[0] too: its list, as an
 * inner delay's states would be, holds both): by T = p[0], p[0] and p[1].
 * The second names the first as its alias. */
static const nm_param_info twin_params[] = {
    {"T", "s", {0, 0, 1, 0, 0, 0, 0}, 0.0, HUGE_VAL, "", "twin.nm:2", 0, 0, 0, 0, 0, NULL, 0},
    {"T2", "s", {0, 0, 1, 0, 0, 0, 0}, 0.0, HUGE_VAL, "", "twin.nm:3", 0, 0, 0, 0, 0, NULL, 0},
};
static const nm_signal_info twin_signals[] = {
    {"a", "1", NM_SIGNAL_STATE, "twin.nm:4", 0, 0, 0, 0, 0, NULL, 0},
    {"b", "1", NM_SIGNAL_STATE, "twin.nm:5", 0, 0, 0, 0, 0, NULL, 0},
};
static const int twin_states[] = {0, 1}, twin_own[] = {1};
static const nm_delay_info twin_delays[] = {
    {"delay(b, T)", "twin.nm:6", 0, 0, NULL, 1.0, 0, 2, twin_states, 0, NULL, NULL, 1, twin_own, NULL, 0, NULL},
    {"delay(b, T)", "twin.nm:7", 0, 0, NULL, 1.0, 0, 2, twin_states, 0, NULL, NULL, 1, twin_own, NULL, 1, NULL},
    {"delay(b, T2)", "twin.nm:8", 0, 0, NULL, 1.0, 0, 2, twin_states, 0, NULL, NULL, 1, twin_own, NULL, 1, NULL},
};
static int twin_calls;
static double twin_seen_a; /* x[0] as the last source saw it */

static void twin_defaults(double *p, const unsigned char *given)
{
    if (!given[0])
        p[0] = 0.1;
    if (!given[1])
        p[1] = 0.1;
}

static void twin_times(const double *p, double *T)
{
    T[0] = T[1] = p[0];
    T[2] = p[1];
}

static double twin_source(const nm_eval *ev, int i, double t, const double *x)
{
    (void)ev;
    (void)i;
    (void)t;
    twin_calls++;
    twin_seen_a = x[0];
    return x[1];
}

static const nm_model twin_model = {
    .abi = NM_ABI_VERSION,
    .name = "twin", .n_state = 2, .n_param = 2, .n_signal = 2,
    .params = twin_params, .signals = twin_signals, .param_defaults = twin_defaults,
    .n_delay = 3, .delays = twin_delays, .delay_times = twin_times,
    .delay_source = twin_source,
};

/* Each of delay 0, 1, 2 at time t, and how many sources that took. */
static int twin_lookups(nm_eval *ev, double t, double *v)
{
    double now[2] = {0.0, 0.0};
    twin_calls = 0;
    for (int i = 0; i < 3; i++)
        v[i] = nm_delayed(ev, i, t, now);
    return twin_calls;
}

/* A delay whose alias has its time is that one's value, its source
 * evaluated once; where the times differ (T2 set apart) both are looked up,
 * each right. Only the states a quantity reads itself are interpolated. */
static void an_alias_of_the_same_time_is_looked_up_once(void **state)
{
    (void)state;
    for (int apart = 0; apart <= 1; apart++) {
        nm_sim *sim = nm_sim_create(&twin_model);
        if (apart)
            assert_int_equal(nm_sim_set(sim, "T2", 0.2), NM_OK);
        nm_delay_line *L = make_line(sim, NM_DELAY_EXACT, 0);
        double x0[2] = {5.0, 0.0}, prev = 0.0;
        nm_eval ev = {.p = sim->p, .experiment = -1, .delays = L};
        nm__delays_start(L, &ev, x0, NULL);
        for (int k = 1; k <= 50; k++) { /* b(t) = 3 t - 1 in 10 ms steps */
            double t = 0.01 * k;
            double *c = nm__delays_new_step(L, t, 1, prev);
            assert_non_null(c);
            c[0] = 5.0; /* a: constant */
            c[1] = 0.0;
            c[2] = 3.0 * t - 1.0;
            c[3] = 3.0;
            prev = t;
        }
        double v[3];
        assert_int_equal(twin_lookups(&ev, 0.45, v), apart ? 2 : 1);
        assert_near(v[0], 3.0 * 0.35 - 1.0, 1e-14);
        assert_near(v[1], v[0], 0.0);
        assert_near(v[2], 3.0 * (apart ? 0.25 : 0.35) - 1.0, 1e-14);
        assert_near(twin_seen_a, 0.0, 0.0); /* a (5) not interpolated: not its own */
        /* again at the same time: the cached values, no source */
        assert_int_equal(twin_lookups(&ev, 0.45, v), 0);
        nm__delays_free(L);
        nm_sim_destroy(sim);
    }
}

/* A delay naming a state beyond the model's, among its own states or its
 * states: one line, no lookup. */
static const int bad_own[] = {7};
static const nm_delay_info bad_delays[] = {
    {"delay(b, T)", "twin.nm:6", 0, 0, NULL, 1.0, 0, 2, twin_states, 0, NULL, NULL, 1, bad_own, NULL, 0, NULL},
};
static const nm_delay_info bad_states_delays[] = {
    {"delay(b, T)", "twin.nm:7", 0, 0, NULL, 1.0, 0, 1, bad_own, 0, NULL, NULL, 1, twin_own, NULL, 0, NULL},
};
static void bad_times(const double *p, double *T)
{
    T[0] = p[0];
}

static const nm_model bad_model = {
    .abi = NM_ABI_VERSION,
    .name = "bad", .n_state = 2, .n_param = 2, .n_signal = 2,
    .params = twin_params, .signals = twin_signals, .param_defaults = twin_defaults,
    .n_delay = 1, .delays = bad_delays, .delay_times = bad_times,
    .delay_source = twin_source,
};

static void a_delay_naming_a_missing_state_is_a_model_error(void **state)
{
    (void)state;
    for (int which = 0; which < 2; which++) {
        nm_model model = bad_model;
        if (which == 1)
            model.delays = bad_states_delays;
        nm_sim *sim = nm_sim_create(&model);
        nm_delay_line *L = NULL;
        assert_int_equal(nm__delays_create(sim, NM_DELAY_EXACT, 0, 100.0, &L), NM_ERR_SOLVER);
        assert_string_equal(nm_sim_error(sim), which == 0
                            ? "model error: delay(b, T) (twin.nm:6) reads a state the model does not have"
                            : "model error: delay(b, T) (twin.nm:7) reads a state the model does not have");
        nm__delays_free(L);
        nm_sim_destroy(sim);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(window_is_bounded_by_the_longest_delay),
        cmocka_unit_test(lookup_reproduces_step_polynomials),
        cmocka_unit_test(steps_of_any_order_wrap_and_are_taken_back),
        cmocka_unit_test(a_delay_follows_its_quantity_only_when_its_value_is_it),
        cmocka_unit_test(zero_delay_is_the_current_value),
        cmocka_unit_test(pade_filter_starts_at_rest),
        cmocka_unit_test(an_alias_of_the_same_time_is_looked_up_once),
        cmocka_unit_test(a_delay_naming_a_missing_state_is_a_model_error),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
