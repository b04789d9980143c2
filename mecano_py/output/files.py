"""Files written whole or not at all (pictures, study files, batch indexes, XDMF exports)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def replaced_atomically(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` for the block to write; renamed over ``path`` when
    the block ends without an exception, removed otherwise. No half-written file is ever
    left at ``path`` (an error, a full disk, Ctrl-C), and a link at ``path`` is replaced,
    never written through (onto a result file or a deck it names)."""
    target = Path(path)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(OSError):   # renamed: nothing there; failed: half a file
            tmp.unlink()
