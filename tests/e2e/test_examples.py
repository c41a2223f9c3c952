"""The example models against their analytic solutions, at every sample.

Tolerance: the simulators run at rtol 1e-8 (atol 1e-12 of the signal's
scale); the acceptance bound is a relative error below 1e-6, measured
against the signal's peak magnitude (pointwise relative error is undefined
at an oscillator's zero crossings)."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

TIGHT = ("--rtol", "1e-8", "--atol", "1e-12")


def rel_error(got, want):
    return np.max(np.abs(got - want)) / np.max(np.abs(want))


def oscillator_free(t, x0, v0, k, c, m):
    """Underdamped m x'' + c x' + k x = 0 from (x0, v0)."""
    w0 = np.sqrt(k / m)
    zeta = c / (2 * np.sqrt(k * m))
    wd = w0 * np.sqrt(1 - zeta**2)
    a = zeta * w0
    return np.exp(-a * t) * (x0 * np.cos(wd * t) + (v0 + a * x0) / wd * np.sin(wd * t))


def test_decay_matches_exponential(sim):
    r = sim("decay", *TIGHT)
    assert r.code == 0, r.stderr
    t, x = r.column("t"), r.column("x")
    assert len(t) == 301 and t[-1] == pytest.approx(3.0, abs=1e-12)
    np.testing.assert_array_equal(t, np.arange(301) * 0.01)  # exactly k * sample
    assert np.max(np.abs(x - np.exp(-2 * t)) / np.exp(-2 * t)) < 1e-6


def test_decay_set_changes_rate_and_initial_value(sim):
    r = sim("decay", *TIGHT, "--set", "k=3", "--set", "x0=2")
    assert r.code == 0, r.stderr
    t, x = r.column("t"), r.column("x")
    assert np.max(np.abs(x - 2 * np.exp(-3 * t)) / (2 * np.exp(-3 * t))) < 1e-6


def test_set_with_a_unit_is_converted(sim):
    # 0.05 per ms is 50 per s: after 10 ms the value is exp(-0.5)
    r = sim("decay", *TIGHT, "--set", "k=0.05 1/ms", "--t-end", "10ms", "--sample", "1 ms")
    assert r.code == 0, r.stderr
    t, x = r.column("t"), r.column("x")
    assert t[-1] == pytest.approx(0.01)
    assert np.max(np.abs(x - np.exp(-50 * t)) / np.exp(-50 * t)) < 1e-6


def test_oscillator_release(sim):
    r = sim("oscillator", "--experiment", "release", *TIGHT)
    assert r.code == 0, r.stderr
    t, x, v = r.column("t"), r.column("x"), r.column("v")
    want = oscillator_free(t, 0.01, 0.0, 100.0, 2.0, 1.0)
    assert rel_error(x, want) < 1e-6
    energy = r.column("energy")
    assert rel_error(energy, 0.5 * v**2 + 0.5 * 100.0 * x**2) < 1e-12


def test_oscillator_variant_sets_stiffness(sim):
    r = sim("oscillator", "--variant", "stiff", *TIGHT)
    assert r.code == 0, r.stderr
    t, x = r.column("t"), r.column("x")
    assert rel_error(x, oscillator_free(t, 0.01, 0.0, 400.0, 2.0, 1.0)) < 1e-6


def test_oscillator_step_force_is_exact_across_the_step(sim):
    """A 1 N step at 0.5 s: the solver stops at the step, so the solution
    stays at full accuracy after it."""
    r = sim("oscillator", "--experiment", "push", "--record", "x,v,force", *TIGHT)
    assert r.code == 0, r.stderr
    t, x, force = r.column("t"), r.column("x"), r.column("force")
    k, c, m, t0 = 100.0, 2.0, 1.0, 0.5
    x_t0 = oscillator_free(t0, 0.01, 0.0, k, c, m)
    dt = 1e-7  # velocity at t0 by the analytic derivative's central difference
    v_t0 = (oscillator_free(t0 + dt, 0.01, 0.0, k, c, m) - oscillator_free(t0 - dt, 0.01, 0.0, k, c, m)) / (2 * dt)
    want = np.where(t < t0, oscillator_free(t, 0.01, 0.0, k, c, m),
                    1.0 / k + oscillator_free(np.maximum(t - t0, 0), x_t0 - 1.0 / k, v_t0, k, c, m))
    assert rel_error(x, want) < 1e-6
    assert force[t < 0.5].max() == 0.0 and force[t >= 0.5].min() == 1.0  # right-continuous at 0.5 s


def test_pendulum_instant_matches_reference(sim):
    r = sim("pendulum_instant", "--experiment", "push_recovery", "--record", "theta,omega,push", *TIGHT)
    assert r.code == 0, r.stderr
    t, theta = r.column("t"), r.column("theta")
    m, L, g, Kp, Kd = 70.0, 0.9, 9.81, 1200.0, 300.0

    def f(_, y, push):
        return [y[1], (m * g * L * np.sin(y[0]) - Kp * y[0] - Kd * y[1] + push) / (m * L**2)]

    # A high-accuracy reference, integrated piecewise across the pulse's corners.
    want = np.empty_like(t)
    y = [0.02, 0.0]
    for a, b, push in ((0.0, 0.5, 0.0), (0.5, 0.6, 40.0), (0.6, 3.0, 0.0)):
        sel = (t >= a) & (t < b) if b < 3.0 else (t >= a)
        sol = solve_ivp(f, (a, b), y, method="DOP853", rtol=1e-13, atol=1e-15,
                        dense_output=True, args=(push,))
        want[sel] = sol.sol(t[sel])[0]
        y = sol.y[:, -1]
    assert rel_error(theta, want) < 1e-6
    push = r.column("push")
    assert push[(t >= 0.5) & (t < 0.6)].min() == 40.0 and push[(t < 0.5) | (t >= 0.6)].max() == 0.0


def test_csv_header_and_units(sim):
    r = sim("oscillator", "--experiment", "release")
    names, units, data = r.table()
    assert names == ["t", "x", "v", "energy"]
    assert units == ["s", "m", "m/s", "N*m"]
    assert data.shape == (2001, 4)


def test_npy_output_equals_the_csv(sim, tmp_path):
    """--out FILE.npy: a structured array with one field per signal, the same
    doubles as the CSV's text, bit for bit."""
    out = tmp_path / "release.npy"
    r = sim("oscillator", "--experiment", "release", "--out", str(out))
    assert r.code == 0, r.stderr
    data = np.load(out)
    csv = sim("oscillator", "--experiment", "release")
    names, _, table = csv.table()
    assert list(data.dtype.names) == names
    for i, name in enumerate(names):
        np.testing.assert_array_equal(data[name], table[:, i])
