"""What the benchmarks share: a description of what they ran on (the
machine, the compiler, Python, the nm commit), a simulator run with its
--stats and its error against a reference, and the writing of their
sections into docs/benchmarks.md."""
from __future__ import annotations

import argparse
import datetime
import os
import platform
import re
import subprocess
from pathlib import Path

import numpy as np

STATS = re.compile(r"stats: (\d+) steps, (\d+) right-hand sides \+ (\d+) for (\d+) Jacobians \(([a-z ]+)\), "
                   r"(\d+) error-test failures, (\d+) convergence failures, (\d+) linear-solver setups, "
                   r"(\d+) restarts; (.*): \S+ s of the run's (\S+) s \(([A-Z ]+); (\d+) steps taken back")


def options(doc: str, section: str, extra=()):
    """The command line of a benchmark that runs the built simulators:
    --repeats, --docs and extra [(flag, type, default)]; returns them and
    the build directory ($NM_BUILD_DIR, else build/ of the repository)."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    for flag, kind, default in extra:
        ap.add_argument(flag, type=kind, default=default)
    ap.add_argument("--docs", type=Path, help=f"rewrite this file's {section} section")
    a = ap.parse_args()
    return a, Path(os.environ.get("NM_BUILD_DIR", Path(__file__).resolve().parents[2] / "build"))


def run(exe: Path, args: list, out: Path) -> dict:
    """One run of a simulator: its counters and wall time from --stats
    (the solver's, without process start-up), and its samples."""
    p = subprocess.run([str(exe), *args, "--stats", "--out", str(out)], capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{exe.name} {' '.join(args)}: {p.stderr.strip()}")
    m = STATS.search(p.stderr)
    return dict(steps=int(m[1]), rhs=int(m[2]), jac_rhs=int(m[3]), jac=int(m[4]), how=m[5],
                err_fails=int(m[6]), conv_fails=int(m[7]), restarts=int(m[9]), linsol=m[10],
                t=float(m[11]), method=m[12], taken_back=int(m[13]), data=np.load(out))


def error(data, ref) -> float:
    """The largest difference over the recorded signals, relative to each
    one's peak in ref."""
    return max(np.abs(data[n] - ref[n]).max() / max(np.abs(ref[n]).max(), 1e-300)
               for n in ref.dtype.names[1:])


def output(*cmd: str, cwd=None) -> str:
    """A command's standard output, stripped; "?" when it cannot run."""
    try:
        return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd).stdout.strip()
    except OSError:
        return "?"


def describe(src: Path) -> dict:
    """nproc, cpu, os, python, cc, nm (the commit of the tree at src, with a
    note when its compiler, runtime or language has uncommitted changes), date."""
    cpu = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    commit = output("git", "-C", str(src), "rev-parse", "--short", "HEAD") or "unknown commit"
    if output("git", "-C", str(src), "status", "--porcelain", "--untracked-files=no", "--",
              "compiler", "runtime", "dsl"):
        commit += " + uncommitted changes to compiler/, runtime/ or dsl/"
    return dict(nproc=os.cpu_count(), cpu=cpu, os=platform.platform(),
                python=platform.python_version(),
                cc=(output("cc", "--version").splitlines() or ["?"])[0], nm=commit,
                date=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))


def preamble(m: dict, script: str, how: str, versions: str = "") -> list:
    """The lines a generated section starts with: when and how it was
    measured, and on what (m from describe; versions: peers' versions)."""
    return [f"Measured {m['date']} by `{script}` ({how}).", "",
            f"**Machine.** {m['nproc']} CPUs, {m['cpu']}; {m['os']}; {m['cc']}. **nm** {m['nm']}"
            f"{'; ' + versions if versions else ''}.", ""]


def write_section(path: Path, begin: str, end: str, text: str, heading: str) -> None:
    """Replace the part of path between the markers begin and end (text
    holds them) by text, or append it under heading when path has none."""
    doc = path.read_text() if path.exists() else "# Benchmarks\n"
    if begin in doc and end in doc:
        pre, rest = doc.split(begin, 1)
        doc = pre + text + rest.split(end, 1)[1]
    else:
        doc = doc.rstrip("\n") + f"\n\n## {heading}\n\n" + text + "\n"
    path.write_text(doc)
