"""Elaborate: parsed module -> flat model.

Builds the one namespace of a model (declarations by name, in source
order), reports duplicates and names that shadow built-ins, inlines user
functions at their call sites, and merges each variant with the experiment
it is a variant of. Later language features (components, instances,
pathways, transfer functions) are flattened here too.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from . import ast
from .builtins import BUILTINS, RESERVED
from .diagnostics import (ArgumentError, DependencyCycle, DuplicateName, NmError,
                          ShadowsBuiltin, UnknownName, did_you_mean)

KINDS = ("param", "const", "input", "state", "let", "output")


@dataclass
class FlatModel:
    """A model's declarations by name, fns already inlined."""

    name: str
    title: str
    file: str
    symbols: dict = field(default_factory=dict)      # name -> decl (Param, Const, ...)
    derivatives: dict = field(default_factory=dict)  # state name -> Derivative
    stray_derivatives: list = field(default_factory=list)  # of names that are no state
    outputs: list = field(default_factory=list)      # Output decls, in order
    experiments: list = field(default_factory=list)  # merged Experiments
    text: str = ""                                   # the source text


def kind_of(decl) -> str:
    """'param', 'const', 'input', 'state', 'let' or 'output'."""
    return type(decl).__name__.lower()


def elaborate(module: ast.Module, errors: list[NmError]) -> FlatModel:
    """Flatten ``module``; append diagnostics to ``errors``."""
    flat = FlatModel(module.name, module.title, module.file, text=module.text)
    fns: dict[str, ast.Function] = {}
    exps: dict[str, ast.Experiment] = {}

    def declare(name, pos, decl):
        if name in RESERVED:
            errors.append(ShadowsBuiltin(pos, f"'{name}' is a built-in name and cannot be redeclared"))
            return
        prev = flat.symbols.get(name) or fns.get(name)
        if prev is not None:
            errors.append(DuplicateName(pos, f"'{name}' is already declared at {prev.pos}"))
            return
        if isinstance(decl, ast.Function):
            fns[name] = decl
        else:
            flat.symbols[name] = decl

    for d in module.decls:
        if isinstance(d, ast.Output):
            if d.value is not None:
                declare(d.name, d.pos, d)
            flat.outputs.append(d)
        elif isinstance(d, ast.Derivative):
            if d.name in flat.derivatives:
                errors.append(DuplicateName(d.name_pos, f"the derivative of '{d.name}' is already "
                                                        f"given at {flat.derivatives[d.name].pos}"))
            else:
                flat.derivatives[d.name] = d
        elif isinstance(d, ast.Experiment):
            if d.name in exps:
                errors.append(DuplicateName(d.pos, f"experiment '{d.name}' is already declared "
                                                   f"at {exps[d.name].pos}"))
            else:
                exps[d.name] = d
        else:
            declare(d.name, d.pos, d)

    _check_fn_recursion(fns, errors)
    inliner = _Inliner(fns, errors)
    for name, decl in list(flat.symbols.items()):
        flat.symbols[name] = _map_decl(decl, inliner)
    flat.derivatives = {k: replace(v, value=inliner(v.value)) for k, v in flat.derivatives.items()}
    flat.outputs = [_map_decl(o, inliner) if o.value is not None else o for o in flat.outputs]
    for e in exps.values():
        merged = _merge_variant(e, exps, errors)
        if merged is not None:
            body = [replace(s, value=inliner(s.value)) if s.value is not None else s
                    for s in merged.body]
            flat.experiments.append(replace(merged, body=body))
    return flat


def _map_decl(decl, f):
    """The declaration with f applied to each of its expressions."""
    changes = {}
    for attr in ("value", "default", "initial"):
        v = getattr(decl, attr, None)
        if isinstance(v, ast.Expr):
            changes[attr] = f(v)
    if getattr(decl, "bounds", None):
        changes["bounds"] = (f(decl.bounds[0]), f(decl.bounds[1]))
    return replace(decl, **changes)


def _merge_variant(e: ast.Experiment, exps: dict, errors: list) -> ast.Experiment | None:
    """A variant's body appended to its base's (later statements win)."""
    chain, cur = [e], e
    while cur.base is not None:
        base = exps.get(cur.base)
        if base is None:
            errors.append(UnknownName(cur.base_pos, f"unknown experiment '{cur.base}'"
                                                    + did_you_mean(cur.base, exps)))
            return None
        if base in chain:
            errors.append(DependencyCycle(e.pos, "variants form a cycle: "
                                          + " -> ".join(x.name for x in chain + [base])))
            return None
        chain.append(base)
        cur = base
    body = [s for x in reversed(chain) for s in x.body]
    return replace(e, body=body, base=e.base)


def walk(expr):
    """Every node of an expression tree, parents first."""
    yield expr
    if isinstance(expr, ast.Call):
        for a in expr.args:
            yield from walk(a)
        for _, v, _ in expr.kwargs:
            yield from walk(v)
    else:
        for attr in ("left", "right", "operand", "cond", "then", "other"):
            child = getattr(expr, attr, None)
            if isinstance(child, ast.Expr):
                yield from walk(child)


def map_expr(expr, f):
    """Rebuild an expression bottom-up, replacing each node n by f(n)."""
    if isinstance(expr, ast.Call):
        expr = replace(expr, args=tuple(map_expr(a, f) for a in expr.args),
                       kwargs=tuple((k, map_expr(v, f), p) for k, v, p in expr.kwargs))
    else:
        changes = {}
        for attr in ("left", "right", "operand", "cond", "then", "other"):
            child = getattr(expr, attr, None)
            if isinstance(child, ast.Expr):
                changes[attr] = map_expr(child, f)
        if changes:
            expr = replace(expr, **changes)
    return f(expr)


def _check_fn_recursion(fns: dict, errors: list) -> None:
    graph = {n: {c.func for c in walk(f.body) if isinstance(c, ast.Call) and c.func in fns}
             for n, f in fns.items()}
    for cycle in find_cycles(graph):
        errors.append(DependencyCycle(fns[cycle[0]].pos, "functions call each other in a cycle: "
                                      + " -> ".join(cycle + [cycle[0]])))
        for n in cycle:
            fns.pop(n, None)


def find_cycles(graph: dict) -> list[list[str]]:
    """Each elementary cycle found by a depth-first search (one per strongly
    connected group), in the order the nodes were declared."""
    index, low, on_stack, stack, cycles = {}, {}, set(), [], []
    counter = [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph.get(v, ()):
                cycles.append(_cycle_path(comp, graph))

    for v in graph:
        if v not in index:
            strong(v)
    return cycles


def _cycle_path(comp: list, graph: dict) -> list:
    """A cycle through a strongly connected group, starting from its
    first-declared node and preferring earlier-declared nodes."""
    members = set(comp)
    order = [n for n in graph if n in members]
    start = order[0]

    def search(v, path):
        for w in order:
            if w not in graph[v]:
                continue
            if w == start:
                return path
            if w not in path:
                found = search(w, path + [w])
                if found:
                    return found
        return None

    return search(start, [start]) or [start]


class _Inliner:
    """Replaces calls of user functions by their bodies, arguments substituted."""

    def __init__(self, fns: dict, errors: list):
        self.fns = fns
        self.errors = errors

    def __call__(self, expr):
        return map_expr(expr, self._node)

    def _node(self, node):
        if not isinstance(node, ast.Call) or node.func in BUILTINS or node.func not in self.fns:
            return node
        fn = self.fns[node.func]
        if node.kwargs:
            self.errors.append(ArgumentError(node.kwargs[0][2], f"{fn.name}() takes no named "
                                                                f"arguments"))
            return node
        if len(node.args) != len(fn.params):
            self.errors.append(ArgumentError(node.pos, f"{fn.name}() takes {len(fn.params)} "
                                             f"argument{'s' if len(fn.params) != 1 else ''}, "
                                             f"got {len(node.args)}"))
            return node
        bound = {p: a for (p, _), a in zip(fn.params, node.args)}

        def subst(n):
            if isinstance(n, ast.Ref) and n.name in bound:
                return bound[n.name]
            return n

        # The body may call other fns: inline them too (recursion was rejected).
        return self(map_expr(fn.body, subst))
