"""Time functions f(t): tables, ramps, constants, safe expressions and piecewise combinations.

Every function gives its value and its exact first and second time derivatives, for a float
(returns a float) or a numpy array (returns an array of the same shape). Expressions are
parsed by a small tokenizer and recursive-descent parser into an AST, evaluated with numpy and
differentiated symbolically; nothing is ever passed to ``eval``.

Kinds are registered in :data:`FUNCTION_KINDS`, keyed by the deck's name for them, by the
:func:`register_kind` decorator where each kind is defined.
"""

from __future__ import annotations

import math
import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

if TYPE_CHECKING:   # annotations only: numpy.typing costs ~5 ms at import
    from numpy.typing import ArrayLike, NDArray

from mecano_py.errors import MecanoError

__all__ = [
    "DEFAULT_RAMP",
    "FUNCTION_KINDS",
    "ConstantFunction",
    "ExpressionFunction",
    "FunctionError",
    "PiecewiseFunction",
    "RampFunction",
    "TableFunction",
    "TimeFunction",
    "parse_expression",
    "parse_function",
    "register_kind",
]

Where = tuple[str | int, ...]


class FunctionError(MecanoError, ValueError):
    """A bad function spec or expression, or a non-finite evaluation.

    ``where`` is the location inside the spec (``("piecewise", 1, "expression")``) so the deck
    parser can point at the right YAML line; ``message`` is the bare sentence.
    """

    exit_code = 2

    def __init__(self, message: str, *, where: Where = ()) -> None:
        self.message = message
        self.where = tuple(where)
        super().__init__(self.__str__())

    def __str__(self) -> str:
        if not self.where:
            return self.message
        return f"{format_where(self.where)}: {self.message}"

    def inside(self, *prefix: str | int) -> FunctionError:
        """The same error, located ``prefix`` deeper in an enclosing spec."""
        return FunctionError(self.message, where=(*prefix, *self.where))


def format_where(where: Where) -> str:
    """``("piecewise", 1, "expression")`` -> ``piecewise[1].expression``."""
    out = ""
    for part in where:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


# ----------------------------------------------------------------------------------------------
# Base class and registry
# ----------------------------------------------------------------------------------------------

class TimeFunction(ABC):
    """f(t) with exact first and second derivatives; floats in, floats out; arrays keep shape."""

    kind: ClassVar[str] = ""
    #: spec keys accepted next to the kind key (e.g. ``constants`` for expressions)
    options: ClassVar[tuple[str, ...]] = ()

    def __init__(self, *, name: str = "") -> None:
        self.name = name

    # -- to implement: take a float ndarray, return something broadcastable to its shape --
    @abstractmethod
    def _value(self, t: NDArray[np.float64]) -> ArrayLike: ...

    @abstractmethod
    def _rate(self, t: NDArray[np.float64]) -> ArrayLike: ...

    @abstractmethod
    def _acceleration(self, t: NDArray[np.float64]) -> ArrayLike: ...

    @abstractmethod
    def describe(self) -> str:
        """One line saying what the function is, for logs and output metadata."""

    @classmethod
    def from_spec(cls, body: Any, spec: Mapping[str, Any], *, name: str,
                  constants: Mapping[str, float]) -> TimeFunction:
        """Build from the deck spec; ``body`` is ``spec[cls.kind]``."""
        raise NotImplementedError

    # -- public API --
    def value(self, t: ArrayLike) -> Any:
        """f(t)."""
        return self._finish(t, self._value, "value")

    def rate(self, t: ArrayLike) -> Any:
        """df/dt, exact."""
        return self._finish(t, self._rate, "rate")

    def acceleration(self, t: ArrayLike) -> Any:
        """d2f/dt2, exact."""
        return self._finish(t, self._acceleration, "acceleration")

    __call__ = value

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r}: {self.describe()}>"

    def _finish(self, t: ArrayLike, kernel: Callable[[NDArray[np.float64]], ArrayLike],
                what: str) -> Any:
        ta = np.asarray(t, dtype=float)
        with np.errstate(all="ignore"):
            out = np.asarray(kernel(ta), dtype=float)
        if ta.ndim == 0 and out.ndim == 0:     # one time, one value: no array checks
            value = float(out)
            if math.isfinite(value):
                return value
        out = np.broadcast_to(out, ta.shape)
        finite = np.isfinite(out)
        if not finite.all():
            bad = float(ta.reshape(-1)[int(np.argmin(finite.reshape(-1)))]) if ta.size else 0.0
            label = f"function `{self.name}`" if self.name else "function"
            raise FunctionError(f"{label}: {what} is not finite at t = {bad:g} "
                                f"({self.describe()})")
        if ta.ndim == 0:
            return float(out)
        return np.array(out)


FUNCTION_KINDS: dict[str, type[TimeFunction]] = {}


def register_kind(cls: type[TimeFunction]) -> type[TimeFunction]:
    """Class decorator: make ``cls`` available in decks under ``cls.kind``."""
    FUNCTION_KINDS[cls.kind] = cls
    return cls


def parse_function(spec: Mapping[str, Any], *, name: str) -> TimeFunction:
    """Build a function from its deck spec (``{"table": [[0, 0], [1, 1]]}``, ...).

    Raises :class:`FunctionError` for any problem in the spec.
    """
    return _parse(spec, name=name, constants={})


def _parse(spec: Any, *, name: str, constants: Mapping[str, float],
           kinds: Sequence[str] | None = None) -> TimeFunction:
    kinds = sorted(FUNCTION_KINDS) if kinds is None else list(kinds)
    if not isinstance(spec, Mapping):
        raise FunctionError(f"expected a mapping with one of: {', '.join(kinds)}; "
                            f"got {_show(spec)}")
    present = [k for k in spec if k in kinds]
    if len(present) != 1:
        if not present:
            other = [k for k in spec if k in FUNCTION_KINDS]
            if other:
                raise FunctionError(f"`{other[0]}` is not allowed here; valid: "
                                    f"{', '.join(kinds)}", where=(other[0],))
            raise FunctionError(f"expected exactly one of: {', '.join(kinds)}; got keys "
                                f"{', '.join(map(str, spec)) or 'none'}")
        raise FunctionError(f"give only one of {', '.join(present)}", where=(present[1],))
    kind = present[0]
    cls = FUNCTION_KINDS[kind]
    valid = (kind, *cls.options)
    for key in spec:
        if key not in valid:
            raise FunctionError(_unknown("key", key, valid), where=(key,))
    own: dict[str, float] = dict(constants)
    if "constants" in spec:
        own.update(_constants(spec["constants"]))
    return cls.from_spec(spec[kind], spec, name=name, constants=own)


def _unknown(what: str, key: Any, valid: Sequence[str]) -> str:
    import difflib  # only for a message: not at start-up

    close = difflib.get_close_matches(str(key), list(valid), n=1)
    hint = f" (did you mean `{close[0]}`?)" if close else ""
    return f"unknown {what} `{key}`{hint}; valid: {', '.join(valid)}"


def _show(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)}" if value else "an empty list"
    return f"`{value}`"


def _number(value: Any, where: Where = ()) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise FunctionError(f"expected a number, got {_show(value)}", where=where)
    try:
        out = float(value)
    except OverflowError:
        out = math.inf
    if not math.isfinite(out):
        raise FunctionError(f"expected a finite number, got {_show(value)}", where=where)
    return out


_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z_0-9]*\Z")


def _constants(spec: Any) -> dict[str, float]:
    if spec is None:
        return {}
    if not isinstance(spec, Mapping):
        raise FunctionError(f"expected a mapping of names to numbers, got {_show(spec)}",
                            where=("constants",))
    out: dict[str, float] = {}
    for key, value in spec.items():
        where: Where = ("constants", str(key))
        if not isinstance(key, str) or not _NAME_RE.match(key):
            raise FunctionError(f"constant name `{key}` must be letters, digits and `_`, "
                                "starting with a letter", where=where)
        if key in _RESERVED:
            raise FunctionError(f"`{key}` is reserved and cannot be a constant", where=where)
        out[key] = _number(value, where)
    return out


# ----------------------------------------------------------------------------------------------
# Constant, table, ramp
# ----------------------------------------------------------------------------------------------

@register_kind
class ConstantFunction(TimeFunction):
    """f(t) = c."""

    kind = "constant"

    def __init__(self, c: float, *, name: str = "") -> None:
        super().__init__(name=name)
        self.c = float(c)

    def _value(self, t: NDArray[np.float64]) -> ArrayLike:
        return self.c

    def _rate(self, t: NDArray[np.float64]) -> ArrayLike:
        return 0.0

    def _acceleration(self, t: NDArray[np.float64]) -> ArrayLike:
        return 0.0

    def describe(self) -> str:
        return f"constant {self.c:g}"

    @classmethod
    def from_spec(cls, body: Any, spec: Mapping[str, Any], *, name: str,
                  constants: Mapping[str, float]) -> TimeFunction:
        return cls(_number(body, (cls.kind,)), name=name)


@register_kind
class TableFunction(TimeFunction):
    """Linear interpolation in ``[[t0, f0], [t1, f1], ...]``, constant beyond the ends.

    The rate is piecewise constant (right-side slope at a breakpoint, 0 outside), the
    acceleration is 0.
    """

    kind = "table"

    def __init__(self, points: ArrayLike, *, name: str = "") -> None:
        super().__init__(name=name)
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1:
            raise FunctionError(f"expected (n, 2) points with n >= 1, got shape {pts.shape}")
        if not np.isfinite(pts).all():
            raise FunctionError("table values must be finite")
        if np.any(np.diff(pts[:, 0]) <= 0):
            i = int(np.argmax(np.diff(pts[:, 0]) <= 0)) + 1
            raise FunctionError(f"times must be strictly increasing: t[{i}] = {pts[i, 0]:g} "
                                f"after {pts[i - 1, 0]:g}", where=(i,))
        self.t = pts[:, 0].copy()
        self.f = pts[:, 1].copy()
        self.slopes = np.diff(self.f) / np.diff(self.t)

    def _value(self, t: NDArray[np.float64]) -> ArrayLike:
        return np.interp(t, self.t, self.f)

    def _rate(self, t: NDArray[np.float64]) -> ArrayLike:
        if self.slopes.size == 0:
            return 0.0
        i = np.searchsorted(self.t, t, side="right") - 1
        inside = (i >= 0) & (i < self.slopes.size)
        return np.where(inside, self.slopes[np.clip(i, 0, self.slopes.size - 1)], 0.0)

    def _acceleration(self, t: NDArray[np.float64]) -> ArrayLike:
        return 0.0

    def describe(self) -> str:
        pts = ", ".join(f"[{a:g}, {b:g}]" for a, b in zip(self.t[:4], self.f[:4], strict=True))
        more = ", ..." if self.t.size > 4 else ""
        return f"table [{pts}{more}] ({self.t.size} points)"

    @classmethod
    def from_spec(cls, body: Any, spec: Mapping[str, Any], *, name: str,
                  constants: Mapping[str, float]) -> TimeFunction:
        if not isinstance(body, (list, tuple)) or not body:
            raise FunctionError(f"expected a list of [t, f] pairs, got {_show(body)}",
                                where=(cls.kind,))
        pts = []
        for i, row in enumerate(body):
            if not isinstance(row, (list, tuple)) or len(row) != 2:
                raise FunctionError(f"expected a pair [t, f], got {_show(row)}",
                                    where=(cls.kind, i))
            pts.append([_number(row[0], (cls.kind, i, 0)), _number(row[1], (cls.kind, i, 1))])
        try:
            return cls(pts, name=name)
        except FunctionError as err:
            raise err.inside(cls.kind) from None


@register_kind
class RampFunction(TableFunction):
    """Linear from ``from`` at ``start`` to ``to`` at ``end``; constant outside."""

    kind = "ramp"
    _keys: ClassVar[dict[str, float]] = {"start": 0.0, "end": 1.0, "from": 0.0, "to": 1.0}

    def __init__(self, start: float = 0.0, end: float = 1.0, f0: float = 0.0, f1: float = 1.0,
                 *, name: str = "") -> None:
        if not end > start:
            raise FunctionError(f"`end` ({end:g}) must be greater than `start` ({start:g})",
                                where=("end",))
        super().__init__([[start, f0], [end, f1]], name=name)

    def describe(self) -> str:
        return (f"ramp from {self.f[0]:g} at t = {self.t[0]:g} to {self.f[1]:g} "
                f"at t = {self.t[1]:g}")

    @classmethod
    def from_spec(cls, body: Any, spec: Mapping[str, Any], *, name: str,
                  constants: Mapping[str, float]) -> TimeFunction:
        body = {} if body is None else body
        if not isinstance(body, Mapping):
            raise FunctionError(f"expected a mapping with keys {', '.join(cls._keys)}, "
                                f"got {_show(body)}", where=(cls.kind,))
        vals = dict(cls._keys)
        for key, value in body.items():
            if key not in cls._keys:
                raise FunctionError(_unknown("key", key, list(cls._keys)), where=(cls.kind, key))
            vals[key] = _number(value, (cls.kind, key))
        try:
            return cls(vals["start"], vals["end"], vals["from"], vals["to"], name=name)
        except FunctionError as err:
            raise err.inside(cls.kind) from None


# ----------------------------------------------------------------------------------------------
# Expressions: AST
# ----------------------------------------------------------------------------------------------

class Node:
    """AST node; ``has_t`` tells whether it depends on t (else its derivatives are 0)."""

    __slots__ = ("has_t",)
    has_t: bool


class Num(Node):
    __slots__ = ("value",)

    def __init__(self, value: float) -> None:
        self.value = float(value)
        self.has_t = False


class Const(Node):
    """A named constant (``omega``, ``pi``): a number that keeps its name for printing."""

    __slots__ = ("name", "value")

    def __init__(self, name: str, value: float) -> None:
        self.name = name
        self.value = float(value)
        self.has_t = False


class Var(Node):
    __slots__ = ()

    def __init__(self) -> None:
        self.has_t = True


class Neg(Node):
    __slots__ = ("arg",)

    def __init__(self, arg: Node) -> None:
        self.arg = arg
        self.has_t = arg.has_t


class Bin(Node):
    __slots__ = ("op", "left", "right")

    def __init__(self, op: str, left: Node, right: Node) -> None:
        self.op = op
        self.left = left
        self.right = right
        self.has_t = left.has_t or right.has_t


class Call(Node):
    __slots__ = ("func", "args")

    def __init__(self, func: str, args: tuple[Node, ...]) -> None:
        self.func = func
        self.args = args
        self.has_t = any(a.has_t for a in args)


class Select(Node):
    """``x if a <= b else y`` (op "min") or ``x if a >= b else y`` (op "max"): the derivative
    of min/max follows the active branch."""

    __slots__ = ("op", "a", "b", "x", "y")

    def __init__(self, op: str, a: Node, b: Node, x: Node, y: Node) -> None:
        self.op, self.a, self.b, self.x, self.y = op, a, b, x, y
        self.has_t = a.has_t or b.has_t or x.has_t or y.has_t


ZERO = Num(0.0)
ONE = Num(1.0)
TWO = Num(2.0)

#: user-visible functions and their arity; ``sign`` is internal (derivative of abs)
FUNCTIONS: dict[str, int] = {"sin": 1, "cos": 1, "tan": 1, "exp": 1, "log": 1, "sqrt": 1,
                             "abs": 1, "min": 2, "max": 2}
_UFUNCS: dict[str, Callable[..., Any]] = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
    "sqrt": np.sqrt, "abs": np.abs, "sign": np.sign, "min": np.minimum, "max": np.maximum,
}
_RESERVED = frozenset({"t", "pi", *FUNCTIONS, "sign"})
MAX_DEPTH = 60   # depth of the parsed tree: keeps evaluation and derivation far from Python's
#                   recursion limit (the second derivative's tree is about 3x deeper)


def _is_num(n: Node, v: float | None = None) -> bool:
    return isinstance(n, Num) and (v is None or n.value == v)


def _fold(f: Callable[..., Any], *vals: float) -> Num | None:
    with np.errstate(all="ignore"):
        r = float(f(*(np.float64(v) for v in vals)))
    return Num(r) if math.isfinite(r) else None


def _neg(a: Node) -> Node:
    if isinstance(a, Num):
        return Num(-a.value)
    if isinstance(a, Neg):
        return a.arg
    return Neg(a)


def _add(a: Node, b: Node) -> Node:
    if _is_num(a, 0.0):
        return b
    if _is_num(b, 0.0):
        return a
    if isinstance(a, Num) and isinstance(b, Num):
        return _fold(np.add, a.value, b.value) or Bin("+", a, b)
    if isinstance(b, Neg):
        return _sub(a, b.arg)
    return Bin("+", a, b)


def _sub(a: Node, b: Node) -> Node:
    if _is_num(b, 0.0):
        return a
    if _is_num(a, 0.0):
        return _neg(b)
    if isinstance(a, Num) and isinstance(b, Num):
        return _fold(np.subtract, a.value, b.value) or Bin("-", a, b)
    return Bin("-", a, b)


def _mul(a: Node, b: Node) -> Node:
    if _is_num(a, 0.0) or _is_num(b, 0.0):
        return ZERO
    if _is_num(a, 1.0):
        return b
    if _is_num(b, 1.0):
        return a
    if _is_num(a, -1.0):
        return _neg(b)
    if _is_num(b, -1.0):
        return _neg(a)
    if isinstance(a, Num) and isinstance(b, Num):
        return _fold(np.multiply, a.value, b.value) or Bin("*", a, b)
    return Bin("*", a, b)


def _div(a: Node, b: Node) -> Node:
    if _is_num(a, 0.0) and not _is_num(b, 0.0):
        return ZERO
    if _is_num(b, 1.0):
        return a
    if isinstance(a, Num) and isinstance(b, Num) and b.value != 0.0:
        return _fold(np.divide, a.value, b.value) or Bin("/", a, b)
    return Bin("/", a, b)


def _pow(a: Node, b: Node) -> Node:
    if _is_num(b, 1.0):
        return a
    if _is_num(b, 0.0):
        return ONE
    return Bin("^", a, b)


def _call(func: str, *args: Node) -> Node:
    return Call(func, args)


def derivative(node: Node) -> Node:
    """Exact d/dt of an expression AST (chain rule), lightly simplified."""
    return _Deriver().d(node)


class _Deriver:
    def __init__(self) -> None:
        self.memo: dict[int, Node] = {}

    def d(self, n: Node) -> Node:
        if not n.has_t:
            return ZERO
        key = id(n)
        if key not in self.memo:
            self.memo[key] = self._d(n)
        return self.memo[key]

    def _d(self, n: Node) -> Node:
        if isinstance(n, Var):
            return ONE
        if isinstance(n, Neg):
            return _neg(self.d(n.arg))
        if isinstance(n, Bin):
            a, b = n.left, n.right
            da, db = self.d(a), self.d(b)
            if n.op == "+":
                return _add(da, db)
            if n.op == "-":
                return _sub(da, db)
            if n.op == "*":
                return _add(_mul(da, b), _mul(a, db))
            if n.op == "/":
                return _sub(_div(da, b), _div(_mul(a, db), _pow(b, TWO)))
            if n.op == "^":
                if not b.has_t:        # c a^(c-1) a'
                    return _mul(_mul(b, _pow(a, _sub(b, ONE))), da)
                if not a.has_t:        # a^b log(a) b'
                    return _mul(_mul(n, _call("log", a)), db)
                # a^b = exp(b log a): a^b (b' log a + b a'/a)
                return _mul(n, _add(_mul(db, _call("log", a)), _div(_mul(b, da), a)))
        if isinstance(n, Call):
            f = n.func
            a = n.args[0]
            da = self.d(a)
            if f == "sin":
                return _mul(_call("cos", a), da)
            if f == "cos":
                return _neg(_mul(_call("sin", a), da))
            if f == "tan":
                return _div(da, _pow(_call("cos", a), TWO))
            if f == "exp":
                return _mul(n, da)
            if f == "log":
                return _div(da, a)
            if f == "sqrt":
                return _div(da, _mul(TWO, n))
            if f == "abs":
                return _mul(_call("sign", a), da)
            if f == "sign":
                return ZERO
            if f in ("min", "max"):
                b = n.args[1]
                return self._select(f, a, b, da, self.d(b))
        if isinstance(n, Select):
            return self._select(n.op, n.a, n.b, self.d(n.x), self.d(n.y))
        raise TypeError(f"cannot differentiate {type(n).__name__}")  # pragma: no cover

    @staticmethod
    def _select(op: str, a: Node, b: Node, x: Node, y: Node) -> Node:
        if _is_num(x, 0.0) and _is_num(y, 0.0):
            return ZERO
        return Select(op, a, b, x, y)


_BIN = {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide, "^": np.power}


_PROGRAMS: dict[int, tuple[Node, list]] = {}   # id(root) -> (root, its program), see _program


def _program(node: Node) -> list:
    """The AST as a list of operations in post-order (children first, each shared node once,
    as ``evaluate``'s memo has it): (0, value) a number, (1, None) t, (2, ufunc, argument
    slots), (3, op, slots of a, b, x, y) a select; the root is the last. Kept per root."""
    kept = _PROGRAMS.get(id(node))
    if kept is not None and kept[0] is node:
        return kept[1]
    ops: list = []
    slot: dict[int, int] = {}

    def visit(n: Node) -> int:
        key = id(n)
        if key in slot:
            return slot[key]
        if isinstance(n, (Num, Const)):
            op: tuple = (0, n.value)
        elif isinstance(n, Var):
            op = (1, None)
        elif isinstance(n, Neg):
            op = (2, np.negative, (visit(n.arg),))
        elif isinstance(n, Bin):
            left = visit(n.left)
            op = (2, _BIN[n.op], (left, visit(n.right)))
        elif isinstance(n, Call):
            op = (2, _UFUNCS[n.func], tuple(visit(a) for a in n.args))
        elif isinstance(n, Select):
            op = (3, n.op, (visit(n.a), visit(n.b), visit(n.x), visit(n.y)))
        else:  # pragma: no cover
            raise TypeError(type(n).__name__)
        slot[key] = len(ops)
        ops.append(op)
        return slot[key]

    visit(node)
    if len(_PROGRAMS) >= 256:
        _PROGRAMS.clear()
    _PROGRAMS[id(node)] = (node, ops)
    return ops


def evaluate(node: Node, t: ArrayLike) -> Any:
    """Evaluate an AST with numpy (no error checks: inf/nan propagate).

    Runs the AST's program (``_program``, made once per tree): the same ufunc calls on the
    same operands as a walk of the tree, without its per-node dispatch."""
    ta = np.asarray(t, dtype=float)
    ops = _program(node)
    vals: list = [None] * len(ops)
    with np.errstate(all="ignore"):
        for i, op in enumerate(ops):
            kind = op[0]
            if kind == 2:
                args = op[2]
                vals[i] = op[1](*[vals[j] for j in args]) if len(args) != 2 \
                    else op[1](vals[args[0]], vals[args[1]])
            elif kind == 0:
                vals[i] = op[1]
            elif kind == 1:
                vals[i] = ta
            else:
                a, b, x, y = (vals[j] for j in op[2])
                vals[i] = np.where(a <= b if op[1] == "min" else a >= b, x, y)
    return vals[-1]


def _evaluate_tree(node: Node, t: ArrayLike) -> Any:
    """``evaluate`` by a walk of the tree (the reference its program is tested against)."""
    memo: dict[int, Any] = {}
    ta = np.asarray(t, dtype=float)

    def ev(n: Node) -> Any:
        key = id(n)
        if key in memo:
            return memo[key]
        if isinstance(n, (Num, Const)):
            r: Any = n.value
        elif isinstance(n, Var):
            r = ta
        elif isinstance(n, Neg):
            r = np.negative(ev(n.arg))
        elif isinstance(n, Bin):
            r = _BIN[n.op](ev(n.left), ev(n.right))
        elif isinstance(n, Call):
            r = _UFUNCS[n.func](*(ev(a) for a in n.args))
        elif isinstance(n, Select):
            cond = ev(n.a) <= ev(n.b) if n.op == "min" else ev(n.a) >= ev(n.b)
            r = np.where(cond, ev(n.x), ev(n.y))
        else:  # pragma: no cover
            raise TypeError(type(n).__name__)
        memo[key] = r
        return r

    with np.errstate(all="ignore"):
        return ev(node)


_PREC = {"+": 1, "-": 1, "*": 2, "/": 2, "^": 4}


def to_text(node: Node) -> str:
    """Print an AST back in the expression language (parenthesised where needed)."""

    def fmt(n: Node, parent: int = 0) -> str:
        if isinstance(n, Num):
            s = repr(n.value) if n.value != int(n.value) or abs(n.value) >= 1e16 \
                else str(int(n.value))
            return f"({s})" if n.value < 0 and parent else s
        if isinstance(n, Const):
            return n.name
        if isinstance(n, Var):
            return "t"
        if isinstance(n, Neg):
            s = "-" + fmt(n.arg, 3)
            return f"({s})" if parent >= 2 else s
        if isinstance(n, Bin):
            p = _PREC[n.op]
            if n.op == "^":
                s = f"{fmt(n.left, p + 1)}^{fmt(n.right, p)}"
            else:
                s = f"{fmt(n.left, p)} {n.op} {fmt(n.right, p + 1)}"
            return f"({s})" if p < parent else s
        if isinstance(n, Call):
            return f"{n.func}({', '.join(fmt(a) for a in n.args)})"
        if isinstance(n, Select):
            cmp = "<=" if n.op == "min" else ">="
            return f"[{fmt(n.x)} if {fmt(n.a)} {cmp} {fmt(n.b)} else {fmt(n.y)}]"
        raise TypeError(type(n).__name__)  # pragma: no cover

    return fmt(node)


# ----------------------------------------------------------------------------------------------
# Expressions: tokenizer and recursive-descent parser
# ----------------------------------------------------------------------------------------------
#   expr    := term (("+" | "-") term)*
#   term    := unary (("*" | "/") unary)*
#   unary   := ("-" | "+") unary | power
#   power   := atom ("^" unary)?                 right-associative; -t^2 = -(t^2)
#   atom    := number | name | name "(" expr ("," expr)* ")" | "(" expr ")"

_TOKEN_RE = re.compile(
    r"(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z_0-9]*)"
    r"|(?P<op>[-+*/^(),])|(?P<space>\s+)"
)


class _Token:
    __slots__ = ("kind", "text", "col")

    def __init__(self, kind: str, text: str, col: int) -> None:
        self.kind, self.text, self.col = kind, text, col

    def show(self) -> str:
        what = {"num": "number", "name": "name", "op": ""}[self.kind]
        return f"{what} `{self.text}`".strip() + f" at column {self.col}"


def _tokenize(text: str) -> list[_Token]:
    tokens: list[_Token] = []
    pos = 0
    while pos < len(text):
        m = _TOKEN_RE.match(text, pos)
        if m is None:
            raise FunctionError(f"unexpected character `{text[pos]}` at column {pos + 1}")
        kind = m.lastgroup or ""
        if kind != "space":
            tokens.append(_Token(kind, m.group(), pos + 1))
        pos = m.end()
    return tokens


class _Parser:
    def __init__(self, text: str, constants: Mapping[str, float]) -> None:
        self.text = text
        self.constants = dict(constants)
        self.tokens = _tokenize(text)
        self.pos = 0
        self.depth = 0

    def peek(self) -> _Token | None:
        return self.tokens[self.pos] if self.pos < len(self.tokens) else None

    def peek_op(self, ops: str) -> str | None:
        tok = self.peek()
        if tok is not None and tok.kind == "op" and tok.text in ops:
            return tok.text
        return None

    def advance(self) -> _Token:
        tok = self.tokens[self.pos]
        self.pos += 1
        return tok

    def parse(self) -> Node:
        if not self.tokens:
            raise FunctionError("empty expression")
        node = self.expr()
        tok = self.peek()
        if tok is not None:
            raise FunctionError(f"unexpected {tok.show()}; expected an operator or the end")
        return node

    def expr(self) -> Node:
        node = self.term()
        while (op := self.peek_op("+-")) is not None:
            self.advance()
            node = Bin(op, node, self.term())
        return node

    def term(self) -> Node:
        node = self.unary()
        while (op := self.peek_op("*/")) is not None:
            self.advance()
            node = Bin(op, node, self.unary())
        return node

    def unary(self) -> Node:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            tok = self.peek()
            col = tok.col if tok else len(self.text)
            raise FunctionError(f"expression nested too deeply at column {col} "
                                f"(more than {MAX_DEPTH} levels)")
        try:
            op = self.peek_op("-+")
            if op is not None:
                self.advance()
                arg = self.unary()
                return _neg(arg) if op == "-" else arg
            return self.power()
        finally:
            self.depth -= 1

    def power(self) -> Node:
        base = self.atom()
        if self.peek_op("^"):
            self.advance()
            return Bin("^", base, self.unary())
        return base

    def atom(self) -> Node:
        tok = self.peek()
        if tok is None:
            raise FunctionError("unexpected end of expression; expected a number, a name or `(`")
        if tok.kind == "num":
            self.advance()
            value = float(tok.text)
            if not math.isfinite(value):
                raise FunctionError(f"number `{tok.text}` at column {tok.col} is too large")
            return Num(value)
        if tok.kind == "name":
            self.advance()
            if self.peek_op("("):
                return self.call(tok)
            return self.name(tok)
        if tok.text == "(":
            self.advance()
            node = self.expr()
            if not self.peek_op(")"):
                nxt = self.peek()
                found = nxt.show() if nxt else "the end"
                raise FunctionError(f"missing `)` for the `(` at column {tok.col}; "
                                    f"found {found}")
            self.advance()
            return node
        prev = self.tokens[self.pos - 1].text if self.pos else ""
        hint = " (use ^ for powers)" if tok.text == "*" and prev == "*" else ""
        raise FunctionError(f"unexpected {tok.show()}; expected a number, a name or `(`{hint}")

    def known(self) -> list[str]:
        return ["t", "pi", *self.constants]

    def name(self, tok: _Token) -> Node:
        if tok.text == "t":
            return Var()
        if tok.text in self.constants:
            return Const(tok.text, self.constants[tok.text])
        if tok.text == "pi":
            return Const("pi", math.pi)
        if tok.text in FUNCTIONS:
            raise FunctionError(f"function `{tok.text}` at column {tok.col} needs its "
                                f"argument in parentheses: {tok.text}(...)")
        known = self.known()
        import difflib  # only for a message: not at start-up

        close = difflib.get_close_matches(tok.text, known, n=1)
        hint = f" (did you mean `{close[0]}`?)" if close else ""
        raise FunctionError(f"unknown name `{tok.text}` at column {tok.col}{hint}; "
                            f"known: {', '.join(known)}")

    def call(self, tok: _Token) -> Node:
        func = tok.text
        if func not in FUNCTIONS:
            import difflib  # only for a message: not at start-up

            close = difflib.get_close_matches(func, list(FUNCTIONS), n=1)
            hint = f" (did you mean `{close[0]}`?)" if close else ""
            what = "name" if func in self.known() else "function"
            raise FunctionError(f"unknown {what} `{func}(` at column {tok.col}{hint}; "
                                f"functions: {', '.join(FUNCTIONS)}")
        self.advance()  # "("
        args: list[Node] = []
        if not self.peek_op(")"):
            args.append(self.expr())
            while self.peek_op(","):
                self.advance()
                args.append(self.expr())
        if not self.peek_op(")"):
            nxt = self.peek()
            found = nxt.show() if nxt else "the end"
            raise FunctionError(f"missing `)` to close `{func}(` at column {tok.col}; "
                                f"found {found}")
        self.advance()
        n = FUNCTIONS[func]
        if len(args) != n:
            raise FunctionError(f"function `{func}` at column {tok.col} takes {n} "
                                f"argument{'s' if n > 1 else ''}, got {len(args)}")
        return Call(func, tuple(args))


def tree_depth(node: Node) -> int:
    """Depth of an AST (computed without recursion)."""
    deepest = 0
    stack = [(node, 1)]
    while stack:
        n, d = stack.pop()
        deepest = max(deepest, d)
        if isinstance(n, Neg):
            kids: tuple[Node, ...] = (n.arg,)
        elif isinstance(n, Bin):
            kids = (n.left, n.right)
        elif isinstance(n, Call):
            kids = n.args
        elif isinstance(n, Select):
            kids = (n.a, n.b, n.x, n.y)
        else:
            kids = ()
        stack.extend((k, d + 1) for k in kids)
    return deepest


def parse_expression(text: str, constants: Mapping[str, float] | None = None) -> Node:
    """Parse ``text`` into an AST; names other than t, pi and ``constants`` are errors."""
    ast = _Parser(text, constants or {}).parse()
    depth = tree_depth(ast)
    if depth > MAX_DEPTH:
        raise FunctionError(f"expression too long or nested too deeply (tree depth {depth}, "
                            f"limit {MAX_DEPTH}); split it into piecewise parts or constants")
    return ast


@register_kind
class ExpressionFunction(TimeFunction):
    """A formula in t, e.g. ``"omega * t - sin(omega*t)/omega"``, with named constants."""

    kind = "expression"
    options = ("constants",)

    def __init__(self, text: str, constants: Mapping[str, float] | None = None, *,
                 name: str = "") -> None:
        super().__init__(name=name)
        self.text = text
        self.constants = dict(constants or {})
        self.ast = parse_expression(text, self.constants)
        self.d1 = derivative(self.ast)
        self.d2 = derivative(self.d1)

    def _value(self, t: NDArray[np.float64]) -> ArrayLike:
        return evaluate(self.ast, t)

    def _rate(self, t: NDArray[np.float64]) -> ArrayLike:
        return evaluate(self.d1, t)

    def _acceleration(self, t: NDArray[np.float64]) -> ArrayLike:
        return evaluate(self.d2, t)

    def describe(self) -> str:
        used = {k: v for k, v in self.constants.items() if re.search(rf"\b{k}\b", self.text)}
        consts = ", ".join(f"{k} = {v:g}" for k, v in used.items())
        return f"expression `{self.text}`" + (f" with {consts}" if consts else "")

    @classmethod
    def from_spec(cls, body: Any, spec: Mapping[str, Any], *, name: str,
                  constants: Mapping[str, float]) -> TimeFunction:
        if isinstance(body, (int, float)) and not isinstance(body, bool):
            body = repr(body)
        if not isinstance(body, str):
            raise FunctionError(f"expected the expression as a string, got {_show(body)}",
                                where=(cls.kind,))
        try:
            return cls(body, constants, name=name)
        except FunctionError as err:
            raise err.inside(cls.kind) from None


@register_kind
class PiecewiseFunction(TimeFunction):
    """Pieces in time order; piece k is active for until[k-1] <= t < until[k].

    At a breakpoint the later piece is used (like the table's right-side slope).
    """

    kind = "piecewise"
    options = ("constants",)
    piece_kinds: ClassVar[tuple[str, ...]] = ("expression", "table", "ramp", "constant")

    def __init__(self, pieces: Sequence[TimeFunction], until: Sequence[float], *,
                 name: str = "") -> None:
        super().__init__(name=name)
        if len(pieces) < 1 or len(until) != len(pieces) - 1:
            raise FunctionError("need n pieces and n - 1 `until` times")
        if np.any(np.diff(np.asarray(until, dtype=float)) <= 0):
            raise FunctionError("`until` times must be strictly increasing")
        self.pieces = list(pieces)
        self.until = np.asarray(until, dtype=float)

    def _eval(self, t: NDArray[np.float64], method: str) -> ArrayLike:
        flat = t.reshape(-1)
        which = np.searchsorted(self.until, flat, side="right")
        if flat.size == 1:   # one time (a drive, each step): its piece on it, no masks
            out = np.empty(1)
            out[:] = np.broadcast_to(getattr(self.pieces[int(which[0])], method)(flat), (1,))
            return out.reshape(t.shape)
        out = np.empty(flat.shape)
        for k in np.unique(which):
            mask = which == k
            sub = flat[mask]
            out[mask] = np.broadcast_to(getattr(self.pieces[k], method)(sub), sub.shape)
        return out.reshape(t.shape)

    def _value(self, t: NDArray[np.float64]) -> ArrayLike:
        return self._eval(t, "_value")

    def _rate(self, t: NDArray[np.float64]) -> ArrayLike:
        return self._eval(t, "_rate")

    def _acceleration(self, t: NDArray[np.float64]) -> ArrayLike:
        return self._eval(t, "_acceleration")

    def describe(self) -> str:
        parts = []
        for k, piece in enumerate(self.pieces):
            cond = f"t < {self.until[k]:g}" if k < len(self.until) else "after"
            parts.append(f"{cond}: {piece.describe()}")
        return "piecewise (" + "; ".join(parts) + ")"

    @classmethod
    def from_spec(cls, body: Any, spec: Mapping[str, Any], *, name: str,
                  constants: Mapping[str, float]) -> TimeFunction:
        if not isinstance(body, (list, tuple)) or not body:
            raise FunctionError(f"expected a list of pieces, got {_show(body)}",
                                where=(cls.kind,))
        pieces: list[TimeFunction] = []
        until: list[float] = []
        last = len(body) - 1
        for k, piece in enumerate(body):
            where: Where = (cls.kind, k)
            if not isinstance(piece, Mapping):
                raise FunctionError(f"expected a mapping, got {_show(piece)}", where=where)
            if k < last:
                if "until" not in piece:
                    raise FunctionError("every piece but the last needs `until`", where=where)
                u = _number(piece["until"], (*where, "until"))
                if until and u <= until[-1]:
                    raise FunctionError(f"`until` must increase: {u:g} after {until[-1]:g}",
                                        where=(*where, "until"))
                until.append(u)
            elif "until" in piece:
                raise FunctionError("the last piece has no `until` (it runs to the end)",
                                    where=(*where, "until"))
            rest = {key: v for key, v in piece.items() if key != "until"}
            try:
                pieces.append(_parse(rest, name=f"{name}[{k}]", constants=constants,
                                     kinds=cls.piece_kinds))
            except FunctionError as err:
                raise err.inside(*where) from None
        return cls(pieces, until, name=name)


DEFAULT_RAMP: TimeFunction = ExpressionFunction("t", name="default")
"""f(t) = t: the function of a load that names none (load factor = time)."""
