"""A batch runner that only crashes, in a module light enough (os, signal) that a worker
process imports it in milliseconds, so that a test can run hundreds of crashing cases."""

from __future__ import annotations

import os
import signal


def crash(case, quantities) -> None:
    """Ends the worker process: SIGKILL for a case named `kill`, ``os._exit(3)`` otherwise."""
    if case.name == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    os._exit(3)
