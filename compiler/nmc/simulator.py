"""The in-process API: run a compiled model many times from Python without
starting a process or formatting text.

    from nmc.simulator import Simulator
    sim = Simulator("models/examples/decay.nm")   # or a library from `nmc build --shared`
    sim.set("k", 3.0)                              # SI, bounds checked
    data = sim.run(t_end=1.0)                      # NumPy structured array: data["t"], data["x"]

It wraps libnmrt's C API (runtime/include/nm/nm.h) with ctypes.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import tempfile
from pathlib import Path


class SimulationError(RuntimeError):
    """A run, a setting or a name that the runtime refused; the message is its reason."""


class Simulator:
    """One model loaded in this process, with its params, experiment and tolerances."""

    def __init__(self, path, experiment: str | None = None):
        path = Path(path)
        self._lib = ctypes.CDLL(str(_shared_library(path)))
        self._bind()
        model = ctypes.c_char.in_dll(self._lib, "NM_MODEL")
        self._sim = self._lib.nm_sim_create(ctypes.addressof(model))
        if not self._sim:
            raise MemoryError("nm_sim_create failed")
        self._rows = self._lib.nm_rows_create()
        if experiment is not None:
            self.select(experiment)

    def _bind(self):
        lib, P, D, I, S = self._lib, ctypes.c_void_p, ctypes.c_double, ctypes.c_int, ctypes.c_char_p
        for name, res, args in [
            ("nm_sim_create", P, [P]), ("nm_sim_destroy", None, [P]), ("nm_sim_error", S, [P]),
            ("nm_sim_select", I, [P, S]), ("nm_sim_set", I, [P, S, D]),
            ("nm_sim_set_text", I, [P, S]), ("nm_sim_param", D, [P, S]),
            ("nm_sim_record", I, [P, S]), ("nm_sim_set_t_end", I, [P, D]),
            ("nm_sim_set_sample", I, [P, D]), ("nm_sim_set_tolerances", I, [P, D, D]),
            ("nm_sim_run_rows", I, [P, P]), ("nm_rows_create", P, []),
            ("nm_rows_destroy", None, [P]), ("nm_rows_count", ctypes.c_long, [P]),
            ("nm_rows_width", I, [P]), ("nm_rows_data", ctypes.POINTER(D), [P]),
            ("nm_rows_name", S, [P, I]),
        ]:
            f = getattr(lib, name)
            f.restype, f.argtypes = res, args

    def _check(self, status: int):
        if status != 0:
            raise SimulationError(self._lib.nm_sim_error(self._sim).decode())

    def select(self, experiment: str | None):
        """Select an experiment or variant (None: the model's inputs as declared)."""
        self._check(self._lib.nm_sim_select(self._sim, experiment.encode() if experiment else None))

    def set(self, name: str, value):
        """Set a param: a number (SI) or text with a unit, "40 ms"."""
        if isinstance(value, str):
            self._check(self._lib.nm_sim_set_text(self._sim, f"{name}={value}".encode()))
        else:
            self._check(self._lib.nm_sim_set(self._sim, name.encode(), float(value)))

    def param(self, name: str) -> float:
        """A param's current value (SI)."""
        v = self._lib.nm_sim_param(self._sim, name.encode())
        if v != v:
            raise SimulationError(f"unknown param '{name}'")
        return v

    def record(self, *names: str):
        """Record these signals instead of the experiment's list."""
        self._check(self._lib.nm_sim_record(self._sim, ",".join(names).encode()))

    def run(self, t_end: float | None = None, sample: float | None = None,
            rtol: float | None = None, atol: float | None = None):
        """Simulate; a NumPy structured array with a field per recorded signal (t first)."""
        import numpy as np
        if t_end is not None:
            self._check(self._lib.nm_sim_set_t_end(self._sim, float(t_end)))
        if sample is not None:
            self._check(self._lib.nm_sim_set_sample(self._sim, float(sample)))
        if rtol is not None or atol is not None:
            self._check(self._lib.nm_sim_set_tolerances(self._sim, float(rtol or 1e-6),
                                                        float(atol or 1e-9)))
        self._check(self._lib.nm_sim_run_rows(self._sim, self._rows))
        n, w = self._lib.nm_rows_count(self._rows), self._lib.nm_rows_width(self._rows)
        names = [self._lib.nm_rows_name(self._rows, k).decode() for k in range(w)]
        flat = np.ctypeslib.as_array(self._lib.nm_rows_data(self._rows), shape=(n * w,)) if n else \
            np.empty(0)
        out = np.empty(n, dtype=[(name, "<f8") for name in names])
        table = flat.reshape(n, w) if n else np.empty((0, w))
        for k, name in enumerate(names):
            out[name] = table[:, k]
        return out

    def __del__(self):
        lib = getattr(self, "_lib", None)
        if lib is not None and getattr(self, "_sim", None):
            lib.nm_rows_destroy(self._rows)
            lib.nm_sim_destroy(self._sim)
            self._sim = None


def _shared_library(path: Path) -> Path:
    """A .so as given, or a .nm compiled into a cached one."""
    if path.suffix != ".nm":
        return path
    from .cli import build_executable, runtime_link_flags
    from .pipeline import compile_to_c
    from .diagnostics import NmErrors, render
    text = path.read_text(encoding="utf-8")
    try:
        ir, c = compile_to_c(text, str(path))
    except NmErrors as e:
        raise SimulationError("\n".join(render(x, {**e.sources, str(path): text}) for x in e.errors)) from None
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "nm"
    key = hashlib.sha256((c + " ".join(runtime_link_flags()) + "shared").encode()).hexdigest()[:16]
    lib = cache / f"{ir.name}-{key}.so"
    if not lib.exists():
        cache.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            c_file = Path(tmp) / f"{ir.name}.c"
            c_file.write_text(c)
            build_executable(c_file, lib, shared=True)
    return lib
