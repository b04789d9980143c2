"""The round-off test of driven hinge-angle rows is relative to the angle
(mecano_py/solvers/newton.py, _violation): a row theta - f(t) is a difference of two
numbers of the angle's size, so past ~16 rad its round-off alone exceeded the absolute
16 eps, and every step took one more correction that could not lower it."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from mecano_py import api
from mecano_py.solvers.newton import CONSTRAINT_ROUNDOFF, _violation

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

from compiled_mechanisms import CRANK  # noqa: E402


class _Ev:
    def __init__(self, constraint, rows, angle):
        self.constraint = np.asarray(constraint, dtype=float)
        self.constraint_rows = np.asarray(rows)
        self.joint_angle = np.asarray(angle, dtype=float)


class _Model:
    length_scale = 2.0


def test_violation_divides_angle_rows_by_the_angle():
    eps = np.finfo(float).eps
    # a translation row (divided by the size 2), a hinge rotation row, a driven angle row
    # of joint 1 at 100 rad whose residual is 8 ulps of the angle
    rows = [[0, 0], [0, 4], [1, 6]]
    absolute, roundoff = _violation(_Model(), _Ev([4e-15, 3e-15, 8 * 100 * eps], rows,
                                                  [0.5, 100.0]))
    assert absolute == 8 * 100 * eps                 # the tolerance test: as before
    assert roundoff == 3e-15                         # the round-off test: 8 eps for the angle
    ev = _Ev([0.0, 0.0, 8 * 100 * eps], rows, [0.5, 100.0])
    assert _violation(_Model(), ev)[1] == 8 * eps < CONSTRAINT_ROUNDOFF
    ev = _Ev([0.0, 0.0, 8 * 0.5 * eps], rows, [0.5, 0.5])
    assert _violation(_Model(), ev)[1] == 4 * eps    # below 1 rad: absolute


def test_a_crank_driven_past_32_rad_takes_no_extra_corrections():
    """The rigid crank of benchmarks/compiled_mechanisms.py driven at 20 rad/s to 60 rad,
    interpreted: measured 1.970 iterations a step below 16 rad and 1.978 from 32 to 60 rad
    (2.353 there with the absolute test); allowed 0.05 apart."""
    text = CRANK.replace("END", "3.0").replace("KERNEL", "interpreted")
    deck = api.loads_deck(text)
    result = api.solve(api.build_model(deck), deck)
    assert result.ok
    t = np.array([r.time for r in result.records])
    it = np.array([r.iterations for r in result.records])
    low, high = it[20 * t <= 16].mean(), it[20 * t > 32].mean()
    assert abs(high - low) <= 0.05, (low, high)
