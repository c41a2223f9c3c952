"""Helpers for end-to-end tests: run the simulators that CMake built from
models/ (in $NM_BUILD_DIR/models) and read their CSV output."""
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
BUILD = Path(os.environ.get("NM_BUILD_DIR", REPO / "build"))


class Run:
    """A finished simulator run: exit code, stderr, and the CSV it printed."""

    def __init__(self, proc):
        self.code = proc.returncode
        self.stdout = proc.stdout
        self.stderr = proc.stderr

    def table(self):
        """(names, units, data array with one row per sample)."""
        lines = self.stdout.splitlines()
        names = lines[0].split(",")
        assert lines[1].startswith("# units: "), lines[1]
        units = lines[1][len("# units: "):].split(",")
        assert re.fullmatch(r"# nm \d+\.\d+\.\d+, model \w+, sha256:[0-9a-f]{64}", lines[2]), lines[2]
        body = "\n".join(lines[3:])
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2) if body else np.empty((0, len(names)))
        return names, units, data

    def column(self, name):
        names, _, data = self.table()
        return data[:, names.index(name)]


def run_sim(exe, *args, timeout=60) -> Run:
    """Run a simulator with arguments; never raises on a non-zero exit."""
    return Run(subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True,
                              timeout=timeout))


def result(r: Run):
    """The JSON a successful run printed (optimise, linearise --format json)."""
    assert r.code == 0, r.stderr
    return json.loads(r.stdout)


@pytest.fixture
def sim():
    """sim("decay", "--set", "k=3") runs build/models/decay."""
    def go(model, *args):
        exe = BUILD / "models" / model
        assert exe.exists(), f"{exe} was not built"
        return run_sim(exe, *args)
    return go


@pytest.fixture(scope="session")
def nmc_build(tmp_path_factory):
    """nmc_build(path) builds a model outside the tree with `nmc build`."""
    out = tmp_path_factory.mktemp("exe")

    def go(model_path):
        exe = out / Path(model_path).stem
        proc = subprocess.run([sys.executable, "-m", "nmc", "build", str(model_path), "-o", str(exe)],
                              capture_output=True, text=True, env={**os.environ, "NM_BUILD_DIR": str(BUILD)})
        assert proc.returncode == 0, proc.stderr
        return exe
    return go
