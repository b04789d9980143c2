"""What `mecano run` on the 45-degree bend loads, and how its classes are made (issue 5).

The whole-process time of a small run is mostly imports (benchmarks/paper_examples.py, the
bend's process row). These checks pin the lazy imports and the cheap class construction so
that the gain cannot regress silently; behaviour, not timing (tests/unit/test_startup_imports.py
covers numpy/scipy/h5py on the same paths).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BEND = ROOT / "inputs" / "bend45.yaml"

#: never needed by a static beam deck without joints or springs, written to a file
NOT_ON_THE_BEND_PATH = (
    "scipy", "numba", "matplotlib", "dask", "distributed", "pandas",
    "mecano_py.solvers.dynamic", "mecano_py.solvers.adaptive", "mecano_py.solvers.spatial",
    "mecano_py.solvers.compiled", "mecano_py.solvers.diagnose",
    "mecano_py.constraints.joints", "mecano_py.elements.springs", "mecano_py.plot",
    "mecano_py.study", "mecano_py.batch", "mecano_py.advise", "mecano_py.output.inspection",
    "mecano_py.output.xdmf", "mecano_py.cli_tools",
    "yaml",     # an ordinary deck is read by mecano_py/deck/reader.py
)
#: modules of the bend's path whose dataclasses must come from mecano_py._fastclass
FAST_CLASS_MODULES = ("mecano_py.deck.types", "mecano_py.model", "mecano_py.elements.beam",
                      "mecano_py.elements.inertia", "mecano_py.solvers.static",
                      "mecano_py.solvers.newton", "mecano_py.api")


def _probe(tmp_path: Path, code: str, env: dict[str, str] | None = None):
    """Run ``code`` in a fresh interpreter with the checkout importable; the JSON it prints
    after ``REPORT `` (on its last such line)."""
    env = dict(os.environ if env is None else env)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    line = [x for x in done.stdout.splitlines() if x.startswith("REPORT ")][-1]
    return json.loads(line[len("REPORT "):])


def test_mecano_run_on_the_bend_leaves_the_other_paths_unloaded(tmp_path):
    out = tmp_path / "bend.h5"
    probe = (
        "import json, sys\nfrom mecano_py.cli import main\n"
        f"sys.argv = ['mecano', 'run', {str(BEND)!r}, '-q', '-o', {str(out)!r}]\n"
        "try:\n    main()\nexcept SystemExit as exc:\n    assert exc.code in (0, None), exc\n"
        f"print('REPORT ' + json.dumps([m for m in {NOT_ON_THE_BEND_PATH!r} "
        "if m in sys.modules]))")
    assert _probe(tmp_path, probe) == []
    assert out.is_file()


@pytest.mark.parametrize("name", FAST_CLASS_MODULES)
def test_the_run_path_dataclasses_are_made_by_the_fast_decorator(name):
    module = importlib.import_module(name)
    classes = [c for c in vars(module).values()
               if isinstance(c, type) and c.__module__ == name and dataclasses.is_dataclass(c)]
    assert classes, name
    for cls in classes:
        # the standard decorator's methods are compiled from "<string>" too, but its
        # __eq__/__repr__ are not closures of mecano_py/_fastclass.py
        assert cls.__eq__.__code__.co_filename.endswith("_fastclass.py"), cls.__qualname__


def _run_bend_and_report(tmp_path: Path, extra_env: dict[str, str]) -> dict:
    out = tmp_path / "bend.h5"
    probe = (
        "import json, os, sys\nfrom mecano_py.cli import main\n"
        f"sys.argv = ['mecano', 'run', {str(BEND)!r}, '-q', '-o', {str(out)!r}]\n"
        "try:\n    main()\nexcept SystemExit as exc:\n    assert exc.code in (0, None), exc\n"
        "threads = len(os.listdir('/proc/self/task')) if os.path.isdir('/proc/self/task') "
        "else None\n"
        "print('REPORT ' + json.dumps({'threads': threads, "
        "'openblas': os.environ.get('OPENBLAS_NUM_THREADS')}))")
    env = {k: v for k, v in os.environ.items() if k not in
           ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env.update(extra_env)
    return _probe(tmp_path, probe, env)


def test_the_cli_runs_with_one_blas_thread_unless_the_environment_chose(tmp_path):
    # no BLAS worker threads spinning after numpy loads (~0.1 s of CPU on a small run)
    report = _run_bend_and_report(tmp_path, {})
    assert report["openblas"] == "1"
    if report["threads"] is not None:
        assert report["threads"] == 1
    # the user's choice stands (OpenBLAS reads OMP_NUM_THREADS when its own is unset)
    report = _run_bend_and_report(tmp_path, {"OMP_NUM_THREADS": "2"})
    assert report["openblas"] is None


def test_the_collector_is_paused_for_the_start_up_only(tmp_path):
    # run_command._StartupCollectorPause: off while the run starts, on for the solve
    # and after the command (an error before the solve too); the start-up objects frozen once
    out = tmp_path / "bend.h5"
    probe = (
        "import gc, json, sys\nimport mecano_py.api as api\nfrom mecano_py.cli import main\n"
        "seen = []\nsolve = api.solve\n"
        "def spy(*a, **k):\n    seen.append(gc.isenabled())\n    return solve(*a, **k)\n"
        "api.solve = spy\nstates = []\n"
        f"for args in (['run', {str(BEND)!r}, '-q', '-o', {str(out)!r}], "
        f"['run', {str(tmp_path / 'missing.yaml')!r}], "
        f"['run', {str(BEND)!r}, '-q', '-o', {str(out)!r}]):\n"
        "    try:\n        main(args)\n    except SystemExit as exc:\n"
        "        states.append((exc.code, gc.isenabled(), gc.get_freeze_count()))\n"
        "print('REPORT ' + json.dumps({'seen': seen, 'states': states}))")
    report = _probe(tmp_path, probe)
    assert report["seen"] == [True, True]                 # the solves ran with the collector
    (code1, on1, frozen1), (code2, on2, frozen2), (code3, on3, frozen3) = report["states"]
    assert (code1, code2, code3) == (0, 2, 0) and on1 and on2 and on3
    # frozen once: later runs add nothing (frozen objects can still be freed by refcount)
    assert frozen1 > 1000 and frozen3 <= frozen2 <= frozen1
