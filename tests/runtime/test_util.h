/* Shared helpers of the runtime tests: cmocka, a sink that keeps rows in memory. */
#ifndef NM_TEST_UTIL_H
#define NM_TEST_UTIL_H

#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "nm/nm.h"

/* |got - want| <= tol, with both values in the failure message. */
#define assert_near(got, want, tol)                                                       \
    do {                                                                                  \
        double got_ = (got), want_ = (want), tol_ = (tol);                                \
        if (!(fabs(got_ - want_) <= tol_))                                                \
            fail_msg("%s = %.17g, want %.17g (tolerance %g)", #got, got_, want_, tol_);   \
    } while (0)

/* Every row the run produced, and how the sink was called. */
typedef struct mem_sink {
    int began, ended;
    int n;                 /* recorded signals (t not counted) */
    char names[16][32];    /* t first */
    char units[16][32];
    int n_row, cap;
    double *rows;          /* n_row * (n + 1): t then the values */
} mem_sink;

static inline nm_status mem_begin(void *ctx, int n, const char *const *names,
                                  const char *const *units)
{
    mem_sink *s = ctx;
    s->began++;
    s->n = n;
    for (int k = 0; k <= n && k < 16; k++) {
        snprintf(s->names[k], sizeof s->names[k], "%s", names[k]);
        snprintf(s->units[k], sizeof s->units[k], "%s", units[k]);
    }
    return NM_OK;
}

static inline nm_status mem_row(void *ctx, double t, const double *values)
{
    mem_sink *s = ctx;
    if (s->n_row == s->cap) {
        s->cap = s->cap ? 2 * s->cap : 64;
        s->rows = realloc(s->rows, (size_t)s->cap * (size_t)(s->n + 1) * sizeof *s->rows);
        assert_non_null(s->rows);
    }
    double *row = s->rows + (size_t)s->n_row * (size_t)(s->n + 1);
    row[0] = t;
    for (int k = 0; k < s->n; k++)
        row[k + 1] = values[k];
    s->n_row++;
    return NM_OK;
}

static inline nm_status mem_end(void *ctx)
{
    ((mem_sink *)ctx)->ended++;
    return NM_OK;
}

static inline nm_sink mem_sink_of(mem_sink *s)
{
    memset(s, 0, sizeof *s);
    nm_sink sink = {s, mem_begin, mem_row, mem_end};
    return sink;
}

/* Column k of row r (k = 0 is t). */
static inline double mem_at(const mem_sink *s, int r, int k)
{
    return s->rows[(size_t)r * (size_t)(s->n + 1) + (size_t)k];
}

static inline void mem_free(mem_sink *s)
{
    free(s->rows);
    s->rows = NULL;
}

#endif
