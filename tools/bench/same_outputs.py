#!/usr/bin/env python3
"""Run every model simulator of a build and compare two sets of outputs.

A refactor of the runtime or the compiler must leave every model's output
unchanged. This tool makes that a two-command check:

    same_outputs.py run BUILD OUTDIR         # e.g. the baseline tree's build
    same_outputs.py run BUILD2 OUTDIR2       # the changed tree's build
    same_outputs.py compare OUTDIR OUTDIR2 [--rtol 1e-12] [--mask-hash]

`run` takes every simulator in BUILD/models/ (an executable regular file),
asks it `--list` for its experiments and variants, and runs each of them
(`--experiment NAME` or `--variant NAME`, `--out OUTDIR/MODEL/NAME.csv`).
Unless --no-analyses is given it also runs, per model, the sub-commands that
go through the settling/equilibrium paths of the runtime: `equilibrium`,
`linearise`, `eig` (with `--delays pade:4` when the model has delays),
`bode FIRST_INPUT FIRST_OUTPUT` when the model has both, `stiffness` of the
first output against the first state and against the first input, and a run
of the default experiment with `--start equilibrium`; their stdout is stored as
OUTDIR/MODEL/@NAME.txt. Every job's stderr goes to a `.stderr` file beside
its output, and OUTDIR/manifest.json records each job's command line, exit
status and time. Nothing is skipped silently: every job is printed as it
runs, with its exit status; a job that fails is recorded (and compared) like
one that succeeds.

`compare` walks both directories. For each file it prints `identical` when
the bytes are equal; otherwise it compares the two texts token by token:
the non-numeric text must be equal and every number pair is compared by
|a-b| / max(|a|, |b|, tiny); the file is `within` or `BEYOND` the tolerance
by its largest such difference (NaN equals NaN; a NaN against a number is an
infinite difference). With --mask-hash every model hash (sha256:...) and
the nm versions of the provenance (`# nm X.Y.Z,`, `"nm": "X.Y.Z"`) are replaced by one
placeholder on both sides first: a change of the generated C changes the
hash (and of its layout, the version), so its outputs compare only with
them masked. Files whose text differs apart from the numbers
(another header, another line count) are `DIFFERENT`. Exit statuses recorded
in the manifests must match. The exit status is 0 when every file is within
the tolerance, 1 otherwise (a file beyond it, different, or missing on one
side), 2 for a usage error.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

MANIFEST = "manifest.json"
# A model hash as provenance lines and rows write it (masked by --mask-hash).
HASH = re.compile(rb"sha256:[0-9a-f]{64}")
VERSION = re.compile(rb'(# nm |"nm": "|"runtime": ")[0-9]+\.[0-9]+\.[0-9]+')


# ------------------------------------------------------------------ run

def list_tables(text: str) -> dict[str, list[dict[str, str]]]:
    """The tables of `SIM --list`: title -> rows as {column: cell}.

    A table is a line `title (N)` (or `title: none`), a header line of
    column names, then rows; columns are separated by two or more spaces.
    """
    tables: dict[str, list[dict[str, str]]] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        m = re.match(r"^(\w+) \((\d+)\)$", lines[i])
        if m is None:
            m_none = re.match(r"^(\w+): none$", lines[i])
            if m_none:
                tables[m_none.group(1)] = []
            i += 1
            continue
        title, n = m.group(1), int(m.group(2))
        head = re.split(r"\s{2,}", lines[i + 1].strip())
        rows = []
        for line in lines[i + 2:i + 2 + n]:
            cells = re.split(r"\s{2,}", line.strip())
            rows.append(dict(zip(head, cells)))
        tables[title] = rows
        i += 2 + n
    return tables


def simulators(build: Path) -> list[Path]:
    models = build / "models"
    if not models.is_dir():
        sys.exit(f"error: {models} is not a directory (is {build} a build directory?)")
    sims = [p for p in sorted(models.iterdir())
            if p.is_file() and os.access(p, os.X_OK) and p.suffix == ""]
    if not sims:
        sys.exit(f"error: no simulators in {models}")
    return sims


def jobs_for(sim: Path, analyses: bool) -> list[tuple[str, list[str], bool]]:
    """(job name, arguments, writes --out) for one simulator."""
    listing = subprocess.run([str(sim), "--list"], capture_output=True, text=True)
    if listing.returncode != 0:
        raise RuntimeError(f"{sim.name} --list failed ({listing.returncode}): "
                           f"{listing.stderr.strip()}")
    tables = list_tables(listing.stdout)
    if "experiments" not in tables:
        raise RuntimeError(f"{sim.name} --list shows no experiments table")
    jobs: list[tuple[str, list[str], bool]] = []
    for row in tables["experiments"]:
        name = row["name"].removesuffix(" *").strip()
        flag = "--variant" if row.get("kind") == "variant" else "--experiment"
        jobs.append((name, [flag, name], True))
    if not jobs:  # a model without experiments: its default run
        jobs.append(("default", [], True))
    if analyses:
        delays = ["--delays", "pade:4"] if tables.get("delays") else []
        jobs.append(("@start_equilibrium", ["--start", "equilibrium"], True))
        jobs.append(("@equilibrium", ["equilibrium"], False))
        jobs.append(("@linearise", ["linearise"], False))
        jobs.append(("@eig", ["eig"] + delays, False))
        ins, outs = tables.get("inputs", []), tables.get("outputs", [])
        if ins and outs:
            jobs.append(("@bode", ["bode", ins[0]["name"], outs[0]["name"],
                                   "--f", "0.1:100:20"], False))
        else:
            print(f"  {sim.name}: no bode (the model has no input or no output)")
        states = [r["name"] for r in tables.get("signals", []) if r.get("kind") == "state"]
        if states and outs:
            jobs.append(("@stiffness", ["stiffness", "--position", states[0],
                                        "--torque", outs[0]["name"]], False))
        if ins and outs:
            jobs.append(("@stiffness_input", ["stiffness", "--position", ins[0]["name"],
                                              "--torque", outs[0]["name"]], False))
    return jobs


def cmd_run(args: argparse.Namespace) -> int:
    build, out = Path(args.build), Path(args.outdir)
    sims = simulators(build)
    if args.models:
        wanted = set(args.models.split(","))
        unknown = wanted - {s.name for s in sims}
        if unknown:
            sys.exit(f"error: no simulator {', '.join(sorted(unknown))} in {build}/models")
        sims = [s for s in sims if s.name in wanted]
    out.mkdir(parents=True, exist_ok=True)
    manifest: dict[str, dict] = {}
    failed = 0
    t_all = time.monotonic()
    for sim in sims:
        model_dir = out / sim.name
        model_dir.mkdir(exist_ok=True)
        try:
            jobs = jobs_for(sim, not args.no_analyses)
        except RuntimeError as e:
            print(f"error: {e}", file=sys.stderr)
            manifest[sim.name] = {"argv": ["--list"], "rc": None, "error": str(e)}
            failed += 1
            continue
        for name, argv, writes_out in jobs:
            key = f"{sim.name}/{name}"
            stem = model_dir / (name + (".csv" if writes_out else ".txt"))
            cmd = [str(sim)] + argv + (["--out", str(stem)] if writes_out else [])
            t0 = time.monotonic()
            with open(stem.with_suffix(".stderr"), "w") as err:
                try:
                    if writes_out:
                        rc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=err,
                                            timeout=args.timeout).returncode
                    else:
                        with open(stem, "w") as so:
                            rc = subprocess.run(cmd, stdout=so, stderr=err,
                                                timeout=args.timeout).returncode
                except subprocess.TimeoutExpired:
                    rc = "timeout"
            dt = time.monotonic() - t0
            manifest[key] = {"argv": argv, "rc": rc, "seconds": round(dt, 3)}
            print(f"{key:45s} rc={rc} {dt:7.2f} s   {' '.join(argv)}", flush=True)
            failed += rc != 0
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    print(f"{len(manifest)} jobs of {len(sims)} simulators in {time.monotonic() - t_all:.1f} s; "
          f"{failed} with a non-zero exit status (recorded, compared like the rest)")
    return 0


# -------------------------------------------------------------- compare

NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?:nan|inf(?:inity)?)\b",
                    re.IGNORECASE)


def split_numbers(text: str) -> tuple[list[str], list[float]]:
    """The text between numbers, and the numbers."""
    parts = NUMBER.split(text)
    nums = [float(x) for x in NUMBER.findall(text)]
    return parts, nums


def rel_diff(a: float, b: float, tiny: float) -> float:
    if math.isnan(a) or math.isnan(b):
        return 0.0 if math.isnan(a) and math.isnan(b) else math.inf
    if a == b:  # also equal infinities
        return 0.0
    if math.isinf(a) or math.isinf(b):
        return math.inf
    return abs(a - b) / max(abs(a), abs(b), tiny)


def compare_texts(a: str, b: str, tiny: float) -> tuple[float | None, str]:
    """(max relative difference, where) or (None, why the texts differ)."""
    la, lb = a.splitlines(), b.splitlines()
    if len(la) != len(lb):
        return None, f"{len(la)} lines against {len(lb)}"
    worst, where = 0.0, ""
    for n, (x, y) in enumerate(zip(la, lb), 1):
        if x == y:
            continue
        px, nx = split_numbers(x)
        py, ny = split_numbers(y)
        if px != py or len(nx) != len(ny):
            return None, f"line {n} differs apart from its numbers: {x[:80]!r} / {y[:80]!r}"
        for k, (u, v) in enumerate(zip(nx, ny)):
            d = rel_diff(u, v, tiny)
            if d > worst:
                worst, where = d, f"line {n} number {k + 1}: {u!r} / {v!r}"
    return worst, where


def files_under(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*") if p.is_file() and p.name != MANIFEST}


def cmd_compare(args: argparse.Namespace) -> int:
    da, db = Path(args.dir_a), Path(args.dir_b)
    for d in (da, db):
        if not d.is_dir():
            sys.exit(f"error: {d} is not a directory")
    fa, fb = files_under(da), files_under(db)
    counts = {"identical": 0, "within": 0, "BEYOND": 0, "DIFFERENT": 0, "MISSING": 0}
    bad = 0
    for rel in sorted(fa | fb):
        if rel not in fa or rel not in fb:
            print(f"MISSING    {rel}  (only in {db if rel in fb else da})")
            counts["MISSING"] += 1
            continue
        ba, bb = (da / rel).read_bytes(), (db / rel).read_bytes()
        if args.mask_hash:
            ba, bb = (VERSION.sub(rb"\1<version>", HASH.sub(b"sha256:<model hash>", x))
                      for x in (ba, bb))
        if ba == bb:
            counts["identical"] += 1
            if args.verbose:
                print(f"identical  {rel}")
            continue
        worst, where = compare_texts(ba.decode("utf-8", "replace"), bb.decode("utf-8", "replace"),
                                     args.tiny)
        if worst is None:
            print(f"DIFFERENT  {rel}: {where}")
            counts["DIFFERENT"] += 1
        elif worst <= args.rtol:
            print(f"within     {rel}: max rel diff {worst:.3g} <= {args.rtol:g} ({where})")
            counts["within"] += 1
        else:
            print(f"BEYOND     {rel}: max rel diff {worst:.3g} > {args.rtol:g} ({where})")
            counts["BEYOND"] += 1
    ma, mb = da / MANIFEST, db / MANIFEST
    if ma.exists() and mb.exists():
        ja, jb = json.loads(ma.read_text()), json.loads(mb.read_text())
        for key in sorted(set(ja) | set(jb)):
            ra = ja.get(key, {}).get("rc", "absent")
            rb = jb.get(key, {}).get("rc", "absent")
            if ra != rb:
                print(f"EXIT       {key}: exit status {ra} / {rb}")
                bad += 1
    elif ma.exists() != mb.exists():
        print(f"MISSING    {MANIFEST}  (only in {da if ma.exists() else db})")
        bad += 1
    bad += counts["BEYOND"] + counts["DIFFERENT"] + counts["MISSING"]
    total = sum(counts.values())
    print(f"{total} files: " + ", ".join(f"{v} {k.lower()}" for k, v in counts.items())
          + f"; {'OK' if bad == 0 else 'FAIL'} (rtol {args.rtol:g})")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n", 2)[2],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run every simulator of BUILD/models into OUTDIR")
    r.add_argument("build", metavar="BUILD")
    r.add_argument("outdir", metavar="OUTDIR")
    r.add_argument("--models", help="only these simulators (comma-separated names)")
    r.add_argument("--no-analyses", action="store_true",
                   help="only the experiments and variants, no sub-commands")
    r.add_argument("--timeout", type=float, default=None, help="seconds per job (default: none)")
    c = sub.add_parser("compare", help="compare the outputs of two runs")
    c.add_argument("dir_a", metavar="DIR_A")
    c.add_argument("dir_b", metavar="DIR_B")
    c.add_argument("--rtol", type=float, default=1e-12,
                   help="largest relative difference allowed (default 1e-12)")
    c.add_argument("--tiny", type=float, default=1e-300,
                   help="floor of the denominator max(|a|, |b|, tiny) (default 1e-300)")
    c.add_argument("-v", "--verbose", action="store_true", help="list identical files too")
    c.add_argument("--mask-hash", action="store_true",
                   help="compare with every model hash (sha256:...) and provenance row's nm "
                        "version masked: a change of the generated C changes the hash in "
                        "every CSV and JSON")
    args = ap.parse_args(argv)
    return cmd_run(args) if args.cmd == "run" else cmd_compare(args)


if __name__ == "__main__":
    sys.exit(main())
