/* nm_powi (nm.h), the products generated code computes for x^k with a whole
 * |k| <= 8, against libm's pow: within the bound the products give (below),
 * the special values exactly as pow's, and pow itself where the quotient of
 * a negative k would leave its range otherwise.
 *
 * The bound. x^|k| takes |k| - 1 rounded products (each within half an ulp,
 * a relative 2^-53), 1 / x^|k| one rounding more: to first order the result
 * is within (|k| - 1) 2^-53 (k > 0) or |k| 2^-53 (k < 0) of x^k relatively,
 * which is k - 1, resp. |k|, units in the last place at the top of a binade,
 * half as many at its bottom. glibc's pow is within 0.52 ulp. So the two
 * are at most |k| doubles apart for k > 0 and |k| + 1 for k < 0 (one more
 * where the two straddle a power of 2, whose lower side is a finer grid).
 * k = 0, 1, 2, -1 are one rounding or none: correctly rounded, as pow is
 * wherever it is (0.04 % of x^2 and 0.08 % of 1/x are one ulp off in pow;
 * this test checks that the one-ulp-off value is pow's, by fma). */
#include "test_util.h"

/* pow through a pointer: gcc would turn pow(x, 2.0) into x * x */
static double (*volatile libm_pow)(double, double) = pow;

/* doubles in order as integers: their difference counts the doubles between */
static int64_t ordered(double x)
{
    int64_t i;
    memcpy(&i, &x, sizeof i);
    return i < 0 ? INT64_MIN - i : i;
}

static int64_t ulps(double a, double b)
{
    int64_t d = ordered(a) - ordered(b);
    return d < 0 ? -d : d;
}

static int bound(int k)
{
    return k == 0 || k == 1 ? 0 : k == 2 || k == -1 ? 1 : k > 0 ? k : -k + 1;
}

static uint64_t rng = 88172645463325252u;

static double uniform(void) /* [0, 1) */
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (double)(rng >> 11) * 0x1p-53;
}

/* +-m 2^e, m uniform in [1, 2), e uniform in [lo, hi] */
static double sample(int lo, int hi)
{
    double x = ldexp(1.0 + uniform(), lo + (int)(uniform() * (hi - lo + 1)));
    return uniform() < 0.5 ? -x : x;
}

/* nm_powi(x, k) against pow(x, k): within bound(k), the two results' kind
 * (NaN, sign of a zero or an infinity) the same where x is special */
static int64_t check(double x, int k)
{
    double got = nm_powi(x, k), want = libm_pow(x, (double)k);
    if (isnan(want)) {
        if (!isnan(got))
            fail_msg("nm_powi(%a, %d) = %a, pow: NaN", x, k, got);
        return 0;
    }
    int64_t d = ulps(got, want);
    if (d > bound(k) || (!isfinite(x) || x == 0.0 || k == 0 ? d != 0 || signbit(got) != signbit(want)
                                                            : 0))
        fail_msg("nm_powi(%a, %d) = %a, pow: %a (%lld ulp, bound %d)", x, k, got, want,
                 (long long)d, bound(k));
    return d;
}

static void within_the_bound(void **state)
{
    (void)state;
    for (int k = -8; k <= 8; k++) {
        int64_t worst = 0, worst_wide = 0;
        long off = 0;
        int reach = k ? 1100 / abs(k) : 1100; /* past overflow and into the subnormals */
        for (int i = 0; i < 200000; i++) {
            int64_t d = check(sample(-60, 60), k);
            worst = d > worst ? d : worst;
            off += d != 0;
            d = check(sample(-reach, reach), k);
            worst_wide = d > worst_wide ? d : worst_wide;
        }
        print_message("k = %2d: at most %lld ulp from pow for |x| in [2^-60, 2^61), %lld to "
                      "2^+-%d; %.2f %% not equal (bound %d)\n",
                      k, (long long)worst, (long long)worst_wide, reach, off / 2000.0, bound(k));
    }
    for (int k = -32; k <= 32; k++) /* the loop's k, which generated code does not call */
        for (int i = 0; i < 20000; i++)
            check(sample(-20, 20), k);
}

static void one_rounding_is_correctly_rounded(void **state)
{
    (void)state;
    long pow_off[2] = {0, 0};
    for (int i = 0; i < 200000; i++) {
        double x = sample(-500, 500);
        double sq = nm_powi(x, 2), inv = nm_powi(x, -1);
        assert_true(nm_powi(x, 0) == 1.0 && nm_powi(x, 1) == x);
        assert_true(sq == x * x && inv == 1.0 / x);
        /* where pow differs, pow's is the one off: the exact error of x * x
         * and residual of 1 / x are within half an ulp of the result */
        if (sq != libm_pow(x, 2.0)) {
            pow_off[0]++;
            assert_true(fabs(fma(x, x, -sq)) <= 0.5 * (nextafter(fabs(sq), INFINITY) - fabs(sq)));
        }
        if (inv != libm_pow(x, -1.0)) {
            pow_off[1]++;
            assert_true(fabs(fma(inv, x, -1.0))
                        <= 0.5 * fabs(x) * (nextafter(fabs(inv), INFINITY) - fabs(inv)));
        }
    }
    print_message("pow one ulp off the correctly rounded x^2 in %ld, 1/x in %ld of 200000 x\n",
                  pow_off[0], pow_off[1]);
}

static void special_values_as_pow(void **state)
{
    (void)state;
    const double xs[] = {0.0, -0.0, 0x1p-1074, -0x1p-1074, 3 * 0x1p-1074, 0x1.8p-1023,
                         -0x1.fffffffffffffp-1023, 0x1p-1022, -0x1p-1022, 1.0, -1.0, 0.5, -2.0,
                         0x1.fffffffffffffp+1023, -0x1.fffffffffffffp+1023, 1e154, -1e155,
                         1e-154, 1e-40, 1e40, -1e40, INFINITY, -INFINITY, NAN};
    for (size_t i = 0; i < sizeof xs / sizeof xs[0]; i++)
        for (int k = -9; k <= 9; k++)
            check(xs[i], k);
    /* the signs pow gives */
    assert_true(nm_powi(-0.0, -3) == -INFINITY && nm_powi(0.0, -3) == INFINITY);
    assert_true(nm_powi(-0.0, -2) == INFINITY && nm_powi(-0.0, 3) == 0.0 && signbit(nm_powi(-0.0, 3)));
    assert_true(nm_powi(-INFINITY, -3) == 0.0 && signbit(nm_powi(-INFINITY, -3)));
    assert_true(nm_powi(-INFINITY, 3) == -INFINITY && nm_powi(-INFINITY, 4) == INFINITY);
    assert_true(nm_powi(NAN, 0) == 1.0 && nm_powi(INFINITY, 0) == 1.0 && nm_powi(0.0, 0) == 1.0);
    assert_true(isnan(nm_powi(NAN, 3)) && isnan(nm_powi(NAN, -2)));
}

static void out_of_range_quotients_take_pow(void **state)
{
    (void)state;
    /* x^|k| overflows, 1 / x^|k| is a subnormal (1e-320): 1 / inf would be 0 */
    assert_true(nm_powi(1e40, -8) == libm_pow(1e40, -8.0) && nm_powi(1e40, -8) > 0.0);
    assert_true(nm_powi(-1e62, -5) == libm_pow(-1e62, -5.0) && nm_powi(-1e62, -5) < 0.0);
    /* x^|k| is a subnormal (2^-1023.2), its reciprocal finite near DBL_MAX */
    double x = ldexp(1.0, -128) * 1.02;
    assert_true(nm_powi(x, -8) == libm_pow(x, -8.0) && isfinite(nm_powi(x, -8)));
    /* x^|k| 0 or subnormal where the true quotient overflows: inf, as pow */
    assert_true(nm_powi(1e-40, -8) == INFINITY && nm_powi(-1e-200, -3) == -INFINITY);
    for (int i = 0; i < 100000; i++) { /* around both ends of the range */
        int k = -2 - (int)(uniform() * 7);
        double e = uniform() < 0.5 ? 1024.0 / -k : -1024.0 / -k;
        double y = (uniform() < 0.5 ? -1.0 : 1.0) * pow(2.0, e + 60.0 / -k * (uniform() - 0.5));
        check(y, k);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(within_the_bound),
        cmocka_unit_test(one_rounding_is_correctly_rounded),
        cmocka_unit_test(special_values_as_pow),
        cmocka_unit_test(out_of_range_quotients_take_pow),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
