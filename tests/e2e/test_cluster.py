"""Sweeps and optimisations on a real Dask cluster: a `dask scheduler` and
two `dask worker` processes on 127.0.0.1 (no other address), against the
same work done serially in this process and by the simulator itself."""
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from nmc.search import optimise
from nmc.sweep import sweep

from conftest import run_sim

HERE = Path(__file__).parent
REPO = HERE.parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """The address of a scheduler with two single-threaded workers."""
    from distributed import Client
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path_factory.mktemp("dask")
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard", "--no-show"],
                              stdout=subprocess.DEVNULL, stderr=open(logs / "scheduler.log", "w"))]
    try:
        for i in range(2):
            procs.append(subprocess.Popen(
                [*dask, "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                 "--no-dashboard", "--local-directory", str(logs / f"w{i}")],
                stdout=subprocess.DEVNULL, stderr=open(logs / f"worker{i}.log", "w"),
                env=os.environ))
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
            assert all(w.startswith("tcp://127.0.0.1:") for w in c.scheduler_info()["workers"])
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_sweep_on_the_cluster_equals_the_serial_sweep(scheduler, tmp_path):
    """Every point's row, bit for bit: the workers load the library the
    driver sent, set up as it says."""
    args = dict(experiment="free", grid={"k": "0.5:3:6", "x0": "1,2"},
                metrics=["final(x)", "integral(x^2)", "max(abs(x))"], settings=["k=1"],
                progress=False)
    model = REPO / "models" / "examples" / "decay.nm"
    serial = sweep(model, workers=0, out=tmp_path / "serial.csv", **args)
    spread = sweep(model, scheduler=scheduler, out=tmp_path / "cluster.csv", **args)
    assert (tmp_path / "serial.csv").read_bytes() == (tmp_path / "cluster.csv").read_bytes()
    assert serial.equals(spread)
    assert len(serial) == 12


def test_distributed_optimise_equals_the_simulators(scheduler, nmc_build):
    """The starts of `spread` (3 of CRS2) on two workers: the JSON is the
    simulator's `optimise spread`, byte for byte."""
    model = HERE / "models" / "opt_double_root.nm"
    local = run_sim(nmc_build(model), "optimise", "spread")
    assert local.code == 0, local.stderr
    assert optimise(model, "spread", scheduler=scheduler, progress=False) == local.stdout
    local = run_sim(nmc_build(model), "optimise", "double_root", "--starts", "4", "--seed", "9",
                    "--maxeval", "80")
    assert optimise(model, "double_root", starts=4, seed=9, maxeval=80, scheduler=scheduler,
                    progress=False) == local.stdout


def test_nmc_sweep_on_a_local_cluster(tmp_path):
    """`nmc sweep` without --scheduler starts a local cluster (here of two
    workers): the same file as in this process."""
    model = REPO / "models" / "examples" / "decay.nm"
    common = ["sweep", model, "--experiment", "free", "--grid", "k=1:2:3", "--metric", "final(x)",
              "--no-progress"]
    for name, workers in (("serial", "0"), ("local", "2")):
        r = subprocess.run([sys.executable, "-m", "nmc", *map(str, common), "--workers", workers,
                            "--out", tmp_path / f"{name}.csv"], capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr
        assert r.stderr.endswith(f"sweep: 3 points, 0 failed, in {tmp_path / name}.csv\n")
    assert (tmp_path / "serial.csv").read_bytes() == (tmp_path / "local.csv").read_bytes()
