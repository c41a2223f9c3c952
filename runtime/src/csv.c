/*
 * The CSV sink: "t,a,b", "# units: s,ua,ub", (with a model) "# nm 0.8.0,
 * model NAME, sha256:...", then rows of %.17g. Rows are
 * flushed as they are computed (the first at once, then every
 * NM_FLUSH_PERIOD of wall time), so a long run into a file or a pipe shows
 * progress and one that stops early leaves whole lines.
 */
#include <stdlib.h>

#include "nm_internal.h"

typedef struct nm_csv {
    FILE *f;
    int n;
    double last_flush;
    const nm_model *model;  /* names what produced the rows in a third row; NULL: none */
} nm_csv;

static nm_status csv_begin(void *ctx, int n, const char *const *names, const char *const *units)
{
    nm_csv *csv = ctx;
    if (csv == NULL)
        return NM_ERR_MEMORY;
    csv->n = n;
    for (int k = 0; k <= n; k++)
        fprintf(csv->f, "%s%s", k ? "," : "", names[k]);
    fputs("\n# units: ", csv->f);
    for (int k = 0; k <= n; k++)
        fprintf(csv->f, "%s%s", k ? "," : "", units[k]);
    fputc('\n', csv->f);
    /* after the units, which readers find on line 2; a model table without
     * a version (written by hand, not by nmc) has nothing to name */
    if (csv->model != NULL && csv->model->nm_version != NULL) {
        char row[512];
        nm__provenance_row(row, sizeof row, csv->model);
        fprintf(csv->f, "%s\n", row);
    }
    return ferror(csv->f) ? NM_ERR_IO : NM_OK;
}

static nm_status csv_row(void *ctx, double t, const double *values)
{
    nm_csv *csv = ctx;
    if (csv == NULL)
        return NM_ERR_MEMORY;
    fprintf(csv->f, "%.17g", t);
    for (int k = 0; k < csv->n; k++)
        fprintf(csv->f, ",%.17g", values[k]);
    fputc('\n', csv->f);
    if (nm__flush_due(&csv->last_flush) && fflush(csv->f) != 0)
        return NM_ERR_IO;
    return ferror(csv->f) ? NM_ERR_IO : NM_OK;
}

static nm_status csv_end(void *ctx)
{
    nm_csv *csv = ctx;
    if (csv == NULL)
        return NM_ERR_MEMORY;
    int failed = fflush(csv->f) != 0 || ferror(csv->f);
    free(csv);
    return failed ? NM_ERR_IO : NM_OK;
}

nm_sink nm_csv_sink_model(FILE *f, const nm_model *model)
{
    nm_sink sink = {NULL, csv_begin, csv_row, csv_end};
    nm_csv *csv = malloc(sizeof *csv);
    if (csv != NULL) {
        csv->f = f;
        csv->n = 0;
        csv->last_flush = -1.0;
        csv->model = model;
    }
    sink.ctx = csv; /* NULL: every callback reports NM_ERR_MEMORY */
    return sink;
}

nm_sink nm_csv_sink(FILE *f)
{
    return nm_csv_sink_model(f, NULL);
}
