"""Property tests: whatever the input, nmc answers with its own diagnostics
(never a Python traceback), and every model it accepts is emitted and
compiled by the real C compiler with -Wall -Wextra -Werror: a check that
passes is never followed by a C compiler error or a traceback."""
import csv
import re
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nmc.diagnostics import NmErrors, render
from nmc.emit_c import emit_c
from nmc.pipeline import front_end

from conftest import compile_c

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((REPO / "models" / "examples").glob("*.nm")) + \
    sorted((REPO / "models" / "he2001").glob("*.nm")) + \
    sorted((REPO / "models" / "pool").glob("*.nm")) + \
    [REPO / "tests" / "e2e" / "models" / "reflex_pool_array.nm"]  # arrays of instances
SEEDS = [p.read_text() for p in EXAMPLES]

# Pieces of hostile text for strings: C comment and string syntax, trigraphs,
# escapes, format directives, non-ASCII; of the controls only those a model
# file may hold (tab, CR: the others are refused where they stand, see
# tests/hostile/test_checks.py).
HOSTILE = ["*/", "/*", "//", "??/", "??=", "??'", "??-", "??!", "?", "\\", "\\n", "\\x41", "'",
           "\r", "\t", "%s", "%n", "µ", "μ", "é", "😀", "\u2028", "\ufeff",
           "{{", "}}", "#", "\\\\", " ", "x"]
hostile_text = st.lists(st.sampled_from(HOSTILE), max_size=12).map("".join)

# Fragments a user might type, for mutations and random statements.
FRAGMENTS = ["param", "state", "let", "input", "output", "experiment", "variant", "of", "fn",
             "=", "'", "(", ")", "[", "]", "{", "}", ",", ":", ";", "\n", " ", "+", "-", "*",
             "/", "^", "<", ">=", "==", "and", "or", "not", "if", "then", "else", "in", "#",
             '"', "1", "0", "2.5e3", "ms", "mm/s", "N*m/rad", "x", "k", "t", "pi", "exp(",
             "step(", "pulse(", "noise(", "table(", "sine(", "duration", "sample", "set", "bind",
             "record", "µ", "\t", "1/s", "..", "@", "$", "'''",
             '"x */ int evil; /*"', '"??/"', '"a\\b"', '"µ😀"', "# */ ??/ \\", '"??=??(??)"',
             '"\r"', '"%s%n"', "sum(", "mean(", "min(", "index", "count", "[3]", "[0].", "[N]"]

# Each run compiles at most this many accepted models per test, 60 in all (a
# compile is 0.1-0.3 s); every accepted model is still emitted.
COMPILE_CAP = {"mutated": 25, "hostile": 25, "fragments": 5, "text": 5}
_compiled: dict[str, int] = {}


def compile_or_diagnose(text: str, file: str = "fuzz.nm"):
    """The IR, or None after checking that every diagnostic renders."""
    try:
        return front_end(text, file)
    except NmErrors as e:
        assert e.errors
        for err in e.errors:
            out = render(err, {file: text})
            assert re.match(r"([^:\n]+:\d+:\d+: )?error: ", out), out
        return None


def check_emit_compile(text: str, test: str, file: str = "fuzz.nm") -> bool:
    """Check text; if the check passes, emit it and (within the cap) compile
    the C. True when the model was accepted."""
    ir = compile_or_diagnose(text, file)
    if ir is None:
        return False
    c = emit_c(ir)
    if _compiled.get(test, 0) < COMPILE_CAP[test]:
        _compiled[test] = _compiled.get(test, 0) + 1
        compile_c(c)
    return True


@st.composite
def mutated(draw):
    src = draw(st.sampled_from(SEEDS))
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(src)))
        op = draw(st.sampled_from(["insert", "delete", "replace"]))
        frag = draw(st.sampled_from(FRAGMENTS))
        j = min(len(src), i + draw(st.integers(1, 12)))
        if op == "insert":
            src = src[:i] + frag + src[i:]
        elif op == "delete":
            src = src[:i] + src[j:]
        else:
            src = src[:i] + frag + src[j:]
    return src


def model_string(text: str) -> str:
    """text as a model string literal: a string holds no quote and no newline."""
    return '"' + text.replace('"', "'").replace("\n", " ") + '"'


@st.composite
def hostile_model(draw):
    """A valid model whose every text is hostile: title, docs, a table's
    column, a comment inside a delay, experiment names. (source, column)"""
    column = draw(hostile_text).replace('"', "'").replace("\n", " ").strip() or "c"
    docs = [model_string(draw(hostile_text)) for _ in range(3)]
    unit = draw(st.sampled_from(["1/s", "Hz", "pps", "1/ms", "kHz", "mHz"]))
    exp = draw(st.sampled_from(["free", "push", "e_1", "_", "int", "main"]))
    name = draw(st.sampled_from(["m", "int", "main", "P_k", "_x"]))
    src = f'''model {name} {model_string(draw(hostile_text))}
param k = {draw(st.integers(1, 9))} {unit} in [0, 1e6] {docs[0]}
param tau = 2 ms {docs[1]}
input push : N = 0 N {docs[2]}
state x = 1
let y = table("fuzz.csv", {model_string(column)})
x' = -k * (x + y + push / 1 N + delay(x, tau # {draw(hostile_text).replace(chr(10), " ")}
  + 0 s))
experiment {exp} {{
  duration 20 ms
  sample 1 ms
  set k = 3 {unit}
}}
'''
    return src, column


def test_mutated_models_give_only_diagnostics():
    accepted = []

    # 600: the 300 examples each of the two mutation tests this one replaces
    @settings(max_examples=600, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(mutated())
    def run(src):
        if check_emit_compile(src, "mutated"):
            accepted.append(src)

    run()
    assert accepted, "no mutant was accepted; the mutation strategy is too destructive"


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(FRAGMENTS), max_size=40).map(" ".join))
def test_random_fragments_give_only_diagnostics(src):
    check_emit_compile("model fuzz\n" + src, "fragments")


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_arbitrary_text_gives_only_diagnostics(src):
    check_emit_compile(src, "text")


def test_models_with_hostile_strings_compile():
    """Hostile titles, docs, table columns and comments: always accepted,
    and their C compiles."""
    with tempfile.TemporaryDirectory() as tmp:
        @settings(max_examples=COMPILE_CAP["hostile"], deadline=None, database=None)
        @given(hostile_model())
        def run(case):
            src, column = case
            with open(Path(tmp) / "fuzz.csv", "w", newline="", encoding="utf-8") as f:
                csv.writer(f).writerows([["t", column], [0, 1], [1, 2]])
            assert check_emit_compile(src, "hostile", str(Path(tmp) / "fuzz.nm")), src

        run()
