/*
 * The LCM sink in-process: memq:// (subscribe first, then publish; drain with
 * lcm_handle_timeout(lc, 0)), the event log it writes, live inputs through
 * control messages with the trajectories they predict, rejected controls,
 * decimation, and real-time pacing.
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <time.h>
#include <unistd.h>

#include <glib.h>
#include <lcm/eventlog.h>
#include <lcm/lcm.h>

#include "nm_control_t.h"
#include "nm_event_t.h"
#include "nm_frame_t.h"
#include "nm_schema_t.h"
#include "test_util.h"
#include "../../runtime/src/nm_internal.h"

/* --------------------------------------------------------- the test model */

/* x' = k (u - x), x(0) = 0; u an input bound to 1 (live-overridable), k a
 * param in [0, 10], k2 = 2 k derived, T a delay-free param. Recorded: x, u. */
static const nm_param_info lag_params[] = {
    {"k", "1/s", {0, 0, -1, 0, 0, 0, 0}, 0.0, 10.0, "rate", "lag.nm:2", 0, 0, 0, 0, 0, NULL, 0},
    {"k2", "1/s", {0, 0, -1, 0, 0, 0, 0}, -HUGE_VAL, HUGE_VAL, "2 k", "lag.nm:3", 0, 0, 0, 0, 0, NULL, 0},
};
static const nm_signal_info lag_signals[] = {
    {"x", "1", NM_SIGNAL_STATE, "lag.nm:5", 0, 0, 0, 0, 0, NULL, 0},
    {"u", "1", NM_SIGNAL_INPUT, "lag.nm:4", 0, 0, 0, 0, 0, NULL, 0},
    {"k2x", "1/s", NM_SIGNAL_LET, "lag.nm:6", 0, 0, 0, 0, 0, NULL, 0},
};
static const int lag_outputs[] = {0, 1, 2};

static void lag_defaults(double *p, const unsigned char *given)
{
    if (!given[0])
        p[0] = 2.0;
    if (!given[1])
        p[1] = 2.0 * p[0];
}

static double lag_u(const nm_eval *ev)
{
    if (ev->input_override != NULL && !isnan(ev->input_override[0]))
        return ev->input_override[0];
    return 1.0;
}

static void lag_initial(const nm_eval *ev, double *x0)
{
    (void)ev;
    x0[0] = 0.0;
}

static int lag_rhs(const nm_eval *ev, double t, const double *x, double *dx)
{
    (void)t;
    dx[0] = ev->p[0] * (lag_u(ev) - x[0]);
    return 0;
}

static void lag_signals_at(const nm_eval *ev, double t, const double *x, double *y)
{
    (void)t;
    y[0] = x[0];
    y[1] = lag_u(ev);
    y[2] = ev->p[1] * x[0];
}

static double lag_break(const nm_eval *ev, double t, const unsigned char *need)
{
    (void)need;
    (void)ev;
    (void)t;
    return HUGE_VAL;
}

static const nm_model lag_model = {
    .abi = NM_ABI_VERSION,
    .name = "lag", .title = "First-order lag", .source = "lag.nm",
    .n_state = 1, .n_param = 2, .n_input = 1, .n_signal = 3, .n_output = 3, .n_experiment = 0,
    .params = lag_params, .signals = lag_signals, .outputs = lag_outputs,
    .param_defaults = lag_defaults, .initial = lag_initial, .rhs = lag_rhs,
    .signals_at = lag_signals_at, .next_break = lag_break,
    .nm_version = "0.8.0", .hash = "sha256:0123456789abcdef",
};

/* --------------------------------------------------------- a subscriber */

typedef struct control_at {
    double t;          /* publish when the frame at >= t arrives */
    int action;
    const char *name;
    double value, ramp;
    int sent;
} control_at;

typedef struct listener {
    lcm_t *lc;
    int n_frame, cap;
    nm_frame_t *frames;        /* copies (values kept) */
    int n_schema;
    nm_schema_t *schema;       /* the last one */
    int n_event;
    nm_event_t events[64];
    control_at *controls;
    int n_control;
    const char *control_channel; /* where controls go; NULL: nm.lag.control */
    const void *raw[8];        /* datagrams to publish on raw_channel at the first frame */
    int raw_len[8], n_raw;
    const char *raw_channel;   /* NULL: nm.lag.control */
    nm_frame_t_subscription_t *sub_frame;
    nm_schema_t_subscription_t *sub_schema;
    nm_event_t_subscription_t *sub_event;
} listener;

static void on_frame(const lcm_recv_buf_t *rbuf, const char *ch, const nm_frame_t *msg, void *user)
{
    listener *L = user;
    (void)rbuf;
    (void)ch;
    if (L->n_frame == L->cap) {
        L->cap = L->cap ? 2 * L->cap : 256;
        L->frames = realloc(L->frames, (size_t)L->cap * sizeof *L->frames);
        assert_non_null(L->frames);
    }
    nm_frame_t *f = &L->frames[L->n_frame++];
    *f = *msg;
    f->values = malloc((size_t)(msg->n > 0 ? msg->n : 1) * sizeof *f->values);
    memcpy(f->values, msg->values, (size_t)msg->n * sizeof *f->values);
    for (int k = 0; k < L->n_control; k++) {
        control_at *c = &L->controls[k];
        if (!c->sent && msg->t >= c->t - 1e-12) {
            nm_control_t m = {0, k + 1, (int8_t)c->action, (char *)c->name, c->value, c->ramp};
            nm_control_t_publish(L->lc, L->control_channel ? L->control_channel : "nm.lag.control",
                                 &m);
            c->sent = 1;
        }
    }
    for (int k = 0; k < L->n_raw; k++)
        lcm_publish(L->lc, L->raw_channel ? L->raw_channel : "nm.lag.control", L->raw[k],
                    (unsigned)L->raw_len[k]);
    L->n_raw = 0;
}

static void on_schema(const lcm_recv_buf_t *rbuf, const char *ch, const nm_schema_t *msg, void *user)
{
    listener *L = user;
    (void)rbuf;
    (void)ch;
    if (L->schema != NULL)
        nm_schema_t_destroy(L->schema);
    L->schema = nm_schema_t_copy(msg);
    L->n_schema++;
}

static void on_event(const lcm_recv_buf_t *rbuf, const char *ch, const nm_event_t *msg, void *user)
{
    listener *L = user;
    (void)rbuf;
    (void)ch;
    if (L->n_event < 64) {
        nm_event_t *e = &L->events[L->n_event++];
        *e = *msg;
        e->name = strdup(msg->name);
        e->text = strdup(msg->text);
    }
}

static void listen(listener *L, lcm_t *lc)
{
    memset(L, 0, sizeof *L);
    L->lc = lc;
    /* Unlimited queues: the default capacity (30) drops frames. */
    L->sub_frame = nm_frame_t_subscribe(lc, "nm.lag", on_frame, L);
    L->sub_schema = nm_schema_t_subscribe(lc, "nm.lag.schema", on_schema, L);
    L->sub_event = nm_event_t_subscribe(lc, "nm.lag.event", on_event, L);
    nm_frame_t_subscription_set_queue_capacity(L->sub_frame, 0);
    nm_schema_t_subscription_set_queue_capacity(L->sub_schema, 0);
    nm_event_t_subscription_set_queue_capacity(L->sub_event, 0);
}

static void listener_free(listener *L)
{
    nm_frame_t_unsubscribe(L->lc, L->sub_frame);
    nm_schema_t_unsubscribe(L->lc, L->sub_schema);
    nm_event_t_unsubscribe(L->lc, L->sub_event);
    for (int k = 0; k < L->n_frame; k++)
        free(L->frames[k].values);
    free(L->frames);
    for (int k = 0; k < L->n_event; k++) {
        free(L->events[k].name);
        free(L->events[k].text);
    }
    if (L->schema)
        nm_schema_t_destroy(L->schema);
}

static void drain(lcm_t *lc)
{
    while (lcm_handle_timeout(lc, 0) > 0)
        ;
}

/* A datagram for the listener to publish on L->raw_channel at the first frame. */
static void send_raw(listener *L, const void *data, int len)
{
    assert_true(L->n_raw < (int)(sizeof L->raw / sizeof L->raw[0]));
    L->raw[L->n_raw] = data;
    L->raw_len[L->n_raw++] = len;
}

/* Each of want[0..n) somewhere in the notices; else the failure shows them. */
static void notices_have(const char *notices, const char *const *want, size_t n)
{
    for (size_t k = 0; k < n; k++)
        if (strstr(notices, want[k]) == NULL)
            fail_msg("notices lack \"%s\":\n%s", want[k], notices);
}

/* One run of lag_model to t_end every dt, streamed on lc; rows also in mem. */
typedef struct run_result {
    nm_status st;
    nm_lcm_sink_stats stats;
    char notices[4096];
} run_result;

/* One memq:// bus per test (cmocka set-up and tear-down): the subscriber,
 * the rows the sink also writes, and the sink's options. */
typedef struct bus {
    lcm_t *lc;
    listener L;
    mem_sink mem;
    nm_lcm_sink_options opt;
    const nm_model *model;     /* NULL: lag_model */
    const char *record;        /* NULL: the model's outputs */
} bus;

static int bus_open(void **state)
{
    bus *b = calloc(1, sizeof *b);
    if (b == NULL || (b->lc = lcm_create("memq://")) == NULL) {
        free(b);
        return -1;
    }
    listen(&b->L, b->lc);
    *state = b;
    return 0;
}

static int bus_close(void **state)
{
    bus *b = *state;
    listener_free(&b->L);
    mem_free(&b->mem);
    lcm_destroy(b->lc);
    free(b);
    return 0;
}

/* The lag model run for t_end with rows every dt through an LCM sink made
 * from b->opt. */
static run_result run_lag(bus *b, double t_end, double dt, nm_sim **sim_out)
{
    lcm_t *lc = b->lc;
    nm_lcm_sink_options *opt = &b->opt;
    mem_sink *mem = &b->mem;
    run_result res;
    memset(&res, 0, sizeof res);
    const nm_model *model = b->model ? b->model : &lag_model;
    nm_sim *sim = nm_sim_create(model);
    assert_non_null(sim);
    nm_sim_set_t_end(sim, t_end);
    nm_sim_set_sample(sim, dt);
    if (b->record)
        assert_int_equal(nm_sim_record(sim, b->record), NM_OK);
    nm_sink also = mem_sink_of(mem);
    FILE *notices = tmpfile();
    assert_non_null(notices);
    opt->lcm = lc;
    opt->sample = dt;
    opt->t_end = t_end;
    opt->sim = sim;
    opt->also = &also;
    opt->notices = notices;
    nm_lcm_sink *ls = NULL;
    char err[512];
    assert_int_equal(nm_lcm_sink_create(model, opt, &ls, err, sizeof err), NM_OK);
    nm_sink rows = nm_lcm_sink_rows(ls);
    nm_live live = nm_lcm_sink_live(ls);
    res.st = nm_sim_run_live(sim, &rows, &live);
    res.stats = nm_lcm_sink_get_stats(ls);
    nm_lcm_sink_destroy(ls);
    drain(lc);
    rewind(notices);
    size_t n = fread(res.notices, 1, sizeof res.notices - 1, notices);
    res.notices[n] = '\0';
    fclose(notices);
    if (sim_out)
        *sim_out = sim;
    else
        nm_sim_destroy(sim);
    return res;
}

/* ------------------------------------------------------------------ tests */

/* Every row is a frame, in order, with no gaps, equal to the CSV rows; the
 * schema names and labels them without the model. */
static void memq_frames_equal_rows(void **state)
{
    bus *b = *state;
    run_result r = run_lag(b, 1.0, 1e-3, NULL);
    assert_int_equal(r.st, NM_OK);
    assert_int_equal(b->mem.n_row, 1001);
    assert_int_equal(b->L.n_frame, 1001);
    assert_int_equal(r.stats.frames, 1001);
    for (int k = 0; k < b->L.n_frame; k++) {
        assert_int_equal(b->L.frames[k].seq, k);
        assert_int_equal(b->L.frames[k].n, 3);
        assert_true(b->L.frames[k].t == mem_at(&b->mem, k, 0));
        for (int j = 0; j < 3; j++)
            assert_true(b->L.frames[k].values[j] == mem_at(&b->mem, k, j + 1));
    }
    assert_near(b->L.frames[1000].values[0], 1.0 - exp(-2.0), 1e-5);
    assert_true(b->L.n_schema >= 2); /* at start and after 1 s of simulation */
    nm_schema_t *s = b->L.schema;
    assert_string_equal(s->model, "lag");
    assert_string_equal(s->nm_version, "0.8.0"); /* what produced the frames */
    assert_string_equal(s->model_hash, "sha256:0123456789abcdef");
    assert_int_equal(s->n, 3);
    assert_string_equal(s->names[0], "x");
    assert_string_equal(s->names[1], "u");
    assert_string_equal(s->kinds[1], "input");
    assert_string_equal(s->units[2], "1/s");
    assert_true(s->schema_id == b->L.frames[0].schema_id);
    assert_near(s->rate, 1000.0, 1e-9);
    assert_string_equal(s->control_channel, "nm.lag.control");
    assert_int_equal(s->n_control, 3);
    assert_string_equal(s->control_names[0], "u");
    assert_string_equal(s->control_kinds[0], "input");
    assert_string_equal(s->control_names[1], "k");
    assert_near(s->control_hi[1], 10.0, 0.0);
    assert_near(s->control_value[1], 2.0, 0.0);
    assert_true(isnan(s->control_value[0]));
    assert_true(b->L.n_event >= 2);
    assert_int_equal(b->L.events[0].kind, NM_EVENT_T_START);
    assert_int_equal(b->L.events[b->L.n_event - 1].kind, NM_EVENT_T_END);
}

/* u = 3 sent when the frame at 0.5 s arrives: applied at the next sample,
 * 0.501 s (shown in that row), x follows 3 + (x1 - 3) e^(-k (t - t1)). */
static void live_input_changes_the_trajectory(void **state)
{
    bus *b = *state;
    control_at c[] = {{0.5, NM_CONTROL_T_SET, "u", 3.0, 0.0, 0}};
    b->L.controls = c;
    b->L.n_control = 1;
    run_result r = run_lag(b, 1.0, 1e-3, NULL);
    assert_int_equal(r.st, NM_OK);
    assert_int_equal(r.stats.applied, 1);
    const double k = 2.0, t1 = 0.501, x1 = 1.0 - exp(-k * t1);
    for (int i = 0; i < b->mem.n_row; i++) {
        double t = mem_at(&b->mem, i, 0), x = mem_at(&b->mem, i, 1), u = mem_at(&b->mem, i, 2);
        if (t < t1 - 1e-12) {
            assert_near(u, 1.0, 0.0);
            assert_near(x, 1.0 - exp(-k * t), 1e-5);
        } else {
            assert_near(u, 3.0, 0.0);
            assert_near(x, 3.0 + (x1 - 3.0) * exp(-k * (t - t1)), 1e-5);
        }
    }
    /* Echoed: an APPLIED event at t1, at the sequence number of its frame. */
    int found = 0;
    for (int e = 0; e < b->L.n_event; e++)
        if (b->L.events[e].kind == NM_EVENT_T_APPLIED) {
            found = 1;
            assert_near(b->L.events[e].t, t1, 1e-12);
            assert_string_equal(b->L.events[e].name, "u");
            assert_near(b->L.events[e].value, 3.0, 0.0);
            assert_int_equal(b->L.events[e].id, 1);
            assert_int_equal(b->L.events[e].seq, 501);
            assert_near(b->L.frames[501].values[1], 3.0, 0.0);
            assert_int_equal(b->L.frames[501].n_applied, 1);
        }
    assert_true(found);
    assert_non_null(strstr(r.notices, "live: u = 3 at t = 0.501 s"));
}

/* A param set live: k = 5 at 0.2 s; k2 (derived, 2 k) follows; a release
 * of u after a set returns it to its binding; the sim's own k is untouched. */
static void live_param_and_release(void **state)
{
    bus *b = *state;
    control_at c[] = {{0.2, NM_CONTROL_T_SET, "k", 5.0, 0.0, 0},
                      {0.4, NM_CONTROL_T_SET, "u", 2.0, 0.0, 0},
                      {0.6, NM_CONTROL_T_RELEASE, "u", 0.0, 0.0, 0}};
    b->L.controls = c;
    b->L.n_control = 3;
    nm_sim *sim;
    run_result r = run_lag(b, 1.0, 1e-3, &sim);
    assert_int_equal(r.st, NM_OK);
    assert_int_equal(r.stats.applied, 3);
    /* piecewise: k = 2, u = 1 to 0.201; k = 5 after; u = 2 on [0.401, 0.601) */
    const double seg[][3] = {{0.201, 2.0, 1.0}, {0.401, 5.0, 1.0}, {0.601, 5.0, 2.0}, {1.0, 5.0, 1.0}};
    double x = 0.0, t = 0.0;
    for (int s = 0; s < 4; s++) {
        x = seg[s][2] + (x - seg[s][2]) * exp(-seg[s][1] * (seg[s][0] - t));
        t = seg[s][0];
        if (s < 3) /* the row at each stop */
            assert_near(mem_at(&b->mem, (int)lround(t * 1000.0), 1), x, 1e-5);
    }
    assert_near(mem_at(&b->mem, b->mem.n_row - 1, 1), x, 1e-5);
    /* k2 = 2 k: 4 before 0.201, 10 after (the let k2x = k2 x shows it) */
    int i0 = 150, i1 = 300;
    assert_near(mem_at(&b->mem, i0, 3) / mem_at(&b->mem, i0, 1), 4.0, 1e-12);
    assert_near(mem_at(&b->mem, i1, 3) / mem_at(&b->mem, i1, 1), 10.0, 1e-12);
    assert_near(mem_at(&b->mem, 500, 2), 2.0, 0.0);
    assert_near(mem_at(&b->mem, 700, 2), 1.0, 0.0);
    assert_near(nm_sim_param(sim, "k"), 2.0, 0.0);
    nm_sim_destroy(sim);
}

/* A ramp of u from 1 to 3 over 0.1 s starting at 0.301: a staircase at the
 * samples, exact at both ends. */
static void live_ramp(void **state)
{
    bus *b = *state;
    control_at c[] = {{0.3, NM_CONTROL_T_SET, "u", 3.0, 0.1, 0}};
    b->L.controls = c;
    b->L.n_control = 1;
    run_result r = run_lag(b, 0.6, 1e-3, NULL);
    assert_int_equal(r.st, NM_OK);
    assert_near(mem_at(&b->mem, 301, 2), 1.0, 1e-12);
    assert_near(mem_at(&b->mem, 351, 2), 2.0, 1e-9);
    assert_near(mem_at(&b->mem, 401, 2), 3.0, 0.0);
    assert_near(mem_at(&b->mem, 550, 2), 3.0, 0.0);
    assert_int_equal(r.stats.applied, 2); /* the start and the end of the ramp */
}

/* Unknown names, values out of bounds, garbage: a clear notice each, a
 * REJECTED event, and the run goes on unchanged. */
static void bad_controls_are_reported_and_ignored(void **state)
{
    bus *b = *state;
    control_at c[] = {{0.1, NM_CONTROL_T_SET, "uu", 3.0, 0.0, 0},
                      {0.2, NM_CONTROL_T_SET, "k", 20.0, 0.0, 0},
                      {0.3, NM_CONTROL_T_SET, "u", NAN, 0.0, 0},
                      {0.4, NM_CONTROL_T_RELEASE, "k", 0.0, 0.0, 0},
                      {0.5, 9, "u", 1.0, 0.0, 0}};
    b->L.controls = c;
    b->L.n_control = 5;
    static const unsigned char junk[] = {1, 2, 3, 4, 5};
    send_raw(&b->L, junk, 5);
    run_result r = run_lag(b, 1.0, 1e-3, NULL);
    assert_int_equal(r.st, NM_OK);
    assert_int_equal(b->mem.n_row, 1001);
    assert_int_equal(r.stats.applied, 0);
    assert_int_equal(r.stats.rejected, 6);
    const char *want[] = {"unknown input or param 'uu' (did you mean 'u'?)",
                          "k = 20 1/s is out of its bounds [0, 10] 1/s",
                          "u = nan is not a finite value",
                          "'k' is a param: only an input can be released",
                          "unknown action 9",
                          "a message of 5 bytes that is not an nm.control_t",
                          "ignored, the run goes on"};
    notices_have(r.notices, want, sizeof want / sizeof want[0]);
    assert_near(mem_at(&b->mem, 1000, 1), 1.0 - exp(-2.0), 1e-5);
    int rejected = 0;
    for (int e = 0; e < b->L.n_event; e++)
        rejected += b->L.events[e].kind == NM_EVENT_T_REJECTED;
    assert_int_equal(rejected, 6);
}

/* An nm.control_t on the wire with the name's bytes and its length field as
 * given (lcm-gen's encoder writes the truth); returns the size. */
static int wire(unsigned char *buf, const char *name, int name_bytes, uint32_t length)
{
    /* The valid encoding of name "": head, length 1, the NUL, value, ramp. */
    unsigned char valid[64];
    nm_control_t c = {0, 7, NM_CONTROL_T_SET, (char *)"", 0.5, 0.0};
    int size = nm_control_t_encode(valid, 0, sizeof valid, &c), head = size - 16 - 1 - 4;
    memcpy(buf, valid, (size_t)head);
    for (int k = 0; k < 4; k++)
        buf[head + k] = (unsigned char)(length >> (24 - 8 * k));
    memcpy(buf + head + 4, name, (size_t)name_bytes);
    memcpy(buf + head + 4 + name_bytes, valid + size - 16, 16);
    return head + 4 + name_bytes + 16;
}

/* Datagrams that lcm-gen's decoder would take apart unchecked (a length of
 * 0xFFFFFFFF: a memcpy to NULL; 0 or no NUL: reads past the name; a short
 * value: the name leaked): each rejected, with why, before it is decoded. */
static void malformed_datagrams_are_rejected(void **state)
{
    bus *b = *state;
    static unsigned char m[6][256];
    int n[6];
    n[0] = wire(m[0], "u", 2, 0xFFFFFFFFu);
    n[1] = wire(m[1], "", 0, 0);
    n[2] = wire(m[2], "u", 1, 1);        /* no NUL */
    n[3] = wire(m[3], "u\0k", 4, 4);     /* a NUL inside */
    n[4] = wire(m[4], "u", 2, 2) - 3;    /* short */
    n[5] = wire(m[5], "u", 2, 2);        /* well-formed: applied */
    for (int k = 0; k < 6; k++)
        send_raw(&b->L, m[k], n[k]);
    char why[256];
    assert_true(nm__lcm_control_wire(m[5], (size_t)n[5], why, sizeof why));
    run_result r = run_lag(b, 0.2, 1e-3, NULL);
    assert_int_equal(r.st, NM_OK);
    assert_int_equal(b->mem.n_row, 201);
    assert_int_equal(r.stats.rejected, 5);
    assert_int_equal(r.stats.applied, 1);
    const char *want[] = {"its name's length is 4294967295 where 2 bytes are left",
                          "its name's length is 0 where 0 bytes are left",
                          "its name is not one NUL-terminated string",
                          "a message of 44 bytes that is not an nm.control_t",
                          "live: u = 0.5 at t = 0.001 s"};
    notices_have(r.notices, want, sizeof want / sizeof want[0]);
    assert_near(mem_at(&b->mem, 200, 2), 0.5, 0.0);
}

/* A name from the network in a message: one line, no terminal escapes,
 * bounded. */
static void names_are_quoted(void **state)
{
    (void)state;
    char q[4 * 64 + 4], longer[101];
    nm__lcm_quote("a\nb\x1b[2J'\\\xc3\xa9%s", q, sizeof q);
    assert_string_equal(q, "a\\x0ab\\x1b[2J\\x27\\x5c\\xc3\\xa9%s");
    memset(longer, 'z', 100);
    longer[100] = '\0';
    nm__lcm_quote(longer, q, sizeof q);
    assert_int_equal(strlen(q), 64 + 3);
    assert_string_equal(q + 64, "...");
    nm__lcm_quote("\n\n\n", q, 8); /* never past len: room for one escape */
    assert_string_equal(q, "\\x0a");
}

/* The channel is a name, not a pattern: "a(.b" gets the controls sent to
 * "a(.b.control" and not those to "a(Xb.control". */
static void channel_is_literal(void **state)
{
    bus *b = *state;
    char *p = nm__lcm_literal("a(.b*");
    assert_string_equal(p, "a\\(\\.b\\*");
    g_free(p);
    static unsigned char elsewhere[64];
    nm_control_t set4 = {0, 1, NM_CONTROL_T_SET, (char *)"u", 4.0, 0.0};
    int n = nm_control_t_encode(elsewhere, 0, sizeof elsewhere, &set4);
    control_at c[] = {{0.2, NM_CONTROL_T_SET, "u", 3.0, 0.0, 0}};
    b->opt.channel = "a(.b";
    lcm_t *lc = b->lc;
    listener_free(&b->L);
    memset(&b->L, 0, sizeof b->L);
    b->L.lc = lc;
    b->L.sub_frame = nm_frame_t_subscribe(lc, "a\\(\\.b", on_frame, &b->L);
    b->L.sub_schema = nm_schema_t_subscribe(lc, "a\\(\\.b\\.schema", on_schema, &b->L);
    b->L.sub_event = nm_event_t_subscribe(lc, "a\\(\\.b\\.event", on_event, &b->L);
    b->L.controls = c;
    b->L.n_control = 1;
    b->L.control_channel = "a(.b.control";
    send_raw(&b->L, elsewhere, n); /* to a channel the pattern "a(.b" matches */
    b->L.raw_channel = "a(Xb.control";
    run_result r = run_lag(b, 0.4, 1e-3, NULL);
    assert_int_equal(r.st, NM_OK);
    assert_int_equal(b->L.n_frame, 401);
    assert_int_equal(r.stats.applied, 1);
    assert_near(mem_at(&b->mem, 150, 2), 1.0, 0.0);
    assert_near(mem_at(&b->mem, 400, 2), 3.0, 0.0);
}

/* A schema from another run on the channel: warned about once (notice,
 * WARNING event, summary); our own schemas, with our instance, are not. */
static void another_publisher_is_warned(void **state)
{
    bus *b = *state;
    nm_schema_t other;
    memset(&other, 0, sizeof other);
    other.instance = 12345;
    other.model = other.title = other.source = other.nm_version = other.model_hash = other.experiment =
        (char *)"";
    other.frame_channel = other.control_channel = other.event_channel = (char *)"";
    other.named_channel = other.named_type = (char *)"";
    /* One of each (lcm-gen's copy, in on_schema, memcpy's from NULL for none). */
    char *text[1] = {(char *)"v"};
    double num[1] = {0.0};
    other.n = other.n_control = 1;
    other.names = other.units = other.kinds = text;
    other.control_names = other.control_kinds = other.control_units = text;
    other.control_lo = other.control_hi = other.control_value = num;
    static unsigned char buf[512];
    int n = nm_schema_t_encode(buf, 0, sizeof buf, &other);
    assert_true(n > 0);
    send_raw(&b->L, buf, n);
    send_raw(&b->L, buf, n);
    b->L.raw_channel = "nm.lag.schema";
    run_result r = run_lag(b, 0.2, 1e-3, NULL);
    assert_int_equal(r.st, NM_OK);
    const char *w = strstr(r.notices, "warning: live: another simulator (instance 12345, this one is ");
    assert_non_null(w);
    assert_null(strstr(w + strlen("warning: live: another"), "another simulator"));
    int warnings = 0;
    for (int e = 0; e < b->L.n_event; e++)
        if (b->L.events[e].kind == NM_EVENT_T_WARNING) {
            warnings++;
            assert_true(b->L.events[e].instance == b->L.frames[0].instance);
        }
    assert_int_equal(warnings, 1);
    assert_true(b->L.frames[0].instance != 0 && b->L.frames[0].instance != 12345);
    assert_true(b->L.events[0].instance == b->L.frames[0].instance);
    assert_non_null(strstr(b->L.events[b->L.n_event - 1].text, "; 1 other simulator on this channel"));
}

/* A ramp between finite ends as far apart as -1e308 and 1e308 stays finite
 * (to - from overflows). k = 0 first, so that x stays put. */
static void ramp_between_extremes(void **state)
{
    bus *b = *state;
    control_at c[] = {{0.05, NM_CONTROL_T_SET, "k", 0.0, 0.0, 0},
                      {0.1, NM_CONTROL_T_SET, "u", -1e308, 0.0, 0},
                      {0.2, NM_CONTROL_T_SET, "u", 1e308, 0.1, 0}};
    b->L.controls = c;
    b->L.n_control = 3;
    run_result r = run_lag(b, 0.4, 1e-3, NULL);
    assert_int_equal(r.st, NM_OK);
    assert_int_equal(b->mem.n_row, 401);
    for (int i = 0; i < b->mem.n_row; i++)
        assert_true(isfinite(mem_at(&b->mem, i, 2)));
    assert_near(mem_at(&b->mem, 201, 2), -1e308, 0.0);
    assert_near(mem_at(&b->mem, 251, 2), 0.0, 1e293);
    assert_near(mem_at(&b->mem, 301, 2), 1e308, 1e294); /* t a hair before the end */
    assert_near(mem_at(&b->mem, 302, 2), 1e308, 0.0); /* the ramp done */
}

/* A log that cannot be written stops the run with the file, the time and
 * why (/dev/full: at the first flush of its buffer). */
static void log_write_error_stops_the_run(void **state)
{
    (void)state;
    mem_sink mem;
    nm_lcm_sink_options opt;
    memset(&opt, 0, sizeof opt);
    opt.log_path = "/dev/full";
    nm_sim *sim = nm_sim_create(&lag_model);
    nm_sim_set_t_end(sim, 10.0);
    nm_sim_set_sample(sim, 1e-3);
    nm_sink also = mem_sink_of(&mem);
    opt.also = &also;
    nm_lcm_sink *ls;
    char err[256];
    assert_int_equal(nm_lcm_sink_create(&lag_model, &opt, &ls, err, sizeof err), NM_OK);
    assert_string_equal(nm_lcm_sink_error(ls), "");
    nm_sink rows = nm_lcm_sink_rows(ls);
    assert_int_equal(nm_sim_run_live(sim, &rows, NULL), NM_ERR_IO);
    const char *e = nm_lcm_sink_error(ls);
    assert_non_null(strstr(e, "--lcm-log '/dev/full': cannot write at t = "));
    assert_non_null(strstr(e, " s: No space left on device"));
    double t = atof(strstr(e, "t = ") + 4);
    assert_true(t > 0.0 && t < 1.0);
    assert_true(mem.n_row < 1000); /* stopped, not run to 10 s */
    assert_near(mem_at(&mem, mem.n_row - 1, 0), t, 1e-12);
    nm_lcm_sink_destroy(ls);
    nm_sim_destroy(sim);
    mem_free(&mem);
}

/* --lcm-rate: every 10th row a frame, sequence numbers still contiguous. */
static void decimation(void **state)
{
    bus *b = *state;
    b->opt.every = 10;
    b->opt.also_every = 2;
    run_result r = run_lag(b, 1.0, 1e-3, NULL);
    assert_int_equal(r.st, NM_OK);
    assert_int_equal(b->L.n_frame, 101);
    assert_int_equal(b->mem.n_row, 501);
    for (int k = 0; k < b->L.n_frame; k++) {
        assert_int_equal(b->L.frames[k].seq, k);
        assert_near(b->L.frames[k].t, k * 0.01, 1e-12);
    }
    assert_near(b->L.schema->rate, 100.0, 1e-9);
}

/* The lag model with a type of its own: x, k2x, then an array of x and u. */
static const nm_lcm_field lag_named_fields[] = {{0, 0, 0}, {2, 0, 0}, {0, 2, 1}};

static nm_model lag_named(void)
{
    nm_model m = lag_model;
    m.lcm_type = "nm_lag.frame_t";
    m.lcm_fingerprint = UINT64_C(0x0123456789abcdef);
    m.n_lcm_field = 3;
    m.lcm_fields = lag_named_fields;
    return m;
}

typedef struct named_frames {
    int n;
    unsigned char data[64][64];
    int len[64];
} named_frames;

static void on_named(const lcm_recv_buf_t *rbuf, const char *ch, void *user)
{
    named_frames *N = user;
    (void)ch;
    if (N->n < 64 && rbuf->data_size <= 64) {
        memcpy(N->data[N->n], rbuf->data, rbuf->data_size);
        N->len[N->n++] = (int)rbuf->data_size;
    }
}

static double be_double(const unsigned char *p)
{
    double x;
    __double_decode_array(p, 0, 8, &x, 1);
    return x;
}

/* Each frame also as the model's type on nm.lag.named: the fingerprint, the
 * wall clock, t, then the fields' values from the same row (big-endian
 * doubles), NaN for u, which this run does not record; the schema names
 * the type and its channel. */
static void named_frames_on_their_channel(void **state)
{
    bus *b = *state;
    nm_model m = lag_named();
    named_frames N;
    memset(&N, 0, sizeof N);
    lcm_subscription_t *sub = lcm_subscribe(b->lc, "nm\\.lag\\.named", on_named, &N);
    lcm_subscription_set_queue_capacity(sub, 0);
    b->model = &m;
    b->record = "x,k2x";
    int64_t before = g_get_real_time();
    run_result r = run_lag(b, 0.5, 0.1, NULL);
    assert_int_equal(r.st, NM_OK);
    assert_int_equal(N.n, 6);
    assert_int_equal(b->L.n_frame, 6);
    for (int k = 0; k < N.n; k++) {
        const unsigned char *d = N.data[k];
        assert_int_equal(N.len[k], 8 + 8 + 8 + 4 * 8);
        int64_t hash, utime;
        __int64_t_decode_array(d, 0, 8, &hash, 1);
        __int64_t_decode_array(d, 8, 8, &utime, 1);
        assert_true((uint64_t)hash == UINT64_C(0x0123456789abcdef));
        assert_true(utime >= before && utime <= g_get_real_time());
        assert_true(be_double(d + 16) == mem_at(&b->mem, k, 0));
        assert_true(be_double(d + 24) == mem_at(&b->mem, k, 1)); /* x */
        assert_true(be_double(d + 32) == mem_at(&b->mem, k, 2)); /* k2x */
        assert_true(be_double(d + 40) == mem_at(&b->mem, k, 1)); /* x, in the array */
        assert_true(isnan(be_double(d + 48)));                   /* u: not recorded */
    }
    assert_true(mem_at(&b->mem, 5, 1) > 0.6);
    assert_string_equal(b->L.schema->named_type, "nm_lag.frame_t");
    assert_string_equal(b->L.schema->named_channel, "nm.lag.named");
    lcm_unsubscribe(b->lc, sub);
}

/* Without a type of its own, no named frames, and the schema says so. */
static void no_type_no_named_frames(void **state)
{
    bus *b = *state;
    named_frames N;
    memset(&N, 0, sizeof N);
    lcm_subscription_t *sub = lcm_subscribe(b->lc, ".*named", on_named, &N);
    assert_int_equal(run_lag(b, 0.2, 0.1, NULL).st, NM_OK);
    assert_int_equal(b->L.n_frame, 3);
    assert_int_equal(N.n, 0);
    assert_string_equal(b->L.schema->named_type, "");
    assert_string_equal(b->L.schema->named_channel, "");
    lcm_unsubscribe(b->lc, sub);
}

/* A field table that points outside the model's signals is refused at create. */
static void named_fields_out_of_range_are_refused(void **state)
{
    (void)state;
    static const nm_lcm_field bad[] = {{0, 0, 0}, {1, 3, 1}};
    nm_model m = lag_named();
    m.lcm_fields = bad;
    m.n_lcm_field = 2;
    nm_lcm_sink *ls = NULL;
    char err[256];
    assert_int_equal(nm_lcm_sink_create(&m, NULL, &ls, err, sizeof err), NM_ERR_USAGE);
    assert_null(ls);
    assert_string_equal(err,
                        "the model's LCM type nm_lag.frame_t: field 2 is not among its 3 signals");
}

/* The event log: lcm-logger's format, every event stamped in simulation
 * time (us), frames decodable, in order. */
static void event_log_in_simulation_time(void **state)
{
    (void)state;
    char path[] = "/tmp/nm_test_lcm_XXXXXX";
    int fd = mkstemp(path);
    assert_true(fd >= 0);
    mem_sink mem;
    nm_lcm_sink_options opt;
    memset(&opt, 0, sizeof opt);
    opt.log_path = path;
    nm_sim *sim = nm_sim_create(&lag_model);
    nm_sim_set_t_end(sim, 0.5);
    nm_sim_set_sample(sim, 0.01);
    nm_sink also = mem_sink_of(&mem);
    opt.also = &also;
    opt.sample = 0.01;
    nm_lcm_sink *ls;
    char err[256];
    assert_int_equal(nm_lcm_sink_create(&lag_model, &opt, &ls, err, sizeof err), NM_OK);
    nm_sink rows = nm_lcm_sink_rows(ls);
    assert_int_equal(nm_sim_run_live(sim, &rows, NULL), NM_OK);
    nm_lcm_sink_destroy(ls);
    nm_sim_destroy(sim);

    lcm_eventlog_t *log = lcm_eventlog_create(path, "r");
    assert_non_null(log);
    int n_frame = 0, n_schema = 0;
    int64_t last_ts = -1;
    lcm_eventlog_event_t *ev;
    while ((ev = lcm_eventlog_read_next_event(log)) != NULL) {
        assert_true(ev->timestamp >= last_ts);
        last_ts = ev->timestamp;
        if (strcmp(ev->channel, "nm.lag") == 0) {
            nm_frame_t f;
            assert_true(nm_frame_t_decode(ev->data, 0, ev->datalen, &f) == ev->datalen);
            assert_int_equal(f.seq, n_frame);
            assert_true(f.t == mem_at(&mem, n_frame, 0));
            assert_true(f.values[0] == mem_at(&mem, n_frame, 1));
            assert_true(ev->timestamp == llround(f.t * 1e6));
            assert_true(f.utime == ev->timestamp);
            nm_frame_t_decode_cleanup(&f);
            n_frame++;
        } else if (strcmp(ev->channel, "nm.lag.schema") == 0) {
            n_schema++;
        }
        lcm_eventlog_free_event(ev);
    }
    lcm_eventlog_destroy(log);
    assert_int_equal(n_frame, 51);
    assert_int_equal(n_schema, 1);
    assert_int_equal(last_ts, 500000);
    unlink(path);
    mem_free(&mem);
}

/* A bad URL or an unwritable log: an error before anything runs. */
static void bad_url_and_log_fail_at_create(void **state)
{
    (void)state;
    nm_lcm_sink *ls = (nm_lcm_sink *)1;
    char err[512];
    nm_lcm_sink_options opt;
    memset(&opt, 0, sizeof opt);
    opt.url = "nosuchprovider://x";
    assert_int_equal(nm_lcm_sink_create(&lag_model, &opt, &ls, err, sizeof err), NM_ERR_USAGE);
    assert_null(ls);
    assert_string_equal(err, "--lcm: unknown LCM provider in 'nosuchprovider://x'; e.g. "
                        "udpm://239.255.76.67:7667?ttl=0, memq://, file:///tmp/run.log?mode=w");
    opt.url = "udpm://not-an-address:xx"; /* a known provider that liblcm refuses */
    assert_int_equal(nm_lcm_sink_create(&lag_model, &opt, &ls, err, sizeof err), NM_ERR_USAGE);
    assert_non_null(strstr(err, "cannot create an LCM provider for 'udpm://not-an-address:xx'"));
    opt.url = NULL;
    opt.log_path = "/nonexistent/dir/run.lcmlog";
    assert_int_equal(nm_lcm_sink_create(&lag_model, &opt, &ls, err, sizeof err), NM_ERR_IO);
    assert_non_null(strstr(err, "--lcm-log: cannot open '/nonexistent/dir/run.lcmlog'"));
    nm_lcm_sink_destroy(NULL);
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* --realtime 4: 0.4 s simulated in 0.1 s of wall time (within 20 ms), rows
 * paced all along (no row later than 50 ms: a wake-up on a shared machine
 * under ctest -j was 10 ms late once); a factor no machine reaches reports
 * overruns. */
static void realtime_pacing_and_overruns(void **state)
{
    bus *b = *state;
    b->opt.realtime = 4.0;
    double t0 = now_s();
    run_result r = run_lag(b, 0.4, 1e-3, NULL);
    double wall = now_s() - t0;
    assert_int_equal(r.st, NM_OK);
    assert_near(wall, 0.1, 0.02);
    assert_near(r.stats.wall, 0.1, 0.01);
    assert_true(r.stats.max_lag < 0.05);
    listener_free(&b->L);
    mem_free(&b->mem);

    listen(&b->L, b->lc);
    b->opt.realtime = 1e8; /* 10000 rows in 0.1 ms */
    r = run_lag(b, 10.0, 1e-3, NULL);
    assert_int_equal(r.st, NM_OK);
    assert_true(r.stats.overruns > 0);
    assert_true(r.stats.max_lag > 1e-3);
    assert_true(b->L.frames[b->L.n_frame - 1].overruns == r.stats.overruns);
    assert_true(b->L.frames[b->L.n_frame - 1].lag > 1e-3);
    assert_true(b->L.events[b->L.n_event - 1].overruns == r.stats.overruns);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup_teardown(memq_frames_equal_rows, bus_open, bus_close),
        cmocka_unit_test_setup_teardown(live_input_changes_the_trajectory, bus_open, bus_close),
        cmocka_unit_test_setup_teardown(live_param_and_release, bus_open, bus_close),
        cmocka_unit_test_setup_teardown(live_ramp, bus_open, bus_close),
        cmocka_unit_test_setup_teardown(bad_controls_are_reported_and_ignored, bus_open, bus_close),
        cmocka_unit_test_setup_teardown(malformed_datagrams_are_rejected, bus_open, bus_close),
        cmocka_unit_test(names_are_quoted),
        cmocka_unit_test_setup_teardown(channel_is_literal, bus_open, bus_close),
        cmocka_unit_test_setup_teardown(another_publisher_is_warned, bus_open, bus_close),
        cmocka_unit_test_setup_teardown(ramp_between_extremes, bus_open, bus_close),
        cmocka_unit_test(log_write_error_stops_the_run),
        cmocka_unit_test_setup_teardown(decimation, bus_open, bus_close),
        cmocka_unit_test(event_log_in_simulation_time),
        cmocka_unit_test_setup_teardown(named_frames_on_their_channel, bus_open, bus_close),
        cmocka_unit_test_setup_teardown(no_type_no_named_frames, bus_open, bus_close),
        cmocka_unit_test(named_fields_out_of_range_are_refused),
        cmocka_unit_test(bad_url_and_log_fail_at_create),
        cmocka_unit_test_setup_teardown(realtime_pacing_and_overruns, bus_open, bus_close),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
