"""Springs and dampers in whole analyses, against closed forms.

- A mass on a damped axial spring to the ground (m = 2, k = 800, c = 4: omega_0 = 20,
  zeta = 0.05) released with a velocity: the response against the analytic damped
  oscillation, the error falling as h^2 (trapezoidal Newmark is second order).
- A cantilever whose tip rests on a ground spring, small tip load: the tip deflection is
  P / (k + k_beam), k_beam the tip stiffness of the discretised beam. N two-node elements
  with one-point integration give the tip flexibility L^3/(3 EI) (1 - 1/(4 N^2)) exactly
  (shear-rigid limit; the shear term L / GA is < 1e-8 of it here), so with N = 10
  k_beam = 3 EI / L^3 / (1 - 1/400).
"""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import api
from mecano_py.deck import loads_deck
from mecano_py.output import open_result

OSCILLATOR = """
nodes: {b: [1, 0, 0]}
masses: {m: {node: b, mass: 2.0}}
springs: {s: {nodes: [ground, b], stiffness: 800, damping: 4, ground: [0, 0, 0]}}
supports: {b: [y, z, rx, ry, rz]}
initial: {b: {velocity: [1, 0, 0]}}
analysis: {type: dynamic, end: 1.0, step: STEP, integrator: newmark}
"""


def oscillator_error(step: float, tmp_path) -> float:
    deck = loads_deck(OSCILLATOR.replace("STEP", repr(step)))
    out = tmp_path / f"osc-{step}.h5"
    result = api.solve(api.build_model(deck), deck, output=out)
    assert result.status == "completed"
    with open_result(out) as res:
        t = res.times
        x = res.node("b").position[:, 0] - 1.0
    w0, zeta = 20.0, 0.05
    wd = w0 * np.sqrt(1 - zeta**2)
    exact = np.exp(-zeta * w0 * t) * np.sin(wd * t) / wd
    return float(np.abs(x - exact).max() / np.abs(exact).max())


def test_damped_oscillator_second_order(tmp_path):
    errors = [oscillator_error(h, tmp_path) for h in (0.004, 0.002, 0.001)]
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    print(f"damped oscillator: relative errors {errors}, rates {rates}")
    assert np.all(np.abs(rates - 2.0) < 0.2)
    assert errors[-1] < 2e-3


@pytest.mark.parametrize("k", [0.0, 10.0, 1000.0])
def test_cantilever_on_a_spring(k):
    ei, length, p = 100.0, 10.0, 1e-3
    spring = "" if k == 0 else (
        f"springs: {{s: {{nodes: [tip, ground], stiffness: {k}, ground: [10, -5, 0]}}}}")
    # the spring is along y (from the tip to (10, -5, 0)), the load along -y
    text = f"""
sections: {{s: {{stiffness: {{EA: 1e9, GA2: 1e9, GA3: 1e9, GJ: 100, EI2: {ei}, EI3: {ei}}}}}}}
nodes: {{root: [0, 0, 0], tip: [{length}, 0, 0]}}
beams: {{b: {{section: s, from: root, to: tip, elements: 10}}}}
supports: {{root: clamp}}
{spring}
loads: [{{node: tip, force: [0, {-p}, 0]}}]
"""
    deck = loads_deck(text)
    model = api.build_model(deck)
    result = api.solve(model, deck)
    tip = result.state.x[model.node_index["tip"]]
    n = 10
    expected = p / (k + 3 * ei / length**3 / (1 - 1 / (4 * n**2)))
    # linear regime: the geometric nonlinearity is O((deflection / L)^2) ~ 1e-9
    assert -tip[1] == pytest.approx(expected, rel=1e-5)
