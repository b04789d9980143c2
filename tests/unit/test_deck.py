"""Deck parsing: a valid deck gives the expected typed values; bad decks give located errors."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest

from mecano_py.deck import (
    DistributedLoad,
    GravityLoad,
    NodalLoad,
    load_deck,
    loads_deck,
)
from mecano_py.deck.parse import rectangle_torsion_constant
from mecano_py.errors import DeckError
from mecano_py.functions import TimeFunction

BEND = """\
mecano: 1                       # deck format version
title: Cantilever 45-degree bend

materials:
  steel: {E: 1.0e7, nu: 0.0, density: 0.0}

sections:
  unit-square:
    material: steel
    rectangle: {width: 1.0, height: 1.0}
  tuned:
    stiffness: {EA: 1.0e7, GA2: 4.2e6, GA3: 4.2e6, GJ: 7.0e5, EI2: 8.3e5, EI3: 8.3e5}
    inertia: {mass: 0.0, J2: 0.0, J3: 0.0}

nodes:
  root: [0, 0, 0]
  tip:  [29.289, 70.711, 0]

beams:
  bend:
    section: unit-square
    from: root
    to: tip
    elements: 8
    arc: {center: [100, 0, 0]}
    orientation: [0, 0, 1]

supports:
  root: clamp

functions:
  ramp:  {table: [[0, 0], [1, 1]]}
  spin:  {expression: "omega * t - sin(omega * t) / omega", constants: {omega: 6.28}}
  spinup:
    piecewise:
      - {until: 15, expression: "ws/Ts * (t^2/2 + (Ts/(2*pi))^2 * (cos(2*pi*t/Ts) - 1))"}
      - {expression: "ws * (t - Ts/2)"}
    constants: {ws: 4, Ts: 15}

loads:
  - {node: tip, force: [0, 0, 600], function: ramp}
  - {node: tip, moment: [0, 0, 5], frame: body, function: ramp}
  - {beam: bend, distributed_force: [0, 0, -1.0]}
  - {gravity: [0, 0, -9.81]}

analysis:
  type: static
  steps: 6
  tolerance: 1.0e-8

output:
  file: bend45.h5
"""

# a small valid deck that the error cases edit
SMALL = """\
materials:
  steel: {E: 200.0e9, nu: 0.3, density: 7850}
sections:
  sq:
    material: steel
    rectangle: {width: 0.01, height: 0.01}
nodes:
  root: [0, 0, 0]
  tip: [1, 0, 0]
beams:
  arm: {section: sq, from: root, to: tip, elements: 4}
supports:
  root: clamp
loads:
  - {node: tip, force: [0, 0, -10]}
"""


def write(tmp_path: Path, text: str, name: str = "deck.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def marked_line(text: str) -> int:
    """1-based number of the line carrying the `#<` marker."""
    lines = textwrap.dedent(text).splitlines()
    return next(i for i, line in enumerate(lines, 1) if "#<" in line)


def deck_error(tmp_path: Path, text: str) -> DeckError:
    path = write(tmp_path, text)
    with pytest.raises(DeckError) as info:
        load_deck(path)
    return info.value


# ---------------------------------------------------------------------------------------------
# valid decks
# ---------------------------------------------------------------------------------------------

def test_bend_deck_parses_to_expected_values(tmp_path: Path) -> None:
    path = write(tmp_path, BEND, "bend45.yaml")
    deck = load_deck(path)
    assert deck.path == str(path)
    assert deck.text == BEND
    assert deck.version == 1
    assert deck.title == "Cantilever 45-degree bend"

    steel = deck.materials["steel"]
    assert (steel.E, steel.nu, steel.G, steel.density) == (1.0e7, 0.0, 5.0e6, 0.0)

    sq = deck.sections["unit-square"]
    assert sq.shape == "rectangle"
    g = sq.geometry
    assert g["A"] == 1.0
    assert g["I2"] == pytest.approx(1 / 12) and g["I3"] == pytest.approx(1 / 12)
    assert g["J"] == pytest.approx(0.140577, abs=1e-6)
    assert g["k"] == pytest.approx(5 / 6)
    assert g["As2"] == g["As3"] == pytest.approx(5 / 6)
    assert sq.EA == 1.0e7
    assert sq.GA2 == pytest.approx(5.0e6 * 5 / 6)
    assert sq.GJ == pytest.approx(5.0e6 * 0.140577, rel=1e-5)
    assert sq.EI2 == pytest.approx(1.0e7 / 12) and sq.EI3 == pytest.approx(1.0e7 / 12)
    assert sq.mass == 0.0

    tuned = deck.sections["tuned"]
    assert tuned.shape == "resultants"
    assert tuned.stiffness == (1.0e7, 4.2e6, 4.2e6, 7.0e5, 8.3e5, 8.3e5)
    assert (tuned.mass, tuned.J2, tuned.J3) == (0.0, 0.0, 0.0)

    assert deck.nodes["tip"].x == (29.289, 70.711, 0.0)
    assert deck.nodes["root"].line == 16
    bend = deck.beams["bend"]
    assert (bend.section, bend.start, bend.end, bend.elements) == ("unit-square", "root", "tip",
                                                                   8)
    assert bend.arc_center == (100.0, 0.0, 0.0)
    assert bend.orientation == (0.0, 0.0, 1.0)
    assert bend.formulation == "objective"
    assert bend.line == 20

    assert deck.supports["root"].dofs == ("x", "y", "z", "rx", "ry", "rz")

    assert set(deck.functions) == {"ramp", "spin", "spinup"}
    assert all(isinstance(f, TimeFunction) for f in deck.functions.values())
    assert deck.functions["ramp"](0.5) == 0.5
    assert deck.functions["spinup"](15.0) == pytest.approx(30.0)
    assert deck.functions["spin"].rate(0.0) == pytest.approx(6.28 - 1.0)

    force, moment, dist, grav = deck.loads
    assert isinstance(force, NodalLoad) and force.kind == "force"
    assert (force.node, force.vector, force.frame, force.function) == \
        ("tip", (0.0, 0.0, 600.0), "global", "ramp")
    assert isinstance(moment, NodalLoad) and (moment.kind, moment.frame) == ("moment", "body")
    assert isinstance(dist, DistributedLoad) and dist.beam == "bend" and dist.function is None
    assert isinstance(grav, GravityLoad) and grav.vector == (0.0, 0.0, -9.81)
    assert force.line == 41

    a = deck.analysis
    assert (a.type, a.steps, a.times, a.end, a.tolerance) == ("static", 6, None, 1.0, 1e-8)
    assert (a.max_iterations, a.max_cuts, a.line_search) == (25, 10, True)
    assert deck.output.file == "bend45.h5"


def test_loads_deck_from_text_and_defaults() -> None:
    deck = loads_deck(SMALL)
    assert deck.path is None and deck.text == SMALL and deck.title == ""
    steel = deck.materials["steel"]
    assert steel.G == pytest.approx(200e9 / 2.6)
    sq = deck.sections["sq"]
    assert sq.mass == pytest.approx(7850 * 1e-4)
    assert sq.J2 == pytest.approx(7850 * 1e-8 / 12)
    assert sq.geometry["k"] == pytest.approx(10 * 1.3 / (12 + 3.3))
    assert deck.analysis.steps == 1 and deck.output.file is None
    assert deck.loads[0].function is None  # type: ignore[union-attr]


def test_square_section_nu0() -> None:
    deck = loads_deck("""
materials: {m: {E: 1.0, nu: 0}}
sections: {s: {material: m, rectangle: {width: 1, height: 1}}}
""")
    g = deck.sections["s"].geometry
    assert g["A"] == 1.0
    assert g["I2"] == pytest.approx(1 / 12) and g["I3"] == pytest.approx(1 / 12)
    assert g["J"] == pytest.approx(0.1406, abs=5e-5)
    assert g["k"] == pytest.approx(5 / 6)


def test_rectangle_torsion_series() -> None:
    assert rectangle_torsion_constant(1, 1) == pytest.approx(0.140577014955, rel=1e-10)
    # tables (Timoshenko & Goodier): beta a b^3 with beta = 0.229 (a/b = 2), 0.263 (a/b = 3)
    assert rectangle_torsion_constant(2, 1) == pytest.approx(0.2287 * 2, abs=2e-4)
    assert rectangle_torsion_constant(1, 3) == pytest.approx(0.2633 * 3, abs=1e-3)
    # thin strip: a b^3 / 3 (1 - 0.630 b / a)
    assert rectangle_torsion_constant(100, 1) == pytest.approx(100 / 3 * (1 - 0.6302 / 100),
                                                                rel=1e-5)


def test_circle_tube_and_overrides() -> None:
    deck = loads_deck("""
materials: {m: {E: 2.6, nu: 0.3, density: 2}, g: {E: 2.4, G: 1.0}}
sections:
  c1: {material: m, circle: {diameter: 2}}
  c2: {material: m, circle: {radius: 1}}
  t1: {material: m, tube: {outer_diameter: 2, inner_diameter: 1}}
  t2: {material: m, tube: {outer_radius: 1, thickness: 0.5}}
  t3: {material: m, tube: {outer_radius: 1, inner_radius: 0}}
  o: {material: g, rectangle: {width: 2, height: 1}, shear_factor: 1.0, torsion_constant: 0.5}
""")
    s = deck.sections
    pi = math.pi
    assert s["c1"].geometry == s["c2"].geometry
    g = s["c1"].geometry
    assert g["A"] == pytest.approx(pi) and g["I2"] == pytest.approx(pi / 4)
    assert g["J"] == pytest.approx(pi / 2)
    assert g["k"] == pytest.approx(6 * 1.3 / (7 + 1.8))
    assert s["c1"].GJ == pytest.approx(1.0 * pi / 2)          # G = 2.6 / 2.6
    assert s["c1"].mass == pytest.approx(2 * pi)
    assert s["t1"].geometry == s["t2"].geometry
    t = s["t1"].geometry
    assert t["A"] == pytest.approx(pi * 0.75)
    assert t["I3"] == pytest.approx(pi * (1 - 0.5**4) / 4)
    assert t["J"] == pytest.approx(pi * (1 - 0.5**4) / 2)
    m2 = 0.25
    assert t["k"] == pytest.approx(6 * 1.3 * (1 + m2) ** 2
                                   / ((7 + 1.8) * (1 + m2) ** 2 + (20 + 3.6) * m2))
    assert s["t3"].geometry["k"] == pytest.approx(g["k"])      # solid limit of the tube
    o = s["o"]
    assert deck.materials["g"].nu == pytest.approx(0.2)        # E/(2G) - 1
    assert o.geometry["k"] == 1.0 and o.GA2 == pytest.approx(1.0 * 2.0)
    assert o.GJ == pytest.approx(0.5)
    assert o.EI2 == pytest.approx(2.4 * 2 / 12) and o.EI3 == pytest.approx(2.4 * 8 / 12)


def test_material_with_G_overrides_nu() -> None:
    deck = loads_deck("materials: {m: {E: 2.4, G: 1.0, nu: 0.3}}")
    assert deck.materials["m"].nu == pytest.approx(0.2)
    assert deck.materials["m"].G == 1.0


def test_supports_generated_nodes_inline_functions_and_analysis_times() -> None:
    deck = loads_deck(SMALL.replace("  root: clamp", "  root: clamp\n  arm.2: [z, x]\n"
                                    "  tip: pinned").replace(
        "  - {node: tip, force: [0, 0, -10]}",
        "  - {node: arm.3, force: [0, 0, -10], function: {ramp: {end: 2}}}\n"
        "  - {node: tip, moment: [1e3, 0, 0], frame: body, function: {constant: 1}}")
        + "analysis: {times: [0.5, 1, 2.5], tolerance: 1e-6, line_search: false}\n")
    assert deck.supports["arm.2"].dofs == ("x", "z")
    assert deck.supports["tip"].dofs == ("x", "y", "z")
    assert deck.loads[0].function == "loads[0]"  # type: ignore[union-attr]
    assert deck.functions["loads[0]"](1.0) == 0.5
    assert deck.loads[1].vector == (1000.0, 0.0, 0.0)  # `1e3` is a number, not a string
    a = deck.analysis
    assert a.times == (0.5, 1.0, 2.5) and a.steps == 3 and a.end == 2.5
    assert a.tolerance == 1e-6 and a.line_search is False


def test_integer_names_and_merge_keys() -> None:
    deck = loads_deck("""
materials:
  base: &base {E: 1.0, nu: 0.25}
  soft: {<<: *base, E: 0.5}
nodes: {1: [0, 0, 0], 2: [0, 0, 1]}
sections: {s: {material: soft, circle: {radius: 0.1}}}
beams: {b: {section: s, from: 1, to: 2, orientation: [1, 0, 0]}}
""")
    assert deck.materials["soft"].E == 0.5 and deck.materials["soft"].nu == 0.25
    assert deck.beams["b"].start == "1"


# ---------------------------------------------------------------------------------------------
# errors: file, line, entity path and key
# ---------------------------------------------------------------------------------------------

ERROR_CASES = {
    "unknown node in a beam": (
        SMALL.replace("  arm: {section: sq, from: root, to: tip, elements: 4}",
                      "  arm:\n    section: sq\n    from: B7   #<\n    to: tip"),
        "beams.arm.from", "unknown node `B7`; known: root, tip"),
    "unknown section": (
        SMALL.replace("{section: sq,", "{section: square,").replace(
            "elements: 4}", "elements: 4}  #<"),
        "beams.arm.section", "unknown section `square`"),
    "negative E": (
        SMALL.replace("  steel: {E: 200.0e9,", "  steel: {E: -1,  #<\n         "),
        "materials.steel.E", "must be > 0, got -1"),
    "zero-length beam": (
        SMALL.replace("  tip: [1, 0, 0]", "  tip: [0, 0, 0]").replace(
            "to: tip, elements: 4}", "to: tip, elements: 4}  #<"),
        "beams.arm.to", "zero-length beam"),
    "YAML syntax error": (
        SMALL.replace("  tip: [1, 0, 0]", "  tip: [1, 0, 0]]  #<"),
        None, "YAML syntax error"),
    "unclosed bracket": (
        SMALL.replace("  tip: [1, 0, 0]", "  tip: [1, 0, 0").replace("beams:", "beams:  #<"),
        None, "(while parsing a flow sequence started on line 9)"),
    "unknown key in an entity": (
        SMALL.replace("{E: 200.0e9, nu: 0.3, density: 7850}",
                      "\n    E: 200.0e9\n    rho: 7850  #<"),
        "materials.steel", "unknown key `rho`"),
    "unknown top-level key": (
        SMALL + "node:   #<\n  a: [0, 0, 0]\n",
        None, "unknown key `node` (did you mean `nodes`?); valid: mecano, title"),
    "vector of the wrong length": (
        SMALL.replace("  tip: [1, 0, 0]", "  tip: [1, 0]  #<"),
        "nodes.tip", "expected 3 numbers, got 2"),
    "duplicate key": (
        SMALL.replace("  tip: [1, 0, 0]", "  tip: [1, 0, 0]\n  tip: [2, 0, 0]  #<"),
        "nodes", "duplicate key `tip` (first given on line 9)"),
    "load vector of the wrong length": (
        SMALL.replace("  - {node: tip, force: [0, 0, -10]}",
                      "  - {node: tip, force: [0, 0, -10]}\n  - {node: tip, force: [1, 2, 3]}\n"
                      "  - {node: tip, force: [0, 0, 1, 0]}  #<"),
        "loads[2].force", "expected 3 numbers, got 4"),
    "unsupported joints": (
        SMALL + "joints:  #<\n  pivot: {type: spherical, nodes: [root, tip]}\n",
        "joints", "`joints` is not supported yet by this version"),
    "bool where a number is expected": (
        SMALL.replace("  tip: [1, 0, 0]", "  tip: [1, true, 0]  #<"),
        "nodes.tip[1]", "expected a number, got `true`"),
    "non-finite number": (
        SMALL.replace("nu: 0.3", "nu: .nan").replace("7850}", "7850}  #<"),
        "materials.steel.nu", "expected a finite number"),
    "nu out of range": (
        SMALL.replace("nu: 0.3", "nu: 0.5").replace("7850}", "7850}  #<"),
        "materials.steel.nu", "must be < 0.5"),
    "unknown material": (
        SMALL.replace("    material: steel", "    material: steal  #<"),
        "sections.sq.material", "unknown material `steal` (did you mean `steel`?)"),
    "two shapes": (
        SMALL.replace("    rectangle: {width: 0.01, height: 0.01}",
                      "    rectangle: {width: 0.01, height: 0.01}\n    circle: {radius: 1}  #<"),
        "sections.sq", "give only one of rectangle, circle"),
    "missing width": (
        SMALL.replace("    rectangle: {width: 0.01, height: 0.01}",
                      "    rectangle: {height: 0.01}  #<"),
        "sections.sq.rectangle", "missing `width`"),
    "negative stiffness": (
        SMALL.replace("  sq:", "  r:\n    stiffness: {EA: 1, GA2: 1, GA3: 1, GJ: 1, EI2: 0, "
                      "EI3: 1}  #<\n  sq:"),
        "sections.r.stiffness.EI2", "must be > 0, got 0"),
    "node name with a dot": (
        SMALL.replace("  tip: [1, 0, 0]", "  tip: [1, 0, 0]\n  a.b: [2, 0, 0]  #<"),
        "nodes.a.b", "must not contain `.`"),
    "orientation along the beam": (
        SMALL.replace("elements: 4}", "elements: 4, orientation: [2, 0, 0]}  #<"),
        "beams.arm.orientation", "is parallel to the beam axis"),
    "arc centre not equidistant": (
        SMALL.replace("elements: 4}", "elements: 4, arc: {center: [0.3, 1, 0]}}  #<"),
        "beams.arm.arc.center", "not equidistant"),
    "arc centre collinear": (
        SMALL.replace("elements: 4}", "elements: 4, arc: {center: [0.5, 0, 0]}}  #<"),
        "beams.arm.arc.center", "collinear"),
    "from equals to": (
        SMALL.replace("to: tip, elements: 4}", "to: root, elements: 4}  #<"),
        "beams.arm.to", "same node `root`"),
    "elements not an integer": (
        SMALL.replace("elements: 4}", "elements: 2.5}  #<"),
        "beams.arm.elements", "expected an integer, got `2.5`"),
    "bad formulation": (
        SMALL.replace("elements: 4}", "elements: 4, formulation: objectiv}  #<"),
        "beams.arm.formulation", "did you mean `objective`?"),
    "unknown support node": (
        SMALL.replace("  root: clamp", "  rot: clamp  #<"),
        "supports", "unknown node `rot` (did you mean `root`?)"),
    "generated node out of range": (
        SMALL.replace("  root: clamp", "  root: clamp\n  arm.4: clamp  #<"),
        "supports", "beam `arm` has no generated node 4"),
    "unknown dof": (
        SMALL.replace("  root: clamp", "  root: [x, w]  #<"),
        "supports.root[1]", "unknown value `w`; valid: x, y, z, rx, ry, rz"),
    "bad expression": (
        SMALL + "functions:\n  spin:\n    expression: \"omga * t\"  #<\n"
        "    constants: {omega: 1}\n",
        "functions.spin.expression", "unknown name `omga` at column 1"),
    "bad piecewise piece": (
        SMALL + "functions:\n  p:\n    piecewise:\n      - {until: 1, expression: t}\n"
        "      - {until: 2, table: [[0, 0], [0, 1]]}  #<\n      - {expression: 2 * t}\n",
        "functions.p.piecewise[1].table[1]", "strictly increasing"),
    "unknown function in a load": (
        SMALL.replace("force: [0, 0, -10]}", "force: [0, 0, -10], function: rmp}  #<"),
        "loads[0].function", "unknown function `rmp`; known: (none defined)"),
    "unknown load key": (
        SMALL.replace("force: [0, 0, -10]}", "force: [0, 0, -10], frame: body, beam: arm}  #<"),
        "loads[0]", "unknown key `beam`; valid: node, force, frame, function"),
    "load with no kind": (
        SMALL.replace("{node: tip, force: [0, 0, -10]}", "{node: tip, frame: body}  #<"),
        "loads[0]", "expected one of: force, moment, distributed_force, gravity"),
    "misspelt load kind": (
        SMALL.replace("force: [0, 0, -10]}", "forces: [0, 0, -10]}  #<"),
        "loads[0]", "unknown key `forces` (did you mean `force`?)"),
    "unknown beam in a load": (
        SMALL + "  - {beam: leg, distributed_force: [0, 0, -1]}  #<\n",
        "loads[1].beam", "unknown beam `leg`; known: arm"),
    "dynamic analysis": (
        SMALL + "analysis:\n  type: dynamic  #<\n",
        "analysis.type", "`dynamic` analysis is not supported yet"),
    "tolerance too large": (
        SMALL + "analysis:\n  tolerance: 0.1  #<\n",
        "analysis.tolerance", "must be <= 0.01"),
    "times not increasing": (
        SMALL + "analysis:\n  times: [0.5, 1,\n          1]  #<\n",
        "analysis.times[2]", "times must increase"),
    "wrong version": (
        "mecano: 2  #<\n" + SMALL,
        "mecano", "unsupported deck format version `2`"),
    "string for a number": (
        SMALL.replace("density: 7850}", "density: heavy}  #<"),
        "materials.steel.density", "expected a number, got `heavy`"),
    "python tag is refused": (
        SMALL + "title: !!python/object:os.system ls  #<\n",
        "title", "cannot read value"),
}


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_deck_errors_name_file_line_entity_and_key(tmp_path: Path, case: str) -> None:
    text, path, fragment = ERROR_CASES[case]
    err = deck_error(tmp_path, text)
    line = marked_line(text)
    message = str(err)
    assert "\n" not in message
    assert message.startswith(f"{tmp_path / 'deck.yaml'}:{line}:"), message
    assert err.line == line and err.file == str(tmp_path / "deck.yaml")
    assert err.path == path, message
    if path:
        assert f": {path}: " in message
    assert fragment in message, message


def test_empty_and_non_mapping_decks() -> None:
    with pytest.raises(DeckError, match="empty"):
        loads_deck("# nothing\n")
    with pytest.raises(DeckError, match="expected a mapping"):
        loads_deck("- a\n- b\n", source="list.yaml")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DeckError, match="not found"):
        load_deck(tmp_path / "nope.yaml")


def test_text_source_name_is_used() -> None:
    with pytest.raises(DeckError) as info:
        loads_deck("nodes: {a: [0, 0]}\n", source="inline")
    assert str(info.value) == "inline:1: nodes.a: expected 3 numbers, got 2"


def test_docs_examples_are_valid() -> None:
    docs = Path(__file__).resolve().parents[2] / "docs" / "deck.md"
    blocks = docs.read_text(encoding="utf-8").split("```yaml\n")[1:]
    blocks = [b.split("```")[0] for b in blocks]
    full = loads_deck(blocks[-1], source="docs/deck.md")
    assert full.beams["bend"].elements == 8 and full.sections["unit-square"].geometry["A"] == 1
    functions = next(b for b in blocks if b.startswith("functions:"))
    deck = loads_deck(functions)
    assert set(deck.functions) == {"ramp", "lin", "two", "spin", "spinup"}
    supports = next(b for b in blocks if b.startswith("supports:"))
    deck = loads_deck("nodes: {root: [0, 0, 0], pin: [1, 0, 0], slider: [2, 0, 0]}\n" + supports)
    assert deck.supports["slider"].dofs == ("y", "z", "rx")
