"""Optimisation with NLopt against known optima, reproducibility, and
failures that must be reported."""
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import BUILD, run_sim

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def double_root(nmc_build):
    return nmc_build(HERE / "models" / "opt_double_root.nm")


def result(r):
    assert r.code == 0, r.stderr
    return json.loads(r.stdout)


def test_mre_optimum_is_the_double_root(double_root):
    """a = 1/s, T = 0.5 s: k* = e^(aT - 1)/T = 1.21306, MRE* = a - 1/T = -1."""
    res = result(run_sim(double_root, "optimise", "double_root"))
    k_star = math.exp(1 * 0.5 - 1) / 0.5
    assert res["params"]["k"] == pytest.approx(k_star, abs=1e-3)
    assert res["best"] == pytest.approx(-1.0, abs=1e-3)
    assert res["result"].endswith("REACHED") or res["result"] == "SUCCESS"


def test_same_seed_same_result_bit_for_bit(double_root):
    a = result(run_sim(double_root, "optimise", "spread"))
    b = result(run_sim(double_root, "optimise", "spread"))
    for r in (a, b):
        r.pop("seconds")
    assert a == b
    assert len(a["starts"]) == 3
    values = {s["objective"] for s in a["starts"]}
    assert len(values) > 1           # independent starts spread (60 evaluations each)


def test_threads_do_not_change_the_result(double_root):
    """Starts run on threads, each with its own copy of the simulation: one
    thread or three, the JSON is the same bit for bit."""
    one = result(run_sim(double_root, "optimise", "spread", "--threads", "1"))
    three = result(run_sim(double_root, "optimise", "spread", "--threads", "3"))
    for r in (one, three):
        r.pop("seconds")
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


def test_stance_skeleton_under_torque_control_has_the_seed_mre(nmc_build):
    """Table 1's skeleton under constant joint torques: the seed's Table 3
    gives MRE(OL_T) = +17.49 1/s (the value is given to 0.01)."""
    exe = nmc_build(HERE / "models" / "stance_torque.nm")
    r = run_sim(exe, "eig")
    assert r.code == 0, r.stderr
    mre = float(r.stdout.split("MRE ")[1].split()[0])
    assert mre == pytest.approx(17.49, abs=0.01)


def test_stance_rests_in_its_reference_posture_for_any_gain():
    """The resting stimulations hold the posture whatever the gains; with a
    velocity gain the residual at that exact rest is rounding noise above
    KINSOL's tolerance, which must not count as failing."""
    exe = BUILD / "models" / "stance"
    r = run_sim(exe, "equilibrium", "--set", "Kv_ham=20", "--set", "Kl_sol=-5")
    assert r.code == 0, r.stderr
    rows = {row[0]: float(row[2]) for row in (line.split(",") for line in r.stdout.splitlines()[2:])}
    assert rows["body.phi1"] == pytest.approx(1.46, abs=1e-12)
    assert rows["body.x_com"] == pytest.approx(0.0355, abs=5e-4)  # 18 % of a foot, as the seed's


def test_stance_reproduces_the_seed_table3_pattern(tmp_path):
    """shared/seeds/001, Table 3: delayed negative feedback cannot stabilise
    (MRE > 0); at its optimum some gains sit at zero, and allowing positive
    feedback from there lowers the MRE; without the delay it clearly
    stabilises. Short searches; docs/optimisation.md has the full runs."""
    exe = BUILD / "models" / "stance"
    short = ("--starts", "1", "--maxeval", "1500")
    negative = tmp_path / "negative.json"
    negative.write_text(run_sim(exe, "optimise", "negative", *short).stdout)
    stalled = tmp_path / "stalled.json"
    stalled.write_text(run_sim(exe, "optimise", "polish_negative", "--params", negative).stdout)
    floor = result(run_sim(exe, "optimise", "polish_negative", "--params", stalled))
    any_sign = result(run_sim(exe, "optimise", "polish", "--params", stalled))
    no_delay = result(run_sim(exe, "optimise", "negative", "--set", "T=0", *short))["best"]
    assert floor["best"] > 0.5
    assert min(floor["params"].values()) == 0          # a gain held at its bound
    assert any_sign["best"] < floor["best"] - 0.01  # where no search of gains >= 0 goes lower
    assert min(any_sign["params"].values()) < 0       # ... which turns positive
    assert no_delay < -0.5

def mre_of(exe, *args):
    r = run_sim(exe, "eig", *args)
    assert r.code == 0, r.stderr
    return float(r.stdout.split("MRE ")[1].split()[0])


def test_stance_gains_of_either_sign_at_the_edge_hold_with_exact_delays():
    """Gains that an either-sign search found barely stable (Padé 5): the MRE
    does not move with the Padé order (a filter state's linearisation step is
    sized by its weight in the filter's output: at N = 8 that weight is 1e4,
    and the old step gave MRE +78 1/s), and the nonlinear model with exact
    delays, nudged, first drifts and then returns, as an eigenvalue of
    -0.25 1/s says."""
    exe = BUILD / "models" / "stance"
    gains = HERE / "models" / "stance_any_sign_gains.json"
    mre = {n: mre_of(exe, "--delays", f"pade:{n}", "--params", gains) for n in (5, 6, 8)}
    assert mre[5] == pytest.approx(-0.25, abs=0.01)
    assert mre[6] == pytest.approx(mre[5], abs=1e-4)
    assert mre[8] == pytest.approx(mre[5], abs=1e-4)
    t, ankle = nudged(exe, gains)
    peak = np.abs(ankle).max()
    assert 2 < t[np.abs(ankle).argmax()] < 7      # the slow mode (0.04 Hz) peaks ...
    assert abs(ankle[-1]) < 0.9 * peak             # ... and decays by the end
    assert peak < 1e-3                             # small: the linear regime
    # the optimum of negative feedback (MRE +1.3 1/s), nudged alike, grows
    _, grows = nudged(exe, HERE / "models" / "stance_negative_gains.json")
    assert np.abs(grows[-100:]).max() > 100 * np.abs(grows[:100]).max()


def nudged(exe, gains):
    """Time and ankle angle of the nudge experiment (exact delays)."""
    r = run_sim(exe, "--experiment", "nudge", "--params", gains, "--record", "body.ankle")
    assert r.code == 0, r.stderr
    return r.column("t"), r.column("body.ankle")
