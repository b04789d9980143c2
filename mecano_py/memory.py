"""Peak memory against speed of large runs: glibc's malloc tuned by ``MECANO_MALLOC``.

A Newton iteration of a large model allocates and frees arrays of a few MB each (the
(m, 12, 12) element blocks, the sparse matrix and its LU factors, the temporaries of the
beam kernel). glibc serves a block above its mmap threshold by a mapping of its own,
returned to the system when freed; the threshold is *dynamic* (each such block freed
raises it, up to 32 MiB on 64-bit), and the heap is given back from its top when more
than the trim threshold (twice the mmap threshold) is free there. Memory given back costs
page faults when it is needed again (the kernel maps and zeroes every 4 kB page); memory
kept costs resident memory, the more so as the holes that freed arrays leave are not
always reused. The environment variable ``MECANO_MALLOC`` chooses (the static cantilever
of benchmarks/scaling.py, N = 2560 and 10240: peak memory per unknown, page faults, CPU
time; benchmarks/README.md, "Memory of large runs"):

- ``system`` (the default, also when unset): glibc's own dynamic thresholds; nothing is
  called. The lowest peak memory from N = 640 on (2.1-2.5 kB per unknown), at the price
  of page faults: freeing the solver's matrices early (solvers/newton.py) lets glibc trim
  the heap, and N = 10240 static takes ~2.5x the faults it took before (~+10 % CPU).
- ``balanced``: ``M_MMAP_THRESHOLD`` = 32 MiB (where glibc's dynamic threshold ends) and
  ``M_TRIM_THRESHOLD`` = 64 MiB: arrays up to 32 MiB come from the heap, which keeps up to
  64 MiB of free memory for reuse: the page faults of before at N = 10240, about the same
  peak memory from N = 2560 on, but more below (3.8 kB per unknown at N = 640).
- ``fast``: the same with 512 MiB kept: the fewest page faults, up to ~70 % more peak
  memory (N = 2560).
- ``compact``: ``M_MMAP_THRESHOLD`` = 256 kB, ``M_TRIM_THRESHOLD`` = 1 MB: every large
  array is its own mapping and freed memory goes back at once: ~15 % less peak memory,
  ~50 % more CPU time (page faults).

:func:`configure_malloc` applies the choice through ``mallopt`` (ctypes); it is called by
:func:`mecano_py.api.solve`, hence by every ``mecano`` command that runs a deck, and acts
on the whole process from then on. It changes where memory comes from, never a computed
value.

- Only on Linux with glibc; elsewhere (macOS, Windows, musl) it does nothing.
- glibc's own ``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_``, when set, win: the
  corresponding setting is left alone.
- It is done once per process (the first call decides); later calls return its result.
"""

from __future__ import annotations

import os
import sys

M_TRIM_THRESHOLD = -1     # mallopt parameter numbers of glibc's <malloc.h>
M_MMAP_THRESHOLD = -3

# mode of MECANO_MALLOC -> (M_MMAP_THRESHOLD, M_TRIM_THRESHOLD) in bytes, None: glibc's own
SETTINGS = {
    "balanced": (32 * 1024 * 1024, 64 * 1024 * 1024),
    "fast": (32 * 1024 * 1024, 512 * 1024 * 1024),
    "compact": (256 * 1024, 1024 * 1024),
    "system": None,
}
DEFAULT = "system"
MODES = tuple(SETTINGS)
_done: dict | None = None


def _libc():
    """glibc's C library through ctypes, or None where the C library is not glibc."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        version = libc.gnu_get_libc_version      # glibc only (musl has no such symbol)
        version.restype = ctypes.c_char_p
        version()
        libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
        libc.mallopt.restype = ctypes.c_int
        return libc
    except (OSError, AttributeError):
        return None


def configure_malloc() -> dict:
    """Apply the ``MECANO_MALLOC`` mode (see the module docstring), once per process.

    Returns what was set, ``{"M_MMAP_THRESHOLD": bytes, "M_TRIM_THRESHOLD": bytes}`` (a
    setting left to glibc's own variables is missing), or ``{}`` when nothing was done:
    mode ``system`` (the default), or not glibc. Safe to call any number of times. Raises
    OptionError for another value of ``MECANO_MALLOC``.
    """
    global _done
    if _done is not None:
        return dict(_done)
    done: dict = {}
    mode = os.environ.get("MECANO_MALLOC", "").strip().lower() or DEFAULT
    if mode not in MODES:
        from mecano_py.errors import OptionError

        raise OptionError(f"environment variable MECANO_MALLOC={mode!r}: expected one of "
                          f"{', '.join(MODES)}")
    if SETTINGS[mode] is not None:
        libc = _libc()
        if libc is not None:
            mmap_threshold, trim_threshold = SETTINGS[mode]
            for name, param, value, env in (
                    ("M_MMAP_THRESHOLD", M_MMAP_THRESHOLD, mmap_threshold,
                     "MALLOC_MMAP_THRESHOLD_"),
                    ("M_TRIM_THRESHOLD", M_TRIM_THRESHOLD, trim_threshold,
                     "MALLOC_TRIM_THRESHOLD_")):
                if env in os.environ:
                    continue                 # the user's glibc setting wins
                if libc.mallopt(param, value) == 1:   # 1: success, 0: refused
                    done[name] = value
    _done = done
    return dict(done)
