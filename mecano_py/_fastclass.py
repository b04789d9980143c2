"""``dataclass``: the standard decorator's classes, made at a fraction of its import cost.

``dataclasses.dataclass`` compiles every generated method (``__init__``, ``__repr__``,
``__eq__``, ``__hash__``, the frozen ``__setattr__``/``__delattr__``) with a separate
``exec`` at import: about 1 ms per frozen class on a slow core, ~25 ms for the classes a
``mecano run`` imports before it solves anything. This decorator lets the standard one do all
of the field bookkeeping (``__dataclass_fields__``, ``__dataclass_params__``,
``__match_args__``, the mutable-default check) with method generation switched off, then
compiles ``__init__`` only (when first looked up), with the text the standard one would
write, and adds ``__repr__``, ``__eq__``, ``__hash__``, ``__setattr__`` and ``__delattr__`` as
closures that behave as the generated ones do (same results, same exceptions and messages).
:func:`dataclasses.fields`, :func:`~dataclasses.asdict`, :func:`~dataclasses.replace`,
pickling and copying work unchanged.

Only the plain forms are handled here (``@dataclass`` and ``@dataclass(frozen=True)`` on a class
with string annotations, i.e. ``from __future__ import annotations``, no dataclass base, no
``ClassVar``/``InitVar``/``KW_ONLY``/``kw_only`` field and no own ``__setattr__``/``__delattr__``
when frozen); anything else is handed to :func:`dataclasses.dataclass` itself.
"""

from __future__ import annotations

import _thread
import dataclasses
import sys
from dataclasses import MISSING, FrozenInstanceError
from operator import attrgetter
from types import MethodType
from typing import Any

__all__ = ["dataclass"]


class _FactorySentinel:
    """The default shown for a ``default_factory`` parameter (as ``dataclasses`` shows it)."""

    def __repr__(self) -> str:
        return "<factory>"


# the standard module's own marker where it has one (then signatures compare equal)
_HAS_DEFAULT_FACTORY = getattr(dataclasses, "_HAS_DEFAULT_FACTORY", None) or _FactorySentinel()
_OWN_OPTIONS = frozenset({"frozen"})


def dataclass(cls: type | None = None, /, **options: Any):
    """Drop-in for :func:`dataclasses.dataclass` (see the module docstring)."""
    if not options.keys() <= _OWN_OPTIONS:
        return dataclasses.dataclass(cls, **options)
    frozen = bool(options.get("frozen", False))

    def wrap(c: type) -> type:
        return _process(c, frozen) if _plain(c, frozen) else dataclasses.dataclass(c, **options)

    return wrap if cls is None else wrap(cls)


def _plain(cls: type, frozen: bool) -> bool:
    """Whether ``cls`` has only what this module reproduces exactly."""
    own = cls.__dict__
    if any(hasattr(base, "__dataclass_fields__") for base in cls.__mro__[1:]):
        return False
    if frozen and ("__setattr__" in own or "__delattr__" in own):
        return False   # the standard decorator raises TypeError: let it
    for name, ann in own.get("__annotations__", {}).items():
        if not isinstance(ann, str) or "ClassVar" in ann or "InitVar" in ann or "KW_ONLY" in ann:
            return False
        value = own.get(name)
        if isinstance(value, dataclasses.Field) and value.kw_only is True:
            return False
    return True


def _process(cls: type, frozen: bool) -> type:
    own = cls.__dict__
    has_doc = bool(own.get("__doc__"))
    if not has_doc:
        cls.__doc__ = "-"   # keeps the standard decorator from building an inspect.Signature
    dataclasses.dataclass(cls, init=False, repr=False, eq=False)
    params = cls.__dataclass_params__
    for attr, value in (("init", True), ("repr", True), ("eq", True), ("frozen", frozen)):
        setattr(params, attr, value)
    flds = dataclasses.fields(cls)
    module = sys.modules.get(cls.__module__)
    globals_ = module.__dict__ if module is not None else {}
    qual = cls.__qualname__

    def add(name: str, fn: Any) -> None:
        if name not in own:
            fn.__qualname__ = f"{qual}.{name}"
            setattr(cls, name, fn)

    _check_default_order(flds)   # at class creation, as dataclasses raises it
    if "__init__" not in own:
        cls.__init__ = _LazyInit(cls, lambda: _init_fn(cls, flds, frozen, globals_),
                                 _interpreted_init(cls, flds, frozen))
    add("__repr__", _repr_fn(tuple(f.name for f in flds if f.repr)))
    compared = tuple(f.name for f in flds if f.compare)
    key = _tuple_getter(compared)
    add("__eq__", _eq_fn(key))
    if "__hash__" not in own:   # dataclasses' table for eq=True, unsafe_hash=False
        if frozen:
            hashed = tuple(f.name for f in flds if (f.compare if f.hash is None else f.hash))
            cls.__hash__ = _hash_fn(_tuple_getter(hashed))
            cls.__hash__.__qualname__ = f"{qual}.__hash__"
        else:
            cls.__hash__ = None
    if frozen:
        names = frozenset(f.name for f in flds)
        add("__setattr__", _setattr_fn(cls, names))
        add("__delattr__", _delattr_fn(cls, names))
    if not has_doc:
        cls.__doc__ = cls.__name__ + _signature_text(flds)
    return cls


def _tuple_getter(names: tuple[str, ...]):
    """``obj -> (obj.a, obj.b, ...)`` (a tuple for any number of names, as generated code)."""
    if len(names) >= 2:
        return attrgetter(*names)
    if len(names) == 1:
        one = attrgetter(names[0])
        return lambda obj: (one(obj),)
    return lambda obj: ()


class _LazyInit:
    """A class's ``__init__`` until it is compiled: its first ``_COMPILE_AFTER`` instances are
    initialised by :func:`_interpreted_init` (the same assignments, arguments bound and
    refused as CPython binds and refuses them, with its messages), then the generated function
    is compiled and put in its place; a look-up through the class (``cls.__init__``,
    ``inspect.signature``) compiles it at once. Classes a run instantiates a few times never
    pay for the compilation (0.1-0.5 ms per class, ~8 ms for a `mecano run`)."""

    __slots__ = ("_cls", "_make", "_interpreted", "_calls")

    def __init__(self, cls: type, make, interpreted) -> None:
        self._cls, self._make, self._interpreted, self._calls = cls, make, interpreted, 0

    def _real(self):
        cls = self._cls
        real = cls.__dict__.get("__init__")
        if real is self:
            real = self._make()
            real.__qualname__ = f"{cls.__qualname__}.__init__"
            type.__setattr__(cls, "__init__", real)
        return real

    def __get__(self, obj, owner=None):
        if obj is None:
            return self._real()
        self._calls += 1
        if self._calls > _COMPILE_AFTER:
            return self._real().__get__(obj, owner)
        return MethodType(self._interpreted, obj)

    def __call__(self, *args, **kwargs):   # reached through cls.__dict__ (getattr_static)
        return self._real()(*args, **kwargs)

    @property
    def __signature__(self):
        import inspect

        return inspect.signature(self._real())


_COMPILE_AFTER = 100   # instances: ~3 us more each than the compiled __init__, ~0.3 ms to compile


def _names_text(names: list[str]) -> str:
    """'a' / 'a' and 'b' / 'a', 'b', and 'c': CPython's list of missing arguments."""
    if len(names) == 1:
        return names[0]
    if len(names) == 2:
        return f"{names[0]} and {names[1]}"
    return ", ".join(names[:-2]) + f", {names[-2]}, and {names[-1]}"


def _interpreted_init(cls: type, flds: tuple, frozen: bool):
    """``__init__`` as a closure: the compiled one's effects, in the same order (defaults,
    factories called field by field, ``__post_init__`` last) and its TypeErrors."""
    qual = f"{cls.__qualname__}.__init__()"
    params = [f for f in flds if f.init]
    names = [f.name for f in params]
    index = {name: i for i, name in enumerate(names)}
    n_default = sum(1 for f in params
                    if f.default is not MISSING or f.default_factory is not MISSING)
    n_required = len(names) - n_default
    takes = (f"from {n_required + 1} to {len(names) + 1} positional arguments" if n_default
             else f"{len(names) + 1} positional argument{'' if not names else 's'}")
    # per field: (name, position among the parameters or -1, default, factory)
    plan = tuple((f.name, index.get(f.name, -1) if f.init else -1,
                  f.default, f.default_factory) for f in flds
                 if f.init or f.default_factory is not MISSING)
    post_init = hasattr(cls, "__post_init__")
    put = object.__setattr__ if frozen else setattr

    def __init__(__dataclass_self__, *args, **kwargs):
        given = len(args)
        if kwargs:
            for key in kwargs:
                j = index.get(key)
                if j is None:
                    if key == "self":
                        raise TypeError(f"{qual} got multiple values for argument 'self'")
                    raise TypeError(f"{qual} got an unexpected keyword argument '{key}'")
                if j < given:
                    raise TypeError(f"{qual} got multiple values for argument '{key}'")
        if given > len(names):
            raise TypeError(f"{qual} takes {takes} but {given + 1} "
                            f"{'was' if given == 0 else 'were'} given")
        if given < n_required:
            missing = [repr(n) for n in names[given:n_required] if n not in kwargs]
            if missing:
                raise TypeError(f"{qual} missing {len(missing)} required positional "
                                f"argument{'' if len(missing) == 1 else 's'}: "
                                f"{_names_text(missing)}")
        for name, j, default, factory in plan:
            if j < 0:                    # init=False with a factory
                value = factory()
            elif j < given:
                value = args[j]
            elif name in kwargs:
                value = kwargs[name]
            elif factory is not MISSING:
                value = factory()
            else:
                value = default
            put(__dataclass_self__, name, value)
        if post_init:
            __dataclass_self__.__post_init__()

    return __init__


def _check_default_order(flds: tuple) -> None:
    seen_default = False
    for f in flds:
        if f.init:
            if f.default is MISSING and f.default_factory is MISSING:
                if seen_default:
                    raise TypeError(f"non-default argument {f.name!r} follows default argument")
            else:
                seen_default = True


def _init_fn(cls: type, flds: tuple, frozen: bool, globals_: dict):
    """``__init__`` with the text ``dataclasses`` (3.11) generates, compiled once.

    The only ``exec`` of the package, as in ``dataclasses`` itself: the text is made of the
    field names of mecano_py's own class definitions (Python identifiers, checked) and fixed
    templates; defaults, factories and types go in as objects, never as text. No deck or
    user text can reach it."""
    for f in flds:
        if not f.name.isidentifier():
            raise TypeError(f"field name {f.name!r} is not an identifier")
    local = {f"_type_{f.name}": f.type for f in flds if f.init}
    local.update({"MISSING": MISSING, "_HAS_DEFAULT_FACTORY": _HAS_DEFAULT_FACTORY,
                  "__dataclass_builtins_object__": object})
    args, body = ["self"], []
    for f in flds:
        dflt = f"_dflt_{f.name}"
        if f.init:
            if f.default is not MISSING:
                local[dflt] = f.default
                args.append(f"{f.name}:_type_{f.name}={dflt}")
            elif f.default_factory is not MISSING:
                args.append(f"{f.name}:_type_{f.name}=_HAS_DEFAULT_FACTORY")
            else:
                args.append(f"{f.name}:_type_{f.name}")
        if f.default_factory is not MISSING:
            local[dflt] = f.default_factory
            value = (f"{dflt}() if {f.name} is _HAS_DEFAULT_FACTORY else {f.name}" if f.init
                     else f"{dflt}()")
        elif f.init:
            value = f.name
        else:
            continue   # reading it finds the class attribute holding the default
        body.append(f"__dataclass_builtins_object__.__setattr__(self,{f.name!r},{value})"
                    if frozen else f"self.{f.name}={value}")
    if hasattr(cls, "__post_init__"):
        body.append("self.__post_init__()")
    local["_return_type"] = None
    text = (f"def __create_fn__({', '.join(local)}):\n"
            f" def __init__({','.join(args)})->_return_type:\n"
            + "".join(f"  {line}\n" for line in body or ["pass"])
            + " return __init__")
    ns: dict = {}
    # dont_inherit: no `from __future__ import annotations` here (the annotations are objects)
    exec(compile(text, "<string>", "exec", dont_inherit=True), globals_, ns)   # noqa: S102
    return ns["__create_fn__"](**local)


def _repr_fn(names: tuple[str, ...]):
    running: set = set()

    def __repr__(self) -> str:
        key = id(self), _thread.get_ident()
        if key in running:
            return "..."
        running.add(key)
        try:
            inner = ", ".join([f"{n}={getattr(self, n)!r}" for n in names])
            return f"{self.__class__.__qualname__}({inner})"
        finally:
            running.discard(key)

    return __repr__


def _eq_fn(key):
    def __eq__(self, other):
        if other.__class__ is self.__class__:
            return key(self) == key(other)
        return NotImplemented

    return __eq__


def _hash_fn(key):
    def __hash__(self) -> int:
        return hash(key(self))

    return __hash__


def _setattr_fn(cls: type, names: frozenset):
    def __setattr__(self, name, value):
        if type(self) is cls or name in names:
            raise FrozenInstanceError(f"cannot assign to field {name!r}")
        super(cls, self).__setattr__(name, value)

    return __setattr__


def _delattr_fn(cls: type, names: frozenset):
    def __delattr__(self, name):
        if type(self) is cls or name in names:
            raise FrozenInstanceError(f"cannot delete field {name!r}")
        super(cls, self).__delattr__(name)

    return __delattr__


def _signature_text(flds: tuple) -> str:
    """``(a: 'float', b: 'int' = 0)``: the text ``dataclasses`` puts in a bare class's doc."""
    parts = []
    for f in flds:
        if not f.init:
            continue
        text = f"{f.name}: {f.type!r}"
        if f.default is not MISSING:
            text += f" = {f.default!r}"
        elif f.default_factory is not MISSING:
            text += " = <factory>"
        parts.append(text)
    return f"({', '.join(parts)})"
