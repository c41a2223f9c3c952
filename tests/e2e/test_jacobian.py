"""The compiler's derived Jacobian (compiler/nmc/jacobian.py) against
central differences of the right-hand side, for every model, at random
states near the initial one; and the solver taking it."""
from pathlib import Path

import numpy as np
import pytest

from nmc.simulator import SimulationError, Simulator

REPO = Path(__file__).resolve().parents[2]
# oscillator_fit.nm reads a data file its test writes (oscillator.nm has its equations).
MODELS = sorted(p for p in (REPO / "models").rglob("*.nm")) + \
    sorted(p for p in (REPO / "tests" / "e2e" / "models").rglob("*.nm") if p.name != "oscillator_fit.nm")
ARRAYS = {"fuglevand1993.nm", "reflex_pool_array.nm", "lcm_names.nm"}  # no derived Jacobian (yet)
# The extrapolated central differences (runtime/src/jacobian.c) resolve
# ~1e-8 of an entry where the model is smooth; entries far below their
# row's largest are differences of nearly equal sums, so are compared with
# that row's scale, and a row of zeros (a clipped rate) differences to
# rounding noise, up to 1.2e-9 (SI) measured on the stance model.
RTOL, ROW_TOL, ATOL = 1e-6, 1e-7, 1e-8


def _states(x0, rng):
    """x0 moved by ~5 % (and by a little where it is 0)."""
    return x0 * (1 + 0.05 * rng.standard_normal(x0.size)) + \
        1e-4 * rng.standard_normal(x0.size) * np.maximum(np.abs(x0), 1e-3)


@pytest.mark.parametrize("path", MODELS, ids=lambda p: p.name)
def test_derived_jacobian_equals_central_differences(path):
    sim = Simulator(path)
    x0 = sim.initial()
    if x0.size == 0:
        with pytest.raises(SimulationError, match="^the model has no states$"):
            sim.jacobian(x0)
        return
    if path.name in ARRAYS:
        with pytest.raises(SimulationError, match=r"^the model has no derived Jacobian \(arrays"):
            sim.jacobian(x0)
        return
    rng = np.random.default_rng(7)
    for x in [x0] + [_states(x0, rng) for _ in range(3)]:
        derived, central = sim.jacobian(x), sim.jacobian(x, derived=False)
        row = np.abs(central).max(axis=1, keepdims=True)
        bad = np.abs(derived - central) > RTOL * np.abs(central) + ROW_TOL * row + ATOL
        i, j = np.argwhere(bad)[0] if bad.any() else (0, 0)
        assert not bad.any(), f"{path.name}: J[{i},{j}] = {derived[i, j]!r}, differences {central[i, j]!r}"


def test_a_wrong_derivative_would_be_caught():
    """The comparison above is not vacuous: the Jacobian of a different
    model (k changed) fails it."""
    a = Simulator(REPO / "models" / "examples" / "oscillator.nm")
    b = Simulator(REPO / "models" / "examples" / "oscillator.nm")
    b.set("k", a.param("k") * (1 + 1e-5))
    x = a.initial() + 0.01
    central = a.jacobian(x, derived=False)
    assert np.abs(b.jacobian(x) - central).max() > RTOL * np.abs(central).max()
    assert np.abs(a.jacobian(x) - central).max() <= RTOL * np.abs(central).max()


# (Not the stance model's push_hat: at rtol 1e-6 its fall is ill-conditioned,
# any change of rounding moves it by 10-100 %, and so do both Jacobians.)
@pytest.mark.parametrize("model, experiment", [("he2001/single_muscle.nm", "ramp_hold"),
                                               ("he2001/agonist_antagonist.nm", "drive_step")])
def test_runs_with_derived_and_differenced_jacobians_agree(model, experiment):
    """The solver takes the derived Jacobian by default; the result is the
    differenced run's to within the solver's tolerance."""
    sim = Simulator(REPO / "models" / model, experiment=experiment)
    derived = sim.run()
    assert sim.stats()["analytic"] == 1 and sim.stats()["jac_rhs"] == 0
    sim.jacobian_kind("differences")
    differences = sim.run()
    assert sim.stats()["analytic"] == 0 and sim.stats()["jac_rhs"] > 0
    for name in derived.dtype.names[1:]:
        peak = np.abs(differences[name]).max()
        np.testing.assert_allclose(derived[name], differences[name], rtol=0, atol=1e-4 * peak + 1e-12)


def test_pade_delays_take_the_derived_jacobian(sim):
    """With Padé delays the solver composes the derivatives with the filters,
    and differences only when asked."""
    for flags, how in (((), "derived"), (("--jacobian", "differences"), "by differences")):
        out = sim("he2001_single", "--experiment", "ramp_hold", "--delays", "pade:3", "--stats",
                  "--out", "/dev/null", *flags)
        assert out.code == 0
        assert f"Jacobians ({how})" in out.stderr


def test_sparse_lu_with_pade_filters_equals_dense_lu():
    """The He pair with Padé filters (106 states) on KLU, its matrix's
    columns scaled by the states' magnitudes and the solution unscaled
    (runtime/src/solver.c, timed_solver), against dense LU: the same run to
    1e-6 of each signal's peak at rtol 1e-8 (measured 2.7e-8) in as many
    right-hand sides within 10 % (2,547 against 2,469). Without the
    unscaling the run fails at t = 0 (its Newton iteration diverges)."""
    sim = Simulator(REPO / "models" / "he2001" / "agonist_antagonist.nm", experiment="drive_step")
    sim.delays("pade:3")
    runs, rhs = {}, {}
    for kind in ("dense", "klu"):
        sim.linsol(kind)
        runs[kind] = sim.run(rtol=1e-8, atol=1e-11)
        assert sim.stats()["sparse"] == (kind == "klu")
        rhs[kind] = sim.stats()["rhs"]
    for name in runs["dense"].dtype.names[1:]:
        peak = np.abs(runs["dense"][name]).max()
        np.testing.assert_allclose(runs["klu"][name], runs["dense"][name], rtol=0, atol=1e-6 * peak)
    assert abs(rhs["klu"] - rhs["dense"]) <= 0.1 * rhs["dense"]


def test_jacobian_flag_refuses_an_unknown_kind(sim):
    out = sim("he2001_single", "--jacobian", "symbolic")
    assert out.code == 2
    assert out.stderr.strip().endswith("--jacobian: expected auto or differences, got 'symbolic'")


def _rest(sim, exe, *flags):
    out = sim(exe, "equilibrium", *flags)
    assert out.code == 0, out.stderr
    rows = [line.split(",") for line in out.stdout.splitlines()[2:]]
    return {name: float(value) for name, kind, value, *_ in rows if kind == "state"}


@pytest.mark.parametrize("exe", ["he2001_single", "he2001_pair", "stance", "pendulum_reflex"])
def test_kinsol_with_the_derived_jacobian_finds_the_same_rest(sim, exe):
    """KINSOL's Newton takes the derived Jacobian, whose delayed values
    follow the state at rest (nm_delay_follows: the total derivative, each
    delay's source included); it lands on the rest the differences find
    (measured: the same to 1e-15 wherever a state is not 0)."""
    derived, differences = _rest(sim, exe), _rest(sim, exe, "--jacobian", "differences")
    assert derived.keys() == differences.keys()
    for name, v in differences.items():
        assert derived[name] == pytest.approx(v, rel=1e-9, abs=1e-12 * max(1.0, abs(v))), name


def _central(f, t, y, floor, step):
    """d f/dy by central differences extrapolated from steps h and h/2 (as
    runtime/src/jacobian.c's), h = step max(|y_j|, floor_j); and the bound
    on their rounding error, 16 eps |f_i| / h_j (each difference's rounding
    is eps |f_i| / h, the extrapolation multiplies that at h/2 by 3)."""
    def columns(scale):
        J = np.empty((y.size, y.size))
        for j in range(y.size):
            h = scale * step * max(abs(y[j]), floor[j])
            yp, ym = y.copy(), y.copy()
            yp[j] += h
            ym[j] -= h
            J[:, j] = (f(t, yp) - f(t, ym)) / (2 * h)
        return J
    h = step * np.maximum(np.abs(y), floor)
    rounding = 16 * np.finfo(float).eps * np.abs(f(t, y))[:, None] / h[None, :]
    return (4 * columns(0.5) - columns(1.0)) / 3, rounding


# The differences' step, relative: the error of the extrapolated difference
# is of order STEP^4, its rounding eps / STEP (bounded in _central).
STEP = 1e-4
DELAYED = [p for p in MODELS if p.name not in ARRAYS and "delay" in p.read_text()]


@pytest.mark.parametrize("path", DELAYED, ids=lambda p: p.name)
def test_derived_jacobian_with_pade_filters_equals_central_differences(path):
    """With Padé delays the solver's Jacobian is the model's derivatives by
    states and delayed values composed with the filters (runtime/src/
    pade_jacobian.c): it equals central differences of the whole system's
    right-hand side, model and filter states, at its initial state and at
    states moved from it, to the tolerances above."""
    sim = Simulator(path)
    sim.delays("pade:3")
    y0, f = sim.system()
    # a model state's floor is jacobian.c's, a thousandth of its typical
    # size; a filter state's its typical size: it is 0 at rest, enters
    # linearly, and a thousandth of it is a step at rounding level
    floor = sim.system_scales()
    floor[:sim.initial().size] *= 1e-3
    rng = np.random.default_rng(11)
    for y in [y0] + [_states(y0, rng) for _ in range(2)]:
        derived, (central, rounding) = sim.system_jacobian(0.0, y), _central(f, 0.0, y, floor, STEP)
        row = np.abs(central).max(axis=1, keepdims=True)
        bad = np.abs(derived - central) > RTOL * np.abs(central) + ROW_TOL * row + ATOL + rounding
        i, j = np.argwhere(bad)[0] if bad.any() else (0, 0)
        assert not bad.any(), f"{path.name}: J[{i},{j}] = {derived[i, j]!r}, differences {central[i, j]!r}"
