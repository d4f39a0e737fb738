"""A safe arithmetic expression language for grey-box models (no Python ``eval``).

An expression is parsed by :func:`ast.parse` in ``eval`` mode and every node is checked
against a whitelist: numbers, names (parameters and the constants ``pi`` and ``e``), the
operators ``+ - * / **`` (``^`` is accepted as a power too) and unary ``+ -``, parentheses, and
calls of the functions in :data:`FUNCTIONS` with positional arguments. Anything else (attribute
access, subscripts, comparisons, keywords, lambdas, strings ...) is refused, so an expression
can only compute a number from the parameters. The checked tree is compiled into nested
closures, evaluated for each parameter vector.
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Callable

from sysdiag.errors import InputDataError

#: Functions an expression may call, with their number of arguments.
FUNCTIONS: dict[str, tuple[Callable, int]] = {
    "sin": (math.sin, 1),
    "cos": (math.cos, 1),
    "tan": (math.tan, 1),
    "exp": (math.exp, 1),
    "log": (math.log, 1),
    "log10": (math.log10, 1),
    "sqrt": (math.sqrt, 1),
    "abs": (abs, 1),
    "tanh": (math.tanh, 1),
    "atan": (math.atan, 1),
    "min": (min, 2),
    "max": (max, 2),
}
CONSTANTS = {"pi": math.pi, "e": math.e}
_BINARY = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_UNARY = {ast.UAdd: operator.pos, ast.USub: operator.neg}
#: Longest expression accepted.
MAX_LENGTH = 2000


class Expression:
    """A checked expression: :meth:`names` it uses and :meth:`evaluate` for given values.

    Parameters
    ----------
    text : str or float
        The expression (a number is a constant expression).
    allowed : iterable of str
        The parameter names it may use.
    where : str
        Where it was written (``identify.model.A[1][2]``), named in errors.

    Raises
    ------
    InputDataError
        A syntax error, a name that is not a parameter (the message names it and suggests the
        closest parameter), a construct outside the language, or a function called with the
        wrong number of arguments.
    """

    def __init__(self, text, allowed, where: str = "expression"):
        self.where = where
        self.text = str(text)
        allowed = set(allowed)
        if len(self.text) > MAX_LENGTH:
            raise InputDataError(f"{where}: expression longer than {MAX_LENGTH} characters")
        source = self.text.replace("^", "**")
        try:
            tree = ast.parse(source.strip(), mode="eval")
        except SyntaxError as exc:
            raise InputDataError(
                f"{where}: '{self.text}' is not a valid expression ({exc.msg})"
            ) from None
        self._names: set[str] = set()
        self._fn = self._compile(tree.body, allowed)

    @property
    def names(self) -> set[str]:
        """Parameter names used."""
        return set(self._names)

    def evaluate(self, values: dict[str, float]) -> float:
        """The expression's value for the parameter values ``values`` (name -> value).

        Raises
        ------
        InputDataError
            A math domain error or division by zero at these values (naming the expression).
        """
        try:
            return float(self._fn(values))
        except (ZeroDivisionError, ValueError, OverflowError) as exc:
            raise InputDataError(
                f"{self.where}: '{self.text}' cannot be evaluated ({exc})"
            ) from None

    def _fail(self, what: str) -> InputDataError:
        return InputDataError(f"{self.where}: {what} in '{self.text}'")

    def _compile(self, node: ast.AST, allowed: set[str]) -> Callable:
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, int | float):
                raise self._fail(f"the constant {node.value!r} is not a number")
            value = float(node.value)
            return lambda v: value
        if isinstance(node, ast.Name):
            name = node.id
            if name in allowed:
                self._names.add(name)
                return lambda v: v[name]
            if name in CONSTANTS:
                value = CONSTANTS[name]
                return lambda v: value
            raise self._fail(f"unknown name '{name}'{_suggest(name, allowed)}")
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            op = _BINARY[type(node.op)]
            left, right = self._compile(node.left, allowed), self._compile(node.right, allowed)
            return lambda v: op(left(v), right(v))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            op = _UNARY[type(node.op)]
            arg = self._compile(node.operand, allowed)
            return lambda v: op(arg(v))
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                name = node.func.id if isinstance(node.func, ast.Name) else "?"
                raise self._fail(
                    f"unknown function '{name}' (known: {', '.join(sorted(FUNCTIONS))})"
                )
            if node.keywords:
                raise self._fail("keyword arguments are not allowed")
            fn, nargs = FUNCTIONS[node.func.id]
            if len(node.args) != nargs:
                raise self._fail(f"{node.func.id} takes {nargs} argument(s)")
            args = [self._compile(a, allowed) for a in node.args]
            return lambda v: fn(*(a(v) for a in args))
        raise self._fail(f"'{type(node).__name__}' is not allowed (arithmetic only)")


def _suggest(name: str, allowed: set[str]) -> str:
    import difflib

    close = difflib.get_close_matches(name, sorted(allowed), n=1)
    return f" (did you mean '{close[0]}'?)" if close else " (not a parameter)"
