"""Bad input: exit code 2, one line on stderr naming file, line, entity and key; no output file."""

from __future__ import annotations

import pytest


def variant(bend45, old: str, new: str) -> str:
    """The bend45 deck with one exact snippet replaced."""
    text = bend45.read_text(encoding="utf-8")
    assert text.count(old) == 1, old
    return text.replace(old, new)


def line_of(text: str, snippet: str) -> int:
    """1-based number of the only line containing ``snippet``."""
    lines = [i for i, line in enumerate(text.splitlines(), start=1) if snippet in line]
    assert len(lines) == 1, snippet
    return lines[0]


# name, old snippet, new snippet, the line(s) the error may point at, what the message names
BAD_DECKS = [
    ("unknown-node", "    to: tip", "    to: B7", "to: B7",
     ["beams.bend.to", "B7"]),
    ("unknown-section", "    section: unit-square", "    section: sq", "section: sq",
     ["beams.bend.section", "sq"]),
    ("negative-E", "E: 1.0e7", "E: -1.0e7", "E: -1.0e7",
     ["materials.steel.E"]),
    ("zero-length", "  tip: [29.289321881345245, 70.71067811865476, 0]", "  tip: [0, 0, 0]",
     "    to: tip", ["beams.bend", "zero-length"]),
    ("unknown-key", "    elements: 8\n", "    elements: 8\n    colour: red\n", "colour: red",
     ["beams.bend", "colour"]),
    ("short-vector", "  root: [0, 0, 0]", "  root: [0, 0]", "root: [0, 0]",
     ["nodes.root", "3", "2"]),
    ("nan-number", "E: 1.0e7", "E: .nan", "E: .nan",
     ["materials.steel.E", "finite"]),
]


@pytest.mark.parametrize("name, old, new, at, named", BAD_DECKS, ids=[d[0] for d in BAD_DECKS])
def test_bad_deck(mecano, bend45, tmp_path, monkeypatch, name, old, new, at, named):
    text = variant(bend45, old, new)
    if name == "zero-length":  # two nodes at one point: no arc either, to reach the length check
        text = text.replace("    arc: {center: [100, 0, 0]}\n", "")
    deck = tmp_path / f"{name}.yaml"
    deck.write_text(text, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    for command in (["run", deck], ["run", deck, "-o", tmp_path / "forced.h5"], ["check", deck]):
        result = mecano(*command)
        assert result.exit_code == 2, (command, result.stdout, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1, result.stderr
        message = lines[0]
        assert f"{name}.yaml:{line_of(text, at)}:" in message
        for word in named:
            assert word in message
        assert "Traceback" not in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [deck.name]  # no output file


def test_yaml_syntax_error(mecano, bend45, tmp_path, monkeypatch):
    text = variant(bend45, "  root: [0, 0, 0]", "  root: [0, 0, 0")
    deck = tmp_path / "syntax.yaml"
    deck.write_text(text, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    result = mecano("run", deck)
    assert result.exit_code == 2, result.stdout
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    bad = line_of(text, "root: [0, 0, 0")
    # the parser notices the missing `]` on the broken line or on the next one
    assert any(f"syntax.yaml:{n}:" in lines[0] for n in (bad, bad + 1)), lines[0]
    assert "YAML" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["syntax.yaml"]


def test_missing_deck(mecano, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = mecano("run", "no-such-deck.yaml")
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "no-such-deck.yaml" in lines[0]
    assert "not found" in lines[0] or "does not exist" in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_output_in_missing_folder(mecano, bend45, tmp_path):
    target = tmp_path / "not-here" / "out.h5"
    result = mecano("run", bend45, "-o", target, "-q")
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert str(target.parent) in lines[0]
    assert not target.parent.exists()
    assert list(tmp_path.iterdir()) == []


def test_deck_output_file_in_missing_folder(mecano, bend45, tmp_path):
    text = variant(bend45, "  file: bend45.h5", "  file: not-here/out.h5")
    deck = tmp_path / "deck.yaml"
    deck.write_text(text, encoding="utf-8")
    result = mecano("run", deck, "-q")
    assert result.exit_code == 2
    assert "not-here" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deck.yaml"]


def test_output_onto_the_deck_is_refused(mecano, bend45, tmp_path):
    deck = tmp_path / "deck.yaml"
    text = bend45.read_text(encoding="utf-8")
    deck.write_text(text, encoding="utf-8")
    result = mecano("run", deck, "-o", deck, "-q")
    assert deck.read_text(encoding="utf-8") == text  # fails: the deck is now an HDF5 file
    assert result.exit_code == 2
