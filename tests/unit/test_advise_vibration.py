"""`check --advise` on a beam started vibrating by initial velocities (no loads).

The inertia estimate of the load scale, mass (omega_0^2 size + v_0^2 / size), is that of a
rigid motion (centripetal). A beam whose initial velocities are no rigid motion vibrates
with inertia loads ~ m v omega_1 instead: on a simply supported beam (L = 1, EI = 1,
rho A = 1) started in its first mode with v_0 = 0.02 the estimate said "deforms by at most
6e-4 of its length: a rigid body would do within 0.001" while the run deflects by 2.0e-3 L.
The advice now adds the tip force that would store all the initial kinetic energy T in the
beam's cantilever bending, sqrt(2 T 3 EI / L^3), which bounds the vibration.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from mecano_py import advise, api


def vibrating_beam(v0: float, n: int = 16) -> str:
    init = "\n".join(f"  b.{j}: {{velocity: [0, {float(v0 * np.sin(np.pi * j / n))!r}, 0]}}"
                     for j in range(1, n))
    return f"""mecano: 1
sections:
  s:
    stiffness: {{EA: 1.0e4, GA2: 1.0e3, GA3: 1.0e3, GJ: 1.0, EI2: 1.0, EI3: 1.0}}
    inertia: {{mass: 1.0, J2: 1.0e-4, J3: 1.0e-4}}
nodes:
  a: [0, 0, 0]
  b: [1, 0, 0]
beams:
  b: {{section: s, from: a, to: b, elements: {n}}}
supports:
  a: [x, y, z, rx]
  b: [y, z]
initial:
{init}
analysis:
  type: dynamic
  end: 0.4
  step: 0.01
  integrator: newmark
"""


def largest_deflection(text: str, tmp_path: Path) -> float:
    deck = tmp_path / "beam.yaml"
    deck.write_text(text)
    out = tmp_path / "beam.h5"
    assert api.run(deck, output=out).status == "completed"
    with h5py.File(out, "r") as f:
        x = f["nodes/position"][()]
    return float(np.abs(x - x[0]).max())          # / L, L = 1


def rigid_findings(text: str) -> list:
    deck = api.loads_deck(text)
    found = advise.advise(deck, api.build_model(deck)).findings
    return [f for f in found if f.kind == "rigid-beam"]


def test_a_vibrating_beam_is_not_advised_rigid(tmp_path: Path) -> None:
    text = vibrating_beam(0.02)
    # the quarter period of mode 1 (pi^2 rad/s) is 0.16 s: the run reaches the amplitude
    # v0 / omega_1 = 2.0e-3 L, twice the advice's tolerance
    assert largest_deflection(text, tmp_path) > 2 * advise.DEFAULT_RTOL * 0.99
    assert rigid_findings(text) == []


def test_a_tiny_vibration_is_still_advised_rigid_with_a_true_bound(tmp_path: Path) -> None:
    text = vibrating_beam(1e-4)
    measured = largest_deflection(text, tmp_path)              # 1.0e-5 L
    (finding,) = rigid_findings(text)
    bound = float(finding.message.split("at most ")[1].split(" ")[0])
    assert measured < bound < advise.DEFAULT_RTOL              # 8.7e-5: a bound, as it says
