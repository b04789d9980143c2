"""`mecano batch` and `mecano run --set`: many decks in worker processes, one index.

The decks are copies of inputs/ shortened with overrides (2 load increments), so that the
whole module runs in seconds. Quantities in the index are compared with the result files
(exact: both are the same float64 numbers, one read back from the other).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py.batch import (
    Case,
    index_paths,
    parse_quantity,
    run_case,
    run_cases,
    write_index,
)
from mecano_py.errors import OptionError

BROKEN = ("mecano: 1\nnodes: {a: [0, 0, 0], b: [1, 0, 0]}\n"
          "beams:\n  b: {section: nope, from: a, to: b}\n")


def read_index(path: Path) -> dict[str, dict[str, str]]:
    with open(path, newline="") as fh:
        return {row["case"]: row for row in csv.DictReader(fh)}


def final_tip(path: str | Path) -> np.ndarray:
    with h5py.File(path, "r") as f:
        names = list(f["model/nodes/name"].asstr()[()])
        return f["nodes/position"][-1, names.index("tip")]


@pytest.fixture
def decks(tmp_path: Path, repo_root: Path) -> Path:
    folder = tmp_path / "decks"
    folder.mkdir()
    for name in ("bend45", "cantilever_tip_load", "four_bar"):
        shutil.copy(repo_root / "inputs" / f"{name}.yaml", folder)
    # a deck that diverges: one Newton iteration per increment, no step cutting
    text = (repo_root / "inputs" / "bend45.yaml").read_text()
    text = text.replace("file: bend45.h5", "file: diverges.h5")
    assert "max_iterations" not in text and "diverges.h5" in text
    (folder / "diverges.yaml").write_text(text.replace(
        "  tolerance: 1.0e-8", "  tolerance: 1.0e-8\n  max_iterations: 1\n  max_cuts: 0"))
    (folder / "broken.yaml").write_text(BROKEN)
    return folder


def test_batch_of_inputs_and_a_broken_deck(mecano, decks: Path, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    r = mecano("batch", str(decks / "*.yaml"), "-j", "2", "--set", "analysis.steps=2",
               "--quantity", "node:tip.position", "--quantity", "energy:strain")
    assert r.exit_code == 1, r.stderr                  # some cases did not complete
    rows = read_index(tmp_path / "index.csv")
    assert sorted(rows) == ["bend45", "broken", "cantilever_tip_load", "diverges", "four_bar"]
    status = {k: v["status"] for k, v in rows.items()}
    assert status == {"bend45": "completed", "broken": "failed",
                      "cantilever_tip_load": "completed", "diverges": "diverged",
                      "four_bar": "completed"}
    broken = rows["broken"]["message"]
    assert "broken.yaml:4" in broken and "unknown section `nope`" in broken
    assert rows["diverges"]["message"]
    # the failures are reported at the end, on stderr
    assert "broken: failed" in r.stderr and "diverges: diverged" in r.stderr
    for name in ("bend45", "cantilever_tip_load", "four_bar"):
        row = rows[name]
        out = Path(row["output"])
        assert out == decks / f"{name}.h5"             # each deck's own output setting
        assert json.loads(row["overrides"]) == {"analysis.steps": "2"}
        with h5py.File(out, "r") as f:
            assert f.attrs["status"] == "completed"
            assert json.loads(f.attrs["overrides"]) == {"analysis.steps": "2"}
            assert int(row["steps"]) == len(f["steps/time"]) >= 3
            # the index counts every Newton iteration, those of cut (retried) attempts too
            assert int(row["iterations"]) >= int(f["steps/iterations"][()].sum()) > 0
            assert float(row["energy:strain"]) == f["energy/strain"][-1]
        assert float(row["wall_time"]) > 0
    tip = final_tip(decks / "bend45.h5")
    assert [float(rows["bend45"][f"node:tip.position[{i}]"]) for i in range(3)] == list(tip)
    assert "no node `tip`" in rows["four_bar"]["message"]       # four_bar has no node `tip`
    assert rows["broken"]["node:tip.position[0]"] == ""
    with h5py.File(tmp_path / "index.h5", "r") as f:
        names = list(f["cases/case"].asstr()[()])
        assert names == list(rows)
        assert list(f["cases/status"].asstr()[()]) == [status[n] for n in names]
        q = f["quantities/node:tip.position"][()]
        assert q.shape == (5, 3)
        np.testing.assert_array_equal(q[names.index("bend45")], tip)
        assert np.isnan(q[names.index("broken")]).all()
        assert list(f["settings/analysis.steps"].asstr()[()]) == ["2"] * 5
        assert f.attrs["failed"] == 2


def test_bad_override_stops_the_batch_before_anything_runs(mecano, decks: Path,
                                                           tmp_path: Path) -> None:
    r = mecano("batch", str(decks / "bend45.yaml"), str(decks / "four_bar.yaml"),
               "--set", "analysis.stepz=2", "--index", tmp_path / "idx")
    assert r.exit_code == 2
    assert "--set analysis.stepz=2: unknown key `stepz`" in r.stderr
    assert not list(decks.glob("*.h5")) and not list(tmp_path.glob("idx*"))


def test_batch_input_errors(mecano, decks: Path, tmp_path: Path) -> None:
    r = mecano("batch", str(tmp_path / "none" / "*.yaml"))
    assert r.exit_code == 2 and "no deck matches" in r.stderr
    r = mecano("batch", str(decks / "bend45.yaml"), "--quantity", "tip")
    assert r.exit_code == 2 and "--quantity tip" in r.stderr
    # two decks with the same output file: refused before anything runs
    other = tmp_path / "other.yaml"
    other.write_text((decks / "bend45.yaml").read_text().replace("file: bend45.h5",
                                                                  "file: decks/bend45.h5"))
    r = mecano("batch", str(decks / "bend45.yaml"), str(other))
    assert r.exit_code == 2 and "would both write" in r.stderr
    assert not list(decks.glob("*.h5"))


def test_run_with_set(mecano, decks: Path, tmp_path: Path) -> None:
    out = tmp_path / "b.h5"
    r = mecano("run", decks / "bend45.yaml", "-q", "-o", out, "--set", "analysis.steps=1",
               "--set", "beams.bend.elements=4")
    assert r.exit_code == 0, r.stderr
    with h5py.File(out, "r") as f:
        assert json.loads(f.attrs["overrides"]) == {"analysis.steps": "1",
                                                    "beams.bend.elements": "4"}
        assert list(f["model/beams/element_count"][()]) == [4]
        assert f.attrs["deck"] == (decks / "bend45.yaml").read_text()   # deck as written
    r = mecano("run", decks / "bend45.yaml", "-q", "-o", out, "--set",
               "beams.bend.elemnts=4")
    assert r.exit_code == 2
    assert "--set beams.bend.elemnts=4: unknown key `elemnts` (did you mean `elements`?)" \
        in r.stderr
    r = mecano("run", decks / "bend45.yaml", "--set", "analysis")
    assert r.exit_code == 2 and "expected KEY=VALUE" in r.stderr


# -- worker crashes ----------------------------------------------------------------------------
# module-level so that worker processes can unpickle it (by reference to this module)

def crashing_runner(case: Case, quantities) -> object:
    """Runs the case, except the cases named `exit` (os._exit) and `kill` (SIGKILL)."""
    if case.name == "exit":
        os._exit(3)
    if case.name == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    if case.name == "raise":
        raise RuntimeError("a defect in the runner")
    return run_case(case, quantities)


SMALL = """\
mecano: 1
title: small cantilever, 2 elements, 2 load increments
sections:
  s: {stiffness: {EA: 1.0e4, GA2: 1.0e4, GA3: 1.0e4, GJ: 10, EI2: 10, EI3: 10}}
nodes: {root: [0, 0, 0], tip: [1, 0, 0]}
beams: {arm: {section: s, from: root, to: tip, elements: 2}}
supports: {root: clamp}
loads: [{node: tip, force: [0, 0, 1]}]
analysis: {type: static, steps: 2}
"""


def test_worker_crash_marks_only_that_case_failed(tmp_path: Path) -> None:
    deck = tmp_path / "small.yaml"
    deck.write_text(SMALL)
    cases = [Case(str(deck), (), str(tmp_path / f"{n}.h5"), n)
             for n in ("a", "exit", "b", "kill", "raise", "c")]
    results = run_cases(cases, jobs=2, runner=crashing_runner,
                        quantities=[parse_quantity("node:tip.position")])
    got = {r.case.name: (r.status, r.message) for r in results}
    assert [r.case.name for r in results] == [c.name for c in cases]     # in case order
    assert got["exit"] == ("failed", "worker process crashed (exit code 3)")
    assert got["kill"] == ("failed", "worker process crashed (killed by SIGKILL)")
    assert got["raise"] == ("failed", "internal failure (RuntimeError: a defect in the runner)")
    for name in "abc":
        assert got[name] == ("completed", "")
        r = results[[c.name for c in cases].index(name)]
        np.testing.assert_array_equal(r.quantities["node:tip.position"],
                                      final_tip(tmp_path / f"{name}.h5"))
    write_index(results, [parse_quantity("node:tip.position")], tmp_path / "crash")
    rows = read_index(tmp_path / "crash.csv")
    assert rows["kill"]["status"] == "failed" and "SIGKILL" in rows["kill"]["message"]


def test_many_worker_crashes_each_report_their_own_status(tmp_path: Path) -> None:
    """Regression: threads rerun crashed cases one per process; a thread starting a process
    polled the others' (multiprocessing's _cleanup) and two reads of one exit status left one
    with "exit code 255". Without batch._STATUS_LOCK this test failed in 8 of 10 runs (2
    cores); it also covers a pool that breaks while the cases are being queued (it hung or
    raised). `crash` imports nothing heavy: each worker starts in milliseconds."""
    from crashers import crash

    deck = tmp_path / "small.yaml"
    deck.write_text(SMALL)
    names = ["kill", "exit"] * 200
    cases = [Case(str(deck), (), str(tmp_path / f"{i}.h5"), n) for i, n in enumerate(names)]
    results = run_cases(cases, jobs=4, runner=crash)
    expected = {"kill": "worker process crashed (killed by SIGKILL)",
                "exit": "worker process crashed (exit code 3)"}
    wrong = [(i, r.case.name, r.message) for i, r in enumerate(results)
             if (r.status, r.message) != ("failed", expected[r.case.name])]
    assert not wrong, wrong


def test_sigterm_stops_the_batch_and_indexes_what_ran(tmp_path: Path, repo_root: Path) -> None:
    """SIGTERM to `mecano batch`: the running case closes its file as `interrupted`, the
    index is written, exit code 130."""
    long = SMALL.replace("analysis: {type: static, steps: 2}",
                         "analysis: {type: dynamic, end: 1000, step: 0.01}")
    (tmp_path / "long.yaml").write_text(long)
    env = {**os.environ, "PYTHONPATH": str(repo_root)}
    proc = subprocess.Popen([sys.executable, "-m", "mecano_py.cli", "batch", "long.yaml",
                             "-j", "1"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    out = tmp_path / "long.h5"
    deadline = time.monotonic() + 60

    def stored() -> int:   # steps on disk (0 while the file is not there or being written)
        try:
            with h5py.File(out, "r", locking=False) as f:
                return len(f["steps/time"])
        except (OSError, KeyError):
            return 0

    # a first block of steps on disk (0.5 s into the run; later on a loaded machine)
    while stored() < 1 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    rows = read_index(tmp_path / "index.csv")
    assert rows["long"]["status"] == "interrupted", rows
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "interrupted"
        assert 1 <= len(f["steps/time"]) == int(rows["long"]["steps"]) < 100001


# -- small parts -------------------------------------------------------------------------------

@pytest.mark.parametrize("text, path, group, name, component", [
    ("node:tip.position", "nodes/position", "nodes", "tip", None),
    ("node:tip.z", "nodes/position", "nodes", "tip", 2),
    ("node:bend.3.rotation.w", "nodes/rotation", "nodes", "bend.3", 0),
    ("node:bend.3.velocity", "nodes/velocity", "nodes", "bend.3", None),
    ("joint:elbow.angle", "joints/elbow/angle", "", "", None),
    ("support:root.reaction", "supports/reaction", "supports", "root", None),
    ("energy:strain", "energy/strain", "", "", None),
    ("energy.kinetic", "energy/kinetic", "", "", None),
    ("steps/time", "steps/time", "", "", None),
])
def test_parse_quantity(text, path, group, name, component) -> None:
    q = parse_quantity(text)
    assert (q.path, q.group, q.name, q.component) == (path, group, name, component)


@pytest.mark.parametrize("text", ["tip", "node:tip", "node:tip.speed", "joint:angle",
                                  "support:root.force", "beam:", "energy:"])
def test_parse_quantity_errors(text: str) -> None:
    with pytest.raises(OptionError):
        parse_quantity(text)


def test_index_paths(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert index_paths(None) == (tmp_path / "index.csv", tmp_path / "index.h5")
    assert index_paths(tmp_path) == (tmp_path / "index.csv", tmp_path / "index.h5")
    assert index_paths(tmp_path / "runs.csv") == (tmp_path / "runs.csv", tmp_path / "runs.h5")
    assert index_paths("runs") == (Path("runs.csv"), Path("runs.h5"))
    with pytest.raises(OptionError):
        index_paths(tmp_path / "missing" / "runs")


def test_a_completed_case_keeps_its_warnings_in_the_index(tmp_path: Path) -> None:
    """A batch prints nothing per case, so a completed run's warnings (here newmark's
    undamped multipliers on a hinged pendulum) go in its index message, as in its file;
    before, they were lost (or printed bare by the worker's last-resort log handler)."""
    deck = tmp_path / "pendulum.yaml"
    deck.write_text("mecano: 1\nnodes: {O: [0, 0, 0]}\n"
                    "rigid_bodies:\n  rod: {node: O, mass: 1, center_of_mass: [0, -0.5, 0], "
                    "inertia: [0.08, 0.001, 0.08]}\n"
                    "joints:\n  A: {type: hinge, nodes: [ground, O], axis: [0, 0, 1]}\n"
                    "loads:\n  - {gravity: [0, -9.81, 0]}\n"
                    "analysis: {type: dynamic, end: 0.01, step: 0.002, integrator: SCHEME}\n",
                    encoding="utf-8")
    text = deck.read_text()
    for scheme in ("newmark", "generalized-alpha"):
        deck.write_text(text.replace("SCHEME", scheme), encoding="utf-8")
        result = run_case(Case(str(deck), output=str(tmp_path / f"{scheme}.h5")))
        assert result.status == "completed"
        assert ("does not damp the joints' multipliers" in result.message) == \
            (scheme == "newmark")
        with h5py.File(tmp_path / f"{scheme}.h5", "r") as f:
            assert f.attrs["message"] == result.message
