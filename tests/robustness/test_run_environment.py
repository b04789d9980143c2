"""`mecano run` in a demanding user's environment: odd paths and locales, limits (file size,
memory), signals from a terminal that goes away, streams that fail, decks that are no file.

The promises (README.md, docs/reliability.md): bad input -> one line on stderr, exit code 2,
nothing half-written; a run that fails -> exit code 1 and a readable file with every step
written and a `status`; a signal that stops it -> exit code 130, status `interrupted`; never
a Python traceback. Every case runs a fresh `python -m mecano_py` process, with the writer
process (the default on Linux) and with ``MECANO_WRITER=inline`` where the two differ.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
from test_writer_process import _long_top, _wait_for_steps  # the same folder

REPO = Path(__file__).resolve().parents[2]
BEND = REPO / "inputs" / "bend45.yaml"
WRITERS = ["auto", "inline"]

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="Linux behaviour (signals, ptys, /proc, rlimits)")


def _env(writer: str = "auto", **extra: str) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [str(REPO), os.environ.get("PYTHONPATH")])), MECANO_WRITER=writer)
    env.update(extra)
    return env


def _mecano(*args: str | bytes | Path, writer: str = "auto", cwd: Path | None = None,
            preexec=None, timeout: float = 60, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mecano_py", "run", *args], cwd=cwd,
                          env=_env(writer, **env), capture_output=True, timeout=timeout,
                          preexec_fn=preexec)


def _status(path: Path | bytes) -> tuple[str, str, int, int]:
    """(status, message, `steps` attribute, stored steps) of a result file."""
    with h5py.File(path, "r", locking=False) as f:
        return (f.attrs["status"], f.attrs.get("message", ""), int(f.attrs.get("steps", -1)),
                f["steps/time"].shape[0])


def _one_error_line(stderr: bytes) -> str:
    text = stderr.decode("utf-8", "replace")
    assert "Traceback" not in text, text
    lines = text.strip().splitlines()
    assert len(lines) == 1, text
    return lines[0]


# -- paths ----------------------------------------------------------------------------------


@linux_only
@pytest.mark.parametrize("writer", WRITERS)
def test_file_names_that_are_not_utf8_are_run(tmp_path, writer):
    """A deck and an output named in Latin-1 bytes (a file system is bytes): Python gives
    them as lone surrogates, which an HDF5 string attribute (`deck_file`) cannot hold.
    Before the fix: `internal failure (UnicodeEncodeError ...)`, exit 1, and the inline
    writer left a file with status `running`."""
    folder = os.fsencode(tmp_path)
    deck, out = folder + b"/lat\xe9.yaml", folder + b"/r\xe9sultat.h5"
    with open(deck, "wb") as f:
        f.write(BEND.read_bytes())
    done = _mecano(deck, "-q", "-o", out, writer=writer)
    assert done.returncode == 0, done.stderr
    assert _status(out)[0] == "completed"
    with h5py.File(out, "r") as f:
        assert f.attrs["deck_file"].endswith("lat\\xe9.yaml")


@pytest.mark.parametrize("writer", WRITERS)
def test_an_output_that_is_a_hard_link_to_the_deck_is_refused(tmp_path, writer):
    """`-o` naming the deck through another link must not overwrite the deck ("the deck is
    never modified"). Before the fix only the same resolved path was refused: the deck was
    replaced by the HDF5 file."""
    deck = tmp_path / "bend.yaml"
    deck.write_bytes(BEND.read_bytes())
    os.link(deck, tmp_path / "other-name.h5")
    done = _mecano(deck, "-q", "-o", tmp_path / "other-name.h5", writer=writer)
    assert done.returncode == 2, done.stderr
    assert "is the deck itself" in _one_error_line(done.stderr)
    assert deck.read_bytes() == BEND.read_bytes()


@linux_only
@pytest.mark.parametrize("writer", WRITERS)
def test_a_run_from_a_deleted_working_folder(tmp_path, writer):
    """The shell's folder was removed (`rm -r` from another terminal): relative paths still
    reach the deck; a relative output cannot be made there. Before the fix both ended as
    `internal failure (FileNotFoundError ...)`, exit 1 (Path.resolve() needs the cwd)."""
    (tmp_path / "bend.yaml").write_bytes(BEND.read_bytes())
    gone = tmp_path / "gone"

    def in_deleted_folder():
        os.mkdir(gone)
        os.chdir(gone)
        os.rmdir(gone)

    done = _mecano("../bend.yaml", "-q", writer=writer, preexec=in_deleted_folder)
    assert done.returncode == 0, done.stderr
    assert _status(tmp_path / "bend45.h5")[0] == "completed"   # the deck's output.file
    done = _mecano(tmp_path / "bend.yaml", "-q", "-o", "here.h5", writer=writer,
                   preexec=in_deleted_folder)
    assert done.returncode == 2, done.stderr
    assert _one_error_line(done.stderr).startswith("error: cannot create output file here.h5")


@linux_only
@pytest.mark.parametrize("writer", WRITERS)
def test_an_error_from_hdf5_is_reported_on_one_line(tmp_path, writer):
    """HDF5's messages carry a newline (a ctime() inside): `-o /dev/full` printed two lines.
    Every error is one line."""
    done = _mecano(BEND, "-q", "-o", "/dev/full", writer=writer)
    assert done.returncode == 2, done.stderr
    line = _one_error_line(done.stderr)
    assert line.startswith("error: cannot create output file /dev/full:")
    assert "No space left on device" in line


@linux_only
def test_a_deck_that_never_ends_is_refused(tmp_path):
    """`mecano run /dev/zero` (or a FIFO that never closes its data) read the whole of it
    into memory: the run was killed by the OOM killer. (A memory limit keeps this test from
    harming the machine if it fails.)"""
    def limited():
        import resource  # POSIX only, as these tests

        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))

    done = _mecano("/dev/zero", "-q", "-o", tmp_path / "x.h5", preexec=limited, timeout=30)
    assert done.returncode == 2, done.stderr
    line = _one_error_line(done.stderr)
    assert line.startswith("error: /dev/zero: ") and "larger than" in line
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.parametrize(("deck", "setting", "key"), [
    ("bend45.yaml", "analysis.steps=99999999999999999999999", "analysis.steps"),
    ("heavy_top.yaml", "analysis.preload_steps=100000000000000000000", "analysis.preload_steps"),
    ("heavy_top.yaml", "analysis.step=1e-300", "analysis.step"),
])
def test_a_count_of_steps_no_run_can_hold_is_bad_input(tmp_path, deck, setting, key):
    """`--set analysis.steps=1e22` (a typo): before the fix `internal failure
    (ValueError: Maximum allowed size exceeded)` or MemoryError, exit 1; a dynamic step of
    1e-300 overflowed the compiled kernel's step counter (numba TypingError, many lines)."""
    done = _mecano(REPO / "inputs" / deck, "-q", "-o", tmp_path / "x.h5", "--set", setting)
    assert done.returncode == 2, done.stderr
    assert f"--set {setting}: " in _one_error_line(done.stderr)
    assert f"{key}=" in done.stderr.decode()
    assert not (tmp_path / "x.h5").exists()


@linux_only
@pytest.mark.parametrize("writer", WRITERS)
def test_an_output_folder_removed_during_the_run_is_reported(tmp_path, writer):
    """`rm -r results/` while the run writes results/top.h5: the writes go on into a file no
    name reaches. Before the fix the run said `completed: ... -> results/top.h5`, exit 0,
    and there was no file."""
    deck, _ = _long_top(tmp_path)
    deck.write_text(deck.read_text(encoding="utf-8").replace("end: 500.0", "end: 80.0"),
                    encoding="utf-8")
    out = tmp_path / "results" / "top.h5"
    out.parent.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "mecano_py", "run", str(deck), "-q", "-o",
                             str(out)], env=_env(writer), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    _wait_for_steps(proc, out)
    out.unlink()
    out.parent.rmdir()
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 1, stderr
    assert _one_error_line(stderr) == (f"error: the output file {out} was removed during the "
                                       "run (with its folder?): its steps are lost")


@pytest.mark.parametrize("writer", WRITERS)
def test_a_title_with_a_lone_surrogate_escape_is_bad_input(tmp_path, writer):
    """`title: "\\ud800"` (half of a UTF-16 pair, as JSON writes an emoji): PyYAML makes it a
    lone surrogate, which the file's UTF-8 attribute cannot hold. Before the fix: `internal
    failure (UnicodeEncodeError ...)`, exit 1 (the inline writer left a `running` file)."""
    deck = tmp_path / "bend.yaml"
    text = BEND.read_text(encoding="utf-8")
    deck.write_text(text.replace("title: ", 'title: "\\ud83d\\ude00" # ', 1), encoding="utf-8")
    done = _mecano(deck, "-q", "-o", tmp_path / "x.h5", writer=writer)
    assert done.returncode == 2, done.stderr
    assert _one_error_line(done.stderr).startswith(
        f"error: {deck}:2: title: `\\ud83d` is half of")
    assert not (tmp_path / "x.h5").exists()


_CREATED_MEANWHILE = """
import os, sys
out = sys.argv.pop(1)
real_exists, real_lexists = os.path.exists, os.path.lexists
# the run looks for its output before another run has made it (two runs started together)
os.path.exists = lambda p: False if os.fspath(p) == out else real_exists(p)
os.path.lexists = lambda p: False if os.fspath(p) == out else real_lexists(p)
from mecano_py.__main__ import main
sys.argv[0] = "mecano"
main()
"""


@pytest.mark.parametrize("writer", WRITERS)
def test_two_runs_started_together_do_not_truncate_each_other(tmp_path, writer):
    """Run B finds no output file, run A makes it, then B creates it: HDF5's create truncates
    the file *before* it tries the lock, so B emptied A's file (0 bytes) and only then said
    `in use`. A new file is now created exclusively."""
    out = tmp_path / "both.h5"
    with h5py.File(out, "w") as held:   # run A, writing (HDF5's lock held)
        held["data"] = list(range(1000))
        held.flush()
        size = out.stat().st_size
        done = subprocess.run([sys.executable, "-c", _CREATED_MEANWHILE, str(out), "run",
                               str(BEND), "-q", "-o", str(out)], env=_env(writer),
                              capture_output=True, timeout=60)
        assert done.returncode == 2, done.stderr
        assert _one_error_line(done.stderr) == f"error: output file {out} is in use by another run"
        assert out.stat().st_size == size
    with h5py.File(out, "r") as f:
        assert list(f["data"][()]) == list(range(1000))


# -- limits ---------------------------------------------------------------------------------


@linux_only
@pytest.mark.parametrize("writer", WRITERS)
def test_a_file_size_limit_ends_the_run_with_a_readable_file(tmp_path, writer):
    """`ulimit -f` (or a full disk, a quota): HDF5's write fails with EFBIG (SIGXFSZ is
    ignored by Python). Before the fix: the inline writer crashed with a segmentation
    fault (exit 139), the writer process left an unreadable file (`truncated file`), and
    the error took several lines. Now: exit 1, one line, and the file keeps every step
    written before the block that did not fit, with status `failed`."""
    deck = tmp_path / "spin.yaml"
    deck.write_text((REPO / "inputs" / "spin_up.yaml").read_text(encoding="utf-8").replace(
        "end: 30", "end: 3"), encoding="utf-8")
    out = tmp_path / "spin.h5"
    limit = 1500 * 1024   # the whole run takes ~1.9 MB

    def limited():
        import resource  # POSIX only, as these tests

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    done = _mecano(deck, "-q", "-o", out, writer=writer, preexec=limited)
    assert done.returncode == 1, done.stderr
    line = _one_error_line(done.stderr)
    assert "File too large" in line, line
    status, message, steps, stored = _status(out)
    assert status == "failed" and "File too large" in message
    assert steps == stored and 0 < stored < 301
    assert out.stat().st_size <= limit


@linux_only
@pytest.mark.parametrize("writer", WRITERS)
def test_a_last_block_that_does_not_fit_is_never_completed(tmp_path, writer):
    """A static run is written in one block at its close. When that block cannot be written
    (here: a file size limit), the file must not say `completed`. Before the fix the writer
    process closed it `completed` (without the steps), the inline writer left it `running`
    or crashed."""
    out = tmp_path / "bend.h5"
    limit = 200 * 1024   # the header fits (~40 kB), the steps (~480 kB) do not

    def limited():
        import resource  # POSIX only, as these tests

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    done = _mecano(BEND, "-q", "-o", out, writer=writer, preexec=limited)
    assert done.returncode == 1, done.stderr
    assert "File too large" in _one_error_line(done.stderr)
    status, message, steps, stored = _status(out)
    assert (status, steps, stored) == ("failed", 0, 0) and "File too large" in message


@linux_only
@pytest.mark.parametrize("writer", WRITERS)
def test_no_room_for_the_header_is_a_file_that_cannot_be_created(tmp_path, writer):
    """No room even for the file's header: exit code 2, no file left behind."""
    out = tmp_path / "bend.h5"

    def limited():
        import resource  # POSIX only, as these tests

        resource.setrlimit(resource.RLIMIT_FSIZE, (8192, 8192))

    done = _mecano(BEND, "-q", "-o", out, writer=writer, preexec=limited)
    assert done.returncode == 2, done.stderr
    assert _one_error_line(done.stderr).startswith(f"error: cannot create output file {out}")
    assert not out.exists()


# -- signals and streams --------------------------------------------------------------------


def _in_pty(args: list[str | Path], writer: str) -> tuple[subprocess.Popen, int]:
    """A run whose controlling terminal is a new pty; (process, the pty's master end)."""
    master, slave = os.openpty()

    def controlling_terminal():
        import fcntl  # POSIX only, as these tests
        import termios

        fcntl.ioctl(0, termios.TIOCSCTTY, 0)

    proc = subprocess.Popen([sys.executable, "-m", "mecano_py", "run", *map(str, args)],
                            env=_env(writer), stdin=slave, stdout=slave, stderr=slave,
                            start_new_session=True, preexec_fn=controlling_terminal)
    os.close(slave)
    return proc, master


@linux_only
@pytest.mark.parametrize("writer", WRITERS)
def test_a_terminal_that_closes_ends_the_run_interrupted(tmp_path, writer):
    """The terminal window closed (or an ssh session lost) during a run: the run gets SIGHUP
    and its terminal fails every write with EIO. Before the fix SIGHUP killed the run (the
    inline writer's file stayed `running`). Now it ends as SIGTERM does."""
    deck, out = _long_top(tmp_path)
    proc, master = _in_pty([deck, "-o", out], writer)
    try:
        os.set_blocking(master, False)
        _wait_for_steps(proc, out)
    finally:
        os.close(master)    # the terminal goes away: SIGHUP to its session
    assert proc.wait(timeout=30) == 130
    status, message, steps, stored = _status(out)
    assert (status, message) == ("interrupted", "terminated by signal 1")
    assert steps == stored > 0


@linux_only
def test_a_run_that_ignores_sighup_goes_on(tmp_path):
    """`nohup mecano run ...`: a SIGHUP ignored when the run starts stays ignored (the run
    goes on; SIGTERM still stops it)."""
    deck, out = _long_top(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "mecano_py", "run", str(deck), "-q", "-o",
                             str(out)], env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN))
    _wait_for_steps(proc, out)
    os.killpg(proc.pid, signal.SIGHUP)
    time.sleep(0.7)     # more than a write interval: the writer process is alive too
    assert proc.poll() is None
    _wait_for_steps(proc, out)
    os.killpg(proc.pid, signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert _status(out)[:2] == ("interrupted", "terminated by signal 15")


_EARLY_INTERRUPT = """
import os, signal, sys
from mecano_py import run_command
real = run_command.plain_arguments
def interrupted_here(args):
    os.kill(os.getpid(), signal.SIGINT)   # Ctrl-C while the program starts
    return real(args)
run_command.plain_arguments = interrupted_here
from mecano_py.__main__ import main
sys.argv[0] = "mecano"
main()
"""


def test_ctrl_c_while_the_program_starts_is_no_traceback(tmp_path):
    """Ctrl-C before the run has set up its handlers (the imports: ~0.1 s) printed a
    KeyboardInterrupt traceback."""
    done = subprocess.run([sys.executable, "-c", _EARLY_INTERRUPT, "run", str(BEND), "-q",
                           "-o", str(tmp_path / "x.h5")], env=_env(), capture_output=True,
                          timeout=60)
    assert done.returncode == 130, done.stderr
    assert _one_error_line(done.stderr).startswith("interrupted")
    assert not (tmp_path / "x.h5").exists()
