"""mecano_py._fastclass.dataclass against dataclasses.dataclass: the same classes, cheaper.

Each check builds one class body twice, once with each decorator, and compares what a user
can observe: the signature and doc, repr, ==, hash, the frozen errors, fields/asdict/replace,
pickling, __post_init__, __match_args__, and the errors at class creation. The project's own
classes made by it are checked to be dataclasses with the standard behaviour.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import pickle
from dataclasses import FrozenInstanceError, field

import numpy as np
import pytest

from mecano_py._fastclass import dataclass as fast


def _body(frozen_hashable: bool = False):
    """A fresh class body (a new class per call): defaults, a factory, a non-compared field."""
    class Body:
        """Documented."""

        name: str
        E: float
        G: float = 1.0
        geometry: tuple = () if frozen_hashable else field(default_factory=dict)
        tag: int = field(default=3, compare=False, repr=False)

        @property
        def twice(self) -> float:
            return 2 * self.E

    return Body


def _pair(**options):
    return (dataclasses.dataclass(_body(options.get("frozen", False)), **options),
            fast(_body(options.get("frozen", False)), **options))


@pytest.mark.parametrize("options", [{}, {"frozen": True}])
def test_signature_repr_eq_fields_match_the_standard_decorator(options):
    std, ours = _pair(**options)
    # __init__ is compiled when first looked up: through the class dict too (getattr_static)
    lazy = inspect.getattr_static(ours, "__init__")
    assert inspect.signature(lazy) == inspect.signature(std.__init__)
    assert inspect.signature(ours) == inspect.signature(std)
    assert inspect.getattr_static(ours, "__init__") is ours.__init__   # now the function
    assert ours.__doc__ == std.__doc__
    assert ours.__match_args__ == std.__match_args__
    assert repr(ours.__dataclass_params__) == repr(std.__dataclass_params__)
    assert [(f.name, f.type, f.compare, f.repr) for f in dataclasses.fields(ours)] == \
        [(f.name, f.type, f.compare, f.repr) for f in dataclasses.fields(std)]
    s, o = std("a", 2.0), ours("a", 2.0)
    assert repr(o).replace(ours.__qualname__, "X") == repr(s).replace(std.__qualname__, "X")
    assert o == ours("a", 2.0, tag=9)            # tag: compare=False
    assert o != ours("b", 2.0) and o != s        # another class: NotImplemented, then False
    assert dataclasses.asdict(o) == dataclasses.asdict(s)
    assert dataclasses.replace(o, E=3.0) == ours("a", 3.0)
    assert copy.deepcopy(o) == o and o.twice == 4.0
    for name in ("__init__", "__repr__", "__eq__"):
        assert getattr(ours, name).__qualname__ == f"{ours.__qualname__}.{name}"


def test_frozen_hash_and_errors_match():
    std, ours = _pair(frozen=True)
    s, o = std("a", 2.0, geometry=(1, 2)), ours("a", 2.0, geometry=(1, 2))
    assert hash(o) == hash(s) == hash(("a", 2.0, 1.0, (1, 2)))
    for obj in (s, o):
        with pytest.raises(FrozenInstanceError, match="cannot assign to field 'E'"):
            obj.E = 5.0
        with pytest.raises(FrozenInstanceError, match="cannot delete field 'E'"):
            del obj.E
        with pytest.raises(FrozenInstanceError, match="cannot assign to field 'other'"):
            obj.other = 1


def test_mutable_class_is_unhashable_and_assignable_like_the_standard_one():
    std, ours = _pair()
    assert std.__hash__ is None and ours.__hash__ is None
    o = ours("a", 2.0)
    o.E = 5.0
    assert o.E == 5.0
    assert o.geometry == {} and o.geometry is not ours("a", 2.0).geometry   # a new dict


def test_arrays_compare_like_generated_code():
    # tuple comparison as in the generated __eq__: the same object passes, equal arrays of
    # several values raise as they do with the standard decorator
    std, ours = _pair()
    a = np.arange(3.0)
    assert ours("a", 1.0, geometry=a) == ours("a", 1.0, geometry=a)
    for cls in (std, ours):
        with pytest.raises(ValueError, match="truth value"):
            _ = cls("a", 1.0, geometry=a) == cls("a", 1.0, geometry=a.copy())


def test_post_init_and_creation_errors():
    @fast
    class WithPost:
        x: float
        y: float = 0.0

        def __post_init__(self) -> None:
            self.y = 2 * self.x

    assert WithPost(3.0).y == 6.0
    with pytest.raises(TypeError, match="non-default argument 'b' follows default argument"):
        @fast
        class Bad:
            a: int = 0
            b: int
    with pytest.raises(ValueError, match="mutable default"):
        @fast
        class Mutable:
            a: list = []   # noqa: RUF012 - the error under test
    with pytest.raises(TypeError, match="missing 1 required positional argument: 'E'"):
        _pair()[1]("a")


def test_other_options_and_unsupported_forms_go_to_the_standard_decorator():
    @fast(order=True)
    class Ordered:
        a: int

    assert Ordered(1) < Ordered(2)

    @fast(frozen=True)
    class Base:
        a: int

    @fast(frozen=True)
    class Child(Base):     # a dataclass base: handled by dataclasses itself
        b: int = 0

    assert Child(1, 2) == Child(1, 2) and hash(Child(1, 2)) == hash((1, 2))
    assert [f.name for f in dataclasses.fields(Child)] == ["a", "b"]


@fast(frozen=True)
class _Picklable:
    a: float
    b: tuple = (1, 2)


def test_pickle_round_trip():
    obj = _Picklable(1.5)
    assert pickle.loads(pickle.dumps(obj)) == obj


def test_the_project_classes_behave_as_standard_dataclasses():
    from mecano_py.deck.types import AnalysisDef, Material
    from mecano_py.solvers.newton import NewtonReport, NewtonSettings

    with pytest.raises(TypeError, match=r"^Material.__init__\(\) missing 5 required positional "
                       r"arguments: 'name', 'E', 'G', 'nu', and 'density'$"):
        Material()
    mat = Material("steel", 2.1e11, 8.1e10, 0.3, 7850.0)
    assert dataclasses.is_dataclass(mat) and dataclasses.replace(mat, nu=0.25).nu == 0.25
    assert hash(mat) == hash(("steel", 2.1e11, 8.1e10, 0.3, 7850.0))
    with pytest.raises(FrozenInstanceError):
        mat.E = 1.0
    assert repr(mat) == "Material(name='steel', E=210000000000.0, G=81000000000.0, nu=0.3, " \
                        "density=7850.0)"
    assert dataclasses.asdict(AnalysisDef()) == dataclasses.asdict(AnalysisDef())
    assert NewtonSettings() == NewtonSettings() and NewtonReport.__hash__ is None
    report = NewtonReport(True, 3, 1e-9, 1e-10)
    assert report.residuals == [] and report.residuals is not NewtonReport(True, 3, 0, 0).residuals


def _twins(frozen: bool):
    """The same class twice: one initialised by the closure (the first instances), one whose
    generated __init__ is compiled at once (looked up through the class)."""
    def make():
        calls = []

        class Twin:
            a: int
            b: float
            c: str = "c"
            d: list = field(default_factory=lambda: calls.append("d") or [])
            e: dict = field(default_factory=lambda: calls.append("e") or {}, init=False)
            f: int = field(default=5, init=False)

            def __post_init__(self) -> None:
                calls.append("post")

        return fast(Twin, frozen=frozen), calls

    (interpreted, calls_i), (compiled, calls_c) = make(), make()
    assert callable(compiled.__init__)        # compiled now; `interpreted` is not
    return interpreted, calls_i, compiled, calls_c


BAD_CALLS = [((), {}), ((1,), {}), ((), {"b": 2.0}), ((1, 2.0, "x", [], 9), {}),
             ((1, 2.0, "x", [], 9, 10), {}), ((1,), {"a": 1, "b": 2.0}),
             ((1, 2.0), {"zz": 1}), ((1, 2.0), {"self": 1}), ((1, 2.0), {"e": {}}),
             ((1, 2.0, "x"), {"c": "y"}), ((), {"c": "y", "zz": 0}),
             ((1, 2, 3, 4, 5, 6, 7), {"q": 1})]
GOOD_CALLS = [((1, 2.0), {}), ((1,), {"b": 2.0}), ((), {"b": 2.0, "a": 1, "d": [1]}),
              ((1, 2.0, "x", [3]), {})]


@pytest.mark.parametrize("frozen", [False, True])
def test_the_closure_init_binds_and_refuses_arguments_as_the_compiled_one(frozen):
    interpreted, calls_i, compiled, calls_c = _twins(frozen)
    for args, kwargs in BAD_CALLS:
        errors = []
        for cls in (interpreted, compiled):
            with pytest.raises(TypeError) as err:
                cls(*args, **kwargs)
            errors.append(str(err.value))
        assert errors[0] == errors[1], (args, kwargs)
    for args, kwargs in GOOD_CALLS:
        objs = [cls(*args, **kwargs) for cls in (interpreted, compiled)]
        assert dataclasses.asdict(objs[0]) == dataclasses.asdict(objs[1])
        assert objs[0].f == objs[1].f == 5
    assert calls_i == calls_c      # factories and __post_init__ in the same order
    from mecano_py._fastclass import _LazyInit

    # a few instances: still the closure (nothing compiled)
    assert isinstance(inspect.getattr_static(interpreted, "__init__"), _LazyInit)


def test_a_hot_class_gets_its_compiled_init():
    from mecano_py import _fastclass

    interpreted, _, _, _ = _twins(True)
    for k in range(_fastclass._COMPILE_AFTER + 1):
        interpreted(k, 1.0)
    init = inspect.getattr_static(interpreted, "__init__")
    assert inspect.isfunction(init) and init.__qualname__.endswith("Twin.__init__")
