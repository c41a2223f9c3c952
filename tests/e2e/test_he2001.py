"""He, Maltenfort, Wang & Hamm 2001 (shared/seeds/000_*.txt): every
quantitative statement the paper makes about its components, one test
each, quoting the sentence it checks; then the paper's qualitative results
for the single muscle and the agonist-antagonist pair."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from conftest import BUILD, run_sim

HERE = Path(__file__).parent
MODELS = BUILD / "models"


def figures():
    """tools/he2001/reproduce.py as a module: the estimates its figures draw."""
    path = HERE.parents[1] / "tools" / "he2001" / "reproduce.py"
    spec = importlib.util.spec_from_file_location("he2001_reproduce", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def parts(nmc_build):
    return nmc_build(HERE / "models" / "he_parts.nm")


@pytest.fixture(scope="module")
def curves(nmc_build):
    r = run_sim(nmc_build(HERE / "models" / "he_curves.nm"))
    assert r.code == 0, r.stderr
    names, _, data = r.table()
    return {n: data[:, i] for i, n in enumerate(names)}


def steady(parts, signal, *sets):
    """The value of a signal after 30 s at constant inputs."""
    args = []
    for s in sets:
        args += ["--set", s]
    r = run_sim(parts, *args, "--rtol", "1e-10", "--atol", "1e-12")
    assert r.code == 0, r.stderr
    return r.column(signal)[-1]


def slope(x, y, at, side):
    """One-sided slope of a sampled curve y(x) at the sample x = at: the
    difference to the next sample on the left (side -1) or right (+1)."""
    i = int(np.argmin(np.abs(x - at)))
    return (y[i + side] - y[i]) / (x[i + side] - x[i])


# ----------------------------------------------------------- components

def test_motoneuron_static_gain(parts):
    """'km is the static gain (~1.5 pulses per second (p/s) per nA of injected current)'"""
    assert steady(parts, "mn_rate", "current=1 nA") == pytest.approx(1.5, rel=1e-6)


def test_activation_half_force_at_30_pps(parts):
    """'Letting k = 30 p/s produces a sigmoidal curve at which half the
    steady-state isometric force is produced at a motoneuron firing rate of 30 p/s.'"""
    assert steady(parts, "a", "rate_in=30") == pytest.approx(0.5, rel=1e-6)


def test_activation_poles_near_3_hz_at_a_01(parts):
    """'... selected to provide poles at 3 Hz at an active muscle force of 10 N
    (or 10% of maximum force, where a = 0.1)'. At 10 pps, a = 0.1; the
    calcium pole is 18.8496/2pi = 3.000 Hz and the activation pole b/2pi is
    3.15 Hz (with b = 22 (1 - 0.51 a)^2, MODELS.md's reading)."""
    r = run_sim(parts, "--set", "rate_in=10", "--rtol", "1e-10", "--atol", "1e-12")
    a, b = r.column("a")[-1], r.column("b_act")[-1]
    assert a == pytest.approx(0.1, rel=1e-6)
    assert 18.8496 / (2 * np.pi) == pytest.approx(3.0, abs=1e-4)
    assert b / (2 * np.pi) == pytest.approx(3.0, rel=0.06)


def test_renshaw_half_saturation_at_14_1_pps(parts):
    """'The term also produces a saturation nonlinearity that reaches 50% of
    maximum at an input rate of 14.1 p/s.' (maximum 1/0.071 pps)"""
    x = steady(parts, "ren_x", "rate_in=14.1")
    assert x / (1 / 0.071) == pytest.approx(0.5, abs=1e-3)


def test_renshaw_inhibition_up_to_2_4_nA(parts):
    """'... so the total possible steady-state recurrent inhibition may be as high as 2.4 nA.'"""
    i = steady(parts, "ren_current", "rate_in=10000")
    assert i == pytest.approx(2.4e-9, rel=0.01)


def test_gto_gives_1_nA_at_100_N(parts):
    """'KGTO is set to 0.01 nA/N, giving synaptic current of 1 nA at 100 N maximum force.'"""
    assert steady(parts, "gto_current", "force_in=100") == pytest.approx(1e-9, rel=1e-6)


@pytest.mark.parametrize("beta,gain,b", [(0, 3.2, 99), (10, 5.7, 55)])
def test_spindle_static_gain(parts, beta, gain, b):
    """'We assume h = 320 p/s/mm and b = 99 for no beta and b = 55 when beta is
    present at 10 p/s. The resulting static gains are 3.2 p/s/mm and 5.7 p/s/mm.'"""
    r0 = steady(parts, "sp_rate", f"rate_in={beta}", "length_in=45mm")
    r1 = steady(parts, "sp_rate", f"rate_in={beta}", "length_in=46mm")
    assert (r1 - r0) == pytest.approx(gain, abs=0.02)
    assert steady(parts, "sp_b", f"rate_in={beta}") == pytest.approx(b, abs=0.01)


# --------------------------------------------------------------- curves

def test_force_velocity_is_smooth_at_zero_and_tends_to_1_8(curves):
    """'The formulation (4) assumes that the force-velocity function has a
    continuous derivative at zero' and 'fv can take values between zero and 1.8'."""
    v, fv = curves["t"] - 1.0, curves["fv_curve"]
    # a one-sided difference over dv = 1e-4 is off by h |fv''| / 2, < 4e-4 relative
    assert slope(v, fv, 0.0, -1) == pytest.approx(3.25, rel=1e-3)
    assert slope(v, fv, 0.0, +1) == pytest.approx(3.25, rel=1e-3)
    assert fv[0] == pytest.approx(0.0, abs=1e-12)            # vn = -1: zero force
    assert curves["fv_fast"][0] == pytest.approx(1.8, rel=1e-6)
    assert fv.max() < 1.8


def test_force_length_optimum_at_50_mm(curves):
    """'The use of an optimum fiber length of 0.05 m ...'"""
    l, fl = curves["t"] * 0.05, curves["fl_curve"]
    assert l[np.argmax(fl)] == pytest.approx(0.05, abs=1e-5)
    assert fl.max() == pytest.approx(1.0, abs=1e-12)


def test_passive_force_statements(curves):
    """'The passive force is ~5% of the maximum tetanic force at a length of
    4 mm above the optimum length. We assume that this nonlinear behavior
    extends up to 13 N of passive force and that there is no passive force
    at 14 mm below the optimum length.' (~5%: it is 6.9 % with the paper's
    own constants.)"""
    l, fp = curves["t"] * 0.05, curves["fp_curve"]
    at = lambda x: np.interp(x, l, fp)  # noqa: E731
    assert 0.03 < at(0.054) / 100 < 0.07
    assert at(0.057) == pytest.approx(13.0, abs=0.05)
    assert at(0.036) == 0.0 and at(0.030) == 0.0


def test_passive_curves_are_continuous_at_57_mm(curves):
    """MODELS.md: continuity at 0.057 m proves 0.1663 and 27.4 (printed 0.01663, 274)."""
    l, fp, bp = curves["t"] * 0.05, curves["fp_curve"], curves["bp_curve"]
    i = int(np.argmin(np.abs(l - 0.057)))
    assert abs(fp[i + 1] - fp[i - 1]) < 2743 * (l[i + 1] - l[i - 1]) * 1.01
    assert slope(l, fp, 0.057, -1) == pytest.approx(slope(l, fp, 0.057, +1), rel=2e-2)
    assert bp[i - 1] == pytest.approx(27.4, rel=2e-3) and bp[i + 1] == pytest.approx(27.4, rel=1e-9)


def test_passive_viscosity_is_1_percent_of_stiffness(curves):
    """'... the passive muscle viscosity is about 1% of the passive stiffness.'"""
    l, fp, bp = curves["t"] * 0.05, curves["fp_curve"], curves["bp_curve"]
    stiff = slope(l, fp, 0.050, +1)
    assert np.interp(0.050, l, bp) / stiff == pytest.approx(0.01, rel=0.01)


def test_tendon_25_percent_at_1_3_mm_then_linear(curves):
    """'... the stiffness increases linearly with force up to 25% of maximum
    (at 1.3 mm stretch) and remains constant thereafter'."""
    l, ft = curves["t"] * 0.05, curves["ft_curve"]
    assert np.interp(0.0013, l, ft) == pytest.approx(25.0, rel=0.01)
    assert slope(l, ft, 0.0013, -1) == pytest.approx(53855, rel=0.01)
    assert slope(l, ft, 0.0013, +1) == pytest.approx(53855, rel=1e-6)


def test_spindle_length_tension_is_continuous(curves):
    """eq. 10b: 0.0009197 exp(400 l) meets l at 2.5 mm ('prevents discontinuities')."""
    l, fls = curves["t"] * 0.05, curves["fls_curve"]
    assert 0.0009197 * np.exp(400 * 0.0025) == pytest.approx(0.0025, rel=1e-4)
    i = int(np.argmin(np.abs(l - 0.0025)))
    assert abs(fls[i + 1] - fls[i - 1]) < 3 * (l[i + 1] - l[i])


# ------------------------------------------------------ the single muscle

def single(flag, name):
    r = run_sim(MODELS / "he2001_single", flag, name)
    assert r.code == 0, r.stderr
    names, _, data = r.table()
    return {n: data[:, i] for i, n in enumerate(names)}


@pytest.fixture(scope="module")
def ramps():
    return {v: single("--variant", v) for v in ("normal", "no_RI", "no_beta")}


def test_tonic_drive_gives_about_10_pps(ramps):
    """'... activated by tonic drive to the motoneuron (6.5 nA, to produce approx 10 p/s ...)'"""
    d = ramps["normal"]
    assert np.interp(0.85, d["t"], d["rate"]) == pytest.approx(10.0, abs=0.5)


def stiffness(d):
    t, f, length = d["t"], d["force"], d["length"]
    static = (np.interp(2.4, t, f) - np.interp(0.9, t, f)) / 10.0
    sel = (t > 1.0) & (t < 1.3)
    dynamic = np.mean(np.gradient(f, t)[sel] / np.gradient(length, t)[sel]) / 1e3
    return static, dynamic


def test_ri_and_beta_have_opposite_effects_during_the_ramp(ramps):
    """'Comparison of the effects of removing RI and beta motoneuron shows that
    these two components have opposite effects on force and motoneuron activity.'"""
    n, ri, beta = ramps["normal"], ramps["no_RI"], ramps["no_beta"]
    during = (n["t"] > 0.9) & (n["t"] < 1.4)
    for signal in ("force", "rate"):
        assert np.all(ri[signal][during] > n[signal][during])
        assert np.all(beta[signal][during] < n[signal][during])
    (s_n, d_n), (s_ri, d_ri), (s_b, d_b) = stiffness(n), stiffness(ri), stiffness(beta)
    assert s_ri > s_n > s_b and d_ri > d_n > d_b


def test_inertial_load_excursions():
    """'... the stiffness changes produced by removal of RI and beta drive are
    evident in the smaller and greater excursions of load movement, respectively.'"""
    normal = single("--experiment", "inertial_load")
    no_ri, no_beta = single("--variant", "load_no_RI"), single("--variant", "load_no_beta")

    def excursion(d):
        return np.interp(1.0, d["t"], d["length"]) - np.interp(0.4, d["t"], d["length"])
    assert excursion(no_ri) < excursion(normal) < excursion(no_beta)


def test_step_of_drive_returns_the_muscle_to_its_starting_length():
    """'The inertial loaded system then receives a step increase in drive
    sufficient to return the muscle to its starting length.'"""
    d = single("--experiment", "load_and_drive")
    start, end = np.interp(0.35, d["t"], d["length"]), d["length"][-1]
    moved = np.interp(1.2, d["t"], d["length"]) - start
    assert moved > 3e-3                       # the load stretched it by mm
    assert abs(end - start) < 0.1 * moved     # and the drive took it back


# ------------------------------------------------------------ the pair
# Every pair run starts at rest (--start equilibrium), as the paper's do.

PAIR_EXE = MODELS / "he2001_pair"
NO_RI = ["--set", "ag.RI.gain=0", "--set", "ant.RI.gain=0"]
NO_BETA = ["--set", "ag.beta.gain=0", "--set", "ant.beta.gain=0"]
AFTER_STEP = ["--set", "ag_bias=2nA"]   # the state after Fig. 6's 2 nA step


def pair(flag, name):
    r = run_sim(PAIR_EXE, flag, name, "--start", "equilibrium", timeout=120)
    assert r.code == 0, r.stderr
    names, _, data = r.table()
    return {n: data[:, i] for i, n in enumerate(names)}


def params(exe, prefix):
    """{name without prefix: value} of the params `--list` shows under prefix."""
    r = run_sim(exe, "--list")
    assert r.code == 0, r.stderr
    lines = r.stdout.split("params (")[1].split("\n\n")[0].splitlines()[2:]
    return {f[0][len(prefix):]: f[1] for f in (line.split() for line in lines) if f[0].startswith(prefix)}


def modes(*args):
    """(re, frequency in Hz, damping ratio) of every eigenvalue of the pair
    at its rest, the delays as 5th-order Padé filters."""
    r = run_sim(PAIR_EXE, "eig", "--delays", "pade:5", *args)
    assert r.code == 0, r.stderr
    rows = [line.split(",") for line in r.stdout.splitlines()[2:] if not line.startswith("#")]
    return [(float(re), float(f), float(z)) for re, _, f, z in rows]


def load_mode(*args):
    """(frequency, damping ratio) of the least-damped oscillatory mode in
    1-30 Hz (above, the modes are the Padé filters' own)."""
    return min(((f, z) for _, f, z in modes(*args) if 1 < f < 30), key=lambda m: m[1])


def bode(inp, out, flag, name, *args):
    """(f in Hz, complex response) of `bode`, 0.5-20 Hz."""
    r = run_sim(PAIR_EXE, "bode", inp, out, flag, name, "--f", "0.5:20:80", *args)
    assert r.code == 0, r.stderr
    rows = np.array([line.split(",") for line in r.stdout.splitlines()
                     if line and not line.startswith(("#", "f_hz"))], dtype=float)
    return rows[:, 0], rows[:, 1] * np.exp(1j * np.radians(rows[:, 3]))


def test_pair_is_two_identical_single_muscle_systems():
    """'An agonist-antagonist pair consists of two identical systems of the
    kind described in Fig. 2(a)': every param of both reflex systems, and the
    tonic drive, as in the single muscle."""
    single = params(MODELS / "he2001_single", "m.")
    assert single["ia_gain"] == "0.02"  # --list shows it in nA/pps, as he2001.nm declares it
    assert params(PAIR_EXE, "ag.") == single == params(PAIR_EXE, "ant.")
    for exe, drive in ((MODELS / "he2001_single", "drive"), (PAIR_EXE, "tonic")):
        r = run_sim(exe, "--record", drive, "--t-end", "1ms", "--sample", "1ms")
        assert r.code == 0, r.stderr
        assert r.column(drive)[0] == pytest.approx(6.5e-9, rel=1e-12)


def test_pair_rests_near_10_pps():
    """'Both muscles received a constant input that produced an output of 10 p/s
    from their respective motoneurons.'"""
    r = run_sim(PAIR_EXE, "equilibrium")
    assert r.code == 0, r.stderr
    rates = {f[0]: float(f[2]) for f in (line.split(",") for line in r.stdout.splitlines())
             if len(f) > 2 and f[0] in ("ag_rate", "ant_rate")}
    assert rates["ag_rate"] == pytest.approx(10, abs=0.5) and rates["ant_rate"] == pytest.approx(10, abs=0.5)


@pytest.mark.parametrize("args", [[], NO_RI, NO_BETA, AFTER_STEP, AFTER_STEP + ["--set", "coact.gain=0"]],
                         ids=["rest", "rest_no_RI", "rest_no_beta", "after_step_coact", "after_step_no_coact"])
def test_pair_rest_is_stable(args):
    """The pair rests (and, after Fig. 6's step, settles) with every
    eigenvalue in the left half-plane."""
    assert max(re for re, _, _ in modes(*args)) < -0.1


@pytest.mark.parametrize("args", [[], NO_RI], ids=["normal", "no_RI"])
def test_pair_oscillates_in_response_to_perturbations(args):
    """The load's mode: near 7 Hz, damping ratio 0.145 with the loops intact
    and 0.117 without RI, which damps it less."""
    f, z = load_mode(*args)
    assert 6 < f < 8 and 0.05 < z < 0.25
    if args:
        assert z < load_mode()[1]


def test_iain_coactivation_damps_the_oscillation():
    """'With the Ia inhibitory pathway coactivated, the oscillation in activity
    of the two motoneurons was significantly reduced': after the step, the
    load's oscillation decays faster with co-activation (its damping ratio
    0.30 against 0.20). docs/he2001.md: its amplitude over the figure's
    window is not smaller, since co-activation moves the load twice as far."""
    z_coact = load_mode(*AFTER_STEP)[1]
    z_none = load_mode(*AFTER_STEP, "--set", "coact.gain=0")[1]
    assert z_coact > 1.3 * z_none


@pytest.fixture(scope="module")
def steps():
    return {v: pair(flag, v) for flag, v in [("--experiment", "drive_step"), ("--variant", "coact_no_RI"),
                                             ("--variant", "coact_no_beta")]}


def test_removing_ri_increases_load_movement_and_beta_has_little_effect(steps):
    """'Removing the beta loop had little effect on load movement, whereas
    removing RI increased it.' (Fig. 6: the load's movement at 1 s)"""
    moved = {k: -d["load"][-1] for k, d in steps.items()}
    assert moved["coact_no_RI"] > 1.05 * moved["drive_step"]
    assert moved["coact_no_beta"] == pytest.approx(moved["drive_step"], rel=0.1)


def test_fig5_stiffness_dip_near_10_hz_in_the_bode_result():
    """'Removing RI increased stiffness, with the exception of a dip at 10 Hz,
    and the phase was decreased through much of the low-frequency range.'"""
    f, normal = bode("imposed", "net_force", "--experiment", "perturbation")
    _, no_ri = bode("imposed", "net_force", "--variant", "perturbation_no_RI")
    k, k_ri = np.abs(normal), np.abs(no_ri)
    band = (f > 5) & (f < 12)
    dip = f[band][np.argmin(k[band])]
    assert 7 < dip < 11 and k[band].min() < 0.7 * k[(f > 1.5) & (f < 3)].max()  # a dip, not a shoulder
    assert np.all(k_ri[f < 5] > k[f < 5]) and np.all(k_ri[f > 13] > k[f > 13])
    assert np.any(k_ri[band] < k[band])                 # the exception
    low = f < 2
    assert np.mean(np.angle(no_ri[low]) < np.angle(normal[low])) > 0.8


@pytest.fixture(scope="module")
def perturbation():
    return pair("--experiment", "perturbation")


def test_stochastic_perturbation_matches_the_paper(perturbation):
    """'A stochastic noise input, +-0.4 mm position perturbation with Gaussian
    distribution (standard deviation (s.d.) of 10 mm/s velocity), was applied.'"""
    d = perturbation
    velocity = np.gradient(d["load"], d["t"])
    assert np.std(velocity) == pytest.approx(10e-3, rel=0.1)
    assert np.std(d["load"]) == pytest.approx(0.4e-3 / 3, rel=0.15)


def test_fig5_stiffness_dip_in_the_stochastic_estimate(perturbation):
    """Fig. 5's stiffness as the paper found it, from the 20 s stochastic
    perturbation (Welch: 2 s Hann segments, coherence above 0.9 from 1 to
    20 Hz): a notch between 7 and 9.5 Hz, below its values at 6 and at 10 Hz.
    It is shallower than the linear one (docs/he2001.md: under a perturbation
    this large the pair is stiffer near 8 Hz and softer below 4 Hz)."""
    d = perturbation
    sel = d["t"] >= 1.0
    f, h, coh = figures().transfer_estimate(d["load"][sel], d["net_force"][sel], 1000, 2000)
    k = np.abs(h)
    assert np.all(coh[(f >= 1) & (f <= 20)] > 0.9)
    notch = k[(f >= 7) & (f <= 9.5)].min()
    assert notch < k[f == 6.0][0] and notch < k[f == 10.0][0]
    fb, kb = bode("imposed", "net_force", "--experiment", "perturbation")
    at = (f >= 7) & (f <= 9.5)
    assert np.all(k[at] > np.interp(f[at], fb, np.abs(kb)))   # stiffer than linear there


def test_fig5_removing_ri_or_beta_increases_load_movement_per_drive():
    """'Removing either RI or the beta loop increased the amplitude of load
    movement over much of the physiological range' (Fig. 5, bottom: load
    movement per nA of drive to the agonist, the load free): each removal
    raises it at more than half of the frequencies from 0.5 to 20 Hz (log
    spaced): below 1.3 Hz and above 7 Hz without RI, below 3.7 Hz without beta."""
    f, normal = bode("command", "load", "--experiment", "drive_noise")
    for variant in ("drive_noise_no_RI", "drive_noise_no_beta"):
        _, removed = bode("command", "load", "--variant", variant)
        assert np.mean(np.abs(removed) > np.abs(normal)) > 0.5, variant
