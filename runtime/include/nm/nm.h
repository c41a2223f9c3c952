/*
 * nm runtime (libnmrt) — public interface.
 *
 * Two audiences read this header:
 *  - generated model code (from `nmc compile`), which fills one nm_model
 *    descriptor and calls the stimulus helpers below from its equations;
 *  - programs that drive a simulation (the generated simulator's nm_main,
 *    tests, later the optimiser), through the opaque nm_sim handle.
 *
 * Conventions: every value is SI. Status codes are nm_status (0 = success,
 * negative = failure); a failing call leaves a one-line reason on the handle
 * (nm_sim_error). The library never calls exit() and keeps no global
 * mutable state; only nm_main turns a status into an exit code.
 */
#ifndef NM_NM_H
#define NM_NM_H

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ---------------------------------------------------------------- status */

typedef enum nm_status {
    NM_OK = 0,
    NM_ERR_USAGE = -1,   /* bad flag or malformed argument */
    NM_ERR_NAME = -2,    /* unknown param, signal, experiment or variant */
    NM_ERR_BOUNDS = -3,  /* value outside a param's declared bounds */
    NM_ERR_UNIT = -4,    /* unknown unit or wrong dimension */
    NM_ERR_SOLVER = -5,  /* CVODE failed; message names time and reason */
    NM_ERR_IO = -6,      /* file could not be opened or written */
    NM_ERR_MEMORY = -7   /* allocation failed */
} nm_status;

/** Short constant name of a status ("NM_ERR_BOUNDS"); never NULL. */
const char *nm_status_str(nm_status status);

/* ------------------------------------------------------- units (for --set) */
/* The unit table is the compiler's (units.py), written into every model, so
 * that --set reads exactly the units a .nm file may use. */

/** Exponents of the SI base units m, kg, s, A, K, mol, cd. */
#define NM_NDIM 7

/** A unit symbol the simulator accepts in --set values (e.g. "N"). */
typedef struct nm_unit_symbol {
    const char *symbol;
    double scale;            /* SI value of one of this unit */
    double dim[NM_NDIM];
    int prefixable;          /* 1: takes a prefix ("mm", "kN"); 0: only whole ("min", "pps") */
} nm_unit_symbol;

/** A decimal prefix the simulator accepts in front of a symbol ("m", "k"). */
typedef struct nm_unit_prefix {
    const char *prefix;
    double scale;
} nm_unit_prefix;

/** The name of a common dimension, for messages: "N/m (stiffness)". */
typedef struct nm_dim_name {
    double dim[NM_NDIM];
    const char *unit;        /* its SI unit as the compiler writes it ("N/m") */
    const char *name;        /* "stiffness" */
} nm_dim_name;

/* ------------------------------------------------------- model descriptor */

/** A parameter, overridable at run time. */
typedef struct nm_param_info {
    const char *name;        /* as in the .nm file ("Kp", "Ia.gain") */
    const char *unit;        /* SI unit of the value, e.g. "N*m/rad" or "1" */
    double dim[NM_NDIM];     /* its dimension, checked against --set units */
    double lo, hi;           /* declared bounds (SI); -HUGE_VAL/HUGE_VAL if none */
    const char *doc;         /* doc string, "" if none */
    const char *where;       /* "file.nm:LINE" of its declaration */
    /* Arrays of instances (pool = unit[N](...)): the generated table has one
     * row for an array's param, count = N, standing for the N params
     * "pool[0].thr" ... (the index goes after the first split characters of
     * "pool.thr"); element k is params[first + k * stride] (an instance's
     * values lie together). count 0: one param, at first. The runtime
     * expands such rows (nm_sim_model): each element's row keeps these
     * fields and has its element. */
    int count, split, first, stride, element;
    /* The unit its declaration is written in, for people (--list, messages,
     * analyses): the text as written ("pps/nA", "ms") and the SI value of one
     * of it, so that the value shown is SI / decl_scale. Without a declared
     * unit the SI one and 1; NULL or 0 (hand-written tables): the SI unit. */
    const char *decl_unit;
    double decl_scale;
} nm_param_info;

/** What a signal is; states come first in nm_model.signals. */
typedef enum nm_signal_kind {
    NM_SIGNAL_STATE = 0,
    NM_SIGNAL_INPUT = 1,
    NM_SIGNAL_LET = 2,
    NM_SIGNAL_OUTPUT = 3
} nm_signal_kind;

/** A named quantity that can be recorded. */
typedef struct nm_signal_info {
    const char *name;
    const char *unit;        /* SI unit text, e.g. "rad/s" */
    nm_signal_kind kind;
    const char *where;       /* "file.nm:LINE" of its declaration */
    int count, split, first, stride, element; /* as for nm_param_info */
    const char *decl_unit;   /* as for nm_param_info: a state's `: mV`, an input's unit */
    double decl_scale;
} nm_signal_info;

/** One `set NAME = VALUE` of an experiment. */
typedef struct nm_setting {
    int param;               /* index into nm_model.params */
    double value;            /* SI */
} nm_setting;

/** An experiment or a variant (already merged with its base experiment). */
typedef struct nm_experiment {
    const char *name;
    const char *base;        /* for a variant: its base experiment; else NULL */
    double duration;         /* s */
    double sample;           /* s */
    int n_set;
    const nm_setting *set;
    int n_record;
    const int *record;       /* indices into nm_model.signals */
} nm_experiment;

/** What an optimise block minimises. */
typedef enum nm_objective {
    NM_OBJ_MRE = 0,          /* max real part of the eigenvalues at equilibrium (Padé) */
    NM_OBJ_INTEGRAL = 1,     /* integral of a signal over an experiment (trapezoid on samples) */
    NM_OBJ_MAX = 2,          /* its largest value */
    NM_OBJ_FINAL = 3,        /* its value at the end */
    NM_OBJ_FIT = 4           /* sum of squared differences to recorded data */
} nm_objective;

/** An optimise block of the model. */
typedef struct nm_optimisation {
    const char *name;
    int n_vary;
    const int *vary;         /* param indices */
    const double *lo, *hi;   /* their bounds (SI) */
    nm_objective objective;
    int experiment;          /* index into experiments; -1 for mre */
    int signal;              /* the signal integrated, maximised, ... or fitted; -1 for mre */
    int n_data;
    const double *data_t, *data_v; /* fit: the recorded data */
    int pade_order;          /* delays in the linear analysis */
    const char *algorithm;   /* "global", "local" or an NLopt name */
    int maxeval;
    double maxtime;          /* s of wall time, 0: none */
    unsigned seed;
    int starts;              /* independent random starts */
    int has_constraint;      /* subject to: sign * (value - constraint) < 0, where value */
    double constraint;       /* is the MRE or, at the equilibrium, a signal */
    int constraint_signal;   /* that signal, -1: the MRE */
    double constraint_sign;  /* 1 for <, -1 for > */
} nm_optimisation;

/**
 * What the generated equations see besides t and x: the parameter values,
 * which experiment's input bindings are active, and the start of the current
 * continuity segment (stimuli decide which side of a jump they are on from
 * t_seg, so the solver never straddles one: see nm_step).
 */
typedef struct nm_eval {
    const double *p;         /* n_param values, SI */
    int experiment;          /* index into nm_model.experiments, -1: input defaults */
    double t_seg;            /* start of the current segment between breakpoints */
    struct nm_delay_line *delays; /* the runtime's delay state (nm_delayed); NULL: none */
    const double *input_override; /* n_input values set live (NaN: not set); NULL: none */
    struct nm_stim_check *check; /* the runtime's: where nm_break_* report bad stimulus
                                    arguments; NULL: unchecked */
} nm_eval;

/** One delay(x, T) of the model, for messages and the delay audit. */
typedef struct nm_delay_info {
    const char *text;        /* as written, e.g. "delay(theta, tau)" */
    const char *where;       /* "file.nm:LINE" */
    int has_history;         /* 1: delay_history gives x before t = 0; 0: x(0) */
    int n_inner;             /* delays evaluated within x (x = f(delay(y, T2))) */
    const int *inner;        /* their indices; the nesting has no cycles */
    double scale;            /* typical magnitude of x (SI): scales a Padé state's atol */
    int jumps;               /* x depends on stimuli or inputs with no state in between,
                                so their corners + T are breakpoints */
    int n_states;            /* the states x reads (its inner delays' too): the past is */
    const int *states;       /* interpolated for these only; NULL: all states */
    /* A delay of an array (count N > 0) is N delays, one per element; element
     * k reads state states[j] + k * state_stride[j] and inner delay inner[j]
     * + k * inner_stride[j] (a NULL stride: 0). Expanded by the runtime. */
    int count;
    const int *inner_stride;
    const int *state_stride;
    /* The states x reads itself, not through an inner delay (element k:
     * own[j] + k * own_stride[j]): exact delays interpolate these, and an
     * inner delay's only where its T is 0 at run time. */
    int n_own;
    const int *own;
    const int *own_stride;
    /* 1 + the index of the first delay of the same x and history, 0 if
     * none (arrays: 0): where their T are equal at run time, exact delays
     * look one value up for both. */
    int alias;
    /* jumps: the stimuli whose corners + T are breakpoints (next_break's
     * need: those of the inputs x reads, and the equations' own if x names
     * one); NULL: all. */
    const unsigned char *breaks;
} nm_delay_info;

/** The states one state's derivative reads, as the compiler found them (the
 * pattern of the Jacobian, a superset of its nonzeros): element k of an
 * array's state reads states[j] + k * stride[j]. */
typedef struct nm_jac_row {
    int n;
    const int *states;
    const int *stride;       /* NULL: all 0 */
} nm_jac_row;

/** A field of the model's own LCM type (nm_model.lcm_type) after its utime
 * and t: signal first, or (count > 0) the array of signals first + k *
 * stride, k < count. */
typedef struct nm_lcm_field {
    int first, count, stride;
} nm_lcm_field;

/** The layout of nm_model (and of the generated code that fills it): a model
 * is run only by a runtime of the same version. Raised with any change to
 * nm_model or to what generated code may call. */
#define NM_ABI_VERSION 13

/** The model, filled in by generated code. Signals: states, inputs, lets, outputs. */
typedef struct nm_model {
    int abi;                 /* NM_ABI_VERSION of the header it was compiled against */
    const char *name;
    const char *title;
    const char *source;      /* the .nm file it was generated from */
    int n_state, n_param, n_input, n_signal, n_output, n_experiment;
    const nm_param_info *params;
    const nm_signal_info *signals;
    const int *outputs;      /* n_output indices into signals: the declared outputs */
    const nm_experiment *experiments;
    /** Typical magnitude of each state (SI, from its declared unit), or NULL
     * for all 1: a state's absolute tolerance is atol times its scale, so
     * --atol means the same for a current in nA as for a force in N. */
    const double *state_scale;
    int n_unit_symbol;
    const nm_unit_symbol *unit_symbols;
    int n_unit_prefix;
    const nm_unit_prefix *unit_prefixes;
    int n_dim_name;
    const nm_dim_name *dim_names;

    /** Fill p[i] for every param with given[i] == 0, in dependency order. */
    void (*param_defaults)(double *p, const unsigned char *given);
    /** Initial state x0 (n_state values). */
    void (*initial)(const nm_eval *ev, double *x0);
    /** dx = f(t, x); returns 0 (a non-finite dx is caught by the runtime). */
    int (*rhs)(const nm_eval *ev, double t, const double *x, double *dx);
    /** y[0..n_signal) = every signal at (t, x). */
    void (*signals_at)(const nm_eval *ev, double t, const double *x, double *y);
    /** The first corner strictly after t of the stimuli need names, or
     * HUGE_VAL: need NULL for all, else need[k] (k < n_input) for those
     * bound to input k, need[n_input] for those the equations name
     * themselves (tables and sampled states' periods too). */
    double (*next_break)(const nm_eval *ev, double t, const unsigned char *need);

    /* Delays (n_delay == 0: all NULL). Each delay(x, T) in the equations is
     * nm_delayed(ev, i, t, x); the runtime keeps x's history or Padé states. */
    int n_delay;
    const nm_delay_info *delays;
    /** T[i] of every delay from the params (s); constant during a run. */
    void (*delay_times)(const double *p, double *T);
    /** The delayed quantity x of delay i, evaluated at (t, x). */
    double (*delay_source)(const nm_eval *ev, int i, double t, const double *x);
    /** Delay i's history: its value at a time t < 0 (only if has_history). */
    double (*delay_history)(const nm_eval *ev, int i, double t);

    int n_optimisation;
    const nm_optimisation *optimisations;

    /* The rows of params, signals and delays as generated: fewer than
     * n_param, n_signal, n_delay when arrays are written one row each (see
     * nm_param_info). The model a simulation runs (nm_sim_model) has one row
     * per element: its n_*_row equal n_param, n_signal, n_delay. state_scale
     * is per state row. */
    int n_param_row, n_signal_row, n_delay_row;
    int expanded;            /* 1: the runtime's expansion (generated code leaves it 0) */
    /* The Jacobian's pattern, one row per state row of the generated tables
     * (in order); NULL: unknown (the solver's matrix is dense). */
    const nm_jac_row *jac_rows;
    /** The Jacobian d(x')/dx by the compiler's derivatives, each delayed
     * value history (a delay of 0: its quantity now) (NULL: none; the
     * solver takes differences):
     * J[k] = d dx[jac_entry_row[k]] / d x[jac_entry_col[k]], k < n_jac, at
     * (t, x); returns 0. Models without arrays only. */
    int n_jac;
    const int *jac_entry_row, *jac_entry_col;
    int (*jacobian)(const nm_eval *ev, double t, const double *x, double *J);

    /* Sampled states (n_sampled == 0: all NULL): states held between their
     * sample times k * T (k >= 1), where they take their next values; their
     * derivatives are 0. sampled_states: their indices in x. */
    int n_sampled;
    const int *sampled_states;
    /** T[i] of each sampled state from the params (s). */
    void (*sample_periods)(const double *p, double *T);
    /** next[i]: the value sampled state i takes at a sample time t, from (t, x). */
    void (*sample_next)(const nm_eval *ev, double t, const double *x, double *next);

    /* Provenance, named by every output (CSV, JSON, LCM schema, --version). */
    const char *nm_version;  /* the nmc version that generated the model ("0.8.0") */
    /** "sha256:" and 64 hex digits: the SHA-256 of the generated C with these
     * two strings left out, so it covers all the model is (its .nm file, the
     * files it uses, std library, tables and data embedded; only base names
     * of files appear) and changes with it, not with the machine or path. */
    const char *hash;

    /* The model's own LCM type, written by nmc as lcm-gen input (MODEL.lcm):
     * int64_t utime, double t, then the fields, each a double or a fixed
     * array of doubles. The LCM sink publishes it on <frame channel>.named
     * next to nm.frame_t (NULL: it does not). */
    const char *lcm_type;        /* "nm_MODEL.frame_t" */
    uint64_t lcm_fingerprint;    /* lcm-gen's fingerprint of the type */
    int n_lcm_field;
    const nm_lcm_field *lcm_fields;

    /** With delays: d(x', s)/d(x, v), the right-hand side (rows < n_state)
     * and each delay's quantity s_i (row n_state + i) by the states (columns
     * < n_state) and the delayed values v_i (column n_state + i) as
     * variables of their own: J[k] is entry (jac_dv_row[k], jac_dv_col[k]).
     * The runtime composes it with the Padé filters (NULL: differences). */
    int n_jac_dv;
    const int *jac_dv_row, *jac_dv_col;
    int (*jacobian_dv)(const nm_eval *ev, double t, const double *x, double *J);

    /* Some signals only (signals_some NULL: signals_at for all). The lets
     * are counted as generated (n_let: an array's let is one), internal
     * ones too: let k's value reads lets let_reads[let_reads_at[k] ..
     * let_reads_at[k + 1]) (let_reads NULL: none does); signal_let[j] is
     * the let that signal row j is (each element's, in the model a
     * simulation runs), -1 for a state or an input. */
    int n_let;
    const int *let_reads_at, *let_reads;
    const int *signal_let;
    /** As signals_at, for every state and input and the lets marked in
     * need[0..n_let) (the runtime closes the mark over let_reads); the
     * other lets' entries of y are left as they are. */
    void (*signals_some)(const nm_eval *ev, double t, const double *x, double *y,
                         const unsigned char *need);
} nm_model;

/** libnmrt's own version ("0.8.0"), to compare with a model's nm_version. */
const char *nm_runtime_version(void);

/* ----------------------------------------------- stimuli (for generated code) */

/** amp for t >= t0, else 0; the side of the jump is taken from ev->t_seg. */
double nm_step(const nm_eval *ev, double t, double t0, double amp);
/** amp for t0 <= t < t0 + width, else 0. */
double nm_pulse(const nm_eval *ev, double t, double t0, double width, double amp);
/** from before t0, to after t1, linear in between. */
double nm_ramp(double t, double t0, double t1, double from, double to);
/** amp * sin(2 pi freq t + phase). */
double nm_sine(double t, double freq, double amp, double phase);
/** Gaussian noise of standard deviation sd, held for dt; a pure function of (seed, hold index). */
double nm_noise(const nm_eval *ev, double t, double sd, double dt, double seed);

/** min(best, the first multiple k * T (k >= 1) of the sample period T after t). */
double nm_break_every(double best, double t, double T);

/* ------------------------------------------- special functions (special.c) */

/** The regularised incomplete gamma functions P(a, x) = gamma(a, x) / Gamma(a)
 * (lower) and Q(a, x) = 1 - P(a, x) (upper), as SciPy's gammainc and
 * gammaincc; NaN outside a > 0, x >= 0. */
double nm_gammainc(double a, double x);
double nm_gammaincc(double a, double x);
/** dP(a, x)/dx = x^(a-1) e^(-x) / Gamma(a) (0 at x = 0 for a > 1, inf for a < 1). */
double nm_gammainc_dx(double a, double x);
/** The x with P(a, x) = p (SciPy's gammaincinv), for 0 <= p < 1; else NaN. */
double nm_gammaincinv(double a, double p);

/* ------------------------------------------------------ integer powers */

/** x^k for a whole k by products, without libm's pow: generated code's x^k
 * and pow(x, k) where k is a whole number with |k| <= 8 written in the
 * model (emit_c.py's MAX_POWI), in its values and its derived Jacobian.
 * At most 4 products (x^8: 3 squarings), then 1 / x^|k| for k < 0: within
 * (|k| - 1) 2^-53 (k > 0) or |k| 2^-53 (k < 0) of x^k relatively, to first
 * order, i.e. at most that many ulp; pow is within 0.52 ulp (glibc), so the
 * two may differ by a few ulp (test_powi.c: at most 5 for k = 8, 7 for -8).
 * k = 0, 1, 2, -1 are one rounding or none, correctly rounded (pow is not
 * in about 0.1 % of x), as gcc already made of pow(x, 2.0) and pow(x, -1.0).
 * Special values as pow's: x^0 = 1 (also for NaN), (+-0)^-k = inf with the
 * sign of x for odd k, (+-inf)^-k = 0 likewise. k < 0 takes pow where x^|k|
 * overflowed or is subnormal (1 / x^|k| then could be a subnormal, not 0,
 * or lose bits); only there is errno set (ERANGE), as pow sets it. */
static inline double nm_powi(double x, int k)
{
    unsigned n = k < 0 ? 0u - (unsigned)k : (unsigned)k;
    double x2 = x * x, r;
    switch (n) { /* the fewest products, the shortest chain; a constant k leaves one case */
    case 0: return 1.0;
    case 1: r = x; break;
    case 2: r = x2; break;
    case 3: r = x2 * x; break;
    case 4: r = x2 * x2; break;
    case 5: r = x2 * x2 * x; break;
    case 6: r = x2 * x2 * x2; break;
    case 7: r = (x2 * x2) * (x2 * x); break;
    case 8: r = (x2 * x2) * (x2 * x2); break;
    default: /* binary powering */
        r = (n & 1u) ? x : 1.0;
        for (double b = x; (n >>= 1) != 0u;) {
            b *= b;
            if (n & 1u)
                r *= b;
        }
    }
    if (k > 0)
        return r;
    /* 1 / x^|k|, unless x^|k| overflowed or is subnormal where the
     * quotient need not be (x finite, not 0): then pow's */
    if (!isnormal(r) && isfinite(x) && x != 0.0)
        return pow(x, (double)k);
    return 1.0 / r;
}

/** A recorded column, linearly interpolated over its time points (held beyond). */
typedef struct nm_table {
    int n;
    const double *t;         /* strictly increasing */
    const double *v;
} nm_table;
double nm_table_at(const nm_table *table, double t);

/* Breakpoint helpers: each returns min(best, the stimulus's next corner > t).
 * Those of step, pulse, ramp and noise check the stimulus's arguments (the
 * times are computed from params, so only at run time): a non-finite time,
 * a negative pulse width, a ramp ending before it starts, a hold dt <= 0 or
 * one giving too many restarts make them return NaN, which stops the run,
 * with the reason and `where` ("file.nm:LINE:COL", may be NULL) left in
 * ev->check. */
double nm_break_at(double t, double corner, double best);
double nm_break_step(const nm_eval *ev, double t, double t0, double best, const char *where);
double nm_break_pulse(const nm_eval *ev, double t, double t0, double width, double best,
                      const char *where);
double nm_break_ramp(const nm_eval *ev, double t, double t0, double t1, double best,
                     const char *where);
double nm_break_noise(const nm_eval *ev, double t, double dt, double seed, double best,
                      const char *where);
double nm_break_table(const nm_table *table, double t, double best);

/* ----------------------------------------------------------------- delays */

/**
 * The value of delay i's quantity at t - T_i, for generated code. Exact mode:
 * x's history rebuilt from CVODE's own interpolating polynomials (order <= 5)
 * of every accepted step; before t = 0 the declared history, else x at 0.
 * Padé mode: the output of delay i's all-pass filter. T_i = 0 is x itself.
 */
double nm_delayed(const nm_eval *ev, int i, double t, const double *x);
/** Whether delay i's value is its quantity's current value here: a delay of
 * 0, or an analysis at rest whose delayed values follow the state (not
 * frozen); then the derived Jacobian goes through it, else it is history. */
int nm_delay_follows(const nm_eval *ev, int i);

/** How delays are integrated. */
typedef enum nm_delay_mode {
    NM_DELAY_EXACT = 0,      /* stored history, extrapolated within a step (solver.c) */
    NM_DELAY_PADE = 1        /* each delay an N-state all-pass Padé filter */
} nm_delay_mode;

/* ------------------------------------------------------------- simulation */

/** The solver's linear algebra: dense LU of a Jacobian by differences of
 * each state, or KLU of a sparse one by coloured differences (the pattern
 * from what each derivative reads); auto takes KLU for larger models. */
typedef enum nm_linsol {
    NM_LINSOL_AUTO = 0,
    NM_LINSOL_DENSE,
    NM_LINSOL_KLU
} nm_linsol;

/** How the solver gets the Jacobian: the compiler's derivatives where the
 * model has them and the run allows (no Padé delays, no delay of 0), else
 * differences (AUTO); or always by differences. */
typedef enum nm_jacobian {
    NM_JACOBIAN_AUTO = 0,
    NM_JACOBIAN_DIFFERENCES
} nm_jacobian;

/** The time stepper: CVODE's BDF (orders 1-5), or ARKODE's ESDIRK (order
 * 4, L-stable, one step), which restarts at a breakpoint (a noise hold, a
 * step input) at full order and with its step size kept, or ARKODE's
 * explicit Runge-Kutta (ERK: no Jacobian, no linear algebra; for non-stiff
 * models only, e.g. reflex loops without fast muscle states). AUTO (the
 * default) takes ESDIRK when a run's breakpoints come closer than 10 ms
 * on average (solver.c), else BDF; it never takes ERK. */
typedef enum nm_method {
    NM_METHOD_AUTO = 0,
    NM_METHOD_BDF,
    NM_METHOD_DIRK,
    NM_METHOD_ERK
} nm_method;

/** What the last run's solver did, summed over its restarts (at each
 * stimulus's corners the stepper starts again), as CVODE or ARKODE counts it. */
typedef struct nm_stats {
    long steps;              /* accepted steps */
    long rhs;                /* right-hand sides for the steps */
    long jac;                /* Jacobians evaluated */
    long jac_rhs;            /* right-hand sides for the Jacobians' differences */
    long err_fails;          /* error-test failures */
    long conv_fails;         /* nonlinear convergence failures */
    long setups;             /* linear-solver setups (factorisations) */
    long restarts;           /* the stepper started again at a breakpoint */
    double t_linear;         /* s of wall time in the linear solver (setups, solves) */
    double t_run;            /* s of wall time of the whole run */
    int sparse;              /* 1: KLU (then colours is the Jacobian's colours) */
    int colours;
    int analytic;            /* 1: the Jacobian from the compiler's derivatives */
    int method;              /* nm_method: the one the run took (BDF, DIRK or ERK) */
    long taken_back;         /* steps taken back: the past they extrapolated was off */
} nm_stats;

typedef struct nm_sim nm_sim;

/** A consumer of recorded rows (CSV file, later LCM). */
typedef struct nm_sink {
    void *ctx;
    /**
     * Called once before the first row with the recorded names and SI units
     * (t first). n counts the recorded signals without t, so names and units
     * hold n + 1 entries: names[0] = "t", units[0] = "s".
     */
    nm_status (*begin)(void *ctx, int n, const char *const *names, const char *const *units);
    /** One row: t and n values. */
    nm_status (*row)(void *ctx, double t, const double *values);
    /**
     * Always called once after begin, also when the run failed: flush here.
     * nm_sim_run calls it exactly once per run whenever sink is not NULL,
     * even if the run failed before begin, so a sink may free itself here.
     */
    nm_status (*end)(void *ctx);
} nm_sink;

/**
 * A sink writing CSV (header row, "# units: ..." row, values as the shortest
 * text that reads back to the same double: 0.001, 1.5e-07) to f;
 * f stays the caller's (flushed by end, never closed). The sink owns a small
 * context that its end() frees: use it for one nm_sim_run (or call end
 * yourself if it is never run).
 */
nm_sink nm_csv_sink(FILE *f);

/** nm_csv_sink with a third row naming what produced the data: "# nm
 * 0.8.0, model decay, sha256:..." (model's nm_version, name and hash; no row
 * when model is NULL or has no nm_version). */
nm_sink nm_csv_sink_model(FILE *f, const nm_model *model);

/** A sink writing NumPy .npy (a structured array, one double field per
 * signal, named as in the CSV header, SI) to f, which must be seekable. */
nm_sink nm_npy_sink(FILE *f);

/** Rows kept in memory (the in-process API): t and the recorded signals,
 * row-major; the buffer is reused by the next run. */
typedef struct nm_rows nm_rows;
nm_rows *nm_rows_create(void);
void nm_rows_destroy(nm_rows *rows);
long nm_rows_count(const nm_rows *rows);
int nm_rows_width(const nm_rows *rows);
const double *nm_rows_data(const nm_rows *rows);
const char *nm_rows_name(const nm_rows *rows, int k);

/** A simulation of model; NULL when out of memory or when model->abi is not
 * NM_ABI_VERSION (generated against another runtime). Params start at their defaults. */
nm_sim *nm_sim_create(const nm_model *model);
/** Frees everything the handle owns; NULL is allowed. */
void nm_sim_destroy(nm_sim *sim);
/** The last failure's one-line reason ("" if none); owned by sim. */
const char *nm_sim_error(const nm_sim *sim);
/** The nm version that generated the simulation's model, and its hash
 * (nm_model.nm_version, .hash); "" for a model that has none. */
const char *nm_sim_model_version(const nm_sim *sim);
const char *nm_sim_model_hash(const nm_sim *sim);

/**
 * Select an experiment or variant by name (applies its settings, duration,
 * sample and recording; values from nm_sim_set and calls to
 * nm_sim_set_t_end/_sample/nm_sim_record made before or after still win).
 * NULL selects no experiment (input defaults, t_end 1 s).
 */
nm_status nm_sim_select(nm_sim *sim, const char *name);
/** Set a param by name to an SI value; bounds are checked. Dependent defaults
 * follow. An array's name (pool.thr) sets every element, pool[3].thr one. */
nm_status nm_sim_set(nm_sim *sim, const char *name, double value);
/** Set from text "NAME=VALUE[ UNIT]", e.g. "tau=40 ms" or "tau=0.04". */
nm_status nm_sim_set_text(nm_sim *sim, const char *assignment);
/** Current value of a param (SI); NaN for an unknown name, and for an array's
 * name unless every element has the same value. */
double nm_sim_param(const nm_sim *sim, const char *name);
/** The SI unit text of a signal or param ("N*m/rad", "1"); NULL for an
 * unknown name. Owned by the model. */
const char *nm_sim_unit(const nm_sim *sim, const char *name);
/** A param's declared bounds (SI; -HUGE_VAL/HUGE_VAL where it has none). */
nm_status nm_sim_param_bounds(nm_sim *sim, const char *name, double *lo, double *hi);
/** Record these signals (comma-separated names) instead of the experiment's
 * list; an array's name records each element (pool[0].x, pool[1].x, ...). */
nm_status nm_sim_record(nm_sim *sim, const char *names);
nm_status nm_sim_set_t_end(nm_sim *sim, double t_end);
nm_status nm_sim_set_sample(nm_sim *sim, double sample);
nm_status nm_sim_set_tolerances(nm_sim *sim, double rtol, double atol);
/** Exact delays (the default) or Padé filters of order 1..8. */
nm_status nm_sim_set_delays(nm_sim *sim, nm_delay_mode mode, int pade_order);
/** The solver's linear algebra for the runs that follow (nm_linsol). */
void nm_sim_set_linsol(nm_sim *sim, nm_linsol linsol);
/** The solver's longest step for the runs that follow, s (> 0; INFINITY, the
 * default: none). Exact delays need none: a step past the shortest one
 * extrapolates the past within the tolerances. */
nm_status nm_sim_set_max_step(nm_sim *sim, double max_step);
/** The system the solver integrates, for another integrator or one's own
 * analysis: the model's states, then (Padé delays) each delay's filter
 * states; with exact delays (they need a run's history) these refuse.
 * Its size (-1 on a refusal, nm_sim_error says why), its initial state
 * (the model's initial values, filters at rest), and its right-hand side
 * at (t, y), the stimuli right-continuous at t. */
int nm_sim_system_size(nm_sim *sim);
nm_status nm_sim_system_initial(nm_sim *sim, double *y);
nm_status nm_sim_system_rhs(nm_sim *sim, double t, const double *y, double *dy);
/** The system's Jacobian d(dy)/dy (row-major, size x size) at (t, y) from the
 * compiler's derivatives, with Padé delays composed with the filters. */
nm_status nm_sim_system_jacobian(nm_sim *sim, double t, const double *y, double *J);
/** Each of the system's states' typical magnitude (SI; filter states: their
 * quantity's over their weight in the output), as the solver scales them. */
nm_status nm_sim_system_scales(nm_sim *sim, double *scale);
/** The time stepper for the runs that follow (nm_method). */
void nm_sim_set_method(nm_sim *sim, nm_method method);
/** How the solver gets the Jacobian for the runs that follow (nm_jacobian). */
void nm_sim_set_jacobian(nm_sim *sim, nm_jacobian jacobian);
/** J (n_state x n_state, row-major) = d(x')/dx at t = 0 and state x (NULL:
 * the initial state), each
 * delayed value its history (the model started at its initial state): from
 * the model's derivatives (derived != 0; an error if it has none) or by
 * central differences. */
nm_status nm_sim_jacobian(nm_sim *sim, const double *x, int derived, double *J);
/** The number of states; with x0 not NULL, x0 also gets the initial state
 * under the current params and experiment. */
int nm_sim_initial(nm_sim *sim, double *x0);
/** The last run's solver statistics (all 0 before any). */
void nm_sim_stats(const nm_sim *sim, nm_stats *out);

/**
 * Integrate from 0 to t_end and hand every sample (t = k * sample, exactly,
 * by CVODE's interpolation) to sink. On solver failure every row computed so
 * far has been passed to sink, sink->end has been called, and the error names
 * the time, CVODE's reason and the states that dominate the local error.
 */
nm_status nm_sim_run(nm_sim *sim, const nm_sink *sink);
/** nm_sim_run into rows (which are replaced). */
nm_status nm_sim_run_rows(nm_sim *sim, nm_rows *rows);

/**
 * Parse a quantity such as "40 ms", "40ms", "1.5 pps/nA" or "0.04" with the
 * model's unit table. On success *si is the SI value and dim its dimension
 * (all zero for a bare number). On failure err holds a one-line reason.
 */
nm_status nm_parse_quantity(const nm_model *model, const char *text, double *si,
                            double dim[NM_NDIM], char *err, size_t errlen);

/* --------------------------------------------------------------- analysis */

/**
 * How an equilibrium was reached and how far it lies from the experiment's
 * initial state x0. A state's move is |x_i - x0_i| over its size, the larger
 * of |x0_i| and its state_scale; the rest is far when some move exceeds
 * NM_REST_FAR. An experiment that starts at a perturbation of a state comes
 * back by at most that state's size (a move of 1); beyond 1.5 the rest is
 * another posture than the one the experiment describes (a skeleton hanging
 * below its feet instead of standing on them).
 */
#define NM_REST_FAR 1.5
typedef struct nm_rest {
    double residual;            /* the largest |x'_i| / scale_i at rest (1/s) */
    int settled;                /* KINSOL from x0 failed; the settling run's end was polished */
    int far;                    /* moved > NM_REST_FAR */
    int state;                  /* the state that moved most (-1: none moved) */
    double from, to;            /* its value at x0 and at rest (SI) */
    double moved;               /* its move, in its size */
} nm_rest;

/**
 * The linear model at an equilibrium (all matrices row-major). Without
 * delays, or in Padé mode (then n counts the filter states too), x' = A x +
 * B u, y = C x + D u. In exact mode the delayed values d_i are kept apart:
 * x' = A x + B u + F d, y = C x + D u + G d, d_i = s_i(t - T_i) with
 * s = S x + Su u + Sd d; nm_frequency_response uses e^(-jwT) for them.
 */
typedef struct nm_linear {
    int n, n_model, m, p, nd;   /* states (model + Padé), model states, inputs, outputs, delays */
    int pade_order;             /* 0: exact delays */
    double *A, *B, *C, *D;      /* n x n, n x m, p x n, p x m */
    double *F, *G, *S, *Su, *Sd, *T; /* the delays apart (Padé mode too): n_model x nd, p x nd,
                                        nd x n_model, nd x m, nd x nd, nd */
    double *x;                  /* the equilibrium (n_model) */
    double *u;                  /* the held inputs (all n_input of the model) */
    double *y;                  /* the outputs there (p) */
    int *inputs, *outputs;      /* model input indices, signal indices */
    nm_rest rest;               /* how the equilibrium was found, and where */
    const struct nm_lapack *lapack; /* private: LAPACKE, loaded for the analyses */
} nm_linear;

/**
 * The equilibrium of the selected experiment with its inputs held at their
 * t = 0 values and delays transparent (x(t - T) = x): KINSOL from the
 * initial state, else a settling run polished by KINSOL. x: n_state values
 * out; *residual: the largest |x'_i| / scale_i (1/s).
 */
nm_status nm_equilibrium(nm_sim *sim, double *x, double *residual);
/** As nm_equilibrium, with how the rest was found and how far it lies from
 * the initial state in *rest. */
nm_status nm_equilibrium_rest(nm_sim *sim, double *x, nm_rest *rest);
/** As nm_equilibrium from x (in/out), with the states marked in fixed held. */
nm_status nm_rest_with_fixed(nm_sim *sim, const unsigned char *fixed, double *x, double *residual);
/** The signals at (t = 0, x) with the inputs held as nm_equilibrium holds
 * them: all n_signal values into y; the n_input held inputs into u unless NULL. */
nm_status nm_rest_signals(nm_sim *sim, const double *x, double *u, double *y);
/** Linearise at the equilibrium (central differences); *out to be freed with nm_linear_free. */
nm_status nm_linearise(nm_sim *sim, const int *inputs, int m, const int *outputs, int p,
                       nm_linear **out);
void nm_linear_free(nm_linear *lin);
/** Eigenvalues (LAPACKE dgeev) of A: n real and imaginary parts; right
 * eigenvectors (columns, LAPACK's packing for complex pairs) if vr != NULL. */
nm_status nm_eigen(const nm_linear *lin, double *re, double *im, double *vr);
/** 1 if state i is frozen: its row of A, B (and F) is zero, so x_i' = 0
 * whatever x and u (e.g. a clamped load); its eigenvalue is 0. */
int nm_linear_frozen(const nm_linear *lin, int i);
/** A and C at DC with the delays resolved (e^0 = 1): the matrices of the
 * model with every delay set to zero. A: lin->n x lin->n, C: lin->p x lin->n
 * (n counts the Padé states in Padé mode, not just lin->n_model). */
nm_status nm_linear_dc(const nm_linear *lin, double *A, double *C);
/** H(j 2 pi f) from input in to output out (indices into lin's lists); exact
 * delays as e^(-jwT) unless lin is in Padé form. */
nm_status nm_frequency_response(const nm_linear *lin, int in, int out, double f_hz,
                                double _Complex *h);
/**
 * Rest with a point held at target (m, the ground's frame): the states x (in:
 * where to start; out: the rest) and the constraint force (N), the values
 * of the point's three load params (indices load) that keep its position
 * signals (indices pos) at target; KINSOL over both. residual: the states'
 * largest rate of change at the rest, per second in their scale or in their
 * rate at the start, whichever is larger; moves
 * (may be NULL): the directions the states move the point in (a planar
 * model's point is held only in its plane: the force across it is the load
 * param's value). The load params keep their values.
 */
nm_status nm_clamped_rest(nm_sim *sim, const int pos[3], const int load[3], const double target[3],
                          double *x, double force[3], double *residual, unsigned char moves[3]);

/**
 * Static stiffness by clamping and settling the nonlinear model: each
 * position (an input index + n_state, or a state index) is moved by delta
 * from lin's equilibrium, the rest settles (states marked in clamp stay
 * put; for inputs clamp is ignored), and K[i][j] = d output_i / delta.
 */
nm_status nm_static_stiffness(nm_sim *sim, const nm_linear *lin, const int *positions, int np,
                              const unsigned char *clamp, double delta, const int *outputs, int no,
                              double *K);
/**
 * Run the model's optimise block `name` with NLopt; the result (per start
 * and best, params included) goes to out as JSON, which --params reads
 * back; progress to log (may be NULL). The simulation is left at the best
 * params. A failed evaluation counts as a large penalty.
 */
nm_status nm_optimise(nm_sim *sim, const char *name, FILE *out, FILE *log);
/**
 * As nm_optimise with the block's maxeval, starts and seed replaced where > 0
 * (>= 0 for seed). The starts run on `threads` threads (0: one per CPU, at
 * most one per start), each with its own copy of sim; the result does not
 * depend on how many.
 */
nm_status nm_optimise_with(nm_sim *sim, const char *name, int maxeval, int starts, long seed,
                           int threads, FILE *out, FILE *log);
/** The MRE (largest real part of the eigenvalues) of the model linearised
 * at the selected experiment's equilibrium, its delays as Padé filters of
 * pade_order (0: as the simulation is set, which for a model with delays
 * must be Padé form), as `minimise mre` takes it. */
nm_status nm_sim_mre(nm_sim *sim, int pade_order, double *mre);
/**
 * One start of an optimisation, for a search spread over processes or
 * machines (nmc optimise --scheduler): the driver asks each worker for
 * some starts (nm_optimise_start on a simulation set up as its own) and
 * writes the result from all of them (nm_optimise_report), the same JSON
 * as nm_optimise_with gives from the same starts.
 */
typedef struct nm_opt_result {
    double objective;        /* the start's best (1e10 where every evaluation failed) */
    long evaluations;
    long failures;           /* evaluations that failed (counted as 1e10) */
    int result;              /* NLopt's nlopt_result of its last phase */
} nm_opt_result;

/** The number of starts of block name with the overrides of
 * nm_optimise_with, and its varied params' count into *n_vary; -1 with
 * the reason on sim for an unknown block. */
int nm_optimise_size(nm_sim *sim, const char *name, int maxeval, int starts, long seed, int *n_vary);
/** Start k (0-based) of block name: its best point into x (n_vary values)
 * and its counts into *res. The simulation's params stay as they were
 * set; the search leaves them at its last evaluation. */
nm_status nm_optimise_start(nm_sim *sim, const char *name, int maxeval, int starts, long seed, int k,
                            double *x, nm_opt_result *res);
/** The JSON of nm_optimise_with from every start's best point (x: starts x
 * n_vary, by start) and result; the simulation is left at the best params. */
nm_status nm_optimise_report(nm_sim *sim, const char *name, int maxeval, int starts, long seed,
                             const double *x, const nm_opt_result *res, FILE *out, FILE *log);
/** Set the params of the "params" object of a JSON file (as nm_optimise writes). */
nm_status nm_sim_load_params(nm_sim *sim, const char *path);
/** --start equilibrium: runs begin at the equilibrium, delays' histories filled with it. */
nm_status nm_sim_start_at_rest(nm_sim *sim, int on);

/* ------------------------------------------------- live inputs and LCM */

/**
 * What a live controller may change at a stop (nm_live.apply): the run's
 * own copies, so the nm_sim's params are never touched.
 */
typedef struct nm_live_edit {
    double t;                /* the stop: a sample time, where CVODE restarts */
    const double *input_now; /* n_input: each input's value at t before this change */
    double *input_override;  /* n_input: a value, or NaN for the model's own binding */
    double *p;               /* n_param values (SI) */
    unsigned char *given;    /* n_param: 1 where p is fixed; set it where you write p,
                                and the params derived from it follow (param_defaults) */
    int changed;             /* set to 1 when anything was written */
} nm_live_edit;

/**
 * A live controller of a run. poll is called after every row but the last,
 * with that row's t; nonzero asks for a stop at the next sample: CVODE lands
 * exactly there (as at a stimulus breakpoint), apply writes the changes into
 * edit, and the solver restarts (CVodeReInit) before that sample's row, which
 * shows them. Changes hold to the end of the run. A jump in an input that a
 * delay reads is not a breakpoint of the delayed value (CVODE's error test
 * takes care of it).
 */
typedef struct nm_live {
    void *ctx;
    int (*poll)(void *ctx, double t);
    nm_status (*apply)(void *ctx, nm_live_edit *edit);
} nm_live;

/** nm_sim_run with a live controller (NULL: exactly nm_sim_run). */
nm_status nm_sim_run_live(nm_sim *sim, const nm_sink *sink, const nm_live *live);

/**
 * Streaming over LCM (https://lcm-proj.github.io). The message types are
 * the .lcm files in runtime/lcm (package nm): frame_t on the frame channel
 * (default "nm.<model>"), schema_t on CHANNEL.schema (at start, every second of
 * simulation and of wall time, and on request), control_t read from
 * CHANNEL.control (set an input or a param while the run goes on; applied at
 * the next sample through nm_live) and event_t on CHANNEL.event (start,
 * every control applied or rejected, the end with the real-time summary).
 * The same handle paces rows to the wall clock (realtime) and writes an
 * lcm-logger event log stamped in simulation time. One handle, one run.
 */
typedef struct nm_lcm_sink nm_lcm_sink;

/** Zero is the default of every field. */
typedef struct nm_lcm_sink_options {
    const char *url;         /* LCM provider URL; "": LCM's default (LCM_DEFAULT_URL);
                                NULL: no live LCM (only log_path and/or pacing) */
    void *lcm;               /* an lcm_t * to publish on instead of url (borrowed, e.g. a
                                test's memq://); NULL: create one from url */
    const char *channel;     /* the frame channel; NULL: "nm.<model name>" */
    double sample;           /* the run's sample interval (s), for the schema's rate */
    int every;               /* publish every k-th row (decimation); 0: every row */
    double realtime;         /* > 0: pace rows to the wall clock at this many simulated
                                seconds per second; 0: as fast as possible */
    const char *log_path;    /* write an event log here, stamped in simulation time */
    const char *experiment;  /* for the schema; NULL: "" */
    double t_end;            /* for the schema */
    const nm_sim *sim;       /* for the schema's current param values; NULL: NaN */
    const nm_sink *also;     /* rows also go to this sink (CSV), every also_every-th
                                (0: every one); its begin/row/end are called by ours */
    int also_every;
    FILE *notices;           /* where rejected controls are reported; NULL: stderr */
} nm_lcm_sink_options;

/** Counts of a run so far. */
typedef struct nm_lcm_sink_stats {
    long rows, frames, schemas;
    long overruns;           /* rows more than 1 ms behind the wall clock (realtime) */
    double max_lag;          /* s, the furthest behind */
    double wall;             /* s of wall time from the first row to the last */
    long applied, rejected;  /* control messages */
} nm_lcm_sink_stats;

/**
 * Open the provider and the log (a bad URL or an unwritable log fails here,
 * before any simulation, with a one-line reason in err). *out is the
 * caller's: free it with nm_lcm_sink_destroy after the run.
 */
nm_status nm_lcm_sink_create(const nm_model *model, const nm_lcm_sink_options *opt,
                             nm_lcm_sink **out, char *err, size_t errlen);
/** The sink to pass to nm_sim_run_live (its end() does not free the handle). */
nm_sink nm_lcm_sink_rows(nm_lcm_sink *ls);
/** The live controller reading CHANNEL.control. */
nm_live nm_lcm_sink_live(nm_lcm_sink *ls);
nm_lcm_sink_stats nm_lcm_sink_get_stats(const nm_lcm_sink *ls);
/** "realtime x1: 10001 rows, 0 overruns (> 1 ms behind), max lag 0.3 ms, ..." */
void nm_lcm_sink_summary(const nm_lcm_sink *ls, char *buf, size_t len);
/** The frame channel in use; owned by ls. */
const char *nm_lcm_sink_channel(const nm_lcm_sink *ls);
/**
 * The first write error of the log or of a provider that writes a file
 * (file://), with the simulation time; "" if none. It stops the run: the
 * sink's row() then returns NM_ERR_IO. Owned by ls.
 */
const char *nm_lcm_sink_error(const nm_lcm_sink *ls);
/** NULL-safe; closes the log and (if it created it) the LCM instance. */
void nm_lcm_sink_destroy(nm_lcm_sink *ls);

/** The generated simulator's command line (see `--help`); returns the exit code. */
int nm_main(int argc, char **argv, const nm_model *model);

#ifdef __cplusplus
}
#endif
#endif /* NM_NM_H */
