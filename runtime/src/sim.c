/*
 * The nm_sim handle: parameter values, the selected experiment, what is
 * recorded, run length and tolerances. Integration itself is in solver.c.
 *
 * Params are recomputed from scratch whenever something changes: given[] is
 * the experiment's `set` list, then the user's values on top (so --set wins
 * whatever the order of calls), then param_defaults fills the rest, so
 * params derived from others follow.
 */
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <jansson.h>

#include "nm_internal.h"

static const char *param_name(const void *items, int i)
{
    return ((const nm_param_info *)items)[i].name;
}

static const char *signal_name(const void *items, int i)
{
    return ((const nm_signal_info *)items)[i].name;
}

static const char *experiment_name(const void *items, int i)
{
    return ((const nm_experiment *)items)[i].name;
}

static void apply_params(nm_sim *sim)
{
    const nm_model *m = sim->model;
    if (m->n_param > 0)
        memset(sim->given, 0, (size_t)m->n_param);
    if (sim->experiment >= 0) {
        const nm_experiment *e = &m->experiments[sim->experiment];
        for (int k = 0; k < e->n_set; k++) {
            int i = e->set[k].param;
            if (i >= 0 && i < m->n_param) {
                sim->given[i] = 1;
                sim->p[i] = e->set[k].value;
            }
        }
    }
    for (int i = 0; i < m->n_param; i++)
        if (sim->user_given[i]) {
            sim->given[i] = 1;
            sim->p[i] = sim->user_value[i];
        }
    if (m->param_defaults != NULL)
        m->param_defaults(sim->p, sim->given);
}

/* The first experiment proper (not a variant), else the first entry, else -1. */
static int default_experiment(const nm_model *m)
{
    for (int i = 0; i < m->n_experiment; i++)
        if (m->experiments[i].base == NULL)
            return i;
    return m->n_experiment > 0 ? 0 : -1;
}

#define NM_STR_(x) #x
#define NM_STR(x) NM_STR_(x)
/* Every simulator and model library carries this tag in an ELF section of
 * its own, so nmc.simulator can tell a model library by reading the file,
 * before loading it runs any of its code. */
#if defined(__GNUC__)
__attribute__((used, section(".nm_abi")))
#endif
const char nm__abi_tag[] = "nm model abi " NM_STR(NM_ABI_VERSION);

const char *nm_runtime_version(void)
{
    return NM_RUNTIME_VERSION; /* the project's version: runtime/CMakeLists.txt */
}

const char *nm_sim_model_version(const nm_sim *sim)
{
    return sim != NULL && sim->model->nm_version != NULL ? sim->model->nm_version : "";
}

const char *nm_sim_model_hash(const nm_sim *sim)
{
    return sim != NULL && sim->model->hash != NULL ? sim->model->hash : "";
}

nm_sim *nm_sim_create(const nm_model *model)
{
    if (model == NULL || model->abi != NM_ABI_VERSION)
        return NULL;
    nm_sim *sim = calloc(1, sizeof *sim);
    if (sim == NULL)
        return NULL;
    sim->generated = model;
    model = nm__model_expand(model, &sim->expansion);
    if (model == NULL) {
        free(sim);
        return NULL;
    }
    size_t np = model->n_param > 0 ? (size_t)model->n_param : 1;
    sim->model = model;
    sim->p = calloc(np, sizeof *sim->p);
    sim->user_value = calloc(np, sizeof *sim->user_value);
    sim->given = calloc(np, 1);
    sim->user_given = calloc(np, 1);
    if (!sim->p || !sim->user_value || !sim->given || !sim->user_given) {
        nm_sim_destroy(sim);
        return NULL;
    }
    sim->experiment = default_experiment(model);
    sim->t_end_user = NAN;
    sim->sample_user = NAN;
    sim->rtol = 1e-6;
    sim->atol = 1e-9;
    sim->max_step = HUGE_VAL;
    apply_params(sim);
    return sim;
}

nm_sim *nm__sim_clone(const nm_sim *src)
{
    nm_sim *sim = nm_sim_create(src->generated);
    if (sim == NULL)
        return NULL;
    size_t np = src->model->n_param > 0 ? (size_t)src->model->n_param : 1;
    memcpy(sim->p, src->p, np * sizeof *sim->p);
    memcpy(sim->user_value, src->user_value, np * sizeof *sim->user_value);
    memcpy(sim->given, src->given, np);
    memcpy(sim->user_given, src->user_given, np);
    sim->experiment = src->experiment;
    sim->t_end_user = src->t_end_user;
    sim->sample_user = src->sample_user;
    sim->rtol = src->rtol;
    sim->atol = src->atol;
    sim->max_step = src->max_step;
    sim->delay_mode = src->delay_mode;
    sim->linsol = src->linsol;
    sim->jacobian = src->jacobian;
    sim->method = src->method;
    sim->pade_order = src->pade_order;
    sim->start_equilibrium = src->start_equilibrium;
    sim->record_user = src->record_user;
    if (src->n_record > 0) {
        sim->record = malloc((size_t)src->n_record * sizeof *sim->record);
        if (sim->record == NULL) {
            nm_sim_destroy(sim);
            return NULL;
        }
        memcpy(sim->record, src->record, (size_t)src->n_record * sizeof *sim->record);
        sim->n_record = src->n_record;
    }
    return sim;
}

void nm_sim_destroy(nm_sim *sim)
{
    if (sim == NULL)
        return;
    free(sim->record);
    free(sim->user_given);
    free(sim->given);
    free(sim->user_value);
    free(sim->p);
    nm__model_free(sim->model, sim->expansion);
    free(sim);
}

const char *nm_sim_error(const nm_sim *sim)
{
    return sim != NULL ? sim->error : "no simulation (NULL handle)";
}

nm_status nm_sim_select(nm_sim *sim, const char *name)
{
    if (sim == NULL)
        return NM_ERR_USAGE;
    const nm_model *m = sim->model;
    if (name == NULL) {
        sim->experiment = -1;
        apply_params(sim);
        return NM_OK;
    }
    for (int i = 0; i < m->n_experiment; i++)
        if (strcmp(m->experiments[i].name, name) == 0) {
            sim->experiment = i;
            apply_params(sim);
            return NM_OK;
        }
    if (m->n_experiment == 0)
        return nm__fail(sim, NM_ERR_NAME, "unknown experiment '%s': the model has none", name);
    nm__fail(sim, NM_ERR_NAME, "unknown experiment or variant '%s'", name);
    nm__did_you_mean(sim->error, sizeof sim->error, name, m->experiments, m->n_experiment,
                     experiment_name);
    return NM_ERR_NAME;
}

/* The index of param name (for an array's name: of its first element, with
 * *count of them, *stride apart); -1 with a reason left on sim. */
static int find_params(nm_sim *sim, const char *name, int *count, int *stride)
{
    const nm_model *m = sim->model;
    int i = nm__param_range(m, name, count, stride);
    if (i < 0) {
        nm__fail(sim, NM_ERR_NAME, "unknown param '%s'", name);
        nm__did_you_mean(sim->error, sizeof sim->error, name, m->params, m->n_param, param_name);
    }
    return i;
}

/* A param's declared unit for messages, *scale the SI value of one of it:
 * nothing for a dimensionless one. */
static const char *unit_suffix(const nm_param_info *info, double *scale, char *buf, size_t len)
{
    const char *unit = nm__param_shown(info, scale);
    if (unit[0] == '\0' || strcmp(unit, "1") == 0)
        return "";
    nm__format(buf, len, " %s", unit);
    return buf;
}

/* The index of param name as find_params gives it, or a negative status
 * (no handle or name; an unknown name, with the reason on sim). */
static int named_param(nm_sim *sim, const char *name, int *count, int *stride)
{
    if (sim == NULL || name == NULL)
        return NM_ERR_USAGE;
    int i = find_params(sim, name, count, stride);
    return i < 0 ? NM_ERR_NAME : i;
}

nm_status nm_sim_set(nm_sim *sim, const char *name, double value)
{
    int count, stride;
    int i = named_param(sim, name, &count, &stride);
    if (i < 0)
        return (nm_status)i;
    const nm_param_info *info = &sim->model->params[i];
    if (!isfinite(value))
        return nm__fail(sim, NM_ERR_USAGE, "value %g of %s is not a finite number", value, name);
    if (value < info->lo || value > info->hi) { /* in the unit it is declared in */
        char unit[96];
        double k;
        const char *u = unit_suffix(info, &k, unit, sizeof unit);
        return nm__fail(sim, NM_ERR_BOUNDS, "value %g of %s is outside its bounds [%g, %g]%s",
                        value / k, name, info->lo / k, info->hi / k, u);
    }
    for (int k = 0; k < count; k++) { /* an array's name: every element */
        sim->user_given[i + k * stride] = 1;
        sim->user_value[i + k * stride] = value;
    }
    apply_params(sim);
    return NM_OK;
}

/* s[0..n) without surrounding white space, as a new string. */
static char *trimmed_copy(const char *s, size_t n)
{
    while (n > 0 && isspace((unsigned char)*s)) {
        s++;
        n--;
    }
    while (n > 0 && isspace((unsigned char)s[n - 1]))
        n--;
    char *copy = malloc(n + 1);
    if (copy != NULL) {
        memcpy(copy, s, n);
        copy[n] = '\0';
    }
    return copy;
}

nm_status nm_sim_set_text(nm_sim *sim, const char *assignment)
{
    if (sim == NULL || assignment == NULL)
        return NM_ERR_USAGE;
    const char *eq = strchr(assignment, '=');
    if (eq == NULL)
        return nm__fail(sim, NM_ERR_USAGE, "expected NAME=VALUE, got '%s'", assignment);
    char *name = trimmed_copy(assignment, (size_t)(eq - assignment));
    char *text = trimmed_copy(eq + 1, strlen(eq + 1));
    nm_status st = NM_OK;
    if (name == NULL || text == NULL) {
        st = nm__fail(sim, NM_ERR_MEMORY, "out of memory");
        goto done;
    }
    if (name[0] == '\0' || text[0] == '\0') {
        st = nm__fail(sim, NM_ERR_USAGE, "expected NAME=VALUE, got '%s'", assignment);
        goto done;
    }
    int count, stride;
    int i = find_params(sim, name, &count, &stride);
    if (i < 0) {
        st = NM_ERR_NAME;
        goto done;
    }
    const nm_param_info *info = &sim->model->params[i];
    double value, dim[NM_NDIM];
    int has_unit;
    st = nm__parse_quantity(sim->model, text, &value, dim, &has_unit, sim->error, sizeof sim->error);
    if (st != NM_OK)
        goto done;
    /* A bare number is SI; a written unit must have the param's dimension. */
    if (has_unit && !nm__same_dim(dim, info->dim)) {
        double k;
        nm__dim_mismatch(sim->model, sim->error, sizeof sim->error, text, dim, name,
                         nm__param_shown(info, &k), info->dim);
        st = NM_ERR_UNIT;
        goto done;
    }
    st = nm_sim_set(sim, name, value);
done:
    free(text);
    free(name);
    return st;
}

double nm_sim_param(const nm_sim *sim, const char *name)
{
    if (sim == NULL || name == NULL)
        return NAN;
    int count, stride;
    int i = nm__param_range(sim->model, name, &count, &stride);
    if (i < 0)
        return NAN;
    for (int k = 1; k < count; k++) /* an array's name: its value if one for all */
        if (sim->p[i + k * stride] != sim->p[i])
            return NAN;
    return sim->p[i];
}

nm_status nm_sim_param_bounds(nm_sim *sim, const char *name, double *lo, double *hi)
{
    int count, stride;
    int i = named_param(sim, name, &count, &stride);
    if (i < 0)
        return (nm_status)i;
    *lo = sim->model->params[i].lo;
    *hi = sim->model->params[i].hi;
    return NM_OK;
}

const char *nm_sim_unit(const nm_sim *sim, const char *name)
{
    if (sim == NULL || name == NULL)
        return NULL;
    int count, stride;
    int i = nm__signal_range(sim->model, name, &count, &stride);
    if (i >= 0)
        return sim->model->signals[i].unit;
    i = nm__param_range(sim->model, name, &count, &stride);
    return i >= 0 ? sim->model->params[i].unit : NULL;
}

int nm__repeated_signal(const nm_model *m, const int *list, int n)
{
    unsigned char *seen = calloc(m->n_signal > 0 ? (size_t)m->n_signal : 1, 1);
    if (seen == NULL)
        return -2;
    int rep = -1;
    for (int k = 0; k < n && rep < 0; k++) {
        if (seen[list[k]])
            rep = list[k];
        seen[list[k]] = 1;
    }
    free(seen);
    return rep;
}

int nm__signals_need(const nm_model *m, const int *list, int n, unsigned char **need)
{
    *need = NULL;
    if (m->signals_some == NULL)
        return 0;
    size_t nl = m->n_let > 0 ? (size_t)m->n_let : 1;
    unsigned char *mark = calloc(nl, 1);
    int *todo = malloc(nl * sizeof *todo);
    if (mark == NULL || todo == NULL) {
        free(mark);
        free(todo);
        return -1;
    }
    /* The recorded lets, then every let a marked one reads, each once. */
    int top = 0;
    for (int k = 0; k < n; k++) {
        int let = m->signal_let[list[k]];
        if (let >= 0 && !mark[let]) {
            mark[let] = 1;
            todo[top++] = let;
        }
    }
    int marked = top;
    while (top > 0) {
        int let = todo[--top];
        for (int j = m->let_reads_at[let]; j < m->let_reads_at[let + 1]; j++) {
            int read = m->let_reads[j];
            if (!mark[read]) {
                mark[read] = 1;
                todo[top++] = read;
                marked++;
            }
        }
    }
    free(todo);
    if (marked == m->n_let) { /* all of them: signals_at, whose arrays' lets share loops */
        free(mark);
        return 0;
    }
    *need = mark;
    return 0;
}

void nm__signals_at(const nm_model *m, const unsigned char *need, const nm_eval *ev, double t,
                    const double *x, double *y)
{
    if (need != NULL)
        m->signals_some(ev, t, x, y, need);
    else
        m->signals_at(ev, t, x, y);
}

nm_status nm_sim_record(nm_sim *sim, const char *names)
{
    if (sim == NULL || names == NULL)
        return NM_ERR_USAGE;
    const nm_model *m = sim->model;
    size_t cap = 1;
    for (const char *c = names; *c; c++)
        cap += *c == ',';
    int *list = malloc(cap * sizeof *list); /* grown when an array's name gives its elements */
    if (list == NULL)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    int n = 0;
    const char *s = names;
    for (;;) {
        const char *comma = strchr(s, ',');
        size_t len = comma ? (size_t)(comma - s) : strlen(s);
        char *name = trimmed_copy(s, len);
        if (name == NULL) {
            free(list);
            return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
        }
        if (name[0] == '\0') {
            free(name);
            free(list);
            return nm__fail(sim, NM_ERR_USAGE, "expected signal names separated by commas, got '%s'",
                            names);
        }
        /* t is always the first column. */
        if (strcmp(name, "t") != 0) {
            int count, stride;
            int i = nm__signal_range(m, name, &count, &stride);
            if (i >= 0 && (size_t)n + (size_t)count > cap) {
                cap = (size_t)n + (size_t)count + cap;
                int *more = realloc(list, cap * sizeof *list);
                if (more == NULL) {
                    free(name);
                    free(list);
                    return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
                }
                list = more;
            }
            if (i < 0) {
                nm__fail(sim, NM_ERR_NAME, "unknown signal '%s'", name);
                nm__did_you_mean(sim->error, sizeof sim->error, name, m->signals, m->n_signal,
                                 signal_name);
                free(name);
                free(list);
                return NM_ERR_NAME;
            }
            for (int k = 0; k < count; k++)
                list[n++] = i + k * stride;
        }
        free(name);
        if (comma == NULL)
            break;
        s = comma + 1;
    }
    /* A name twice would be two columns of one name (np.load refuses them). */
    int rep = nm__repeated_signal(m, list, n);
    if (rep != -1) {
        free(list);
        if (rep == -2)
            return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
        return nm__fail(sim, NM_ERR_USAGE, "'%s' is listed twice", m->signals[rep].name);
    }
    free(sim->record);
    sim->record = list;
    sim->n_record = n;
    sim->record_user = 1;
    return NM_OK;
}

nm_status nm_sim_set_t_end(nm_sim *sim, double t_end)
{
    if (sim == NULL)
        return NM_ERR_USAGE;
    if (!(t_end > 0.0) || !isfinite(t_end))
        return nm__fail(sim, NM_ERR_USAGE, "t_end must be a positive time, got %g s", t_end);
    sim->t_end_user = t_end;
    return NM_OK;
}

nm_status nm_sim_set_sample(nm_sim *sim, double sample)
{
    if (sim == NULL)
        return NM_ERR_USAGE;
    if (!(sample > 0.0) || !isfinite(sample))
        return nm__fail(sim, NM_ERR_USAGE, "sample must be a positive time, got %g s", sample);
    sim->sample_user = sample;
    return NM_OK;
}

nm_status nm_sim_set_tolerances(nm_sim *sim, double rtol, double atol)
{
    if (sim == NULL)
        return NM_ERR_USAGE;
    if (!(rtol > 0.0) || !(atol > 0.0) || !isfinite(rtol) || !isfinite(atol))
        return nm__fail(sim, NM_ERR_USAGE, "tolerances must be positive, got rtol = %g, atol = %g",
                        rtol, atol);
    sim->rtol = rtol;
    sim->atol = atol;
    return NM_OK;
}

void nm_sim_stats(const nm_sim *sim, nm_stats *out)
{
    if (out == NULL)
        return;
    if (sim == NULL)
        memset(out, 0, sizeof *out);
    else
        *out = sim->stats;
}

nm_status nm_sim_set_max_step(nm_sim *sim, double max_step)
{
    if (sim == NULL)
        return NM_ERR_USAGE;
    if (!(max_step > 0.0))
        return nm__fail(sim, NM_ERR_USAGE, "the longest step must be a time > 0, got %g",
                        max_step);
    sim->max_step = max_step;
    return NM_OK;
}

void nm_sim_set_method(nm_sim *sim, nm_method method)
{
    if (sim != NULL && method >= NM_METHOD_AUTO && method <= NM_METHOD_ERK)
        sim->method = method;
}

void nm_sim_set_jacobian(nm_sim *sim, nm_jacobian jacobian)
{
    if (sim != NULL && jacobian >= NM_JACOBIAN_AUTO && jacobian <= NM_JACOBIAN_DIFFERENCES)
        sim->jacobian = jacobian;
}

void nm_sim_set_linsol(nm_sim *sim, nm_linsol linsol)
{
    if (sim != NULL && linsol >= NM_LINSOL_AUTO && linsol <= NM_LINSOL_KLU)
        sim->linsol = linsol;
}

nm_status nm_sim_set_delays(nm_sim *sim, nm_delay_mode mode, int pade_order)
{
    if (sim == NULL)
        return NM_ERR_USAGE;
    if (mode == NM_DELAY_PADE && (pade_order < 1 || pade_order > NM_PADE_MAX))
        return nm__fail(sim, NM_ERR_USAGE, "the Padé order must be 1 to %d, got %d", NM_PADE_MAX,
                        pade_order);
    if (mode != NM_DELAY_PADE && mode != NM_DELAY_EXACT)
        return nm__fail(sim, NM_ERR_USAGE, "unknown delay mode %d", (int)mode);
    sim->delay_mode = mode;
    sim->pade_order = mode == NM_DELAY_PADE ? pade_order : 0;
    return NM_OK;
}

/*
 * The documented object, as nm_optimise writes it: a JSON object whose
 * "params" member is an object of param names and numbers (SI); the rest
 * (the starts, the objective, ...) is not read. Parsed by jansson, so that
 * anything else (trailing text, a duplicate key, a number out of range) is
 * refused with its line and column; values go through nm_sim_set, so bounds
 * and names are checked as for --set. All or nothing: on a failure the
 * values set before it are taken back.
 */
nm_status nm_sim_load_params(nm_sim *sim, const char *path)
{
    if (sim == NULL || path == NULL)
        return NM_ERR_USAGE;
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return nm__fail(sim, NM_ERR_IO, "cannot open '%s': %s", path, strerror(errno));
    json_error_t jerr;
    json_t *root = json_loadf(f, JSON_REJECT_DUPLICATES, &jerr);
    int read_failed = ferror(f), read_errno = errno;
    fclose(f);
    if (root == NULL) {
        if (read_failed) /* a directory, an unreadable device */
            return nm__fail(sim, NM_ERR_IO, "cannot read '%s': %s", path, strerror(read_errno));
        if (json_error_code(&jerr) == json_error_premature_end_of_input && jerr.position == 0)
            return nm__fail(sim, NM_ERR_USAGE, "'%s' is empty", path);
        return nm__fail(sim, NM_ERR_USAGE, "%s:%d:%d: %s", path, jerr.line, jerr.column, jerr.text);
    }
    const nm_model *m = sim->model;
    size_t np = m->n_param > 0 ? (size_t)m->n_param : 1;
    unsigned char *was_given = malloc(np);
    double *was_value = malloc(np * sizeof *was_value);
    nm_status st = NM_OK;
    json_t *params = json_object_get(root, "params");
    if (was_given == NULL || was_value == NULL)
        st = nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    else if (!json_is_object(root))
        st = nm__fail(sim, NM_ERR_USAGE, "'%s' is not a JSON object with a \"params\" object", path);
    else if (params == NULL)
        st = nm__fail(sim, NM_ERR_USAGE, "'%s' has no \"params\" object", path);
    else if (!json_is_object(params))
        st = nm__fail(sim, NM_ERR_USAGE, "'%s': \"params\" is not an object of names and numbers",
                      path);
    if (st == NM_OK) {
        memcpy(was_given, sim->user_given, np);
        memcpy(was_value, sim->user_value, np * sizeof *was_value);
        const char *name;
        json_t *value;
        json_object_foreach(params, name, value) {
            if (!json_is_number(value))
                st = nm__fail(sim, NM_ERR_USAGE, "'%s': the value of %s is not a number", path, name);
            else if ((st = nm_sim_set(sim, name, json_number_value(value))) != NM_OK) {
                char why[NM_ERRLEN - 64];
                nm__format(why, sizeof why, "%s", sim->error);
                nm__fail(sim, st, "'%s': %s", path, why);
            }
            if (st != NM_OK)
                break;
        }
        if (st != NM_OK) {
            memcpy(sim->user_given, was_given, np);
            memcpy(sim->user_value, was_value, np * sizeof *was_value);
            apply_params(sim);
        }
    }
    free(was_value);
    free(was_given);
    json_decref(root);
    return st;
}

nm_status nm_sim_start_at_rest(nm_sim *sim, int on)
{
    if (sim == NULL)
        return NM_ERR_USAGE;
    sim->start_equilibrium = on != 0;
    return NM_OK;
}

nm_status nm__check_params(nm_sim *sim)
{
    const nm_model *m = sim->model;
    for (int i = 0; i < m->n_param; i++) {
        const nm_param_info *info = &m->params[i];
        double v = sim->p[i];
        if (isfinite(v) && v >= info->lo && v <= info->hi)
            continue;
        /* Where the value came from: the user's values are checked when set. */
        char from[300];
        nm__format(from, sizeof from, "%s", sim->user_given[i] ? "set" : "its default");
        if (!sim->user_given[i] && sim->experiment >= 0) {
            const nm_experiment *e = &m->experiments[sim->experiment];
            for (int k = 0; k < e->n_set; k++)
                if (e->set[k].param == i)
                    nm__format(from, sizeof from, "set by %s '%s'",
                               e->base ? "variant" : "experiment", e->name);
        }
        char unit[96];
        double k;
        const char *u = unit_suffix(info, &k, unit, sizeof unit);
        if (!isfinite(v))
            return nm__fail(sim, NM_ERR_BOUNDS, "param %s (%s, %s) is %g, not a finite number",
                            info->name, info->where ? info->where : "?", from, v);
        return nm__fail(sim, NM_ERR_BOUNDS,
                        "param %s = %g%s (%s, %s) is outside its bounds [%g, %g]%s", info->name,
                        v / k, u, info->where ? info->where : "?", from, info->lo / k,
                        info->hi / k, u);
    }
    return NM_OK;
}

double nm__t_end(const nm_sim *sim)
{
    if (!isnan(sim->t_end_user))
        return sim->t_end_user;
    if (sim->experiment >= 0 && sim->model->experiments[sim->experiment].duration > 0.0)
        return sim->model->experiments[sim->experiment].duration;
    return 1.0;
}

double nm__sample(const nm_sim *sim)
{
    if (!isnan(sim->sample_user))
        return sim->sample_user;
    if (sim->experiment >= 0 && sim->model->experiments[sim->experiment].sample > 0.0)
        return sim->model->experiments[sim->experiment].sample;
    return nm__t_end(sim) / 1000.0;
}

int nm__record_list(const nm_sim *sim, int **out)
{
    const nm_model *m = sim->model;
    const int *src = NULL;
    int n;
    if (sim->record_user) {
        src = sim->record;
        n = sim->n_record;
    } else if (sim->experiment >= 0 && m->experiments[sim->experiment].n_record > 0) {
        src = m->experiments[sim->experiment].record;
        n = m->experiments[sim->experiment].n_record;
    } else if (m->n_output > 0) {
        src = m->outputs;
        n = m->n_output;
    } else {
        n = m->n_state; /* no declared outputs: every state */
    }
    *out = malloc((n > 0 ? (size_t)n : 1) * sizeof **out);
    if (*out == NULL)
        return -1;
    for (int k = 0; k < n; k++)
        (*out)[k] = src ? src[k] : k;
    return n;
}
