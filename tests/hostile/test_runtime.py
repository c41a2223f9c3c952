"""The simulator's run path given hostile and careless input (issue 11):
outputs that must survive (a .npy header beyond 16 bits, a name recorded
twice, a run stopped by a signal or killed), --params files that are not
the documented object, params outside their declared bounds at run time,
stimulus arguments computed from params, and runs that could never finish.
Every refusal is one line `error: ...` and leaves --out alone."""
import re
import signal
import subprocess
import time

import numpy as np
import pytest

from conftest import MODELS, run

PENDULUM = MODELS / "pendulum_reflex"
DECAY = """
model d
param k = 2 1/s
state x = 1
x' = -k * x
experiment e { duration 0.5 s; sample 0.1 s }
"""
ONE_LINE = re.compile(r"^error: [^\n]+\n$")


def refused(p, code=2):
    """The process failed with exactly one line of its own; that line."""
    p.assert_clean_error()
    assert p.code == code, (p.code, p.stderr)
    assert ONE_LINE.match(p.stderr), p.stderr
    return p.stderr[len("error: "):-1]


def position(text, needle):
    """'m.nm:LINE:COL' of needle's first occurrence in a model's text."""
    for n, line in enumerate(text.lstrip("\n").splitlines(), 1):
        if needle in line:
            return f"m.nm:{n}:{line.index(needle) + 1}"
    raise AssertionError(needle)


# --------------------------------------------------------------- .npy output

def test_npy_header_beyond_65535_bytes_uses_format_2(model, build, tmp_path):
    # 900 signals with 64-character names: a header of ~69 kB
    names = [f"s{i:04d}_" + "w" * 58 for i in range(900)]
    lets = "\n".join(f"let {n} = {i} * x" for i, n in enumerate(names))
    exe = build(model(f"""
        model wide
        param k = 1 1/s
        state x = 1
        x' = -k * x
        {lets}
        experiment e {{ duration 0.1 s; sample 0.01 s }}
        """.replace("\n        ", "\n")))
    out = tmp_path / "wide.npy"
    p = run([exe, "--record", ",".join(["x"] + names), "--out", out])
    assert p.code == 0, p.stderr
    head = out.read_bytes()[:12]
    assert head[:8] == b"\x93NUMPY\x02\x00"
    header_len = int.from_bytes(head[8:12], "little")
    assert header_len > 65535 and (12 + header_len) % 64 == 0
    d = np.load(out, max_header_size=10**6)  # numpy's default stops at 10 kB
    assert d.dtype.names == ("t", "x", *names)
    assert d.shape == (11,)
    assert d[names[899]][-1] == pytest.approx(899 * np.exp(-0.1), rel=1e-5)
    # a small header stays in format 1.0
    small = tmp_path / "small.npy"
    assert run([PENDULUM, "--out", small]).code == 0
    assert small.read_bytes()[6:8] == b"\x01\x00"


def test_a_name_recorded_twice_is_refused(tmp_path):
    out = tmp_path / "dup.npy"
    assert refused(run([PENDULUM, "--record", "theta, omega,theta", "--out", out])) \
        == "--record: 'theta' is listed twice"
    assert not out.exists()


# Simulated seconds of the pendulum (1 ms rows, 9e7 of them, under the
# runtime's 1e8) for a run that is still going when it is stopped: ~13 s
# of wall time whole, 3,000 s took 0.4 s and could end before the signal.
LONG_RUN = 90000


def wait_for_rows(path, proc, size=4096, timeout=30):
    """Until path holds size bytes (the run streams), or fail."""
    deadline = time.monotonic() + timeout
    while not (path.exists() and path.stat().st_size >= size):
        assert proc.poll() is None, "the run ended before it was stopped"
        assert time.monotonic() < deadline, "no output from a running simulator"
        time.sleep(0.05)


STOPPED = re.compile(r"error: stopped by (SIGINT|SIGTERM) at t = (\S+) s; (\d+) rows written, "
                     r"the last at t = (\S+) s\n")


@pytest.mark.parametrize("sig,suffix", [(signal.SIGINT, ".npy"), (signal.SIGTERM, ".csv")])
def test_a_run_stopped_by_a_signal_keeps_its_rows_and_says_when(model, tmp_path, monkeypatch,
                                                                 sig, suffix):
    # The handlers are nm_main's: a program that embeds the runtime keeps its own.
    from nmc.simulator import Simulator
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    before = signal.getsignal(sig)
    data = Simulator(model(DECAY)).run()
    assert data["x"][-1] == pytest.approx(np.exp(-1.0), rel=1e-5)
    assert signal.getsignal(sig) == before

    out = tmp_path / ("run" + suffix)
    # long enough to be running when the signal comes: 3,000 s took 0.4 s
    proc = subprocess.Popen([PENDULUM, "--t-end", str(LONG_RUN), "--out", out],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_rows(out, proc)
    time.sleep(0.3)
    proc.send_signal(sig)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 128 + sig, (proc.returncode, err)
    m = STOPPED.fullmatch(err)
    assert m, err
    assert m[1] == sig.name
    t_stop, rows, t_last = float(m[2]), int(m[3]), float(m[4])
    assert 0 < t_last <= t_stop < LONG_RUN and rows > 10
    if suffix == ".npy":
        d = np.load(out)
        assert d.shape == (rows,)
        t = d["t"]
    else:
        text = out.read_text()
        assert text.endswith("\n")
        lines = text.splitlines()
        assert lines[1].startswith("# units: ") and lines[2].startswith("# nm ")
        assert len(lines) == 3 + rows
        width = lines[0].count(",")
        assert all(line.count(",") == width for line in lines[3:])
        t = np.array([float(line.split(",")[0]) for line in lines[3:]])
    assert t[-1] == pytest.approx(t_last, rel=1e-5)
    assert np.allclose(np.diff(t), 0.001)


def test_a_killed_run_leaves_a_npy_that_loads(tmp_path):
    out = tmp_path / "killed.npy"
    proc = subprocess.Popen([PENDULUM, "--t-end", str(LONG_RUN), "--out", out],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    wait_for_rows(out, proc, size=1 << 20)
    time.sleep(1.2)  # beyond a flush, which rewrites the row count
    proc.kill()
    proc.communicate(timeout=30)
    d = np.load(out)
    assert len(d) > 1000
    assert np.allclose(np.diff(d["t"]), 0.001)


def test_rows_stream_as_they_are_computed(tmp_path):
    # paced to the wall clock: 10 rows a second, far less than a stdio buffer
    out = tmp_path / "paced.csv"
    proc = subprocess.Popen([MODELS / "decay", "--realtime", "--sample", "0.1", "--t-end", "6",
                             "--out", out], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        time.sleep(2.0)
        lines = out.read_text().splitlines() if out.exists() else []
        assert len(lines) >= 4 and lines[3].startswith("0,"), lines  # header, units, provenance, rows
    finally:
        proc.kill()
        proc.communicate()


# ---------------------------------------------------------------- --params

BOUNDED = """
model b
param k = 2 1/s in [0, 10]
param k2 = 2 * k in [0, 10] "twice k"
param big = 1
param sq = big * big
state x = 1
x' = -k2 * x * min(sq, 1)
experiment e { duration 0.5 s; sample 0.1 s }
"""


@pytest.mark.parametrize("text,why", [
    ('{"params": {"k": 3}} trailing', "{f}:1:29: end of file expected near 'trailing'"),
    ('{"params": {"k": 3x}}', "{f}:1:19: '}}' expected near 'x'"),
    ('{"params": {"k": 3, "k": 4}}', "{f}:1:23: duplicate object key near '\"k\"'"),
    ('[{"params": {"k": 3}}]', "'{f}' is not a JSON object with a \"params\" object"),
    (None, "cannot read '{f}': Is a directory"),
])
def test_params_that_are_not_the_documented_object_are_refused(model, build, tmp_path, text, why):
    exe = build(model(BOUNDED))
    f = tmp_path / "p.json"
    if text is None:
        f.mkdir()
    else:
        f.write_text(text)
    out = tmp_path / "out.csv"
    out.write_text("kept\n")
    assert refused(run([exe, "--params", f, "--out", out])) == "--params: " + why.format(f=f)
    assert out.read_text() == "kept\n"
    if text is None:  # and a file with nothing in it
        f.rmdir()
        f.write_text("")
        assert refused(run([exe, "--params", f])) == f"--params: '{f}' is empty"


def test_params_reads_the_top_level_params_only(model, build, tmp_path):
    exe = build(model(BOUNDED))
    f = tmp_path / "p.json"
    f.write_text('{"params": {"k": 3}, "note": {"params": {"k": 5}}}')
    p = run([exe, "--params", f, "--list"])
    assert p.code == 0, p.stderr
    assert re.search(r"^  k +3 +1/s ", p.stdout, re.M), p.stdout


# ------------------------------------------------- bounds at run time

def test_a_computed_param_outside_its_bounds_stops_the_run(model, build, tmp_path):
    exe = build(model(BOUNDED))
    why = "param k2 = 16 1/s (m.nm:3, its default) is outside its bounds [0, 10] 1/s"
    out = tmp_path / "out.csv"
    assert refused(run([exe, "--set", "k=8", "--out", out])) == why
    assert not out.exists()
    f = tmp_path / "p.json"
    f.write_text('{"params": {"k": 8}}')
    assert refused(run([exe, "--params", f])) == why
    assert refused(run([exe, "equilibrium", "--set", "k=8"])) == why
    assert refused(run([exe, "--set", "big=1e200"])) \
        == "param sq (m.nm:5, its default) is inf, not a finite number"
    assert run([exe, "--set", "k=5"]).code == 0  # k2 = 10: on the bound


# ------------------------------------------------- stimuli at run time

STIMULI = """
model m
param w = 0.1 s
param t1 = 0.6 s
param dt = 0.01 s
let u = pulse(0.2 s, w, 1) + ramp(0.3 s, t1, 0, 1) + noise(0.1, dt, 7)
state x = 0
x' = (u - x) / 1 s
experiment e { duration 1 s; sample 0.1 s }
"""


@pytest.mark.parametrize("setting,where,why", [
    ("w=-0.1", "pulse(", "pulse(t0, width, ...): the width is -0.1 s; it must be a finite "
                         "time >= 0 (a negative width never fires)"),
    ("t1=0.2", "ramp(", "ramp(t0, t1, ...): it ends (t1 = 0.2 s) before it starts (t0 = 0.3 s)"),
    ("dt=0", "noise(", "noise(sd, dt, seed): the hold dt is 0 s; it must be a finite time > 0"),
    ("dt=1e-10", "noise(", "noise(sd, dt, seed): a hold of 1e-10 s over 1 s is 1e+10 solver "
                           "restarts, more than 1e+08 (a longer dt or a shorter run)"),
])
def test_stimulus_arguments_from_params_are_checked(model, build, setting, where, why):
    exe = build(model(STIMULI))
    assert run([exe]).code == 0
    assert refused(run([exe, "--set", setting], timeout=20)) == f"{position(STIMULI, where)}: {why}"


# -------------------------------------------------------------- hangs

DELAYED = """
model m
param k = 2 1/s
param T = 10 ms
state x = 1
x' = -k * delay(x, T)
experiment e { duration 1 s; sample 0.1 s }
"""


def test_runs_that_cannot_finish_are_refused_up_front(model, build, tmp_path):
    out = tmp_path / "out.csv"
    out.write_text("kept\n")
    assert refused(run([PENDULUM, "--t-end", "1e300", "--out", out], timeout=20)) == (
        "1e+300 s sampled every 0.001 s is 1e+303 rows, more than 1e+08 (a longer sample "
        "interval or a shorter run)")
    assert refused(run([PENDULUM, "--max-step", "1e-290", "--out", out], timeout=20)) == (
        "the longest step, 1e-290 s, makes 3 s at least 3e+290 steps, more than 1e+09 (a "
        "larger max step or a shorter run)")
    assert out.read_text() == "kept\n"
    # A delay far shorter than the run caps nothing: the step extrapolates
    # the past, in exact mode as with Padé filters, and a zero delay is exact
    exe = build(model(DELAYED))
    for flags in (["--set", "T=1e-300"], ["--set", "T=1e-300", "--delays", "pade:2"],
                  ["--set", "T=0"]):
        p = run([exe, *flags], timeout=20)
        assert p.code == 0, p.stderr
        assert float(p.stdout.splitlines()[-1].split(",")[1]) == pytest.approx(np.exp(-2), rel=1e-4)
