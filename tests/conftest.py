"""Shared fixtures: the repository's paths and an in-process runner for the `mecano` command."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
from click.testing import CliRunner

from mecano_py.cli import main

REPO_ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Invocation:
    """What one `mecano ...` call gave: exit code, stdout and stderr kept apart."""

    exit_code: int
    stdout: str
    stderr: str
    exception: BaseException | None


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def bend45() -> Path:
    """The main job's deck, inputs/bend45.yaml (read it, never write beside it)."""
    return REPO_ROOT / "inputs" / "bend45.yaml"


@pytest.fixture(scope="session")
def mecano():
    """``mecano(*args)`` runs the command in-process (click's CliRunner) -> Invocation."""
    try:
        runner = CliRunner(mix_stderr=False)  # click < 8.2
    except TypeError:
        runner = CliRunner()  # click >= 8.2 always keeps stderr apart

    def invoke(*args: object) -> Invocation:
        result = runner.invoke(main, [str(a) for a in args])
        return Invocation(result.exit_code, result.stdout, result.stderr, result.exception)

    return invoke
