/* Stimulus functions and their breakpoints. */
#include "test_util.h"

#include "../../runtime/src/nm_internal.h"

static void step_and_pulse(void **state)
{
    (void)state;
    nm_eval before = {.experiment = -1, .t_seg = 0.0}, at = {.experiment = -1, .t_seg = 0.5};
    assert_near(nm_step(&before, 0.4, 0.5, 2.0), 0.0, 0.0);
    assert_near(nm_step(&before, 0.6, 0.5, 2.0), 2.0, 0.0);
    /* at the jump: the segment ending there sees the old value, the next the new */
    assert_near(nm_step(&before, 0.5, 0.5, 2.0), 0.0, 0.0);
    assert_near(nm_step(&at, 0.5, 0.5, 2.0), 2.0, 0.0);
    assert_near(nm_step(NULL, 0.5, 0.5, 2.0), 2.0, 0.0); /* right-continuous */
    assert_near(nm_step(&before, 0.0, 0.0, 1.0), 1.0, 0.0); /* on from t = 0 */

    /* pulse(0.5, 0.1, 40): 40 on [0.5, 0.6) */
    nm_eval on = {.experiment = -1, .t_seg = 0.5}, off = {.experiment = -1, .t_seg = 0.6};
    assert_near(nm_pulse(&before, 0.45, 0.5, 0.1, 40.0), 0.0, 0.0);
    assert_near(nm_pulse(&before, 0.5, 0.5, 0.1, 40.0), 0.0, 0.0);
    assert_near(nm_pulse(&on, 0.5, 0.5, 0.1, 40.0), 40.0, 0.0);
    assert_near(nm_pulse(&on, 0.55, 0.5, 0.1, 40.0), 40.0, 0.0);
    assert_near(nm_pulse(&on, 0.6, 0.5, 0.1, 40.0), 40.0, 0.0);  /* end of its segment */
    assert_near(nm_pulse(&off, 0.6, 0.5, 0.1, 40.0), 0.0, 0.0);
    assert_near(nm_pulse(&off, 0.7, 0.5, 0.1, 40.0), 0.0, 0.0);
    assert_near(nm_pulse(NULL, 0.5, 0.5, 0.1, 40.0), 40.0, 0.0);
    assert_near(nm_pulse(NULL, 0.6, 0.5, 0.1, 40.0), 0.0, 0.0);
}

static void ramp_and_sine(void **state)
{
    (void)state;
    /* ramp(0.9, 1.4, 0, 0.01): 10 mm stretch over 0.5 s */
    assert_near(nm_ramp(0.0, 0.9, 1.4, 0.0, 0.01), 0.0, 0.0);
    assert_near(nm_ramp(0.9, 0.9, 1.4, 0.0, 0.01), 0.0, 0.0);
    assert_near(nm_ramp(1.15, 0.9, 1.4, 0.0, 0.01), 0.005, 1e-15);
    assert_near(nm_ramp(1.4, 0.9, 1.4, 0.0, 0.01), 0.01, 0.0);
    assert_near(nm_ramp(9.0, 0.9, 1.4, 0.0, 0.01), 0.01, 0.0);
    assert_near(nm_ramp(1.0, 0.9, 1.4, 5.0, 3.0), 5.0 - 2.0 * 0.2, 1e-14);
    assert_near(nm_sine(0.25, 1.0, 2.0, 0.0), 2.0, 1e-15);
    assert_near(nm_sine(0.0, 1.0, 2.0, 3.141592653589793 / 2), 2.0, 1e-15);
}

static void table_interpolation(void **state)
{
    (void)state;
    static const double t[] = {0.0, 1.0, 3.0};
    static const double v[] = {1.0, 3.0, -1.0};
    nm_table table = {3, t, v};
    assert_near(nm_table_at(&table, -1.0), 1.0, 0.0); /* held before */
    assert_near(nm_table_at(&table, 0.5), 2.0, 1e-15);
    assert_near(nm_table_at(&table, 1.0), 3.0, 0.0);
    assert_near(nm_table_at(&table, 2.0), 1.0, 1e-15);
    assert_near(nm_table_at(&table, 5.0), -1.0, 0.0); /* held after */
    assert_near(nm_break_table(&table, -1.0, HUGE_VAL), 0.0, 0.0);
    assert_near(nm_break_table(&table, 0.0, HUGE_VAL), 1.0, 0.0);
    assert_near(nm_break_table(&table, 0.5, 0.7), 0.7, 0.0);
    assert_true(nm_break_table(&table, 3.0, HUGE_VAL) == HUGE_VAL);
}

static void break_helpers(void **state)
{
    (void)state;
    assert_near(nm_break_at(0.0, 0.5, HUGE_VAL), 0.5, 0.0);
    assert_true(nm_break_at(0.5, 0.5, HUGE_VAL) == HUGE_VAL); /* strictly after t */
    assert_near(nm_break_at(0.0, 0.5, 0.3), 0.3, 0.0);
    assert_near(nm_break_noise(NULL, 0.0, 0.1, 7.0, HUGE_VAL, NULL), 0.1, 0.0);
    assert_near(nm_break_noise(NULL, 0.1, 0.1, 7.0, HUGE_VAL, NULL), 0.2, 0.0);
    assert_near(nm_break_noise(NULL, 0.25, 0.1, 7.0, HUGE_VAL, NULL), 3 * 0.1, 0.0);
    assert_near(nm_break_noise(NULL, 0.25, 0.1, 7.0, 0.26, NULL), 0.26, 0.0);
    /* the checked helpers give the corners nm_break_at gives */
    assert_near(nm_break_step(NULL, 0.0, 0.5, HUGE_VAL, NULL), 0.5, 0.0);
    assert_near(nm_break_pulse(NULL, 0.0, 0.5, 0.1, HUGE_VAL, NULL), 0.5, 0.0);
    assert_true(nm_break_pulse(NULL, 0.5, 0.5, 0.1, HUGE_VAL, NULL) == 0.5 + 0.1);
    assert_near(nm_break_ramp(NULL, 0.5, 0.5, 2.0, HUGE_VAL, NULL), 2.0, 0.0);
    assert_true(nm_break_ramp(NULL, 2.0, 0.5, 2.0, HUGE_VAL, NULL) == HUGE_VAL);
}

/* A bad argument: NaN (which stops the run) and the first reason, with
 * where, in ev->check; later ones do not overwrite it. */
static void bad_arguments_stop_the_run(void **state)
{
    (void)state;
    nm_stim_check check = {.t_end = 10.0};
    nm_eval ev = {.experiment = -1, .check = &check};
    assert_true(isnan(nm_break_pulse(&ev, 0.0, 1.0, -0.1, HUGE_VAL, "m.nm:4:9")));
    assert_string_equal(check.error, "m.nm:4:9: pulse(t0, width, ...): the width is -0.1 s; it "
                                     "must be a finite time >= 0 (a negative width never fires)");
    assert_true(isnan(nm_break_ramp(&ev, 0.0, 2.0, 1.0, HUGE_VAL, "m.nm:5:9")));
    assert_true(strncmp(check.error, "m.nm:4:9:", 9) == 0); /* the first stays */

    static const struct {
        int kind;          /* 0 step, 1 pulse, 2 ramp, 3 noise */
        double a, b;
        const char *want;
    } cases[] = {
        {0, NAN, 0, "step(t0, ...): t0 is nan s, not a finite time"},
        {1, HUGE_VAL, 0.1, "pulse(t0, width, ...): t0 is inf s, not a finite time"},
        {2, 2.0, 1.0, "ramp(t0, t1, ...): it ends (t1 = 1 s) before it starts (t0 = 2 s)"},
        {2, 0.0, NAN, "ramp(t0, t1, ...): t0 = 0 s and t1 = nan s must be finite times"},
        {3, 0.0, 7.0, "noise(sd, dt, seed): the hold dt is 0 s; it must be a finite time > 0"},
        {3, -1e-3, 7.0, "noise(sd, dt, seed): the hold dt is -0.001 s; it must be a finite time > 0"},
        {3, 1e-3, HUGE_VAL, "noise(sd, dt, seed): the seed is inf, not a finite number"},
        {3, 1e-9, 7.0, "noise(sd, dt, seed): a hold of 1e-09 s over 10 s is 1e+10 solver "
                       "restarts, more than 1e+08 (a longer dt or a shorter run)"},
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        check.error[0] = '\0';
        double a = cases[k].a, b = cases[k].b, got = 0.0;
        switch (cases[k].kind) {
        case 0: got = nm_break_step(&ev, 0.0, a, HUGE_VAL, NULL); break;
        case 1: got = nm_break_pulse(&ev, 0.0, a, b, HUGE_VAL, NULL); break;
        case 2: got = nm_break_ramp(&ev, 0.0, a, b, HUGE_VAL, NULL); break;
        default: got = nm_break_noise(&ev, 0.0, a, b, HUGE_VAL, NULL); break;
        }
        assert_true(isnan(got));
        assert_string_equal(check.error, cases[k].want);
    }
    /* sound arguments leave no reason; a zero width and t1 == t0 are sound */
    check.error[0] = '\0';
    assert_near(nm_break_pulse(&ev, 0.0, 1.0, 0.0, HUGE_VAL, NULL), 1.0, 0.0);
    assert_near(nm_break_ramp(&ev, 0.0, 1.0, 1.0, HUGE_VAL, NULL), 1.0, 0.0);
    assert_near(nm_break_noise(&ev, 0.0, 1e-7, 7.0, HUGE_VAL, NULL), 1e-7, 0.0);
    assert_string_equal(check.error, "");
}

/* noise(sd, dt, seed): a pure function of (seed, hold); tolerances below
 * are five standard errors of N holds. */
/* The run's cache of noise values gives each hold's value bit for bit as
 * computed afresh, also when holds of two seeds share a slot. */
static void cached_noise_is_the_noise(void **state)
{
    (void)state;
    nm_stim_check check = {.t_end = 10.0};
    nm_eval cached = {.experiment = -1, .t_seg = 0.0, .check = &check};
    nm_eval fresh = {.experiment = -1, .t_seg = 0.0};
    for (int pass = 0; pass < 3; pass++)
        for (int k = 0; k < 200; k++) {
            double t = 0.001 * k + 0.0004, seed = (double)(k % 3) + 0.5 * pass;
            double a = nm_noise(&cached, t, 2.5, 0.001, seed), b = nm_noise(&fresh, t, 2.5, 0.001, seed);
            assert_memory_equal(&a, &b, sizeof a);
            double t2 = t + 0.016; /* the same slot (index + 16), another hold */
            a = nm_noise(&cached, t2, 2.5, 0.001, seed);
            b = nm_noise(&fresh, t2, 2.5, 0.001, seed);
            assert_memory_equal(&a, &b, sizeof a);
        }
}

static void noise_is_deterministic_and_gaussian(void **state)
{
    (void)state;
    const double sd = 2.0, dt = 0.001;
    nm_eval ev = {.experiment = -1, .t_seg = 0.0};
    /* same seed and hold, same value; held within dt */
    double a = nm_noise(&ev, 0.0105, sd, dt, 7.0);
    assert_true(nm_noise(&ev, 0.0105, sd, dt, 7.0) == a);
    assert_true(nm_noise(&ev, 0.0100001, sd, dt, 7.0) == a);
    assert_true(nm_noise(&ev, 0.0109999, sd, dt, 7.0) == a);
    assert_true(nm_noise(&ev, 0.0115, sd, dt, 7.0) != a);
    assert_true(nm_noise(&ev, 0.0105, sd, dt, 8.0) != a);

    /* at a hold boundary the side comes from t_seg, like a step */
    double c = nm_break_noise(NULL, 0.0105, dt, 7.0, HUGE_VAL, NULL);
    nm_eval seg_before = {.experiment = -1, .t_seg = 0.0105}, seg_at = {.experiment = -1, .t_seg = c};
    assert_true(nm_noise(&seg_before, c, sd, dt, 7.0) == a);
    assert_true(nm_noise(&seg_at, c, sd, dt, 7.0) == nm_noise(&ev, c + dt / 2, sd, dt, 7.0));

    enum { N = 20000 };
    double sum = 0.0, sum2 = 0.0;
    for (int k = 0; k < N; k++) {
        double v = nm_noise(&ev, (k + 0.5) * dt, sd, dt, 7.0);
        sum += v;
        sum2 += v * v;
    }
    double mean = sum / N, var = sum2 / N - mean * mean;
    print_message("noise: mean %.4f (want 0 +- %.4f), sd %.4f (want %.1f +- %.4f)\n", mean,
                  5 * sd / sqrt(N), sqrt(var), sd, 5 * sd / sqrt(2.0 * N));
    assert_near(mean, 0.0, 5 * sd / sqrt(N));
    assert_near(sqrt(var), sd, 5 * sd / sqrt(2.0 * N));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(step_and_pulse),
        cmocka_unit_test(ramp_and_sine),
        cmocka_unit_test(table_interpolation),
        cmocka_unit_test(break_helpers),
        cmocka_unit_test(bad_arguments_stop_the_run),
        cmocka_unit_test(noise_is_deterministic_and_gaussian),
        cmocka_unit_test(cached_noise_is_the_noise),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
