/* nm_parse_quantity: a table of texts with their SI value and dimension, and
 * of malformed texts with their exact one-line message. */
#include "test_models.h"
#include "test_util.h"

typedef struct good_case {
    const char *text;
    double si;
    double dim[NM_NDIM]; /* m, kg, s, A, K, mol, cd */
} good_case;

static const good_case good[] = {
    {"40 ms", 0.04, {0, 0, 1, 0, 0, 0, 0}},
    {"40ms", 0.04, {0, 0, 1, 0, 0, 0, 0}},
    {"  40   ms  ", 0.04, {0, 0, 1, 0, 0, 0, 0}},
    {"0.04", 0.04, {0}},
    {"-3e2", -300.0, {0}},
    {"1.5 pps/nA", 1.5e9, {0, 0, -1, -1, 0, 0, 0}},
    {"9.81 m/s^2", 9.81, {1, 0, -2, 0, 0, 0, 0}},
    {"9.81 m*s^-2", 9.81, {1, 0, -2, 0, 0, 0, 0}},
    {"2 1/s", 2.0, {0, 0, -1, 0, 0, 0, 0}},
    {"2 1/ms", 2000.0, {0, 0, -1, 0, 0, 0, 0}},
    {"1200 N*m/rad", 1200.0, {2, 1, -2, 0, 0, 0, 0}},
    {"300 N * m * s / rad", 300.0, {2, 1, -1, 0, 0, 0, 0}},
    {"6.5 nA", 6.5e-9, {0, 0, 0, 1, 0, 0, 0}},
    {"10 mm", 0.01, {1, 0, 0, 0, 0, 0, 0}},
    {"20 mm/s", 0.02, {1, 0, -1, 0, 0, 0, 0}},
    {"3 ms^2", 3e-6, {0, 0, 2, 0, 0, 0, 0}},      /* the prefix is inside the power */
    {"70 kg", 70.0, {0, 1, 0, 0, 0, 0, 0}},       /* the whole symbol, not k + g */
    {"5 mg", 5e-6, {0, 1, 0, 0, 0, 0, 0}},
    {"2 Pa", 2.0, {-1, 1, -2, 0, 0, 0, 0}},       /* Pa, not P + a */
    {"30 deg", 0.5235987755982988, {0}},
    {"7 \xc2\xb5m", 7e-6, {1, 0, 0, 0, 0, 0, 0}}, /* micro sign */
    {"7 \xce\xbcm", 7e-6, {1, 0, 0, 0, 0, 0, 0}}, /* Greek mu for it */
    {"7 um", 7e-6, {1, 0, 0, 0, 0, 0, 0}},
    {"1 kHz", 1000.0, {0, 0, -1, 0, 0, 0, 0}},
    {"2 mrad", 2e-3, {0}},                        /* rad takes a prefix */
    {"1 m^100", 1.0, {100, 0, 0, 0, 0, 0, 0}},
};

static void parses_known_quantities(void **state)
{
    (void)state;
    for (size_t i = 0; i < sizeof good / sizeof good[0]; i++) {
        double si = NAN, dim[NM_NDIM];
        char err[256] = "unchanged";
        nm_status st = nm_parse_quantity(&nm_test_pendulum, good[i].text, &si, dim, err, sizeof err);
        if (st != NM_OK)
            fail_msg("'%s': %s", good[i].text, err);
        if (fabs(si - good[i].si) > 1e-12 * fabs(good[i].si))
            fail_msg("'%s' = %.17g, want %.17g", good[i].text, si, good[i].si);
        for (int d = 0; d < NM_NDIM; d++)
            if (dim[d] != good[i].dim[d])
                fail_msg("'%s': exponent %d is %g, want %g", good[i].text, d, dim[d], good[i].dim[d]);
        assert_string_equal(err, "");
    }
}

typedef struct bad_case {
    const char *text;
    nm_status status;
    const char *message;
} bad_case;

static const bad_case bad[] = {
    {"40 xyz", NM_ERR_UNIT, "unknown unit 'xyz' in '40 xyz'"},
    {"40xyz", NM_ERR_UNIT, "unknown unit 'xyz' in '40xyz'"},
    {"40 m2", NM_ERR_UNIT, "unknown unit 'm2' in '40 m2'"},
    {"5 N*qq/rad", NM_ERR_UNIT, "unknown unit 'qq' in '5 N*qq/rad'"},
    {"ms", NM_ERR_USAGE, "expected a number in 'ms'"},
    {"", NM_ERR_USAGE, "expected a number in ''"},
    {"abc", NM_ERR_USAGE, "expected a number in 'abc'"},
    {"inf", NM_ERR_USAGE, "expected a number in 'inf'"},
    {"nan s", NM_ERR_USAGE, "expected a number in 'nan s'"},
    {"0x10", NM_ERR_USAGE, "expected a number in '0x10'"},
    {"1e999", NM_ERR_USAGE, "expected a finite number in '1e999'"},
    {"2/s", NM_ERR_UNIT, "expected a unit after the number in '2/s'"},
    {"5 m/", NM_ERR_UNIT, "expected a unit after '/' in '5 m/'"},
    {"5 m^", NM_ERR_UNIT, "expected an integer exponent after '^' in '5 m^'"},
    {"5 m^1.5", NM_ERR_UNIT, "expected an integer exponent after '^' in '5 m^1.5'"},
    {"5 m s", NM_ERR_UNIT, "expected '*' or '/' before 's' in '5 m s'"},
    {"5 m**s", NM_ERR_UNIT, "expected a unit after '*' in '5 m**s'"},
    /* Only the symbols the table marks as prefixable take a prefix, as in the compiler. */
    {"0.002 kpps", NM_ERR_UNIT, "unknown unit 'kpps' in '0.002 kpps'"},
    {"3 kkg", NM_ERR_UNIT, "unknown unit 'kkg' in '3 kkg'"},
    {"3 mdeg", NM_ERR_UNIT, "unknown unit 'mdeg' in '3 mdeg'"},
    {"5 m^101", NM_ERR_UNIT, "unit exponent out of range (at most 100) in '5 m^101'"},
    {"5 pm^30", NM_ERR_UNIT, "unit out of range in '5 pm^30'"},
};

static void rejects_malformed_quantities(void **state)
{
    (void)state;
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        double si = 12345.0, dim[NM_NDIM];
        char err[256] = "";
        nm_status st = nm_parse_quantity(&nm_test_pendulum, bad[i].text, &si, dim, err, sizeof err);
        if (st != bad[i].status)
            fail_msg("'%s': status %s, want %s (%s)", bad[i].text, nm_status_str(st),
                     nm_status_str(bad[i].status), err);
        if (strcmp(err, bad[i].message) != 0)
            fail_msg("'%s': message \"%s\", want \"%s\"", bad[i].text, err, bad[i].message);
        assert_true(si == 12345.0); /* untouched on failure */
    }
}

/* A tiny error buffer truncates but stays a string. */
static void short_error_buffer(void **state)
{
    (void)state;
    double si;
    char err[8];
    assert_int_equal(nm_parse_quantity(&nm_test_pendulum, "1 xyz", &si, NULL, err, sizeof err),
                     NM_ERR_UNIT);
    assert_string_equal(err, "unknown");
}

/* The unit table is the model's alone: what it marks prefixable takes a
 * prefix, and the words for dimensions are the ones it carries. */
static void reads_only_the_models_table(void **state)
{
    (void)state;
    const nm_unit_symbol units[] = {{"s", 1.0, {0, 0, 1, 0, 0, 0, 0}, 0},
                                    {"m", 1.0, {1, 0, 0, 0, 0, 0, 0}, 1}};
    const nm_dim_name names[] = {{{0, 0, 1, 0, 0, 0, 0}, "s", "duration"}};
    nm_model m = nm_test_pendulum;
    m.unit_symbols = units;
    m.n_unit_symbol = 2;
    m.dim_names = names;
    m.n_dim_name = 1;
    double si;
    char err[256];
    assert_int_equal(nm_parse_quantity(&m, "40 ms", &si, NULL, err, sizeof err), NM_ERR_UNIT);
    assert_string_equal(err, "unknown unit 'ms' in '40 ms'");
    assert_int_equal(nm_parse_quantity(&m, "40 mm", &si, NULL, err, sizeof err), NM_OK);
    assert_true(fabs(si - 0.04) < 1e-15);
    nm_sim *sim = nm_sim_create(&m);
    assert_non_null(sim);
    assert_int_equal(nm_sim_set_text(sim, "tau=40 m"), NM_ERR_UNIT);
    assert_string_equal(nm_sim_error(sim), "40 m is m, tau needs ms (duration)");
    nm_sim_destroy(sim);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(parses_known_quantities),
        cmocka_unit_test(rejects_malformed_quantities),
        cmocka_unit_test(short_error_buffer),
        cmocka_unit_test(reads_only_the_models_table),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
