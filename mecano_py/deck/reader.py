"""A small, strict reader for the YAML that decks use, so that ordinary decks load without PyYAML.

``compose(text)`` gives the node tree PyYAML's ``yaml.compose(text, Loader=yaml.SafeLoader)``
would give (the same tags, values, styles and 0-based start lines) -- or None whenever the
text is not certainly inside the subset below; it never raises, so that the PyYAML path
(:mod:`mecano_py.deck.parse`) reads everything else and words every syntax error as before.

The subset: block mappings and block sequences indented with spaces (``- `` items holding
scalars, flow collections or mappings, indentless sequences under a key), flow sequences and
flow mappings on one line (nested), plain scalars on one line, single-quoted scalars and
double-quoted scalars without escapes on one line, full-line and trailing comments, blank
lines and a leading ``---``. Anything else (anchors, aliases, tags, merge keys, block
scalars, multi-line scalars or flows, tabs, control or unusual characters, complex keys,
directives, other document markers, a document that is not a mapping) returns None.

Plain scalars are resolved exactly as PyYAML's YAML 1.1 implicit resolver does
(yaml/resolver.py) and constructed as ``SafeConstructor`` does for the forms accepted here:
null (``~``, ``null``, empty), booleans (``true``/``yes``/``on``/... in the resolver's
spellings), decimal integers, floats with a ``.`` (``1.5``, ``1.0e-8``, ``.inf``, ``.nan``);
anything else that a resolver would match (octal ``010``, ``0x1F``, ``1_000``, ``1:20``,
timestamps, ``<<``, ``=``) returns None. ``1e7`` and ``1.0e7`` stay strings, as in YAML 1.1
(parse.py reads them as numbers). Each scalar node carries its constructed value in
``pyvalue``, so the deck reader needs no constructor.

The node classes check ``isinstance`` by the node kind (the ``id`` attribute, 'scalar',
'sequence' or 'mapping', which PyYAML's nodes carry too), so the deck reader takes the
trees of both.
"""

from __future__ import annotations

import math
import re
from typing import Any

__all__ = ["MAX_CHARS", "Mark", "MappingNode", "Node", "ScalarNode", "SequenceNode", "compose"]

#: longer texts go to PyYAML: as long as the longest deck file read (parse.MAX_DECK_CHARS).
#: Measured (tests/unit/test_deck_reader.py --crossover): this reader composes as fast as
#: libyaml's compose up to 300k characters (~0.25 us a character, both) and faster beyond
#: (a deck of 40 000 nodes, 1.26 M characters: 0.65 s against 1.59 s), the deck is then read
#: faster (no SafeConstructor calls) and ``import yaml`` (10-20 ms) is saved: there is no
#: crossover in deck sizes. (A limit of 100k characters sent large decks to libyaml, which
#: parse.py keeps to texts that cannot nest deeply: most went to the pure-Python loader,
#: ~125 us a node.)
MAX_CHARS = 200_000_000

STR_TAG = "tag:yaml.org,2002:str"
NULL_TAG = "tag:yaml.org,2002:null"
BOOL_TAG = "tag:yaml.org,2002:bool"
INT_TAG = "tag:yaml.org,2002:int"
FLOAT_TAG = "tag:yaml.org,2002:float"
SEQ_TAG = "tag:yaml.org,2002:seq"
MAP_TAG = "tag:yaml.org,2002:map"

_MAX_DEPTH = 60            # nesting (block + flow) beyond this is no deck: PyYAML reads it
_MAX_KEY = 1000            # PyYAML's simple keys span at most 1024 characters
#: one-line flow collections of plain scalars by _Composer.simple_flow (False: all by .flow;
#: tests/unit/test_deck_speed_paths.py compares the two)
_FAST_FLOW = True


class _Kind(type):
    """``isinstance(node, ScalarNode)`` by the node's kind, so PyYAML's nodes pass too."""

    _kinds: frozenset[str] = frozenset()

    def __instancecheck__(cls, obj: object) -> bool:
        return getattr(obj, "id", None) in cls._kinds


class Mark:
    """Where a node starts: ``line`` is 0-based, as PyYAML's marks."""

    __slots__ = ("line",)

    def __init__(self, line: int) -> None:
        self.line = line

    def __repr__(self) -> str:
        return f"Mark(line={self.line})"


class Node(metaclass=_Kind):
    """Any node (a scalar, a sequence or a mapping), this reader's or PyYAML's."""

    _kinds = frozenset(("scalar", "sequence", "mapping"))
    __slots__ = ()


class ScalarNode(Node):
    """A scalar: ``tag``, ``value`` (the text), ``style`` (None plain, ``'`` or ``"``) and
    ``pyvalue``, the Python value PyYAML's SafeConstructor would make of it."""

    id = "scalar"
    _kinds = frozenset(("scalar",))
    __slots__ = ("tag", "value", "style", "pyvalue", "start_mark")

    def __init__(self, tag: str, value: str, start_mark: Mark, style: str | None,
                 pyvalue: Any) -> None:
        self.tag = tag
        self.value = value
        self.start_mark = start_mark
        self.style = style
        self.pyvalue = pyvalue

    def __repr__(self) -> str:
        return f"ScalarNode(tag={self.tag!r}, value={self.value!r})"


class _Collection(Node):
    """A sequence or a mapping: ``value`` is its list of items; ``flow_style`` True for the
    flow forms (``[...]``, ``{...}``)."""

    __slots__ = ("tag", "value", "flow_style", "start_mark")
    tag_of = ""

    def __init__(self, value: list, start_mark: Mark, flow_style: bool) -> None:
        self.tag = self.tag_of
        self.value = value
        self.start_mark = start_mark
        self.flow_style = flow_style

    def __repr__(self) -> str:
        return f"{type(self).__name__}(value={self.value!r})"


class SequenceNode(_Collection):
    """A sequence: ``value`` is the list of item nodes."""

    id = "sequence"
    _kinds = frozenset(("sequence",))
    __slots__ = ()
    tag_of = SEQ_TAG


class MappingNode(_Collection):
    """A mapping: ``value`` is the list of (key node, value node) pairs, in text order
    (duplicates kept, as PyYAML's composer does)."""

    id = "mapping"
    _kinds = frozenset(("mapping",))
    __slots__ = ()
    tag_of = MAP_TAG


class _Bail(Exception):
    """The text is not certainly inside the subset: PyYAML reads it."""


# what cannot start a plain scalar (PyYAML's check_plain; '-' followed by a non-space can)
_NOT_PLAIN = frozenset("-?:,[]{}#&*!|>'\"%@`")
# (no regular expression is compiled at import: start-up time is the point of this module)

_BOOLS = {"yes": True, "Yes": True, "YES": True, "no": False, "No": False, "NO": False,
          "true": True, "True": True, "TRUE": True, "false": False, "False": False,
          "FALSE": False, "on": True, "On": True, "ON": True, "off": False, "Off": False,
          "OFF": False}
_NULLS = ("null", "Null", "NULL")
_INFS = (".inf", ".Inf", ".INF")
_NANS = (".nan", ".NaN", ".NAN")
_resolvers: tuple[re.Pattern, ...] = ()


def _bad_chars(text: str) -> bool:
    """Whether ``text`` has a character PyYAML's reader refuses (not printable), or a line
    break other than \\n (\\r, \\x85, \\u2028, \\u2029), a tab or a byte order mark."""
    if "\t" in text or "\r" in text:
        return True
    t = text.replace("\n", "")
    if t.isprintable():   # Python's printable characters are all printable for PyYAML
        return False
    for c in set(t):
        if not c.isprintable():
            o = ord(c)
            if o < 0xA0 or o in (0x2028, 0x2029, 0xFEFF, 0xFFFE, 0xFFFF) \
                    or 0xD800 <= o <= 0xDFFF:
                return True
    return False


def _number(value: str) -> tuple[str, Any] | None:
    """(tag, value) of the number-like plain scalars read here, as PyYAML resolves and
    constructs them: decimal ints ``[-+]?(0|[1-9][0-9]*)``, floats
    ``([-+]?[0-9]+\\.[0-9]*|\\.[0-9]+)([eE][-+][0-9]+)?``, and the strings (for YAML 1.1)
    ``[-+]?[0-9]+(\\.[0-9]*[eE][0-9]+|[eE][-+]?[0-9]+)`` (an exponent without a '.', or a '.'
    with an unsigned exponent: no resolver matches them; parse.py reads them as floats).
    None for anything else."""
    c = value[0]
    signed = c == "-" or c == "+"
    body = value[1:] if signed else value
    if not body.isascii():
        return None
    if body.isdigit():
        if body[0] == "0" and len(body) > 1:
            return None          # octal for YAML 1.1
        if len(body) > 1000:     # beyond Python's int() digit limit: PyYAML's way
            raise _Bail
        n = int(body)
        return INT_TAG, -n if c == "-" else n
    mant, dot, rest = body.partition(".")
    if dot:
        if not (mant.isdigit() if mant else not signed and rest[:1].isdigit()):
            return None
        frac, e, exp = rest.lower().partition("e")
        if frac and not frac.isdigit():
            return None
        if e:
            if exp[:1] in ("-", "+") and exp[1:].isdigit():
                pass            # a float
            elif mant and exp.isdigit():
                return STR_TAG, value
            else:
                return None
        return FLOAT_TAG, (-1.0 if c == "-" else 1.0) * float(body)
    mant, e, exp = body.lower().partition("e")
    if e and mant.isdigit() and (exp.isdigit() or exp[:1] in ("-", "+") and exp[1:].isdigit()):
        return STR_TAG, value
    return None


def _numeric_resolvers() -> tuple[re.Pattern, ...]:
    """PyYAML's float, int and timestamp resolver regexes (yaml/resolver.py, verbatim),
    compiled on first use: only an odd number-like scalar needs them. The tuple is bound
    whole, so a thread never sees some of them only (a list being extended, it could)."""
    global _resolvers
    if not _resolvers:
        _resolvers = tuple(re.compile(p, re.X) for p in (
            r'''^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+][0-9]+)?
                    |\.[0-9][0-9_]*(?:[eE][-+][0-9]+)?
                    |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$''',
            r'''^(?:[-+]?0b[0-1_]+
                    |[-+]?0[0-7_]+
                    |[-+]?(?:0|[1-9][0-9_]*)
                    |[-+]?0x[0-9a-fA-F_]+
                    |[-+]?[1-9][0-9_]*(?::[0-5]?[0-9])+)$''',
            r'''^(?:[0-9][0-9][0-9][0-9]-[0-9][0-9]-[0-9][0-9]
                    |[0-9][0-9][0-9][0-9] -[0-9][0-9]? -[0-9][0-9]?
                     (?:[Tt]|[ \t]+)[0-9][0-9]?
                     :[0-9][0-9] :[0-9][0-9] (?:\.[0-9]*)?
                     (?:[ \t]*(?:Z|[-+][0-9][0-9]?(?::[0-9][0-9])?))?)$'''))
    return _resolvers


def _resolve(value: str) -> tuple[str, Any]:
    """(tag, Python value) of a non-empty plain scalar, as PyYAML's Resolver and
    SafeConstructor make them; _Bail for a form not reproduced here."""
    c = value[0]
    if c in "yYnNtTfFoO":     # the bool resolver, and null for n/N: exact spellings
        b = _BOOLS.get(value)
        if b is not None:
            return BOOL_TAG, b
        if value in _NULLS:
            return NULL_TAG, None
        return STR_TAG, value
    if c == "~":
        return (NULL_TAG, None) if value == "~" else (STR_TAG, value)
    if c in "-+0123456789.":  # the float, int (and for digits timestamp) resolvers
        number = _number(value)
        if number is not None:
            return number
        if value in _INFS:
            return FLOAT_TAG, math.inf
        if value in _NANS:
            return FLOAT_TAG, math.nan
        if c in "-+" and value[1:] in _INFS:
            return FLOAT_TAG, -math.inf if c == "-" else math.inf
        if any(r.match(value) for r in _numeric_resolvers()):
            raise _Bail         # octal, hex, binary, '_', sexagesimal, timestamp
        return STR_TAG, value
    if value == "<<" or value == "=":   # the merge and value tags
        raise _Bail
    return STR_TAG, value


def _entry(s: str) -> bool:
    """Whether a line's content starts a block sequence entry."""
    return s[0] == "-" and (len(s) == 1 or s[1] == " ")


class _Composer:
    """One text -> node tree; every method raises _Bail outside the subset."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.lines: list[tuple[int, int, str]] = []   # (0-based line, column, content)
        self.marks: dict[int, Mark] = {}
        self.resolved: dict[str, tuple[str, Any]] = {}   # plain scalar -> _resolve's answer

    def mark(self, n: int) -> Mark:
        m = self.marks.get(n)
        if m is None:
            m = self.marks[n] = Mark(n)
        return m

    def document(self) -> MappingNode:
        text = self.text
        if _bad_chars(text):
            raise _Bail
        lines = self.lines
        for n, raw in enumerate(text.split("\n")):
            s = raw.lstrip(" ")
            if s and s[0] != "#":
                lines.append((n, len(raw) - len(s), s.rstrip(" ")))
        if lines:
            _, col, s = lines[0]
            if col == 0 and s.startswith("---") and (len(s) == 3 or s[3] == " "):
                rest = s[3:].lstrip(" ")
                if rest and rest[0] != "#":
                    raise _Bail
                del lines[0]
        for _, col, s in lines:
            if col == 0 and (s.startswith("---") or s.startswith("...")):
                raise _Bail
        if not lines or _entry(lines[0][2]):
            raise _Bail         # empty, or not a mapping
        root, i = self.mapping(0, lines[0][1], lines[0][2], 0)
        if i != len(lines):
            raise _Bail
        return root

    # -- block collections --
    def block(self, i: int, depth: int) -> tuple[Node, int]:
        """The block collection starting on content line ``i``."""
        if depth > _MAX_DEPTH:
            raise _Bail
        _, col, s = self.lines[i]
        if _entry(s):
            return self.sequence(i, col, depth, indentless=False)
        return self.mapping(i, col, s, depth)

    def sequence(self, i: int, col: int, depth: int, *, indentless: bool
                 ) -> tuple[SequenceNode, int]:
        lines = self.lines
        items: list[Node] = []
        start = self.mark(lines[i][0])
        end = len(lines)
        while i < end:
            n, c, s = lines[i]
            if c != col or not _entry(s):
                break
            rest = s[1:].lstrip(" ")
            if not rest or rest[0] == "#":
                i += 1
                if i < end and lines[i][1] > col:
                    node, i = self.block(i, depth + 1)
                else:
                    node = ScalarNode(NULL_TAG, "", self.mark(n), None, None)
            else:
                if _entry(rest):
                    raise _Bail     # `- - x`
                if self.is_key(rest):
                    node, i = self.mapping(i, col + len(s) - len(rest), rest, depth + 1)
                else:
                    node = self.inline(rest, n, depth)
                    i += 1
            items.append(node)
            if i < end and lines[i][1] > col:
                raise _Bail         # a continuation line, or an indentation PyYAML refuses
        if i < end and lines[i][1] == col and not indentless:
            raise _Bail
        return SequenceNode(items, start, False), i

    def mapping(self, i: int, col: int, s: str, depth: int) -> tuple[MappingNode, int]:
        """The block mapping at column ``col`` whose first entry is ``s`` (on line ``i``,
        possibly after a ``- ``)."""
        if depth > _MAX_DEPTH:
            raise _Bail
        lines = self.lines
        end = len(lines)
        pairs: list[tuple[Node, Node]] = []
        start = self.mark(lines[i][0])
        key_of, inline = self.key, self.inline
        while True:
            n = lines[i][0]
            key, rest = key_of(s, n)
            if rest:
                value = inline(rest, n, depth)
                i += 1
            else:
                i += 1
                if i < end and lines[i][1] > col:
                    value, i = self.block(i, depth + 1)
                elif i < end and lines[i][1] == col and _entry(lines[i][2]):
                    value, i = self.sequence(i, col, depth + 1, indentless=True)
                else:
                    value = ScalarNode(NULL_TAG, "", self.mark(n), None, None)
            pairs.append((key, value))
            if i >= end:
                break
            _, c, s = lines[i]
            if c > col or (c == col and s[0] == "-" and (len(s) == 1 or s[1] == " ")):
                raise _Bail     # (_entry(s))
            if c < col:
                break
        return MappingNode(pairs, start, False), i

    def key(self, s: str, n: int) -> tuple[ScalarNode, str]:
        """The key node of a block mapping entry ``s`` and the text after its ``:`` ('' if
        none or a comment)."""
        c = s[0]
        if c == "'" or c == '"':
            value, j = self.quoted(s, 0)
            while j < len(s) and s[j] == " ":
                j += 1
            if j >= len(s) or s[j] != ":" or (j + 1 < len(s) and s[j + 1] != " ") \
                    or j > _MAX_KEY:
                raise _Bail
            knode = ScalarNode(STR_TAG, value, self.mark(n), c, value)
        else:
            if c in _NOT_PLAIN and (c != "-" or len(s) == 1 or s[1] == " "):
                raise _Bail
            j = s.find(": ")
            if j < 0:
                if s[-1] != ":":
                    raise _Bail
                j = len(s) - 1
            h = s.find(" #")
            if 0 <= h < j or j > _MAX_KEY:
                raise _Bail
            knode = self.plain(s[:j].rstrip(" "), n)
        rest = s[j + 1:].lstrip(" ")
        return knode, "" if rest[:1] == "#" else rest

    def is_key(self, s: str) -> bool:
        """Whether ``s`` (after a ``- ``) starts a mapping entry ``key: ...``."""
        c = s[0]
        if c == "[" or c == "{":
            return False
        if c == "'" or c == '"':
            _, j = self.quoted(s, 0)
            while j < len(s) and s[j] == " ":
                j += 1
            return j < len(s) and s[j] == ":" and (j + 1 == len(s) or s[j + 1] == " ")
        j = s.find(": ")
        if j < 0 and s[-1] == ":":
            j = len(s) - 1
        h = s.find(" #")
        return j >= 0 and (h < 0 or h > j)

    def inline(self, s: str, n: int, depth: int) -> Node:
        """A value that takes the rest ``s`` of line ``n`` (a comment may follow)."""
        c = s[0]
        if c == "[" or c == "{":
            if _FAST_FLOW and depth < _MAX_DEPTH:     # self.flow's depth check passes
                fast = self.simple_flow(s, n, depth + 1)
                if fast is not None:
                    return fast
            node, p = self.flow(s, 0, n, depth + 1)
        elif c == "'" or c == '"':
            value, p = self.quoted(s, 0)
            node = ScalarNode(STR_TAG, value, self.mark(n), c, value)
        else:
            if c in _NOT_PLAIN and (c != "-" or len(s) == 1 or s[1] == " "):
                raise _Bail
            h = s.find(" #")
            seg = s if h < 0 else s[:h]
            if ": " in seg or seg[-1] == ":":
                raise _Bail
            return self.plain(seg.rstrip(" "), n)
        if p < len(s):        # after a flow collection or a quoted scalar: a comment only
            if s[p] != " " or s[p:].lstrip(" ")[:1] != "#":
                raise _Bail
        return node

    # -- scalars --
    def plain(self, value: str, n: int) -> ScalarNode:
        r = self.resolved.get(value)
        if r is None:       # _resolve depends on the text only (a _Bail is not kept)
            r = self.resolved[value] = _resolve(value)
        return ScalarNode(r[0], value, self.mark(n), None, r[1])

    def simple_flow(self, s: str, n: int, depth: int) -> Node | None:
        """The flow collection that is the whole rest ``s`` of line ``n`` (at ``depth``) when
        it is a simple one -- ``[a, b, c]``, or ``{k: v, k: [a, b], ...}`` whose values are
        plain scalars or such lists: plain scalars only, no quotes, comments, ``?``, other
        ``:``, empty collections or deeper nesting -- built as :meth:`flow` builds it (the
        same nodes, the same _Bail for a scalar outside the subset); None for anything else,
        which :meth:`flow` reads (or refuses) instead."""
        close = "]" if s[0] == "[" else "}"
        if s[-1] != close:
            return None         # a comment or more after it
        body = s[1:-1]
        if "{" in body or "}" in body or "?" in body or "#" in body:
            return None
        mark = self.mark(n)
        if close == "]":
            if "[" in body or "]" in body or ":" in body:
                return None
            items = self.simple_items(body, mark)
            return None if items is None else SequenceNode(items, mark, True)
        resolved = self.resolved
        if "[" not in body and "]" not in body:       # {k: v, ...}: split at the commas
            pairs = []
            for item in body.split(","):
                k, sep, v = item.partition(":")
                if not sep or v[:1] != " " or ":" in v or len(item) > _MAX_KEY:
                    return None
                k = k.strip(" ")
                v = v.strip(" ")
                if not k or not v:
                    return None
                c = k[0]
                if c in _NOT_PLAIN and (c != "-" or len(k) == 1 or k[1] == " "):
                    return None
                c = v[0]
                if c in _NOT_PLAIN and (c != "-" or len(v) == 1 or v[1] == " "):
                    return None
                rk = resolved.get(k)    # as self.plain(k, n)
                if rk is None:
                    rk = resolved[k] = _resolve(k)
                r = resolved.get(v)
                if r is None:
                    r = resolved[v] = _resolve(v)
                pairs.append((ScalarNode(rk[0], k, mark, None, rk[1]),
                              ScalarNode(r[0], v, mark, None, r[1])))
            return MappingNode(pairs, mark, True)
        nested = depth < _MAX_DEPTH     # self.flow's depth check of a list in it passes
        pairs = []
        size = len(body)
        p = 0
        while True:
            j = body.find(":", p)           # the key ends at the first ':', before a space
            if j < 0 or body[j + 1:j + 2] != " " or j - p > _MAX_KEY:
                return None
            k = body[p:j]
            if "," in k or "[" in k or "]" in k:
                return None
            k = k.strip(" ")
            if not k:
                return None
            c = k[0]
            if c in _NOT_PLAIN and (c != "-" or len(k) == 1 or k[1] == " "):
                return None
            q = j + 1
            while q < size and body[q] == " ":
                q += 1
            if q < size and body[q] == "[":
                e = body.find("]", q)
                if not nested or e < 0:
                    return None
                inner = body[q + 1:e]
                if "[" in inner or ":" in inner:
                    return None
                items = self.simple_items(inner, mark)
                if items is None:
                    return None
                value: Node = SequenceNode(items, mark, True)
                q = e + 1
                while q < size and body[q] == " ":
                    q += 1
                if q < size and body[q] != ",":
                    return None
            else:
                q = body.find(",", q)
                if q < 0:
                    q = size
                v = body[j + 1:q]
                if "[" in v or "]" in v or ":" in v:
                    return None
                v = v.strip(" ")
                if not v:
                    return None
                c = v[0]
                if c in _NOT_PLAIN and (c != "-" or len(v) == 1 or v[1] == " "):
                    return None
                r = resolved.get(v)     # as self.plain(v, n)
                if r is None:
                    r = resolved[v] = _resolve(v)
                value = ScalarNode(r[0], v, mark, None, r[1])
            rk = resolved.get(k)
            if rk is None:
                rk = resolved[k] = _resolve(k)
            pairs.append((ScalarNode(rk[0], k, mark, None, rk[1]), value))
            if q >= size:
                return MappingNode(pairs, mark, True)
            p = q + 1                       # after the ','

    def simple_items(self, body: str, mark: Mark) -> list[ScalarNode] | None:
        """The plain scalars of a flow list's text ``body`` (no brackets, ':', '?' or '#' in
        it), or None if one is empty or cannot start a plain scalar."""
        resolved = self.resolved
        items = []
        for item in body.split(","):
            v = item.strip(" ")
            if not v:
                return None     # empty: `[]`, `[a, ]`, `[a,, b]` (flow decides)
            c = v[0]
            if c in _NOT_PLAIN and (c != "-" or len(v) == 1 or v[1] == " "):
                return None
            r = resolved.get(v)     # as self.plain(v, n)
            if r is None:
                r = resolved[v] = _resolve(v)
            items.append(ScalarNode(r[0], v, mark, None, r[1]))
        return items

    @staticmethod
    def quoted(s: str, p: int) -> tuple[str, int]:
        """The value of the quoted scalar starting at ``s[p]`` and the index after it."""
        if s[p] == '"':
            k = s.find('"', p + 1)
            if k < 0:
                raise _Bail
            value = s[p + 1:k]
            if "\\" in value:
                raise _Bail     # escapes: PyYAML reads them
            return value, k + 1
        parts = []
        j = p + 1
        while True:
            k = s.find("'", j)
            if k < 0:
                raise _Bail
            parts.append(s[j:k])
            if s[k + 1:k + 2] != "'":
                return "".join(parts), k + 1
            parts.append("'")
            j = k + 2

    # -- flow collections (on one line) --
    def flow(self, s: str, p: int, n: int, depth: int) -> tuple[Node, int]:
        if depth > _MAX_DEPTH:
            raise _Bail
        close = "]" if s[p] == "[" else "}"
        items: list = []
        p = _skip(s, p + 1)
        if p < len(s) and s[p] == close:
            p += 1
        else:
            while True:
                if close == "]":
                    items.append(self.flow_value(s, p, n, depth))
                else:
                    k0 = p
                    key = self.flow_value(s, p, n, depth, key=True)
                    p = _skip(s, self._end)
                    if p + 1 >= len(s) or s[p] != ":" or s[p + 1] != " " or p - k0 > _MAX_KEY:
                        raise _Bail
                    p = _skip(s, p + 1)
                    if p >= len(s) or s[p] in ",}":
                        raise _Bail     # an empty value
                    items.append((key, self.flow_value(s, p, n, depth)))
                p = _skip(s, self._end)
                if p >= len(s):
                    raise _Bail
                if s[p] == close:
                    p += 1
                    break
                if s[p] != ",":
                    raise _Bail
                p = _skip(s, p + 1)
                if p >= len(s) or s[p] in ",]}":
                    raise _Bail         # an empty entry, a trailing comma, or a line break
        cls = SequenceNode if close == "]" else MappingNode
        return cls(items, self.mark(n), True), p

    def flow_value(self, s: str, p: int, n: int, depth: int, *, key: bool = False) -> Node:
        """The node at ``s[p]`` in a flow collection; the index after it in ``self._end``."""
        if p >= len(s):
            raise _Bail         # the flow goes on on the next line
        c = s[p]
        if c == "[" or c == "{":
            if key:
                raise _Bail
            node, self._end = self.flow(s, p, n, depth + 1)
            return node
        if c == "'" or c == '"':
            value, self._end = self.quoted(s, p)
            return ScalarNode(STR_TAG, value, self.mark(n), c, value)
        if c in _NOT_PLAIN and (c != "-" or p + 1 >= len(s) or s[p + 1] == " "):
            raise _Bail
        e = _flow_plain_end(s, p)
        self._end = e
        return self.plain(s[p:e].rstrip(" "), n)


def _flow_plain_end(s: str, p: int) -> int:
    """Where the plain scalar at ``s[p]`` in a flow collection ends: at , ? [ ] { }, at a ':'
    before a space, a flow indicator or the end, or at spaces before a '#' (trailing spaces
    are stripped by the caller), as PyYAML's scan_plain in a flow context."""
    n = len(s)
    while p < n:
        ch = s[p]
        if ch in ",?[]{}" or (ch == ":" and (p + 1 == n or s[p + 1] in " ,[]{}")):
            return p
        if ch == " ":
            q = p + 1
            while q < n and s[q] == " ":
                q += 1
            if q == n or s[q] == "#":
                return p
            p = q
            continue
        p += 1
    return n


def _skip(s: str, p: int) -> int:
    while p < len(s) and s[p] == " ":
        p += 1
    return p


def _compose(text: str) -> MappingNode:
    """The tree of ``text``; _Bail outside the subset (tests call this to see other
    exceptions, which would be bugs)."""
    return _Composer(text).document()


def compose(text: str) -> MappingNode | None:
    """The node tree PyYAML's SafeLoader composes from ``text`` (a deck: a mapping), or None
    if the text is not certainly inside the subset read here (see the module docstring)."""
    if len(text) > MAX_CHARS:
        return None
    try:
        return _compose(text)
    except Exception:   # noqa: BLE001 - _Bail, or anything unforeseen: PyYAML reads it
        return None
