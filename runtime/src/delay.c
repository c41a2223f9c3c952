/*
 * Pure time delays: the delay line of one run.
 *
 * Exact mode keeps, for every accepted CVODE step, the step's interpolating
 * polynomial (its derivatives k = 0..q at the step's end, as CVodeGetDky
 * gives them, read from the Nordsieck array: cvode_nordsieck.c; scaled by
 * 1/k!) in a ring buffer that holds only the longest delay's window, and of the
 * polynomial only its q + 1 coefficients of the states some delay reads
 * (each state's together):
 * after each restart BDF takes ~100 steps of order 1-2 within that window,
 * which a fixed six coefficients of every state made 184 MB for 1,000 He
 * reflex muscles. A delayed value
 * x(t - T) is that polynomial evaluated at t - T, with the delayed quantity
 * recomputed from the interpolated past state, so the history is exactly as
 * accurate as CVODE's own dense output. A step longer than the shortest
 * delay reads t - T inside itself from the last step's polynomial,
 * extrapolated (CVODE's own predictor); the solver compares that with the
 * step it took and keeps the difference within its tolerance. Before t = 0
 * the declared history (or x at 0) is used; the discontinuities the history
 * start introduces (at sums of up to NM_DELAY_ORDER delays) and the jumps of
 * stimuli that reach a delayed quantity directly (at corner + T) are
 * breakpoints. A stimulus seen only through a state is continuous there,
 * and its shifted corners are not worth a restart.
 *
 * Padé mode replaces delay i by an N-state all-pass filter e^(-sT) ~
 * P_N(-sT)/P_N(sT), realised in controllable canonical form in scaled time
 * (sigma = sT, whose coefficients stay within a few decades for N <= 8) and
 * started at the steady state of the history value.
 */
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "nm_internal.h"

/* Derivative orders whose jumps propagate: BDF runs at order <= 5. */
#define NM_DELAY_ORDER 5
/* Bound on the breakpoint table; beyond it fewer orders are propagated. */
#define NM_DELAY_MAX_BREAKS 20000
/* Deepest chain of delays evaluated within one another. */
#define NM_DELAY_DEPTH 64
/* Search hints a delay keeps: one per nesting depth (a delay nested in
 * another is looked up at its own times, further back), the deepest shared. */
#define NM_DELAY_HINTS 3
/* CVODE's maximum BDF order + 1 coefficients per state. */
#define NM_DELAY_NCOEF 6

struct nm_delay_line {
    const nm_model *model;
    nm_delay_mode mode;
    int n;                      /* model states */
    int nd;                     /* delays */
    double *T;                  /* nd delay times */
    double t_max, t_min;        /* longest reach back (nested delays add up), shortest delay */
    /* History before t = 0 without a declared history: x at 0, computed lazily. */
    double *hist0;
    unsigned char *hist0_state; /* 0 not yet, 1 computing, 2 ready */
    const double *x0;           /* the initial state (owned by the caller) */
    /* Exact mode: ring buffer of step polynomials, each step's n_read
     * states' q + 1 coefficients a block of the circular arena. */
    int cap, head, count;
    double *t_step;
    int *q_step;
    size_t *off_step;           /* where each step's block starts in the arena */
    double *arena;
    size_t arena_cap, a_head, a_tail; /* the oldest block's start, the newest's end */
    double *scratch;            /* NM_DELAY_DEPTH * n interpolated past states */
    int depth;
    /* Steps longer than the shortest delay read their own span from the
     * last step's polynomial, extrapolated: the furthest time since the
     * last stored step that a lookup reached (-HUGE_VAL: none). */
    double t_extrapolated;
    int n_read;
    int *read_list;             /* n_read: the states some delay reads, ascending */
    int *packed;                /* n: state k's place in read_list, -1 if no delay reads it */
    /* What a lookup of delay i interpolates, entries look_at[i] to
     * look_at[i + 1] - 1: state look_state[e] from read_list's look_packed[e]
     * (the states its quantity reads itself, and those of inner delays that
     * are 0 at run time, which read the same past). */
    int *look_at, *look_state, *look_packed;
    int *alias_of;              /* nd: the delay whose lookup serves delay i (exact) */
    /* Each delay's last step found at each depth (counted from the first
     * step kept since the reset: the search starts there, lookups moving
     * forward in time). */
    long *hint, dropped;
    /* Exact mode: each delay's last value, at s in segment t_seg, valid
     * while the history is the same (generation): the Newton iterations of
     * a step evaluate the right-hand side again at one time. */
    double *last_s, *last_seg, *last_v;
    unsigned long *last_gen, gen;
    /* Breakpoints: sorted sums of delays; a sum of one delay is a jump of
     * x'' (a restart), of several a jump of a higher derivative (a kink). */
    int n_shift;
    double *shift;
    unsigned char *shift_kink;
    /* nm__delays_next_shifted_corner's last answer for each shift (the
     * next corner past the query, shifted), valid for later queries before
     * it while no live change came (live counts them: nm__delays_changed);
     * corner_t: the last query (NaN: none). */
    double *corner_b, corner_t;
    unsigned long live, corner_live;
    int *inner_first;           /* nd: the delays, each after those nested in it */
    /* Padé mode. */
    int order;
    double a[NM_PADE_MAX], c[NM_PADE_MAX], d; /* monic denominator, output row, feedthrough */
    const double *z;            /* current filter states (nd * order) */
    double *u;                  /* each delay's current input, cached per evaluation */
    unsigned long *u_stamp, stamp;
    /* Steady mode (analysis at an equilibrium): each delayed value is its
     * quantity's current value (frozen == NULL) or frozen[i], plus pert[i]. */
    int steady;
    int no_history;             /* --start equilibrium: the equilibrium is the history */
    const double *frozen;
    double *pert;
    char error[256];            /* why a lookup failed (too deep), "" if none */
};

/* ------------------------------------------------------------- creation */

/* All sums of up to NM_DELAY_ORDER of the distinct positive delays, <= t_end. */
static int add_shifts(nm_delay_line *L, const double *T, int nt, int start, double sum,
                      int terms, int left, double t_end, int cap)
{
    for (int i = start; i < nt; i++) {
        double s = sum + T[i];
        if (s > t_end)
            continue;
        if (L->n_shift >= cap)
            return -1;
        L->shift[L->n_shift] = s;
        L->shift_kink[L->n_shift++] = terms > 0;
        if (left > 1 && add_shifts(L, T, nt, i, s, terms + 1, left - 1, t_end, cap) < 0)
            return -1;
    }
    return 0;
}

/* Sort the shifts (insertion sort keeps each kink flag with its time; the
 * table is small) and drop duplicates, a restart winning over a kink. */
static void sort_shifts(nm_delay_line *L)
{
    for (int i = 1; i < L->n_shift; i++) {
        double s = L->shift[i];
        unsigned char k = L->shift_kink[i];
        int j = i - 1;
        for (; j >= 0 && L->shift[j] > s; j--) {
            L->shift[j + 1] = L->shift[j];
            L->shift_kink[j + 1] = L->shift_kink[j];
        }
        L->shift[j + 1] = s;
        L->shift_kink[j + 1] = k;
    }
    int n = 0;
    for (int i = 0; i < L->n_shift; i++) {
        if (n > 0 && fabs(L->shift[i] - L->shift[n - 1]) <= 1e-12 * L->shift[i]) {
            L->shift_kink[n - 1] &= L->shift_kink[i];
            continue;
        }
        L->shift[n] = L->shift[i];
        L->shift_kink[n++] = L->shift_kink[i];
    }
    L->n_shift = n;
}

static int build_shifts(nm_delay_line *L, double t_end)
{
    double *distinct = malloc((size_t)L->nd * sizeof *distinct);
    L->shift = malloc(NM_DELAY_MAX_BREAKS * sizeof *L->shift);
    L->shift_kink = malloc(NM_DELAY_MAX_BREAKS);
    L->corner_b = malloc(NM_DELAY_MAX_BREAKS * sizeof *L->corner_b);
    L->corner_t = NAN;
    if (distinct == NULL || L->shift == NULL || L->shift_kink == NULL || L->corner_b == NULL) {
        free(distinct);
        return -1;
    }
    int nt = 0;
    for (int i = 0; i < L->nd; i++) {
        int seen = 0;
        for (int k = 0; k < nt; k++)
            seen |= fabs(distinct[k] - L->T[i]) <= 1e-12 * L->T[i];
        if (L->T[i] > 0.0 && !seen)
            distinct[nt++] = L->T[i];
    }
    for (int order = NM_DELAY_ORDER; order >= 1; order--) {
        L->n_shift = 0;
        if (add_shifts(L, distinct, nt, 0, 0.0, 0, order, t_end, NM_DELAY_MAX_BREAKS) == 0)
            break;
    }
    free(distinct);
    sort_shifts(L);
    return 0;
}

/* How far back delay i reads: its T plus the longest chain of delays nested
 * in its quantity (the compiler rejects cycles; depth is a guard). */
static double reach(const nm_model *m, const double *T, int i, int depth)
{
    double inner = 0.0;
    const nm_delay_info *d = &m->delays[i];
    for (int k = 0; k < d->n_inner && depth < NM_DELAY_DEPTH; k++) {
        double r = reach(m, T, d->inner[k], depth + 1);
        if (r > inner)
            inner = r;
    }
    return T[i] + inner;
}

/* Delay i into order after the delays nested in it (seen: 0 not yet, 1 on
 * the path, 2 placed); -1 on a cycle, which the compiler rejects. */
static int nest(const nm_model *m, int i, unsigned char *seen, int *order, int *k, int depth)
{
    if (seen[i] == 2)
        return 0;
    if (seen[i] == 1 || depth > NM_DELAY_DEPTH)
        return -1;
    seen[i] = 1;
    for (int j = 0; j < m->delays[i].n_inner; j++) {
        int inner = m->delays[i].inner[j];
        if (inner < 0 || inner >= m->n_delay || nest(m, inner, seen, order, k, depth + 1) < 0)
            return -1;
    }
    seen[i] = 2;
    order[(*k)++] = i;
    return 0;
}

/* The delays in nesting order (each after those its quantity reads): the
 * Padé filters start at rest in it, and the Jacobians compose in it. */
static nm_status nesting_order(nm_sim *sim, nm_delay_line *L)
{
    size_t nd = (size_t)(L->nd > 0 ? L->nd : 1);
    L->inner_first = malloc(nd * sizeof *L->inner_first);
    unsigned char *seen = calloc(nd, 1);
    if (L->inner_first == NULL || seen == NULL) { /* (inner_first is freed with L) */
        free(seen);
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    }
    int k = 0, bad = 0;
    for (int i = 0; i < L->nd && !bad; i++)
        bad = nest(L->model, i, seen, L->inner_first, &k, 0) < 0;
    free(seen);
    return bad ? nm__fail(sim, NM_ERR_SOLVER, "model error: the delays nest in a cycle") : NM_OK;
}

/* A delay's states list or own list names a state the model does not have. */
static nm_status missing_state(nm_sim *sim, const nm_delay_info *d)
{
    return nm__fail(sim, NM_ERR_SOLVER,
                    "model error: %s (%s) reads a state the model does not have", d->text,
                    d->where);
}

/* The states delay i's quantity reads itself (NULL own: its states list,
 * NULL states: every state), marked in mark with stamp, after the n in
 * list; -1 if the model names a state it does not have. */
static int mark_own(const nm_delay_line *L, int i, int *mark, int stamp, int *list, int n)
{
    const nm_delay_info *d = &L->model->delays[i];
    const int *own = d->own != NULL ? d->own : d->states;
    int m = d->own != NULL ? d->n_own : d->states != NULL ? d->n_states : L->n;
    for (int r = 0; r < m; r++) {
        int k = own != NULL ? own[r] : r;
        if (k < 0 || k >= L->n)
            return -1;
        if (mark[k] != stamp && L->packed[k] >= 0) {
            mark[k] = stamp;
            list[n++] = k;
        }
    }
    return n;
}

/* Each delay's lookup list (look_*) and alias (exact mode): a delay nested
 * in delay i with T = 0 reads i's past state, so its own states join i's
 * (inner_first puts it before i), and so on down. */
static nm_status lookup_lists(nm_sim *sim, nm_delay_line *L)
{
    size_t n = (size_t)(L->n > 0 ? L->n : 1), total = 0;
    int *mark = malloc(n * sizeof *mark), *list = malloc(n * sizeof *list);
    int *len = calloc((size_t)L->nd, sizeof *len);
    int **lists = calloc((size_t)L->nd, sizeof *lists);
    int bad = -1; /* a delay naming a state the model does not have */
    int ok = mark && list && len && lists;
    for (size_t k = 0; k < n && ok; k++)
        mark[k] = -1;
    for (int o = 0; o < L->nd && ok && bad < 0; o++) {
        int i = L->inner_first[o];
        const nm_delay_info *d = &L->model->delays[i];
        int m = mark_own(L, i, mark, i, list, 0);
        if (m < 0) {
            bad = i;
            break;
        }
        for (int j = 0; j < d->n_inner; j++) {
            int in = d->inner[j];
            if (L->T[in] > 0.0)
                continue;
            for (int r = 0; r < len[in]; r++)
                if (mark[lists[in][r]] != i) {
                    mark[lists[in][r]] = i;
                    list[m++] = lists[in][r];
                }
        }
        len[i] = m;
        lists[i] = malloc((size_t)(m > 0 ? m : 1) * sizeof **lists);
        ok = lists[i] != NULL;
        if (ok)
            memcpy(lists[i], list, (size_t)m * sizeof *list);
        total += (size_t)m;
    }
    if (ok && bad < 0) {
        L->look_state = malloc((total > 0 ? total : 1) * sizeof *L->look_state);
        L->look_packed = malloc((total > 0 ? total : 1) * sizeof *L->look_packed);
        ok = L->look_state != NULL && L->look_packed != NULL;
    }
    for (int i = 0, e = 0; i < L->nd && ok && bad < 0; i++) {
        L->look_at[i] = e;
        for (int r = 0; r < len[i]; r++, e++) {
            L->look_state[e] = lists[i][r];
            L->look_packed[e] = L->packed[lists[i][r]];
        }
        L->look_at[i + 1] = e;
        /* the first delay of i's quantity (the compiler's claim) and every
         * later one of it before i: the first of them with i's time serves i */
        int first = L->model->delays[i].alias - 1;
        L->alias_of[i] = i;
        for (int j = first >= 0 && first < i ? first : i; j < i; j++)
            if ((j == first || L->model->delays[j].alias - 1 == first) && L->T[j] == L->T[i]) {
                L->alias_of[i] = L->alias_of[j];
                break;
            }
    }
    for (int i = 0; lists != NULL && i < L->nd; i++)
        free(lists[i]);
    free(lists);
    free(len);
    free(list);
    free(mark);
    if (bad >= 0)
        return missing_state(sim, &L->model->delays[bad]);
    return ok ? NM_OK : nm__fail(sim, NM_ERR_MEMORY, "out of memory");
}

nm_status nm__delays_create(nm_sim *sim, nm_delay_mode mode, int order, double t_end,
                            nm_delay_line **out)
{
    const nm_model *m = sim->model;
    *out = NULL;
    if (m->n_delay <= 0)
        return NM_OK;
    nm_delay_line *L = calloc(1, sizeof *L);
    if (L == NULL)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    *out = L;
    L->model = m;
    L->mode = mode;
    L->n = m->n_state;
    L->nd = m->n_delay;
    size_t nd = (size_t)L->nd, n = (size_t)(L->n > 0 ? L->n : 1);
    L->T = calloc(nd, sizeof *L->T);
    L->hist0 = calloc(nd, sizeof *L->hist0);
    L->hist0_state = calloc(nd, 1);
    L->u = calloc(nd, sizeof *L->u);
    L->u_stamp = calloc(nd, sizeof *L->u_stamp);
    L->scratch = calloc(NM_DELAY_DEPTH * n, sizeof *L->scratch);
    L->pert = calloc(nd, sizeof *L->pert);
    L->read_list = calloc(n, sizeof *L->read_list);
    L->packed = calloc(n, sizeof *L->packed);
    L->last_s = calloc(nd, sizeof *L->last_s);
    L->last_seg = calloc(nd, sizeof *L->last_seg);
    L->last_v = calloc(nd, sizeof *L->last_v);
    L->last_gen = calloc(nd, sizeof *L->last_gen);
    L->alias_of = calloc(nd, sizeof *L->alias_of);
    L->hint = calloc(nd * NM_DELAY_HINTS, sizeof *L->hint);
    L->look_at = calloc(nd + 1, sizeof *L->look_at);
    if (!L->T || !L->hist0 || !L->hist0_state || !L->u || !L->u_stamp || !L->scratch || !L->pert
        || !L->read_list || !L->packed || !L->last_s || !L->last_seg || !L->last_v || !L->last_gen
        || !L->alias_of || !L->hint || !L->look_at)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    for (int k = 0; k < L->n; k++)
        L->packed[k] = -1;
    for (int i = 0; i < L->nd; i++) {
        const nm_delay_info *d = &m->delays[i];
        for (int r = 0; r < (d->states != NULL ? d->n_states : L->n); r++) {
            int k = d->states != NULL ? d->states[r] : r;
            if (k < 0 || k >= L->n)
                return missing_state(sim, d);
            L->packed[k] = 0;
        }
    }
    for (int k = 0; k < L->n; k++)
        if (L->packed[k] == 0) {
            L->packed[k] = L->n_read;
            L->read_list[L->n_read++] = k;
        }
    m->delay_times(sim->p, L->T);
    L->t_min = HUGE_VAL;
    for (int i = 0; i < L->nd; i++) {
        const nm_delay_info *d = &m->delays[i];
        if (!(L->T[i] >= 0.0) || !isfinite(L->T[i]))
            return nm__fail(sim, NM_ERR_USAGE, "%s (%s): the delay is %g s; it must be a "
                            "finite time >= 0", d->text, d->where, L->T[i]);
        if (L->T[i] > 0.0 && L->T[i] < L->t_min)
            L->t_min = L->T[i];
    }
    for (int i = 0; i < L->nd; i++) {
        double r = reach(m, L->T, i, 0);
        if (r > L->t_max)
            L->t_max = r;
    }
    nm_status st = nesting_order(sim, L);
    if (st != NM_OK)
        return st;
    if (mode == NM_DELAY_EXACT && (st = lookup_lists(sim, L)) != NM_OK)
        return st;
    if (mode == NM_DELAY_PADE) {
        nm__pade_filter(order, L->a, L->c, &L->d);
        L->order = order;
        return NM_OK;
    }
    if (build_shifts(L, t_end) < 0)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    L->cap = 64;
    L->t_step = malloc((size_t)L->cap * sizeof *L->t_step);
    L->q_step = malloc((size_t)L->cap * sizeof *L->q_step);
    L->off_step = malloc((size_t)L->cap * sizeof *L->off_step);
    L->arena_cap = (size_t)L->cap * 3 * (size_t)L->n_read + 1;
    L->arena = malloc(L->arena_cap * sizeof *L->arena);
    if (!L->t_step || !L->q_step || !L->off_step || !L->arena)
        return nm__fail(sim, NM_ERR_MEMORY, "out of memory");
    return NM_OK;
}

void nm__delays_free(nm_delay_line *L)
{
    if (L == NULL)
        return;
    free(L->arena);
    free(L->off_step);
    free(L->q_step);
    free(L->t_step);
    free(L->shift_kink);
    free(L->shift);
    free(L->corner_b);
    free(L->scratch);
    free(L->pert);
    free(L->read_list);
    free(L->packed);
    free(L->last_s);
    free(L->last_seg);
    free(L->last_v);
    free(L->last_gen);
    free(L->alias_of);
    free(L->hint);
    free(L->look_at);
    free(L->look_state);
    free(L->look_packed);
    free(L->u_stamp);
    free(L->u);
    free(L->hist0_state);
    free(L->hist0);
    free(L->T);
    free(L->inner_first);
    free(L);
}

int nm__delays_n_aug(const nm_delay_line *L)
{
    return (L != NULL && L->mode == NM_DELAY_PADE) ? L->nd * L->order : 0;
}

double nm__delays_shortest(const nm_delay_line *L)
{
    return (L != NULL && L->mode == NM_DELAY_EXACT) ? L->t_min : HUGE_VAL;
}

const char *nm__delays_error(const nm_delay_line *L)
{
    return (L != NULL && L->error[0] != '\0') ? L->error : NULL;
}

/* ------------------------------------------------------------ history */

/* The ring slot of the logical-th oldest step (no division: this is the
 * inner loop of every delayed lookup). */
static int slot_of(const nm_delay_line *L, int logical)
{
    int slot = L->head + logical;
    return slot >= L->cap ? slot - L->cap : slot;
}

static double step_time(const nm_delay_line *L, int logical)
{
    return L->t_step[slot_of(L, logical)];
}

/* Double the ring, unrolled so that the oldest step is slot 0 again. */
static int grow(nm_delay_line *L)
{
    int cap = 2 * L->cap;
    double *t = malloc((size_t)cap * sizeof *t);
    int *q = malloc((size_t)cap * sizeof *q);
    size_t *off = malloc((size_t)cap * sizeof *off);
    if (!t || !q || !off) {
        free(t);
        free(q);
        free(off);
        return -1;
    }
    for (int k = 0; k < L->count; k++) {
        int slot = slot_of(L, k);
        t[k] = L->t_step[slot];
        q[k] = L->q_step[slot];
        off[k] = L->off_step[slot];
    }
    free(L->t_step);
    free(L->q_step);
    free(L->off_step);
    L->t_step = t;
    L->q_step = q;
    L->off_step = off;
    L->cap = cap;
    L->head = 0;
    return 0;
}

static size_t block_size(const nm_delay_line *L, int slot)
{
    return (size_t)(L->q_step[slot] + 1) * (size_t)L->n_read;
}

/* need contiguous doubles at the arena's tail, for the step about to be
 * slot; the arena is repacked, twice as large, when they do not fit. */
static double *arena_take(nm_delay_line *L, size_t need)
{
    if (L->count == 0)
        L->a_head = L->a_tail = 0;
    size_t at;
    if (L->a_tail >= L->a_head && L->arena_cap - L->a_tail >= need) {
        at = L->a_tail;         /* free after the newest block */
    } else if (L->a_tail >= L->a_head && L->a_head > need) {
        at = 0;                 /* wrap to the start */
    } else if (L->a_tail < L->a_head && L->a_head - L->a_tail > need) {
        at = L->a_tail;         /* wrapped: free between newest and oldest */
    } else {
        size_t used = 0;
        for (int k = 0; k < L->count; k++)
            used += block_size(L, slot_of(L, k));
        size_t cap = 2 * (used + need) + 1;
        double *a = malloc(cap * sizeof *a);
        if (a == NULL)
            return NULL;
        size_t pos = 0;
        for (int k = 0; k < L->count; k++) {
            int slot = slot_of(L, k);
            size_t size = block_size(L, slot);
            memcpy(a + pos, L->arena + L->off_step[slot], size * sizeof *a);
            L->off_step[slot] = pos;
            pos += size;
        }
        free(L->arena);
        L->arena = a;
        L->arena_cap = cap;
        L->a_head = 0;
        at = pos;
    }
    L->a_tail = at + need;
    return L->arena + at;
}

double *nm__delays_new_step(nm_delay_line *L, double t, int q, double t_oldest_needed)
{
    if (L == NULL || L->mode != NM_DELAY_EXACT)
        return NULL;
    /* Steps that end before the oldest time any lookup can reach are done. */
    double keep_from = t_oldest_needed - L->t_max;
    while (L->count > 1 && step_time(L, 0) < keep_from && step_time(L, 1) < keep_from) {
        L->head = (L->head + 1) % L->cap;
        L->count--;
        L->dropped++;
        L->a_head = L->off_step[L->head];
    }
    if (L->count == L->cap && grow(L) < 0)
        return NULL;
    L->gen++;
    int slot = slot_of(L, L->count);
    q = q < NM_DELAY_NCOEF - 1 ? q : NM_DELAY_NCOEF - 1;
    double *c = arena_take(L, (size_t)(q + 1) * (size_t)L->n_read);
    if (c == NULL)
        return NULL;
    L->t_step[slot] = t;
    L->q_step[slot] = q;
    L->off_step[slot] = (size_t)(c - L->arena);
    L->count++;
    return c;
}

const int *nm__delays_read_list(const nm_delay_line *L, int *n_read)
{
    *n_read = L != NULL ? L->n_read : 0;
    return L != NULL ? L->read_list : NULL;
}

/* c[0] + c[1] dt + ... + c[q] dt^q by Horner's rule. (Unrolled by order it
 * took 7 % fewer instructions and ran no faster, on pools slower.) */
static inline double horner(const double *c, int q, double dt)
{
    double v = c[q];
    for (int r = q - 1; r >= 0; r--)
        v = v * dt + c[r];
    return v;
}

/* Read state j (of read_list) at s from the polynomial of the step in slot
 * (Horner in s - t_j). */
static double step_value(const nm_delay_line *L, int slot, int j, double s)
{
    int q = L->q_step[slot];
    return horner(L->arena + L->off_step[slot] + (size_t)j * (size_t)(q + 1), q, s - L->t_step[slot]);
}

/* The states on delay i's lookup list at s, from the step polynomial that
 * covers s (or, past the last, that one's extrapolated); the others in xs
 * are left as they are. */
static void interpolate(nm_delay_line *L, int i, double s, double *xs)
{
    /* The first step that ends at or after s (the last if none does): the
     * one found last time or the next, else by bisection. */
    long *hint = &L->hint[(size_t)i * NM_DELAY_HINTS
                          + (size_t)(L->depth < NM_DELAY_HINTS ? L->depth : NM_DELAY_HINTS - 1)];
    int last = L->count - 1, lo = -1;
    for (int k = 0, c = (int)(*hint - L->dropped); k < 2; k++, c++)
        if (c >= 0 && c <= last && (c == last || step_time(L, c) >= s)
            && (c == 0 || step_time(L, c - 1) < s)) {
            lo = c;
            break;
        }
    if (lo < 0) {
        int hi = last;
        lo = 0;
        while (lo < hi) {
            int mid = (lo + hi) / 2;
            if (step_time(L, mid) < s)
                lo = mid + 1;
            else
                hi = mid;
        }
    }
    *hint = lo + L->dropped;
    int slot = slot_of(L, lo);
    if (s > L->t_step[slot] && s > L->t_extrapolated)
        L->t_extrapolated = s;
    int q = L->q_step[slot];
    const double *c = L->arena + L->off_step[slot];
    double dt = s - L->t_step[slot];
    for (int e = L->look_at[i]; e < L->look_at[i + 1]; e++)
        xs[L->look_state[e]] = horner(c + (size_t)L->look_packed[e] * (size_t)(q + 1), q, dt);
}

double nm__delays_drop_last(nm_delay_line *L)
{
    L->count--;
    L->gen++;
    L->t_extrapolated = -HUGE_VAL;
    L->a_tail = L->off_step[slot_of(L, L->count)];
    return L->t_step[slot_of(L, L->count - 1)];
}

int nm__delays_extrapolated(const nm_delay_line *L)
{
    return L != NULL && L->mode == NM_DELAY_EXACT && L->t_extrapolated != -HUGE_VAL && L->count >= 2;
}

double nm__delays_extrapolation_error(nm_delay_line *L, const double *w, double *reach, int *order)
{
    if (!nm__delays_extrapolated(L))
        return -1.0;
    double t_x = L->t_extrapolated;
    L->t_extrapolated = -HUGE_VAL;
    int now = slot_of(L, L->count - 1), before = slot_of(L, L->count - 2);
    if (t_x > L->t_step[now]) /* reached by a longer attempt CVODE rejected */
        t_x = L->t_step[now];
    *reach = t_x - L->t_step[before];
    *order = L->q_step[before];
    /* Only the states some delay reads count (NULL states: all of them). */
    double sum = 0.0;
    for (int j = 0; j < L->n_read; j++) {
        double e = (step_value(L, now, j, t_x) - step_value(L, before, j, t_x)) * w[L->read_list[j]];
        sum += e * e;
    }
    return L->n_read > 0 ? sqrt(sum / L->n_read) : 0.0;
}

void nm__delays_start(nm_delay_line *L, const nm_eval *ev, const double *x0, double *z0)
{
    if (L == NULL)
        return;
    L->x0 = x0;
    memset(L->hist0_state, 0, (size_t)L->nd);
    L->error[0] = '\0';
    L->count = 0;
    L->head = 0;
    L->dropped = 0;
    L->t_extrapolated = -HUGE_VAL;
    L->gen++;
    if (L->mode == NM_DELAY_EXACT) {
        /* A zero-order "step" at t = 0 holds x0, so a lookup at 0 is exact. */
        double *c = nm__delays_new_step(L, 0.0, 0, 0.0);
        for (int j = 0; c != NULL && j < L->n_read; j++)
            c[j] = x0[L->read_list[j]];
        return;
    }
    /* Padé: each filter at rest at the value its quantity has before t = 0,
     * inner delays first, so that a source that reads one sees that filter
     * already at rest. */
    L->z = z0;
    for (int o = 0; o < L->nd; o++) {
        int i = L->inner_first[o];
        L->stamp++;
        double h = L->model->delays[i].has_history && !L->no_history
                       ? L->model->delay_history(ev, i, 0.0)
                       : L->model->delay_source(ev, i, 0.0, x0);
        double *zi = z0 + (size_t)i * (size_t)L->order;
        memset(zi, 0, (size_t)L->order * sizeof *zi);
        zi[0] = h / L->a[0];
    }
}

/* x at t < 0 for delay i without a declared history: x evaluated at 0. */
static double history_at_zero(nm_delay_line *L, const nm_eval *ev, int i, const double *x)
{
    if (L->x0 == NULL) /* the initial state is being computed: x is it */
        return L->model->delay_source(ev, i, 0.0, x);
    if (L->hist0_state[i] == 2)
        return L->hist0[i];
    if (L->hist0_state[i] == 1) {
        nm__format(L->error, sizeof L->error, "%s (%s) depends on its own value at t = 0",
                   L->model->delays[i].text, L->model->delays[i].where);
        return NAN;
    }
    L->hist0_state[i] = 1;
    nm_eval ev0 = *ev;
    ev0.t_seg = 0.0;
    double v = L->model->delay_source(&ev0, i, 0.0, L->x0);
    L->hist0[i] = v;
    L->hist0_state[i] = 2;
    return v;
}

/* The source of delay i at (t, x), through the per-evaluation cache. */
static double source_now(nm_delay_line *L, const nm_eval *ev, int i, double t, const double *x)
{
    if (L->u_stamp[i] != L->stamp) {
        L->u[i] = L->model->delay_source(ev, i, t, x);
        L->u_stamp[i] = L->stamp;
    }
    return L->u[i];
}

int nm_delay_follows(const nm_eval *ev, int i)
{
    const nm_delay_line *L = ev->delays;
    if (L == NULL || i < 0 || i >= L->nd)
        return 1;
    return L->steady ? L->frozen == NULL : L->T[i] <= 0.0;
}

double nm_delayed(const nm_eval *ev, int i, double t, const double *x)
{
    nm_delay_line *L = ev->delays;
    if (L == NULL)
        return NAN;
    double T = L->T[i];
    if (L->steady) /* at an equilibrium x(t - T) = x(t) */
        return (L->frozen != NULL ? L->frozen[i] : L->model->delay_source(ev, i, t, x)) + L->pert[i];
    if (T <= 0.0)
        return L->model->delay_source(ev, i, t, x);
    if (L->mode == NM_DELAY_PADE) {
        if (L->z == NULL) /* before the run starts: at rest, the filter passes x */
            return L->model->delay_source(ev, i, t, x);
        double u = source_now(L, ev, i, t, x);
        const double *zi = L->z + (size_t)i * (size_t)L->order;
        double y = L->d * u;
        for (int k = 0; k < L->order; k++)
            y += L->c[k] * zi[k];
        return y;
    }
    double s = t - T;
    if (s < 0.0) {
        if (L->model->delays[i].has_history && !L->no_history)
            return L->model->delay_history(ev, i, s);
        return history_at_zero(L, ev, i, x);
    }
    i = L->alias_of[i];
    if (L->last_gen[i] == L->gen && L->last_s[i] == s && L->last_seg[i] == ev->t_seg)
        return L->last_v[i];
    if (L->depth >= NM_DELAY_DEPTH) {
        nm__format(L->error, sizeof L->error, "%s (%s): delays nested more than %d deep; does "
                   "the quantity depend on its own delay without a state in between?",
                   L->model->delays[i].text, L->model->delays[i].where, NM_DELAY_DEPTH);
        return NAN;
    }
    double *xs = L->scratch + (size_t)L->depth * (size_t)(L->n > 0 ? L->n : 1);
    interpolate(L, i, s, xs);
    /* The past is evaluated in the past's segment: a stimulus corner c is
     * behind s exactly when c + T is behind t, and c + T is a breakpoint. */
    nm_eval past = *ev;
    past.t_seg = ev->t_seg - T;
    L->depth++;
    double v = L->model->delay_source(&past, i, s, xs);
    L->depth--;
    L->last_gen[i] = L->gen;
    L->last_s[i] = s;
    L->last_seg[i] = ev->t_seg;
    L->last_v[i] = v;
    return v;
}

/* ---------------------------------------------------------------- Padé */

/* The filter realises the Padé (N, N) of e^(-sigma), P(-sigma) / P(sigma)
 * with P's coefficients p_k = (2N-k)! N! / ((2N)! k! (N-k)!). */
void nm__pade_filter(int N, double *a, double *c, double *d)
{
    double pk[9];
    pk[0] = 1.0;
    for (int k = 1; k <= N; k++)
        pk[k] = pk[k - 1] * (double)(N - k + 1) / ((double)k * (double)(2 * N - k + 1));
    double lead = pk[N];
    *d = (N % 2 == 0) ? 1.0 : -1.0; /* b_N / a_N = (-1)^N */
    for (int k = 0; k < N; k++) {
        double ak = pk[k] / lead;
        double bk = ((k % 2 == 0) ? 1.0 : -1.0) * pk[k] / lead;
        a[k] = ak;
        c[k] = bk - ak * *d;
    }
}

void nm__delays_bind(nm_delay_line *L, const double *y)
{
    if (L == NULL)
        return;
    L->stamp++;
    L->z = y != NULL ? y + L->n : NULL;
}

int nm__system_rhs(const nm_model *m, nm_delay_line *L, const nm_eval *ev, double t,
                   const double *y, double *dy)
{
    nm__delays_bind(L, y);
    int rc = m->rhs(ev, t, y, dy);
    if (nm__delays_n_aug(L) > 0)
        nm__delays_pade_rhs(L, ev, t, y, dy + m->n_state);
    return rc;
}

void nm__delays_pade_rhs(nm_delay_line *L, const nm_eval *ev, double t, const double *y,
                         double *dz)
{
    int N = L->order;
    for (int i = 0; i < L->nd; i++) {
        const double *zi = y + L->n + (size_t)i * (size_t)N;
        double *di = dz + (size_t)i * (size_t)N;
        if (L->T[i] <= 0.0) {
            memset(di, 0, (size_t)N * sizeof *di);
            continue;
        }
        double u = source_now(L, ev, i, t, y);
        double rate = 1.0 / L->T[i];
        double last = u;
        for (int k = 0; k < N; k++)
            last -= L->a[k] * zi[k];
        for (int k = 0; k < N - 1; k++)
            di[k] = rate * zi[k + 1];
        di[N - 1] = rate * last;
    }
}

/* -------------------------------------------------------- breakpoints */

/* The earliest corner after t of a stimulus that reaches delay i's quantity
 * directly, seen through delay i (and the delays nested in it). */
static double shifted_break(const nm_delay_line *L, const nm_model *m, const nm_eval *ev, int i,
                            double t, int depth)
{
    const nm_delay_info *d = &m->delays[i];
    double T = L->T[i], best = HUGE_VAL;
    if (d->jumps && m->next_break) {
        double b = m->next_break(ev, t - T, d->breaks) + T;
        if (b > t)
            best = b;
    }
    for (int k = 0; k < d->n_inner && depth < NM_DELAY_DEPTH; k++) {
        double b = shifted_break(L, m, ev, d->inner[k], t - T, depth + 1) + T;
        if (b > t && b < best)
            best = b;
    }
    return best;
}

double nm__delays_next_break(const nm_delay_line *L, const nm_model *m, const nm_eval *ev,
                             double t, int *kink)
{
    double best = m->next_break ? m->next_break(ev, t, NULL) : HUGE_VAL;
    *kink = 0;
    if (L == NULL || L->mode != NM_DELAY_EXACT)
        return best;
    for (int i = 0; i < L->nd; i++) {
        double b = shifted_break(L, m, ev, i, t, 0);
        if (b < best)
            best = b;
    }
    /* the history start's discontinuity, propagated by sums of delays (none
     * from rest: the past is the rest, and the run starts there, still) */
    for (int k = 0; k < L->n_shift && !L->no_history; k++)
        if (L->shift[k] > t) {
            if (L->shift[k] < best) {
                best = L->shift[k];
                *kink = L->shift_kink[k];
            }
            break; /* sorted */
        }
    return best;
}

double nm__delays_next_shifted_corner(nm_delay_line *L, const nm_model *m, const nm_eval *ev,
                                      double t)
{
    double best = HUGE_VAL;
    if (L == NULL || L->mode != NM_DELAY_EXACT || m->next_break == NULL)
        return best;
    /* Each shift's answer holds until the query passes it: the stimuli's
     * next corner after t - shift is the same for every t before it (a
     * margin of rounding asks again). A query before the last, or after a
     * live change, asks them all. */
    int all = !(t >= L->corner_t) || L->corner_live != L->live;
    double margin = 64.0 * DBL_EPSILON * fabs(t);
    for (int k = 0; k < L->n_shift; k++) {
        double b = L->corner_b[k];
        if (all || !(b > t + margin))
            b = L->corner_b[k] = m->next_break(ev, t - L->shift[k], NULL) + L->shift[k];
        if (b > t && b < best)
            best = b;
    }
    L->corner_t = t;
    L->corner_live = L->live;
    return best;
}

void nm__delays_changed(nm_delay_line *L)
{
    if (L != NULL) {
        L->gen++;
        L->live++;
    }
}

void nm__delays_without_history(nm_delay_line *L)
{
    if (L != NULL)
        L->no_history = 1;
}

void nm__delays_steady(nm_delay_line *L, const double *frozen)
{
    if (L == NULL)
        return;
    L->steady = 1;
    L->frozen = frozen;
}

void nm__delays_perturb(nm_delay_line *L, int i, double h)
{
    if (L != NULL)
        L->pert[i] = h;
}

const double *nm__delays_times(const nm_delay_line *L)
{
    return L != NULL ? L->T : NULL;
}

int nm__delays_pade_filter(const nm_delay_line *L, const double **a, const double **c, double *d)
{
    if (L == NULL || L->mode != NM_DELAY_PADE)
        return 0;
    *a = L->a;
    *c = L->c;
    *d = L->d;
    return L->order;
}

const int *nm__delays_inner_first(const nm_delay_line *L)
{
    return L != NULL ? L->inner_first : NULL;
}

/* A filter state's scale: its delayed quantity's, over the state's weight in
 * the filter's output (up to 1e4 at N = 8). A step or an error of that size
 * then moves the delayed value by about the quantity's scale, for
 * linearisation steps as for CVODE's absolute tolerance. */
double nm__delays_state_scale(const nm_delay_line *L, int k)
{
    if (L == NULL || L->order <= 0)
        return 1.0;
    return L->model->delays[k / L->order].scale / fmax(fabs(L->c[k % L->order]), 1.0);
}

int nm__delays_count(const nm_delay_line *L)
{
    return L != NULL ? L->count : 0;
}
