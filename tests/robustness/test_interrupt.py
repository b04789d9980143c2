"""Runs stopped from outside or from within keep a valid file with every converged step.

SIGINT / SIGTERM are sent to a real `mecano run` process once its file holds steps; the
stored steps must then be those of an uninterrupted run, bitwise: the solver is
deterministic and the writer stores its float64 arrays as they are (the step grid is
t_k = k h, so a run to the interrupted file's last time is the uninterrupted reference).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import mecano_py.solvers.dynamic
from mecano_py import api
from mecano_py.errors import OptionError
from mecano_py.output import open_result
from mecano_py.solvers.newton import NewtonReport

REPO = Path(__file__).resolve().parents[2]


def _top(tmp: Path, end: float, name: str = "top") -> Path:
    """inputs/heavy_top.yaml run to ``end`` (0.05 s steps, ~ms each: a long run is cheap).
    The interpreted step: the compiled one (solvers/compiled.py) would end the run before
    the signal comes."""
    text = (REPO / "inputs" / "heavy_top.yaml").read_text(encoding="utf-8")
    deck = tmp / f"{name}.yaml"
    deck.write_text(text.replace("end: 5.0", f"end: {end}").replace(
        "heavy_top.h5", f"{name}.h5").replace(
        "alpha: 0.05}", "alpha: 0.05, kernel: interpreted}"), encoding="utf-8")
    return deck


def _start(deck: Path, out: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "mecano_py.cli", "run", str(deck), "-o",
                             str(out), "-q", *extra], cwd=deck.parent, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stored_steps(path: Path) -> int:
    """Steps flushed so far, read without a lock while the run writes (0 if not readable yet:
    the file may not exist, or a write may be in progress)."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            return int(f["steps/time"].shape[0])
    except Exception:  # noqa: BLE001 - a half-written file: not readable yet, try again
        return 0


def _wait_for_steps(proc: subprocess.Popen, path: Path, count: int, timeout: float = 60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            pytest.fail(f"the run ended before it was stopped: {proc.communicate()}")
        if _stored_steps(path) >= count:
            return
        time.sleep(0.05)
    proc.kill()
    pytest.fail("the run wrote no steps in time")


def assert_prefix_of_uninterrupted(path: Path, tmp: Path) -> int:
    """Every stored step of ``path`` equals the uninterrupted run's step (bitwise)."""
    with h5py.File(path, "r") as f:
        steps = int(f["steps/time"].shape[0])
        t_last = float(f["steps/time"][-1])
        stored = {}
        f.visititems(lambda n, o: stored.__setitem__(n, o[()])
                     if isinstance(o, h5py.Dataset) and not n.startswith("model/") else None)
    reference = api.run(_top(tmp, t_last, "reference"), output=tmp / "reference.h5")
    assert reference.status == "completed" and reference.steps == steps
    with h5py.File(tmp / "reference.h5", "r") as f:
        for name, values in stored.items():
            assert values.shape[0] == steps, name
            np.testing.assert_array_equal(values, f[name][()], err_msg=name)
        assert set(stored) == {n for n in stored if n in f}
    return steps


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_leaves_interrupted_file_with_the_uninterrupted_steps(tmp_path, sig):
    deck = _top(tmp_path, 2000.0)          # 40000 steps: ~20 s or more; stopped after ~1 s
    out = tmp_path / "stopped.h5"
    proc = _start(deck, out)
    _wait_for_steps(proc, out, 30)
    with h5py.File(out, "r", locking=False) as f:
        # while it runs: `running`, no `steps` attribute, never mistaken for complete
        assert f.attrs["status"] == "running" and "steps" not in f.attrs
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "interrupted"
        if sig == signal.SIGTERM:
            assert f"signal {int(signal.SIGTERM)}" in f.attrs["message"]
        assert f.attrs["steps"] == f["steps/time"].shape[0] >= 30
        assert f["steps/converged"][:].all()
    assert deck.read_text(encoding="utf-8") == _top(tmp_path, 2000.0, "again").read_text(
        encoding="utf-8").replace("again.h5", "top.h5")          # the deck is never modified
    assert_prefix_of_uninterrupted(out, tmp_path)


def test_second_run_on_the_same_file_is_refused_and_corrupts_nothing(tmp_path):
    deck = _top(tmp_path, 2000.0)
    out = tmp_path / "shared.h5"
    first = _start(deck, out)
    _wait_for_steps(first, out, 10)
    second = _start(deck, out)
    _, stderr = second.communicate(timeout=120)
    assert second.returncode == 2, stderr
    assert f"output file {out} is in use by another run" in stderr
    assert "Traceback" not in stderr
    first.send_signal(signal.SIGINT)
    first.communicate(timeout=60)
    assert first.returncode == 130
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "interrupted"
    assert_prefix_of_uninterrupted(out, tmp_path)


def _failing_after(monkeypatch, count: int, failure):
    """Make the dynamic solver's step ``count`` + 1 fail: ``failure`` = "diverge" (Newton
    never converges, even halved) or an exception to raise."""
    real = mecano_py.solvers.dynamic.time_step
    calls = 0

    def step(system, base, h, p, newton, reference=0.0):
        nonlocal calls
        calls += 1
        if calls <= count:
            return real(system, base, h, p, newton, reference)
        if failure == "diverge":
            return base, None, NewtonReport(False, 3, 1.0, 1.0, reason="made to fail")
        raise failure

    monkeypatch.setattr(mecano_py.solvers.dynamic, "time_step", step)


def test_divergence_keeps_every_converged_buffered_step(tmp_path, monkeypatch):
    _failing_after(monkeypatch, 40, "diverge")
    out = tmp_path / "diverged.h5"
    result = api.run(_top(tmp_path, 5.0), output=out)
    monkeypatch.undo()
    assert result.status == "diverged" and "t = 2" in result.message
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "diverged" and f.attrs["message"] == result.message
        assert f.attrs["steps"] == 41                  # the initial state and 40 steps
    assert assert_prefix_of_uninterrupted(out, tmp_path) == 41


def test_exception_leaves_failed_status_with_the_message(tmp_path, monkeypatch):
    _failing_after(monkeypatch, 25, RuntimeError("boom in step 26"))
    out = tmp_path / "failed.h5"
    with pytest.raises(RuntimeError, match="boom"):
        api.run(_top(tmp_path, 5.0), output=out)
    monkeypatch.undo()
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "failed"
        assert f.attrs["message"] == "RuntimeError: boom in step 26"
        assert f.attrs["steps"] == 26
    assert assert_prefix_of_uninterrupted(out, tmp_path) == 26


def test_output_written_in_place_replaces_an_old_result_status_last(tmp_path):
    """The policy: the target is written in place (no temporary name), `running` until the
    status is set last; an earlier result at that path is replaced, not appended to."""
    deck = _top(tmp_path, 0.5)
    out = tmp_path / "top.h5"
    api.run(deck, output=out)
    seen = []

    def watch(record):
        with open_result(out) as f:       # the reader, while this process writes the file
            seen.append((f.status, "steps" in f.attrs))

    api.run(_top(tmp_path, 0.2, "shorter"), output=out, progress=watch)
    assert set(seen) == {("running", False)}
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "completed" and f["steps/time"].shape[0] == 5
    assert not [p for p in tmp_path.iterdir() if p.suffix not in (".yaml", ".h5")]


def test_writer_refuses_a_file_open_in_this_process(tmp_path):
    from mecano_py.output import ResultWriter

    out = tmp_path / "busy.h5"
    with ResultWriter(out, attrs={}, model={}, fields={"steps/time": ((), "f8")}) as writer:
        writer.append({"steps/time": 0.0})
        with pytest.raises(OptionError, match="in use by another run"):
            api.run(_top(tmp_path, 0.1), output=out)
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "completed" and list(f["steps/time"][:]) == [0.0]


def test_a_signal_during_a_write_waits_for_the_write_to_end(tmp_path, monkeypatch):
    """SIGINT sent while a block of steps is written is raised only once it is written."""
    from mecano_py.output import ResultWriter, hdf5

    out = tmp_path / "signal.h5"
    writer = ResultWriter(out, attrs={}, model={},
                          fields={"steps/time": ((), "f8"), "steps/other": ((), "f8")},
                          write_interval=1e9)
    for k in range(5):
        writer.append({"steps/time": float(k), "steps/other": -float(k)})
    real = hdf5._append_block

    def append_then_signal(dataset, start, block):
        real(dataset, start, block)
        os.kill(os.getpid(), signal.SIGINT)   # after the first field, before the second

    monkeypatch.setattr(hdf5, "_append_block", append_then_signal)
    with pytest.raises(KeyboardInterrupt):
        writer._flush_buffer()
    monkeypatch.undo()
    writer.close("interrupted", "test")
    with h5py.File(out, "r") as f:
        assert list(f["steps/time"][:]) == [0.0, 1.0, 2.0, 3.0, 4.0]
        assert list(f["steps/other"][:]) == [-0.0, -1.0, -2.0, -3.0, -4.0]
        assert f.attrs["status"] == "interrupted"
