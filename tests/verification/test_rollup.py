"""Roll-up of a cantilever by an end moment (inputs/rollup.yaml): pure bending, two turns.

M(t) = 2 pi EI / L * t about z at the tip of a straight cantilever (L = 10, 20 elements):
the exact tip rotation is theta = M L / EI = 2 pi t and the exact tip lies on the circle
x = (EI/M) sin theta, y = (EI/M) (1 - cos theta); t = 1 closes the beam into a circle,
t = 2 wraps it twice.

What the element gives: under a uniform moment every element has exactly the curvature
M / EI (both formulations), so the tip rotation is exact (to round-off, ~1e-14) and the
nodes form a regular polygon of side L/N. The polygon closes exactly at t = 1 and 2; in
between the tip is off the exact circle by the chord-versus-arc error

    |tip - exact| = (rho - R) * 2 |sin(theta / 2)|,   rho = (L/N) / (2 sin(theta / 2N)),
                                                         R = L / theta,
    ~ L theta |sin(theta/2)| / (12 N^2):  <= 7.5e-4 L in the first turn, 2.0e-3 L in the
                                          second, for N = 20.

So the tests check: the exact discrete solution (the polygon) to 1e-9 L at every stored
step; the exact circle to 1e-3 L over the first turn and to 2.5e-3 L (the bound above,
with margin) over the second; the closures at t = 1 and t = 2 to 1e-3 L; the unwrapped
tip rotation against M L / EI to 1e-9 rad (the brief asked for 1e-3).

Measured: both formulations, 20 increments, 3 Newton iterations each (60 in all, ~0.2 s
objective / 0.4 s paper), with the solver's default trust region (the first correction
of an increment is taken whole and bounds the later ones).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from solved import SolvedDeck

DECK = Path(__file__).resolve().parents[2] / "inputs" / "rollup.yaml"
L = 10.0
EI = 100.0
N = 20
FORMULATIONS = ("objective", "paper")


def deck_text(formulation: str) -> str:
    text = DECK.read_text()
    line = "    orientation: [0, 0, 1]"
    assert text.count(line) == 1
    return text.replace(line, f"    formulation: {formulation}\n{line}")


class Run(SolvedDeck):
    @property
    def q(self) -> np.ndarray:
        return self.tip_rotation

    @property
    def final_q(self) -> np.ndarray:
        return self.result.state.q[self.model.node_index["tip"]]

    @property
    def final_x(self) -> np.ndarray:
        return self.result.state.x[self.model.node_index["tip"]]

    @property
    def theta(self) -> np.ndarray:
        """Analytic tip rotation M L / EI at the stored steps."""
        return 2.0 * np.pi * self.times

    @property
    def angle(self) -> np.ndarray:
        """Tip rotation about z unwrapped from the quaternions (w, x, y, z)."""
        return np.unwrap(2.0 * np.arctan2(self.q[:, 3], self.q[:, 0]), period=4.0 * np.pi)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Run]:
    folder = tmp_path_factory.mktemp("rollup")
    return {form: Run(deck_text(form), folder / f"{form}.h5") for form in FORMULATIONS}


def exact_circle(theta: np.ndarray) -> np.ndarray:
    out = np.zeros((len(theta), 3))
    out[:, 0] = L
    nz = theta > 0
    r = L / theta[nz]
    out[nz, 0] = r * np.sin(theta[nz])
    out[nz, 1] = r * (1.0 - np.cos(theta[nz]))
    return out


def polygon(theta: np.ndarray) -> np.ndarray:
    """Tip of N equal chords of length L/N, each turned by theta/N from the last."""
    out = np.zeros((len(theta), 3))
    for i, th in enumerate(theta):
        phi = th / N
        angles = phi * (np.arange(N) + 0.5)      # each chord follows its mid-element triad
        out[i, 0] = (L / N) * np.sum(np.cos(angles))
        out[i, 1] = (L / N) * np.sum(np.sin(angles))
    return out


def step_at(run: Run, t: float) -> int:
    i = int(np.argmin(np.abs(run.times - t)))
    assert abs(run.times[i] - t) < 1e-12
    return i


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_closes_into_a_circle(runs, formulation):
    run = runs[formulation]
    i = step_at(run, 1.0)
    gap = np.linalg.norm(run.tip[i]) / L
    print(f"{formulation}: t = 1 tip {run.tip[i]}, |tip - root| / L = {gap:.1e}, q = {run.q[i]}")
    assert gap < 1e-3
    np.testing.assert_allclose(run.q[i], [-1.0, 0.0, 0.0, 0.0], atol=1e-3)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_two_turns(runs, formulation):
    run = runs[formulation]
    i = step_at(run, 2.0)
    assert i == len(run.times) - 1
    print(f"{formulation}: t = 2 tip {run.tip[i]}, q = {run.q[i]}")
    assert np.linalg.norm(run.tip[i]) / L < 1e-3
    np.testing.assert_allclose(run.q[i], [1.0, 0.0, 0.0, 0.0], atol=1e-3)
    # the final State carries the same (continuous) quaternion sign as the file
    np.testing.assert_allclose(run.final_q, run.q[i], atol=1e-12)
    np.testing.assert_allclose(run.final_x, run.tip[i], atol=1e-12)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_tip_rotation_is_ml_over_ei(runs, formulation):
    run = runs[formulation]
    angle = run.angle
    err = np.max(np.abs(angle - run.theta))
    print(f"{formulation}: max |tip rotation - M L / EI| = {err:.1e} rad over "
          f"{len(angle)} stored steps")
    assert np.all(np.diff(angle) > 0)
    assert err < 1e-9
    # planar: the rotation axis stays z
    assert np.max(np.abs(run.q[:, 1:3])) < 1e-12


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_tip_on_the_exact_discrete_polygon(runs, formulation):
    run = runs[formulation]
    err = np.max(np.linalg.norm(run.tip - polygon(run.theta), axis=1)) / L
    print(f"{formulation}: max |tip - polygon| / L = {err:.1e}")
    assert err < 1e-9


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_tip_on_the_exact_circle(runs, formulation):
    run = runs[formulation]
    err = np.linalg.norm(run.tip - exact_circle(run.theta), axis=1) / L
    first = run.times <= 1.0 + 1e-12
    bound = run.theta * np.abs(np.sin(run.theta / 2)) / (12 * N**2)
    print(f"{formulation}: max |tip - circle| / L: first turn {err[first].max():.2e}, "
          f"second turn {err[~first].max():.2e} (bound theta|sin(theta/2)|/(12 N^2): "
          f"{bound.max():.2e})")
    assert err[first].max() < 1e-3
    assert err.max() < 2.5e-3
    assert np.all(err <= 1.02 * bound + 1e-9)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_iterations(runs, formulation):
    run = runs[formulation]
    its = [r.iterations for r in run.result.records[1:]]
    print(f"{formulation}: {run.result.iterations} Newton iterations, per increment {its}")
    assert len(its) == 20
    assert all(r.cuts == 0 for r in run.result.records)
    assert max(its) <= 4
