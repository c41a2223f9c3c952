"""Sampled (discrete-time) states, on seed 002's recursive filter (eqs.
18-23): unity gain, stability exactly for |gamma_i| < 1, and the
electromechanical delay d shifting the response by exactly d."""
from pathlib import Path

import numpy as np
import pytest

from nmc.simulator import Simulator

MODEL = Path(__file__).resolve().parent / "models" / "emg_filter.nm"


def _step(**params):
    sim = Simulator(MODEL, "step_on")
    for k, v in params.items():
        sim.set(k, v)
    return sim.run()


def test_the_step_response_settles_at_1():
    for g1, g2 in ((-0.5, -0.5), (-0.9, 0.3), (0.6, -0.95)):
        u = _step(gamma1=g1, gamma2=g2)["f.activation"]
        assert u[-1] == pytest.approx(1.0, abs=1e-9), (g1, g2)


def test_stable_inside_the_unit_circle_unstable_outside():
    """Poles at -gamma1, -gamma2: |gamma| = 0.99 settles (slowly), 1.02
    grows without bound."""
    inside = _step(gamma1=-0.99, gamma2=0.2)["f.activation"]
    assert abs(inside[-1] - 1) < abs(inside[300] - 1) < 1  # converging
    outside = _step(gamma1=-1.02, gamma2=0.2)["f.activation"]
    assert abs(outside[-1]) > 100 * abs(outside[300]) > 0


def test_the_delay_shifts_the_response_by_exactly_d():
    """Nothing happens before 0.1 s + d (the sample there sees the step);
    the response with d = 40 ms is the d = 0 one 40 samples later, bit for
    bit."""
    a, b = _step(d=0.04), _step(d=0.0)
    ua, ub = a["f.activation"], b["f.activation"]
    assert np.all(ua[:140] == 0) and ua[140] == pytest.approx(0.25, abs=1e-15)  # alpha = 0.25
    assert np.array_equal(ua[40:], ub[:-40])


def test_values_are_held_between_samples():
    """Sampled every 1 ms and recorded every 0.25 ms: a value holds between
    samples (to rounding: CVODE carries it as a state of rate 0, and its
    interpolation moves it by 1 ulp) and changes only at multiples of 1 ms."""
    sim = Simulator(MODEL, "step_on")
    d = sim.run(sample=0.25e-3)
    u, t = d["f.activation"], d["t"]
    changes = t[1:][np.abs(np.diff(u)) > 1e-12]
    assert changes.size > 30
    assert np.abs(changes * 1000 - np.round(changes * 1000)).max() < 1e-9


def test_a_run_settles_at_the_gain_of_1():
    """Run in time under the constant excitation 0.5, the filter ends at 0.5."""
    sim = Simulator(MODEL, "constant")
    d = sim.run()
    assert d["f.activation"][-1] == pytest.approx(0.5, abs=1e-9)


def test_the_rest_is_the_maps_fixed_point(nmc_build):
    """`equilibrium` (KINSOL on (next - x) / T for the sampled states), from
    their initial 0: the rest is u1 = u2 = 0.5, each its own next value."""
    from conftest import run_sim
    r = run_sim(nmc_build(MODEL), "equilibrium", "--experiment", "constant")
    assert r.code == 0, r.stderr
    rest = {row.split(",")[0]: float(row.split(",")[2]) for row in r.stdout.splitlines()[2:]
            if row.split(",")[1] == "state"}
    assert rest == pytest.approx({"f.u1": 0.5, "f.u2": 0.5}, abs=1e-9)


@pytest.mark.parametrize("method", ["bdf", "dirk", "erk"])
def test_each_sample_is_taken_once(method):
    """A counter sampled every 1 ms beside a delayed table (corners every
    10 ms, whose images 90 ms on fall within rounding of sample times and
    are breakpoints of their own): n counts the samples, 100 every 0.1 s,
    with every stepper (before the fix a sample there was taken twice: 106
    by 0.1 s, 1,027 by 1 s); u holds the table's value 90 ms back."""
    sim = Simulator(MODEL.parent / "sample_count.nm", "count")
    sim.method(method)
    d = sim.run()
    assert list(d["n"]) == [round(t * 1000) for t in d["t"]]
    table = np.genfromtxt(MODEL.parent / "sample_count.csv", delimiter=",", names=True)
    late = d["t"] >= 0.1
    want = np.interp(np.round(d["t"][late] - 0.09, 9), table["t"], table["v"])
    np.testing.assert_allclose(d["u"][late], want, rtol=0, atol=1e-12)
