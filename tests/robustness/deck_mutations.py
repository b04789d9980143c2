"""Random mutations of the inputs/ decks, and the check that no mutation crashes the program.

Used by tests/robustness/test_fuzz.py (a few hundred cases in CI) and by
benchmarks/fuzz_decks.py (thousands). A mutated deck must either load, build and (for the
small decks) take one solver step, or fail with a DeckError / ModelError / OptionError
whose message is one line -- never any other exception.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path

import yaml
from hypothesis import strategies as st

REPO = Path(__file__).resolve().parents[2]
DECKS = sorted((REPO / "inputs").glob("*.yaml"))
TREES = {p.name: yaml.safe_load(p.read_text(encoding="utf-8")) for p in DECKS}
TEXTS = {p.name: p.read_text(encoding="utf-8") for p in DECKS}
#: decks small enough that one solver step of a mutation stays well under a second
SOLVABLE = ("bend45.yaml", "cantilever_tip_load.yaml", "heavy_top.yaml",
            "heavy_top_joint.yaml", "spinning_body.yaml", "four_bar.yaml")
EXPECTED = ("DeckError", "ModelError", "OptionError")

# values that a careless deck could hold: wrong types, bad numbers, odd names, nesting
_ODD_NUMBERS = [0, -1, 1, 2, -0.0, 0.5, -1e-300, 1e-300, 1e300, -1e300, math.nan, math.inf,
                -math.inf, 2**31, 2**63, -(2**63), 10**30, 3.0, 1e9]
_ODD_TEXT = ["", " ", "x", "nan", "inf", "~", "null", "true", "ground", "tip", "root",
             "clamp", "0x1F", "1e400", "-", "[", "{a: 1}", "ü∑≈", "a.b.c", "elbow",
             "steel", "node", "__class__", "${HOME}", "'quoted'", "\t", "0"]


def _deep(depth: int, kind: str):
    value: object = 1
    for _ in range(depth):
        value = [value] if kind == "list" else {"a": value}
    return value


leaf_values = st.one_of(
    st.none(), st.booleans(), st.sampled_from(_ODD_NUMBERS),
    st.integers(-10**4, 10**4), st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(_ODD_TEXT), st.text(max_size=12),
)
odd_values = st.one_of(
    leaf_values,
    st.lists(leaf_values, max_size=4),
    st.dictionaries(st.sampled_from(_ODD_TEXT + ["x", "y", "type", "node"]), leaf_values,
                    max_size=3),
    st.builds(_deep, st.integers(2, 60), st.sampled_from(["list", "dict"])),
    st.lists(st.sampled_from(_ODD_NUMBERS), min_size=1, max_size=7),   # wrong-size vectors
)


def _paths(tree, prefix=()):
    """Every (path) to a value in a tree of dicts and lists, the root excluded."""
    out = []
    if isinstance(tree, dict):
        items = list(tree.items())
    elif isinstance(tree, list):
        items = list(enumerate(tree))
    else:
        return out
    for key, value in items:
        out.append(prefix + (key,))
        out.extend(_paths(value, prefix + (key,)))
    return out


def _parent(tree, path):
    for key in path[:-1]:
        tree = tree[key]
    return tree


def _mutate_tree(draw, tree):
    paths = _paths(tree)
    if not paths:
        return draw(odd_values)
    path = draw(st.sampled_from(paths))
    parent, key = _parent(tree, path), path[-1]
    kind = draw(st.sampled_from(["delete", "replace", "replace", "negate", "rename", "scale",
                                 "swap", "add", "perturb", "perturb", "perturb"]))
    if kind == "delete":
        del parent[key]
    elif kind == "replace":
        parent[key] = draw(odd_values)
    elif kind == "negate":
        value = parent[key]
        if isinstance(value, bool) or not isinstance(value, int | float | list):
            parent[key] = -1
        elif isinstance(value, list):
            parent[key] = [-v if isinstance(v, int | float) and not isinstance(v, bool) else v
                           for v in value]
        else:
            parent[key] = -value
    elif kind == "scale":
        value = parent[key]
        if isinstance(value, int | float) and not isinstance(value, bool):
            factor = draw(st.sampled_from([0, 1e-12, 1e12, 1e200, 10, 0.1]))
            scaled = value * factor
            parent[key] = int(scaled) if isinstance(value, int) and math.isfinite(scaled) \
                and abs(scaled) < 10**5 else scaled
        else:
            parent[key] = draw(odd_values)
    elif kind == "perturb":   # a plausible edit: a number a little off, a list one longer
        value = parent[key]
        if isinstance(value, bool):
            parent[key] = not value
        elif isinstance(value, int):
            parent[key] = value + draw(st.sampled_from([-2, -1, 1, 3]))
        elif isinstance(value, float):
            parent[key] = value * draw(st.sampled_from([-1.0, 0.0, 0.5, 1.1, 2.0]))
        elif isinstance(value, list) and value:
            parent[key] = value + [copy.deepcopy(value[-1])] if draw(st.booleans()) \
                else value[:-1]
        elif isinstance(value, str):
            parent[key] = value + draw(st.sampled_from(["", "x", ".1", " "]))
    elif kind == "rename" and isinstance(parent, dict):
        parent[draw(st.sampled_from(_ODD_TEXT)) + draw(st.text(max_size=3))] = parent.pop(key)
    elif kind == "swap":   # a value from elsewhere in the deck (right type, wrong place)
        other = draw(st.sampled_from(paths))
        parent[key] = copy.deepcopy(_parent(tree, other)[other[-1]])
    elif kind == "add" and isinstance(parent, dict):
        parent[draw(st.sampled_from(_ODD_TEXT))] = draw(odd_values)
    elif kind == "add" and isinstance(parent, list):
        parent.append(draw(odd_values))
    return tree


def _mutate_text(draw, text: str) -> str:
    lines = text.splitlines()
    kind = draw(st.sampled_from(["duplicate", "truncate", "insert", "indent", "tab"]))
    if not lines:
        return draw(st.text(max_size=20))
    i = draw(st.integers(0, len(lines) - 1))
    if kind == "duplicate":        # a duplicated key (or list entry)
        lines.insert(i, lines[i])
    elif kind == "truncate":
        cut = draw(st.integers(0, len(text)))
        return text[:cut]
    elif kind == "insert":
        lines.insert(i, draw(st.sampled_from([
            "- x", "  :", "? [a]", "&a [1]", "*a", "!!python/object:os.system ls",
            "!!binary AAAA", "<<: {}", "key: [1, 2", "'", "x: !!float abc", "x: *undefined"])))
    elif kind == "indent":
        lines[i] = "   " + lines[i]
    else:
        lines[i] = lines[i].replace("  ", "\t", 1)
    return "\n".join(lines) + "\n"


@st.composite
def mutated_decks(draw):
    """(deck name, YAML text) of a randomly mutated inputs/ deck (or a degenerate one)."""
    if draw(st.integers(0, 40)) == 0:
        return "(degenerate)", draw(st.sampled_from(
            ["", "\n", "{}", "[]", "null", "---", "mecano: 1", "mecano: 2", "42", "'text'",
             "[" * 5000 + "]" * 5000, "a:\n" + "".join("  " * k + "a:\n" for k in range(1, 300)),
             "mecano: 1\nnodes: {}\n", "\x00\x01", "mecano: 1\n" * 2]))
    name = draw(st.sampled_from(sorted(TREES)))
    tree = copy.deepcopy(TREES[name])
    for _ in range(draw(st.sampled_from([1, 1, 1, 2, 2, 3, 5]))):
        tree = _mutate_tree(draw, tree)
    try:
        text = yaml.safe_dump(tree, sort_keys=False, allow_unicode=True)
    except (yaml.YAMLError, RecursionError):
        text = TEXTS[name]
    if draw(st.integers(0, 5)) == 0:
        text = _mutate_text(draw, text)
    return name, text


def check_deck(name: str, text: str, solve: bool = True) -> str:
    """Load, build and (small decks) take one step; return the outcome's name, raise
    AssertionError on anything but the expected errors with a one-line message."""
    from mecano_py import api
    from mecano_py.errors import DeckError, ModelError, OptionError

    try:
        deck = api.loads_deck(text, source="fuzz.yaml")
        model = api.build_model(deck)
        if not (solve and name in SOLVABLE and model.n_nodes <= 200):
            return "built"
        a = deck.analysis
        # one step only, and few iterations / cuts, so that each case stays short
        short = dataclasses.replace(
            a, steps=1, times=None, end=a.step if a.type == "dynamic" else a.end,
            max_iterations=min(a.max_iterations, 25), max_cuts=min(a.max_cuts, 2),
            preload_steps=min(a.preload_steps, 2))
        result = api.solve(model, dataclasses.replace(deck, analysis=short))
        return f"solved: {result.status}"
    except (DeckError, ModelError, OptionError) as exc:
        message = str(exc)
        assert message.strip(), f"{type(exc).__name__} without a message"
        assert "\n" not in message, f"{type(exc).__name__} message is not one line: {message!r}"
        return type(exc).__name__
