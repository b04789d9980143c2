"""The ``mecano`` command line (click): the group, ``run``'s options, and the other commands
(mecano_py/cli_tools.py, imported when named). What ``run`` does, and its exit codes, are
in :mod:`mecano_py.run_command`, which the ``mecano`` program also calls without click for
the usual ``run`` arguments (mecano_py/__main__.py).
"""

from __future__ import annotations

from pathlib import Path

import click

from mecano_py import __version__
from mecano_py.run_command import run_deck, single_threaded_blas


class CommandGroup(click.Group):
    """The `mecano` group: `run` is defined here, the other commands in
    :mod:`mecano_py.cli_tools`, imported when one of them is named or listed (click's lazily
    loaded subcommands): building their ~40 options costs ~1.5 ms that `mecano run` skips."""

    #: command name -> its object in mecano_py.cli_tools
    TOOLS = {"batch": "batch_command", "check": "check", "export": "export",
             "inspect": "inspect", "kernels": "kernels", "plot": "plot", "study": "study",
             "sweep": "sweep"}

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*super().list_commands(ctx), *self.TOOLS})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.TOOLS and cmd_name not in self.commands:
            from mecano_py import cli_tools

            for name, attr in self.TOOLS.items():
                self.add_command(getattr(cli_tools, attr), name)
        return super().get_command(ctx, cmd_name)


@click.group(cls=CommandGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mecano")
def main() -> None:
    """mecano: flexible-multibody analysis with geometrically exact beams."""
    single_threaded_blas()


@main.command()
@click.argument("deck", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Result file (default: the deck's output.file, else DECK.h5 beside the deck).")
@click.option("-q", "--quiet", is_flag=True, help="No progress lines.")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help="Override a deck value, e.g. beams.arm.elements=8 (repeatable; docs/batch.md).")
@click.option("--restart", type=click.Path(dir_okay=False, path_type=Path),
              help="Continue the run stored in this result file (docs/reliability.md).")
@click.option("--from-step", type=int, default=None, metavar="K",
              help="With --restart: the stored step to continue from (default: the last).")
@click.option("--in-place", is_flag=True,
              help="With --restart: replace the restart file when the run ends (default: a "
                   "new file, -o or OUT.restart.h5).")
def run(deck: Path, output: Path | None, quiet: bool, settings: tuple[str, ...] = (),
        restart: Path | None = None, from_step: int | None = None,
        in_place: bool = False) -> None:
    """Solve DECK and write the results to an HDF5 file."""
    run_deck(deck, output, quiet, settings, restart, from_step, in_place)


if __name__ == "__main__":  # pragma: no cover - `python -m mecano_py.cli`: the program
    from mecano_py.__main__ import main as program

    program()
