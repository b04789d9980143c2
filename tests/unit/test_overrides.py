"""Deck overrides (`--set key=value`): applied to the YAML tree, validated like the deck.

Each override is checked against the same deck edited by hand: the two must read to the same
typed values (exact equality: the same text is parsed the same way).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from mecano_py.deck import OverrideError, load_deck, loads_deck
from mecano_py.deck.overrides import parse_assignment, parse_assignments, split_values
from mecano_py.errors import DeckError, OptionError

DECK = """\
mecano: 1
title: override test
materials:
  steel: &steel {E: 1.0e7, nu: 0.0}
  steel.v2: {E: 2.0e7}
  copy: *steel
sections:
  sq:
    material: steel
    rectangle: {width: 1.0, height: 1.0}
nodes:
  root: [0, 0, 0]
  tip: [10, 0, 0]
beams:
  arm:
    section: sq
    from: root
    to: tip
    elements: 4
supports:
  root: clamp
loads:
  - {node: tip, force: [0, 0, 1]}
analysis:
  type: static
  steps: 2
"""


def edited(old: str, new: str) -> str:
    assert DECK.count(old) == 1
    return DECK.replace(old, new)


def _no_lines(value):
    if dataclasses.is_dataclass(value) and any(f.name == "line"
                                                for f in dataclasses.fields(value)):
        return dataclasses.replace(value, line=None)
    if isinstance(value, dict):
        return {k: _no_lines(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_no_lines(v) for v in value]
    return value


def fields(deck) -> dict:
    """Everything the deck holds except where it came from (text, lines) and how it was given."""
    d = {f.name: _no_lines(getattr(deck, f.name)) for f in dataclasses.fields(deck)}
    for key in ("text", "path", "overrides", "functions"):
        d.pop(key)
    return d


@pytest.mark.parametrize("key, value, old, new", [
    ("beams.arm.elements", "8", "elements: 4", "elements: 8"),
    ("analysis.steps", "5", "steps: 2", "steps: 5"),
    ("sections.sq.rectangle.width", "0.5", "{width: 1.0,", "{width: 0.5,"),
    ("materials.steel.v2.E", "5e7", "{E: 2.0e7}", "{E: 5e7}"),         # dotted name
    ("nodes.tip.0", "12.5", "tip: [10, 0, 0]", "tip: [12.5, 0, 0]"),   # list item
    ("nodes.tip[1]", "1", "tip: [10, 0, 0]", "tip: [10, 1, 0]"),       # bracket index
    ("nodes.tip", "[9, 1, 0]", "tip: [10, 0, 0]", "tip: [9, 1, 0]"),   # whole list
    ("loads.0.force", "[0, 1, 0]", "force: [0, 0, 1]", "force: [0, 1, 0]"),
    ("beams.arm.orientation", "[0, 1, 0]", "elements: 4",
     "elements: 4\n    orientation: [0, 1, 0]"),                        # created
    ("analysis.tolerance", "1e-9", "steps: 2", "steps: 2\n  tolerance: 1e-9"),   # created
    ("title", "'a: b'", "title: override test", "title: 'a: b'"),
    ("analysis", "{type: static, steps: 3}", "  type: static\n  steps: 2", "  type: static\n"
     "  steps: 3"),
])
def test_override_equals_hand_edit(key: str, value: str, old: str, new: str) -> None:
    got = loads_deck(DECK, overrides={key: value})
    want = loads_deck(edited(old, new))
    assert fields(got) == fields(want)
    assert got.overrides == {key: value}
    assert got.text == DECK                       # the deck text is never changed


def test_several_overrides_and_deck_file(tmp_path: Path) -> None:
    path = tmp_path / "d.yaml"
    path.write_text(DECK)
    got = load_deck(path, overrides={"beams.arm.elements": "6", "analysis.steps": "3"})
    assert (got.beams["arm"].elements, got.analysis.steps) == (6, 3)
    assert got.path == str(path) and path.read_text() == DECK
    assert load_deck(path).overrides == {}


def test_creates_missing_sections() -> None:
    no_analysis = DECK[:DECK.index("analysis:")]
    got = loads_deck(no_analysis, overrides={"analysis.steps": "7"})
    assert got.analysis.steps == 7
    empty = no_analysis + "analysis:\n"                 # present but null
    assert loads_deck(empty, overrides={"analysis.steps": "7"}).analysis.steps == 7
    dyn = loads_deck(no_analysis, overrides={"analysis.type": "dynamic", "analysis.end": "1",
                                             "analysis.step": "0.1",
                                             "analysis.integrator": "hht"})
    assert (dyn.analysis.type, dyn.analysis.steps, dyn.analysis.integrator.scheme) == \
        ("dynamic", 10, "hht")


def test_alias_is_not_changed_with_its_anchor() -> None:
    got = loads_deck(DECK, overrides={"materials.steel.E": "3e7"})
    assert got.materials["steel"].E == 3e7
    assert got.materials["copy"].E == 1e7          # `copy: *steel` keeps the deck's value
    got = loads_deck(DECK, overrides={"materials.copy.E": "4e7"})
    assert (got.materials["steel"].E, got.materials["copy"].E) == (1e7, 4e7)


def test_merge_key_entry() -> None:
    """A key that comes from a merge `<<:` is overridden, and the merged source is unchanged."""
    text = DECK.replace("  type: static\n  steps: 2\n",
                        "  <<: {type: static, steps: 2}\n  tolerance: 1.0e-7\n")
    got = loads_deck(text, overrides={"analysis.steps": "9"})
    assert (got.analysis.steps, got.analysis.tolerance) == (9, 1e-7)
    assert loads_deck(text).analysis.steps == 2


@pytest.mark.parametrize("key, value, line, words", [
    ("beams.arm.elemnts", "8", 16, ["--set beams.arm.elemnts=8: unknown key `elemnts`",
                                    "did you mean `elements`"]),
    ("beams.armm.elements", "8", 15, ["--set beams.armm.elements=8: unknown beam `armm`",
                                      "did you mean `arm`"]),
    ("beams.arm.elements", "-1", 19, ["--set beams.arm.elements=-1: must be >= 1, got -1"]),
    ("beams.arm.elements", "eight", 19, ["expected an integer, got `eight`"]),
    ("analysis.step", "0.01", 25, ["`step` is only for dynamic analyses"]),
    ("nodes.tip.3", "1", 13, ["`nodes.tip` has 3 items; no index 3"]),
    ("nodes.tip.x", "1", 13, ["`nodes.tip` is a list; expected an index 0 … 2, got `x`"]),
    ("nodes.tip", "[0, 0, a]", 13, ["nodes.tip[2]: expected a number, got `a`"]),
    ("title.x", "1", 2, ["`title` is a single value"]),
    ("nosuch", "1", 1, ["--set nosuch=1: unknown key `nosuch`"]),
    ("beams.arm.section", "round", 16, ["unknown section `round`"]),
])
def test_bad_override_names_it_and_points_into_the_deck(key: str, value: str, line: int,
                                                        words: list[str]) -> None:
    with pytest.raises(OverrideError) as info:
        loads_deck(DECK, source="d.yaml", overrides={key: value})
    err = info.value
    assert isinstance(err, DeckError) and err.exit_code == 2
    # a replaced value keeps the line of the value it replaces; a new key the line where
    # the mapping it is added to starts
    assert err.file == "d.yaml" and err.line == line, str(err)
    for w in words:
        assert w in str(err)


@pytest.mark.parametrize("key, value, words", [
    ("beams..x", "1", "empty part in the key"),
    ("beams.arm.elements", "[1", "cannot read the value as YAML"),
])
def test_malformed_override(key: str, value: str, words: str) -> None:
    with pytest.raises(OverrideError, match=words):
        loads_deck(DECK, overrides={key: value})


def test_error_not_caused_by_an_override_is_a_plain_deck_error() -> None:
    with pytest.raises(DeckError) as info:
        loads_deck(DECK.replace("elements: 4", "elements: 0"),
                   overrides={"analysis.steps": "3"})
    assert not isinstance(info.value, OverrideError)


def test_split_values() -> None:
    assert split_values("8,16, 32") == ["8", "16", "32"]
    assert split_values("[0,0,1],[0,1,0]") == ["[0,0,1]", "[0,1,0]"]
    assert split_values("{a: 1, b: 2},x") == ["{a: 1, b: 2}", "x"]
    assert split_values("'a,b',\"c,d\",e") == ["'a,b'", '"c,d"', "e"]
    assert split_values("generalized-alpha") == ["generalized-alpha"]
    for bad in ("[0,0", "1,,2", "'a", "1]"):
        with pytest.raises(OptionError):
            split_values(bad)


def test_parse_assignments() -> None:
    assert parse_assignment("a.b = [0, 0, 1]") == ("a.b", "[0, 0, 1]")
    assert parse_assignment("x=a=b") == ("x", "a=b")
    assert parse_assignments(["a=1", "b=2"]) == {"a": "1", "b": "2"}
    for bad in (["nokey"], ["=1"], ["a=1", "a=2"]):
        with pytest.raises(OptionError):
            parse_assignments(bad)
