"""`mecano run`: progress lines, the result file's contents, and where the file goes."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

import mecano_py

STEP_LINE = re.compile(r"^\s*step\s+(\d+)\s+t =\s*(\S+)\s+iterations\s+(\d+)\s+residual\s+(\S+)")
NODE_NAMES = {"root", "tip", *(f"bend.{k}" for k in range(1, 8))}


@pytest.fixture(scope="module")
def bend45_run(tmp_path_factory, mecano, bend45):
    """One run of the main job with -o; (invocation, output path)."""
    out = tmp_path_factory.mktemp("run") / "out.h5"
    result = mecano("run", bend45, "-o", out)
    return result, out


def without_output_file(deck_text: str) -> str:
    """The deck text with its `output:` section removed."""
    kept, found, _ = deck_text.partition("\noutput:")
    assert found, "the deck has an `output:` section"
    return kept + "\n"


def test_run_exits_0_and_prints_one_line_per_increment(bend45_run):
    result, out = bend45_run
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    steps = [STEP_LINE.match(line) for line in result.stdout.splitlines()]
    steps = [m for m in steps if m]
    assert [int(m.group(1)) for m in steps] == [1, 2, 3, 4, 5, 6]
    assert sum("step " in line for line in result.stdout.splitlines()) == 6
    with h5py.File(out, "r") as f:
        np.testing.assert_allclose([float(m.group(2)) for m in steps], f["steps/time"][1:],
                                   rtol=1e-5)
        assert [int(m.group(3)) for m in steps] == list(f["steps/iterations"][1:])
        residuals = [float(m.group(4)) for m in steps]
        np.testing.assert_allclose(residuals, f["steps/residual"][1:], rtol=1e-2)
    assert "completed" in result.stdout.splitlines()[-1]
    assert str(out) in result.stdout
    assert ": 9 nodes, 8 elements, 48 free dofs -> " in result.stdout.splitlines()[0]


def test_the_header_counts_in_the_singular_too(mecano, tmp_path):
    """A one-node model is `1 node, 0 elements` (it read `1 nodes`)."""
    deck = tmp_path / "point.yaml"
    deck.write_text("mecano: 1\nnodes:\n  c: [0, 0, 0]\nmasses:\n  p: {node: c, mass: 1, "
                    "inertia: [1, 1, 1]}\nanalysis: {type: dynamic, end: 0.002, step: 0.001}\n",
                    encoding="utf-8")
    result = mecano("run", deck, "-o", tmp_path / "point.h5")
    assert result.exit_code == 0, result.stderr
    assert ": 1 node, 0 elements, 6 free dofs -> " in result.stdout.splitlines()[0]


def test_quiet_prints_nothing(mecano, bend45, tmp_path):
    out = tmp_path / "quiet.h5"
    result = mecano("run", bend45, "-o", out, "-q")
    assert result.exit_code == 0, result.stderr
    assert result.stdout == ""
    assert result.stderr == ""
    assert out.is_file()


def test_result_file_contents(bend45_run, bend45):
    _, out = bend45_run
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "completed"
        assert f.attrs["message"] == ""
        assert f.attrs["program"] == "mecano_py"
        assert f.attrs["deck"] == bend45.read_text(encoding="utf-8")
        assert f.attrs["title"].startswith("Cantilever 45-degree bend")
        assert f.attrs["steps"] == 7

        time = f["steps/time"][:]
        assert time.shape == (7,)
        assert time[0] == 0.0
        np.testing.assert_allclose(time, np.linspace(0.0, 1.0, 7), rtol=0, atol=1e-12)
        iterations = f["steps/iterations"][:]
        assert iterations.shape == (7,)
        assert iterations[0] == 0 and np.all(iterations[1:] >= 1)
        assert f["steps/converged"][:].all()

        names = list(f["model/nodes/name"].asstr()[()])
        assert len(names) == 9
        assert set(names) == NODE_NAMES
        x0 = f["model/nodes/x0"][:]
        assert x0.shape == (9, 3)
        np.testing.assert_allclose(x0[names.index("root")], [0, 0, 0], atol=1e-12)
        np.testing.assert_allclose(x0[names.index("tip")],
                                   [29.289321881345245, 70.71067811865476, 0], rtol=1e-12)

        position = f["nodes/position"][:]
        assert position.shape == (7, 9, 3)
        np.testing.assert_allclose(position[0], x0, atol=1e-12)
        rotation = f["nodes/rotation"][:]
        assert rotation.shape == (7, 9, 4)
        np.testing.assert_allclose(np.linalg.norm(rotation, axis=-1), 1.0, atol=1e-10)
        np.testing.assert_allclose(rotation[0], np.tile([1.0, 0, 0, 0], (9, 1)), atol=1e-12)
        # the load is along +z: the tip ends well above the plane of the arc
        assert position[-1, names.index("tip"), 2] > 40.0

        assert f["elements/resultant"].shape == (7, 8, 6)


def test_default_output_is_deck_name_beside_the_deck(mecano, bend45, tmp_path, monkeypatch):
    deck = tmp_path / "decks" / "arc.yaml"
    deck.parent.mkdir()
    deck.write_text(without_output_file(bend45.read_text(encoding="utf-8")), encoding="utf-8")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    result = mecano("run", deck, "-q")
    assert result.exit_code == 0, result.stderr
    assert (deck.parent / "arc.h5").is_file()
    assert list(elsewhere.iterdir()) == []
    with h5py.File(deck.parent / "arc.h5", "r") as f:
        assert f.attrs["status"] == "completed"


def test_relative_output_file_is_resolved_against_the_deck_folder(mecano, bend45, tmp_path,
                                                                  monkeypatch):
    deck = tmp_path / "decks" / "job.yaml"
    (deck.parent / "results").mkdir(parents=True)
    text = without_output_file(bend45.read_text(encoding="utf-8"))
    deck.write_text(text + "output:\n  file: results/answer.h5\n", encoding="utf-8")
    elsewhere = tmp_path / "elsewhere"
    (elsewhere / "results").mkdir(parents=True)
    monkeypatch.chdir(elsewhere)
    result = mecano("run", deck, "-q")
    assert result.exit_code == 0, result.stderr
    assert (deck.parent / "results" / "answer.h5").is_file()
    assert list((elsewhere / "results").iterdir()) == []
    assert not (deck.parent / "job.h5").exists()


def test_dash_o_overrides_the_deck(mecano, bend45, tmp_path, monkeypatch):
    deck = tmp_path / "decks" / "bend45.yaml"
    deck.parent.mkdir()
    shutil.copy(bend45, deck)  # has `output: {file: bend45.h5}`
    monkeypatch.chdir(tmp_path)
    result = mecano("run", deck, "-o", "mine.h5", "-q")
    assert result.exit_code == 0, result.stderr
    assert (tmp_path / "mine.h5").is_file()  # a relative -o is relative to the cwd
    assert not (deck.parent / "bend45.h5").exists()
    assert not (deck.parent / "mine.h5").exists()


def _entry_point() -> list[str]:
    """The installed `mecano` script next to this Python, else `python -m mecano_py.cli`."""
    script = Path(sys.executable).parent / "mecano"
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-m", "mecano_py.cli"]


def test_real_process(bend45, tmp_path):
    deck = tmp_path / "bend45.yaml"
    shutil.copy(bend45, deck)
    env = dict(os.environ)
    # the package these tests import must also be the one the fallback `python -m` finds
    package_root = str(Path(mecano_py.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [package_root, env.get("PYTHONPATH")]))
    done = subprocess.run([*_entry_point(), "run", "bend45.yaml"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert sum(bool(STEP_LINE.match(line)) for line in done.stdout.splitlines()) == 6
    with h5py.File(tmp_path / "bend45.h5", "r") as f:
        assert f.attrs["status"] == "completed"
        assert f["nodes/position"].shape == (7, 9, 3)


@pytest.mark.parametrize("deck", ["bend45.yaml", "heavy_top.yaml"])
def test_a_reader_that_goes_away_does_not_stop_the_run(tmp_path, deck):
    """`mecano run DECK | head`: the progress lines stop, the run and its file do not."""
    out = tmp_path / "out.h5"
    package_root = str(Path(mecano_py.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [package_root, os.environ.get("PYTHONPATH")])))
    inputs = Path(__file__).resolve().parents[2] / "inputs"
    proc = subprocess.Popen([*_entry_point(), "run", str(inputs / deck), "-o", str(out)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()   # the reader is gone before the first line
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert b"error" not in stderr
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "completed"


@pytest.mark.parametrize("closed", ["stdin", "stdout", "stderr"])
def test_a_run_with_a_closed_standard_stream_completes(tmp_path, closed):
    """`mecano run DECK >&-` (a job started without stdout): Python then has sys.stdout =
    None, and the writer process's pipes may get the closed stream's number (the writer
    points 0-2 at /dev/null); the lines are dropped, the dynamic run completes with code 0.
    Before the fix: AttributeError on sys.stdout, and a writer that lost its pipe."""
    out = tmp_path / "top.h5"
    package_root = str(Path(mecano_py.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [package_root, os.environ.get("PYTHONPATH")])))
    deck = Path(__file__).resolve().parents[2] / "inputs" / "heavy_top.yaml"
    fd = {"stdin": 0, "stdout": 1, "stderr": 2}[closed]
    done = subprocess.run(["sh", "-c", f'exec "$@" {fd}>&-', "sh", *_entry_point(), "run",
                           str(deck), "-o", str(out)], env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, (done.stdout, done.stderr)
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "completed"


PENDULUMS = """\
mecano: 1
nodes:
  O: [0, 0, 0]
  P: [0, -1.0, 0]
rigid_bodies:
  rod1: {node: O, mass: 1.0, center_of_mass: [0, -0.5, 0], inertia: [0.08, 0.001, 0.08]}
  rod2: {node: P, mass: 0.5, center_of_mass: [0, -0.4, 0], inertia: [0.03, 0.0003, 0.03]}
joints:
  A: {type: hinge, nodes: [ground, O], axis: [0, 0, 1]}
  B: {type: hinge, nodes: [O, P], axis: [0, 0, 1]}
initial:
  O: {angular_velocity: [0, 0, 4.0]}
  P: {velocity: [VX, 0, 0], angular_velocity: [0, 0, -6.0]}
loads:
  - {gravity: [0, -9.81, 0]}
analysis: {type: dynamic, end: 0.02, step: 0.002, integrator: SCHEME}
"""


@pytest.mark.parametrize("scheme", ["newmark", "generalized-alpha"])
def test_warnings_are_printed_once_with_their_prefix(mecano, tmp_path, scheme, capsys):
    """The library's warnings reached stderr through Python's last-resort handler, bare, and
    the end-of-run ones a second time as `warning: …`. Now each is one `warning:` line: here
    the consistent initial velocities (P's velocity is not 4 = 4 rad/s x 1 m) during the
    run, and newmark's undamped multipliers (Cardona & Geradin 1989; measured: a 4.4e3 N
    jitter on a 48 N reaction over 6 s) at the end. Through the API: in result.warnings,
    nothing on stderr."""
    deck = tmp_path / "pendulums.yaml"
    deck.write_text(PENDULUMS.replace("VX", "3.0").replace("SCHEME", scheme),
                    encoding="utf-8")
    result = mecano("run", deck, "-q", "-o", tmp_path / "p.h5")
    assert result.exit_code == 0, result.stderr
    lines = result.stderr.splitlines()
    assert all(line.startswith("warning: ") for line in lines), lines
    assert sum("initial velocities made consistent" in line for line in lines) == 1
    undamped = [line for line in lines if "does not damp the joints' multipliers" in line]
    assert len(undamped) == (1 if scheme == "newmark" else 0)
    from mecano_py import api

    capsys.readouterr()
    run = api.solve(api.build_model(d := api.load_deck(deck)), d, output=None)
    assert capsys.readouterr().err == ""
    assert any("does not damp" in w for w in run.warnings) == (scheme == "newmark")


def test_warnings_of_a_real_process_are_printed_once(tmp_path):
    """Outside pytest's log capture, Python's last-resort handler printed the library's
    warnings bare beside the `warning:` lines (the end-of-run ones twice)."""
    deck = tmp_path / "pendulums.yaml"
    deck.write_text(PENDULUMS.replace("VX", "3.0").replace("SCHEME", "newmark"),
                    encoding="utf-8")
    env = dict(os.environ)
    package_root = str(Path(mecano_py.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [package_root, env.get("PYTHONPATH")]))
    done = subprocess.run([*_entry_point(), "run", "pendulums.yaml", "-q"], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 2 and all(line.startswith("warning: ") for line in lines), lines
    assert "initial velocities made consistent" in lines[0]
    assert "does not damp the joints' multipliers" in lines[1]
