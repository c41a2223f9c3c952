/* Error messages, name look-up and the output clock shared by the runtime's files. */
#define _POSIX_C_SOURCE 200809L /* clock_gettime */
#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "nm_internal.h"

double nm__seconds(void)
{
    struct timespec ts;
    if (clock_gettime(CLOCK_MONOTONIC, &ts) != 0)
        return NAN;
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int nm__flush_due(double *last)
{
    double now = nm__seconds();
    if (isnan(now))
        return 1;
    if (*last >= 0.0 && now - *last < NM_FLUSH_PERIOD)
        return 0;
    *last = now;
    return 1;
}

void nm__format(char *buf, size_t len, const char *fmt, ...)
{
    va_list ap;
    if (len == 0)
        return;
    va_start(ap, fmt);
    if (vsnprintf(buf, len, fmt, ap) < 0)
        buf[0] = '\0';
    va_end(ap);
}

nm_status nm__fail(nm_sim *sim, nm_status status, const char *fmt, ...)
{
    va_list ap;
    if (sim == NULL)
        return status;
    va_start(ap, fmt);
    if (vsnprintf(sim->error, sizeof sim->error, fmt, ap) < 0)
        sim->error[0] = '\0';
    va_end(ap);
    /* The contract is one line: a newline inside a name or CVODE's text
     * would break `error: ...` on stderr. */
    for (char *c = sim->error; *c; c++)
        if (*c == '\n' || *c == '\r')
            *c = ' ';
    return status;
}

static int edit_distance(const char *a, const char *b, int limit, int fold_case)
{
    size_t la = strlen(a), lb = strlen(b);
    if ((la > lb ? la - lb : lb - la) > (size_t)limit)
        return limit + 1;
    /* Two rows of the dynamic-programming table; names are short. */
    int *prev = malloc((lb + 1) * sizeof *prev);
    int *cur = malloc((lb + 1) * sizeof *cur);
    int d = limit + 1;
    if (prev == NULL || cur == NULL)
        goto done;
    for (size_t j = 0; j <= lb; j++)
        prev[j] = (int)j;
    for (size_t i = 1; i <= la; i++) {
        cur[0] = (int)i;
        for (size_t j = 1; j <= lb; j++) {
            char ca = a[i - 1], cb = b[j - 1];
            if (fold_case) {
                ca = (char)tolower((unsigned char)ca);
                cb = (char)tolower((unsigned char)cb);
            }
            int sub = prev[j - 1] + (ca != cb);
            int del = prev[j] + 1, ins = cur[j - 1] + 1;
            int m = sub < del ? sub : del;
            cur[j] = m < ins ? m : ins;
        }
        int *tmp = prev;
        prev = cur;
        cur = tmp;
    }
    d = prev[lb];
done:
    free(prev);
    free(cur);
    return d;
}

int nm__edit_distance(const char *a, const char *b, int limit)
{
    return edit_distance(a, b, limit, 0);
}

/* Within 2 edits; among those the nearest ignoring case ("kk" is nearer
 * "Kp" than "m"), then the nearest with case, then the first. */
const char *nm__nearest(const char *name, const void *items, int n, nm__name_fn get)
{
    const char *best = NULL;
    int best_ci = 3, best_cs = 3;
    for (int i = 0; i < n; i++) {
        const char *cand = get(items, i);
        if (cand == NULL)
            continue;
        int cs = edit_distance(name, cand, 2, 0);
        if (cs > 2)
            continue;
        int ci = edit_distance(name, cand, 2, 1);
        if (ci < best_ci || (ci == best_ci && cs < best_cs)) {
            best_ci = ci;
            best_cs = cs;
            best = cand;
        }
    }
    return best;
}

void nm__did_you_mean(char *buf, size_t len, const char *name,
                      const void *items, int n, nm__name_fn get)
{
    const char *near = nm__nearest(name, items, n, get);
    size_t used = strlen(buf);
    if (near != NULL && used < len)
        nm__format(buf + used, len - used, " (did you mean '%s'?)", near);
}

/* Whether element name row ("pool[3].x", its index after split characters)
 * belongs to the array called name ("pool.x"). */
static int of_array(const char *row, int split, const char *name)
{
    if (strncmp(row, name, (size_t)split) != 0 || row[split] != '[')
        return 0;
    const char *close = strchr(row + split, ']');
    return close != NULL && strcmp(close + 1, name + split) == 0;
}

int nm__param_range(const nm_model *model, const char *name, int *count, int *stride)
{
    *count = 1;
    *stride = 0;
    int i = nm__param_index(model, name);
    if (i >= 0)
        return i;
    for (i = 0; i < model->n_param; i++) {
        const nm_param_info *p = &model->params[i];
        if (p->count > 0 && p->element == 0 && of_array(p->name, p->split, name)) {
            *count = p->count;
            *stride = p->stride;
            return i;
        }
    }
    return -1;
}

int nm__signal_range(const nm_model *model, const char *name, int *count, int *stride)
{
    *count = 1;
    *stride = 0;
    int i = nm__signal_index(model, name);
    if (i >= 0)
        return i;
    for (i = 0; i < model->n_signal; i++) {
        const nm_signal_info *s = &model->signals[i];
        if (s->count > 0 && s->element == 0 && of_array(s->name, s->split, name)) {
            *count = s->count;
            *stride = s->stride;
            return i;
        }
    }
    return -1;
}

int nm__param_index(const nm_model *model, const char *name)
{
    for (int i = 0; i < model->n_param; i++)
        if (strcmp(model->params[i].name, name) == 0)
            return i;
    return -1;
}

int nm__signal_index(const nm_model *model, const char *name)
{
    for (int i = 0; i < model->n_signal; i++)
        if (strcmp(model->signals[i].name, name) == 0)
            return i;
    return -1;
}

/* A model's provenance strings: "" for a table that has none. */
static const char *or_empty(const char *s)
{
    return s != NULL ? s : "";
}

void nm__json_provenance(FILE *out, const nm_model *m)
{
    fprintf(out, "\"provenance\": {\"nm\": \"%s\", \"runtime\": \"%s\", \"model\": \"%s\", "
            "\"model_hash\": \"%s\"}", or_empty(m->nm_version), nm_runtime_version(), m->name,
            or_empty(m->hash));
}

void nm__provenance_row(char *buf, size_t len, const nm_model *m)
{
    nm__format(buf, len, "# nm %s, model %s, %s", or_empty(m->nm_version), m->name,
               or_empty(m->hash));
}
