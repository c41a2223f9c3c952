/* Stimulus functions and their breakpoints. */
#include "test_util.h"

static void step_and_pulse(void **state)
{
    (void)state;
    nm_eval before = {NULL, -1, 0.0, NULL, NULL}, at = {NULL, -1, 0.5, NULL, NULL};
    assert_near(nm_step(&before, 0.4, 0.5, 2.0), 0.0, 0.0);
    assert_near(nm_step(&before, 0.6, 0.5, 2.0), 2.0, 0.0);
    /* at the jump: the segment ending there sees the old value, the next the new */
    assert_near(nm_step(&before, 0.5, 0.5, 2.0), 0.0, 0.0);
    assert_near(nm_step(&at, 0.5, 0.5, 2.0), 2.0, 0.0);
    assert_near(nm_step(NULL, 0.5, 0.5, 2.0), 2.0, 0.0); /* right-continuous */
    assert_near(nm_step(&before, 0.0, 0.0, 1.0), 1.0, 0.0); /* on from t = 0 */

    /* pulse(0.5, 0.1, 40): 40 on [0.5, 0.6) */
    nm_eval on = {NULL, -1, 0.5, NULL, NULL}, off = {NULL, -1, 0.6, NULL, NULL};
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
    assert_near(nm_break_noise(0.0, 0.1, HUGE_VAL), 0.1, 0.0);
    assert_near(nm_break_noise(0.1, 0.1, HUGE_VAL), 0.2, 0.0);
    assert_near(nm_break_noise(0.25, 0.1, HUGE_VAL), 3 * 0.1, 0.0);
    assert_near(nm_break_noise(0.25, 0.1, 0.26), 0.26, 0.0);
}

/* noise(sd, dt, seed): a pure function of (seed, hold); tolerances below
 * are five standard errors of N holds. */
static void noise_is_deterministic_and_gaussian(void **state)
{
    (void)state;
    const double sd = 2.0, dt = 0.001;
    nm_eval ev = {NULL, -1, 0.0, NULL, NULL};
    /* same seed and hold, same value; held within dt */
    double a = nm_noise(&ev, 0.0105, sd, dt, 7.0);
    assert_true(nm_noise(&ev, 0.0105, sd, dt, 7.0) == a);
    assert_true(nm_noise(&ev, 0.0100001, sd, dt, 7.0) == a);
    assert_true(nm_noise(&ev, 0.0109999, sd, dt, 7.0) == a);
    assert_true(nm_noise(&ev, 0.0115, sd, dt, 7.0) != a);
    assert_true(nm_noise(&ev, 0.0105, sd, dt, 8.0) != a);

    /* at a hold boundary the side comes from t_seg, like a step */
    double c = nm_break_noise(0.0105, dt, HUGE_VAL);
    nm_eval seg_before = {NULL, -1, 0.0105, NULL, NULL}, seg_at = {NULL, -1, c, NULL, NULL};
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
        cmocka_unit_test(noise_is_deterministic_and_gaussian),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
