"""Helpers shared by the compiler tests."""
import os
import subprocess
import textwrap
from pathlib import Path

import pytest

from nmc.diagnostics import NmErrors, render
from nmc.pipeline import front_end


def diagnose(source: str, file: str = "m.nm") -> list[str]:
    """Every diagnostic's rendered text for a model source (dedented)."""
    text = textwrap.dedent(source).lstrip("\n")
    try:
        front_end(text, file)
    except NmErrors as e:
        return [render(x, {file: text}) for x in e.errors]
    return []


REPO = Path(__file__).resolve().parents[2]
CC = os.environ.get("CC", "cc")


def compile_c(c: str, *flags: str) -> None:
    """Compile generated C (-c, no link, and flags, e.g. -O2) as models are
    built; fail on any diagnostic."""
    proc = subprocess.run([CC, "-std=c99", *flags, "-c", "-Wall", "-Wextra", "-Werror", "-x", "c",
                           "-", "-o", os.devnull, "-I", str(REPO / "runtime" / "include")],
                          input=c, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]


@pytest.fixture
def first_error():
    """The first line of the first diagnostic (file:line:col: error: ...)."""
    def get(source: str) -> str:
        errs = diagnose(source)
        assert errs, "expected a diagnostic, the model compiled"
        return errs[0].splitlines()[0]
    return get


# CI runs the property tests on a fixed set of examples (reproducible);
# elsewhere each run explores new ones.
from hypothesis import settings  # noqa: E402

settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
