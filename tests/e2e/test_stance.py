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


def rest_of(exe, *args):
    """The residual and the values of `equilibrium` (None if it fails)."""
    r = run_sim(exe, "equilibrium", *args)
    if r.code != 0:
        return None
    lines = r.stdout.splitlines()
    residual = float(lines[0].split("residual ")[1].split()[0])
    return residual, {row[0]: float(row[2]) for row in (line.split(",") for line in lines[2:])}


def test_stance_cocontraction_keeps_the_posture_and_the_active_state_bound():
    """The six cocontraction params s_*, the bound q_max and the fibre length
    lce_rest, drawn at random: the closed-form rest is the reference posture
    (KINSOL does not move it) and every muscle's active state lies in
    [q_off, q_max]; where the biarticular muscles leave a pair more than it
    can balance, the rest does not exist and `equilibrium` fails."""
    rng = np.random.default_rng(12)
    held = 0
    for _ in range(24):
        draw = {f"s_{n}": rng.uniform(0, 1) for n in ("a", "k", "h", "gas", "rf", "ham")}
        draw |= {"q_max": rng.uniform(0.1, 0.995), "lce_rest": rng.uniform(0.8, 1)}
        args = [a for k, v in draw.items() for a in ("--set", f"{k}={v!r}")]
        rest = rest_of(STANCE, *args)
        if rest is None:
            continue
        held += 1
        residual, values = rest
        assert residual < 1e-9, draw
        for phi, ref in (("body.phi1", 1.46), ("body.phi2", 1.66), ("body.phi3", 1.46)):
            assert values[phi] == pytest.approx(ref, abs=1e-12), draw
        assert 0.006 <= values["max_active"] <= draw["q_max"] + 1e-9, draw
    assert held >= 12   # most draws hold the posture


def test_stance_open_loop_optimum_is_within_the_seeds_factor():
    """OL_9: the cocontraction of tools/stance/table3.py's open-loop search
    (active states up to 0.995) gives MRE +2.262 1/s, within a factor 1.5 of
    the seed's +2.51, and ankle and knee stiffness within a factor 2 of its
    172 and 252 N*m/rad (the hip's 265 against 748 is not:
    docs/optimisation.md)."""
    ol9 = HERE / "models" / "stance_open_loop.json"
    mre = mre_of(STANCE, "--delays", "pade:5", "--params", ol9)
    assert mre == pytest.approx(2.262, abs=0.002)
    assert 2.51 / 1.5 < mre < 2.51 * 1.5
    ankle, knee, hip = joint_stiffness(STANCE, "--params", ol9)
    assert 172 / 2 < ankle < 172 * 2 and 252 / 2 < knee < 252 * 2
    assert hip == pytest.approx(265, abs=1)
    # under the seed's bound of the closed-loop study (active states below
    # 0.25) the open loop's optimum is worse
    bounded = HERE / "models" / "stance_open_loop_bounded.json"
    assert rest_of(STANCE, "--params", bounded)[1]["max_active"] <= 0.25
    assert mre_of(STANCE, "--delays", "pade:5", "--params", bounded) == pytest.approx(5.769, abs=0.002)


def test_stance_closed_loop_optima_keep_the_active_states_below_the_bound():
    """The closed-loop optima of tools/stance/table3.py (gains jointly with
    the cocontraction) rest with every active state below the seed's 0.25,
    and delayed negative feedback stays unstable (+0.986 1/s)."""
    for name in ("negative", "any_sign"):
        gains = HERE / "models" / f"stance_{name}_gains.json"
        assert rest_of(STANCE, "--params", gains)[1]["max_active"] <= 0.25
    mre = mre_of(STANCE, "--delays", "pade:5", "--params", HERE / "models" / "stance_negative_gains.json")
    assert mre == pytest.approx(0.986, abs=0.001)


def joint_stiffness(exe, *args):
    """Ankle, knee and hip low-frequency stiffness (N*m/rad), as table3.py."""
    r = run_sim(exe, "stiffness", "--position", "body.phi1,body.phi2,body.phi3",
                "--torque", "body.tau_a,body.tau_k,body.tau_h", "--delta", "1e-5", *args)
    assert r.code == 0, r.stderr
    K = [[float(v) for v in line.split(",")[2:]] for line in r.stdout.splitlines() if ",linear," in line]
    return [-sum(K[j][j:]) for j in range(3)]


def test_stance_reproduces_the_seed_table3_pattern(tmp_path):
    """shared/seeds/001, Table 3: delayed negative feedback cannot stabilise
    (MRE > 0); at its optimum some gains sit at zero, and allowing positive
    feedback from there lowers the MRE; without the delay it clearly
    stabilises. Short searches (the global ones vary the cocontraction with
    the gains, the local polishes the gains alone); docs/optimisation.md has
    the full runs."""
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


def test_stance_gains_of_either_sign_hold_with_exact_delays():
    """The either-sign optimum of tools/stance/table3.py (gains and
    cocontraction, CL_DAF): the MRE does not move with the Padé order (a
    filter state's linearisation step is sized by its weight in the filter's
    output: at N = 8 that weight is 1e4, and the old step gave MRE +78 1/s),
    and the nonlinear model with exact delays, nudged, returns, as an
    eigenvalue of -0.65 1/s says."""
    exe = STANCE
    gains = HERE / "models" / "stance_any_sign_gains.json"
    mre = {n: mre_of(exe, "--delays", f"pade:{n}", "--params", gains) for n in (5, 6, 8)}
    assert mre[5] == pytest.approx(-0.647, abs=0.001)
    assert mre[6] == pytest.approx(mre[5], abs=1e-4)
    assert mre[8] == pytest.approx(mre[5], abs=1e-4)
    t, ankle = nudged(exe, gains)
    peak = np.abs(ankle).max()
    assert t[np.abs(ankle).argmax()] < 2            # the push's response peaks ...
    assert np.abs(ankle[-100:]).max() < 0.1 * peak  # ... and has decayed by the end
    assert peak < 1e-3                             # small: the linear regime
    # the optimum of negative feedback (CL_DNF, MRE +0.99 1/s), nudged alike, grows
    _, grows = nudged(exe, HERE / "models" / "stance_negative_gains.json")
    assert np.abs(grows[-100:]).max() > 100 * np.abs(grows[:100]).max()


def nudged(exe, gains):
    """Time and ankle angle of the nudge experiment (exact delays)."""
    r = run_sim(exe, "--experiment", "nudge", "--params", gains, "--record", "body.ankle")
    assert r.code == 0, r.stderr
    return r.column("t"), r.column("body.ankle")



def test_an_optimisation_result_names_the_params_it_was_given(tmp_path):
    """A search's result holds the params it was given but did not vary
    (here the cocontraction s_h, set), so that --params of it reproduces its
    objective: a local polish after a global search starts where the global
    one ended (its result once held the varied gains alone, and the polish
    started from the default cocontraction instead)."""
    out = tmp_path / "polished.json"
    r = run_sim(STANCE, "optimise", "polish_negative", "--maxeval", "60", "--set", "s_h=0.3")
    assert r.code == 0, r.stderr
    out.write_text(r.stdout)
    best = result(r)
    assert best["params"]["s_h"] == 0.3
    assert mre_of(STANCE, "--delays", "pade:5", "--params", out) == pytest.approx(best["best"], abs=1e-9)
