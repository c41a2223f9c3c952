"""The model's own LCM type: one named field per signal a run records by
default, so that lcm-spy, lcm-logplayer and LCM clients in any language
decode the simulator's frames by name.

The compiler writes the type as lcm-gen input (``MODEL.lcm``: package
``nm_MODEL``, struct ``frame_t``) and gives the runtime its layout and
fingerprint (``nm_model.lcm_fields``): libnmrt encodes the frames itself,
so a generated model stays one C file that needs no lcm-gen to build. The
fingerprint is lcm-gen's (``fingerprint`` below follows its algorithm; the
tests compare it with lcm-gen's output for every model of the repository).

Fields: ``int64_t utime; double t;``, then, in signal order, every signal
that some experiment records, the declared outputs, and what a run records
when it is told nothing (the outputs, or every state without outputs). An
array's signal is one fixed-size array field when all its elements are
named, else each named element is a field of its own. A field of a signal
the current run does not record is NaN.
"""
from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass

from . import __version__, ast
from .ir import IRModel

STRUCT = "frame_t"

# Identifiers a field may not take: keywords of the languages lcm-gen writes
# (C, C++, Python, Java, Lua; C# in later versions), LCM's type names, the
# members lcm-gen's classes define next to the fields, the struct's own name
# (a C++ member may not be named like its class) and the two fields every
# frame starts with.
RESERVED = frozenset("""
    auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef
    union unsigned void volatile while _Bool _Complex _Imaginary
    alignas alignof and and_eq asm bitand bitor bool catch class compl constexpr const_cast
    decltype delete dynamic_cast explicit export false friend mutable namespace new noexcept not
    not_eq nullptr operator or or_eq private protected public reinterpret_cast static_assert
    static_cast template this thread_local throw true try typeid typename using virtual wchar_t
    xor xor_eq
    False None True as assert async await def del elif except finally from global import in is
    lambda nonlocal pass raise with yield
    abstract boolean byte extends final implements instanceof interface native null package
    strictfp super synchronized throws transient
    base checked decimal delegate event fixed foreach implicit internal lock object out override
    params readonly ref sbyte sealed stackalloc string uint ulong unchecked unsafe ushort
    elseif end function local nil repeat then until
    int8_t int16_t int32_t int64_t
    encode decode copy get_hash LCM_FINGERPRINT LCM_FINGERPRINT_BASE
    """.split()) | {STRUCT, "utime", "t"}

# lcm-gen 1.3.1 (Debian 12) overflows a buffer on a member name of more than
# 113 characters; longer identifiers are shortened well below that.
MAX_IDENT = 64
_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
# What a comment in the .lcm keeps as it is: printable ASCII but the
# backslash and quotes (lcm-gen copies comments into generated code, as
# docstrings in some languages).
_COMMENT_PLAIN = frozenset(chr(c) for c in range(0x20, 0x7F)) - set("\\\"'`")


@dataclass
class Field:
    """One named field after utime and t: a signal, or an array's signals
    (count > 0) at runtime signal indices first + k * stride."""

    ident: str
    name: str       # as the model names it: "Ia.rate", "pool.force", "pool[3].x"
    unit: str       # SI
    kind: str       # state, input, let, output
    first: int
    count: int = 0
    stride: int = 0
    split: int = 0  # an array's: where its elements' names take the index


@dataclass
class LcmType:
    """The model's LCM type: its package and struct, fields and fingerprint."""

    model: str
    fields: list

    @property
    def package(self) -> str:
        """``nm_MODEL``: one package per model (package nm holds the generic
        types, and a model may be called frame or schema)."""
        return "nm_" + self.model

    @property
    def full_name(self) -> str:
        """``nm_MODEL.frame_t``, as lcm-spy and the schema name it."""
        return f"{self.package}.{STRUCT}"

    @property
    def fingerprint(self) -> int:
        """The 64-bit fingerprint lcm-gen computes for this struct."""
        members = [("utime", "int64_t", []), ("t", "double", [])]
        members += [(f.ident, "double", [str(f.count)] if f.count else []) for f in self.fields]
        return fingerprint(members)

    def source(self) -> str:
        """The lcm-gen input: `lcm-gen -p MODEL.lcm` (or -c, -j, ...) makes a decoder."""
        width = max([len(f.ident) + (len(str(f.count)) + 2 if f.count else 0)
                     for f in self.fields] + [5])
        lines = [
            f"// The signals of model {self.model} by name: one frame per sample on",
            f"// <frame channel>.named (default nm.{self.model}.named), next to the",
            "// generic nm.frame_t. Values in SI units; NaN: a signal the run does not",
            f"// record. Written by nmc {__version__}; decoders: lcm-gen -p|-c|-j|... this file.",
            f"package {self.package};",
            "",
            f"struct {STRUCT}",
            "{",
            f"    int64_t utime;{' ' * (width - 5)}  "
            "// us: wall clock live, simulation time in an --lcm-log",
            f"    double  t;{' ' * (width - 1)}  // s: simulation time",
        ]
        for f in self.fields:
            decl = f"{f.ident}[{f.count}]" if f.count else f.ident
            what = ast.element_name(f.name, f.split, f"0..{f.count - 1}") if f.count else f.name
            note = comment(f"{what}: {f.unit}, {f.kind}")
            lines.append(f"    double  {decl};{' ' * (width - len(decl))}  // {note}")
        lines.append("}")
        return "\n".join(lines) + "\n"


def comment(text: str) -> str:
    """text as it may stand in a // comment of the .lcm: one line of
    printable ASCII, other bytes as ?, and no C comment delimiter."""
    out = "".join(ch if ch in _COMMENT_PLAIN else "?" for ch in text)
    return out.replace("*/", "*?").replace("/*", "/?")


def identifier(name: str) -> str:
    """The LCM identifier a signal's name maps to before collisions are
    resolved: ``Ia.rate`` -> ``Ia_rate``, ``pool[3].x`` -> ``pool_3_x``; a
    leading underscore gets an ``f`` before it, a reserved word an ``_``
    after it, and a name longer than MAX_IDENT is cut, with 8 hex digits of
    its hash, so that every result is a valid identifier in every language."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", re.sub(r"\[(\d+)\]", r"_\1", name))
    if not ident[:1].isalpha():
        ident = "f" + ident
    if ident in RESERVED:
        ident += "_"
    if len(ident) > MAX_IDENT:
        ident = ident[:MAX_IDENT - 9] + "_" + hashlib.sha256(name.encode()).hexdigest()[:8]
    return ident


def identifiers(names: list) -> list:
    """Distinct identifiers for names, in order. Names that are identifiers
    already keep them; the others, in order, take their mapped identifier,
    or with _2, _3, ... when it is taken."""
    mapped = [identifier(n) for n in names]
    out = [""] * len(names)
    used = set(RESERVED)
    for i in sorted(range(len(names)), key=lambda i: mapped[i] != names[i]):  # stable
        ident, k = mapped[i], 2
        while ident in used:
            ident, k = f"{mapped[i]}_{k}", k + 1
        used.add(ident)
        out[i] = ident
    assert all(_IDENT.match(s) for s in out), out
    return out


def fingerprint(members: list) -> int:
    """lcm-gen's fingerprint of a struct of primitive members [(name, type,
    [fixed dimension sizes])]: its hash of the members' names, types and
    dimensions (the struct's name is not part of it), rotated left by one."""
    v = 0x12345678
    for name, type_, dims in members:
        v = _hash_text(v, name)
        v = _hash_text(v, type_)
        v = _hash_byte(v, len(dims))
        for size in dims:
            v = _hash_byte(v, 0)  # LCM_CONST: a fixed size
            v = _hash_text(v, size)
    u = v & 0xFFFFFFFFFFFFFFFF
    return ((u << 1) & 0xFFFFFFFFFFFFFFFF) | (u >> 63)


def _hash_byte(v: int, c: int) -> int:
    """lcm-gen's hash_update on a signed int64 v and a C char c (signed on
    the machines it runs on): ((v << 8) ^ (v >> 55)) + c, wrapping."""
    c = ((c & 0xFF) ^ 0x80) - 0x80
    u = (((v << 8) ^ (v >> 55)) + c) & 0xFFFFFFFFFFFFFFFF
    return u - (1 << 64) if u >> 63 else u


def _hash_text(v: int, text: str) -> int:
    v = _hash_byte(v, len(text))
    for b in text.encode():
        v = _hash_byte(v, b)
    return v


def _default_record(ir: IRModel, indices) -> list:
    """What a run records when neither the experiment nor --record says."""
    outputs = indices(ir.declared_outputs)
    return outputs or list(range(ir.sizes(ir.states)))


def lcm_type(ir: IRModel) -> LcmType:
    """The model's LCM type (see the module's docstring for its fields)."""
    indices = ir.signal_indices
    named = set(indices(ir.declared_outputs))
    for e in ir.experiments:
        named.update(indices(e.record) if e.record else _default_record(ir, indices))
    if not ir.experiments:
        named.update(_default_record(ir, indices))
    fields = []
    for q in ir.signals:
        kind = "output" if q.output else q.kind
        elements = [q.signal + j * q.stride for j in range(q.size or 1)]
        if q.size and all(i in named for i in elements):
            fields.append(Field("", q.name, q.unit, kind, q.signal, q.size, q.stride, q.split))
            continue
        for j, i in enumerate(elements):
            if i in named:
                name = ast.element_name(q.name, q.split, j) if q.size else q.name
                fields.append(Field("", name, q.unit, kind, i))
    for f, ident in zip(fields, identifiers([f.name for f in fields])):
        f.ident = ident
    # the package and the comments take the model's name as it is: the grammar's NAME
    assert re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", ir.name), ir.name
    return LcmType(ir.name, fields)
