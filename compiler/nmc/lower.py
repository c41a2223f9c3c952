"""Lower: a checked model -> IR.

Evaluates consts, puts params and lets in dependency order, turns bare
numbers into the unit their declaration names, loads recorded tables,
resolves experiments (variants merged) into settings, bindings and
recordings, then runs the IR's passes: delay registration (delays.py),
tf() realisation (realise.py), the storage layout, and the dependency data
(dependencies.py). IR nodes keep the position of the source they came from.
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from . import ast
from .ast import TableRef, is_bare_number, literal_unit, map_expr, split_element, walk
from .check import CheckedModel
from .delays import register_delays
from .dependencies import slice_lets
from .diagnostics import FileError, NmError, NotConstant
from .elaborate import kind_of, symbol_refs
from .evaluate import NotConstantError, evaluate
from .graph import postorder
from .ir import Experiment, IRModel, Optimisation, Quantity, Table
from .realise import realise_tfs
from .sources import SourceError, read_text
from .transfer import proper
from .units import DIMENSIONLESS, Dim


DEFAULT_DURATION = 1.0  # s, for a model without experiments

def _topological(graph: dict) -> list:
    return postorder(graph, lambda n: graph.get(n, ()))

def declared_scale(decl) -> float:
    """SI value of one unit of a declaration's unit: its ``: UNIT``, or the
    unit of its value when that is a single number with a unit."""
    ann = _declared_unit(decl)
    return ann.scale if ann else 1.0

def _declared_unit(decl):
    """A declaration's ``: UNIT``, or that of the number it was declared with."""
    return getattr(decl, "unit", None) or getattr(decl, "declared", None) or \
        literal_unit(getattr(decl, "value", None))

def unit_text(decl, dim: Dim) -> str:
    """The declared unit when it is already SI (rad, N*m/rad), else the SI unit of dim."""
    ann = getattr(decl, "unit", None)
    if ann is not None and ann.scale == 1.0:
        return ann.text
    v = getattr(decl, "value", None) if ann is None else None
    if isinstance(v, ast.Num) and v.unit is not None and v.unit.scale == 1.0:
        return v.unit.text
    return dim.unit_text()

def lower(checked: CheckedModel, errors: list[NmError]) -> IRModel:
    """Checked model -> IR. Appends diagnostics (bad tables, math errors in
    constants) to errors."""
    flat, dims = checked.flat, checked.dims
    ir = IRModel(flat.name, flat.title, flat.file)
    consts: dict[str, float] = {}
    for name in _topological(checked.graphs["const"]):
        d = flat.symbols[name]
        consts[name] = _const(d.value, consts, errors) * (declared_scale(d) if is_bare_number(d.value) else 1.0)
    tables: dict[tuple, int] = {}
    magnitude = _Magnitudes(flat, consts)
    tf_info: dict[tuple, tuple] = {}  # (owner, position) -> (dimension, magnitude) of a tf()'s input

    def resolve(expr, owner=""):
        """Consts become numbers and tables are loaded; what each tf()'s
        input is, in units and size, is noted for the tf pass."""
        for n in walk(expr):
            if isinstance(n, ast.Call) and n.func == "tf":
                tf_info[(owner, n.pos)] = (dims.expr(n.args[1]), magnitude.of(n.args[1]))

        def node(n):
            if isinstance(n, ast.Ref) and n.name in consts:
                return ast.Num(n.pos, consts[n.name], dims.of_symbol(n.name), str(consts[n.name]))
            if isinstance(n, ast.Call) and n.func == "table":
                return _table(n, flat.file, ir, tables, errors)
            return n
        return map_expr(expr, node)

    def value(decl, expr, owner):
        """A declaration's value; a bare number is in the declared unit."""
        if is_bare_number(expr):
            scale = declared_scale(decl)
            if scale != 1.0:
                return ast.Num(expr.pos, _const(expr, {}, errors) * scale, DIMENSIONLESS, "")
        return resolve(expr, owner)

    def quantity(name, kind, expr_value):
        d = flat.symbols[name]
        dim = dims.of_symbol(name)
        dim = dim if isinstance(dim, Dim) else DIMENSIONLESS
        size, split = flat.shapes.get(name, (0, 0))
        unit, ann = unit_text(d, dim), _declared_unit(d)
        shown = (ann.text, ann.scale) if ann is not None and ann.dim == dim else (unit, 1.0)
        return Quantity(name, d.pos, kind, dim, unit, expr_value, doc=getattr(d, "doc", ""),
                        size=size, split=split, decl_unit=shown[0], decl_scale=shown[1])

    for name in _topological(checked.graphs["param"]):
        d = flat.symbols[name]
        q = quantity(name, "param", value(d, d.value, name))
        if d.bounds:
            scale = declared_scale(d)
            lo, hi = (_const(b, consts, errors) * (scale if is_bare_number(b) else 1.0) for b in d.bounds)
            for b, v in zip(d.bounds, (lo, hi)):
                _finite(v, b.pos, errors)
            if lo > hi:
                errors.append(NotConstant(d.bounds[0].pos, f"the bounds of '{name}' are reversed"))
            q.lo, q.hi = lo, hi
            if lo <= hi:
                check_bounds(q, d, d.value, consts, errors)  # a computed default: at run time
        ir.params.append(q)
    for name, d in flat.symbols.items():
        k = kind_of(d)
        if k == "state":
            q = quantity(name, "state", value(d, d.initial, name))
            q.deriv = resolve(flat.derivatives[name].value, name)
            q.scale = magnitude.of_symbol(name)
            q.sampled = flat.sampled.get(name)
            ir.states.append(q)
        elif k == "input":
            default = value(d, d.default, name) if d.default is not None else \
                ast.Num(d.pos, 0.0, DIMENSIONLESS, "0")
            ir.inputs.append(quantity(name, "input", default))
    for name in _topological(checked.graphs["let"]):
        d = flat.symbols[name]
        q = quantity(name, "let", value(d, d.value, name))
        q.output = name in flat.output_lets
        q.internal = name in flat.internal
        ir.lets.append(q)
    for o in flat.outputs:
        if o.name not in ir.declared_outputs:
            ir.declared_outputs.append(o.name)
    params = {q.name: q for q in ir.params}
    for e in flat.experiments:
        ir.experiments.append(_experiment(e, flat, consts, lambda d, x: value(d, x, ""), errors))
        for s in e.body:
            target = split_element(s.target)[0] if s.target else None
            if s.kind == "set" and target in params:
                check_bounds(params[target], flat.symbols[target], s.value, consts, errors)
    # The passes over the IR, in this order: a tf() inside a delay's x is
    # realised where that delay stands.
    register_delays(ir, {**flat.sources, flat.file: flat.text}, magnitude.of, flat.shapes, errors)
    realise_tfs(ir, tf_info, flat.shapes, errors)
    _layout(ir)
    slice_lets(ir, errors)
    _check_finite(ir, errors)
    for opt in flat.optimisations:
        ir.optimisations.append(_optimisation(opt, flat, params, consts, errors))
    return ir


def check_bounds(q: Quantity, decl, expr, consts: dict, errors: list) -> None:
    """A param's constant value (its default, or an experiment's set) lies
    within its declared bounds; the message is the simulator's for --set."""
    try:
        v = evaluate(expr, consts)
    except (NotConstantError, ArithmeticError, ValueError):
        return  # depends on params, or reported already
    scale = declared_scale(decl)
    v *= scale if is_bare_number(expr) else 1.0
    if q.lo <= v <= q.hi:
        return
    ann = _declared_unit(decl)
    unit = f" {ann.text}" if ann else ""
    errors.append(NotConstant(expr.pos, f"value {v / scale:g}{unit} of '{q.name}' is outside its "
                              f"bounds [{q.lo / scale:g}, {q.hi / scale:g}]{unit}"))

def _optimisation(opt, flat, params, consts, errors) -> "Optimisation":
    from .check import vary_params
    vary = []
    for name, _, bounds in vary_params(flat, opt):
        q = params[name]
        if bounds is not None:
            scale = declared_scale(flat.symbols[name])
            lo, hi = (_const(b, consts, errors) * (scale if is_bare_number(b) else 1.0) for b in bounds)
        else:
            lo, hi = q.lo, q.hi
        if not lo < hi:
            errors.append(NotConstant(opt.pos, f"the bounds of '{name}' are empty: [{lo:g}, {hi:g}]"))
        elif lo < q.lo or hi > q.hi:
            # a value there could not be set, nor its result read back with --params
            scale = declared_scale(flat.symbols[name])
            errors.append(NotConstant(bounds[0].pos, f"the bounds [{lo / scale:g}, {hi / scale:g}] "
                                      f"of '{name}' reach outside its declared bounds "
                                      f"[{q.lo / scale:g}, {q.hi / scale:g}]; widen the declaration "
                                      f"and narrow it here"))
        vary.append((name, lo, hi))
    kind = opt.objective[0]
    experiment, signal, data = None, None, ([], [])
    if kind in ("integral", "max", "final"):
        experiment, signal = opt.objective[2], f"optimise.{opt.name}"
    elif kind == "fit":
        signal, experiment = opt.objective[1], opt.objective[5]
        data = _fit_data(opt, flat.file, errors)
    get = lambda key, default: opt.settings[key][0] if key in opt.settings else default  # noqa: E731
    maxtime = get("maxtime", None)
    constraint = None  # (signal or None for the MRE, sign, bound): sign * (value - bound) <= 0
    if opt.constraint is not None:
        op, value, _, lhs = opt.constraint
        scale = declared_scale(flat.symbols[lhs.name]) if lhs is not None and is_bare_number(value) else 1.0
        constraint = (lhs.name if lhs is not None else None, -1.0 if op in (">", ">=") else 1.0,
                      _const(value, consts, errors) * scale)
    return Optimisation(opt.name, vary, kind, experiment, signal, data, int(get("delays", 5)),
                        get("algorithm", "global"), int(get("maxeval", 2000)),
                        _const(maxtime, consts, errors) if maxtime is not None else 0.0,
                        int(get("seed", 1)), int(get("starts", 1)), constraint)

def _fit_data(opt, model_file, errors):
    """The t column and the fitted signal's column of a fit's CSV file."""
    _, signal, _, file, file_pos, _, _ = opt.objective
    cols = read_columns(Path(model_file).parent / file, f"data '{file}'",
                        [("t", file_pos), (signal, file_pos)], errors)
    return (cols[0], cols[1]) if cols else ([], [])

def read_columns(path, what: str, wanted: list, errors: list) -> list | None:
    """The named columns of a CSV file (a header line, then numbers; lines
    starting with # skipped), as lists of finite floats; wanted is
    [(column, position to report at)]. None after a diagnostic that names
    the file, and the line and column of a bad cell."""
    try:
        text = read_text(path)
    except SourceError as ex:
        errors.append(FileError(wanted[0][1], f"{what}: {ex}"))
        return None
    reader = csv.reader(io.StringIO(text, newline=""))
    rows = [(reader.line_num, r) for r in reader if r and not r[0].lstrip().startswith("#")]
    header = [h.strip() for h in rows[0][1]] if rows else []
    for name, pos in wanted:
        if name not in header:
            errors.append(FileError(pos, f"{what} has no column '{name}' "
                                    f"(columns: {', '.join(header)})"))
            return None
    out = []
    for name, pos in wanted:
        i, values = header.index(name), []
        for line, r in rows[1:]:
            cell = r[i].strip() if i < len(r) else ""
            try:
                v = float(cell)
            except ValueError:
                v = None
            if v is None or not math.isfinite(v):
                bad = f"'{cell}' is not a finite number" if cell else "the cell is empty"
                errors.append(FileError(pos, f"{what}, line {line}, column '{name}': {bad}"))
                return None
            values.append(v)
        out.append(values)
    return out

class _Magnitudes:
    """Typical magnitudes (SI) of quantities, from their declared units and
    values: 6.5 nA is 6.5e-9. They scale each state's absolute tolerance, so
    that atol means the same in nA as in N."""

    def __init__(self, flat, consts):
        self.flat, self.consts, self.memo = flat, consts, {}

    def of_symbol(self, name: str) -> float:
        """The typical magnitude of a declared name."""
        if name in self.memo:
            return self.memo[name]
        # what it uses first, so that a chain of lets is not a deep recursion
        pending = postorder([name], lambda n: [m for m in symbol_refs(self.flat, n)
                                               if m not in self.memo])
        for n in pending:
            self.memo[n] = 1.0  # cycles (reported elsewhere) stop here
        for n in pending:
            self._of_symbol(n)
        return self.memo[name]

    def _of_symbol(self, name: str) -> float:
        d = self.flat.symbols.get(name)
        if d is None:
            return 1.0
        ann = getattr(d, "unit", None)
        value = getattr(d, "initial", None) or getattr(d, "value", None) or getattr(d, "default", None)
        m = self.of(value) if value is not None else 1.0
        if ann is not None and ann.dim != DIMENSIONLESS:
            # the declared unit, or the value when it is smaller (45 mm in m)
            m = min(m, ann.scale) if value is not None and self.of(value) != ann.scale else ann.scale
        self.memo[name] = m if m > 0 and math.isfinite(m) else 1.0
        return self.memo[name]

    def of(self, e) -> float:
        """The typical magnitude of an expression."""
        return ast.descend(self._step, e)

    def _step(self, e):
        if isinstance(e, ast.Num):
            if e.value != 0:
                return abs(e.value)
            return e.unit.scale if e.unit is not None else 1.0
        if isinstance(e, ast.Ref):
            return abs(self.consts[e.name]) or 1.0 if e.name in self.consts else self.of_symbol(e.name)
        if isinstance(e, ast.Neg):
            return (yield e.operand)
        if isinstance(e, ast.BinOp):
            a = yield e.left
            b = yield e.right
            return {"+": max(a, b), "-": max(a, b), "*": a * b, "/": a / b if b else a}.get(e.op, a)
        if isinstance(e, ast.If):
            return max((yield e.then), (yield e.other))
        if isinstance(e, ast.Call) and e.func == "tf" and len(e.args) == 2:
            try:  # the DC gain N(0)/D(0) times the input's magnitude
                num, den = proper(e)
                return self.of(num[0]) / (self.of(den[0]) or 1.0) * (yield e.args[1])
            except NmError:
                return (yield e.args[1])
        if isinstance(e, ast.Call) and e.args:
            amp = {"step": 1, "pulse": 2, "ramp": 3, "sine": 1}.get(e.func, 0)
            if e.func in ("exp", "log", "sin", "cos", "tan", "tanh", "sign", "atan2", "table"):
                return 1.0
            return (yield e.args[min(amp, len(e.args) - 1)])
        return 1.0

def _layout(ir: IRModel) -> None:
    """Each quantity's place: its index in p, x, u or v, and in the signals.

    An instance's values lie together, as they would were the array written
    out instance by instance: consecutive quantities of one array are a
    block, element 0's values first, then element 1's. So the states are in
    the order of the written-out model, and the solver takes the same steps."""
    base = 0
    # the internal lets after the others: the signals are v's first values
    lets = [q for q in ir.lets if not q.internal] + [q for q in ir.lets if q.internal]
    for group in (ir.params, ir.states, ir.inputs, lets):
        at, i = 0, 0
        while i < len(group):
            q = group[i]
            if not q.size:
                q.offset, q.stride, at, i = at, 0, at + 1, i + 1
                continue
            run = [q]
            while i + len(run) < len(group) and _family(group[i + len(run)]) == _family(q):
                run.append(group[i + len(run)])
            for j, r in enumerate(run):
                r.offset, r.stride = at + j, len(run)
            at, i = at + q.size * len(run), i + len(run)
        if group is not ir.params:
            for q in group:
                q.signal = -1 if q.internal else base + q.offset
            base += at

def _family(q: Quantity) -> tuple:
    """The array a quantity belongs to: its instance's name and size."""
    return (q.name[:q.split], q.size) if q.size else None

def _const(expr, env, errors) -> float:
    try:
        return evaluate(expr, env)
    except NotConstantError as e:
        errors.append(NotConstant(e.node.pos, "this must be a constant"))
    except (ArithmeticError, ValueError) as e:
        errors.append(NotConstant(expr.pos, f"cannot evaluate this constant: {e}"))
    return 0.0

def _experiment(e, flat, consts, value, errors) -> Experiment:
    duration = sample = None
    sets, binds, record, where = {}, {}, [], {}
    for s in e.body:
        if s.kind in ("duration", "sample"):
            v = _finite(_const(s.value, consts, errors), s.value.pos, errors)
            duration, sample = (v, sample) if s.kind == "duration" else (duration, v)
            where[s.kind] = s.value.pos  # a variant's statement wins
        elif s.kind == "set":
            target, element = split_element(s.target)
            d = flat.symbols[target]
            v = s.value
            sets[s.target] = (target, element, _finite(_const(v, consts, errors) * (
                declared_scale(d) if is_bare_number(v) else 1.0), v.pos, errors))
        elif s.kind == "bind":
            binds[s.target] = value(flat.symbols[s.target], s.value)
        elif s.kind == "record":
            record = [n for n, _ in s.names]  # a later record list replaces an earlier one
    for stmt_kind, v in (("duration", duration), ("sample", sample)):
        if v is not None and not v > 0:
            errors.append(NotConstant(where[stmt_kind], f"the {stmt_kind} must be positive"))
    duration = duration if duration and duration > 0 else DEFAULT_DURATION
    sample = sample if sample and sample > 0 else duration / 1000.0
    return Experiment(e.name, e.base, duration, sample, list(sets.values()), binds, record)

def _finite(v: float, pos, errors) -> float:
    """v, or 0 after a diagnostic when it is not finite (a number that
    overflows only once scaled to SI: 1e308 with a unit of km)."""
    if math.isfinite(v):
        return v
    errors.append(NotConstant(pos, f"this number is {v} in SI units; a number must be finite"))
    return 0.0

def _check_finite(ir: IRModel, errors: list) -> None:
    """Every number in the expressions the C embeds is finite: bare numbers
    scaled to their declared unit, tf() coefficients folded; one
    diagnostic per position."""
    exprs = [q.value for q in ir.params + ir.states + ir.inputs + ir.lets] + \
        [q.deriv for q in ir.states] + [x for e in ir.experiments for x in e.binds.values()] + \
        [x for d in ir.delays for x in (d.source, d.time, d.history)]
    seen = {e.pos for e in errors}
    for expr in exprs:
        for n in walk(expr) if expr is not None else ():
            if isinstance(n, ast.Num) and not math.isfinite(n.value) and n.pos not in seen:
                seen.add(n.pos)
                _finite(n.value, n.pos, errors)

def _table(call, model_file, ir, cache, errors):
    path_node, col_node = call.args
    path = Path(model_file).parent / path_node.value
    key = (str(path), col_node.value)
    if key not in cache:
        what = f"table '{path_node.value}'"
        cols = read_columns(path, what, [("t", path_node.pos), (col_node.value, col_node.pos)],
                            errors)
        if cols is None:
            return TableRef(call.pos, -1)
        ts, vs = cols
        if not ts or any(b <= a for a, b in zip(ts, ts[1:])):
            errors.append(FileError(path_node.pos, f"{what}: its t column "
                                    "must be non-empty and strictly increasing"))
            return TableRef(call.pos, -1)
        cache[key] = len(ir.tables)
        ir.tables.append(Table(str(path), col_node.value, ts, vs))
    return TableRef(call.pos, cache[key])
