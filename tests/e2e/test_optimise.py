"""Optimisation with NLopt against known optima, reproducibility, and
failures that must be reported."""
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import result, run_sim

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def double_root(nmc_build):
    return nmc_build(HERE / "models" / "opt_double_root.nm")



def test_mre_optimum_is_the_double_root(double_root):
    """a = 1/s, T = 0.5 s: k* = e^(aT - 1)/T = 1.21306, MRE* = a - 1/T = -1."""
    res = result(run_sim(double_root, "optimise", "double_root"))
    k_star = math.exp(1 * 0.5 - 1) / 0.5
    assert res["params"]["k"] == pytest.approx(k_star, abs=1e-3)
    assert res["best"] == pytest.approx(-1.0, abs=1e-3)
    assert res["result"].endswith("REACHED") or res["result"] == "SUCCESS"


def test_same_seed_same_result_bit_for_bit(double_root):
    a = run_sim(double_root, "optimise", "spread")
    b = run_sim(double_root, "optimise", "spread")
    assert a.stdout == b.stdout  # text, so that no key may hold the run's time
    a = result(a)
    assert len(a["starts"]) == 3
    values = {s["objective"] for s in a["starts"]}
    assert len(values) > 1           # independent starts spread (60 evaluations each)


def test_threads_do_not_change_the_result(double_root):
    """Starts run on threads, each with its own copy of the simulation: one
    thread or three, the JSON is the same bit for bit."""
    one = result(run_sim(double_root, "optimise", "spread", "--threads", "1"))
    three = result(run_sim(double_root, "optimise", "spread", "--threads", "3"))
    assert one == three


def test_different_seeds_differ(double_root, tmp_path):
    model = tmp_path / "m.nm"
    text = (HERE / "models" / "opt_double_root.nm").read_text()
    model.write_text(text.replace("seed 11", "seed 12"))
    exe = tmp_path / "m"
    subprocess.run([sys.executable, "-m", "nmc", "build", str(model), "-o", str(exe)], check=True,
                   capture_output=True)
    a = result(run_sim(double_root, "optimise", "spread"))
    b = result(run_sim(exe, "optimise", "spread"))
    assert [s["objective"] for s in a["starts"]] != [s["objective"] for s in b["starts"]]


def test_fit_recovers_stiffness_and_damping(nmc_build, sim, tmp_path):
    """Data from the oscillator example (k = 100 N/m, c = 2 N*s/m)."""
    data = sim("oscillator", "--experiment", "release", "--record", "x", "--rtol", "1e-10",
               "--atol", "1e-13")
    (tmp_path / "data.csv").write_text(data.stdout)
    shutil.copy(HERE / "models" / "oscillator_fit.nm", tmp_path / "oscillator_fit.nm")
    exe = nmc_build(tmp_path / "oscillator_fit.nm")
    res = result(run_sim(exe, "optimise", "identify", "--rtol", "1e-10", "--atol", "1e-13"))
    assert res["params"]["k"] == pytest.approx(100.0, rel=1e-4)
    assert res["params"]["c"] == pytest.approx(2.0, rel=1e-4)


def test_integral_objective_improves_the_recovery(nmc_build, tmp_path):
    exe = nmc_build(HERE / "models" / "pendulum_opt.nm")

    def cost(*args):
        r = run_sim(exe, "--experiment", "push_recovery", *args)
        assert r.code == 0, r.stderr
        t, th = r.column("t"), r.column("theta")
        return float(sum(0.5 * (th[i] ** 2 + th[i + 1] ** 2) * (t[i + 1] - t[i])
                         for i in range(len(t) - 1)))
    r = run_sim(exe, "optimise", "recovery")
    res = result(r)
    out = tmp_path / "best.json"
    out.write_text(r.stdout)
    default = cost()
    tuned = cost("--params", str(out))                 # the JSON is accepted back
    assert tuned < 0.8 * default
    assert tuned == pytest.approx(res["best"], rel=1e-6)


def test_stabilise_example_of_the_manual_runs(nmc_build):
    res = result(run_sim(nmc_build(HERE / "models" / "pendulum_opt.nm"), "optimise", "stabilise"))
    assert res["best"] < 0


def test_infeasible_constraint_is_reported(double_root):
    r = run_sim(double_root, "optimise", "impossible")
    assert r.code == 1
    assert r.stderr.strip().splitlines()[-1].startswith(
        "error: optimise impossible: the constraint mre < -5 cannot be met")


def test_a_constraint_at_the_equilibrium_caps_the_gain(nmc_build):
    """x' = u - k x rests at u/k: minimising the MRE (-k) subject to x > 0.5
    at rest gives k = u/0.5 = 2 1/s exactly (COBYLA)."""
    exe = nmc_build(HERE / "models" / "opt_rest_constraint.nm")
    res = result(run_sim(exe, "optimise", "capped"))
    assert res["params"]["k"] == pytest.approx(2.0, abs=1e-6)
    assert res["best"] == pytest.approx(-2.0, abs=1e-6)
    r = run_sim(exe, "optimise", "unreachable")
    assert r.code == 1
    assert r.stderr.strip().splitlines()[-1] == (
        "error: optimise unreachable: the constraint x > 20 cannot be met: the best point found has x 10")


def test_unknown_optimisation(double_root):
    r = run_sim(double_root, "optimise", "nope")
    assert r.code == 2
    assert r.stderr.strip() == "error: unknown optimisation 'nope' (the model has 'double_root', ...)"


def test_the_result_names_the_params_in_their_declared_units(tmp_path, nmc_build):
    """params stays SI (--params reads it back); params_declared says the same
    in the declaration's unit, here ms. x' = -x / tau: x(1 s) is largest at
    the upper bound, 500 ms."""
    model = tmp_path / "opt_ms.nm"
    model.write_text('model opt_ms "A time constant declared in ms"\n'
                     "param tau = 100 ms in [10, 500]\n"
                     "state x = 1\n"
                     "x' = -x / tau\n"
                     "experiment run { duration 1 s }\n"
                     "optimise slow {\n  vary tau\n  minimise final(-x) over run\n"
                     "  algorithm local\n  maxeval 200\n}\n")
    res = result(run_sim(nmc_build(model), "optimise", "slow"))
    assert res["params"]["tau"] == pytest.approx(0.5, rel=1e-6)
    declared = res["params_declared"]
    assert declared == {"tau": {"value": pytest.approx(res["params"]["tau"] * 1e3, rel=1e-15),
                                "unit": "ms"}}
