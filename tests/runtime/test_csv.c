/* The CSV sink's exact text, and the number text it writes. */
#include <stdio.h>

#include "test_models.h"
#include "test_util.h"
#include "../../runtime/src/number_text.h"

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
                              "0.001,0.1,-1e-300\n");
    free(text);
    fclose(f);
}

/* Shortest text in %g's layout: where the exponent starts, its sign and two
 * digits, the signs of zero and infinity, NaN, the extremes. */
static void number_text_layout(void **state)
{
    (void)state;
    static const struct { double x; const char *text; } cases[] = {
        {0.0, "0"}, {-0.0, "-0"}, {1.0, "1"}, {-2.5, "-2.5"}, {0.1, "0.1"},
        {0.1 + 0.2, "0.30000000000000004"}, {1.0 / 3.0, "0.3333333333333333"},
        {1e-4, "0.0001"}, {1.25e-4, "0.000125"}, {1e-5, "1e-05"}, {1.5e-7, "1.5e-07"},
        {1e16, "10000000000000000"}, {1e17, "1e+17"}, {123456789012345680.0, "1.2345678901234568e+17"},
        {1e100, "1e+100"}, {-1e-300, "-1e-300"}, {5e-324, "5e-324"},
        {2.2250738585072014e-308, "2.2250738585072014e-308"}, {1.7976931348623157e308, "1.7976931348623157e+308"},
        {HUGE_VAL, "inf"}, {-HUGE_VAL, "-inf"}, {NAN, "nan"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        char buf[NM_NUMBER_TEXT];
        int n = nm__number_text(cases[i].x, buf);
        assert_string_equal(buf, cases[i].text);
        assert_int_equal(n, (int)strlen(cases[i].text));
    }
}

/* Every double reads back from its text as itself, and no shorter text
 * would: 200,000 bit patterns of every exponent (xorshift, fixed seed),
 * each against strtod and against %.*g with one digit fewer. */
static void number_text_round_trips(void **state)
{
    (void)state;
    uint64_t s = 0x9E3779B97F4A7C15u;
    for (int i = 0; i < 200000; i++) {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        double x;
        memcpy(&x, &s, sizeof x);
        if (!isfinite(x))
            continue;
        char buf[NM_NUMBER_TEXT], shorter[400];
        int n = nm__number_text(x, buf);
        assert_true(n > 0 && n < NM_NUMBER_TEXT);
        double back = strtod(buf, NULL);
        if (memcmp(&back, &x, sizeof x) != 0)
            fail_msg("%s reads back as %.17g, not %.17g", buf, back, x);
        /* significant digits: from the first nonzero to the last nonzero */
        int digits = 0, first = -1, last = -1;
        for (const char *c = buf; *c && *c != 'e'; c++) {
            if (*c < '0' || *c > '9')
                continue;
            if (*c != '0') {
                if (first < 0)
                    first = digits;
                last = digits;
            }
            digits++;
        }
        digits = first < 0 ? 1 : last - first + 1;
        if (digits > 1) {
            snprintf(shorter, sizeof shorter, "%.*g", digits - 1, x);
            double near = strtod(shorter, NULL);
            if (memcmp(&near, &x, sizeof x) == 0)
                fail_msg("%s has %d digits, but %s reads back too", buf, digits, shorter);
        }
    }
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

/* The .npy sink's header: format 1.0 byte for byte while it fits and is
 * ASCII; 3.0 (UTF-8) for other names; quotes and backslashes escaped, so
 * that every name reads back as written; the row count rewritten at the end. */
static void npy_headers(void **state)
{
    (void)state;
    FILE *f = tmpfile();
    nm_sink sink = nm_npy_sink(f);
    const char *names[] = {"t", "x"}, *units[] = {"s", "1"};
    const double r[] = {0.5};
    assert_int_equal(sink.begin(sink.ctx, 1, names, units), NM_OK);
    assert_int_equal(sink.row(sink.ctx, 0.0, r), NM_OK);
    assert_int_equal(sink.row(sink.ctx, 0.1, r), NM_OK);
    assert_int_equal(sink.end(sink.ctx), NM_OK);
    char *bytes = slurp(f);
    const char *dict = "{'descr': [('t', '<f8'), ('x', '<f8')], 'fortran_order': False, "
                       "'shape': (                   2,), }";
    assert_memory_equal(bytes, "\x93NUMPY\x01\x00\x76\x00", 10); /* 118 bytes of header */
    assert_memory_equal(bytes + 10, dict, strlen(dict));
    for (size_t k = 10 + strlen(dict); k < 127; k++)
        assert_int_equal(bytes[k], ' ');
    assert_int_equal(bytes[127], '\n');
    free(bytes);
    fclose(f);

    f = tmpfile();
    sink = nm_npy_sink(f);
    const char *odd[] = {"t", "a'b\\c", "\xc2\xb5"}, *odd_units[] = {"s", "1", "1"};
    const double r2[] = {1.0, 2.0};
    assert_int_equal(sink.begin(sink.ctx, 2, odd, odd_units), NM_OK);
    assert_int_equal(sink.row(sink.ctx, 0.0, r2), NM_OK);
    assert_int_equal(sink.end(sink.ctx), NM_OK);
    long size = ftell(f);
    bytes = slurp(f);
    assert_memory_equal(bytes, "\x93NUMPY\x03\x00", 8);
    unsigned len = (unsigned char)bytes[8] | (unsigned char)bytes[9] << 8
                   | (unsigned char)bytes[10] << 16 | (unsigned)(unsigned char)bytes[11] << 24;
    assert_int_equal((12 + len) % 64, 0);
    assert_int_equal(size, 12 + len + 3 * 8);
    bytes[12 + len - 1] = '\0';
    const char *want = "{'descr': [('t', '<f8'), ('a\\'b\\\\c', '<f8'), ('\xc2\xb5', '<f8')], "
                       "'fortran_order': False, 'shape': (                   1,), }";
    assert_memory_equal(bytes + 12, want, strlen(want));
    free(bytes);
    fclose(f);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(writes_header_units_and_rows),
        cmocka_unit_test(number_text_layout),
        cmocka_unit_test(number_text_round_trips),
        cmocka_unit_test(run_to_csv),
        cmocka_unit_test(npy_headers),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
