"""Helpers for the live (LCM) tests: the simulators CMake built, the
Python message types lcm-gen wrote into the build tree, and tools/nm-monitor."""
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BUILD = Path(os.environ.get("NM_BUILD_DIR", REPO / "build"))
sys.path.insert(0, str(BUILD / "lcm" / "python"))
MONITOR = REPO / "tools" / "nm-monitor"
from netns import URL  # noqa: E402,F401  (only ever inside a private network namespace)


def exe(model):
    path = BUILD / "models" / model
    assert path.exists(), f"{path} was not built"
    return path


def run(*args, timeout=120, **kw):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True, timeout=timeout, **kw)


def read_csv(path):
    """(names, rows as tuples of floats) of an nm CSV file."""
    lines = Path(path).read_text().splitlines()
    names = lines[0].split(",")
    rows = [tuple(float(x) for x in line.split(",")) for line in lines[2:]
            if line and not line.startswith("#")]  # the units', then the provenance row
    return names, rows
