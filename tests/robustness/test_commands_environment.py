"""The `mecano` commands other than `run` (inspect, export, plot, study, batch, sweep) used the
way a demanding user would: outputs that are links to the inputs, folders that do not exist,
results of runs that did not complete, scheduler files that are missing, an index that would
land on a case's results, a batch stopped while it reruns crashed cases.

The promises (README.md, docs/batch.md, docs/output.md): bad input -> one line on stderr
naming the file and what is wrong, exit code 2, nothing written; an output never destroys an
input (deck, result file), not even through a symbolic or hard link; a result of a run that
did not complete is used with what it holds, and the command says so; never a traceback.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py
import pytest

from mecano_py.batch import BatchInterrupted, Case, CaseResult, run_cases

REPO = Path(__file__).resolve().parents[2]

SMALL = """\
mecano: 1
title: small cantilever, 2 elements, 2 load increments
sections:
  s: {stiffness: {EA: 1.0e4, GA2: 1.0e4, GA3: 1.0e4, GJ: 10, EI2: 10, EI3: 10}}
nodes: {root: [0, 0, 0], tip: [1, 0, 0]}
beams: {arm: {section: s, from: root, to: tip, elements: 2}}
supports: {root: clamp}
loads: [{node: tip, force: [0, 0, 1]}]
analysis: {type: static, steps: 2}
"""


def _one_line(stderr: str) -> str:
    assert "Traceback" not in stderr, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    return lines[0]


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, bytes]:
    """(deck, result of a completed run, the result's bytes)."""
    folder = tmp_path_factory.mktemp("made")
    deck = folder / "small.yaml"
    deck.write_text(SMALL)
    result = folder / "small.h5"
    from click.testing import CliRunner

    from mecano_py.cli import main

    r = CliRunner().invoke(main, ["run", str(deck), "-o", str(result), "-q"])
    assert r.exit_code == 0, r.output
    return deck, result, result.read_bytes()


@pytest.fixture
def result(made, tmp_path: Path) -> Path:
    """A private copy of the completed result."""
    copy = tmp_path / "r.h5"
    copy.write_bytes(made[2])
    return copy


@pytest.mark.parametrize("link", ["symlink", "hardlink"])
def test_plot_never_writes_through_a_link_to_the_result(mecano, result: Path, link: str
                                                         ) -> None:
    """`plot -o pic.png` where pic.png is a (symbolic or hard) link to the result file: the
    picture was written into the result, destroying it."""
    before = result.read_bytes()
    picture = result.with_name("pic.png")
    (os.symlink if link == "symlink" else os.link)(result, picture)
    r = mecano("plot", result, "node:tip.z", "-o", picture)
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert "would overwrite the result file" in _one_line(r.stderr)
    assert result.read_bytes() == before
    r = mecano("plot", result, "--shape", "-o", picture)
    assert r.exit_code == 2 and result.read_bytes() == before


def test_plot_replaces_a_foreign_link_instead_of_writing_through_it(mecano, result: Path,
                                                                     tmp_path: Path) -> None:
    """A picture whose name is a link to some other file replaces the link (written to a
    temporary file, then renamed): the linked file is left as it was."""
    other = tmp_path / "precious.txt"
    other.write_text("keep me\n")
    picture = tmp_path / "pic.png"
    os.symlink(other, picture)
    r = mecano("plot", result, "node:tip.z", "-o", picture)
    assert r.exit_code == 0, r.stderr
    assert other.read_text() == "keep me\n"
    assert not picture.is_symlink() and picture.read_bytes()[:4] == b"\x89PNG"
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


@pytest.mark.parametrize("args, says", [
    (["--steps", ","], "--steps: give at least one step"),
    (["--times", "nan"], "--times: `nan` is not a finite time"),
])
def test_plot_shape_bad_choice_of_steps(mecano, result: Path, args: list[str], says: str
                                        ) -> None:
    """`--steps ,` raised ValueError from numpy (a traceback); `--times nan` drew step 0."""
    r = mecano("plot", result, "--shape", *args, "-o", result.with_name("s.png"))
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert says in _one_line(r.stderr)
    assert not result.with_name("s.png").exists()


def test_export_into_a_folder_that_does_not_exist(mecano, result: Path) -> None:
    """Was an h5py FileNotFoundError traceback (exit code 1)."""
    r = mecano("export", "--xdmf", result, "-o", result.parent / "nowhere" / "r.xdmf")
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert "folder" in _one_line(r.stderr) and "nowhere" in r.stderr


@pytest.mark.parametrize("status, message", [("running", ""),
                                             ("diverged", "diverged at t = 0.5: stalled")])
def test_export_and_plot_of_an_unfinished_run_say_so(mecano, result: Path, status: str,
                                                      message: str) -> None:
    """They worked on what is stored but said nothing: a user could take the picture or the
    ParaView file for the whole run."""
    with h5py.File(result, "r+") as f:
        f.attrs["status"] = status
        f.attrs["message"] = message
    r = mecano("export", "--xdmf", result)
    assert r.exit_code == 0, r.stderr
    note = _one_line(r.stderr)
    assert note.startswith("note:") and f"status {status}" in note and message in note
    r = mecano("plot", result, "node:tip.z")
    assert r.exit_code == 0, r.stderr
    assert f"status {status}" in _one_line(r.stderr)
    with h5py.File(result, "r+") as f:
        f.attrs["status"] = "completed"
        f.attrs["message"] = ""
    r = mecano("export", "--xdmf", result)
    assert r.exit_code == 0 and r.stderr == ""


# -- study ---------------------------------------------------------------------------------------

DYNAMIC = SMALL.replace("analysis: {type: static, steps: 2}",
                        "analysis: {type: dynamic, end: 0.04, step: 0.01}").replace(
    "s: {stiffness:", "s: {inertia: {mass: 1, J2: 0.01, J3: 0.01}, stiffness:")


@pytest.mark.parametrize("option", ["-o", "--plot"])
@pytest.mark.parametrize("link", ["symlink", "hardlink"])
def test_study_output_that_is_a_link_to_the_deck(mecano, tmp_path: Path, option: str,
                                                 link: str) -> None:
    """`study -o out.json` with out.json a link to the deck wrote the JSON into the deck."""
    deck = tmp_path / "d.yaml"
    deck.write_text(DYNAMIC)
    out = tmp_path / ("out.json" if option == "-o" else "out.png")
    (os.symlink if link == "symlink" else os.link)(deck, out)
    r = mecano("study", deck, "--steps", "0.02,0.01", "-q", option, out)
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert "would overwrite" in _one_line(r.stderr)
    assert deck.read_text() == DYNAMIC


def test_study_plot_format_is_checked_before_the_ladder_runs(mecano, tmp_path: Path) -> None:
    """`--plot x.bmp`: the whole ladder ran, then matplotlib's ValueError (a traceback)."""
    deck = tmp_path / "d.yaml"
    deck.write_text(DYNAMIC)
    r = mecano("study", deck, "--steps", "0.02,0.01", "-q", "--plot", tmp_path / "x.bmp")
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert "x.bmp" in _one_line(r.stderr) and r.stdout == ""
    assert not (tmp_path / "x.bmp").exists()


# -- batch and sweep -----------------------------------------------------------------------------

def _batch(*args: object, cwd: Path, timeout: float = 20) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "mecano_py", "batch", *map(str, args)],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("content", [None, "{}", "not json", '{"address": 8786}'])
def test_scheduler_file_missing_or_not_a_scheduler_file(tmp_path: Path, content) -> None:
    """A missing file made dask wait for it forever (the batch hung); `{}` raised an
    AssertionError deep in dask (a traceback)."""
    (tmp_path / "d.yaml").write_text(SMALL)
    if content is not None:
        (tmp_path / "sched.json").write_text(content)
    r = _batch("d.yaml", "--scheduler-file", "sched.json", cwd=tmp_path, timeout=15)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "sched.json" in _one_line(r.stderr)
    assert not (tmp_path / "index.csv").exists() and not (tmp_path / "d.h5").exists()


def test_index_would_overwrite_a_case_result(mecano, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """`--index out` next to a case writing out.h5: the index replaced that case's results
    (the file then was 'an HDF5 file but not a mecano_py result')."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.yaml").write_text(SMALL)
    r = mecano("batch", "d.yaml", "-j", "1", "--index", "d")
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert "would overwrite the results of case `d`" in _one_line(r.stderr)
    assert not (tmp_path / "d.h5").exists() and not (tmp_path / "d.csv").exists()
    r = mecano("sweep", "d.yaml", "--set", "analysis.steps=1,2", "-j", "1",
               "--index", "d__steps=2")
    assert r.exit_code == 2 and "would overwrite the results of case" in _one_line(r.stderr)
    assert list(tmp_path.iterdir()) == [tmp_path / "d.yaml"]


def test_index_would_overwrite_a_deck(mecano, tmp_path: Path,
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.csv").write_text(SMALL)      # a deck is a deck, whatever its name
    r = mecano("batch", "d.csv", "-j", "1", "--index", "d")
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert "would overwrite the deck" in _one_line(r.stderr)
    assert (tmp_path / "d.csv").read_text() == SMALL


# module level, so that the workers can unpickle it (by reference to this module)
def kill_or_wait(case: Case, quantities) -> CaseResult:
    """`kill` dies by SIGKILL; any other case notes its start in `<folder>/started` (as a
    rerun: called from batch._isolated_entry, or in the pool) and waits (at most 8 s) for
    SIGTERM, then reports `interrupted`."""
    if case.name == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    stop: list[int] = []
    signal.signal(signal.SIGTERM, lambda n, f: stop.append(n))
    frame, where = sys._getframe(), "pool"
    while frame is not None:
        if frame.f_code.co_name == "_isolated_entry":
            where = "rerun"
        frame = frame.f_back
    with open(Path(case.output).parent / "started", "a") as f:
        f.write(f"{case.name} {where}\n")
    start = time.monotonic()
    while not stop and time.monotonic() - start < 8:
        time.sleep(0.02)
    return CaseResult(case, "interrupted" if stop else "completed",
                      "terminated" if stop else "", output=case.output)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX signals")
def test_stop_while_crashed_cases_are_rerun(tmp_path: Path) -> None:
    """A worker killed (SIGKILL) breaks the pool; the cases not finished are rerun one per
    process. Ctrl-C / SIGTERM then did not reach those processes: the batch waited for them
    to finish and listed them as `not run` although they had run to the end."""
    cases = [Case(str(tmp_path / "d.yaml"), (), str(tmp_path / f"{n}.h5"), n)
             for n in ("kill", "wait")]
    started = tmp_path / "started"

    def interrupt_when_rerun() -> None:   # `wait` may or may not start in the pool first
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if started.exists() and "wait rerun" in started.read_text():
                os.kill(os.getpid(), signal.SIGINT)
                return
            time.sleep(0.02)

    watcher = threading.Thread(target=interrupt_when_rerun, daemon=True)
    begin = time.monotonic()
    watcher.start()
    with pytest.raises(BatchInterrupted) as stop:
        run_cases(cases, jobs=2, runner=kill_or_wait)
    elapsed = time.monotonic() - begin
    watcher.join()
    got = {r.case.name: (r.status, r.message) for r in stop.value.results}
    assert got["wait"] == ("interrupted", "terminated"), got
    assert got["kill"][0] in ("failed", "not run"), got
    assert elapsed < 7, elapsed      # the waiting case would have ended by itself at 8 s


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX signals")
def test_sigterm_during_a_study(tmp_path: Path) -> None:
    """SIGTERM killed the study outright (and left its temporary folder); Ctrl-C gave click's
    "Aborted!" and exit code 1. Now: one line naming the levels that ran, exit code 130, no
    study file."""
    deck = tmp_path / "d.yaml"
    deck.write_text(DYNAMIC.replace("end: 0.04", "end: 2"))
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = tmp_path / "s.json"
    proc = subprocess.Popen([sys.executable, "-m", "mecano_py", "study", str(deck), "--steps",
                             "0.01,0.0001", "-o", str(out)], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = proc.stderr.readline()          # the first level's line: the second is running
    assert "h=0.01: completed" in first, first
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, (stdout, stderr)
    line = _one_line(stderr)
    assert "interrupted" in line and "h=0.01 completed" in line
    assert not out.exists()


# -- check --advise --study ----------------------------------------------------------------------

def _study_json(tmp_path: Path, ladder: dict) -> Path:
    """A minimal `mecano study -o` JSON of the deck `other.yaml` with the given overrides."""
    import json

    path = tmp_path / "study.json"
    path.write_text(json.dumps({
        "deck": "other.yaml", "ladder": ladder["ladder"], "richardson": {},
        "levels": [{"label": "a", "status": "completed", "overrides": o,
                    "estimated_error": {}} for o in ladder["overrides"]]}))
    return path


@pytest.mark.parametrize("ladder, says", [
    ({"ladder": "steps", "overrides": [{"analysis.step": "0.02"}, {"analysis.step": "0.01"}]},
     "needs an element ladder"),
    ({"ladder": "elements", "overrides": [{"beams.spar.elements": "4"},
                                          {"beams.spar.elements": "8"}]},
     "beam(s) spar this deck does not have"),
])
def test_advise_with_a_study_of_another_deck(mecano, made, tmp_path: Path, ladder: dict,
                                             says: str) -> None:
    """A study of a time-step ladder, or of beams the deck does not have, was taken without a
    word, and the advice printed as if the meshes had been judged by it."""
    r = mecano("check", made[0], "--advise", "--study", _study_json(tmp_path, ladder))
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert says in _one_line(r.stderr) and "study.json" in r.stderr


def test_sweep_table_that_is_not_utf8(mecano, tmp_path: Path) -> None:
    """Was a UnicodeDecodeError traceback (exit code 1)."""
    (tmp_path / "d.yaml").write_text(SMALL)
    (tmp_path / "t.csv").write_bytes(b"\xff\xfeanalysis.steps\n\x001\n")
    r = mecano("sweep", tmp_path / "d.yaml", "--table", tmp_path / "t.csv", "-j", "1",
               "--index", tmp_path / "i")
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert "t.csv" in _one_line(r.stderr) and "UTF-8" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.yaml", "t.csv"]


def test_index_folder_given_with_a_final_slash_that_the_sweep_creates(
        mecano, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`--output-dir new/sub --index new/sub/` (docs/batch.md: a PATH ending with a slash
    is a folder): click's Path type dropped the slash, so the index went to new/sub.csv and
    the batch stopped with "index folder new does not exist"."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.yaml").write_text(SMALL)
    r = mecano("sweep", "d.yaml", "--set", "analysis.steps=1,2", "-j", "1",
               "--output-dir", "new/sub", "--index", "new/sub/")
    assert r.exit_code == 0, (r.stdout, r.stderr)
    assert sorted(p.name for p in (tmp_path / "new" / "sub").iterdir()) == [
        "d__steps=1.h5", "d__steps=2.h5", "index.csv", "index.h5"]


def test_plot_of_a_result_with_no_steps(mecano, result: Path) -> None:
    """A file created but with no step stored (a run killed at once): `plot --shape` said so,
    `plot QUANTITY` wrote an empty picture with exit code 0."""
    with h5py.File(result, "r+") as f:
        for group in ("steps", "nodes", "elements", "energy", "state"):
            if group in f:
                for d in f[group].values():
                    if isinstance(d, h5py.Dataset) and d.maxshape[0] is None:
                        d.resize(0, axis=0)
        f.attrs["status"] = "running"
    picture = result.with_name("p.png")
    r = mecano("plot", result, "node:tip.z", "-o", picture)
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert "no steps stored" in _one_line(r.stderr)
    assert not picture.exists()


def test_result_of_a_newer_layout_is_read_with_a_note(mecano, result: Path) -> None:
    """A file whose `layout_version` is newer than the program's: read as far as known, and
    inspect / export / plot say so on stderr (stdout, e.g. --json, stays clean)."""
    import json

    with h5py.File(result, "r+") as f:
        f.attrs["layout_version"] = 99
    r = mecano("inspect", result, "--json")
    assert r.exit_code == 0 and json.loads(r.stdout)["layout_version"] == 99
    assert "layout 99" in _one_line(r.stderr)
    for args in (["export", "--xdmf", result], ["plot", result, "node:tip.z"]):
        r = mecano(*args)
        assert r.exit_code == 0 and "layout 99" in _one_line(r.stderr), r.stderr


def test_batch_case_writing_onto_another_cases_deck(mecano, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """`a.yaml` with `output: {file: b.yaml}` batched with b.yaml: a ran first and replaced
    b's deck with its HDF5 results (b then failed: "cannot read the deck")."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a.yaml").write_text(SMALL + "output: {file: b.yaml}\n")
    (tmp_path / "b.yaml").write_text(SMALL)
    r = mecano("batch", "a.yaml", "b.yaml", "-j", "1")
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert "onto the deck" in _one_line(r.stderr) and "b.yaml" in r.stderr
    assert (tmp_path / "b.yaml").read_text() == SMALL
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.yaml", "b.yaml"]


def test_damaged_result_file(mecano, made, tmp_path: Path) -> None:
    """A result with garbage over its metadata (a bad disk, a bad copy): h5py's OSError,
    RuntimeError or KeyError came out as a traceback from inspect, export and plot. Either
    the command reads what it needs (exit code 0) or it says the file is damaged."""
    data = made[2]
    damaged = 0
    for offset in range(1000, min(len(data), 40000), 3000):
        path = tmp_path / f"d{offset}.h5"
        path.write_bytes(data[:offset] + bytes(range(256)) * 8 + data[offset + 2048:])
        for args in (["inspect", path, "--node", "tip"], ["inspect", path, "--json"],
                     ["export", "--xdmf", path], ["plot", path, "node:tip.z"],
                     ["plot", path, "--shape"]):
            r = mecano(*args)
            assert r.exit_code in (0, 2), (args, r.exit_code, r.exception)
            if r.exit_code == 2:
                line = _one_line(r.stderr)
                assert line.startswith("error: ") and str(path) in line
                damaged += "damaged" in line
    assert damaged > 0
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize("suffix", [".csv", ".h5"])
def test_index_file_name_taken_by_a_folder(mecano, tmp_path: Path, suffix: str,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """`--index ix` with a folder ix.csv: every case ran, then os.replace raised
    IsADirectoryError (a traceback) and left .ix.csv.PID.tmp behind."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.yaml").write_text(SMALL)
    (tmp_path / f"ix{suffix}").mkdir()
    r = mecano("batch", "d.yaml", "-j", "1", "--index", "ix")
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert f"ix{suffix} is a folder" in _one_line(r.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.yaml", f"ix{suffix}"]
