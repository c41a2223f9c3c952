/*
 * The failing twin of decay_matches_exponential: the same run checked
 * against a wrong answer, exp(-2 k t). It must fail (registered WILL_FAIL),
 * which shows that a wrong result does turn into a failed test.
 */
#include "test_models.h"
#include "test_util.h"

static void decay_against_wrong_answer(void **state)
{
    (void)state;
    nm_sim *sim = nm_sim_create(&nm_test_decay);
    nm_sim_set_tolerances(sim, 1e-8, 1e-12);
    mem_sink out;
    nm_sink sink = mem_sink_of(&out);
    assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
    double t = mem_at(&out, 500, 0), x = mem_at(&out, 500, 1);
    mem_free(&out);
    nm_sim_destroy(sim);
    double want = exp(-2.0 * 2.0 * t);
    assert_near(x, want, 1e-6 * want);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(decay_against_wrong_answer),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
