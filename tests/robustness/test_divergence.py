"""Runs that stop early keep what converged: divergence, Ctrl-C, and non-finite values."""

from __future__ import annotations

import re
import textwrap

import h5py
import numpy as np
import pytest

import mecano_py.recording
import mecano_py.solvers.static

# A straight cantilever (EI = 1e7/12, L = 100) whose tip load bends it far beyond what 3
# Newton iterations and one cut can follow in one increment: the two small first increments
# converge, the jump to the full load cannot.
DIVERGING = textwrap.dedent("""\
    mecano: 1
    title: cantilever that cannot converge
    materials:
      steel: {E: 1.0e7, nu: 0.0}
    sections:
      sq:
        material: steel
        rectangle: {width: 1.0, height: 1.0}
    nodes:
      root: [0, 0, 0]
      tip: [100, 0, 0]
    beams:
      arm: {section: sq, from: root, to: tip, elements: 4}
    supports:
      root: clamp
    loads:
      - {node: tip, force: [0, 0, 1.0e3]}
    analysis:
      times: [1.0e-3, 2.0e-3, 1.0]
      max_iterations: 3
      max_cuts: 1
    """)


@pytest.fixture
def diverging_deck(tmp_path):
    deck = tmp_path / "diverging.yaml"
    deck.write_text(DIVERGING, encoding="utf-8")
    return deck


def test_divergence_exits_1_and_keeps_converged_steps(mecano, diverging_deck):
    result = mecano("run", diverging_deck, "-q")
    assert result.exit_code == 1, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    out = diverging_deck.with_suffix(".h5")
    assert out.is_file()
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "diverged"
        message = f.attrs["message"]
        time = f["steps/time"][:]
        assert len(time) >= 1 and time[0] == 0.0
        assert f["steps/converged"][:].all()
        assert f.attrs["steps"] == len(time)
        n = len(time)
        for path in ("nodes/position", "nodes/rotation", "elements/resultant", "steps/iterations"):
            assert f[path].shape[0] == n
            assert np.all(np.isfinite(f[path][:]))
    # with these increments, the first two converge and the third does not
    np.testing.assert_allclose(time, [0.0, 1.0e-3, 2.0e-3])
    assert message
    assert "diverged" in result.stderr
    reached = re.search(r"load level (\S+?):", result.stderr)
    assert reached, result.stderr
    assert float(reached.group(1)) == pytest.approx(time[-1])
    assert f"load level {time[-1]:.6g}" in message


def test_divergence_on_the_first_increment_keeps_the_initial_state(mecano, tmp_path):
    deck = tmp_path / "at-once.yaml"
    deck.write_text(DIVERGING.replace("times: [1.0e-3, 2.0e-3, 1.0]", "steps: 1"),
                    encoding="utf-8")
    result = mecano("run", deck, "-q")
    assert result.exit_code == 1, result.stderr
    assert "diverged" in result.stderr and "load level 0" in result.stderr
    with h5py.File(tmp_path / "at-once.h5", "r") as f:
        assert f.attrs["status"] == "diverged"
        assert list(f["steps/time"][:]) == [0.0]
        assert f["steps/converged"][:].all()
        np.testing.assert_allclose(f["nodes/position"][0], f["model/nodes/x0"][:])


def test_ctrl_c_exits_130_with_status_interrupted(mecano, bend45, tmp_path, monkeypatch):
    real = mecano_py.solvers.static.solve_static

    def interrupted_after_two(system, state, settings, on_step):
        seen = 0

        def store(st, ev, record):
            nonlocal seen
            on_step(st, ev, record)
            seen += 1
            if seen == 2:
                raise KeyboardInterrupt

        return real(system, state, settings, store)

    monkeypatch.setattr(mecano_py.solvers.static, "solve_static", interrupted_after_two)
    out = tmp_path / "stopped.h5"
    result = mecano("run", bend45, "-o", out, "-q")
    assert result.exit_code == 130, result.stderr
    assert "interrupted" in result.stderr
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "interrupted"
        assert len(f["steps/time"]) == 3  # the initial state and two increments
        assert f["steps/converged"][:].all()


def test_non_finite_values_are_never_written(mecano, bend45, tmp_path, monkeypatch):
    """A NaN reaching the writer stops the run as `failed`; the stored steps stay finite."""
    real_row = mecano_py.recording.StepRecorder.row
    calls = 0

    def row_with_nan(self, state, evaluation, record):
        nonlocal calls
        values = real_row(self, state, evaluation, record)
        calls += 1
        if calls == 3:
            values["nodes/position"] = np.full_like(values["nodes/position"], np.nan)
        return values

    monkeypatch.setattr(mecano_py.recording.StepRecorder, "row", row_with_nan)
    out = tmp_path / "nan.h5"
    result = mecano("run", bend45, "-o", out, "-q")
    assert result.exit_code == 1
    assert "internal failure" in result.stderr and "non-finite" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "failed"
        assert "non-finite" in f.attrs["message"]
        assert "nodes/position" in f.attrs["message"]
        assert len(f["steps/time"]) == 2
        for path in ("nodes/position", "nodes/rotation", "elements/resultant"):
            assert f[path].shape[0] == 2
            assert np.all(np.isfinite(f[path][:]))
