"""The deck parser's libyaml path (deck/parse.py, ``_compose_fast``) against the pure-Python one.

Every deck of inputs/ must give the same node tree (tags, values, line numbers; the plain
style and block flow style are spelled differently by libyaml and compared as the parser
reads them) and the same validated Deck; anything libyaml is not given (deep nesting, a
non-mapping document) or refuses goes to the pure-Python loader, so the error messages and
their lines are those the deck-error tests check.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml
from yaml.nodes import MappingNode, ScalarNode

from mecano_py.deck import parse

DECKS = sorted((Path(__file__).resolve().parents[2] / "inputs").glob("*.yaml"))


def _tree(node):
    if isinstance(node, ScalarNode):
        return ("S", node.tag, node.value, node.style or None, node.start_mark.line)
    if isinstance(node, MappingNode):
        return ("M", node.tag, node.start_mark.line,
                tuple((_tree(k), _tree(v)) for k, v in node.value))
    return ("L", node.tag, node.start_mark.line, tuple(_tree(c) for c in node.value))


@pytest.mark.skipif(not hasattr(yaml, "CSafeLoader"), reason="PyYAML without libyaml")
@pytest.mark.parametrize("path", DECKS, ids=lambda p: p.name)
def test_libyaml_gives_the_tree_and_deck_of_the_pure_loader(path, monkeypatch):
    text = path.read_text(encoding="utf-8")
    fast = parse._compose_fast(text)
    assert fast is not parse._NOT_COMPOSED
    assert _tree(fast) == _tree(yaml.compose(text, Loader=yaml.SafeLoader))
    # both through PyYAML, not mecano_py/deck/reader.py (tests/unit/test_deck_reader.py)
    monkeypatch.setattr(parse, "_compose_plain", lambda text: None)
    deck = parse.loads_deck(text, source=str(path))
    monkeypatch.setattr(parse, "_compose_fast", lambda text: parse._NOT_COMPOSED)
    pure = parse.loads_deck(text, source=str(path))
    assert dataclasses.asdict(deck.analysis) == dataclasses.asdict(pure.analysis)
    assert deck.nodes == pure.nodes and deck.beams == pure.beams and deck.loads == pure.loads
    assert deck.materials == pure.materials and deck.sections == pure.sections


@pytest.mark.parametrize("text", [
    "a: " + "[" * 600 + "]" * 600 + "\n",      # could nest too deeply for libyaml's composer
    "---\n",                                   # not a mapping: the pure loader's marks
    "- 1\n- 2\n",
    "a: [1, 2\n",                              # a syntax error: the pure loader words it
])
def test_what_libyaml_is_not_given_or_refuses_takes_the_pure_path(text):
    assert parse._compose_fast(text) is parse._NOT_COMPOSED
