"""`mecano run` without click (mecano_py/run_command.py `plain_arguments`, mecano_py/__main__.py).

The program reads the usual `run` arguments itself and leaves every other to click. The
reference is click: every argument list the program accepts must parse, in click, to the
same values (checked on listed cases and on generated lists of the options' tokens), and a
run through the program must print, write and exit as the click command does.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mecano_py import cli
from mecano_py.run_command import plain_arguments

ROOT = Path(__file__).resolve().parents[2]
BEND = ROOT / "inputs" / "bend45.yaml"
DEFAULTS = {"restart": None, "from_step": None, "in_place": False}


def _click_parse(args: list[str]) -> dict:
    """The values click's `run` command gives ``args`` (its parser, no callback)."""
    with cli.run.make_context("run", list(args)) as ctx:
        return dict(ctx.params)


@pytest.mark.parametrize("args", [
    ["deck.yaml"],
    ["deck.yaml", "-q"],
    ["-q", "deck.yaml"],
    ["deck.yaml", "-o", "out.h5"],
    ["--output", "o.h5", "deck.yaml", "--quiet"],
    ["deck.yaml", "--set", "beams.arm.elements=8", "--set", "analysis.steps=3"],
    ["deck.yaml", "-q", "-q"],
    ["sub dir/deck with spaces.yaml", "-o", "r\u00e9sultat.h5"],
])
def test_the_usual_arguments_are_read_as_click_reads_them(args):
    plain = plain_arguments(args)
    assert plain is not None, args
    assert {**DEFAULTS, **plain} == _click_parse(args)


def test_anything_else_is_left_to_click(tmp_path):
    folder = tmp_path / "folder"
    folder.mkdir()
    for args in ([], ["-q"], ["--help"], ["-h"], ["deck.yaml", "--help"],
                 ["deck.yaml", "--restart", "r.h5"], ["deck.yaml", "--in-place"],
                 ["deck.yaml", "--from-step", "2"], ["deck.yaml", "--output=o.h5"],
                 ["a.yaml", "b.yaml"], ["deck.yaml", "-o"], ["deck.yaml", "-o", "-q"],
                 ["deck.yaml", "-o", "a.h5", "-o", "b.h5"], ["-qo", "x.h5", "deck.yaml"],
                 ["--", "deck.yaml"], ["-"], [""], ["deck.yaml", "--set"],
                 ["deck.yaml", "--set", ""], [str(folder)], ["deck.yaml", "-o", str(folder)],
                 ["deck.yaml", "--verbose"]):
        assert plain_arguments(args) is None, args


TOKENS = ["-q", "--quiet", "-o", "--output", "--set", "deck.yaml", "out.h5", "a.b=1", "-",
          "", "--help", "--restart", "r.h5", "--output=x.h5", "--from-step", "3",
          "--in-place", "--", "-qo", "x=-1"]


@settings(max_examples=400, deadline=None)
@given(st.lists(st.sampled_from(TOKENS), max_size=7))
def test_whatever_the_program_accepts_click_parses_the_same(args):
    plain = plain_arguments(args)
    if plain is not None:   # click must accept it too, with the same values
        assert {**DEFAULTS, **plain} == _click_parse(args)


def _program(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    """`python -m mecano_py ARGS` in tmp_path, reporting whether click was imported."""
    code = ("import json, sys\nfrom mecano_py.__main__ import main\n"
            f"sys.argv = ['mecano', *{list(args)!r}]\n"
            "try:\n    main()\nfinally:\n"
            "    print('REPORT ' + json.dumps('click' in sys.modules), file=sys.stderr)")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    return subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)


def _split_report(stderr: str) -> tuple[str, bool]:
    lines = stderr.splitlines(keepends=True)
    assert lines[-1].startswith("REPORT "), stderr
    return "".join(lines[:-1]), json.loads(lines[-1][len("REPORT "):])


def _timeless(text: str) -> str:
    return re.sub(r"iterations, [0-9.e+-]+ s ->", "iterations, T s ->", text)


@pytest.mark.parametrize("case", ["bend", "missing deck", "bad deck", "bad --set"])
def test_the_program_prints_writes_and_exits_as_the_click_command(tmp_path, mecano, case,
                                                                 monkeypatch):
    (tmp_path / "bad.yaml").write_text(
        BEND.read_text().replace("supports:", "supports:\n  B7: clamp", 1))
    args = {"bend": [str(BEND), "-o", "out.h5"],
            "missing deck": [str(tmp_path / "nowhere.yaml")],
            "bad deck": [str(tmp_path / "bad.yaml"), "-o", "bad.h5"],
            "bad --set": [str(BEND), "--set", "beams.nothing.elements=3", "-o", "x.h5"]}[case]
    done = _program(tmp_path, "run", *args)
    stderr, click_imported = _split_report(done.stderr)
    assert not click_imported
    # the click command, in this process, from the same folder (relative -o)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out.h5").unlink(missing_ok=True)
    reference = mecano("run", *args)
    assert done.returncode == reference.exit_code, (done.stderr, reference.stderr)
    assert _timeless(done.stdout) == _timeless(reference.stdout)
    assert stderr == reference.stderr
    if case == "bend":
        assert done.returncode == 0 and "completed: 6 increments" in done.stdout
    else:
        assert done.returncode == 2 and stderr.startswith("error: ")
        assert not list(tmp_path.glob("*.h5"))     # nothing written for bad input


def test_other_arguments_still_go_to_click(tmp_path):
    done = _program(tmp_path, "run", "--help")
    stderr, click_imported = _split_report(done.stderr)
    assert done.returncode == 0 and click_imported
    assert "--restart" in done.stdout
    done = _program(tmp_path, "run", str(BEND), "--bogus")
    stderr, click_imported = _split_report(done.stderr)
    assert done.returncode == 2 and click_imported and "--bogus" in stderr
