"""The seed 001 stance model (models/stance/): its skeleton against the
seed's torque-control MRE and against energy conservation, its rest, and
its Table 3 pattern (docs/optimisation.md has the full runs)."""
from pathlib import Path

import numpy as np
import pytest

from conftest import BUILD, result, run_sim

HERE = Path(__file__).parent
STANCE = BUILD / "models" / "stance"



def test_stance_skeleton_falling_freely_keeps_its_energy(nmc_build):
    """No joint torques, no friction: the mechanical energy stays constant
    while 1.1 kJ turns kinetic in 0.6 s (rtol 1e-10; the velocity terms of
    the equations of motion are wrong if it does not)."""
    exe = nmc_build(HERE / "models" / "stance_free.nm")
    r = run_sim(exe, "--rtol", "1e-10", "--atol", "1e-12")
    assert r.code == 0, r.stderr
    energy, kinetic = r.column("energy"), r.column("kinetic")
    assert kinetic.max() > 1000
    assert np.abs(energy - energy[0]).max() < 1e-6 * kinetic.max()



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
    exe = STANCE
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
    exe = STANCE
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
    exe = STANCE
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

