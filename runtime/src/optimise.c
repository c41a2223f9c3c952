/*
 * Optimisation of params with NLopt: an optimise block's objective (the MRE
 * of the Padé-linearised model at its equilibrium, or a functional of an
 * experiment's run, or a least-squares fit to recorded data) minimised over
 * the varied params within their bounds, from several independent random
 * starts. An evaluation that fails (no equilibrium, a solver failure) counts
 * as a large penalty and the search goes on.
 */
#define _POSIX_C_SOURCE 200809L /* fileno */

#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "nlopt_api.h"

#include "nm_internal.h"

/* The objective of a failed evaluation. */
#define NM_PENALTY 1e10

/* What the starts share, under lock: the progress and the log. */
typedef struct opt_shared {
    pthread_mutex_t lock;
    const nm_optimisation *o;
    FILE *log;
    long evals, budget, failures;
    double best, t0, last_report;
    int starts, done;
    int bar;                   /* the log is a terminal: a bar redrawn in place */
} opt_shared;

/* One thread's search: its own simulation and objective's accumulators. */
typedef struct opt_run {
    nm_sim *sim;
    const nm_optimisation *o;
    const nm_nlopt_api *nlopt;
    opt_shared *sh;
    long evals, failures;
    /* functional objectives: what the sink accumulates */
    double acc, t_prev, v_prev;
    long rows;
    double *fit_t, *fit_v;
    long fit_n, fit_cap;
} opt_run;

/* splitmix64: reproducible start points from the seed, independent of NLopt. */
static double uniform(uint64_t *s)
{
    uint64_t z = (*s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return (double)(z >> 11) * (1.0 / 9007199254740992.0);
}

/* ---------------------------------------------------------- the sink */

static nm_status acc_begin(void *ctx, int n, const char *const *names, const char *const *units)
{
    opt_run *r = ctx;
    (void)n, (void)names, (void)units;
    r->acc = r->o->objective == NM_OBJ_MAX ? -HUGE_VAL : 0.0;
    r->rows = 0;
    r->fit_n = 0;
    return NM_OK;
}

static nm_status acc_row(void *ctx, double t, const double *v)
{
    opt_run *r = ctx;
    double y = v[0];
    switch (r->o->objective) {
    case NM_OBJ_INTEGRAL:
        if (r->rows > 0)
            r->acc += 0.5 * (y + r->v_prev) * (t - r->t_prev);
        break;
    case NM_OBJ_MAX:
        if (y > r->acc)
            r->acc = y;
        break;
    case NM_OBJ_FINAL:
        r->acc = y;
        break;
    case NM_OBJ_FIT:
        if (r->fit_n == r->fit_cap) {
            long cap = r->fit_cap ? 2 * r->fit_cap : 1024;
            double *a = realloc(r->fit_t, (size_t)cap * sizeof *a);
            if (a == NULL)
                return NM_ERR_MEMORY;
            r->fit_t = a;
            double *b = realloc(r->fit_v, (size_t)cap * sizeof *b);
            if (b == NULL)
                return NM_ERR_MEMORY;
            r->fit_v = b;
            r->fit_cap = cap;
        }
        r->fit_t[r->fit_n] = t;
        r->fit_v[r->fit_n++] = y;
        break;
    default:
        break;
    }
    r->t_prev = t;
    r->v_prev = y;
    r->rows++;
    return isfinite(y) ? NM_OK : NM_ERR_SOLVER;
}

static nm_status acc_end(void *ctx)
{
    (void)ctx;
    return NM_OK;
}

/* Sum of squared differences of the run to the data, the run interpolated
 * linearly at the data's times (within the run). */
static double fit_error(const opt_run *r)
{
    const nm_optimisation *o = r->o;
    double sse = 0.0;
    long j = 0;
    for (int k = 0; k < o->n_data; k++) {
        double t = o->data_t[k];
        while (j + 1 < r->fit_n && r->fit_t[j + 1] < t)
            j++;
        if (r->fit_n == 0 || t < r->fit_t[0] || t > r->fit_t[r->fit_n - 1])
            return NM_PENALTY; /* the run does not cover the data */
        double y;
        if (j + 1 < r->fit_n && r->fit_t[j + 1] > r->fit_t[j]) {
            double w = (t - r->fit_t[j]) / (r->fit_t[j + 1] - r->fit_t[j]);
            y = r->fit_v[j] + w * (r->fit_v[j + 1] - r->fit_v[j]);
        } else {
            y = r->fit_v[j];
        }
        sse += (y - o->data_v[k]) * (y - o->data_v[k]);
    }
    return sse;
}

/* ---------------------------------------------------------- objectives */

static double mre_at(opt_run *r)
{
    nm_sim *sim = r->sim;
    nm_linear *lin = NULL;
    if (nm_linearise(sim, NULL, 0, NULL, 0, &lin) != NM_OK)
        return NAN;
    int n = lin->n;
    double *re = malloc(((size_t)n + 1) * sizeof *re), *im = malloc(((size_t)n + 1) * sizeof *im);
    double mre = NAN;
    if (re && im && nm_eigen(lin, re, im, NULL) == NM_OK) {
        mre = -HUGE_VAL;
        for (int k = 0; k < n; k++)
            if (re[k] > mre)
                mre = re[k];
    }
    free(re);
    free(im);
    nm_linear_free(lin);
    return mre;
}

nm_status nm_sim_mre(nm_sim *sim, int pade_order, double *mre)
{
    nm_delay_mode mode = sim->delay_mode;
    int order = sim->pade_order;
    sim->error[0] = '\0'; /* what this call's steps leave is its reason */
    nm_status st = pade_order > 0   ? nm_sim_set_delays(sim, NM_DELAY_PADE, pade_order)
                   : pade_order < 0 ? nm__fail(sim, NM_ERR_USAGE, "the Padé order must be 0 (as "
                                               "the delays are set) to %d, got %d", NM_PADE_MAX,
                                               pade_order)
                                    : NM_OK;
    /* With exact delays the linear model holds them as inputs: its
     * eigenvalues would be those of the loop opened at every delay. */
    if (st == NM_OK && sim->model->n_delay > 0 && sim->delay_mode != NM_DELAY_PADE)
        st = nm__fail(sim, NM_ERR_USAGE, "the model has delays; its MRE needs them in Padé form: "
                      "a Padé order of 1 to %d", NM_PADE_MAX);
    opt_run r = {.sim = sim};
    *mre = st == NM_OK ? mre_at(&r) : NAN;
    nm_sim_set_delays(sim, mode, order);
    if (st == NM_OK && !isfinite(*mre))
        st = sim->error[0] ? NM_ERR_SOLVER : nm__fail(sim, NM_ERR_SOLVER, "the eigenvalues failed");
    return st;
}

/* Set the varied params to x. */
static nm_status set_varied(opt_run *r, const double *x)
{
    for (int j = 0; j < r->o->n_vary; j++) {
        nm_status st = nm_sim_set(r->sim, r->sim->model->params[r->o->vary[j]].name, x[j]);
        if (st != NM_OK)
            return st;
    }
    return NM_OK;
}

static double objective_at(opt_run *r, const double *x)
{
    nm_sim *sim = r->sim;
    const nm_optimisation *o = r->o;
    if (set_varied(r, x) != NM_OK)
        return NAN;
    if (o->objective == NM_OBJ_MRE)
        return mre_at(r);
    nm_sink sink = {r, acc_begin, acc_row, acc_end};
    if (nm_sim_run(sim, &sink) != NM_OK)
        return NAN;
    return o->objective == NM_OBJ_FIT ? fit_error(r) : r->acc;
}

/* Progress on the log, every 2 s (on a terminal, a bar redrawn every 0.2
 * s) or when forced; the caller holds the lock. The fraction done is that
 * of the starts or of the evaluation budget, whichever is further (a local
 * search often stops well inside its budget); the rate and the time left
 * follow from it. */
static void report(opt_shared *sh, int force)
{
    double now = nm__seconds();
    if (sh->log == NULL || (!force && now - sh->last_report < (sh->bar ? 0.2 : 2.0)))
        return;
    sh->last_report = now;
    double dt = now - sh->t0, rate = dt > 0 ? (double)sh->evals / dt : 0.0;
    double frac = fmax((double)sh->done / sh->starts,
                       sh->budget > 0 ? fmin(1.0, (double)sh->evals / (double)sh->budget) : 0.0);
    double left = frac > 0 ? dt * (1.0 - frac) / frac : NAN;
    if (sh->bar) {
        char bar[31];
        int filled = (int)(30 * frac);
        for (int i = 0; i < 30; i++)
            bar[i] = i < filled ? '#' : '.';
        bar[30] = '\0';
        fprintf(sh->log, "\r\033[Koptimise %s [%s] %3.0f %%, %d/%d starts, %ld evaluations, "
                "%.0f/s, best %.6g, %.0f s, %.0f s left", sh->o->name, bar, 100 * frac, sh->done,
                sh->starts, sh->evals, rate, sh->best, dt, left);
    } else {
        fprintf(sh->log, "optimise %s: %d/%d starts done, %ld evaluations of a budget of %ld, "
                "best %.10g, %.1f s, %.0f evaluations/s, about %.0f s left\n", sh->o->name, sh->done,
                sh->starts, sh->evals, sh->budget, sh->best, dt, rate, left);
    }
    fflush(sh->log);
}

/* The search's last word on the log: its time (not in the JSON, which is
 * the same from run to run). */
static void finish_report(opt_shared *sh)
{
    if (sh->log == NULL)
        return;
    fprintf(sh->log, "%soptimise %s: %d starts, %ld evaluations in %.1f s\n", sh->bar ? "\r\033[K" : "",
            sh->o->name, sh->starts, sh->evals, nm__seconds() - sh->t0);
    fflush(sh->log);
}

static double nlopt_objective(unsigned n, const double *x, double *grad, void *data)
{
    opt_run *r = data;
    opt_shared *sh = r->sh;
    (void)n, (void)grad;
    double f = objective_at(r, x);
    r->evals++;
    pthread_mutex_lock(&sh->lock);
    sh->evals++;
    if (!isfinite(f)) {
        if (sh->log != NULL && sh->failures < 5)
            fprintf(sh->log, "optimise %s: evaluation %ld failed (%s); counted as %g\n",
                    r->o->name, sh->evals, nm_sim_error(r->sim)[0] ? nm_sim_error(r->sim) : "not finite",
                    NM_PENALTY);
        sh->failures++;
        r->failures++;
        f = NM_PENALTY;
    }
    if (f < sh->best)
        sh->best = f;
    report(sh, 0);
    pthread_mutex_unlock(&sh->lock);
    return f;
}

/* The constrained quantity at the current params: the MRE, or a signal at
 * the equilibrium. */
static double constrained_at(opt_run *r)
{
    const nm_optimisation *o = r->o;
    if (o->constraint_signal < 0)
        return mre_at(r);
    const nm_model *m = r->sim->model;
    double *x = malloc(((size_t)m->n_state + 1) * sizeof *x);
    double *y = malloc(((size_t)m->n_signal + 1) * sizeof *y), residual, v = NAN;
    if (x && y && nm_equilibrium(r->sim, x, &residual) == NM_OK
        && nm_rest_signals(r->sim, x, NULL, y) == NM_OK)
        v = y[o->constraint_signal];
    free(x);
    free(y);
    return v;
}

/* NLopt's form: feasible where <= 0. */
static double nlopt_constraint(unsigned n, const double *x, double *grad, void *data)
{
    opt_run *r = data;
    (void)n, (void)grad;
    if (set_varied(r, x) != NM_OK)
        return NM_PENALTY;
    double v = constrained_at(r);
    return isfinite(v) ? r->o->constraint_sign * (v - r->o->constraint) : NM_PENALTY;
}

/* ------------------------------------------------------------ driver */

static nm_status run_phase(opt_run *r, nlopt_algorithm alg, int maxeval, double *x, double *f,
                           nlopt_result *res)
{
    const nm_optimisation *o = r->o;
    const nm_nlopt_api *N = r->nlopt;
    nlopt_opt opt = N->create(alg, (unsigned)o->n_vary);
    if (opt == NULL)
        return nm__fail(r->sim, NM_ERR_MEMORY, "nlopt_create failed");
    N->set_lower_bounds(opt, o->lo);
    N->set_upper_bounds(opt, o->hi);
    N->set_min_objective(opt, nlopt_objective, r);
    N->set_maxeval(opt, maxeval);
    N->set_xtol_rel(opt, 1e-12);
    if (o->maxtime > 0)
        N->set_maxtime(opt, o->maxtime);
    nm_status st = NM_OK;
    if (o->has_constraint
        && N->add_inequality_constraint(opt, nlopt_constraint, r, 1e-9) != NLOPT_SUCCESS)
        st = nm__fail(r->sim, NM_ERR_USAGE, "optimise %s: NLopt's %s does not take constraints; "
                      "use an algorithm that does, such as LN_COBYLA or GN_ISRES", o->name,
                      N->algorithm_name(alg));
    if (st == NM_OK) {
        *res = N->optimize(opt, x, f);
        if (*res < 0 && *res != NLOPT_ROUNDOFF_LIMITED && *res != NLOPT_FORCED_STOP)
            st = nm__fail(r->sim, NM_ERR_SOLVER, "optimise %s: NLopt stopped with %s", o->name,
                          N->result_to_string(*res));
    }
    N->destroy(opt);
    return st;
}

/* Whether param i is one the search does not vary but was given (--set,
 * --params): a result names it too, so that its params reproduce its
 * objective when read back (a local polish after a global search). */
static int given_not_varied(const nm_sim *sim, const nm_optimisation *o, int i)
{
    if (!sim->user_given[i])
        return 0;
    for (int j = 0; j < o->n_vary; j++)
        if (o->vary[j] == i)
            return 0;
    return 1;
}

/* The point x: the varied params, then the given ones, SI. */
static void json_params(FILE *out, const nm_sim *sim, const nm_optimisation *o, const double *x)
{
    const nm_model *m = sim->model;
    fprintf(out, "{");
    for (int j = 0; j < o->n_vary; j++)
        fprintf(out, "%s\"%s\": %.17g", j ? ", " : "", m->params[o->vary[j]].name, x[j]);
    for (int i = 0; i < m->n_param; i++)
        if (given_not_varied(sim, o, i))
            fprintf(out, ", \"%s\": %.17g", m->params[i].name, sim->p[i]);
    fprintf(out, "}");
}

/* One param's value in the unit it is declared in. */
static void json_declared(FILE *out, const nm_param_info *info, double value, const char *sep)
{
    double scale;
    const char *unit = nm__param_shown(info, &scale);
    fprintf(out, "%s\"%s\": {\"value\": %.17g, \"unit\": \"%s\"}", sep, info->name, value / scale,
            unit);
}

/* The point x in the units the params are declared in, for people:
 * "params" stays SI, as --params reads it back. */
static void json_params_declared(FILE *out, const nm_sim *sim, const nm_optimisation *o,
                                 const double *x)
{
    const nm_model *m = sim->model;
    fprintf(out, "{");
    for (int j = 0; j < o->n_vary; j++)
        json_declared(out, &m->params[o->vary[j]], x[j], j ? ", " : "");
    for (int i = 0; i < m->n_param; i++)
        if (given_not_varied(sim, o, i))
            json_declared(out, &m->params[i], sim->p[i], ", ");
    fprintf(out, "}");
}

/* An optimise block as a search runs it: the declared block with the
 * caller's overrides, its algorithm, and the delay mode to restore. */
typedef struct opt_plan {
    nm_optimisation block;
    const nm_nlopt_api *nlopt; /* libnlopt, loaded by the first plan */
    nlopt_algorithm alg;
    int global;
    int given_start0;          /* start 0 is the params given (a local search), not drawn */
    int n_starts;
    nm_delay_mode mode;        /* the simulation's, put back by unplan */
    int order;
} opt_plan;

/* Find block name, apply the overrides, and set sim up for its evaluations
 * (experiment, recorded signal, Padé delays for an MRE). */
static nm_status plan(nm_sim *sim, const char *name, int maxeval, int starts, long seed, opt_plan *p)
{
    const nm_model *m = sim->model;
    const nm_optimisation *found = NULL;
    for (int i = 0; name != NULL && i < m->n_optimisation; i++)
        if (strcmp(m->optimisations[i].name, name) == 0)
            found = &m->optimisations[i];
    if (found == NULL) {
        if (m->n_optimisation == 0)
            return nm__fail(sim, NM_ERR_NAME, "unknown optimisation '%s': the model has none",
                            name ? name : "");
        return nm__fail(sim, NM_ERR_NAME, "unknown optimisation '%s' (the model has '%s'%s)",
                        name ? name : "", m->optimisations[0].name, m->n_optimisation > 1 ? ", ..." : "");
    }
    char err[256];
    const nm_nlopt_api *N = nm__nlopt_open(err, sizeof err);
    if (N == NULL)
        return nm__fail(sim, NM_ERR_IO, "%s", err);
    *p = (opt_plan){.block = *found, .nlopt = N, .mode = sim->delay_mode, .order = sim->pade_order};
    nm_optimisation *o = &p->block;
    if (maxeval > 0)
        o->maxeval = maxeval;
    if (starts > 0)
        o->starts = starts;
    if (seed >= 0)
        o->seed = (unsigned)seed;
    p->n_starts = o->starts > 0 ? o->starts : 1;
    p->global = strcmp(o->algorithm, "global") == 0;
    int local = strcmp(o->algorithm, "local") == 0;
    p->alg = p->global ? NLOPT_GN_CRS2_LM : local ? NLOPT_LN_SBPLX : N->algorithm_from_string(o->algorithm);
    if ((int)p->alg < 0)
        return nm__fail(sim, NM_ERR_USAGE, "optimise %s: NLopt has no algorithm '%s'", o->name,
                        o->algorithm);
    p->given_start0 = local || o->algorithm[0] == 'L'; /* LN_..., LD_...: a local algorithm */
    if (o->objective != NM_OBJ_MRE && o->experiment >= 0) {
        nm_status st = nm_sim_select(sim, m->experiments[o->experiment].name);
        if (st == NM_OK)
            st = nm_sim_record(sim, m->signals[o->signal].name);
        if (st != NM_OK)
            return st;
    }
    if (o->objective == NM_OBJ_MRE || (o->has_constraint && o->constraint_signal < 0))
        nm_sim_set_delays(sim, NM_DELAY_PADE, o->pade_order);
    return NM_OK;
}

static void unplan(nm_sim *sim, const opt_plan *p)
{
    nm_sim_set_delays(sim, p->mode, p->order);
}

/* Start k's first point into x: the params given (start 0 of a local
 * search), else drawn from the seed and k alone. */
static void start_point(const nm_sim *sim, const opt_plan *p, int k, double *x)
{
    const nm_optimisation *o = &p->block;
    if (k == 0 && p->given_start0) {
        for (int j = 0; j < o->n_vary; j++)
            x[j] = fmin(fmax(nm_sim_param(sim, sim->model->params[o->vary[j]].name), o->lo[j]), o->hi[j]);
        return;
    }
    uint64_t rng = (uint64_t)o->seed * 0x100000001B3ull + (uint64_t)k;
    for (int j = 0; j < o->n_vary; j++)
        x[j] = o->lo[j] + uniform(&rng) * (o->hi[j] - o->lo[j]);
}

/* Start k of the search on run's simulation: x in (its first point), out
 * (the best found); its counts into *res. */
static nm_status one_start(opt_run *run, const opt_plan *p, int k, double *x, nm_opt_result *res)
{
    const nm_optimisation *o = &p->block;
    double f = HUGE_VAL;
    p->nlopt->srand((unsigned long)o->seed + (unsigned long)k); /* NLopt's generator is per thread */
    nlopt_result r = NLOPT_SUCCESS;
    long evals0 = run->evals, failures0 = run->failures;
    nm_status st = run_phase(run, p->alg, o->maxeval, x, &f, &r);
    /* Local polishes: CRS2 finds the basin, Sbplx the floor. Sbplx is
     * restarted while it improves (a restart renews its step sizes, which
     * have shrunk in a narrow valley), within maxeval more. */
    for (int budget = o->maxeval; st == NM_OK && p->global && budget > 0;) {
        long before = run->evals;
        double f_before = f;
        st = run_phase(run, NLOPT_LN_SBPLX, budget, x, &f, &r);
        budget -= (int)(run->evals - before);
        if (!(f < f_before - 1e-9 * fabs(f_before)))
            break;
    }
    *res = (nm_opt_result){.objective = f, .evaluations = run->evals - evals0,
                           .failures = run->failures - failures0, .result = (int)r};
    return st;
}

/* Every start's results, by start; threads take starts k = first, first +
 * step, ..., so each start's search is the same whichever thread runs it. */
typedef struct opt_starts {
    const opt_plan *p;
    opt_shared *sh;
    double *x;                 /* n_starts x n_vary points */
    nm_opt_result *res;
} opt_starts;

typedef struct opt_worker {
    opt_starts *all;
    opt_run run;
    int first, step;
    nm_status st;
} opt_worker;

static void *run_starts(void *arg)
{
    opt_worker *w = arg;
    opt_starts *all = w->all;
    int n = all->p->block.n_vary;
    for (int k = w->first; w->st == NM_OK && k < all->p->n_starts; k += w->step) {
        double *x = all->x + (size_t)k * (size_t)n;
        start_point(w->run.sim, all->p, k, x);
        w->st = one_start(&w->run, all->p, k, x, &all->res[k]);
        pthread_mutex_lock(&all->sh->lock);
        all->sh->done++;
        report(all->sh, 1);
        pthread_mutex_unlock(&all->sh->lock);
    }
    return NULL;
}

/* Run every start on `threads` threads: one on sim itself, or each on its
 * own copy of it. The first failure (by thread) is left on sim. */
static nm_status run_all(nm_sim *sim, opt_starts *all, int threads)
{
    opt_worker *w = calloc((size_t)threads, sizeof *w);
    pthread_t *tid = calloc((size_t)threads, sizeof *tid);
    int started = 0;
    nm_status st = (w && tid) ? NM_OK : nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    for (int i = 0; st == NM_OK && i < threads; i++) {
        w[i] = (opt_worker){.all = all, .first = i, .step = threads};
        w[i].run = (opt_run){.sim = threads == 1 ? sim : nm__sim_clone(sim), .o = &all->p->block,
                             .nlopt = all->p->nlopt,
                             .sh = all->sh};
        if (w[i].run.sim == NULL)
            st = nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    }
    if (st == NM_OK && threads == 1) {
        run_starts(&w[0]);
        started = 1;
    } else if (st == NM_OK) {
        for (; started < threads; started++)
            if (pthread_create(&tid[started], NULL, run_starts, &w[started]) != 0) {
                st = nm__fail(sim, NM_ERR_MEMORY, "cannot start a thread for the search");
                break;
            }
        for (int i = 0; i < started; i++)
            pthread_join(tid[i], NULL);
    }
    for (int i = 0; st == NM_OK && i < started; i++)
        if (w[i].st != NM_OK)
            st = w[i].run.sim == sim ? w[i].st : nm__fail(sim, w[i].st, "%s", nm_sim_error(w[i].run.sim));
    if (st == NM_OK && threads > 1) /* why evaluations failed, if all did */
        nm__format(sim->error, sizeof sim->error, "%s", nm_sim_error(w[0].run.sim));
    for (int i = 0; w != NULL && i < threads; i++) {
        free(w[i].run.fit_t);
        free(w[i].run.fit_v);
        if (w[i].run.sim != sim)
            nm_sim_destroy(w[i].run.sim);
    }
    free(w);
    free(tid);
    return st;
}

/* The result as JSON, from every start's: the same whoever ran the starts.
 * The simulation is left at the best params. */
static nm_status write_report(nm_sim *sim, const opt_plan *p, const double *xs,
                              const nm_opt_result *res, FILE *out, FILE *log)
{
    const nm_model *m = sim->model;
    const nm_optimisation *o = &p->block;
    int K = p->n_starts, n = o->n_vary, best_k = -1;
    double best = HUGE_VAL;
    long evals = 0, failures = 0;
    fprintf(out, "{\n  ");
    nm__json_provenance(out, m);
    fprintf(out, ",\n  \"model\": \"%s\",\n  \"optimisation\": \"%s\",\n  \"algorithm\": \"%s\",\n",
            m->name, o->name, p->global ? "GN_CRS2_LM + LN_SBPLX" : p->nlopt->algorithm_name(p->alg));
    fprintf(out, "  \"starts\": [");
    for (int k = 0; k < K; k++) {
        fprintf(out, "%s\n    {\"start\": %d, \"objective\": %.17g, \"evaluations\": %ld, "
                "\"result\": \"%s\", \"params\": ", k ? "," : "", k + 1, res[k].objective,
                res[k].evaluations, p->nlopt->result_to_string((nlopt_result)res[k].result));
        json_params(out, sim, o, xs + (size_t)k * (size_t)n);
        fprintf(out, "}");
        evals += res[k].evaluations;
        failures += res[k].failures;
        if (res[k].objective < best) {
            best = res[k].objective;
            best_k = k;
        }
    }
    fprintf(out, "\n  ]");
    double constraint_value = NAN;
    nm_status st = NM_OK;
    if (best_k >= 0) {
        const double *best_x = xs + (size_t)best_k * (size_t)n;
        opt_run r = {.sim = sim, .o = o, .nlopt = p->nlopt};
        set_varied(&r, best_x); /* leave the simulation at the best params */
        if (o->has_constraint)
            constraint_value = constrained_at(&r);
        static const char *const kinds[] = {"mre", "integral", "max", "final", "fit"};
        fprintf(out, ",\n  \"objective\": \"%s\",\n  \"best\": %.17g,\n  \"result\": \"%s\",\n"
                "  \"evaluations\": %ld,\n  \"failed_evaluations\": %ld,\n  \"params\": ",
                kinds[o->objective], best, p->nlopt->result_to_string((nlopt_result)res[best_k].result),
                evals, failures);
        json_params(out, sim, o, best_x);
        fprintf(out, ",\n  \"params_declared\": ");
        json_params_declared(out, sim, o, best_x);
        /* an objective or constraint at the equilibrium: where that rest lies */
        double *x_rest = malloc(((size_t)m->n_state + 1) * sizeof *x_rest);
        nm_rest at;
        if ((o->objective == NM_OBJ_MRE || o->has_constraint) && x_rest != NULL
            && nm_equilibrium_rest(sim, x_rest, &at) == NM_OK) {
            fprintf(out, ",\n  \"rest\": ");
            nm__rest_json(out, m, &at);
            if (log != NULL)
                nm__rest_warn(log, m, &at, "the analysis is");
        }
        free(x_rest);
    }
    fprintf(out, "\n}\n");
    fflush(out);
    /* met within NLopt's tolerance: a constrained optimum lies on the bound */
    if (o->has_constraint
        && !(o->constraint_sign * (constraint_value - o->constraint) <= 1e-8 * fmax(1.0, fabs(o->constraint)))) {
        const char *what = o->constraint_signal < 0 ? "mre" : m->signals[o->constraint_signal].name;
        st = nm__fail(sim, NM_ERR_SOLVER, "optimise %s: the constraint %s %s %g cannot be met: "
                      "the best point found has %s %.6g", o->name, what,
                      o->constraint_sign > 0 ? "<" : ">", o->constraint, what, constraint_value);
    }
    if (st == NM_OK && best >= NM_PENALTY)
        st = nm__fail(sim, NM_ERR_SOLVER, "optimise %s: every evaluation failed (%s)", o->name,
                      nm_sim_error(sim));
    return st;
}

nm_status nm_optimise(nm_sim *sim, const char *name, FILE *out, FILE *log)
{
    return nm_optimise_with(sim, name, 0, 0, -1, 0, out, log);
}

nm_status nm_optimise_with(nm_sim *sim, const char *name, int maxeval, int starts, long seed,
                           int threads, FILE *out, FILE *log)
{
    opt_plan p;
    nm_status st = plan(sim, name, maxeval, starts, seed, &p);
    if (st != NM_OK)
        return st;
    const nm_optimisation *o = &p.block;
    int K = p.n_starts, n = o->n_vary;
    /* maxeval per start, and maxeval more for a global start's local
     * polishes (one_start); NLopt may overrun a phase's by a few. */
    long budget = (long)K * o->maxeval * (p.global ? 2 : 1);
    opt_shared sh = {.o = o, .log = log, .best = HUGE_VAL, .t0 = nm__seconds(), .starts = K,
                     .budget = budget, .bar = log != NULL && isatty(fileno(log))};
    pthread_mutex_init(&sh.lock, NULL);
    opt_starts all = {.p = &p, .sh = &sh};
    all.x = calloc((size_t)K * (size_t)n + 1, sizeof *all.x);
    all.res = calloc((size_t)K, sizeof *all.res);
    st = (all.x && all.res) ? NM_OK : nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    if (threads <= 0) {
        long cpus = sysconf(_SC_NPROCESSORS_ONLN);
        threads = cpus > 0 ? (int)cpus : 1;
    }
    if (threads > K)
        threads = K;
    if (st == NM_OK)
        st = run_all(sim, &all, threads);
    if (st == NM_OK) {
        finish_report(&sh);
        st = write_report(sim, &p, all.x, all.res, out, log);
    } else {
        fprintf(out, "{\n  ");
        nm__json_provenance(out, sim->model);
        fprintf(out, ",\n  \"model\": \"%s\",\n  \"optimisation\": \"%s\"\n}\n", sim->model->name, o->name);
        fflush(out);
    }
    free(all.x);
    free(all.res);
    pthread_mutex_destroy(&sh.lock);
    unplan(sim, &p);
    return st;
}

int nm_optimise_size(nm_sim *sim, const char *name, int maxeval, int starts, long seed, int *n_vary)
{
    opt_plan p;
    if (plan(sim, name, maxeval, starts, seed, &p) != NM_OK)
        return -1;
    unplan(sim, &p);
    if (n_vary != NULL)
        *n_vary = p.block.n_vary;
    return p.n_starts;
}

nm_status nm_optimise_start(nm_sim *sim, const char *name, int maxeval, int starts, long seed, int k,
                            double *x, nm_opt_result *res)
{
    opt_plan p;
    nm_status st = plan(sim, name, maxeval, starts, seed, &p);
    if (st != NM_OK)
        return st;
    if (k < 0 || k >= p.n_starts) {
        unplan(sim, &p);
        return nm__fail(sim, NM_ERR_USAGE, "optimise %s: no start %d (it has %d)", p.block.name, k,
                        p.n_starts);
    }
    opt_shared sh = {.o = &p.block, .best = HUGE_VAL, .t0 = nm__seconds(), .starts = p.n_starts};
    pthread_mutex_init(&sh.lock, NULL);
    opt_run run = {.sim = sim, .o = &p.block, .nlopt = p.nlopt, .sh = &sh};
    start_point(sim, &p, k, x);
    st = one_start(&run, &p, k, x, res);
    free(run.fit_t);
    free(run.fit_v);
    pthread_mutex_destroy(&sh.lock);
    unplan(sim, &p);
    return st;
}

nm_status nm_optimise_report(nm_sim *sim, const char *name, int maxeval, int starts, long seed,
                             const double *x, const nm_opt_result *res, FILE *out, FILE *log)
{
    opt_plan p;
    nm_status st = plan(sim, name, maxeval, starts, seed, &p);
    if (st == NM_OK)
        st = write_report(sim, &p, x, res, out, log);
    unplan(sim, &p);
    return st;
}
