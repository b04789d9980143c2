"""The deck reading fast paths against the general code they skip.

mecano_py/deck/reader.py reads one-line flow collections of plain scalars
(``_Composer.simple_flow``) and mecano_py/deck/parse.py the typical node, beam and load
entries (``_Reader.fast_beam`` ...) without the general, per-character and per-key code;
each gives the general code's result or hands the text or entity to it. Switching them off
(``reader._FAST_FLOW``, ``parse._FAST_ENTITIES``) gives the code as it was, so here every
deck is read both ways and must give the same node tree, the same Deck (every field, the
line of every entity, ``text`` and ``path``) or the same DeckError (message, line, entity
path, exit code 2): generated trusses with supports, loads, sections, joints, arcs and
numbers spelled in every way; the same decks with an error at the first, a middle and the
last entity of each kind; flow lines at the edges of the fast reader (checked against
PyYAML too); geometry at the tolerances where numpy's norms decide. A few messages recorded
from the code before the fast paths are checked literally.
"""

from __future__ import annotations

import dataclasses
import gc
import math

import pytest
import yaml

from mecano_py.deck import load_deck, parse, reader
from mecano_py.errors import DeckError

# ----------------------------------------------------------------------------------------------
# decks
# ----------------------------------------------------------------------------------------------

HEAD = """mecano: 1
title: generated truss
materials:
  alu: {E: 70.0e9, nu: 0.33, density: 2700}
  steel: {E: 2.1e11, G: 8.0e10}
sections:
  tube: {material: alu, tube: {outer_diameter: 0.05, thickness: 0.002}}
  bar: {material: steel, circle: {radius: 0.01}}
  7: {material: alu, circle: {diameter: 0.02}}
functions:
  ramp: {ramp: {start: 0, end: 1, from: 0, to: 1}}
  tri: {table: [[0, 0], [0.5, 1], [1, 0]]}
"""

#: the spellings of a coordinate value v (a multiple of 0.5): int, float, exponent forms
#: (``1e0`` is a YAML 1.1 string that parse.py reads as a number), quoted (an error)
_SPELL = [lambda v: repr(float(v)), lambda v: f"{v:g}" if v == int(v) else repr(v),
          lambda v: f"{v:.3e}", lambda v: f"{float(v):.1f}e0", lambda v: f"{v}  "]


def truss(s: int, bad: dict[str, str] | None = None) -> str:
    """A truss on an s x s grid of nodes (spacing 1, plane z = 0): x, y and diagonal edges, in
    every form the fast paths take and some they hand on; ``bad`` replaces the line of an
    entity (``nodes/<name>``, ``beams/<name>``, ``loads/<index>``) by its value."""
    bad = bad or {}
    out = [HEAD, "nodes:\n"]
    for j in range(s):
        for i in range(s):
            k = i + s * j
            x, y = (_SPELL[(k + d) % len(_SPELL)](v) for d, v in ((0, i), (1, j)))
            name = f"n{i}_{j}"
            line = f"  {name}: [{x}, {y}, {'0' if k % 3 else '0.0'}]\n"
            if k % 29 == 5:
                line = f"  {name}:\n    - {x}\n    - {y}\n    - 0\n"
            out.append(bad.get(f"nodes/{name}", line))
    edges = [((i, j), (i + 1, j)) for j in range(s) for i in range(s - 1)]
    edges += [((i, j), (i, j + 1)) for i in range(s) for j in range(s - 1)]
    edges += [((i, j), (i + 1, j + 1)) for j in range(s - 1) for i in range(s - 1)]
    out.append("beams:\n")
    for k, ((i, j), (p, q)) in enumerate(edges):
        a, b = f"n{i}_{j}", f"n{p}_{q}"
        sec = ("tube", "bar", "7")[k % 3]
        extra = ""
        if k % 7 == 3:
            extra += ", orientation: [0, 0.5, 1]"
        if k % 11 == 4:
            extra += ", elements: 3, formulation: paper"
        if k % 19 == 6 and q == j:      # an arc in the vertical plane through an x edge
            extra += f", arc: {{center: [{i + 0.5}, {j}, 1.0]}}, elements: 4"
        line = f"  m{k}: {{section: {sec}, from: {a}, to: {b}{extra}}}\n"
        if k % 13 == 2:
            line = f"  m{k}:\n    section: {sec}\n    from: {a}\n    to: {b}\n"
        elif k % 17 == 8:
            line = f"  'm{k}': {{'section': \"{sec}\", from: '{a}', \"to\": {b}}}\n"
        out.append(bad.get(f"beams/m{k}", line))
    out.append(f"supports:\n  n0_0: clamp\n  n{s - 1}_0: pinned\n  n0_{s - 1}: [z, rx]\n"
               "  m4.1: [y]\n")
    out.append(f"joints:\n  j1: {{type: hinge, nodes: [n1_1, ground], axis: [0, 0, 1]}}\n"
               f"  j2: {{type: spherical, nodes: [n{s - 2}_1, n{s - 1}_1]}}\n")
    loads = [f"{{node: n{s - 1}_{s - 1}, force: [0, 0, -100]}}", "{gravity: [0, 0, -9.81]}"]
    for k in range(0, len(edges), 5):
        loads.append(f"{{beam: m{k}, distributed_force: [0, 0, -1]}}" if k % 2 else
                     f"{{node: n{k % s}_{k // s % s}, moment: [0, 0, 1], frame: body, "
                     "function: ramp}")
    loads += ["{node: m4.2, force: [1, 0, 0], function: tri}",
              "{node: n1_0, force: [0, 0, 1], function: {ramp: {start: 0, end: 2}}}"]
    out.append("loads:\n")
    out += [bad.get(f"loads/{k}", f"  - {text}\n") for k, text in enumerate(loads)]
    out.append("analysis: {type: static, steps: 2}\n")
    return "".join(out)


def _plain(obj, depth: int = 0):
    """Deck parts as comparable data (dataclasses, functions by their state; floats by repr)."""
    if depth > 40:
        return repr(type(obj))
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return (type(obj).__name__, {f.name: _plain(getattr(obj, f.name), depth + 1)
                                     for f in dataclasses.fields(obj)})
    if isinstance(obj, dict):
        return {repr(k): _plain(v, depth + 1) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return (type(obj).__name__, [_plain(v, depth + 1) for v in obj])
    if hasattr(obj, "tolist") and hasattr(obj, "dtype"):
        return _plain(obj.tolist(), depth + 1)
    if isinstance(obj, float):
        return repr(obj)
    if obj is None or isinstance(obj, (bool, int, str)):
        return (type(obj).__name__, obj)
    if hasattr(obj, "__dict__"):
        return (type(obj).__name__, {k: _plain(v, depth + 1) for k, v in vars(obj).items()
                                     if not callable(v) or hasattr(v, "__dict__")})
    return repr(type(obj))


def _tree(node, ctor=None):
    """A node tree as data; ``ctor`` constructs PyYAML's scalars."""
    if node.id == "scalar":
        value = node.pyvalue if ctor is None else ctor.construct_object(node)
        return ("S", node.tag, node.value, node.style or None, node.start_mark.line,
                type(value).__name__, repr(value))
    kids = (tuple((_tree(k, ctor), _tree(v, ctor)) for k, v in node.value)
            if node.id == "mapping" else tuple(_tree(c, ctor) for c in node.value))
    return (node.id, node.tag, node.start_mark.line, bool(node.flow_style), kids)


@pytest.fixture
def general(monkeypatch):
    """A function reading a text as the code without the fast paths does (and counting)."""
    def switch(on: bool) -> None:
        monkeypatch.setattr(reader, "_FAST_FLOW", on)
        monkeypatch.setattr(parse, "_FAST_ENTITIES", on)
    return switch


def _outcome(text: str, source: str = "deck.yaml"):
    try:
        deck = parse.loads_deck(text, source=source)
    except DeckError as err:
        assert err.exit_code == 2
        return ("DeckError", str(err), err.message, err.file, err.line, err.path)
    assert deck.text is text
    return ("Deck", _plain(deck))


def _compose(text: str):
    try:
        return _tree(reader._compose(text))
    except reader._Bail:
        return "bail"


def both(text: str, switch) -> tuple:
    """The outcome (Deck or DeckError) and tree of ``text``, fast and general: equal."""
    fast = (_compose(text), _outcome(text))
    switch(False)
    try:
        slow = (_compose(text), _outcome(text))
    finally:
        switch(True)
    assert fast[0] == slow[0]
    assert fast[1] == slow[1]
    return fast[1]


# ----------------------------------------------------------------------------------------------
# whole decks
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("s", [2, 3, 7, 16])
def test_generated_trusses_read_alike_and_mostly_fast(s, general, monkeypatch):
    text = truss(s)
    taken = {"beams": 0, "nodes": 0, "flows": 0}
    fast_beam, simple_flow = parse._Reader.fast_beam, reader._Composer.simple_flow

    def count_beam(self, *args):
        beam = fast_beam(self, *args)
        taken["beams"] += beam is not None
        return beam

    def count_flow(self, *args):
        node = simple_flow(self, *args)
        taken["flows"] += node is not None
        return node

    monkeypatch.setattr(parse._Reader, "fast_beam", count_beam)
    monkeypatch.setattr(reader._Composer, "simple_flow", count_flow)
    outcome = both(text, general)
    assert outcome[0] == "Deck", outcome
    members = 2 * s * (s - 1) + (s - 1) ** 2
    # the fast paths are the ones taken (this test cannot pass by their never running):
    # every beam (arcs, block and quoted forms too) and most flow lines
    assert taken["beams"] == members
    assert taken["flows"] >= members // 2
    deck = parse.loads_deck(text)
    assert len(deck.beams) == members and len(deck.nodes) == s * s
    assert sum(b.arc_center is not None for b in deck.beams.values()) >= (s > 6)


def test_load_deck_sets_path_and_lines_alike(tmp_path, general):
    path = tmp_path / "truss.yaml"
    text = truss(6)
    path.write_text(text, encoding="utf-8")
    fast = load_deck(path)
    general(False)
    try:
        slow = load_deck(path)
    finally:
        general(True)
    assert fast.path == slow.path == str(path) and fast.text == slow.text == text
    assert _plain(fast) == _plain(slow)
    lines = text.split("\n")
    for name, node in fast.nodes.items():     # the line of an entity is its key's
        assert lines[node.line - 1].lstrip(" '\"").startswith(name)
    for name, beam in fast.beams.items():
        assert lines[beam.line - 1].lstrip(" '\"").startswith(name)


def test_the_benchmark_truss_reads_alike(general):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "_bench_model_build", Path(__file__).resolve().parents[2] / "benchmarks/model_build.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    for text in (bench.truss_deck(1200), bench.arc_deck(5, 7), bench.long_deck(3, 5)):
        assert both(text, general)[0] == "Deck"
        fast = parse.loads_deck(text)
        general(False)
        try:
            slow = parse.loads_deck(text)
        finally:
            general(True)
        assert fast == slow                 # dataclass equality too (these have no functions)
        assert [b.line for b in fast.beams.values()] == [b.line for b in slow.beams.values()]


# ----------------------------------------------------------------------------------------------
# errors at the first, a middle and the last entity
# ----------------------------------------------------------------------------------------------

S = 5
_EDGES = 2 * S * (S - 1) + (S - 1) ** 2
_LOADS = 2 + len(range(0, _EDGES, 5)) + 2
_NODE_NAMES = ["n0_0", f"n{S // 2}_{S // 2}", f"n{S - 1}_{S - 1}"]
_BEAM_NAMES = ["m0", f"m{_EDGES // 2}", f"m{_EDGES - 1}"]
_LOAD_INDEXES = [0, _LOADS // 2, _LOADS - 1]

NODE_ERRORS = {
    "two numbers": "  {n}: [1.0, 2.0]\n",
    "a word": "  {n}: [1.0, x, 0]\n",
    "infinite": "  {n}: [1.0, .inf, 0]\n",
    "overflowing": "  {n}: [1e400, 0, 0]\n",
    "a string": "  {n}: [1.0, '2.0', 0]\n",
    "a bool": "  {n}: [1.0, yes, 0]\n",
    "null": "  {n}:\n",
    "a mapping": "  {n}: {{x: 1}}\n",
    "dotted name": "  {n}.1: [0, 0, 0]\n",
}
BEAM_ERRORS = {
    "unknown section": "  {n}: {{section: tub, from: n0_0, to: n1_0}}\n",
    "unknown node": "  {n}: {{section: tube, from: n0_0, to: nope}}\n",
    "float section": "  {n}: {{section: 1e7, from: n0_0, to: n1_0}}\n",
    "same node": "  {n}: {{section: tube, from: n1_0, to: n1_0}}\n",
    "zero elements": "  {n}: {{section: tube, from: n0_0, to: n1_0, elements: 0}}\n",
    "float elements": "  {n}: {{section: tube, from: n0_0, to: n1_0, elements: 2.0}}\n",
    "parallel": "  {n}: {{section: tube, from: n0_0, to: n1_0, orientation: [2, 0, 0]}}\n",
    "zero orientation": "  {n}: {{section: tube, from: n0_0, to: n1_0, orientation: [0, 0, 0]}}\n",
    "formulation": "  {n}: {{section: tube, from: n0_0, to: n1_0, formulation: papr}}\n",
    "unknown key": "  {n}: {{section: tube, from: n0_0, to: n1_0, sectoin: bar}}\n",
    "missing to": "  {n}: {{section: tube, from: n0_0}}\n",
    "duplicate key": "  {n}: {{section: tube, from: n0_0, to: n1_0, to: n2_0}}\n",
    "arc radii": "  {n}: {{section: tube, from: n0_0, to: n1_0, arc: {{center: [0.4, 0, 1]}}}}\n",
    "arc collinear": "  {n}: {{section: tube, from: n0_0, to: n2_0, arc: {{center: [1, 0, 0]}}}}\n",
    "arc key": "  {n}: {{section: tube, from: n0_0, to: n1_0, arc: {{centre: [0.5, 0, 1]}}}}\n",
    "generated node": "  {n}: {{section: tube, from: m4.1, to: n1_0}}\n",
    "a list": "  {n}: [tube, n0_0, n1_0]\n",
}
LOAD_ERRORS = {
    "unknown beam": "  - {{beam: m999, distributed_force: [0, 0, 1]}}\n",
    "unknown node": "  - {{node: nope, force: [0, 0, 1]}}\n",
    "unknown function": "  - {{node: n0_0, force: [0, 0, 1], function: rmp}}\n",
    "two kinds": "  - {{node: n0_0, force: [0, 0, 1], moment: [0, 0, 1]}}\n",
    "frame": "  - {{node: n0_0, force: [0, 0, 1], frame: local}}\n",
    "two numbers": "  - {{gravity: [0, -9.81]}}\n",
    "beam key on a force": "  - {{node: n0_0, force: [0, 0, 1], beam: m0}}\n",
    "inner node too far": "  - {{node: m4.3, force: [0, 0, 1]}}\n",
}


def _cases():
    for kind, errors, names in (("nodes", NODE_ERRORS, _NODE_NAMES),
                                ("beams", BEAM_ERRORS, _BEAM_NAMES),
                                ("loads", LOAD_ERRORS, _LOAD_INDEXES)):
        for what, line in errors.items():
            for where, name in zip(("first", "middle", "last"), names, strict=True):
                yield pytest.param(kind, name, line, id=f"{kind}-{what}-{where}")


@pytest.mark.parametrize(("kind", "name", "line"), list(_cases()))
def test_an_error_anywhere_reads_alike(kind, name, line, general):
    text = truss(S, {f"{kind}/{name}": line.format(n=name)})
    outcome = both(text, general)
    assert outcome[0] == "DeckError", (kind, name, line)
    assert outcome[4] is not None          # every one of these names its line


#: messages recorded with the code before the fast paths (str(DeckError))
RECORDED = [
    ("beams/m20", "  m20: {section: tub, from: n0_0, to: n1_0}\n",
     "deck.yaml:69: beams.m20.section: unknown section `tub` (did you mean `tube`?); "
     "known: tube, bar, 7"),
    ("beams/m40", "  m40: {section: tube, from: n0_0, to: nope}\n",
     "deck.yaml:92: beams.m40.to: unknown node `nope`; known: n0_0, n1_0, n2_0, n3_0, n4_0, "
     "n0_1, n1_1, n2_1, n3_1, n4_1, n0_2, n1_2, … (25 in all)"),
    ("beams/m0", "  m0: {section: tube, from: n0_0, to: n1_0, orientation: [2, 0, 0]}\n",
     "deck.yaml:43: beams.m0.orientation: orientation [2.0, 0.0, 0.0] is parallel to the "
     "beam axis; give a vector across the beam (it sets section axis 2)"),
    ("nodes/n2_2", "  n2_2: [1.0, .inf, 0]\n",
     "deck.yaml:29: nodes.n2_2[1]: expected a finite number, got `.inf`"),
    ("beams/m1", "  m1: {section: tube, from: n0_0, to: n1_0, arc: {center: [0.4, 0, 1]}}\n",
     "deck.yaml:44: beams.m1.arc.center: arc center is not equidistant from the end nodes "
     "(radii 1.07703 and 1.16619)"),
    ("loads/3", "  - {node: nope, force: [0, 0, 1]}\n",
     "deck.yaml:126: loads[3].node: unknown node `nope`; known: n0_0, n1_0, n2_0, n3_0, n4_0, "
     "n0_1, n1_1, n2_1, n3_1, n4_1, n0_2, n1_2, … (25 in all) (and generated inner nodes "
     "`beam.1`, …)"),
]


@pytest.mark.parametrize(("where", "line", "message"), RECORDED,
                         ids=[r[0] for r in RECORDED])
def test_messages_recorded_before_the_fast_paths(where, line, message):
    with pytest.raises(DeckError) as err:
        parse.loads_deck(truss(S, {where: line}), source="deck.yaml")
    assert str(err.value) == message


_EDIT_CHARS = [":", ",", " ", "[", "]", "{", "}", "'", "-", "#", ".", "0", "x", "1e3", ": ",
               ", ", "~", "?", "é"]


def _mutant(rng, text: str) -> str:
    """``text`` with one random edit of one line (a character or token in or out, a line
    doubled, dropped or moved)."""
    lines = text.split("\n")
    k = rng.randrange(len(lines))
    line = lines[k]
    edit = rng.randrange(6)
    p = rng.randrange(len(line) + 1)
    if edit == 0 and line:
        lines[k] = line[:p] + line[p + 1:]
    elif edit == 1:
        lines[k] = line[:p] + rng.choice(_EDIT_CHARS) + line[p:]
    elif edit == 2:
        lines.insert(k, line)
    elif edit == 3:
        del lines[k]
    elif edit == 4:
        lines.insert(rng.randrange(len(lines)), lines.pop(k))
    else:
        words = line.replace(",", " ").split()
        if words:
            w = rng.choice(words)
            lines[k] = line.replace(w, rng.choice(words + ["nope", "0", "1.5", "m3"]), 1)
    return "\n".join(lines)


def test_random_edits_of_a_truss_read_alike(general):
    import random

    rng = random.Random(20261213)
    base = truss(4)
    outcomes = [both(_mutant(rng, base), general)[0] for _ in range(200)]
    # both kinds occur (the edits hit every part of the deck, errors and harmless ones)
    assert outcomes.count("DeckError") > 30 and outcomes.count("Deck") > 15


# ----------------------------------------------------------------------------------------------
# flow lines at the edges of the fast reader
# ----------------------------------------------------------------------------------------------

FLOWS = [
    "[1, 2, 3]", "[ 1 ,2,  3 ]", "[-1, +2, .5]", "[-, 1]", "[- 1]", "[a b, c]", "[1, , 2]",
    "[1, 2,]", "[]", "[ ]", "[a:b]", "[a: b]", "[a#b]", "[a #b]", "[a?b]", "[1e7, 1.0e7, 0x1F]",
    "[010, 1_000, 1:20]", "[yes, No, ~, null, .inf, -.Inf, .nan]", "['a', \"b\"]", "[a'b]",
    "[1, 2]  # c", "[1, 2]#c", "[[1, 2], [3]]", "[&a 1]", "[*a]", "[!x 1]", "[%a]", "[@a]",
    "[`a`]", "[|]", "[>]", "[a, -b, --c]", "[é, ü]",
    "{a: 1}", "{a: 1, b: x y}", "{ a : 1 ,b:  2 }", "{a b: c d}", "{a: b:c}", "{a:b: c}",
    "{a: }", "{: a}", "{a}", "{a: 1,}", "{a: 1,, b: 2}", "{-a: -1}", "{a: - b}", "{a: -}",
    "{a: [1, 2]}", "{a: [1, 2] , b: c}", "{a: [1, 2]x}", "{a: []}", "{a: [1, ]}",
    "{a: [1, [2]]}", "{a: [1, 2], b: [3, 4], c: 5}", "{a: 1, b: [x]}", "{a: [1: 2]}",
    "{[a]: 1}", "{a: {b: 1}}", "{'a': 1}", "{a: 'b'}", "{a: 1e7}", "{a: <<}", "{<<: 1}",
    "{a: =}", "{? a: 1}", "{a: b # c}", "{a: b}  # c", "{a: 1} x", "{a: [1, 2]",
    "{a: 1, a: 2}", "{x" + "y" * 1100 + ": 1}", "{a: [" + "1, " * 50 + "2]}",
]


@pytest.mark.parametrize("flow", FLOWS)
def test_flow_lines_read_alike_and_as_pyyaml_reads_them(flow, general):
    for text in (f"mecano: 1\nk: {flow}\n", f"mecano: 1\nk:\n  - {flow}\n",
                 f"materials:\n  m: {flow}\n"):
        both(text, general)
        try:
            mine = reader._compose(text)
        except reader._Bail:
            continue
        theirs = yaml.compose(text, Loader=yaml.SafeLoader)
        assert _tree(mine) == _tree(theirs, yaml.constructor.SafeConstructor()), text


@pytest.mark.parametrize("depth", [57, 58, 59, 60])
@pytest.mark.parametrize("flow", ["[1, 2]", "{a: 1}", "{a: [1, 2]}"])
def test_nesting_limit_reads_alike(depth, flow, general):
    text = "".join("  " * i + f"k{i}:\n" for i in range(depth)) + "  " * depth + f"x: {flow}\n"
    both(text, general)


# ----------------------------------------------------------------------------------------------
# geometry at the tolerances (numpy's norms decide there)
# ----------------------------------------------------------------------------------------------

def _one_beam(nodes: str, beam: str) -> str:
    return (HEAD + "nodes:\n" + nodes + "beams:\n  b: {section: tube, from: a, to: c"
            + beam + "}\nsupports:\n  a: clamp\n")


_FACTORS = [1 - 1e-6, 1 - 1e-9, 1 - 1e-13, 1.0, 1 + 1e-13, 1 + 1e-9, 1 + 1e-6, 1 + 1e-3]


@pytest.mark.parametrize("f", _FACTORS)
def test_zero_length_at_the_tolerance(f, general):
    # the model size is ~1e6 (node far): a beam shorter than 1e-12 * size has zero length
    far = "  far: [1.0e6, 0, 0]\n"
    length = parse.ZERO_LENGTH_TOL * 1.0e6 * f
    both(_one_beam(far + f"  a: [0, 0, 0]\n  c: [{length!r}, 0, 0]\n", ""), general)


@pytest.mark.parametrize("f", _FACTORS)
def test_orientation_near_parallel_at_the_tolerance(f, general):
    eps = parse.PARALLEL_TOL * f          # |o x t| / |o| ~ eps for o = (1, eps, 0)
    o = f"[1.0, {eps / math.sqrt(1 - eps * eps)!r}, 0.0]"
    both(_one_beam("  a: [0, 0, 0]\n  c: [3.0, 0, 0]\n", f", orientation: {o}"), general)


@pytest.mark.parametrize("f", _FACTORS)
def test_arc_radii_at_the_tolerance(f, general):
    # radii r_a = 1, r_b = 1 + d: the center is refused when d > 1e-4 * max(r_a, r_b)
    d = parse.ARC_RADIUS_RTOL * f / (1 - parse.ARC_RADIUS_RTOL * f)
    nodes = f"  a: [1.0, 0, 0]\n  c: [0, {1 + d!r}, 0]\n"
    both(_one_beam(nodes, ", elements: 3, arc: {center: [0, 0, 0]}"), general)


@pytest.mark.parametrize("f", _FACTORS)
def test_arc_collinear_at_the_tolerance(f, general):
    # |r_a x r_b| = sin(angle) r_a r_b: refused when sin(angle) <= 1e-6
    s = parse.PARALLEL_TOL * f
    nodes = f"  a: [1.0, 0, 0]\n  c: [{-math.sqrt(1 - s * s)!r}, {s!r}, 0]\n"
    both(_one_beam(nodes, ", arc: {center: [0, 0, 0]}, orientation: [0, 0, 1]"), general)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")   # numpy's norms
@pytest.mark.parametrize("big", ["1.0e+69", "1.0e+71", "1.0e-69", "1.0e-71", "1.0e+300"])
def test_extreme_coordinates_read_alike(big, general):
    nodes = f"  a: [0, 0, 0]\n  c: [{big}, {big}, 0]\n"
    both(_one_beam(nodes, f", orientation: [{big}, 0, {big}]"), general)
    both(_one_beam(nodes, ", arc: {center: [" + big + ", 0, 0]}"), general)


# ----------------------------------------------------------------------------------------------
# the collector
# ----------------------------------------------------------------------------------------------

def test_the_cyclic_collector_is_left_as_it_was():
    good, bad = truss(3), truss(3, {"beams/m0": "  m0: {section: x, from: n0_0, to: n1_0}\n"})
    assert gc.isenabled()
    parse.loads_deck(good)
    with pytest.raises(DeckError):
        parse.loads_deck(bad)
    assert gc.isenabled()
    gc.disable()
    try:
        parse.loads_deck(good)
        with pytest.raises(DeckError):
            parse.loads_deck(bad)
        assert not gc.isenabled()
    finally:
        gc.enable()
