"""Drake symbolic expressions compiled into one numpy function over many points.

``compile_expressions(exprs, variables)`` walks the expressions' trees once (``Expression.Unapply``),
shares every repeated subtree, and writes straight-line numpy code whose inputs are the variables'
columns: evaluating it at K points costs a few array operations per node, where pydrake's
``Evaluate`` costs a Python call per node and point. Why: a small plant's mass matrix and bias,
differentiated symbolically, are a few hundred nodes, which numpy evaluates at every knot at once.

Only the elementary functions below are compiled; an expression with any other node
(``if_then_else``, ``floor``, an uninterpreted function) raises ``UnsupportedExpression``, and so does
a tree of more than ``max_nodes`` distinct nodes, so that a caller can keep another route.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

_UNARY = {
    "Sin": "np.sin",
    "Cos": "np.cos",
    "Tan": "np.tan",
    "Asin": "np.arcsin",
    "Acos": "np.arccos",
    "Atan": "np.arctan",
    "Sinh": "np.sinh",
    "Cosh": "np.cosh",
    "Tanh": "np.tanh",
    "Exp": "np.exp",
    "Log": "np.log",
    "Sqrt": "np.sqrt",
    "Abs": "np.abs",
}
_BINARY = {"Atan2": "np.arctan2", "Min": "np.minimum", "Max": "np.maximum"}


class UnsupportedExpression(ValueError):
    """An expression the compiler does not translate (a node kind it lacks, or too many nodes)."""


class _Writer:
    """Straight-line code for expression trees, one line per distinct node (hash-consed by its kind,
    constant and children's names, so a repeated subtree is written once)."""

    def __init__(self, names: dict, max_nodes: int):
        self.names = names  # Variable.get_id() -> the input column's name
        self.lines: list[str] = []
        self.seen: dict = {}  # the node's code -> its name
        self.max_nodes = max_nodes
        self.visits = 0  # pydrake shows no cell identity: a shared subtree is walked at each use

    def name_of(self, e) -> str:
        from pydrake.symbolic import ExpressionKind

        self.visits += 1
        if self.visits > 20 * self.max_nodes:
            raise UnsupportedExpression(f"more than {20 * self.max_nodes} nodes to walk")
        kind = e.get_kind()
        if kind == ExpressionKind.Constant:
            return repr(float(e.Evaluate()))
        if kind == ExpressionKind.Var:
            var = e.Unapply()[1][0]
            if var.get_id() not in self.names:
                raise UnsupportedExpression(f"variable {var.get_name()!r} is not an input")
            return self.names[var.get_id()]
        code = self._code(e, kind)
        name = self.seen.get(code)
        if name is None:
            name = self.seen[code] = f"t{len(self.lines)}"
            self.lines.append(f"    {name} = {code}")
            if len(self.lines) > self.max_nodes:
                raise UnsupportedExpression(f"more than {self.max_nodes} distinct nodes")
        return name

    def _code(self, e, kind) -> str:
        from pydrake.symbolic import ExpressionKind

        _, args = e.Unapply()
        label = kind.name
        if kind in (ExpressionKind.Add, ExpressionKind.Mul):
            const, terms = float(args[0]), [self.name_of(a) for a in args[1:]]
            op = " + " if kind == ExpressionKind.Add else " * "
            neutral = 0.0 if kind == ExpressionKind.Add else 1.0
            parts = ([] if const == neutral else [repr(const)]) + terms
            return op.join(parts)
        if kind == ExpressionKind.Div:
            return f"{self.name_of(args[0])} / {self.name_of(args[1])}"
        if kind == ExpressionKind.Pow:
            base, exponent = args
            b = self.name_of(base)
            if exponent.get_kind() == ExpressionKind.Constant:
                p = float(exponent.Evaluate())
                return f"{b} * {b}" if p == 2.0 else f"{b} ** {p!r}"
            return f"{b} ** {self.name_of(exponent)}"
        if label in _UNARY:
            return f"{_UNARY[label]}({self.name_of(args[0])})"
        if label in _BINARY:
            return f"{_BINARY[label]}({self.name_of(args[0])}, {self.name_of(args[1])})"
        raise UnsupportedExpression(f"expression node {label}")


def compile_expressions(
    exprs: Sequence, variables: Sequence, max_nodes: int = 20000
) -> Callable[[np.ndarray], np.ndarray]:
    """f(Z) with Z (K, len(variables)) -> (K, len(exprs)): the expressions at every row of Z.

    Raises UnsupportedExpression (before any evaluation) for a node kind it lacks or a tree of
    more than ``max_nodes`` distinct nodes."""
    names = {v.get_id(): f"z[:, {i}]" for i, v in enumerate(variables)}
    w = _Writer(names, max_nodes)
    outputs = [w.name_of(e) for e in exprs]
    body = "\n".join(w.lines)
    cols = ", ".join(outputs)
    src = f"def _f(z):\n{body}\n    return _stack([{cols}], z.shape[0])\n"
    scope = {"np": np, "_stack": _stack}
    exec(compile(src, "<escp_drake compiled expressions>", "exec"), scope)
    f = scope["_f"]
    f.num_nodes = len(w.lines)
    return f


def _stack(columns: list, rows: int) -> np.ndarray:
    """The columns (arrays of ``rows`` or scalars, for constant outputs) as one (rows, n) array."""
    out = np.empty((rows, len(columns)))
    for i, c in enumerate(columns):
        out[:, i] = c
    return out
