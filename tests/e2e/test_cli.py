"""The simulator's command line: bad flags and values give one line on
stderr and a non-zero exit; a solver failure flushes what was computed."""
import re
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).parent


@pytest.mark.parametrize("args,message", [
    (["--set", "kk=3"], "error: unknown param 'kk' (did you mean 'k'?)"),
    (["--set", "k=500"], "error: value 500 of k is outside its bounds [0, 100] 1/s"),
    (["--set", "k=3 m"], None),
    (["--set", "k=3 furlong"], None),
    (["--frobnicate"], "error: unknown option '--frobnicate' (see --help)"),
    (["--t-end", "-1"], None),
    (["--sample", "2 m"], None),
    (["--experiment", "nope"], None),
    (["--max-step", "0"], "error: --max-step: the longest step must be a time > 0, got 0"),
    (["--max-step", "2 kg"], "error: --max-step: 2 kg is kg (mass), --max-step needs s (time)"),
    (["--method", "rk4"], "error: --method: expected auto, bdf, dirk or erk, got 'rk4'"),
])
def test_bad_arguments_give_one_line_and_nonzero_exit(sim, args, message):
    r = sim("decay", *args)
    assert r.code != 0
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ")
    if message:
        assert lines[0] == message


def test_wrong_dimension_names_both(sim):
    r = sim("decay", "--set", "k=3 m")
    assert "m (length)" in r.stderr and "1/s" in r.stderr


def test_list_shows_params_with_units_and_bounds(sim):
    r = sim("oscillator", "--list")
    assert r.code == 0, r.stderr
    for word in ["k", "N/m", "10000", "spring stiffness", "release", "stiff", "energy"]:
        assert word in r.stdout


def test_solver_failure_flushes_rows_and_names_the_state(nmc_build):
    """x' = x^2/s from 1 blows up at t = 1 s."""
    exe = nmc_build(HERE / "models" / "blowup.nm")
    from conftest import run_sim
    r = run_sim(exe, "--rtol", "1e-8", "--atol", "1e-12")
    assert r.code != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    msg = lines[0]
    assert msg.startswith("error: solver failed at t = 0.99"), msg
    assert "x (blowup.nm:5)" in msg
    t, x = r.column("t"), r.column("x")
    assert t[-1] > 0.98 and t[-1] < 1.0
    # the rows that were computed are right: x = 1/(1 - t)
    assert np.max(np.abs(x - 1 / (1 - t)) * (1 - t)) < 1e-4


@pytest.mark.parametrize("method", ["bdf", "dirk", "erk"])
def test_a_solution_that_leaves_the_domain_stops_where_it_does(nmc_build, method):
    """x' = -(sqrt(x) + 1)/s from 1 reaches 0 at t* = 2 (1 - ln 2) s, past
    which sqrt(x) has no value. Each stepper fails there, within 1e-5 s of
    t*, and writes no row past it. (Without a shortest step, BDF's step
    shrank below the denormals and CVODE returned rows at 0.62-0.64 s, x ~
    1e-322, then failed with "tout too far back".)"""
    from conftest import run_sim
    t_star = 2 * (1 - np.log(2))
    r = run_sim(nmc_build(HERE / "models" / "domain_end.nm"), "--method", method)
    assert r.code == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    m = re.match(r"error: solver failed at t = (\S+) s: ", lines[0])
    assert m, lines[0]
    assert abs(float(m.group(1)) - t_star) < 1e-5, lines[0]
    assert "; the rate of x (domain_end.nm:6) was nan at t = 0.6137" in lines[0], lines[0]
    t, x = r.column("t"), r.column("x")
    assert t[-1] == pytest.approx(0.61, abs=1e-12) and len(t) == 62
    u = np.sqrt(x)  # the rows are on the solution: t = 2 ((1 - ln 2) - (u - ln(1 + u)))
    assert np.max(np.abs(t - 2 * ((1 - np.log(2)) - (u - np.log1p(u))))) < 1e-5


@pytest.mark.parametrize("method", ["bdf", "dirk", "erk"])
def test_a_step_shrinking_to_nothing_fails_at_once(sim, method):
    """A musculotendon length of 1e-300 m puts the He muscle where no step
    converges. The step reaches the shortest one (the run's length times
    the machine epsilon) and the run fails there. Before there was one,
    BDF's step reached 0 and CVODE retried one Newton set-up for good (a
    run of 3 ms had not ended after 100 s), and ESDIRK failed "at t = -nan"."""
    r = sim("he2001_single", "--set", "L0=1e-300m", "--method", method)
    assert r.code == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    m = re.match(r"error: solver failed at t = (\S+) s: \w+: At t = ", lines[0])
    assert m, lines[0]
    assert 0.002 < float(m.group(1)) < 0.003, lines[0]
    assert r.column("t")[-1] == pytest.approx(0.002, abs=1e-12)


def test_a_rate_that_is_not_a_number_is_named(sim):
    """mass = 0: v' = 0/0 from the start. CVODE says only that the
    right-hand side failed; the message names the state and the value."""
    r = sim("he2001_single", "--set", "mass=0kg")
    assert r.code == 1
    assert r.stderr == ("error: solver failed at t = 0 s: CV_FIRST_RHSFUNC_ERR: The right-hand "
                        "side routine failed at the first call; the rate of v "
                        "(single_muscle.nm:34) was nan at t = 0 s\n")


def test_a_write_that_fails_says_why(sim):
    """/dev/full: the first row's flush fails; the message gives the
    system's reason where it gave the status's name (NM_ERR_IO)."""
    r = sim("he2001_single", "--out", "/dev/full")
    assert r.code == 1
    assert r.stderr == "error: could not write the row at t = 0 s: No space left on device\n"


def test_nmc_run_passes_arguments(tmp_path):
    import subprocess
    import sys
    model = Path(__file__).resolve().parents[2] / "models" / "examples" / "decay.nm"
    proc = subprocess.run([sys.executable, "-m", "nmc", "run", str(model), "--t-end", "1",
                           "--sample", "0.5"], capture_output=True, text=True,
                          env={**__import__("os").environ, "XDG_CACHE_HOME": str(tmp_path)})
    assert proc.returncode == 0, proc.stderr
    rows = proc.stdout.splitlines()
    assert rows[0] == "t,x" and rows[2].startswith("# nm ") and len(rows) == 6
    assert float(rows[-1].split(",")[1]) == pytest.approx(np.exp(-2), rel=1e-5)


def test_nmc_compile_to_an_unwritable_place_is_one_line(tmp_path):
    import subprocess
    import sys
    model = Path(__file__).resolve().parents[2] / "models" / "examples" / "decay.nm"
    blocker = tmp_path / "file"
    blocker.write_text("")
    proc = subprocess.run([sys.executable, "-m", "nmc", "compile", str(model), "-o", str(blocker)],
                          capture_output=True, text=True)
    assert proc.returncode != 0
    assert proc.stderr == (f"nmc: error: cannot write '{blocker}/decay.c': "
                           f"'{blocker}' is not a directory\n")


def _needed(exe):
    """The shared libraries exe names (its ELF NEEDED entries)."""
    import subprocess
    out = subprocess.run(["readelf", "-d", str(exe)], capture_output=True, text=True, check=True).stdout
    return [line.split("[", 1)[1].rstrip("]") for line in out.splitlines() if "(NEEDED)" in line]


def test_a_simulator_loads_lcm_nlopt_and_lapack_only_when_a_run_uses_them(sim, tmp_path):
    """Start-up: SUNDIALS, KLU and the GSL are linked in, LCM (with glib),
    NLopt and LAPACKE are loaded by the runs that use them; each shared
    library more made every process start resolve its symbols."""
    from conftest import BUILD
    needed = _needed(BUILD / "models" / "stance")
    for lib in ("sundials", "klu", "gsl", "lcm", "glib", "nlopt", "lapack", "blas", "stdc++"):
        assert not any(lib in n for n in needed), (lib, needed)
    log = tmp_path / "run.lcmlog"
    r = sim("decay", "--t-end", "0.05", "--lcm-log", str(log), "--out", str(tmp_path / "x.csv"))
    assert r.code == 0, r.stderr
    assert log.stat().st_size > 0
    r = sim("stance", "optimise", "negative", "--starts", "1", "--maxeval", "5")
    assert r.code == 0, r.stderr
    assert '"result": "MAXEVAL_REACHED"' in r.stdout  # NLopt ran
