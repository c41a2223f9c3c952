"""Emit: IR -> C source that fills one ``nm_model`` for libnmrt.

Expressions are printed by ``Emitter.expr``, one method per node type,
without simplification; the file's structure is the Jinja2 template
``templates/model.c.j2``. Generated names say what they are: ``P_Kp``
(param), ``S_theta`` (state), ``U_push`` (input), ``V_reflex`` (let).
"""
from __future__ import annotations

import hashlib
import math
import re
from pathlib import Path

import jinja2

from . import __version__, ast
from .builtins import BUILTINS, CORNERED, STATIC_ARGS
from .dependencies import let_reads
from .evaluate import evaluate
from .ast import TableRef, walk
from .ir import IRModel, Quantity
from .jacobian import delayed_jacobian, jacobian
from .lcmtype import lcm_type
from .shapes import EACH, is_reduction, uses
from .units import DIM_NAMES, PREFIXABLE, PREFIXES, SYMBOLS

_PREFIX = {"param": "P_", "state": "S_", "input": "U_", "let": "V_"}
_KIND = {"state": "NM_SIGNAL_STATE", "input": "NM_SIGNAL_INPUT", "let": "NM_SIGNAL_LET"}
# The only macros of math.h, stdio.h and nm.h shaped like a mangled name
# (P_x, S_x, U_x, V_x): stdio.h's, outside strict C99 (-std=gnu99).
_HEADER_MACROS = frozenset({"P_tmpdir"})
# x^k for a whole number k written in the model (3, -2, 2 * 2, a const)
# with |k| <= MAX_POWI is nm_powi(x, k) (nm.h), at most four products and,
# for k < 0, a division, where libm's pow costs tens of ns and, setting
# errno, is computed again wherever it is written; within |k| ulp of x^k.
# Every whole exponent of the models is 2, 3 or 8 (and 7 in x^8's derivative).
MAX_POWI = 8
_CMP = {"<": "<", "<=": "<=", ">": ">", ">=": ">=", "==": "==", "!=": "!="}


# Bytes written as themselves in a C string literal: printable ASCII except
# the quote and backslash (escaped) and "?" (escaped, so that no "??/"
# trigraph can form: gcc -std=c99 reads trigraphs).
_C_PLAIN = frozenset(range(0x20, 0x7F)) - frozenset(b'"\\?')


def c_string(text: str) -> str:
    """The C string literal whose bytes are text's UTF-8 bytes, whatever text
    holds. This is the only way a model's text (titles, docs, names, units,
    file names) reaches the C source.

    Quote, backslash and ``?`` get a backslash; every other byte outside
    printable ASCII (newline, CR, NUL, controls, the UTF-8 of µ) is a
    three-digit octal escape, which can never take in a following digit.
    File names the OS gave undecodable (surrogate-escaped) keep their bytes."""
    out = []
    for b in text.encode("utf-8", "surrogateescape"):
        if b in _C_PLAIN:
            out.append(chr(b))
        elif b in b'"\\?':
            out.append("\\" + chr(b))
        else:
            out.append(f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def c_number(value: float) -> str:
    """A double literal that reads back to exactly value."""
    if math.isinf(value):
        return "HUGE_VAL" if value > 0 else "(-HUGE_VAL)"
    text = repr(float(value))
    return f"({text})" if value < 0 else text


def whole(value: float) -> int | None:
    """value as an int, if it is a whole number of magnitude <= MAX_POWI."""
    return int(value) if math.isfinite(value) and value.is_integer() and abs(value) <= MAX_POWI \
        else None


def whole_exponent(e) -> int | None:
    """k, when the exponent e is numbers and arithmetic (no names: consts
    are numbers by now) of value a whole k with |k| <= MAX_POWI."""
    for n in walk(e):
        if not (isinstance(n, (ast.Num, ast.Neg)) or isinstance(n, ast.BinOp) and n.op in "+-*/"):
            return None
    try:
        return whole(float(evaluate(e, {})))
    except (ArithmeticError, ValueError):
        return None


class Emitter:
    """Knows the IR's names and prints expressions as C."""

    def __init__(self, ir: IRModel):
        self.ir = ir
        self.n_hoisted = 0  # reductions computed before a loop (block), named nm_red1, ...
        self._aliases = None  # delay_alias's table, made on first use
        self.c_names: dict[tuple, str] = {}
        # Distinct names stay distinct ("a.b" and "a_b": P_a_b, P_a_b_2) and
        # never redefine a macro of the included headers.
        taken = set(_HEADER_MACROS)
        for q in ir.quantities:
            base = _PREFIX[q.kind] + re.sub(r"[^A-Za-z0-9_]", "_", q.name)
            cname, k = base, 2
            while cname in taken:
                cname, k = f"{base}_{k}", k + 1
            taken.add(cname)
            self.c_names[(q.kind, q.name)] = cname
        self.by_name = {q.name: q for q in ir.quantities}
        self.signal_q = {q.name: q for q in ir.signals}
        self.lets = {q.name: q for q in ir.lets}
        self.param_q = {q.name: q for q in ir.params}

    # ---- names and tables
    def name(self, q: Quantity) -> str:
        return self.c_names[(q.kind, q.name)]

    def num(self, v: float) -> str:
        return c_number(v)

    whole = staticmethod(whole)  # for the Jacobian (jacobian.py), which emit_c imports
    whole_exponent = staticmethod(whole_exponent)

    @staticmethod
    def power(a: str, b: str, k: int | None) -> str:
        """a^b: nm_powi(a, k) for a whole exponent k (whole_exponent), else pow."""
        return f"pow({a}, {b})" if k is None else f"nm_powi({a}, {k})"

    def define(self, q: Quantity, store: str) -> str:
        """The macro that names q in its store (p, x, u, v): its one value,
        or an array's element i, NAME(i)."""
        if q.size:
            return f"#define {self.name(q)}(i) ({self.at(store, q)})"
        return f"#define {self.name(q)} ({store}[{q.offset}])"

    @staticmethod
    def at(store: str, q, i: str = "i") -> str:
        """Element i of q in a flat store (p, x, dx, y, given...), or its one value."""
        offset = q.signal if store == "y" else q.offset
        if not q.size:
            return f"{store}[{offset}]"
        step = f"({i})" if q.stride == 1 else f"({i}) * {q.stride}"
        return f"{store}[{offset} + {step}]"

    def state(self, name: str) -> Quantity:
        return self.by_name[name]

    def where(self, q) -> str:
        return c_string(f"{Path(q.pos.file).name}:{q.pos.line}")

    def kind(self, q: Quantity) -> str:
        return "NM_SIGNAL_OUTPUT" if q.output else _KIND[q.kind]

    def signal_indices(self, names) -> list:
        return self.ir.signal_indices(names)

    def param_index(self, name: str) -> int:
        return self.param_q[name].offset

    def settings(self, e) -> list:
        """(param index, SI value) of an experiment's sets; an array's name
        sets each of its elements."""
        out = []
        for name, k, value in e.sets:
            q = self.param_q[name]
            idx = [q.offset + k * q.stride] if k is not None else \
                [q.offset + j * q.stride for j in range(q.size or 1)]
            out += [(i, value) for i in idx]
        return out

    def lhs(self, q: Quantity) -> str:
        """q as the target of an assignment (this element, in a loop)."""
        return f"{self.name(q)}(i)" if q.size else self.name(q)

    # ---- statements, one loop per array
    def block(self, entries, indent: str = "    ") -> list:
        """C lines for [(size, statement, name it writes or None, expr it
        computes)]: consecutive statements of one size > 0 share one loop
        over the elements (the loop variable is i), unless one reads a
        whole array (a reduction, one element) that the loop is writing.
        A reduction in a loop is the same for every element: it is computed
        once, before the loop."""
        lines, group, exprs, size, written = [], [], [], 0, set()

        def flush():
            if group:
                reduced = dict.fromkeys(self.expr(r) for e in exprs for r in walk(e) if is_reduction(r))
                hoisted = {}
                for text in sorted(reduced, key=len, reverse=True):
                    self.n_hoisted += 1
                    hoisted[text] = f"nm_red{self.n_hoisted}"
                    lines.append(f"{indent}const double {hoisted[text]} = {text};")
                lines.append(f"{indent}for (int i = 0; i < {size}; i++) {{")
                for g in group:
                    for text, name in hoisted.items():
                        g = g.replace(text, name)
                    lines.append(f"{indent}    {g}")
                lines.append(f"{indent}}}")
                group.clear()
                exprs.clear()
        for n, text, writes, expr in entries:
            whole = {r.name for r, how in uses(expr) if how != EACH} if expr is not None and n else set()
            if not n or n != size or whole & written:
                flush()
                written = set()
            size = n
            if n:
                group.append(text)
                if expr is not None:
                    exprs.append(expr)
                if writes:
                    written.add(writes)
            else:
                lines.append(indent + text)
        flush()
        return lines

    def assign(self, quantities, value=lambda q: q.value, target=None, indent="    ") -> list:
        """Each quantity's value assigned to it (or to target(q)), in order."""
        return self.block([(q.size, f"{target(q) if target else self.lhs(q)} = {self.expr(value(q))};",
                            q.name, value(q)) for q in quantities], indent)

    def guarded(self, k: int, entries, indent: str = "    ") -> list:
        """C lines for the entries (as for block) run only when need[k] is
        set: let k and, for a signal, its copy into y."""
        inner = self.block(entries, indent + "    ")
        if len(inner) == 1:
            return [f"{indent}if (need[{k}])"] + inner
        return [f"{indent}if (need[{k}]) {{"] + inner + [f"{indent}}}"]

    def objective(self, o) -> str:
        return "NM_OBJ_" + o.objective.upper()

    def experiment_index(self, name) -> int:
        return next((i for i, e in enumerate(self.ir.experiments) if e.name == name), -1)

    def signal_index_or(self, name) -> int:
        return self.signal_q[name].signal if name is not None else -1

    def bindings(self, q: Quantity) -> list:
        """(experiment index, expr) for each experiment that binds input q."""
        return [(i, e.binds[q.name]) for i, e in enumerate(self.ir.experiments)
                if q.name in e.binds]

    # ---- expressions
    def expr(self, e) -> str:
        """C text of an expression. Built children first (reversed pre-order),
        without recursion: an expression can be thousands of levels deep; a
        node's method finds its children's texts here."""
        texts = getattr(self, "_texts", None)
        if texts is not None and id(e) in texts:
            return texts[id(e)]
        self._texts = {}
        try:
            for n in reversed(list(walk(e))):
                self._texts[id(n)] = getattr(self, "_" + type(n).__name__)(n)
                for k in ast.children(n):  # used: keep only the open path's texts
                    self._texts.pop(id(k), None)
            return self._texts[id(e)]
        finally:
            self._texts = texts

    def _Num(self, e):
        return c_number(e.value)

    def _Ref(self, e):
        if e.name == "t":
            return "t"
        if e.name == "pi":
            return c_number(math.pi)
        q = self.by_name[e.name]
        if q.size:  # an array: this element, or the one named
            return f"{self.name(q)}({'i' if e.element is None else e.element})"
        return self.name(q)

    def _Index(self, e):
        return "((double)i)"

    def _Neg(self, e):
        return f"(-{self.expr(e.operand)})"

    def _BinOp(self, e):
        a, b = self.expr(e.left), self.expr(e.right)
        if e.op == "^":
            return self.power(a, b, whole_exponent(e.right))
        return f"({a} {e.op} {b})"

    def _Compare(self, e):
        return f"({self.expr(e.left)} {_CMP[e.op]} {self.expr(e.right)})"

    def _Logic(self, e):
        if e.op == "not":
            return f"(!{self.expr(e.left)})"
        op = "&&" if e.op == "and" else "||"
        return f"({self.expr(e.left)} {op} {self.expr(e.right)})"

    def _If(self, e):
        return f"({self.expr(e.cond)} ? {self.expr(e.then)} : {self.expr(e.other)})"

    def _DelayRef(self, e):
        if e.size:
            return f"nm_delayed(ev, {e.index} + i, t, x)"
        return f"nm_delayed(ev, {e.index}, t, x)"

    def _TableRef(self, e):
        return f"nm_table_at(&table{e.index}, t)"

    def _Call(self, e):
        b = BUILTINS[e.func]
        if is_reduction(e):  # of an array's values, in place
            q = self.by_name[e.args[0].name]
            store = {"param": "p", "state": "x", "input": "u", "let": "v"}[q.kind]
            return f"nm_{e.func}_(&{self.at(store, q, '0')}, {q.size}, {q.stride})"
        args = [self.expr(a) for a in e.args]
        if e.func == "pow":
            return self.power(args[0], args[1], whole_exponent(e.args[1]))
        if e.func in ("step", "pulse", "noise"):
            args = ["ev", "t"] + args
        elif e.func in ("ramp",):
            args = ["t"] + args
        elif e.func == "sine":
            args = ["t"] + args + (["0.0"] if len(args) == 2 else [])
        return f"{b.c_name}({', '.join(args)})"

    # ---- breakpoints
    def breaks(self, expr) -> list:
        """C statements lowering b to the next corner of each stimulus in expr."""
        lines = []
        for n in walk(expr):
            if isinstance(n, TableRef):
                lines.append(f"b = nm_break_table(&table{n.index}, t, b);")
            elif isinstance(n, ast.Call) and n.func in CORNERED:
                # the runtime checks the times (computed from params) and
                # names the call's position when they are wrong
                a = [self.expr(x) for x in n.args]
                static = ", ".join(a[i] for i in STATIC_ARGS[n.func])
                pos = getattr(n, "pos", None)
                where = c_string(f"{Path(pos.file).name}:{pos.line}:{pos.col}") if pos else "NULL"
                lines.append(f"b = nm_break_{n.func}(ev, t, {static}, b, {where});")
        return lines

    def global_breaks(self) -> list:
        lines = []
        for q, expr in [(q, q.deriv) for q in self.ir.states] + [(q, q.value) for q in self.ir.lets]:
            found = self.breaks(expr)
            if q.size and found:  # the stimulus's times may differ from element to element
                found = [f"for (int i = 0; i < {q.size}; i++) {{ {line} }}" for line in found]
            lines += found
        return list(dict.fromkeys(lines))

    # ---- delays
    def delay_rows(self, d) -> dict:
        """The C names and counts of a delay's inner/state lists."""
        return {"inner": f"delay{d.index}_inner" if d.inner else "NULL",
                "inner_stride": f"delay{d.index}_inner_stride" if any(s for _, s in d.inner) else "NULL",
                "states": f"delay{d.index}_states" if d.states else "no_states",
                "state_stride": f"delay{d.index}_state_stride" if any(s for _, s in d.states) else "NULL",
                "inputs": f"delay{d.index}_inputs",
                "breaks": f"delay{d.index}_breaks" if d.jumps else "NULL",
                "own": f"delay{d.index}_own" if d.own else "no_states",
                "own_stride": f"delay{d.index}_own_stride" if any(s for _, s in d.own) else "NULL"}

    def delay_alias(self, d) -> int:
        """1 + the index of the first delay of the same quantity and history
        as scalar delay d, 0 if none (nm_delay_info.alias): the same C, so
        the same value where the times are equal at run time, which exact
        delays then look up once."""
        if self._aliases is None:
            first, hoisted = {}, self.n_hoisted
            self._aliases = {}
            for e in self.ir.delays:
                if e.size:
                    continue
                self.n_hoisted = 0  # (names of hoisted reductions alike in alike code)
                key = (tuple(self.delay_lets(e, "")), self.expr(e.source),
                       None if e.history is None else self.expr(e.history))
                self._aliases[e.index] = first.setdefault(key, e.index)
            self.n_hoisted = hoisted
        first = self._aliases.get(d.index, d.index)
        return first + 1 if first != d.index else 0

    def delay_lets(self, d, indent) -> list:
        """The lets a delay's source needs: for a delay of an array, those
        read element by element for this element i only."""
        entries = []
        for name, mine in d.lets:
            q = self.lets[name]
            text = f"{self.lhs(q)} = {self.expr(q.value)};"
            entries.append((0, text, None, None) if mine or not q.size else
                           (q.size, text, name, q.value))
        return self.block(entries, indent)


_ENV = jinja2.Environment(loader=jinja2.FileSystemLoader(str(Path(__file__).parent / "templates")),
                          undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                          trim_blocks=False, lstrip_blocks=False, autoescape=False)
_ENV.filters["c_str"] = c_string
_ENV.filters["c_num"] = c_number


# Where the version and the model hash go, while the C is rendered and
# hashed: "??" never comes out of c_string (it escapes every "?") nor out of
# an expression (" ? " has spaces), so these stand only where the template
# puts them.
_VERSION_SLOT, _VERSION_C_SLOT, _HASH_C_SLOT = "??nm-version??", "??nm-version-c??", "??model-hash-c??"


def emit_c(ir: IRModel) -> str:
    """The C source of ir's simulator. Its nm_model names the nmc version
    and the model's hash: "sha256:" and the SHA-256 of this text with the
    version and the hash left out. That covers everything the model is
    (its .nm file, the files it uses, tables and fit data, all embedded;
    files appear by base name only), so the hash is the same on any machine
    and under any path, and changes when the model does (or when an nmc
    writes other C for it); the version is named apart."""
    # The compiler's unit table, for the simulator's --set and its messages.
    units = [(sym, scale, dim, int(sym in PREFIXABLE)) for sym, (scale, dim) in SYMBOLS.items()]
    prefixes = [(p, 10.0 ** e) for p, e in PREFIXES.items()]
    dim_names = [(dim, dim.unit_text(), name) for dim, name in DIM_NAMES.items()]
    c = Emitter(ir)
    text = _ENV.get_template("model.c.j2").render(
        m=ir, c=c, file_name=Path(ir.file).name, version=_VERSION_SLOT, nm_version=_VERSION_C_SLOT,
        model_hash=_HASH_C_SLOT, units=units, prefixes=prefixes, dim_names=dim_names,
        lcm=lcm_type(ir), **_statements(ir, c))
    digest = hashlib.sha256(text.encode("utf-8", "surrogateescape")).hexdigest()
    return (text.replace(_VERSION_SLOT, __version__)
            .replace(_VERSION_C_SLOT, c_string(__version__))
            .replace(_HASH_C_SLOT, c_string(f"sha256:{digest}")))


# Lets (doubles) above which the generated functions keep them on the heap:
# 512 kB a frame, so that the few nested calls of a delay's source stay well
# within a thread's 8 MB stack.
HEAP_LETS = 65536


def _statements(ir: IRModel, c: Emitter) -> dict:
    """The template's statement lists that loop over arrays (Emitter.block
    entries), and the quantities the right-hand side computes."""
    at = c.at
    params = [(q.size, f"if (!{at('given', q)}) {c.lhs(q)} = {c.expr(q.value)};", q.name, q.value)
              for q in ir.params]
    tf = []
    for name, u, d0 in ir.tf_rest:
        q = c.state(name)
        tf.append((q.size, f"z = ({c.expr(u)}) / {c.expr(d0)}; change = fmax(change, fabs(z - "
                   f"{at('x0', q)}) / (fabs(z) + {c.num(q.scale)})); {at('x0', q)} = z;", None, u))
    copies = [(q.size, f"{at('y', q)} = {c.lhs(q)};", None, None) for q in ir.signals]
    times = [(d.size, f"T[{d.index}{' + i' if d.size else ''}] = {c.expr(d.time)};", None, d.time)
             for d in ir.delays]
    lets = {q.name: q for q in ir.lets}
    # signals_some: each let on its own (no loop shared with another, whose
    # need may differ), then copied if it is a signal; states and inputs always.
    row = {q.name: k for k, q in enumerate(ir.lets)}
    some = []
    for k, q in enumerate(ir.lets):
        entries = [(q.size, f"{c.lhs(q)} = {c.expr(q.value)};", q.name, q.value)]
        if not q.internal:
            entries.append((q.size, f"{at('y', q)} = {c.lhs(q)};", None, None))
        some += c.guarded(k, entries)
    some += c.block([e for q, e in zip(ir.signals, copies) if q.kind != "let"])
    reads = let_reads(ir)
    return {"param_entries": params, "tf_entries": tf, "copy_entries": copies,
            "some_lines": some, "let_reads": [j for r in reads for j in r],
            "let_reads_at": _offsets(reads),
            "signal_let": [row[q.name] if q.kind == "let" else -1 for q in ir.signals],
            "time_entries": times, "deriv_lets": [lets[n] for n in ir.deriv_lets],
            "deriv": lambda q: q.deriv, "dx": lambda q: at("dx", q), "x0": lambda q: at("x0", q),
            "arrays": any(q.size for q in ir.params + ir.signals), "jac": jacobian(ir, c),
            "jac_dv": delayed_jacobian(ir, c),
            "heap": ir.sizes(ir.lets) > HEAP_LETS}


def _offsets(lists: list) -> list:
    """Where each list starts in their concatenation, and its end last."""
    out = [0]
    for x in lists:
        out.append(out[-1] + len(x))
    return out
