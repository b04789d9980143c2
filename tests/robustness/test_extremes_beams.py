"""Beams at the extremes: slenderness L/r = 10 ... 1e5, EA L^2 / EI up to 1e12, cables.

What is checked (measured values in docs/robustness.md):

- No shear locking of the one-point element. A straight cantilever (circular section
  radius r, L = 1, E = 1e7, nu = 0.3, tip force giving w = 1e-4 L) is linear to
  (w / L)^2 = 1e-8. The two-node element with one-point (reduced) integration is exact
  for constant shear and, for the bending part, gives the tip deflection of N elements as

      w_N = P L^3 / (3 EI) (1 - 1 / (4 N^2)) + P L / (k G A)

  (one element by hand: the shear constraint theta = 2 w / L at the midpoint makes the
  bending energy 2 EI w^2 / L^3, so w_1 = P L^3 / (4 EI); the N-element value follows by
  the same algebra and is what the program reproduces to 1e-8). The error against the
  continuum (Timoshenko) deflection is therefore 1 / (4 N^2) of the bending part for every
  slenderness: a locking element would instead lose stiffness ratio (L / r)^2 = 1e10.
- Ill-conditioning (EA L^2 / EI = 4 (L / r)^2 up to 4e10): the Newton loop still reaches
  its convergence test (the scaled residual or, where the axial stiffness makes the
  tolerance unreachable, the round-off floor of docs/theory.md) and the answers stay right:
  the roll-up circle closes, the elastica matches Mattiasson's table, a stretched cable
  matches the elastic catenary.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from mecano_py import api
from mecano_py.output import open_result

INPUTS = Path(__file__).resolve().parents[2] / "inputs"
E, NU = 1.0e7, 0.3


def _solve(text: str, out: Path | None = None) -> api.RunResult:
    deck = api.loads_deck(text)
    return api.solve(api.build_model(deck), deck, output=out)


def _tip_index(result: api.RunResult, name: str = "tip") -> int:
    return result.model.node_names.index(name)


def _cantilever(slender: float, n: int, deflection: float,
                axial: float = 0.0) -> tuple[str, float, float]:
    """Deck of a circular cantilever L = 1 along x with a tip force along y (``axial``:
    along x instead); returns (text, P, continuum Timoshenko tip deflection)."""
    r = 1.0 / slender
    area, inertia = math.pi * r * r, math.pi * r**4 / 4
    k = 6 * (1 + NU) / (7 + 6 * NU)                       # Cowper, circle (docs/deck.md)
    g = E / (2 * (1 + NU))
    p = deflection * 3 * E * inertia                      # w_EB = P L^3 / 3 EI = deflection
    force = [axial, 0.0, 0.0] if axial else [0.0, p, 0.0]
    text = textwrap.dedent(f"""\
        mecano: 1
        materials:
          m: {{E: {E}, nu: {NU}}}
        sections:
          s: {{material: m, circle: {{radius: {r!r}}}}}
        nodes:
          root: [0, 0, 0]
          tip: [1, 0, 0]
        beams:
          b: {{section: s, from: root, to: tip, elements: {n}}}
        supports:
          root: clamp
        loads:
          - {{node: tip, force: {force!r}}}
        """)
    return text, p, p / (3 * E * inertia) + p / (k * g * area)


SLENDERNESS = (10.0, 1e2, 1e3, 1e4, 1e5)


@pytest.mark.parametrize("n", [1, 2, 8, 64])
@pytest.mark.parametrize("slender", SLENDERNESS)
def test_one_point_element_does_not_lock(slender, n):
    text, p, w_exact = _cantilever(slender, n, 1e-4)
    res = _solve(text)
    assert res.status == "completed", res.message
    assert max(r.iterations for r in res.records) <= 3
    w = res.state.x[_tip_index(res), 1]
    r = 1.0 / slender
    ei = E * math.pi * r**4 / 4
    kga = 6 * (1 + NU) / (7 + 6 * NU) * E / (2 + 2 * NU) * math.pi * r * r
    w_discrete = p * (1 - 0.25 / n**2) / (3 * ei) + p / kga
    # measured |w / w_N - 1| <= 1.4e-8 (the (w/L)^2 nonlinearity) except 0.7e-6 ... 2.4e-6
    # (varies with the iteration path) at L/r = 1e5, N = 8, where the iterations stop at the
    # round-off floor of EA (docs/theory.md); locking would be a factor, not 1e-5
    assert abs(w / w_discrete - 1) <= 1e-5
    # against the continuum: only the 1/(4 N^2) of the discretisation, never locking
    assert abs(w / w_exact - 1) <= 0.25 / n**2 + 1e-5


@pytest.mark.parametrize("slender", [1e4, 1e5])
def test_load_below_the_axial_round_off_is_not_ignored(slender):
    """w = 1e-7 L: the load is below eps EA of the axial dofs, so the round-off floor alone
    would accept the unloaded state at iteration 0 (it did, reporting w = 0); one iteration
    resolves it (newton.py: the floor never excuses a load not balanced at all)."""
    text, p, _ = _cantilever(slender, 64, 1e-7)
    res = _solve(text)
    assert res.status == "completed", res.message
    assert res.records[-1].iterations >= 1
    r = 1.0 / slender
    ei = E * math.pi * r**4 / 4
    w = res.state.x[_tip_index(res), 1]
    assert w == pytest.approx(p * (1 - 0.25 / 64**2) / (3 * ei), rel=1e-6)   # measured 1e-10


@pytest.mark.parametrize("stiff", [1e4, 1e7, 1e10])
def test_rollup_closes_at_huge_axial_to_bending_ratio(stiff, tmp_path):
    """inputs/rollup.yaml with EA = GA = stiff EI / L^2: the polygon closes exactly at t = 1
    (tip rotation 2 pi, q = -1) and t = 2 (4 pi, q = +1) whatever the ratio."""
    text = (INPUTS / "rollup.yaml").read_text()
    old = "EA: 1.0e4, GA2: 1.0e4, GA3: 1.0e4"
    assert text.count(old) == 1
    text = text.replace(old, f"EA: {stiff:.1e}, GA2: {stiff:.1e}, GA3: {stiff:.1e}")
    out = tmp_path / "roll.h5"
    res = _solve(text, out)
    assert res.status == "completed", res.message
    assert sum(r.cuts for r in res.records) == 0
    # measured 3 iterations per increment (60 in all) up to 1e8, 73 at 1e10
    assert res.iterations <= 80
    with open_result(out) as f:
        t = np.asarray(f.times)
        tip = np.asarray(f.node("tip").position)
        q = np.asarray(f.node("tip").rotation)
    for when, sign in ((1.0, -1.0), (2.0, 1.0)):
        i = int(np.argmin(abs(t - when)))
        assert t[i] == pytest.approx(when)
        # measured |tip| <= 3e-15 L: the regular polygon closes to round-off
        assert np.linalg.norm(tip[i]) <= 1e-10 * 10.0
        np.testing.assert_allclose(q[i], [sign, 0, 0, 0], atol=1e-10)


MATTIASSON = {0.1: (0.05643, 0.30172), 0.5: (0.38763, 0.71379), 1.0: (0.55500, 0.81061)}


@pytest.mark.parametrize("stiff,line_search", [(1e5, True), (1e10, False)])
def test_elastica_at_huge_axial_to_bending_ratio(stiff, line_search, tmp_path):
    """inputs/cantilever_tip_load.yaml (k = P L^2 / EI to 10) with EA = GA = stiff EI / L^2.

    At 1e10 the default energy line search slows Newton badly (3003 iterations, 498
    increments after cuts, against 62 at 1e5; see docs/robustness.md): the straight
    line of a Newton correction stretches the stiff members, so the line search shortens
    a step that the full correction gets right. Without it: 110 iterations in 10
    increments (8 to 14 each: the residual stays near its reference for ~6 iterations,
    dominated by the axial forces of the straight-line correction, then converges).
    """
    text = (INPUTS / "cantilever_tip_load.yaml").read_text()
    old = "EA: 1.0e5, GA2: 1.0e5, GA3: 1.0e5"
    assert text.count(old) == 1
    text = text.replace(old, f"EA: {stiff:.1e}, GA2: {stiff:.1e}, GA3: {stiff:.1e}")
    if not line_search:
        text = text.replace("  tolerance: 1.0e-8\n", "  tolerance: 1.0e-8\n  line_search: false\n")
    out = tmp_path / "elastica.h5"
    res = _solve(text, out)
    assert res.status == "completed", res.message
    assert max(r.iterations for r in res.records) <= 16       # measured 14 (8 at 1e5)
    assert res.iterations <= 130                               # measured 110 (62 at 1e5)
    assert sum(r.cuts for r in res.records) <= 2               # measured 2 (0 at 1e5)
    with open_result(out) as f:
        t = np.asarray(f.times)
        tip = np.asarray(f.node("tip").position)
    for when, (u_ref, v_ref) in MATTIASSON.items():
        i = int(np.argmin(abs(t - when)))
        assert t[i] == pytest.approx(when)
        u, v = (10.0 - tip[i, 0]) / 10.0, tip[i, 1] / 10.0
        # 40 elements: measured within 7e-5 of the 5-digit table (1e-4 at 1e5 is the
        # extensibility P / EA); 3e-4 covers both and 5e-6 of table rounding
        assert abs(u - u_ref) <= 3e-4 and abs(v - v_ref) <= 3e-4, (when, u, v)


def _catenary(span: float, ea: float, w: float) -> tuple[float, float]:
    """Elastic catenary (Irvine 1981) with unstretched length = span, ends level, weight w per
    unstretched length: (horizontal tension H, mid-span sag)."""
    weight = w * span

    def gap(h):
        return h * span / ea + 2 * h / w * math.asinh(weight / (2 * h)) - span

    h = brentq(gap, 1e-9 * weight, 1e9 * weight, xtol=1e-14 * weight, rtol=1e-15)
    v = weight / 2
    return h, w * span**2 / (8 * ea) + h / w * (math.sqrt(1 + (v / h) ** 2) - 1)


def _cable(stiff: float, n: int, steps: int) -> str:
    ea, span = 1.0e6, 10.0
    ei = ea * span**2 / stiff
    return textwrap.dedent(f"""\
        mecano: 1
        sections:
          s: {{stiffness: {{EA: {ea}, GA2: {ea}, GA3: {ea}, GJ: {ei!r}, EI2: {ei!r}, EI3: {ei!r}}}}}
        nodes:
          a: [0, 0, 0]
          b: [{span}, 0, 0]
        beams:
          c: {{section: s, from: a, to: b, elements: {n}}}
        supports:
          a: [x, y, z, rx]
          b: [x, y, z]
        loads:
          - {{beam: c, distributed_force: [0, 0, -1.0]}}
        analysis:
          steps: {steps}
        """)


@pytest.mark.parametrize("stiff", [1e8, 1e12])
def test_taut_cable_matches_the_elastic_catenary(stiff, tmp_path):
    """A straight beam pinned at both ends (span = its length), EA L^2 / EI = stiff, under
    its weight w = 1: a cable. The straight start has only the bending stiffness across
    (EI / L^3 ~ 1e-8 EA / L), the hardest start for Newton; it gets there in 10 increments.
    Sag 0.0777 = L / 129, tension H = 160.9."""
    h_ref, sag_ref = _catenary(10.0, 1.0e6, 1.0)
    sags = {}
    for n in (20, 40):
        out = tmp_path / f"cable{n}.h5"
        res = _solve(_cable(stiff, n, 10), out)
        assert res.status == "completed", res.message
        mid = res.model.node_names.index(f"c.{n // 2}")
        sags[n] = -res.state.x[mid, 2]
        with open_result(out) as f:
            reaction = np.asarray(f["supports/reaction"])[-1]
            names = [res.model.node_names[i] for i in np.asarray(f["model/supports/node"])]
        h = reaction[names.index("b"), 0]
        assert abs(abs(h) / h_ref - 1) <= 2e-3        # measured 1e-4 (40 elements)
    err = {n: abs(s / sag_ref - 1) for n, s in sags.items()}
    # measured 8.4e-4 (20), 2.1e-4 (40): the chord error, second order; the bending
    # stiffness (boundary layer sqrt(EI / H) <= 8e-3 L) does not show
    assert err[40] <= 4e-4
    assert 3.0 <= err[20] / err[40] <= 5.0


@pytest.mark.parametrize("slender", [1e3, 1e5])
def test_pure_tension_of_a_very_slender_beam(slender):
    """Tip force along the axis: the elongation is P L / EA exactly (constant axial strain)
    and nothing moves across, even at L/r = 1e5 (EA L^2 / EI = 4e10)."""
    r = 1.0 / slender
    ea = E * math.pi * r * r
    p = 1e-3 * ea                                       # strain 1e-3
    text, _, _ = _cantilever(slender, 16, 1e-4, axial=p)
    res = _solve(text)
    assert res.status == "completed", res.message
    tip = res.state.x[_tip_index(res)]
    assert tip[0] - 1.0 == pytest.approx(p / ea, rel=1e-9)
    assert np.all(np.abs(res.state.x[:, 1:]) <= 1e-14)
