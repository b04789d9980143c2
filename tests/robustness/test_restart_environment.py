"""Restart as a user who lost a run uses it: files of runs killed mid-write, decks edited
since, Ctrl-C during an in-place continuation (docs/reliability.md, "Restart").

Every comparison with an uninterrupted run is bitwise (assert_array_equal): the restart
restores the solver's float64 arrays exactly (tests/robustness/test_restart.py).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py import api
from mecano_py.errors import OptionError

REPO = Path(__file__).resolve().parents[2]


def _top(tmp: Path, end: float, name: str) -> Path:
    """inputs/heavy_top.yaml to ``end`` (h = 0.05: 20 steps per second), file NAME.h5."""
    text = (REPO / "inputs" / "heavy_top.yaml").read_text(encoding="utf-8")
    deck = tmp / f"{name}.yaml"
    deck.write_text(text.replace("end: 5.0", f"end: {end}").replace("heavy_top.h5", f"{name}.h5"),
                    encoding="utf-8")
    return deck


def _same_steps(reference: Path, other: Path) -> None:
    """Every per-step dataset of ``reference`` equals ``other``'s, bit for bit."""
    with h5py.File(reference, "r") as a, h5py.File(other, "r") as b:
        assert a["steps/time"].shape == b["steps/time"].shape
        for group in ("steps", "nodes", "energy", "state"):
            for name, item in a[group].items():
                if isinstance(item, h5py.Dataset):
                    np.testing.assert_array_equal(item[()], b[f"{group}/{name}"][()],
                                                  err_msg=f"{group}/{name}")


def _mecano(*args: object) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    return subprocess.run([sys.executable, "-m", "mecano_py", "run", *map(str, args)],
                          env=env, capture_output=True, text=True, timeout=60)


def test_a_from_step_past_the_decks_end_is_refused(tmp_path):
    """A run killed at t = 1 restarted with a deck that ends at 0.5: the stored step lies
    past the end the deck asks for. Before the fix the restart "completed" with the steps
    to t = 1 (not the run of that deck); now one line says so, exit 2, no file."""
    full = api.run(_top(tmp_path, 1.0, "long"))
    assert full.status == "completed" and full.steps == 21
    short = _top(tmp_path, 0.5, "short")
    out = tmp_path / "x.h5"
    with pytest.raises(OptionError, match=r"past .* end 0\.5; .* up to 10"):
        api.run(short, output=out, restart=full.output)
    with pytest.raises(OptionError, match=r"past"):
        api.run(short, output=out, restart=full.output, from_step=11)
    assert not out.exists()
    done = _mecano(short, "-q", "--restart", full.output, "-o", out)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "past" in done.stderr
    assert not out.exists()
    # the step at the end itself, or before it, continues as the short run does
    api.run(short, output=out, restart=full.output, from_step=10)
    reference = api.run(short)
    _same_steps(reference.output, out)


@pytest.mark.parametrize("grow", ["one field", "every field"])
def test_restart_of_a_file_killed_in_the_middle_of_a_block(tmp_path, grow):
    """A SIGKILL while a block of steps is written can leave some datasets longer than
    others, or every one grown over rows never written (HDF5's fill value, zeros): the
    file's extents reached the disk, its chunks did not. The restart continues from the
    last step that every field holds, as the uninterrupted run. Before the fix: refused
    ("unequal lengths"), or continued from a zero state."""
    deck = _top(tmp_path, 1.0, "top")
    full = api.run(deck)
    reference = tmp_path / "reference.h5"
    shutil.copy(full.output, reference)
    killed = tmp_path / "killed.h5"
    with h5py.File(full.output, "r") as f:
        paths = ["steps/time", "nodes/position", "nodes/rotation", "nodes/velocity",
                 "state/step", "state/acceleration"]
        assert all(f[p].shape[0] == 21 for p in paths)
    shutil.copy(full.output, killed)
    with h5py.File(killed, "r+") as f:
        f.attrs["status"] = "running"
        f.visititems(lambda name, item: item.resize(24, axis=0) if (
            isinstance(item, h5py.Dataset) and item.maxshape[0] is None
            and (grow == "every field" or name == "nodes/position")) else None)
        if grow == "every field":   # the rows from 13 on never reached the disk
            for p in paths:
                f[p][13:] = 0
    out = tmp_path / "continued.h5"
    result = api.run(deck, output=out, restart=killed)
    assert result.status == "completed"
    _same_steps(reference, out)
    with h5py.File(out, "r") as f:
        expect = 12 if grow == "every field" else 20
        assert int(f.attrs["restart_step"]) == expect


def test_interrupted_in_place_restart_keeps_the_longer_original(tmp_path):
    """Ctrl-C a few steps into an in-place restart from an early step: the continuation
    holds fewer steps than the file it would replace, all of them equal to the file's own
    (the same run). Before the fix the file was replaced and its later steps lost."""
    deck = _top(tmp_path, 1.0, "top")
    full = api.run(deck)
    before = full.output.read_bytes()

    def stop(record) -> None:
        if record.index >= 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as stopped:
        api.run(deck, restart=full.output, from_step=2, in_place=True, progress=stop)
    assert full.output.read_bytes() == before
    # and the user is told the file was kept, not that it now ends `interrupted`
    assert "was left as it was" in " ".join(getattr(stopped.value, "__notes__", []))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["top.h5", "top.yaml"]
    # a continuation that goes further than the file does replace it, interrupted or not
    longer = _top(tmp_path, 2.0, "top")

    def stop_late(record) -> None:
        if record.index >= 30:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        api.run(longer, restart=full.output, from_step=15, in_place=True, progress=stop_late)
    with h5py.File(full.output, "r") as f:
        assert f.attrs["status"] == "interrupted" and f["steps/time"].shape[0] > 21


def test_a_restart_file_of_a_newer_layout_is_refused(tmp_path):
    """A file written by a newer mecano (root `layout_version` above this program's): its
    /state may hold what this version cannot restore. Before the fix it was continued
    silently, and the continuation written with the older layout."""
    from mecano_py.output.status import LAYOUT_VERSION

    deck = _top(tmp_path, 0.2, "top")
    full = api.run(deck)
    with h5py.File(full.output, "r+") as f:
        f.attrs["layout_version"] = LAYOUT_VERSION + 1
    out = tmp_path / "x.h5"
    done = _mecano(deck, "-q", "--restart", full.output, "-o", out)
    assert done.returncode == 2, done.stderr
    line, = done.stderr.strip().splitlines()
    assert line.startswith(f"error: restart file {full.output} has result layout") and \
        "newer" in line
    assert not out.exists()


def test_an_output_that_is_a_hard_link_to_the_restart_file_leaves_it_intact(tmp_path):
    """`-o` naming another name of the restart file (a hard link, which Path.resolve does
    not see): before the fix the continuation was written into the restart file's own
    bytes as it went (a kill midway: both names damaged). Now that name gets the
    continuation by a rename when the run ends, and the restart file keeps its steps."""
    deck = _top(tmp_path, 0.5, "top")
    full = api.run(deck)
    before = full.output.read_bytes()
    other = tmp_path / "other.h5"
    os.link(full.output, other)
    result = api.run(deck, output=other, restart=full.output, from_step=3)
    assert result.status == "completed" and result.output == other
    assert full.output.read_bytes() == before
    assert not os.path.samefile(full.output, other)
    _same_steps(full.output, other)
    with h5py.File(other, "r") as f:
        assert int(f.attrs["restart_step"]) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.h5", "top.h5", "top.yaml"]


@pytest.mark.skipif(os.name != "posix", reason="symbolic links without privileges: POSIX")
def test_in_place_restart_through_a_symbolic_link_replaces_the_file_it_names(tmp_path):
    """`--restart LINK --in-place`: before the fix the link itself was replaced by the
    continuation (a plain file), and the file it named kept the old run."""
    deck = _top(tmp_path, 0.5, "top")
    full = api.run(deck)
    reference = tmp_path / "reference.h5"
    shutil.copy(full.output, reference)
    link = tmp_path / "link.h5"
    link.symlink_to(full.output.name)
    api.run(deck, restart=link, from_step=3, in_place=True)
    assert link.is_symlink() and link.resolve() == full.output.resolve()
    _same_steps(reference, full.output)
    with h5py.File(full.output, "r") as f:
        assert int(f.attrs["restart_step"]) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "link.h5", "reference.h5", "top.h5", "top.yaml"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_FSIZE: Linux")
def test_in_place_restart_on_a_full_disk_keeps_the_restart_file(tmp_path):
    """The disk fills up (RLIMIT_FSIZE, as tests/robustness/test_run_environment.py) after
    the stored steps were copied, during the continuation: exit 1, one line, and the
    restart file is left as it was, not replaced by a shorter `failed` one (as before the
    fix); no temporary file stays."""
    import resource

    deck = _top(tmp_path, 100.0, "top")       # 2001 steps, ~1 MB
    full = api.run(deck)
    reference = tmp_path.parent / f"{tmp_path.name}-reference.h5"
    shutil.copy(full.output, reference)
    limit = int(0.75 * reference.stat().st_size)

    def limited() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    done = subprocess.run([sys.executable, "-m", "mecano_py", "run", str(deck), "-q",
                           "--restart", str(full.output), "--from-step", "500", "--in-place"],
                          env=env, capture_output=True, text=True, timeout=60,
                          preexec_fn=limited)
    assert done.returncode == 1, done.stderr
    line, = done.stderr.strip().splitlines()
    assert "File too large" in line and "Traceback" not in done.stderr
    # the same run, steps and attributes (not bytes: the lock on the original, an HDF5 "r+"
    # open, cannot clear the superblock's open-for-write flag when closing a file above the
    # process's RLIMIT_FSIZE; an ordinary full disk rewrites that byte in place)
    _same_steps(reference, full.output)
    with h5py.File(reference, "r") as a, h5py.File(full.output, "r") as b:
        assert dict(a.attrs) == dict(b.attrs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["top.h5", "top.yaml"]


def test_ctrl_c_while_the_stored_steps_are_copied_closes_the_new_file(tmp_path):
    """Ctrl-C while a restart copies steps 0..K into its new file: the file is closed with
    status `interrupted` and the steps copied so far (what the CLI then says). Before the
    fix it was left open, status `running`. With --in-place the original stays as it was
    and no temporary file is left."""
    from mecano_py.output import ResultWriter

    deck = _top(tmp_path, 0.5, "top")
    full = api.run(deck)
    before = full.output.read_bytes()

    class StoppedWriter(ResultWriter):
        appended = 0

        def append(self, values) -> None:
            StoppedWriter.appended += 1
            if StoppedWriter.appended == 5:
                raise KeyboardInterrupt
            super().append(values)

    for output in (tmp_path / "new.h5", full.output):
        StoppedWriter.appended = 0
        d = api.load_deck(deck)
        with pytest.raises(KeyboardInterrupt):
            api.solve(api.build_model(d), d, output=output, restart=(full.output, 8),
                      open_writer=StoppedWriter)
    with h5py.File(tmp_path / "new.h5", "r") as f:
        assert f.attrs["status"] == "interrupted" and f["steps/time"].shape[0] <= 4
    assert full.output.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.h5", "top.h5", "top.yaml"]


def test_a_restart_onto_its_own_deck_is_refused(tmp_path):
    """`mecano run DECK --restart OUT.h5 -o DECK`: a plain run refuses to write its deck;
    before the fix a restart overwrote the deck with the HDF5 file."""
    deck = _top(tmp_path, 0.2, "top")
    full = api.run(deck)
    text = deck.read_bytes()
    done = _mecano(deck, "-q", "--restart", full.output, "-o", deck)
    assert done.returncode == 2, done.stderr
    line, = done.stderr.strip().splitlines()
    assert line == f"error: output file {deck} is the deck itself; choose another name"
    with pytest.raises(OptionError, match="is the deck itself"):
        api.run(deck, restart=full.output, output=deck)
    assert deck.read_bytes() == text


def test_a_from_step_that_is_not_a_whole_number_is_refused(tmp_path):
    """`from_step=2.7` through the API named step 2 (int() truncated it): refused now, as
    are a bool and a string; a NumPy integer is a step number."""
    deck = _top(tmp_path, 0.2, "top")
    full = api.run(deck)
    for bad in (2.7, 2.0, True, "2"):
        with pytest.raises(OptionError, match="whole step number"):
            api.run(deck, restart=full.output, from_step=bad, write=False)
    result = api.run(deck, restart=full.output, from_step=np.int64(2), write=False)
    assert result.status == "completed"
