/*
 * The CSV sink: "t,a,b", "# units: s,ua,ub", (with a model) "# nm 0.8.0,
 * model NAME, sha256:...", then rows of numbers, each the shortest text that
 * reads back to the same double (nm__number_text). Rows are
 * flushed as they are computed (the first at once, then every
 * NM_FLUSH_PERIOD of wall time), so a long run into a file or a pipe shows
 * progress and one that stops early leaves whole lines.
 */
#include <stdlib.h>

#include "nm_internal.h"
#include "number_text.h"

typedef struct nm_csv {
    FILE *f;
    int n;
    double last_flush;
    const nm_model *model;  /* names what produced the rows in a third row; NULL: none */
    char *line;             /* a row's text, written with one fwrite */
} nm_csv;

static nm_status csv_begin(void *ctx, int n, const char *const *names, const char *const *units)
{
    nm_csv *csv = ctx;
    if (csv == NULL)
        return NM_ERR_MEMORY;
    csv->n = n;
    csv->line = malloc((size_t)(n + 1) * (NM_NUMBER_TEXT + 1) + 1);
    if (csv->line == NULL)
        return NM_ERR_MEMORY;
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
    char *end = csv->line + nm__number_text(t, csv->line);
    for (int k = 0; k < csv->n; k++) {
        *end++ = ',';
        end += nm__number_text(values[k], end);
    }
    *end++ = '\n';
    fwrite(csv->line, 1, (size_t)(end - csv->line), csv->f);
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
    free(csv->line);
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
        csv->line = NULL;
    }
    sink.ctx = csv; /* NULL: every callback reports NM_ERR_MEMORY */
    return sink;
}

nm_sink nm_csv_sink(FILE *f)
{
    return nm_csv_sink_model(f, NULL);
}
