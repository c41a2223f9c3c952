"""Generated simulators linked against the sanitized libnmrt (the
AddressSanitizer + UBSan build, $NM_BUILD_DIR), run through every kind of
work: simulations with exact and Padé delays, equilibrium, linearisation,
eigenvalues, frequency response, stiffness, and an optimisation on threads.
UBSan is built not to recover, so any finding fails the run."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BUILD = Path(os.environ["NM_BUILD_DIR"])
GAINS = REPO / "tests" / "e2e" / "models" / "stance_any_sign_gains.json"

RUNS = {  # model -> argument lists
    "models/stance/stance.nm": [
        ["--experiment", "nudge", "--params", GAINS, "--t-end", "1"],
        ["--delays", "pade:8", "--t-end", "0.5"],
        ["equilibrium", "--set", "Kv_ham=20"],
        ["eig", "--delays", "pade:5", "--params", GAINS],
        ["optimise", "negative", "--starts", "2", "--maxeval", "60", "--threads", "2"],
        ["optimise", "polish", "--params", GAINS, "--maxeval", "40"],
    ],
    "models/examples/pendulum_reflex.nm": [
        [],
        ["linearise", "--format", "json"],
        ["bode", "push", "theta", "--f", "0.1:10:20"],
    ],
    "models/he2001/single_muscle.nm": [
        ["--t-end", "0.5"],
        ["stiffness", "--position", "stretch", "--torque", "force"],
    ],
}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("asan")
    exes = {}
    for model in RUNS:
        exe = out / Path(model).stem
        proc = subprocess.run([sys.executable, "-m", "nmc", "build", str(REPO / model), "-o", str(exe)],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        assert b"__asan_init" in exe.read_bytes(), f"{exe} is not instrumented: is {BUILD} sanitized?"
        exes[model] = exe
    return exes


@pytest.mark.parametrize("model,args", [(m, a) for m, runs in RUNS.items() for a in runs],
                         ids=lambda v: " ".join(map(str, v)) if isinstance(v, list) else Path(v).stem)
def test_runs_clean_under_the_sanitizers(built, model, args):
    proc = subprocess.run([str(built[model]), *map(str, args)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "runtime error" not in proc.stderr and "Sanitizer" not in proc.stderr, proc.stderr[-3000:]
