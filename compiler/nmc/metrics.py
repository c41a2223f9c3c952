"""What a sweep measures of each run: metrics written like an optimise
block's objectives, `max(abs(theta))`, `integral((ankle.angle - 0.1 rad)^2)`,
`final(x)`, `min(...)`, `mean(...)` or `mre`, parsed with the model
language's grammar and evaluated over a run's recorded samples (SI)."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from . import ast
from .diagnostics import NmSyntaxError, render
from .parse import parse_expression
from .units import DIMENSIONLESS, TIME, Dim, parse_unit

# How a functional reduces a signal's samples y at times t.
AGGREGATES = ("max", "min", "integral", "final", "mean")


class MetricError(ValueError):
    """A metric that cannot be read or evaluated; the message is one
    diagnostic, with the metric's text and a caret where it has a place."""


@dataclass(frozen=True)
class Metric:
    text: str                 # as written: the CSV column's name
    kind: str                 # an AGGREGATES name, or "mre"
    expr: ast.Expr | None     # the expression reduced (None for mre)
    names: tuple              # the names it reads, in order of first use


def parse_metric(text: str) -> Metric:
    """The metric written in text; MetricError when it is not one."""
    label = "--metric"
    try:
        e = parse_expression(text, label)
    except NmSyntaxError as err:
        raise MetricError(render(err, {label: text})) from None

    def fail(node, message):
        raise MetricError(render(NmSyntaxError(node.pos, message), {label: text}))

    if isinstance(e, ast.Ref) and e.name == "mre":
        return Metric(text, "mre", None, ())
    if not (isinstance(e, ast.Call) and e.func in AGGREGATES and len(e.args) == 1 and not e.kwargs):
        fail(e, "a metric is mre or one of " + ", ".join(f"{f}(...)" for f in AGGREGATES)
             + " of an expression of the recorded signals")
    names = []
    for node in _walk(e.args[0]):
        if isinstance(node, ast.Ref):
            if node.name not in names and node.name != "pi":
                names.append(node.name)
        elif isinstance(node, ast.Call):
            if node.func not in _numpy_funcs() or node.kwargs:
                fail(node, f"{node.func}() cannot be used in a metric; it may use "
                     + ", ".join(sorted(_numpy_funcs())))
            if node.func in ("min", "max") and len(node.args) != 2:
                fail(node, f"{node.func}() of one argument inside a metric: write the metric "
                     f"itself as {node.func}(...), or compare two values, {node.func}(a, b)")
        elif not isinstance(node, (ast.Num, ast.BinOp, ast.Neg, ast.Compare, ast.Logic, ast.If)):
            fail(node, "a metric may use numbers, signals, arithmetic, comparisons and "
                 "if-then-else only")
    return Metric(text, e.func, e.args[0], tuple(names))


def si_dim(unit: str) -> Dim:
    """The dimension of an SI unit as the runtime writes it ("1": none)."""
    return DIMENSIONLESS if unit == "1" else parse_unit(unit)[1]


def metric_unit(metric: Metric, dims: dict) -> str:
    """The SI unit of the metric's values, from the dimensions (name ->
    Dim) of the names it reads; a MetricError where it adds or compares
    quantities of different units, as a model may not."""
    if metric.kind == "mre":
        return "1/s"
    d = _dim(metric.expr, dims, metric.text)
    return (d * TIME if metric.kind == "integral" else d).unit_text()


def _dim(expr, dims: dict, text: str) -> Dim:
    """The dimension of expr's values (see metric_unit)."""
    if isinstance(expr, ast.Num):
        return expr.dim
    if isinstance(expr, ast.Ref):
        return DIMENSIONLESS if expr.name == "pi" else dims[expr.name]
    if isinstance(expr, ast.If):
        return _dim(expr.then, dims, text)
    kids = [_dim(c, dims, text) for c in ast.children(expr)]
    if isinstance(expr, ast.Neg):
        return kids[0]
    if isinstance(expr, ast.BinOp) and expr.op == "^" or isinstance(expr, ast.Call) and expr.func == "pow":
        exponent = expr.right if isinstance(expr, ast.BinOp) else expr.args[1]
        if kids[0].dimensionless:
            return DIMENSIONLESS
        if isinstance(exponent, ast.Num) and exponent.unit is None:
            return kids[0] ** exponent.value
        raise MetricError(f"--metric {text}: a power of a quantity with a unit needs a number as "
                          "its exponent")
    if isinstance(expr, ast.BinOp) and expr.op in "*/":
        return kids[0] * kids[1] if expr.op == "*" else kids[0] / kids[1]
    if isinstance(expr, (ast.BinOp, ast.Compare)) or \
            isinstance(expr, ast.Call) and expr.func in ("min", "max", "clamp", "atan2"):
        for other in kids[1:]:
            if other != kids[0]:
                raise MetricError(f"--metric {text}: {kids[0].unit_text()} and "
                                  f"{other.unit_text()} cannot be {'compared' if isinstance(expr, ast.Compare) else 'combined'}")
        pure = isinstance(expr, ast.Compare) or getattr(expr, "func", "") == "atan2"
        return DIMENSIONLESS if pure else kids[0]
    if isinstance(expr, ast.Call) and expr.func == "abs":
        return kids[0]
    if isinstance(expr, ast.Call) and expr.func == "sqrt":
        return kids[0] ** 0.5
    return DIMENSIONLESS  # logic, sign, and the functions of a pure number


def _walk(expr):
    """expr and every node under it."""
    stack = [expr]
    while stack:
        node = stack.pop()
        yield node
        stack.extend(ast.children(node))


def evaluate(metric: Metric, t, columns: dict, params: dict):
    """The metric's value over one run: t (its sample times) and columns
    (name -> its samples) for the signals it reads, params (name -> SI) for
    the params it reads. The run's own MRE is not here (Simulator.mre)."""
    import numpy as np
    with np.errstate(all="ignore"):  # a NaN is the value, reported as it is
        y = np.broadcast_to(np.asarray(_values(metric.expr, columns, params), dtype=float), t.shape)
    if y.size == 0:
        raise MetricError(f"{metric.text}: the run recorded no samples")
    if metric.kind == "max":
        return float(np.max(y))
    if metric.kind == "min":
        return float(np.min(y))
    if metric.kind == "final":
        return float(y[-1])
    area = float(np.trapezoid(y, t))  # as the optimiser's integral: trapezoids on the samples
    if metric.kind == "integral":
        return area
    span = float(t[-1] - t[0])
    return area / span if span > 0 else float(y[0])


@lru_cache(maxsize=1)
def _numpy_funcs():
    """The functions a metric may call, elementwise (NumPy's and SciPy's)."""
    import numpy as np
    import scipy.special
    return {
        "exp": np.exp, "log": np.log, "sin": np.sin, "cos": np.cos, "tan": np.tan,
        "asin": np.arcsin, "acos": np.arccos, "atan": np.arctan, "sinh": np.sinh,
        "cosh": np.cosh, "tanh": np.tanh, "sqrt": np.sqrt, "abs": np.abs, "sign": np.sign,
        "min": np.minimum, "max": np.maximum, "clamp": np.clip, "atan2": np.arctan2,
        "pow": np.power, "gammainc": scipy.special.gammainc,
        "gammaincc": scipy.special.gammaincc, "gammaincinv": scipy.special.gammaincinv,
    }


def _values(expr, columns: dict, params: dict):
    """expr's value at every sample (an array, or a number where it reads
    no signal)."""
    import numpy as np
    if isinstance(expr, ast.Num):
        return expr.value
    if isinstance(expr, ast.Ref):
        if expr.name in columns:
            return columns[expr.name]
        if expr.name in params:
            return params[expr.name]
        if expr.name == "pi":
            return np.pi
        raise MetricError(f"unknown name '{expr.name}' in a metric")
    if isinstance(expr, ast.If):
        return np.where(_values(expr.cond, columns, params) != 0,
                        _values(expr.then, columns, params), _values(expr.other, columns, params))
    v = [_values(c, columns, params) for c in ast.children(expr)]
    if isinstance(expr, ast.Neg):
        return np.negative(v[0])
    if isinstance(expr, ast.BinOp):
        return {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide,
                "^": np.power}[expr.op](v[0], v[1])
    if isinstance(expr, ast.Compare):
        return {"<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal,
                "==": np.equal, "!=": np.not_equal}[expr.op](v[0], v[1]).astype(float)
    if isinstance(expr, ast.Logic):
        if expr.op == "not":
            return (np.asarray(v[0]) == 0).astype(float)
        f = np.logical_and if expr.op == "and" else np.logical_or
        return f(np.asarray(v[0]) != 0, np.asarray(v[1]) != 0).astype(float)
    return _numpy_funcs()[expr.func](*v)

