"""Stimuli against their definitions, and their integrals (exact because
the solver stops at every corner)."""
from pathlib import Path

import numpy as np
import pytest

from conftest import run_sim

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def run(nmc_build):
    r = run_sim(nmc_build(HERE / "models" / "stimuli.nm"), "--rtol", "1e-10", "--atol", "1e-13")
    assert r.code == 0, r.stderr
    names, _, data = r.table()
    return {n: data[:, i] for i, n in enumerate(names)}


def test_table_interpolates_and_holds(run):
    t = run["t"]
    tab_t, tab_v = [0, 0.25, 0.5, 0.75], [0, 1, -1, 2]
    np.testing.assert_allclose(run["ft"], np.interp(t, tab_t, tab_v), atol=1e-12)
    # the integral of the piecewise-linear table, exact at the 1e-9 level
    fine = np.linspace(0, 1, 200001)
    ref = np.concatenate([[0], np.cumsum(0.5 * (np.interp(fine[1:], tab_t, tab_v)
                                                + np.interp(fine[:-1], tab_t, tab_v)) * np.diff(fine))])
    np.testing.assert_allclose(run["xt"], np.interp(t, fine, ref), atol=1e-9)


def test_ramp_pulse_step_integrals(run):
    t = run["t"]
    fr = np.interp(t, [0.2, 0.7], [1, 3])
    xr = np.where(t < 0.2, t, np.where(t < 0.7, 0.2 + (t - 0.2) + (t - 0.2) ** 2 * 2,
                                       0.2 + 0.5 + 0.5 + 3 * (t - 0.7)))
    np.testing.assert_allclose(run["xr"], xr, atol=1e-9)
    xp = 2 * np.clip(t - 0.3, 0, 0.25) + np.maximum(t - 0.6, 0)
    np.testing.assert_allclose(run["xp"], xp, atol=1e-9)
    np.testing.assert_allclose(run["fr"], fr, atol=1e-12)


def test_sine(run):
    t = run["t"]
    np.testing.assert_allclose(run["fs"], np.sin(2 * np.pi * 2 * t + 0.5), atol=1e-12)


def test_noise_is_held_and_reproducible(run, nmc_build):
    t, fn = run["t"], run["fn"]
    holds = np.floor(t / 0.05 + 1e-9).astype(int)
    for h in np.unique(holds):
        assert np.ptp(fn[holds == h]) == 0.0                 # constant within each 50 ms hold
    assert len(np.unique(fn)) == len(np.unique(holds))
    again = run_sim(nmc_build(HERE / "models" / "stimuli.nm"), "--record", "fn")
    np.testing.assert_array_equal(again.column("fn"), fn)   # a pure function of (seed, hold)
