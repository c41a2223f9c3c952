"""The nmc command: check, compile, build and run .nm models.

Model errors are printed as diagnostics (file:line:col, the line, a caret)
with exit code 1; a Python traceback here is a bug in nmc.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

from . import __version__
from .diagnostics import NmErrors, render
from .evaluate import NotConstantError, evaluate
from .pipeline import compile_to_c, front_end

EXIT_MODEL_ERROR = 1
EXIT_USAGE = 2


class DriverError(Exception):
    """A problem outside the model: a missing file, no runtime, a failed link."""


def _read(path: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as e:
        raise DriverError(f"cannot read '{path}': {e.strerror}") from None
    except UnicodeDecodeError:
        raise DriverError(f"'{path}' is not UTF-8 text") from None


def _report(err: NmErrors, path: str, text: str) -> None:
    for e in err.errors:
        print(render(e, {**err.sources, path: text}), file=sys.stderr)
    n = len(err.errors)
    print(f"{n} error{'s' if n != 1 else ''} in {path}", file=sys.stderr)


def runtime_link_flags() -> list[str]:
    """Compiler and linker flags for libnmrt: from $NM_BUILD_DIR, the source
    tree's build/ directory, or an installed prefix (nmrt-link.txt is
    written by CMake at configure time)."""
    candidates = []
    if os.environ.get("NM_BUILD_DIR"):
        candidates.append(Path(os.environ["NM_BUILD_DIR"]))
    repo = Path(__file__).resolve().parents[2]
    candidates.append(repo / "build")
    candidates += [Path(sys.prefix) / "share" / "nm", Path("/usr/local/share/nm")]
    for c in candidates:
        f = c / "nmrt-link.txt"
        if f.is_file():
            return shlex.split(f.read_text())
    raise DriverError("libnmrt not found: build the project first (cmake -S . -B build && "
                      "cmake --build build), or set NM_BUILD_DIR to its build directory")


def build_executable(c_file: Path, exe: Path, shared: bool = False) -> None:
    """Compile and link one generated model against libnmrt: a simulator,
    or (shared) a library for the in-process API (nmc.simulator), which
    carries all of libnmrt."""
    cc = os.environ.get("CC", "cc")
    flags = runtime_link_flags()
    if shared:
        flags = [f for a in flags for f in (
            ["-Wl,--whole-archive", a, "-Wl,--no-whole-archive"] if a.endswith("libnmrt.a") else [a])]
        flags = ["-shared", "-fPIC"] + flags
    cmd = [cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-o", str(exe), str(c_file)] + flags
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise DriverError("internal error: the generated C did not compile (please report this "
                          "with the model):\n" + proc.stderr.strip())


def _compile(path: str):
    text = _read(path)
    try:
        return compile_to_c(text, path)
    except NmErrors as e:
        _report(e, path, text)
        raise SystemExit(EXIT_MODEL_ERROR) from None


def cmd_check(args) -> int:
    text = _read(args.file)
    try:
        ir = front_end(text, args.file)
    except NmErrors as e:
        _report(e, args.file, text)
        return EXIT_MODEL_ERROR
    print(f"{args.file}: ok: model {ir.name}, {len(ir.states)} states, {len(ir.params)} params, "
          f"{len(ir.inputs)} inputs, {len(ir.lets)} lets, {len(ir.delays)} delays, "
          f"{len(ir.experiments)} experiments")
    if args.delays:
        print(delay_audit(ir))
    return 0


def delay_audit(ir) -> str:
    """How each delay of the model is treated, for `nmc check --delays`."""
    if not ir.delays:
        return "no delays"
    env = {}
    for q in ir.params:  # defaults, in dependency order
        try:
            env[q.name] = evaluate(q.value, env)
        except (NotConstantError, ArithmeticError, ValueError):
            pass
    times = {}
    for d in ir.delays:
        try:
            times[d.index] = evaluate(d.time, env)
        except (NotConstantError, ArithmeticError, ValueError):
            pass
    shortest = min((v for v in times.values() if v > 0), default=None)
    lines = []
    for d in ir.delays:
        t = times.get(d.index)
        t_default = f"{t * 1e3:g} ms by default" if t is not None else "set at run time"
        hist = "the declared history" if d.history is not None else \
            "the delayed quantity's value at t = 0, held"
        cap = f"; caps the solver's step at {t * 1e3:g} ms" if t is not None and t == shortest else ""
        lines.append(f"{d.pos}: {d.text}\n"
                     f"    T = {d.time_text} ({t_default}); before t = T: {hist}{cap}")
    lines.append(
        "mode exact (the default): each value is read from CVODE's own interpolating\n"
        "    polynomial of the accepted step that covers t - T (order <= 5, as accurate as\n"
        "    the solver), kept for the longest delay's window only; the solver's step is\n"
        "    capped at the shortest delay, and it stops at the discontinuities the\n"
        "    history start and delayed stimuli cause (sums of up to 5 delays, stimulus\n"
        "    corners + T).\n"
        "mode pade:N (--delays pade:N): each delay is an N-state all-pass Padé filter,\n"
        "    started at rest at its history value; no step cap; for linear analysis.")
    return "\n".join(lines)


def cmd_compile(args) -> int:
    ir, c = _compile(args.file)
    out = Path(args.output)
    target = out if out.suffix == ".c" else out / f"{ir.name}.c"
    if target.parent.exists() and not target.parent.is_dir():
        raise DriverError(f"cannot write '{target}': '{target.parent}' is not a directory")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(c)
    except OSError as e:
        raise DriverError(f"cannot write '{target}': {e.strerror}") from None
    print(target)
    return 0


def cmd_build(args) -> int:
    ir, c = _compile(args.file)
    exe = Path(args.output) if args.output else Path(ir.name + (".so" if args.shared else ""))
    with tempfile.TemporaryDirectory() as tmp:
        c_file = Path(tmp) / f"{ir.name}.c"
        c_file.write_text(c)
        build_executable(c_file, exe, args.shared)
    print(exe)
    return 0


def cmd_run(args) -> int:
    ir, c = _compile(args.file)
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "nm"
    key = hashlib.sha256((c + " ".join(runtime_link_flags())).encode()).hexdigest()[:16]
    exe = cache / f"{ir.name}-{key}"
    if not exe.exists():
        cache.mkdir(parents=True, exist_ok=True)
        c_file = cache / f"{ir.name}-{key}.c"
        c_file.write_text(c)
        build_executable(c_file, exe)
    sys.stdout.flush()
    return subprocess.run([str(exe)] + args.sim_args).returncode


def main(argv=None) -> int:
    """Entry point of the ``nmc`` command."""
    p = argparse.ArgumentParser(prog="nmc", description="nm model compiler")
    p.add_argument("--version", action="version", version=f"nmc {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("check", help="check a model and report every error")
    s.add_argument("file")
    s.add_argument("--delays", action="store_true", help="list every delay and how it is treated")
    s.set_defaults(func=cmd_check)
    s = sub.add_parser("compile", help="write the model's C source")
    s.add_argument("file")
    s.add_argument("-o", "--output", default=".", help="directory for MODEL.c, or a file name ending in .c")
    s.set_defaults(func=cmd_compile)
    s = sub.add_parser("build", help="compile and link the model's simulator")
    s.add_argument("file")
    s.add_argument("-o", "--output", help="executable (default: the model's name)")
    s.add_argument("--shared", action="store_true",
                   help="a shared library for the Python API (nmc.simulator) instead")
    s.set_defaults(func=cmd_build)
    s = sub.add_parser("run", help="build (cached) and run; later arguments go to the simulator")
    s.add_argument("file")
    s.add_argument("sim_args", nargs=argparse.REMAINDER)
    s.set_defaults(func=cmd_run)
    args = p.parse_args(argv)
    try:
        return args.func(args)
    except DriverError as e:
        print(f"nmc: error: {e}", file=sys.stderr)
        return EXIT_MODEL_ERROR


if __name__ == "__main__":
    sys.exit(main())
