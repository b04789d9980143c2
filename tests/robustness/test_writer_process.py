"""The writer process (mecano_py/output/writer_process.py): the file it writes is the
in-process writer's, dataset for dataset, and nothing is lost when either process ends
abruptly, or when the run is stopped by a signal to the whole process group.

Every test runs fresh processes: the writer is forked only by a process that has not
imported h5py (the CLI's solving process), never by this one.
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

REPO = Path(__file__).resolve().parents[2]
DRIVER = Path(__file__).with_name("writer_driver.py")
TIMES = ("started", "ended")    # the only attributes that may differ between two writes

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the writer process is used on Linux only")


def _env(**extra: str) -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [str(REPO), os.environ.get("PYTHONPATH")])), **extra)


def _cli(*args: str, cwd: Path, **env: str) -> subprocess.CompletedProcess:
    """`mecano` as a program (cli.entry: the writer process is allowed)."""
    return subprocess.run([sys.executable, "-m", "mecano_py.cli", *args], cwd=cwd,
                          env=_env(**env), capture_output=True, text=True, timeout=120)


def _driver(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(DRIVER), *args], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **kwargs)


def _contents(path: Path) -> tuple[dict, dict]:
    """Every dataset (values, dtype, chunks, filters) and the root attributes but the times."""
    datasets = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                datasets[name] = (obj[()], obj.dtype, obj.chunks, obj.compression,
                                  obj.shuffle, obj.maxshape)
        f.visititems(visit)
        attrs = {k: v for k, v in f.attrs.items() if k not in TIMES}
    return datasets, attrs


def _assert_same_file(a: Path, b: Path) -> None:
    da, aa = _contents(a)
    db, ab = _contents(b)
    assert sorted(da) == sorted(db)
    for name in da:
        (va, *meta_a), (vb, *meta_b) = da[name], db[name]
        assert meta_a == meta_b, name
        if va.dtype.kind == "O":
            assert va.tolist() == vb.tolist(), name
        else:
            np.testing.assert_array_equal(va, vb, err_msg=name)
    assert aa.keys() == ab.keys()
    for key in aa:
        assert str(aa[key]) == str(ab[key]), key


def _wait_for_status(path: Path, wanted: str, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            with h5py.File(path, "r", locking=False) as f:
                if f.attrs.get("status") == wanted:
                    return
        except OSError:
            pass    # being written
        time.sleep(0.05)
    pytest.fail(f"{path} did not reach status {wanted}")


def _state(pid: int) -> str:
    """The process's state letter in /proc (Z: a zombie)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc/*/stat)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue    # ended meanwhile
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def test_cli_run_writes_the_inline_file_without_h5py_in_the_solver(tmp_path):
    deck = REPO / "inputs" / "bend45.yaml"
    probe = tmp_path / "probe.txt"
    # the solving process says at its end whether it imported h5py (it must not: the
    # writer did)
    script = ("import sys\nfrom mecano_py.__main__ import main\ntry:\n    main()\n"
              f"finally:\n    open({str(probe)!r}, 'w').write(str('h5py' in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", script, "run", str(deck), "-q", "-o",
                           str(tmp_path / "process.h5")], env=_env(), capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert probe.read_text() == "False"
    inline = _cli("run", str(deck), "-q", "-o", str(tmp_path / "inline.h5"), cwd=tmp_path,
                  MECANO_WRITER="inline")
    assert inline.returncode == 0, inline.stderr
    _assert_same_file(tmp_path / "process.h5", tmp_path / "inline.h5")
    with h5py.File(tmp_path / "process.h5", "r") as f:
        assert f.attrs["status"] == "completed" and f.attrs["steps"] == 7


def test_blocks_over_many_writes_make_the_inline_file(tmp_path):
    """300 steps of six fields (strings, bool, int, a zero-length axis, a compressed one)
    through the protocol, against the in-process writer given the same steps."""
    for mode in ("process", "inline"):
        proc = _driver(mode, str(tmp_path / f"{mode}.h5"), "300")
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    _assert_same_file(tmp_path / "process.h5", tmp_path / "inline.h5")


def test_the_solving_process_does_not_import_h5py(tmp_path):
    proc = _driver("process", str(tmp_path / "p.h5"), "3")
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "h5py in the solving process: False" in out


def test_a_killed_solver_leaves_every_sent_step_and_status_failed(tmp_path):
    out = tmp_path / "killed.h5"
    proc = _driver("hang", str(out), "40")
    line = proc.stdout.readline()
    assert line.startswith("ready"), proc.communicate()
    # the writer ignores Ctrl-C and SIGTERM (the solver's close says how a run ended) and
    # blocks neither (it was forked with them held back)
    status = dict(row.split(":\t", 1) for row in
                  Path(f"/proc/{line.split()[1]}/status").read_text().splitlines()
                  if ":\t" in row)
    for signum in (signal.SIGINT, signal.SIGTERM):
        bit = 1 << (signum - 1)
        assert int(status["SigIgn"], 16) & bit and not int(status["SigBlk"], 16) & bit
    proc.kill()     # SIGKILL: no handler runs in the solving process
    proc.communicate(timeout=30)
    _wait_for_status(out, "failed")
    with h5py.File(out, "r") as f:
        assert f["steps/time"].shape == (40,) and f.attrs["steps"] == 40
        np.testing.assert_array_equal(f["steps/time"][()], 0.01 * np.arange(40))
        assert "ended without closing the file" in f.attrs["message"]


def test_a_killed_writer_is_reported_by_the_solver(tmp_path):
    out = tmp_path / "lost.h5"
    proc = _driver("lose-writer", str(out), "25", stdin=subprocess.PIPE)
    line = proc.stdout.readline()
    assert line.startswith("ready"), proc.communicate()
    writer = int(line.split()[1])
    os.kill(writer, signal.SIGKILL)
    end = time.monotonic() + 30
    while _state(writer) != "Z" and time.monotonic() < end:   # dead, not yet reaped
        time.sleep(0.01)
    stdout, stderr = proc.communicate("go\n", timeout=30)
    assert proc.returncode == 0, stderr
    assert ("raised WriterProcessError: the results writer process ended unexpectedly "
            "(killed by signal 9)") in stdout
    assert "closed" in stdout
    # the blocks written before the kill are in the file (status still `running`)
    with h5py.File(out, "r", locking=False) as f:
        assert f.attrs["status"] == "running"
        assert f["steps/time"].shape == (25,)


def _long_top(tmp_path: Path) -> tuple[Path, Path]:
    """inputs/heavy_top.yaml to t = 500 (a run stopped long before its end), interpreted
    steps (the compiled ones would write blocks of many steps at once); its output file."""
    text = (REPO / "inputs" / "heavy_top.yaml").read_text(encoding="utf-8")
    deck = tmp_path / "top.yaml"
    deck.write_text(text.replace("end: 5.0", "end: 500.0").replace(
        "alpha: 0.05}", "alpha: 0.05, kernel: interpreted}"), encoding="utf-8")
    return deck, tmp_path / "top.h5"


def _wait_for_steps(proc: subprocess.Popen, out: Path, timeout: float = 20.0) -> None:
    """Until the file being written holds a first block of steps."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, "the run ended early"
        try:
            with h5py.File(out, "r", locking=False) as f:
                if f["steps/time"].shape[0] > 0:
                    return
        except (OSError, KeyError):
            pass
        time.sleep(0.05)
    pytest.fail(f"{out} got no steps")


def test_a_signal_to_the_process_group_ends_the_run_interrupted(tmp_path):
    deck, out = _long_top(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "mecano_py.cli", "run", str(deck), "-q",
                             "-o", str(out)], env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    _wait_for_steps(proc, out, timeout=60)   # a first block (written 0.5 s into the run)
    os.killpg(proc.pid, signal.SIGINT)   # Ctrl-C at a terminal: both processes get it
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "interrupted"
        steps = f["steps/time"].shape[0]
        assert steps == f.attrs["steps"] and steps > 1
        assert np.all(np.diff(f["steps/time"][()]) > 0)


@pytest.mark.parametrize("case", ["bad deck", "--help", "no deck"])
def test_a_run_that_stops_before_its_file_makes_none_and_leaves_no_writer(tmp_path, case):
    deck = tmp_path / "bad.yaml"
    deck.write_text((REPO / "inputs" / "bend45.yaml").read_text(encoding="utf-8").replace(
        "nodes:", "nodez:", 1), encoding="utf-8")
    args = {"bad deck": [str(deck), "-o", str(tmp_path / "bad.h5")], "--help": ["--help"],
            "no deck": []}[case]
    probe = tmp_path / "children.txt"
    # after the command, the solving process must have no child left (the writer, forked
    # before the arguments were parsed, was ended and reaped)
    script = ("import os, sys\nfrom mecano_py.__main__ import main\n"
              "try:\n    main()\nexcept SystemExit as exc:\n"
              "    try:\n        os.waitpid(-1, os.WNOHANG)\n        left = 'a child'\n"
              "    except ChildProcessError:\n        left = 'none'\n"
              f"    open({str(probe)!r}, 'w').write(left)\n    raise\n")
    done = subprocess.run([sys.executable, "-c", script, "run", *args], env=_env(),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == (0 if case == "--help" else 2), done.stderr
    assert probe.read_text() == "none"
    if case == "bad deck":
        assert "bad.yaml" in done.stderr
        assert not (tmp_path / "bad.h5").exists()


def test_file_that_cannot_be_created_is_a_clear_error(tmp_path):
    done = _cli("run", str(REPO / "inputs" / "bend45.yaml"), "-q", "-o",
                "/proc/mecano_cannot_be_here.h5", cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert "cannot create output file /proc/mecano_cannot_be_here.h5" in done.stderr


def test_unknown_writer_choice_is_a_clear_error(tmp_path):
    done = _cli("run", str(REPO / "inputs" / "bend45.yaml"), "-q", "-o",
                str(tmp_path / "x.h5"), cwd=tmp_path, MECANO_WRITER="threads")
    assert done.returncode == 2
    assert "MECANO_WRITER='threads': expected one of auto, inline" in done.stderr
    assert not (tmp_path / "x.h5").exists()


def test_no_process_to_be_had_falls_back_to_the_inline_writer(tmp_path):
    """A fork that fails (a process limit) leaves the run to the in-process writer."""
    script = ("import os, sys\n"
              "def no_fork():\n    raise BlockingIOError(11, 'Resource temporarily unavailable')\n"
              "os.fork = no_fork\n"
              "from mecano_py.__main__ import main\nmain()\n")
    out = tmp_path / "inline.h5"
    done = subprocess.run([sys.executable, "-c", script, "run",
                           str(REPO / "inputs" / "bend45.yaml"), "-q", "-o", str(out)],
                          env=_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "completed" and f.attrs["steps"] == 7


@pytest.mark.parametrize(("args", "code"), [
    (["inputs/bend45.yaml", "-q"], 0), (["no_such_deck.yaml"], 2), ([], 2), (["--help"], 0)])
def test_the_program_ends_with_the_commands_exit_code_and_its_output(tmp_path, args, code):
    """`mecano run` ends without the interpreter's teardown (mecano_py/__main__.py): the
    exit code, everything printed and the file are as they would be without it."""
    out = tmp_path / "bend.h5"
    extra = ["-o", str(out)] if args[:1] == ["inputs/bend45.yaml"] else []
    done = subprocess.run([sys.executable, "-m", "mecano_py", "run", *args, *extra], cwd=REPO,
                          env=_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == code, done.stderr
    if code == 0 and args[:1] == ["inputs/bend45.yaml"]:
        with h5py.File(out, "r") as f:
            assert f.attrs["status"] == "completed" and f.attrs["steps"] == 7
    elif args == ["--help"]:
        assert done.stdout.rstrip().endswith("Show this message and exit.")
    else:
        assert done.stderr.strip()
    # printed to a pipe (block-buffered): the summary line must not be lost
    if not args or args[0] != "inputs/bend45.yaml":
        return
    loud = subprocess.run([sys.executable, "-m", "mecano_py", "run", "inputs/bend45.yaml",
                           "-o", str(out)], cwd=REPO, env=_env(), capture_output=True,
                          text=True, timeout=120)
    assert loud.returncode == 0 and loud.stdout.rstrip().splitlines()[-1].startswith(
        "completed: 6 increments, 23 Newton iterations"), loud.stdout


def test_a_killed_writer_ends_the_cli_run_with_a_clear_message(tmp_path):
    deck, out = _long_top(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "mecano_py", "run", str(deck), "-q", "-o",
                             str(out)], env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 60
    writer = None
    while time.monotonic() < end:   # the writer, once the file has a first block
        assert proc.poll() is None, proc.communicate()
        pids = _children(proc.pid)
        try:
            with h5py.File(out, "r", locking=False) as f:
                if pids and f["steps/time"].shape[0] > 0:
                    writer = int(pids[0])
                    break
        except (OSError, KeyError):
            pass
        time.sleep(0.05)
    assert writer is not None
    os.kill(writer, signal.SIGKILL)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 1, stderr
    assert stderr.strip().splitlines()[-1] == (
        "error: the results writer process ended unexpectedly (killed by signal 9); the file "
        "keeps the steps written before, status `running`")
    with h5py.File(out, "r", locking=False) as f:
        assert f.attrs["status"] == "running" and f["steps/time"].shape[0] > 0


@pytest.mark.parametrize("elements", [8, 600])
def test_a_file_in_use_is_refused_a_large_model_before_its_first_increment(tmp_path,
                                                                           elements):
    out = tmp_path / "busy.h5"
    with h5py.File(out, "w") as held:   # another program holds the file (HDF5's lock)
        held.attrs["mine"] = 1
        done = _cli("run", str(REPO / "inputs" / "bend45.yaml"), "-o", str(out),
                    "--set", f"beams.bend.elements={elements}", cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip() == f"error: output file {out} is in use by another run"
    if elements == 600:   # 91 kB a step: waits for the writer's `opened`, nothing solved
        assert "step" not in done.stdout
    else:                 # a small one learns it at its first write: here, the close
        assert "step    6" in done.stdout
    with h5py.File(out, "r") as f:
        assert dict(f.attrs) == {"mine": 1}


def test_a_write_that_fails_in_the_writer_stops_the_solver_and_keeps_the_rest(tmp_path):
    out = tmp_path / "full.h5"
    proc = _driver("disk-full", str(out), "40")
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    # reported at one of the next steps (the solver looks for replies without waiting)
    line = next(row for row in stdout.splitlines() if row.startswith("raised at step"))
    k = int(line.split()[3].rstrip(":"))
    assert 10 <= k < 40 and line.endswith("OSError: [Errno 28] No space left on device")
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "failed"
        assert f.attrs["message"] == "[Errno 28] No space left on device"
        # every field at the same length: the steps before the failing block
        assert f["steps/time"].shape == (10,) and f["nodes/position"].shape == (10, 4, 3)
        assert f.attrs["steps"] == 10
        np.testing.assert_array_equal(f["steps/time"][()], 0.01 * np.arange(10))
