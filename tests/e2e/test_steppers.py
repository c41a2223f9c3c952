"""The time steppers: CVODE's BDF, ARKODE's ESDIRK and explicit RK, and the
choice between them (--method auto). Numbers against a tight BDF run (rtol 1e-10,
atol 1e-13): the largest difference over the recorded signals relative to
each signal's peak."""
import numpy as np
import pytest

from conftest import REPO
from nmc.simulator import SimulationError, Simulator

PAIR = REPO / "models" / "he2001" / "agonist_antagonist.nm"
BDF, DIRK, ERK = 1, 2, 3  # nm_stats.method
HERE = REPO / "tests" / "e2e"


def error(data, ref):
    return max(np.abs(data[n] - ref[n]).max() / np.abs(ref[n]).max() for n in ref.dtype.names[1:])


@pytest.fixture(scope="module")
def pair():
    sim = Simulator(PAIR, experiment="perturbation")
    ref = sim.run(t_end=0.5, rtol=1e-10, atol=1e-13)
    sim.run(rtol=1e-6, atol=1e-9)  # back to the defaults for the runs below
    return sim, ref


def test_noise_held_1_ms_takes_a_one_step_method(pair):
    """The pair's perturbation: a noise held 1 ms restarts the solver 1,000
    times a second. auto takes the explicit method there (the pair's fastest
    rate at the start, 1,000/s, times the breakpoints' 0.76 ms spacing is
    0.76, within Dormand-Prince's stability; measured 2,221 steps and an
    error of 1.8e-6 in 0.5 s), which BDF takes 12,049 steps for (8.2e-6) and
    ESDIRK 1,773 (1.1e-5) in more time."""
    sim, ref = pair
    sim.method("auto")
    auto = sim.run()
    auto_stats = sim.stats()
    sim.method("bdf")
    bdf = sim.run()
    bdf_stats = sim.stats()
    sim.method("dirk")
    dirk = sim.run()
    sim.method("auto")
    assert auto_stats["method"] == ERK and bdf_stats["method"] == BDF
    assert auto_stats["steps"] < bdf_stats["steps"] / 4
    assert error(auto, ref) < error(bdf, ref) and error(auto, ref) < error(dirk, ref)
    assert error(auto, ref) < 3e-5


@pytest.mark.parametrize("k, method", [(10.0, ERK), (1e6, DIRK)])
def test_noise_on_a_lag_takes_erk_unless_stiff(k, method):
    """x' = k (u - x), u a noise held 1 ms: at k = 10/s the explicit method
    (10/s x 1 ms is far within its stability), at k = 1e6/s ESDIRK (an
    explicit step would be held to ~3 us; measured 39,121 steps for 1 s).
    Either follows a tight BDF run to 1e-4 of the peak (measured 1.9e-9 and
    1.7e-7)."""
    sim = Simulator(HERE / "models" / "noisy_lag.nm", experiment="noisy")
    sim.set("k", k)
    sim.method("bdf")
    ref = sim.run(rtol=1e-10, atol=1e-13)
    sim.method("auto")
    run = sim.run(rtol=1e-6, atol=1e-9)
    assert sim.stats()["method"] == method
    assert error(run, ref) < 1e-4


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
