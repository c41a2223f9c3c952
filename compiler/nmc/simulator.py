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
import io
import math
from pathlib import Path


# The runtime's ABI (NM_ABI_VERSION in runtime/include/nm/nm.h) this module
# was written against: the nm_model layout and the nm_sim_* calls bound below.
ABI_VERSION = 13


class _Stats(ctypes.Structure):
    """nm_stats (runtime/include/nm/nm.h), field for field."""

    _fields_ = [(name, ctypes.c_long) for name in (
        "steps", "rhs", "jac", "jac_rhs", "err_fails", "conv_fails", "setups", "restarts")] + \
        [("t_linear", ctypes.c_double), ("t_run", ctypes.c_double), ("sparse", ctypes.c_int),
         ("colours", ctypes.c_int), ("analytic", ctypes.c_int), ("method", ctypes.c_int),
         ("taken_back", ctypes.c_long)]


class _OptResult(ctypes.Structure):
    """nm_opt_result (runtime/include/nm/nm.h), field for field."""

    _fields_ = [("objective", ctypes.c_double), ("evaluations", ctypes.c_long),
                ("failures", ctypes.c_long), ("result", ctypes.c_int)]


class SimulationError(RuntimeError):
    """A run, a setting or a name that the runtime refused; the message is its
    reason. A run that failed part-way keeps what it computed in ``data``
    (the rows up to the failure, as ``run`` returns them), else None."""

    def __init__(self, message: str, data=None):
        super().__init__(message)
        self.data = data


def _c_text(what: str, text: str) -> bytes:
    """text as a C string; a NUL inside would silently cut it short."""
    if not isinstance(text, str):
        raise TypeError(f"{what} must be a str, not {type(text).__name__}")
    if "\0" in text:
        raise SimulationError(f"{what} {text!r} contains a NUL character")
    return text.encode()


class Simulator:
    """One model loaded in this process, with its params, experiment and tolerances."""

    def __init__(self, path, experiment: str | None = None):
        path = Path(path)
        self.library = model_library(path)
        """The model's shared library this simulator runs (a worker of a
        sweep loads the same file)."""
        self._lib = ctypes.CDLL(str(self.library))
        self._bind()
        model = ctypes.c_int.in_dll(self._lib, "NM_MODEL")  # nm_model's first field: abi
        if model.value != ABI_VERSION:
            raise SimulationError(f"'{path}' holds a model generated for nm ABI {model.value}, "
                                  f"this nmc needs {ABI_VERSION}: rebuild it")
        self._sim = self._lib.nm_sim_create(ctypes.addressof(model))
        if not self._sim:
            raise MemoryError("nm_sim_create failed")
        self._rows = self._lib.nm_rows_create()
        self._rtol, self._atol = 1e-6, 1e-9  # the runtime's defaults (nm_sim_create)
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
            ("nm_rows_name", S, [P, I]), ("nm_sim_set_linsol", None, [P, I]),
            ("nm_sim_stats", None, [P, ctypes.POINTER(_Stats)]),
            ("nm_sim_set_jacobian", None, [P, I]), ("nm_sim_set_max_step", I, [P, D]),
            ("nm_sim_set_method", None, [P, I]), ("nm_sim_system_size", I, [P]),
            ("nm_sim_set_delays", I, [P, I, I]),
            ("nm_sim_system_initial", I, [P, ctypes.POINTER(D)]),
            ("nm_sim_system_rhs", I, [P, D, ctypes.POINTER(D), ctypes.POINTER(D)]),
            ("nm_sim_system_jacobian", I, [P, D, ctypes.POINTER(D), ctypes.POINTER(D)]),
            ("nm_sim_system_scales", I, [P, ctypes.POINTER(D)]),
            ("nm_sim_jacobian", I, [P, ctypes.POINTER(D), I, ctypes.POINTER(D)]),
            ("nm_sim_initial", I, [P, ctypes.POINTER(D)]),
            ("nm_sim_param_bounds", I, [P, S, ctypes.POINTER(D), ctypes.POINTER(D)]),
            ("nm_sim_mre", I, [P, I, ctypes.POINTER(D)]), ("nm_sim_load_params", I, [P, S]),
            ("nm_optimise_size", I, [P, S, I, I, ctypes.c_long, ctypes.POINTER(I)]),
            ("nm_optimise_start", I, [P, S, I, I, ctypes.c_long, I, ctypes.POINTER(D),
                                      ctypes.POINTER(_OptResult)]),
            ("nm_optimise_report", I, [P, S, I, I, ctypes.c_long, ctypes.POINTER(D),
                                       ctypes.POINTER(_OptResult), P, P]),
            ("nm_sim_model_version", S, [P]), ("nm_sim_model_hash", S, [P]),
            ("nm_runtime_version", S, []), ("nm_sim_unit", S, [P, S]),
        ]:
            f = getattr(lib, name)
            f.restype, f.argtypes = res, args

    def _check(self, status: int):
        if status != 0:
            raise SimulationError(self._lib.nm_sim_error(self._sim).decode(errors="replace"))

    @property
    def version(self) -> str:
        """The nm version that generated the loaded model ("0.8.0"), as its
        outputs name it; compare nmc.__version__ and runtime_version."""
        return self._lib.nm_sim_model_version(self._sim).decode()

    @property
    def runtime_version(self) -> str:
        """The version of the libnmrt the model library was linked with."""
        return self._lib.nm_runtime_version().decode()

    @property
    def model_hash(self) -> str:
        """The loaded model's hash, "sha256:" and 64 hex digits (nm_model.hash:
        of its generated C, so of everything the model is)."""
        return self._lib.nm_sim_model_hash(self._sim).decode()

    def select(self, experiment: str | None):
        """Select an experiment or variant (None: the model's inputs as declared)."""
        name = None if experiment is None else _c_text("experiment", experiment)
        self._check(self._lib.nm_sim_select(self._sim, name))

    def set(self, name: str, value):
        """Set a param: a number (SI) or text with a unit, "40 ms"."""
        if isinstance(value, str):
            self._check(self._lib.nm_sim_set_text(self._sim, _c_text("setting", f"{name}={value}")))
        else:
            self._check(self._lib.nm_sim_set(self._sim, _c_text("param", name), float(value)))

    def param(self, name: str) -> float:
        """A param's current value (SI); of an array (pool.thr), the value its
        elements share (ask for pool[3].thr when they differ)."""
        v = self._lib.nm_sim_param(self._sim, _c_text("param", name))
        if v != v:
            raise SimulationError(f"unknown param '{name}', or an array whose elements differ "
                                  "(name one, as in pool[3].thr)")
        return v

    def bounds(self, name: str) -> tuple:
        """A param's declared bounds (lo, hi), SI; -inf/inf where it has none."""
        lo, hi = ctypes.c_double(), ctypes.c_double()
        self._check(self._lib.nm_sim_param_bounds(self._sim, _c_text("param", name),
                                                  ctypes.byref(lo), ctypes.byref(hi)))
        return lo.value, hi.value

    def unit(self, name: str) -> str:
        """The SI unit of a signal or param, as the CSV's unit row writes it
        ("N*m/rad", "1" for a dimensionless one)."""
        u = self._lib.nm_sim_unit(self._sim, _c_text("name", name))
        if u is None:
            raise SimulationError(f"unknown signal or param '{name}'")
        return u.decode()

    def mre(self, pade_order: int = 0) -> float:
        """The MRE (1/s): the largest real part of the eigenvalues of the
        model linearised at the selected experiment's equilibrium, its delays
        as Padé filters of pade_order (0: as delays() set them, which for a
        model with delays must be "pade:N"), as an
        optimise block's `minimise mre`."""
        v = ctypes.c_double()
        self._check(self._lib.nm_sim_mre(self._sim, int(pade_order), ctypes.byref(v)))
        return v.value

    def optimise_starts(self, name: str, maxeval: int = 0, starts: int = 0, seed: int = -1) -> int:
        """How many starts optimise block name makes (with the overrides as
        the simulator's `optimise NAME --maxeval --starts --seed`; 0 or -1:
        the block's own)."""
        k = self._lib.nm_optimise_size(self._sim, _c_text("optimisation", name), maxeval, starts,
                                       seed, None)
        if k < 0:
            self._check(1)
        return k

    def optimise_start(self, name: str, k: int, maxeval: int = 0, starts: int = 0,
                       seed: int = -1) -> dict:
        """Run start k (0-based) of optimise block name: {"x": its best point
        (the varied params in the block's order), "objective", "evaluations",
        "failures", "result"}; a distributed search runs these on workers and
        gives them to optimise_report."""
        import numpy as np
        n = ctypes.c_int()
        key = _c_text("optimisation", name)
        if self._lib.nm_optimise_size(self._sim, key, maxeval, starts, seed, ctypes.byref(n)) < 0:
            self._check(1)
        x = np.empty(max(n.value, 1))
        res = _OptResult()
        self._check(self._lib.nm_optimise_start(self._sim, key, maxeval, starts, seed, int(k),
                                                x.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                                                ctypes.byref(res)))
        return {"x": x[:n.value].tolist(), **{f: getattr(res, f) for f, _ in _OptResult._fields_}}

    def optimise_report(self, name: str, results: list, maxeval: int = 0, starts: int = 0,
                        seed: int = -1) -> str:
        """The JSON text the simulator's `optimise NAME` writes, from every
        start's optimise_start result (by start); the simulation is left at
        the best params. Raises SimulationError as that run fails (every
        evaluation failed, a constraint not met), with the JSON in .data."""
        import tempfile
        import numpy as np
        xs = np.ascontiguousarray([r["x"] for r in results], dtype=float).reshape(-1)
        res = (_OptResult * max(len(results), 1))()
        for k, r in enumerate(results):
            res[k] = _OptResult(*(r[f] for f, _ in _OptResult._fields_))
        libc = ctypes.CDLL(None)
        libc.fopen.restype, libc.fopen.argtypes = ctypes.c_void_p, [ctypes.c_char_p, ctypes.c_char_p]
        libc.fclose.argtypes = [ctypes.c_void_p]
        with tempfile.NamedTemporaryFile(suffix=".json") as tmp:
            f = libc.fopen(tmp.name.encode(), b"w")
            if not f:
                raise OSError(f"cannot write {tmp.name}")
            status = self._lib.nm_optimise_report(
                self._sim, _c_text("optimisation", name), maxeval, starts, seed,
                xs.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), res, f, None)
            libc.fclose(f)
            text = Path(tmp.name).read_text()
        if status != 0:
            raise SimulationError(self._lib.nm_sim_error(self._sim).decode(errors="replace"), text)
        return text

    def record(self, *names: str):
        """Record these signals instead of the experiment's list."""
        self._check(self._lib.nm_sim_record(self._sim, _c_text("record", ",".join(names))))

    def linsol(self, kind: str):
        """The solver's linear algebra for the runs that follow: "auto" (the
        default: KLU from 32 states), "dense" or "klu" (sparse, as --linsol)."""
        kinds = ("auto", "dense", "klu")
        if kind not in kinds:
            raise SimulationError(f"linsol: expected auto, dense or klu, got {kind!r}")
        self._lib.nm_sim_set_linsol(self._sim, kinds.index(kind))

    def method(self, kind: str):
        """The time stepper for the runs that follow: "auto" (the default:
        when breakpoints come closer than 10 ms on average the explicit
        method, or ESDIRK if the model is stiff at that spacing, else BDF),
        "bdf" (CVODE), "dirk" (ARKODE ESDIRK) or "erk" (ARKODE explicit
        Runge-Kutta, for non-stiff models), as --method."""
        kinds = ("auto", "bdf", "dirk", "erk")
        if kind not in kinds:
            raise SimulationError(f"method: expected auto, bdf, dirk or erk, got {kind!r}")
        self._lib.nm_sim_set_method(self._sim, kinds.index(kind))

    def max_step(self, h: float = math.inf):
        """The solver's longest step, s, for the runs that follow (as
        --max-step; inf, the default: none)."""
        self._check(self._lib.nm_sim_set_max_step(self._sim, float(h)))

    def jacobian_kind(self, kind: str):
        """How the solver gets the Jacobian for the runs that follow: "auto"
        (the default: the compiler's derivatives where the model has them,
        with exact delays) or "differences" (as --jacobian)."""
        kinds = ("auto", "differences")
        if kind not in kinds:
            raise SimulationError(f"jacobian: expected auto or differences, got {kind!r}")
        self._lib.nm_sim_set_jacobian(self._sim, kinds.index(kind))

    def initial(self):
        """The initial state (n_state values) under the current params."""
        import numpy as np
        x0 = np.empty(self._lib.nm_sim_initial(self._sim, None))
        if self._lib.nm_sim_initial(self._sim, x0.ctypes.data_as(ctypes.POINTER(ctypes.c_double))) < 0:
            self._check(1)
        return x0

    def delays(self, mode: str):
        """Exact delays ("exact", the default) or Padé filters ("pade:N",
        N = 1..8) for what follows, as --delays."""
        if mode == "exact":
            self._check(self._lib.nm_sim_set_delays(self._sim, 0, 0))
            return
        order = mode[5:] if isinstance(mode, str) and mode.startswith("pade:") else ""
        if not order.isdigit():
            raise SimulationError(f"delays: expected exact or pade:N, got {mode!r}")
        self._check(self._lib.nm_sim_set_delays(self._sim, 1, int(order)))

    def _system_size(self) -> int:
        """The size of system(): model and filter states; the runtime's reason if it has none."""
        n = self._lib.nm_sim_system_size(self._sim)
        if n < 0:
            self._check(1)
        return n

    def system(self):
        """The system the solver integrates, for another integrator: (y0,
        f) with y0 its initial state (the model's states, then with Padé
        delays each delay's filter states) and f(t, y) its right-hand side
        as a new array. Exact delays need a run's history: set Padé delays
        first (delays("pade:N"))."""
        import numpy as np
        n = self._system_size()
        D = ctypes.POINTER(ctypes.c_double)
        y0 = np.empty(n)
        self._check(self._lib.nm_sim_system_initial(self._sim, y0.ctypes.data_as(D)))
        lib, sim = self._lib, self._sim

        def f(t, y):
            y = np.ascontiguousarray(y, dtype=float)
            if y.size != n:
                raise SimulationError(f"system: y has {y.size} values, the system {n}")
            dy = np.empty(n)
            self._check(lib.nm_sim_system_rhs(sim, float(t), y.ctypes.data_as(D), dy.ctypes.data_as(D)))
            return dy
        return y0, f

    def system_jacobian(self, t: float, y):
        """The Jacobian (size x size) of system()'s right-hand side at (t, y),
        from the compiler's derivatives (with Padé delays composed with the
        filters, which are linear)."""
        import numpy as np
        n = self._system_size()
        y = np.ascontiguousarray(y, dtype=float)
        if y.size != n:
            raise SimulationError(f"system_jacobian: y has {y.size} values, the system {n}")
        J = np.empty((n, n))
        D = ctypes.POINTER(ctypes.c_double)
        self._check(self._lib.nm_sim_system_jacobian(self._sim, float(t), y.ctypes.data_as(D),
                                                     J.ctypes.data_as(D)))
        return J

    def system_scales(self):
        """Each of system()'s states' typical magnitude (SI), as the solver
        scales its tolerances and its differences."""
        import numpy as np
        n = self._system_size()
        scale = np.empty(n)
        self._check(self._lib.nm_sim_system_scales(self._sim, scale.ctypes.data_as(ctypes.POINTER(ctypes.c_double))))
        return scale

    def jacobian(self, x=None, derived: bool = True):
        """d(x')/dx (n_state x n_state) at t = 0 and state x (default: the
        initial state), each delayed value its history: from the compiler's
        derivatives, or (derived False) by central differences."""
        import numpy as np
        n = self._lib.nm_sim_initial(self._sim, None)
        x = self.initial() if x is None else np.ascontiguousarray(x, dtype=float)
        if x.size != n:
            raise SimulationError(f"jacobian: x has {x.size} values, the model {n} states")
        J = np.empty((n, n))
        D = ctypes.POINTER(ctypes.c_double)
        self._check(self._lib.nm_sim_jacobian(self._sim, x.ctypes.data_as(D), int(derived),
                                              J.ctypes.data_as(D)))
        return J

    def stats(self) -> dict:
        """What the last run's solver did: steps, rhs (right-hand sides),
        jac (Jacobians) and jac_rhs (their right-hand sides), err_fails,
        conv_fails, setups (linear-solver setups), restarts, t_linear and
        t_run (s of wall time), sparse (KLU) and colours (of its Jacobian),
        analytic (derived Jacobian), method (1 BDF, 2 ESDIRK, 3 ERK) and
        taken_back (steps redone because the past they extrapolated was
        off)."""
        s = _Stats()
        self._lib.nm_sim_stats(self._sim, ctypes.byref(s))
        return {name: getattr(s, name) for name, _ in _Stats._fields_}

    def configure(self, t_end: float | None = None, sample: float | None = None,
                  rtol: float | None = None, atol: float | None = None):
        """Set the run's end, sample interval and tolerances (SI) for what
        follows, runs and searches alike; None keeps each as it is."""
        if t_end is not None:
            self._check(self._lib.nm_sim_set_t_end(self._sim, float(t_end)))
        if sample is not None:
            self._check(self._lib.nm_sim_set_sample(self._sim, float(sample)))
        if rtol is not None or atol is not None:
            rtol = self._rtol if rtol is None else float(rtol)
            atol = self._atol if atol is None else float(atol)
            self._check(self._lib.nm_sim_set_tolerances(self._sim, rtol, atol))
            self._rtol, self._atol = rtol, atol

    def load_params(self, path):
        """Set the params of a JSON file's "params" object (an optimise
        result), as --params."""
        self._check(self._lib.nm_sim_load_params(self._sim, _c_text("path", str(path))))

    def run(self, t_end: float | None = None, sample: float | None = None,
            rtol: float | None = None, atol: float | None = None):
        """Simulate; a NumPy structured array with a field per recorded signal (t
        first). A run that fails raises SimulationError with the rows it
        computed before the failure in its ``data``."""
        self.configure(t_end, sample, rtol, atol)
        status = self._lib.nm_sim_run_rows(self._sim, self._rows)
        data = self._table()
        if status != 0:
            raise SimulationError(self._lib.nm_sim_error(self._sim).decode(errors="replace"), data)
        return data

    def _table(self):
        """The rows of the last run as a structured array (t first)."""
        import numpy as np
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


def model_library(path) -> Path:
    """The model library of path, resolved: a .so as given (once it is shown
    to be a model), or a .nm compiled into a cached one."""
    return _shared_library(Path(path)).resolve()


def _shared_library(path: Path) -> Path:
    """A .so as given (once it is shown to be a model), or a .nm compiled
    into a cached one."""
    if path.suffix != ".nm":
        _check_abi(path)
        return path
    from .build import DriverError, cached
    from .diagnostics import NmErrors, render
    from .pipeline import compile_to_c
    from .sources import SourceError, read_text
    try:
        text = read_text(path)
        ir, c = compile_to_c(text, str(path))
        return cached(ir.name, c, shared=True)
    except NmErrors as e:
        raise SimulationError("\n".join(render(x, {**e.sources, str(path): text})
                                        for x in e.errors)) from None
    except (SourceError, DriverError) as e:
        raise SimulationError(str(e)) from None


def _check_abi(path: Path) -> None:
    """Refuse a file that is not a model library of this ABI, by reading it:
    loading a library runs its code, so that must come after the check."""
    from elftools.common.exceptions import ELFError
    from elftools.elf.elffile import ELFFile
    from .sources import SourceError, read_bytes
    try:
        # a regular file, readable, of sane size: read once, parsed from memory
        elf = ELFFile(io.BytesIO(read_bytes(path, limit=1 << 30)))
        tag = elf.get_section_by_name(".nm_abi")
        symbols = elf.get_section_by_name(".dynsym")
        data = tag.data() if tag is not None else b""
        exports = symbols is not None and bool(symbols.get_symbol_by_name("NM_MODEL"))
        kind = elf["e_type"]
    except SourceError as e:
        raise SimulationError(str(e)) from None
    except (ELFError, OSError, ValueError) as e:
        raise SimulationError(f"'{path}' is not a model library (not a readable ELF file: {e}); "
                              "build one with `nmc build --shared`") from None
    want = f"nm model abi {ABI_VERSION}".encode()
    if kind != "ET_DYN" or not exports or not data.startswith(b"nm model abi "):
        raise SimulationError(f"'{path}' is not a model library; build one with "
                              "`nmc build --shared`")
    have = data.split(b"\0")[0]
    if have != want:
        raise SimulationError(f"'{path}' was built by another nm ({have.decode(errors='replace')}, "
                              f"this nmc needs {want.decode()}): rebuild it")
