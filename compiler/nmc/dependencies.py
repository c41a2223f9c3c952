"""The IR's dependency data: which lets the right-hand side computes, which
lets each let reads, and for each delay the lets its source needs, the
states it reads and the delays evaluated within it (a delay nested in
itself is an error)."""
from __future__ import annotations

from . import ast
from .ast import DelayRef, TableRef, walk
from .builtins import CORNERED
from .diagnostics import DependencyCycle
from .graph import find_cycles
from .shapes import EACH, is_reduction, uses


def _needed_lets(roots: list, by_name: dict, each: bool = False) -> tuple[dict, list]:
    """The lets that the expressions roots need, transitively, and each node
    of roots and of those lets' values: ({let: True when only the element
    being computed is needed}, [(node, read for one element?)]). each: the
    roots are computed for one element of an array (a delay of an array)."""
    need, nodes, todo = {}, [], [(r, each) for r in roots]
    while todo:
        expr, one = todo.pop()
        nodes.extend((n, one) for n in walk(expr))
        for ref, how in uses(expr):
            q = by_name.get(ref.name)
            if q is None:
                continue
            mine = one and how == EACH and q.size > 0
            if ref.name not in need or need[ref.name] and not mine:
                need[ref.name] = mine
                todo.append((q.value, mine))
    return need, nodes

def _reads(nodes: list, states: dict) -> tuple[set, set, bool]:
    """What the nodes (from _needed_lets) read: {(state, stride)},
    {(delay, stride)}, and whether they name a stimulus with corners or a
    table themselves (not through an input); stride 1: element k reads
    index + k."""
    read, inner, stimuli = set(), set(), False
    reduced = {id(n.args[0]) for n, _ in nodes if is_reduction(n) and n.args}
    for n, one in nodes:
        if isinstance(n, ast.Ref) and n.name in states:
            q = states[n.name]
            if q.size and n.element is not None:
                read.add((q.offset + n.element * q.stride, 0))
            elif q.size and one and id(n) not in reduced:
                read.add((q.offset, q.stride))
            else:
                read.update((q.offset + j * q.stride, 0) for j in range(q.size or 1))
        elif isinstance(n, DelayRef):
            if n.size and one:
                inner.add((n.index, 1))
            else:
                inner.update((n.index + j, 0) for j in range(n.size or 1))
        elif isinstance(n, TableRef) or (isinstance(n, ast.Call) and n.func in CORNERED):
            stimuli = True
    return read, inner, stimuli

def _as_read(pairs, j: int, stride: int, e) -> list:
    """What delay e's (index, stride) pairs (its states or inner delays) are
    to a reader of its element j: the pairs themselves when the reader is
    an array reading e element by element (stride 1), else element j's."""
    return list(pairs) if stride else [(k + (j - e.index) * s, 0) for k, s in pairs]


def _expr_reads(expr, memo: dict, states: dict) -> tuple[set, set]:
    """The states and delays a scalar model's expression reads, the lets it
    names read through memo (their reads)."""
    read, inner, _ = _reads([(n, False) for n in walk(expr)], states)
    for ref, _ in uses(expr):
        if ref.name in memo:
            read |= memo[ref.name][0]
            inner |= memo[ref.name][1]
    return read, inner


def _let_reads(ir, states: dict) -> dict:
    """Each let of a model without arrays: (states, delays) it reads."""
    memo: dict = {}
    for q in ir.lets:  # dependency order: what a let names is done before it
        memo[q.name] = _expr_reads(q.value, memo, states)
    return memo


def let_reads(ir) -> list:
    """For each let (by its index in ir.lets) the sorted indices of the lets
    its value names, element by element, one element or reduced; a delayed
    value is not one of them (its source computes its own lets). What a
    set of lets needs is these followed transitively: the runtime does it
    for the signals a run records (nm_model.let_reads)."""
    row = {q.name: k for k, q in enumerate(ir.lets)}
    return [sorted({row[r.name] for r, _ in uses(q.value) if r.name in row}) for q in ir.lets]


def slice_lets(ir, errors: list) -> None:
    """The lets the derivatives need (the right-hand side computes only
    those; output-only lets wait for the samples); for each delay, the lets
    its source needs (in evaluation order) and the delays evaluated within
    it; a delay nested in itself is an error."""
    by_name = {q.name: q for q in ir.lets}
    order = {q.name: i for i, q in enumerate(ir.lets)}
    states = {q.name: q for q in ir.states}
    need, _ = _needed_lets([q.deriv for q in ir.states], by_name)
    ir.deriv_lets = sorted(need, key=order.get)
    for d in ir.delays:
        roots = [d.source]
        need, nodes = _needed_lets(roots, by_name, each=d.size > 0)
        d.states, d.inner, d.stimuli = _reads(nodes, states)
        d.own = sorted(d.states)
        named = {n.name for n, _ in nodes if isinstance(n, ast.Ref)}
        d.inputs = [k for k, q in enumerate(ir.inputs) if q.name in named]
        d.lets = sorted(need.items(), key=lambda kv: order[kv[0]])
    # An inner delay that is zero at run time reads the outer one's past
    # state: a delay reads its inner delays' states too (of the same element
    # when both are arrays read element by element).
    family = {}
    sampled = {q.offset for q in ir.states if q.sampled}
    for d in ir.delays:
        for j in range(d.size or 1):
            family[d.index + j] = d
    for d in ir.delays:
        seen, todo, read = set(), list(d.inner), set(d.states)
        while todo:
            j, stride = todo.pop()
            if (j, stride) in seen:
                continue
            seen.add((j, stride))
            e = family[j]
            read.update(_as_read(e.states, j, stride, e))
            todo += _as_read(e.inner, j, stride, e)
        d.states = sorted(read)
        d.inner = sorted(d.inner)
        # a sampled state read (directly or through an inner delay) jumps too
        if any(i in sampled for i, _ in d.states):
            d.stimuli = True
    # The Jacobian's pattern: the states each derivative reads, directly or
    # through a delay (whose T may be 0 at run time).
    scalar = not any(q.size for q in ir.params + ir.states + ir.inputs + ir.lets)
    memo = _let_reads(ir, states) if scalar else None
    for q in ir.states:
        if scalar:  # each let's reads once, in dependency order: linear in the lets
            read, inner = _expr_reads(q.deriv, memo, states)
        else:
            _, nodes = _needed_lets([q.deriv], by_name, each=q.size > 0)
            read, inner, _ = _reads(nodes, states)
        for j, stride in inner:
            read.update(_as_read(family[j].states, j, stride, family[j]))
        q.reads = sorted(read)
    graph = {d.index: sorted({family[j].index for j, _ in d.inner}) for d in ir.delays}
    for cycle in find_cycles(graph):
        d = family[cycle[0]]
        errors.append(DependencyCycle(d.pos, f"{d.text} delays a quantity that depends on "
                                      "this same delay with no state in between; make that "
                                      "quantity a state"))
