"""Deck overrides: ``--set beams.arm.elements=8`` applied to the composed YAML node tree.

A key is a dotted path into the deck mapping (``analysis.step``, ``materials.steel.E``,
``nodes.tip.0`` for an item of a list, ``loads.0.force``); a value is YAML flow text
(``8``, ``0.01``, ``[0, 0, 1]``, ``{scheme: hht, alpha: 0.1}``, ``generalized-alpha``).

The override replaces (or adds) one node of the tree that :mod:`mecano_py.deck.parse` composed
from the deck text, before the deck is read, so the usual validation runs on it. The new nodes
carry the line of the node they replace (or of the mapping they are added to), so errors
still point into the deck, and an error raised on an overridden node names the override:
``deck.yaml:14: --set beams.arm.elemnts=8: unknown key `elemnts` (did you mean ...)``.

Overrides change existing entities and settings: a missing settings key (``analysis.step``,
``beams.arm.orientation``) is created, but a missing named entity (``beams.armm``) is an error,
so that a misspelt name is never silently added to the model. Aliased (``*anchor``) nodes are
copied before they are changed, so an override changes only the place it names.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING

# kind checks for PyYAML's nodes that do not import PyYAML: a run without overrides never
# needs it (this module is imported for OverrideError); the new nodes are PyYAML's
from mecano_py.deck.reader import MappingNode, ScalarNode, SequenceNode
from mecano_py.deck.types import Deck
from mecano_py.errors import DeckError, OptionError

if TYPE_CHECKING:
    import yaml
    from yaml.nodes import Node

__all__ = ["OverrideError", "format_override", "parse_assignment", "parse_assignments",
           "read_overridden", "split_values"]

#: top-level collections of named entities: overrides never create a new name in them
NAMED = {"materials": "material", "sections": "section", "nodes": "node", "beams": "beam",
         "rigid_bodies": "rigid body", "masses": "mass", "springs": "spring",
         "joints": "joint", "supports": "support", "initial": "initial condition",
         "functions": "function"}

_NULL_TAG = "tag:yaml.org,2002:null"
_MAP_TAG = "tag:yaml.org,2002:map"
_STR_TAG = "tag:yaml.org,2002:str"
_MERGE_TAG = "tag:yaml.org,2002:merge"
_INDEX_RE = re.compile(r"\[(\d+)\]")


class OverrideError(DeckError):
    """A deck error caused by an override (bad key, bad value): exit code 2."""


def format_override(key: str, value: str) -> str:
    """How an override is shown in messages: ``--set key=value``."""
    return f"--set {key}={value}"


def parse_assignment(text: str) -> tuple[str, str]:
    """``"key=value"`` -> ``(key, value)``, split at the first ``=``; OptionError if none."""
    key, eq, value = text.partition("=")
    key = key.strip()
    if not eq or not key:
        raise OptionError(f"--set {text}: expected KEY=VALUE (e.g. analysis.step=0.01)")
    return key, value.strip()


def split_values(text: str) -> list[str]:
    """Split ``"8,16,32"`` at top-level commas; commas inside ``[]``, ``{}`` or quotes stay.

    ``"[0,0,1],[0,1,0]"`` -> ``["[0,0,1]", "[0,1,0]"]``; ``"'a,b',c"`` -> ``["'a,b'", "c"]``.
    Raises OptionError for unbalanced brackets or quotes, or an empty value.
    """
    parts: list[str] = []
    depth = 0
    quote = ""
    start = 0
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
            if depth < 0:
                raise OptionError(f"`{text}`: unbalanced `{ch}`")
        elif ch == "," and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    if quote or depth:
        raise OptionError(f"`{text}`: unclosed {'quote' if quote else 'bracket'}")
    parts.append(text[start:].strip())
    if any(not p for p in parts):
        raise OptionError(f"`{text}`: empty value in the list (values are separated by commas)")
    return parts


def _segments(key: str) -> list[str]:
    """``"nodes.tip[0]"`` or ``"nodes.tip.0"`` -> ``["nodes", "tip", "0"]``."""
    parts = _INDEX_RE.sub(r".\1", key).split(".")
    if any(not p.strip() for p in parts):
        raise ValueError("empty part in the key")
    return parts


def _normal(path: str) -> str:
    return _INDEX_RE.sub(r".\1", path)


def _walk(node: Node) -> Iterable[Node]:
    yield node
    if isinstance(node, MappingNode):
        for k, v in node.value:
            yield from _walk(k)
            yield from _walk(v)
    elif isinstance(node, SequenceNode):
        for v in node.value:
            yield from _walk(v)


def _remark(node: Node, mark: yaml.Mark) -> None:
    """Give ``node`` and its descendants the deck position ``mark``."""
    for n in _walk(node):
        n.start_mark = n.end_mark = mark


def _key_text(knode: Node) -> str | None:
    return str(knode.value) if isinstance(knode, ScalarNode) else None


class _Applier:
    """Applies overrides to one composed tree, copying each node it changes."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.owned: dict[int, tuple[str, str]] = {}   # id(node) -> the override that made it
        self.keep: list[Node] = []                    # keep owned nodes alive (ids stay unique)

    def fail(self, key: str, value: str, message: str, node: Node | None) -> OverrideError:
        line = None if node is None else node.start_mark.line + 1
        return OverrideError(f"{format_override(key, value)}: {message}", file=self.source,
                             line=line)

    def own(self, node: Node, key: str, value: str) -> None:
        for n in _walk(node):
            self.owned[id(n)] = (key, value)
            self.keep.append(n)

    def value_node(self, key: str, value: str, mark: yaml.Mark) -> Node:
        import yaml

        try:
            node = yaml.compose(value, Loader=yaml.SafeLoader)
        except yaml.YAMLError as err:
            problem = getattr(err, "problem", None) or str(err)
            raise self.fail(key, value, f"cannot read the value as YAML: {problem}",
                            None) from None
        if node is None:
            node = yaml.nodes.ScalarNode(_NULL_TAG, "", mark, mark)
        _remark(node, mark)
        return node

    def apply(self, root: Node, key: str, value: str) -> Node:
        """The new root with ``key`` set to ``value`` (nodes along the path are copied)."""
        try:
            parts = _segments(key)
        except ValueError:
            raise self.fail(key, value, "empty part in the key (expected e.g. "
                            "beams.arm.elements)", None) from None
        new_root = self.descend(root)
        node = new_root
        path: list[str] = []
        i = 0
        while True:
            if isinstance(node, SequenceNode):
                part = parts[i]
                if not part.isdigit():
                    raise self.fail(key, value, f"`{'.'.join(path)}` is a list; expected an "
                                    f"index 0 … {len(node.value) - 1}, got `{part}`", node)
                index = int(part)
                if index >= len(node.value):
                    raise self.fail(key, value, f"`{'.'.join(path)}` has {len(node.value)} "
                                    f"items; no index {index}", node)
                path.append(part)
                i += 1
                if i == len(parts):
                    node.value[index] = self.value_node(key, value, node.value[index].start_mark)
                    self.own(node.value[index], key, value)
                    return new_root
                node.value[index] = child = self.descend(node.value[index])
                node = child
                continue
            if not isinstance(node, MappingNode):
                where = ".".join(path)
                raise self.fail(key, value, f"`{where}` is a single value ({node.value!r}), not "
                                f"a mapping; set `{where}` as a whole instead", node)
            n, entry = self.find(node, parts[i:])
            if entry is None:
                name = parts[i]
                if len(path) == 1 and path[0] in NAMED:
                    what = NAMED[path[0]]
                    known = [k for k in (_key_text(kn) for kn, _ in node.value) if k]
                    import difflib  # only for a message: not at start-up

                    close = difflib.get_close_matches(name, known, n=1)
                    hint = f" (did you mean `{close[0]}`?)" if close else ""
                    raise self.fail(key, value, f"unknown {what} `{name}`{hint}; overrides "
                                    f"change existing entities; known: {', '.join(known)}",
                                    node)
                from yaml import nodes

                mark = node.start_mark
                knode = nodes.ScalarNode(_STR_TAG, name, mark, mark)
                if i + 1 == len(parts):
                    vnode = self.value_node(key, value, mark)
                else:
                    vnode = nodes.MappingNode(_MAP_TAG, [], mark, mark)
                node.value.append((knode, vnode))
                self.own(knode, key, value)
                self.own(vnode, key, value)
                path.append(name)
                i += 1
                if i == len(parts):
                    return new_root
                node = vnode
                continue
            pos, knode, vnode = entry
            path.extend(parts[i:i + n])
            i += n
            if i == len(parts):
                new = self.value_node(key, value, vnode.start_mark)
                node.value[pos] = (knode, new)
                self.own(new, key, value)
                return new_root
            child = self.descend(vnode)
            node.value[pos] = (knode, child)
            node = child

    def find(self, node: MappingNode, rest: Sequence[str]
             ) -> tuple[int, tuple[int, Node, Node] | None]:
        """The entry of ``node`` named by the longest dotted prefix of ``rest`` (names may
        contain dots); an entry only present through a merge key ``<<:`` is copied in."""
        for n in range(len(rest), 0, -1):
            name = ".".join(rest[:n])
            for pos, (knode, vnode) in enumerate(node.value):
                if knode.tag != _MERGE_TAG and _key_text(knode) == name:
                    return n, (pos, knode, vnode)
            merged = self.merged(node, name)
            if merged is not None:
                node.value.append(merged)
                return n, (len(node.value) - 1, *merged)
        return 0, None

    def merged(self, node: MappingNode, name: str) -> tuple[Node, Node] | None:
        for knode, vnode in node.value:
            if knode.tag != _MERGE_TAG:
                continue
            for src in vnode.value if isinstance(vnode, SequenceNode) else [vnode]:
                if not isinstance(src, MappingNode):
                    continue
                for k, v in src.value:
                    if k.tag != _MERGE_TAG and _key_text(k) == name:
                        return k, v
                if (deeper := self.merged(src, name)) is not None:
                    return deeper
        return None

    @staticmethod
    def descend(node: Node) -> Node:
        """A copy of ``node`` to change; null (``analysis:`` left empty) -> empty mapping."""
        if isinstance(node, ScalarNode) and node.tag == _NULL_TAG:
            from yaml.nodes import MappingNode as YamlMappingNode

            return YamlMappingNode(_MAP_TAG, [], node.start_mark, node.end_mark)
        new = copy.copy(node)
        if isinstance(node, (MappingNode, SequenceNode)):
            new.value = list(node.value)
        return new


def apply_overrides(root: Node | None, overrides: Mapping[str, str], source: str
                    ) -> tuple[Node | None, dict[int, tuple[str, str]], list[Node]]:
    """The tree ``root`` with every override applied, and which override made which node."""
    applier = _Applier(source)
    if root is None:
        return root, applier.owned, applier.keep
    for key, value in overrides.items():
        root = applier.apply(root, str(key), str(value))
    return root, applier.owned, applier.keep


def read_overridden(root: Node | None, overrides: Mapping[str, str], source: str) -> Deck:
    """Apply ``overrides`` to the composed deck tree ``root`` and read it into a Deck.

    Errors on an overridden node are :class:`OverrideError` and name the override.
    """
    from mecano_py.deck.parse import _Reader

    tree, owned, keep = apply_overrides(root, overrides, source)

    class Reader(_Reader):
        def error(self, message: str, node: Node | None, path: str | None) -> DeckError:
            made = owned.get(id(node)) if node is not None else None
            if made is None:
                return super().error(message, node, path)
            key, value = made
            shown = path or None
            k, s = _normal(key), _normal(shown or "")
            if shown and (k == s or k.startswith(s + ".")):
                shown = None          # the override's key says where already
            line = None if node is None else node.start_mark.line + 1
            where = f"{shown}: " if shown else ""
            return OverrideError(f"{format_override(key, value)}: {where}{message}",
                                 file=self.source, line=line, path=None)

    deck = Reader(source).deck(tree)
    del keep
    return deck


def parse_assignments(items: Iterable[str]) -> dict[str, str]:
    """``["a.b=1", "c=[0,0,1]"]`` -> ``{"a.b": "1", "c": "[0,0,1]"}``; a key given twice is an
    OptionError."""
    out: dict[str, str] = {}
    for item in items:
        key, value = parse_assignment(item)
        if key in out:
            raise OptionError(f"--set {key} given twice ({out[key]} and {value})")
        out[key] = value
    return out
