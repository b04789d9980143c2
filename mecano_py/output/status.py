"""What the two result writers share (the in-process one, :mod:`output.hdf5`, and the
writer process's end in the solver, :mod:`output.writer_process`): how a file ends (its
final statuses, the close when a ``with`` block ends), steps appended and handed on in
blocks, and signals held back while a write is under way. Imports neither numpy nor h5py
(the writer process is forked before numpy is loaded)."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator, Mapping
from types import TracebackType
from typing import Any

from mecano_py.errors import ConvergenceError

PROGRAM = "mecano_py"
LAYOUT_VERSION = 1
FINAL_STATUSES = ("completed", "diverged", "interrupted", "failed")
RESERVED_ATTRS = frozenset(
    {"program", "version", "layout_version", "status", "started", "ended", "message", "steps"}
)

@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP back while a block of steps or the status is written,
    so that Ctrl-C, a batch system's SIGTERM or a closed terminal never cuts a write short and
    loses the buffered steps: their Python handlers are swapped for one that only notes the
    signal, and the original handlers are run (KeyboardInterrupt raised, ...) right after the
    block (an ignored one stays ignored). Python runs signal handlers in the main thread
    only, whatever thread the OS delivers to (BLAS threads included); in other threads this
    is a no-op."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[tuple[int, Any]] = []
    previous = {}
    for signum in (signal.SIGINT, getattr(signal, "SIGTERM", None),
                   getattr(signal, "SIGHUP", None)):   # SIGHUP: the terminal closed
        if signum is not None and signal.getsignal(signum) is not None:
            previous[signum] = signal.signal(signum, lambda n, f: caught.append((n, f)))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum, frame in caught:
            handler = previous[signum]
            if callable(handler):
                handler(signum, frame)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)


def final_status(exc: BaseException | None) -> tuple[str, str]:
    """The status and message a file is closed with when a ``with`` block ends with ``exc``."""
    if exc is None:
        return "completed", ""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", str(exc) or "interrupted by the user"
    if isinstance(exc, ConvergenceError):
        return "diverged", str(exc)
    return "failed", str(exc) or type(exc).__name__


def check_status(status: str) -> None:
    if status not in FINAL_STATUSES:
        raise ValueError(f"unknown status `{status}`; valid: {', '.join(FINAL_STATUSES)}")


class ClosesOnExit:
    """Context-manager protocol of the writers: an exception inside the block closes the
    file with status ``failed`` (``interrupted`` for Ctrl-C, ``diverged`` for a
    :class:`ConvergenceError`); a block that ends normally without ``close`` closes it as
    ``completed``. Subclasses give ``closed`` and ``close(status, message)``."""

    closed: bool

    def close(self, status: str, message: str = "") -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        if not self.closed:
            self.close(*final_status(exc))




class BufferedWriter(ClosesOnExit):
    """Steps appended to ``self._buffer`` (a :class:`~mecano_py.output.steps.StepBuffer`,
    made by the subclass with ``path``, ``_write_interval`` and ``_last_write``), handed on
    by ``_flush_buffer`` once ``_write_interval`` seconds of wall time have passed since the
    last time, and by ``close``."""

    path: str
    _buffer: Any
    _write_interval: float
    _last_write: float
    _closed: bool

    @property
    def steps(self) -> int:
        """Number of steps appended so far."""
        return self._buffer.steps

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    def append(self, values: Mapping[str, Any]) -> None:
        """Append one step: every declared field, with its declared shape, all finite."""
        if self._closed:
            raise ValueError(f"result file {self.path} is already closed")
        self._buffer.append(values)
        now = time.monotonic()
        if now - self._last_write >= self._write_interval:
            self._flush_buffer()
            self._last_write = now

    def _flush_buffer(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError
