"""The writer process: a ``mecano run`` process's result file, written by a second process.

In a fresh process, importing h5py (~25-40 ms) and writing a small file cost more than a
small model's solve. ``mecano run`` therefore forks a writer first: it imports numpy and
h5py while the solver reads the deck, builds the model and solves, and writes the blocks
of steps it is sent (HDF5's own work, compression included, is then off the solver's core
for long runs too). The solver checks every step as the in-process writer does
(:class:`~mecano_py.output.steps.StepBuffer`) and sends them in the same blocks, every
``write_interval`` and at close: the file is the same, dataset for dataset.

The fork comes before numpy is loaded, while the solving process is small: after a fork
every page either process writes is copied (forked after numpy, the solver's imports, deck
and model took ~5 ms longer on the bend). The ``mecano`` program forks it before it even
reads its arguments (mecano_py/__main__.py: :func:`prestart`). Used only where it is safe and
pays (:func:`writer_process_wanted`): Linux, a process with one thread, h5py not imported
yet, ``MECANO_WRITER`` not ``inline``.

Protocol, one pipe each way (both ends are this program):

- solver -> writer, one pickle each: ``("open", path, attrs, model, fields)`` once,
  ``("block", start, {field: block})`` per write, ``("close", status, message)`` last;
- writer -> solver, one JSON line each (read without waiting when the solver looks for
  them): ``["opened"]`` once the file is made, ``["error", kind, text]`` when opening or
  writing failed (the writer then reads on until the close, writing nothing),
  ``["closed"]`` once the status is written and the file closed.

When one side ends abruptly:

- the solver killed or crashed: the writer reads the end of the pipe without a close,
  and closes the file with every block it was sent, status ``failed`` and a message
  saying so (a hard kill loses at most the last ``write_interval``, as in-process);
- the writer killed: the solver's next write or its close raises
  :class:`WriterProcessError` naming how the writer ended; the file keeps the blocks
  written before, status ``running``;
- Ctrl-C, SIGTERM or SIGHUP (delivered to both: one process group): the writer ignores them and
  ends with the solver's close, which carries status ``interrupted``.

An output file that cannot be created (in use by another run, no permission) is raised in
the solver at its first write (the close, for a short run) or, for a large model (a stored
step of 64 kB or more), at its first step: the initial state waits for the ``opened``.
"""

from __future__ import annotations

import gc
import json
import logging
import math
import os
import pickle
import select
import signal
import sys
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from mecano_py.errors import OptionError
from mecano_py.output.status import BufferedWriter, check_status, signals_deferred

if TYPE_CHECKING:
    import numpy as np

logger = logging.getLogger(__name__)

ENV = "MECANO_WRITER"
CHOICES = ("auto", "inline")

_PROTOCOL = pickle.HIGHEST_PROTOCOL
#: bytes per stored step from which the first step waits for the writer's ``opened``
#: (~400 nodes in statics: a model whose increments take ~10 ms or more)
WAIT_OPENED_STEP_BYTES = 64 * 1024
_ENDED_UNCLOSED = ("the solving process ended without closing the file (killed or crashed); "
                   "the steps it had sent are kept")


class WriterProcessError(OSError):
    """The writer process ended before the file was closed."""


def _choice() -> str:
    choice = os.environ.get(ENV, "auto") or "auto"
    if choice not in CHOICES:
        raise OptionError(f"environment variable {ENV}={choice!r}: expected one of "
                          f"{', '.join(CHOICES)}")
    return choice


def writer_process_wanted() -> bool:
    """Whether this process should write its result file from a writer process: Linux (a
    fork is cheap there; a spawned writer would pay a new interpreter), one thread (no lock
    can be held by a thread the forked writer would lack), h5py not imported yet (else
    there is nothing to overlap), and ``MECANO_WRITER`` unset or ``auto`` (``inline``:
    always in-process)."""
    if _choice() == "inline" or not sys.platform.startswith("linux") or \
            not hasattr(os, "fork") or "h5py" in sys.modules:
        return False
    try:
        threads = len(os.listdir("/proc/self/task"))
    except OSError:
        return False
    return threads == 1


_PRESTARTED: list[WriterProcess] = []   # forked by the program's entry (mecano_py.__main__)


def prestart() -> None:
    """Fork this process's writer now, if wanted, for :func:`take_prestarted` (the
    ``mecano`` program, before it imports numpy). A bad ``MECANO_WRITER`` is
    left for ``run`` to report."""
    try:
        wanted = writer_process_wanted()
    except OptionError:
        return
    if wanted and not _PRESTARTED:
        try:
            _PRESTARTED.append(WriterProcess.start())
        except OSError as exc:   # no process or pipe to be had (ulimit -u, EMFILE): inline
            logger.info("no writer process (%s): the file is written in this process", exc)


def discard_prestarted() -> None:
    """End a prestarted writer that no ``run`` took (``mecano run --help``, a usage error)."""
    while _PRESTARTED:
        _PRESTARTED.pop().abandon()


def take_prestarted() -> WriterProcess | None:
    """The writer forked by :func:`prestart` (None if none was), checking ``MECANO_WRITER``
    (OptionError if it is not a valid choice)."""
    _choice()
    return _PRESTARTED.pop() if _PRESTARTED else None


class WriterProcess:
    """The solver's end of a writer process (:meth:`start`); :meth:`open` gives the result
    writer for the run, with :class:`~mecano_py.output.hdf5.ResultWriter`'s signature."""

    def __init__(self, pid: int, requests: Any, reply_fd: int) -> None:
        self.pid = pid
        self._requests = requests    # a buffered binary file over the pipe to the writer
        self._reply_fd = reply_fd
        self._pending = b""          # reply bytes read, not yet a whole line
        self._opened = False         # open() called
        self._confirmed = False      # the writer said `opened`
        self._error: BaseException | None = None
        self._exit: int | None = None    # os.waitpid status once reaped

    @classmethod
    def start(cls) -> WriterProcess:
        """Fork the writer; it imports h5py and waits for the run's ``open``."""
        fds: list[int] = []
        stopping = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}   # HUP: terminal closed
        # held back over the fork: the writer ignores them from its first instruction on
        # (a Ctrl-C at that moment would end it, not the run), the solver gets them after
        held = signal.pthread_sigmask(signal.SIG_BLOCK, stopping)
        try:
            for _ in range(2):
                fds += (_above_standard_streams(fd) for fd in os.pipe())
            pid = os.fork()
        except OSError:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
            for fd in fds:
                os.close(fd)
            raise
        request_read, request_write, reply_read, reply_write = fds
        if pid == 0:   # the writer: never returns into the solver's code
            code = 0
            try:
                for signum in stopping:   # the solver's close says how the run ended
                    signal.signal(signum, signal.SIG_IGN)
                signal.pthread_sigmask(signal.SIG_SETMASK, held)
                os.close(request_write)
                os.close(reply_read)
                _serve(request_read, reply_write)
            except BaseException:
                code = os.EX_SOFTWARE   # the writer's own defect: seen by the solver
            finally:
                os._exit(code)
        signal.pthread_sigmask(signal.SIG_SETMASK, held)
        os.close(request_read)
        os.close(reply_write)
        return cls(pid, open(request_write, "wb"), reply_read)

    # -- the run's writer ---------------------------------------------------------------------

    def open(self, path: str | os.PathLike, *, attrs: Mapping[str, str | int | float],
             model: Mapping[str, np.ndarray | list[str]],
             fields: Mapping[str, tuple[tuple[int, ...], str]],
             write_interval: float = 0.0) -> RemoteResultWriter:
        """The result writer of the run (one per writer process)."""
        if self._opened:
            raise ValueError("a writer process writes one file")
        self._opened = True
        return RemoteResultWriter(self, path, attrs=attrs, model=model, fields=fields,
                                  write_interval=write_interval)

    @property
    def failed(self) -> bool:
        """Whether the writer reported an error or ended (raised once to the caller)."""
        return self._error is not None

    def send(self, message: tuple) -> None:
        """Send one message; raises the writer's reported error, or WriterProcessError if it
        has ended."""
        if self._error is not None:
            raise self._error
        self._check_replies()
        self._write(message)

    def finish(self, status: str, message: str) -> None:
        """Send the close and wait until the writer has closed the file. After an error
        already raised to the caller, the writer (reading on to the close) still closes the
        file with this status; only a new error is raised."""
        if isinstance(self._error, WriterProcessError):   # ended: nothing to close
            self._reap()
            return
        reported = self._error is not None
        error = None
        try:
            self._write(("close", status, message))
            while (reply := self._reply(wait=True))[0] != "closed":
                if reply[0] == "error":
                    error = error or _as_exception(reply[1], reply[2])
        except WriterProcessError:
            if not reported:
                raise
        finally:
            # the file is closed: the writer's exit (~3 ms: unmapping its memory) is waited
            # for at the end of the command (abandon), not here
            self._reap(wait=False)
        if error is not None and not reported:
            raise self._fail(error)

    def abandon(self) -> None:
        """Wait for the writer's exit (the end of the command), ending it first if the run did
        not close its file: before ``open`` it is killed (no file was made); after, the end
        of the pipe makes it close the file (status ``failed``, unless the close was sent)."""
        if self._exit is not None:
            return
        if not self._opened:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self._reap()

    # -- internals ----------------------------------------------------------------------------

    def wait_opened(self) -> None:
        """Wait until the writer has made the file; raise its error if it could not."""
        if self._error is not None:
            raise self._error
        while not self._confirmed:
            self._take(self._reply(wait=True))

    def _check_replies(self) -> None:
        """Raise an error the writer has reported, without waiting."""
        while (reply := self._reply(wait=False)) is not None:
            self._take(reply)

    def _take(self, reply: list) -> None:
        if reply[0] == "opened":
            self._confirmed = True
        elif reply[0] == "error":
            raise self._fail(_as_exception(reply[1], reply[2]))

    def _reply(self, wait: bool) -> list | None:
        """The writer's next reply (None if ``wait`` is False and none has come)."""
        while b"\n" not in self._pending:
            if not wait and not select.select([self._reply_fd], [], [], 0)[0]:
                return None
            try:
                chunk = os.read(self._reply_fd, 65536)
            except OSError:
                chunk = b""
            if not chunk:   # the writer has ended
                raise self._fail(self._ended())
            self._pending += chunk
        line, _, self._pending = self._pending.partition(b"\n")
        return json.loads(line)

    def _write(self, message: tuple) -> None:
        try:
            pickle.dump(message, self._requests, protocol=_PROTOCOL)
            self._requests.flush()
        except OSError as exc:   # EPIPE: the writer is gone
            raise self._fail(self._ended()) from exc

    def _fail(self, error: BaseException) -> BaseException:
        self._error = error
        return error

    def _ended(self) -> WriterProcessError:
        self._reap()
        status = self._exit or 0
        how = (f"killed by signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status)
               else f"exit code {os.WEXITSTATUS(status)}")
        return WriterProcessError(f"the results writer process ended unexpectedly ({how}); "
                                  "the file keeps the steps written before, status `running`")

    def _reap(self, wait: bool = True) -> None:
        """Close the pipes and collect the writer's exit status (``wait`` False: only if it
        has exited already; :meth:`abandon` waits for it later)."""
        if self._exit is not None:
            return
        try:
            self._requests.close()
        except OSError:
            pass   # a broken pipe: the unflushed bytes are of no use
        if self._reply_fd >= 0:
            os.close(self._reply_fd)
            self._reply_fd = -1
        try:
            pid, status = os.waitpid(self.pid, 0 if wait else os.WNOHANG)
        except ChildProcessError:
            pid, status = self.pid, 0
        if pid:
            self._exit = status


class RemoteResultWriter(BufferedWriter):
    """:class:`~mecano_py.output.hdf5.ResultWriter`'s interface in the solving process:
    every step checked and buffered here, the blocks written by the writer process."""

    def __init__(self, process: WriterProcess, path: str | os.PathLike, *,
                 attrs: Mapping[str, str | int | float],
                 model: Mapping[str, np.ndarray | list[str]],
                 fields: Mapping[str, tuple[tuple[int, ...], str]],
                 write_interval: float = 0.0) -> None:
        from mecano_py.output.steps import (  # numpy: loaded by now (not before the fork)
            StepBuffer,
            model_value,
            validate_attrs,
            validate_fields,
        )

        self.path = os.fspath(path)
        self._process = process
        self._write_interval = float(write_interval)
        checked = validate_fields(fields)
        validate_attrs(attrs)
        model_arrays = {key: model_value(key, value) for key, value in model.items()}
        self._buffer = StepBuffer(checked)
        self._closed = False
        specs = {p: (shape, dtype.str) for p, (shape, dtype) in checked.items()}
        self._step_bytes = sum(dtype.itemsize * math.prod(shape)
                               for shape, dtype in checked.values())
        with signals_deferred():
            process.send(("open", self.path, dict(attrs), model_arrays, specs))
        self._last_write = time.monotonic()
        logger.info("writing results to %s (%d fields, writer process %d)", self.path,
                    len(checked), process.pid)

    def append(self, values: Mapping[str, np.ndarray | float | int | bool]) -> None:
        """Append one step. For a large model the first step waits until the writer has
        made the file: an output file in use or not creatable then stops the run before its
        first increment, which may take minutes. A small model's steps take milliseconds:
        it learns it at its first write (at most ``write_interval`` later) instead of
        waiting ~2-10 ms for the file to be made."""
        super().append(values)
        if self._buffer.steps == 1 and self._step_bytes >= WAIT_OPENED_STEP_BYTES:
            self._process.wait_opened()

    def _flush_buffer(self) -> None:
        taken = self._buffer.take()
        if taken is not None:
            with signals_deferred():    # a message cut short would end the writer
                self._process.send(("block", *taken))

    def close(self, status: str, message: str = "") -> None:
        """Send the buffered steps and the close, and wait until the writer has closed the
        file. After an error already raised by the writer, only ends it."""
        if self._closed:
            raise ValueError(f"result file {self.path} is already closed")
        check_status(status)
        with signals_deferred():   # a second Ctrl-C cannot leave the file half-closed
            try:
                try:
                    if not self._process.failed:
                        self._flush_buffer()
                except BaseException as exc:   # the writer's error, seen now: it says why
                    self._process.finish("failed", str(exc) or type(exc).__name__)
                    raise
                self._process.finish(status, message)
            except BaseException:
                self._process.abandon()   # now: an error may leave the writer waiting
                raise
            finally:
                self._closed = True   # the writer's exit is waited for by abandon() later
        logger.info("closed %s: %s after %d steps", self.path, status, self.steps)


def _as_exception(kind: str, text: str) -> BaseException:
    """The writer's error as the solver raises it: the in-process writer's class where it is
    one of these (a file in use is an OptionError, exit code 2, as in-process)."""
    known = {"OptionError": OptionError, "ValueError": ValueError, "OSError": OSError}
    if kind in known:
        return known[kind](text)
    return WriterProcessError(f"the results writer failed: {kind}: {text}")


def _above_standard_streams(fd: int) -> int:
    """``fd``, moved to a number above 2 if it had the number of a standard stream closed
    when the program started (``mecano run DECK >&-``): the writer points 0, 1 and 2 at
    /dev/null."""
    if fd > 2:
        return fd
    import fcntl

    try:
        return fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 3)
    finally:
        os.close(fd)


def _serve(request_fd: int, reply_fd: int) -> None:
    """The writer's loop (in the forked child)."""
    devnull = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1, 2):    # hold none of the caller's pipes open (nor print into them)
        os.dup2(devnull, fd)
    os.close(devnull)
    requests = open(request_fd, "rb")

    def reply(*message: object) -> None:
        data = memoryview((json.dumps(message) + "\n").encode("utf-8"))
        while data:
            data = data[os.write(reply_fd, data):]

    logging.disable(logging.CRITICAL)   # the solver logs the writer's events
    for variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[variable] = "1"   # no linear algebra here: no BLAS threads spinning
    gc.disable()   # the imports' objects live to the end: no collection finds any garbage
    from mecano_py.output.hdf5 import ResultWriter  # h5py: the import this process is for

    gc.freeze()
    gc.enable()   # the writer may live as long as the run
    writer = None
    failed = ""    # the error of a failed open or write (then nothing more is written)
    while True:
        try:
            message = pickle.load(requests)
        except (EOFError, OSError, pickle.UnpicklingError):
            message = None
        if message is None:    # the solver ended without a close
            if writer is not None and not writer.closed:
                writer.close("failed", _ENDED_UNCLOSED)
            return
        kind = message[0]
        if kind == "close":
            if writer is not None and not writer.closed:
                try:   # after a failed write the file lacks steps: never `completed`
                    writer.close(*(("failed", failed) if failed else message[1:3]))
                except Exception as exc:   # the status could not be written: say why
                    reply("error", type(exc).__name__, str(exc))
            reply("closed")
            return
        if failed:
            continue    # read on to the close: the solver must never block on a full pipe
        try:
            if kind == "open":
                _, path, attrs, model, fields = message
                writer = ResultWriter(path, attrs=attrs, model=model, fields=fields)
                reply("opened")
            elif kind == "block":
                writer.write_blocks(message[1], message[2])
            else:
                raise ValueError(f"unknown message `{kind}`")
        except Exception as exc:
            failed = str(exc) or type(exc).__name__
            reply("error", type(exc).__name__, str(exc))
