"""The in-process API (nmc.simulator): the same numbers as the simulator's
CSV, params and errors through the C API, reuse across runs."""
from pathlib import Path

import numpy as np
import pytest

from nmc.simulator import SimulationError, Simulator

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def oscillator():
    return Simulator(REPO / "models" / "examples" / "oscillator.nm", experiment="release")


def test_run_equals_the_simulators_csv(oscillator, sim):
    data = oscillator.run()
    names, _, table = sim("oscillator", "--experiment", "release").table()
    assert list(data.dtype.names) == names
    for i, name in enumerate(names):
        np.testing.assert_array_equal(data[name], table[:, i])


def test_params_and_repeated_runs(oscillator):
    oscillator.set("k", "400 N/m")
    assert oscillator.param("k") == 400.0
    stiff = oscillator.run(t_end=0.5, sample=0.001)
    oscillator.set("k", 100.0)
    soft = oscillator.run(t_end=0.5, sample=0.001)
    assert stiff.shape == soft.shape == (501,)
    assert not np.array_equal(stiff["x"], soft["x"])
    again = oscillator.run(t_end=0.5, sample=0.001)
    np.testing.assert_array_equal(again["x"], soft["x"])


def test_errors_carry_the_runtimes_message(oscillator):
    with pytest.raises(SimulationError, match=r"^unknown param 'kk' \(did you mean 'k'\?\)$"):
        oscillator.set("kk", 1.0)
    with pytest.raises(SimulationError, match="outside its bounds"):
        oscillator.set("k", 1e6)
    with pytest.raises(SimulationError, match="unknown experiment"):
        oscillator.select("nope")


def test_model_errors_are_diagnostics(tmp_path):
    bad = tmp_path / "bad.nm"
    bad.write_text("model bad\nstate x = 1\nx' = -y\n")
    with pytest.raises(SimulationError, match=r"bad.nm:3:7: error: unknown name 'y'"):
        Simulator(bad)


def test_system_is_the_solvers_own():
    """Simulator.system() hands another integrator the equations nm solves:
    SciPy's Radau on it lands where nm's run does (measured 2e-11 of the
    peak); with Padé delays it has the filter states after the model's, at
    rest; exact delays are refused, with the reason."""
    from scipy.integrate import solve_ivp
    osc = Simulator(REPO / "models" / "examples" / "oscillator.nm", experiment="release")
    y0, f = osc.system()
    np.testing.assert_array_equal(y0, osc.initial())
    ref = osc.run(rtol=1e-10, atol=1e-13)
    r = solve_ivp(f, (0.0, ref["t"][-1]), y0, method="Radau", rtol=1e-10, atol=1e-13, t_eval=ref["t"])
    for k, name in enumerate(("x", "v")):
        assert np.abs(r.y[k] - ref[name]).max() < 1e-8 * np.abs(ref[name]).max(), name

    he = Simulator(REPO / "models" / "he2001" / "single_muscle.nm", experiment="ramp_hold")
    with pytest.raises(SimulationError, match=r"^the system with exact delays needs a run's "
                                              r"history: set Padé delays"):
        he.system()
    he.delays("pade:3")
    y0, f = he.system()
    n = he.initial().size
    assert y0.size == n + 5 * 3  # five delays, three filter states each
    np.testing.assert_array_equal(y0[:n], he.initial())
    # each filter starts at rest at its quantity's value at t = 0: it does
    # not move then, while the model's states do
    dy = f(0.0, y0)
    assert dy.size == y0.size and np.all(dy[n:] == 0.0) and np.any(dy[:n] != 0.0)
    with pytest.raises(SimulationError, match="delays: expected exact or pade:N, got 'pade'"):
        he.delays("pade")


@pytest.mark.parametrize("order, message", [
    (9, "the Padé order must be 1 to 8, got 9"),  # (it had been cleared: an empty message)
    (-1, r"the Padé order must be 0 \(as the delays are set\) to 8, got -1"),
    # the delays as inputs of their own: the eigenvalues of the loop opened at each
    (0, "the model has delays; its MRE needs them in Padé form: a Padé order of 1 to 8"),
])
def test_mre_needs_the_delays_in_pade_form(order, message):
    he = Simulator(REPO / "models" / "he2001" / "single_muscle.nm")
    with pytest.raises(SimulationError, match=f"^{message}$"):
        he.mre(order)
    assert np.isfinite(he.mre(3))
    he.delays("pade:3")
    assert he.mre(0) == he.mre(3)


def test_delays_refuses_what_is_not_a_mode(oscillator):
    with pytest.raises(SimulationError, match=r"^delays: expected exact or pade:N, got None$"):
        oscillator.delays(None)
