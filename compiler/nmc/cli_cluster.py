"""`nmc sweep` and `nmc optimise`: the commands that run a compiled model
many times on a Dask cluster (nmc.sweep, nmc.search)."""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from .cluster import ClusterError
from .metrics import MetricError
from .simulator import SimulationError
from .sweep import SweepError, quantity

EXIT_FAILED = 1
EXIT_USAGE = 2


def _workers(text: str) -> int:
    """--workers: a whole number >= 0."""
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got '{text}'")
    return n


def _cluster_args(s) -> None:
    s.add_argument("file", help="a .nm model, or a library from `nmc build --shared`")
    s.add_argument("--experiment", help="the experiment or variant to run")
    s.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a param for every run, as the simulator's --set")
    s.add_argument("--params", metavar="FILE", help="params from a JSON file (an optimise result)")
    s.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask cluster's scheduler (default: a local cluster)")
    s.add_argument("--workers", type=_workers, metavar="N",
                   help="worker processes of the local cluster (default: one per core; "
                        "0: run in this process)")
    s.add_argument("--no-progress", action="store_true", help="draw no progress bar")


def cmd_sweep(args) -> int:
    from .sweep import sweep
    grid = {}
    for spec in args.grid:
        name, _, rest = spec.partition("=")
        if name.strip() in grid:
            raise SweepError(f"--grid {name.strip()}: given twice")
        grid[name.strip()] = rest
    vary = {}
    for spec in args.vary:
        name, eq, rest = spec.partition("=")
        vary[name.strip()] = rest if eq else None
    with tempfile.TemporaryDirectory() as tmp:
        # without --out, stdout gets the file as --out would have it
        out = args.out if args.out is not None else Path(tmp) / "sweep.csv"
        df = sweep(args.file, experiment=args.experiment, grid=grid or None,
                   samples=args.samples, vary=vary or None, sampler=args.sampler, seed=args.seed,
                   metrics=args.metric, settings=args.set, params_file=args.params,
                   t_end=quantity(args.t_end, "--t-end") if args.t_end else None,
                   rtol=args.rtol, atol=args.atol, delays=args.delays, pade=args.pade, out=out,
                   scheduler=args.scheduler, workers=args.workers,
                   progress=not args.no_progress)
        if args.out is None:
            sys.stdout.write(Path(out).read_text())
    failed = int((df["error"] != "").sum())
    print(f"sweep: {len(df)} points, {failed} failed" + (f", in {args.out}" if args.out else ""),
          file=sys.stderr)
    return 0


def cmd_optimise(args) -> int:
    from .search import optimise
    try:
        text = optimise(args.file, args.name, experiment=args.experiment, settings=args.set,
                        params_file=args.params, maxeval=args.maxeval, starts=args.starts,
                        seed=args.seed, scheduler=args.scheduler, workers=args.workers,
                        progress=not args.no_progress)
    except SimulationError as e:
        if e.data:
            _write(args.out, e.data)
        raise
    _write(args.out, text)
    return 0


def _write(out, text: str) -> None:
    if out is None:
        sys.stdout.write(text)
    else:
        Path(out).write_text(text)


def add_commands(sub) -> None:
    """The sweep and optimise sub-commands of nmc."""
    s = sub.add_parser("sweep", help="run a model over a grid or a sample of params "
                       "(on a Dask cluster), one CSV row per point")
    _cluster_args(s)
    s.add_argument("--grid", action="append", default=[], metavar="NAME=LO:HI:N",
                   help="N values from LO to HI (or NAME=V1,V2,...); grids multiply")
    s.add_argument("--samples", type=int, metavar="N", help="N points within the --vary ranges")
    s.add_argument("--vary", action="append", default=[], metavar="NAME[=LO:HI]",
                   help="a param sampled within LO:HI (default: its declared bounds)")
    s.add_argument("--sampler", default="lhs", choices=["lhs", "sobol"])
    s.add_argument("--seed", type=int, default=0, help="of the sample (default 0)")
    s.add_argument("--metric", action="append", default=[], required=True,
                   help="max(EXPR), min(EXPR), integral(EXPR), final(EXPR), mean(EXPR) or mre")
    s.add_argument("--out", help="CSV file, written point by point and resumed from")
    s.add_argument("--t-end", help="the runs' end (default: the experiment's)")
    s.add_argument("--rtol", type=float)
    s.add_argument("--atol", type=float)
    s.add_argument("--delays", help="exact or pade:N, as the simulator's --delays")
    s.add_argument("--pade", type=int, default=5, help="Padé order of mre's analysis (default 5)")
    s.set_defaults(func=cmd_sweep)
    s = sub.add_parser("optimise", help="run an optimise block with its starts on a Dask "
                       "cluster; the same JSON as the simulator's `optimise NAME`")
    _cluster_args(s)
    s.add_argument("name", help="the optimise block")
    s.add_argument("--maxeval", type=int, default=0)
    s.add_argument("--starts", type=int, default=0)
    s.add_argument("--seed", type=int, default=-1)
    s.add_argument("--out", help="the JSON file (default: stdout)")
    s.set_defaults(func=cmd_optimise)


def run(args) -> int:
    """Run a sweep or optimise command; its failures are one-line errors."""
    try:
        return args.func(args)
    except (SweepError, MetricError, SimulationError, ClusterError) as e:
        print(f"nmc {args.command}: error: {e}", file=sys.stderr)
        return EXIT_USAGE if isinstance(e, (SweepError, MetricError)) else EXIT_FAILED
    except KeyboardInterrupt:
        print(f"nmc {args.command}: interrupted" + (
            f"; the points done are in {args.out}, run the same command again to finish"
            if args.command == "sweep" and args.out else ""), file=sys.stderr)
        return 130
