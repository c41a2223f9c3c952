/* Params, experiments and recording on the handle, with exact messages. */
#include "test_models.h"
#include "test_util.h"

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
    assert_string_equal(nm_sim_error(sim), "40 m is m (length), tau needs s (time)");
    assert_int_equal(nm_sim_set_text(sim, "Kp=3 kg*m"), NM_ERR_UNIT);
    assert_string_equal(nm_sim_error(sim),
                        "3 kg*m is kg*m, Kp needs N*m/rad (torque or energy)");
    assert_int_equal(nm_sim_set_text(sim, "tau=40 rad"), NM_ERR_UNIT);
    assert_string_equal(nm_sim_error(sim), "40 rad is dimensionless, tau needs s (time)");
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
    assert_int_equal(nm_sim_set_t_end(sim, -1.0), NM_ERR_USAGE);
    assert_string_equal(nm_sim_error(sim), "t_end must be a positive time, got -1 s");
    assert_int_equal(nm_sim_set_sample(sim, 0.0), NM_ERR_USAGE);
    assert_string_equal(nm_sim_error(sim), "sample must be a positive time, got 0 s");
    assert_int_equal(nm_sim_set_tolerances(sim, 1e-6, 0.0), NM_ERR_USAGE);
    assert_string_equal(nm_sim_error(sim), "tolerances must be positive, got rtol = 1e-06, atol = 0");
    nm_sim_destroy(sim);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(defaults_and_derived),
        cmocka_unit_test(set_errors),
        cmocka_unit_test(set_text),
        cmocka_unit_test(experiments_and_user_values),
        cmocka_unit_test(recording_and_duration),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
