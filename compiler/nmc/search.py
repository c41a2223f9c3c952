"""An optimise block's starts spread over a Dask cluster: each start is one
task (on a fresh simulator, set up as the driver's), and the driver writes
the result from all of them with the runtime's own report, so the JSON is
the same, bit for bit, as the simulator's `optimise NAME` with the same
seed on one machine."""
from __future__ import annotations

import sys
from pathlib import Path

from . import cluster
from .simulator import SimulationError, model_library


def run_start(setup: cluster.Setup, data: bytes, name: str, k: int, maxeval: int, starts: int,
              seed: int) -> dict:
    """Start k of the search, on a simulator of its own (a start's search
    must not see another's last params)."""
    sim = cluster.new_simulator(setup, data)
    return sim.optimise_start(name, k, maxeval, starts, seed)


def optimise(model, name: str, *, experiment: str | None = None, settings: list = (),
             params_file=None, maxeval: int = 0, starts: int = 0, seed: int = -1,
             scheduler: str | None = None, workers: int | None = None,
             progress: bool = True) -> str:
    """Run optimise block name of model (a .nm file or a library of `nmc
    build --shared`) with its starts on a Dask cluster (the one at
    scheduler, or a local one of `workers` processes); maxeval, starts and
    seed override the block's where > 0 (>= 0 for seed). Returns the JSON
    text; raises SimulationError as the simulator's run fails, with the
    JSON in .data."""
    from tqdm import tqdm
    data = model_library(model).read_bytes()
    setup = cluster.Setup(cluster.library_digest(data), experiment,
                          Path(params_file).read_text() if params_file else None, tuple(settings))
    driver = cluster.new_simulator(setup, data)
    n = driver.optimise_starts(name, maxeval, starts, seed)
    client = cluster.connect(scheduler, workers)
    results = [None] * n
    try:
        from distributed import as_completed
        lib = client.scatter(data, broadcast=True)
        futures = {client.submit(run_start, setup, lib, name, k, maxeval, starts, seed,
                                 pure=False): k for k in range(n)}
        with tqdm(total=n, unit="start", desc=f"optimise {name}", disable=not progress,
                  file=sys.stderr, dynamic_ncols=True) as bar:
            for fut in as_completed(futures):
                try:
                    results[futures[fut]] = fut.result()
                except SimulationError:
                    for f in futures:
                        f.cancel()
                    raise
                bar.update(1)
    finally:
        cluster.close(client)
    return driver.optimise_report(name, results, maxeval, starts, seed)
