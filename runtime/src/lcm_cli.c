/*
 * The simulator's live flags (--lcm, --channel, --lcm-rate, --realtime,
 * --lcm-log): from the parsed text to an nm_lcm_sink around the CSV sink,
 * one run through nm_sim_run_live, and the real-time summary on stderr.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "nm_internal.h"

int nm__live_wanted(const nm__live_flags *f)
{
    return f->lcm != NULL || f->log != NULL || f->realtime_on || f->rate != NULL
           || f->channel != NULL;
}

static int positive(const char *flag, const char *text, double *x)
{
    char *end;
    *x = strtod(text, &end);
    while (*end == ' ')
        end++;
    if (end == text || *end != '\0' || !isfinite(*x) || !(*x > 0.0)) {
        fprintf(stderr, "error: %s: expected a positive number, got '%s'\n", flag, text);
        return 0;
    }
    return 1;
}

/* k with a = k * b (within 1e-6), else 0. */
static long whole_ratio(double a, double b)
{
    double r = a / b;
    long k = lround(r);
    return k >= 1 && fabs(r - (double)k) <= 1e-6 * r ? k : 0;
}

int nm__live_run(nm_sim *sim, const nm__live_flags *f, nm_sink *csv, int csv_wanted,
                 nm_status *st)
{
    const nm_model *m = sim->model;
    double realtime = 0.0, rate = 0.0;
    int ok = 1;
    if (f->realtime_on)
        ok = f->realtime == NULL ? (realtime = 1.0, 1) : positive("--realtime", f->realtime, &realtime);
    if (ok && f->rate != NULL)
        ok = positive("--lcm-rate", f->rate, &rate);
    if (ok && f->channel != NULL && f->channel[0] == '\0') {
        fputs("error: --channel: expected a channel name, got ''\n", stderr);
        ok = 0;
    }
    if (ok && (f->rate != NULL || f->channel != NULL) && f->lcm == NULL && f->log == NULL) {
        fprintf(stderr, "error: %s needs --lcm URL or --lcm-log FILE\n",
                f->rate != NULL ? "--lcm-rate" : "--channel");
        ok = 0;
    }

    /* The run's grid: the finer of --sample and 1/--lcm-rate; the other is
     * every k-th row of it. */
    double sample = nm__sample(sim);
    long every = 1, also_every = 1;
    if (ok && rate > 0.0) {
        double dt = 1.0 / rate;
        if (dt < sample * (1.0 - 1e-9)) {
            also_every = whole_ratio(sample, dt);
            if (also_every > 0)
                ok = nm_sim_set_sample(sim, dt) == NM_OK;
        } else {
            every = whole_ratio(dt, sample);
        }
        if (!ok || every == 0 || also_every == 0) {
            fprintf(stderr,
                    "error: --lcm-rate %s: 1/%g Hz = %g s and the sample interval %g s must be "
                    "whole multiples of one another\n",
                    f->rate, rate, dt, sample);
            ok = 0;
        }
    }
    if (!csv_wanted && f->lcm == NULL && f->log == NULL)
        csv_wanted = 1; /* only --realtime: paced CSV */

    nm_lcm_sink *ls = NULL;
    if (ok) {
        nm_lcm_sink_options opt;
        memset(&opt, 0, sizeof opt);
        opt.url = f->lcm;
        opt.channel = f->channel;
        opt.sample = nm__sample(sim);
        opt.every = (int)every;
        opt.realtime = realtime;
        opt.log_path = f->log;
        opt.experiment = sim->experiment >= 0 ? m->experiments[sim->experiment].name : "";
        opt.t_end = nm__t_end(sim);
        opt.sim = sim;
        opt.also = csv_wanted ? csv : NULL;
        opt.also_every = (int)also_every;
        char err[NM_ERRLEN];
        if (nm_lcm_sink_create(m, &opt, &ls, err, sizeof err) != NM_OK) {
            fprintf(stderr, "error: %s\n", err);
            ok = 0;
        }
    }
    if (!ok || !csv_wanted)
        csv->end(csv->ctx); /* unused: its end frees it */
    if (!ok)
        return 2;
    nm_sink rows = nm_lcm_sink_rows(ls);
    nm_live live = nm_lcm_sink_live(ls);
    *st = nm_sim_run_live(sim, &rows, &live);
    char summary[1024];
    nm_lcm_sink_summary(ls, summary, sizeof summary);
    fprintf(stderr, "%s\n", summary);
    nm_lcm_sink_destroy(ls);
    return 0;
}
