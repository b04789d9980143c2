"""YAML text -> validated, typed :class:`~mecano_py.deck.types.Deck`.

The text is composed into a node tree (which keeps line numbers) by
:mod:`mecano_py.deck.reader` when it is an ordinary deck (no PyYAML imported), else by
``yaml.SafeLoader`` (libyaml when present), and read here node by node, so every error names
the file, the 1-based line, the entity path (``beams.arm.from``) and what would be valid.
Scalars are constructed as PyYAML's ``SafeConstructor`` does; plain scalars such as ``1e7`` or
``1.0e7`` (strings for YAML 1.1) are read as numbers. The first error is raised as
:class:`~mecano_py.errors.DeckError`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mecano_py.collector import paused
from mecano_py.deck import reader
from mecano_py.deck.reader import (  # kind checks: the reader's nodes and PyYAML's
    MappingNode,
    Node,
    ScalarNode,
    SequenceNode,
)
from mecano_py.deck.types import (
    DOF_NAMES,
    AccuracyDef,
    AnalysisDef,
    BeamDef,
    Deck,
    DistributedLoad,
    GravityLoad,
    InitialDef,
    IntegratorDef,
    JointDef,
    Material,
    MotionDef,
    NodalLoad,
    NodeDef,
    OutputDef,
    PointMassDef,
    RigidBodyDef,
    Section,
    SpringDef,
    SupportDef,
    Vector3,
)
from mecano_py.errors import DeckError
from mecano_py.functions import FunctionError, TimeFunction, format_where, parse_function

__all__ = ["FORMAT_VERSION", "TOP_LEVEL_KEYS", "UNSUPPORTED_KEYS", "load_deck", "loads_deck",
           "rectangle_torsion_constant"]

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
TOP_LEVEL_KEYS = ("mecano", "title", "materials", "sections", "nodes", "beams", "rigid_bodies",
                  "masses", "springs", "joints", "supports", "initial", "functions", "loads",
                  "motions", "analysis", "output")
#: part of the deck format, not implemented yet: refused so nobody thinks they were applied
UNSUPPORTED_KEYS: tuple[str, ...] = ()

ARC_RADIUS_RTOL = 1e-4     # |r_from - r_to| <= this * r: decks type coordinates to ~5 digits
PARALLEL_TOL = 1e-6        # |a x b| <= this |a||b| counts as parallel (or collinear)
NORMAL_TOL = 1e-6          # |a . b| <= this for unit a, b counts as normal (universal joints)
ZERO_LENGTH_TOL = 1e-12    # a beam shorter than this * model size has zero length
INERTIA_RTOL = 1e-9        # triangle inequalities and tensor symmetry, relative
ROTATION_TOL = 1e-6        # |A^T A - I|, |det A - 1| of a rotation matrix given as `axes`
STEP_RTOL = 1e-9           # end / step must be an integer to this relative tolerance
INTEGRATOR_KEYS = {        # the keys each time-integration scheme takes (besides `scheme`)
    "newmark": ("beta", "gamma"),
    "damped-newmark": ("alpha",),
    "hht": ("alpha",),
    "generalized-alpha": ("rho_inf",),
}

_STR_TAG = "tag:yaml.org,2002:str"
_MERGE_TAG = "tag:yaml.org,2002:merge"
_FLOAT_RE = re.compile(r"[-+]?(?:\d[\d_]*\.?[\d_]*|\.\d[\d_]*)(?:[eE][-+]?\d+)?\Z")
#: a UTF-16 surrogate (from an escape such as "\ud800"): half of a character, which no
#: result file (UTF-8) can hold
_SURROGATE_RE = re.compile("[\ud800-\udfff]")

# libyaml (yaml.CSafeLoader) composes a deck ~10x faster than the pure-Python loader, with the
# same node tree, tags and line numbers (plain scalars have style '' instead of None, block
# collections flow_style False instead of None, empty values other columns); its composer
# recurses in C without Python's recursion check, so only texts that cannot nest deeper than
# ~1000 levels go to it (flow brackets counted; block nesting needs ~depth^2 / 2 characters).
# Any YAML error is re-raised by the pure-Python loader, which words the messages and marks
# the lines the tests expect.
_FAST_MAX_CHARS = 500_000
#: the longest deck file read (characters)
MAX_DECK_CHARS = 200_000_000
#: the most load increments (statics, a dynamic run's pre-load): each is stored and listed
MAX_INCREMENTS = 10_000_000
#: the most time steps of a dynamic run (~3 years at 10^4 steps/s)
MAX_TIME_STEPS = 10**12
_FAST_MAX_BRACKETS = 500
_NOT_COMPOSED = object()
#: the typical keys, nodes, beams and loads of the reader's trees are read by fast paths
#: (_Reader.mapping, read_nodes, fast_beam, fast_load; False: all by the general code, as
#: tests/unit/test_deck_speed_paths.py compares). Each gives the general code's result or
#: None, never an error: the general code then reads that entity (and words its error).
_FAST_ENTITIES = True
_NUM_START = frozenset("-+.0123456789")   # what a _FLOAT_RE match starts with
_INT_FLOAT = 10**300                      # ints below this convert to finite floats
_SANE2 = (1e-140, 1e140)                  # squared norms with no overflow or underflow near


def _compose_plain(text: str) -> MappingNode | None:
    """The node tree of an ordinary deck read without PyYAML (mecano_py/deck/reader.py), or
    None: PyYAML reads the text (libyaml, then the pure-Python loader for the errors)."""
    return reader.compose(text)


def _compose_fast(text: str):
    """The node tree of ``text`` from libyaml, or _NOT_COMPOSED (no libyaml, an error, or a
    text that could nest too deeply for it)."""
    import yaml

    loader = getattr(yaml, "CSafeLoader", None)
    if (loader is None or len(text) > _FAST_MAX_CHARS
            or text.count("[") + text.count("{") > _FAST_MAX_BRACKETS):
        return _NOT_COMPOSED
    try:
        root = yaml.compose(text, Loader=loader)
    except Exception:   # noqa: BLE001 - the pure-Python loader reports it (or parses it)
        return _NOT_COMPOSED
    # a deck is a mapping; anything else (empty, a scalar, a list) takes the pure-Python path,
    # whose marks the error messages were written against (libyaml puts an empty document's
    # null one line lower)
    return root if isinstance(root, MappingNode) else _NOT_COMPOSED


def load_deck(path: str | Path, *, overrides: Mapping[str, str] | None = None) -> Deck:
    """Read and validate the deck file at ``path``, with ``overrides`` applied (see
    :mod:`mecano_py.deck.overrides`: dotted key -> YAML flow text)."""
    source = str(path)
    try:
        # at most MAX_DECK_CHARS: `/dev/zero`, or a pipe that never ends, is no deck (read
        # whole, it filled the memory); as Path.read_text reads it otherwise
        with open(path, encoding="utf-8") as file:
            text = file.read(MAX_DECK_CHARS + 1)
    except FileNotFoundError:
        raise DeckError("deck file not found", file=source) from None
    except (OSError, UnicodeDecodeError) as err:
        raise DeckError(f"cannot read the deck: {err}", file=source) from None
    if len(text) > MAX_DECK_CHARS:
        raise DeckError(f"the file is larger than {MAX_DECK_CHARS // 1_000_000} million "
                        "characters: not a deck (a deck of a million nodes is ~30 million)",
                        file=source)
    deck = loads_deck(text, source=source, overrides=overrides)
    deck.path = source
    return deck


def loads_deck(text: str, *, source: str = "<string>",
               overrides: Mapping[str, str] | None = None) -> Deck:
    """Validate the deck given as YAML ``text``; ``source`` names it in error messages;
    ``overrides`` (dotted key -> YAML flow text) are applied to the tree before validation."""
    # the node tree and the Deck are a few objects per deck line, which the cyclic collector
    # (run every 700 new objects) re-scans in vain: ~1/3 of the reading time of a deck of 40k
    # beams. It is paused while reading and switched on again after (if it was on)
    with paused():
        return _loads_deck(text, source, overrides)


def _loads_deck(text: str, source: str, overrides: Mapping[str, str] | None) -> Deck:
    """loads_deck, the collector paused."""
    # an ordinary deck without overrides: no PyYAML (overrides edit PyYAML's node tree)
    root = None if overrides else _compose_plain(text)
    if root is None:
        root = _compose_yaml(text, source)
    if overrides:
        from mecano_py.deck.overrides import read_overridden
        deck = read_overridden(root, overrides, source)
        deck.overrides = {str(k): str(v) for k, v in overrides.items()}
    else:
        deck = _Reader(source).deck(root)
    deck.text = text
    log.info("deck %s: %d nodes, %d beams, %d loads", source, len(deck.nodes), len(deck.beams),
             len(deck.loads))
    return deck


def _compose_yaml(text: str, source: str):
    """The node tree of ``text`` from PyYAML (libyaml, else the pure-Python loader, which
    words the syntax errors), or None for an empty document; DeckError for a YAML error."""
    import yaml

    root = _compose_fast(text)
    try:
        if root is _NOT_COMPOSED:
            root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        line = mark.line + 1 if mark is not None else None
        problem = err.problem or str(err)
        context = ""
        if err.context:
            cmark = err.context_mark
            started = (f" started on line {cmark.line + 1}"
                       if cmark is not None and mark is not None and cmark.line != mark.line
                       else "")
            context = f" ({err.context}{started})"
        raise DeckError(f"YAML syntax error: {problem}{context}", file=source,
                        line=line) from None
    except yaml.YAMLError as err:   # e.g. a control character: the message on one line
        raise DeckError(f"YAML error: {' '.join(str(err).split())}", file=source) from None
    except RecursionError:
        raise DeckError("YAML structure nested too deeply (no deck needs more than a few "
                        "levels)", file=source) from None
    return root


# ----------------------------------------------------------------------------------------------
# section formulas
# ----------------------------------------------------------------------------------------------

def rectangle_torsion_constant(width: float, height: float) -> float:
    """Saint-Venant torsion constant of a solid rectangle (series, a >= b the two sides).

    J = (a b^3 / 3) [1 - (192 / pi^5) (b / a) sum_{n odd} tanh(n pi a / (2 b)) / n^5];
    0.140577 a^4 for a square. The series is summed to n = 19999 (truncation < 1e-17).
    """
    a, b = max(width, height), min(width, height)
    n = np.arange(1, 20000, 2, dtype=float)
    series = np.sum(np.tanh(n * np.pi * a / (2 * b)) / n**5)
    return float(a * b**3 / 3 * (1 - 192 / np.pi**5 * (b / a) * series))


def _cowper_rectangle(nu: float) -> float:
    return 10 * (1 + nu) / (12 + 11 * nu)


def _cowper_tube(nu: float, m: float) -> float:
    """Cowper (1966) hollow circle, m = r_i / r_o; m = 0 gives the solid 6(1+nu)/(7+6nu)."""
    q = (1 + m**2) ** 2
    return 6 * (1 + nu) * q / ((7 + 6 * nu) * q + (20 + 12 * nu) * m**2)


# ----------------------------------------------------------------------------------------------
# reading node trees
# ----------------------------------------------------------------------------------------------

def _line(node: Node | None) -> int | None:
    return None if node is None else node.start_mark.line + 1


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _listing(names: Sequence[str], limit: int = 12) -> str:
    names = list(names)
    if not names:
        return "(none defined)"
    if len(names) <= limit:
        return ", ".join(names)
    return ", ".join(names[:limit]) + f", … ({len(names)} in all)"


def _suggest(key: str, valid: Sequence[str]) -> str:
    import difflib  # only for a message: not at start-up

    close = difflib.get_close_matches(key, list(valid), n=1)
    return f" (did you mean `{close[0]}`?)" if close else ""


def _numbers(values: Sequence[float] | np.ndarray) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in values) + "]"


def _round_divisor(end: float, step: float) -> float | None:
    """The largest d 10^k (d = 5, 2.5, 2, 1) in [step/2, step] that divides ``end``, if any."""
    for e in range(math.floor(math.log10(step)), math.floor(math.log10(step)) - 7, -1):
        for d in (5.0, 2.5, 2.0, 1.0):
            h = float(f"{d}e{e}")
            n = round(end / h)
            if 0.5 * step <= h <= step and n >= 1 and abs(n * h - end) <= STEP_RTOL * end:
                return h
    return None


# -- the fast paths (_FAST_ENTITIES): each returns what the general _Reader method returns for
# the reader's nodes when that method would not raise, or None (then the general one runs) --

def _fast_number(node: Node) -> float | None:
    """``_Reader.number`` of a reader's int or float scalar."""
    if type(node) is ScalarNode:
        v = node.pyvalue
        t = type(v)
        if t is float:
            if v - v == 0.0:        # finite
                return v
        elif t is int and -_INT_FLOAT < v < _INT_FLOAT:
            return float(v)
    return None


def _fast_vec3(node: Node) -> Vector3 | None:
    """``_Reader.vec3`` of a reader's list of 3 int or float scalars."""
    if type(node) is SequenceNode and len(node.value) == 3:
        a, b, c = node.value
        x, y, z = _fast_number(a), _fast_number(b), _fast_number(c)
        if x is not None and y is not None and z is not None:
            return (x, y, z)
    return None


def _fast_ref(node: Node | None) -> str | None:
    """``_Reader.ref`` of a reader's ASCII string scalar (not read as a number) or int."""
    if type(node) is ScalarNode:
        v = node.pyvalue
        t = type(v)
        if t is str:
            if v.isascii() and (node.style or v[:1] not in _NUM_START
                                or not _FLOAT_RE.match(v)):
                return v
        elif t is int:
            return str(v)
    return None


def _fast_name(name: str) -> bool:
    """Whether ``_Reader.name(knode, name, path, dotted=False)`` passes."""
    return bool(name) and not name.isspace() and name.isprintable() and "." not in name


def _sq(x: float, y: float, z: float) -> float:
    return x * x + y * y + z * z


def _cross(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """a x b by the operations np.cross does (numpy 2: the same bits)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _across(o: Sequence[float], onorm2: float, tangents: Sequence[Sequence[float]]) -> bool:
    """Whether the orientation o (squared norm ``onorm2``) is surely not parallel to any
    (near-unit) tangent by read_beams' test |o x t| <= PARALLEL_TOL |o| (numpy's norms may
    differ from Python's in the last bits: a relative margin of 1e-6 on the tolerance)."""
    limit = PARALLEL_TOL * PARALLEL_TOL * onorm2 * (1 + 1e-6)
    for t in tangents:
        if not _sq(*_cross(o, t)) > limit:
            return False
    return True


class _Map:
    """A YAML mapping read with its key and value nodes, for keyed errors."""

    def __init__(self, node: Node, path: str, entries: dict[str, tuple[Node, Node]]) -> None:
        self.node = node
        self.path = path
        self.entries = entries

    def __contains__(self, key: str) -> bool:
        return key in self.entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.entries)

    def __len__(self) -> int:
        return len(self.entries)

    def get(self, key: str) -> Node | None:
        entry = self.entries.get(key)
        return None if entry is None else entry[1]

    def key_node(self, key: str) -> Node:
        return self.entries[key][0]

    def items(self) -> Iterator[tuple[str, Node, Node]]:
        for key, (knode, vnode) in self.entries.items():
            yield key, knode, vnode


class _Reader:
    """Reads one deck; ``source`` is the file name used in errors."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.ctor = None       # PyYAML's SafeConstructor, made for PyYAML's nodes only
        self.materials: dict[str, Material] = {}
        self.sections: dict[str, Section] = {}
        self.nodes: dict[str, NodeDef] = {}
        self.beams: dict[str, BeamDef] = {}
        self.functions: dict[str, TimeFunction] = {}

    # -- errors --
    def error(self, message: str, node: Node | None, path: str | None) -> DeckError:
        def one_line(text: str) -> str:   # deck text quoted in it: keep the message one line
            return text if text.isprintable() else "".join(
                c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)

        return DeckError(one_line(message), file=self.source, line=_line(node),
                         path=one_line(path) if path else None)

    # -- scalars --
    def scalar(self, node: Node, path: str) -> Any:
        value = self._scalar(node, path)
        if isinstance(value, str) and not value.isascii() and \
                (bad := _SURROGATE_RE.search(value)) is not None:
            raise self.error(f"`\\u{ord(bad.group()):04x}` is half of a UTF-16 pair (a lone "
                             "surrogate), not a character: write the character itself",
                             node, path)
        return value

    def _scalar(self, node: Node, path: str) -> Any:
        if not isinstance(node, ScalarNode):
            kind = "a list" if isinstance(node, SequenceNode) else "a mapping"
            raise self.error(f"expected a single value, got {kind}", node, path)
        # a plain scalar: style None from the pure-Python loader, '' from libyaml
        if node.tag == _STR_TAG and not node.style and _FLOAT_RE.match(node.value):
            return float(node.value.replace("_", ""))
        value = getattr(node, "pyvalue", _NOT_COMPOSED)   # constructed by deck/reader.py
        if value is not _NOT_COMPOSED:
            return value
        import yaml

        if self.ctor is None:
            self.ctor = yaml.constructor.SafeConstructor()
        try:
            return self.ctor.construct_object(node)
        except yaml.YAMLError as err:
            problem = getattr(err, "problem", None) or str(err)
            raise self.error(f"cannot read value: {problem}", node, path) from None

    def show(self, node: Node) -> str:
        if isinstance(node, SequenceNode):
            return f"a list of {len(node.value)}" if node.value else "an empty list"
        if isinstance(node, MappingNode):
            return "a mapping"
        if node.tag == "tag:yaml.org,2002:null":
            return "nothing (null)"
        value = str(node.value)
        return f"`{value if len(value) <= 60 else value[:57] + '...'}`"

    def number(self, node: Node, path: str) -> float:
        value = self.scalar(node, path) if isinstance(node, ScalarNode) else None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f"expected a number, got {self.show(node)}", node, path)
        try:
            out = float(value)
        except OverflowError:
            out = math.inf
        if not math.isfinite(out):
            raise self.error(f"expected a finite number, got {self.show(node)}", node, path)
        return out

    def bounded(self, node: Node, path: str, *, gt: float | None = None,
                ge: float | None = None, lt: float | None = None,
                le: float | None = None) -> float:
        v = self.number(node, path)
        for ok, rule in ((gt is None or v > gt, f"> {gt:g}" if gt is not None else ""),
                         (ge is None or v >= ge, f">= {ge:g}" if ge is not None else ""),
                         (lt is None or v < lt, f"< {lt:g}" if lt is not None else ""),
                         (le is None or v <= le, f"<= {le:g}" if le is not None else "")):
            if not ok:
                raise self.error(f"must be {rule}, got {v:g}", node, path)
        return v

    def integer(self, node: Node, path: str, *, ge: int) -> int:
        value = self.scalar(node, path) if isinstance(node, ScalarNode) else None
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(f"expected an integer, got {self.show(node)}", node, path)
        if value < ge:
            raise self.error(f"must be >= {ge}, got {value}", node, path)
        return value

    def at_most(self, value: int, most: int, node: Node, path: str) -> None:
        """A count of increments that fits in memory (each is stored, its level listed)."""
        if value > most:
            raise self.error(f"at most {most} increments, got {value}", node, path)

    def boolean(self, node: Node, path: str) -> bool:
        value = self.scalar(node, path)
        if not isinstance(value, bool):
            raise self.error(f"expected true or false, got {self.show(node)}", node, path)
        return value

    def string(self, node: Node, path: str) -> str:
        value = self.scalar(node, path) if isinstance(node, ScalarNode) else None
        if not isinstance(value, str):
            raise self.error(f"expected a string, got {self.show(node)}", node, path)
        return value

    def choice(self, node: Node, path: str, valid: Sequence[str]) -> str:
        value = self.scalar(node, path) if isinstance(node, ScalarNode) else None
        if not isinstance(value, str) or value not in valid:
            shown = self.show(node)
            hint = _suggest(value, valid) if isinstance(value, str) else ""
            raise self.error(f"unknown value {shown}{hint}; valid: {', '.join(valid)}",
                             node, path)
        return value

    def ref(self, node: Node, path: str) -> str:
        """A name used as a reference (node, section, ...): a string or an integer."""
        value = self.scalar(node, path) if isinstance(node, ScalarNode) else None
        if isinstance(value, bool) or not isinstance(value, (str, int)):
            raise self.error(f"expected a name, got {self.show(node)}", node, path)
        return str(value)

    def vector(self, node: Node, path: str, n: int = 3) -> tuple[float, ...]:
        if not isinstance(node, SequenceNode):
            raise self.error(f"expected a list of {n} numbers, got {self.show(node)}", node,
                             path)
        if len(node.value) != n:
            raise self.error(f"expected {n} numbers, got {len(node.value)}", node, path)
        return tuple(self.number(item, _join(path, i)) for i, item in enumerate(node.value))

    def vec3(self, node: Node, path: str) -> Vector3:
        x, y, z = self.vector(node, path, 3)
        return (x, y, z)

    # -- collections --
    def mapping(self, node: Node | None, path: str, *, what: str = "a mapping") -> _Map:
        """Read a mapping; duplicate keys are errors; null is an empty mapping."""
        if node is None or (isinstance(node, ScalarNode)
                            and node.tag == "tag:yaml.org,2002:null"):
            return _Map(node, path, {})
        if not isinstance(node, MappingNode):
            raise self.error(f"expected {what}, got {self.show(node)}", node, path)
        entries: dict[str, tuple[Node, Node]] = {}
        merges: list[Node] = []
        fast = _FAST_ENTITIES
        for knode, vnode in node.value:
            if fast and type(knode) is ScalarNode and knode.tag == _STR_TAG \
                    and knode.value.isascii() \
                    and (knode.style or knode.value[:1] not in _NUM_START
                         or not _FLOAT_RE.match(knode.value)):
                key = knode.value       # what self.key gives a string key of the reader's
            else:
                if knode.tag == _MERGE_TAG:
                    merges.append(vnode)
                    continue
                key = self.key(knode, path)
            if key in entries:
                first = _line(entries[key][0])
                raise self.error(f"duplicate key `{key}` (first given on line {first})", knode,
                                 path)
            entries[key] = (knode, vnode)
        for mnode in merges:      # YAML merge keys `<<: *anchor`: explicit keys win
            sources = mnode.value if isinstance(mnode, SequenceNode) else [mnode]
            for src in sources:
                for key, knode, vnode in self.mapping(src, path).items():
                    entries.setdefault(key, (knode, vnode))
        return _Map(node, path, entries)

    def key(self, knode: Node, path: str) -> str:
        value = self.scalar(knode, path) if isinstance(knode, ScalarNode) else None
        if isinstance(value, bool) or not isinstance(value, (str, int)):
            raise self.error(f"keys must be names, got {self.show(knode)}", knode, path)
        return str(value)

    def sequence(self, node: Node | None, path: str) -> list[Node]:
        if node is None or (isinstance(node, ScalarNode)
                            and node.tag == "tag:yaml.org,2002:null"):
            return []
        if not isinstance(node, SequenceNode):
            raise self.error(f"expected a list, got {self.show(node)}", node, path)
        return list(node.value)

    def check_keys(self, m: _Map, valid: Sequence[str], *, required: Sequence[str] = (),
                   what: str = "key") -> None:
        for key, knode, _ in m.items():
            if key not in valid:
                raise self.error(f"unknown {what} `{key}`{_suggest(key, valid)}; valid: "
                                 f"{', '.join(valid)}", knode, m.path)
        for key in required:
            if key not in m:
                raise self.error(f"missing `{key}`", m.node, m.path)

    def exactly_one(self, m: _Map, options: Sequence[str]) -> str:
        present = [k for k in options if k in m]
        if len(present) != 1:
            if not present:
                raise self.error(f"expected one of: {', '.join(options)}", m.node, m.path)
            raise self.error(f"give only one of {', '.join(present)}",
                             m.key_node(present[1]), m.path)
        return present[0]

    def name(self, knode: Node, key: str, path: str, *, dotted: bool = True) -> str:
        if not key.strip():
            raise self.error("names must not be empty", knode, path)
        if not key.isprintable():   # a line break or control character: no name has one
            raise self.error(f"name `{key}` must not contain control characters or line "
                             "breaks", knode, path)
        if not dotted and "." in key:
            raise self.error(f"name `{key}` must not contain `.` (reserved for generated "
                             "nodes such as `beam.1`)", knode, _join(path, key))
        return key

    def plain(self, node: Node, path: str) -> Any:
        """Plain Python data (dicts, lists, scalars) for a subtree, duplicate keys checked."""
        if isinstance(node, MappingNode):
            m = self.mapping(node, path)
            return {k: self.plain(v, _join(path, k)) for k, _, v in m.items()}
        if isinstance(node, SequenceNode):
            return [self.plain(v, _join(path, i)) for i, v in enumerate(node.value)]
        return self.scalar(node, path)

    def locate(self, node: Node, where: Sequence[str | int]) -> Node:
        """The deepest node along ``where`` (a FunctionError location) that exists."""
        for part in where:
            if isinstance(part, int) and isinstance(node, SequenceNode) \
                    and 0 <= part < len(node.value):
                node = node.value[part]
            elif isinstance(part, str) and isinstance(node, MappingNode):
                found = [v for k, v in node.value
                         if isinstance(k, ScalarNode) and str(k.value) == part]
                if not found:
                    break
                node = found[0]
            else:
                break
        return node

    def function(self, node: Node, path: str, name: str) -> TimeFunction:
        spec = self.plain(node, path)
        try:
            return parse_function(spec, name=name)
        except FunctionError as err:
            where = format_where(err.where)
            sub = ("" if where.startswith("[") else ".") + where if where else ""
            raise self.error(err.message, self.locate(node, err.where), path + sub) from None

    # ------------------------------------------------------------------------------------------
    # the deck
    # ------------------------------------------------------------------------------------------
    def deck(self, root: Node | None) -> Deck:
        if root is None:
            raise self.error("the deck is empty", None, None)
        top = self.mapping(root, "", what="a mapping of sections (nodes:, beams:, ...)")
        for key, knode, _ in top.items():
            if key in UNSUPPORTED_KEYS:
                raise self.error(f"`{key}` is not supported yet by this version (remove it; "
                                 "it would not be applied)", knode, key)
            if key not in TOP_LEVEL_KEYS:
                raise self.error(f"unknown key `{key}`{_suggest(key, TOP_LEVEL_KEYS)}; valid: "
                                 f"{', '.join(TOP_LEVEL_KEYS)}", knode, None)
        version = FORMAT_VERSION
        if (vnode := top.get("mecano")) is not None:
            value = self.scalar(vnode, "mecano")
            if isinstance(value, bool) or value != FORMAT_VERSION:
                raise self.error(f"unsupported deck format version {self.show(vnode)}; this "
                                 f"program reads version {FORMAT_VERSION}", vnode, "mecano")
            version = int(value)
        title = ""
        if (tnode := top.get("title")) is not None:
            value = self.scalar(tnode, "title")
            if value is None or isinstance(value, (bool, list, dict)):
                raise self.error(f"expected a title string, got {self.show(tnode)}", tnode,
                                 "title")
            title = str(value)
        self.read_materials(self.mapping(top.get("materials"), "materials"))
        self.read_sections(self.mapping(top.get("sections"), "sections"))
        self.read_nodes(self.mapping(top.get("nodes"), "nodes"))
        self.read_beams(self.mapping(top.get("beams"), "beams"))
        rigid_bodies = self.read_rigid_bodies(self.mapping(top.get("rigid_bodies"),
                                                           "rigid_bodies"))
        masses = self.read_masses(self.mapping(top.get("masses"), "masses"))
        springs = self.read_springs(self.mapping(top.get("springs"), "springs"))
        joints = self.read_joints(self.mapping(top.get("joints"), "joints"))
        supports = self.read_supports(self.mapping(top.get("supports"), "supports"))
        initial = self.read_initial(self.mapping(top.get("initial"), "initial"), supports)
        self.read_functions(self.mapping(top.get("functions"), "functions"))
        loads = self.read_loads(self.sequence(top.get("loads"), "loads"))
        motions = self.read_motions(self.sequence(top.get("motions"), "motions"), joints)
        analysis = self.read_analysis(self.mapping(top.get("analysis"), "analysis"))
        if initial and analysis.type == "static":
            raise self.error("initial conditions apply to dynamic analyses only (set "
                             "`analysis: {type: dynamic, ...}` or remove `initial`)",
                             top.key_node("initial"), "initial")
        output = self.read_output(self.mapping(top.get("output"), "output"))
        return Deck(title=title, materials=self.materials, sections=self.sections,
                    nodes=self.nodes, beams=self.beams, supports=supports,
                    functions=self.functions, loads=loads, analysis=analysis, output=output,
                    rigid_bodies=rigid_bodies, masses=masses, initial=initial,
                    springs=springs, joints=joints, motions=motions, version=version)

    # -- materials --
    def read_materials(self, top: _Map) -> None:
        for name, knode, vnode in top.items():
            self.name(knode, name, "materials")
            path = _join("materials", name)
            m = self.mapping(vnode, path)
            self.check_keys(m, ("E", "nu", "G", "density"), required=("E",))
            E = self.bounded(m.get("E"), _join(path, "E"), gt=0)
            nu = 0.0
            if (n := m.get("nu")) is not None:
                nu = self.bounded(n, _join(path, "nu"), gt=-1, lt=0.5)
            if (g := m.get("G")) is not None:
                G = self.bounded(g, _join(path, "G"), gt=0)
                nu = E / (2 * G) - 1
                if not -1 < nu < 0.5:
                    raise self.error(f"G = {G:g} gives nu = E/(2G) - 1 = {nu:g}, outside "
                                     "(-1, 0.5); for independent shear stiffness give the "
                                     "section's `stiffness:` instead", g, _join(path, "G"))
            else:
                G = E / (2 * (1 + nu))
            density = 0.0
            if (d := m.get("density")) is not None:
                density = self.bounded(d, _join(path, "density"), ge=0)
            self.materials[name] = Material(name=name, E=E, G=G, nu=nu, density=density)

    # -- sections --
    SHAPES = ("rectangle", "circle", "tube")
    SECTION_KEYS = ("material", "rectangle", "circle", "tube", "shear_factor",
                    "torsion_constant", "stiffness", "inertia")

    def read_sections(self, top: _Map) -> None:
        for name, knode, vnode in top.items():
            self.name(knode, name, "sections")
            path = _join("sections", name)
            m = self.mapping(vnode, path)
            self.check_keys(m, self.SECTION_KEYS)
            kind = self.exactly_one(m, (*self.SHAPES, "stiffness"))
            if kind == "stiffness":
                self.sections[name] = self.resultant_section(name, m)
            else:
                try:
                    section = self.shape_section(name, kind, m)
                except OverflowError:
                    section = None
                values = () if section is None else (section.EA, section.GA2, section.GA3,
                                                     section.GJ, section.EI2, section.EI3,
                                                     section.mass, section.J2, section.J3)
                if section is None or not all(math.isfinite(v) for v in values):
                    raise self.error(f"the {kind}'s size gives section properties beyond "
                                     "floating point (overflow)", m.get(kind), _join(path, kind))
                self.sections[name] = section

    def resultant_section(self, name: str, m: _Map) -> Section:
        for key in ("material", "shear_factor", "torsion_constant"):
            if key in m:
                raise self.error(f"`{key}` applies to shape sections (rectangle, circle, tube),"
                                 " not to `stiffness:`", m.key_node(key), m.path)
        spath = _join(m.path, "stiffness")
        s = self.mapping(m.get("stiffness"), spath)
        keys = ("EA", "GA2", "GA3", "GJ", "EI2", "EI3")
        self.check_keys(s, keys, required=keys)
        k = {key: self.bounded(s.get(key), _join(spath, key), gt=0) for key in keys}
        inertia = {"mass": 0.0, "J2": 0.0, "J3": 0.0}
        if "inertia" in m:
            ipath = _join(m.path, "inertia")
            i = self.mapping(m.get("inertia"), ipath)
            self.check_keys(i, tuple(inertia))
            for key, _, v in i.items():
                inertia[key] = self.bounded(v, _join(ipath, key), ge=0)
        return Section(name=name, **k, **inertia, shape="resultants", geometry={})

    def shape_section(self, name: str, kind: str, m: _Map) -> Section:
        if "inertia" in m:
            raise self.error("`inertia` applies to `stiffness:` sections; shape sections take "
                             "it from the material's density", m.key_node("inertia"), m.path)
        if "material" not in m:
            raise self.error(f"missing `material` (needed by `{kind}`)", m.node, m.path)
        mat_node = m.get("material")
        mat_name = self.ref(mat_node, _join(m.path, "material"))
        if mat_name not in self.materials:
            raise self.error(f"unknown material `{mat_name}`{_suggest(mat_name, self.materials)};"
                             f" known: {_listing(list(self.materials))}", mat_node,
                             _join(m.path, "material"))
        mat = self.materials[mat_name]
        gpath = _join(m.path, kind)
        g = self.mapping(m.get(kind), gpath)
        if kind == "rectangle":
            self.check_keys(g, ("width", "height"), required=("width", "height"))
            w = self.bounded(g.get("width"), _join(gpath, "width"), gt=0)
            h = self.bounded(g.get("height"), _join(gpath, "height"), gt=0)
            A = w * h
            I2 = w * h**3 / 12       # int x3^2 dA, height along axis 3
            I3 = h * w**3 / 12       # int x2^2 dA, width along axis 2
            J = rectangle_torsion_constant(w, h)
            k = _cowper_rectangle(mat.nu)
        elif kind == "circle":
            self.check_keys(g, ("diameter", "radius"))
            which = self.exactly_one(g, ("diameter", "radius"))
            r = self.bounded(g.get(which), _join(gpath, which), gt=0)
            r = r / 2 if which == "diameter" else r
            A = math.pi * r**2
            I2 = I3 = math.pi * r**4 / 4
            J = math.pi * r**4 / 2
            k = _cowper_tube(mat.nu, 0.0)
        else:
            ro, ri = self.tube_radii(g, gpath)
            A = math.pi * (ro**2 - ri**2)
            I2 = I3 = math.pi * (ro**4 - ri**4) / 4
            J = I2 + I3
            k = _cowper_tube(mat.nu, ri / ro)
        if (node := m.get("torsion_constant")) is not None:
            J = self.bounded(node, _join(m.path, "torsion_constant"), gt=0)
        if (node := m.get("shear_factor")) is not None:
            k = self.bounded(node, _join(m.path, "shear_factor"), gt=0)
        E, G, rho = mat.E, mat.G, mat.density
        geometry = {"A": A, "I2": I2, "I3": I3, "J": J, "As2": k * A, "As3": k * A, "k": k}
        return Section(name=name, EA=E * A, GA2=G * k * A, GA3=G * k * A, GJ=G * J,
                       EI2=E * I2, EI3=E * I3, mass=rho * A, J2=rho * I2, J3=rho * I3,
                       shape=kind, geometry=geometry)

    def tube_radii(self, g: _Map, gpath: str) -> tuple[float, float]:
        outer_keys = ("outer_diameter", "outer_radius")
        inner_keys = ("inner_diameter", "inner_radius", "thickness")
        self.check_keys(g, (*outer_keys, *inner_keys))
        ok = self.exactly_one(g, outer_keys)
        ik = self.exactly_one(g, inner_keys)
        ro = self.bounded(g.get(ok), _join(gpath, ok), gt=0)
        ro = ro / 2 if ok == "outer_diameter" else ro
        inode = g.get(ik)
        ipath = _join(gpath, ik)
        if ik == "thickness":
            th = self.bounded(inode, ipath, gt=0)
            if th > ro:
                raise self.error(f"thickness {th:g} exceeds the outer radius {ro:g}", inode,
                                 ipath)
            ri = ro - th
        else:
            ri = self.bounded(inode, ipath, ge=0)
            ri = ri / 2 if ik == "inner_diameter" else ri
            if ri >= ro:
                raise self.error(f"inner size must be smaller than the outer one "
                                 f"(radii {ri:g} >= {ro:g})", inode, ipath)
        return ro, ri

    # -- nodes --
    def read_nodes(self, top: _Map) -> None:
        fast = _FAST_ENTITIES
        for name, knode, vnode in top.items():
            if fast and (x := _fast_vec3(vnode)) is not None and _fast_name(name):
                self.nodes[name] = NodeDef(name, x, knode.start_mark.line + 1)
                continue
            self.name(knode, name, "nodes", dotted=False)
            x = self.vec3(vnode, _join("nodes", name))
            self.nodes[name] = NodeDef(name=name, x=x, line=_line(knode))

    def node_ref(self, node: Node, path: str, *, generated: bool) -> str:
        name = self.ref(node, path)
        if name in self.nodes:
            return name
        beam, dot, index = name.rpartition(".")
        if generated and dot and beam in self.beams and index.isdigit():
            n = self.beams[beam].elements
            if 1 <= int(index) < n:
                return name
            inner = f"`{beam}.1` … `{beam}.{n - 1}`" if n > 1 else "none"
            raise self.error(f"beam `{beam}` has no generated node {index}; its inner nodes "
                             f"are {inner}", node, path)
        extra = " (and generated inner nodes `beam.1`, …)" if generated and self.beams else ""
        raise self.error(f"unknown node `{name}`{_suggest(name, self.nodes)}; known: "
                         f"{_listing(list(self.nodes))}{extra}", node, path)

    # -- beams --
    BEAM_KEYS = ("section", "from", "to", "elements", "arc", "orientation", "formulation")

    def read_beams(self, top: _Map) -> None:
        coords = np.array([n.x for n in self.nodes.values()]) if self.nodes else np.zeros((1, 3))
        size = float(np.linalg.norm(coords.max(axis=0) - coords.min(axis=0)))
        fast = _FAST_ENTITIES
        for name, knode, vnode in top.items():
            if fast and (beam := self.fast_beam(name, knode, vnode, size)) is not None:
                self.beams[name] = beam
                continue
            self.name(knode, name, "beams", dotted=False)
            path = _join("beams", name)
            m = self.mapping(vnode, path)
            self.check_keys(m, self.BEAM_KEYS, required=("section", "from", "to"))
            snode = m.get("section")
            section = self.ref(snode, _join(path, "section"))
            if section not in self.sections:
                raise self.error(f"unknown section `{section}`{_suggest(section, self.sections)};"
                                 f" known: {_listing(list(self.sections))}", snode,
                                 _join(path, "section"))
            start = self.node_ref(m.get("from"), _join(path, "from"), generated=False)
            end = self.node_ref(m.get("to"), _join(path, "to"), generated=False)
            if start == end:
                raise self.error(f"`from` and `to` are the same node `{start}`", m.get("to"),
                                 _join(path, "to"))
            elements = 1
            if (e := m.get("elements")) is not None:
                elements = self.integer(e, _join(path, "elements"), ge=1)
            a = np.array(self.nodes[start].x)
            b = np.array(self.nodes[end].x)
            chord = b - a
            length = float(np.linalg.norm(chord))
            if length <= ZERO_LENGTH_TOL * size:
                raise self.error(f"zero-length beam: nodes `{start}` and `{end}` are at the "
                                 "same place", m.get("to"), _join(path, "to"))
            arc_center: Vector3 | None = None
            tangents: list[np.ndarray] = []
            if "arc" in m:
                arc_center, tangents = self.read_arc(m, path, a, b, elements)
            orientation: Vector3 = (0.0, 0.0, 1.0)
            opath = _join(path, "orientation")
            onode = m.get("orientation")
            if onode is not None:
                orientation = self.vec3(onode, opath)
            o = np.array(orientation)
            onorm = float(np.linalg.norm(o))
            if onorm == 0.0:
                raise self.error("orientation must not be the zero vector", onode or m.node,
                                 opath)
            axes = [("the beam axis", chord / length)]
            if arc_center is not None:
                axes += [(f"the axis of element {i + 1}", t) for i, t in enumerate(tangents)]
            for where, tan in axes:
                if np.linalg.norm(np.cross(o, tan)) <= PARALLEL_TOL * onorm:
                    raise self.error(f"orientation {list(orientation)} is parallel to {where}; "
                                     "give a vector across the beam (it sets section axis 2)",
                                     onode or m.node, opath)
            formulation = "objective"
            if (f := m.get("formulation")) is not None:
                formulation = self.choice(f, _join(path, "formulation"), ("objective", "paper"))
            self.beams[name] = BeamDef(name=name, section=section, start=start, end=end,
                                       elements=elements, arc_center=arc_center,
                                       orientation=orientation,
                                       formulation=formulation,  # type: ignore[arg-type]
                                       line=_line(knode))

    _BEAM_KEY_SET = frozenset(BEAM_KEYS)
    _FORMULATIONS = frozenset(("objective", "paper"))

    def fast_beam(self, name: str, knode: Node, vnode: Node, size: float) -> BeamDef | None:
        """The BeamDef of a typical entry of the reader's tree, as the body of read_beams'
        loop makes it, or None (anything unusual, or an error: the general code reads it)."""
        if type(vnode) is not MappingNode or not _fast_name(name):
            return None
        f: dict[str, Node] = {}
        for k, v in vnode.value:
            if type(k) is not ScalarNode or k.tag != _STR_TAG:
                return None
            key = k.value                   # BEAM_KEYS: ASCII, not read as numbers
            if key not in self._BEAM_KEY_SET or key in f:
                return None
            f[key] = v
        section = _fast_ref(f.get("section"))
        start = _fast_ref(f.get("from"))
        end = _fast_ref(f.get("to"))
        nodes = self.nodes
        if section not in self.sections or start not in nodes or end not in nodes \
                or start == end:
            return None
        elements = 1
        if (e := f.get("elements")) is not None:
            elements = e.pyvalue if type(e) is ScalarNode else None
            if type(elements) is not int or elements < 1:
                return None
        a, b = nodes[start].x, nodes[end].x
        dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        l2 = _sq(dx, dy, dz)
        lo, hi = _SANE2
        tol = ZERO_LENGTH_TOL * size
        if not (lo < l2 < hi and l2 > tol * tol * (1 + 1e-6)):
            return None                     # (zero length: decided by numpy's norm)
        length = math.sqrt(l2)
        tangents = [(dx / length, dy / length, dz / length)]
        arc_center: Vector3 | None = None
        if (anode := f.get("arc")) is not None:
            arc = self.fast_arc(anode, a, b, elements)
            if arc is None:
                return None
            arc_center, more = arc
            tangents += more
        orientation: Vector3 = (0.0, 0.0, 1.0)
        if (onode := f.get("orientation")) is not None:
            orientation = _fast_vec3(onode)     # type: ignore[assignment]
            if orientation is None:
                return None
        onorm2 = _sq(*orientation)
        if not lo < onorm2 < hi or not _across(orientation, onorm2, tangents):
            return None
        formulation = "objective"
        if (fnode := f.get("formulation")) is not None:
            if type(fnode) is not ScalarNode or fnode.tag != _STR_TAG \
                    or fnode.value not in self._FORMULATIONS:
                return None
            formulation = fnode.value
        # positional (the fields' order): a third faster than by keyword
        return BeamDef(name, section, start, end, elements,  # type: ignore[arg-type]
                       arc_center, orientation, formulation,  # type: ignore[arg-type]
                       knode.start_mark.line + 1)

    def fast_arc(self, anode: Node, a: Vector3, b: Vector3, elements: int
                 ) -> tuple[Vector3, list[tuple[float, float, float]]] | None:
        """read_arc's center and element tangents when its checks surely pass (margins on
        the tolerances where numpy's norms enter), else None."""
        if type(anode) is not MappingNode or len(anode.value) != 1 or elements > 100_000:
            return None                     # (a huge subdivision: as the general code)
        k, cnode = anode.value[0]
        if type(k) is not ScalarNode or k.tag != _STR_TAG or k.value != "center":
            return None
        center = _fast_vec3(cnode)
        if center is None:
            return None
        ra_vec = (a[0] - center[0], a[1] - center[1], a[2] - center[2])
        rb_vec = (b[0] - center[0], b[1] - center[1], b[2] - center[2])
        ra2, rb2 = _sq(*ra_vec), _sq(*rb_vec)
        lo, hi = _SANE2
        if not (lo < ra2 < hi and lo < rb2 < hi):
            return None
        ra, rb = math.sqrt(ra2), math.sqrt(rb2)
        big = max(ra, rb)
        if not abs(ra - rb) < (ARC_RADIUS_RTOL - 1e-9) * big:
            return None
        normal = _cross(ra_vec, rb_vec)
        n2 = _sq(*normal)
        if not (lo < n2 < hi and n2 > (PARALLEL_TOL * ra * rb) ** 2 * (1 + 1e-6)):
            return None
        nn = math.sqrt(n2)
        theta = math.atan2(nn, ra_vec[0] * rb_vec[0] + ra_vec[1] * rb_vec[1]
                           + ra_vec[2] * rb_vec[2])
        e1 = (ra_vec[0] / ra, ra_vec[1] / ra, ra_vec[2] / ra)
        e2 = _cross((normal[0] / nn, normal[1] / nn, normal[2] / nn), e1)
        tangents = []
        for i in range(elements):
            p = (i + 0.5) * theta / elements
            s, c = -math.sin(p), math.cos(p)
            tangents.append((s * e1[0] + c * e2[0], s * e1[1] + c * e2[1],
                             s * e1[2] + c * e2[2]))
        return center, tangents

    def read_arc(self, m: _Map, path: str, a: np.ndarray, b: np.ndarray,
                 elements: int) -> tuple[Vector3, list[np.ndarray]]:
        apath = _join(path, "arc")
        arc = self.mapping(m.get("arc"), apath)
        self.check_keys(arc, ("center",), required=("center",))
        cnode = arc.get("center")
        cpath = _join(apath, "center")
        center = self.vec3(cnode, cpath)
        c = np.array(center)
        ra_vec, rb_vec = a - c, b - c
        ra, rb = float(np.linalg.norm(ra_vec)), float(np.linalg.norm(rb_vec))
        if abs(ra - rb) > ARC_RADIUS_RTOL * max(ra, rb):
            raise self.error(f"arc center is not equidistant from the end nodes (radii "
                             f"{ra:.6g} and {rb:.6g})", cnode, cpath)
        normal = np.cross(ra_vec, rb_vec)
        if np.linalg.norm(normal) <= PARALLEL_TOL * ra * rb:
            raise self.error("arc center is collinear with the end nodes: the arc is undefined "
                             "(split a half circle into two beams)", cnode, cpath)
        # chord directions of the elements: tangents at the mid-angles of the subdivision
        theta = math.atan2(float(np.linalg.norm(normal)), float(ra_vec @ rb_vec))
        e1 = ra_vec / ra
        e2 = np.cross(normal / np.linalg.norm(normal), e1)
        phi = (np.arange(elements) + 0.5) * theta / elements
        tangents = [-math.sin(p) * e1 + math.cos(p) * e2 for p in phi]
        return center, tangents

    # -- supports --
    def read_supports(self, top: _Map) -> dict[str, SupportDef]:
        supports: dict[str, SupportDef] = {}
        for _, knode, vnode in top.items():
            node = self.node_ref(knode, "supports", generated=True)
            path = _join("supports", node)
            if isinstance(vnode, SequenceNode):
                dofs: list[str] = []
                if not vnode.value:
                    raise self.error("expected at least one dof", vnode, path)
                for i, item in enumerate(vnode.value):
                    dof = self.choice(item, _join(path, i), DOF_NAMES)
                    if dof in dofs:
                        raise self.error(f"dof `{dof}` given twice", item, _join(path, i))
                    dofs.append(dof)
                fixed = tuple(d for d in DOF_NAMES if d in dofs)
            else:
                kind = self.choice(vnode, path, ("clamp", "pinned"))
                fixed = DOF_NAMES if kind == "clamp" else DOF_NAMES[:3]
            supports[node] = SupportDef(node=node, dofs=fixed, line=_line(knode))
        return supports

    # -- rigid bodies, point masses --
    RIGID_BODY_KEYS = ("node", "mass", "inertia", "axes", "center_of_mass", "attached")

    def read_rigid_bodies(self, top: _Map) -> dict[str, RigidBodyDef]:
        bodies: dict[str, RigidBodyDef] = {}
        by_node: dict[str, str] = {}
        for name, knode, vnode in top.items():
            self.name(knode, name, "rigid_bodies")
            path = _join("rigid_bodies", name)
            m = self.mapping(vnode, path)
            self.check_keys(m, self.RIGID_BODY_KEYS, required=("node", "mass", "inertia"))
            nnode = m.get("node")
            node = self.node_ref(nnode, _join(path, "node"), generated=True)
            attached: list[str] = []
            if (anode := m.get("attached")) is not None:
                apath = _join(path, "attached")
                for i, item in enumerate(self.sequence(anode, apath)):
                    other = self.node_ref(item, _join(apath, i), generated=True)
                    if other == node:
                        raise self.error(f"`{other}` is the body's own node", item,
                                         _join(apath, i))
                    if other in attached:
                        raise self.error(f"node `{other}` listed twice", item, _join(apath, i))
                    attached.append(other)
            if node in by_node:
                raise self.error(f"node `{node}` already carries rigid body `{by_node[node]}`; "
                                 f"one rigid body per node (merge `{by_node[node]}` and "
                                 f"`{name}`)", nnode, _join(path, "node"))
            mass = self.bounded(m.get("mass"), _join(path, "mass"), gt=0)
            inertia = self.inertia_tensor(m, path)
            com: Vector3 = (0.0, 0.0, 0.0)
            if (c := m.get("center_of_mass")) is not None:
                com = self.vec3(c, _join(path, "center_of_mass"))
            by_node[node] = name
            bodies[name] = RigidBodyDef(name=name, node=node, mass=mass, inertia=inertia,
                                        center_of_mass=com, attached=tuple(attached),
                                        line=_line(knode))
        return bodies

    def inertia_tensor(self, m: _Map, path: str) -> tuple[tuple[float, float, float], ...]:
        """`inertia` (principal moments with optional `axes`, or a full 3 x 3 tensor)."""
        inode = m.get("inertia")
        ipath = _join(path, "inertia")
        rows = inode.value if isinstance(inode, SequenceNode) else None
        if rows and all(isinstance(r, SequenceNode) for r in rows):
            if "axes" in m:
                raise self.error("`axes` goes with principal moments `inertia: [I1, I2, I3]`; "
                                 "a full inertia tensor is already in the body frame",
                                 m.key_node("axes"), path)
            t = self.matrix3(inode, ipath)
            scale = float(np.abs(t).max())
            asym = float(np.abs(t - t.T).max())
            if asym > INERTIA_RTOL * scale:
                i, j = np.unravel_index(int(np.argmax(np.abs(t - t.T))), t.shape)
                raise self.error(f"the inertia tensor is not symmetric: [{i}][{j}] = "
                                 f"{t[i, j]:g} but [{j}][{i}] = {t[j, i]:g}", inode, ipath)
            t = (t + t.T) / 2
            moments = np.linalg.eigvalsh(t)
            if moments[0] <= 0:
                raise self.error(f"not a physical inertia: the tensor is not positive definite "
                                 f"(principal moments {_numbers(moments)})", inode, ipath)
            self.triangle(moments, inode, ipath)
        else:
            if rows and any(isinstance(r, SequenceNode) for r in rows):
                raise self.error("expected principal moments [I1, I2, I3] or a 3 x 3 tensor "
                                 "(3 lists of 3 numbers)", inode, ipath)
            moments = np.array([self.principal_moment(v, _join(ipath, i))
                                for i, v in enumerate(self.vector_nodes(inode, ipath))])
            self.triangle(moments, inode, ipath)
            t = np.diag(moments)
            if (anode := m.get("axes")) is not None:
                a = self.rotation(anode, _join(path, "axes"))
                t = a @ t @ a.T
                t = (t + t.T) / 2
        return tuple((float(r[0]), float(r[1]), float(r[2])) for r in t)

    def principal_moment(self, node: Node, path: str) -> float:
        """A rigid body's principal moment: > 0, with what to give instead of a zero."""
        if self.number(node, path) == 0:
            raise self.error("must be > 0, got 0: a rigid body turns about each axis with "
                             "some inertia (a slender rod about its own axis: give its small "
                             "m r^2 / 2)", node, path)
        return self.bounded(node, path, gt=0)

    def vector_nodes(self, node: Node, path: str, n: int = 3) -> list[Node]:
        if not isinstance(node, SequenceNode):
            raise self.error(f"expected a list of {n} numbers, got {self.show(node)}", node,
                             path)
        if len(node.value) != n:
            raise self.error(f"expected {n} numbers, got {len(node.value)}", node, path)
        return list(node.value)

    def matrix3(self, node: Node, path: str) -> np.ndarray:
        """A 3 x 3 matrix given as a list of 3 rows of 3 numbers."""
        rows = node.value if isinstance(node, SequenceNode) else None
        if rows is None or len(rows) != 3:
            got = f"{len(rows)} rows" if rows is not None else self.show(node)
            raise self.error(f"expected a 3 x 3 matrix (3 lists of 3 numbers), got {got}",
                             node, path)
        return np.array([self.vector(r, _join(path, i)) for i, r in enumerate(rows)])

    def triangle(self, moments: np.ndarray, node: Node, path: str) -> None:
        """Principal moments of a rigid body: each at most the sum of the other two."""
        for i in range(3):
            others = moments[(i + 1) % 3] + moments[(i + 2) % 3]
            if moments[i] > others * (1 + INERTIA_RTOL):
                hint = ("; a thin disk or plate is the limit I_i = sum of the other two: if "
                        "the values are rounded, give more digits"
                        if moments[i] <= others * 1.01 else "")
                raise self.error(f"not a physical inertia: principal moments "
                                 f"{_numbers(moments)} break the triangle inequality "
                                 f"({moments[i]:g} > {others:g}, the sum of the other two)"
                                 f"{hint}", node, path)

    def rotation(self, node: Node, path: str) -> np.ndarray:
        """`axes`: a rotation matrix (columns = principal axes) or a quaternion [w, x, y, z]."""
        if isinstance(node, SequenceNode) and len(node.value) == 4 \
                and not any(isinstance(v, SequenceNode) for v in node.value):
            w, x, y, z = self.vector(node, path, 4)
            norm = math.sqrt(w * w + x * x + y * y + z * z)
            if norm == 0.0:
                raise self.error("the quaternion must not be zero", node, path)
            w, x, y, z = w / norm, x / norm, y / norm, z / norm
            return np.array([
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        if not (isinstance(node, SequenceNode) and node.value
                and all(isinstance(v, SequenceNode) for v in node.value)):
            raise self.error(f"expected a rotation matrix (3 lists of 3 numbers, columns = the "
                             f"principal axes) or a quaternion [w, x, y, z], got "
                             f"{self.show(node)}", node, path)
        a = self.matrix3(node, path)
        err = float(np.abs(a.T @ a - np.eye(3)).max())
        if err > ROTATION_TOL:
            raise self.error(f"the axes matrix is not orthonormal (max |AᵀA − I| = {err:.3g} "
                             f"> {ROTATION_TOL:g})", node, path)
        det = float(np.linalg.det(a))
        if abs(det - 1) > ROTATION_TOL:
            raise self.error(f"the axes matrix is a reflection (det = {det:.6g}, must be +1): "
                             "flip the sign of one column", node, path)
        u, _, vt = np.linalg.svd(a)       # nearest rotation (polar decomposition)
        return u @ vt

    def read_masses(self, top: _Map) -> dict[str, PointMassDef]:
        masses: dict[str, PointMassDef] = {}
        for name, knode, vnode in top.items():
            self.name(knode, name, "masses")
            path = _join("masses", name)
            m = self.mapping(vnode, path)
            self.check_keys(m, ("node", "mass", "inertia"), required=("node", "mass"))
            node = self.node_ref(m.get("node"), _join(path, "node"), generated=True)
            mass = self.bounded(m.get("mass"), _join(path, "mass"), gt=0)
            inertia: Vector3 = (0.0, 0.0, 0.0)
            if (inode := m.get("inertia")) is not None:
                ipath = _join(path, "inertia")
                i1, i2, i3 = (self.bounded(v, _join(ipath, i), ge=0)
                              for i, v in enumerate(self.vector_nodes(inode, ipath)))
                inertia = (i1, i2, i3)
            masses[name] = PointMassDef(name=name, node=node, mass=mass, inertia=inertia,
                                        line=_line(knode))
        return masses

    # -- springs --
    SPRING_KEYS = ("type", "nodes", "stiffness", "damping", "rest_length", "table", "ground",
                   "axes")
    AXIAL_ONLY = ("rest_length", "table")

    def node_position(self, name: str) -> np.ndarray:
        """Initial position of a deck node or a generated inner node `beam.i`."""
        if name in self.nodes:
            return np.array(self.nodes[name].x, dtype=float)
        bname, _, index = name.rpartition(".")
        beam = self.beams[bname]
        a = np.array(self.nodes[beam.start].x, dtype=float)
        b = np.array(self.nodes[beam.end].x, dtype=float)
        s = int(index) / beam.elements
        if beam.arc_center is None:
            return a + s * (b - a)
        c = np.array(beam.arc_center, dtype=float)
        ra, rb = a - c, b - c
        na, nb = float(np.linalg.norm(ra)), float(np.linalg.norm(rb))
        normal = np.cross(ra, rb)
        normal /= np.linalg.norm(normal)
        angle = math.atan2(float(np.linalg.norm(np.cross(ra, rb))), float(ra @ rb))
        u = ra / na
        v = np.cross(normal, u)
        return c + (na + s * (nb - na)) * (math.cos(s * angle) * u + math.sin(s * angle) * v)

    def end_ref(self, node: Node, path: str, what: str) -> str:
        """One end of a spring or joint (``what``): a node, generated `beam.i`, or `ground`."""
        name = self.ref(node, path)
        if name == "ground":
            if "ground" in self.nodes:
                raise self.error("`ground` is ambiguous here: a node is named `ground` (rename "
                                 f"that node; `ground` in a {what} means the fixed ground)",
                                 node, path)
            return name
        return self.node_ref(node, path, generated=True)

    def two_ends(self, m: _Map, path: str, what: str) -> tuple[str, str]:
        """`nodes: [end1, end2]` of a spring or joint: two different ends, at most one ground."""
        npath = _join(path, "nodes")
        nnode = m.get("nodes")
        if not isinstance(nnode, SequenceNode) or len(nnode.value) != 2:
            got = (f"{len(nnode.value)}" if isinstance(nnode, SequenceNode)
                   else self.show(nnode))
            raise self.error(f"expected 2 node names (one may be `ground`), got {got}",
                             nnode, npath)
        a, b = (self.end_ref(v, _join(npath, i), what) for i, v in enumerate(nnode.value))
        if a == b:
            problem = (f"a {what} needs at least one node" if a == "ground"
                       else f"a {what} joins two different nodes")
            raise self.error(f"both ends are `{a}`: {problem}", nnode.value[1], _join(npath, 1))
        return a, b

    def nonnegative(self, node: Node, path: str, n: int) -> tuple[float, ...]:
        return tuple(self.bounded(v, _join(path, i), ge=0)
                     for i, v in enumerate(self.vector_nodes(node, path, n)))

    def spring_table(self, node: Node, path: str) -> tuple[tuple[float, float], ...]:
        rows = self.sequence(node, path)
        if len(rows) < 2:
            raise self.error(f"expected at least 2 [deflection, force] points, got {len(rows)}",
                             node, path)
        table: list[tuple[float, float]] = []
        for i, row in enumerate(rows):
            rpath = _join(path, i)
            if not isinstance(row, SequenceNode):
                raise self.error(f"expected a [deflection, force] pair, got {self.show(row)}",
                                 row, rpath)
            d, f = self.vector(row, rpath, 2)
            if table and d <= table[-1][0]:
                raise self.error(f"deflections must be strictly increasing: {d:g} after "
                                 f"{table[-1][0]:g}", row, rpath)
            table.append((d, f))
        return tuple(table)

    def read_springs(self, top: _Map) -> dict[str, SpringDef]:
        springs: dict[str, SpringDef] = {}
        coords = np.array([n.x for n in self.nodes.values()]) if self.nodes else np.zeros((1, 3))
        size = float(np.linalg.norm(coords.max(axis=0) - coords.min(axis=0)))
        for name, knode, vnode in top.items():
            self.name(knode, name, "springs")
            path = _join("springs", name)
            m = self.mapping(vnode, path)
            self.check_keys(m, self.SPRING_KEYS, required=("nodes",))
            kind = "axial"
            if (tnode := m.get("type")) is not None:
                kind = self.choice(tnode, _join(path, "type"), ("axial", "bushing"))
            ends = self.two_ends(m, path, "spring")
            grounded = "ground" in ends
            ground: Vector3 | None = None
            if (gnode := m.get("ground")) is not None:
                if not grounded:
                    raise self.error("`ground` is the fixed point of a spring to the ground; "
                                     "neither end is `ground`", m.key_node("ground"), path)
                ground = self.vec3(gnode, _join(path, "ground"))
            if kind == "axial":
                spring = self.axial_spring(name, m, path, ends, ground, size)
            else:
                spring = self.bushing_spring(name, m, path, ends, ground)
            springs[name] = dataclasses.replace(spring, line=_line(knode))
        return springs

    def axial_spring(self, name: str, m: _Map, path: str, ends: tuple[str, ...],
                     ground: Vector3 | None, size: float) -> SpringDef:
        if "axes" in m:
            raise self.error("`axes` applies to bushings (`type: bushing`); an axial spring "
                             "acts along the line between its ends", m.key_node("axes"), path)
        if "stiffness" in m and "table" in m:
            raise self.error("give only one of stiffness, table", m.key_node("table"), path)
        if not any(k in m for k in ("stiffness", "table", "damping")):
            raise self.error("expected `stiffness`, `table` or `damping`", m.node, path)
        if "ground" in ends and ground is None:
            raise self.error("an axial spring to the ground needs the fixed point `ground: "
                             "[x, y, z]` (away from the node: the spring acts along the line "
                             "between them)", m.node, path)
        stiffness = 0.0
        if (n := m.get("stiffness")) is not None:
            stiffness = self.bounded(n, _join(path, "stiffness"), ge=0)
        damping = 0.0
        if (n := m.get("damping")) is not None:
            damping = self.bounded(n, _join(path, "damping"), ge=0)
        rest_length = None
        if (n := m.get("rest_length")) is not None:
            rest_length = self.bounded(n, _join(path, "rest_length"), ge=0)
        table = None
        if (n := m.get("table")) is not None:
            table = self.spring_table(n, _join(path, "table"))
        pos = [np.array(ground, dtype=float) if e == "ground" else self.node_position(e)
               for e in ends]
        if float(np.linalg.norm(pos[1] - pos[0])) <= ZERO_LENGTH_TOL * max(size, 1.0):
            where = "the ground point" if "ground" in ends else f"`{ends[1]}`"
            node = next(e for e in ends if e != "ground")
            raise self.error(f"zero-length axial spring: `{node}` and {where} are at the same "
                             "place, so its direction is undefined (use `type: bushing`)",
                             m.get("ground") or m.get("nodes"), path)
        return SpringDef(name=name, type="axial", nodes=(ends[0], ends[1]),
                         stiffness=(stiffness,), damping=(damping,), rest_length=rest_length,
                         table=table, ground=ground)

    def bushing_spring(self, name: str, m: _Map, path: str, ends: tuple[str, ...],
                       ground: Vector3 | None) -> SpringDef:
        for key in self.AXIAL_ONLY:
            if key in m:
                raise self.error(f"`{key}` applies to axial springs, not to bushings",
                                 m.key_node(key), path)
        if "stiffness" not in m and "damping" not in m:
            raise self.error("expected `stiffness`, `damping` or both", m.node, path)
        stiffness = damping = (0.0,) * 6
        if (n := m.get("stiffness")) is not None:
            stiffness = self.nonnegative(n, _join(path, "stiffness"), 6)
        if (n := m.get("damping")) is not None:
            damping = self.nonnegative(n, _join(path, "damping"), 6)
        axes = None
        if (n := m.get("axes")) is not None:
            a = self.rotation(n, _join(path, "axes"))
            axes = tuple((float(r[0]), float(r[1]), float(r[2])) for r in a)
        return SpringDef(name=name, type="bushing", nodes=(ends[0], ends[1]),
                         stiffness=stiffness, damping=damping, ground=ground, axes=axes)

    # -- joints --
    JOINT_KEYS = ("type", "nodes", "axis", "axis_b", "point")
    JOINT_TYPES = ("rigid", "spherical", "hinge", "cylindrical", "prismatic", "universal")
    AXIS_REQUIRED = ("hinge", "cylindrical", "prismatic", "universal")
    AXIS_MEANING = {"hinge": "the hinge axis", "cylindrical": "the cylinder axis",
                    "prismatic": "the slide axis", "universal": "the axis on the first end"}

    def unit(self, node: Node, path: str) -> Vector3:
        """A non-zero 3-vector, normalised."""
        v = self.vec3(node, path)
        big = max(abs(c) for c in v)
        if big > 1e150:   # the squares would overflow: scale it first
            v = (v[0] / big, v[1] / big, v[2] / big)
        norm = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
        if norm == 0.0:
            raise self.error("must not be the zero vector (it gives a direction)", node, path)
        return (v[0] / norm, v[1] / norm, v[2] / norm)

    def read_joints(self, top: _Map) -> dict[str, JointDef]:
        joints: dict[str, JointDef] = {}
        for name, knode, vnode in top.items():
            self.name(knode, name, "joints")
            path = _join("joints", name)
            m = self.mapping(vnode, path)
            self.check_keys(m, self.JOINT_KEYS, required=("type", "nodes"))
            kind = self.choice(m.get("type"), _join(path, "type"), self.JOINT_TYPES)
            ends = self.two_ends(m, path, "joint")
            axis: Vector3 | None = None
            if (anode := m.get("axis")) is not None:
                if kind == "spherical":
                    raise self.error("`axis` does not apply to a spherical joint (it locks the "
                                     "3 translations and leaves every rotation free)",
                                     m.key_node("axis"), path)
                axis = self.unit(anode, _join(path, "axis"))
            elif kind in self.AXIS_REQUIRED:
                raise self.error(f"missing `axis` (a {kind} joint needs "
                                 f"{self.AXIS_MEANING[kind]})", m.node, path)
            axis_b: Vector3 | None = None
            if (bnode := m.get("axis_b")) is not None:
                if kind != "universal":
                    raise self.error(f"`axis_b` applies to universal joints only, not to a "
                                     f"{kind} joint", m.key_node("axis_b"), path)
                bpath = _join(path, "axis_b")
                axis_b = self.unit(bnode, bpath)
                assert axis is not None
                cos = sum(a * b for a, b in zip(axis, axis_b, strict=True))
                if abs(cos) > NORMAL_TOL:
                    angle = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
                    raise self.error(f"axis_b {_numbers(axis_b)} is not normal to axis "
                                     f"{_numbers(axis)} (cos = {cos:.6g}, angle {angle:.6g} "
                                     f"degrees; |cos| must be <= {NORMAL_TOL:g})", bnode, bpath)
            elif kind == "universal":
                raise self.error("missing `axis_b` (a universal joint needs the axis on the "
                                 "second end, normal to `axis`)", m.node, path)
            point: Vector3 | None = None
            if (pnode := m.get("point")) is not None:
                point = self.vec3(pnode, _join(path, "point"))
            joints[name] = JointDef(name=name, type=kind,  # type: ignore[arg-type]
                                    nodes=ends, axis=axis, axis_b=axis_b, point=point,
                                    line=_line(knode))
        return joints

    # -- initial conditions --
    def read_initial(self, top: _Map, supports: dict[str, SupportDef]) -> dict[str, InitialDef]:
        initial: dict[str, InitialDef] = {}
        for _, knode, vnode in top.items():
            node = self.node_ref(knode, "initial", generated=True)
            path = _join("initial", node)
            m = self.mapping(vnode, path)
            self.check_keys(m, ("velocity", "angular_velocity", "frame"))
            if "velocity" not in m and "angular_velocity" not in m:
                raise self.error("expected `velocity`, `angular_velocity` or both", m.node or
                                 knode, path)
            kw: dict[str, Any] = {}
            for key in ("velocity", "angular_velocity"):
                if (n := m.get(key)) is not None:
                    kw[key] = self.vec3(n, _join(path, key))
            if (fnode := m.get("frame")) is not None:
                if "angular_velocity" not in m:
                    raise self.error("`frame` applies to `angular_velocity` (`velocity` is "
                                     "always global)", m.key_node("frame"), path)
                kw["frame"] = self.choice(fnode, _join(path, "frame"), ("global", "body"))
            fixed = supports[node].dofs if node in supports else ()
            checks = [("velocity", DOF_NAMES[:3])]
            if kw.get("frame", "global") == "global":
                checks.append(("angular_velocity", DOF_NAMES[3:]))
            for key, dofs in checks:
                for value, dof in zip(kw.get(key, (0.0, 0.0, 0.0)), dofs, strict=True):
                    if value != 0.0 and dof in fixed:
                        raise self.error(f"dof `{dof}` of node `{node}` is fixed by its "
                                         f"support, so its initial {key.replace('_', ' ')} "
                                         f"must be 0, got {value:g}", m.get(key),
                                         _join(path, key))
            initial[node] = InitialDef(node=node, **kw, line=_line(knode))
        return initial

    # -- functions --
    def read_functions(self, top: _Map) -> None:
        for name, knode, vnode in top.items():
            self.name(knode, name, "functions")
            self.functions[name] = self.function(vnode, _join("functions", name), name)

    def function_ref(self, node: Node, path: str, inline_name: str) -> str | None:
        if isinstance(node, MappingNode):
            if inline_name in self.functions:
                raise self.error(f"a deck function is already named `{inline_name}`; rename it",
                                 node, path)
            self.functions[inline_name] = self.function(node, path, inline_name)
            return inline_name
        value = self.scalar(node, path)
        if value is None:
            return None
        name = self.ref(node, path)
        if name not in self.functions:
            raise self.error(f"unknown function `{name}`{_suggest(name, self.functions)}; "
                             f"known: {_listing(list(self.functions))}", node, path)
        return name

    # -- loads --
    LOAD_KINDS = {
        "force": ("node", "force", "frame", "function"),
        "moment": ("node", "moment", "frame", "function"),
        "distributed_force": ("beam", "distributed_force", "function"),
        "gravity": ("gravity", "function"),
    }

    _LOAD_KEY_SET = frozenset(k for v in LOAD_KINDS.values() for k in v)
    _FRAMES = frozenset(("global", "body"))

    def fast_load(self, item: Node) -> NodalLoad | DistributedLoad | GravityLoad | None:
        """The load of a typical item of the reader's tree (no function, or a deck function by
        name; a deck node or beam), as the body of read_loads' loop makes it, or None."""
        if type(item) is not MappingNode:
            return None
        f: dict[str, Node] = {}
        for k, v in item.value:
            if type(k) is not ScalarNode or k.tag != _STR_TAG:
                return None
            key = k.value                   # load keys: ASCII, not read as numbers
            if key not in self._LOAD_KEY_SET or key in f:
                return None
            f[key] = v
        present = [k for k in self.LOAD_KINDS if k in f]
        if len(present) != 1:
            return None
        kind = present[0]
        valid = self.LOAD_KINDS[kind]
        if any(k not in valid for k in f) or any(
                k not in f for k in (valid[:2] if kind != "gravity" else (kind,))):
            return None
        vector = _fast_vec3(f[kind])
        if vector is None:
            return None
        function = None
        if (fnode := f.get("function")) is not None:
            function = _fast_ref(fnode)
            if function is None or function not in self.functions:
                return None
        line = item.start_mark.line + 1
        if kind == "force" or kind == "moment":
            node = _fast_ref(f["node"])
            if node not in self.nodes:
                return None                 # (or a generated node: the general code)
            frame = "global"
            if (fr := f.get("frame")) is not None:
                if type(fr) is not ScalarNode or fr.tag != _STR_TAG \
                        or fr.value not in self._FRAMES:
                    return None
                frame = fr.value
            return NodalLoad(node=node, kind=kind, vector=vector,  # type: ignore[arg-type]
                             frame=frame, function=function,  # type: ignore[arg-type]
                             line=line)
        if kind == "distributed_force":
            beam = _fast_ref(f["beam"])
            if beam not in self.beams:
                return None
            return DistributedLoad(beam=beam, vector=vector,  # type: ignore[arg-type]
                                   function=function, line=line)
        return GravityLoad(vector=vector, function=function, line=line)

    def read_loads(self, items: list[Node]) -> list[NodalLoad | DistributedLoad | GravityLoad]:
        loads: list[NodalLoad | DistributedLoad | GravityLoad] = []
        fast = _FAST_ENTITIES
        for i, item in enumerate(items):
            if fast and (load := self.fast_load(item)) is not None:
                loads.append(load)
                continue
            path = _join("loads", i)
            m = self.mapping(item, path)
            self.check_keys(m, tuple(dict.fromkeys(k for v in self.LOAD_KINDS.values()
                                                   for k in v)))
            kind = self.exactly_one(m, tuple(self.LOAD_KINDS))
            valid = self.LOAD_KINDS[kind]
            self.check_keys(m, valid, required=valid[:2] if kind != "gravity" else (kind,))
            vector = self.vec3(m.get(kind), _join(path, kind))
            function = None
            if (fnode := m.get("function")) is not None:
                function = self.function_ref(fnode, _join(path, "function"), path)
            line = _line(item)
            if kind in ("force", "moment"):
                node = self.node_ref(m.get("node"), _join(path, "node"), generated=True)
                frame = "global"
                if (fr := m.get("frame")) is not None:
                    frame = self.choice(fr, _join(path, "frame"), ("global", "body"))
                loads.append(NodalLoad(node=node, kind=kind, vector=vector,  # type: ignore[arg-type]
                                       frame=frame, function=function,  # type: ignore[arg-type]
                                       line=line))
            elif kind == "distributed_force":
                bnode = m.get("beam")
                beam = self.ref(bnode, _join(path, "beam"))
                if beam not in self.beams:
                    raise self.error(f"unknown beam `{beam}`{_suggest(beam, self.beams)}; known: "
                                     f"{_listing(list(self.beams))}", bnode, _join(path, "beam"))
                loads.append(DistributedLoad(beam=beam, vector=vector, function=function,
                                             line=line))
            else:
                loads.append(GravityLoad(vector=vector, function=function, line=line))
        return loads

    # -- imposed motions --
    MOTION_KINDS = {
        "displacement": ("node", "displacement", "function"),
        "angle": ("joint", "angle", "function"),
        "travel": ("joint", "travel", "function"),
        "equal": ("equal", "direction"),
        "rotation": ("node", "rotation", "function"),
    }
    MOTION_JOINTS = {"angle": ("hinge", "cylindrical"), "travel": ("prismatic", "cylindrical")}

    def read_motions(self, items: list[Node], joints: dict[str, JointDef]) -> list[MotionDef]:
        motions: list[MotionDef] = []
        for i, item in enumerate(items):
            path = _join("motions", i)
            m = self.mapping(item, path)
            self.check_keys(m, tuple(dict.fromkeys(k for v in self.MOTION_KINDS.values()
                                                   for k in v)))
            kind = self.exactly_one(m, tuple(self.MOTION_KINDS))
            valid = self.MOTION_KINDS[kind]
            self.check_keys(m, valid, required=valid[:2])
            function = None
            if (fnode := m.get("function")) is not None:
                function = self.function_ref(fnode, _join(path, "function"), path)
            line = _line(item)
            if kind == "equal":
                enode = m.get("equal")
                epath = _join(path, "equal")
                ends = self.sequence(enode, epath)
                if len(ends) != 2:
                    raise self.error(f"expected two nodes, got {len(ends)}", enode, epath)
                a, b = (self.node_ref(e, _join(epath, k), generated=True)
                        for k, e in enumerate(ends))
                if a == b:
                    raise self.error(f"the two nodes are the same (`{a}`)", enode, epath)
                direction = self.nonzero_vector(m.get("direction"), _join(path, "direction"))
                motions.append(MotionDef(kind="equal", node=a, other=b, vector=direction,
                                         line=line))
                continue
            if kind in ("displacement", "rotation"):
                node = self.node_ref(m.get("node"), _join(path, "node"), generated=True)
                vector = self.nonzero_vector(m.get(kind), _join(path, kind))
                motions.append(MotionDef(kind=kind, node=node, vector=vector,
                                         function=function, line=line))
                continue
            jnode = m.get("joint")
            jpath = _join(path, "joint")
            joint = self.ref(jnode, jpath)
            if joint not in joints:
                raise self.error(f"unknown joint `{joint}`{_suggest(joint, joints)}; known: "
                                 f"{_listing(list(joints))}", jnode, jpath)
            types = self.MOTION_JOINTS[kind]
            if (jtype := joints[joint].type) not in types:
                other = [k for k, t in self.MOTION_JOINTS.items() if jtype in t]
                hint = f" (use `{other[0]}` for a {jtype} joint)" if other else ""
                raise self.error(f"joint `{joint}` is a {jtype} joint; `{kind}` drives a "
                                 f"{' or '.join(types)} joint{hint}", jnode, jpath)
            amplitude = self.number(m.get(kind), _join(path, kind))
            motions.append(MotionDef(kind=kind, joint=joint,  # type: ignore[arg-type]
                                     amplitude=amplitude, function=function, line=line))
        return motions

    def nonzero_vector(self, node: Node, path: str) -> Vector3:
        """A non-zero 3-vector, kept as given (its length is the amplitude)."""
        v = self.vec3(node, path)
        if v == (0.0, 0.0, 0.0):
            raise self.error("must not be the zero vector (it gives the direction and the "
                             "amplitude of the motion)", node, path)
        return v

    # -- analysis, output --
    COMMON_ANALYSIS_KEYS = ("tolerance", "max_iterations", "max_cuts", "line_search",
                            "retraction", "predictor", "max_rotation_step", "newton",
                            "jacobian")
    STATIC_KEYS = ("steps", "times", "chord_fit")
    DYNAMIC_KEYS = ("step", "integrator", "beam_mass", "output_every", "preload_steps",
                    "accuracy", "global_error")
    ANALYSIS_KEYS = ("type", *STATIC_KEYS, "end", *DYNAMIC_KEYS, *COMMON_ANALYSIS_KEYS)

    def read_analysis(self, m: _Map) -> AnalysisDef:
        self.check_keys(m, self.ANALYSIS_KEYS)
        p = "analysis"
        kind = "static"
        if (tnode := m.get("type")) is not None:
            kind = self.choice(tnode, _join(p, "type"), ("static", "dynamic"))
        kw: dict[str, Any] = {"type": kind}
        if kind == "static":
            for key in self.DYNAMIC_KEYS:
                if key in m:
                    raise self.error(f"`{key}` is only for dynamic analyses (add `type: "
                                     "dynamic`)", m.key_node(key), p)
            self.read_static_times(m, kw)
        else:
            if "chord_fit" in m:
                raise self.error("`chord_fit` is only for static analyses (the Newton "
                                 "corrections of a dynamic step are not moved by it)",
                                 m.key_node("chord_fit"), p)
            for key in self.STATIC_KEYS:
                if key in m:
                    raise self.error(f"`{key}` is only for static analyses; a dynamic analysis "
                                     "takes `step` and `end`", m.key_node(key), p)
            self.read_dynamic(m, kw)
        if (n := m.get("tolerance")) is not None:
            kw["tolerance"] = self.bounded(n, _join(p, "tolerance"), gt=0, le=1e-2)
        if (n := m.get("max_iterations")) is not None:
            kw["max_iterations"] = self.integer(n, _join(p, "max_iterations"), ge=1)
        if (n := m.get("max_cuts")) is not None:
            kw["max_cuts"] = self.integer(n, _join(p, "max_cuts"), ge=0)
        if (n := m.get("line_search")) is not None:
            kw["line_search"] = self.boolean(n, _join(p, "line_search"))
        if (n := m.get("retraction")) is not None:
            kw["retraction"] = self.choice(n, _join(p, "retraction"), ("se3", "additive"))
        if (n := m.get("predictor")) is not None:
            kw["predictor"] = self.boolean(n, _join(p, "predictor"))
        if (n := m.get("chord_fit")) is not None:
            kw["chord_fit"] = self.boolean(n, _join(p, "chord_fit"))
        if (n := m.get("max_rotation_step")) is not None:
            kw["max_rotation_step"] = self.bounded(n, _join(p, "max_rotation_step"), gt=0)
        self.read_newton(m, kw)
        return AnalysisDef(**kw)

    NEWTON_KEYS = ("jacobian", "contraction", "line_search", "tolerance", "max_iterations")

    def read_newton(self, m: _Map, kw: dict[str, Any]) -> None:
        """``analysis.jacobian`` and the ``analysis.newton`` mapping (the same knobs as the
        analysis keys of the same names; giving one in both places is an error)."""
        p = "analysis"
        if (n := m.get("jacobian")) is not None:
            kw["jacobian"] = self.choice(n, _join(p, "jacobian"), ("full", "reuse"))
        if (nnode := m.get("newton")) is None:
            return
        np_ = _join(p, "newton")
        nm = self.mapping(nnode, np_)
        self.check_keys(nm, self.NEWTON_KEYS)
        for key, knode, _ in nm.items():
            if key in m:
                raise self.error(f"`{key}` is given both in `analysis` and in "
                                 "`analysis.newton`; give it once", knode, np_)
        if (n := nm.get("jacobian")) is not None:
            kw["jacobian"] = self.choice(n, _join(np_, "jacobian"), ("full", "reuse"))
        if (n := nm.get("contraction")) is not None:
            kw["contraction"] = self.bounded(n, _join(np_, "contraction"), gt=0, le=1)
        if (n := nm.get("line_search")) is not None:
            kw["line_search"] = self.boolean(n, _join(np_, "line_search"))
        if (n := nm.get("tolerance")) is not None:
            kw["tolerance"] = self.bounded(n, _join(np_, "tolerance"), gt=0, le=1e-2)
        if (n := nm.get("max_iterations")) is not None:
            kw["max_iterations"] = self.integer(n, _join(np_, "max_iterations"), ge=1)

    ACCURACY_KEYS = ("rtol", "atol", "initial_step", "min_step", "max_step", "estimate",
                     "accumulation", "horizon", "propagation", "start", "target")

    def read_accuracy(self, node: Node, path: str, kw: dict[str, Any]) -> AccuracyDef:
        """``analysis.accuracy``: error-controlled steps (second-order integrators only)."""
        am = self.mapping(node, path)
        self.check_keys(am, self.ACCURACY_KEYS)
        if "rtol" not in am:
            raise self.error("missing `rtol` (e.g. `accuracy: {rtol: 1e-4}`)", node, path)
        a: dict[str, Any] = {"rtol": self.bounded(am.get("rtol"), _join(path, "rtol"), gt=0,
                                                  le=0.1)}
        if (n := am.get("atol")) is not None:
            a["atol"] = self.bounded(n, _join(path, "atol"), ge=0)
        for key in ("initial_step", "min_step", "max_step"):
            if (n := am.get(key)) is not None:
                a[key] = self.bounded(n, _join(path, key), gt=0)
        if (n := am.get("estimate")) is not None:
            a["estimate"] = self.choice(n, _join(path, "estimate"),
                                        ("position", "acceleration"))
        if (n := am.get("accumulation")) is not None:
            a["accumulation"] = self.bounded(n, _join(path, "accumulation"), ge=0, le=1)
        if (n := am.get("horizon")) is not None:   # auto | run | a time > 0
            a["horizon"] = self.choice(n, _join(path, "horizon"), ("auto", "run")) \
                if isinstance(self.scalar(n, _join(path, "horizon")), str) else \
                self.bounded(n, _join(path, "horizon"), gt=0)
        if (n := am.get("propagation")) is not None:   # none | linear | a time > 0
            a["propagation"] = self.choice(n, _join(path, "propagation"), ("none", "linear")) \
                if isinstance(self.scalar(n, _join(path, "propagation")), str) else \
                self.bounded(n, _join(path, "propagation"), gt=0)
        if (n := am.get("start")) is not None:
            a["start"] = self.choice(n, _join(path, "start"), ("guess", "jerk"))
        if (n := am.get("target")) is not None:
            a["target"] = self.choice(n, _join(path, "target"), ("local", "global"))
        if a.get("target") == "global":
            # the passes carry the global error estimate, which needs the jerk's start
            if a.get("start", "jerk") != "jerk":
                raise self.error("`target: global` needs `start: jerk` (its default there): "
                                 "the global error estimate cannot follow the guessed start's "
                                 "uneven first steps", am.key_node("start"), path)
            a["start"] = "jerk"
        lo, hi = a.get("min_step"), a.get("max_step")
        if lo is not None and hi is not None and lo > hi:
            raise self.error(f"min_step {lo:g} exceeds max_step {hi:g}", node, path)
        integ = kw.get("integrator", IntegratorDef())
        first_order = (integ.scheme == "damped-newmark" and integ.alpha > 0) or (
            integ.scheme == "newmark" and integ.gamma is not None and integ.gamma != 0.5)
        if first_order:
            raise self.error(f"error-controlled steps need a second-order integrator; "
                             f"`{integ.scheme}` with these parameters is first order (use "
                             "generalized-alpha, hht or newmark with gamma 1/2)", node, path)
        return AccuracyDef(**a)

    def read_static_times(self, m: _Map, kw: dict[str, Any]) -> None:
        p = "analysis"
        if (n := m.get("steps")) is not None:
            kw["steps"] = self.integer(n, _join(p, "steps"), ge=1)
            self.at_most(kw["steps"], MAX_INCREMENTS, n, _join(p, "steps"))
        if (n := m.get("end")) is not None:
            kw["end"] = self.bounded(n, _join(p, "end"), gt=0)
        if (n := m.get("times")) is not None:
            tpath = _join(p, "times")
            nodes = self.sequence(n, tpath)
            if not nodes:
                raise self.error("expected at least one time", n, tpath)
            times: list[float] = []
            for i, tn in enumerate(nodes):
                t = self.bounded(tn, _join(tpath, i), gt=0)
                if times and t <= times[-1]:
                    raise self.error(f"times must increase: {t:g} after {times[-1]:g}", tn,
                                     _join(tpath, i))
                times.append(t)
            if "steps" in kw and kw["steps"] != len(times):
                raise self.error(f"`steps: {kw['steps']}` disagrees with the {len(times)} "
                                 "`times`; give one of them", m.get("steps"), _join(p, "steps"))
            if "end" in kw and kw["end"] != times[-1]:
                raise self.error(f"`end: {kw['end']:g}` disagrees with the last time "
                                 f"{times[-1]:g}; give one of them", m.get("end"),
                                 _join(p, "end"))
            kw.update(times=tuple(times), steps=len(times), end=times[-1])

    def read_dynamic(self, m: _Map, kw: dict[str, Any]) -> None:
        p = "analysis"
        for key in ("end", "step"):
            if key not in m:
                raise self.error(f"missing `{key}` (a dynamic analysis needs `end` and "
                                 "`step`)", m.node, p)
        end = self.bounded(m.get("end"), _join(p, "end"), gt=0)
        snode = m.get("step")
        step = self.bounded(snode, _join(p, "step"), gt=0)
        if step > end:
            raise self.error(f"the step {step:g} exceeds `end: {end:g}`", snode, _join(p, "step"))
        n = round(end / step)
        if abs(n * step - end) > STEP_RTOL * end:
            k = math.ceil(end / step)
            options = [f"{end / k:.10g} ({k} steps)"]
            if (nice := _round_divisor(end, step)) is not None and nice != end / k:
                options.insert(0, f"{nice:g} ({round(end / nice)} steps)")
            raise self.error(f"the step {step:g} does not divide `end: {end:g}` (end / step = "
                             f"{end / step:.10g}); use step {' or '.join(options)}", snode,
                             _join(p, "step"))
        if n > MAX_TIME_STEPS:   # no run ends (and step counters overflow in compiled code)
            raise self.error(f"end / step = {end / step:.3g} time steps: at most "
                             f"{MAX_TIME_STEPS:.0e}", snode, _join(p, "step"))
        kw.update(end=end, step=step, steps=n)
        if (inode := m.get("integrator")) is not None:
            kw["integrator"] = self.read_integrator(inode, _join(p, "integrator"))
        if (n_ := m.get("beam_mass")) is not None:
            kw["beam_mass"] = self.choice(n_, _join(p, "beam_mass"), ("lumped", "consistent"))
        if (n_ := m.get("output_every")) is not None:
            kw["output_every"] = self.integer(n_, _join(p, "output_every"), ge=1)
        if (n_ := m.get("preload_steps")) is not None:
            kw["preload_steps"] = self.integer(n_, _join(p, "preload_steps"), ge=0)
            self.at_most(kw["preload_steps"], MAX_INCREMENTS, n_, _join(p, "preload_steps"))
        if (n_ := m.get("accuracy")) is not None:
            kw["accuracy"] = self.read_accuracy(n_, _join(p, "accuracy"), kw)
        two_pass = "accuracy" in kw and kw["accuracy"].target == "global"
        if (n_ := m.get("global_error")) is not None:   # solvers/global_error.py
            kw["global_error"] = self.boolean(n_, _join(p, "global_error"))
            if two_pass and not kw["global_error"]:
                raise self.error("`accuracy: {target: global}` carries the global error "
                                 "estimate: drop `global_error: false`",
                                 m.key_node("global_error"), p)
            where = m.key_node("global_error")
        elif two_pass:
            kw["global_error"] = True     # implied: the passes are sized on the estimate
            where = m.key_node("accuracy")
        if kw.get("global_error"):
            what = "`global_error`" if n_ is not None else "`accuracy: {target: global}` " \
                "(the global error estimate)"
            if "accuracy" in kw and kw["accuracy"].start != "jerk":
                # measured: 6.4x the true error on the joint top after the guessed start's
                # long second step (0.99x from the jerk; docs/theory.md)
                raise self.error("`global_error` with `accuracy` needs `start: jerk` in "
                                 "`accuracy`: the guessed start's first steps are too uneven "
                                 "for the estimate", where, p)
            if "integrator" in kw and kw["integrator"].rotations == "spatial":
                raise self.error(f"{what} linearises the material rate relations; it "
                                 "cannot run with `integrator: {rotations: spatial}`", where, p)
            if "integrator" in kw and kw["integrator"].kernel == "compiled":
                raise self.error(f"{what} is carried by the interpreted steps; it "
                                 "cannot run with `integrator: {kernel: compiled}` (use "
                                 "`kernel: auto` or `interpreted`)", where, p)

    def read_integrator(self, node: Node, path: str) -> IntegratorDef:
        schemes = tuple(INTEGRATOR_KEYS)
        if isinstance(node, ScalarNode):
            scheme = self.choice(node, path, schemes)
            m = _Map(node, path, {})
        else:
            m = self.mapping(node, path, what="a scheme name or a mapping {scheme: ...}")
            self.check_keys(m, ("scheme", "rotations", "kernel",
                                *dict.fromkeys(k for v in INTEGRATOR_KEYS.values() for k in v)))
            scheme = IntegratorDef.scheme
            if (snode := m.get("scheme")) is not None:
                scheme = self.choice(snode, _join(path, "scheme"), schemes)
            valid = INTEGRATOR_KEYS[scheme]
            for key, knode, _ in m.items():
                if key not in ("scheme", "rotations", "kernel") and key not in valid:
                    raise self.error(f"`{key}` does not apply to the `{scheme}` scheme; valid: "
                                     f"scheme, rotations, {', '.join(valid)}", knode, path)
        kw: dict[str, Any] = {"scheme": scheme}
        if (n := m.get("rotations")) is not None:
            kw["rotations"] = self.choice(n, _join(path, "rotations"), ("material", "spatial"))
        if (n := m.get("kernel")) is not None:     # solvers/compiled.py
            kw["kernel"] = self.choice(n, _join(path, "kernel"),
                                       ("auto", "interpreted", "compiled"))
        if scheme == "newmark":
            kw["beta"], kw["gamma"] = 0.25, 0.5
            if (n := m.get("beta")) is not None:
                kw["beta"] = self.bounded(n, _join(path, "beta"), ge=0)
            if (n := m.get("gamma")) is not None:
                kw["gamma"] = self.bounded(n, _join(path, "gamma"), ge=0.5)
        elif scheme in ("damped-newmark", "hht"):
            if (n := m.get("alpha")) is not None:
                kw["alpha"] = self.bounded(n, _join(path, "alpha"), ge=0)
                if kw["alpha"] > 1 / 3:
                    raise self.error(f"must be <= 1/3, got {kw['alpha']:g}", n,
                                     _join(path, "alpha"))
        elif (n := m.get("rho_inf")) is not None:
            kw["rho_inf"] = self.bounded(n, _join(path, "rho_inf"), ge=0, le=1)
        return IntegratorDef(**kw)

    def read_output(self, m: _Map) -> OutputDef:
        self.check_keys(m, ("file",))
        if (n := m.get("file")) is not None:
            value = self.string(n, "output.file")
            if not value.strip():
                raise self.error("expected a file name", n, "output.file")
            return OutputDef(file=value)
        return OutputDef()
