"""The nmc command: check, compile, build and run .nm models.

Model errors are printed as diagnostics (file:line:col, the line, a caret)
with exit code 1; a Python traceback here is a bug in nmc.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from . import __version__, cli_cluster
from .build import DriverError, build, cached
from .diagnostics import NmErrors, render
from .evaluate import NotConstantError, evaluate
from .lcmtype import lcm_type
from .pipeline import compile_to_c, front_end
from .sources import SourceError, read_text

EXIT_MODEL_ERROR = 1
EXIT_USAGE = 2


def _read(path: str) -> str:
    try:
        return read_text(path)
    except SourceError as e:
        raise DriverError(str(e)) from None


def _report(err: NmErrors, path: str, text: str) -> None:
    for e in err.errors:
        print(render(e, {**err.sources, path: text}), file=sys.stderr)
    n = len(err.errors)
    print(f"{n} error{'s' if n != 1 else ''} in {path}", file=sys.stderr)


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
    arrays = sorted({(q.name[:q.split], q.size) for q in ir.params + ir.signals if q.size})
    print(f"{args.file}: ok: model {ir.name}, {ir.sizes(ir.states)} states, {ir.sizes(ir.params)} "
          f"params, {len(ir.inputs)} inputs, {ir.sizes(ir.lets)} lets, {ir.n_delay} delays, "
          f"{len(ir.experiments)} experiments"
          + "".join(f"; {name}: an array of {n}" for name, n in arrays))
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
    lines = []
    for d in ir.delays:
        t = times.get(d.index)
        t_default = f"{t * 1e3:g} ms by default" if t is not None else "set at run time"
        hist = "the declared history" if d.history is not None else \
            "the delayed quantity's value at t = 0, held"
        each = f" (one per element: {d.size} delays)" if d.size else ""
        lines.append(f"{d.pos}: {d.text}{each}\n"
                     f"    T = {d.time_text} ({t_default}); before t = T: {hist}")
    lines.append(
        "mode exact (the default): each value is read from CVODE's own interpolating\n"
        "    polynomial of the accepted step that covers t - T (order <= 5, as accurate as\n"
        "    the solver), kept for the longest delay's window only; a step longer than\n"
        "    the delay reads t - T inside itself from the step before, extrapolated, and\n"
        "    the solver keeps that within its tolerance; it stops at the discontinuities\n"
        "    the history start and delayed stimuli cause (sums of up to 5 delays,\n"
        "    stimulus corners + T).\n"
        "mode pade:N (--delays pade:N): each delay is an N-state all-pass Padé filter,\n"
        "    started at rest at its history value; for linear analysis.")
    return "\n".join(lines)


def _write(target: Path, text: str) -> None:
    try:
        target.write_text(text)
    except OSError as e:
        raise DriverError(f"cannot write '{target}': {e.strerror}") from None


def cmd_compile(args) -> int:
    ir, c = _compile(args.file)
    out = Path(args.output)
    target = out if out.suffix == ".c" else out / f"{ir.name}.c"
    if target.parent.exists() and not target.parent.is_dir():
        raise DriverError(f"cannot write '{target}': '{target.parent}' is not a directory")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DriverError(f"cannot write '{target}': {e.strerror}") from None
    _write(target, c)
    # the model's LCM type beside it, for lcm-gen (decoders in any language)
    _write(target.with_suffix(".lcm"), lcm_type(ir).source())
    print(target)
    return 0


def cmd_build(args) -> int:
    ir, c = _compile(args.file)
    exe = Path(args.output) if args.output else Path(ir.name + (".so" if args.shared else ""))
    build(c, exe, args.shared)
    stem = exe.name[:-3] if exe.name.endswith(".so") else exe.name
    _write(exe.with_name(stem + ".lcm"), lcm_type(ir).source())
    print(exe)
    return 0


def cmd_run(args) -> int:
    ir, c = _compile(args.file)
    exe = cached(ir.name, c)
    sys.stdout.flush()
    try:
        code = subprocess.run([str(exe)] + args.sim_args).returncode
    except OSError as e:
        raise DriverError(f"cannot run '{exe}': {e.strerror}") from None
    return 128 - code if code < 0 else code  # killed by a signal: as a shell reports it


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
    s.add_argument("-o", "--output", default=".",
                   help="directory for MODEL.c (and its LCM type MODEL.lcm), or a file name ending in .c")
    s.set_defaults(func=cmd_compile)
    s = sub.add_parser("build", help="compile and link the model's simulator")
    s.add_argument("file")
    s.add_argument("-o", "--output",
                   help="executable (default: the model's name); its LCM type goes beside it, NAME.lcm")
    s.add_argument("--shared", action="store_true",
                   help="a shared library for the Python API (nmc.simulator) instead")
    s.set_defaults(func=cmd_build)
    s = sub.add_parser("run", help="build (cached) and run; later arguments go to the simulator")
    s.add_argument("file")
    s.add_argument("sim_args", nargs=argparse.REMAINDER)
    s.set_defaults(func=cmd_run)
    cli_cluster.add_commands(sub)
    args = p.parse_args(argv)
    if args.command in ("sweep", "optimise"):
        return cli_cluster.run(args)
    try:
        return args.func(args)
    except DriverError as e:
        print(f"nmc: error: {e}", file=sys.stderr)
        return EXIT_MODEL_ERROR


if __name__ == "__main__":
    sys.exit(main())
