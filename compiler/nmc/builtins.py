"""The language's built-in functions, stimuli and names: one table that the
checker (arity, units) and the C emitter (what to call) both read."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Builtin:
    name: str
    min_args: int
    max_args: int
    rule: str        # how units propagate: see check.py's _call_dim
    c_name: str      # C function the emitter calls
    stimulus: bool = False  # a function of t with breakpoints
    keywords: tuple = ()    # named arguments it accepts


_MATH_1 = {
    "exp": "exp", "log": "log", "sin": "sin", "cos": "cos", "tan": "tan",
    "asin": "asin", "acos": "acos", "atan": "atan", "sinh": "sinh",
    "cosh": "cosh", "tanh": "tanh",
}

BUILTINS: dict[str, Builtin] = {n: Builtin(n, 1, 1, "dimensionless", c) for n, c in _MATH_1.items()}
BUILTINS.update({
    "sqrt": Builtin("sqrt", 1, 1, "sqrt", "sqrt"),
    "abs": Builtin("abs", 1, 1, "same", "fabs"),
    "sign": Builtin("sign", 1, 1, "sign", "nm_sign_"),
    "min": Builtin("min", 1, 2, "same", "fmin"),    # one argument: an array's least
    "max": Builtin("max", 1, 2, "same", "fmax"),
    "sum": Builtin("sum", 1, 1, "same", "nm_sum_"),   # of an array (shapes.py)
    "mean": Builtin("mean", 1, 1, "same", "nm_mean_"),
    "clamp": Builtin("clamp", 3, 3, "same", "nm_clamp_"),
    "atan2": Builtin("atan2", 2, 2, "atan2", "atan2"),
    "pow": Builtin("pow", 2, 2, "pow", "pow"),
    # the regularised incomplete gamma functions P(a, x) and Q(a, x) = 1 - P
    "gammainc": Builtin("gammainc", 2, 2, "dimensionless", "nm_gammainc"),
    "gammaincc": Builtin("gammaincc", 2, 2, "dimensionless", "nm_gammaincc"),
    "gammaincinv": Builtin("gammaincinv", 2, 2, "dimensionless", "nm_gammaincinv"),  # x: P(a, x) = p
    "step": Builtin("step", 2, 2, "step", "nm_step", True),
    "pulse": Builtin("pulse", 3, 3, "pulse", "nm_pulse", True),
    "ramp": Builtin("ramp", 4, 4, "ramp", "nm_ramp", True),
    "sine": Builtin("sine", 2, 3, "sine", "nm_sine", True),
    "noise": Builtin("noise", 3, 3, "noise", "nm_noise", True),
    "table": Builtin("table", 2, 2, "table", "nm_table_at", True),
    "delay": Builtin("delay", 2, 2, "delay", "nm_delayed", keywords=("history",)),
    "tf": Builtin("tf", 2, 2, "tf", ""),  # realised as states by the lowering
})

# Names with a fixed meaning; a declaration may not shadow them.
BUILTIN_NAMES = {"t": "time", "pi": "the constant pi"}

RESERVED = set(BUILTINS) | set(BUILTIN_NAMES)

# The stimuli with corners (sine has none): next_break lowers to them.
CORNERED = ("step", "pulse", "ramp", "noise")

# Stimulus arguments that are times or other run constants, by position:
# they fix the breakpoints, so they may depend only on params and consts.
STATIC_ARGS = {"step": (0,), "pulse": (0, 1), "ramp": (0, 1), "sine": (), "noise": (1, 2),
               "table": (), "delay": (1,), "tf": (0,)}
