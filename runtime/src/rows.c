/*
 * Rows kept in memory: the sink behind the in-process API (Python's
 * nmc.simulator reads them straight into NumPy), so that a script running
 * many simulations pays neither a process start nor text formatting.
 */
#include <stdlib.h>
#include <string.h>

#include "nm_internal.h"

struct nm_rows {
    int width;              /* t and the recorded signals */
    long count, cap;
    double *data;           /* count * width, row-major */
    char **names;
};

nm_rows *nm_rows_create(void)
{
    return calloc(1, sizeof(nm_rows));
}

static void rows_clear(nm_rows *r)
{
    for (int k = 0; r->names != NULL && k < r->width; k++)
        free(r->names[k]);
    free(r->names);
    r->names = NULL;
    r->width = 0;
    r->count = 0;
}

void nm_rows_destroy(nm_rows *r)
{
    if (r == NULL)
        return;
    rows_clear(r);
    free(r->data);
    free(r);
}

static nm_status rows_begin(void *ctx, int n, const char *const *names, const char *const *units)
{
    nm_rows *r = ctx;
    (void)units;
    rows_clear(r);
    r->names = calloc((size_t)n + 1, sizeof *r->names);
    if (r->names == NULL)
        return NM_ERR_MEMORY;
    r->width = n + 1;
    for (int k = 0; k <= n; k++) {
        r->names[k] = malloc(strlen(names[k]) + 1);
        if (r->names[k] == NULL)
            return NM_ERR_MEMORY;
        strcpy(r->names[k], names[k]);
    }
    return NM_OK;
}

static nm_status rows_row(void *ctx, double t, const double *values)
{
    nm_rows *r = ctx;
    if (r->count == r->cap) {
        long cap = r->cap ? 2 * r->cap : 1024;
        double *d = realloc(r->data, (size_t)cap * (size_t)r->width * sizeof *d);
        if (d == NULL)
            return NM_ERR_MEMORY;
        r->data = d;
        r->cap = cap;
    }
    double *row = r->data + (size_t)r->count * (size_t)r->width;
    row[0] = t;
    memcpy(row + 1, values, (size_t)(r->width - 1) * sizeof *values);
    r->count++;
    return NM_OK;
}

static nm_status rows_end(void *ctx)
{
    (void)ctx;
    return NM_OK;
}

nm_status nm_sim_run_rows(nm_sim *sim, nm_rows *rows)
{
    if (rows == NULL)
        return NM_ERR_USAGE;
    nm_sink sink = {rows, rows_begin, rows_row, rows_end};
    return nm_sim_run(sim, &sink);
}

long nm_rows_count(const nm_rows *r)
{
    return r != NULL ? r->count : 0;
}

int nm_rows_width(const nm_rows *r)
{
    return r != NULL ? r->width : 0;
}

const double *nm_rows_data(const nm_rows *r)
{
    return r != NULL ? r->data : NULL;
}

const char *nm_rows_name(const nm_rows *r, int k)
{
    return (r != NULL && k >= 0 && k < r->width) ? r->names[k] : NULL;
}
