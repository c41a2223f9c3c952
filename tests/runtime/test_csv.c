/* The CSV sink's exact text. */
#include "test_models.h"
#include "test_util.h"

static char *slurp(FILE *f)
{
    long n = ftell(f);
    assert_true(n >= 0);
    rewind(f);
    char *text = calloc((size_t)n + 1, 1);
    assert_non_null(text);
    assert_int_equal(fread(text, 1, (size_t)n, f), (size_t)n);
    return text;
}

static void writes_header_units_and_rows(void **state)
{
    (void)state;
    FILE *f = tmpfile();
    assert_non_null(f);
    nm_sink sink = nm_csv_sink(f);
    const char *names[] = {"t", "theta", "mn.rate"};
    const char *units[] = {"s", "rad", "1/s"};
    assert_int_equal(sink.begin(sink.ctx, 2, names, units), NM_OK);
    const double r0[] = {0.02, 0.0}, r1[] = {0.1, -1e-300};
    assert_int_equal(sink.row(sink.ctx, 0.0, r0), NM_OK);
    assert_int_equal(sink.row(sink.ctx, 0.001, r1), NM_OK);
    assert_int_equal(sink.end(sink.ctx), NM_OK);
    char *text = slurp(f);
    assert_string_equal(text, "t,theta,mn.rate\n"
                              "# units: s,rad,1/s\n"
                              "0,0.02,0\n"
                              "0.001,0.10000000000000001,-1e-300\n");
    free(text);
    fclose(f);
}

/* Through a run: the decay model to 0.002 s every 0.001 s. */
static void run_to_csv(void **state)
{
    (void)state;
    FILE *f = tmpfile();
    nm_sim *sim = nm_sim_create(&nm_test_decay);
    nm_sim_set_t_end(sim, 0.002);
    nm_sim_set_sample(sim, 0.001);
    nm_sink sink = nm_csv_sink(f);
    assert_int_equal(nm_sim_run(sim, &sink), NM_OK);
    char *text = slurp(f);
    const char *want_head = "t,x\n# units: s,1\n0,1\n0.001,0.99800";
    if (strncmp(text, want_head, strlen(want_head)) != 0)
        fail_msg("csv starts \"%.60s\"", text);
    int lines = 0;
    for (char *c = text; *c; c++)
        lines += *c == '\n';
    assert_int_equal(lines, 5);
    free(text);
    fclose(f);
    nm_sim_destroy(sim);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(writes_header_units_and_rows),
        cmocka_unit_test(run_to_csv),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
