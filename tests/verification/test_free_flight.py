"""Right-angle beam in free flight (inputs/free_flying_beam.yaml, after Simo & Vu-Quoc 1988).

Two members of length 10 (10 elements each), EA = GA = 1e6, EI = GJ = 1e3, rho A = 1,
rho I = 10, no supports; a dead force (0, 0, 10) f(t) and moment (0, 100, 200) f(t) at the
elbow with a triangular f (peak 1 at t = 2.5, 0 from t = 5): the load vectors are a variant
(see the deck). Free flight from t = 5 to 15, h = 0.05.

Measured after the loads end (t > 5), newmark (trapezoidal) / generalized-alpha rho_inf 0.9:

- linear momentum: (0, 0, 25) = the impulse 10 x 2.5, constant to 1e-13 with newmark (the
  equations sum to M vdot = 0 over the nodes, and the trapezoidal velocity update keeps the
  sum exactly). generalized-alpha: not exact at first -- the pseudo-acceleration a carries
  load history and decays like (-alpha_m / (1 - alpha_m))^n = (-0.727)^n, so p_z is off by
  1.0e-5 (4e-7 relative) at the first step after t = 5 and settles to 1e-13 within ~3 s
  (asserted: off by 1e-7 .. 1e-4 at first, constant to 1e-10 from t = 9 on);
- angular momentum about the origin (|L| = 540): not conserved exactly by either scheme
  (neither is an energy-momentum method), it wobbles without drift by 0.042 (newmark) /
  0.043 (generalized-alpha), 8e-5 relative; with h = 0.025 it is 0.0107: second order;
- energy (kinetic + strain = 301.6): oscillates, without drift, by 1.4e-4 relative with both
  schemes (3.6e-5 with h = 0.025: second order). With rho_inf = 0.9 and the excited
  frequencies well resolved (omega h <~ 0.4) the scheme's dissipation is far below this
  error, so the energy is NOT non-increasing step to step (it gains up to 8e-6 E on single
  steps, as newmark does); asserted for generalized-alpha: it never exceeds its value at
  t = 5 by more than the newmark error bound, and it ends no higher than newmark's.
- the motion is large: the members turn by 8.9 (elbow -> C) and 12.0 rad (elbow -> A)
  about the angular momentum axis by t = 15; the run completes with 2 Newton iterations per
  step (3 at most).

Run time: ~4.5 s per run at h = 0.05 (300 steps), ~8 s at h = 0.025.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mecano_py import api
from mecano_py.deck import loads_deck
from mecano_py.output import open_result

DECK = Path(__file__).resolve().parents[2] / "inputs" / "free_flying_beam.yaml"
LOAD_END = 5.0


class Flight:
    def __init__(self, text: str, out: Path) -> None:
        deck = loads_deck(text)
        model = api.build_model(deck)
        result = api.solve(model, deck, output=out)
        assert result.status == "completed", result.message
        with open_result(out) as res:
            self.t = np.asarray(res.times)
            self.p = np.asarray(res["momentum/linear"])
            self.h = np.asarray(res["momentum/angular"])
            self.energy = np.asarray(res["energy/kinetic"]) + np.asarray(res["energy/strain"])
            self.total = np.asarray(res["energy/total"])
            self.iterations = np.asarray(res["steps/iterations"])
            names = list(res.node_names)
            x = np.asarray(res["nodes/position"])
        self.elbow_to = {n: x[:, names.index(n)] - x[:, names.index("elbow")] for n in "AC"}
        self.free = self.t > LOAD_END + 1e-9


def variant(integrator: str | None = None, step: float | None = None) -> str:
    text = DECK.read_text()
    if integrator is not None:
        assert text.count("integrator: newmark") == 1
        text = text.replace("integrator: newmark", f"integrator: {integrator}")
    if step is not None:
        assert text.count("step: 0.05") == 1
        text = text.replace("step: 0.05", f"step: {step}")
    return text


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> dict[str, Flight]:
    folder = tmp_path_factory.mktemp("flight")
    return {
        "newmark": Flight(variant(), folder / "newmark.h5"),
        "alpha": Flight(variant("{scheme: generalized-alpha, rho_inf: 0.9}"),
                        folder / "alpha.h5"),
        "newmark-half": Flight(variant(step=0.025), folder / "half.h5"),
    }


def test_deck_is_the_documented_problem():
    deck = loads_deck(DECK.read_text())
    assert not deck.supports
    for beam in deck.beams.values():
        assert beam.elements >= 10
    model = api.build_model(deck)
    assert model.n_elements == 20
    assert not model.fixed.any()


def test_run_completes_with_large_motion(flights):
    f = flights["newmark"]
    assert f.t[-1] == pytest.approx(15.0)
    assert f.iterations[1:].max() <= 4
    axis = f.h[-1] / np.linalg.norm(f.h[-1])
    e1 = np.cross(axis, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    turns = {}
    for name, chord in f.elbow_to.items():
        phi = np.unwrap(np.arctan2(chord @ e2, chord @ e1))
        turns[name] = phi[-1] - phi[0]
    assert max(abs(v) for v in turns.values()) > 2 * np.pi     # measured 12.0 rad (A), 8.9 (C)
    assert min(abs(v) for v in turns.values()) > 2 * np.pi * 0.9


def test_newmark_linear_momentum_is_exact(flights):
    f = flights["newmark"]
    p = f.p[f.free]
    np.testing.assert_allclose(p[0], [0.0, 0.0, 25.0], atol=1e-9)   # the impulse 10 x 2.5
    assert np.abs(p - p[0]).max() < 1e-9 * 25                    # measured 1e-13


def test_generalized_alpha_linear_momentum_settles(flights):
    f = flights["alpha"]
    p = f.p[f.free]
    first = np.abs(p[0] - [0.0, 0.0, 25.0]).max()             # the pseudo-acceleration's memory
    assert 1e-7 < first < 1e-4                                   # measured 1.0e-5
    late = f.p[f.t > 9.0]
    np.testing.assert_allclose(late, np.broadcast_to([0.0, 0.0, 25.0], late.shape),
                               atol=1e-10)                       # measured 1e-13


@pytest.mark.parametrize("scheme", ["newmark", "alpha"])
def test_angular_momentum_is_conserved_to_second_order(flights, scheme):
    f = flights[scheme]
    h = f.h[f.free]
    drift = np.linalg.norm(h - h[0], axis=1).max() / np.linalg.norm(h[0])
    assert drift < 2e-4                                          # measured 7.8e-5 / 8.0e-5


def test_newmark_errors_are_second_order(flights):
    def errors(f: Flight) -> tuple[float, float]:
        h, e = f.h[f.free], f.energy[f.free]
        return (np.linalg.norm(h - h[0], axis=1).max(), np.ptp(e) / e[0])

    coarse, fine = errors(flights["newmark"]), errors(flights["newmark-half"])
    for c, fn in zip(coarse, fine, strict=True):
        assert 3.0 < c / fn < 5.0                                # measured 3.9 and 3.9


def test_newmark_energy_is_conserved_without_drift(flights):
    f = flights["newmark"]
    e = f.energy[f.free]
    assert np.ptp(e) / e[0] < 3e-4                               # measured 1.4e-4
    # no secular drift: the last second is as close to E(5) as the whole record allows
    assert abs(e[-20:].mean() / e[0] - 1) < 1e-4
    # the stored total (kinetic + strain - work of the loads) is flat as well
    total = f.total[f.free]
    assert np.ptp(total) < 3e-4 * e[0]


def test_generalized_alpha_energy_does_not_grow(flights):
    f, ref = flights["alpha"], flights["newmark"]
    e = f.energy[f.free]
    bound = np.ptp(ref.energy[ref.free]) / ref.energy[ref.free][0]
    assert e.max() / e[0] - 1 < bound                            # measured 8.6e-5 vs 1.4e-4
    assert e[-1] <= ref.energy[-1] * (1 + 1e-9)                  # it dissipates, a little
