"""`mecano study`: work-precision ladders on the heavy top (steps) and the 45-degree bend (mesh)."""

from __future__ import annotations

import json
import math
import re

import h5py
import numpy as np
import pytest

ROW = re.compile(r"^\s+(\S+)\s+(\w+)\s+(\d+)\s+(\d+)\s+([\d.]+)\s+(\S+)\s+(\S+)$", re.M)
ORDER = re.compile(r"order p = ([\d.]+) \((\w+)")


def _rows(block: str) -> list[tuple]:
    return [(m[0], m[1], int(m[2]), int(m[3]), float(m[4]),
             math.nan if m[5] == "-" else float(m[5]), math.nan if m[6] == "-" else float(m[6]))
            for m in ROW.findall(block)]


@pytest.fixture(scope="module")
def top_study(tmp_path_factory, mecano, repo_root):
    """The spherical-joint heavy top to t = 0.1 at h = 4, 2, 1 ms (2.5 s of solving)."""
    folder = tmp_path_factory.mktemp("study")
    result = mecano("study", repo_root / "inputs" / "heavy_top_joint.yaml",
                    "--steps", "0.004,0.002,0.001", "--set", "analysis.end=0.1",
                    "--quantity", "node:com.position", "-o", folder / "study.json",
                    "-o", folder / "study.h5", "--plot", folder / "study.png")
    return result, folder


def test_heavy_top_errors_fall_as_h_squared(top_study):
    result, _ = top_study
    assert result.exit_code == 0, result.stderr
    rows = _rows(result.stdout)
    assert [r[0] for r in rows] == ["h=0.004", "h=0.002", "h=0.001"]
    assert all(r[1] == "completed" for r in rows)
    assert [r[2] for r in rows] == [25, 50, 100]          # 0.1 / h steps
    p, source = ORDER.search(result.stdout).groups()
    # generalized-alpha (rho_inf = 0.9) is second order in h for the positions (Bruls,
    # Cardona & Arnold 2012). At 150 rad/s the top turns 0.15 to 0.6 rad per step, so the
    # O(h^3) terms still move the observed order: measured 2.07 here (2.02 with h down to
    # 5e-4); 2 +- 0.3 allows that and fails for a first-order (1) or wrong (3) ladder.
    assert source == "observed"
    assert abs(float(p) - 2.0) <= 0.3
    # the errors against Richardson's value halve twice per halving of h (same band)
    est = [r[6] for r in rows]
    for coarse, fine in zip(est, est[1:], strict=False):
        assert abs(math.log2(coarse / fine) - 2.0) <= 0.3, est
    assert rows[-1][5] == 0.0                             # the finest is the reference


def test_heavy_top_files_match_the_table(top_study):
    result, folder = top_study
    assert result.exit_code == 0, result.stderr
    png = (folder / "study.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000
    data = json.loads((folder / "study.json").read_text())
    rows = _rows(result.stdout)
    q = "node:com.position"
    assert data["quantities"] == [q] and data["ladder"] == "steps"
    for row, lv in zip(rows, data["levels"], strict=True):
        assert row[0] == lv["label"] and row[2] == lv["steps"] and row[3] == lv["iterations"]
        # the table prints 3 decimals of seconds and 4 significant digits of errors
        assert abs(row[4] - lv["wall_time"]) <= 5e-4
        np.testing.assert_allclose(row[5:7], [lv["error"][q], lv["estimated_error"][q]],
                                   rtol=5e-4, atol=0)
    rich = data["richardson"][q]
    p = float(ORDER.search(result.stdout).group(1))
    assert abs(p - rich["order"]) <= 5e-4 and rich["source"] == "observed"
    assert rich["finest_error"] == pytest.approx(data["levels"][-1]["estimated_error"][q])
    with h5py.File(folder / "study.h5", "r") as f:
        assert f["quantities/0"].attrs["name"] == q
        np.testing.assert_allclose(f["quantities/0/error"][()],
                                   [lv["error"][q] for lv in data["levels"]])
        assert list(f["levels/steps"][()]) == [lv["steps"] for lv in data["levels"]]


def test_bend45_mesh_ladder_converges_as_n_to_the_minus_2(mecano, bend45):
    result = mecano("study", bend45, "--elements", "bend=4,8,16,32",
                    "--quantity", "node:tip.position", "-q")
    assert result.exit_code == 0, result.stderr
    rows = _rows(result.stdout)
    assert [r[0] for r in rows] == ["bend=4", "bend=8", "bend=16", "bend=32"]
    p, source = ORDER.search(result.stdout).groups()
    # the two-node, one-point beam's nodal errors go as h^2 = N^-2 (docs/theory.md);
    # measured 1.99 on N = 8, 16, 32
    assert source == "observed" and abs(float(p) - 2.0) <= 0.3
    est = [r[6] for r in rows]
    for coarse, fine in zip(est, est[1:], strict=False):
        assert abs(math.log2(coarse / fine) - 2.0) <= 0.3, est


@pytest.mark.parametrize("args, words", [
    (("--quantity", "node:nowhere.position"), ["node:nowhere.position", "unknown node"]),
    (("--quantity", "tip.position"), ["tip.position", "expected node:NAME.FIELD"]),
    (("--quantity", "joint:pin.reaction"), ["unknown joint `pin`"]),
    (("--quantity", "node:tip.colour"), ["unknown node field `colour`"]),
])
def test_bad_quantity_exits_2(mecano, bend45, args, words):
    result = mecano("study", bend45, "--elements", "2,4", *args)
    assert result.exit_code == 2
    assert all(w in result.stderr for w in words), result.stderr
    assert result.stderr.count("\n") == 1 and result.stdout == ""


@pytest.mark.parametrize("args, words", [
    (("--steps", "0.1,0.05"), ["--steps", "static"]),
    (("--elements", "arm=2,4"), ["unknown beam `arm`"]),
    (("--elements", "2,x"), ["`x` is not an integer"]),
    (("--elements", "4"), ["at least two levels"]),
    (("--elements", "2,4", "--tolerance", "1e-4,1e-6,1e-8"), ["equal lengths"]),
    (("--elements", "2,4", "-o", "study.txt"), [".json or .h5"]),
])
def test_bad_options_exit_2(mecano, bend45, tmp_path, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    result = mecano("study", bend45, *args)
    assert result.exit_code == 2, result.stdout + result.stderr
    assert all(w in result.stderr for w in words), result.stderr
