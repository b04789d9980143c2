"""Restart from a stored step reproduces the uninterrupted run (issue 6, reliability).

Every comparison is against an uninterrupted run of the same deck, dataset by dataset.
Tolerance 1e-12 relative to each dataset's largest value: the restart restores the
solver's float64 arrays exactly (positions, quaternions with their sign, velocities,
accelerations, the generalized-alpha variable, multipliers, hinge angles, the paper
formulation's beam histories, Newton's force scale, a halved increment's step size), so
the continuation is in fact bitwise equal; 1e-12 leaves room only for round-off.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py import api
from mecano_py.errors import OptionError

REPO = Path(__file__).resolve().parents[2]
RTOL = 1e-12


def _slider_crank(tmp: Path, end: float, name: str) -> Path:
    """inputs/slider_crank.yaml shortened: 4 elements of the paper's formulation, hinges, a
    prismatic joint, rigid bodies, an attached node, a driven angle, generalized-alpha."""
    text = (REPO / "inputs" / "slider_crank.yaml").read_text(encoding="utf-8")
    text = text.replace("elements: 8, orientation", "elements: 4, formulation: paper, orientation")
    text = re.sub(r"\n  rod\.[4-7]: .*", "", text)   # the 4-element rod has nodes rod.1..3
    text = text.replace("end: 0.08", f"end: {end}").replace("slider_crank.h5", f"{name}.h5")
    deck = tmp / f"{name}.yaml"
    deck.write_text(text, encoding="utf-8")
    return deck


def _heavy_top(tmp: Path, end: float, every: int, name: str) -> Path:
    text = (REPO / "inputs" / "heavy_top.yaml").read_text(encoding="utf-8")
    text = text.replace("end: 5.0", f"end: {end}\n  output_every: {every}")
    deck = tmp / f"{name}.yaml"
    deck.write_text(text.replace("heavy_top.h5", f"{name}.h5"), encoding="utf-8")
    return deck


CUT_DECK = """\
mecano: 1
title: cantilever whose increments are halved (paper formulation, secant predictor)
materials:
  steel: {E: 1.0e7, nu: 0.0}
sections:
  sq: {material: steel, rectangle: {width: 1.0, height: 1.0}}
nodes:
  root: [0, 0, 0]
  tip: [100, 0, 0]
beams:
  arm: {section: sq, from: root, to: tip, elements: 4, formulation: paper}
supports:
  root: clamp
loads:
  - {node: tip, force: [0, 0, 1.0e3]}
analysis:
  times: [0.1, 0.4]
  max_iterations: 6
  predictor: true
"""


def assert_same_run(reference: Path, restarted: Path, from_step: int) -> None:
    """Every time history of ``restarted`` equals ``reference``'s (within RTOL)."""
    with h5py.File(reference, "r") as a, h5py.File(restarted, "r") as b:
        assert b.attrs["status"] == "completed" == a.attrs["status"]
        assert b.attrs["restart_step"] == from_step
        assert b.attrs["steps"] == a.attrs["steps"]
        paths = []
        a.visititems(lambda n, o: paths.append(n) if isinstance(o, h5py.Dataset) else None)
        histories = [p for p in paths if not p.startswith("model/")]
        assert "state/step" in histories and "nodes/position" in histories
        for path in histories:
            x, y = a[path][()], b[path][()]
            assert x.shape == y.shape, path
            if x.dtype.kind == "f":
                scale = max(float(np.abs(x).max(initial=0.0)), 1e-300)
                np.testing.assert_allclose(y, x, rtol=0, atol=RTOL * scale, err_msg=path)
            else:
                np.testing.assert_array_equal(y, x, err_msg=path)


@pytest.fixture(scope="module")
def crank(tmp_path_factory):
    """An uninterrupted slider-crank run of 10 steps, and its deck."""
    tmp = tmp_path_factory.mktemp("crank")
    deck = _slider_crank(tmp, 0.002, "crank")
    result = api.run(deck)
    assert result.status == "completed" and result.steps == 11
    return deck, result.output


def test_dynamic_restart_from_a_middle_step_with_joints_and_paper_beams(crank, tmp_path):
    deck, full = crank
    with h5py.File(full, "r") as f:
        # the state the restart needs is there: multipliers, hinge angles, beam histories
        assert f["state/multipliers"].shape[1] > 0 and f["state/joint_angle"].shape[1] == 4
        assert "state/history/0/rotation_gp" in f and "state/pseudo" in f
        assert list(f["state/step"][:]) == list(range(11))
    out = tmp_path / "continued.h5"
    result = api.run(deck, output=out, restart=full, from_step=4)
    assert result.status == "completed" and result.steps == 11
    assert_same_run(full, out, 4)


def test_dynamic_restart_continues_a_run_to_a_later_end(crank, tmp_path):
    """A run to t = 0.0012, restarted from its last step with the deck's end moved to
    0.002, gives the uninterrupted run to 0.002 (the step grid is t_k = k h)."""
    deck, full = crank
    short = _slider_crank(tmp_path, 0.0012, "short")
    first = api.run(short)
    assert first.steps == 7
    out = tmp_path / "longer.h5"
    api.run(deck, output=out, restart=first.output)      # the deck with the later end
    assert_same_run(full, out, 6)


def test_restart_of_a_run_that_stored_every_third_step(tmp_path):
    deck = _heavy_top(tmp_path, 0.5, 3, "top")           # steps 3, 6, 9 and the last, 10
    full = api.run(deck)
    with h5py.File(full.output, "r") as f:
        assert list(f["state/step"][:]) == [0, 3, 6, 9, 10]
    out = tmp_path / "top-restart.h5"
    api.run(deck, output=out, restart=full.output, from_step=2)
    assert_same_run(full.output, out, 2)


@pytest.mark.parametrize("from_step", [1, 3])
def test_static_restart_of_bend45(bend45, tmp_path, from_step):
    deck = tmp_path / "bend45.yaml"
    shutil.copy(bend45, deck)
    full = api.run(deck)
    out = tmp_path / "again.h5"
    api.run(deck, output=out, restart=full.output, from_step=from_step)
    assert_same_run(full.output, out, from_step)


def test_static_restart_inside_a_halved_increment_with_the_predictor(tmp_path):
    deck = tmp_path / "cut.yaml"
    deck.write_text(CUT_DECK, encoding="utf-8")
    full = api.run(deck)
    with h5py.File(full.output, "r") as f:
        inside = np.flatnonzero(f["state/next_step"][:] > 0)
        cuts = f["steps/cuts"][:]
    assert inside.size and cuts.max() > 0          # the deck does halve its increments
    for k in (int(inside[0]), int(inside[-1])):
        out = tmp_path / f"from-{k}.h5"
        api.run(deck, output=out, restart=full.output, from_step=k)
        assert_same_run(full.output, out, k)


def test_restart_in_place_replaces_the_file_when_done(tmp_path):
    deck = _heavy_top(tmp_path, 0.3, 1, "inplace")
    full = api.run(deck)
    reference = tmp_path / "reference.h5"
    shutil.copy(full.output, reference)
    result = api.run(deck, restart=full.output, from_step=2, in_place=True)
    assert result.output == full.output
    assert_same_run(reference, full.output, 2)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["inplace.yaml", "inplace.h5", "reference.h5"])     # no temporary file left


def test_restart_in_place_of_a_file_being_written_is_refused(tmp_path):
    """Another process holds the file with an HDF5 lock (as a running writer does): an
    in-place restart says so and changes nothing; a plain run onto that file likewise."""
    import subprocess
    import sys

    deck = _heavy_top(tmp_path, 0.1, 1, "busy")
    full = api.run(deck)
    before = full.output.read_bytes()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time, h5py\n"
         "f = h5py.File(sys.argv[1], 'r', locking=True)\nprint('ready', flush=True)\n"
         "sys.stdin.readline()\nf.close()", str(full.output)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "ready"
        with pytest.raises(OptionError, match="in use by another run"):
            api.run(deck, restart=full.output, in_place=True)
        with pytest.raises(OptionError, match="in use by another run"):
            api.run(deck, output=full.output)
    finally:
        holder.communicate("close\n", timeout=30)
    assert full.output.read_bytes() == before
    assert not list(tmp_path.glob(".busy.h5.restart-*"))


def test_a_deck_with_another_model_is_refused(crank, tmp_path):
    deck, full = crank
    text = deck.read_text(encoding="utf-8")
    other = tmp_path / "other.yaml"
    other.write_text(text.replace("B: [0.45, 0, 0]", "B: [0.46, 0, 0]"), encoding="utf-8")
    with pytest.raises(OptionError, match=r"differs .* in `nodes\.B\.x"):
        api.run(other, output=tmp_path / "x.h5", restart=full)
    other.write_text(text.replace("step: 0.0002", "step: 0.0001"), encoding="utf-8")
    with pytest.raises(OptionError, match=r"`analysis\.step`"):
        api.run(other, output=tmp_path / "x.h5", restart=full)
    other.write_text(text.replace("elements: 4,", "elements: 5,"), encoding="utf-8")
    with pytest.raises(OptionError, match=r"`beams\.rod\.elements`"):
        api.run(other, output=tmp_path / "x.h5", restart=full)
    assert not (tmp_path / "x.h5").exists()


def test_bad_restart_requests_are_refused(crank, tmp_path):
    deck, full = crank
    with pytest.raises(OptionError, match=r"out of range; .* steps 0 \.\. 10"):
        api.run(deck, output=tmp_path / "x.h5", restart=full, from_step=11)
    with pytest.raises(OptionError, match="does not exist"):
        api.run(deck, output=tmp_path / "x.h5", restart=tmp_path / "none.h5")
    old = tmp_path / "old.h5"
    shutil.copy(full, old)
    with h5py.File(old, "r+") as f:
        del f["state"]
    with pytest.raises(OptionError, match="no restart state"):
        api.run(deck, output=tmp_path / "x.h5", restart=old)


def test_cli_restart(mecano, crank, tmp_path):
    deck, full = crank
    out = tmp_path / "cli.h5"
    result = mecano("run", deck, "--restart", full, "--from-step", 5, "-o", out, "-q")
    assert result.exit_code == 0, result.stderr
    assert_same_run(full, out, 5)
    result = mecano("run", deck, "--from-step", 5, "-q")
    assert result.exit_code == 2 and "--restart" in result.stderr
    result = mecano("run", deck, "--restart", full, "--from-step", 99, "-o", out, "-q")
    assert result.exit_code == 2 and "out of range" in result.stderr
    assert "Traceback" not in result.stderr


PRELOADED = """\
mecano: 1
materials: {steel: {E: 2.1e11, nu: 0.3, density: 7850}}
sections: {s: {material: steel, rectangle: {width: 0.01, height: 0.01}}}
nodes: {a: [0, 0, 0], b: [1, 0, 0]}
beams: {c: {section: s, from: a, to: b, elements: 6, formulation: paper}}
supports: {a: clamp}
loads: [{gravity: [0, 0.5, -9.81]}]
analysis: {type: dynamic, end: 0.008, step: 0.001, preload_steps: 2, integrator: hht}
"""


def test_restart_of_a_preloaded_run_does_not_redo_the_preload(tmp_path):
    deck = tmp_path / "preloaded.yaml"
    deck.write_text(PRELOADED, encoding="utf-8")
    full = api.run(deck)
    with h5py.File(full.output, "r") as f:
        assert list(f["state/step"][:]) == list(range(9))   # the pre-load is not a step
    out = tmp_path / "again.h5"
    api.run(deck, output=out, restart=full.output, from_step=3)
    assert_same_run(full.output, out, 3)


def test_restart_with_the_spatial_rate_relations_is_bitwise(tmp_path):
    """``rotations: spatial`` keeps the state's material components (solvers/spatial.py):
    the restart file holds all a step needs, and the continued run equals the whole one."""
    text = (REPO / "inputs" / "heavy_top_joint.yaml").read_text(encoding="utf-8")
    text = text.replace("rho_inf: 0.9}", "rho_inf: 0.9, rotations: spatial}")
    text = text.replace("end: 1.0", "end: 0.02").replace("heavy_top_joint.h5", "top.h5")
    assert "rotations: spatial" in text and "end: 0.02" in text
    deck = tmp_path / "top.yaml"
    deck.write_text(text, encoding="utf-8")
    full = api.run(deck)
    assert full.status == "completed" and full.steps == 21
    out = tmp_path / "continued.h5"
    result = api.run(deck, output=out, restart=full.output, from_step=7)
    assert result.status == "completed"
    assert_same_run(full.output, out, 7)
    with h5py.File(full.output, "r") as a, h5py.File(out, "r") as b:
        np.testing.assert_array_equal(a["nodes/position"][()], b["nodes/position"][()])


@pytest.mark.parametrize("deck_name, over, from_step", [
    # a top on a spherical joint, default controller, from the 5th stored step
    ("heavy_top_joint", {"analysis.end": 0.05, "analysis.accuracy": {"rtol": 1e-4}}, 5),
    # every third accepted step stored, propagation and the jerk start (opt-in keys)
    ("heavy_top_joint", {"analysis.end": 0.05, "analysis.output_every": 3,
                         "analysis.accuracy": {"rtol": 1e-4, "propagation": "linear",
                                               "start": "jerk"}}, 4),
    # a beam (held structure: horizon 1 / omega_1), from the first step, before the
    # position estimate has its history
    ("spin_up", {"analysis.end": 1.5, "analysis.accuracy": {"rtol": 1e-5}}, 1),
])
def test_restart_of_an_error_controlled_run_takes_the_same_steps(tmp_path, deck_name, over,
                                                                 from_step):
    # the controller (proposed step, PI memory, accepted count, the run's start and horizon,
    # the position estimate's history) is stored with every step (/state/controller ...)
    deck = api.load_deck(REPO / "inputs" / f"{deck_name}.yaml", overrides=over)
    full = api.solve(api.build_model(deck), deck, output=tmp_path / "full.h5", progress=None)
    assert full.status == "completed" and full.steps > from_step + 2
    deck = api.load_deck(REPO / "inputs" / f"{deck_name}.yaml", overrides=over)
    again = api.solve(api.build_model(deck), deck, output=tmp_path / "again.h5",
                      restart=(tmp_path / "full.h5", from_step), progress=None)
    assert again.warnings == full.warnings
    assert_same_run(tmp_path / "full.h5", tmp_path / "again.h5", from_step)
    with h5py.File(tmp_path / "full.h5", "r") as f:
        assert f["state/controller"].shape[1] == 6 and f["state/controller"][0].tolist() == [0] * 6
