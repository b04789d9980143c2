"""The stability monitor of static runs (mecano_py/solvers/stability.py).

A cantilever column (L = 1, EI = 1, EA = GA = 1e7, 20 elements) under a dead axial tip load
P = t pi^2 EI / (4 L^2) with a lateral imperfection force H = eta P. With eta = 1e-3 and
increments of 0.05 P_cr the increment to 1.05 P_cr leaves the bent state (tip 0.129 L) for
the nearly straight equilibrium bent against the imperfection (-0.017 L), unstable above
P_cr, and the run follows it to the end, `completed` (docs/robustness.md, item 5). Its
stiffness there has two negative eigenvalues (the two planes of bending): the monitor
names the increment. With eta = 1e-2 the run stays on the bent, stable branch and nothing
is said; nor below P_cr. Conservative loads only: the monitor is off with a follower force.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py import api
from mecano_py.solvers.stability import StabilityMonitor, watched

P_CR = np.pi**2 / 4


def column(eta: float, levels: list[float], frame: str = "global") -> str:
    return f"""mecano: 1
sections:
  s: {{stiffness: {{EA: 1.0e7, GA2: 1.0e7, GA3: 1.0e7, GJ: 1.0, EI2: 1.0, EI3: 1.0}}}}
nodes:
  base: [0, 0, 0]
  tip: [1, 0, 0]
beams:
  col: {{section: s, from: base, to: tip, elements: 20}}
supports:
  base: clamp
loads:
  - {{node: tip, force: [{-P_CR!r}, {eta * P_CR!r}, 0], frame: {frame}}}
analysis:
  type: static
  times: {levels}
"""


def run(tmp_path: Path, text: str) -> tuple[api.RunResult, np.ndarray]:
    deck = tmp_path / "column.yaml"
    deck.write_text(text)
    out = tmp_path / "column.h5"
    result = api.run(deck, output=out)
    assert result.status == "completed"
    with h5py.File(out, "r") as f:
        names = list(f["model/nodes/name"].asstr()[()])
        return result, f["nodes/position"][:, names.index("tip"), 1]


def steps(dt: float, end: float) -> list[float]:
    return [round(dt * k, 10) for k in range(1, int(round(end / dt)) + 1)]


def test_a_jump_to_the_unstable_branch_is_named(tmp_path: Path) -> None:
    result, tip_y = run(tmp_path, column(1e-3, steps(0.05, 1.2)))
    assert tip_y[20] > 0.1 and tip_y[21] < 0       # bent at P_cr, then the straight branch
    (warning,) = result.warnings
    assert "t = 1.05 (increment 21) is unstable" in warning
    assert "2 negative eigenvalues" in warning and "Buckling" in warning


def test_a_stable_path_is_not_warned_about(tmp_path: Path) -> None:
    result, tip_y = run(tmp_path, column(1e-2, steps(0.05, 1.2)))
    assert np.all(tip_y[1:] > 0) and tip_y[-1] > 0.4          # the bent branch: 0.51 L
    assert result.warnings == []
    result, _ = run(tmp_path, column(0.0, steps(0.2, 0.8)))   # perfect, below P_cr
    assert result.warnings == []


def test_the_monitor_is_off_for_follower_loads_and_joints() -> None:
    deck = api.loads_deck(column(1e-3, [1.0], frame="body"))
    assert not watched(api.build_model(deck))
    deck = api.loads_deck(Path("inputs/four_bar.yaml").read_text())
    assert not watched(api.build_model(deck))
    deck = api.loads_deck(column(1e-3, [1.0]))
    model = api.build_model(deck)
    assert watched(model)


@pytest.mark.parametrize("rows", [1, 2])
def test_negative_eigenvalues_are_counted_against_round_off(rows: int) -> None:
    """A stiff axial dof (1e8) beside a soft bending one (1e-3 or -1e-3) and a skew part of
    1e-9: the soft one counts, round-off and the skew part do not."""
    class Rec:
        def __init__(self, index: float) -> None:
            self.index, self.time = index, 0.1 * index

    class Ev:
        def __init__(self, soft: float) -> None:
            k = np.diag([1e8, soft, 1.0])
            k[0, 1], k[1, 0] = 1e-9, -1e-9
            self.tangent = k

    monitor = StabilityMonitor.__new__(StabilityMonitor)
    monitor.system, monitor.active = None, True
    monitor.reference, monitor.first_unstable = None, None
    monitor.observe(None, Ev(1e-3), Rec(1))
    monitor.observe(None, Ev(-1e-12 if rows == 1 else -1e-3), Rec(2))
    if rows == 1:      # -1e-12 is below 10 x the skew norm (1.4e-9): not counted
        assert monitor.warnings() == []
    else:
        (warning,) = monitor.warnings()
        assert "t = 0.2 (increment 2)" in warning and "1 negative eigenvalue " in warning


def test_the_inertia_agrees_with_the_eigenvalues() -> None:
    """The count (a Cholesky factorisation, then the eigenvalues where it fails) equals the
    count of eigenvalues below -limit, an indefinite matrix with a zero diagonal included."""
    from mecano_py.solvers.stability import negative_eigenvalues

    rng = np.random.default_rng(1)
    for n, negatives in ((6, 0), (30, 3), (120, 7)):
        q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        lam = np.r_[-np.logspace(-3, 1, negatives), np.logspace(-2, 6, n - negatives)]
        k = (q * lam) @ q.T
        k = 0.5 * (k + k.T)
        assert negative_eigenvalues(k) == negatives
    saddle = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 2.0]])   # -1, 1, 2
    assert negative_eigenvalues(saddle) == 1
