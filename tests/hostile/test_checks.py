"""The compiler's checks (issue 11, slice D2): every constant checked at
compile time, no recursion blow-ups, no hangs, no tracebacks. Each case runs
`nmc check` as a process and asserts the exact first line of what it says."""
import os
import time

import pytest

from conftest import REPO, nmc

DECAY = """
model m
param k = 2 1/s in [0, 10]
state x = 1
x' = -k * x
"""


def first_error(path, timeout=120):
    """The first line of `nmc check PATH`'s diagnostics (asserting a clean error)."""
    p = nmc("check", path, timeout=timeout)
    p.assert_clean_error()
    return p.stderr.splitlines()[0]


def checks(path, timeout=120):
    """`nmc check PATH` passes: its one line of summary."""
    p = nmc("check", path, timeout=timeout)
    assert p.code == 0, p.stderr[-3000:]
    return p.stdout.splitlines()[0]


# ---------------------------------------------------------------- bounds

def test_a_default_outside_its_bounds_is_an_error(model):
    path = model("""
    model m
    param k = 20 1/s in [0, 10]
    state x = 1
    x' = -k * x
    """)
    assert first_error(path) == f"{path}:2:11: error: value 20 1/s of 'k' is outside its bounds [0, 10] 1/s"


def test_a_set_outside_the_bounds_is_an_error_in_the_declared_unit(model):
    path = model("""
    model m
    param tau = 35 ms in [0, 50]
    state x = 1
    x' = -x / tau
    experiment slow { set tau = 80 }
    """)
    assert first_error(path) == f"{path}:5:29: error: value 80 ms of 'tau' is outside its bounds [0, 50] ms"


def test_an_instance_argument_is_checked_against_bounds_in_the_declared_unit(model):
    # the bounds are in ms, the unit of the declared default, whatever unit the argument uses
    path = model("""
    model m
    component c(tau = 10 ms in [0, 15]) {
      state x = 1
      x' = -x / tau
    }
    a = c(tau = 0.012 s)
    b = c(tau = 0.02 s)
    """)
    assert first_error(path) == f"{path}:7:13: error: value 20 ms of 'b.tau' is outside its bounds [0, 15] ms"


# --------------------------------------------------------------- stimuli

@pytest.mark.parametrize("stimulus, arg, message", [
    ("noise(1 1/s, 0 s, 1)", "0 s", "noise(sd, dt, seed) holds each value for dt, which must be "
                                    "positive (this is 0 s)"),
    ("noise(1 1/s, 1 ms, 1.5)", "1.5", "the seed of noise() must be a whole number (this is 1.5)"),
    ("noise(-1 1/s, 1 ms, 1)", "-1 1/s", "the standard deviation of noise() cannot be negative"),
    ("pulse(1 s, -2 ms, 1 1/s)", "-2 ms", "the width of a pulse cannot be negative (this is "
                                          "-0.002 s)"),
    ("ramp(2 s, 1 s, 0 1/s, 1 1/s)", "1 s", "a ramp cannot end before it starts (t1 = 1 s, "
                                            "t0 = 2 s)"),
])
def test_impossible_constant_stimulus_arguments(model, stimulus, arg, message):
    line = f"x' = -k * x + {stimulus}"
    path = model(DECAY.replace("x' = -k * x", line))
    col = line.index(arg, line.index("(")) + 1
    assert first_error(path) == f"{path}:4:{col}: error: {message}"


def test_clamp_with_reversed_constant_limits(model):
    path = model(DECAY + "let c = clamp(x, 2, 0)\n")
    assert first_error(path) == f"{path}:5:9: error: clamp(x, lo, hi) needs lo <= hi (here 2 > 0)"


# ------------------------------------------------------------ non-finite

@pytest.mark.parametrize("line, col, message", [
    ("param j = 1e400", 11, "1e400 is too large for a number (at most 1.798e+308)"),
    ("param j = 1e400 - 1e400", 11, "1e400 is too large for a number (at most 1.798e+308)"),
    ("param j = 1e306 km", 11, "1e306 km is too large for a number (at most 1.798e+308 in SI units)"),
    ("param j = 1e-400 s", 11, "1e-400 is too small for a number: it would be 0 (the smallest "
                               "is 4.941e-324)"),
    ("param j = 1e300 * 1e300", 11, "this constant is too large (it is inf); a number must be finite"),
    ("const c = 1e200\nparam j = c * c", 11, "this constant is too large (it is inf); a number "
                                            "must be finite"),
    ("let j = sqrt(-1)", 9, "this constant is undefined (math domain error)"),
    ("param j = 1e308 : km", 11, "this number is inf in SI units; a number must be finite"),
    ("let j = tf(1/(1 + 1e200*s)^2, x)", 9, "the coefficients of this transfer function overflow "
                                           "once multiplied out; a number must be finite"),
    ("let j = x / (2 - 2)", 14, "division by zero"),
    ("let j = tf(1/0, x)", 14, "division by zero"),
])
def test_non_finite_constants(model, line, col, message):
    path = model(DECAY + line + "\n")
    row = 5 + line.count("\n")
    assert first_error(path) == f"{path}:{row}:{col}: error: {message}"


def test_a_duration_that_overflows(model):
    path = model(DECAY + "experiment e { duration 1e400 s }\n")
    assert first_error(path) == f"{path}:5:25: error: 1e400 is too large for a number (at most 1.798e+308)"


@pytest.mark.parametrize("cell, message", [
    ("nan", "'nan' is not a finite number"),
    ("inf", "'inf' is not a finite number"),
    ("-Infinity", "'-Infinity' is not a finite number"),
    ("1.5x", "'1.5x' is not a finite number"),
    ("", "the cell is empty"),
])
def test_a_table_cell_that_is_not_a_finite_number(model, tmp_path, cell, message):
    (tmp_path / "push.csv").write_text(f"t,force\n# a comment\n0,1\n1,{cell}\n2,3\n")
    path = model(DECAY + 'input f = table("push.csv", "force")\n')
    assert first_error(path) == (f"{path}:5:29: error: table 'push.csv', line 4, column 'force': "
                                 f"{message}")


# --------------------------------------------------------- optimise numbers

@pytest.mark.parametrize("setting, message", [
    ("starts 1e12", "starts must be a whole number from 1 to 100,000,000 (this is 1e+12)"),
    ("maxeval 0", "maxeval must be a whole number from 1 to 100,000,000 (this is 0)"),
    ("maxeval 2.5", "maxeval must be a whole number from 1 to 100,000,000 (this is 2.5)"),
    ("seed 1.5", "the seed must be a whole number from 0 to 100,000,000 (this is 1.5)"),
    ("delays pade 2.5", "the Padé order must be a whole number from 1 to 8 (this is 2.5)"),
    ("maxtime -1 s", "maxtime cannot be negative (this is -1 s; 0 means no limit)"),
])
def test_optimise_numbers(model, setting, message):
    path = model(DECAY + f"optimise o {{\n  vary k\n  minimise mre\n  {setting}\n}}\n")
    col = 11 if setting.startswith("maxtime") else 3
    assert first_error(path) == f"{path}:8:{col}: error: {message}"


# ------------------------------------------------- delays quoted from their file

def test_delay_texts_are_quoted_from_the_file_they_are_in(model):
    model("""
    model lib
    component lag(T = 5 ms) {
      input u = 0
      output y = delay(u, T) * 1
    }
    """, "lib.nm")
    path = model("""
    # a comment line, so that the library's line 4 is another text here
    model m
    use "lib.nm"
    state x = 1
    a = lag(T = 7 ms)
    a.u <- x
    x' = -a.y * 1 1/s
    """)
    p = nmc("check", "--delays", path)
    assert p.code == 0, p.stderr
    assert p.stdout.splitlines()[1] == f"{path.parent}/lib.nm:4:14: delay(u, T)"


def test_he2001_pathways_are_quoted_as_pathways():
    p = nmc("check", "--delays", REPO / "models/he2001/single_muscle.nm")
    assert p.code == 0, p.stderr
    quoted = [ln.split(": ", 1)[1] for ln in p.stdout.splitlines() if ln.startswith("std/")]
    assert sorted(quoted) == ["pathway Ia", "pathway Ib", "pathway RI", "pathway alpha", "pathway beta"]


# --------------------------------------------------------------- recursion

def _derivative(model, expr):
    return model(f"model m\nstate x = 1\nx' = ({expr}) * 1 1/s\n")


def test_a_sum_of_5000_terms_checks(model):
    path = _derivative(model, " + ".join(["x"] * 5000))
    assert checks(path).endswith("ok: model m, 1 states, 0 params, 0 inputs, 0 lets, 0 delays, "
                                 "0 experiments")


def test_1000_unary_minuses_and_100000_parentheses_check(model):
    assert "ok: model m" in checks(_derivative(model, "-" * 1000 + "x"))
    assert "ok: model m" in checks(_derivative(model, "(" * 100000 + "x" + ")" * 100000))


def test_100000_unary_minuses_pass_the_nesting_limit(model):
    path = _derivative(model, "-" * 100000 + "x")
    start = time.monotonic()
    assert first_error(path) == (f"{path}:3:10006: error: this expression nests more than "
                                 "10,000 levels deep (each operator of a sum counts one); split it "
                                 "with lets")
    assert time.monotonic() - start < 100


def test_a_chain_of_3000_lets_checks(model):
    # declared from the end of the chain: each let uses one declared after it
    lets = "\n".join(f"let a{i} = a{i - 1} + x" for i in range(2999, 0, -1))
    path = model(f"model m\nstate x = 1\n{lets}\nlet a0 = x\nx' = -a2999 * 1 1/s\n")
    assert "3000 lets" in checks(path)


def test_wrong_arguments_in_a_constant_exponent(model):
    path = model("model m\nparam L = 1 m\nlet a = L ^ exp(1, 2)\n")
    assert first_error(path) == f"{path}:3:13: error: exp() takes 1 argument, got 2"


# ---------------------------------------------------------------- inlining

def test_exponential_fn_inlining_stops_at_the_limit(model):
    fns = "\n".join(f"fn f{i}(x) = f{i - 1}(x) + f{i - 1}(x)" for i in range(1, 25))
    path = model(f"model m\nfn f0(x) = x\n{fns}\nstate x = 1\nx' = -f24(x) * 1 1/s\n")
    start = time.monotonic()
    p = nmc("check", path, timeout=60)
    p.assert_clean_error()
    assert p.stderr.splitlines()[0] == (
        f"{path}:18:22: error: inlining f15() here makes the expression larger than 100,000 "
        "terms (this call alone: 65,535); each call of a fn copies its body")
    assert p.stderr.splitlines()[-1] == f"1 error in {path}"
    assert time.monotonic() - start < 60


def test_a_fn_called_with_a_named_argument_is_one_error(model):
    path = model("model m\nfn f(x) = x\nlet y = f(x = 1)\n")
    p = nmc("check", path)
    p.assert_clean_error()  # not also 'unknown function f'
    assert p.stderr.splitlines()[0] == f"{path}:3:11: error: f() takes no named arguments"
    assert p.stderr.splitlines()[-1] == f"1 error in {path}"


def test_a_chain_of_2000_variants_checks_in_bounded_time(model):
    variants = "\n".join(f"variant e{i} of e{i - 1} {{ set k = {i % 10} }}" for i in range(1, 2000))
    path = model(DECAY + "experiment e0 { duration 2 s }\n" + variants + "\n")
    start = time.monotonic()
    assert "2000 experiments" in checks(path, timeout=60)
    assert time.monotonic() - start < 60


def test_an_error_in_an_experiment_is_reported_once_with_its_variants(model):
    path = model(DECAY + "experiment e { duration 2 m }\nvariant v of e { set k = 3 }\n"
                 "variant w of v { set k = 4 }\n")
    p = nmc("check", path)
    p.assert_clean_error()
    assert p.stderr.splitlines()[0] == f"{path}:5:25: error: expected s (time), got m (length)"
    assert p.stderr.splitlines()[-1] == f"1 error in {path}"


# -------------------------------------------------------------------- use

def _use(model, target):
    return model(f'model m\nuse "{target}"\nstate x = 1\nx\' = -x * 1 1/s\n')


@pytest.mark.parametrize("kind", ["device", "directory", "fifo", "huge", "binary", "missing"])
def test_use_of_something_that_is_not_a_model_file(model, tmp_path, kind):
    target = {"device": "/dev/zero", "directory": str(tmp_path), "fifo": str(tmp_path / "pipe"),
              "huge": str(tmp_path / "huge.nm"), "binary": str(tmp_path / "bin.nm"),
              "missing": str(tmp_path / "none.nm")}[kind]
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "huge":
        with open(target, "wb") as f:
            f.truncate(65 << 20)  # sparse: 65 MiB of zeros
    elif kind == "binary":
        (tmp_path / "bin.nm").write_bytes(b"model x\n\xff\xfe\x00garbage")
    why = {"device": f"cannot read '{target}': not a regular file",
           "directory": f"cannot read '{target}': Is a directory",
           "fifo": f"cannot read '{target}': not a regular file",
           "huge": f"cannot read '{target}': larger than 64 MiB",
           "binary": f"'{target}' is not UTF-8 text (byte 8)",
           "missing": f"cannot read '{target}': No such file or directory"}[kind]
    path = _use(model, target)
    assert first_error(path, timeout=30) == f"{path}:2:5: error: {why}"


def test_a_cycle_of_uses(model, tmp_path):
    model('model a\nuse "b.nm"\n', "a.nm")
    model('model b\nuse "a.nm"\n', "b.nm")
    path = _use(model, "a.nm")
    a, b = (str((tmp_path / n).resolve()) for n in ("a.nm", "b.nm"))
    assert first_error(path) == f"{tmp_path}/b.nm:2:5: error: 'a.nm' uses itself: {a} -> {b} -> {a}"


@pytest.mark.parametrize("char", ["\0", "\x01", "\x1b", "\x7f", "\x85", "\x9b", "\u202e",
                                  "\u2066"])
def test_a_control_character_in_the_text_is_an_error_at_its_place(tmp_path, char):
    # a NUL cut the title short in C; an escape hides in an editor; C1's CSI
    # (U+009B) is an escape to some terminals, and NEL (U+0085) ends a line
    # in some editors; the text-direction controls make a line read other
    # than it parses
    path = tmp_path / "m.nm"
    path.write_text(f'model m "A{char}b"\n' + DECAY.split("\n", 2)[2])
    assert first_error(path) == (f"{path}:1:11: error: a control character "
                                 f"(U+{ord(char):04X}) is not allowed in a model file")


@pytest.mark.parametrize("char, shown", [("\x1b", "\u241b"), ("\0", "\u2400"), ("\x7f", "\u2421"),
                                         ("\x9b", "\ufffd")])
def test_the_quoted_line_shows_a_control_character_and_does_not_send_it(tmp_path, char, shown):
    # the diagnostic had printed the line with its ESC to the terminal; the
    # caret stays under the character (one column for one)
    path = tmp_path / "m.nm"
    path.write_text(f'model m # A{char}[31mb\n' + DECAY.split("\n", 2)[2])
    p = nmc("check", path)
    p.assert_clean_error()
    assert p.stderr.splitlines()[:3] == [
        f"{path}:1:12: error: a control character (U+{ord(char):04X}) is not allowed in a "
        "model file",
        f"    1 | model m # A{shown}[31mb",
        "      |            ^"]


@pytest.mark.parametrize("char", ["\r", "\u2028", "\u2029"])
def test_a_line_break_only_an_editor_sees_does_not_move_the_quoted_line(model, char):
    # a lone carriage return or a Unicode line separator in a comment: the
    # parser counts lines at newlines, the quoted line came from
    # str.splitlines, which also breaks there, and showed the line before
    path = model(f"model m # a{char}b\nstate x = 1\nx' = -y / 1 s\n")
    p = nmc("check", path)
    p.assert_clean_error()
    assert p.stderr.splitlines()[:3] == [f"{path}:3:7: error: unknown name 'y'",
                                         "    3 | x' = -y / 1 s", "      |       ^"]


def test_a_data_files_text_in_a_message_is_shown_not_sent(model, tmp_path):
    # a table's cell is quoted in the message: its escape had reached the terminal
    (tmp_path / "push.csv").write_text("t,force\n0,1\n1,\x1b[2Jx\n")
    path = model(DECAY + 'input f = table("push.csv", "force")\n')
    p = nmc("check", path)
    p.assert_clean_error()
    assert "\x1b" not in p.stderr
    assert p.stderr.splitlines()[0] == (f"{path}:5:29: error: table 'push.csv', line 3, column "
                                        "'force': '\u241b[2Jx' is not a finite number")


def test_a_signal_recorded_twice_is_an_error_at_the_second(model):
    # two fields of one name: the simulator's .npy would not load
    path = model(DECAY + "experiment e { duration 1 s; record x, x }\n")
    assert first_error(path) == (f"{path}:5:40: error: 'x' is already recorded at {path}:5:37")


def test_components_nested_beyond_the_limit_are_one_diagnostic(model):
    # each level was a pair of recursive calls: 800 levels raised RecursionError
    chain = "\n".join(f"component c{i}() {{\n  x{i} = c{i + 1}()\n}}" for i in range(800))
    path = model("model m\n" + chain + "\ncomponent c800() {\n  param k = 1 1/s\n  state x = 1\n"
                 "  x' = -k * x\n}\ntop = c0()\n")
    assert first_error(path) == f"{path}:300:9: error: components nest more than 100 deep here"
    shallow = "\n".join(f"component c{i}() {{\n  x{i} = c{i + 1}()\n}}" for i in range(50))
    ok = model("model m\n" + shallow + "\ncomponent c50() {\n  param k = 1 1/s\n  state x = 1\n"
               "  x' = -k * x\n}\ntop = c0()\n", name="ok.nm")
    assert checks(ok).endswith("1 states, 1 params, 0 inputs, 0 lets, 0 delays, 0 experiments")


def test_files_used_beyond_the_limit_are_one_diagnostic(tmp_path):
    for i in range(1000):
        (tmp_path / f"u{i}.nm").write_text(f'model u{i}\nuse "u{i + 1}.nm"\n')
    (tmp_path / "u1000.nm").write_text("model u1000\n")
    path = tmp_path / "m.nm"
    path.write_text(DECAY.replace("model m\n", 'model m\nuse "u0.nm"\n'))
    assert first_error(path) == f"{tmp_path / 'u99.nm'}:2:5: error: files use each other more than 100 deep here"
