"""`mecano check` (validate, write nothing) and `mecano inspect` (read a result file)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest


@pytest.fixture(scope="module")
def result_file(tmp_path_factory, mecano, bend45):
    out = tmp_path_factory.mktemp("inspect") / "bend45.h5"
    result = mecano("run", bend45, "-o", out, "-q")
    assert result.exit_code == 0, result.stderr
    return out


def test_check_prints_the_model_and_writes_nothing(mecano, bend45, tmp_path, monkeypatch):
    deck = tmp_path / "bend45.yaml"
    shutil.copy(bend45, deck)
    monkeypatch.chdir(tmp_path)
    result = mecano("check", deck)
    assert result.exit_code == 0, result.stderr
    out = result.stdout
    assert re.search(r"^\s*nodes\s+9$", out, re.M), out
    assert re.search(r"^\s*elements\s+8$", out, re.M), out
    assert re.search(r"^\s*dofs\s+54$", out, re.M), out  # 9 nodes x 6
    assert re.search(r"^\s*free dofs\s+48$", out, re.M), out  # the clamped root removed
    assert "valid" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bend45.yaml"]


def test_check_describes_error_controlled_steps(mecano, tmp_path):
    """An `accuracy` deck has no fixed step count: check says what controls the steps."""
    text = (Path(__file__).resolve().parents[2] / "inputs" / "heavy_top_joint.yaml").read_text(
        encoding="utf-8")
    assert text.count("  step: 0.001\n") == 1
    fixed, adaptive = tmp_path / "fixed.yaml", tmp_path / "adaptive.yaml"
    fixed.write_text(text, encoding="utf-8")
    adaptive.write_text(text.replace("  step: 0.001\n",
                                     "  step: 0.001\n  accuracy: {rtol: 1.0e-4}\n"),
                        encoding="utf-8")
    plain, controlled = mecano("check", fixed), mecano("check", adaptive)
    assert plain.exit_code == 0 and "1000 steps of 0.001" in plain.stdout, plain.stdout
    assert controlled.exit_code == 0, controlled.stderr
    assert "error-controlled steps (rtol 0.0001" in controlled.stdout, controlled.stdout
    assert "steps of 0.001" not in controlled.stdout


def test_check_bad_deck(mecano, bend45, tmp_path):
    deck = tmp_path / "bad.yaml"
    deck.write_text(bend45.read_text(encoding="utf-8").replace("to: tip", "to: B7"),
                    encoding="utf-8")
    result = mecano("check", deck)
    assert result.exit_code == 2
    assert "B7" in result.stderr
    assert result.stdout == ""


def test_inspect_node(mecano, result_file):
    result = mecano("inspect", result_file, "--node", "tip")
    assert result.exit_code == 0, result.stderr
    out = result.stdout
    assert "Cantilever 45-degree bend" in out
    assert re.search(r"^status:\s+completed$", out, re.M), out
    assert re.search(r"^steps:\s+7 stored", out, re.M), out
    match = re.search(r"final position: \(([^)]*)\)", out)
    assert match, out
    printed = [float(v) for v in match.group(1).split(",")]
    with h5py.File(result_file, "r") as f:
        tip = list(f["model/nodes/name"].asstr()[()]).index("tip")
        stored = f["nodes/position"][-1, tip]
    np.testing.assert_allclose(printed, stored, rtol=1e-5, atol=1e-5)


def test_inspect_without_node_lists_datasets(mecano, result_file):
    result = mecano("inspect", result_file)
    assert result.exit_code == 0, result.stderr
    for path in ("/nodes/position", "/nodes/rotation", "/steps/time", "/elements/resultant"):
        assert path in result.stdout
    assert "final position" not in result.stdout


def test_inspect_not_hdf5(mecano, bend45):
    result = mecano("inspect", bend45)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "HDF5" in lines[0], result.stderr


def test_inspect_missing_file(mecano, tmp_path):
    result = mecano("inspect", tmp_path / "gone.h5")
    assert result.exit_code == 2
    assert "gone.h5" in result.stderr


def test_inspect_hdf5_but_not_a_result(mecano, tmp_path):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3)
    result = mecano("inspect", other)
    assert result.exit_code == 2
    assert "not a mecano_py result" in result.stderr


def test_inspect_unknown_node(mecano, result_file):
    result = mecano("inspect", result_file, "--node", "tipp")
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "`tipp`" in lines[0]
    assert "tip" in lines[0].replace("`tipp`", "")


def test_inspect_shows_the_integrator_parameters_its_scheme_reads(mecano, tmp_path):
    """The settings line of the integrator had every scheme's parameters (`alpha: 0.05`
    beside `rho_inf` for generalized-alpha, found by a new user's audit): now only the
    scheme's own, and a one-node model reads `1 node` (`--json` keeps them all)."""
    import json

    deck = tmp_path / "point.yaml"
    deck.write_text("mecano: 1\nnodes:\n  c: [0, 0, 0]\nmasses:\n  p: {node: c, mass: 1, "
                    "inertia: [1, 1, 1]}\nanalysis: {type: dynamic, end: 0.002, step: 0.001, "
                    "integrator: {scheme: generalized-alpha, rho_inf: 0.8}}\n", encoding="utf-8")
    out = tmp_path / "point.h5"
    assert mecano("run", deck, "-q", "-o", out).exit_code == 0
    text = mecano("inspect", out, "--no-deck").stdout
    (line,) = [x for x in text.splitlines() if x.startswith("  integrator = ")]
    assert "rho_inf: 0.8" in line and "alpha" not in line.replace("generalized-alpha", "")
    assert "beta" not in line and "gamma" not in line
    assert "model:    1 node, " in text
    shown = json.loads(mecano("inspect", out, "--json").stdout)
    assert shown["settings"]["integrator"]["alpha"] == 0.05   # --json keeps every field


def test_inspect_shows_a_long_settings_mapping_whole(mecano, tmp_path):
    """An error-controlled run's `accuracy` settings (ten keys) were cut at the line's
    width (`... estim...`, found by a helper's audit), hiding `start` and `horizon`: a long
    mapping now goes on over continuation lines, each within the width, every key shown."""
    deck = tmp_path / "point.yaml"
    deck.write_text("mecano: 1\nnodes:\n  c: [0, 0, 0]\nmasses:\n  p: {node: c, mass: 1, "
                    "inertia: [1, 1, 1]}\nloads:\n  - {gravity: [0, 0, -9.81]}\n"
                    "analysis: {type: dynamic, end: 0.01, step: 0.001, "
                    "accuracy: {rtol: 1.0e-3, start: jerk, horizon: run}}\n", encoding="utf-8")
    out = tmp_path / "point.h5"
    assert mecano("run", deck, "-q", "-o", out).exit_code == 0
    lines = mecano("inspect", out, "--no-deck").stdout.splitlines()
    first = next(i for i, x in enumerate(lines) if x.startswith("  accuracy = {"))
    block = [lines[first]]
    while not block[-1].endswith("}"):
        block.append(lines[first + len(block)])
    assert len(block) > 1 and all(len(x) <= 96 for x in block), block
    assert all(x.startswith(" " * 14) for x in block[1:]), block
    text = " ".join(x.strip() for x in block)
    for key in ("rtol: 0.001", "atol: 0", "initial_step: null", "min_step: null",
                "max_step: null", "estimate: position", "accumulation: null", "horizon: run",
                "propagation: none", "start: jerk", "target: local}"):
        assert key in text, (key, text)
    assert "..." not in text
