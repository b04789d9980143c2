"""Cantilever under a dead tip force normal to its axis: the elastica (large deflections).

Reference: the inextensible, shear-rigid elastica. With s in [0, 1] (arc length / L) and
k = P L^2 / EI, the tip force P along +y normal to the undeformed axis x gives

    theta'' + k cos(theta) = 0,   theta(0) = 0 (clamp),   theta'(1) = 0 (no tip moment),
    x' = cos(theta),  y' = sin(theta),

solved here by shooting from the tip on the unknown tip angle (solve_ivp DOP853, rtol 1e-12,
brentq). It reproduces Mattiasson's (1981) tabulated tip displacements to all five
digits: u/L = 0.05643, 0.38763, 0.55500 and v/L = 0.30172, 0.71379, 0.81061 at k = 1, 5,
10 (reference: 0.056433, 0.387628, 0.554996 and 0.301721, 0.713792, 0.810609).

Program: inputs/cantilever_tip_load.yaml (L = 10, EI = 100, EA L^2/EI = GA L^2/EI = 1e5,
40 elements, 10 increments, stored at k = 1, 2, ..., 10). The error is measured as
|(u, v)_program - (u, v)_elastica| / |(u, v)_elastica|, relative to the tip displacement
magnitude, and must be below 0.5 %. Measured: 1.1e-4 (k = 1), 7.4e-5 (k = 5), 9.4e-5
(k = 10), the same for both formulations; 65 Newton iterations, no cut. What is left is
mostly the extensibility (P / EA = 1e-4): with 80 elements it stays at 1e-4 at k = 10.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from solved import SolvedDeck

DECK = Path(__file__).resolve().parents[2] / "inputs" / "cantilever_tip_load.yaml"
L = 10.0
EI = 100.0
P_FINAL = 10.0                        # tip force at t = 1: k = P L^2 / EI = 10
MATTIASSON = {1.0: (0.05643, 0.30172), 5.0: (0.38763, 0.71379), 10.0: (0.55500, 0.81061)}
FORMULATIONS = ("objective", "paper")


def _from_tip(theta_tip: float, k: float) -> np.ndarray:
    """Integrate from s = 1 (theta = theta_tip, theta' = 0) back to s = 0.

    Returns (theta(0), theta'(0), x(0) - x(1), y(0) - y(1)) for L = 1.
    """
    def rhs(_s, y):
        return [y[1], -k * np.cos(y[0]), np.cos(y[0]), np.sin(y[0])]

    sol = solve_ivp(rhs, (1.0, 0.0), [theta_tip, 0.0, 0.0, 0.0], method="DOP853",
                    rtol=1e-12, atol=1e-14)
    assert sol.success
    return sol.y[:, -1]


def elastica_tip(k: float) -> tuple[float, float, float]:
    """(u/L, v/L, tip angle) of the elastica: u towards the root, v along the force."""
    theta_tip = brentq(lambda a: _from_tip(a, k)[0], 1e-9, np.pi / 2 - 1e-12, xtol=1e-15)
    _, _, dx, dy = _from_tip(theta_tip, k)
    return 1.0 + dx, -dy, theta_tip        # x(1) = -dx, y(1) = -dy


@pytest.fixture(scope="module")
def reference() -> dict[float, tuple[float, float, float]]:
    return {k: elastica_tip(k) for k in (1.0, 5.0, 10.0)}


def test_reference_matches_mattiasson(reference):
    for k, (u, v) in MATTIASSON.items():
        ru, rv, angle = reference[k]
        print(f"k = {k:4.1f}: elastica u/L = {ru:.6f} v/L = {rv:.6f} (tip angle {angle:.6f}); "
              f"Mattiasson {u:.5f} {v:.5f}")
        assert abs(ru - u) < 6e-6 and abs(rv - v) < 6e-6       # five digits, rounded


def test_reference_small_load_is_linear():
    """k -> 0: v/L -> k/3 (Euler-Bernoulli) and u/L -> k^2/15 (shortening, to leading order)."""
    k = 1e-3
    u, v, _ = elastica_tip(k)
    assert v == pytest.approx(k / 3, rel=1e-6)
    assert u == pytest.approx(k**2 / 15, rel=1e-3)


class Run(SolvedDeck):

    def tip_at_k(self, k: float) -> tuple[float, float]:
        t = k * EI / (P_FINAL * L**2)
        i = int(np.argmin(np.abs(self.times - t)))
        assert abs(self.times[i] - t) < 1e-12, f"no stored step at k = {k}"
        x, y, z = self.tip[i]
        assert abs(z) < 1e-12
        return (L - x) / L, y / L


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Run]:
    folder = tmp_path_factory.mktemp("elastica")
    text = DECK.read_text()
    line = "    orientation: [0, 0, 1]"
    assert text.count(line) == 1
    return {form: Run(text.replace(line, f"    formulation: {form}\n{line}"),
                      folder / f"{form}.h5") for form in FORMULATIONS}


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("k", [1.0, 5.0, 10.0])
def test_tip_displacement_matches_elastica(runs, reference, formulation, k):
    u, v = runs[formulation].tip_at_k(k)
    ru, rv, _ = reference[k]
    err = np.hypot(u - ru, v - rv) / np.hypot(ru, rv)
    print(f"{formulation:9s} k = {k:4.1f}: u/L = {u:.5f} ({ru:.5f}), v/L = {v:.5f} ({rv:.5f}), "
          f"error {err:.1e} of the displacement, {abs(u - ru):.1e} / {abs(v - rv):.1e} of L")
    assert err < 5e-3


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_iterations(runs, formulation):
    run = runs[formulation]
    its = [r.iterations for r in run.result.records[1:]]
    print(f"{formulation}: {run.result.iterations} Newton iterations, per increment {its}")
    assert len(its) == 10 and all(r.cuts == 0 for r in run.result.records)
