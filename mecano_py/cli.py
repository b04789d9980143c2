"""The ``mecano`` command: parse options, call the API, print, set the exit code.

Exit codes: 0 success; 2 bad input (deck, options, unreadable file); 1 a run that did not
complete (divergence: every converged step is in the file, status ``diverged``);
130 interrupted by Ctrl-C (status ``interrupted``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from mecano_py import __version__
from mecano_py.errors import MecanoError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def _fail(exc: MecanoError) -> None:
    click.echo(f"error: {exc}", err=True)
    sys.exit(exc.exit_code)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mecano")
def main() -> None:
    """mecano: flexible-multibody analysis with geometrically exact beams."""


@main.command()
@click.argument("deck", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Result file (default: the deck's output.file, else DECK.h5 beside the deck).")
@click.option("-q", "--quiet", is_flag=True, help="No progress lines.")
def run(deck: Path, output: Path | None, quiet: bool) -> None:
    """Solve DECK and write the results to an HDF5 file."""
    from mecano_py import api

    def progress(record) -> None:
        if record.index == 0:
            return
        cut = f"  (cut {record.cuts}x)" if record.cuts else ""
        click.echo(f"  step {record.index:4d}  t = {record.time:10.6g}  "
                   f"iterations {record.iterations:3d}  residual {record.residual:9.2e}{cut}")

    try:
        d = api.load_deck(deck)
        model = api.build_model(d)
        target = api.output_path(d, output)
        if not quiet:
            s = model.summary()
            click.echo(f"{d.title or deck.name}: {s['nodes']} nodes, {s['elements']} elements, "
                       f"{s['free dofs']} free dofs -> {target}")
        result = api.solve(model, d, output=target, progress=None if quiet else progress)
    except MecanoError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        click.echo("interrupted: every converged step is in the output file (if it was "
                   "created), with status `interrupted`", err=True)
        sys.exit(EXIT_INTERRUPTED)
    except Exception as exc:  # a defect, not bad input: say so on one line, status `failed`
        click.echo(f"error: internal failure ({type(exc).__name__}: {exc}); the output file "
                   "has status `failed`", err=True)
        sys.exit(EXIT_FAILED)
    if result.status != "completed":
        click.echo(f"{result.status}: {result.message}", err=True)
        click.echo(f"{result.steps} steps stored in {result.output}", err=True)
        sys.exit(EXIT_FAILED)
    if not quiet:
        click.echo(f"completed: {result.steps - 1} increments, {result.iterations} Newton "
                   f"iterations, {result.wall_time:.3g} s -> {result.output}")


@main.command()
@click.argument("deck", type=click.Path(dir_okay=False, path_type=Path))
def check(deck: Path) -> None:
    """Validate DECK and print a summary of the model, without solving."""
    from mecano_py import api

    try:
        d = api.load_deck(deck)
        model = api.build_model(d)
    except MecanoError as exc:
        _fail(exc)
    s = model.summary()
    click.echo(f"{deck}: valid")
    click.echo(f"  title      {d.title}")
    for key in ("nodes", "beams", "elements", "supports", "loads", "dofs", "free dofs"):
        click.echo(f"  {key:<10} {s[key]}")
    a = d.analysis
    times = api.static_settings(d).times
    click.echo(f"  analysis   {a.type}, {len(times)} increments to t = {times[-1]:g}, "
               f"tolerance {a.tolerance:g}")
    click.echo(f"  output     {api.output_path(d)}")


@main.command()
@click.argument("result", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--node", "nodes", multiple=True,
              help="Print this node's final position (repeatable).")
def inspect(result: Path, nodes: tuple[str, ...]) -> None:
    """Print what a result file holds: title, status, steps, model size, datasets."""
    from mecano_py.output import summarize

    try:
        click.echo(summarize(result, list(nodes)))
    except MecanoError as exc:
        _fail(exc)


if __name__ == "__main__":  # pragma: no cover
    main()
