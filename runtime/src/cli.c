/*
 * nm_main: the generated simulator's command line. Every flag is parsed
 * before anything is applied, so an experiment's `set` list comes first and
 * the user's --set values win whatever the order of the flags. stdout carries
 * data only (CSV, --list, --help); a failure is one line `error: ...` on
 * stderr, exit 2 for a bad flag or value, 1 for a failed run, 128 + N when
 * signal N (SIGINT, SIGTERM) stopped it.
 */
#define _POSIX_C_SOURCE 200809L /* sigaction */
#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>

#include "nm_internal.h"

typedef struct nm_cli {
    int list, help, stats, version;
    const char *experiment, *variant, *out, *record;
    const char *t_end, *sample, *rtol, *atol, *delays, *start, *params, *linsol,
               *jacobian, *max_step, *method;
    int n_set;
    const char **set;          /* argc entries, the --set values in order */
    nm__live_flags live;       /* --lcm, --channel, --lcm-rate, --realtime, --lcm-log */
} nm_cli;

/* The common flags: of runs and of every sub-command (which add their own,
 * nm__cli_own). */
static const nm__cli_option options[] = {
    {"--list", NM__OPT_FLAG},       {"--help", NM__OPT_FLAG},      {"--experiment", NM__OPT_VALUE},
    {"--variant", NM__OPT_VALUE},   {"--set", NM__OPT_VALUE},      {"--t-end", NM__OPT_VALUE},
    {"--sample", NM__OPT_VALUE},    {"--rtol", NM__OPT_VALUE},     {"--atol", NM__OPT_VALUE},
    {"--out", NM__OPT_VALUE},       {"--record", NM__OPT_VALUE},   {"--delays", NM__OPT_VALUE},
    {"--start", NM__OPT_VALUE},     {"--params", NM__OPT_VALUE},   {"--lcm", NM__OPT_VALUE},
    {"--channel", NM__OPT_VALUE},   {"--lcm-rate", NM__OPT_VALUE}, {"--realtime", NM__OPT_OPTIONAL},
    {"--lcm-log", NM__OPT_VALUE},   {"--linsol", NM__OPT_VALUE},   {"--stats", NM__OPT_FLAG},
    {"--jacobian", NM__OPT_VALUE},  {"--max-step", NM__OPT_VALUE},
    {"--method", NM__OPT_VALUE},    {"--version", NM__OPT_FLAG},
};

int nm__cli_error(int code, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fputs("error: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    return code;
}

/* The signal that asked the run to stop (0: none). A handler can only talk
 * through a global; only nm_main's run path installs it, so the library
 * never takes an embedding program's signals. */
static volatile sig_atomic_t stop_signal;

static void on_stop_signal(int sig)
{
    stop_signal = sig;
}

static const int stop_signals[2] = {SIGINT, SIGTERM};

/* SIGINT and SIGTERM stop the run at its next step, which closes the output
 * with the rows computed (a second one kills as usual: SA_RESETHAND); the
 * previous actions go to old. A signal the caller ignores (a background job
 * of a script, nohup) stays ignored. */
static void catch_stop_signals(struct sigaction old[2])
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_stop_signal;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESETHAND | SA_RESTART; /* writes carry on */
    stop_signal = 0;
    for (int k = 0; k < 2; k++) {
        sigaction(stop_signals[k], NULL, &old[k]);
        if (old[k].sa_handler != SIG_IGN)
            sigaction(stop_signals[k], &sa, NULL);
    }
}

static void restore_signals(const struct sigaction old[2])
{
    for (int k = 0; k < 2; k++)
        sigaction(stop_signals[k], &old[k], NULL);
}

/* A bad flag or value: exit status 2. */
#define usage_error(...) nm__cli_error(2, __VA_ARGS__)

/* Exit status for a status: 2 for what the user typed, 1 for a failed run. */
static int exit_code(nm_status st)
{
    switch (st) {
    case NM_OK: return 0;
    case NM_ERR_USAGE:
    case NM_ERR_NAME:
    case NM_ERR_BOUNDS:
    case NM_ERR_UNIT: return 2;
    default: return 1;
    }
}

static void store(nm_cli *cli, const char *name, const char *value)
{
    if (strcmp(name, "--list") == 0) cli->list = 1;
    else if (strcmp(name, "--stats") == 0) cli->stats = 1;
    else if (strcmp(name, "--help") == 0) cli->help = 1;
    else if (strcmp(name, "--version") == 0) cli->version = 1;
    else if (strcmp(name, "--experiment") == 0) cli->experiment = value;
    else if (strcmp(name, "--variant") == 0) cli->variant = value;
    else if (strcmp(name, "--set") == 0) cli->set[cli->n_set++] = value;
    else if (strcmp(name, "--t-end") == 0) cli->t_end = value;
    else if (strcmp(name, "--sample") == 0) cli->sample = value;
    else if (strcmp(name, "--rtol") == 0) cli->rtol = value;
    else if (strcmp(name, "--atol") == 0) cli->atol = value;
    else if (strcmp(name, "--out") == 0) cli->out = value;
    else if (strcmp(name, "--record") == 0) cli->record = value;
    else if (strcmp(name, "--delays") == 0) cli->delays = value;
    else if (strcmp(name, "--linsol") == 0) cli->linsol = value;
    else if (strcmp(name, "--jacobian") == 0) cli->jacobian = value;
    else if (strcmp(name, "--max-step") == 0) cli->max_step = value;
    else if (strcmp(name, "--method") == 0) cli->method = value;
    else if (strcmp(name, "--start") == 0) cli->start = value;
    else if (strcmp(name, "--params") == 0) cli->params = value;
    else if (strcmp(name, "--lcm") == 0) cli->live.lcm = value;
    else if (strcmp(name, "--channel") == 0) cli->live.channel = value;
    else if (strcmp(name, "--lcm-rate") == 0) cli->live.rate = value;
    else if (strcmp(name, "--realtime") == 0) cli->live.realtime_on = 1, cli->live.realtime = value;
    else if (strcmp(name, "--lcm-log") == 0) cli->live.log = value;
}

/* The index of the option spelt arg[0..len) in table[0..n), -1 if none. */
static int find_option(const nm__cli_option *table, int n, const char *arg, size_t len)
{
    for (int k = 0; k < n; k++)
        if (strlen(table[k].name) == len && strncmp(table[k].name, arg, len) == 0)
            return k;
    return -1;
}

/* The common flags into cli and, with own, a sub-command's own options and
 * arguments into own, left to right. Returns 0, or the exit code after
 * printing the error. */
static int parse_args(int argc, char **argv, nm_cli *cli, nm__cli_own *own)
{
    for (int i = 1; i < argc; i++) {
        const char *arg = argv[i];
        if (strcmp(arg, "-h") == 0) {
            cli->help = 1;
            return 0;
        }
        if (own != NULL && arg[0] != '-') { /* bode IN OUT, optimise NAME */
            if (own->n_pos >= own->max_pos)
                return usage_error("unexpected argument '%s' (see --help)", arg);
            own->pos[own->n_pos++] = arg;
            continue;
        }
        if (strncmp(arg, "--", 2) != 0 || arg[2] == '\0')
            return usage_error("unexpected argument '%s' (see --help)", arg);
        const char *eq = strchr(arg, '=');
        size_t len = eq ? (size_t)(eq - arg) : strlen(arg);
        const nm__cli_option *table = options;
        int found = find_option(options, (int)(sizeof options / sizeof options[0]), arg, len);
        if (found < 0 && own != NULL && (found = find_option(own->options, own->n, arg, len)) >= 0)
            table = own->options;
        if (found < 0 && len == 11 && strncmp(arg, "--scheduler", len) == 0)
            return usage_error("--scheduler: a simulator runs optimise's starts on this machine's "
                               "threads; `nmc optimise MODEL NAME --scheduler URL` spreads them over "
                               "a Dask cluster (docs/cluster.md)");
        if (found < 0) {
            fprintf(stderr, "error: unknown option '%.*s' (see --help)\n", (int)len, arg);
            return 2;
        }
        const char *name = table[found].name, *value = eq ? eq + 1 : NULL;
        if (table[found].kind == NM__OPT_FLAG && value != NULL)
            return usage_error("option '%s' takes no value", name);
        if (table[found].kind == NM__OPT_VALUE && value == NULL) {
            /* the sub-commands' own options have always said it without the hint */
            if (i + 1 >= argc)
                return usage_error("option '%s' needs a value%s", name,
                                   table == options ? " (see --help)" : "");
            value = argv[++i];
        }
        if (table[found].kind == NM__OPT_OPTIONAL && value == NULL && i + 1 < argc
            && strncmp(argv[i + 1], "--", 2) != 0)
            value = argv[++i];
        if (table != options) {
            own->values[found] = value;
            continue;
        }
        store(cli, name, value);
        if (cli->help)
            return 0;
    }
    return 0;
}

static void print_help(const nm_model *m)
{
    printf("usage: %s [options]\n\n", m->name);
    printf("Simulate %s%s%s%s and write the recorded signals as CSV (SI units).\n\n",
           m->name, m->title && m->title[0] ? " (" : "", m->title ? m->title : "",
           m->title && m->title[0] ? ")" : "");
    fputs("options:\n"
          "  --list              print params, inputs, outputs, signals and experiments\n"
          "  --experiment NAME   run experiment NAME (default: the first one)\n"
          "  --variant NAME      run variant NAME (with --experiment: a variant of it)\n"
          "  --set NAME=VALUE    set a param, in SI or with a unit: --set tau=40ms\n"
          "                      (repeatable; applied after the experiment's settings)\n"
          "  --t-end T           simulate from 0 to T (default: the experiment's duration,\n"
          "                      else 1 s)\n"
          "  --sample DT         record every DT (default: the experiment's sample, else\n"
          "                      T/1000)\n"
          "  --rtol R            relative tolerance of the solver (default 1e-6)\n"
          "  --atol A            absolute tolerance of the solver, SI (default 1e-9)\n"
          "  --record a,b,...    record these signals (default: the experiment's list,\n"
          "                      else the declared outputs, else every state)\n"
          "  --out FILE          write the CSV to FILE ('-': standard output, the default);\n"
          "                      FILE.npy: NumPy binary, one named field per signal (SI;\n"
          "                      beyond ~300 signals np.load needs max_header_size=)\n"
          "  --delays MODE       exact (default: stored history; a step longer than a\n"
          "                      delay extrapolates it within the tolerances) or pade:N\n"
          "                      (each delay an N-state Padé filter, N = 1..8)\n"
          "  --max-step DT       the solver's longest step (default: none)\n"
          "  --method M          the time stepper: bdf (CVODE, orders 1-5), dirk (ARKODE\n"
          "                      ESDIRK, order 4: restarts cheaply at breakpoints, e.g. a\n"
          "                      noise held 1 ms), erk (ARKODE explicit Runge-Kutta,\n"
          "                      Dormand-Prince 5(4): no Jacobian or linear algebra, for\n"
          "                      non-stiff models only; --linsol and --jacobian do not\n"
          "                      apply) or auto (the default: when the breakpoints come\n"
          "                      closer than 10 ms on average erk, or dirk if the model\n"
          "                      is stiff at that spacing, else bdf)\n"
          "  --stats             after the run, what the solver did, on stderr (steps,\n"
          "                      right-hand sides, Jacobians, failures, restarts, time)\n"
          "  --linsol KIND       the solver's linear algebra: dense, klu (sparse, the\n"
          "                      Jacobian by coloured differences) or auto (the default:\n"
          "                      klu from 32 states, with exact delays)\n"
          "  --jacobian KIND     auto (the default: the compiler's derivatives where the\n"
          "                      model has them, with exact delays) or differences\n"
          "                      (finite differences, coloured with klu)\n"
          "  --params FILE       set the params of FILE's \"params\" object (the JSON that\n"
          "                      the optimise sub-command writes); --set still wins\n"
          "  --start MODE        equilibrium: start at rest (delays' histories filled with\n"
          "                      it), or initial (the model's initial values, the default)\n"
          "  --lcm URL           stream the recorded signals over LCM (e.g.\n"
          "                      udpm://239.255.76.67:7667?ttl=0, memq://; '' for LCM's\n"
          "                      default); CSV then only with --out. Schema, live inputs\n"
          "                      and events on CHANNEL.schema, .control, .event\n"
          "  --channel NAME      the frame channel (default nm.MODEL)\n"
          "  --lcm-rate HZ       frames per simulated second (default: one per sample);\n"
          "                      1/HZ and --sample must be whole multiples of one another\n"
          "  --realtime [F]      pace simulation time to the wall clock, F simulated\n"
          "                      seconds per second (default 1); overruns are reported\n"
          "  --lcm-log FILE      write an lcm-logger event log, stamped in simulation time\n"
          "  --version           the nm version that generated this simulator, its\n"
          "                      runtime's, and the model's hash\n"
          "  --help              show this help\n"
          "\n"
          "\n"
          "sub-commands (before the options above, which they accept too):\n"
          "  equilibrium [--format csv|json]\n"
          "                                the steady state, inputs held at their t = 0 values\n"
          "                                (SI and in each signal's declared unit)\n"
          "  linearise [--inputs a,b] [--outputs y,z] [--format json|csv]\n"
          "                                A, B, C, D at the equilibrium\n"
          "  eig                           eigenvalues, damping, frequency, MRE\n"
          "  stiffness --position q --torque tau [--delta D]\n"
          "                                low-frequency stiffness d tau / d q: linear, and by\n"
          "                                moving q by D and settling the model\n"
          "  bode IN OUT [--f 0.1:100:200] frequency response in Hz (delays exact)\n"
          "  optimise NAME [--maxeval N --starts K --seed S --threads J]\n"
          "                                run the model's optimise block NAME (NLopt), JSON out;\n"
          "                                its starts on J threads (default: one per CPU)\n"
          "  forcefield --point P [--range 10mm --steps 5 --plane xy --format csv|json]\n"
          "                                point P held over a grid of displacements: the rest,\n"
          "                                the force on what holds it, curl, divergence and the\n"
          "                                point stiffness\n"
          "  An analysis at a rest found only by a settling run, or far from the initial\n"
          "  state (some state moved by over 1.5 times its size, the larger of its initial\n"
          "  value and its scale), says so in one line on stderr and in its JSON (\"rest\");\n"
          "  so does a run with --start equilibrium.\n"
          "\n"
          "Times take units (--sample 0.5ms); a bare number is SI (seconds). Options are\n"
          "written --flag value or --flag=value. Exit status: 0 on success, 1 when the\n"
          "run failed (the rows computed so far are written), 2 for a bad option or value,\n"
          "128 + N when signal N stopped it (SIGINT: 130, SIGTERM: 143; the rows so far\n"
          "are written too).\n",
          stdout);
}

/* ----------------------------------------------------------------- --list */

typedef struct list_ctx {
    const nm_model *m;
    const nm_sim *sim;
    const int *idx;            /* row -> index into params/signals/experiments */
    const double *idx_value;   /* row -> a number to show (delay times) */
} list_ctx;

typedef void (*cell_fn)(const list_ctx *c, int row, int col, char *buf, size_t len);

/* Display width: UTF-8 continuation bytes take no column ("µ" is one). */
static int display_width(const char *s)
{
    int w = 0;
    for (; *s; s++)
        w += ((unsigned char)*s & 0xC0) != 0x80;
    return w;
}

static void print_table(const char *title, const char *const *head, int ncol, int nrow,
                        cell_fn cell, const list_ctx *c)
{
    char buf[512];
    int width[8] = {0};
    printf("\n%s", title);
    if (nrow == 0) {
        printf(": none\n");
        return;
    }
    printf(" (%d)\n", nrow);
    for (int j = 0; j < ncol; j++)
        width[j] = display_width(head[j]);
    for (int r = 0; r < nrow; r++)
        for (int j = 0; j < ncol; j++) {
            cell(c, r, j, buf, sizeof buf);
            int w = display_width(buf);
            if (w > width[j])
                width[j] = w;
        }
    char line[2048];
    for (int r = -1; r < nrow; r++) {
        size_t used = 0;
        nm__format(line, sizeof line, "  ");
        for (int j = 0; j < ncol; j++) {
            if (r < 0)
                nm__format(buf, sizeof buf, "%s", head[j]);
            else
                cell(c, r, j, buf, sizeof buf);
            used = strlen(line);
            int pad = j == ncol - 1 ? 0 : width[j] - display_width(buf) + 2;
            nm__format(line + used, sizeof line - used, "%s%*s", buf, pad, "");
        }
        used = strlen(line);
        while (used > 0 && line[used - 1] == ' ') /* an empty last column */
            line[--used] = '\0';
        puts(line);
    }
}

static const char *dash(const char *s)
{
    return s && s[0] ? s : "-";
}

/* A row's name: an array's (count > 0) with the range of its index,
 * pool[0..119].x; else the name. */
static void row_name(char *buf, size_t len, const char *element, int split, int count)
{
    if (count <= 0) {
        nm__format(buf, len, "%s", element);
        return;
    }
    const char *close = strchr(element + split, ']');
    nm__format(buf, len, "%.*s[0..%d]%s", split, element, count - 1, close ? close + 1 : "");
}

/* Whether a declared unit (of SI value scale) is the SI unit si itself:
 * then --list's SI column is "-". */
static int is_si(const char *unit, double scale, const char *si)
{
    return scale == 1.0 && strcmp(unit, si ? si : "") == 0;
}

/* Param i's value in units of scale (SI: 1); an array's: the range of its elements'. */
static void param_value(const nm_sim *sim, int i, double scale, char *buf, size_t len)
{
    const nm_param_info *p = &sim->model->params[i];
    double lo = sim->p[i], hi = lo;
    for (int k = 1; k < p->count; k++) {
        lo = fmin(lo, sim->p[i + k * p->stride]);
        hi = fmax(hi, sim->p[i + k * p->stride]);
    }
    if (lo != hi)
        nm__format(buf, len, "%.6g..%.6g", lo / scale, hi / scale);
    else
        nm__format(buf, len, "%.6g", lo / scale);
}

/* The --list row of a param: value, unit and bounds in its declared unit,
 * then the value in SI when that differs. */
static void param_cell(const list_ctx *c, int row, int col, char *buf, size_t len)
{
    int i = c->idx[row];
    const nm_param_info *p = &c->m->params[i];
    double scale;
    const char *unit = nm__param_shown(p, &scale);
    switch (col) {
    case 0: row_name(buf, len, p->name, p->split, p->count); break;
    case 1: param_value(c->sim, i, scale, buf, len); break;
    case 2: nm__format(buf, len, "%s", dash(unit)); break;
    case 3:
        if (isinf(p->lo) && isinf(p->hi))
            nm__format(buf, len, "-");
        else
            nm__format(buf, len, "[%g, %g]", p->lo / scale, p->hi / scale);
        break;
    case 4: /* SI, where the declared unit is not */
        if (is_si(unit, scale, p->unit)) {
            nm__format(buf, len, "-");
            break;
        }
        param_value(c->sim, i, 1.0, buf, len);
        nm__format(buf + strlen(buf), len - strlen(buf), " %s", dash(p->unit));
        break;
    case 5: nm__format(buf, len, "%s", dash(p->where)); break;
    default: nm__format(buf, len, "%s", p->doc ? p->doc : ""); break;
    }
}

static const char *kind_name(nm_signal_kind kind)
{
    switch (kind) {
    case NM_SIGNAL_STATE: return "state";
    case NM_SIGNAL_INPUT: return "input";
    case NM_SIGNAL_LET: return "let";
    case NM_SIGNAL_OUTPUT: return "output";
    }
    return "?";
}

/* A signal's row: its declared unit, and the SI one when that differs. */
static void signal_cell(const list_ctx *c, int row, int col, char *buf, size_t len)
{
    const nm_signal_info *s = &c->m->signals[c->idx[row]];
    double scale;
    const char *unit = nm__signal_shown(s, &scale);
    switch (col) {
    case 0: row_name(buf, len, s->name, s->split, s->count); break;
    case 1: nm__format(buf, len, "%s", kind_name(s->kind)); break;
    case 2: nm__format(buf, len, "%s", dash(unit)); break;
    case 3:
        nm__format(buf, len, "%s", is_si(unit, scale, s->unit) ? "-" : dash(s->unit));
        break;
    default: nm__format(buf, len, "%s", dash(s->where)); break;
    }
}

/* The same rows without the kind column (inputs, outputs). */
static void signal_cell_nokind(const list_ctx *c, int row, int col, char *buf, size_t len)
{
    signal_cell(c, row, col == 0 ? 0 : col + 1, buf, len);
}

static void experiment_cell(const list_ctx *c, int row, int col, char *buf, size_t len)
{
    const nm_experiment *e = &c->m->experiments[row];
    switch (col) {
    case 0: nm__format(buf, len, "%s%s", e->name, row == c->sim->experiment ? " *" : ""); break;
    case 1: nm__format(buf, len, "%s", e->base ? "variant" : "experiment"); break;
    case 2: nm__format(buf, len, "%s", e->base ? e->base : "-"); break;
    case 3: nm__format(buf, len, "%g s", e->duration); break;
    default: nm__format(buf, len, "%g s", e->sample); break;
    }
}

static void delay_cell(const list_ctx *c, int row, int col, char *buf, size_t len)
{
    int i = c->idx[row];
    const nm_delay_info *d = &c->m->delays[i];
    switch (col) {
    case 0:
        if (d->count > 0)
            nm__format(buf, len, "%s [%d, one per instance]", d->text, d->count);
        else
            nm__format(buf, len, "%s", d->text);
        break;
    case 1: nm__format(buf, len, "%.6g s", c->idx_value[i]); break;
    case 2: nm__format(buf, len, "%s", d->has_history ? "declared" : "x(0)"); break;
    default: nm__format(buf, len, "%s", dash(d->where)); break;
    }
}

/* --version: "nm 0.8.0 (runtime 0.8.0), model decay, sha256:...". */
static void print_version(const nm_model *m)
{
    printf("nm %s (runtime %s), model %s, %s\n", m->nm_version ? m->nm_version : "?",
           nm_runtime_version(), m->name, m->hash ? m->hash : "");
}

static int print_list(const nm_model *m, const nm_sim *sim)
{
    int most = m->n_signal > m->n_param ? m->n_signal : m->n_param;
    most = most > m->n_delay ? most : m->n_delay;
    int *idx = malloc((most > 0 ? (size_t)most : 1) * sizeof *idx);
    if (idx == NULL) {
        fputs("error: out of memory\n", stderr);
        return 1;
    }
    list_ctx c = {m, sim, NULL, NULL};
    printf("model %s%s%s\n", m->name, m->title && m->title[0] ? ": " : "", m->title ? m->title : "");
    if (m->source && m->source[0])
        printf("source %s\n", m->source);
    print_version(m);

    /* Values in the units the model declares them in; SI beside them where
     * that differs (CSV and .npy are SI). */
    static const char *const param_head[] = {"name", "value", "unit", "bounds", "SI", "where",
                                             "doc"};
    int n = 0; /* an array is one row (its element 0) */
    for (int i = 0; i < m->n_param; i++)
        if (m->params[i].element == 0)
            idx[n++] = i;
    c.idx = idx;
    print_table("params", param_head, 7, n, param_cell, &c);

    static const char *const io_head[] = {"name", "unit", "SI", "where"};
    n = 0;
    for (int i = 0; i < m->n_signal; i++)
        if (m->signals[i].kind == NM_SIGNAL_INPUT)
            idx[n++] = i;
    c.idx = idx;
    print_table("inputs", io_head, 4, n, signal_cell_nokind, &c);
    n = 0;
    for (int i = 0; i < m->n_output; i++)
        if (m->signals[m->outputs[i]].element == 0)
            idx[n++] = m->outputs[i];
    print_table("outputs", io_head, 4, n, signal_cell_nokind, &c);

    static const char *const sig_head[] = {"name", "kind", "unit", "SI", "where"};
    n = 0;
    for (int i = 0; i < m->n_signal; i++)
        if (m->signals[i].element == 0)
            idx[n++] = i;
    print_table("signals", sig_head, 5, n, signal_cell, &c);

    static const char *const exp_head[] = {"name", "kind", "of", "duration", "sample"};
    print_table("experiments", exp_head, 5, m->n_experiment, experiment_cell, &c);
    if (m->n_experiment > 0)
        printf("  (* the one these flags run)\n");

    if (m->n_delay > 0) {
        double *T = malloc((size_t)m->n_delay * sizeof *T);
        if (T != NULL) {
            m->delay_times(sim->p, T);
            c.idx_value = T;
            static const char *const delay_head[] = {"delay", "T", "history", "where"};
            /* a delay of an array has no element field: one row per array */
            int n_rows = 0;
            for (int i = 0; i < m->n_delay; i += m->delays[i].count > 0 ? m->delays[i].count : 1)
                idx[n_rows++] = i;
            print_table("delays", delay_head, 4, n_rows, delay_cell, &c);
            free(T);
        }
    }
    free(idx);
    return ferror(stdout) ? 1 : 0;
}

/* ------------------------------------------------------ applying the flags */

static const char *experiment_proper(const void *items, int i)
{
    const nm_experiment *e = &((const nm_experiment *)items)[i];
    return e->base == NULL ? e->name : NULL;
}

static const char *variant_only(const void *items, int i)
{
    const nm_experiment *e = &((const nm_experiment *)items)[i];
    return e->base != NULL ? e->name : NULL;
}

static int find_experiment(const nm_model *m, const char *name)
{
    for (int i = 0; i < m->n_experiment; i++)
        if (strcmp(m->experiments[i].name, name) == 0)
            return i;
    return -1;
}

/* Resolve --experiment / --variant to the entry to run; -1 + message on error. */
static int choose_experiment(const nm_model *m, const nm_cli *cli, char *err, size_t len)
{
    int e = -1, v = -1;
    if (cli->experiment != NULL) {
        e = find_experiment(m, cli->experiment);
        if (e < 0) {
            if (m->n_experiment == 0) {
                nm__format(err, len, "unknown experiment '%s': the model has none",
                           cli->experiment);
                return -1;
            }
            nm__format(err, len, "unknown experiment '%s'", cli->experiment);
            nm__did_you_mean(err, len, cli->experiment, m->experiments, m->n_experiment,
                             experiment_proper);
            return -1;
        }
        if (m->experiments[e].base != NULL) {
            nm__format(err, len, "--experiment: '%s' is a variant of '%s'; use --variant %s",
                       cli->experiment, m->experiments[e].base, cli->experiment);
            return -1;
        }
    }
    if (cli->variant == NULL)
        return e;
    v = find_experiment(m, cli->variant);
    if (v < 0) {
        nm__format(err, len, "unknown variant '%s'", cli->variant);
        if (m->n_experiment > 0)
            nm__did_you_mean(err, len, cli->variant, m->experiments, m->n_experiment, variant_only);
        else
            nm__format(err + strlen(err), len - strlen(err), ": the model has none");
        return -1;
    }
    const nm_experiment *ve = &m->experiments[v];
    if (ve->base == NULL) {
        nm__format(err, len, "--variant: '%s' is an experiment, not a variant; use --experiment %s",
                   cli->variant, cli->variant);
        return -1;
    }
    if (e >= 0 && strcmp(ve->base, m->experiments[e].name) != 0) {
        nm__format(err, len, "--variant: '%s' is a variant of '%s', not of '%s'", cli->variant,
                   ve->base, cli->experiment);
        return -1;
    }
    return v;
}

/* A time for --t-end / --sample: a bare number in s, or with a unit of time. */
static nm_status parse_time(const nm_model *m, const char *flag, const char *text, double *t,
                            char *err, size_t len)
{
    static const double time_dim[NM_NDIM] = {0, 0, 1, 0, 0, 0, 0};
    double dim[NM_NDIM];
    int has_unit;
    char why[512];
    nm_status st = nm__parse_quantity(m, text, t, dim, &has_unit, why, sizeof why);
    if (st != NM_OK) {
        nm__format(err, len, "%s: %s", flag, why);
        return st;
    }
    if (has_unit && !nm__same_dim(dim, time_dim)) {
        nm__dim_mismatch(m, why, sizeof why, text, dim, flag, "s", time_dim);
        nm__format(err, len, "%s: %s", flag, why);
        return NM_ERR_UNIT;
    }
    return NM_OK;
}

static nm_status parse_positive(const char *flag, const char *text, double *x, char *err, size_t len)
{
    char *end;
    errno = 0;
    *x = strtod(text, &end);
    while (*end == ' ')
        end++;
    if (end == text || *end != '\0' || !isfinite(*x) || !(*x > 0.0)) {
        nm__format(err, len, "%s: expected a positive number, got '%s'", flag, text);
        return NM_ERR_USAGE;
    }
    return NM_OK;
}

/* Apply everything but the run; 0, or the exit code after printing the error. */
static int configure(nm_sim *sim, const nm_model *m, const nm_cli *cli)
{
    char err[NM_ERRLEN];
    nm_status st;
    int e = choose_experiment(m, cli, err, sizeof err);
    if (e < 0 && (cli->experiment || cli->variant))
        return usage_error("%s", err);
    if (e >= 0 && (st = nm_sim_select(sim, m->experiments[e].name)))
        return usage_error("%s", nm_sim_error(sim));

    double t;
    if (cli->t_end) {
        if ((st = parse_time(m, "--t-end", cli->t_end, &t, err, sizeof err)))
            return usage_error("%s", err);
        if ((st = nm_sim_set_t_end(sim, t)))
            return usage_error("--t-end: %s", nm_sim_error(sim));
    }
    if (cli->sample) {
        if ((st = parse_time(m, "--sample", cli->sample, &t, err, sizeof err)))
            return usage_error("%s", err);
        if ((st = nm_sim_set_sample(sim, t)))
            return usage_error("--sample: %s", nm_sim_error(sim));
    }
    if (cli->rtol || cli->atol) {
        double rtol = sim->rtol, atol = sim->atol;
        if (cli->rtol && (st = parse_positive("--rtol", cli->rtol, &rtol, err, sizeof err)))
            return usage_error("%s", err);
        if (cli->atol && (st = parse_positive("--atol", cli->atol, &atol, err, sizeof err)))
            return usage_error("%s", err);
        if ((st = nm_sim_set_tolerances(sim, rtol, atol)))
            return usage_error("%s", nm_sim_error(sim));
    }
    if (cli->method) {
        if (strcmp(cli->method, "auto") == 0)
            nm_sim_set_method(sim, NM_METHOD_AUTO);
        else if (strcmp(cli->method, "bdf") == 0)
            nm_sim_set_method(sim, NM_METHOD_BDF);
        else if (strcmp(cli->method, "dirk") == 0)
            nm_sim_set_method(sim, NM_METHOD_DIRK);
        else if (strcmp(cli->method, "erk") == 0)
            nm_sim_set_method(sim, NM_METHOD_ERK);
        else
            return usage_error("--method: expected auto, bdf, dirk or erk, got '%s'", cli->method);
    }
    if (cli->max_step) {
        if ((st = parse_time(m, "--max-step", cli->max_step, &t, err, sizeof err)))
            return usage_error("%s", err);
        if ((st = nm_sim_set_max_step(sim, t)))
            return usage_error("--max-step: %s", nm_sim_error(sim));
    }
    if (cli->start) {
        if (strcmp(cli->start, "equilibrium") != 0 && strcmp(cli->start, "initial") != 0)
            return usage_error("--start: expected equilibrium or initial, got '%s'", cli->start);
        nm_sim_start_at_rest(sim, strcmp(cli->start, "equilibrium") == 0);
    }
    if (cli->delays) {
        char *end = NULL;
        if (strcmp(cli->delays, "exact") == 0)
            st = nm_sim_set_delays(sim, NM_DELAY_EXACT, 0);
        else if (strncmp(cli->delays, "pade:", 5) == 0) {
            long n = strtol(cli->delays + 5, &end, 10);
            if (end == cli->delays + 5 || *end != '\0')
                return usage_error("--delays: expected exact or pade:N, got '%s'", cli->delays);
            st = nm_sim_set_delays(sim, NM_DELAY_PADE, n < 0 || n > 99 ? 0 : (int)n);
        } else
            return usage_error("--delays: expected exact or pade:N, got '%s'", cli->delays);
        if (st)
            return usage_error("--delays: %s", nm_sim_error(sim));
    }
    if (cli->linsol) {
        static const char *const kinds[] = {"auto", "dense", "klu"};
        int k = 0;
        while (k < 3 && strcmp(cli->linsol, kinds[k]) != 0)
            k++;
        if (k == 3)
            return usage_error("--linsol: expected auto, dense or klu, got '%s'", cli->linsol);
        nm_sim_set_linsol(sim, (nm_linsol)k);
    }
    if (cli->jacobian) {
        if (strcmp(cli->jacobian, "auto") == 0)
            nm_sim_set_jacobian(sim, NM_JACOBIAN_AUTO);
        else if (strcmp(cli->jacobian, "differences") == 0)
            nm_sim_set_jacobian(sim, NM_JACOBIAN_DIFFERENCES);
        else
            return usage_error("--jacobian: expected auto or differences, got '%s'", cli->jacobian);
    }
    if (cli->record && (st = nm_sim_record(sim, cli->record))) {
        if (st == NM_ERR_NAME) /* "unknown signal 'x'" says it all */
            return usage_error("%s", nm_sim_error(sim));
        return usage_error("--record: %s", nm_sim_error(sim));
    }
    if (cli->params && (st = nm_sim_load_params(sim, cli->params)))
        return usage_error("--params: %s", nm_sim_error(sim));
    for (int k = 0; k < cli->n_set; k++) {
        const char *a = cli->set[k], *eq = strchr(a, '=');
        st = nm_sim_set_text(sim, a);
        if (st == NM_OK)
            continue;
        /* An unknown name or a value out of bounds says what it is about; a
         * value that does not parse or has the wrong unit gets the param. */
        if (st == NM_ERR_NAME || st == NM_ERR_BOUNDS || st == NM_ERR_MEMORY)
            return usage_error("%s", nm_sim_error(sim));
        if (eq == NULL)
            return usage_error("--set: %s", nm_sim_error(sim));
        const char *s = a, *e_ = eq;
        while (s < e_ && (*s == ' ' || *s == '\t'))
            s++;
        while (e_ > s && (e_[-1] == ' ' || e_[-1] == '\t'))
            e_--;
        return usage_error("--set %.*s: %s", (int)(e_ - s), s, nm_sim_error(sim));
    }
    return 0;
}

int nm__cli_configure(nm_sim *sim, int argc, char **argv, nm__cli_own *own)
{
    nm_cli cli;
    memset(&cli, 0, sizeof cli);
    cli.set = malloc((argc > 0 ? (size_t)argc : 1) * sizeof *cli.set);
    if (cli.set == NULL) {
        fputs("error: out of memory\n", stderr);
        return 1;
    }
    int rc = parse_args(argc, argv, &cli, own);
    if (rc == 0 && (cli.help || cli.version))
        rc = usage_error("%s goes before the sub-command (see %s %s)",
                         cli.help ? "--help" : "--version", argv[0], cli.help ? "--help" : "--version");
    if (rc == 0 && (cli.list || cli.out || cli.record))
        rc = usage_error("--list, --out and --record apply to runs, not to sub-commands");
    if (rc == 0)
        rc = configure(sim, sim->model, &cli);
    if (rc == 0 && nm__check_params(sim) != NM_OK)
        rc = usage_error("%s", nm_sim_error(sim));
    free(cli.set);
    return rc;
}

/* --stats: one line, as CVODE's users read its counters. */
static void print_stats(FILE *f, const nm_stats *s)
{
    char linsol[64];
    if (s->method == NM_METHOD_ERK)
        nm__format(linsol, sizeof linsol, "no linear solver");
    else if (s->sparse)
        nm__format(linsol, sizeof linsol, "KLU, the Jacobian in %d colours", s->colours);
    else
        nm__format(linsol, sizeof linsol, "dense LU");
    fprintf(f, "stats: %ld steps, %ld right-hand sides + %ld for %ld Jacobians (%s), %ld "
            "error-test failures, %ld convergence failures, %ld linear-solver setups, %ld "
            "restarts; %s: %.3g s of the run's %.3g s (%s; %ld steps taken back for their "
            "delayed values)\n", s->steps, s->rhs, s->jac_rhs, s->jac,
            s->method == NM_METHOD_ERK ? "none"
            : s->analytic              ? "derived"
                                       : "by differences",
            s->err_fails, s->conv_fails, s->setups,
            s->restarts, linsol, s->t_linear, s->t_run,
            s->method == NM_METHOD_ERK    ? "ARKODE ERK"
            : s->method == NM_METHOD_DIRK ? "ARKODE ESDIRK"
                                          : "CVODE BDF",
            s->taken_back);
}

int nm_main(int argc, char **argv, const nm_model *model)
{
    if (model == NULL) {
        fputs("error: no model\n", stderr);
        return 1;
    }
    nm_cli cli;
    memset(&cli, 0, sizeof cli);
    cli.set = malloc((argc > 0 ? (size_t)argc : 1) * sizeof *cli.set);
    nm_sim *sim = nm_sim_create(model);
    int rc;
    if (model->abi != NM_ABI_VERSION) {
        fprintf(stderr, "error: this model was generated for nm ABI %d, the runtime is %d: "
                "rebuild it with this nmc\n", model->abi, NM_ABI_VERSION);
        rc = 1;
        goto done;
    }
    if (cli.set == NULL || sim == NULL) {
        fputs("error: out of memory\n", stderr);
        rc = 1;
        goto done;
    }
    model = sim->model; /* with one row per element of each array */
    if (argc > 1 && argv[1][0] != '-') { /* a sub-command: equilibrium, eig, ... */
        rc = nm__analysis_main(sim, argc - 1, argv + 1);
        goto done;
    }
    if ((rc = parse_args(argc, argv, &cli, NULL)))
        goto done;
    if (cli.help || cli.version) {
        if (cli.help)
            print_help(model);
        else
            print_version(model);
        rc = 0;
        goto done;
    }
    if ((rc = configure(sim, model, &cli)))
        goto done;
    if (cli.list) {
        rc = print_list(model, sim);
        goto done;
    }
    nm_status st = nm__check_run(sim); /* before --out is truncated */
    if (st != NM_OK) {
        rc = nm__cli_error(exit_code(st), "%s", nm_sim_error(sim));
        goto done;
    }

    /* Bad live flags, or --out in the log's file, must not truncate --out. */
    if (nm__live_wanted(&cli.live) && (rc = nm__live_check(sim, &cli.live, cli.out)))
        goto done;
    FILE *out = stdout;
    if (cli.out != NULL && strcmp(cli.out, "-") != 0) {
        out = fopen(cli.out, "w");
        if (out == NULL) {
            rc = usage_error("--out: cannot open '%s' for writing: %s", cli.out, strerror(errno));
            goto done;
        }
    }
    size_t out_len = cli.out != NULL ? strlen(cli.out) : 0;
    int npy = out_len > 4 && strcmp(cli.out + out_len - 4, ".npy") == 0;
    /* .npy's header has no room for more than the fields (NumPy reads no
     * other keys): only the CSV names its provenance. */
    nm_sink sink = npy ? nm_npy_sink(out) : nm_csv_sink_model(out, model);
    struct sigaction old_actions[2];
    catch_stop_signals(old_actions);
    sim->stop = &stop_signal;
    if (nm__live_wanted(&cli.live)) { /* LCM, pacing: lcm_cli.c */
        if ((rc = nm__live_run(sim, &cli.live, &sink, cli.out != NULL, &st))) {
            restore_signals(old_actions);
            if (out != stdout)
                fclose(out);
            goto done;
        }
    } else {
        st = nm_sim_run(sim, &sink);
    }
    restore_signals(old_actions);
    sim->stop = NULL;
    if (out != stdout && fclose(out) != 0 && st == NM_OK) {
        fprintf(stderr, "error: could not write '%s': %s\n", cli.out, strerror(errno));
        rc = 1;
        goto done;
    }
    if (sim->start_equilibrium)
        nm__rest_warn(stderr, model, &sim->start_rest, "the run starts");
    if (cli.stats)
        print_stats(stderr, &sim->stats);
    if (st != NM_OK)
        fprintf(stderr, "error: %s\n", nm_sim_error(sim));
    rc = stop_signal != 0 ? 128 + (int)stop_signal : exit_code(st);
done:
    nm_sim_destroy(sim);
    free(cli.set);
    return rc;
}
