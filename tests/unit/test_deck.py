"""Deck parsing: a valid deck gives the expected typed values; bad decks give located errors."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from mecano_py.deck import (
    DistributedLoad,
    GravityLoad,
    InitialDef,
    IntegratorDef,
    JointDef,
    MotionDef,
    NodalLoad,
    PointMassDef,
    RigidBodyDef,
    load_deck,
    loads_deck,
)
from mecano_py.deck.parse import rectangle_torsion_constant
from mecano_py.deck.types import SpringDef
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
# rigid bodies, point masses, initial conditions, dynamic analyses
# ---------------------------------------------------------------------------------------------

HEAVY_TOP = """\
nodes:
  pivot: [0, 0, 0]
rigid_bodies:
  top:
    node: pivot
    mass: 15
    center_of_mass: [0, 1, 0]
    inertia: [0.234375, 0.46875, 0.234375]
supports:
  pivot: [x, y, z]
initial:
  pivot: {angular_velocity: [0, 150, -4.615384615384615], frame: body}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: 5
  step: 0.05
  integrator: {scheme: damped-newmark, alpha: 0.05}
"""


def rigid_inertia(inertia: str, axes: str | None = None) -> np.ndarray:
    text = SMALL + f"rigid_bodies:\n  hub:\n    node: tip\n    mass: 2\n    inertia: {inertia}\n"
    if axes is not None:
        text += f"    axes: {axes}\n"
    return np.array(loads_deck(text).rigid_bodies["hub"].inertia)


def test_heavy_top_deck() -> None:
    deck = loads_deck(HEAVY_TOP)
    top = deck.rigid_bodies["top"]
    assert isinstance(top, RigidBodyDef)
    assert (top.name, top.node, top.mass, top.center_of_mass, top.line) == \
        ("top", "pivot", 15.0, (0.0, 1.0, 0.0), 4)
    m, a = 15, 0.25     # thin disk: the triangle inequality holds with equality
    assert top.inertia == ((m * a**2 / 4, 0.0, 0.0), (0.0, m * a**2 / 2, 0.0),
                           (0.0, 0.0, m * a**2 / 4))
    assert all(isinstance(row, tuple) for row in top.inertia)
    init = deck.initial["pivot"]
    assert init == InitialDef(node="pivot", velocity=(0.0, 0.0, 0.0),
                              angular_velocity=(0.0, 150.0, -4.615384615384615), frame="body",
                              line=12)
    an = deck.analysis
    assert (an.type, an.end, an.step, an.steps, an.times) == ("dynamic", 5.0, 0.05, 100, None)
    assert an.integrator == IntegratorDef(scheme="damped-newmark", alpha=0.05)
    assert (an.beam_mass, an.output_every) == ("lumped", 1)
    assert deck.supports["pivot"].dofs == ("x", "y", "z")


def test_principal_moments_with_rotation_matrix_axes() -> None:
    c, s = math.cos(0.3), math.sin(0.3)
    rows = [[c, -s, 0], [s, c, 0], [0, 0, 1]]      # columns: principal axes in the body frame
    t = rigid_inertia("[1, 2, 2.5]", str(rows))
    a = np.array(rows)
    np.testing.assert_allclose(t, a @ np.diag([1, 2, 2.5]) @ a.T, atol=1e-15)
    assert t[0, 1] == t[1, 0]
    # slightly off-orthonormal input (typed to 7 digits) is accepted and re-orthonormalised
    typed = [[round(v, 7) for v in row] for row in rows]
    np.testing.assert_allclose(rigid_inertia("[1, 2, 2.5]", str(typed)), t, atol=1e-7)
    # the principal axes are eigenvectors: A[:, k] carries moment I_k
    np.testing.assert_allclose(t @ a[:, 1], 2 * a[:, 1], atol=1e-14)


def test_principal_moments_with_quaternion_axes() -> None:
    # 90 degrees about z, not normalised: body axis 1 -> global y, axis 2 -> -x
    h = math.sqrt(0.5)
    t = rigid_inertia("[1, 2, 2.5]", f"[{2 * h}, 0, 0, {2 * h}]")
    np.testing.assert_allclose(t, np.diag([2, 1, 2.5]), atol=1e-15)
    # a general quaternion gives A diag(I) A^T with A its rotation matrix
    w, x, y, z = np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2])
    a = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(a.T @ a, np.eye(3), atol=1e-15)
    t = rigid_inertia("[1, 2, 2.5]", "[0.9, 0.1, -0.3, 0.2]")
    np.testing.assert_allclose(t, a @ np.diag([1, 2, 2.5]) @ a.T, atol=1e-14)
    np.testing.assert_allclose(np.linalg.eigvalsh(t), [1, 2, 2.5], atol=1e-14)


def test_full_inertia_tensor() -> None:
    t = rigid_inertia("[[2, 0.5, 0], [0.5, 2, 0], [0, 0, 3]]")
    assert t.tolist() == [[2, 0.5, 0], [0.5, 2, 0], [0, 0, 3]]
    deck = loads_deck(SMALL + "rigid_bodies:\n  hub: {node: arm.2, mass: 2, inertia: [1, 1, 1],"
                      " center_of_mass: [0.1, 0, 0]}\n")
    assert deck.rigid_bodies["hub"].node == "arm.2"
    assert deck.rigid_bodies["hub"].center_of_mass == (0.1, 0.0, 0.0)


def test_point_masses() -> None:
    deck = loads_deck(SMALL + "masses:\n  payload: {node: tip, mass: 2.0}\n"
                      "  wheel: {node: arm.1, mass: 0.5, inertia: [0, 0, 0.01]}\n")
    assert deck.masses["payload"] == PointMassDef(name="payload", node="tip", mass=2.0,
                                                  line=17)
    wheel = deck.masses["wheel"]
    assert (wheel.node, wheel.mass, wheel.inertia) == ("arm.1", 0.5, (0.0, 0.0, 0.01))


def test_initial_conditions_defaults() -> None:
    deck = loads_deck(SMALL + "initial:\n  tip: {velocity: [0, 1, 0]}\n"
                      "  arm.1: {angular_velocity: [0, 0, 2]}\n"
                      "  root: {angular_velocity: [0, 0, 0], frame: global}\n"
                      "analysis: {type: dynamic, end: 1, step: 0.25}\n")
    tip, arm1 = deck.initial["tip"], deck.initial["arm.1"]
    assert (tip.velocity, tip.angular_velocity, tip.frame) == ((0.0, 1.0, 0.0),
                                                               (0.0, 0.0, 0.0), "global")
    assert (arm1.velocity, arm1.angular_velocity) == ((0.0, 0.0, 0.0), (0.0, 0.0, 2.0))
    assert deck.initial["root"].frame == "global"


@pytest.mark.parametrize(("spec", "expected"), [
    (None, IntegratorDef()),
    ("newmark", IntegratorDef(scheme="newmark", beta=0.25, gamma=0.5)),
    ("{scheme: newmark, gamma: 0.6}", IntegratorDef(scheme="newmark", beta=0.25, gamma=0.6)),
    ("{scheme: newmark, beta: 0.3025, gamma: 0.6}",
     IntegratorDef(scheme="newmark", beta=0.3025, gamma=0.6)),
    ("damped-newmark", IntegratorDef(scheme="damped-newmark", alpha=0.05)),
    ("{scheme: hht, alpha: 0.1}", IntegratorDef(scheme="hht", alpha=0.1)),
    ("{scheme: hht, alpha: 0}", IntegratorDef(scheme="hht", alpha=0.0)),
    ("generalized-alpha", IntegratorDef(scheme="generalized-alpha", rho_inf=0.9)),
    ("{rho_inf: 0}", IntegratorDef(scheme="generalized-alpha", rho_inf=0.0)),
    ("{scheme: hht, alpha: 0.1, rotations: spatial}",
     IntegratorDef(scheme="hht", alpha=0.1, rotations="spatial")),
    ("{rotations: material}", IntegratorDef(rotations="material")),
])
def test_integrators(spec: str | None, expected: IntegratorDef) -> None:
    text = SMALL + "analysis:\n  type: dynamic\n  end: 2\n  step: 0.1\n"
    if spec is not None:
        text += f"  integrator: {spec}\n"
    a = loads_deck(text + "  beam_mass: consistent\n  output_every: 5\n"
                   "  tolerance: 1e-6\n").analysis
    assert a.integrator == expected
    assert (a.steps, a.step, a.end) == (20, 0.1, 2.0)    # 2 / 0.1 = 19.999... is accepted
    assert (a.beam_mass, a.output_every, a.tolerance) == ("consistent", 5, 1e-6)


def test_static_analysis_defaults_unchanged() -> None:
    a = loads_deck(SMALL).analysis
    assert (a.type, a.step, a.integrator, a.beam_mass, a.output_every) == \
        ("static", None, IntegratorDef(), "lumped", 1)


def test_springs() -> None:
    deck = loads_deck(SMALL + textwrap.dedent("""\
        springs:
          squeeze: {nodes: [root, tip], stiffness: 4530, rest_length: 0.07785, damping: 10}
          anchor:  {nodes: [arm.2, ground], stiffness: 1e3, ground: [0, 0, 1]}
          curve:   {nodes: [tip, arm.1], table: [[-0.1, -500], [0, 0], [0.1, 800]]}
          mount:
            type: bushing
            nodes: [ground, arm.3]
            stiffness: [1.0e5, 1.0e5, 1.0e5, 1.0e3, 1.0e3, 1.0e3]
            damping: [10, 10, 10, 1, 1, 1]
            axes: [0.7071067811865476, 0, 0, 0.7071067811865476]
          soft: {type: bushing, nodes: [tip, root], damping: [1, 2, 3, 4, 5, 6]}
          dashpot: {nodes: [root, tip], damping: 3}
        """))
    s = deck.springs
    assert list(s) == ["squeeze", "anchor", "curve", "mount", "soft", "dashpot"]
    assert s["squeeze"] == SpringDef(name="squeeze", type="axial", nodes=("root", "tip"),
                                     stiffness=(4530.0,), damping=(10.0,), rest_length=0.07785,
                                     line=17)
    assert (s["anchor"].nodes, s["anchor"].ground, s["anchor"].rest_length) == \
        (("arm.2", "ground"), (0.0, 0.0, 1.0), None)
    assert s["curve"].table == ((-0.1, -500.0), (0.0, 0.0), (0.1, 800.0))
    assert s["curve"].stiffness == (0.0,) and s["curve"].damping == (0.0,)
    mount = s["mount"]
    assert mount.type == "bushing" and mount.nodes == ("ground", "arm.3")
    assert mount.stiffness == (1e5, 1e5, 1e5, 1e3, 1e3, 1e3)
    assert mount.damping == (10.0, 10.0, 10.0, 1.0, 1.0, 1.0) and mount.ground is None
    np.testing.assert_allclose(mount.axes, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    assert s["soft"].stiffness == (0.0,) * 6 and s["soft"].axes is None
    assert s["dashpot"].stiffness == (0.0,) and s["dashpot"].damping == (3.0,)
    assert loads_deck(SMALL).springs == {}


def test_spring_axes_matrix_and_ground_point() -> None:
    deck = loads_deck(SMALL + "springs:\n  m:\n    type: bushing\n    nodes: [tip, ground]\n"
                      "    stiffness: [1, 2, 3, 4, 5, 6]\n    ground: [1, 0, 0]\n"
                      "    axes: [[0, 0, 1], [1, 0, 0], [0, 1, 0]]\n")
    m = deck.springs["m"]
    assert m.ground == (1.0, 0.0, 0.0)
    assert m.axes == ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))


JOINTS = SMALL + """\
joints:
  weld: {type: rigid, nodes: [root, arm.1]}
  framed: {type: rigid, nodes: [arm.1, arm.2], axis: [0, 2, 0], point: [0.3, 0, 0]}
  ball: {type: spherical, nodes: [ground, tip]}
  pin: {type: hinge, nodes: [arm.2, arm.3], axis: [0, 0, 3]}
  tube: {type: cylindrical, nodes: [tip, ground], axis: [1, 1, 0]}
  slide: {type: prismatic, nodes: [ground, arm.3], axis: [-2, 0, 0]}
  cross: {type: universal, nodes: [root, tip], axis: [0, 0, 5], axis_b: [0, -1, 0]}
functions:
  ramp: {table: [[0, 0], [1, 1]]}
motions:
  - {node: arm.1, displacement: [0, 0, 0.01], function: ramp}
  - {joint: pin, angle: -1.5}
  - {joint: tube, angle: 3.0, function: {constant: 1}}
  - {joint: tube, travel: 0.25}
  - {joint: slide, travel: 0.5, function: ramp}
"""


def test_joints_of_each_type() -> None:
    deck = loads_deck(JOINTS)
    r = 1 / math.sqrt(2)           # 1 / |[1, 1, 0]|
    line = {name: i for i, text in enumerate(JOINTS.splitlines(), 1)
            for name in deck.joints if text.startswith(f"  {name}:")}
    assert deck.joints == {
        "weld": JointDef("weld", "rigid", ("root", "arm.1"), line=line["weld"]),
        "framed": JointDef("framed", "rigid", ("arm.1", "arm.2"), axis=(0.0, 1.0, 0.0),
                           point=(0.3, 0.0, 0.0), line=line["framed"]),
        "ball": JointDef("ball", "spherical", ("ground", "tip"), line=line["ball"]),
        "pin": JointDef("pin", "hinge", ("arm.2", "arm.3"), axis=(0.0, 0.0, 1.0),
                        line=line["pin"]),
        "tube": JointDef("tube", "cylindrical", ("tip", "ground"), axis=(r, r, 0.0),
                         line=line["tube"]),
        "slide": JointDef("slide", "prismatic", ("ground", "arm.3"), axis=(-1.0, 0.0, 0.0),
                          line=line["slide"]),
        "cross": JointDef("cross", "universal", ("root", "tip"), axis=(0.0, 0.0, 1.0),
                          axis_b=(0.0, -1.0, 0.0), line=line["cross"]),
    }
    assert list(deck.joints) == ["weld", "framed", "ball", "pin", "tube", "slide", "cross"]
    assert loads_deck(SMALL).joints == {} and loads_deck(SMALL).motions == []


def test_motions() -> None:
    deck = loads_deck(JOINTS)
    first = next(i for i, text in enumerate(JOINTS.splitlines(), 1) if text == "motions:") + 1
    assert deck.motions == [
        MotionDef("displacement", node="arm.1", vector=(0.0, 0.0, 0.01), function="ramp",
                  line=first),
        MotionDef("angle", joint="pin", amplitude=-1.5, line=first + 1),
        MotionDef("angle", joint="tube", amplitude=3.0, function="motions[2]", line=first + 2),
        MotionDef("travel", joint="tube", amplitude=0.25, line=first + 3),
        MotionDef("travel", joint="slide", amplitude=0.5, function="ramp", line=first + 4),
    ]
    assert deck.functions["motions[2]"].value(0.7) == 1.0


def test_joint_between_the_same_ends_twice_and_universal_tolerance() -> None:
    deck = loads_deck(SMALL + "joints:\n"
                      "  a: {type: hinge, nodes: [root, tip], axis: [0, 0, 1]}\n"
                      "  b: {type: hinge, nodes: [tip, root], axis: [0, 0, 1]}\n"
                      "  u: {type: universal, nodes: [root, tip], axis: [1, 0, 0],"
                      " axis_b: [1.0e-7, 1, 0]}\n")
    assert set(deck.joints) == {"a", "b", "u"}
    assert deck.joints["u"].axis_b == pytest.approx((1e-7, 1.0, 0.0))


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
    "unknown analysis type": (
        SMALL + "analysis:\n  type: dynamc  #<\n",
        "analysis.type", "unknown value `dynamc` (did you mean `dynamic`?); valid: static"),
    "unknown spring node": (
        SMALL + "springs:\n  s: {nodes: [root, tp], stiffness: 1}  #<\n",
        "springs.s.nodes[1]", "unknown node `tp` (did you mean `tip`?)"),
    "spring generated node out of range": (
        SMALL + "springs:\n  s: {nodes: [arm.9, tip], stiffness: 1}  #<\n",
        "springs.s.nodes[0]", "beam `arm` has no generated node 9"),
    "spring with one node": (
        SMALL + "springs:\n  s: {nodes: [root], stiffness: 1}  #<\n",
        "springs.s.nodes", "expected 2 node names (one may be `ground`), got 1"),
    "spring with no nodes": (
        SMALL + "springs:\n  s: {stiffness: 1}  #<\n",
        "springs.s", "missing `nodes`"),
    "spring to itself": (
        SMALL + "springs:\n  s: {nodes: [tip, tip], stiffness: 1}  #<\n",
        "springs.s.nodes[1]", "both ends are `tip`: a spring joins two different nodes"),
    "spring ground to ground": (
        SMALL + "springs:\n  s: {nodes: [ground, ground], type: bushing, stiffness: "
        "[1, 1, 1, 1, 1, 1]}  #<\n",
        "springs.s.nodes[1]", "a spring needs at least one node"),
    "node named ground": (
        SMALL.replace("  tip: [1, 0, 0]", "  tip: [1, 0, 0]\n  ground: [2, 0, 0]")
        + "springs:\n  s: {nodes: [tip, ground], stiffness: 1}  #<\n",
        "springs.s.nodes[1]", "`ground` is ambiguous here: a node is named `ground`"),
    "negative spring stiffness": (
        SMALL + "springs:\n  s: {nodes: [root, tip], stiffness: -4530}  #<\n",
        "springs.s.stiffness", "must be >= 0, got -4530"),
    "negative spring damping": (
        SMALL + "springs:\n  s: {nodes: [root, tip], stiffness: 1, damping: -1}  #<\n",
        "springs.s.damping", "must be >= 0, got -1"),
    "negative bushing stiffness": (
        SMALL + "springs:\n  m:\n    type: bushing\n    nodes: [ground, tip]\n"
        "    stiffness: [1, 1, 1, 1, -2, 1]  #<\n",
        "springs.m.stiffness[4]", "must be >= 0, got -2"),
    "bushing stiffness of the wrong length": (
        SMALL + "springs:\n  m: {type: bushing, nodes: [ground, tip], stiffness: [1, 2, 3]}  #<\n",
        "springs.m.stiffness", "expected 6 numbers, got 3"),
    "bushing damping of the wrong length": (
        SMALL + "springs:\n  m: {type: bushing, nodes: [root, tip], damping: [1, 2]}  #<\n",
        "springs.m.damping", "expected 6 numbers, got 2"),
    "axial stiffness as a list": (
        SMALL + "springs:\n  s: {nodes: [root, tip], stiffness: [1, 2]}  #<\n",
        "springs.s.stiffness", "expected a number, got a list of 2"),
    "axial between coincident nodes": (
        SMALL.replace("  tip: [1, 0, 0]", "  tip: [1, 0, 0]\n  twin: [1, 0, 0]")
        + "springs:\n  s: {nodes: [tip, twin], stiffness: 1}  #<\n",
        "springs.s", "zero-length axial spring: `tip` and `twin` are at the same place"),
    "axial on a generated node at the same place": (
        SMALL.replace("  tip: [1, 0, 0]", "  tip: [1, 0, 0]\n  mid: [0.5, 0, 0]")
        + "springs:\n  s: {nodes: [arm.2, mid], stiffness: 1}  #<\n",
        "springs.s", "zero-length axial spring: `arm.2` and `mid`"),
    "axial to a ground point on the node": (
        SMALL + "springs:\n  s: {nodes: [tip, ground], stiffness: 1, ground: [1, 0, 0]}  #<\n",
        "springs.s", "`tip` and the ground point are at the same place"),
    "axial to the ground without a point": (
        SMALL + "springs:\n  s: {nodes: [tip, ground], stiffness: 1}  #<\n",
        "springs.s", "an axial spring to the ground needs the fixed point `ground"),
    "ground point without a ground end": (
        SMALL + "springs:\n  s: {nodes: [root, tip], stiffness: 1, ground: [0, 0, 0]}  #<\n",
        "springs.s", "neither end is `ground`"),
    "spring without stiffness": (
        SMALL + "springs:\n  s: {nodes: [root, tip], rest_length: 1}  #<\n",
        "springs.s", "expected `stiffness`, `table` or `damping`"),
    "stiffness and table": (
        SMALL + "springs:\n  s: {nodes: [root, tip], stiffness: 1, table: [[0, 0], [1, 1]]}  #<\n",
        "springs.s", "give only one of stiffness, table"),
    "table not increasing": (
        SMALL + "springs:\n  s:\n    nodes: [root, tip]\n    table: [[0, 0], [0.1, 1],\n"
        "            [0.1, 2]]  #<\n",
        "springs.s.table[2]", "deflections must be strictly increasing: 0.1 after 0.1"),
    "table with one point": (
        SMALL + "springs:\n  s: {nodes: [root, tip], table: [[0, 0]]}  #<\n",
        "springs.s.table", "expected at least 2 [deflection, force] points, got 1"),
    "table row not a pair": (
        SMALL + "springs:\n  s: {nodes: [root, tip], table: [[0, 0], [1, 2, 3]]}  #<\n",
        "springs.s.table[1]", "expected 2 numbers, got 3"),
    "negative rest length": (
        SMALL + "springs:\n  s: {nodes: [root, tip], stiffness: 1, rest_length: -1}  #<\n",
        "springs.s.rest_length", "must be >= 0, got -1"),
    "rest length on a bushing": (
        SMALL + "springs:\n  m: {type: bushing, nodes: [root, tip], rest_length: 1,  #<\n"
        "      stiffness: [1, 1, 1, 1, 1, 1]}\n",
        "springs.m", "`rest_length` applies to axial springs, not to bushings"),
    "axes on an axial spring": (
        SMALL + "springs:\n  s: {nodes: [root, tip], stiffness: 1, axes: [1, 0, 0, 0]}  #<\n",
        "springs.s", "`axes` applies to bushings"),
    "bushing without stiffness": (
        SMALL + "springs:\n  m: {type: bushing, nodes: [root, tip]}  #<\n",
        "springs.m", "expected `stiffness`, `damping` or both"),
    "bushing axes not a rotation": (
        SMALL + "springs:\n  m:\n    type: bushing\n    nodes: [root, tip]\n"
        "    stiffness: [1, 1, 1, 1, 1, 1]\n    axes: [[1, 0, 0], [0, 1, 0], [0, 0, -1]]  #<\n",
        "springs.m.axes", "reflection (det = -1"),
    "unknown spring type": (
        SMALL + "springs:\n  s: {nodes: [root, tip], stiffness: 1, type: bushnig}  #<\n",
        "springs.s.type", "unknown value `bushnig` (did you mean `bushing`?)"),
    "unknown spring key": (
        SMALL + "springs:\n  s: {nodes: [root, tip], stifness: 1}  #<\n",
        "springs.s", "unknown key `stifness` (did you mean `stiffness`?)"),
    "unknown rigid-body node": (
        SMALL + "rigid_bodies:\n  hub:\n    node: arm.7  #<\n    mass: 1\n"
        "    inertia: [1, 1, 1]\n",
        "rigid_bodies.hub.node", "beam `arm` has no generated node 7"),
    "misspelt rigid-body node": (
        SMALL + "rigid_bodies:\n  hub: {node: tp, mass: 1, inertia: [1, 1, 1]}  #<\n",
        "rigid_bodies.hub.node", "unknown node `tp` (did you mean `tip`?)"),
    "two rigid bodies on one node": (
        SMALL + "rigid_bodies:\n  a: {node: tip, mass: 1, inertia: [1, 1, 1]}\n"
        "  b: {node: tip, mass: 2, inertia: [1, 1, 1]}  #<\n",
        "rigid_bodies.b.node", "node `tip` already carries rigid body `a`"),
    "negative rigid-body mass": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: -15  #<\n"
        "    inertia: [1, 1, 1]\n",
        "rigid_bodies.hub.mass", "must be > 0, got -15"),
    "zero principal moment": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [1, 0, 1]  #<\n",
        "rigid_bodies.hub.inertia[1]", "must be > 0, got 0: a rigid body turns about each "
        "axis with some inertia (a slender rod about its own axis: give its small m r^2 / 2)"),
    "non-physical principal moments": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [1, 1, 2.5]  #<\n",
        "rigid_bodies.hub.inertia", "not a physical inertia"),
    "rounded thin disk": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [0.234, 0.234, 0.469]  #<\n",
        "rigid_bodies.hub.inertia", "(0.469 > 0.468, the sum of the other two); a thin disk"),
    "non-physical tensor": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [[3, 0, 0], [0, 1, 0], [0, 0, 1]]  #<\n",
        "rigid_bodies.hub.inertia", "not a physical inertia: principal moments [1, 1, 3]"),
    "indefinite tensor": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [[1, 2, 0], [2, 1, 0], [0, 0, 1]]  #<\n",
        "rigid_bodies.hub.inertia", "not positive definite"),
    "asymmetric tensor": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]  #<\n",
        "rigid_bodies.hub.inertia", "not symmetric: [0][1] = 0.1 but [1][0] = 0"),
    "non-orthonormal axes": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [1, 1, 1]\n    axes: [[1, 0, 0], [0, 1, 0.1], [0, 0, 1]]  #<\n",
        "rigid_bodies.hub.axes", "not orthonormal"),
    "reflection axes": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [1, 1, 1]\n    axes: [[1, 0, 0], [0, 1, 0], [0, 0, -1]]  #<\n",
        "rigid_bodies.hub.axes", "reflection (det = -1"),
    "zero quaternion": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [1, 1, 1]\n    axes: [0, 0, 0, 0]  #<\n",
        "rigid_bodies.hub.axes", "quaternion must not be zero"),
    "axes with a full tensor": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n    axes: [1, 0, 0, 0]  #<\n",
        "rigid_bodies.hub", "`axes` goes with principal moments"),
    "attached: the body's own node": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [1, 1, 1]\n    attached:\n      - tip  #<\n",
        "rigid_bodies.hub.attached[0]", "is the body's own node"),
    "attached: unknown node": (
        SMALL + "rigid_bodies:\n  hub:\n    node: tip\n    mass: 1\n"
        "    inertia: [1, 1, 1]\n    attached:\n      - rot  #<\n",
        "rigid_bodies.hub.attached[0]", "unknown node `rot`"),
    "negative point mass": (
        SMALL + "masses:\n  payload: {node: tip, mass: -2}  #<\n",
        "masses.payload.mass", "must be > 0, got -2"),
    "negative point-mass inertia": (
        SMALL + "masses:\n  payload: {node: tip, mass: 2, inertia: [0, -1, 0]}  #<\n",
        "masses.payload.inertia[1]", "must be >= 0, got -1"),
    "unknown point-mass node": (
        SMALL + "masses:\n  payload: {node: top, mass: 2}  #<\n",
        "masses.payload.node", "unknown node `top`"),
    "unknown joint type": (
        SMALL + "joints:\n  j: {type: hing, nodes: [root, tip], axis: [0, 0, 1]}  #<\n",
        "joints.j.type", "unknown value `hing` (did you mean `hinge`?); valid: rigid, spherical, "
        "hinge, cylindrical, prismatic, universal"),
    "unknown joint node": (
        SMALL + "joints:\n  j: {type: spherical, nodes: [ground, tp]}  #<\n",
        "joints.j.nodes[1]", "unknown node `tp` (did you mean `tip`?)"),
    "joint ground to ground": (
        SMALL + "joints:\n  j: {type: spherical, nodes: [ground, ground]}  #<\n",
        "joints.j.nodes[1]", "both ends are `ground`: a joint needs at least one node"),
    "joint to itself": (
        SMALL + "joints:\n  j: {type: rigid, nodes: [tip, tip]}  #<\n",
        "joints.j.nodes[1]", "both ends are `tip`: a joint joins two different nodes"),
    "joint to a node named ground": (
        SMALL.replace("  tip: [1, 0, 0]", "  tip: [1, 0, 0]\n  ground: [2, 0, 0]")
        + "joints:\n  j: {type: spherical, nodes: [tip, ground]}  #<\n",
        "joints.j.nodes[1]", "`ground` is ambiguous here: a node is named `ground` (rename that "
        "node; `ground` in a joint means the fixed ground)"),
    "joint without type": (
        SMALL + "joints:\n  j: {nodes: [root, tip]}  #<\n",
        "joints.j", "missing `type`"),
    "hinge without axis": (
        SMALL + "joints:\n  j: {type: hinge, nodes: [root, tip]}  #<\n",
        "joints.j", "missing `axis` (a hinge joint needs the hinge axis)"),
    "axis on a spherical joint": (
        SMALL + "joints:\n  j:\n    type: spherical\n    nodes: [root, tip]\n"
        "    axis: [0, 0, 1]  #<\n",
        "joints.j", "`axis` does not apply to a spherical joint"),
    "zero joint axis": (
        SMALL + "joints:\n  j: {type: prismatic, nodes: [root, tip], axis: [0, 0, 0]}  #<\n",
        "joints.j.axis", "must not be the zero vector"),
    "axis_b not normal": (
        SMALL + "joints:\n  j:\n    type: universal\n    nodes: [root, tip]\n"
        "    axis: [0, 0, 2]\n    axis_b: [0, 1, 1]  #<\n",
        "joints.j.axis_b", "axis_b [0, 0.707107, 0.707107] is not normal to axis [0, 0, 1] "
        "(cos = 0.707107"),
    "universal without axis_b": (
        SMALL + "joints:\n  j: {type: universal, nodes: [root, tip], axis: [0, 0, 1]}  #<\n",
        "joints.j", "missing `axis_b`"),
    "axis_b on a hinge": (
        SMALL + "joints:\n  j:\n    type: hinge\n    nodes: [root, tip]\n"
        "    axis: [0, 0, 1]\n    axis_b: [0, 1, 0]  #<\n",
        "joints.j", "`axis_b` applies to universal joints only, not to a hinge joint"),
    "unknown joint key": (
        SMALL + "joints:\n  j: {type: hinge, nodes: [root, tip], axes: [0, 0, 1]}  #<\n",
        "joints.j", "unknown key `axes` (did you mean `axis`?)"),
    "angle motion on a prismatic joint": (
        SMALL + "joints:\n  s: {type: prismatic, nodes: [ground, tip], axis: [1, 0, 0]}\n"
        "motions:\n  - {joint: s, angle: 1.0}  #<\n",
        "motions[0].joint", "joint `s` is a prismatic joint; `angle` drives a hinge or "
        "cylindrical joint (use `travel` for a prismatic joint)"),
    "travel motion on a hinge": (
        SMALL + "joints:\n  h: {type: hinge, nodes: [ground, tip], axis: [1, 0, 0]}\n"
        "motions:\n  - {joint: h, travel: 1.0}  #<\n",
        "motions[0].joint", "joint `h` is a hinge joint; `travel` drives a prismatic or "
        "cylindrical joint (use `angle` for a hinge joint)"),
    "unknown joint in a motion": (
        SMALL + "joints:\n  elbow: {type: hinge, nodes: [ground, tip], axis: [0, 0, 1]}\n"
        "motions:\n  - {joint: elbw, angle: 1.0}  #<\n",
        "motions[0].joint", "unknown joint `elbw` (did you mean `elbow`?); known: elbow"),
    "unknown node in a motion": (
        SMALL + "motions:\n  - {node: tp, displacement: [0, 0, 1]}  #<\n",
        "motions[0].node", "unknown node `tp` (did you mean `tip`?)"),
    "zero displacement motion": (
        SMALL + "motions:\n  - {node: tip, displacement: [0, 0, 0]}  #<\n",
        "motions[0].displacement", "must not be the zero vector"),
    "motion with two kinds": (
        SMALL + "joints:\n  c: {type: cylindrical, nodes: [ground, tip], axis: [1, 0, 0]}\n"
        "motions:\n  - {joint: c, angle: 1.0, travel: 2.0}  #<\n",
        "motions[0]", "give only one of angle, travel"),
    "motion key of another kind": (
        SMALL + "motions:\n  - {node: tip, angle: 1.0}  #<\n",
        "motions[0]", "unknown key `node`; valid: joint, angle, function"),
    "unknown function in a motion": (
        SMALL + "motions:\n  - {node: tip, displacement: [0, 0, 1], function: rmp}  #<\n",
        "motions[0].function", "unknown function `rmp`"),
    "unknown initial node": (
        SMALL + "initial:\n  tap: {velocity: [1, 0, 0]}  #<\n",
        "initial", "unknown node `tap` (did you mean `tip`?)"),
    "initial without a velocity": (
        SMALL + "initial:\n  tip: {frame: body}  #<\n",
        "initial.tip", "expected `velocity`, `angular_velocity` or both"),
    "initial velocity of a fixed dof": (
        SMALL + "initial:\n  root: {velocity: [0, 1, 0]}  #<\n",
        "initial.root.velocity", "dof `y` of node `root` is fixed"),
    "initial in a static analysis": (
        SMALL + "initial:  #<\n  tip: {velocity: [0, 1, 0]}\n",
        "initial", "initial conditions apply to dynamic analyses only"),
    "scheme-foreign key": (
        SMALL + "analysis:\n  type: dynamic\n  end: 1\n  step: 0.1\n"
        "  integrator: {scheme: newmark, rho_inf: 0.5}  #<\n",
        "analysis.integrator", "`rho_inf` does not apply to the `newmark` scheme; valid: "
        "scheme, rotations, beta, gamma"),
    "unknown rotations frame": (
        SMALL + "analysis:\n  type: dynamic\n  end: 1\n  step: 0.1\n"
        "  integrator: {scheme: newmark, rotations: body}  #<\n",
        "analysis.integrator.rotations", "unknown value `body`"),
    "unknown scheme": (
        SMALL + "analysis:\n  type: dynamic\n  end: 1\n  step: 0.1\n"
        "  integrator: hhtt  #<\n",
        "analysis.integrator", "unknown value `hhtt` (did you mean `hht`?)"),
    "alpha above 1/3": (
        SMALL + "analysis:\n  type: dynamic\n  end: 1\n  step: 0.1\n"
        "  integrator: {scheme: hht, alpha: 0.4}  #<\n",
        "analysis.integrator.alpha", "must be <= 1/3, got 0.4"),
    "rho_inf above 1": (
        SMALL + "analysis:\n  type: dynamic\n  end: 1\n  step: 0.1\n"
        "  integrator: {rho_inf: 1.5}  #<\n",
        "analysis.integrator.rho_inf", "must be <= 1, got 1.5"),
    "newmark gamma below 1/2": (
        SMALL + "analysis:\n  type: dynamic\n  end: 1\n  step: 0.1\n"
        "  integrator: {scheme: newmark, gamma: 0.4}  #<\n",
        "analysis.integrator.gamma", "must be >= 0.5, got 0.4"),
    "steps in a dynamic analysis": (
        SMALL + "analysis:\n  type: dynamic\n  end: 1\n  steps: 10  #<\n",
        "analysis", "`steps` is only for static analyses; a dynamic analysis takes `step` "
        "and `end`"),
    "times in a dynamic analysis": (
        SMALL + "analysis:\n  type: dynamic\n  times: [1, 2]  #<\n  step: 0.1\n",
        "analysis", "`times` is only for static analyses"),
    "step not dividing end": (
        SMALL + "analysis:\n  type: dynamic\n  end: 5\n  step: 0.03  #<\n",
        "analysis.step", "does not divide `end: 5` (end / step = 166.6666667); use step 0.025 "
        "(200 steps) or 0.02994011976 (167 steps)"),
    "step above end": (
        SMALL + "analysis:\n  type: dynamic\n  end: 1\n  step: 2  #<\n",
        "analysis.step", "the step 2 exceeds `end: 1`"),
    "missing step": (
        SMALL + "analysis:\n  type: dynamic  #<\n  end: 1\n",
        "analysis", "missing `step`"),
    "missing end": (
        SMALL + "analysis:\n  type: dynamic  #<\n  step: 0.1\n",
        "analysis", "missing `end`"),
    "step in a static analysis": (
        SMALL + "analysis:\n  steps: 2\n  step: 0.1  #<\n",
        "analysis", "`step` is only for dynamic analyses"),
    "integrator in a static analysis": (
        SMALL + "analysis:\n  integrator: hht  #<\n",
        "analysis", "`integrator` is only for dynamic analyses"),
    "bad beam_mass": (
        SMALL + "analysis:\n  type: dynamic\n  end: 1\n  step: 0.1\n"
        "  beam_mass: lumpd  #<\n",
        "analysis.beam_mass", "unknown value `lumpd` (did you mean `lumped`?)"),
    "output_every zero": (
        SMALL + "analysis:\n  type: dynamic\n  end: 1\n  step: 0.1\n"
        "  output_every: 0  #<\n",
        "analysis.output_every", "must be >= 1, got 0"),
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
    top = loads_deck(next(b for b in blocks if "title: Heavy top" in b))
    assert top.rigid_bodies["top"].inertia[1][1] == 0.46875
    assert top.initial["pivot"].frame == "body" and top.analysis.steps == 100
    nodes = "nodes: {h0: [0, 0, 0], tip: [1, 0, 0], pivot: [0, 0, 1], a: [0, 0, 0.5]}\n" \
        "beams: {arm: {section: s, from: a, to: tip, elements: 4}}\n" \
        "sections: {s: {stiffness: {EA: 1, GA2: 1, GA3: 1, GJ: 1, EI2: 1, EI3: 1}}}\n"
    for start in ("rigid_bodies:", "masses:"):
        loads_deck(nodes + next(b for b in blocks if b.startswith(start)))
    dynamic = next(b for b in blocks if b.startswith("analysis:") and "dynamic" in b)
    deck = loads_deck(nodes + next(b for b in blocks if b.startswith("initial:")) + dynamic)
    assert deck.initial["tip"].velocity == (0.0, 0.0, 1.5)
    assert deck.analysis.integrator.scheme == "hht" and deck.analysis.output_every == 2
    springs = next(b for b in blocks if b.startswith("springs:"))
    deck = loads_deck("nodes: {a: [0, 0, 0], b: [0.1, 0, 0], m0: [1, 1, 1]}\n" + springs)
    assert deck.springs["mount"].type == "bushing" and deck.springs["anchor"].ground is not None
    joints = next(b for b in blocks if b.startswith("joints:"))
    motions = next(b for b in blocks if b.startswith("motions:"))
    deck = loads_deck("nodes: {a: [0, 0, 0], b: [1, 0, 0], m1: [2, 0, 0]}\n"
                      "functions: {ramp: {ramp: {}}, spin: {constant: 1}}\n" + joints + motions)
    assert deck.joints["cross"].axis_b == (0.0, 1.0, 0.0) and len(deck.motions) == 3
    four_bar = loads_deck(next(b for b in blocks if b.startswith("# four-bar")))
    assert [j.type for j in four_bar.joints.values()] == ["hinge"] * 4
    assert four_bar.motions[0].kind == "angle" and four_bar.motions[0].joint == "A"
    static = next(b for b in blocks if b.startswith("analysis:") and "static" in b)
    assert loads_deck(static).analysis.steps == 6
