"""nmc sweep: grids and samples of params, metrics against closed forms,
failed points as rows, resuming, and its errors (exact text). These run
in this process (--workers 0) or on a local Dask cluster; test_cluster.py
runs them through a real scheduler and workers."""
import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nmc import cluster
from nmc.sweep import SweepError, sweep

REPO = Path(__file__).resolve().parents[2]
DECAY = REPO / "models" / "examples" / "decay.nm"
MODELS = Path(__file__).parent / "models"


def nmc(*args):
    return subprocess.run([sys.executable, "-m", "nmc", *map(str, args)], capture_output=True,
                          text=True, env=os.environ, timeout=300)


def rows(path):
    """The data rows of a sweep's CSV (its comment, header and units skipped)."""
    with open(path, newline="") as f:
        return list(csv.reader(f.read().splitlines()[3:]))


def test_grid_metrics_against_the_closed_form(tmp_path):
    """x' = -k x, x(0) = x0 for 3 s: final x0 e^(-3k), integral x0 (1 - e^(-3k)) / k
    (trapezoids on 10 ms samples: within (hk)^2/12 < 4e-5), max |x| = x0; the
    product of the grids, the first slowest."""
    df = sweep(DECAY, experiment="free", grid={"k": "0.5:2:4", "x0": "1,2.5"}, rtol=1e-10,
               atol=1e-12, metrics=["final(x)", "integral(x)", "max(abs(x))"], workers=0,
               out=tmp_path / "s.csv", progress=False)
    assert list(df["k"]) == [0.5, 0.5, 1.0, 1.0, 1.5, 1.5, 2.0, 2.0]
    assert list(df["x0"]) == [1.0, 2.5] * 4
    k, x0 = df["k"].to_numpy(), df["x0"].to_numpy()
    np.testing.assert_allclose(df["final(x)"], x0 * np.exp(-3 * k), rtol=1e-7)
    np.testing.assert_allclose(df["integral(x)"], x0 * (1 - np.exp(-3 * k)) / k, rtol=4e-5)
    np.testing.assert_array_equal(df["max(abs(x))"], x0)
    assert (df["error"] == "").all()
    assert [r[0] for r in rows(tmp_path / "s.csv")] == [str(i) for i in range(8)]
    lines = (tmp_path / "s.csv").read_text().splitlines()
    assert lines[1:3] == ["point,k,x0,final(x),integral(x),max(abs(x)),error",
                          "# units: 1,1/s,1,1,s,1,"]


def test_units_in_a_grid_and_mean_min_expressions():
    """A grid written in a unit (k = 500 1/min... as 1/ms here: 0.5 1/ms =
    500 1/s would not fit [0, 100]); mean and min of an expression."""
    df = sweep(DECAY, experiment="free", grid={"k": "60 1/min:120 1/min:2"}, rtol=1e-10,
               atol=1e-12, metrics=["mean(x)", "min(x - 1)", "final(x * k)"], workers=0,
               progress=False)
    np.testing.assert_allclose(df["k"], [1.0, 2.0], rtol=1e-15)
    k = df["k"].to_numpy()
    np.testing.assert_allclose(df["mean(x)"], (1 - np.exp(-3 * k)) / (3 * k), rtol=4e-5)
    np.testing.assert_allclose(df["min(x - 1)"], np.exp(-3 * k) - 1, rtol=1e-6)
    np.testing.assert_allclose(df["final(x * k)"], k * np.exp(-3 * k), rtol=1e-7)


def test_latin_hypercube_within_the_declared_bounds():
    """k in [0, 100] as declared: a Latin hypercube of 16 points has one in
    each sixteenth of the range."""
    df = sweep(DECAY, experiment="free", samples=16, vary={"k": None}, seed=4,
               metrics=["final(x)"], workers=0, progress=False, t_end=0.1)
    strata = sorted(int(v // (100 / 16)) for v in df["k"])
    assert strata == list(range(16))
    np.testing.assert_allclose(df["final(x)"], np.exp(-0.1 * df["k"]), rtol=2e-4, atol=1e-9)


def test_sobol_needs_a_power_of_two():
    with pytest.raises(SweepError, match=r"^--samples 12: a Sobol sample is balanced only in "
                                         r"powers of 2 \(try 16\)$"):
        sweep(DECAY, samples=12, vary={"k": "0:1"}, sampler="sobol", metrics=["final(x)"],
              workers=0, progress=False)


def test_mre_metric_at_the_double_root():
    """x' = a x - k x(t - T), a = 1/s, T = 0.5 s: at k = e^(aT - 1)/T the
    MRE is a - 1/T = -1/s (Padé 5: within 1e-3, as test_optimise); at k = 0
    it is a = 1/s."""
    k_star = math.exp(0.5 - 1) / 0.5
    df = sweep(MODELS / "opt_double_root.nm", grid={"k": [0.0, k_star]}, metrics=["mre"],
               workers=0, progress=False)
    assert df["mre"].iloc[0] == pytest.approx(1.0, abs=1e-9)
    assert df["mre"].iloc[1] == pytest.approx(-1.0, abs=1e-3)


def test_failed_points_are_rows_with_the_reason(tmp_path):
    """x' = rate x^2 from 1: x = 1/(1 - rate t) ends at 2 s for rate < 1/2
    and blows up at 1/rate for rate = 1."""
    df = sweep(MODELS / "blowup.nm", grid={"rate": "0.2,0.4,1"}, metrics=["final(x)"],
               rtol=1e-10, atol=1e-12, workers=0, progress=False, out=tmp_path / "b.csv")
    np.testing.assert_allclose(df["final(x)"].iloc[:2], [1 / 0.6, 1 / 0.2], rtol=1e-5)
    assert df["error"].iloc[:2].tolist() == ["", ""]
    assert math.isnan(df["final(x)"].iloc[2])
    assert df["error"].iloc[2].startswith("solver failed at t = 0.99"), df["error"].iloc[2]
    assert len(rows(tmp_path / "b.csv")) == 3


def test_an_interrupted_sweep_resumes(tmp_path):
    """Cut the file after two points and half a third, and mark the two: the
    second run computes only the missing points (the marks stay) and
    leaves the file in point order."""
    out = tmp_path / "s.csv"
    args = dict(experiment="free", grid={"k": "1:4:4"}, metrics=["final(x)"], workers=0,
                progress=False, out=out)
    whole = sweep(DECAY, **args)
    text = out.read_text().splitlines()
    marked = [",".join([*r.split(",")[:2], "123", ""]) for r in text[3:5]]
    out.write_text("\n".join(text[:3] + marked + [text[5][:5]]) + "\n")
    again = sweep(DECAY, **args)
    assert again["final(x)"].tolist() == [123.0, 123.0, *whole["final(x)"].iloc[2:]]
    assert [r[0] for r in rows(out)] == ["0", "1", "2", "3"]


def test_another_sweeps_file_is_refused(tmp_path):
    out = tmp_path / "s.csv"
    sweep(DECAY, experiment="free", grid={"k": "1:2:2"}, metrics=["final(x)"], workers=0,
          progress=False, out=out)
    r = nmc("sweep", DECAY, "--experiment", "free", "--grid", "k=1:3:2", "--metric", "final(x)",
            "--workers", "0", "--out", out, "--no-progress")
    assert r.returncode == 2
    first = out.read_text().splitlines()[0]
    assert r.stderr == (f"nmc sweep: error: {out} holds another sweep ({first[:60]}...); remove "
                        "it or write to another --out\n")


@pytest.mark.parametrize("metric, message", [
    ("max(x + k)", "nmc sweep: error: --metric max(x + k): 1 and 1/s cannot be combined\n"),
    ("final(k^x)", "nmc sweep: error: --metric final(k^x): a power of a quantity with a unit "
                   "needs a number as its exponent\n"),
    ("max(abs(thet))", "nmc sweep: error: --metric: 'thet' is neither a signal nor a param of "
                       "the model\n"),
    ("sum(x)", "nmc sweep: error: --metric:1:1: error: a metric is mre or one of max(...), "
               "min(...), integral(...), final(...), mean(...) of an expression of the recorded "
               "signals\n    1 | sum(x)\n      | ^^^^^^\n"),
    ("max(delay(x, 1 s))", "nmc sweep: error: --metric:1:5: error: delay() cannot be used in a "
                           "metric; it may use abs, acos, asin, atan, atan2, clamp, cos, cosh, "
                           "exp, gammainc, gammaincc, gammaincinv, log, max, min, pow, sign, sin, "
                           "sinh, sqrt, tan, tanh\n    1 | max(delay(x, 1 s))\n"
                           "      |     ^^^^^^^^^^^^^\n"),
    ("max(abs(x)", "nmc sweep: error: --metric:1:11: error: unexpected end of file; expected "
                   "',', ')'\n    1 | max(abs(x)\n      |           ^\n"
                   "  note: the '(' at 1:4 is not closed\n"),
])
def test_metric_errors(metric, message):
    r = nmc("sweep", DECAY, "--grid", "k=1,2", "--metric", metric, "--workers", "0",
            "--no-progress")
    assert r.returncode == 2
    assert r.stderr == message


@pytest.mark.parametrize("args, message", [
    (["--grid", "k=0:200:3"], "nmc sweep: error: value 200 of k is outside its bounds [0, 100] 1/s\n"),
    (["--grid", "k=1 ms:2 ms:2"], "nmc sweep: error: 1 ms is s (time), k needs 1/s (frequency)\n"),
    (["--grid", "k=1:2"], "nmc sweep: error: --grid k: expected LO:HI:N with N a whole number >= 1, "
                          "got '1:2'\n"),
    (["--grid", "k=0:1:100000", "--grid", "x0=0:1:1000"], "nmc sweep: error: the sweep has "
     "100,000,000 points, more than 10,000,000; use fewer or coarser grids\n"),
    (["--grid", "k=1e999:2:3"], "nmc sweep: error: expected a finite number in '1e999'\n"),
    (["--samples", "4", "--vary", "x0"], "nmc sweep: error: --vary x0: the param has no declared "
                                         "bounds; give its range, --vary x0=LO:HI\n"),
])
def test_bad_grids(args, message):
    r = nmc("sweep", DECAY, *args, "--metric", "final(x)", "--workers", "0", "--no-progress")
    assert r.returncode == 2
    assert r.stderr == message


def test_bad_worker_counts_and_pade_orders():
    # --workers -1 had waited 30 s for a local cluster of no workers, then
    # printed Dask's traceback; --pade 99 had failed every point alike
    r = nmc("sweep", DECAY, "--grid", "k=1,2", "--metric", "final(x)", "--workers", "-1",
            "--no-progress")
    assert r.returncode == 2
    assert r.stderr.splitlines()[-1] == ("nmc sweep: error: argument --workers: expected a whole "
                                         "number >= 0, got '-1'")
    r = nmc("sweep", DECAY, "--grid", "k=1,2", "--metric", "mre", "--pade", "99", "--workers", "0",
            "--no-progress")
    assert r.returncode == 2
    assert r.stderr == "nmc sweep: error: --pade: mre's Padé order must be 1 to 8, got 99\n"
    with pytest.raises(cluster.ClusterError, match=r"^workers must be 0 \(this process\) or "
                                                    r"more, got -2$"):
        cluster.connect(workers=-2)


def test_the_file_names_version_and_model_hash(tmp_path):
    from nmc import __version__
    from nmc.simulator import Simulator
    sweep(DECAY, grid={"k": "1,2"}, metrics=["final(x)"], workers=0, progress=False,
          out=tmp_path / "s.csv")
    first = (tmp_path / "s.csv").read_text().splitlines()[0]
    assert first.startswith(f"# nm {__version__}, model decay.nm, "
                            f"{Simulator(DECAY).model_hash}; sweep of experiment (none), 2 points, "
                            "spec "), first


def test_a_grid_of_python_values_must_be_finite():
    with pytest.raises(SweepError, match=r"^grid k: expected finite values, got \[1.0, nan\]$"):
        sweep(DECAY, grid={"k": [1.0, float("nan")]}, metrics=["final(x)"], workers=0,
              progress=False)


def test_without_out_the_file_goes_to_stdout(tmp_path):
    common = ["sweep", DECAY, "--grid", "k=1,2", "--metric", "final(x)", "--workers", "0",
              "--no-progress"]
    printed = nmc(*common)
    assert printed.returncode == 0, printed.stderr
    written = nmc(*common, "--out", tmp_path / "s.csv")
    assert written.returncode == 0 and written.stdout == ""
    assert printed.stdout == (tmp_path / "s.csv").read_text()
    assert printed.stdout.splitlines()[2] == "# units: 1,1/s,1,"
