"""IR: the flat, ordered, SI-valued model that the emitter prints.

Pure data: quantities (params, states, inputs, lets) with their dimension,
unit, shape and place, delays, tables, experiments and optimisations.
``lower.py`` builds it from a checked model; the passes it runs fill in
the parts of their own (delays.py, realise.py, dependencies.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from . import ast
from .diagnostics import SourcePos
from .units import Dim


@dataclass
class Delay:
    """One delay(x, T[, history = h]) of the model (exact or Padé at run
    time); of an array (size > 0), one delay per element: index .. index+size-1."""

    index: int
    pos: SourcePos
    source: ast.Expr      # x, in which inner delays are DelayRefs
    time: ast.Expr        # T: params and consts only
    history: ast.Expr | None  # value for t - T < 0, a function of t; None: x at t = 0
    text: str             # as written, for the audit and runtime messages
    time_text: str        # T as written
    scale: float = 1.0    # typical magnitude of x (scales a Padé state's atol)
    size: int = 0         # of an array: its size
    lets: list = field(default_factory=list)  # (let name, this element only?) x needs, in order
    inner: list = field(default_factory=list)  # (delay, stride) evaluated within x (nesting)
    states: list = field(default_factory=list)  # (state, stride) x reads (inner delays' too)
    own: list = field(default_factory=list)  # (state, stride) x reads itself (not through a delay)
    inputs: list = field(default_factory=list)  # the inputs (place in ir.inputs) x reads itself
    stimuli: bool = False  # x names a stimulus with corners itself (or a table, a sampled state)
    # (i, stride): element k of an array's delay reads state (or delay) i + k * stride

    @property
    def jumps(self) -> bool:
        """x depends on a stimulus or input without a state in between: its
        own stimuli, or any input it reads."""
        return self.stimuli or bool(self.inputs)

@dataclass
class Table:
    path: str
    column: str
    t: list
    v: list

@dataclass
class Quantity:
    """A param, state, input, let or output in the IR."""

    name: str
    pos: SourcePos
    kind: str
    dim: Dim
    unit: str            # SI unit text shown to users
    value: ast.Expr | None = None   # param default, state initial, input default, let/output value
    deriv: ast.Expr | None = None   # states
    lo: float = -math.inf
    hi: float = math.inf
    doc: str = ""
    output: bool = False            # a let declared as `output NAME = EXPR`
    scale: float = 1.0              # typical magnitude (SI) of a state: scales its atol
    size: int = 0                   # an array of instances' quantity: its size (0: one value)
    split: int = 0                  # where its elements' names take the index: pool[k].x
    offset: int = 0                 # its (first element's) index in p, x, u or v
    stride: int = 0                 # an array's: element k is at offset + k * stride
    signal: int = 0                 # its (first element's) index in the signals (states, inputs, lets)
    reads: list = field(default_factory=list)  # a state's: the (state, stride) its derivative reads
    internal: bool = False          # a let that is not a signal (a term of the mechanics' equations)
    sampled: tuple | None = None    # a sampled state's: (its period param, its next let)
    decl_unit: str = ""             # the unit its declaration is written in ("pps/nA", "ms"); else unit
    decl_scale: float = 1.0         # SI value of one decl_unit: shown = SI / decl_scale

@dataclass
class Experiment:
    name: str
    base: str | None
    duration: float
    sample: float
    sets: list            # [(param name, element or None: all, SI value)]
    binds: dict           # input name -> Expr
    record: list          # signal names

@dataclass
class Optimisation:
    """An optimise block, resolved: what varies, within what, towards what."""

    name: str
    vary: list            # [(param name, lo, hi)] SI
    objective: str        # mre, integral, max, final, fit
    experiment: str | None
    signal: str | None    # the recorded signal: optimise.NAME, or the fitted one
    data: tuple           # fit: (t list, value list)
    pade: int
    algorithm: str
    maxeval: int
    maxtime: float
    seed: int
    starts: int
    constraint: tuple | None  # (signal or None: the MRE, sign, bound): sign*(value - bound) < 0

@dataclass
class IRModel:
    name: str
    title: str
    file: str
    params: list = field(default_factory=list)   # dependency order
    states: list = field(default_factory=list)
    inputs: list = field(default_factory=list)
    lets: list = field(default_factory=list)     # dependency order
    deriv_lets: list = field(default_factory=list)  # names of the lets x' needs, in order
    declared_outputs: list = field(default_factory=list)  # signal names
    experiments: list = field(default_factory=list)
    tables: list = field(default_factory=list)
    delays: list = field(default_factory=list)
    tf_rest: list = field(default_factory=list)  # (first state name, input u, D(0)) per tf()
    optimisations: list = field(default_factory=list)
    def sizes(self, quantities) -> int:
        """How many values quantities (or delays) hold: an array counts its elements."""
        return sum(q.size or 1 for q in quantities)

    @property
    def n_delay(self) -> int:
        """The runtime's delays: one per element of an array's."""
        return self.sizes(self.delays)

    def signal_indices(self, names) -> list:
        """The runtime's signal indices of names: an array's name gives
        each of its elements, pool[3].x one."""
        by_name = {q.name: q for q in self.signals}
        out = []
        for n in names:
            base, k = ast.split_element(n)
            q = by_name[base]
            out += [q.signal + k * q.stride] if k is not None else \
                [q.signal + j * q.stride for j in range(q.size or 1)]
        return out

    @property
    def signals(self) -> list:
        """States, inputs, lets (not the internal ones): the order of nm_model.signals."""
        return self.states + self.inputs + [q for q in self.lets if not q.internal]

    @property
    def sampled(self) -> list:
        """The sampled states, in state order."""
        return [q for q in self.states if q.sampled]

    @property
    def quantities(self) -> list:
        """Params, states, inputs and every let: all that generated code names."""
        return self.params + self.states + self.inputs + self.lets
