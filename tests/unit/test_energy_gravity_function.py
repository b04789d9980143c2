"""`energy/total` with a gravity that changes in time (mecano_py/recording.py, field_work).

`energy/potential` is -sum g(t) . (m x + R s), the potential of the gravity of the time.
While a gravity `function` changes, that potential changes at fixed positions by
-c . dg (c = sum (m x + R s)), which is no work done on the structure; `total` used to
include it: a cantilever at a height of 10 m (length 5, weight 24.5 N) whose gravity is
ramped in over 0.5 s ended with total = m g h = 245 J instead of 0, and the energy monitor
warned that "the time step is probably far too large for the motion". The recorder now sums
that change by the trapezoidal rule (field_work) and `total` leaves it out: constant to
2.8e-7 J here (measured: the trapezoidal rule on c, which the sag changes), no warning, the same
with a results file, in memory (the monitor's block path) and through a restart. With a
constant gravity the sum is 0 to the bit (tests/robustness/test_restart.py: bitwise).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from mecano_py import api

DECK = """mecano: 1
title: cantilever at a height of 10 under its weight
sections:
  s:
    stiffness: {EA: 1.0e7, GA2: 1.0e6, GA3: 1.0e6, GJ: 8.0e3, EI2: 1.0e4, EI3: 1.0e4}
    inertia: {mass: 0.5, J2: 1.0e-4, J3: 1.0e-4}
nodes:
  root: [0, 0, 10]
  tip: [5, 0, 10]
beams:
  b: {section: s, from: root, to: tip, elements: 4}
supports:
  root: clamp
loads:
  - {gravity: [0, 0, -9.81]GRAVITY_FUNCTION}
analysis:
  type: dynamic
  end: 1.0
  step: 0.005
"""
MGH = 2.5 * 9.81 * 10          # the full weight's potential at the height (J)


def deck(tmp_path: Path, function: str) -> Path:
    path = tmp_path / "weight.yaml"
    path.write_text(DECK.replace("GRAVITY_FUNCTION", function))
    return path


def read(out: Path, name: str) -> np.ndarray:
    with h5py.File(out, "r") as f:
        return f[name][()]


def test_a_ramped_gravity_keeps_the_balance(tmp_path: Path) -> None:
    path = deck(tmp_path, ", function: {ramp: {start: 0, end: 0.5}}")
    result = api.run(path, output=tmp_path / "w.h5")
    assert result.status == "completed" and result.warnings == []
    total, potential = read(tmp_path / "w.h5", "energy/total"), read(tmp_path / "w.h5",
                                                                     "energy/potential")
    assert abs(potential[-1] - MGH) < 1e-2 * MGH          # the potential is the current one
    assert np.abs(total - total[0]).max() < 1e-8 * MGH     # measured 2.8e-7 J = 1.1e-9 MGH
    # in memory (the energy monitor alone reads the energies, in blocks): no warning either
    assert api.run(path, write=False).warnings == []
    # a restart from the middle of the ramp goes on with the same balance
    restarted = api.run(path, output=tmp_path / "r.h5", restart=tmp_path / "w.h5",
                        from_step=50)
    assert restarted.status == "completed"
    again = read(tmp_path / "r.h5", "energy/total")
    assert np.abs(again - total).max() < 1e-12 * MGH
    assert np.array_equal(read(tmp_path / "r.h5", "nodes/position"),
                          read(tmp_path / "w.h5", "nodes/position"))


def test_a_constant_gravity_is_unchanged(tmp_path: Path) -> None:
    path = deck(tmp_path, "")
    result = api.run(path, output=tmp_path / "c.h5")
    assert result.warnings == []
    total = read(tmp_path / "c.h5", "energy/total")
    kinetic, strain, potential = (read(tmp_path / "c.h5", f"energy/{n}")
                                  for n in ("kinetic", "strain", "potential"))
    work = read(tmp_path / "c.h5", "energy/external_work")
    # total is still exactly kinetic + strain + potential - external work
    assert np.array_equal(total, kinetic + strain + potential - work)
    assert np.abs(total - total[0]).max() < 1e-6 * MGH      # measured 1.9e-5 J
