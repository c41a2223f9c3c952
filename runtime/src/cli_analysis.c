/*
 * The simulator's analysis sub-commands: equilibrium, linearise, eig,
 * stiffness, bode, optimise, forcefield. Each takes the common flags (--set, --experiment,
 * --delays, ...) and its own; output goes to stdout, a failure is one line
 * on stderr with exit status 1 (2 for a bad flag or name).
 */
#include <complex.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>


#include "nm_internal.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* The sub-commands' own options (any of them accepted by every sub-command,
 * as the common flags are), in the form of cli.c's table: nm__cli_configure
 * reads them with the common flags, left to right. */
enum {
    AN_INPUTS, AN_OUTPUTS, AN_FORMAT, AN_POSITION, AN_TORQUE, AN_FREQ, AN_DELTA,
    AN_MAXEVAL, AN_STARTS, AN_SEED, AN_THREADS, AN_POINT, AN_RANGE, AN_STEPS, AN_PLANE, AN_N
};
static const nm__cli_option an_options[AN_N] = {
    [AN_INPUTS] = {"--inputs", NM__OPT_VALUE},     [AN_OUTPUTS] = {"--outputs", NM__OPT_VALUE},
    [AN_FORMAT] = {"--format", NM__OPT_VALUE},     [AN_POSITION] = {"--position", NM__OPT_VALUE},
    [AN_TORQUE] = {"--torque", NM__OPT_VALUE},     [AN_FREQ] = {"--f", NM__OPT_VALUE},
    [AN_DELTA] = {"--delta", NM__OPT_VALUE},       [AN_MAXEVAL] = {"--maxeval", NM__OPT_VALUE},
    [AN_STARTS] = {"--starts", NM__OPT_VALUE},     [AN_SEED] = {"--seed", NM__OPT_VALUE},
    [AN_THREADS] = {"--threads", NM__OPT_VALUE},
    [AN_POINT] = {"--point", NM__OPT_VALUE},       [AN_RANGE] = {"--range", NM__OPT_VALUE},
    [AN_STEPS] = {"--steps", NM__OPT_VALUE},       [AN_PLANE] = {"--plane", NM__OPT_VALUE},
};

typedef struct an_args {
    const char *opt[AN_N];       /* an_options' values (NULL: not given) */
    const char *pos[2];          /* bode IN OUT, optimise NAME */
    int n_pos;
} an_args;

#define fail nm__cli_error

/* Comma-separated names -> indices (signals, or inputs with is_input). */
static int names_to_indices(const nm_model *m, const char *list, int is_input, int **out, int *n)
{
    *n = 0;
    *out = malloc((strlen(list) + 1) * sizeof **out);
    if (*out == NULL)
        return fail(1, "out of memory");
    char *copy = malloc(strlen(list) + 1);
    if (copy == NULL)
        return fail(1, "out of memory");
    strcpy(copy, list);
    for (char *tok = strtok(copy, ","); tok != NULL; tok = strtok(NULL, ",")) {
        int idx = nm__signal_index(m, tok);
        if (is_input)
            idx = (idx >= m->n_state && idx < m->n_state + m->n_input) ? idx - m->n_state : -1;
        if (idx < 0) {
            int rc = fail(2, "unknown %s '%s'", is_input ? "input" : "signal", tok);
            free(copy);
            return rc;
        }
        (*out)[(*n)++] = idx;
    }
    free(copy);
    return 0;
}

/* ------------------------------------------------------------ commands */

/* n numbers as a JSON array (n < 0: one number, bare), NaN as null and -0
 * as 0, then tail. */
static void json_numbers(const double *v, int n, const char *tail)
{
    if (n >= 0)
        printf("[");
    for (int k = 0; k < (n < 0 ? 1 : n); k++) {
        if (k)
            printf(", ");
        isfinite(v[k]) ? printf("%.17g", v[k] + 0.0) : printf("null");
    }
    printf("%s%s", n >= 0 ? "]" : "", tail);
}

/* --format: *json from "json" or "csv" (json_default when not given); 0, or
 * 2 after the message. */
static int an_format(const an_args *a, int json_default, int *json)
{
    const char *f = a->opt[AN_FORMAT];
    *json = f == NULL ? json_default : strcmp(f, "json") == 0;
    if (f != NULL && !*json && strcmp(f, "csv") != 0)
        return fail(2, "--format: expected json or csv, got '%s'", f);
    return 0;
}

/* One value of `equilibrium`: signal i's value v in SI and in its declared
 * unit, as a CSV row or (json) an element of "values" (first: the first one). */
static void print_rest_row(const nm_model *m, int i, const char *kind, double v, int json,
                           int first)
{
    double scale, shown;
    const nm_signal_info *s = &m->signals[i];
    const char *unit = nm__signal_shown(s, &scale);
    if (!json) {
        printf("%s,%s,%.17g,%s,%.17g,%s\n", s->name, kind, v, s->unit, v / scale, unit);
        return;
    }
    printf("%s\n    {\"name\": \"%s\", \"kind\": \"%s\", \"value\": ", first ? "" : ",", s->name,
           kind);
    json_numbers(&v, -1, "");
    printf(", \"unit\": \"%s\", \"declared\": {\"value\": ", s->unit);
    shown = v / scale;
    json_numbers(&shown, -1, "");
    printf(", \"unit\": \"%s\"}}", unit);
}

static int cmd_equilibrium(nm_sim *sim, const an_args *a)
{
    const nm_model *m = sim->model;
    int json;
    if (an_format(a, 0, &json))
        return 2;
    nm_rest at;
    double *x = malloc(((size_t)m->n_state + 1) * sizeof *x);
    double *u = malloc(((size_t)m->n_input + 1) * sizeof *u);
    double *y = malloc(((size_t)m->n_signal + 1) * sizeof *y);
    int rc = 0;
    if (!x || !u || !y)
        rc = fail(1, "out of memory");
    else if (nm_equilibrium_rest(sim, x, &at) != NM_OK || nm_rest_signals(sim, x, u, y) != NM_OK)
        rc = fail(1, "%s", nm_sim_error(sim));
    else {
        nm__rest_warn(stderr, m, &at, "the analysis is");
        const char *exp = sim->experiment >= 0 ? m->experiments[sim->experiment].name : NULL;
        if (json) {
            printf("{\n  ");
            nm__json_provenance(stdout, m);
            printf(",\n  \"model\": \"%s\",\n  \"experiment\": %s%s%s,\n  \"residual\": %.6g,\n"
                   "  \"rest\": ", m->name, exp ? "\"" : "", exp ? exp : "null", exp ? "\"" : "",
                   at.residual);
            nm__rest_json(stdout, m, &at);
            printf(",\n  \"values\": [");
        } else {
            printf("# equilibrium of %s%s%s, inputs held at their t = 0 values: residual %.3g 1/s\n",
                   m->name, exp ? ", experiment " : "", exp ? exp : "", at.residual);
            /* SI, then in the unit each is declared in */
            printf("name,kind,value,unit,declared_value,declared_unit\n");
        }
        for (int i = 0; i < m->n_state; i++)
            print_rest_row(m, i, "state", x[i], json, i == 0);
        for (int i = 0; i < m->n_input; i++)
            print_rest_row(m, m->n_state + i, "input", u[i], json, m->n_state + i == 0);
        for (int k = 0; k < m->n_output; k++)
            print_rest_row(m, m->outputs[k], "output", y[m->outputs[k]], json,
                           m->n_state + m->n_input + k == 0);
        if (json)
            printf("\n  ]\n}\n");
    }
    free(x);
    free(u);
    free(y);
    return rc;
}

static void print_matrix_json(const char *name, const double *a, int rows, int cols, int last)
{
    printf("  \"%s\": [", name);
    for (int i = 0; i < rows; i++) {
        printf("%s[", i ? ", " : "");
        for (int j = 0; j < cols; j++)
            printf("%s%.17g", j ? ", " : "", a[(size_t)i * (size_t)cols + (size_t)j]);
        printf("]");
    }
    printf("]%s\n", last ? "" : ",");
}

/* The model's states x in the units they are declared in, as JSON:
 * "key": {"value": [...], "unit": [...]}, then a comma. */
static void print_declared_json(const char *key, const nm_model *m, const double *x, int n)
{
    double scale, v;
    printf("  \"%s\": {\"value\": [", key);
    for (int i = 0; i < n; i++) {
        nm__signal_shown(&m->signals[i], &scale);
        v = x[i] / scale;
        json_numbers(&v, -1, i + 1 < n ? ", " : "");
    }
    printf("], \"unit\": [");
    for (int i = 0; i < n; i++)
        printf("%s\"%s\"", i ? ", " : "", nm__signal_shown(&m->signals[i], &scale));
    printf("]},\n");
}

static void print_names_json(const char *key, const nm_model *m, const int *idx, int n, int kind)
{
    char buf[32];
    printf("  \"%s\": [", key);
    for (int i = 0; i < n; i++) {
        const char *name = kind == 0 ? nm__linear_state_name(m, i, buf, sizeof buf)
                           : kind == 1 ? m->signals[m->n_state + idx[i]].name
                                       : m->signals[idx[i]].name;
        printf("%s\"%s\"", i ? ", " : "", name);
    }
    printf("],\n");
}

static void print_matrix_csv(const char *title, const nm_model *m, const double *a, int rows,
                             int cols, const int *rnames, int rkind, const int *cnames, int ckind)
{
    char buf[32];
    printf("# %s\n%s", title, title);
    for (int j = 0; j < cols; j++)
        printf(",%s", ckind == 0 ? nm__linear_state_name(m, j, buf, sizeof buf)
                       : m->signals[ckind == 1 ? m->n_state + cnames[j] : cnames[j]].name);
    printf("\n");
    for (int i = 0; i < rows; i++) {
        printf("%s", rkind == 0 ? nm__linear_state_name(m, i, buf, sizeof buf)
                     : m->signals[rnames[i]].name);
        for (int j = 0; j < cols; j++)
            printf(",%.17g", a[(size_t)i * (size_t)cols + (size_t)j]);
        printf("\n");
    }
}

/* The linear model for the sub-command's --inputs/--outputs (defaults: all
 * inputs, the declared outputs). */
static int linear_model(nm_sim *sim, const an_args *a, nm_linear **lin)
{
    const nm_model *m = sim->model;
    int *in = NULL, *out = NULL, ni = 0, no = 0, rc = 0;
    if (a->opt[AN_INPUTS])
        rc = names_to_indices(m, a->opt[AN_INPUTS], 1, &in, &ni);
    else {
        in = malloc(((size_t)m->n_input + 1) * sizeof *in);
        for (int i = 0; in && i < m->n_input; i++)
            in[ni++] = i;
    }
    if (rc == 0 && a->opt[AN_OUTPUTS])
        rc = names_to_indices(m, a->opt[AN_OUTPUTS], 0, &out, &no);
    else if (rc == 0) {
        out = malloc(((size_t)m->n_output + 1) * sizeof *out);
        for (int i = 0; out && i < m->n_output; i++)
            out[no++] = m->outputs[i];
    }
    if (rc == 0 && (in == NULL || out == NULL))
        rc = fail(1, "out of memory");
    if (rc == 0 && nm_linearise(sim, in, ni, out, no, lin) != NM_OK)
        rc = fail(1, "%s", nm_sim_error(sim));
    if (rc == 0)
        nm__rest_warn(stderr, m, &(*lin)->rest, "the analysis is");
    free(in);
    free(out);
    return rc;
}

static int cmd_linearise(nm_sim *sim, const an_args *a)
{
    const nm_model *m = sim->model;
    nm_linear *lin = NULL;
    int rc = linear_model(sim, a, &lin);
    if (rc)
        return rc;
    int json;
    if (an_format(a, 1, &json)) {
        nm_linear_free(lin);
        return 2;
    }
    int csv = !json;
    int exact = lin->nd > 0 && lin->pade_order == 0;
    if (csv) {
        printf("# linearisation of %s at its equilibrium (residual %.3g 1/s)%s\n", m->name,
               lin->rest.residual, exact ? "; delays kept apart (F, G, S, Su, Sd, T in the JSON form)" : "");
        print_matrix_csv("A", m, lin->A, lin->n, lin->n, NULL, 0, NULL, 0);
        print_matrix_csv("B", m, lin->B, lin->n, lin->m, NULL, 0, lin->inputs, 1);
        print_matrix_csv("C", m, lin->C, lin->p, lin->n, lin->outputs, 2, NULL, 0);
        print_matrix_csv("D", m, lin->D, lin->p, lin->m, lin->outputs, 2, lin->inputs, 1);
    } else {
        printf("{\n  ");
        nm__json_provenance(stdout, m);
        printf(",\n  \"model\": \"%s\",\n  \"residual\": %.6g,\n  \"rest\": ", m->name,
               lin->rest.residual);
        nm__rest_json(stdout, m, &lin->rest);
        printf(",\n  \"pade_order\": %d,\n", lin->pade_order);
        print_names_json("states", m, NULL, lin->n, 0);
        print_names_json("inputs", m, lin->inputs, lin->m, 1);
        print_names_json("outputs", m, lin->outputs, lin->p, 2);
        print_matrix_json("x", lin->x, 1, lin->n_model, 0);
        print_declared_json("x_declared", m, lin->x, lin->n_model);
        print_matrix_json("A", lin->A, lin->n, lin->n, 0);
        print_matrix_json("B", lin->B, lin->n, lin->m, 0);
        print_matrix_json("C", lin->C, lin->p, lin->n, 0);
        if (exact) {
            print_matrix_json("D", lin->D, lin->p, lin->m, 0);
            printf("  \"delays\": [");
            for (int i = 0; i < lin->nd; i++)
                printf("%s\"%s\"", i ? ", " : "", m->delays[i].text);
            printf("],\n");
            print_matrix_json("T", lin->T, 1, lin->nd, 0);
            print_matrix_json("F", lin->F, lin->n, lin->nd, 0);
            print_matrix_json("G", lin->G, lin->p, lin->nd, 0);
            print_matrix_json("S", lin->S, lin->nd, lin->n_model, 0);
            print_matrix_json("Su", lin->Su, lin->nd, lin->m, 0);
            print_matrix_json("Sd", lin->Sd, lin->nd, lin->nd, 1);
        } else {
            print_matrix_json("D", lin->D, lin->p, lin->m, 1);
        }
        printf("}\n");
    }
    nm_linear_free(lin);
    return 0;
}

typedef struct eig_entry {
    double re, im;
    int k;
} eig_entry;

static int by_real_part(const void *a, const void *b)
{
    const eig_entry *x = a, *y = b;
    if (x->re != y->re)
        return x->re < y->re ? 1 : -1;
    return (x->im < y->im) - (x->im > y->im);
}

static int cmd_eig(nm_sim *sim, const an_args *a)
{
    const nm_model *m = sim->model;
    if (m->n_delay > 0 && sim->delay_mode != NM_DELAY_PADE)
        return fail(2, "eig: the model has delays; its eigenvalues need them in Padé form: "
                    "add --delays pade:N (e.g. pade:5)");
    nm_linear *lin = NULL;
    an_args none = *a;
    none.opt[AN_INPUTS] = none.opt[AN_OUTPUTS] = NULL;
    int rc = linear_model(sim, &none, &lin);
    if (rc)
        return rc;
    int n = lin->n;
    double *re = malloc(((size_t)n + 1) * sizeof *re), *im = malloc(((size_t)n + 1) * sizeof *im);
    double *vr = malloc(((size_t)n * (size_t)n + 1) * sizeof *vr);
    eig_entry *e = malloc(((size_t)n + 1) * sizeof *e);
    if (!re || !im || !vr || !e || nm_eigen(lin, re, im, vr) != NM_OK) {
        rc = fail(1, "eig: LAPACKE_dgeev failed");
    } else {
        for (int k = 0; k < n; k++)
            e[k] = (eig_entry){re[k], im[k], k};
        qsort(e, (size_t)n, sizeof *e, by_real_part);
        printf("# eigenvalues of %s at its equilibrium%s: MRE %.15g 1/s\n", m->name,
               lin->pade_order ? " (delays in Padé form)" : "", n ? e[0].re : NAN);
        int frozen = 0;
        for (int i = 0; i < n; i++)
            frozen += nm_linear_frozen(lin, i);
        if (frozen > 0) {
            char fb[32];
            printf("# %d frozen state%s (x' = 0 whatever the state, eigenvalue 0):", frozen,
                   frozen > 1 ? "s" : "");
            for (int i = 0; i < n; i++)
                if (nm_linear_frozen(lin, i))
                    printf(" %s", nm__linear_state_name(m, i, fb, sizeof fb));
            printf("\n");
        }
        printf("re,im,frequency_hz,damping_ratio\n");
        for (int k = 0; k < n; k++) {
            double mag = hypot(e[k].re, e[k].im);
            printf("%.15g,%.15g,%.10g,%.10g\n", e[k].re, e[k].im, fabs(e[k].im) / (2 * M_PI),
                   mag > 0 ? -e[k].re / mag : 1.0);
        }
        /* the states that dominate the rightmost modes (amplitudes over state scales) */
        char buf[32];
        for (int r = 0, shown = 0; r < n && shown < 3; r++) {
            if (r > 0 && e[r].re == e[r - 1].re && e[r].im == -e[r - 1].im)
                continue; /* the conjugate of a pair shown */
            int k = e[r].k, pair = e[r].im != 0.0;
            int col = pair && e[r].im < 0 ? k - 1 : k; /* LAPACK: re part in k, im in k + 1 */
            double best[3] = {-1, -1, -1};
            int who[3] = {-1, -1, -1};
            for (int i = 0; i < n; i++) {
                double vre = vr[(size_t)i * (size_t)n + (size_t)col];
                double vim = pair ? vr[(size_t)i * (size_t)n + (size_t)col + 1] : 0.0;
                double sc = i < m->n_state && m->state_scale ? m->state_scale[i] : 1.0;
                double amp = hypot(vre, vim) / (sc > 0 ? sc : 1.0);
                for (int j = 0; j < 3; j++)
                    if (amp > best[j]) {
                        for (int q = 2; q > j; q--)
                            best[q] = best[q - 1], who[q] = who[q - 1];
                        best[j] = amp;
                        who[j] = i;
                        break;
                    }
            }
            printf("# mode %.6g%+.6gi is mostly:", e[r].re, fabs(e[r].im));
            for (int j = 0; j < 3 && who[j] >= 0; j++)
                printf(" %s%s", nm__linear_state_name(m, who[j], buf, sizeof buf), j < 2 && who[j + 1] >= 0 ? "," : "");
            printf("\n");
            shown++;
        }
    }
    free(re);
    free(im);
    free(vr);
    free(e);
    nm_linear_free(lin);
    return rc;
}

static int parse_range(const char *text, double *lo, double *hi, int *n)
{
    char *end;
    *lo = strtod(text, &end);
    if (*end != ':')
        return -1;
    *hi = strtod(end + 1, &end);
    if (*end != ':')
        return -1;
    long k = strtol(end + 1, &end, 10);
    if (*end != '\0' || k < 2 || k > 100000 || !(*lo > 0) || !(*hi > *lo))
        return -1;
    *n = (int)k;
    return 0;
}

static int cmd_bode(nm_sim *sim, an_args *a)
{
    const nm_model *m = sim->model;
    if (a->n_pos != 2)
        return fail(2, "bode needs an input and an output: bode IN OUT");
    double lo = 0.1, hi = 100.0;
    int nf = 200;
    if (a->opt[AN_FREQ] != NULL && parse_range(a->opt[AN_FREQ], &lo, &hi, &nf) != 0)
        return fail(2, "--f: expected LO:HI:N in Hz (0 < LO < HI, N >= 2), got '%s'",
                    a->opt[AN_FREQ]);
    an_args sel = *a;
    sel.opt[AN_INPUTS] = a->pos[0];
    sel.opt[AN_OUTPUTS] = a->pos[1];
    nm_linear *lin = NULL;
    int rc = linear_model(sim, &sel, &lin);
    if (rc)
        return rc;
    printf("# frequency response of %s from %s to %s at its equilibrium, %s\n", m->name,
           a->pos[0], a->pos[1], lin->nd == 0 ? "no delays"
           : lin->pade_order ? "delays in Padé form" : "delays exact as exp(-j w T)");
    printf("# units: Hz, %s per %s, dB, deg\n", m->signals[lin->outputs[0]].unit,
           m->signals[m->n_state + lin->inputs[0]].unit);
    printf("f_hz,magnitude,magnitude_db,phase_deg\n");
    double phase_prev = 0.0;
    for (int k = 0; k < nf && rc == 0; k++) {
        double f = lo * pow(hi / lo, (double)k / (nf - 1));
        double complex h;
        if (nm_frequency_response(lin, 0, 0, f, &h) != NM_OK) {
            rc = fail(1, "bode: the linear system is singular at %g Hz", f);
            break;
        }
        double ph = carg(h) * 180.0 / M_PI;
        if (k > 0) /* unwrap */
            ph += 360.0 * round((phase_prev - ph) / 360.0);
        phase_prev = ph;
        printf("%.10g,%.12g,%.10g,%.10g\n", f, cabs(h), 20.0 * log10(cabs(h)), ph);
    }
    nm_linear_free(lin);
    return rc;
}

static int cmd_stiffness(nm_sim *sim, const an_args *a)
{
    const nm_model *m = sim->model;
    if (a->opt[AN_POSITION] == NULL || a->opt[AN_TORQUE] == NULL)
        return fail(2, "stiffness needs --position NAMES (states or inputs) and --torque NAMES");
    int *pos = NULL, *tq = NULL, np = 0, nt = 0;
    int rc = names_to_indices(m, a->opt[AN_POSITION], 0, &pos, &np);
    if (rc == 0)
        rc = names_to_indices(m, a->opt[AN_TORQUE], 0, &tq, &nt);
    int inputs = np > 0 && pos[0] >= m->n_state && pos[0] < m->n_state + m->n_input;
    for (int i = 0; rc == 0 && i < np; i++) {
        int is_in = pos[i] >= m->n_state && pos[i] < m->n_state + m->n_input;
        if (pos[i] >= m->n_state + m->n_input || is_in != inputs)
            rc = fail(2, "stiffness: positions are all states or all inputs; '%s' is neither",
                      m->signals[pos[i]].name);
    }
    double delta = 1e-4;
    if (rc == 0 && a->opt[AN_DELTA] != NULL) {
        double dim[NM_NDIM];
        char err[256];
        if (nm_parse_quantity(m, a->opt[AN_DELTA], &delta, dim, err, sizeof err) != NM_OK
            || !(delta != 0))
            rc = fail(2, "--delta: %s", delta == 0 ? "must not be 0" : err);
    }
    nm_linear *lin = NULL;
    double *K = NULL, *Kn = NULL;
    unsigned char *clamp = NULL;
    if (rc == 0) {
        int *in = malloc(((size_t)np + 1) * sizeof *in);
        for (int i = 0; in && i < np; i++)
            in[i] = inputs ? pos[i] - m->n_state : 0;
        if (in == NULL || nm_linearise(sim, in, inputs ? np : 0, tq, nt, &lin) != NM_OK)
            rc = fail(1, "%s", in ? nm_sim_error(sim) : "out of memory");
        else
            nm__rest_warn(stderr, m, &lin->rest, "the analysis is");
        free(in);
        K = calloc((size_t)nt * (size_t)np + 1, sizeof *K);
        Kn = calloc((size_t)nt * (size_t)np + 1, sizeof *Kn);
        if (rc == 0 && (K == NULL || Kn == NULL))
            rc = fail(1, "out of memory");
    }
    if (rc == 0 && inputs) {
        /* an imposed input: the DC gain, delays at e^0 */
        for (int i = 0; rc == 0 && i < nt; i++)
            for (int j = 0; j < np; j++) {
                double complex h;
                if (nm_frequency_response(lin, j, i, 0.0, &h) != NM_OK)
                    rc = fail(1, "stiffness: the linear model is singular at DC (no static "
                              "response)");
                K[(size_t)i * (size_t)np + (size_t)j] = creal(h);
            }
    } else if (rc == 0) {
        /* seed 001, Appendix: K = C_tq,phi - C_tq,mu A_mu,mu^-1 A_mu,phi with the
         * positions phi clamped, their velocities at 0 (found from A: phi' = omega).
         * In Padé mode A has lin->n > n_model rows (the filter states, which
         * settle with the rest: their DC gain is 1). */
        int n = lin->n;
        double *A = malloc((size_t)n * (size_t)n * sizeof *A), *C = malloc((size_t)nt * (size_t)n * sizeof *C);
        unsigned char *clamped = calloc((size_t)n, 1);
        clamp = calloc((size_t)n + 1, 1);
        if (clamp == NULL)
            rc = fail(1, "out of memory");
        if (!A || !C || !clamped || nm_linear_dc(lin, A, C) != NM_OK)
            rc = fail(1, "out of memory");
        for (int k = 0; rc == 0 && k < n; k++) /* frozen states stay where they are */
            clamped[k] = (unsigned char)nm_linear_frozen(lin, k);
        for (int j = 0; rc == 0 && j < np; j++) {
            int p = pos[j], w = -1, nz = 0;
            clamped[p] = 1;
            for (int k = 0; k < n; k++)
                if (fabs(A[(size_t)p * (size_t)n + (size_t)k]) > 1e-9) {
                    nz++;
                    w = k;
                }
            if (nz == 1 && fabs(A[(size_t)p * (size_t)n + (size_t)w] - 1.0) < 1e-6)
                clamped[w] = clamp[w] = 1; /* its velocity */
            clamp[p] = 1;
        }
        int nmu = 0;
        int *mu = malloc(((size_t)n + 1) * sizeof *mu);
        for (int k = 0; rc == 0 && mu && k < n; k++)
            if (!clamped[k])
                mu[nmu++] = k;
        double *Amm = malloc(((size_t)nmu * (size_t)nmu + 1) * sizeof *Amm);
        double *Amp = malloc(((size_t)nmu * (size_t)np + 1) * sizeof *Amp);
        lapack_int *ipiv = malloc(((size_t)nmu + 1) * sizeof *ipiv);
        if (rc == 0 && (!mu || !Amm || !Amp || !ipiv))
            rc = fail(1, "out of memory");
        for (int i = 0; rc == 0 && i < nmu; i++) {
            for (int j = 0; j < nmu; j++)
                Amm[(size_t)i * (size_t)nmu + (size_t)j] = A[(size_t)mu[i] * (size_t)n + (size_t)mu[j]];
            for (int j = 0; j < np; j++)
                Amp[(size_t)i * (size_t)np + (size_t)j] = A[(size_t)mu[i] * (size_t)n + (size_t)pos[j]];
        }
        if (rc == 0 && nmu > 0 && nm__dgesv(lin->lapack, nmu, np, Amm, ipiv, Amp) != 0)
            rc = fail(1, "stiffness: A_mu,mu is singular: with the positions clamped the other "
                      "states have no unique rest (is every state that is not a position or its "
                      "velocity settled by the model?)");
        for (int i = 0; rc == 0 && i < nt; i++)
            for (int j = 0; j < np; j++) {
                double k = C[(size_t)i * (size_t)n + (size_t)pos[j]];
                for (int q = 0; q < nmu; q++)
                    k -= C[(size_t)i * (size_t)n + (size_t)mu[q]] * Amp[(size_t)q * (size_t)np + (size_t)j];
                K[(size_t)i * (size_t)np + (size_t)j] = k;
            }
        free(A);
        free(C);
        free(clamped);
        free(mu);
        free(Amm);
        free(Amp);
        free(ipiv);
    }
    if (rc == 0 && nm_static_stiffness(sim, lin, pos, np, clamp, delta, tq, nt, Kn) != NM_OK)
        rc = fail(1, "stiffness: clamping and settling the model failed: %s", nm_sim_error(sim));
    if (rc == 0) {
        printf("# low-frequency stiffness of %s at its equilibrium: d(torque)/d(position)%s;\n"
               "# 'linear' from the linear model, 'settled' by moving each position by %g (SI)\n"
               "# and settling the nonlinear model\n", m->name,
               inputs ? " (the positions are imposed inputs)" : "", delta);
        printf("torque,method");
        for (int j = 0; j < np; j++)
            printf(",%s", m->signals[pos[j]].name);
        printf("\n");
        for (int i = 0; i < nt; i++)
            for (int v = 0; v < 2; v++) {
                const double *k = v == 0 ? K : Kn;
                printf("%s,%s", m->signals[tq[i]].name, v == 0 ? "linear" : "settled");
                for (int j = 0; j < np; j++)
                    printf(",%.10g", k[(size_t)i * (size_t)np + (size_t)j]);
                printf("\n");
            }
    }
    free(Kn);
    free(clamp);
    nm_linear_free(lin);
    free(K);
    free(pos);
    free(tq);
    return rc;
}

/* A length option (a unit, or SI metres): > 0, finite. */
static int length_option(const nm_model *m, const char *flag, const char *text, double *v)
{
    double dim[NM_NDIM];
    char err[256];
    if (nm_parse_quantity(m, text, v, dim, err, sizeof err) != NM_OK)
        return fail(2, "%s: %s", flag, err);
    int length = dim[0] == 1.0;
    for (int k = 1; k < NM_NDIM; k++)
        length = length && dim[k] == 0.0;
    if (!(length || (dim[0] == 0.0 && dim[1] == 0.0 && dim[2] == 0.0)) || !(*v > 0.0)
        || !isfinite(*v))
        return fail(2, "%s: expected a length above 0 (e.g. 10mm), got '%s'", flag, text);
    return 0;
}

/* --plane: two letters of xyz, or two directions "u1,u2,u3:v1,v2,v3"; u and
 * v become orthonormal (v loses its part along u). */
static int plane_axes(const char *text, double u[3], double v[3])
{
    if (strlen(text) == 2 && strchr("xyz", text[0]) && strchr("xyz", text[1]) && text[0] != text[1]
        && text[0] && text[1]) {
        u[strchr("xyz", text[0]) - "xyz"] = 1.0;
        v[strchr("xyz", text[1]) - "xyz"] = 1.0;
        return 0;
    }
    char tail;
    if (sscanf(text, "%lf,%lf,%lf:%lf,%lf,%lf%c", &u[0], &u[1], &u[2], &v[0], &v[1], &v[2], &tail) != 6)
        return -1;
    double nu = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    if (!(nu > 0.0) || !isfinite(nu))
        return -1;
    for (int k = 0; k < 3; k++)
        u[k] /= nu;
    double along = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    for (int k = 0; k < 3; k++)
        v[k] -= along * u[k];
    double nv = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (!(nv > 1e-9) || !isfinite(nv))
        return -1;
    for (int k = 0; k < 3; k++)
        v[k] /= nv;
    return 0;
}

static double dot3(const double *a, const double *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* The force field of a point: held at each displacement of a grid in a
 * plane of the ground frame (starting from the model's initial state, the
 * centre its initial position), the rest and the force the model exerts on
 * whatever holds it, the field's curl and divergence by central
 * differences over the grid, and the point stiffness at the centre. */
static int cmd_forcefield(nm_sim *sim, const an_args *a)
{
    const nm_model *m = sim->model;
    const char *point = a->opt[AN_POINT];
    int json;
    if (point == NULL)
        return fail(2, "forcefield needs --point NAME (a point of the model's bodies)");
    if (an_format(a, 0, &json))
        return 2;
    int pos[3], load[3];
    char name[512];
    for (int k = 0; k < 3; k++) {
        nm__format(name, sizeof name, "%s.position.%c", point, "xyz"[k]);
        pos[k] = nm__signal_index(m, name);
        nm__format(name, sizeof name, "%s.load.%c", point, "xyz"[k]);
        load[k] = nm__param_index(m, name);
        if (pos[k] < 0 || load[k] < 0 || strlen(point) > 400)
            return fail(2, "forcefield: '%s' is not a point of the model (no %s.position.x)",
                        point, point);
    }
    double range = 0.01;
    if (a->opt[AN_RANGE] != NULL && length_option(m, "--range", a->opt[AN_RANGE], &range))
        return 2;
    long steps = 5;
    if (a->opt[AN_STEPS] != NULL) {
        char *end;
        steps = strtol(a->opt[AN_STEPS], &end, 10);
        if (*end != '\0' || end == a->opt[AN_STEPS] || steps < 3 || steps > 101 || steps % 2 == 0)
            return fail(2, "--steps: expected an odd whole number from 3 to 101 (the grid's points "
                        "a side), got '%s'", a->opt[AN_STEPS]);
    }
    const char *plane = a->opt[AN_PLANE] != NULL ? a->opt[AN_PLANE] : "xy";
    double u[3] = {0, 0, 0}, v[3] = {0, 0, 0};
    if (plane_axes(plane, u, v) != 0)
        return fail(2, "--plane: expected two of x, y, z (xz) or two directions U:V "
                    "(1,0,0.2:0,1,0), not parallel, got '%s'", plane);
    int N = (int)steps, c = N / 2, n = m->n_state;
    double h = range / c;
    size_t cells = (size_t)N * (size_t)N;
    double *X = malloc((cells * (size_t)n + 1) * sizeof *X), *F = malloc((cells * 3 + 1) * sizeof *F);
    unsigned char *done = calloc(cells + 1, 1);
    double *y = malloc(((size_t)m->n_signal + 1) * sizeof *y), *held = malloc(((size_t)m->n_input + 1) * sizeof *held);
    double *xs = malloc(((size_t)n + 1) * sizeof *xs);
    int rc = (X && F && done && y && held && xs) ? 0 : fail(1, "out of memory");
    double home[3], res, worst = 0.0;
    unsigned char moves[3] = {1, 1, 1};
    if (rc == 0 && (nm_sim_initial(sim, X + (size_t)(c * N + c) * (size_t)n) < 0
                    || nm_rest_signals(sim, X + (size_t)(c * N + c) * (size_t)n, held, y) != NM_OK))
        rc = fail(1, "%s", nm_sim_error(sim));
    for (int k = 0; rc == 0 && k < 3; k++)
        home[k] = y[pos[k]];
    int failed = 0;
    /* outward from the centre, each point from its solved neighbour nearer the centre */
    for (int d = 0; rc == 0 && d <= 2 * c; d++)
        for (int i = 0; rc == 0 && i < N; i++)
            for (int j = 0; rc == 0 && j < N; j++) {
                int di = i - c, dj = j - c;
                if (abs(di) + abs(dj) != d)
                    continue;
                /* starts: the solved neighbours (nearer the centre first), then
                 * the centre; the first from which a rest is found counts */
                int starts[5], ns = 0;
                if (d == 0)
                    starts[ns++] = c * N + c;
                const int near[4][2] = {{di > 0 ? -1 : 1, 0}, {0, dj > 0 ? -1 : 1},
                                        {di > 0 ? 1 : -1, 0}, {0, dj > 0 ? 1 : -1}};
                for (int k = 0; d > 0 && k < 4; k++) {
                    int ii = i + near[k][0], jj = j + near[k][1];
                    if (ii >= 0 && ii < N && jj >= 0 && jj < N && done[ii * N + jj])
                        starts[ns++] = ii * N + jj;
                }
                if (d > 0 && done[c * N + c])
                    starts[ns++] = c * N + c;
                size_t at = (size_t)(i * N + j);
                double target[3], load_f[3];
                for (int k = 0; k < 3; k++)
                    target[k] = home[k] + di * h * u[k] + dj * h * v[k];
                nm_status found = NM_ERR_SOLVER;
                for (int k = 0; found != NM_OK && k < ns; k++) {
                    memcpy(X + at * (size_t)n, X + (size_t)starts[k] * (size_t)n, (size_t)n * sizeof *X);
                    found = nm_clamped_rest(sim, pos, load, target, X + at * (size_t)n, load_f, &res,
                                            d == 0 ? moves : NULL);
                }
                if (found != NM_OK) {
                    if (ns > 0)
                        fprintf(stderr, "warning: forcefield at (%+g, %+g) m in the plane: %s\n",
                                di * h, dj * h, nm_sim_error(sim));
                    failed++;
                    for (int k = 0; k < 3; k++)
                        F[at * 3 + (size_t)k] = NAN;
                    continue;
                }
                worst = fmax(worst, res);
                done[at] = 1;
                for (int k = 0; d == 0 && rc == 0 && k < 3; k++)
                    if (!moves[k] && (fabs(u[k]) > 1e-12 || fabs(v[k]) > 1e-12))
                        rc = fail(2, "forcefield: %s does not move along %c; choose a --plane it "
                                  "moves in", point, "xyz"[k]);
                for (int k = 0; k < 3; k++) /* the model's force on the clamp: the load's opposite */
                    F[at * 3 + (size_t)k] = 0.0 - load_f[k];
            }
    if (rc == 0 && !done[c * N + c])
        rc = fail(1, "forcefield: no rest with the point held where it starts");
    /* point stiffness at the centre: K = -dF/dp by clamped rests at +-delta */
    double K[9], delta = fmin(1e-5, h / 10);
    for (int col = 0; rc == 0 && col < 3; col++) {
        double f2[2][3];
        if (!moves[col]) { /* it cannot be moved that way: no stiffness there */
            for (int k = 0; k < 3; k++)
                K[k * 3 + col] = NAN;
            continue;
        }
        for (int s = 0; rc == 0 && s < 2; s++) {
            double target[3] = {home[0], home[1], home[2]}, load_f[3];
            target[col] += s ? delta : -delta;
            memcpy(xs, X + (size_t)(c * N + c) * (size_t)n, (size_t)n * sizeof *xs);
            if (nm_clamped_rest(sim, pos, load, target, xs, load_f, &res, NULL) != NM_OK)
                rc = fail(1, "forcefield: the stiffness at the centre: %s", nm_sim_error(sim));
            for (int k = 0; k < 3; k++)
                f2[s][k] = 0.0 - load_f[k];
        }
        for (int k = 0; rc == 0 && k < 3; k++)
            K[k * 3 + col] = -(f2[1][k] - f2[0][k]) / (2 * delta);
    }
    if (rc == 0) {
        /* curl (the plane's normal component) and divergence inside the grid */
        double curl = 0.0, acurl = 0.0, div = 0.0, fmean = 0.0;
        int ninside = 0, nf = 0;
        for (int i = 0; i < N; i++)
            for (int j = 0; j < N; j++) {
                const double *f = F + (size_t)(i * N + j) * 3;
                if (done[i * N + j]) {
                    fmean += sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
                    nf++;
                }
                if (i == 0 || j == 0 || i == N - 1 || j == N - 1 || !done[(i - 1) * N + j]
                    || !done[(i + 1) * N + j] || !done[i * N + j - 1] || !done[i * N + j + 1])
                    continue;
                const double *fa0 = F + (size_t)((i - 1) * N + j) * 3, *fa1 = F + (size_t)((i + 1) * N + j) * 3;
                const double *fb0 = F + (size_t)(i * N + j - 1) * 3, *fb1 = F + (size_t)(i * N + j + 1) * 3;
                double daFa = (dot3(fa1, u) - dot3(fa0, u)) / (2 * h);
                double daFb = (dot3(fa1, v) - dot3(fa0, v)) / (2 * h);
                double dbFa = (dot3(fb1, u) - dot3(fb0, u)) / (2 * h);
                double dbFb = (dot3(fb1, v) - dot3(fb0, v)) / (2 * h);
                curl += daFb - dbFa;
                acurl += fabs(daFb - dbFa);
                div += daFa + dbFb;
                ninside++;
            }
        /* the full curl vector at the centre from K's antisymmetric part (dF/dp = -K) */
        double cv[3] = {-(K[2 * 3 + 1] - K[1 * 3 + 2]), -(K[0 * 3 + 2] - K[2 * 3 + 0]),
                        -(K[1 * 3 + 0] - K[0 * 3 + 1])};
        const double *fc = F + (size_t)(c * N + c) * 3;
        if (json) {
            printf("{\n  ");
            nm__json_provenance(stdout, m);
            printf(",\n  \"point\": \"%s\", \"steps\": %d, \"range\": %.17g, \"plane\": [",
                   point, N, range);
            json_numbers(u, 3, ", ");
            json_numbers(v, 3, "],\n");
            printf("  \"home\": ");
            json_numbers(home, 3, ", \"force_home\": ");
            json_numbers(fc, 3, ",\n  \"grid\": [");
            for (int i = 0; i < N; i++)
                for (int j = 0; j < N; j++) {
                    double row[5] = {(i - c) * h, (j - c) * h};
                    memcpy(row + 2, F + (size_t)(i * N + j) * 3, 3 * sizeof *row);
                    printf("%s\n    ", i + j ? "," : "");
                    json_numbers(row, 5, "");
                }
            double means[4] = {nf ? fmean / nf : NAN, ninside ? curl / ninside : NAN,
                               ninside ? acurl / ninside : NAN, ninside ? div / ninside : NAN};
            const char *keys[4] = {"mean_force", "curl", "mean_abs_curl", "divergence"};
            printf("\n  ],\n");
            for (int k = 0; k < 4; k++) {
                printf("  \"%s\": ", keys[k]);
                json_numbers(means + k, -1, ",\n");
            }
            printf("  \"K\": [");
            for (int k = 0; k < 3; k++)
                json_numbers(K + 3 * k, 3, k < 2 ? ", " : "],\n  \"curl_at_home\": ");
            json_numbers(cv, 3, "");
            printf(", \"failed\": %d, \"residual\": %.3g\n}\n", failed, worst);
        } else {
            printf("# force field of %s at point %s: held at each displacement a u + b v from where "
                   "it starts (u = (%g, %g, %g), v = (%g, %g, %g)), the force the model exerts on "
                   "what holds it\n", m->name, point, u[0], u[1], u[2], v[0], v[1], v[2]);
            printf("a,b,Fx,Fy,Fz\n");
            for (int i = 0; i < N; i++)
                for (int j = 0; j < N; j++) {
                    const double *f = F + (size_t)(i * N + j) * 3;
                    printf("%.10g,%.10g,%.10g,%.10g,%.10g\n", (i - c) * h, (j - c) * h, f[0], f[1], f[2]);
                }
            printf("# mean |F| %.6g N; curl about the plane's normal u x v %.6g N/m (mean |curl| %.6g N/m); "
                   "divergence in the plane %.6g N/m (means over the grid's inside)\n",
                   nf ? fmean / nf : NAN, ninside ? curl / ninside : NAN, ninside ? acurl / ninside : NAN,
                   ninside ? div / ninside : NAN);
            printf("# point stiffness K = -dF/dp at the start (N/m), rows Fx Fy Fz, columns x y z; "
                   "symmetric part, antisymmetric part:\n");
            for (int k = 0; k < 3; k++)
                printf("# K %.8g %.8g %.8g | sym %.8g %.8g %.8g | anti %.8g %.8g %.8g\n", K[k * 3],
                       K[k * 3 + 1], K[k * 3 + 2], (K[k * 3] + K[k]) / 2, (K[k * 3 + 1] + K[3 + k]) / 2,
                       (K[k * 3 + 2] + K[6 + k]) / 2, (K[k * 3] - K[k]) / 2,
                       (K[k * 3 + 1] - K[3 + k]) / 2, (K[k * 3 + 2] - K[6 + k]) / 2);
            printf("# curl at the start (%.6g, %.6g, %.6g) N/m; %d grid points without a rest\n",
                   cv[0], cv[1], cv[2], failed);
        }
        if (failed)
            rc = fail(1, "forcefield: %d of %d grid points found no rest (their forces are null)",
                      failed, N * N);
    }
    free(X);
    free(F);
    free(done);
    free(y);
    free(held);
    free(xs);
    return rc;
}

static int cmd_optimise(nm_sim *sim, const an_args *a)
{
    if (a->n_pos != 1)
        return fail(2, "optimise needs the name of an optimise block: optimise NAME");
    /* --maxeval, --starts, --seed, --threads: whole numbers (>= 1; the seed >= 0) */
    long v[4] = {0, 0, -1, 0};
    for (int k = 0; k < 4; k++) {
        const char *text = a->opt[AN_MAXEVAL + k];
        if (text == NULL)
            continue;
        char *end;
        int lo = AN_MAXEVAL + k == AN_SEED ? 0 : 1;
        v[k] = strtol(text, &end, 10);
        if (*end != '\0' || end == text || v[k] < lo || v[k] > 100000000)
            return fail(2, "%s: expected a whole number from %d to 100,000,000, got '%s'",
                        an_options[AN_MAXEVAL + k].name, lo, text);
    }
    nm_status st = nm_optimise_with(sim, a->pos[0], (int)v[0], (int)v[1], v[2], (int)v[3], stdout,
                                    stderr);
    if (st == NM_OK)
        return 0;
    return fail(st == NM_ERR_NAME || st == NM_ERR_USAGE ? 2 : 1, "%s", nm_sim_error(sim));
}

int nm__analysis_main(nm_sim *sim, int argc, char **argv)
{
    an_args a;
    memset(&a, 0, sizeof a);
    nm__cli_own own = {an_options, AN_N, a.opt, a.pos, 2, 0};
    int rc = nm__cli_configure(sim, argc, argv, &own);
    a.n_pos = own.n_pos;
    const char *cmd = argv[0];
    int takes = strcmp(cmd, "bode") == 0 ? 2 : (strcmp(cmd, "optimise") == 0 || strcmp(cmd, "optimize") == 0);
    if (rc == 0 && a.n_pos > takes)
        rc = fail(2, "%s: unexpected argument '%s'", cmd, a.pos[a.n_pos - 1]);
    if (rc == 0) {
        if (strcmp(cmd, "equilibrium") == 0)
            rc = cmd_equilibrium(sim, &a);
        else if (strcmp(cmd, "linearise") == 0 || strcmp(cmd, "linearize") == 0)
            rc = cmd_linearise(sim, &a);
        else if (strcmp(cmd, "eig") == 0)
            rc = cmd_eig(sim, &a);
        else if (strcmp(cmd, "bode") == 0)
            rc = cmd_bode(sim, &a);
        else if (strcmp(cmd, "stiffness") == 0)
            rc = cmd_stiffness(sim, &a);
        else if (strcmp(cmd, "optimise") == 0 || strcmp(cmd, "optimize") == 0)
            rc = cmd_optimise(sim, &a);
        else if (strcmp(cmd, "forcefield") == 0)
            rc = cmd_forcefield(sim, &a);
        else
            rc = fail(2, "unknown sub-command '%s' (equilibrium, linearise, eig, stiffness, bode, "
                      "optimise, forcefield; see --help)", cmd);
    }
    return rc;
}
