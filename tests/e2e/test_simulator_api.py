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
