"""The two time steppers: CVODE's BDF and ARKODE's ESDIRK, and the choice
between them (--method auto). Numbers against a tight BDF run (rtol 1e-10,
atol 1e-13): the largest difference over the recorded signals relative to
each signal's peak."""
import numpy as np
import pytest

from conftest import REPO
from nmc.simulator import SimulationError, Simulator

PAIR = REPO / "models" / "he2001" / "agonist_antagonist.nm"
BDF, DIRK = 1, 2  # nm_stats.method


def error(data, ref):
    return max(np.abs(data[n] - ref[n]).max() / np.abs(ref[n]).max() for n in ref.dtype.names[1:])


@pytest.fixture(scope="module")
def pair():
    sim = Simulator(PAIR, experiment="perturbation")
    ref = sim.run(t_end=0.5, rtol=1e-10, atol=1e-13)
    sim.run(rtol=1e-6, atol=1e-9)  # back to the defaults for the runs below
    return sim, ref


def test_noise_held_1_ms_takes_esdirk_with_a_sixth_of_the_steps(pair):
    """The pair's perturbation: a noise held 1 ms restarts the solver 1,000
    times a second. auto takes ESDIRK there (measured 1,773 steps and an
    error of 1.1e-5 in 0.5 s), which BDF takes 12,049 steps for (8.2e-6)."""
    sim, ref = pair
    sim.method("auto")
    auto = sim.run()
    auto_stats = sim.stats()
    sim.method("bdf")
    bdf = sim.run()
    bdf_stats = sim.stats()
    sim.method("auto")
    assert auto_stats["method"] == DIRK and bdf_stats["method"] == BDF
    assert auto_stats["steps"] < bdf_stats["steps"] / 5
    assert error(auto, ref) < 2 * error(bdf, ref)
    assert error(auto, ref) < 3e-5


@pytest.mark.parametrize("model, experiment", [("he2001/single_muscle.nm", "ramp_hold"),
                                               ("stance/stance.nm", "nudge")])
def test_smooth_runs_keep_bdf(model, experiment):
    """Few breakpoints (the ramp's corners, the delays' shifts): BDF, which
    needs fewer right-hand sides there (ESDIRK takes 12 a step; on the
    stance model it is 60-690x slower)."""
    sim = Simulator(REPO / "models" / model, experiment=experiment)
    sim.run(t_end=0.6)
    assert sim.stats()["method"] == BDF


def test_esdirk_matches_bdf_on_the_he_muscle():
    """Both steppers within the tolerance's reach of a tight run (measured:
    BDF 3.2e-6, ESDIRK 2.4e-6) on a run that steps past the delays."""
    sim = Simulator(REPO / "models" / "he2001" / "single_muscle.nm", experiment="ramp_hold")
    ref = sim.run(rtol=1e-10, atol=1e-13)
    sim.run(rtol=1e-6, atol=1e-9)
    for kind, code in (("bdf", BDF), ("dirk", DIRK)):
        sim.method(kind)
        out = sim.run()
        assert sim.stats()["method"] == code
        assert error(out, ref) < 1e-5, kind


def test_method_refuses_an_unknown_kind():
    sim = Simulator(PAIR)
    with pytest.raises(SimulationError, match="method: expected auto, bdf, dirk or erk, got 'rk4'"):
        sim.method("rk4")
