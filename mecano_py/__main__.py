"""The ``mecano`` program (the console script, ``python -m mecano_py``).

Before numpy and the rest are imported, a ``run`` command forks its writer process
(mecano_py/output/writer_process.py), so that the writer's imports (numpy, h5py) overlap
all of the solver's. Whether the run then uses it is decided by ``run`` itself (a restart
does not): this look at the arguments only saves time, it decides nothing. The usual
``run`` arguments (a deck, ``-q``, ``-o PATH``, ``--set``) are then read without click
(:func:`mecano_py.run_command.plain_arguments`: ~15-20 ms less); any other, and every
other command, go to click (mecano_py/cli.py).

A ``run`` that ends with an exit code (``sys.exit``: every normal end, a bad deck and a
divergence included) then ends the process without the interpreter's teardown: after every
atexit handler registered later has run and the standard streams are flushed,
``os._exit`` skips the final garbage collection and the freeing of every module, numpy's
included (~6 ms of a small run, nothing a finished run needs: its file is closed; the
technique of Instagram's "Dismissing Python Garbage Collection at Instagram", 2017). An
uncaught exception ends as Python ends it.
"""

from __future__ import annotations

import sys

_EXIT_CODE: list[int] = []   # set when `run` ended with SystemExit: the code to end with


def _exit_without_teardown() -> None:
    """The last atexit handler (the first registered): end now with the run's exit code."""
    if not _EXIT_CODE:
        return
    import os

    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:      # None: the descriptor was closed when Python started
                stream.flush()
        except (OSError, ValueError):   # a closed pipe or stream: nothing more to say there
            pass
    os._exit(_EXIT_CODE[0])


def _run(args: list[str]) -> None:
    """``mecano run ARGS``: the usual arguments read here, the rest by click."""
    from mecano_py import run_command

    arguments = run_command.plain_arguments(args)
    if arguments is None:
        from mecano_py.cli import main as command

        command()
        return
    run_command.single_threaded_blas()   # what the click group does first
    run_command.run_deck(**arguments)
    sys.exit(run_command.EXIT_OK)        # as click ends a command that returned


def main() -> None:
    """Run the ``mecano`` command line as this process's program."""
    if sys.argv[1:2] != ["run"]:
        from mecano_py.cli import main as command

        command()
        return
    import atexit

    atexit.register(_exit_without_teardown)
    try:
        from mecano_py.output import writer_process

        writer_process.prestart()
        try:
            _run(sys.argv[2:])
        except SystemExit as exc:
            if exc.code is None or isinstance(exc.code, int):
                _EXIT_CODE.append(exc.code or 0)
            raise
        finally:   # click exits (SystemExit) before `run` for --help or a usage error
            writer_process.discard_prestarted()
    except KeyboardInterrupt:   # Ctrl-C before `run` handles it (imports) or after: no traceback
        _interrupted()


def _interrupted() -> None:
    """End a ``run`` stopped by Ctrl-C outside of its own handling: one line, exit code 130."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)   # a second Ctrl-C: the same end
    try:
        sys.stderr.write("interrupted: every converged step is in the output file (if it "
                         "was created), with status `interrupted`\n")
        sys.stderr.flush()
    except (AttributeError, OSError, ValueError):  # no stderr, or one that fails
        pass
    _EXIT_CODE[:] = [130]
    sys.exit(130)


if __name__ == "__main__":
    main()
