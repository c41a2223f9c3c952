/* The hand-written models of test_models.h, as the compiler would emit them. */
#include <math.h>
#include <stddef.h>

#include "test_models.h"

/* ---------------------------------------------------------- unit table */

#define DIM(m, kg, s, A) {m, kg, s, A, 0, 0, 0}
/* A part of the compiler's table (units.py); 1: takes a prefix. */
const nm_unit_symbol nm_test_units[] = {
    {"m", 1.0, DIM(1, 0, 0, 0), 1},
    {"g", 1e-3, DIM(0, 1, 0, 0), 1},
    {"kg", 1.0, DIM(0, 1, 0, 0), 0},
    {"s", 1.0, DIM(0, 0, 1, 0), 1},
    {"A", 1.0, DIM(0, 0, 0, 1), 1},
    {"N", 1.0, DIM(1, 1, -2, 0), 1},
    {"Pa", 1.0, DIM(-1, 1, -2, 0), 1},
    {"J", 1.0, DIM(2, 1, -2, 0), 1},
    {"W", 1.0, DIM(2, 1, -3, 0), 1},
    {"V", 1.0, DIM(2, 1, -3, -1), 1},
    {"Hz", 1.0, DIM(0, 0, -1, 0), 1},
    {"rad", 1.0, DIM(0, 0, 0, 0), 1},
    {"deg", 0.017453292519943295, DIM(0, 0, 0, 0), 0},
    {"pps", 1.0, DIM(0, 0, -1, 0), 0},
};
const int nm_test_n_units = (int)(sizeof nm_test_units / sizeof nm_test_units[0]);

const nm_unit_prefix nm_test_prefixes[] = {
    {"p", 1e-12}, {"n", 1e-9}, {"u", 1e-6}, {"\xc2\xb5", 1e-6}, {"\xce\xbc", 1e-6},
    {"m", 1e-3},  {"c", 1e-2},  {"k", 1e3},  {"M", 1e6},  {"G", 1e9},
};
const int nm_test_n_prefixes = (int)(sizeof nm_test_prefixes / sizeof nm_test_prefixes[0]);

static const nm_dim_name test_dim_names[] = {
    {DIM(1, 0, 0, 0), "m", "length"},
    {DIM(0, 0, 1, 0), "s", "time"},
    {DIM(0, 0, -1, 0), "1/s", "frequency"},
    {DIM(2, 1, -2, 0), "N*m", "torque or energy"},
};

#define UNIT_TABLE                                                                     \
    .n_unit_symbol = (int)(sizeof nm_test_units / sizeof nm_test_units[0]),            \
    .unit_symbols = nm_test_units,                                                     \
    .n_unit_prefix = (int)(sizeof nm_test_prefixes / sizeof nm_test_prefixes[0]),      \
    .unit_prefixes = nm_test_prefixes,                                                 \
    .n_dim_name = (int)(sizeof test_dim_names / sizeof test_dim_names[0]),             \
    .dim_names = test_dim_names

static double no_break(const nm_eval *ev, double t, const unsigned char *need)
{
    (void)need;
    (void)ev;
    (void)t;
    return HUGE_VAL;
}

/* ---------------------------------------------------------------- decay */

static const nm_param_info decay_params[] = {
    {"k", "1/s", DIM(0, 0, -1, 0), 0.0, HUGE_VAL, "decay rate", "decay.nm:3", 0, 0, 0, 0, 0, NULL, 0},
};
static const nm_signal_info decay_signals[] = {
    {"x", "1", NM_SIGNAL_STATE, "decay.nm:7", 0, 0, 0, 0, 0, NULL, 0},
};

static void decay_defaults(double *p, const unsigned char *given)
{
    if (!given[0])
        p[0] = 2.0;
}

static void decay_initial(const nm_eval *ev, double *x0)
{
    (void)ev;
    x0[0] = 1.0;
}

static int decay_rhs(const nm_eval *ev, double t, const double *x, double *dx)
{
    (void)t;
    dx[0] = -ev->p[0] * x[0];
    return 0;
}

static void decay_signals_at(const nm_eval *ev, double t, const double *x, double *y)
{
    (void)ev;
    (void)t;
    y[0] = x[0];
}

const nm_model nm_test_decay = {
    .abi = NM_ABI_VERSION,
    .name = "decay", .title = "Exponential decay", .source = "decay.nm",
    .n_state = 1, .n_param = 1, .n_input = 0, .n_signal = 1, .n_output = 0, .n_experiment = 0,
    .params = decay_params, .signals = decay_signals, .outputs = NULL, .experiments = NULL,
    UNIT_TABLE,
    .param_defaults = decay_defaults, .initial = decay_initial, .rhs = decay_rhs,
    .signals_at = decay_signals_at, .next_break = no_break,
};

/* ----------------------------------------------------------------- step */

static const nm_signal_info step_signals[] = {
    {"x", "1", NM_SIGNAL_STATE, "step.nm:5", 0, 0, 0, 0, 0, NULL, 0},
    {"z", "1", NM_SIGNAL_STATE, "step.nm:6", 0, 0, 0, 0, 0, NULL, 0},
    {"u", "1", NM_SIGNAL_INPUT, "step.nm:3", 0, 0, 0, 0, 0, NULL, 0},
    {"w", "1", NM_SIGNAL_INPUT, "step.nm:4", 0, 0, 0, 0, 0, NULL, 0},
};
static const int step_outputs[] = {0, 1, 2, 3};

static void step_defaults(double *p, const unsigned char *given)
{
    (void)p;
    (void)given;
}

static void step_initial(const nm_eval *ev, double *x0)
{
    (void)ev;
    x0[0] = 0.0;
    x0[1] = 0.0;
}

static void step_inputs(const nm_eval *ev, double t, double *u, double *w)
{
    *u = nm_step(ev, t, 0.5, 1.0);
    *w = nm_pulse(ev, t, 0.2, 0.1, 3.0);
}

static int step_rhs(const nm_eval *ev, double t, const double *x, double *dx)
{
    double u, w;
    (void)x;
    step_inputs(ev, t, &u, &w);
    dx[0] = u;
    dx[1] = w;
    return 0;
}

static void step_signals_at(const nm_eval *ev, double t, const double *x, double *y)
{
    y[0] = x[0];
    y[1] = x[1];
    step_inputs(ev, t, &y[2], &y[3]);
}

static double step_next_break(const nm_eval *ev, double t, const unsigned char *need)
{
    (void)need;
    double best = HUGE_VAL;
    (void)ev;
    best = nm_break_at(t, 0.5, best);
    best = nm_break_at(t, 0.2, best);
    best = nm_break_at(t, 0.2 + 0.1, best);
    return best;
}

const nm_model nm_test_step = {
    .abi = NM_ABI_VERSION,
    .name = "step", .title = "Integrated step and pulse", .source = "step.nm",
    .n_state = 2, .n_param = 0, .n_input = 2, .n_signal = 4, .n_output = 4, .n_experiment = 0,
    .params = NULL, .signals = step_signals, .outputs = step_outputs, .experiments = NULL,
    UNIT_TABLE,
    .param_defaults = step_defaults, .initial = step_initial, .rhs = step_rhs,
    .signals_at = step_signals_at, .next_break = step_next_break,
};

/* --------------------------------------------------------------- blowup */

static const nm_signal_info blowup_signals[] = {
    {"x", "1", NM_SIGNAL_STATE, "blowup.nm:3", 0, 0, 0, 0, 0, NULL, 0},
    {"y", "1", NM_SIGNAL_STATE, "blowup.nm:4", 0, 0, 0, 0, 0, NULL, 0},
};

static void blowup_initial(const nm_eval *ev, double *x0)
{
    (void)ev;
    x0[0] = 1.0;
    x0[1] = 1.0;
}

static int blowup_rhs(const nm_eval *ev, double t, const double *x, double *dx)
{
    (void)ev;
    (void)t;
    dx[0] = x[0] * x[0];
    dx[1] = -x[1];
    return 0;
}

static void blowup_signals_at(const nm_eval *ev, double t, const double *x, double *y)
{
    (void)ev;
    (void)t;
    y[0] = x[0];
    y[1] = x[1];
}

const nm_model nm_test_blowup = {
    .abi = NM_ABI_VERSION,
    .name = "blowup", .title = "x' = x^2", .source = "blowup.nm",
    .n_state = 2, .n_param = 0, .n_input = 0, .n_signal = 2, .n_output = 0, .n_experiment = 0,
    .params = NULL, .signals = blowup_signals, .outputs = NULL, .experiments = NULL,
    UNIT_TABLE,
    .param_defaults = step_defaults, .initial = blowup_initial, .rhs = blowup_rhs,
    .signals_at = blowup_signals_at, .next_break = no_break,
};

/* ------------------------------------------------------------- pendulum */

enum { P_m, P_L, P_g, P_Kp, P_Kd, P_tau, P_Kp_total, N_PARAM };

static const nm_param_info pendulum_params[] = {
    {"m", "kg", DIM(0, 1, 0, 0), 0.0, HUGE_VAL, "", "pendulum.nm:3", 0, 0, 0, 0, 0, NULL, 0},
    {"L", "m", DIM(1, 0, 0, 0), 0.0, HUGE_VAL, "", "pendulum.nm:4", 0, 0, 0, 0, 0, NULL, 0},
    {"g", "m/s^2", DIM(1, 0, -2, 0), -HUGE_VAL, HUGE_VAL, "", "pendulum.nm:5", 0, 0, 0, 0, 0, NULL, 0},
    {"Kp", "N*m/rad", DIM(2, 1, -2, 0), 0.0, 3000.0, "reflex stiffness", "pendulum.nm:6", 0, 0, 0, 0, 0, NULL, 0},
    {"Kd", "N*m*s/rad", DIM(2, 1, -1, 0), 0.0, 1000.0, "", "pendulum.nm:7", 0, 0, 0, 0, 0, NULL, 0},
    {"tau", "s", DIM(0, 0, 1, 0), 0.0, 1.0, "loop delay", "pendulum.nm:8", 0, 0, 0, 0, 0, "ms", 1e-3},
    {"Kp_total", "N*m/rad", DIM(2, 1, -2, 0), -HUGE_VAL, HUGE_VAL, "Kp plus gravity",
     "pendulum.nm:9", 0, 0, 0, 0, 0, NULL, 0},
};

static const nm_signal_info pendulum_signals[] = {
    {"theta", "rad", NM_SIGNAL_STATE, "pendulum.nm:13", 0, 0, 0, 0, 0, NULL, 0},
    {"omega", "rad/s", NM_SIGNAL_STATE, "pendulum.nm:14", 0, 0, 0, 0, 0, NULL, 0},
    {"push", "N*m", NM_SIGNAL_INPUT, "pendulum.nm:11", 0, 0, 0, 0, 0, NULL, 0},
    {"reflex", "N*m", NM_SIGNAL_LET, "pendulum.nm:16", 0, 0, 0, 0, 0, NULL, 0},
};
static const int pendulum_outputs[] = {0, 3};

static const nm_setting push_recovery_set[] = {{P_tau, 0.04}};
static const int push_recovery_record[] = {0, 2, 3};
static const nm_setting slow_set[] = {{P_tau, 0.04}, {P_Kp, 600.0}};
static const nm_setting quiet_set[] = {{P_Kd, 100.0}};

static const nm_experiment pendulum_experiments[] = {
    {"push_recovery", NULL, 3.0, 1e-3, 1, push_recovery_set, 3, push_recovery_record},
    {"slow", "push_recovery", 3.0, 1e-3, 2, slow_set, 3, push_recovery_record},
    {"quiet", NULL, 2.0, 0.01, 1, quiet_set, 0, NULL},
};

static void pendulum_defaults(double *p, const unsigned char *given)
{
    if (!given[P_m]) p[P_m] = 70.0;
    if (!given[P_L]) p[P_L] = 0.9;
    if (!given[P_g]) p[P_g] = 9.81;
    if (!given[P_Kp]) p[P_Kp] = 1200.0;
    if (!given[P_Kd]) p[P_Kd] = 300.0;
    if (!given[P_tau]) p[P_tau] = 0.035;
    if (!given[P_Kp_total]) p[P_Kp_total] = p[P_Kp] - p[P_m] * p[P_g] * p[P_L];
}

static void pendulum_initial(const nm_eval *ev, double *x0)
{
    (void)ev;
    x0[0] = 0.02;
    x0[1] = 0.0;
}

static double pendulum_push(const nm_eval *ev, double t)
{
    return ev->experiment == 0 || ev->experiment == 1 ? nm_pulse(ev, t, 0.5, 0.1, 40.0) : 0.0;
}

static int pendulum_rhs(const nm_eval *ev, double t, const double *x, double *dx)
{
    const double *p = ev->p;
    double reflex = -p[P_Kp] * x[0] - p[P_Kd] * x[1];
    dx[0] = x[1];
    dx[1] = (p[P_m] * p[P_g] * p[P_L] * sin(x[0]) + reflex + pendulum_push(ev, t))
            / (p[P_m] * p[P_L] * p[P_L]);
    return 0;
}

static void pendulum_signals_at(const nm_eval *ev, double t, const double *x, double *y)
{
    y[0] = x[0];
    y[1] = x[1];
    y[2] = pendulum_push(ev, t);
    y[3] = -ev->p[P_Kp] * x[0] - ev->p[P_Kd] * x[1];
}

static double pendulum_next_break(const nm_eval *ev, double t, const unsigned char *need)
{
    (void)need;
    double best = HUGE_VAL;
    if (ev->experiment == 0 || ev->experiment == 1) {
        best = nm_break_at(t, 0.5, best);
        best = nm_break_at(t, 0.6, best);
    }
    return best;
}

const nm_model nm_test_pendulum = {
    .abi = NM_ABI_VERSION,
    .name = "pendulum_reflex", .title = "Inverted pendulum held by a stretch reflex",
    .source = "pendulum.nm",
    .n_state = 2, .n_param = N_PARAM, .n_input = 1, .n_signal = 4, .n_output = 2,
    .n_experiment = 3,
    .params = pendulum_params, .signals = pendulum_signals, .outputs = pendulum_outputs,
    .experiments = pendulum_experiments,
    UNIT_TABLE,
    .param_defaults = pendulum_defaults, .initial = pendulum_initial, .rhs = pendulum_rhs,
    .signals_at = pendulum_signals_at, .next_break = pendulum_next_break,
    .nm_version = "0.8.0", .hash = "sha256:0123456789abcdef",
};

/* ------------------------------------------------------------ stateless */

static const nm_signal_info stateless_signals[] = {
    {"y", "1", NM_SIGNAL_OUTPUT, "stateless.nm:2", 0, 0, 0, 0, 0, NULL, 0},
};
static const int stateless_outputs[] = {0};

static void stateless_signals_at(const nm_eval *ev, double t, const double *x, double *y)
{
    (void)ev;
    (void)x;
    y[0] = nm_ramp(t, 0.2, 0.6, 0.0, 1.0);
}

const nm_model nm_test_stateless = {
    .abi = NM_ABI_VERSION,
    .name = "stateless", .title = "", .source = "stateless.nm",
    .n_state = 0, .n_param = 0, .n_input = 0, .n_signal = 1, .n_output = 1, .n_experiment = 0,
    .params = NULL, .signals = stateless_signals, .outputs = stateless_outputs,
    .experiments = NULL, UNIT_TABLE,
    .param_defaults = step_defaults, .initial = NULL, .rhs = NULL,
    .signals_at = stateless_signals_at, .next_break = no_break,
};
