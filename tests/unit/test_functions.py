"""Time functions: values, exact derivatives (checked by central differences), parser, errors."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mecano_py.functions import (
    DEFAULT_RAMP,
    FUNCTION_KINDS,
    MAX_DEPTH,
    ConstantFunction,
    ExpressionFunction,
    FunctionError,
    PiecewiseFunction,
    RampFunction,
    TableFunction,
    TimeFunction,
    parse_expression,
    parse_function,
    to_text,
)

EPS = np.finfo(float).eps


def expr(text: str, **constants: float) -> ExpressionFunction:
    return ExpressionFunction(text, constants)


def check_derivatives(f: TimeFunction, ts: np.ndarray, h: float = 1e-4) -> None:
    """Compare rate and acceleration with central differences of value and rate.

    The central difference of g has truncation error h^2/6 |g'''| plus rounding about
    eps |g| / h; g''' is estimated from the (exact) derivatives themselves, by differences.
    A factor 10 covers the estimate of g''' and the spread of g over [t - h, t + h].
    """
    ts = np.asarray(ts, dtype=float)
    v = lambda t: f.value(t)  # noqa: E731
    r = lambda t: f.rate(t)  # noqa: E731
    a = lambda t: f.acceleration(t)  # noqa: E731
    fd_rate = (v(ts + h) - v(ts - h)) / (2 * h)
    f3 = (a(ts + h) - a(ts - h)) / (2 * h)                      # ~ f'''
    tol1 = 10 * (h**2 / 6 * np.abs(f3) + EPS * np.abs(v(ts)) / h) + 1e-12
    np.testing.assert_array_less(np.abs(fd_rate - r(ts)), tol1)
    fd_acc = (r(ts + h) - r(ts - h)) / (2 * h)
    f4 = (a(ts + h) - 2 * a(ts) + a(ts - h)) / h**2             # ~ f''''
    tol2 = 10 * (h**2 / 6 * np.abs(f4) + EPS * np.abs(r(ts)) / h) + 1e-12
    np.testing.assert_array_less(np.abs(fd_acc - a(ts)), tol2)


# ---------------------------------------------------------------------------------------------
# registry, constant, table, ramp
# ---------------------------------------------------------------------------------------------

def test_registry_has_every_kind() -> None:
    assert set(FUNCTION_KINDS) == {"constant", "table", "ramp", "expression", "piecewise"}
    assert FUNCTION_KINDS["table"] is TableFunction
    assert FUNCTION_KINDS["piecewise"] is PiecewiseFunction


def test_constant() -> None:
    f = parse_function({"constant": 2.0}, name="c")
    assert isinstance(f, ConstantFunction)
    assert f(3.0) == 2.0 and f.rate(3.0) == 0.0 and f.acceleration(3.0) == 0.0
    assert f.value(np.zeros((2, 3))).shape == (2, 3)
    assert "constant 2" in f.describe()


def test_default_ramp_is_t() -> None:
    assert DEFAULT_RAMP(0.25) == 0.25
    assert DEFAULT_RAMP.rate(7.0) == 1.0
    assert DEFAULT_RAMP.acceleration(7.0) == 0.0


def test_table_interpolates_and_extrapolates_constant() -> None:
    f = parse_function({"table": [[0, 0], [1, 2], [3, 2], [4, 0]]}, name="tab")
    t = np.array([-1.0, 0.0, 0.5, 1.0, 2.0, 3.0, 3.5, 4.0, 5.0])
    np.testing.assert_allclose(f.value(t), [0, 0, 1, 2, 2, 2, 1, 0, 0])
    # right-side slope at breakpoints, 0 outside
    np.testing.assert_allclose(f.rate(t), [0, 2, 2, 0, 0, -2, -2, 0, 0])
    np.testing.assert_allclose(f.acceleration(t), 0.0)
    assert isinstance(f(0.5), float)


def test_table_single_point_is_constant() -> None:
    f = TableFunction([[1.0, 3.0]])
    assert f(0.0) == 3.0 and f.rate(5.0) == 0.0


@pytest.mark.parametrize("spec, fragment", [
    ({"table": [[0, 0], [0, 1]]}, "strictly increasing"),
    ({"table": [[0, 0], [1]]}, "pair"),
    ({"table": []}, "list of [t, f] pairs"),
    ({"table": [[0, True]]}, "expected a number"),
    ({"table": [[0, float("nan")]]}, "finite"),
])
def test_table_errors(spec: dict, fragment: str) -> None:
    with pytest.raises(FunctionError, match=re.escape(fragment)):
        parse_function(spec, name="x")


def test_ramp_defaults_and_values() -> None:
    f = parse_function({"ramp": None}, name="r")
    assert isinstance(f, RampFunction)
    assert f(-1.0) == 0.0 and f(0.5) == 0.5 and f(2.0) == 1.0
    g = parse_function({"ramp": {"start": 1, "end": 3, "from": 2, "to": 6}}, name="r")
    np.testing.assert_allclose(g.value([0, 1, 2, 3, 4]), [2, 2, 4, 6, 6])
    np.testing.assert_allclose(g.rate([0, 1, 2, 3, 4]), [0, 2, 2, 0, 0])
    with pytest.raises(FunctionError, match="greater than"):
        parse_function({"ramp": {"start": 1, "end": 1}}, name="r")
    with pytest.raises(FunctionError, match="unknown key `stop`"):
        parse_function({"ramp": {"stop": 1}}, name="r")


# ---------------------------------------------------------------------------------------------
# expressions: values, precedence, every operator and function
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("text, t, expected", [
    ("1", 0.0, 1.0),
    ("1.5", 0.0, 1.5),
    ("1e-3", 0.0, 1e-3),
    ("2.5E+2", 0.0, 250.0),
    (".5", 0.0, 0.5),
    ("t", 3.0, 3.0),
    ("pi", 0.0, math.pi),
    ("1 + 2 * 3", 0.0, 7.0),
    ("(1 + 2) * 3", 0.0, 9.0),
    ("8 / 4 / 2", 0.0, 1.0),          # left-associative
    ("8 - 4 - 2", 0.0, 2.0),
    ("2 ^ 3 ^ 2", 0.0, 512.0),        # right-associative
    ("-t^2", 3.0, -9.0),              # ^ binds tighter than unary minus
    ("-2^2", 0.0, -4.0),
    ("2^-1", 0.0, 0.5),
    ("(-2)^2", 0.0, 4.0),
    ("2 * -t", 3.0, -6.0),
    ("t - -t", 3.0, 6.0),
    ("+t", 3.0, 3.0),
    ("-t * 2", 3.0, -6.0),
    ("2 * t^2 / 4", 2.0, 2.0),
    ("sin(pi / 2)", 0.0, 1.0),
    ("cos(0)", 0.0, 1.0),
    ("tan(pi / 4)", 0.0, 1.0),
    ("exp(1)", 0.0, math.e),
    ("log(exp(2))", 0.0, 2.0),
    ("sqrt(16)", 0.0, 4.0),
    ("abs(-t)", 3.0, 3.0),
    ("min(t, 1)", 3.0, 1.0),
    ("max(t, 1)", 3.0, 3.0),
    ("max(min(t, 2), -1)", 3.0, 2.0),
])
def test_expression_values(text: str, t: float, expected: float) -> None:
    assert expr(text)(t) == pytest.approx(expected, rel=1e-14, abs=1e-15)


def test_precedence_by_printing() -> None:
    assert to_text(parse_expression("-t^2")) == "-t^2"
    assert to_text(parse_expression("(-t)^2")) == "(-t)^2"
    assert to_text(parse_expression("1 + 2 * t ^ 2 ^ 3")) == "1 + 2 * t^2^3"
    assert to_text(parse_expression("(1 + 2) * t")) == "(1 + 2) * t"
    assert to_text(parse_expression("t - (t - 1)")) == "t - (t - 1)"


def test_constants_and_describe() -> None:
    f = parse_function({"expression": "omega * t - sin(omega*t)/omega",
                        "constants": {"omega": 6.28}}, name="spin")
    w = 6.28
    t = 0.3
    assert f(t) == pytest.approx(w * t - math.sin(w * t) / w, rel=1e-15)
    assert f.rate(t) == pytest.approx(w - math.cos(w * t), rel=1e-14)
    assert f.acceleration(t) == pytest.approx(w * math.sin(w * t), rel=1e-14)
    assert "omega = 6.28" in f.describe()
    assert f.name == "spin"


DERIVATIVE_CASES = [
    ("3 * t^2 - 2 * t + 1", [-2.0, 0.0, 1.5]),
    ("t^3 / (1 + t^2)", [-1.0, 0.3, 2.0]),
    ("sin(2 * t) * cos(t)", [0.1, 1.0, 2.5]),
    ("tan(t / 2)", [-1.0, 0.2, 1.0]),
    ("exp(-t^2)", [-1.0, 0.0, 0.7]),
    ("log(1 + t^2)", [-1.0, 0.5, 3.0]),
    ("sqrt(1 + t)", [0.0, 1.0, 5.0]),
    ("abs(t - 1) * t", [-1.0, 0.5, 2.0]),
    ("min(t^2, 2 - t)", [-3.0, 0.0, 0.5, 3.0]),
    ("max(sin(t), cos(t))", [0.1, 1.5, 3.0]),
    ("2^t", [-1.0, 0.0, 2.0]),
    ("t^t", [0.3, 1.0, 2.0]),
    ("(1 + t)^(sin(t))", [0.1, 1.0, 2.0]),
    ("t^-2", [0.5, 1.0, 3.0]),
    ("t^0.5", [0.5, 2.0]),
    ("-t^3 + pi * t", [-1.0, 1.0]),
    ("w * t - sin(w * t) / w", [0.0, 0.4, 1.1]),
]


@pytest.mark.parametrize("text, ts", DERIVATIVE_CASES)
def test_exact_derivatives_match_central_differences(text: str, ts: list[float]) -> None:
    check_derivatives(expr(text, w=6.28), np.array(ts))


def test_second_derivatives_closed_form() -> None:
    t = np.linspace(0.1, 2.0, 7)
    np.testing.assert_allclose(expr("t^3").acceleration(t), 6 * t, rtol=1e-14)
    np.testing.assert_allclose(expr("sin(3*t)").acceleration(t), -9 * np.sin(3 * t),
                               rtol=1e-13)
    np.testing.assert_allclose(expr("log(t)").acceleration(t), -1 / t**2, rtol=1e-13)
    np.testing.assert_allclose(expr("abs(t - 1)").rate(t), np.sign(t - 1))
    np.testing.assert_allclose(expr("abs(t - 1)").acceleration(t), 0.0)
    np.testing.assert_allclose(expr("min(t, 1)").rate(t), np.where(t <= 1, 1.0, 0.0))


def test_vectorisation_keeps_shape_and_type() -> None:
    f = expr("sin(t) + 1")
    assert isinstance(f(0.5), float)
    assert isinstance(f.rate(0.5), float)
    for shape in [(0,), (4,), (2, 3)]:
        t = np.ones(shape)
        for method in (f.value, f.rate, f.acceleration):
            assert method(t).shape == shape
    # a function constant in t still returns the shape of t
    assert expr("2 * pi").value(np.zeros(5)).shape == (5,)
    assert expr("2 * pi").rate(np.zeros((2, 2))).shape == (2, 2)
    np.testing.assert_allclose(f.value([0.0, 1.0]), [1.0, 1.0 + math.sin(1.0)])


def test_non_finite_evaluation_raises_function_error() -> None:
    with pytest.raises(FunctionError, match="not finite at t = -1"):
        expr("log(t)")(-1.0)
    with pytest.raises(FunctionError, match="rate is not finite"):
        expr("sqrt(t)").rate(0.0)
    with pytest.raises(FunctionError):
        expr("1 / t").value(np.array([1.0, 0.0]))


@pytest.mark.parametrize("text, fragment", [
    ("omga * t", "unknown name `omga` at column 1 (did you mean `omega`?); known: t, pi, omega"),
    ("2 * x", "unknown name `x` at column 5"),
    ("sin(t", "missing `)` to close `sin(` at column 1"),
    ("(t + 1", "missing `)` for the `(` at column 1"),
    ("t +", "unexpected end of expression"),
    ("t * * 2", "unexpected `*` at column 5"),
    ("2**t", "use ^ for powers"),
    ("2 t", "unexpected name `t` at column 3"),
    ("t $ 1", "unexpected character `$` at column 3"),
    ("", "empty expression"),
    ("min(t)", "`min` at column 1 takes 2 arguments, got 1"),
    ("sin(t, 1)", "`sin` at column 1 takes 1 argument, got 2"),
    ("sin()", "takes 1 argument, got 0"),
    ("foo(t)", "unknown function `foo(`"),
    ("omega(t)", "unknown name `omega(`"),
    ("sin", "needs its argument in parentheses"),
    ("1e999", "too large"),
    ("1.5.2", "unexpected number `.2` at column 4"),
    (")", "unexpected `)` at column 1"),
])
def test_expression_errors(text: str, fragment: str) -> None:
    with pytest.raises(FunctionError) as info:
        ExpressionFunction(text, {"omega": 1.0})
    assert fragment in str(info.value)
    assert isinstance(info.value, ValueError)


def test_depth_limit() -> None:
    ok = "sin(" * 20 + "t" + ")" * 20
    expr(ok).acceleration(0.3)
    with pytest.raises(FunctionError, match="nested too deeply"):
        ExpressionFunction("(" * 500 + "t" + ")" * 500)
    with pytest.raises(FunctionError, match="too long"):
        ExpressionFunction(" + ".join(["t"] * (MAX_DEPTH + 5)))


@pytest.mark.parametrize("spec, fragment, where", [
    ({"expression": "t", "constants": {"t": 1}}, "reserved", ("constants", "t")),
    ({"expression": "t", "constants": {"pi": 3}}, "reserved", ("constants", "pi")),
    ({"expression": "t", "constants": {"a": "x"}}, "expected a number", ("constants", "a")),
    ({"expression": "t", "constants": {"a": True}}, "expected a number", ("constants", "a")),
    ({"expression": ["t"]}, "as a string", ("expression",)),
    ({"expression": "t", "table": [[0, 0]]}, "only one of", ("table",)),
    ({"expresion": "t"}, "expected exactly one of", ()),
    ({"expression": "t", "until": 3}, "unknown key `until`", ("until",)),
    ({"table": [[0, 0]], "constants": {"a": 1}}, "unknown key `constants`", ("constants",)),
    ("t", "expected a mapping", ()),
])
def test_spec_errors(spec: object, fragment: str, where: tuple) -> None:
    with pytest.raises(FunctionError) as info:
        parse_function(spec, name="f")  # type: ignore[arg-type]
    assert fragment in info.value.message
    assert info.value.where == where


# ---------------------------------------------------------------------------------------------
# piecewise
# ---------------------------------------------------------------------------------------------

SPINUP = {
    "piecewise": [
        {"until": 15, "expression": "ws/Ts * (t^2/2 + (Ts/(2*pi))^2 * (cos(2*pi*t/Ts) - 1))"},
        {"expression": "ws * (t - Ts/2)"},
    ],
    "constants": {"ws": 4, "Ts": 15},
}


def test_piecewise_spinup_is_continuous_to_second_order() -> None:
    f = parse_function(SPINUP, name="spinup")
    for method, expected in [(f.value, 30.0), (f.rate, 4.0), (f.acceleration, 0.0)]:
        left, right = method(15.0 - 1e-9), method(15.0)
        assert right == pytest.approx(expected, abs=1e-12)
        assert left == pytest.approx(right, abs=1e-7)
    check_derivatives(f, np.array([1.0, 7.5, 14.0, 16.0, 30.0]))
    assert f.value(np.array([[0.0, 15.0], [20.0, 30.0]])).shape == (2, 2)
    np.testing.assert_allclose(f.value([20.0, 30.0]), [4 * 12.5, 4 * 22.5])


def test_piecewise_mixes_kinds_and_uses_later_piece_at_breakpoint() -> None:
    f = parse_function({"piecewise": [{"until": 1, "table": [[0, 0], [1, 1]]},
                                      {"until": 2, "constant": 5},
                                      {"expression": "a * t", "constants": {"a": 2}}],
                        "constants": {"a": 10}}, name="mix")
    np.testing.assert_allclose(f.value([0.5, 1.0, 1.5, 2.0, 3.0]), [0.5, 5, 5, 4, 6])
    np.testing.assert_allclose(f.rate([0.5, 1.0, 2.0]), [1, 0, 2])
    # an inactive piece that would be non-finite does not matter
    g = parse_function({"piecewise": [{"until": 1, "constant": 0},
                                      {"expression": "log(t)"}]}, name="g")
    np.testing.assert_allclose(g.value([-5.0, 0.0, math.e]), [0, 0, 1])


@pytest.mark.parametrize("pieces, fragment, where", [
    ([{"expression": "t"}, {"expression": "t"}], "needs `until`", ("piecewise", 0)),
    ([{"until": 1, "expression": "t"}], "last piece has no `until`", ("piecewise", 0, "until")),
    ([{"until": 2, "expression": "t"}, {"until": 1, "expression": "t"}, {"expression": "t"}],
     "must increase", ("piecewise", 1, "until")),
    ([{"until": 1, "expression": "t +"}, {"expression": "t"}], "unexpected end",
     ("piecewise", 0, "expression")),
    ([{"until": 1, "piecewise": []}, {"expression": "t"}], "not allowed here",
     ("piecewise", 0, "piecewise")),
    ([], "list of pieces", ("piecewise",)),
])
def test_piecewise_errors(pieces: list, fragment: str, where: tuple) -> None:
    with pytest.raises(FunctionError) as info:
        parse_function({"piecewise": pieces}, name="p")
    assert fragment in info.value.message
    assert info.value.where == where
    assert str(info.value).startswith(".".join(str(w) for w in where[:1]))


# ---------------------------------------------------------------------------------------------
# property: grammar-built expressions parse and evaluate finite values, or raise FunctionError
# ---------------------------------------------------------------------------------------------

numbers = st.one_of(
    st.integers(0, 1000).map(str),
    st.floats(0, 1e6, allow_nan=False).map(repr),
    st.sampled_from(["1e-3", ".5", "2.", "1E+2", "1e400", "0"]),
)
leaves = st.one_of(numbers, st.sampled_from(["t", "pi", "c", "t", "undefined"]))


def _combine(children: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    unary = children.map(lambda a: f"-{a}")
    binary = st.tuples(children, st.sampled_from(["+", "-", "*", "/", "^"]), children,
                       st.booleans()).map(
        lambda x: f"({x[0]} {x[1]} {x[2]})" if x[3] else f"{x[0]}{x[1]}{x[2]}")
    call1 = st.tuples(st.sampled_from(["sin", "cos", "tan", "exp", "log", "sqrt", "abs"]),
                      children).map(lambda x: f"{x[0]}({x[1]})")
    call2 = st.tuples(st.sampled_from(["min", "max", "sin"]), children, children).map(
        lambda x: f"{x[0]}({x[1]}, {x[2]})")
    return st.one_of(unary, binary, call1, call2, children.map(lambda a: f"({a})"))


grammar_expressions = st.recursive(leaves, _combine, max_leaves=12)
junk = st.text(alphabet="t0123456789.e+-*/^(), sinpcomaxl", max_size=30)


def _evaluates_or_function_error(text: str) -> None:
    try:
        f = ExpressionFunction(text, {"c": 0.75})
    except FunctionError:
        return
    for t in (0.0, 0.5, -1.3, 2.0):
        for method in (f.value, f.rate, f.acceleration):
            try:
                out = method(t)
            except FunctionError:
                continue
            assert isinstance(out, float) and math.isfinite(out)
    try:
        out = f.value(np.array([0.1, 1.0]))
    except FunctionError:
        return
    assert out.shape == (2,) and np.isfinite(out).all()


@settings(max_examples=300, deadline=None)
@given(grammar_expressions)
def test_random_grammar_expressions(text: str) -> None:
    _evaluates_or_function_error(text)


@settings(max_examples=300, deadline=None)
@given(junk)
def test_random_junk_never_crashes(text: str) -> None:
    _evaluates_or_function_error(text)
