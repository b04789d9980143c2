"""The PyYAML-free deck reader (mecano_py/deck/reader.py) against PyYAML's SafeLoader.

Whenever ``reader.compose`` gives a tree it must be PyYAML's pure-Python SafeLoader tree
(tag, value, style, flow style, 0-based start line of every node, and each scalar's value
as SafeConstructor builds it), and ``loads_deck`` must give the same Deck -- or the same
DeckError message and line -- as the PyYAML path (forced by patching
``parse._compose_plain``). The cases: every deck of inputs/, every ```yaml block of docs/
and README.md, mutated decks (tests/robustness/deck_mutations.py, the fuzz tests' dumps)
and text mutations made here (indentation, comments, quotes, the scalars YAML 1.1 resolves
in surprising ways, each also alone as a value, a key and a flow item). In the suite ~2000
texts are checked (11 decks, 24 doc blocks, 1000 text mutations, 120 fuzz dumps, 172 traps
in 5 places, the edge cases); ``python tests/unit/test_deck_reader.py N`` checks N text
mutations and N/4 fuzz dumps outside it (run before landing: 10 000 and 20 000 more, with
other seeds, all agreeing; ~60 % of them taken by the reader). Any exception but the
reader's own bail is a failure too (``reader._compose`` is called directly).

Size threshold (reader.MAX_CHARS, ``python tests/unit/test_deck_reader.py --crossover``,
decks of n bend45 bends): the reader composes as fast as libyaml (0.13 ms each at 1k
characters, 17 vs 19 ms at 75k), loads_deck is then faster (no SafeConstructor; 0.7 vs
1.3 ms for bend45.yaml) and ``import yaml`` (13-20 ms cold) is saved: no crossover in deck
sizes, so only texts over 200 M characters (longer than any deck file read) go to PyYAML.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from mecano_py.deck import parse, reader
from mecano_py.errors import DeckError

ROOT = Path(__file__).resolve().parents[2]
DECKS = sorted((ROOT / "inputs").glob("*.yaml"))
BEND = ROOT / "inputs" / "bend45.yaml"


def _doc_blocks() -> list[tuple[str, str]]:
    out = []
    for md in sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]:
        text = md.read_text(encoding="utf-8")
        for k, m in enumerate(re.finditer(r"```yaml\n(.*?)```", text, re.S)):
            out.append((f"{md.name}#{k}", m.group(1)))
    return out


DOC_BLOCKS = _doc_blocks()


# ----------------------------------------------------------------------------------------------
# comparison helpers
# ----------------------------------------------------------------------------------------------

def _value_key(v):
    """A comparable form of a constructed scalar (NaN equal to NaN, -0.0 apart from 0.0)."""
    if isinstance(v, float):
        return ("float", repr(v))
    return (type(v).__name__, v)


def _tree(node, ctor=None):
    """The parts of a node tree parse.py reads; ``ctor`` constructs PyYAML's scalars."""
    if node.id == "scalar":
        value = node.pyvalue if ctor is None else ctor.construct_object(node)
        return ("S", node.tag, node.value, node.style or None, node.start_mark.line,
                _value_key(value))
    if node.id == "mapping":
        return ("M", node.tag, node.start_mark.line, bool(node.flow_style),
                tuple((_tree(k, ctor), _tree(v, ctor)) for k, v in node.value))
    return ("L", node.tag, node.start_mark.line, bool(node.flow_style),
            tuple(_tree(c, ctor) for c in node.value))


def _plain(obj, depth=0):
    """Deck parts as plain comparable data (dataclasses, arrays, functions by their state)."""
    if depth > 40:
        return repr(type(obj))
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return (type(obj).__name__, {f.name: _plain(getattr(obj, f.name), depth + 1)
                                     for f in dataclasses.fields(obj)})
    if isinstance(obj, dict):
        return {str(k): _plain(v, depth + 1) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v, depth + 1) for v in obj]
    if hasattr(obj, "tolist") and hasattr(obj, "dtype"):
        return _plain(obj.tolist(), depth + 1)
    if isinstance(obj, float):
        return repr(obj)
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if callable(obj) and not hasattr(obj, "__dict__"):
        return repr(type(obj))
    if hasattr(obj, "__dict__"):
        return (type(obj).__name__, {k: _plain(v, depth + 1) for k, v in vars(obj).items()
                                     if not callable(v) or hasattr(v, "__dict__")})
    return repr(type(obj))


def _outcome(text: str):
    try:
        deck = parse.loads_deck(text, source="deck.yaml")
    except DeckError as err:
        return ("DeckError", type(err).__name__, str(err), err.line)
    return ("Deck", _plain(dataclasses.replace(deck, text="")))


def _pyyaml_outcome(text: str):
    saved = parse._compose_plain
    parse._compose_plain = lambda text: None
    try:
        return _outcome(text)
    finally:
        parse._compose_plain = saved


def check_text(text: str, *, deck: bool = True) -> bool:
    """Check one text; True if the reader took it. AssertionError on any disagreement."""
    try:
        mine = reader._compose(text)
    except reader._Bail:
        assert reader.compose(text) is None
        return False
    assert (reader.compose(text) is not None) == (len(text) <= reader.MAX_CHARS)
    try:
        theirs = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as err:        # the reader took a text PyYAML refuses
        raise AssertionError(f"PyYAML refuses a text the reader took: {err}\n{text}") from None
    assert theirs is not None and theirs.id == "mapping"
    ctor = yaml.constructor.SafeConstructor()
    assert _tree(mine) == _tree(theirs, ctor), text
    if deck:
        assert _outcome(text) == _pyyaml_outcome(text), text
    return True


# ----------------------------------------------------------------------------------------------
# text mutations
# ----------------------------------------------------------------------------------------------

#: scalars that YAML 1.1 resolves in surprising ways, and texts outside the subset
TRAPS = [
    "010", "0x1F", "0b101", "0o17", "1_000", "1:20", "190:20:30.15", "-1_0", "0:30", "00",
    "yes", "no", "on", "off", "y", "n", "Y", "N", "Yes", "NO", "On", "OFF", "True", "TRUE",
    "tRue", "nULL", "Null", "NULL", "null", "~", "~x", "", ".inf", "-.Inf", "+.INF", ".nan",
    ".NaN", "-.nan", "1e7", "1.0e7", "1.0e+7", "1.0E-7", "1e-8", "1.e5", "1e400", "1.0e+400",
    "2020-01-01", "2001-12-14t21:59:43.10-05:00", "2001-12-14 21:59:43.10 -5", "=", "<<",
    "+5", "-0", "-0.0", "0.", ".5", "-.5", "+.5", "1.5.2", "._5", "1__", "12345678901234567890",
    "'1'", '"1"', "'it''s'", "''", '""', '"a\\"b"', '"a\\tb"', "'a #b'", "a #b", "a#b",
    "a: b", "a:b", "a :b", "&a 1", "*a", "!!str 1", "!x 1", "|", ">", "|-\n  x", "- x", "-",
    "-x", "? x", "?x", ":x", "[1, 2", "{a: 1", "[1,, 2]", "[1, 2,]", "{a}", "{a: }", "[a: 1]",
    "{'a':1}", "{\"a\": 1}", "`x`", "@x", "%x", "ü", "a\u2028b", "a\tb", "a\rb", "\ufeffx",
    "a\x85b", "[]", "{}", "[[]]", "{a: [1, {b: 2}]}", "[-, 1]", "[a b, c]", "[a?b]",
    "[a:b]", "{a:b: 1}", "[a #b]", "{a: 1}#c", "'x'#c", "[1]  # c", "x  ", "a, b", "a,b",
    "[a, 'b, c']", "{a: 'x: y'}", "tip # the tip", "1 2", "- - x", "{? a: 1}", "[&a 1]",
    "[*a]", "{<<: {a: 1}}", "\"multi\n  line\"", "'multi\n  line'", "plain\n  continued",
    "1.5e+10", ".5e7", "-.5e-3", "+1e5", "1e", "1.e", "1.0e5e5", "1.0e+", "e5", "+", "-", "--1",
    "0.0.0", "٣", "1.٣", "²", "1e٣", "0e0", "00.5", "+0", "-00", "1.0_0", "1 .5", "1. 5",
    "[", "{", "[ ", "[1, [", "{a: [", "{a: ", "{a", "[1,", "'", '"', "'a", "a'", "\\", "#x",
]

_COMMENTS = ["# comment", "#", "#: x", "# - x: [1", "   # indented"]
_CHARS = [":", "#", " ", "'", '"', "-", "[", "]", "{", "}", ",", "?", "&", "*", "!", "|", ">",
          "\t", "\r", "\ufeff", "\x85", "é", "~", "%", "@", "\\", "\n", "  ", ": ", " #"]


def mutate_text(rng: random.Random, text: str) -> str:
    """A random text edit of a deck: a trap scalar, indentation, comments, characters..."""
    lines = text.split("\n")
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        if not lines:
            lines = [""]
        i = rng.randrange(len(lines))
        line = lines[i]
        kind = rng.randrange(12)
        if kind <= 2:               # replace a value (after ': ' or '- ' or in a flow)
            spots = [m.end() for m in re.finditer(r": |- |\[|, |\{", line)]
            if spots:
                p = rng.choice(spots)
                m = re.match(r"[^,\]}#]*", line[p:])
                q = p + (m.end() if m and rng.random() < 0.7 else 0)
                lines[i] = line[:p] + rng.choice(TRAPS) + line[q:].rstrip()
        elif kind == 3:             # replace a key
            m = re.match(r"( *(?:- )?)([^:]*)(:.*)", line)
            if m:
                lines[i] = m.group(1) + rng.choice(TRAPS) + m.group(3)
        elif kind == 4:             # indent or dedent
            k = rng.choice([1, 2, 3, 4, -1, -2])
            lines[i] = " " * k + line if k > 0 else line[min(-k, len(line) - len(line.lstrip())):]
        elif kind == 5:             # a comment line or a trailing comment
            c = rng.choice(_COMMENTS)
            if rng.random() < 0.5:
                lines.insert(i, " " * rng.randrange(6) + c)
            else:
                lines[i] = line + rng.choice([" ", "  ", ""]) + c
        elif kind == 6:             # a character in
            p = rng.randrange(len(line) + 1)
            lines[i] = line[:p] + rng.choice(_CHARS) + line[p:]
        elif kind == 7:             # a character out
            if line:
                p = rng.randrange(len(line))
                lines[i] = line[:p] + line[p + 1:]
        elif kind == 8:             # duplicate, delete or swap lines
            j = rng.randrange(len(lines))
            op = rng.randrange(3)
            if op == 0:
                lines.insert(i, line)
            elif op == 1:
                del lines[i]
            else:
                lines[i], lines[j] = lines[j], lines[i]
        elif kind == 9:             # quotes around a value
            m = re.match(r"(.*?: )([^#\[{'\"]+?)(\s*(?:#.*)?)$", line)
            if m:
                q = rng.choice(["'", '"'])
                lines[i] = m.group(1) + q + m.group(2) + q + m.group(3)
        elif kind == 10:            # document markers, blank lines
            lines.insert(rng.choice([0, 0, i]), rng.choice(["---", "--- # x", "...", "",
                                                            "   ", "%YAML 1.1", "--- a"]))
        else:                       # spacing around the indicators
            lines[i] = line.replace(rng.choice([": ", "- ", ", "]),
                                    rng.choice([":  ", "-  ", ",", " : ", "-\t", ":"]), 1)
    return "\n".join(lines)


def _mutants(n: int, seed: int) -> list[str]:
    rng = random.Random(seed)
    bases = [p.read_text(encoding="utf-8") for p in DECKS] + [b for _, b in DOC_BLOCKS]
    return [mutate_text(rng, rng.choice(bases)) for _ in range(n)]


def _dumped(n: int, seed: int) -> list[str]:
    """Decks of tests/robustness/deck_mutations.py (trees mutated, then yaml.safe_dump'ed)."""
    sys.path.insert(0, str(ROOT / "tests" / "robustness"))
    try:
        from deck_mutations import mutated_decks
    finally:
        sys.path.pop(0)
    from hypothesis import HealthCheck, given, settings

    out: list[str] = []

    @settings(max_examples=n, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(mutated_decks())
    def collect(drawn):
        out.append(drawn[1])

    random.seed(seed)
    collect()
    return out


# ----------------------------------------------------------------------------------------------
# the decks of the repository
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("path", DECKS, ids=lambda p: p.name)
def test_every_input_deck_is_read_without_pyyaml_and_equals_its_tree(path):
    text = path.read_text(encoding="utf-8")
    assert len(text) <= reader.MAX_CHARS
    assert check_text(text), "the reader must take every deck of inputs/"


def test_the_doc_deck_blocks_agree_and_most_are_taken():
    taken = [name for name, text in DOC_BLOCKS if check_text(text)]
    assert len(DOC_BLOCKS) >= 20
    # the docs show anchors and merge keys in a few blocks (PyYAML reads those)
    assert len(taken) >= 0.7 * len(DOC_BLOCKS), taken


def test_text_mutations_agree_with_pyyaml():
    texts = _mutants(1000, seed=5)
    taken = sum(check_text(t, deck=(k % 3 == 0)) for k, t in enumerate(texts))
    # the mutations keep many texts inside the subset, and put many outside it
    assert 0.2 * len(texts) < taken < 0.9 * len(texts), taken


def test_fuzz_mutated_decks_agree_with_pyyaml():
    texts = _dumped(120, seed=0)
    taken = sum(check_text(t) for t in texts)
    assert taken > 0.3 * len(texts), taken


# ----------------------------------------------------------------------------------------------
# the traps: exact agreement or None, one by one
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("scalar", TRAPS)
def test_each_trap_as_a_value_a_key_and_a_flow_item(scalar):
    for text in (f"mecano: 1\ntitle: {scalar}\n", f"mecano: 1\n{scalar}: 1\n",
                 f"mecano: 1\nnodes:\n  a: [{scalar}, 0, 0]\n",
                 f"mecano: 1\nx: {{k: {scalar}}}\n", f"mecano: 1\nloads:\n  - {scalar}\n"):
        check_text(text)


@pytest.mark.parametrize("text, expected", [
    ("a: 010\n", None), ("a: 0x1F\n", None), ("a: 1_000\n", None), ("a: 1:20\n", None),
    ("a: 2020-01-01\n", None), ("a: =\n", None), ("<<: {b: 1}\n", None),
    ("a: &x 1\nb: *x\n", None), ("a: !!str 1\n", None), ("a: |\n  x\n", None),
    ("a: >\n  x\n", None), ("a: b\n  c\n", None), ("a: 'b\n  c'\n", None),
    ("a:\n\tb: 1\n", None), ("\ufeffa: 1\n", None), ("a: 1\r\n", None), ("? a\n: 1\n", None),
    ("%YAML 1.1\n---\na: 1\n", None), ("a: 1\n---\nb: 2\n", None), ("a: 1\n...\n", None),
    ("- a\n", None), ("a\n", None), ("", None), ("# only a comment\n", None),
    ("a: [1,\n  2]\n", None), ("a: \"x\\ty\"\n", None), ("a: 1\na: 2\n", {"a": 2}),
    ("a: yes\nb: Off\nc: y\nd: ~\ne:\nf: null\ng: Null\n",
     {"a": True, "b": False, "c": "y", "d": None, "e": None, "f": None, "g": None}),
    ("a: 1e7\nb: 1.0e7\nc: 1.0e+7\nd: '1'\ne: -0\nf: .5\ng: -.inf\nh: .NaN\n",
     {"a": "1e7", "b": "1.0e7", "c": 1.0e7, "d": "1", "e": 0, "f": 0.5, "g": -math.inf,
      "h": "nan"}),
    ("---\na: 'it''s' # c\nb: [x, {y: 2}]\n", {"a": "it's", "b": ["x", {"y": 2}]}),
])
def test_subset_edges(text, expected):
    tree = reader.compose(text)
    if expected is None:
        assert tree is None
        return
    assert tree is not None and check_text(text, deck=False)

    def value(node):
        if node.id == "scalar":
            v = node.pyvalue
            return "nan" if isinstance(v, float) and math.isnan(v) else v
        if node.id == "sequence":
            return [value(c) for c in node.value]
        return {value(k): value(v) for k, v in node.value}

    assert value(tree) == expected


def test_reader_nodes_pass_the_kind_checks_of_both_trees():
    from yaml import nodes

    y = yaml.compose("a: [1]\n", Loader=yaml.SafeLoader)
    r = reader.compose("a: [1]\n")
    for tree in (y, r):
        assert isinstance(tree, reader.MappingNode) and isinstance(tree, reader.Node)
        key, seq = tree.value[0]
        assert isinstance(key, reader.ScalarNode) and not isinstance(key, reader.MappingNode)
        assert isinstance(seq, reader.SequenceNode) and not isinstance(seq, reader.ScalarNode)
    assert not isinstance(r, nodes.MappingNode) and not isinstance(None, reader.Node)


def test_a_long_text_goes_to_pyyaml(monkeypatch):
    monkeypatch.setattr(reader, "MAX_CHARS", 1000)   # the real one: 200 M characters
    text = "mecano: 1\ntitle: " + "x" * reader.MAX_CHARS + "\n"
    assert reader._compose(text) is not None and reader.compose(text) is None


def test_a_deck_of_many_nodes_is_read_here(tmp_path):
    """A generated deck of 5000 nodes (~160k characters, a flow sequence each): read by this
    reader, as PyYAML reads it. Before, texts over 100k characters went to libyaml, which
    parse.py keeps to texts with few brackets: this one went to the pure-Python loader."""
    lines = ["mecano: 1", "materials: {steel: {E: 2.1e11, nu: 0.3}}",
             "sections: {s: {material: steel, circle: {diameter: 0.02}}}", "nodes:"]
    lines += [f"  n{i}: [{i * 0.001:.6f}, 0.0, {(i % 7) * 0.5}]" for i in range(5000)]
    lines += ["beams:", "  b: {section: s, from: n0, to: n4999, elements: 4, "
              "orientation: [0, 0, 1]}", "supports: {n0: clamp}",
              "analysis: {type: static, steps: 1}"]
    text = "\n".join(lines) + "\n"
    assert len(text) > 100_000
    assert reader.compose(text) is not None
    assert check_text(text)     # the same tree as PyYAML's SafeLoader


def test_deck_errors_are_the_same_on_both_paths():
    # valid YAML, invalid decks: the same message and line either way
    base = BEND.read_text(encoding="utf-8")
    for old, new in (("elements: 8", "elements: eight"), ("steps: 6", "steps: 0"),
                     ("to: tip", "to: tipp"), ("nu: 0.0", "nu: 0.0, nu: 1"),
                     ("type: static", "type: statik"), ("root: clamp", "root: [clamp]"),
                     ("  steel: {E: 1.0e7, nu: 0.0}", "  steel: {E: 1.0e7, nu: 0.0}\n"
                      "  steel: {E: 2.0e7, nu: 0.0}")):
        text = base.replace(old, new)
        assert text != base and reader.compose(text) is not None, old
        outcome = _outcome(text)
        assert outcome[0] == "DeckError" and outcome == _pyyaml_outcome(text), outcome


# ----------------------------------------------------------------------------------------------
# the run path: no PyYAML for an ordinary deck
# ----------------------------------------------------------------------------------------------

def _run(tmp_path: Path, args: list[str]) -> dict:
    code = ("import json, sys\nfrom mecano_py.cli import main\n"
            f"sys.argv = ['mecano', *{args!r}]\n"
            "try:\n    main()\nexcept SystemExit as exc:\n    code = exc.code\nelse:\n"
            "    code = 0\n"
            "print('REPORT ' + json.dumps({'code': code, 'yaml': 'yaml' in sys.modules}))")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    line = [x for x in done.stdout.splitlines() if x.startswith("REPORT ")][-1]
    return json.loads(line[len("REPORT "):])


def test_a_run_leaves_pyyaml_unimported_unless_the_deck_or_set_needs_it(tmp_path):
    out = str(tmp_path / "x.h5")
    assert _run(tmp_path, ["run", str(BEND), "-q", "-o", out]) == {"code": 0, "yaml": False}
    assert _run(tmp_path, ["run", str(BEND), "-q", "-o", out, "--set", "analysis.steps=3"]) \
        == {"code": 0, "yaml": True}
    anchored = tmp_path / "anchored.yaml"
    anchored.write_text(BEND.read_text(encoding="utf-8").replace(
        "  steel: {E: 1.0e7, nu: 0.0}", "  steel: &s {E: 1.0e7, nu: 0.0}\n  other: *s"),
        encoding="utf-8")
    assert _run(tmp_path, ["run", str(anchored), "-q", "-o", out]) == {"code": 0, "yaml": True}


# ----------------------------------------------------------------------------------------------
# outside the suite: many cases, and the size crossover
# ----------------------------------------------------------------------------------------------

def _big_deck(n: int) -> str:
    """bend45.yaml with ``n`` bends (own nodes, supports and loads): a valid deck of ~n kB."""
    text = BEND.read_text(encoding="utf-8")
    head, rest = text.split("nodes:\n")
    out = [head, "nodes:\n"]
    out += [f"  root{k}: [{k}, 0, 0]\n  tip{k}: [{k + 29.289321881345245}, 70.71067811865476, 0]\n"
            for k in range(n)]
    out.append("\nbeams:\n")
    out += [f"  bend{k}:\n    section: unit-square\n    from: root{k}\n    to: tip{k}\n"
            f"    elements: 8\n    arc: {{center: [{k + 100}, 0, 0]}}\n"
            f"    orientation: [0, 0, 1]\n" for k in range(n)]
    out.append("\nsupports:\n")
    out += [f"  root{k}: clamp\n" for k in range(n)]
    out.append("\nloads:\n")
    out += [f"  - {{node: tip{k}, force: [0, 0, 600]}}      # dead load\n" for k in range(n)]
    out.append("\nanalysis:" + rest.split("analysis:")[1])
    return "".join(out)


def _crossover() -> None:
    """loads_deck with the reader against the PyYAML path (libyaml), decks of growing size;
    the cost of ``import yaml`` in a fresh interpreter is printed first."""
    import timeit

    code = "import time; t = time.perf_counter(); import yaml; print(time.perf_counter() - t)"
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    runs = sorted(float(subprocess.run([sys.executable, "-c", code], env=env,
                                       capture_output=True, text=True).stdout)
                  for _ in range(11))
    print(f"import yaml: {runs[5] * 1e3:.1f} ms (median of 11)")

    def pyyaml(text):
        return lambda: _pyyaml_load(text)

    for n in (1, 4, 16, 64, 256):
        text = _big_deck(n)
        assert reader.compose(text) is not None or len(text) > reader.MAX_CHARS
        assert reader._compose(text) is not None
        t_c = min(timeit.repeat(lambda t=text: reader._compose(t), number=10, repeat=5)) / 10
        t_r = min(timeit.repeat(lambda t=text: _reader_load(t), number=10, repeat=5)) / 10
        t_y = min(timeit.repeat(pyyaml(text), number=10, repeat=5)) / 10
        t_l = min(timeit.repeat(lambda t=text: yaml.compose(t, Loader=yaml.CSafeLoader),
                                number=10, repeat=5)) / 10
        print(f"{len(text):7d} chars: compose reader {t_c * 1e3:6.2f} ms libyaml "
              f"{t_l * 1e3:6.2f} ms; loads_deck reader {t_r * 1e3:6.2f} ms, "
              f"PyYAML {t_y * 1e3:6.2f} ms")


def _reader_load(text: str):
    saved = parse._compose_plain
    parse._compose_plain = reader._compose          # no size limit
    try:
        return parse.loads_deck(text)
    finally:
        parse._compose_plain = saved


def _pyyaml_load(text: str):
    saved = parse._compose_plain
    parse._compose_plain = lambda text: None
    try:
        return parse.loads_deck(text)
    finally:
        parse._compose_plain = saved


if __name__ == "__main__":
    if sys.argv[1:] == ["--crossover"]:
        _crossover()
        raise SystemExit(0)
    n = int(sys.argv[1]) if sys.argv[1:] else 2000
    texts = _mutants(n, seed=1234) + _dumped(n // 4, seed=1)
    taken = sum(check_text(t, deck=(k % 2 == 0)) for k, t in enumerate(texts))
    print(f"{len(texts)} cases, {taken} taken by the reader, all agree with PyYAML")
