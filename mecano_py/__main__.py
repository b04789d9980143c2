"""The ``mecano`` program (the console script, ``python -m mecano_py``).

Before click, numpy and the rest are imported, a ``run`` command forks its writer process
(mecano_py/output/writer_process.py), so that the writer's imports (numpy, h5py) overlap
all of the solver's. Whether the run then uses it is decided by ``run`` itself (a restart
does not): this look at the arguments only saves time, it decides nothing.
"""

from __future__ import annotations

import sys


def main() -> None:
    """Run the ``mecano`` command line as this process's program."""
    if sys.argv[1:2] != ["run"]:
        from mecano_py.cli import main as command

        command()
        return
    from mecano_py.output import writer_process

    writer_process.prestart()
    try:
        from mecano_py.cli import main as command

        command()
    finally:   # click exits (SystemExit) before `run` for --help or a usage error
        writer_process.discard_prestarted()


if __name__ == "__main__":
    main()
