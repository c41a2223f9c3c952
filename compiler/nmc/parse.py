"""Parse: .nm text -> ``ast.Module``, with a ``SourcePos`` on every node.

The grammar is ``dsl/nm.lark`` (LALR, contextual lexer). Lark's exceptions
are turned into ``NmSyntaxError`` with a message that says what was expected
in the user's words, never lark's token names.
"""
from __future__ import annotations

import math
import re
import sys
from functools import lru_cache

import lark
from lark import Token, Transformer_NonRecursive, v_args

from . import ast
from .diagnostics import CONTROL_CHARS, NmSyntaxError, SourcePos, source_lines
from .resources import language_path
from .units import DIMENSIONLESS, UnitError, parse_unit

GRAMMAR = language_path("nm.lark")

# What a user would call each terminal, for "expected ..." messages.
_TOKEN_WORDS = {
    "NAME": "a name", "NUMBER": "a number", "STRING": "a string", "UNIT": "a unit",
    "DERIV": "a derivative", "_NL": "end of line", "$END": "end of file",
    "LPAR": "'('", "RPAR": "')'", "LSQB": "'['", "RSQB": "']'", "LBRACE": "'{'",
    "RBRACE": "'}'", "COMMA": "','", "EQUAL": "'='", "COLON": "':'", "SEMICOLON": "';'",
    "CMPOP": "a comparison", "ADDOP": "'+' or '-'", "MULOP": "'*' or '/'",
    "CIRCUMFLEX": "'^'", "MINUS": "'-'", "PLUS": "'+'", "DOT": "'.'",
}


class _ParenNewlines:
    """Post-lexer: a newline inside ( ) or [ ] continues the statement, and so
    does one before a line that starts with an operator, `then`, `else`,
    `and` or `or` (no statement starts with those). ``text`` is the source
    being parsed (the contextual lexer cannot look ahead a token safely)."""

    always_accept = ("_NL",)  # the contextual lexer must still see newlines where the grammar takes none
    text = ""
    _CONTINUES = re.compile(r"(?:[ \t]*(?:#[^\n]*)?\n)*[ \t]*(?:(?:then|else|and|or)\b|[-+*/^<>=!])")

    def process(self, stream):
        depth = 0
        for tok in stream:
            if tok.type in ("LPAR", "LSQB"):
                depth += 1
            elif tok.type in ("RPAR", "RSQB"):
                depth = max(0, depth - 1)
            elif tok.type == "_NL" and (depth or self._CONTINUES.match(self.text, tok.end_pos)):
                continue
            yield tok


@lru_cache(maxsize=1)
def _parser() -> lark.Lark:
    return lark.Lark(GRAMMAR.read_text(), parser="lalr", lexer="contextual", start=["start", "expr"],
                     propagate_positions=True, maybe_placeholders=True,
                     postlex=_ParenNewlines())


def _describe_token(tok: Token) -> str:
    if tok.type == "$END":
        return "end of file"
    if tok.type == "_NL":
        return "end of line"
    return f"'{tok.value}'"


def _expected(names) -> str:
    words = []
    for n in sorted(names):
        w = _TOKEN_WORDS.get(n)
        if w is None:
            w = f"'{n.lower()}'" if n.isupper() and n.isalpha() else n
        if w not in words:
            words.append(w)
    if len(words) > 6:
        words = words[:6] + ["..."]
    return ", ".join(words)


class _HeaderParam:
    """A param from a component's header, before it joins the component."""

    def __init__(self, param):
        self.param = param


class _Build(Transformer_NonRecursive):
    """lark tree -> ast nodes (without recursion: a sum of thousands of
    terms is a tree thousands of levels deep)."""

    def __init__(self, file: str):
        super().__init__()
        self.file = file

    def _pos(self, meta) -> SourcePos:
        return SourcePos.from_meta(self.file, meta)

    def _tpos(self, tok: Token) -> SourcePos:
        return SourcePos(self.file, tok.line, tok.column, tok.end_line, tok.end_column)

    # ---- expressions
    @v_args(meta=True)
    def quantity(self, meta, items):
        num, unit = items
        value = float(num)
        shown = str(num) if len(num) <= 24 else f"{num[:20]}..."
        if not math.isfinite(value):
            raise NmSyntaxError(self._tpos(num), f"{shown} is too large for a number "
                                f"(at most {sys.float_info.max:.4g})")
        if value == 0 and re.search(r"[1-9]", str(num).split("e")[0].split("E")[0]):
            raise NmSyntaxError(self._tpos(num), f"{shown} is too small for a number: it would "
                                f"be 0 (the smallest is {math.ulp(0.0):.4g})")
        if unit is None:
            return ast.Num(self._pos(meta), value, DIMENSIONLESS, str(num))
        try:
            scale, dim = parse_unit(str(unit))
        except UnitError as e:
            p = self._tpos(unit)
            raise NmSyntaxError(SourcePos(p.file, p.line, p.col + e.offset, p.line, p.end_col),
                                str(e)) from None
        if not math.isfinite(value * scale):
            raise NmSyntaxError(self._pos(meta), f"{shown} {unit} is too large for a number "
                                f"(at most {sys.float_info.max:.4g} in SI units)")
        return ast.Num(self._pos(meta), value * scale, dim, f"{num} {unit}",
                       ast.UnitAnn(self._tpos(unit), str(unit), scale, dim))

    @v_args(meta=True)
    def ref(self, meta, items):
        return ast.Ref(self._pos(meta), ".".join(str(t) for t in items))

    @v_args(meta=True)
    def indexed(self, meta, items):
        """NAME[k], a part of a dotted name: kept in the name as "pool[3]"."""
        name, k = items
        if not (isinstance(k, ast.Num) and k.unit is None and k.value == int(k.value)
                and 0 <= k.value < 2 ** 31):
            raise NmSyntaxError(k.pos, f"the index of one instance of '{name}' is a whole "
                                "number, as in pool[3].x")
        return f"{name}[{int(k.value)}]"

    @v_args(meta=True)
    def string(self, meta, items):
        return ast.Str(self._pos(meta), str(items[0])[1:-1])

    @v_args(meta=True)
    def call(self, meta, items):
        name, *rest = items
        args, kwargs = [], []
        for a in rest:
            if a is None:
                continue
            if isinstance(a, tuple):
                kwargs.append(a)
            else:
                args.append(a)
        return ast.Call(self._pos(meta), str(name), tuple(args), tuple(kwargs))

    @v_args(meta=True)
    def kwarg(self, meta, items):
        name, value = items
        return (str(name), value, self._tpos(name))

    @v_args(meta=True)
    def binop(self, meta, items):
        left, op, right = items
        return ast.BinOp(self._pos(meta), str(op), left, right)

    @v_args(meta=True)
    def pow(self, meta, items):
        return ast.BinOp(self._pos(meta), "^", items[0], items[1])

    @v_args(meta=True)
    def neg(self, meta, items):
        return ast.Neg(self._pos(meta), items[0])

    @v_args(meta=True)
    def compare(self, meta, items):
        left, op, right = items
        return ast.Compare(self._pos(meta), str(op), left, right)

    @v_args(meta=True)
    def and_op(self, meta, items):
        return ast.Logic(self._pos(meta), "and", items[0], items[1])

    @v_args(meta=True)
    def or_op(self, meta, items):
        return ast.Logic(self._pos(meta), "or", items[0], items[1])

    @v_args(meta=True)
    def not_op(self, meta, items):
        return ast.Logic(self._pos(meta), "not", items[0], None)

    @v_args(meta=True)
    def if_expr(self, meta, items):
        return ast.If(self._pos(meta), *items)

    # ---- declarations
    def unit_ann(self, items):
        tok = items[0]
        try:
            scale, dim = parse_unit(str(tok))
        except UnitError as e:
            p = self._tpos(tok)
            raise NmSyntaxError(SourcePos(p.file, p.line, p.col + e.offset, p.line, p.end_col),
                                str(e)) from None
        return ast.UnitAnn(self._tpos(tok), str(tok), scale, dim)

    def bounds(self, items):
        return (items[0], items[1])

    @staticmethod
    def _doc(tok) -> str:
        return str(tok)[1:-1] if tok is not None else ""

    @v_args(meta=True)
    def param_decl(self, meta, items):
        name, value, unit, bounds, doc = items
        return ast.Param(self._tpos(name), str(name), value, unit, bounds, self._doc(doc))

    @v_args(meta=True)
    def const_decl(self, meta, items):
        name, value, unit = items
        return ast.Const(self._tpos(name), str(name), value, unit)

    @v_args(meta=True)
    def input_decl(self, meta, items):
        name, unit, default, doc = items
        return ast.Input(self._tpos(name), str(name), unit, default, self._doc(doc))

    @v_args(meta=True)
    def state_decl(self, meta, items):
        name, unit, initial, doc = items
        return ast.State(self._tpos(name), str(name), unit, initial, self._doc(doc))

    @v_args(meta=True)
    def der_decl(self, meta, items):
        tok, value = items
        p = self._tpos(tok)
        name_pos = SourcePos(p.file, p.line, p.col, p.end_line, p.end_col - 1)
        return ast.Derivative(p, str(tok)[:-1], name_pos, value)

    @v_args(meta=True)
    def sampled_decl(self, meta, items):
        name, unit, initial, period, doc = items
        return ast.Sampled(self._tpos(name), str(name), unit, initial, period, self._doc(doc))

    @v_args(meta=True)
    def next_decl(self, meta, items):
        name, value = items
        return ast.Next(self._pos(meta), str(name), self._tpos(name), value)

    @v_args(meta=True)
    def let_decl(self, meta, items):
        name, unit, value = items
        return ast.Let(self._tpos(name), str(name), unit, value)

    def output_decl(self, items):
        return items

    @v_args(meta=True)
    def output_item(self, meta, items):
        ref, value = items
        return ast.Output(ref.pos, ref.name, value)

    @v_args(meta=True)
    def fn_decl(self, meta, items):
        name, *rest = items
        body = rest[-1]
        params = [(str(t), self._tpos(t)) for t in rest[:-1] if t is not None]
        return ast.Function(self._tpos(name), str(name), params, body)

    def block(self, items):
        return [i for i in items if i is not None]

    @v_args(meta=True)
    def experiment(self, meta, items):
        name, body = items
        return ast.Experiment(self._tpos(name), str(name), None, None, body)

    @v_args(meta=True)
    def variant(self, meta, items):
        name, base, body = items
        return ast.Experiment(self._tpos(name), str(name), str(base), self._tpos(base), body)

    @v_args(meta=True)
    def duration_stmt(self, meta, items):
        return ast.ExpStmt(self._pos(meta), "duration", value=items[0])

    @v_args(meta=True)
    def sample_stmt(self, meta, items):
        return ast.ExpStmt(self._pos(meta), "sample", value=items[0])

    @v_args(meta=True)
    def set_stmt(self, meta, items):
        ref, value = items
        return ast.ExpStmt(self._pos(meta), "set", ref.name, ref.pos, value)

    @v_args(meta=True)
    def bind_stmt(self, meta, items):
        ref, value = items
        return ast.ExpStmt(self._pos(meta), "bind", ref.name, ref.pos, value)

    @v_args(meta=True)
    def record_stmt(self, meta, items):
        return ast.ExpStmt(self._pos(meta), "record", names=[(r.name, r.pos) for r in items])

    @v_args(meta=True)
    def use_decl(self, meta, items):
        (target,) = items
        if isinstance(target, ast.Ref):
            return ast.Use(target.pos, target.name, False)
        return ast.Use(self._tpos(target), str(target)[1:-1], True)

    @v_args(meta=True)
    def comp_param(self, meta, items):
        name, value, unit, bounds, doc = items
        return _HeaderParam(ast.Param(self._tpos(name), str(name), value, unit, bounds,
                                      self._doc(doc)))

    @v_args(meta=True)
    def component_decl(self, meta, items):
        name, *rest = items
        header, body = [], []
        for x in rest:
            if isinstance(x, _HeaderParam):
                header.append(x.param)
            elif isinstance(x, list):  # an output line declares several
                body.extend(x)
            elif x is not None:
                body.append(x)
        return ast.Component(self._tpos(name), str(name), header, body)

    @v_args(meta=True)
    def instance_decl(self, meta, items):
        name, comp, size, *args = items
        return ast.Instance(self._tpos(name), str(name), str(comp), self._tpos(comp),
                            [a for a in args if a is not None], size)

    def array_size(self, items):
        return items[0]

    @v_args(meta=True)
    def inst_arg(self, meta, items):
        name, value = items
        return (str(name), value, self._tpos(name))

    @v_args(meta=True)
    def connect_decl(self, meta, items):
        ref, value = items
        if isinstance(value, ast.Vector):  # one connection per component, each its own unit
            return [ast.Connect(ref.pos, f"{ref.name}.{axis}",
                                ast.with_unit(x, value.unit) if value.unit else x)
                    for axis, x in zip("xyz", value.items)]
        return ast.Connect(ref.pos, ref.name, value)

    def pathway_gain(self, items):
        return ("gain", items[0])

    def pathway_delay(self, items):
        return ("delay", items[0])

    @v_args(meta=True)
    def pathway_decl(self, meta, items):
        name, src, dst, gain, delay = items
        return ast.Pathway(self._tpos(name), str(name), src.name, src.pos, dst.name, dst.pos,
                           gain[1] if gain else None, delay[1] if delay else None)

    # ---- bodies, joints and muscle paths
    def _word(self, tok, want: str) -> None:
        """The leading word of a mechanics declaration is a NAME (parse
        accepts any): it must be the one the form needs."""
        if str(tok) != want:
            raise NmSyntaxError(self._tpos(tok), f"unexpected '{tok}'; expected '{want}' (a line "
                                f"'{want} ...' declares one), '=' for an instance or '<-' for a "
                                "connection")

    @v_args(meta=True)
    def vector(self, meta, items):
        *parts, unit = items
        return ast.Vector(self._pos(meta), tuple(parts),
                          self.unit_ann([unit]) if unit is not None else None)

    @v_args(meta=True)
    def ground_decl(self, meta, items):
        word, name = items
        self._word(word, "ground")
        return ast.Ground(self._tpos(name), str(name))

    def _prop(key):  # noqa: N805 - makes a method: a body's property, (key, value, pos)
        return v_args(meta=True)(lambda self, meta, items: (key, items[0], self._pos(meta)))

    mass_prop, com_prop, inertia_prop = _prop("mass"), _prop("com"), _prop("inertia")
    del _prop

    @v_args(meta=True)
    def body_decl(self, meta, items):
        word, name, *props = items
        self._word(word, "body")
        table = {}
        for key, value, pos in (p for p in props if p is not None):
            if key in table:
                raise NmSyntaxError(pos, f"'{key}' of body '{name}' is already given at "
                                    f"{table[key][1]}")
            table[key] = (value, pos)
        return ast.Body(self._tpos(name), str(name), table)

    def angle_init(self, items):
        return ("angle", items[0], items[1])

    def rate_init(self, items):
        return ("rate", items[0], items[1])

    @v_args(meta=True)
    def joint_decl(self, meta, items):
        word, name, parent, child, axis, at, absolute, *inits = items
        self._word(word, "joint")
        given, names = {}, {}
        for key, own, value in inits:
            if key in given:
                raise NmSyntaxError(value.pos, f"the initial {key} of joint '{name}' is given twice")
            given[key] = value
            if own is not None:
                names[key] = (str(own), self._tpos(own))
        return ast.Joint(self._tpos(name), str(name), str(parent), self._tpos(parent), str(child),
                         self._tpos(child), axis, at, given.get("angle"), given.get("rate"),
                         absolute is not None, names.get("angle"), names.get("rate"))

    @v_args(meta=True)
    def gravity_decl(self, meta, items):
        word, value = items
        self._word(word, "gravity")
        return ast.Gravity(self._tpos(word), value)

    @v_args(meta=True)
    def point_decl(self, meta, items):
        word, name, body, at = items
        self._word(word, "point")
        return ast.Point(self._tpos(name), str(name), str(body), self._tpos(body), at)

    def path_point(self, items):
        via, body, at = items
        return (str(body), self._tpos(body), at, via is not None)

    @v_args(meta=True)
    def path_decl(self, meta, items):
        word, name, *points = items
        self._word(word, "path")
        return ast.Path(self._tpos(name), str(name), points)

    @v_args(meta=True)
    def optimise(self, meta, items):
        name, *stmts = items
        vary, objective, obj_pos, settings, constraint = [], None, None, {}, None
        for kind, payload, pos in (x for x in stmts if x is not None):
            if kind == "vary":
                vary.extend(payload)
            elif kind == "minimise":
                objective, obj_pos = payload, pos
            elif kind == "subject":
                constraint = payload
            else:
                settings[kind] = (payload, pos)
        return ast.Optimise(self._tpos(name), str(name), vary, objective, obj_pos, settings,
                            constraint)

    def vary_stmt(self, items):
        return ("vary", items, None)

    def vary_item(self, items):
        tok, bounds = items
        return (str(tok), self._tpos(tok), bounds)

    @v_args(meta=True)
    def minimise_stmt(self, meta, items):
        return ("minimise", items[0], self._pos(meta))

    def obj_mre(self, items):
        return ("mre",)

    def obj_functional(self, items):
        fname, expr, exp = items
        return (str(fname), expr, str(exp), self._tpos(exp), self._tpos(fname))

    def obj_fit(self, items):
        ref, file, exp = items
        return ("fit", ref.name, ref.pos, str(file)[1:-1], self._tpos(file), str(exp), self._tpos(exp))

    @v_args(meta=True)
    def delays_opt(self, meta, items):
        return ("delays", float(items[0]), self._pos(meta))

    @v_args(meta=True)
    def algorithm_stmt(self, meta, items):
        return ("algorithm", str(items[0]), self._pos(meta))

    @v_args(meta=True)
    def maxeval_stmt(self, meta, items):
        return ("maxeval", float(items[0]), self._pos(meta))

    @v_args(meta=True)
    def maxtime_stmt(self, meta, items):
        return ("maxtime", items[0], self._pos(meta))

    @v_args(meta=True)
    def seed_stmt(self, meta, items):
        return ("seed", float(items[0]), self._pos(meta))

    @v_args(meta=True)
    def starts_stmt(self, meta, items):
        return ("starts", float(items[0]), self._pos(meta))

    @v_args(meta=True)
    def subject_stmt(self, meta, items):
        lhs, op, value = items
        return ("subject", (str(op), value, self._pos(meta), lhs), self._pos(meta))

    def lhs_mre(self, items):
        return None

    @v_args(meta=True)
    def header(self, meta, items):
        name, title = items
        return (str(name), self._doc(title), self._tpos(name))

    def start(self, items):
        return items


# A NUL would cut a title short in C; the others hide in an editor.
_CONTROL = re.compile(f"[{CONTROL_CHARS}]")


def parse(text: str, file: str = "<input>") -> ast.Module:
    """Parse one model file. Raises ``NmSyntaxError`` with a position."""
    tree = _tree(text, file, "start")
    try:
        return _module(tree, file, text)
    except lark.exceptions.VisitError as e:
        if isinstance(e.orig_exc, NmSyntaxError):
            raise e.orig_exc from None
        raise


def parse_expression(text: str, file: str = "<input>") -> ast.Expr:
    """Parse one expression, as written in a model (a sweep's metric, say).
    Raises ``NmSyntaxError`` with a position in text, named file."""
    tree = _tree(text, file, "expr")
    try:
        return _Build(file).transform(tree)
    except lark.exceptions.VisitError as e:
        if isinstance(e.orig_exc, NmSyntaxError):
            raise e.orig_exc from None
        raise


def _tree(text: str, file: str, start: str):
    """The lark tree of text from rule start; syntax errors as NmSyntaxError."""
    bad = _CONTROL.search(text)
    if bad:
        line = text.count("\n", 0, bad.start()) + 1
        col = bad.start() - (text.rfind("\n", 0, bad.start()) + 1) + 1
        raise NmSyntaxError(SourcePos(file, line, col, line, col + 1),
                            f"a control character (U+{ord(bad.group()):04X}) is not allowed in a "
                            "model file")
    parser = _parser()
    parser.options.postlex.text = text
    try:
        return parser.parse(text, start=start)
    except lark.UnexpectedToken as e:
        tok = e.token
        pos = SourcePos(file, tok.line or 1, tok.column or 1,
                        tok.end_line or tok.line or 1, tok.end_column or (tok.column or 1) + 1)
        if tok.type == "$END":
            pos = _end_pos(text, file)
        raise NmSyntaxError(pos, f"unexpected {_describe_token(tok)}; expected "
                                 f"{_expected(e.accepts or e.expected)}",
                            _unclosed_note(text, tok.start_pos if tok.type != "$END" else len(text))) from None
    except lark.UnexpectedCharacters as e:
        pos = SourcePos(file, e.line, e.column, e.line, e.column + 1)
        ch = text[e.pos_in_stream] if 0 <= e.pos_in_stream < len(text) else "?"
        raise NmSyntaxError(pos, f"unexpected character '{ch}'") from None
    except lark.UnexpectedEOF:
        raise NmSyntaxError(_end_pos(text, file), "unexpected end of file") from None


def _unclosed_note(text: str, upto: int | None) -> str | None:
    """A note naming the bracket still open at offset upto, if any."""
    if upto is None:
        return None
    stack, line, col, i = [], 1, 1, 0
    pairs = {")": "(", "]": "[", "}": "{"}
    while i < min(upto, len(text)):
        ch = text[i]
        if ch == "#":
            while i < len(text) and text[i] != "\n":
                i += 1
            continue
        if ch == '"':
            j = text.find('"', i + 1)
            j = len(text) if j < 0 else j
            col += j - i
            i = j
        elif ch in "([{":
            stack.append((ch, line, col))
        elif ch in ")]}" and stack and stack[-1][0] == pairs[ch]:
            stack.pop()
        if ch == "\n":
            line, col = line + 1, 1
        else:
            col += 1
        i += 1
    for ch, ln, cl in reversed(stack):
        if ch != "{":
            return f"the '{ch}' at {ln}:{cl} is not closed"
    return None


def _end_pos(text: str, file: str) -> SourcePos:
    lines = source_lines(text)
    if len(lines) > 1 and lines[-1] == "":  # (the text's last newline starts no line)
        lines.pop()
    return SourcePos(file, len(lines), len(lines[-1]) + 1, len(lines), len(lines[-1]) + 2)


def _module(tree, file: str, text: str) -> ast.Module:
    items = _Build(file).transform(tree)
    (name, title, name_pos), *body = items
    decls = []
    for item in body:
        if isinstance(item, list):  # one `output a, b` line declares several
            decls.extend(item)
        else:
            decls.append(item)
    return ast.Module(file, name, title, name_pos, decls, text)
