#!/usr/bin/env python3
"""Sweeps on Dask: points per second against the number of workers.

The stance model (models/stance, 24 states, nine 35 ms delays) over a grid
of its spindle delay T and soleus length gain, the 2 s push_hat run each
point, its metric the largest hip excursion: in the driver's process (no
Dask), then on a local Dask cluster of 1, 2, ... workers (one process,
one thread each). Times are whole sweeps, wall clock, cluster start-up
excluded (it is reported apart), medians of --repeats; every sweep's rows
are checked equal to the in-process ones.

    sweep.py [--repeats 3] [--docs docs/benchmarks.md] [--points 64]
"""
from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import report  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
BEGIN, END = "<!-- sweep:begin -->", "<!-- sweep:end -->"
MODEL = REPO / "models" / "stance" / "stance.nm"
METRIC = "max(abs(body.phi3 - body.phi3_0))"


def main():
    a, _ = report.options(__doc__, "sweep", extra=[("--points", int, 64)])
    from distributed import Client, LocalCluster
    from nmc.simulator import Simulator
    from nmc.sweep import sweep
    model = Simulator(MODEL).library  # compiled once; each sweep loads the library
    side = max(2, round(a.points ** 0.5))
    args = dict(experiment="push_hat", grid={"T": f"20ms:50ms:{side}", "Kl_sol": f"0:8:{side}"},
                metrics=[METRIC], progress=False)
    n = side * side
    m = report.describe(REPO)
    rows = []
    times = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        ref = sweep(model, workers=0, **args)
        times.append(time.perf_counter() - t0)
    rows.append(("in process (no Dask)", statistics.median(times), None))
    for w in range(1, (os.cpu_count() or 1) + 1):
        t0 = time.perf_counter()
        cluster = LocalCluster(n_workers=w, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None)
        client = Client(cluster)
        start = time.perf_counter() - t0
        times = []
        try:
            for _ in range(a.repeats):
                t0 = time.perf_counter()
                got = sweep(model, scheduler=cluster.scheduler_address, **args)
                times.append(time.perf_counter() - t0)
                assert got.equals(ref), "a cluster's sweep differs from the in-process one"
        finally:
            client.close()
            cluster.close()
        rows.append((f"local cluster, {w} worker{'s' if w > 1 else ''}", statistics.median(times),
                     start))
        print(rows[-1], file=sys.stderr)
    base = rows[0][1]
    lines = [BEGIN, *report.preamble(m, "tools/bench/sweep.py", f"medians of {a.repeats} sweeps"),
             f"The stance model's push_hat run (2 s) at {n} points (T from 20 to 50 ms by "
             f"Kl_sol from 0 to 8 1/m), metric `{METRIC}`.", "",
             "| where | sweep | points/s | vs in process | cluster start |", "|---|---|---|---|---|"]
    for label, t, start in rows:
        lines.append(f"| {label} | {t:.2f} s | {n / t:.1f} | {base / t:.2f}x | "
                     f"{'' if start is None else f'{start:.1f} s'} |")
    lines += ["", "Each sweep on a cluster includes connecting to it and sending the model's "
              "library to its workers (once per sweep); the workers keep their simulators "
              "between points. The rows of every sweep equal the in-process rows.", END]
    text = "\n".join(lines)
    if a.docs:
        report.write_section(a.docs, BEGIN, END, text, "Sweeps on Dask: points per second")
    print(text)


if __name__ == "__main__":
    main()
