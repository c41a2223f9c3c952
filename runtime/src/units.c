/*
 * Quantities typed on the command line ("40 ms", "1.5 pps/nA") and the words
 * used to describe a dimension in messages. The unit table is the model's:
 * the compiler writes its own (symbols, which take prefixes, prefixes, the
 * names of dimensions) into nm_model, so both read and name units alike.
 */
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "nm_internal.h"

/* Largest |exponent| of one factor ("m^100"): units.py's MAX_EXPONENT. */
#define MAX_EXPONENT 100

/* Display order of the base units: kg before m, as in "kg*m/s^2". */
static const int base_order[NM_NDIM] = {1, 0, 2, 3, 4, 5, 6};
static const char *const base_symbol[NM_NDIM] = {"m", "kg", "s", "A", "K", "mol", "cd"};

int nm__same_dim(const double a[NM_NDIM], const double b[NM_NDIM])
{
    for (int i = 0; i < NM_NDIM; i++)
        if (fabs(a[i] - b[i]) > 1e-9)
            return 0;
    return 1;
}

static int is_dimensionless(const double dim[NM_NDIM])
{
    static const double none[NM_NDIM] = {0};
    return nm__same_dim(dim, none);
}

/* The model's entry naming dim ("N/m", "stiffness"), NULL if it has none. */
static const nm_dim_name *find_dim_name(const nm_model *model, const double dim[NM_NDIM])
{
    for (int i = 0; i < model->n_dim_name; i++)
        if (nm__same_dim(dim, model->dim_names[i].dim))
            return &model->dim_names[i];
    return NULL;
}

static void append(char *buf, size_t len, const char *fmt, const char *sym, double e)
{
    size_t used = strlen(buf);
    if (used < len)
        nm__format(buf + used, len - used, fmt, sym, e);
}

/* sym, or sym^e when e != 1; integer exponents without a decimal point. */
static void append_factor(char *buf, size_t len, const char *sep, const char *sym, double e)
{
    size_t used = strlen(buf);
    if (used < len)
        nm__format(buf + used, len - used, "%s%s", sep, sym);
    if (fabs(e - 1.0) > 1e-9)
        append(buf, len, "%s%.6g", "^", e);
}

void nm__dim_unit(const double dim[NM_NDIM], char *buf, size_t len)
{
    if (len == 0)
        return;
    buf[0] = '\0';
    int n_num = 0;
    for (int k = 0; k < NM_NDIM; k++) {
        int i = base_order[k];
        if (dim[i] > 1e-9)
            append_factor(buf, len, n_num++ ? "*" : "", base_symbol[i], dim[i]);
    }
    if (n_num == 0)
        nm__format(buf, len, "1");
    for (int k = 0; k < NM_NDIM; k++) {
        int i = base_order[k];
        if (dim[i] < -1e-9)
            append_factor(buf, len, "/", base_symbol[i], -dim[i]);
    }
}

/* As the compiler's Dim.describe(): "dimensionless", "N/m (stiffness)", or
 * just the unit when the dimension has no name. unit: how to write it (NULL:
 * the model's name for it, else its SI base units). */
static void describe(const nm_model *model, const double dim[NM_NDIM], const char *unit,
                     char *buf, size_t len)
{
    char si[128];
    const nm_dim_name *named = find_dim_name(model, dim);
    if (unit == NULL || unit[0] == '\0') {
        if (named != NULL)
            unit = named->unit;
        else {
            nm__dim_unit(dim, si, sizeof si);
            unit = si;
        }
    }
    if (is_dimensionless(dim))
        nm__format(buf, len, "dimensionless");
    else if (named != NULL)
        nm__format(buf, len, "%s (%s)", unit, named->name);
    else
        nm__format(buf, len, "%s", unit);
}

void nm__dim_mismatch(const nm_model *model, char *buf, size_t len, const char *quantity,
                      const double have[NM_NDIM], const char *who,
                      const char *need_unit, const double need[NM_NDIM])
{
    char have_part[256], need_part[256];
    describe(model, have, NULL, have_part, sizeof have_part);
    describe(model, need, need_unit, need_part, sizeof need_part);
    nm__format(buf, len, "%s is %s, %s needs %s", quantity, have_part, who, need_part);
}

/* ------------------------------------------------------------ parsing */

static const nm_unit_symbol *find_symbol(const nm_model *model, const char *s, size_t n)
{
    for (int i = 0; i < model->n_unit_symbol; i++) {
        const char *sym = model->unit_symbols[i].symbol;
        if (strlen(sym) == n && memcmp(sym, s, n) == 0)
            return &model->unit_symbols[i];
    }
    return NULL;
}

/* A unit token as the compiler reads one (units.py lookup_symbol): the whole
 * symbol first ("Pa", "min", "kg"), then a prefix + a symbol that takes one. */
static int lookup_unit(const nm_model *model, const char *tok, size_t n,
                       double *scale, const double **dim)
{
    const nm_unit_symbol *sym = find_symbol(model, tok, n);
    if (sym != NULL) {
        *scale = sym->scale;
        *dim = sym->dim;
        return 1;
    }
    for (int i = 0; i < model->n_unit_prefix; i++) {
        const nm_unit_prefix *pre = &model->unit_prefixes[i];
        size_t pl = strlen(pre->prefix);
        if (pl == 0 || pl >= n || memcmp(tok, pre->prefix, pl) != 0)
            continue;
        sym = find_symbol(model, tok + pl, n - pl);
        if (sym != NULL && sym->prefixable) {
            *scale = pre->scale * sym->scale;
            *dim = sym->dim;
            return 1;
        }
    }
    return 0;
}

static const char *skip_space(const char *s)
{
    while (*s && isspace((unsigned char)*s))
        s++;
    return s;
}

static int is_unit_char(char c)
{
    return c != '\0' && !isspace((unsigned char)c) && c != '*' && c != '/' && c != '^';
}

nm_status nm__parse_quantity(const nm_model *model, const char *text, double *si,
                             double dim[NM_NDIM], int *has_unit, char *err, size_t errlen)
{
    double d[NM_NDIM] = {0};
    const char *s = skip_space(text);
    const char *digits = (*s == '+' || *s == '-') ? s + 1 : s;

    *has_unit = 0;
    /* strtod also reads "inf", "nan" and hex floats; a quantity is decimal. */
    if (!(isdigit((unsigned char)*digits) || (*digits == '.' && isdigit((unsigned char)digits[1])))
        || (digits[0] == '0' && (digits[1] == 'x' || digits[1] == 'X'))) {
        nm__format(err, errlen, "expected a number in '%s'", text);
        return NM_ERR_USAGE;
    }
    char *end;
    errno = 0;
    double value = strtod(s, &end);
    if (end == s || !isfinite(value)) {
        nm__format(err, errlen, "expected a finite number in '%s'", text);
        return NM_ERR_USAGE;
    }
    const char *p = skip_space(end);
    double scale = 1.0;
    if (*p != '\0') {
        int sign = +1;
        char op = 0; /* the operator before the current factor */
        *has_unit = 1;
        /* A leading "1/" as in "1/s"; p == end means no space after the number. */
        if (p[0] == '1' && *skip_space(p + 1) == '/' && p != end) {
            p = skip_space(skip_space(p + 1) + 1);
            sign = -1;
            op = '/';
        } else if (p == end && !is_unit_char(*p)) {
            nm__format(err, errlen, "expected a unit after the number in '%s'", text);
            return NM_ERR_UNIT;
        }
        for (;;) {
            const char *tok = p;
            while (is_unit_char(*p))
                p++;
            size_t n = (size_t)(p - tok);
            if (n == 0) { /* only after an operator: the first factor starts with a unit char */
                nm__format(err, errlen, "expected a unit after '%c' in '%s'", op ? op : '*', text);
                return NM_ERR_UNIT;
            }
            double f;
            const double *fdim;
            if (!lookup_unit(model, tok, n, &f, &fdim)) {
                nm__format(err, errlen, "unknown unit '%.*s' in '%s'", (int)n, tok, text);
                return NM_ERR_UNIT;
            }
            long e = 1;
            if (*p == '^') {
                const char *q = p + 1;
                char *qend;
                if (!(isdigit((unsigned char)*q) || ((*q == '-' || *q == '+') && isdigit((unsigned char)q[1])))) {
                    nm__format(err, errlen, "expected an integer exponent after '^' in '%s'", text);
                    return NM_ERR_UNIT;
                }
                e = strtol(q, &qend, 10);
                if (is_unit_char(*qend)) {
                    nm__format(err, errlen, "expected an integer exponent after '^' in '%s'", text);
                    return NM_ERR_UNIT;
                }
                if (e > MAX_EXPONENT || e < -MAX_EXPONENT) {
                    nm__format(err, errlen, "unit exponent out of range (at most %d) in '%s'",
                               MAX_EXPONENT, text);
                    return NM_ERR_UNIT;
                }
                p = qend;
            }
            scale *= pow(f, (double)(sign * e));
            for (int i = 0; i < NM_NDIM; i++)
                d[i] += (double)(sign * e) * fdim[i];
            p = skip_space(p);
            if (*p == '\0')
                break;
            if (*p == '*')
                sign = +1;
            else if (*p == '/')
                sign = -1;
            else {
                nm__format(err, errlen, "expected '*' or '/' before '%s' in '%s'", p, text);
                return NM_ERR_UNIT;
            }
            op = *p;
            p = skip_space(p + 1);
        }
    }
    if (!(scale > 0.0 && isfinite(scale))) { /* "Gm^50/h^100" and the like */
        nm__format(err, errlen, "unit out of range in '%s'", text);
        return NM_ERR_UNIT;
    }
    *si = value * scale;
    if (!isfinite(*si)) {
        nm__format(err, errlen, "'%s' is too large", text);
        return NM_ERR_USAGE;
    }
    if (dim != NULL)
        memcpy(dim, d, sizeof d);
    return NM_OK;
}

nm_status nm_parse_quantity(const nm_model *model, const char *text, double *si,
                            double dim[NM_NDIM], char *err, size_t errlen)
{
    int has_unit;
    double value, d[NM_NDIM];
    if (err != NULL && errlen > 0)
        err[0] = '\0';
    if (model == NULL || text == NULL || si == NULL) {
        nm__format(err, errlen, "nm_parse_quantity: NULL argument");
        return NM_ERR_USAGE;
    }
    nm_status st = nm__parse_quantity(model, text, &value, d, &has_unit, err, errlen);
    if (st != NM_OK)
        return st;
    *si = value;
    if (dim != NULL)
        memcpy(dim, d, sizeof d);
    return NM_OK;
}

/* The declared unit of a row, or its SI unit where it has none. */
static const char *shown(const char *unit, const char *decl_unit, double decl_scale, double *scale)
{
    if (decl_unit == NULL || decl_unit[0] == '\0' || !(decl_scale > 0.0) || !isfinite(decl_scale)) {
        *scale = 1.0;
        return unit != NULL ? unit : "";
    }
    *scale = decl_scale;
    return decl_unit;
}

const char *nm__param_shown(const nm_param_info *p, double *scale)
{
    return shown(p->unit, p->decl_unit, p->decl_scale, scale);
}

const char *nm__signal_shown(const nm_signal_info *s, double *scale)
{
    return shown(s->unit, s->decl_unit, s->decl_scale, scale);
}
