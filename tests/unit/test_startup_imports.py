"""Start-up cost of small runs: what `mecano` imports before and while it solves a small deck.

Each check runs a fresh interpreter (``sys.modules`` of the test process is full already) and
lists the modules that are loaded at the end. Heavy packages are imported only on the paths
that need them: scipy for large or constrained systems, h5py only to write or read a file,
the joint and spring kernels only for decks that have joints or springs. Behaviour, not
timing: the benchmark (benchmarks/paper_examples.py) measures the time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BEND = ROOT / "inputs" / "bend45.yaml"
WATCHED = ("numpy", "scipy", "h5py", "yaml", "click", "mecano_py.api",
           "mecano_py.constraints.joints", "mecano_py.elements.springs", "mecano_py.output.hdf5")


def _loaded_after(code: str, cwd: Path) -> set[str]:
    """The WATCHED modules in sys.modules after running ``code`` in a new interpreter."""
    probe = (f"{code}\nimport json, sys\n"
             f"print('LOADED ' + json.dumps([m for m in {WATCHED!r} if m in sys.modules]))")
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path)
    done = subprocess.run([sys.executable, "-c", probe], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    line = [x for x in done.stdout.splitlines() if x.startswith("LOADED ")][-1]
    return set(json.loads(line[len("LOADED "):]))


def test_importing_the_cli_loads_click_only(tmp_path):
    # `mecano --help` and `mecano --version` must not pay for numpy, the deck parser or h5py
    loaded = _loaded_after("import mecano_py.cli", tmp_path)
    assert loaded == {"click"}


def test_a_small_run_without_a_file_never_imports_h5py_or_scipy(tmp_path):
    code = (f"from mecano_py import api\n"
            f"deck = api.load_deck({str(BEND)!r})\n"
            f"res = api.solve(api.build_model(deck), deck)\n"
            f"assert res.ok and res.iterations > 0")
    loaded = _loaded_after(code, tmp_path)
    assert "numpy" in loaded
    assert "yaml" not in loaded       # an ordinary deck is read by mecano_py/deck/reader.py
    # no joints, no springs: their kernels stay unloaded; no file: no h5py; 48 free dofs: dense
    assert not loaded & {"scipy", "h5py", "mecano_py.output.hdf5",
                         "mecano_py.constraints.joints", "mecano_py.elements.springs"}


def test_mecano_run_on_the_bend_imports_h5py_to_write_but_never_scipy(tmp_path):
    out = tmp_path / "bend.h5"
    code = ("import sys\nfrom mecano_py.cli import main\n"
            f"sys.argv = ['mecano', 'run', {str(BEND)!r}, '-q', '-o', {str(out)!r}]\n"
            "try:\n    main()\nexcept SystemExit as exc:\n    assert exc.code in (0, None), exc")
    loaded = _loaded_after(code, tmp_path)
    assert out.is_file()
    assert {"h5py", "mecano_py.output.hdf5", "numpy", "click"} <= loaded and "yaml" not in loaded
    assert not loaded & {"scipy", "mecano_py.constraints.joints", "mecano_py.elements.springs"}


def test_a_deck_with_a_spring_and_a_joint_loads_their_kernels(tmp_path):
    # the lazy imports must still happen where they are needed (a deck with both kinds)
    deck = tmp_path / "both.yaml"
    deck.write_text("""\
mecano: 1
materials: {steel: {E: 2.1e11, nu: 0.3}}
sections: {s: {material: steel, circle: {diameter: 0.02}}}
nodes: {a: [0, 0, 0], b: [1, 0, 0], c: [2, 0, 0]}
beams: {ab: {section: s, from: a, to: b, elements: 2, orientation: [0, 0, 1]}}
supports: {a: clamp}
springs: {k: {type: axial, nodes: [b, c], stiffness: 1000.0}}
joints: {j: {type: spherical, nodes: [c, ground], point: [2, 0, 0]}}
loads: [{node: b, force: [0, 0, -10]}]
analysis: {type: static, steps: 1}
""")
    code = (f"from mecano_py import api\n"
            f"from mecano_py.assembly import System\n"
            f"deck = api.load_deck({str(deck)!r})\n"
            f"system = System(api.build_model(deck))\n"
            f"ev = system.evaluate(system.initial_state(), 1.0)\n"
            f"assert ev.constraint.size and system.model.springs is not None")
    loaded = _loaded_after(code, tmp_path)
    assert {"mecano_py.constraints.joints", "mecano_py.elements.springs"} <= loaded
