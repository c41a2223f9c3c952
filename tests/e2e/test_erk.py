"""--method erk: ARKODE's explicit Runge-Kutta (Dormand-Prince 5(4)) with
nm's quintic dense output, against closed forms, with and without delays.
Errors are relative to the solution's peak; the measured values are in
each test's docstring."""
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, run_sim
from nmc.simulator import Simulator
from test_delays import rel_error, unit_dde

HERE = Path(__file__).parent
ERK = 3  # nm_stats.method


@pytest.fixture(scope="module")
def dde_unit(nmc_build):
    return nmc_build(HERE / "models" / "dde_unit.nm")


def stats_line(r):
    return r.stderr.split("stats: ")[1]


def test_unit_dde_pieces_are_held_exactly(dde_unit):
    """x' = -x(t - 1) on [0, 5]: each piece is a polynomial of degree <= 5,
    which the method and its quintic past hold to rounding (measured 8.5e-15
    in 15 steps at rtol 1e-6; with ARKODE's cubic Hermite as the past it
    was 2.6e-3)."""
    r = run_sim(dde_unit, "--method", "erk", "--rtol", "1e-6", "--atol", "1e-9", "--stats")
    assert r.code == 0, r.stderr
    t, x = r.column("t"), r.column("x")
    assert rel_error(x, unit_dde(t)) < 1e-12
    assert int(stats_line(r).split(" steps")[0]) < 40


def test_error_falls_with_tolerance_past_a_short_delay(dde_unit):
    """T = 0.3 s over 3 s (pieces up to degree 11; steps pass the delay and
    extrapolate it): the error stays below rtol and falls with it
    (measured 4.5e-7, 4.2e-9, 3.2e-11 at rtol 1e-5, 1e-7, 1e-9, in 17-41
    steps)."""
    errors = []
    for rtol in (1e-5, 1e-7, 1e-9):
        r = run_sim(dde_unit, "--set", "T=0.3", "--t-end", "3", "--method", "erk",
                    "--rtol", rtol, "--atol", rtol * 1e-3)
        assert r.code == 0, r.stderr
        t, x = r.column("t"), r.column("x")
        errors.append(rel_error(x, unit_dde(t, T=0.3)))
        assert errors[-1] < rtol, (rtol, errors)
    assert errors[0] > 10 * errors[1] > 100 * errors[2]


@pytest.mark.parametrize("rtol, bound", [(1e-4, 1e-4), (1e-6, 1e-6), (1e-9, 1e-9)])
def test_decay_matches_its_closed_form(sim, rtol, bound):
    """x' = -2 x, x(0) = 1: x = exp(-2 t) on the 10 ms samples, which come
    from the dense output between steps (measured 2.0e-6, 2.6e-8, 2.5e-11)."""
    r = sim("decay", "--method", "erk", "--rtol", rtol, "--atol", rtol * 1e-3)
    assert r.code == 0, r.stderr
    t, x = r.column("t"), r.column("x")
    assert rel_error(x, np.exp(-2 * t)) < bound


def test_oscillator_matches_its_closed_form_in_fewer_steps_than_bdf(sim):
    """The damped oscillator (zeta 0.1, 10 rad/s) at rtol 1e-8: measured
    1.3e-9 in 339 steps, BDF 1.3e-7 in 480."""
    wn, z = 10.0, 0.1
    wd = wn * math.sqrt(1 - z * z)
    steps = {}
    for method in ("erk", "bdf"):
        r = sim("oscillator", "--experiment", "release", "--rtol", "1e-8", "--atol", "1e-11",
                "--method", method, "--stats")
        assert r.code == 0, r.stderr
        t, x = r.column("t"), r.column("x")
        exact = 0.01 * np.exp(-z * wn * t) * (np.cos(wd * t) + z * wn / wd * np.sin(wd * t))
        if method == "erk":
            assert rel_error(x, exact) < 1e-8
        steps[method] = int(stats_line(r).split(" steps")[0])
    assert steps["erk"] < steps["bdf"]


def test_stats_count_no_jacobian_and_no_linear_solve():
    """The pendulum's push (restarts at its edges, stops at the edges and
    the history's start shifted by the delays): right-hand sides are 6 a
    step, and 2 for the first step after each restart or stop (4 where
    its stages are not at hand; measured 549 in 81 steps, 3 restarts)."""
    sim = Simulator(REPO / "models" / "examples" / "pendulum_reflex.nm",
                    experiment="push_recovery")
    sim.method("erk")
    sim.run(rtol=1e-6, atol=1e-9)
    s = sim.stats()
    assert s["method"] == ERK
    assert s["jac"] == s["jac_rhs"] == s["setups"] == s["conv_fails"] == 0
    assert s["t_linear"] == 0.0
    assert 6 * s["steps"] <= s["rhs"] <= 6 * s["steps"] + 4 * 40 + 10
    assert s["restarts"] >= 3


def test_stats_line_names_the_method(dde_unit):
    r = run_sim(dde_unit, "--method", "erk", "--stats")
    assert r.code == 0, r.stderr
    line = stats_line(r)
    assert "0 for 0 Jacobians" in line and "0 linear-solver setups" in line
    assert "no linear solver" in line and "(ARKODE ERK;" in line


def test_failure_flushes_rows_and_says_when(nmc_build):
    """x' = x^2 blows up at t = 1 s: the rows computed are written and right
    up to 0.99 s, and one line says when and why. (The error test, relative
    to |x|, lets the explicit steps reach t = 1 s itself, x = 2.1e9 where x
    is infinite; BDF stops at 0.999999 s on the non-finite derivative. A
    non-finite derivative in a stage is retried with shorter steps.)"""
    r = run_sim(nmc_build(HERE / "models" / "blowup.nm"), "--method", "erk",
                "--rtol", "1e-8", "--atol", "1e-12")
    assert r.code != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: solver failed at t = "), lines[0]
    assert "x (blowup.nm:5)" in lines[0]
    t, x = r.column("t"), r.column("x")
    assert t[-1] >= 0.99
    ok = t <= 0.99 + 1e-9
    assert np.max(np.abs(x[ok] - 1 / (1 - t[ok])) * (1 - t[ok])) < 1e-6


def test_a_stiff_model_runs_out_of_steps_and_says_so(nmc_build, tmp_path):
    """x' = -1e7 (x - cos t): an explicit step is bound by stability at
    ~3e-7 s, so the 50,000 steps allowed per sample end well before the
    first sample; the message names the likely cause."""
    model = tmp_path / "stiff.nm"
    model.write_text("model stiff\nparam k = 1e7 1/s\nstate x = 1\n"
                     "x' = -k * (x - cos(t / 1 s))\nexperiment run { duration 1 s; sample 0.5 s }\n")
    r = run_sim(nmc_build(model), "--method", "erk")
    assert r.code != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: solver failed at t = "), lines[0]
    assert "ARK_TOO_MUCH_WORK" in lines[0]
    assert "explicit RK: if the model is stiff, --method bdf or dirk" in lines[0]
    assert run_sim(nmc_build(model), "--method", "bdf").code == 0
