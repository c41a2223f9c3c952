"""Property tests: whatever the input, nmc answers with its own diagnostics
(never a Python traceback), and what it accepts compiles as C without
warnings."""
import os
import re
import subprocess
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nmc.diagnostics import NmErrors, render
from nmc.emit_c import emit_c
from nmc.pipeline import front_end

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((REPO / "models" / "examples").glob("*.nm")) + \
    sorted((REPO / "models" / "he2001").glob("*.nm"))
SEEDS = [p.read_text() for p in EXAMPLES]

# Fragments a user might type, for mutations and random statements.
FRAGMENTS = ["param", "state", "let", "input", "output", "experiment", "variant", "of", "fn",
             "=", "'", "(", ")", "[", "]", "{", "}", ",", ":", ";", "\n", " ", "+", "-", "*",
             "/", "^", "<", ">=", "==", "and", "or", "not", "if", "then", "else", "in", "#",
             '"', "1", "0", "2.5e3", "ms", "mm/s", "N*m/rad", "x", "k", "t", "pi", "exp(",
             "step(", "pulse(", "noise(", "table(", "sine(", "duration", "sample", "set", "bind",
             "record", "µ", "\t", "1/s", "..", "@", "$", "'''"]


def compile_or_diagnose(text: str):
    """The IR, or None after checking that every diagnostic renders."""
    try:
        return front_end(text, "fuzz.nm")
    except NmErrors as e:
        assert e.errors
        for err in e.errors:
            out = render(err, {"fuzz.nm": text})
            assert re.match(r"([^:\n]+:\d+:\d+: )?error: ", out), out
        return None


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


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_models_give_only_diagnostics(src):
    compile_or_diagnose(src)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(FRAGMENTS), max_size=40).map(" ".join))
def test_random_fragments_give_only_diagnostics(src):
    compile_or_diagnose("model fuzz\n" + src)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_arbitrary_text_gives_only_diagnostics(src):
    compile_or_diagnose(src)


def test_accepted_mutants_compile_as_c_without_warnings():
    """Mutants that pass the checks must give C that compiles with -Werror."""
    accepted = []

    @settings(max_examples=300, deadline=None, database=None)
    @given(mutated())
    def collect(src):
        ir = compile_or_diagnose(src)
        if ir is not None and len(accepted) < 12:
            accepted.append(emit_c(ir))

    collect()
    assert accepted, "no mutant was accepted; the mutation strategy is too destructive"
    cc = os.environ.get("CC", "cc")
    with tempfile.TemporaryDirectory() as tmp:
        for i, c in enumerate(accepted):
            f = Path(tmp) / f"m{i}.c"
            f.write_text(c)
            proc = subprocess.run([cc, "-std=c99", "-fsyntax-only", "-Wall", "-Wextra", "-Werror",
                                   "-I", str(REPO / "runtime" / "include"), str(f)],
                                  capture_output=True, text=True)
            assert proc.returncode == 0, proc.stderr
