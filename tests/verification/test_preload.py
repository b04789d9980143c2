"""A dynamic run started from a static pre-load stays in that equilibrium.

A steel cantilever under its own weight: with `preload_steps` the run starts from the
static solution of the same deck (compared with the static analysis, to the Newton
tolerance) and does not move (velocities at round-off); without it, it starts straight
and vibrates about that equilibrium.
"""

from __future__ import annotations

import numpy as np

from mecano_py import api
from mecano_py.deck import loads_deck

BODY = """
materials: {steel: {E: 2.1e11, nu: 0.3, density: 7850}}
sections: {s: {material: steel, rectangle: {width: 0.01, height: 0.01}}}
nodes: {a: [0, 0, 0], b: [1, 0, 0]}
beams: {c: {section: s, from: a, to: b, elements: 10}}
supports: {a: clamp}
loads: [{gravity: [0, 0, -9.81]}]
"""


def solve(analysis: str):
    deck = loads_deck(BODY + analysis)
    model = api.build_model(deck)
    result = api.solve(model, deck)
    assert result.status == "completed", result.message
    return model, result


def test_preloaded_run_starts_at_rest_in_equilibrium():
    model, static = solve("analysis: {type: static, steps: 4}")
    _, dynamic = solve("analysis: {type: dynamic, end: 0.02, step: 0.001, preload_steps: 4}")
    tip = model.node_index["b"]
    deflection = static.state.x[tip, 2]
    assert deflection < -1e-3                   # it does sag (5.5 mm)
    # same equilibrium up to the Newton tolerance (1e-8 of the forces -> ~1e-8 relative)
    assert abs(dynamic.state.x[tip, 2] - deflection) <= 1e-6 * abs(deflection)
    # at rest: a velocity of 1e-6 m/s is 1e-3 of what the unloaded start reaches
    assert np.abs(dynamic.state.velocity).max() < 1e-6


def test_without_preload_it_vibrates():
    _, dynamic = solve("analysis: {type: dynamic, end: 0.02, step: 0.001}")
    assert np.abs(dynamic.state.velocity).max() > 1e-3
