/*
 * Arrays of instances: a generated model describes an array (pool =
 * unit[N](...)) by one row of its params, signals and delays; a simulation
 * runs the same model with one row per element, named pool[k].x, so that
 * every other part of the runtime (--set, recording, CSV and LCM headers,
 * analyses, Padé states) sees plain params, signals and delays.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nm_internal.h"

/* Everything one expansion allocates, freed together. */
typedef struct expansion {
    nm_model model;
    nm_param_info *params;
    nm_signal_info *signals;
    nm_delay_info *delays;
    double *state_scale;
    int *signal_let;            /* each element's let (nm_model.signal_let) */
    int *lists;                 /* the delays' element-wise inner and state lists */
    char *names;                /* "pool[k].x" of every element */
} expansion;

static int needs_expansion(const nm_model *m)
{
    if (m->expanded)
        return 0;
    for (int i = 0; i < m->n_param_row; i++)
        if (m->params[i].count > 0)
            return 1;
    for (int i = 0; i < m->n_signal_row; i++)
        if (m->signals[i].count > 0)
            return 1;
    for (int i = 0; i < m->n_delay_row; i++)
        if (m->delays[i].count > 0)
            return 1;
    return 0;
}

static int digits(int k)
{
    int n = 1;
    while (k >= 10) {
        k /= 10;
        n++;
    }
    return n;
}

/* Bytes of the names of an array row's elements (with their NULs). */
static size_t names_size(const char *name, int count)
{
    size_t n = 0;
    for (int k = 0; k < count; k++)
        n += strlen(name) + (size_t)digits(k) + 3;
    return n;
}

/* Whether an array row's index can go after split characters of its name. */
static int splits(const char *name, int split)
{
    return name != NULL && split >= 0 && (size_t)split <= strlen(name);
}

/* Writes "name[0..split)[k]name[split..)" at *at, returns it, advances *at. */
static const char *element_name(char **at, const char *name, int split, int k)
{
    char *out = *at;
    int len = sprintf(out, "%.*s[%d]%s", split, name, k, name + split);
    *at += len + 1;
    return out;
}

void nm__model_free(const nm_model *model, void *owned)
{
    (void)model;
    expansion *e = owned;
    if (e == NULL)
        return;
    free(e->params);
    free(e->signals);
    free(e->delays);
    free(e->state_scale);
    free(e->signal_let);
    free(e->lists);
    free(e->names);
    free(e);
}

/* Element k's list of an array's delay (its indices + k * stride, each in
 * [0, limit)) at *at, which moves past it; 0 if an index falls outside. */
static int element_list(int **at, const int **out, const int *rows, const int *stride, int n,
                        int k, int limit)
{
    int *list = *at;
    for (int j = 0; j < n; j++) {
        list[j] = rows[j] + k * (stride ? stride[j] : 0);
        if (list[j] < 0 || list[j] >= limit)
            return 0;
    }
    *out = list;
    *at = list + n;
    return 1;
}

const nm_model *nm__model_expand(const nm_model *m, void **owned)
{
    *owned = NULL;
    if (!needs_expansion(m))
        return m;
    expansion *e = calloc(1, sizeof *e);
    if (e == NULL)
        return NULL;
    size_t nnames = 0, nlists = 0;
    for (int i = 0; i < m->n_param_row; i++)
        if (m->params[i].count > 0)
            nnames += names_size(m->params[i].name, m->params[i].count);
    for (int i = 0; i < m->n_signal_row; i++)
        if (m->signals[i].count > 0)
            nnames += names_size(m->signals[i].name, m->signals[i].count);
    for (int i = 0; i < m->n_delay_row; i++)
        if (m->delays[i].count > 0)
            nlists += (size_t)m->delays[i].count *
                      (size_t)(m->delays[i].n_inner + m->delays[i].n_states + m->delays[i].n_own);
    e->params = calloc(m->n_param > 0 ? (size_t)m->n_param : 1, sizeof *e->params);
    e->signals = calloc(m->n_signal > 0 ? (size_t)m->n_signal : 1, sizeof *e->signals);
    e->delays = calloc(m->n_delay > 0 ? (size_t)m->n_delay : 1, sizeof *e->delays);
    e->state_scale = calloc(m->n_state > 0 ? (size_t)m->n_state : 1, sizeof *e->state_scale);
    e->signal_let = calloc(m->n_signal > 0 ? (size_t)m->n_signal : 1, sizeof *e->signal_let);
    e->lists = calloc(nlists > 0 ? nlists : 1, sizeof *e->lists);
    e->names = malloc(nnames > 0 ? nnames : 1);
    if (!e->params || !e->signals || !e->delays || !e->state_scale || !e->signal_let || !e->lists
        || !e->names) {
        nm__model_free(m, e);
        return NULL;
    }
    char *at = e->names;
    for (int i = 0; i < m->n_param_row; i++) {
        const nm_param_info *r = &m->params[i];
        for (int k = 0; k < (r->count > 0 ? r->count : 1); k++) {
            int j = r->first + k * r->stride;
            if (j < 0 || j >= m->n_param || e->params[j].name != NULL)
                goto bad;
            if (r->count > 0 && !splits(r->name, r->split))
                goto bad;
            e->params[j] = *r;
            e->params[j].element = k;
            if (r->count > 0)
                e->params[j].name = element_name(&at, r->name, r->split, k);
        }
    }
    for (int i = 0; i < m->n_signal_row; i++) {
        const nm_signal_info *r = &m->signals[i];
        for (int k = 0; k < (r->count > 0 ? r->count : 1); k++) {
            int j = r->first + k * r->stride;
            if (j < 0 || j >= m->n_signal || e->signals[j].name != NULL)
                goto bad;
            if (r->count > 0 && !splits(r->name, r->split))
                goto bad;
            e->signals[j] = *r;
            e->signals[j].element = k;
            if (r->count > 0)
                e->signals[j].name = element_name(&at, r->name, r->split, k);
            if (r->kind == NM_SIGNAL_STATE && j < m->n_state) /* states come first */
                e->state_scale[j] = m->state_scale ? m->state_scale[i] : 1.0;
            e->signal_let[j] = m->signal_let ? m->signal_let[i] : -1;
        }
    }
    /* Every element has its row: the generated tables cover the model. */
    for (int j = 0; j < m->n_param; j++)
        if (e->params[j].name == NULL)
            goto bad;
    for (int j = 0; j < m->n_signal; j++)
        if (e->signals[j].name == NULL)
            goto bad;
    int *list = e->lists;
    int n = 0;
    for (int i = 0; i < m->n_delay_row; i++) {
        const nm_delay_info *r = &m->delays[i];
        for (int k = 0; k < (r->count > 0 ? r->count : 1) && n < m->n_delay; k++, n++) {
            e->delays[n] = *r;
            e->delays[n].inner_stride = NULL;
            e->delays[n].state_stride = NULL;
            e->delays[n].own_stride = NULL;
            if (r->count == 0)
                continue;
            e->delays[n].alias = 0;
            if ((r->n_inner > 0
                 && !element_list(&list, &e->delays[n].inner, r->inner, r->inner_stride, r->n_inner,
                                  k, m->n_delay))
                || (r->states != NULL
                    && !element_list(&list, &e->delays[n].states, r->states, r->state_stride,
                                     r->n_states, k, m->n_state))
                || (r->own != NULL
                    && !element_list(&list, &e->delays[n].own, r->own, r->own_stride, r->n_own, k,
                                     m->n_state)))
                goto bad;
        }
    }
    if (n != m->n_delay)
        goto bad;
    e->model = *m;
    e->model.params = e->params;
    e->model.signals = e->signals;
    e->model.delays = m->n_delay > 0 ? e->delays : NULL;
    e->model.state_scale = m->state_scale ? e->state_scale : NULL;
    e->model.signal_let = m->signal_let ? e->signal_let : NULL;
    e->model.n_param_row = m->n_param;
    e->model.n_signal_row = m->n_signal;
    e->model.n_delay_row = m->n_delay;
    e->model.expanded = 1;
    *owned = e;
    return &e->model;
bad:
    nm__model_free(m, e);
    return NULL;
}
