"""The delay pass: each delay(x, T[, history]) of the IR becomes a DelayRef
to one entry of IRModel.delays (of an array: one delay per element)."""
from __future__ import annotations

from . import ast
from .ast import DelayRef, map_expr, walk
from .diagnostics import NotConstant, SourcePos, source_lines
from .evaluate import NotConstantError, evaluate
from .ir import Delay
from .shapes import size_of


def register_delays(ir, sources: dict, magnitude, shapes: dict, errors: list) -> None:
    """Register each delay() of the states' derivatives and the lets (the
    only places the checks allow one), in that order, inner delays first.
    sources: file -> text, to quote each as written; magnitude(x): the
    typical size of x (scales its Padé states' tolerance)."""
    def node(n):
        if isinstance(n, ast.Call) and n.func == "delay" and len(n.args) == 2:
            return _delay(n, sources, ir, errors, magnitude(n.args[0]), shapes)
        return n
    for q in ir.states:
        q.deriv = map_expr(q.deriv, node)
    for q in ir.lets:
        q.value = map_expr(q.value, node)


def _delay(call, sources, ir, errors, magnitude=1.0, shapes=None):
    """Register delay(x, T[, history]); a constant zero delay is x itself.
    A delay of an array (x, T or the history read one element by element)
    is one delay per element."""
    source, time = call.args
    history = next((v for k, v, _ in call.kwargs if k == "history"), None)
    try:
        constant = evaluate(time, {})
    except NotConstantError:
        constant = None  # depends on params: checked when the run starts
    except (ArithmeticError, ValueError):
        constant = None
    if constant is not None and constant < 0:
        errors.append(NotConstant(time.pos, f"a delay cannot be negative (this is {constant:g} s)"))
    if constant == 0:
        return source
    quoted = _quote(sources, call.pos)
    if not quoted.startswith("delay"):  # made by a pathway: its position is the pathway's name
        quoted = f"pathway {quoted}"
    size = max([size_of(x, shapes or {}) for x in (source, time, history) if x is not None] +
               [n.size for x in (source, time) for n in walk(x) if isinstance(n, DelayRef)])
    d = Delay(ir.n_delay, call.pos, source, time, history, quoted,
              _quote(sources, time.pos), magnitude, size)
    ir.delays.append(d)
    return DelayRef(call.pos, d.index, size)

def _quote(sources: dict, pos: SourcePos) -> str:
    """The source text of a span, on one line, from the file it is in."""
    lines = source_lines(sources.get(pos.file, ""))
    if not 1 <= pos.line <= len(lines):
        return "delay(...)"
    if pos.end_line == pos.line:
        return lines[pos.line - 1][pos.col - 1:pos.end_col - 1]
    parts = [lines[pos.line - 1][pos.col - 1:]] + lines[pos.line:pos.end_line - 1] + \
        [lines[pos.end_line - 1][:pos.end_col - 1]]
    return " ".join(p.strip() for p in parts)
