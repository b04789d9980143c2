"""Mechanisms at the extremes: a four-bar through its change point, a linkage driven past its
reach, and models with dofs that nothing holds in dynamics (measured values in
docs/robustness.md).

The four-bars are inputs/four_bar.yaml (rigid links; hinge - universal - spherical - hinge,
the non-redundant joint set) with the geometry changed where said.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from mecano_py import api
from mecano_py.errors import ModelError
from mecano_py.output import open_result

FOUR_BAR = Path(__file__).resolve().parents[2] / "inputs" / "four_bar.yaml"


def _edit(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, f"the deck no longer contains `{old}` once"
    return text.replace(old, new)


def _parallelogram(analysis: str) -> str:
    """Ground A(0,0)-D(2,0) = 2, crank A-B = 1 (B starts at (0,1)), coupler B-C = 2, rocker
    D-C = 1: a parallelogram (Grashof's equality s + l = p + q), whose links all line up at
    crank angles pi/2 and 3 pi/2: the change points, where the parallelogram and the
    crossed (anti-parallelogram) branches meet and the joints' Jacobian loses rank."""
    t = FOUR_BAR.read_text()
    t = _edit(t, "  d: [4, 0, 0]", "  d: [2, 0, 0]")
    t = _edit(t, "center_of_mass: [2, 1, 0]", "center_of_mass: [1, 0, 0]")
    t = _edit(t, "center_of_mass: [0, 1.5, 0]", "center_of_mass: [0, 0.5, 0]")
    t = _edit(t, "axis_b: [1, -2, 0]", "axis_b: [0, 1, 0]")
    t = _edit(t, "point: [4, 3, 0]", "point: [2, 1, 0]")
    return _edit(t, "analysis:\n  type: static\n  steps: 36          # 10 degrees of crank per "
                    "increment\n", analysis)


def _branches(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rocker angle (hinge D, from the vertical, +z) on the parallelogram branch and on the
    crossed branch, for crank angles ``theta`` (hinge A)."""
    b = np.stack([-np.sin(theta), np.cos(theta)], axis=1)
    d = np.array([2.0, 0.0])
    c_par = b + np.array([2.0, 0.0])
    # the crossed branch: C mirrored across the line B-D (|BC| = 2, |DC| = 1 are kept)
    u = (d - b) / np.linalg.norm(d - b, axis=1)[:, None]
    rel = c_par - b
    c_cross = b + 2 * np.sum(rel * u, axis=1)[:, None] * u - rel
    phi = [np.arctan2(-(c[:, 0] - d[0]), c[:, 1] - d[1]) for c in (c_par, c_cross)]
    return phi[0], phi[1]


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _solve(text: str, out: Path) -> tuple[api.RunResult, dict]:
    deck = api.loads_deck(text)
    res = api.solve(api.build_model(deck), deck, output=out)
    with open_result(out) as f:
        data = {"t": np.asarray(f.times), "A": np.asarray(f["joints/A/angle"]),
                "D": np.asarray(f["joints/D/angle"]),
                "violation": np.asarray(f["steps/constraint_violation"]),
                "iterations": np.asarray(f["steps/iterations"])}
    return res, data


def test_parallelogram_through_its_change_points_statically(tmp_path):
    """Statics passes both change points but may change branch there: every state is on one
    of the two exact branches (to 1e-7 rad), and which one is reported in docs. Measured:
    it leaves the parallelogram for the crossed branch at pi/2 and comes back at 3 pi/2, so
    after one crank turn the rocker is back at 0 instead of 2 pi (both are solutions of
    the joints; a static analysis has no momentum to choose). A change of branch is now
    warned about: tests/robustness/test_diagnose.py."""
    res, d = _solve(_parallelogram("analysis:\n  type: static\n  steps: 36\n"),
                    tmp_path / "par.h5")
    assert res.status == "completed", res.message
    # the crank follows its drive 2 pi t at every stored increment (halvings included)
    np.testing.assert_allclose(d["A"], 2 * np.pi * d["t"], atol=1e-10)
    par, cross = _branches(d["A"])
    off = np.minimum(abs(_wrap(d["D"] - par)), abs(_wrap(d["D"] - cross)))
    # measured 1.3e-8 at a change point (where the joints lose rank the angle error goes
    # as the square root of the constraint violation, 1e-10), 1e-15 elsewhere
    assert off.max() <= 1e-7
    assert d["violation"].max() <= 1e-10
    # the hinge angle is continuous: no jump of 2 pi between increments of 10 degrees (the
    # crossed branch turns the rocker by up to 29.4 degrees per increment near 3 pi/2)
    assert np.abs(np.diff(d["D"])).max() <= math.radians(45)


def test_parallelogram_through_its_change_points_dynamically(tmp_path):
    """Driven at one turn per second (h = 1/72 s, 5 degrees per step), inertia carries the
    rigid links straight through both change points on the parallelogram branch: the
    rocker follows the crank, D = A, to 3e-8 rad, with up to 15 iterations at the change
    points (2 elsewhere)."""
    analysis = ("analysis:\n  type: dynamic\n  end: 1\n  step: 0.013888888888888888\n"
                "  integrator: generalized-alpha\n")
    text = _edit(_parallelogram(analysis), "turn: {ramp: {start: 0, end: 1, from: 0, to: 1}}",
                 "turn: {expression: t}")
    res, d = _solve(text, tmp_path / "par_dyn.h5")
    assert res.status == "completed", res.message
    np.testing.assert_allclose(d["A"], 2 * np.pi * d["t"], atol=1e-9)
    assert np.abs(d["D"] - d["A"]).max() <= 1e-6                 # measured 3.1e-8
    assert d["violation"].max() <= 1e-10
    assert d["iterations"].max() <= 25


def test_linkage_driven_past_its_reach_stops_at_the_toggle(tmp_path):
    """inputs/four_bar.yaml driven by its rocker (hinge D) to 1 rad: the rocker's reach ends
    where crank and coupler fold onto one line, phi_max = asin((25 - (sqrt(20) - 1)^2) / 24)
    = 0.569659. The run stops `diverged` at the last reachable increment with a message
    naming the load level and the drive; everything stored is exact kinematics."""
    t = _edit(FOUR_BAR.read_text(), "  - {joint: A, angle: 6.283185307179586, function: turn}",
              "  - {joint: D, angle: 1.0, function: turn}")
    t = _edit(t, "steps: 36", "steps: 20")
    res, d = _solve(t, tmp_path / "lock.h5")
    phi_max = math.asin((25 - (math.sqrt(20) - 1) ** 2) / 24)
    assert res.status == "diverged"
    assert "static analysis stopped at load level" in res.message
    assert "did not converge" in res.message
    reached = d["t"][-1]
    assert f"load level {reached:.6g}" in res.message
    # and the cause (tests/robustness/test_diagnose.py)
    assert "drive `D` (angle) asks for a position the linkage cannot reach" in res.message
    # the halvings (10 of 0.05) end within 0.05 / 2^10 = 5e-5 of the toggle; measured 3e-5
    assert phi_max - 6e-5 <= d["D"][-1] <= phi_max
    np.testing.assert_allclose(d["D"], d["t"] * 1.0, atol=1e-10)
    assert d["violation"].max() <= 1e-10
    # the stored crank angle follows Freudenstein's folded branch: |AC| = sqrt(25 - 24 sin)
    ac = np.sqrt(25 - 24 * np.sin(d["D"][-1]))
    assert ac == pytest.approx(math.sqrt(20) - 1, abs=1e-2)


# --- dofs without mass in dynamics ----------------------------------------------------------

def _dynamic(body: str) -> str:
    return textwrap.dedent("""\
        mecano: 1
        materials:
          m: {E: 2.1e11, nu: 0.3, density: DENSITY}
        sections:
          s: {material: m, rectangle: {width: 0.01, height: 0.01}}
        """) + textwrap.dedent(body) + textwrap.dedent("""\
        analysis:
          type: dynamic
          end: 0.01
          step: 0.001
        """)


CANTILEVER = """\
    nodes:
      root: [0, 0, 0]
      tip: [1, 0, 0]
    beams:
      b: {section: s, from: root, to: tip, elements: 4}
    supports:
      root: clamp
    loads:
      - {node: tip, force: [0, 1.0, 0]}
    """


def test_massless_supported_beam_in_dynamics_is_quasi_static():
    """A beam without density, clamped: no inertia, so each step is the static solution
    under f(t) P (the default ramp f = t). Handled (a warning says the initial accelerations
    are set to zero); the tip deflection equals the one-point element's static value
    P t L^3 / (3 EI) (1 - 1/(4 N^2)) + P t L / (k G A) to 1e-8."""
    text = _dynamic(CANTILEVER).replace("DENSITY", "0")
    deck = api.loads_deck(text)
    res = api.solve(api.build_model(deck), deck)
    assert res.status == "completed", res.message
    e, g, a = 2.1e11, 2.1e11 / 2.6, 1e-4
    inertia, k = 1e-8 / 12, 10 * 1.3 / (12 + 11 * 0.3)
    p = 1.0 * 0.01
    w = p / (3 * e * inertia) * (1 - 1 / 64) + p / (k * g * a)
    tip = res.state.x[res.model.node_names.index("tip")]
    assert tip[1] == pytest.approx(w, rel=1e-6)      # measured 1e-9 (nonlinearity 1e-10)


@pytest.mark.parametrize("load", ["", "loads:\n  - {node: c, moment: [0, 0, 1]}\n"])
def test_point_mass_without_rotary_inertia_is_named(load, mecano, tmp_path):
    """A lone point mass without `inertia`: its rotations have no mass, no stiffness and no
    support. It used to run on as long as no iteration was needed and, with a moment, to
    stop after 10 halvings with a bare `singular iteration matrix`; now a ModelError names
    the node and the dofs, and the CLI exits 2 with one line."""
    text = textwrap.dedent("""\
        mecano: 1
        nodes:
          c: [0, 0, 0]
        masses:
          p: {node: c, mass: 1}
        initial:
          c: {velocity: [1, 0, 0]}
        """) + load + "analysis: {type: dynamic, end: 0.01, step: 0.001}\n"
    deck = api.loads_deck(text)
    with pytest.raises(ModelError, match=r"no mass, no stiffness .*`c` \(rx, ry, rz\)"):
        api.solve(api.build_model(deck), deck)
    path = tmp_path / "pm.yaml"
    path.write_text(text, encoding="utf-8")
    result = mecano("run", path, "-q")
    assert result.exit_code == 2, result.stderr
    assert "`c` (rx, ry, rz)" in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_free_massless_beam_is_named():
    """A free beam without density: its rigid motions have neither mass nor stiffness (every
    dof has some stiffness, so the check is on K + M being singular at the start). It used
    to stop after 10 halvings with a bare `singular iteration matrix`; now a ModelError
    names the massless nodes."""
    text = _dynamic(CANTILEVER.replace("    supports:\n      root: clamp\n", ""))
    deck = api.loads_deck(text.replace("DENSITY", "0"))
    with pytest.raises(ModelError, match=r"K \+ M is singular .*massless nodes `root`, `tip`"):
        api.solve(api.build_model(deck), deck)


def test_free_massless_beam_with_a_massive_end_is_handled():
    """The same free massless beam carrying a point mass with rotary inertia at one end:
    the rigid motions now have inertia and the beam is quasi-static. Free flight of the
    mass under the tip force P f(t), f = t: y = P t^3 / (6 m) exactly; the trapezoidal rule
    (average acceleration) would give y_n = t^3/6 + h^2 t/12; the default generalized-alpha
    (rho_inf = 0.9) is measured 1.2e-4 off that (and 5e-3 off the exact value: h / t = 0.1)."""
    body = CANTILEVER.replace("    supports:\n      root: clamp\n",
                              "    masses:\n      p: {node: root, mass: 1, inertia: [1, 1, 1]}\n")
    deck = api.loads_deck(_dynamic(body).replace("DENSITY", "0"))
    res = api.solve(api.build_model(deck), deck)
    assert res.status == "completed", res.message
    t = res.state.time
    root = res.state.x[res.model.node_names.index("root")]
    tip = res.state.x[res.model.node_names.index("tip")]
    # the mass is at the root; the massless beam moves with it, so the system is the point
    # mass under the force P t plus the moment (tip - root) x P t about it (small here)
    h = 0.001
    assert root[1] == pytest.approx(t**3 / 6 + h * h * t / 12, rel=1e-3)
    assert np.all(np.isfinite(tip))


DOUBLE_PENDULUM_STATIC = textwrap.dedent("""\
    mecano: 1
    title: two rods on hinges about z, a dead force at the second, no gravity
    nodes:
      O: [0, 0, 0]
      P: [0, -1, 0]
    rigid_bodies:
      rod1: {node: O, mass: 1.0, center_of_mass: [0, -0.5, 0], inertia: [0.08, 0.001, 0.08]}
      rod2: {node: P, mass: 0.5, center_of_mass: [0, -0.4, 0], inertia: [0.03, 0.0003, 0.03]}
    joints:
      A: {type: hinge, nodes: [ground, O], axis: [0, 0, 1]}
      B: {type: hinge, nodes: [O, P], axis: [0, 0, 1]}
    loads:
      - {node: P, force: [1, 0, 0]}
    """)


def test_static_mechanism_names_the_motion_nothing_resists(mecano, tmp_path):
    """Statics of a linkage whose hinges nothing turns or holds: rigid bodies have no
    stiffness and the dead force none, so the tangent with the joints is singular at the
    start. It stopped with a bare `singular iteration matrix (Factor is exactly singular)`
    (found by a new user's audit); now the message names the motion: hinge A turns O about
    z, which carries P along x (|dx| = L |dθ|; P's own turn about B is the other half of
    the null space, mixed in by the SVD, so only the leading dofs are asserted)."""
    deck = api.loads_deck(DOUBLE_PENDULUM_STATIC)
    res = api.solve(api.build_model(deck), deck)
    assert res.status == "diverged"
    assert "singular iteration matrix" in res.message
    assert "has a motion that no stiffness, support or joint resists, mostly `O`" in res.message
    assert "(rz)" in res.message and "`type: dynamic`" in res.message
    path = tmp_path / "dp.yaml"
    path.write_text(DOUBLE_PENDULUM_STATIC, encoding="utf-8")
    result = mecano("run", path, "-q", "-o", tmp_path / "dp.h5")
    assert result.exit_code == 1 and "no stiffness, support or joint resists" in result.stderr


def test_a_held_mechanism_gets_no_such_clause():
    """The same linkage with both hinge angles driven (held at 0): the same force then
    converges, and the diagnosis finds no unresisted motion in its tangent (it is not a
    catch-all for every failure), while on the free linkage it does."""
    from mecano_py.assembly import System
    from mecano_py.solvers.diagnose import unresisted_motion

    held = DOUBLE_PENDULUM_STATIC + textwrap.dedent("""\
        motions:
          - {joint: A, angle: 0}
          - {joint: B, angle: 0}
        """)
    deck = api.loads_deck(held)
    model = api.build_model(deck)
    res = api.solve(model, deck)
    assert res.status == "completed", res.message
    system = System(model)
    assert unresisted_motion(system, system.initial_state(), 1.0) == ""
    free = api.loads_deck(DOUBLE_PENDULUM_STATIC)
    system = System(api.build_model(free))
    assert "`O` (rz)" in unresisted_motion(system, system.initial_state(), 1.0)
