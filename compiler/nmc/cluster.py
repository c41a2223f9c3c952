"""Work spread over a Dask cluster (dask.distributed): a local one, one
worker process per core, or the cluster whose scheduler a user names
(`--scheduler tcp://HOST:PORT`; one started by dask-jobqueue on Slurm or
by the Dask operator on Kubernetes works the same).

The unit of work is the compiled model: its shared library goes to every
worker once, as bytes, and each worker process loads it and keeps its
simulators, so nothing is compiled per point. A worker needs the nmc
package and the libraries the model links (SUNDIALS, NLopt, LCM, GSL)."""
from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path


class ClusterError(RuntimeError):
    """A cluster that cannot be reached or started; the message says why."""


@dataclass(frozen=True)
class Setup:
    """How every worker sets up its simulator: the model's library (by its
    digest; the bytes travel apart), then as the simulator's command line
    would: --experiment, --params, --set, --t-end, --rtol/--atol,
    --delays."""

    digest: str
    experiment: str | None = None
    params_json: str | None = None   # the text of a --params file
    settings: tuple = ()             # "NAME=VALUE" texts, in order
    t_end: float | None = None
    rtol: float | None = None
    atol: float | None = None
    delays: str | None = None        # "exact" or "pade:N"
    record: tuple = ()


def library_digest(data: bytes) -> str:
    """The name a library's bytes go by on the workers."""
    return hashlib.sha256(data).hexdigest()[:32]


def connect(scheduler: str | None = None, workers: int | None = None):
    """A dask.distributed Client: of the scheduler at `scheduler`
    ("tcp://HOST:PORT"), else of a new local cluster of `workers` processes
    (default: one per core) with one thread each, on 127.0.0.1."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ClusterError("sweeps and distributed optimisation need dask.distributed "
                           "(pip install 'dask[distributed]')") from None
    if workers is not None and workers < 0:  # (a local cluster of none waited 30 s for a worker)
        raise ClusterError(f"workers must be 0 (this process) or more, got {workers}")
    if scheduler:
        try:
            return Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise ClusterError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None)
    return Client(cluster)


def close(client) -> None:
    """Close a client, and the local cluster connect() started with it."""
    cluster = client.cluster
    client.close()
    if cluster is not None:
        cluster.close()


# Per worker process: each library's file, and its simulators by setup.
_FILES: dict = {}
_SIMULATORS: dict = {}


def library_file(digest: str, data: bytes) -> Path:
    """The library's file on this machine, in the user's nm cache (not a
    shared temporary directory, where another user could put a file
    first), written once and atomically (a machine's workers share it)."""
    from .build import cache_dir
    path = _FILES.get(digest)
    if path is not None:
        return path
    if library_digest(data) != digest:
        raise ClusterError("the model library that reached this worker is not the one sent")
    path = cache_dir() / f"worker-{digest}.so"
    if not path.exists() or library_digest(path.read_bytes()) != digest:
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".so.partial")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    _FILES[digest] = path
    return path


def new_simulator(setup: Setup, data: bytes):
    """A simulator of the setup's library, set up as it says."""
    from .simulator import Simulator
    sim = Simulator(library_file(setup.digest, data))
    if setup.experiment is not None:
        sim.select(setup.experiment)
    if setup.params_json is not None:
        with tempfile.NamedTemporaryFile("w", suffix=".json") as f:
            f.write(setup.params_json)
            f.flush()
            sim.load_params(f.name)
    for text in setup.settings:
        name, _, value = text.partition("=")
        sim.set(name.strip(), value.strip())
    if setup.delays is not None:
        sim.delays(setup.delays)
    if setup.record:
        sim.record(*setup.record)
    if setup.t_end is not None or setup.rtol is not None or setup.atol is not None:
        sim.configure(t_end=setup.t_end, rtol=setup.rtol, atol=setup.atol)
    return sim


def simulator(setup: Setup, data: bytes, varied: tuple):
    """This process's simulator for setup whose runs set the params varied
    (and only those) before each run, made once: any other param keeps the
    setup's value from run to run."""
    key = (setup, varied)
    sim = _SIMULATORS.get(key)
    if sim is None:
        sim = _SIMULATORS[key] = new_simulator(setup, data)
    return sim
