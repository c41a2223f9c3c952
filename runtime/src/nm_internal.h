/*
 * libnmrt private interface: the nm_sim handle's layout and the helpers the
 * runtime's own files share. Not installed; generated code never sees it.
 */
#ifndef NM_INTERNAL_H
#define NM_INTERNAL_H

#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>

#include <sundials/sundials_linearsolver.h>
#include <sundials/sundials_matrix.h>
#include <sundials/sundials_nvector.h>
#include <sundials/sundials_types.h>

#include "nm/nm.h"

/* Long enough for CVODE's message plus the three dominating states. */
#define NM_ERRLEN 2048

struct nm_sim {
    const nm_model *model;      /* one row per element of each array (expand.c) */
    const nm_model *generated;  /* the model as generated, one row per array */
    void *expansion;            /* what model's expansion allocated; NULL: model is generated */
    double *p;                  /* n_param current values (SI) */
    unsigned char *given;       /* n_param: set by experiment or user */
    unsigned char *user_given;  /* n_param: set through nm_sim_set */
    double *user_value;         /* n_param: the user's value where user_given */
    int experiment;             /* index into model->experiments, -1: none */
    double t_end_user;          /* NaN unless nm_sim_set_t_end was called */
    double sample_user;         /* NaN unless nm_sim_set_sample was called */
    double rtol, atol;
    double max_step;            /* the solver's longest step (s), HUGE_VAL: none */
    nm_delay_mode delay_mode;
    nm_linsol linsol;           /* the solver's linear algebra: auto, dense or klu */
    nm_jacobian jacobian;       /* the compiler's derivatives where they hold, or differences */
    nm_method method;           /* auto, BDF or ESDIRK */
    nm_stats stats;             /* of the last run (solver.c) */
    int pade_order;             /* 1..8 in Padé mode */
    int start_equilibrium;      /* --start equilibrium: runs start at rest */
    nm_rest start_rest;         /* how the last such run found its rest */
    int n_record;
    int *record;                /* signal indices */
    int record_user;            /* nm_sim_record replaced the experiment's list */
    /* nm_main's signal flag (the signal's number once one came): a run stops
     * at its next step and says so. NULL: never (the library itself installs
     * no handlers, so an embedding program keeps its own). */
    volatile sig_atomic_t *stop;
    char error[NM_ERRLEN];
};

/* Sparse linear algebra for the solver (sparse.c): the Jacobian's pattern
 * for the n states of the generated model's jac_rows, its columns coloured;
 * NULL with the reason in why. */
typedef struct nm_sparse nm_sparse;
typedef int (*nm__rhs_fn)(double t, double *y, double *dy, void *data);
nm_sparse *nm__sparse_create(const nm_model *generated, int n, char *why, size_t len);
/* The pattern of n_entry entries (rows[k], cols[k]) and the diagonal. */
nm_sparse *nm__sparse_create_entries(int n, int n_entry, const int *rows, const int *cols,
                                     char *why, size_t len);
/* The pattern's values from a dense column-major n x n matrix. */
void nm__sparse_gather(const nm_sparse *S, const double *dense, double *values);
void nm__sparse_free(nm_sparse *S);
int nm__sparse_n_color(const nm_sparse *S);
long nm__sparse_nnz(const nm_sparse *S);
/* The pattern as CSC (n + 1 column starts, nnz row indices). */
void nm__sparse_pattern(const nm_sparse *S, sunindextype *colptr, sunindextype *rowval);
/* The Jacobian's values (in the pattern's order) by differences, a right-hand
 * side f per colour: column j's step is max(sqrt(eps) |y_j|, min_inc / w_j)
 * (y is restored; f(y) given; w: the error weights); f's status if not 0. */
int nm__sparse_jacobian(const nm_sparse *S, nm__rhs_fn f, void *data, double t, double min_inc,
                        double *y, const double *fy, const double *w, double *ftmp,
                        double *values);
/* The model's derived Jacobian entries all name its states (jacobian.c);
 * else NM_ERR_SOLVER with the first that does not. */
nm_status nm__jacobian_entries_check(nm_sim *sim);
/* Why a model has no derived Jacobian, for the calls that want one. */
#define NM_NO_DERIVED "the model has no derived Jacobian (arrays, or a stimulus of a state): " \
                      "the solver takes differences"
/* The derived Jacobian at (t, x) into row-major n_state x n_state J; -1
 * when it failed or memory ran out. */
int nm__derived_dense(const nm_model *m, const nm_eval *ev, double t, const double *x, double *J);
/* The model's derived Jacobian as a solver's matrix (CVODE's, KINSOL's):
 * its entries' storage and, with KLU (S), where each entry and (unit_rows)
 * each diagonal is in the pattern's values. */
typedef struct nm_derived {
    double *values;
    long *slot, *diag;
} nm_derived;
/* Checked entries and their storage; NM_ERR_* with the reason otherwise. */
nm_status nm__derived_open(nm_sim *sim, const nm_sparse *S, int unit_rows, nm_derived *d);
void nm__derived_close(nm_derived *d);
/* J = the derived Jacobian at (t, x), dense or in S's pattern; a row i with
 * unit_rows[i] (a pinned state; unit_rows may be NULL) is row i of the
 * identity. -1 when the model's jacobian() failed, 1 (recoverable) when an
 * entry is not finite, else 0. */
int nm__derived_fill(const nm_derived *d, const nm_model *m, const nm_eval *ev, double t,
                     const double *x, const nm_sparse *S, SUNMatrix J,
                     const unsigned char *unit_rows);
/* Where each of n_entry entries (rows[k], cols[k]) is in the pattern's
 * values; NULL: one is not in it (or no memory). The caller frees it. */
long *nm__sparse_slots(const nm_sparse *S, int n_entry, const int *rows, const int *cols);
/* CVODE's least step for its dense differences at step size h. */
double nm__sparse_min_inc(const nm_sparse *S, double h, const double *fy, const double *ewt);
/* Whether a system of n states with the model's pattern takes KLU (--linsol,
 * auto from NM_SPARSE_AUTO states). */
int nm__sparse_wanted(const nm_sim *sim, int n);
#define NM_SPARSE_AUTO 32

/* The model with one row per element of each array (*owned: what to free
 * with nm__model_free, NULL when model has no arrays and is returned as
 * is); NULL: no memory. */
const nm_model *nm__model_expand(const nm_model *model, void **owned);
void nm__model_free(const nm_model *model, void *owned);

/* A new handle with src's params, experiment, settings and recording: for
 * work on another thread. NULL: no memory. */
nm_sim *nm__sim_clone(const nm_sim *src);

/*
 * What one run takes besides the handle's settings. The analyses' settling
 * runs pass these per call (they used to be swapped into the handle and back,
 * which made the handle non-reentrant and tied analysis.c and solver.c in a
 * call cycle through its fields); nm_sim_run is nm__sim_run with the
 * handle's own settings (nm__run_defaults).
 */
typedef struct nm__run_opts {
    double t_end, sample;       /* NaN: the handle's (experiment, user, default) */
    const double *hold_inputs;  /* n_input values the inputs are held at (NaN: as
                                   bound); NULL: none */
    const double *start_state;  /* n_state: start here, not at the initial state;
                                   NULL: the initial state (or the rest, below) */
    int start_at_rest;          /* start at the rest (nm_equilibrium_rest) with the
                                   delays' histories at it, not declared (--start
                                   equilibrium); start_state must then be NULL */
    nm_rest *rest;              /* start_at_rest: how the rest was found (zeroed
                                   first in any case); NULL: not wanted */
    double *final_state;        /* n_state: where the run ended; NULL: not wanted */
} nm__run_opts;

/* The options of a plain nm_sim_run of sim: its t_end, sample, its
 * --start mode and sim->start_rest for the rest found. */
nm__run_opts nm__run_defaults(nm_sim *sim);

/* A run of sim with opts (live may be NULL); the status as nm_sim_run_live. */
nm_status nm__sim_run(nm_sim *sim, const nm_sink *sink, const nm_live *live,
                      const nm__run_opts *opts);

/* Leave a one-line, printf-formatted reason on sim; returns status. */
nm_status nm__fail(nm_sim *sim, nm_status status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* Like snprintf, but never fails: truncates, and writes nothing if len == 0. */
void nm__format(char *buf, size_t len, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* Levenshtein distance between a and b, stopping early above limit. */
int nm__edit_distance(const char *a, const char *b, int limit);

/*
 * The candidate nearest to name within edit distance 2 (NULL if none;
 * ties go to the nearest ignoring case, then the first). get(items, i) returns the i-th candidate's name, so
 * params, signals and experiments are searched alike.
 */
typedef const char *(*nm__name_fn)(const void *items, int i);
const char *nm__nearest(const char *name, const void *items, int n, nm__name_fn get);

/* Append " (did you mean 'X'?)" to buf when a near name exists. */
void nm__did_you_mean(char *buf, size_t len, const char *name,
                      const void *items, int n, nm__name_fn get);

/* Output sinks flush at least this often (s of wall time), so that a long
 * run into a file or a pipe streams and cannot be mistaken for a hang. */
#define NM_FLUSH_PERIOD 0.5
/* 1 when a sink should flush now: never flushed (*last < 0) or
 * NM_FLUSH_PERIOD since *last, which is then set to now. */
int nm__flush_due(double *last);
/* Seconds on the monotonic clock (NaN if it cannot be read). */
double nm__seconds(void);
/* State i of a linear model: the model's state's name, or "pade.K" for the
 * K-th Padé filter state (in buf). */
const char *nm__linear_state_name(const nm_model *m, int i, char *buf, size_t len);

/* Index of a param / signal by name, -1 if none. */
int nm__param_index(const nm_model *model, const char *name);
int nm__signal_index(const nm_model *model, const char *name);
/* The same, or for an array's name ("pool.x" of pool[0].x ...) its first
 * element, with *count its size and *stride the step from one element's
 * index to the next (1 and 0 for any other name). */
int nm__param_range(const nm_model *model, const char *name, int *count, int *stride);
int nm__signal_range(const nm_model *model, const char *name, int *count, int *stride);

/* Parse a quantity; *has_unit tells whether a unit was written ("40" vs "40 ms"). */
nm_status nm__parse_quantity(const nm_model *model, const char *text, double *si,
                             double dim[NM_NDIM], int *has_unit, char *err, size_t errlen);

/* Do two dimensions agree (exponents equal within 1e-9)? */
int nm__same_dim(const double a[NM_NDIM], const double b[NM_NDIM]);
/* The SI unit of a dimension, e.g. "kg*m/s^2", "1" when dimensionless. */
void nm__dim_unit(const double dim[NM_NDIM], char *buf, size_t len);

/*
 * "40 m is m (length), tau needs s (time)": quantity as typed, its dimension,
 * who needs what (need_unit may be NULL: the SI unit of need is written),
 * with the names of dimensions the model carries (nm_model.dim_names).
 */
void nm__dim_mismatch(const nm_model *model, char *buf, size_t len, const char *quantity,
                      const double have[NM_NDIM], const char *who,
                      const char *need_unit, const double need[NM_NDIM]);

/* The unit a param or signal is shown in to people (--list, messages,
 * analyses): its declared unit, with *scale the SI value of one of it
 * (value shown = SI / *scale); the SI unit and 1 when the table has none
 * (hand-written tables leave decl_unit NULL). */
const char *nm__param_shown(const nm_param_info *p, double *scale);
const char *nm__signal_shown(const nm_signal_info *s, double *scale);

/* What produced an output, as one JSON member without a newline or comma:
 * "provenance": {"nm": "0.8.0", "runtime": "0.8.0", "model": "decay",
 * "model_hash": "sha256:..."} (nm: the nmc that generated m; runtime: this
 * libnmrt). Every JSON the simulator writes carries it. */
void nm__json_provenance(FILE *out, const nm_model *m);
/* "# nm 0.8.0, model decay, sha256:..." (no newline) into buf: the comment
 * row that names what produced a CSV. */
void nm__provenance_row(char *buf, size_t len, const nm_model *m);

/* Every param finite and within its declared bounds (computed defaults and
 * experiments' values included), else NM_ERR_BOUNDS naming the first that is
 * not, its value, bounds, declaration and where the value came from. */
nm_status nm__check_params(nm_sim *sim);

/* Everything a run can be refused for before it starts (nm_sim_run checks
 * it; nm_main before it opens --out): the params (nm__check_params), a
 * length, sample interval and longest step that cannot finish
 * (NM_MAX_*), and the stimuli's arguments at t = 0. */
nm_status nm__check_run(nm_sim *sim);
/* Are the stimuli's times sound with params p in experiment (index, -1:
 * none) over t_end? 0 with the reason in why otherwise: what a live change
 * of params must not break either. */
int nm__stimuli_ok(const nm_model *m, const double *p, int experiment, double t_end, char *why,
                   size_t len);

/* The effective run length and sample interval of sim (experiment, user, defaults). */
double nm__t_end(const nm_sim *sim);
double nm__sample(const nm_sim *sim);

/* The recorded signal indices (malloc'd into *out, caller frees); -1 when out of memory. */
int nm__record_list(const nm_sim *sim, int **out);
/* The first signal index that list[0..n) holds twice; -1 if none, -2 when out of memory. */
int nm__repeated_signal(const nm_model *m, const int *list, int n);
/* *need = the lets that signals list[0..n) need (n_let bytes, malloc'd,
 * caller frees), or NULL for signals_at: when the model computes every
 * signal at once (no signals_some) or they need every let; -1 when out of
 * memory. */
int nm__signals_need(const nm_model *m, const int *list, int n, unsigned char **need);
/* y = the signals at (t, x): at least those need was made for (signals_some),
 * or all of them (need NULL: signals_at). */
void nm__signals_at(const nm_model *m, const unsigned char *need, const nm_eval *ev, double t,
                    const double *x, double *y);

/* ---------------------------------------------------- sizes of a run */

/* Runs that cannot finish are refused before they start (nm__check_run,
 * the noise helper). Measured on a one-state model: a CSV row costs 2 us,
 * a step 3 us, a restart at a noise hold 14 us, so
 * even that model would need 4 GB of CSV, 45 min, or 20 min at these
 * limits, and real models many times more: a slip (a unit, an exponent),
 * not a plan. */
#define NM_MAX_ROWS 1e8         /* t_end / sample */
#define NM_MAX_CAPPED_STEPS 1e9 /* t_end / the user's longest step */
#define NM_MAX_RESTARTS 1e8     /* t_end / a noise hold (each hold restarts the solver) */

/* ----------------------------------------------------------- stimuli.c */

/* What the nm_break_* helpers check a run's stimulus arguments against
 * (nm_eval.check), and the first failure ("" if none). */
/* The noise values of the last holds looked up, by hold index mod
 * NM_NOISE_CACHE: a step evaluates the same hold's value many times (every
 * right-hand side, every delay's source), and each costs a log and a cos. */
#define NM_NOISE_CACHE 16
typedef struct nm_noise_slot {
    uint64_t seed, index;
    double r, c;             /* Box-Muller's radius and cosine: the value is sd * r * c */
    int used;
} nm_noise_slot;

typedef struct nm_stim_check {
    double t_end;
    char error[512];
    nm_noise_slot noise[NM_NOISE_CACHE];
} nm_stim_check;

/* ---------------------------------------------------------- stepper.c */

/* The run's time stepper (CVODE BDF, ARKODE ESDIRK or ARKODE ERK); each
 * call returns the SUNDIALS function's flag, which nm__stepper_call(s, OP)
 * names ("CVode" OP, "ARKStep" OP or "ERKStep" OP; "Evolve": CVode,
 * ARKStepEvolve or ERKStepEvolve). */
typedef struct nm_stepper nm_stepper;
/* CVODE's and ARKODE's callback types, which are the same. */
typedef int (*nm_rhs_fn)(sunrealtype t, N_Vector y, N_Vector ydot, void *data);
typedef int (*nm_jac_fn)(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void *data,
                         N_Vector tmp1, N_Vector tmp2, N_Vector tmp3);
typedef void (*nm_err_fn)(int code, const char *module, const char *function, char *msg,
                          void *data);
nm_stepper *nm__stepper_create(nm_method method, SUNContext ctx, nm_rhs_fn f, double t0, N_Vector y);
void nm__stepper_free(nm_stepper **s);
const char *nm__stepper_call(const nm_stepper *s, const char *op);
/* ARK_* flag names (NULL: not one of them). */
const char *nm__ark_flag_name(int flag);
/* Error handler, user data, tolerances (abstol per state), linear solver,
 * the limits on steps per output and error-test failures per step, and the
 * shortest step (0: none). */
int nm__stepper_setup(nm_stepper *s, void *user_data, double rtol, N_Vector abstol,
                      SUNLinearSolver LS, SUNMatrix A, long max_steps, int max_err_fails,
                      double min_step, nm_err_fn on_error);
int nm__stepper_jac_fn(nm_stepper *s, nm_jac_fn jac);
int nm__stepper_max_step(nm_stepper *s, double h);
/* Stop at t; after: the stop after it, if known (else HUGE_VAL), which the
 * one-step methods plan their steps to. */
int nm__stepper_stop_time(nm_stepper *s, double t, double after);
/* To tout (one_step: one step towards it). */
int nm__stepper_evolve(nm_stepper *s, double tout, N_Vector y, double *tret, int one_step);
int nm__stepper_dky(nm_stepper *s, double t, int k, N_Vector dky);
/* Derivatives 0..q at t into dky[0..q], as nm__stepper_dky gives them; at
 * the end of a BDF step from CVODE's Nordsieck array in one pass
 * (nm__cvode_dky_at_end: 1 when it could, t being that end; else 0). */
int nm__stepper_dky_all(nm_stepper *s, double t, int q, N_Vector *dky);
int nm__cvode_dky_at_end(void *cvode_mem, double t, int q, N_Vector *dky);
/* ERK with its own polynomial: states list[0..n)'s Taylor coefficients at
 * t up to order q, y^(k)(t) / k! (state j's at out[j * (q + 1) + k]), the
 * numbers nm__stepper_dky's derivatives over k! give; returns 0 (nothing
 * written) for the other steppers. */
int nm__stepper_taylor(const nm_stepper *s, double t, int q, const int *list, int n, double *out);
int nm__stepper_time(nm_stepper *s, double *t);
int nm__stepper_step_size(nm_stepper *s, double *h);
/* The degree of the last step's interpolating polynomial (BDF: its order;
 * ERK: its own dense output's). */
int nm__stepper_order(nm_stepper *s, int *q);
int nm__stepper_err_weights(nm_stepper *s, N_Vector w);
int nm__stepper_local_errors(nm_stepper *s, N_Vector e);
/* Start again at (t, y) after a breakpoint. */
int nm__stepper_restart(nm_stepper *s, double t, N_Vector y);
/* Steps, right-hand sides, Jacobians, failures and setups since creation. */
void nm__stepper_counts(nm_stepper *s, nm_stats *st);

/* ------------------------------------------------------------ delay.c */

typedef struct nm_delay_line nm_delay_line;

/* The delay line of one run (NULL in *out when the model has no delays):
 * delay times from sim's params (negative or non-finite: NM_ERR_USAGE). */
nm_status nm__delays_create(nm_sim *sim, nm_delay_mode mode, int pade_order, double t_end,
                            nm_delay_line **out);
void nm__delays_free(nm_delay_line *L);
/* Extra solver states (Padé filters), 0 in exact mode. */
int nm__delays_n_aug(const nm_delay_line *L);
/* The shortest positive delay (exact mode), else HUGE_VAL. */
double nm__delays_shortest(const nm_delay_line *L);
/* Why a delayed lookup failed, NULL if none did. */
const char *nm__delays_error(const nm_delay_line *L);
/* Start a run: the history holds x0 at t = 0; in Padé mode z0 (the
 * augmented states) is set to each filter's rest state. */
void nm__delays_start(nm_delay_line *L, const nm_eval *ev, const double *x0, double *z0);
/* Storage for an accepted step's polynomial ending at t, order q: the caller
 * writes d^k x_i/dt^k (t) / k! for k = 0..q, i the read states
 * (nm__delays_read_list), at [j * (q + 1) + k] for i = list[j] (a state's
 * coefficients together: a lookup reads one cache line, and a pool's
 * lookups, element after element, read the block in order). Steps older
 * than t_oldest_needed minus the longest delay are dropped. NULL: out of
 * memory. */
double *nm__delays_new_step(nm_delay_line *L, double t, int q, double t_oldest_needed);
/* The states some delay reads (ascending, *n_read of them). */
const int *nm__delays_read_list(const nm_delay_line *L, int *n_read);
/* After a step is stored: how far the lookups of that step reached past the
 * step before (*reach, s) and the RMS, weighted by w (1 / CVODE's
 * tolerance per state), of the states delays read at that time, from the
 * step's polynomial minus the extrapolated one (of order *order) they were
 * given. -1 when no
 * lookup extrapolated. */
double nm__delays_extrapolation_error(nm_delay_line *L, const double *w, double *reach,
                                      int *order);
/* Whether a lookup since the last stored step extrapolated it (the error
 * above is then defined). */
int nm__delays_extrapolated(const nm_delay_line *L);
/* Forget the last stored step (of at least two); returns when the one
 * before ended. */
double nm__delays_drop_last(nm_delay_line *L);
/* The params or inputs changed (a live edit): forget the delayed values
 * kept since the last step. */
void nm__delays_changed(nm_delay_line *L);
/* Ignore declared histories: before t = T every delay reads its quantity's
 * value at t = 0 (a run started at an equilibrium). */
void nm__delays_without_history(nm_delay_line *L);
/* Steady mode, for analysis at an equilibrium: every delayed value is
 * frozen[i] (or, with frozen NULL, its quantity's current value) plus the
 * perturbation set by nm__delays_perturb. */
void nm__delays_steady(nm_delay_line *L, const double *frozen);
void nm__delays_perturb(nm_delay_line *L, int i, double h);
/* The delay times of this run. */
const double *nm__delays_times(const nm_delay_line *L);
/* The highest Padé order (--delays pade:N, N = 1..NM_PADE_MAX). */
#define NM_PADE_MAX 8
/* The order-N Padé filter that stands for a delay T > 0 in Padé mode
 * (nm__delays_pade_rhs), input u, states z[0..N-1]: T z[k]' = z[k+1]
 * (k < N-1), T z[N-1]' = u - sum a[k] z[k], output c . z + d u (a, c: N
 * values each). A delay of 0 has no filter: its value is u. */
void nm__pade_filter(int N, double *a, double *c, double *d);
/* The Padé filters' order, with their monic denominator a, output row c and
 * feedthrough d (nm__pade_filter's); 0 outside Padé mode. */
int nm__delays_pade_filter(const nm_delay_line *L, const double **a, const double **c, double *d);
/* The delays in nesting order: each after those its quantity reads. */
const int *nm__delays_inner_first(const nm_delay_line *L);

/* The Jacobian of a run with Padé delays from the model's jacobian_dv
 * composed with the filters (pade_jacobian.c), dense. */
typedef struct nm_pade_jacobian nm_pade_jacobian;
/* Checked entries and work space for the delay line L (Padé mode). */
nm_status nm__pade_jacobian_open(nm_sim *sim, const nm_delay_line *L, nm_pade_jacobian **out);
void nm__pade_jacobian_free(nm_pade_jacobian *P);
/* The system's size: model and filter states. */
int nm__pade_jacobian_size(const nm_pade_jacobian *P);
/* J (column-major, size x size) at (t, y); -1 when jacobian_dv failed,
 * 1 (recoverable) when an entry is not finite, else 0. */
int nm__pade_jacobian_fill(nm_pade_jacobian *P, const nm_model *m, nm_delay_line *L,
                           const nm_eval *ev, double t, const double *y, double *J);
/* The structure of that J: every entry it can have (and the diagonal). */
nm_sparse *nm__pade_jacobian_pattern(nm_pade_jacobian *P, const nm_model *m, char *why, size_t len);
/* As nm__pade_jacobian_fill, into S's pattern's values. */
int nm__pade_jacobian_fill_sparse(nm_pade_jacobian *P, const nm_model *m, nm_delay_line *L,
                                  const nm_eval *ev, double t, const double *y,
                                  const nm_sparse *S, double *values);
/* Typical magnitude of Padé state k (that of its delay's quantity). */
double nm__delays_state_scale(const nm_delay_line *L, int k);
/* Steps held now (the ring buffer's fill). */
int nm__delays_count(const nm_delay_line *L);
/* Before each evaluation at a new (t, y): y is the full solver state. */
void nm__delays_bind(nm_delay_line *L, const double *y);
/* Padé filter derivatives dz (after the model's own rhs at the same t, y). */
/* The system the solver integrates at (t, y): the model's derivatives and,
 * in Padé mode, the filters' (after binding y to the delay line); the
 * model's rhs() status. */
int nm__system_rhs(const nm_model *m, nm_delay_line *L, const nm_eval *ev, double t,
                   const double *y, double *dy);
void nm__delays_pade_rhs(nm_delay_line *L, const nm_eval *ev, double t, const double *y,
                         double *dz);
/* The next breakpoint after t: the model's stimuli and, in exact mode, sums
 * of delays and stimulus corners shifted by them. *kink is 1 when only a
 * derivative of the right-hand side jumps there (a sum of delays), so the
 * solver need only stop there, not restart. */
double nm__delays_next_break(const nm_delay_line *L, const nm_model *m, const nm_eval *ev,
                             double t, int *kink);
/* Exact mode: the earliest stimulus corner after t shifted by a sum of
 * delays (the ones the history's start propagates by): where a corner that
 * acts on the states (a pulse on a derivative) reaches the right-hand
 * side's derivatives through the delays, a kink. Only the explicit
 * method stops there (solver.c, next_break). */
double nm__delays_next_shifted_corner(nm_delay_line *L, const nm_model *m, const nm_eval *ev,
                                      double t);

/* cli.c: print "error: ..." (one line) to stderr; returns code (the exit status). */
int nm__cli_error(int code, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;
/* cli.c: one option of the simulator's command line, written --name,
 * --name=V or --name V as its kind says. cli.c's table holds the common
 * flags; a sub-command declares its own in the same form (nm__cli_own) and
 * the same parser reads both. */
enum {
    NM__OPT_FLAG,             /* --f */
    NM__OPT_VALUE,            /* --f V (whatever V is) or --f=V */
    NM__OPT_OPTIONAL          /* --f, --f=V, or --f V unless V starts with -- */
};
typedef struct nm__cli_option {
    const char *name;
    int kind;
} nm__cli_option;
/* A sub-command's own options and arguments, filled by nm__cli_configure. */
typedef struct nm__cli_own {
    const nm__cli_option *options;
    int n;
    const char **values;      /* n: the value of options[k] (the last given), NULL if absent */
    const char **pos;         /* max_pos: the arguments that are not options, in order */
    int max_pos, n_pos;
} nm__cli_own;
/* cli.c: apply the simulator's common flags (argv[0] is the program or
 * sub-command name), and store a sub-command's own options and arguments
 * in own (NULL: none allowed); 0, or the exit code after printing the
 * reason. */
int nm__cli_configure(nm_sim *sim, int argc, char **argv, nm__cli_own *own);
/* cli_analysis.c: run a sub-command (argv[0] is its name); the exit code. */
int nm__analysis_main(nm_sim *sim, int argc, char **argv);

/* loader.c: the first of names that dlopen loads (RTLD_NOW | RTLD_LOCAL),
 * or NULL with err "cannot load WHAT (names[0]): why; install Debian's
 * PACKAGE". */
void *nm__dlopen_first(const char *const *names, size_t n, const char *what, const char *package,
                       char *err, size_t len);
/* Run load once for the process (pthread_once), then api, or NULL with
 * err = load_error when load set it. */
const void *nm__loaded(pthread_once_t *once, void (*load)(void), const char *load_error,
                       const void *api, char *err, size_t len);

/* lapack.c: LAPACKE loaded on first use (row-major wrappers). */
#include <complex.h>
#include <lapacke.h>
typedef struct nm_lapack nm_lapack;
const nm_lapack *nm__lapack_open(char *err, size_t len);
lapack_int nm__dgeev(const nm_lapack *L, lapack_int n, double *a, double *re, double *im, double *vr);
lapack_int nm__dgesv(const nm_lapack *L, lapack_int n, lapack_int nrhs, double *a, lapack_int *ipiv,
                     double *b);
lapack_int nm__zgesv(const nm_lapack *L, lapack_int n, lapack_int nrhs, lapack_complex_double *a,
                     lapack_int *ipiv, lapack_complex_double *b);

/* analysis.c: one line on f when the rest needed the settling run or lies
 * far from the initial state (nm_rest), naming the state that moved most;
 * nothing otherwise. what: "the analysis is" or "the run starts". */
void nm__rest_warn(FILE *f, const nm_model *m, const nm_rest *rest, const char *what);
/* analysis.c: rest as a JSON object ("settled", "far_from_start", "state",
 * "unit", "from", "to", "moved"), without a newline. */
void nm__rest_json(FILE *f, const nm_model *m, const nm_rest *rest);

/* ------------------------------------------------------------ lcm_cli.c */

/* The live flags as typed (NULL: not given). */
typedef struct nm__live_flags {
    const char *lcm, *channel, *rate, *realtime, *log;
    int realtime_on;            /* --realtime given (its factor may be NULL: 1) */
} nm__live_flags;

/* Were any of --lcm, --lcm-log, --realtime given? */
int nm__live_wanted(const nm__live_flags *f);
/* The live flags checked before any output is opened: the numbers, the
 * channel, and no two outputs (--out, --lcm-log, --lcm file://) in one
 * file. 0, or 2 after printing why. */
int nm__live_check(const nm_sim *sim, const nm__live_flags *f, const char *out);
/* Run with an nm_lcm_sink around csv (which gets rows only if csv_wanted;
 * its end is called in any case). 0 with the run's status in *st and the
 * summary on stderr, 2 after printing a bad flag (nothing simulated), or 1
 * after printing a write error of the log or the provider (with its time). */
int nm__live_run(nm_sim *sim, const nm__live_flags *f, nm_sink *csv, int csv_wanted,
                 nm_status *st);

/* ------------------------------------------------------------ lcm_sink.c */

/* Is data exactly one well-formed nm.control_t (what lcm-gen's decoder does
 * not check: the name's length and NUL)? 1, or 0 with why. */
int nm__lcm_control_wire(const void *data, size_t size, char *why, size_t len);
/* A name from the network, quoted for a message (printable ASCII as is, any
 * other byte as \xNN, truncated); len >= 260 holds any. */
void nm__lcm_quote(const char *name, char *out, size_t len);
/* The LCM subscription pattern that matches exactly channel (g_free it). */
char *nm__lcm_literal(const char *channel);
/* 1 if channel and its suffixes fit LCM's channel names, else 0 with why. */
int nm__lcm_channel_ok(const char *channel, char *err, size_t len);

#endif /* NM_INTERNAL_H */
