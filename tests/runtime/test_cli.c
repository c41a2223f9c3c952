/* nm_main, run in-process with stdout and stderr captured: exit codes and the
 * exact one-line messages. */
#define _POSIX_C_SOURCE 200809L
#include <unistd.h>

#include "test_models.h"
#include "test_util.h"

typedef struct captured {
    int rc;
    char *out, *err;
} captured;

static char *read_all(FILE *f)
{
    fflush(f);
    long n = ftell(f);
    rewind(f);
    char *text = calloc((size_t)n + 1, 1);
    assert_non_null(text);
    assert_int_equal(fread(text, 1, (size_t)n, f), (size_t)n);
    fclose(f);
    return text;
}

/* Run nm_main(model, "prog", args..., NULL) with fd 1 and 2 in temporary files. */
static captured run(const nm_model *model, ...)
{
    char *argv[32];
    int argc = 0;
    va_list ap;
    argv[argc++] = "prog";
    va_start(ap, model);
    for (char *a; (a = va_arg(ap, char *)) != NULL;)
        argv[argc++] = a;
    va_end(ap);
    argv[argc] = NULL;

    FILE *out = tmpfile(), *err = tmpfile();
    assert_non_null(out);
    assert_non_null(err);
    fflush(stdout);
    fflush(stderr);
    int saved_out = dup(1), saved_err = dup(2);
    dup2(fileno(out), 1);
    dup2(fileno(err), 2);
    captured c;
    c.rc = nm_main(argc, argv, model);
    fflush(stdout);
    fflush(stderr);
    dup2(saved_out, 1);
    dup2(saved_err, 2);
    close(saved_out);
    close(saved_err);
    fseek(out, 0, SEEK_END);
    fseek(err, 0, SEEK_END);
    c.out = read_all(out);
    c.err = read_all(err);
    return c;
}

static void done(captured *c)
{
    free(c->out);
    free(c->err);
}

/* Exit 2, nothing on stdout, exactly this line on stderr. */
#define assert_usage_error(c, line)                                                    \
    do {                                                                               \
        if ((c).rc != 2 || strcmp((c).err, line "\n") != 0 || (c).out[0] != '\0')      \
            fail_msg("rc %d, stderr \"%s\", want 2 and \"%s\"", (c).rc, (c).err, line); \
        done(&(c));                                                                    \
    } while (0)

static void bad_flags(void **state)
{
    (void)state;
    const nm_model *m = &nm_test_pendulum;
    captured c = run(m, "--foo", NULL);
    assert_usage_error(c, "error: unknown option '--foo' (see --help)");
    c = run(m, "--foo=3", NULL);
    assert_usage_error(c, "error: unknown option '--foo' (see --help)");
    c = run(m, "optimise", "stabilise", "--scheduler", "tcp://127.0.0.1:8786", NULL);
    assert_usage_error(c, "error: --scheduler: a simulator runs optimise's starts on this machine's "
                          "threads; `nmc optimise MODEL NAME --scheduler URL` spreads them over a "
                          "Dask cluster (docs/cluster.md)");
    c = run(m, "extra", NULL);
    assert_usage_error(c, "error: unknown sub-command 'extra' (equilibrium, linearise, eig, stiffness, bode, optimise, forcefield; see --help)");
    c = run(m, "--set", NULL);
    assert_usage_error(c, "error: option '--set' needs a value (see --help)");
    c = run(m, "--list=yes", NULL);
    assert_usage_error(c, "error: option '--list' takes no value");
    c = run(m, "--set", "Kp=5000", NULL);
    assert_usage_error(c, "error: value 5000 of Kp is outside its bounds [0, 3000] N*m/rad");
    c = run(m, "--set=tau=40 m", NULL);
    assert_usage_error(c, "error: --set tau: 40 m is m (length), tau needs ms (time)");
    /* bounds in the unit tau is declared in (ms), whatever the unit typed */
    c = run(m, "--set", "tau=2 s", NULL);
    assert_usage_error(c, "error: value 2000 of tau is outside its bounds [0, 1000] ms");
    c = run(m, "--set", "Kq=1", NULL);
    assert_usage_error(c, "error: unknown param 'Kq' (did you mean 'Kp'?)");
    c = run(m, "--set", "tau=3 furlong", NULL);
    assert_usage_error(c, "error: --set tau: unknown unit 'furlong' in '3 furlong'");
    c = run(m, "--set", "tau=fast", NULL);
    assert_usage_error(c, "error: --set tau: expected a number in 'fast'");
    c = run(m, "--record", "theta,,omega", NULL);
    assert_usage_error(c, "error: --record: expected signal names separated by commas, got 'theta,,omega'");
    c = run(m, "--set", "Kp", NULL);
    assert_usage_error(c, "error: --set: expected NAME=VALUE, got 'Kp'");
    c = run(m, "--sample", "5m", NULL);
    assert_usage_error(c, "error: --sample: 5m is m (length), --sample needs s (time)");
    c = run(m, "--t-end=-1", NULL);
    assert_usage_error(c, "error: --t-end: t_end must be a positive time, got -1 s");
    c = run(m, "--t-end", "3 parsecs", NULL);
    assert_usage_error(c, "error: --t-end: unknown unit 'parsecs' in '3 parsecs'");
    c = run(m, "--rtol", "tight", NULL);
    assert_usage_error(c, "error: --rtol: expected a positive number, got 'tight'");
    c = run(m, "--record", "theta,omgea", NULL);
    assert_usage_error(c, "error: unknown signal 'omgea' (did you mean 'omega'?)");
    c = run(m, "--experiment", "push_recovry", NULL);
    assert_usage_error(c, "error: unknown experiment 'push_recovry' (did you mean 'push_recovery'?)");
    c = run(m, "--experiment", "slow", NULL);
    assert_usage_error(c, "error: --experiment: 'slow' is a variant of 'push_recovery'; use --variant slow");
    c = run(m, "--variant", "quiet", NULL);
    assert_usage_error(c, "error: --variant: 'quiet' is an experiment, not a variant; use --experiment quiet");
    c = run(m, "--variant", "slow", "--experiment", "quiet", NULL);
    assert_usage_error(c, "error: --variant: 'slow' is a variant of 'push_recovery', not of 'quiet'");
    c = run(m, "--variant", "slw", NULL);
    assert_usage_error(c, "error: unknown variant 'slw' (did you mean 'slow'?)");
    c = run(m, "--out", "/nonexistent/dir/x.csv", NULL);
    assert_usage_error(c, "error: --out: cannot open '/nonexistent/dir/x.csv' for writing: No such file or directory");
}

static void csv_to_stdout(void **state)
{
    (void)state;
    captured c = run(&nm_test_pendulum, "--experiment", "quiet", "--t-end", "2ms", "--sample=0.5ms",
                     "--record", "theta", NULL);
    assert_int_equal(c.rc, 0);
    assert_string_equal(c.err, "");
    const char *head = "t,theta\n# units: s,rad\n# nm 0.8.0, model pendulum_reflex, "
                       "sha256:0123456789abcdef\n0,0.02\n0.0005,";
    if (strncmp(c.out, head, strlen(head)) != 0)
        fail_msg("stdout starts \"%.80s\"", c.out);
    int lines = 0;
    for (char *p = c.out; *p; p++)
        lines += *p == '\n';
    assert_int_equal(lines, 3 + 5);
    done(&c);

    /* the variant of the given experiment is accepted */
    c = run(&nm_test_pendulum, "--experiment", "push_recovery", "--variant", "slow", "--t-end", "0.01",
            NULL);
    assert_int_equal(c.rc, 0);
    assert_true(strncmp(c.out, "t,theta,push,reflex\n", 20) == 0);
    done(&c);
}

static void out_file(void **state)
{
    (void)state;
    char path[] = "/tmp/nm_test_cli_XXXXXX";
    int fd = mkstemp(path);
    assert_true(fd >= 0);
    close(fd);
    captured c = run(&nm_test_decay, "--out", path, "--t-end", "1", "--sample", "0.5", NULL);
    assert_int_equal(c.rc, 0);
    assert_string_equal(c.out, "");
    assert_string_equal(c.err, "");
    done(&c);
    FILE *f = fopen(path, "r");
    assert_non_null(f);
    char buf[256] = "";
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    buf[n] = '\0';
    fclose(f);
    remove(path);
    /* a model table without a version: no provenance row */
    assert_true(strncmp(buf, "t,x\n# units: s,1\n0,1\n0.5,0.3678", 31) == 0);
}

/* Solver failure: the rows first, then exit 1 and one line on stderr. */
static void solver_failure(void **state)
{
    (void)state;
    captured c = run(&nm_test_blowup, "--t-end", "2", "--sample", "0.1", NULL);
    assert_int_equal(c.rc, 1);
    assert_true(strncmp(c.err, "error: solver failed at t = ", 28) == 0);
    assert_non_null(strstr(c.err, "x (blowup.nm:3)"));
    assert_non_null(strchr(c.err, '\n'));
    assert_true(strchr(c.err, '\n')[1] == '\0'); /* one line */
    assert_non_null(strstr(c.out, "\n0.9,"));
    done(&c);
}

/* --list, --help: on stdout, exit 0; --set applies after the experiment. */
static void list_and_help(void **state)
{
    (void)state;
    captured c = run(&nm_test_pendulum, "--set", "tau=50ms", "--experiment", "push_recovery",
                     "--list", NULL);
    assert_int_equal(c.rc, 0);
    assert_string_equal(c.err, "");
    assert_non_null(strstr(c.out, "model pendulum_reflex: Inverted pendulum"));
    char version[160];
    snprintf(version, sizeof version, "nm 0.8.0 (runtime %s), model pendulum_reflex, "
             "sha256:0123456789abcdef\n", nm_runtime_version());
    assert_non_null(strstr(c.out, version));
    /* in its declared unit, SI beside it; SI already: "-" */
    assert_non_null(strstr(c.out, "  tau       50      ms         [0, 1000]  0.05 s  pendulum.nm:8  loop delay\n"));
    assert_non_null(strstr(c.out, "  Kp        1200    N*m/rad    [0, 3000]  -       pendulum.nm:6  reflex stiffness\n"));
    assert_non_null(strstr(c.out, "  push_recovery *  experiment  -              3 s       0.001 s\n"));
    assert_non_null(strstr(c.out, "  slow             variant     push_recovery  3 s       0.001 s\n"));
    assert_null(strstr(c.out, " \n")); /* no trailing blanks */
    done(&c);

    c = run(&nm_test_pendulum, "--version", NULL);
    assert_int_equal(c.rc, 0);
    assert_string_equal(c.out, version);
    assert_string_equal(c.err, "");
    done(&c);
    c = run(&nm_test_pendulum, "eig", "--version", NULL);
    assert_usage_error(c, "error: --version goes before the sub-command (see eig --version)");

    c = run(&nm_test_pendulum, "--bad", "--help", NULL);
    assert_usage_error(c, "error: unknown option '--bad' (see --help)");
    c = run(&nm_test_pendulum, "--help", "--bad", NULL);
    assert_int_equal(c.rc, 0);
    assert_true(strncmp(c.out, "usage: pendulum_reflex [options]\n", 33) == 0);
    assert_string_equal(c.err, "");
    done(&c);
}

/* A sub-command's own options and the common flags are declared in tables
 * of one form and read by one parser, left to right: the messages are those
 * of the sub-commands' former flag splitter, except where that splitter
 * disagreed with a run (the last case). */
static void subcommand_flags(void **state)
{
    (void)state;
    const nm_model *m = &nm_test_pendulum;
    captured c = run(m, "bode", "a", "b", "c", NULL);
    assert_usage_error(c, "error: unexpected argument 'c' (see --help)");
    c = run(m, "eig", "extra", NULL);
    assert_usage_error(c, "error: eig: unexpected argument 'extra'");
    c = run(m, "eig", "--delta", NULL);
    assert_usage_error(c, "error: option '--delta' needs a value");
    c = run(m, "stiffness", "--position", "theta", "--torque", NULL);
    assert_usage_error(c, "error: option '--torque' needs a value");
    c = run(m, "eig", "--set", NULL);
    assert_usage_error(c, "error: option '--set' needs a value (see --help)");
    c = run(m, "eig", "--foo", NULL);
    assert_usage_error(c, "error: unknown option '--foo' (see --help)");
    c = run(m, "eig", "-x", NULL);
    assert_usage_error(c, "error: unexpected argument '-x' (see --help)");
    c = run(m, "eig", "-h", NULL);
    assert_usage_error(c, "error: --help goes before the sub-command (see eig --help)");
    c = run(m, "eig", "--list", NULL);
    assert_usage_error(c, "error: --list, --out and --record apply to runs, not to sub-commands");
    c = run(m, "equilibrium", "--delays=pade:x", NULL);
    assert_usage_error(c, "error: --delays: expected exact or pade:N, got 'pade:x'");
    c = run(m, "linearise", "--format", "xml", NULL);
    assert_usage_error(c, "error: --format: expected json or csv, got 'xml'");
    c = run(m, "optimise", "x", "--maxeval", "0", NULL);
    assert_usage_error(c, "error: --maxeval: expected a whole number from 1 to 100,000,000, got '0'");
    c = run(m, "optimise", "x", "--seed=-1", NULL);
    assert_usage_error(c, "error: --seed: expected a whole number from 0 to 100,000,000, got '-1'");
    /* an own option's value is the next argument whatever it is */
    c = run(m, "stiffness", "--delta", "-1e-4", "--position", "nothing", "--torque", "theta", NULL);
    assert_usage_error(c, "error: unknown signal 'nothing'");
    /* a sub-command's option is not a run's */
    c = run(m, "--delta", "1", NULL);
    assert_usage_error(c, "error: unknown option '--delta' (see --help)");
    /* a common flag's value is the next argument whatever it is, in a
     * sub-command as in a run (the splitter left "--f" out of --set's value,
     * then said "option '--set' needs a value (see --help)") */
    c = run(m, "--set", "--f", NULL);
    assert_usage_error(c, "error: --set: expected NAME=VALUE, got '--f'");
    c = run(m, "bode", "push", "--set", "--f", "theta", NULL);
    assert_usage_error(c, "error: --set: expected NAME=VALUE, got '--f'");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(bad_flags),
        cmocka_unit_test(csv_to_stdout),
        cmocka_unit_test(out_file),
        cmocka_unit_test(solver_failure),
        cmocka_unit_test(list_and_help),
        cmocka_unit_test(subcommand_flags),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
