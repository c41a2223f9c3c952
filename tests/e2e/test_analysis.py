"""Equilibrium, linearisation, eigenvalues, frequency response and
stiffness against known answers."""
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import fsolve, linear_sum_assignment

from conftest import BUILD, REPO, run_sim
from nmc.pipeline import compile_to_c
from nmc.simulator import Simulator
from nmc.sources import read_text

HERE = Path(__file__).parent
MODELS = BUILD / "models"


@pytest.fixture(scope="module")
def exe(nmc_build):
    return {name: nmc_build(HERE / "models" / f"{name}.nm")
            for name in ("linear3", "integrator", "delay_line", "pendulum_linear", "transfer",
                         "singular")}


def table(text):
    lines = [l for l in text.splitlines() if not l.startswith("#")]
    names = lines[0].split(",")
    rows = [l.split(",") for l in lines[1:]]
    return names, rows


def eigenvalues(r):
    _, rows = table(r.stdout)
    return np.array([complex(float(a[0]), float(a[1])) for a in rows])


def test_eigenvalues_of_a_given_A_are_exact(exe):
    r = run_sim(exe["linear3"], "eig")
    assert r.code == 0, r.stderr
    A = np.array([[-1, 2, 0], [-3, -1.5, 0.5], [0.25, 0, -4]])
    want = sorted(np.linalg.eigvals(A), key=lambda z: (-z.real, -z.imag))
    got = eigenvalues(r)
    assert np.max(np.abs(got - want)) < 1e-10 * np.max(np.abs(want))
    mre = float(r.stdout.splitlines()[0].split("MRE ")[1].split()[0])
    assert mre == pytest.approx(max(z.real for z in want), abs=1e-8)


def test_linearise_gives_A_B_C_D(exe):
    import json
    r = run_sim(exe["linear3"], "linearise")
    assert r.code == 0, r.stderr
    lin = json.loads(r.stdout)
    assert lin["states"] == ["x1", "x2", "x3"] and lin["inputs"] == ["u"] and lin["outputs"] == ["y"]
    np.testing.assert_allclose(lin["A"], [[-1, 2, 0], [-3, -1.5, 0.5], [0.25, 0, -4]], atol=1e-9)
    np.testing.assert_allclose(lin["B"], [[1], [0], [0]], atol=1e-9)
    np.testing.assert_allclose(lin["C"], [[1, 0, 0]], atol=1e-9)
    np.testing.assert_allclose(lin["D"], [[1]], atol=1e-9)
    csv = run_sim(exe["linear3"], "linearise", "--format", "csv")
    assert "# A" in csv.stdout and csv.stdout.count("\n") > 10


def test_oscillator_natural_frequency_and_damping(sim):
    r = sim("oscillator", "eig")
    assert r.code == 0, r.stderr
    _, rows = table(r.stdout)
    for row in rows:
        assert float(row[2]) == pytest.approx(10 * math.sqrt(1 - 0.01) / (2 * math.pi), rel=1e-8)
        assert float(row[3]) == pytest.approx(0.1, rel=1e-8)
    r = sim("oscillator", "eig", "--set", "c=20")   # zeta = 1: critically damped
    _, rows = table(r.stdout)
    assert all(abs(float(row[0]) + 10) < 1e-3 for row in rows)


def exact_rightmost_root():
    """Rightmost root of m L^2 s^2 - m g L + (Kp + Kd s) e^(-s tau) = 0."""
    m, L, g, Kp, Kd, tau = 70, 0.9, 9.81, 1200, 300, 0.035

    def f(v):
        s = complex(v[0], v[1])
        z = m * L**2 * s**2 - m * g * L + (Kp + Kd * s) * np.exp(-s * tau)
        return [z.real, z.imag]
    best = None
    for guess in [(-1, 0), (-2, 0), (-1, 5), (-3, 8), (-0.5, 2), (-5, 10)]:
        v, info, ok, _ = fsolve(f, guess, full_output=True, xtol=1e-14)
        if ok == 1 and (best is None or v[0] > best[0] + 1e-9):
            best = v
    return complex(best[0], best[1])


def test_pade_mre_converges_to_the_exact_delayed_root(exe):
    root = exact_rightmost_root()
    errors = []
    for order in (1, 2, 3, 5, 8):
        r = run_sim(exe["pendulum_linear"], "eig", "--delays", f"pade:{order}")
        assert r.code == 0, r.stderr
        mre = float(r.stdout.splitlines()[0].split("MRE ")[1].split()[0])
        errors.append(abs(mre - root.real))
    assert errors[3] < 1e-3                       # Padé 5
    assert errors[0] > errors[1] > errors[2]      # and falling with the order until
    assert max(errors[2:]) < 1e-8                 # the root is resolved to 1e-8 at N = 3
    assert run_sim(exe["pendulum_linear"], "eig").code == 2  # exact delays: needs Padé


def augmented_jacobian(path, order, x, experiment=None, sets=()):
    """A of the Padé-augmented system (the model's states, then each delay's
    filter states) at the rest x, by central differences of the right-hand
    side Simulator.system() gives, which is how the runtime found it before
    it assembled A from the delay-resolved pieces: the filters put at rest
    by Newton on their own rows (x held); steps 1e-7 max(|y_j|, scale_j),
    the compiler's scales of the states and delayed quantities, extrapolated
    from h and h/2 (the muscles' force-velocity curves change curvature at
    rest, where a central difference is first-order accurate only); the
    filter states of a zero delay (a zero column: its value is its quantity)
    left out, as the runtime leaves them."""
    ir, _ = compile_to_c(read_text(path), str(path))
    sim = Simulator(path, experiment)
    for name, value in sets:
        sim.set(name, value)
    sim.delays(f"pade:{order}")
    y0, f = sim.system()
    n = len(ir.states)
    scale = np.array([q.scale for q in ir.states] + [d.scale for d in ir.delays for _ in range(order)])
    y = np.concatenate([x, np.zeros(y0.size - n)])

    def columns(rows, cols, step):
        J = np.empty((len(rows), len(cols)))
        for c, j in enumerate(cols):
            e = np.zeros_like(y)
            e[j] = step * max(abs(y[j]), scale[j])
            J[:, c] = (f(0, y + e)[rows] - f(0, y - e)[rows]) / (2 * e[j])
        return J
    z = np.arange(n, y.size)
    for _ in range(6):
        J = columns(z, z, 1.5e-8)
        act = np.flatnonzero(np.any(J != 0, axis=0))
        y[z[act]] -= np.linalg.solve(J[np.ix_(act, act)], f(0, y)[z[act]])
    assert np.max(np.abs(f(0, y)[n:])) < 1e-8       # the filters at rest
    every = np.arange(y.size)
    A = 2 * columns(every, every, 0.5e-7) - columns(every, every, 1e-7)
    keep = [j for j in every if j < n or np.any(A[:, j] != 0)]
    return A[np.ix_(keep, keep)]


@pytest.mark.parametrize("model, path, experiment, sets", [
    ("stance", "stance/stance.nm", None,
     (("Kl_ta", 32), ("Kl_gas", 6.3), ("Kl_bfs", 17), ("Kl_ilio", 32), ("Kv_ta", 1.0),
      ("Kv_bfs", 4.9), ("Kv_glu", 1.1))),
    ("stance", "stance/stance.nm", None, (("Kl_ta", 32), ("Kv_bfs", 4.9), ("T", 0.0))),
    ("he2001_single", "he2001/single_muscle.nm", "ramp_hold", ()),
], ids=["stance", "stance_T0", "he2001_single"])
def test_pade_linearisation_equals_differences_of_the_augmented_system(model, path, experiment,
                                                                       sets):
    """The Padé-mode A, assembled from the delay-resolved pieces and the
    filters' matrices, against differences of the whole augmented system:
    the stance model with spindle gains (nine delays, 69 states; and with T
    = 0, its filters left out) and He's muscle (five delays, two of them of
    the other three: nested). Its eigenvalues within 1e-6 of the largest
    (measured: 2e-9 stance, 9e-8 He, whose entries span 1e-3 to 1e16), the
    MRE within 1e-6 1/s (measured: 2e-8)."""
    order = 5
    args = ["--delays", f"pade:{order}"] + (["--experiment", experiment] if experiment else [])
    args += [a for name, value in sets for a in ("--set", f"{name}={value}")]
    r = run_sim(MODELS / model, "linearise", "--format", "json", *args)
    assert r.code == 0, r.stderr
    import json
    lin = json.loads(r.stdout)
    A = np.array(lin["A"])
    want = augmented_jacobian(REPO / "models" / path, order, np.array(lin["x"][0]), experiment,
                              sets)
    assert A.shape == want.shape
    got, ref = np.linalg.eigvals(A), np.linalg.eigvals(want)
    miss = np.abs(ref[:, None] - got[None, :])
    rows, cols = linear_sum_assignment(miss)                   # each eigenvalue to its match
    assert np.max(miss[rows, cols]) < 1e-6 * np.max(np.abs(ref))
    assert abs(got.real.max() - ref.real.max()) < 1e-6


def bode(r):
    _, rows = table(r.stdout)
    a = np.array(rows, dtype=float)
    return a[:, 0], a[:, 1], a[:, 3]


def test_bode_of_a_known_transfer_function(exe):
    r = run_sim(exe["transfer"], "bode", "u", "lowpass", "--f", "0.1:100:50")
    assert r.code == 0, r.stderr
    f, mag, phase = bode(r)
    h = 1 / (1 + 2j * np.pi * f * 0.05)
    np.testing.assert_allclose(mag, np.abs(h), rtol=1e-6)
    np.testing.assert_allclose(phase, np.degrees(np.angle(h)), atol=1e-6)


def test_bode_of_a_pure_delay_is_exact(exe):
    r = run_sim(exe["delay_line"], "bode", "u", "y", "--f", "0.1:40:30")
    assert r.code == 0, r.stderr
    f, mag, phase = bode(r)
    np.testing.assert_allclose(mag, 1.0, rtol=1e-6)
    np.testing.assert_allclose(phase, -360.0 * f * 0.020, atol=1e-6)
    p = run_sim(exe["delay_line"], "bode", "u", "y", "--f", "0.1:40:30", "--delays", "pade:4")
    _, mag_p, phase_p = bode(p)
    np.testing.assert_allclose(mag_p, 1.0, rtol=1e-6)      # all-pass
    assert np.max(np.abs(phase_p - phase)) > 1e-3           # Padé is an approximation
    assert np.max(np.abs(phase_p - phase)[f < 5]) < 1e-3    # good at low frequency


def test_no_equilibrium_is_a_clear_error(exe):
    r = run_sim(exe["integrator"], "equilibrium")
    assert r.code == 1 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: no equilibrium found")
    assert "x (integrator.nm:4)" in lines[0]


@pytest.mark.parametrize("command", [["eig"], ["linearise"], ["bode", "u", "y"]])
def test_a_linear_model_that_is_not_finite_is_an_error(exe, command):
    """A delay of 1e-300 s as a Padé filter: its rates overflow. eig and
    bode had printed NaN eigenvalues and responses with exit status 0."""
    r = run_sim(exe["delay_line"], *command, "--set", "T=1e-300", "--delays", "pade:8")
    assert r.code == 1 and r.stdout == ""
    assert r.stderr == ("error: the linear model at the equilibrium is not finite: A[8][1] "
                        "(d pade.8'/d pade.1) is -inf\n")


@pytest.mark.parametrize("command", [["equilibrium"], ["linearise"], ["eig", "--delays", "pade:3"],
                                     ["bode", "drive", "rate"]])
def test_a_rate_that_is_not_a_number_is_no_equilibrium(sim, command):
    """mass = 0 makes v' = free * (...) / mass = 0/0 before the release. The
    largest residual had been taken over the states one after another, and
    the states after v replaced its NaN: `equilibrium` said "residual 0",
    linearise gave a row of NaNs and eig failed in dgeev."""
    r = sim("he2001_single", *command, "--set", "mass=0kg")
    assert r.code == 1 and r.stdout == ""
    assert r.stderr == ("error: no equilibrium found: the rate of v (single_muscle.nm:34) is not "
                        "a number at the last state tried\n")


def test_a_settling_run_that_stops_is_said_to(sim):
    """With L0 = 1e-300 m the settling run stops at 2.5 ms: the message says
    so and why, not that a 30 s settling run left a state moving."""
    r = sim("he2001_single", "equilibrium", "--set", "L0=1e-300m")
    assert r.code == 1 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: no equilibrium found: KINSOL found none and the settling "
                               "run stopped (solver failed at t = 0.0025"), lines[0]


@pytest.mark.parametrize("args,message", [
    (["bode", "nope", "y"], "error: unknown input 'nope'"),
    (["bode", "u", "nope"], "error: unknown signal 'nope'"),
    (["bode", "u"], "error: bode needs an input and an output: bode IN OUT"),
    (["frobnicate"], None),
    (["stiffness", "--position", "x1"], None),
])
def test_bad_analysis_arguments(exe, args, message):
    r = run_sim(exe["linear3"], *args)
    assert r.code == 2 and r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1
    if message:
        assert r.stderr.strip() == message


def test_singular_A_mu_mu_is_a_clear_error(exe):
    r = run_sim(exe["singular"], "stiffness", "--position", "x", "--torque", "w")
    assert r.code == 1 and r.stdout == ""
    assert r.stderr.strip().startswith("error: stiffness: A_mu,mu is singular")


def test_appendix_stiffness_of_a_regular_model(exe):
    """linear3 with x1 clamped: A_mu,mu = [[-1.5, 0.5], [0, -4]] is regular."""
    r = run_sim(exe["linear3"], "stiffness", "--position", "x1", "--torque", "y")
    assert r.code == 0, r.stderr
    # K = C_phi - C_mu A_mu,mu^-1 A_mu,phi = 1 - 0 (y depends on x1 only)
    for row in table(r.stdout)[1]:
        assert float(row[2]) == pytest.approx(1.0, abs=1e-6)


def test_he2001_equilibrium_eigenvalues_and_stiffness():
    exe = MODELS / "he2001_single"
    r = run_sim(exe, "equilibrium", "--experiment", "ramp_hold")
    assert r.code == 0, r.stderr
    residual = float(r.stdout.splitlines()[0].split("residual ")[1].split()[0])
    assert residual < 1e-8
    r = run_sim(exe, "eig", "--experiment", "ramp_hold", "--delays", "pade:3")
    assert r.code == 0, r.stderr
    lam = eigenvalues(r)
    # the clamped load (y, v) is frozen: two zero eigenvalues; the rest is stable
    assert "# 2 frozen states (x' = 0 whatever the state, eigenvalue 0): y v" in r.stdout
    assert np.sum(lam == 0) == 2 and np.all(lam[lam != 0].real < 0)
    # the paper's static stiffness: 10 mm ramp, force 1 s after its end
    ramp = run_sim(exe, "--variant", "normal")
    t, f = ramp.column("t"), ramp.column("force")
    k_ramp = (np.interp(2.4, t, f) - np.interp(0.9, t, f)) / 0.010
    r = run_sim(exe, "stiffness", "--experiment", "ramp_hold", "--position", "stretch",
                "--torque", "force", "--delta", "10mm")
    assert r.code == 0, r.stderr
    rows = {row[1]: float(row[2]) for row in table(r.stdout)[1]}
    assert rows["settled"] == pytest.approx(k_ramp, rel=0.05)        # same 10 mm stretch
    small = run_sim(exe, "stiffness", "--experiment", "ramp_hold", "--position", "stretch",
                    "--torque", "force", "--delta", "0.01mm")
    rows_small = {row[1]: float(row[2]) for row in table(small.stdout)[1]}
    assert rows_small["linear"] == pytest.approx(rows_small["settled"], rel=0.01)


def test_start_at_equilibrium_has_no_transient():
    """--start equilibrium: the single muscle at rest stays there, with
    delays' histories filled with the equilibrium (no start-up transient)."""
    exe = MODELS / "he2001_single"
    r = run_sim(exe, "--experiment", "ramp_hold", "--t-end", "0.8", "--start", "equilibrium",
                "--rtol", "1e-9", "--atol", "1e-12")
    assert r.code == 0, r.stderr
    force = r.column("force")
    assert np.ptp(force) < 1e-6 * force[0]
    plain = run_sim(exe, "--experiment", "ramp_hold", "--t-end", "0.8")
    assert np.ptp(plain.column("force")) > 1e-3       # from the initial state it moves


def test_he2001_dynamic_stiffness_rises_with_frequency():
    """Fig. 5 (top): dynamic stiffness |F/l| of the muscle to imposed length
    grows with frequency (viscosity, reflex phase advance)."""
    exe = MODELS / "he2001_single"
    r = run_sim(exe, "bode", "stretch", "force", "--experiment", "ramp_hold", "--f", "0.1:100:20")
    assert r.code == 0, r.stderr
    f, mag, phase = bode(r)
    assert mag[-1] > 5 * mag[0]
    assert np.all(phase[f < 10] > 0)                  # force leads length
