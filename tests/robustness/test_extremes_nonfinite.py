"""No NaN or inf ever reaches the output file silently: decks that overflow.

Two guards exist (mecano_py/solvers/newton.py, mecano_py/output/hdf5.py): a non-finite
residual or linear solution makes the Newton iteration fail ("residual is not finite"),
so the increment is cut and the run ends `diverged` with the load level or time reached;
and the writer refuses any non-finite value of a converged step (status `failed`, the
message naming the field). Here each is reached by a deck, not by patching: a load of
1e200 that overflows the first Newton correction, a velocity whose inertia forces
overflow, and a spin whose kinetic energy (1e320) overflows although the motion does not.
"""

from __future__ import annotations

import textwrap

import h5py
import numpy as np
import pytest

from mecano_py import api

# the overflows are the point: numpy's RuntimeWarnings about them are expected
pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

CANTILEVER = textwrap.dedent("""\
    mecano: 1
    materials:
      m: {E: 1.0e7, nu: 0.0}
    sections:
      s: {material: m, rectangle: {width: 1.0, height: 1.0}}
    nodes:
      root: [0, 0, 0]
      tip: [10, 0, 0]
    beams:
      b: {section: s, from: root, to: tip, elements: 4}
    supports:
      root: clamp
    loads:
      - {node: tip, force: [LOAD, LOAD, 0]}
    analysis:
      steps: 2
      line_search: false
      max_cuts: 0
    """)

FREE_BODY = textwrap.dedent("""\
    mecano: 1
    nodes:
      c: [0, 0, 0]
    rigid_bodies:
      body: {node: c, mass: 1, inertia: [1, 2, 3]}
    initial:
      c: {velocity: [SPEED, 0, 0], angular_velocity: [0.01, SPEED, 0]}
    analysis:
      type: dynamic
      end: 0.01
      step: 0.001
      max_cuts: 2
    """)


def _stored_arrays_are_finite(path) -> int:
    with h5py.File(path, "r") as f:
        arrays = []
        f.visititems(lambda _n, o: arrays.append(o[()]) if isinstance(o, h5py.Dataset)
                     and o.dtype.kind == "f" else None)
        assert arrays
        assert all(np.all(np.isfinite(a)) for a in arrays)
        return len(f["steps/time"])


def _run(text: str, out):
    deck = api.loads_deck(text)
    return api.solve(api.build_model(deck), deck, output=out)


@pytest.mark.parametrize("load", ["1.0e200", "1.0e300"])
def test_overflowing_static_load_diverges_with_the_cause(load, tmp_path, mecano):
    out = tmp_path / "overflow.h5"
    res = _run(CANTILEVER.replace("LOAD", load), out)
    assert res.status == "diverged"
    assert "static analysis stopped at load level 0" in res.message
    assert "residual is not finite" in res.message
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "diverged" and "not finite" in f.attrs["message"]
    assert _stored_arrays_are_finite(out) == 1        # the initial state only
    deck = tmp_path / "overflow.yaml"
    deck.write_text(CANTILEVER.replace("LOAD", load), encoding="utf-8")
    result = mecano("run", deck, "-q")
    assert result.exit_code == 1, result.stderr
    assert "diverged" in result.stderr and "not finite" in result.stderr
    assert "Traceback" not in result.stderr


def test_overflowing_inertia_diverges_with_the_cause(tmp_path):
    """Speed 1e100: the gyroscopic and centrifugal terms (1e200 / h) overflow in the first
    step; every halving fails the same way."""
    out = tmp_path / "fast.h5"
    res = _run(FREE_BODY.replace("SPEED", "1.0e100"), out)
    assert res.status == "diverged"
    assert "dynamic analysis stopped at t = 0" in res.message
    assert "residual is not finite" in res.message
    assert _stored_arrays_are_finite(out) == 1


def test_overflowing_output_field_is_refused(tmp_path):
    """Speed 1e160: the motion itself is finite (free flight and a spin need no Newton
    correction), but the kinetic energy 1e320 overflows to inf. The writer refuses the step:
    the file says `failed` with the field named, and nothing non-finite is stored."""
    out = tmp_path / "energy.h5"
    with pytest.raises(ValueError, match=r"energy/kinetic.*non-finite"):
        _run(FREE_BODY.replace("SPEED", "1.0e160"), out)
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "failed"
        assert "energy/kinetic" in f.attrs["message"]
    assert _stored_arrays_are_finite(out) == 0
