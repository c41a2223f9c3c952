"""Delay equations against known solutions (exact mode) and Padé mode
against the exact characteristic root. Tolerances are stated per test; the
simulators run at rtol 1e-8 unless a test says otherwise."""
import bisect
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import curve_fit, linear_sum_assignment
from scipy.special import lambertw

from conftest import REPO, run_sim
from nmc.simulator import Simulator

HERE = Path(__file__).parent
TIGHT = ("--rtol", "1e-8", "--atol", "1e-12")


@pytest.fixture(scope="module")
def models(nmc_build):
    return {name: nmc_build(HERE / "models" / f"{name}.nm")
            for name in ("dde_unit", "dde_cos", "logistic", "delayed_input")}


def unit_dde(t, k=1.0, T=1.0):
    """x' = -k x(t - T), x = 1 for t <= 0, by the method of steps:
    x(t) = sum over j with t >= (j-1)T of (-k)^j (t - (j-1)T)^j / j!
    (each term through logarithms: with a short delay j reaches hundreds)."""
    t = np.asarray(t, dtype=float)
    out = np.ones_like(t)
    for j in range(1, int(t.max() / T) + 3):
        s = t - (j - 1) * T
        log_term = j * np.log(k * np.maximum(s, 1e-300)) - math.lgamma(j + 1)
        out += np.where(s > 0, (-1) ** j * np.exp(log_term), 0.0)
    return out


def rel_error(got, want):
    return np.max(np.abs(got - want)) / np.max(np.abs(want))


def method_of_steps(f, y0, history, tau, t_end, corners=()):
    """High-accuracy reference for y' = f(t, y, y(t - tau)): DOP853 at
    rtol 1e-13 on each interval between multiples of tau and the corners,
    with the delayed value from the dense output of earlier intervals."""
    cuts = sorted(set([k * tau for k in range(1, int(t_end / tau) + 1)] + list(corners) + [t_end]))
    starts, sols = [], []

    def past(s):
        if s <= 0 or not sols:
            return history(s)
        i = bisect.bisect_right(starts, s) - 1
        return sols[i].sol(s)

    a, y = 0.0, np.asarray(y0, dtype=float)
    for b in cuts:
        if b <= a:
            continue
        sol = solve_ivp(lambda t, y: f(t, y, past(t - tau)), (a, b), y, method="DOP853",
                        rtol=1e-13, atol=1e-15, dense_output=True)
        starts.append(a)
        sols.append(sol)
        a, y = b, sol.y[:, -1]

    def at(t):
        return np.array([past(s) for s in t])
    return at


def test_unit_dde_matches_piecewise_polynomial(models):
    r = run_sim(models["dde_unit"], *TIGHT)
    assert r.code == 0, r.stderr
    t, x = r.column("t"), r.column("x")
    assert rel_error(x, unit_dde(t)) < 1e-6  # over five delay intervals


def test_unit_dde_error_falls_with_tolerance(models):
    errors = []
    for rtol in (1e-5, 1e-7, 1e-9):
        r = run_sim(models["dde_unit"], "--rtol", rtol, "--atol", rtol * 1e-3)
        t, x = r.column("t"), r.column("x")
        errors.append(rel_error(x, unit_dde(t)))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < errors[0] / 100


@pytest.mark.parametrize("method", ["bdf", "dirk", "erk"])
@pytest.mark.parametrize("T, t_end", [(0.01, 3.0), (0.002, 2.0)])
def test_steps_longer_than_the_delay_keep_the_tolerance(models, T, t_end, method):
    """A delay far shorter than the solution's time scale: the solver steps
    past it, reading the past inside each step from the step before,
    extrapolated. The error stays within a small multiple of rtol (measured
    0.4-2.6x with BDF, 0.04-0.07x with ESDIRK, 0.02-0.05x with ERK) at every
    tolerance, and the steps pass the delay (measured 40-158 steps with BDF,
    37-253 with ESDIRK, 32-100 with ERK, against 304-1,016 with --max-step
    T)."""
    for rtol in (1e-5, 1e-7, 1e-9):
        r = run_sim(models["dde_unit"], "--set", f"T={T}", "--t-end", t_end, "--rtol", rtol,
                    "--atol", rtol * 1e-3, "--method", method, "--stats")
        assert r.code == 0, r.stderr
        t, x = r.column("t"), r.column("x")
        assert rel_error(x, unit_dde(t, T=T)) < 5 * rtol
        steps = int(r.stderr.split("stats: ")[1].split(" steps")[0])
        assert steps < 0.85 * t_end / T  # a capped run takes at least t_end / T


def test_he_muscle_steps_past_its_delays_with_the_error_unchanged():
    """He 2001's muscle (delays 1.5-6 ms) at the default rtol 1e-6: steps
    past the delays give the error against a tight run of steps capped at
    the shortest delay (measured 3.22e-6 against 3.23e-6, relative to each
    signal's peak) in about half the steps (1,184 against 2,162)."""
    sim = Simulator(REPO / "models" / "he2001" / "single_muscle.nm", experiment="ramp_hold")
    ref = sim.run(rtol=1e-10, atol=1e-13)

    def error(data):
        return max(np.abs(data[n] - ref[n]).max() / np.abs(ref[n]).max() for n in ref.dtype.names[1:])
    free = sim.run(rtol=1e-6, atol=1e-9)
    free_steps = sim.stats()["steps"]
    sim.max_step(1.5e-3)
    capped = sim.run()
    capped_steps = sim.stats()["steps"]
    assert error(free) <= 1.05 * error(capped)
    assert free_steps < 0.6 * capped_steps


def test_from_rest_the_history_start_is_no_breakpoint(nmc_build):
    """x' = (1 + u - x - x(t - T) / 2) / 50 ms, u a step at 0.5 s. From the
    initial x = 2, the past (2) meets a moving x at t = 0, a jump of x'
    that t = T carries into x'': a restart there and at the step. From rest
    (--start equilibrium: x = 2/3, and its past with it) nothing jumps at
    t = 0: the step is the only restart, and the run still matches the
    method of steps (DOP853 at rtol 1e-13) to 5e-7 of the peak at rtol
    1e-8 (measured 1.5e-7, as with the history start's breakpoints kept:
    most of it is the step's kinks carried by the delay, which no
    breakpoint marks)."""
    exe = nmc_build(HERE / "models" / "rest_delay.nm")

    def restarts(r):
        assert r.code == 0, r.stderr
        return int(r.stderr.split(" restarts")[0].rsplit(" ", 1)[1])
    assert restarts(run_sim(exe, "--stats", *TIGHT)) == 2
    r = run_sim(exe, "--start", "equilibrium", "--stats", *TIGHT)
    assert restarts(r) == 1

    def f(t, y, yd):
        return (1 + (t >= 0.5) - y - 0.5 * yd) / 0.05
    ref = method_of_steps(f, [2 / 3], lambda s: np.array([2 / 3]), 0.1, 1.0, corners=[0.5])
    t, x = r.column("t"), r.column("x")
    assert rel_error(x, ref(t)[:, 0]) < 5e-7


def test_a_delay_jumps_only_where_the_inputs_it_reads_do(nmc_build):
    """rest_delay's equation with its delayed term through an input, g x(t -
    T) with g = 0.5 unbound: the delayed quantity reads g, whose value has
    no corners, and not u, whose step at 0.5 s is a restart. The step + T
    is none (it was, when any input's corners counted for a delay that
    reads inputs), and the run matches the method of steps as rest_delay
    does, to 5e-7 of the peak at rtol 1e-8."""
    exe = nmc_build(HERE / "models" / "gain_delay.nm")
    r = run_sim(exe, "--start", "equilibrium", "--stats", *TIGHT)
    assert r.code == 0, r.stderr
    assert int(r.stderr.split(" restarts")[0].rsplit(" ", 1)[1]) == 1

    def f(t, y, yd):
        return (1 + (t >= 0.5) - y - 0.5 * yd) / 0.05
    ref = method_of_steps(f, [2 / 3], lambda s: np.array([2 / 3]), 0.1, 1.0, corners=[0.5])
    t, x = r.column("t"), r.column("x")
    assert rel_error(x, ref(t)[:, 0]) < 5e-7


def test_declared_history_gives_closed_form(models):
    r = run_sim(models["dde_cos"], *TIGHT)
    assert r.code == 0, r.stderr
    t, x = r.column("t"), r.column("x")
    assert rel_error(x, np.cos(2 * t)) < 1e-6


def test_delayed_logistic_matches_reference(models):
    r = run_sim(models["logistic"], *TIGHT)
    assert r.code == 0, r.stderr
    t, x = r.column("t"), r.column("x")
    ref = method_of_steps(lambda t, y, yd: 1.2 * y * (1 - yd), [0.2], lambda s: np.array([0.2]),
                          1.0, 12.0)
    assert rel_error(x, ref(t)[:, 0]) < 1e-6


@pytest.mark.parametrize("method", ["bdf", "dirk", "erk"])
def test_pendulum_reflex_with_its_delays_matches_reference(sim, method):
    """Each stepper, whose steps (BDF: up to 70 ms; ESDIRK: up to 90 ms;
    ERK, which also stops at the push's edges shifted by the delays: 81
    steps in all) pass the 35 ms delay."""
    r = sim("pendulum_reflex", "--record", "theta,omega", "--method", method, *TIGHT)
    assert r.code == 0, r.stderr
    t, theta = r.column("t"), r.column("theta")
    m, L, g, Kp, Kd, tau = 70.0, 0.9, 9.81, 1200.0, 300.0, 0.035

    def f(t, y, yd):
        push = 40.0 if 0.5 <= t < 0.6 else 0.0
        return [y[1], (m * g * L * np.sin(y[0]) - Kp * yd[0] - Kd * yd[1] + push) / (m * L**2)]

    ref = method_of_steps(f, [0.02, 0.0], lambda s: np.array([0.02, 0.0]), tau, 3.0,
                          corners=(0.5, 0.6))
    assert rel_error(theta, ref(t)[:, 0]) < 1e-6


def test_delay_longer_than_the_run_uses_history_only(models):
    r = run_sim(models["dde_unit"], "--set", "T=10", *TIGHT)
    t, x = r.column("t"), r.column("x")
    assert np.max(np.abs(x - (1 - t))) < 1e-9


def test_zero_delay_is_exact(models):
    r = run_sim(models["dde_unit"], "--set", "T=0", *TIGHT)
    assert r.code == 0, r.stderr
    t, x = r.column("t"), r.column("x")
    assert rel_error(x, np.exp(-t)) < 1e-6


def test_negative_delay_at_run_time_is_an_error(nmc_build, tmp_path):
    model = tmp_path / "neg.nm"
    model.write_text("model neg\nparam T = 1 s\nparam k = 1 1/s\nstate x = 1\nx' = -k * delay(x, T)\n")
    r = run_sim(nmc_build(model), "--set", "T=-0.5")
    assert r.code == 2 and r.stdout == ""
    assert r.stderr.strip() == ("error: delay(x, T) (neg.nm:5): the delay is -0.5 s; "
                                "it must be a finite time >= 0")


def test_delayed_step_input_and_nested_delay(models):
    r = run_sim(models["delayed_input"], *TIGHT)
    assert r.code == 0, r.stderr
    t, x, y, u_late = r.column("t"), r.column("x"), r.column("y"), r.column("u_late")
    assert np.max(np.abs(x - np.maximum(0, t - 0.6))) < 1e-9
    assert u_late[t < 0.6 - 1e-9].max() == 0.0 and u_late[t >= 0.6 - 1e-9].min() == 1.0
    assert rel_error(y, unit_dde(t, 1.0, 1.0)) < 1e-6  # T1 + T2 = 1 s


def test_nested_delay_with_the_inner_one_zero(models):
    """T1 = 0 at run time: the inner delay is evaluated at the outer one's
    past state, so y' = -k y(t - T2), the unit DDE with T = T2 = 0.6 s."""
    r = run_sim(models["delayed_input"], "--set", "T1=0", *TIGHT)
    assert r.code == 0, r.stderr
    t, y = r.column("t"), r.column("y")
    assert rel_error(y, unit_dde(t, 1.0, 0.6)) < 1e-6


def fit_mode(t, x):
    """sigma, omega of A exp(sigma t) cos(omega t + phi) fitted to (t, x)."""
    def model(t, a, sigma, omega, phi):
        return a * np.exp(sigma * t) * np.cos(omega * t + phi)
    guess = (np.max(np.abs(x)) / np.exp(-0.3 * t[0]), -0.3, 1.3, 0.0)
    best = None
    for phi in np.linspace(-3, 3, 7):
        try:
            p, _ = curve_fit(model, t, x, p0=guess[:3] + (phi,), maxfev=20000)
        except RuntimeError:
            continue
        res = np.sum((model(t, *p) - x) ** 2)
        if best is None or res < best[0]:
            best = (res, p)
    return best[1][1], abs(best[1][2])


def test_pade_mode_converges_to_the_exact_root(models):
    """x' = -x(t - 1): the rightmost characteristic root is W0(-1) (Lambert W).
    It is read off the simulated decay (t in [8, 25] s, where the next root's
    mode has died out by a factor of 1e-6)."""
    root = complex(lambertw(-1.0, 0))
    errors = {}
    for mode in ("exact", "pade:2", "pade:3", "pade:5"):
        r = run_sim(models["dde_unit"], "--t-end", "25", "--sample", "0.02", "--delays", mode,
                    "--rtol", "1e-11", "--atol", "1e-14")
        assert r.code == 0, r.stderr
        t, x = r.column("t"), r.column("x")
        sel = t >= 8.0
        sigma, omega = fit_mode(t[sel], x[sel])
        errors[mode] = abs(complex(sigma, omega) - root)
    assert errors["exact"] < 1e-5          # the fit itself is good to this
    assert errors["pade:5"] < 1e-3
    assert errors["pade:2"] > errors["pade:3"] > errors["pade:5"]


def pade_denominator(N, T):
    """Q_N(T s) of the (N, N) Padé approximant e^(-sT) ~ Q_N(-sT) / Q_N(sT),
    Q_N(x) = sum_k (2N-k)! N! / ((2N)! k! (N-k)!) x^k, as a polynomial in s."""
    f = math.factorial
    return np.polynomial.Polynomial([f(2 * N - k) * f(N) / (f(2 * N) * f(k) * f(N - k)) * T ** k
                                     for k in range(N + 1)])


@pytest.mark.parametrize("T1", [0.4, 0.0])
@pytest.mark.parametrize("order", [1, 3, 5, 8])
def test_pade_eigenvalues_of_nested_delays_are_the_approximants_roots(models, order, T1):
    """delayed_input linearised with its delays as Padé filters: y' = -k
    delay(delay(y, T1), T2) has the roots of s Q(T1 s) Q(T2 s) + k Q(-T1 s)
    Q(-T2 s) (with T1 = 0 the inner delay is y itself and has no filter);
    each delay(u, T) (x's and u_late's) adds the roots of Q(T s), and the
    integrator x a zero. The inner delay is a let's, numbered after the one
    that reads it. Within 1e-9 of the largest root (measured: 3e-12)."""
    k, T, T2 = 1.0, 0.1, 0.6
    s = np.polynomial.Polynomial([0, 1])
    loop = s * pade_denominator(order, T1) * pade_denominator(order, T2) + \
        k * pade_denominator(order, -T1) * pade_denominator(order, -T2)
    want = np.concatenate([[0], loop.roots(), pade_denominator(order, T).roots(),
                           pade_denominator(order, T).roots()])
    r = run_sim(models["delayed_input"], "eig", "--delays", f"pade:{order}", "--set", f"T1={T1}")
    assert r.code == 0, r.stderr
    rows = [line.split(",") for line in r.stdout.splitlines() if not line.startswith("#")][1:]
    got = np.array([complex(float(a[0]), float(a[1])) for a in rows])
    assert got.size == want.size
    miss = np.abs(want[:, None] - got[None, :])
    i, j = linear_sum_assignment(miss)                          # each root to its match
    assert np.max(miss[i, j]) < 1e-9 * np.max(np.abs(want))


@pytest.mark.parametrize("t_jump", [0.03, 0.05, 0.1, 0.125, 0.2])
def test_a_jump_in_a_derivative_is_passed_with_delays(nmc_build, t_jump):
    """x' = (8 - x)/s from the moment E reaches 1, else 0, with a 5 ms delay
    elsewhere in the model: x = 8 (1 - exp(-(t - t_jump)/s)) after the jump.
    Steps capped at 5 ms landed on the jumps at 0.05-0.125 s, and CVODE's 7
    error-test failures could not shrink them enough (CV_ERR_FAILURE)."""
    exe = nmc_build(REPO / "tests" / "e2e" / "models" / "jump_delayed.nm")
    r = run_sim(exe, "--set", f"t_jump={t_jump}")
    assert r.code == 0, r.stderr
    t, x = r.column("t"), r.column("x")
    want = np.where(t >= t_jump, 8 * (1 - np.exp(-(t - t_jump))), 0.0)
    assert np.max(np.abs(x - want)) < 1e-4


@pytest.mark.parametrize("order", [1, 3, 8])
def test_pade_filters_of_nested_delays_start_at_rest(order):
    """delayed_input.nm: y_late = delay(y, T1) is read inside delay(y_late, T2),
    and the compiler numbers the outer delay before the inner one. The filters
    start at rest inner first, so at t = 0 every filter state stands still
    and y' = -k y = -1 1/s (when the outer filter was started first, from the
    inner one's zero output, y' was +3 and a filter moved at 3.3/s)."""
    sim = Simulator(HERE / "models" / "delayed_input.nm")
    sim.delays(f"pade:{order}")
    y0, f = sim.system()
    dy = f(0.0, y0)
    n = sim.initial().size
    assert dy[1] == pytest.approx(-1.0, abs=1e-12)
    assert np.abs(dy[n:]).max() <= 1e-12
