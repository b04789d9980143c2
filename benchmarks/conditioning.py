"""Conditioning of the constrained iteration matrix as the time step shrinks.

A pendulum (rigid body, 2 kg, inertia 1e-3) hung from a spherical joint, moving: one
time step of generalized-alpha from t = 0 for h = 1e-2 ... 1e-6. For each h it prints the
Newton iterations of the step, the constraint violation, and the 2-norm condition number of
the saddle-point matrix [[S, s B^T], [s B, 0]] with the scaling the solver uses
(s = mean |diag S|) and without it (s = 1): the unscaled one grows like h^-4, the scaled
one stays bounded (Bottasso, Bauchau & Cardona 2007).

    python benchmarks/conditioning.py
"""

from __future__ import annotations

import numpy as np

from mecano_py import api
from mecano_py.assembly import System
from mecano_py.deck import loads_deck
from mecano_py.solvers import dynamic
from mecano_py.solvers.newton import _saddle_point
from mecano_py.state import initial_state

DECK = """
nodes: {{bob: [1, 0, 0]}}
rigid_bodies: {{b: {{node: bob, mass: 2, inertia: [0.001, 0.001, 0.001]}}}}
joints: {{pivot: {{type: spherical, nodes: [ground, bob], point: [0, 0, 0]}}}}
initial: {{bob: {{velocity: [0, 3, 0], angular_velocity: [0, 0, 3]}}}}   # about the pivot
loads: [{{gravity: [0, -9.81, 0]}}]
analysis: {{type: dynamic, end: {h}, step: {h}}}
"""


def main() -> None:
    print(f"{'h':>8} {'iterations':>10} {'|Phi|':>9} {'cond scaled':>12} {'cond s = 1':>12}")
    for h in (1e-2, 1e-3, 1e-4, 1e-5, 1e-6):
        deck = loads_deck(DECK.format(h=h))
        model = api.build_model(deck)
        system = System(model)
        state, _ = dynamic.initial_dynamic_state(system, initial_state(model))
        settings = api.dynamic_settings(deck)
        captured = {}
        original = dynamic.newton_solve

        def spy(*args, _original=original, _captured=captured, **kwargs):
            out = _original(*args, **kwargs)
            _captured["report"], _captured["ev"] = out[2], out[1]
            return out

        dynamic.newton_solve = spy
        try:
            dynamic.solve_dynamic(system, state, settings)
        finally:
            dynamic.newton_solve = original
        ev, report = captured["ev"], captured["report"]
        k, b = ev.tangent, ev.constraint_jacobian
        scale = float(np.abs(k.diagonal()).mean())
        conds = [np.linalg.cond(_saddle_point(k, b, s).toarray()) for s in (scale, 1.0)]
        print(f"{h:8.0e} {report.iterations:10d} {np.abs(ev.constraint).max():9.1e} "
              f"{conds[0]:12.3e} {conds[1]:12.3e}")


if __name__ == "__main__":
    main()
