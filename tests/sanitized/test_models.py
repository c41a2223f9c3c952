"""Generated simulators linked against the sanitized libnmrt (the
AddressSanitizer + UBSan build, $NM_BUILD_DIR), run through every kind of
work: simulations with exact and Padé delays, equilibrium, linearisation,
eigenvalues, frequency response, stiffness, and an optimisation on threads;
and every analysis sub-command in both delay modes on the two largest
models (stance; the He pair), where the Padé states outnumber the model's
and an array sized by one count but filled by the other corrupts the heap.
UBSan is built not to recover, so any finding fails the run."""
import os
import re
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
        ["--method", "dirk", "--stats"],  # ESDIRK steps past the delay, some taken back
        ["--method", "erk", "--stats"],  # ERK: its own dense output, stops at shifted corners
        ["linearise", "--format", "json"],
        ["bode", "push", "theta", "--f", "0.1:10:20"],
    ],
    "models/he2001/single_muscle.nm": [
        ["--t-end", "0.5"],
        ["--t-end", "0.5", "--method", "dirk", "--max-step", "4ms"],
        ["--t-end", "0.5", "--method", "erk", "--stats"],  # ERK: steps taken back
        ["stiffness", "--position", "stretch", "--torque", "force"],
    ],
    # arrays of instances: the runtime's expansion, a delay per element
    "tests/e2e/models/reflex_pool_array.nm": [
        ["--t-end", "0.3", "--set", "m.ia_gain=0.03nA/pps", "--record", "m.force,n.rate"],
        ["--delays", "pade:4", "--t-end", "0.2"],
        ["eig", "--delays", "pade:3"],
        ["--list"],
    ],
    "models/pool/fuglevand1993.nm": [  # 240 states: KLU in the runs and in KINSOL
        ["--t-end", "1", "--stats"],
        ["equilibrium", "--set", "E0=20"],
        ["--start", "equilibrium", "--set", "E0=20", "--t-end", "0.2"],
        # the named frames: arrays of 120, filled in part
        ["--t-end", "0.2", "--record", "force,pool[3].rate", "--lcm-log", os.devnull],
    ],
}


# The He pair with two optimise blocks of its own (it declares none): one at
# its rest (MRE, Padé whatever --delays says), one over a run (in the run's
# delay mode).
PAIR = "models/he2001/agonist_antagonist.nm"
PAIR_OPTIMISE = """
optimise at_rest {
  vary clamped in [0, 0.5]
  minimise mre
  maxeval 4
}
optimise over_run {
  vary clamped in [0, 0.5]
  minimise integral(position^2) over drive_step
  maxeval 3
}
"""


def analyses(delays):
    """Every analysis sub-command (and --start equilibrium) on stance and the
    He pair in one delay mode: (model, args) pairs."""
    d = ["--delays", delays]
    stance = [
        ["equilibrium", *d],
        ["linearise", "--format", "json", *d],
        ["linearise", "--format", "csv", "--inputs", "push", "--outputs", "body.phi1,body.x_com", *d],
        ["eig", *d],
        ["stiffness", "--position", "body.phi1,body.phi2,body.phi3",
         "--torque", "body.tau_a,body.tau_k,body.tau_h", *d],
        ["bode", "push", "body.phi1", "--f", "0.1:10:4", *d],
        ["optimise", "polish", "--maxeval", "10", *d],
        ["--start", "equilibrium", "--t-end", "0.05", *d],
    ]
    pair = [
        ["equilibrium", *d],
        ["linearise", "--format", "json", *d],
        ["eig", *d],
        ["stiffness", "--position", "y", "--torque", "ag_force,ant_force", *d],
        ["stiffness", "--experiment", "perturbation", "--position", "perturbation_noise",
         "--torque", "ag_force,ant_force", *d],
        ["bode", "command", "load", "--f", "0.1:10:4", *d],
        ["optimise", "at_rest", *d],
        ["optimise", "over_run", "--t-end", "0.2", *d],
        ["--start", "equilibrium", "--t-end", "0.05", *d],
    ]
    return [("models/stance/stance.nm", a) for a in stance] + [(PAIR, a) for a in pair]


# exact and Padé; the settling run's fallback on a rest far from the start
# (stance's far rest: the biarticular muscles without force and no floor on
# the active states, as in tests/hostile/test_analysis.py)
FAR_REST = ["--set", "q_off=0", "--set", "s_gas=0", "--set", "s_rf=0", "--set", "s_ham=0"]
MATRIX = analyses("exact") + analyses("pade:3") + [
    ("models/stance/stance.nm", ["eig", *FAR_REST, "--delays", "pade:5"]),
    ("models/stance/stance.nm", ["stiffness", "--position", "body.phi1", "--torque", "body.tau_a",
                                 *FAR_REST, "--delays", "pade:2"]),
]
EIG_REFUSAL = ("error: eig: the model has delays; its eigenvalues need them in Padé form: "
               "add --delays pade:N (e.g. pade:5)\n")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("asan")
    pair = out / "he2001_pair.nm"  # `use std.he2001` resolves from any directory
    pair.write_text((REPO / PAIR).read_text() + PAIR_OPTIMISE)
    exes = {}
    for model in {**RUNS, PAIR: None}:
        source = pair if model == PAIR else REPO / model
        exe = out / Path(model).stem
        proc = subprocess.run([sys.executable, "-m", "nmc", "build", str(source), "-o", str(exe)],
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


@pytest.mark.parametrize("model,args", MATRIX,
                         ids=lambda v: " ".join(map(str, v)) if isinstance(v, list) else Path(v).stem)
def test_every_analysis_in_both_delay_modes(built, model, args):
    proc = subprocess.run([str(built[model]), *args], capture_output=True, text=True, timeout=300)
    assert "runtime error" not in proc.stderr and "Sanitizer" not in proc.stderr, proc.stderr[-3000:]
    if args[0] == "eig" and "exact" in args:  # delayed models need Padé: one clean line
        assert (proc.returncode, proc.stdout, proc.stderr) == (2, "", EIG_REFUSAL)
        return
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout and not re.search(r"\b(nan|inf)\b", proc.stdout, re.I), proc.stdout[-3000:]
