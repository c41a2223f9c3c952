"""tf() realisations against analytic responses (step and sine), and against
scipy's exact LTI response for a third-order biproper filter. The
simulators run at rtol 1e-10; the bound is 1e-7 of the signal's peak."""
from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from conftest import run_sim

HERE = Path(__file__).parent
TIGHT = ("--rtol", "1e-10", "--atol", "1e-13")


@pytest.fixture(scope="module")
def transfer(nmc_build):
    return nmc_build(HERE / "models" / "transfer.nm")


def err(got, want):
    return np.max(np.abs(got - want)) / np.max(np.abs(want))


def test_step_responses(transfer):
    r = run_sim(transfer, "--experiment", "step_response", *TIGHT)
    assert r.code == 0, r.stderr
    t = np.maximum(r.column("t") - 0.1, 0.0)  # the step is at 0.1 s
    tau, w0, zeta = 0.05, 20.0, 0.2
    assert err(r.column("lowpass"), 1 - np.exp(-t / tau)) < 1e-7
    wd = w0 * np.sqrt(1 - zeta**2)
    second = 1 - np.exp(-zeta * w0 * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))
    assert err(r.column("second"), second) < 1e-7
    # (1 + s/5)/(1 + s/50): jumps to 10 (the feedthrough) and relaxes to 1
    on = r.column("t") >= 0.1
    assert err(r.column("leadlag"), np.where(on, 1 + 9 * np.exp(-50 * t), 0.0)) < 1e-7


def test_sine_response_of_the_lowpass(transfer):
    r = run_sim(transfer, "--experiment", "sine_response", *TIGHT)
    t, y = r.column("t"), r.column("lowpass")
    w, tau = 2 * np.pi * 3, 0.05
    a = w * tau
    want = (np.sin(w * t) - a * np.cos(w * t) + a * np.exp(-t / tau)) / (1 + a**2)
    assert err(y, want) < 1e-7


@pytest.mark.parametrize("experiment", ["step_response", "sine_response"])
def test_third_order_biproper_filter_matches_reference(transfer, experiment):
    """Reference: scipy's state space of the same polynomials (tf2ss, an
    independent realisation), integrated by DOP853 at rtol 1e-13."""
    r = run_sim(transfer, "--experiment", experiment, *TIGHT)
    t, y = r.column("t"), r.column("gto")
    num = 2 * np.polymul(np.polymul([1 / 0.15, 1], [1 / 1.5, 1]), [1 / 16, 1])
    den = np.polymul(np.polymul([1 / 0.2, 1], [1 / 2, 1]), [1 / 37, 1])
    A, B, C, D = signal.tf2ss(num, den)
    if experiment == "step_response":
        pieces, u = [(0.0, 0.1, 0.0), (0.1, 2.0, 1.0)], None
    else:
        pieces, u = [(0.0, 2.0, None)], lambda s: np.sin(2 * np.pi * 3 * s)
    want, x = np.empty_like(t), np.zeros(A.shape[0])
    for a, b, level in pieces:
        inp = (lambda s, v=level: v) if level is not None else u
        sol = solve_ivp(lambda s, z: A @ z + B[:, 0] * inp(s), (a, b), x, method="DOP853",
                        rtol=1e-13, atol=1e-15, dense_output=True)
        sel = (t >= a) & ((t < b) | (b == 2.0))
        want[sel] = (C @ sol.sol(t[sel]))[0] + D[0, 0] * np.array([inp(s) for s in t[sel]])
        x = sol.y[:, -1]
    assert err(y, want) < 1e-7


def test_dc_gain_is_preserved_exactly(transfer):
    """At steady state the output is N(0)/D(0) times the input: k = 2 (the
    slowest pole is 0.2 rad/s, so 300 s is 60 time constants)."""
    r = run_sim(transfer, "--experiment", "step_response", "--t-end", "300", "--sample", "1", *TIGHT)
    assert abs(r.column("gto")[-1] - 2.0) < 1e-9
    r = run_sim(transfer, "--experiment", "step_response", "--t-end", "300", "--sample", "1",
                "--set", "k=3.5", *TIGHT)
    assert abs(r.column("gto")[-1] - 3.5) < 1e-9
