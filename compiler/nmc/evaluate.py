"""Evaluate expressions at compile time (consts, bounds, experiment values,
constant exponents), in SI, with Python's math."""
from __future__ import annotations

import math

from . import ast

_FUNCS = {
    "exp": math.exp, "log": math.log, "sin": math.sin, "cos": math.cos, "tan": math.tan,
    "asin": math.asin, "acos": math.acos, "atan": math.atan, "sinh": math.sinh,
    "cosh": math.cosh, "tanh": math.tanh, "sqrt": math.sqrt, "abs": abs,
    "sign": lambda x: (x > 0) - (x < 0), "min": min, "max": max,
    "clamp": lambda x, lo, hi: min(max(x, lo), hi), "atan2": math.atan2, "pow": math.pow,
}


class NotConstantError(Exception):
    """The expression depends on something only known at run time."""

    def __init__(self, node):
        super().__init__(getattr(node, "name", type(node).__name__))
        self.node = node


def evaluate(expr, env: dict) -> float:
    """Value of expr, with names looked up in env (name -> SI float).
    Raises NotConstantError on names not in env, on t and on stimuli;
    ArithmeticError/ValueError on a math domain error."""
    if isinstance(expr, ast.Num):
        return expr.value
    if isinstance(expr, ast.Ref):
        if expr.name == "pi":
            return math.pi
        if expr.name in env:
            return env[expr.name]
        raise NotConstantError(expr)
    if isinstance(expr, ast.Neg):
        return -evaluate(expr.operand, env)
    if isinstance(expr, ast.BinOp):
        a, b = evaluate(expr.left, env), evaluate(expr.right, env)
        if expr.op == "+":
            return a + b
        if expr.op == "-":
            return a - b
        if expr.op == "*":
            return a * b
        if expr.op == "/":
            return a / b
        return math.pow(a, b)
    if isinstance(expr, ast.Compare):
        a, b = evaluate(expr.left, env), evaluate(expr.right, env)
        return float({"<": a < b, "<=": a <= b, ">": a > b, ">=": a >= b,
                      "==": a == b, "!=": a != b}[expr.op])
    if isinstance(expr, ast.Logic):
        a = evaluate(expr.left, env) != 0
        if expr.op == "not":
            return float(not a)
        b = evaluate(expr.right, env) != 0
        return float(a and b if expr.op == "and" else a or b)
    if isinstance(expr, ast.If):
        return evaluate(expr.then if evaluate(expr.cond, env) != 0 else expr.other, env)
    if isinstance(expr, ast.Call) and expr.func in _FUNCS:
        return float(_FUNCS[expr.func](*(evaluate(a, env) for a in expr.args)))
    raise NotConstantError(expr)
