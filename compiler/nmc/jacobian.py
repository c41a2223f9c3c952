"""The right-hand side's Jacobian, d(x')/dx, by the chain rule over the IR.

Forward mode on the right-hand side as the emitter computes it: each let
the derivatives need is computed once (its inner operations as named
temporaries, so that a value a derivative needs is not computed twice),
and its gradient over the states is a sparse map, state -> the C text of
the partial derivative, whose compound entries are temporaries too. A
piecewise function is differentiated piecewise (the branch the value
takes). A delayed value is history (exact delays keep every step within
the shortest delay, so x(t - T) does not move with the current state),
except where a delay is 0 at run time, or an analysis at rest makes each
delayed value its quantity now (KINSOL's Newton): then the quantity's
gradient counts, emitted under that run-time condition (nm_delay_follows). Stimuli and tables are functions
of time. The runtime takes differences where this does not hold (Padé
delays).

Not derived (the model then has no analytic Jacobian, and the solver
takes differences): models with arrays, and a stimulus whose arguments
depend on a state.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from . import ast
from .ast import DelayRef, TableRef, children, walk


@dataclass
class JacobianCode:
    """The statements of the generated jacobian() and its entries: J[k] is
    d dx[rows[k]] / d x[cols[k]], rows ascending, each row's cols ascending."""

    lines: list
    rows: list
    cols: list


class _Unsupported(Exception):
    """The model has a term this pass does not differentiate."""


_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_STIMULI = ("step", "pulse", "ramp", "sine", "noise", "table", "delay")


def _sum(terms: list) -> str:
    return terms[0] if len(terms) == 1 else "(" + " + ".join(terms) + ")"


def _mul(a: str, b: str) -> str:
    if a == "1.0":
        return b
    if b == "1.0":
        return a
    return f"({a} * {b})"


class _Derivatives:
    """Values and gradients of the nodes of the right-hand side, as C
    statements appended to lines."""

    def __init__(self, ir, emitter, free_delays: int | None = None):
        self.c = emitter
        # None: delayed values are history; else delayed value i is the
        # variable of column free_delays + i (delayed_jacobian)
        self.free_delays = free_delays
        self.lines: list = []
        self.n_temp = 0
        self.temps: dict = {}   # C text -> the temporary holding it
        self.value: dict = {}   # id(node) -> C text of its value
        self.grad: dict = {}    # id(node) -> {state index: C text}
        self.let_grad: dict = {}
        self.numbers: set = set()  # id(node) of subtrees of numbers and arithmetic only
        self.lets = {q.name: q for q in ir.lets}
        self.states = {q.name: q.offset for q in ir.states}
        self.delays = {dl.index: dl for dl in ir.delays}

    def temp(self, text: str, prefix: str) -> str:
        """A temporary holding text; the same text (of the same temporaries
        and leaves) is the same value, and has one."""
        name = self.temps.get(text)
        if name is None:
            self.n_temp += 1
            name = self.temps[text] = f"nm_{prefix}{self.n_temp}"
            self.lines.append(f"const double {name} = {text};")
        return name

    def compute(self, expr) -> str:
        """Emit expr's value and gradient (its subtrees' first); its value's text."""
        for n in reversed(list(walk(expr, lambda k: [c for c in children(k) if id(c) not in self.value]))):
            if id(n) in self.value:
                continue
            self.value[id(n)] = self._value(n)
            self.grad[id(n)] = self._grad(n)
        return self.value[id(expr)]

    def _value(self, n) -> str:
        """n's value: leaves as themselves, the rest a temporary printed by
        the emitter with its children's values in place."""
        if isinstance(n, ast.Ref) and n.name in self.lets:
            self.ensure_let(n.name)  # a delay's source may read a let x' does not
        if isinstance(n, (ast.Num, ast.Ref, ast.Index)):
            if isinstance(n, ast.Num):
                self.numbers.add(id(n))
            return self.c.expr(n)
        saved = getattr(self.c, "_texts", None)
        self.c._texts = {id(k): self.value[id(k)] for k in children(n)}
        try:
            text = getattr(self.c, "_" + type(n).__name__)(n)
        finally:
            self.c._texts = saved
        if (isinstance(n, ast.Neg) or isinstance(n, ast.BinOp) and n.op in "+-*/") \
                and all(id(k) in self.numbers for k in children(n)):
            self.numbers.add(id(n))  # numbers only: no temporary (x^-2 does not read its -2)
            return text
        return self.temp(text, "w")

    def _entry(self, text: str) -> str:
        return text if _NAME.fullmatch(text) or text == "1.0" else self.temp(text, "g")

    def _combine(self, parts: list) -> dict:
        """sum over (factor, gradient) pairs of factor * gradient (factor
        None: 1), each entry one temporary."""
        terms: dict = {}
        for factor, g in parts:
            for j, d in g.items():
                terms.setdefault(j, []).append(d if factor is None else _mul(factor, d))
        return {j: self._entry(_sum(t)) for j, t in sorted(terms.items())}

    def _grad(self, n) -> dict:
        V = lambda k: self.value[id(k)]  # noqa: E731
        G = lambda k: self.grad[id(k)]   # noqa: E731
        if isinstance(n, ast.Ref):
            if n.name in self.states:
                return {self.states[n.name]: "1.0"}
            return self.let_grad[n.name] if n.name in self.lets else {}
        if isinstance(n, DelayRef):
            return self._delayed(n)
        if isinstance(n, (ast.Num, ast.Index, ast.Compare, ast.Logic, TableRef)):
            return {}
        if isinstance(n, ast.Neg):
            return self._combine([("(-1.0)", G(n.operand))])
        if isinstance(n, ast.If):
            gt, go = G(n.then), G(n.other)
            return {j: self._entry(f"({V(n.cond)} ? {gt.get(j, '0.0')} : {go.get(j, '0.0')})")
                    for j in sorted(set(gt) | set(go))}
        if isinstance(n, ast.BinOp):
            a, b, ga, gb = V(n.left), V(n.right), G(n.left), G(n.right)
            if n.op == "+":
                return self._combine([(None, ga), (None, gb)])
            if n.op == "-":
                return self._combine([(None, ga), ("(-1.0)", gb)])
            if n.op == "*":
                return self._combine([(b, ga), (a, gb)])
            if n.op == "/":
                return self._quotient(V(n), b, ga, gb)
            return self._power(V(n), a, b, ga, gb, n.right)
        if isinstance(n, ast.Call):
            return self._call(n)
        raise _Unsupported(type(n).__name__)

    def _delayed(self, n) -> dict:
        """A delayed value is history, except where it follows its quantity
        (a delay of 0, which a param may make it; an analysis at rest); or
        a variable of its own (free_delays)."""
        if self.free_delays is not None:
            return {self.free_delays + n.index: "1.0"}
        source = self.delays[n.index].source
        self.compute(source)
        g = self.grad[id(source)]
        if not g:
            return {}
        now = self.temp(f"nm_delay_follows(ev, {n.index})", "w")
        return {j: self._entry(f"({now} ? {d} : 0.0)") for j, d in g.items()}

    def ensure_let(self, name: str) -> None:
        """Compute let name's value (into its variable) and its gradient,
        if not yet done."""
        if name in self.let_grad:
            return
        q = self.lets[name]
        value = self.compute(q.value)
        self.lines.append(f"{self.c.name(q)} = {value};")
        self.let_grad[name] = self.grad[id(q.value)]

    def _quotient(self, w, b, ga, gb) -> dict:
        if not ga and not gb:
            return {}
        inv = self.temp(f"1.0 / {b}", "w")
        return self._combine([(inv, ga), (f"(-{w} * {inv})", gb)])

    def _power(self, w, a, b, ga, gb, exponent) -> dict:
        parts = []
        # a number (the usual case: x^2, x^2.368) or a whole one (x^-2, x^(2 * 2))
        e = exponent.value if isinstance(exponent, ast.Num) else self.c.whole_exponent(exponent)
        if ga and e is not None:
            num = self.c.num
            factor = f"{num(e)} * {self.c.power(a, num(e - 1.0), self.c.whole(e - 1.0))}"
            if e < 1.0:  # as sqrt: 0, not inf, at a = 0
                factor = f"(({a} != 0.0) ? {factor} : 0.0)"
            parts.append(("1.0" if e == 1.0 else f"(2.0 * {a})" if e == 2.0 else
                          self.temp(factor, "w"), ga))
        elif ga:
            parts.append((self.temp(f"{b} * pow({a}, {b} - 1.0)", "w"), ga))
        if gb:
            parts.append((self.temp(f"{w} * log({a})", "w"), gb))
        return self._combine(parts)

    def _call(self, n) -> dict:
        args = [self.value[id(a)] for a in n.args]
        grads = [self.grad[id(a)] for a in n.args]
        f, w = n.func, self.value[id(n)]
        if f in _STIMULI or f == "sign":
            if any(grads):
                raise _Unsupported(f"{f}() of a state")
            return {}
        if not any(grads):
            return {}
        if f in ("min", "max", "clamp", "abs"):
            return self._piecewise(f, args, grads)
        if f == "pow":
            return self._power(w, args[0], args[1], grads[0], grads[1], n.args[1])
        if f == "gammaincinv":  # dx/dp = 1 / (dP/dx at x)
            if grads[0]:
                raise _Unsupported(f"{f}() of a varying a")
            return self._combine([(self.temp(f"(1.0 / nm_gammainc_dx({args[0]}, {w}))", "w"), grads[1])])
        if f in ("gammainc", "gammaincc"):
            if grads[0]:
                raise _Unsupported(f"{f}() of a varying a")
            slope = self.temp(f"{'-' if f == 'gammaincc' else ''}nm_gammainc_dx({args[0]}, {args[1]})", "w")
            return self._combine([(slope, grads[1])])
        if f == "atan2":
            y, x = args
            inv = self.temp(f"1.0 / ({x} * {x} + {y} * {y})", "w")
            return self._combine([(f"({x} * {inv})", grads[0]), (f"(-{y} * {inv})", grads[1])])
        a = args[0]
        factor = {
            # sqrt at 0: 0, not inf (inf times a zero gradient would be NaN)
            "exp": w, "log": f"(1.0 / {a})", "sqrt": f"(({w} > 0.0) ? 0.5 / {w} : 0.0)",
            "sin": f"cos({a})", "cos": f"(-sin({a}))", "tan": f"(1.0 + {w} * {w})",
            "asin": f"(1.0 / sqrt(1.0 - {a} * {a}))", "acos": f"(-1.0 / sqrt(1.0 - {a} * {a}))",
            "atan": f"(1.0 / (1.0 + {a} * {a}))", "sinh": f"cosh({a})", "cosh": f"sinh({a})",
            "tanh": f"(1.0 - {w} * {w})",
        }.get(f)
        if factor is None or len(args) != 1:
            raise _Unsupported(f"{f}()")
        return self._combine([(self.temp(factor, "w"), grads[0])])

    def _piecewise(self, f, args, grads) -> dict:
        """The gradient of the argument the function's value is."""
        keys = sorted(set().union(*grads))
        pick = lambda g, j: g.get(j, "0.0")  # noqa: E731
        if f == "abs":
            s = self.temp(f"nm_sign_({args[0]})", "w")
            return self._combine([(s, grads[0])])
        if f in ("min", "max"):
            if len(args) != 2:
                raise _Unsupported(f"{f}() of an array")
            op = "<=" if f == "min" else ">="
            return {j: self._entry(f"(({args[0]} {op} {args[1]}) ? {pick(grads[0], j)} : "
                                   f"{pick(grads[1], j)})") for j in keys}
        x, lo, hi = args
        return {j: self._entry(f"(({x} < {lo}) ? {pick(grads[1], j)} : (({x} > {hi}) ? "
                               f"{pick(grads[2], j)} : {pick(grads[0], j)}))") for j in keys}


# Statements of a derived Jacobian, above which the model takes differences
# instead: forward mode costs a pass over the right-hand side per state, and
# a mechanism's equations grow as joints^3, so a 10-joint 3-D chain's was
# 70,000 statements, 3.7 minutes of gcc, and no faster than differences
# (the stance model's: 2,225; a 4-joint 3-D chain's: 7,061).
MAX_STATEMENTS = 20_000


def jacobian(ir, emitter) -> JacobianCode | None:
    """The C statements of d(x')/dx for ir, or None when the model has
    arrays, a term not differentiated here, or more than MAX_STATEMENTS of
    them (the runtime then takes differences). The statements use the
    rhs's names (p, x, u, v, t, ev) and write J[k] for each entry."""
    if any(q.size for q in ir.params + ir.signals) or not ir.states:
        return None
    return _entries(_Derivatives(ir, emitter), [(q.offset, q.deriv) for q in ir.states], ir)


def delayed_jacobian(ir, emitter) -> JacobianCode | None:
    """d(x', s)/d(x, v): the right-hand side and each delay's quantity s_i
    (rows n + i, n the states) by the states and the delayed values v_i
    (columns n + i) as independent variables, for the Jacobian with Padé
    filters, whose v_i is a function of filter states and s_i. None as
    jacobian(), or when the model has no delays."""
    if any(q.size for q in ir.params + ir.signals) or not ir.states or not ir.delays:
        return None
    n = ir.sizes(ir.states)
    rows = [(q.offset, q.deriv) for q in ir.states] + [(n + dl.index, dl.source) for dl in ir.delays]
    return _entries(_Derivatives(ir, emitter, free_delays=n), rows, ir)


def _entries(d: _Derivatives, rows: list, ir) -> JacobianCode | None:
    """The statements writing J[k] for the gradients of each (row, expr) of
    rows, or None past MAX_STATEMENTS or on a term not differentiated."""
    try:
        for name in ir.deriv_lets:
            d.ensure_let(name)
            if len(d.lines) > MAX_STATEMENTS:
                return None
        out_rows, cols, out = [], [], []
        for row, expr in rows:
            d.compute(expr)
            for j, text in sorted(d.grad[id(expr)].items()):
                out.append(f"J[{len(out_rows)}] = {text};")
                out_rows.append(row)
                cols.append(j)
            if len(d.lines) > MAX_STATEMENTS:
                return None
    except _Unsupported:
        return None
    code = _live(d.lines, out)
    return JacobianCode(code, out_rows, cols) if len(code) <= MAX_STATEMENTS else None


def _live(lines: list, out: list) -> list:
    """lines (each "[const double ]NAME = TEXT;") without those whose NAME
    nothing after them reads, then out: values only a derivative of x'
    needed and derivatives of nothing (a let's value, x' itself)."""
    used = {w for line in out for w in _NAME.findall(line.split("=", 1)[1])}
    kept = []
    for line in reversed(lines):
        target, text = line.split(" = ", 1)
        if target.split()[-1] in used:
            kept.append(line)
            used.update(_NAME.findall(text))
    return kept[::-1] + out
