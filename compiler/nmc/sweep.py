"""Parameter sweeps: run a model at every point of a grid (the product of
each param's values) or of a Latin-hypercube or Sobol sample within the
params' bounds, measure each run with metrics written like an optimise
block's objectives, and write one CSV row per point.

    from nmc.sweep import sweep
    df = sweep("reflex.nm", experiment="push", grid={"Kp": "0:3000:31", "tau": "20ms:60ms:5"},
               metrics=["max(abs(theta))"], out="sweep.csv")

Points run on a Dask cluster (nmc.cluster); a point that fails is a row
with the reason in its `error` column; an interrupted sweep started again
with the same arguments and output file runs only the points missing."""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import sys
from dataclasses import asdict
from pathlib import Path

from . import cluster
from .metrics import MetricError, evaluate, metric_unit, parse_metric, si_dim
from .simulator import SimulationError, Simulator
from .units import UnitError, parse_unit

SAMPLERS = ("lhs", "sobol")
# A sweep's points are held in memory (and each is a CSV row): more than
# this is a typo in a grid (0:1:100000 twice) rather than a sweep.
MAX_POINTS = 10_000_000


class SweepError(ValueError):
    """A sweep that cannot start (a bad grid, metric or output file); the
    message is one line (a metric's has its caret below it)."""


def quantity(text: str, what: str) -> float:
    """A number with an optional unit ("20ms", "1.5 pps/nA", "3000") in SI;
    a bare number is SI, as --set takes it."""
    m = re.fullmatch(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*", text)
    if m is None:
        raise SweepError(f"{what}: expected a number with an optional unit, got '{text}'")
    value = float(m.group(1))
    if m.group(2):
        try:
            value *= parse_unit(m.group(2))[0]
        except UnitError as e:
            raise SweepError(f"{what}: {e}") from None
    return value


def grid_axis(spec: str) -> tuple:
    """(name, values SI, texts checked against the param) of "NAME=LO:HI:N"
    (N values from LO to HI, both included) or "NAME=V1,V2,..."."""
    name, eq, rest = spec.partition("=")
    name = name.strip()
    if not eq or not name or not rest.strip():
        raise SweepError(f"--grid: expected NAME=LO:HI:N or NAME=V1,V2,..., got '{spec}'")
    what = f"--grid {name}"
    if ":" in rest:
        parts = rest.split(":")
        if len(parts) != 3 or not parts[2].strip().isdigit() or int(parts[2]) < 1:
            raise SweepError(f"{what}: expected LO:HI:N with N a whole number >= 1, got '{rest}'")
        lo, hi, n = quantity(parts[0], what), quantity(parts[1], what), int(parts[2])
        values = [lo] if n == 1 else [lo + (hi - lo) * k / (n - 1) for k in range(n)]
        return name, values, (parts[0].strip(), parts[1].strip())
    texts = [v.strip() for v in rest.split(",")]
    return name, [quantity(v, what) for v in texts], tuple(texts)


def vary_axis(spec: str) -> tuple:
    """(name, (lo, hi) SI or None for its declared bounds, texts) of
    "NAME" or "NAME=LO:HI"."""
    name, eq, rest = spec.partition("=")
    name = name.strip()
    if not name or (eq and rest.count(":") != 1):
        raise SweepError(f"--vary: expected NAME or NAME=LO:HI, got '{spec}'")
    if not eq:
        return name, None, ()
    lo, hi = rest.split(":")
    what = f"--vary {name}"
    return name, (quantity(lo, what), quantity(hi, what)), (lo.strip(), hi.strip())


def sample_points(ranges: list, n: int, sampler: str, seed: int) -> list:
    """n points of a Latin hypercube or a scrambled Sobol sequence (SciPy's
    qmc) scaled to the ranges [(lo, hi), ...]."""
    from scipy.stats import qmc
    if sampler not in SAMPLERS:
        raise SweepError(f"--sampler: expected lhs or sobol, got '{sampler}'")
    d = len(ranges)
    engine = qmc.LatinHypercube(d=d, seed=seed) if sampler == "lhs" else \
        qmc.Sobol(d=d, scramble=True, seed=seed)
    if sampler == "sobol" and n & (n - 1):
        raise SweepError(f"--samples {n}: a Sobol sample is balanced only in powers of 2 "
                         f"(try {1 << max(0, (n - 1).bit_length())})")
    unit = engine.random(n)
    lo = [r[0] for r in ranges]
    hi = [r[1] for r in ranges]
    return [tuple(float(v) for v in row) for row in qmc.scale(unit, lo, hi)]


def _measure(sim: Simulator, names: list, values, metrics: list, params_read: list,
             pade: int) -> tuple:
    """One point: (metric values, error reason or "")."""
    out = [math.nan] * len(metrics)
    try:
        for name, v in zip(names, values):
            sim.set(name, v)
        data = None
        if any(m.kind != "mre" for m in metrics):
            data = sim.run()
        params = {p: sim.param(p) for p in params_read}
        cols = {f: data[f] for f in data.dtype.names} if data is not None else {}
        for i, m in enumerate(metrics):
            out[i] = sim.mre(pade) if m.kind == "mre" else evaluate(m, data["t"], cols, params)
    except (SimulationError, MetricError) as e:
        return out, " ".join(str(e).split())
    return out, ""


def run_points(setup: cluster.Setup, data: bytes, names: list, points: list, metrics: list,
               params_read: list, pade: int) -> list:
    """A worker's share of a sweep: [(point index, metric values, error)]."""
    sim = cluster.simulator(setup, data, tuple(names))
    return [(k, *_measure(sim, names, values, metrics, params_read, pade)) for k, values in points]


def _spec_digest(setup: cluster.Setup, names: list, points: list, metrics: list, pade: int) -> str:
    """What makes two sweeps the same, so that a resume adds to its own."""
    text = json.dumps([asdict(setup), names, points, [m.text for m in metrics], pade])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _done_points(out: Path, first_line: str, header: list, units: str) -> dict:
    """The rows an interrupted sweep wrote to out, by point; a SweepError
    if out holds another sweep."""
    with open(out, newline="") as f:
        lines = f.read().splitlines()
    if not lines:
        return {}
    if lines[0] != first_line:
        raise SweepError(f"{out} holds another sweep ({lines[0][:60]}...); remove it or "
                         "write to another --out")
    if next(csv.reader(lines[1:2]), None) != header or lines[2:3] not in ([], [units]):
        raise SweepError(f"{out}: its header rows are not this sweep's")
    rows = {}
    for row in csv.reader(lines[3:]):
        if len(row) == len(header) and row[0].isdigit():  # a row cut short by the interruption is not
            rows[int(row[0])] = row
    return rows


def sweep(model, *, experiment: str | None = None, grid: dict | None = None,
          samples: int | None = None, vary: dict | None = None, sampler: str = "lhs",
          seed: int = 0, metrics: list, settings: list = (), params_file=None,
          t_end: float | None = None, rtol: float | None = None, atol: float | None = None,
          delays: str | None = None, pade: int = 5, out=None, scheduler: str | None = None,
          workers: int | None = None, progress: bool = True):
    """Run the sweep and return it as a pandas DataFrame (a row per point,
    by point: the params' values in SI, each metric, and `error`).

    grid: {name: "LO:HI:N" or "V1,V2,..." or a list of SI values}; or
    samples points of `sampler` ("lhs", "sobol") with `seed`, within vary
    {name: (lo, hi) SI or None for the declared bounds}. metrics: texts as
    --metric. settings: "NAME=VALUE" texts as --set. out: a CSV file, kept
    up to date point by point (and resumed from). workers 0: in this
    process; else a local Dask cluster of that many processes (None: one
    per core), or the cluster at scheduler."""
    import pandas as pd
    sim = Simulator(model)
    names, points, texts = _points(sim, grid, samples, vary, sampler, seed)
    parsed = [parse_metric(m) for m in metrics]
    if not parsed:
        raise SweepError("a sweep needs at least one --metric")
    if any(m.kind == "mre" for m in parsed) and not 1 <= pade <= 8:  # (else each point failed)
        raise SweepError(f"--pade: mre's Padé order must be 1 to 8, got {pade}")
    record, params_read = _classify(sim, experiment, parsed)
    data = sim.library.read_bytes()
    setup = cluster.Setup(cluster.library_digest(data), experiment,
                          Path(params_file).read_text() if params_file else None, tuple(settings),
                          t_end, rtol, atol, delays, tuple(record))
    # the settings fail here, once, if they fail; in this process the points run on it too
    driver = cluster.simulator(setup, data, tuple(names))
    for name, values in zip(names, zip(*points)):
        for v in (*texts.get(name, ()), min(values), max(values)):
            _check_value(driver, name, v)  # the unit as written, and the bounds
    header = ["point", *names, *[m.text for m in parsed], "error"]
    dims = {n: si_dim(sim.unit(n)) for n in [*record, *params_read]}
    units = "# units: " + ",".join(["1", *(sim.unit(n) for n in names),
                                    *(metric_unit(m, dims) for m in parsed), ""])
    shown = "".join(ch if ch.isprintable() else "?" for ch in Path(str(model)).name)  # one line
    first = (f"# nm {sim.version}, model {shown}, {sim.model_hash}; sweep of "
             f"experiment {experiment or '(none)'}, {len(points)} points, spec "
             f"{_spec_digest(setup, names, points, parsed, pade)}")
    done = {}
    if out is not None:
        out = Path(out)
        if out.exists():
            done = _done_points(out, first, header, units)
    todo = [(k, p) for k, p in enumerate(points) if k not in done]
    writer = _Writer(out, first, header, units,
                     append=out is not None and out.exists() and out.stat().st_size > 0)
    try:
        for k, values, err in _execute(setup, data, names, todo, parsed, params_read, pade,
                                       scheduler, workers, progress, len(points), len(done)):
            row = [str(k), *(repr(v) for v in points[k]), *(repr(v) for v in values), err]
            done[k] = row
            writer.row(row)
    finally:
        writer.close()
    rows = [done[k] for k in sorted(done)]
    if out is not None and len(done) == len(points):
        _rewrite_sorted(out, first, header, units, rows)
    frame = pd.DataFrame([[int(r[0]), *(float(v) for v in r[1:-1]), r[-1]] for r in rows],
                         columns=header)
    return frame.set_index("point")


def _points(sim: Simulator, grid, samples, vary, sampler, seed) -> tuple:
    """The varied names, the points (tuples of SI values, by point) and the
    values as written, by name (to check their units against the params')."""
    import itertools
    if grid and samples:
        raise SweepError("give either grids or --samples, not both")
    texts = {}
    if grid:
        axes = []
        for name, spec in grid.items():
            if isinstance(spec, str):
                _, values, texts[name] = grid_axis(f"{name}={spec}")
            else:
                values = [float(v) for v in spec]
                if not values or not all(map(math.isfinite, values)):
                    raise SweepError(f"grid {name}: expected finite values, got {spec!r}")
            axes.append(values)
        names = list(grid)
        _not_too_many(math.prod(len(a) for a in axes))
        return names, [tuple(p) for p in itertools.product(*axes)], texts
    if not samples or samples < 1:
        raise SweepError("a sweep needs --grid, or --samples N (N >= 1) with --vary")
    if not vary:
        raise SweepError("--samples needs the params to vary: --vary NAME[=LO:HI]")
    _not_too_many(samples)
    names, ranges = list(vary), []
    for name, rng in vary.items():
        if isinstance(rng, str):
            _, rng, texts[name] = vary_axis(f"{name}={rng}")
        if rng is None:
            rng = sim.bounds(name)
            if not all(map(math.isfinite, rng)):
                raise SweepError(f"--vary {name}: the param has no declared bounds; give its "
                                 f"range, --vary {name}=LO:HI")
        if not rng[0] < rng[1]:
            raise SweepError(f"--vary {name}: the range {rng[0]:g} to {rng[1]:g} is empty")
        ranges.append(tuple(rng))
    return names, sample_points(ranges, samples, sampler, seed), texts


def _not_too_many(n: int) -> None:
    if n > MAX_POINTS:
        raise SweepError(f"the sweep has {n:,} points, more than {MAX_POINTS:,}; "
                         "use fewer or coarser grids")


def _check_value(sim: Simulator, name: str, value: float) -> None:
    """A varied param's extreme value, set once before the sweep (an unknown
    param or a value outside its bounds stops it here)."""
    try:
        sim.set(name, value)
    except SimulationError as e:
        raise SweepError(str(e)) from None


def _classify(sim: Simulator, experiment, metrics: list) -> tuple:
    """The names the metrics read: (signals to record, params)."""
    signals, params = [], []
    if experiment is not None:
        sim.select(experiment)
    for name in dict.fromkeys(n for m in metrics for n in m.names):
        try:
            sim.record(name)
            signals.append(name)
            continue
        except SimulationError:
            pass
        try:
            sim.param(name)
            params.append(name)
        except SimulationError:
            raise SweepError(f"--metric: '{name}' is neither a signal nor a param of the model") \
                from None
    return signals, params


def _execute(setup, data, names, todo, metrics, params_read, pade, scheduler, workers, progress,
             total, already):
    """Yield (point, metric values, error) as the points finish: in this
    process (workers 0), or on a Dask cluster in chunks."""
    bar = _progress(progress, total, already)
    try:
        if workers == 0 and not scheduler:
            for k, p in todo:
                (res,) = run_points(setup, data, names, [(k, p)], metrics, params_read, pade)
                bar.update(1)
                yield res
            return
        client = cluster.connect(scheduler, workers)
        try:
            n_workers = max(1, len(client.scheduler_info().get("workers", {})))
            size = max(1, min(64, len(todo) // (8 * n_workers)))
            chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
            lib = client.scatter(data, broadcast=True)
            from distributed import as_completed
            futures = [client.submit(run_points, setup, lib, names, c, metrics, params_read, pade,
                                     pure=False) for c in chunks]
            for fut in as_completed(futures):
                for res in fut.result():
                    bar.update(1)
                    yield res
        finally:
            cluster.close(client)
    finally:
        bar.close()


def _progress(on: bool, total: int, already: int):
    """A tqdm bar on stderr (rate and time left), or one that draws nothing."""
    from tqdm import tqdm
    return tqdm(total=total, initial=already, unit="point", desc="sweep", disable=not on,
                file=sys.stderr, dynamic_ncols=True)


class _Writer:
    """The output file, a row at a time, flushed so an interruption keeps
    every finished point; or nothing when there is no file."""

    def __init__(self, out, first: str, header: list, units: str, append: bool):
        self.f = None
        if out is None:
            return
        self.f = open(out, "a" if append else "w", newline="")
        self.csv = csv.writer(self.f, lineterminator="\n")
        if not append:
            _head(self.f, first, header, units)
            self.f.flush()

    def row(self, row: list) -> None:
        if self.f is not None:
            self.csv.writerow(row)
            self.f.flush()

    def close(self) -> None:
        if self.f is not None:
            self.f.close()


def _head(f, first: str, header: list, units: str) -> None:
    """A sweep file's first three rows: what it is, the header, the units."""
    f.write(first + "\n")
    csv.writer(f, lineterminator="\n").writerow(header)
    f.write(units + "\n")


def _rewrite_sorted(out: Path, first: str, header: list, units: str, rows: list) -> None:
    """The finished sweep's file in point order (the rows came as points
    finished), replaced at once."""
    tmp = out.with_name(out.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        _head(f, first, header, units)
        csv.writer(f, lineterminator="\n").writerows(rows)
    os.replace(tmp, out)
